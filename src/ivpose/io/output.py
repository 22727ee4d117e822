"""Checks of the output paths of a command, before any work.

Every command that writes calls :func:`check_output_folder` (or
:func:`check_output_file`) on its output before it reads or computes
anything, so that a wrong ``--out`` is refused at once, with nothing
written, instead of after the whole computation. The rules (also in
docs/dataset-format.md, "Output folders"):

* a path that does not exist, or an empty folder, is accepted (missing
  parent folders are created when writing);
* a plain file, or a path below a plain file, is refused;
* the folder of a dataset being read is refused (its files would be mixed
  with the outputs); a new folder *inside* it is accepted, since the
  dataset is only its top-level files;
* an existing folder of the kind the command writes (recognized by its
  marker, :data:`RESULT_FOLDER` etc.) is refused unless ``force`` is given;
* any other non-empty folder is refused, ``force`` or not.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import yaml


class OutputError(ValueError):
    """An output path that a command must not write to; the message says why."""


@dataclass(frozen=True)
class FolderKind:
    """A kind of folder an ivpose command writes, recognized by a marker file.

    Attributes
    ----------
    name : str
        Human name, e.g. ``"result folder"``.
    marker : str
        The file whose content identifies the kind.
    recognize : callable
        ``recognize(path_of_marker) -> bool``; never raises.
    """

    name: str
    marker: str
    recognize: Callable[[Path], bool]


def _first_line(path: Path, limit: int = 64) -> str | None:
    """First line that is not blank nor a ``#`` comment (the spec's CSV rule)."""
    try:
        with open(path, encoding="utf-8-sig", errors="replace") as fh:
            for _, line in zip(range(limit), fh, strict=False):
                text = line.strip()
                if text and not text.startswith("#"):
                    return text
    except OSError:
        return None
    return None


def _is_epochs_csv(path: Path) -> bool:
    """``epochs.csv`` whose header starts with the spec's result columns."""
    from ivpose.io.results import EPOCH_COLUMNS

    line = _first_line(path)
    if line is None:
        return False
    cells = [c.strip() for c in line.split(",")]
    return cells[: len(EPOCH_COLUMNS)] == list(EPOCH_COLUMNS)


def _is_dataset_yaml(path: Path) -> bool:
    """``dataset.yaml`` declaring the spec's format."""
    from ivpose.io.dataset import FORMAT

    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8-sig"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return False
    return isinstance(doc, dict) and doc.get("format") == FORMAT


def _json_object(path: Path) -> dict | None:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def _is_paper_experiment(path: Path) -> bool:
    doc = _json_object(path)
    return doc is not None and doc.get("experiment") == "paper"


def _is_robustness_experiment(path: Path) -> bool:
    doc = _json_object(path)
    return doc is not None and str(doc.get("command", "")).startswith(
        "ivpose experiment robustness"
    )


#: ``ivpose run``: the spec's result folder (``epochs.csv`` with the spec header).
RESULT_FOLDER = FolderKind("result folder", "epochs.csv", _is_epochs_csv)
#: ``ivpose simulate``: a spec dataset folder (``dataset.yaml`` with its ``format``).
DATASET_FOLDER = FolderKind("dataset folder", "dataset.yaml", _is_dataset_yaml)
#: ``ivpose experiment paper``: ``experiment.json`` with ``"experiment": "paper"``.
PAPER_EXPERIMENT_FOLDER = FolderKind(
    "paper experiment folder", "experiment.json", _is_paper_experiment
)
#: ``ivpose experiment robustness``: ``robustness.json`` written by that command.
ROBUSTNESS_EXPERIMENT_FOLDER = FolderKind(
    "robustness experiment folder", "robustness.json", _is_robustness_experiment
)


def _resolved(path: str | os.PathLike) -> Path:
    return Path(path).expanduser().resolve(strict=False)


def _check_parents(path: Path, where: str) -> None:
    """The nearest existing ancestor of ``path`` must be a folder."""
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{where}: {parent} is a file, not a folder")
            return


def check_output_folder(
    path: str | os.PathLike,
    kind: FolderKind,
    *,
    force: bool = False,
    inputs: Iterable[str | os.PathLike] = (),
    option: str = "--out",
) -> Path:
    """Refuse an output folder a command must not write to (module rules).

    Parameters
    ----------
    path : path-like
        The output folder.
    kind : FolderKind
        What the command writes (:data:`RESULT_FOLDER`, ...).
    force : bool
        Accept an existing folder of that kind (its files are replaced).
    inputs : iterable of path-like
        Dataset folders the command reads: refused as outputs.
    option : str
        The command-line option, named in messages.

    Returns
    -------
    Path
        ``path`` as given.

    Raises
    ------
    OutputError
        Naming the option, the path and the reason.
    """
    out = Path(path)
    where = f"{option} {out}"
    if out.exists() and not out.is_dir():
        raise OutputError(f"{where}: is a file, not a folder (give a new or empty folder)")
    _check_parents(out, where)
    target = _resolved(out)
    for folder in inputs:
        if target == _resolved(folder):
            raise OutputError(
                f"{where}: is the dataset folder being read; its files would be mixed with "
                f"the outputs: give another folder (a new folder inside it, such as "
                f"{Path(folder) / 'result'}, is fine)"
            )
    if not out.is_dir() or not any(out.iterdir()):
        return out
    if kind.recognize(out / kind.marker):
        if force:
            return out
        raise OutputError(
            f"{where}: is an existing {kind.name} ({kind.marker}): pass --force to overwrite it"
        )
    raise OutputError(
        f"{where}: the folder is not empty and is not an ivpose {kind.name} (no valid "
        f"{kind.marker}): give a new or empty folder"
    )


def check_output_file(
    path: str | os.PathLike,
    *,
    force: bool = False,
    inputs: Iterable[str | os.PathLike] = (),
    option: str,
) -> Path:
    """Refuse an output file a command must not write (e.g. a figure).

    A folder, a path below a plain file and a file of a dataset folder
    being read are refused; an existing file is refused unless ``force``.

    Raises
    ------
    OutputError
        Naming the option, the path and the reason.
    """
    from ivpose.io.dataset import DATASET_FILES

    out = Path(path)
    where = f"{option} {out}"
    if out.is_dir():
        raise OutputError(f"{where}: is a folder; give a file name")
    _check_parents(out, where)
    target = _resolved(out)
    for folder in inputs:
        if target.parent == _resolved(folder) and target.name in DATASET_FILES:
            raise OutputError(f"{where}: is a file of the dataset being read")
    if out.exists() and not force:
        raise OutputError(f"{where}: the file exists: pass --force to overwrite it")
    return out
