"""Result folders of ``ivpose run``: ``epochs.csv``, ``estimate.tum``, ``summary.json``.

:func:`write_results` checks the epochs against the dataset (every frame
exactly one image row at the frame's time, consistent hulls), builds all
the files in memory, writes them to a temporary folder, reads
``epochs.csv`` back, and only then moves the files into place: on error
nothing is written. :func:`read_results` is the strict reader.

Beside the spec's files, a result folder gets ``groundtruth.tum`` (the
dataset's ground truth in the TUM format of ``estimate.tum``) whenever the
dataset has ground truth, and optionally a copy of ``estimate.tum`` named
after the method (``ekf.tum``, ...), so that ``evo`` reads and labels both
sides as they are.
"""

from __future__ import annotations

import functools
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ivpose.io.dataset import (
    DatasetError,
    csv_text,
    fmt_float,
    json_ready,
    read_csv_table,
    write_folder,
)
from ivpose.model.angles import AXES
from ivpose.model.epoch import Epoch, EpochKind, EpochStatus
from ivpose.model.flight import Dataset

BOUND_COLUMNS = tuple(f"{ax}_{side}" for ax in AXES for side in ("lo", "hi"))
EPOCH_COLUMNS = ("t", "frame", "kind", "status", "n_landmarks", "n_boxes", *BOUND_COLUMNS, *AXES)
RESULT_FILES = ("epochs.csv", "estimate.tum", "summary.json", "groundtruth.tum")


class ResultError(DatasetError):
    """Epochs inconsistent with the dataset or the result format."""


# ----------------------------------------------------------------------------
# Checks
# ----------------------------------------------------------------------------


def _vec(v: Any, what: str, where: str, allow_inf: bool) -> np.ndarray:
    arr = np.asarray(v, float)
    if arr.shape != (6,):
        raise ResultError(f"{where}: {what} has shape {arr.shape}, expected (6,)")
    bad = np.isnan(arr) if allow_inf else ~np.isfinite(arr)
    if bad.any():
        raise ResultError(f"{where}: {what} has {'NaN' if allow_inf else 'non-finite'} values")
    return arr


def _check_epoch(e: Epoch, where: str) -> None:
    """Field-level consistency of one epoch."""
    if not isinstance(e.kind, EpochKind) or not isinstance(e.status, EpochStatus):
        raise ResultError(f"{where}: kind/status must be image|predict and ok|fault")
    if not math.isfinite(e.t):
        raise ResultError(f"{where}: t is not finite")
    if e.kind == "predict" and e.frame is not None:
        raise ResultError(f"{where}: predict epochs have no frame")
    if min(int(e.n_landmarks), int(e.n_boxes)) < 0:
        raise ResultError(f"{where}: negative n_landmarks or n_boxes")
    if e.status == "ok" and (e.lo is None) != (e.hi is None):
        raise ResultError(f"{where}: lo and hi must be given together")
    if e.status == "ok" and e.lo is not None:
        lo, hi = _vec(e.lo, "lo", where, True), _vec(e.hi, "hi", where, True)
        if np.any(lo > hi):
            raise ResultError(f"{where}: lo > hi")
    if e.status == "ok" and e.estimate is not None:
        _vec(e.estimate, "estimate (pass None when undefined)", where, False)
    clash = set(e.extra) & set(EPOCH_COLUMNS)
    if clash:
        raise ResultError(f"{where}: extra columns may not reuse spec names {sorted(clash)}")


def check_epochs(dataset: Dataset, epochs: Sequence[Epoch]) -> dict[int, str]:
    """Check the epochs against the dataset; return epoch index -> frame ``t`` text.

    Every epoch must be well-formed and every frame must have exactly one
    image epoch at its time (:class:`ResultError` otherwise).
    """
    for n, e in enumerate(epochs):
        _check_epoch(e, f"epoch {n} (t={e.t!r}, {e.kind})")
    index = {int(f): i for i, f in enumerate(dataset.frame_ids)}
    seen: dict[int, int] = {}
    texts = {}
    for n, e in enumerate(epochs):
        if e.kind != "image":
            continue
        if e.frame is None or int(e.frame) not in index:
            raise ResultError(f"epoch {n}: image epoch with unknown frame {e.frame!r}")
        if int(e.frame) in seen:
            raise ResultError(f"epoch {n}: second image epoch for frame {e.frame}")
        i = seen[int(e.frame)] = index[int(e.frame)]
        if abs(e.t - dataset.frame_t[i]) > 1e-9 * max(1.0, abs(e.t)):
            raise ResultError(f"epoch {n}: t={e.t!r} is not frame {e.frame}'s t")
        texts[n] = dataset.frame_text(i)
    missing = sorted(set(index) - set(seen))
    if missing:
        raise ResultError(f"{len(missing)} frame(s) without an image epoch, e.g. {missing[:5]}")
    return texts


# ----------------------------------------------------------------------------
# Writing
# ----------------------------------------------------------------------------


def _extra_text(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, (float, np.floating)):
        return fmt_float(v)
    return str(v.item() if isinstance(v, np.generic) else v)


def _row(e: Epoch, t_text: str, extra_cols: list[str]) -> list[str]:
    ok = e.status == "ok"
    bounds = [""] * 12
    # Python floats from tolist(): repr gives fmt_float's text without a conversion each
    if ok and e.lo is not None:
        lo = np.asarray(e.lo, float).tolist()
        hi = np.asarray(e.hi, float).tolist()
        bounds = [repr(x) for pair in zip(lo, hi, strict=True) for x in pair]
    est = [""] * 6
    if ok and e.estimate is not None:
        est = [repr(x) for x in np.asarray(e.estimate, float).tolist()]
    frame = "" if e.frame is None else str(int(e.frame))
    head = [t_text, frame, e.kind, e.status, str(int(e.n_landmarks)), str(int(e.n_boxes))]
    return head + bounds + est + [_extra_text(e.extra.get(c)) for c in extra_cols]


def quaternion_xyzw(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Unit quaternion ``(qx, qy, qz, qw)`` of ``Rz(yaw) Ry(pitch) Rx(roll)``.

    The product ``qz(yaw) qy(pitch) qx(roll)`` of the three axis quaternions,
    written out by hand (six sines and cosines) rather than through
    ``scipy.spatial.transform``, whose import alone costs about a second at
    every ``ivpose run``. Same sign convention as scipy's ``as_quat``
    (``qw >= 0``); tested against it.
    """
    return np.array(_quaternion(float(roll), float(pitch), float(yaw)))


def _quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """:func:`quaternion_xyzw` as a tuple of Python floats (the TUM lines' form)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    qx = sr * cp * cy - cr * sp * sy
    qy = cr * sp * cy + sr * cp * sy
    qz = cr * cp * sy - sr * sp * cy
    qw = cr * cp * cy + sr * sp * sy
    if qw < 0.0:
        return -qx, -qy, -qz, -qw
    return qx, qy, qz, qw


def _tum_line(t_text: str, pose: Sequence[float]) -> str:
    """``t x y z qx qy qz qw`` of a pose (6 Python floats; written as :func:`fmt_float` does)."""
    x, y, z, roll, pitch, yaw = pose
    return " ".join([t_text, *map(repr, (x, y, z, *_quaternion(roll, pitch, yaw)))])


def _sorted(epochs: Sequence[Epoch], frame_t: dict[int, float]) -> list[int]:
    """Epoch indices by time (image epochs at their frame's exact time; a predict
    epoch before an image epoch at the same t)."""

    def key(n: int) -> tuple[float, bool]:
        return frame_t.get(n, epochs[n].t), epochs[n].kind == "image"

    return sorted(range(len(epochs)), key=key)


def groundtruth_tum(dataset: Dataset) -> str:
    """The dataset's ground-truth rows as TUM lines (``t x y z qx qy qz qw``).

    Every row at its own time (``repr`` of the float), nothing interpolated;
    the quaternion convention is the one of ``estimate.tum``. ``""`` without
    ground truth.
    """
    gt = dataset.groundtruth
    if gt is None:
        return ""
    return "".join(_tum_line(repr(row[0]), row[1:7]) + "\n" for row in gt.tolist())


def _texts(epochs: Sequence[Epoch], frame_text: dict[int, str], summary: dict) -> dict[str, str]:
    """The spec's three result files, as text (``frame_text``: image epoch index -> t text)."""
    extra_cols = list(dict.fromkeys(k for e in epochs for k in e.extra))
    rows, tum = [], []
    for n in _sorted(epochs, {n: float(text) for n, text in frame_text.items()}):
        e = epochs[n]
        t_text = frame_text.get(n, fmt_float(e.t))
        rows.append(_row(e, t_text, extra_cols))
        if e.kind == "image" and e.status == "ok" and e.estimate is not None:
            tum.append(_tum_line(t_text, np.asarray(e.estimate, float).tolist()) + "\n")
    return {
        "epochs.csv": csv_text([*EPOCH_COLUMNS, *extra_cols], rows),
        "estimate.tum": "".join(tum),
        "summary.json": json.dumps(summary, indent=2, allow_nan=False) + "\n",
    }


def write_results(
    out_dir: str | os.PathLike,
    dataset: Dataset,
    epochs: list[Epoch],
    summary: dict,
    trajectory_name: str | None = None,
) -> dict:
    """Write a result folder with ``summary`` as ``summary.json``; return the summary.

    The summary is computed by the caller (counts, scores and meta:
    :func:`ivpose.evaluation.score.summarize`); this module only writes.

    Parameters
    ----------
    out_dir : path-like
    dataset : Dataset
        With ground truth, ``groundtruth.tum`` is written too (and a stale one
        removed without).
    epochs : list of Epoch
    summary : dict
        Goes to ``summary.json``.
    trajectory_name : str, optional
        Also write ``estimate.tum`` as ``<trajectory_name>.tum`` (evo labels a
        trajectory by its file name).

    Raises
    ------
    ResultError
        If the epochs break the format (a frame without exactly one image
        row, an image row off its frame time, NaN bounds, ...). Nothing is
        written in that case.
    """
    frame_text = check_epochs(dataset, epochs)
    summary = json_ready(summary)
    texts = _texts(epochs, frame_text, summary)
    if dataset.groundtruth is not None:
        texts["groundtruth.tum"] = groundtruth_tum(dataset)
    managed = RESULT_FILES
    if trajectory_name is not None:
        name = f"{trajectory_name}.tum"
        if name in RESULT_FILES or Path(name).name != name or name.startswith("."):
            raise ResultError(f"trajectory name {trajectory_name!r} is not a plain new file name")
        texts[name] = texts["estimate.tum"]
        managed = (*RESULT_FILES, name)
    write_folder(out_dir, texts, managed, validate=read_results)
    return summary


# ----------------------------------------------------------------------------
# Reading
# ----------------------------------------------------------------------------


@functools.lru_cache(maxsize=4096)  # extension cells repeat ("0", "nominal", ...)
def _parse_extra(text: str) -> Any:
    """An extension cell as int, else float, else text (immutable, so the cache may share it)."""
    # int() never reads a '.', 'e' or 'E' (most cells: floats), so skip its exception there
    convs = (float,) if ("." in text or "e" in text or "E" in text) else (int, float)
    for conv in convs:
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def _optional_vec(table, k: int, cols: Sequence[str], what: str) -> np.ndarray | None:
    texts = [table.columns[c][k] for c in cols]
    if all(t == "" for t in texts):
        return None
    if any(t == "" for t in texts):
        raise table.error(k, f"{what} columns are partly empty")
    try:
        v = np.array([float(t) for t in texts])
    except ValueError:
        raise table.error(k, f"{what} columns are not numbers") from None
    if np.isnan(v).any():
        raise table.error(k, f"{what} contains NaN")
    return v


def _epoch(table, k: int, extra_cols: list[str]) -> Epoch:
    c = table.columns
    kind, status = c["kind"][k], c["status"][k]
    if kind not in EpochKind._value2member_map_ or status not in EpochStatus._value2member_map_:
        raise table.error(k, f"kind '{kind}' / status '{status}' not image|predict, ok|fault")
    frame = table.int_at("frame", k, minimum=0) if c["frame"][k] != "" else None
    if (frame is None) != (kind == "predict"):
        raise table.error(k, "frame must be given on image rows and empty on predict rows")
    lo = _optional_vec(table, k, BOUND_COLUMNS[0::2], "lower bound")
    hi = _optional_vec(table, k, BOUND_COLUMNS[1::2], "upper bound")
    est = _optional_vec(table, k, AXES, "estimate")
    if status == "fault" and (lo is not None or hi is not None or est is not None):
        raise table.error(k, "fault rows must have empty bound and estimate columns")
    if (lo is None) != (hi is None):
        raise table.error(k, "lower and upper bounds must both be given or both be empty")
    return Epoch(
        t=table.float_at("t", k),
        frame=None if frame is None else int(frame),
        kind=kind,
        status=status,
        n_landmarks=table.int_at("n_landmarks", k, minimum=0),
        n_boxes=table.int_at("n_boxes", k, minimum=0),
        lo=lo,
        hi=hi,
        estimate=est,
        extra={col: _parse_extra(c[col][k]) for col in extra_cols if c[col][k] != ""},
    )


def _column_floats(texts: Sequence[str]) -> np.ndarray:
    """A column as floats, NaN for an empty cell; ``ValueError`` on a cell that is not a number."""
    return np.array([math.nan if t == "" else float(t) for t in texts], dtype=float)


def _epochs_by_column(table, extra_cols: list[str]) -> list[Epoch] | None:
    """The epochs of a table that breaks none of :func:`_epoch`'s rules, else ``None``.

    The same rules as :func:`_epoch`, checked a column at a time (Python's
    ``float`` and ``int`` on each cell, as there); on the first doubt it
    returns ``None`` and the caller reads row by row, which names the row
    and the problem. The result equals the row-by-row one
    (tests/io/test_results.py).
    """
    c = table.columns
    n = len(table.lines)
    kinds, statuses = c["kind"], c["status"]
    if not set(kinds) <= set(EpochKind._value2member_map_):
        return None
    if not set(statuses) <= set(EpochStatus._value2member_map_):
        return None
    try:
        t = _column_floats(c["t"])
        n_lm = [int(x) for x in c["n_landmarks"]]
        n_box = [int(x) for x in c["n_boxes"]]
        frames = [None if x == "" else int(x) for x in c["frame"]]
        vec = {
            name: np.column_stack([_column_floats(c[col]) for col in cols]) if n else None
            for name, cols in (
                ("lo", BOUND_COLUMNS[0::2]), ("hi", BOUND_COLUMNS[1::2]), ("estimate", AXES)
            )
        }  # fmt: skip
    except ValueError:
        return None
    if n == 0:
        return []
    if not (np.all(np.isfinite(t)) and min(n_lm) >= 0 and min(n_box) >= 0):
        return None
    given = {}
    for name, cols in (
        ("lo", BOUND_COLUMNS[0::2]),
        ("hi", BOUND_COLUMNS[1::2]),
        ("estimate", AXES),
    ):
        empty = np.array([[x == "" for x in c[col]] for col in cols]).T
        full = ~empty.any(axis=1)
        partly = ~(full | empty.all(axis=1))
        if np.any(partly) or np.any(np.isnan(vec[name][full])):
            return None  # partly empty, or NaN written as a number
        given[name] = full
    ok = np.array([s == "ok" for s in statuses])
    if np.any(~ok & (given["lo"] | given["hi"] | given["estimate"])):
        return None
    if np.any(given["lo"] != given["hi"]):
        return None
    for kind, frame in zip(kinds, frames, strict=True):
        if (frame is None) != (kind == "predict") or (frame is not None and frame < 0):
            return None
    extra = [
        {col: _parse_extra(c[col][k]) for col in extra_cols if c[col][k] != ""} for k in range(n)
    ]
    lo, hi, est = vec["lo"], vec["hi"], vec["estimate"]
    return [
        Epoch(
            t=float(t[k]),
            frame=frames[k],
            kind=kinds[k],
            status=statuses[k],
            n_landmarks=n_lm[k],
            n_boxes=n_box[k],
            lo=lo[k].copy() if given["lo"][k] else None,
            hi=hi[k].copy() if given["hi"][k] else None,
            estimate=est[k].copy() if given["estimate"][k] else None,
            extra=extra[k],
        )
        for k in range(n)
    ]


def read_results(out_dir: str | os.PathLike) -> list[Epoch]:
    """Read ``epochs.csv`` of a result folder (strictly; extra columns -> ``extra``).

    Raises
    ------
    ResultError
        Naming the file, the line and the problem.
    """
    path = Path(out_dir) / "epochs.csv"
    try:
        table = read_csv_table(
            path, EPOCH_COLUMNS, keep_extra=True,
            required=("t", "kind", "status", "n_landmarks", "n_boxes"),
        )  # fmt: skip
        extra_cols = [c for c in table.columns if c not in EPOCH_COLUMNS]
        epochs = _epochs_by_column(table, extra_cols)
        if epochs is None:  # some row breaks a rule: the row-by-row reader names the first one
            epochs = [_epoch(table, k, extra_cols) for k in range(len(table.lines))]
        bad = np.flatnonzero(np.diff([e.t for e in epochs]) < 0)
        if bad.size:
            raise table.error(int(bad[0]) + 1, "rows are not sorted by t")
    except ResultError:
        raise
    except DatasetError as exc:
        raise ResultError(str(exc)) from None
    return epochs
