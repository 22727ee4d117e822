"""Flight dataset folders: types, strict reader/validator and writer.

The format is the public contract of ``shared/spec/dataset.md`` (explained in
``docs/dataset-format.md``). :func:`load_dataset` accepts exactly that, plus
the documented compatible extensions (extra trailing CSV columns, extra YAML
keys, a UTF-8 byte-order mark, numbers written as YAML strings such as
``1e-3``), and refuses everything else with a :class:`DatasetError` whose
message names the file, the line (or YAML key) and the problem.

:func:`write_dataset` writes a folder that :func:`load_dataset` reads back
bit-for-bit (floats are written with ``repr``); it writes into a temporary
folder, validates it with :func:`load_dataset`, and only then moves the files
into place, so nothing partial is left behind on error.
"""

from __future__ import annotations

import csv
import io
import math
import os
import shutil
import uuid
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ivpose.model.bounds import Bounds
from ivpose.model.camera import Camera
from ivpose.model.flight import Dataset
from ivpose.model.markers import (
    CORNER_ID_FACTOR,
    DICTIONARIES,
    N_CORNERS,
    Marker,
    MarkerSet,
    corner_id,
    marker_axes,
)
from ivpose.model.measurements import latest_row

FORMAT = "ivpose-dataset/1"

# Plausibility rules: data the spec's syntax allows but no real flight can produce
# (wrong units, impossible bounds). Each is documented in docs/dataset-format.md.
#: Largest plausible ``|t|`` in seconds (Unix time is 1.7e9 s; 1e11 s is 3000 years).
MAX_ABS_TIME = 1e11
#: Largest plausible median spacing (s) of the rows of frames.csv and of the sensor files.
MAX_MEDIAN_SPACING = 60.0
#: Time units a converter may have left in place, and their factor to seconds.
_TIME_UNITS = (
    ("nanoseconds", 1e9, "1e9"),
    ("microseconds", 1e6, "1e6"),
    ("milliseconds", 1e3, "1e3"),
)
#: Bounds that no real sensor can meet when 0 (docs/dataset-format.md).
NONZERO_BOUNDS = {
    "pixel": "no detector is exact: pixel quantization alone is ±0.5 px",
    "altitude": "no altimeter is exact",
    "attitude": "no attitude sensor is exact",
}

FRAMES = ("t", "frame")
DETECTIONS = ("frame", "landmark_id", "u", "v")
ATTITUDE = ("t", "roll", "pitch")
ALTITUDE = ("t", "z")
VELOCITY = ("t", "vx", "vy", "vz", "wx", "wy", "wz")
GROUNDTRUTH = ("t", "x", "y", "z", "roll", "pitch", "yaw")

#: Files a dataset folder may contain (the last one is optional).
DATASET_FILES = (
    "dataset.yaml",
    "frames.csv",
    "detections.csv",
    "attitude.csv",
    "altitude.csv",
    "velocity.csv",
    "groundtruth.csv",
)

_KNOWN_KEYS = ("format", "name", "camera", "landmarks", "bounds", "markers")


class DatasetError(ValueError):
    """Malformed dataset; the message names the file, line or key, and the problem."""


# ----------------------------------------------------------------------------
# CSV reading
# ----------------------------------------------------------------------------


@dataclass
class _Table:
    """Parsed CSV: one column of text per spec column, plus the line numbers."""

    name: str
    columns: dict[str, list[str]]
    lines: list[int]

    def floats(self, col: str) -> np.ndarray:
        """Finite floats of column ``col`` (DatasetError otherwise)."""
        try:
            values = np.array(self.columns[col], dtype=float)
        except ValueError:
            values = None
        if values is None or not np.all(np.isfinite(values)):  # find the culprit's line
            values = np.array([self.float_at(col, k) for k in range(len(self.lines))], float)
        return values.reshape(len(self.lines))

    def ints(self, col: str, minimum: int | None = None) -> np.ndarray:
        """Integers of column ``col``, optionally ``>= minimum``."""
        return np.array([self.int_at(col, k, minimum) for k in range(len(self.lines))], np.int64)

    def float_at(self, col: str, k: int) -> float:
        """Finite float in column ``col`` of row ``k``."""
        text = self.columns[col][k]
        try:
            value = float(text)
        except ValueError:
            raise self.error(k, f"{col} '{text}' is not a number") from None
        if not math.isfinite(value):
            raise self.error(k, f"{col} is {text} (NaN and infinite values are refused)")
        return value

    def int_at(self, col: str, k: int, minimum: int | None = None) -> int:
        """Integer in column ``col`` of row ``k``, optionally ``>= minimum``."""
        text = self.columns[col][k]
        try:
            value = int(text)
        except ValueError:
            raise self.error(k, f"{col} '{text}' is not an integer") from None
        if minimum is not None and value < minimum:
            raise self.error(k, f"{col} {value} is negative")
        return value

    def error(self, k: int, problem: str) -> DatasetError:
        """Error naming the file and line of row ``k``."""
        return DatasetError(f"{self.name} line {self.lines[k]}: {problem}")


def _check_header(name: str, lineno: int, found: list[str], expected: Sequence[str]) -> None:
    """Spec columns must come first, in order; extra columns may follow."""
    want = ",".join(expected)
    for j, col in enumerate(expected):
        if j >= len(found):
            raise DatasetError(
                f"{name} line {lineno}: missing column '{col}' (header must be '{want}')"
            )
        if found[j] != col:
            where = f"column {j + 1} is '{found[j]}', expected '{col}'"
            if col in found:
                problem = f"misordered columns: {where} (header must start with '{want}')"
            else:
                problem = f"missing or misnamed column '{col}': {where} (header must be '{want}')"
            raise DatasetError(f"{name} line {lineno}: {problem}")
    dup = {c for c in found if found.count(c) > 1}
    if dup:
        raise DatasetError(f"{name} line {lineno}: duplicate column(s) {sorted(dup)}")


def _data_lines(path: Path) -> Iterable[tuple[int, str]]:
    """Yield ``(line number, line)`` skipping blank and ``#`` lines."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise DatasetError(f"{path.name}: file is missing ({path})") from None
    except UnicodeDecodeError as exc:
        raise DatasetError(f"{path.name}: not UTF-8 text ({exc.reason})") from None
    except OSError as exc:
        raise DatasetError(f"{path.name}: cannot be read ({exc.strerror})") from None
    for lineno, line in enumerate(io.StringIO(text, newline=None), 1):
        stripped = line.strip()
        if stripped and not stripped.startswith("#"):
            yield lineno, stripped


def read_csv_table(
    path: Path,
    expected: Sequence[str],
    keep_extra: bool = False,
    required: Sequence[str] | None = None,
) -> _Table:
    """Read a spec CSV file (``csv`` module rules; unquoted files column by column).

    Parameters
    ----------
    path : Path
        File to read.
    expected : sequence of str
        The spec header; extra trailing columns are accepted.
    keep_extra : bool
        Keep extra columns in the table (default: dropped).
    required : sequence of str, optional
        Columns that may not be empty (default: all of ``expected``).
    """
    required = set(expected if required is None else required)
    fast = _read_plain_table(path, expected, keep_extra, required)
    if fast is not None:
        return fast
    return _read_with_csv(path, expected, keep_extra, required)


def _read_with_csv(
    path: Path, expected: Sequence[str], keep_extra: bool, required: set[str]
) -> _Table:
    """:func:`read_csv_table` line by line with the ``csv`` module (quoted fields)."""
    name = path.name
    header: list[str] | None = None
    cols: list[str] = []
    columns: dict[str, list[str]] = {}
    lines: list[int] = []
    current = [0]

    def numbered() -> Iterable[str]:
        for lineno, line in _data_lines(path):
            current[0] = lineno
            yield line

    for raw in csv.reader(numbered()):  # one record per line: fields never contain newlines
        lineno = current[0]
        row = [cell.strip() for cell in raw]
        if header is None:
            _check_header(name, lineno, row, expected)
            header = row
            cols = header if keep_extra else list(expected)
            columns = {c: [] for c in cols}
            continue
        if len(row) != len(header):
            raise DatasetError(
                f"{name} line {lineno}: {len(row)} fields, the header has {len(header)}"
            )
        for j, col in enumerate(cols):
            if row[j] == "" and col in required:
                raise DatasetError(f"{name} line {lineno}: empty value in column '{col}'")
            columns[col].append(row[j])
        lines.append(lineno)
    if header is None:
        raise DatasetError(f"{name}: no header line (expected '{','.join(expected)}')")
    return _Table(name, columns, lines)


def _read_plain_table(
    path: Path, expected: Sequence[str], keep_extra: bool, required: set[str]
) -> _Table | None:
    """:func:`read_csv_table` of a file without quotes or NUL, column by column (None otherwise).

    Without a quote character the ``csv`` module splits each line at every
    comma, as ``str.split(",")`` does, so the table, and the first error in
    line order with the same message, come out of whole-column operations
    instead of a Python loop over the cells of every line.
    """
    name = path.name
    numbered = list(_data_lines(path))
    if any('"' in line or "\x00" in line for _, line in numbered):
        return None
    if not numbered:
        raise DatasetError(f"{name}: no header line (expected '{','.join(expected)}')")
    header = [cell.strip() for cell in numbered[0][1].split(",")]
    _check_header(name, numbered[0][0], header, expected)
    cols = header if keep_extra else list(expected)
    body = numbered[1:]
    lines = [lineno for lineno, _ in body]
    rows = [line.split(",") for _, line in body]
    width = len(header)
    n_ok = next((k for k, row in enumerate(rows) if len(row) != width), len(rows))
    fields = list(zip(*rows[:n_ok], strict=True)) if n_ok else [()] * width
    columns = {c: [cell.strip() for cell in fields[j]] for j, c in enumerate(cols)}
    # the first empty required cell before any line of the wrong length, in line then column order
    first_empty = None
    for c in cols:
        if c in required and "" in columns[c]:
            k = columns[c].index("")
            if first_empty is None or k < first_empty[0]:
                first_empty = (k, c)
    if first_empty is not None:
        k, c = first_empty
        raise DatasetError(f"{name} line {lines[k]}: empty value in column '{c}'")
    if n_ok < len(rows):
        raise DatasetError(
            f"{name} line {lines[n_ok]}: {len(rows[n_ok])} fields, the header has {width}"
        )
    return _Table(name, columns, lines)


def _increasing(table: _Table, t: np.ndarray) -> None:
    """Refuse a ``t`` column that is not strictly increasing."""
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        k = int(bad[0]) + 1
        texts = table.columns["t"]
        raise table.error(k, f"t is not increasing ({texts[k]} after {texts[k - 1]})")


def _unit_hint(spacing: float, fastest: float) -> str:
    """Which unit a median row spacing suggests (rows at most ``1 / fastest`` s apart)."""
    for unit, factor, text in _TIME_UNITS:
        if spacing / factor >= 1.0 / fastest:
            return f"looks like {unit}: divide by {text}"
    return "times must be in seconds"


def _check_time_units(table: _Table, t: np.ndarray, what: str, fastest: float | None) -> None:
    """Refuse times that cannot be seconds (plausibility rules, docs/dataset-format.md).

    With ``fastest`` (the highest plausible row rate in Hz), the median
    spacing of the rows may not exceed :data:`MAX_MEDIAN_SPACING`; every
    ``|t|`` must be at most :data:`MAX_ABS_TIME`.
    """
    texts = table.columns["t"]
    if fastest is not None and len(t) >= 2:
        gaps = np.diff(t)
        median = float(np.median(gaps))
        if median > MAX_MEDIAN_SPACING:
            k = int(np.argmax(gaps > MAX_MEDIAN_SPACING)) + 1
            raise table.error(
                k,
                f"t={texts[k]} is {gaps[k - 1]:.3g} s after the previous row and the median "
                f"spacing of the {len(t)} rows is {median:.3g} s (more than "
                f"{MAX_MEDIAN_SPACING:g} s is not a {what}): {_unit_hint(median, fastest)}",
            )
    big = np.flatnonzero(np.abs(t) > MAX_ABS_TIME)
    if big.size:
        k = int(big[0])
        unit, _, factor = next(  # the smallest factor that makes it a plausible time
            (u for u in reversed(_TIME_UNITS) if abs(t[k]) / u[1] <= MAX_ABS_TIME),
            _TIME_UNITS[0],
        )
        raise table.error(
            k,
            f"t={texts[k]} is more than {MAX_ABS_TIME:g} s (3000 years): times must be in "
            f"seconds; looks like {unit} (since the Unix epoch?): divide by {factor}",
        )


def _time_series(
    folder: Path, name: str, expected: Sequence[str], fastest: float | None = 1e4
) -> tuple[np.ndarray, _Table]:
    """Read a ``t,...`` file into an ``(n, len(expected))`` array.

    ``fastest``: highest plausible row rate (Hz) for the time-unit rule
    (``None``: no spacing rule, only the magnitude rule).
    """
    table = read_csv_table(folder / name, expected)
    data = np.column_stack([table.floats(c) for c in expected]) if table.lines else None
    if data is None:
        data = np.zeros((0, len(expected)))
    _increasing(table, data[:, 0])
    _check_time_units(table, data[:, 0], "sensor stream", fastest)
    return data, table


def _check_attitude_units(table: _Table, attitude: np.ndarray, bound: float) -> None:
    """Refuse roll outside [-pi, pi] or pitch outside [-pi/2, pi/2] (± the bound): degrees."""
    limits = (("roll", 1, math.pi, "[-π, π]"), ("pitch", 2, 0.5 * math.pi, "[-π/2, π/2]"))
    for name, col, limit, text in limits:
        bad = np.flatnonzero(np.abs(attitude[:, col]) > limit + bound)
        if bad.size:
            k = int(bad[0])
            raise table.error(
                k,
                f"{name} {table.columns[name][k]} is outside {text} (± bounds.attitude): "
                "angles must be in radians (looks like degrees: multiply by π/180); "
                "write roll wrapped to [-π, π) and the Z-Y-X pitch in [-π/2, π/2]",
            )


# ----------------------------------------------------------------------------
# YAML reading
# ----------------------------------------------------------------------------


def _yaml_error(key: str, problem: str) -> DatasetError:
    return DatasetError(f"dataset.yaml key '{key}': {problem}")


def _get(mapping: Any, key: str, path: str) -> Any:
    """``mapping[key]``, refusing a missing key or a non-mapping parent."""
    if not isinstance(mapping, dict):
        raise _yaml_error(path, "must be a mapping")
    if key not in mapping or mapping[key] is None:
        raise _yaml_error(f"{path}.{key}" if path else key, "is missing")
    return mapping[key]


def _number(value: Any, key: str, minimum: float | None = None) -> float:
    """A finite YAML number (numeric strings such as ``1e-3`` are accepted)."""
    if isinstance(value, bool):
        raise _yaml_error(key, f"{value!r} is not a number")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise _yaml_error(key, f"{value!r} is not a number") from None
    if not math.isfinite(x):
        raise _yaml_error(key, f"{value!r} is not finite")
    if minimum is not None and x < minimum:
        raise _yaml_error(key, f"{x!r} is negative" if minimum == 0 else f"{x!r} < {minimum}")
    return x


def _integer(value: Any, key: str) -> int:
    """A YAML integer (no bool, no fraction)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value):
        raise _yaml_error(key, f"{value!r} is not an integer")
    return int(value)


def _matrix(value: Any, key: str, shape: tuple[int, ...]) -> np.ndarray:
    """A nested list of finite numbers of the given shape."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise _yaml_error(key, f"must be numbers of shape {shape}") from None
    if arr.shape != shape:
        raise _yaml_error(key, f"has shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        raise _yaml_error(key, "contains NaN or infinite values")
    return arr


def parse_camera(cam: Any) -> Camera:
    """The ``camera`` section of ``dataset.yaml`` as a :class:`~ivpose.model.camera.Camera`.

    Parameters
    ----------
    cam : Any
        The section as loaded from YAML (a mapping with ``width``, ``height``,
        ``fx``, ``fy``, ``cx``, ``cy``, optional ``distortion`` and
        ``T_robot_camera``).

    Raises
    ------
    DatasetError
        Naming the key (``dataset.yaml key 'camera.fx': ...``) and the problem.
    """
    if not isinstance(cam, dict):
        raise _yaml_error("camera", "must be a mapping")
    size = {k: _integer(_get(cam, k, "camera"), f"camera.{k}") for k in ("width", "height")}
    intr = {k: _number(_get(cam, k, "camera"), f"camera.{k}") for k in ("fx", "fy", "cx", "cy")}
    for k in ("width", "height", "fx", "fy"):
        if ({**size, **intr})[k] <= 0:
            raise _yaml_error(f"camera.{k}", "must be positive")
    dist = cam.get("distortion")
    dist = np.zeros(5) if dist is None else _matrix(dist, "camera.distortion", (5,))
    mount = _get(cam, "T_robot_camera", "camera")
    key = "camera.T_robot_camera"
    rot = _matrix(_get(mount, "rotation", key), f"{key}.rotation", (3, 3))
    trans = _matrix(_get(mount, "translation", key), f"{key}.translation", (3,))
    try:
        return Camera(**size, **intr, distortion=dist, R_rc=rot, t_rc=trans)
    except ValueError as exc:
        raise _yaml_error(f"{key}.rotation", str(exc)) from None


def parse_landmarks(items: Any) -> tuple[np.ndarray, np.ndarray]:
    """The ``landmarks`` list of ``dataset.yaml``: unique integer ids and finite positions.

    Returns
    -------
    ids : ndarray
        ``(L,)`` int64 landmark ids, in file order.
    positions : ndarray
        ``(L, 3)`` world positions.

    Raises
    ------
    DatasetError
        Naming the key (``landmarks[3].id``, ...) and the problem.
    """
    if not isinstance(items, list):
        raise _yaml_error("landmarks", "must be a list of {id, x, y, z}")
    ids: list[int] = []
    pos: list[list[float]] = []
    for j, item in enumerate(items):
        key = f"landmarks[{j}]"
        lid = _integer(_get(item, "id", key), f"{key}.id")
        if lid in ids:
            raise _yaml_error(f"{key}.id", f"duplicate landmark id {lid}")
        ids.append(lid)
        pos.append([_number(_get(item, c, key), f"{key}.{c}") for c in "xyz"])
    return np.array(ids, np.int64), np.array(pos, float).reshape(-1, 3)


def parse_bounds(section: Any) -> Bounds:
    """The ``bounds`` section of ``dataset.yaml``: every bound present, finite, non-negative.

    Raises
    ------
    DatasetError
        Naming the key (``bounds.pixel``, ...) and the problem; also for a zero
        bound that no real sensor meets.
    """
    if not isinstance(section, dict):
        raise _yaml_error("bounds", "must be a mapping")
    values = {}
    for f in fields(Bounds):
        values[f.name] = _number(_get(section, f.name, "bounds"), f"bounds.{f.name}", minimum=0)
        if values[f.name] == 0 and f.name in NONZERO_BOUNDS:
            raise _yaml_error(
                f"bounds.{f.name}",
                f"is 0, which no real sensor meets ({NONZERO_BOUNDS[f.name]}): "
                "give the sensor's error bound",
            )
    return Bounds(**values)


def _vector(item: Any, name: str, key: str) -> np.ndarray:
    """A 3-vector ``item[name]`` of finite numbers."""
    return _matrix(_get(item, name, key), f"{key}.{name}", (3,))


def _dictionary(value: Any) -> str:
    """A known ``cv2.aruco`` dictionary name (exact spelling)."""
    name = str(value)
    if name in DICTIONARIES:
        return name
    close = [k for k in DICTIONARIES if k.lower() == name.lower()]
    hint = f"did you mean {close[0]!r}? " if close else ""
    raise _yaml_error(
        "markers.dictionary",
        f"unknown dictionary {value!r}: {hint}known are the cv2.aruco predefined "
        f"dictionaries {', '.join(DICTIONARIES)}",
    )


def _parse_markers(section: Any, bounds: Bounds, point_ids: np.ndarray) -> MarkerSet:
    """The ``markers`` extension: dictionary, side, geometry bound, unique ids, poses.

    The corner landmark ids (``1000 * id + k``) may not clash with a point
    landmark id, and ``bounds.landmark`` must cover ``geometry_bound``.
    """
    if not isinstance(section, dict):
        raise _yaml_error("markers", "must be a mapping {dictionary, side, geometry_bound, items}")
    dictionary = _dictionary(_get(section, "dictionary", "markers"))
    side = _number(_get(section, "side", "markers"), "markers.side")
    if not side > 0:
        raise _yaml_error("markers.side", f"{side!r} must be positive (metres)")
    key = "markers.geometry_bound"
    geometry = _number(_get(section, "geometry_bound", "markers"), key, minimum=0)
    if geometry > bounds.landmark:
        raise _yaml_error(
            key,
            f"{geometry!r} is larger than bounds.landmark ({bounds.landmark!r}): the marker "
            "corners are landmarks known to ± bounds.landmark, which must cover the marker "
            f"geometry error: raise bounds.landmark to at least {geometry!r}",
        )
    items = _get(section, "items", "markers")
    if not isinstance(items, list):
        raise _yaml_error("markers.items", "must be a list of {id, centre, normal, up}")
    n_ids = DICTIONARIES[dictionary]
    points = {int(i): j for j, i in enumerate(point_ids.tolist())}
    first: dict[int, int] = {}
    markers = []
    for j, item in enumerate(items):
        key = f"markers.items[{j}]"
        mid = _integer(_get(item, "id", key), f"{key}.id")
        if not 0 <= mid < n_ids:
            raise _yaml_error(
                f"{key}.id", f"marker id {mid} is not in {dictionary} (ids 0..{n_ids - 1})"
            )
        if mid in first:
            raise _yaml_error(
                f"{key}.id", f"duplicate marker id {mid} (first at markers.items[{first[mid]}])"
            )
        first[mid] = j
        for k in range(N_CORNERS):
            if corner_id(mid, k) in points:
                raise _yaml_error(
                    f"{key}.id",
                    f"the corner landmark ids of marker {mid} ({corner_id(mid, 0)}.."
                    f"{corner_id(mid, N_CORNERS - 1)}) clash with landmark id "
                    f"{corner_id(mid, k)} (landmarks[{points[corner_id(mid, k)]}]): point "
                    f"landmark ids must avoid {CORNER_ID_FACTOR} * marker id + 0..3",
                )
        centre, normal, up = (_vector(item, c, key) for c in ("centre", "normal", "up"))
        try:
            marker_axes(normal, up)
        except ValueError as exc:
            which = "normal" if not np.any(normal) else "up"
            raise _yaml_error(f"{key}.{which}", str(exc)) from None
        markers.append(Marker(mid, centre, normal, up))
    return MarkerSet(dictionary, side, geometry, tuple(markers))


def read_yaml(path: Path) -> dict:
    """Safe-load a ``dataset.yaml`` (or a file of the same layout) into a mapping.

    Raises
    ------
    DatasetError
        Missing or unreadable file, malformed YAML (with its line), or a top
        level that is not a mapping; messages say ``dataset.yaml``.
    """
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise DatasetError(f"dataset.yaml: file is missing ({path})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"dataset.yaml: cannot be read ({exc})") from None
    try:
        # safe_load's loader, libyaml's C build of it when pyyaml has one (ten times faster)
        doc = yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise DatasetError(f"dataset.yaml{where}: malformed YAML ({problem})") from None
    if not isinstance(doc, dict):
        raise DatasetError("dataset.yaml: top level must be a mapping of keys")
    return doc


# ----------------------------------------------------------------------------
# Dataset loading
# ----------------------------------------------------------------------------


def _frames(folder: Path) -> tuple[np.ndarray, np.ndarray, list[str], _Table]:
    """``frames.csv``: increasing t, unique non-negative frame numbers."""
    table = read_csv_table(folder / "frames.csv", FRAMES)
    if not table.lines:
        raise DatasetError("frames.csv: no frames (at least one image epoch is required)")
    t = table.floats("t")
    ids = table.ints("frame", minimum=0)
    _increasing(table, t)
    _check_time_units(table, t, "camera stream", fastest=1e3)
    first: dict[int, int] = {}
    for k, fid in enumerate(ids.tolist()):
        if fid in first:
            raise table.error(k, f"duplicate frame {fid} (first at line {table.lines[first[fid]]})")
        first[fid] = k
    return t, ids, list(table.columns["t"]), table


def _check_in_image(table: _Table, uv: np.ndarray, camera: Camera, pixel: float) -> None:
    """Refuse detections outside the image by more than the pixel bound.

    The image spans ``[-0.5, width - 0.5] x [-0.5, height - 0.5]`` (pixel
    centres at integers): a landmark seen in the image projects inside it,
    so its detection is within ``pixel`` of that rectangle.
    """
    u_hi, v_hi = camera.width - 0.5 + pixel, camera.height - 0.5 + pixel
    lo = -0.5 - pixel
    bad = np.flatnonzero((uv[:, 0] < lo) | (uv[:, 0] > u_hi) | (uv[:, 1] < lo) | (uv[:, 1] > v_hi))
    if bad.size:
        k = int(bad[0])
        c = table.columns
        raise table.error(
            k,
            f"detection ({c['u'][k]}, {c['v'][k]}) is outside the {camera.width}x{camera.height} "
            f"image by more than bounds.pixel ({pixel:g} px): u must be in [{lo:g}, {u_hi:g}] "
            f"and v in [{lo:g}, {v_hi:g}]; check camera.width/height and that u, v are pixels",
        )


def _detections(
    folder: Path,
    frame_ids: np.ndarray,
    landmark_ids: np.ndarray,
    camera: Camera,
    pixel: float,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``detections.csv`` grouped per frame index, file order kept."""
    table = read_csv_table(folder / "detections.csv", DETECTIONS)
    fr = table.ints("frame", minimum=0)
    lid = table.ints("landmark_id")
    uv = np.column_stack([table.floats("u"), table.floats("v")]) if table.lines else None
    if uv is not None:
        _check_in_image(table, uv, camera, pixel)
    index = {int(f): i for i, f in enumerate(frame_ids)}
    known = set(landmark_ids.tolist())
    rows: list[list[int]] = [[] for _ in frame_ids]
    for k in range(len(table.lines)):
        if int(fr[k]) not in index:
            raise table.error(k, f"frame {fr[k]} is not in frames.csv")
        if int(lid[k]) not in known:
            raise table.error(
                k, f"unknown landmark id {lid[k]} (not in dataset.yaml landmarks or marker corners)"
            )
        rows[index[int(fr[k])]].append(k)
    out = []
    for ks in rows:
        sel = np.array(ks, np.int64)
        out.append((lid[sel], uv[sel] if uv is not None else np.zeros((0, 2))))
    return out


def _check_sensor_cover(
    frames: _Table, frame_t: np.ndarray, name: str, data: np.ndarray, table: _Table
) -> None:
    """Every frame needs a row at its time or at most 0.05 s before (spec rule)."""
    for k, t in enumerate(frame_t):
        if latest_row(data[:, 0], float(t)) is not None:
            continue
        j = int(np.searchsorted(data[:, 0], t, side="right")) - 1
        latest = "there is no earlier row"
        if j >= 0:
            latest = (
                f"latest earlier row is t={table.columns['t'][j]} ({name} line {table.lines[j]})"
            )
        raise frames.error(
            k, f"frame at t={frames.columns['t'][k]} has no {name} row within 0.05 s: {latest}"
        )


def _check_velocity_cover(frames: _Table, frame_t: np.ndarray, vel: np.ndarray, table: _Table):
    """The first velocity row must be at or before the first frame time."""
    if len(vel) == 0:
        raise DatasetError("velocity.csv: no rows (velocity must cover every frame time)")
    if vel[0, 0] > frame_t[0]:
        raise table.error(
            0,
            f"first velocity row t={table.columns['t'][0]} is after the first frame time "
            f"t={frames.columns['t'][0]} (frames.csv line {frames.lines[0]}): "
            "velocity must cover every frame time",
        )


def _format_check(doc: dict) -> None:
    fmt = _get(doc, "format", "")
    if fmt != FORMAT:
        raise _yaml_error("format", f"is {fmt!r}, expected {FORMAT!r}")


def load_dataset(path: str | os.PathLike, *, require_detections: bool = True) -> Dataset:
    """Read and validate a dataset folder.

    Parameters
    ----------
    path : path-like
        The dataset folder.
    require_detections : bool
        ``False`` accepts a folder without ``detections.csv`` (a dataset with
        images whose detections ``ivpose track`` has yet to write); every
        frame then has no detection. A ``detections.csv`` that is there is
        always validated.

    Returns
    -------
    Dataset

    Raises
    ------
    DatasetError
        On any departure from the format; the message names the file, the
        line (or the YAML key) and the problem.
    """
    folder = Path(path)
    if not folder.is_dir():
        raise DatasetError(f"{folder}: dataset folder not found")
    doc = read_yaml(folder / "dataset.yaml")
    _format_check(doc)
    name = str(doc.get("name") if doc.get("name") is not None else folder.name)
    camera = parse_camera(_get(doc, "camera", ""))
    landmark_ids, landmarks = parse_landmarks(_get(doc, "landmarks", ""))
    bounds = parse_bounds(_get(doc, "bounds", ""))
    markers = None
    if doc.get("markers") is not None:  # compatible extension: corners become landmarks
        markers = _parse_markers(doc["markers"], bounds, landmark_ids)
        landmark_ids = np.concatenate([landmark_ids, markers.corner_ids()])
        landmarks = np.concatenate([landmarks, markers.corner_points()])
    frame_t, frame_ids, frame_text, frames = _frames(folder)
    if (folder / "detections.csv").exists():
        detections = _detections(folder, frame_ids, landmark_ids, camera, bounds.pixel)
    elif require_detections:
        raise DatasetError(
            f"detections.csv: file is missing ({folder / 'detections.csv'}); "
            "for a dataset with images, 'ivpose track' writes it"
        )
    else:
        detections = [(np.zeros(0, np.int64), np.zeros((0, 2))) for _ in frame_ids]
    attitude, att_table = _time_series(folder, "attitude.csv", ATTITUDE)
    _check_attitude_units(att_table, attitude, bounds.attitude)
    altitude, alt_table = _time_series(folder, "altitude.csv", ALTITUDE)
    velocity, vel_table = _time_series(folder, "velocity.csv", VELOCITY)
    _check_sensor_cover(frames, frame_t, "attitude.csv", attitude, att_table)
    _check_sensor_cover(frames, frame_t, "altitude.csv", altitude, alt_table)
    _check_velocity_cover(frames, frame_t, velocity, vel_table)
    groundtruth = None
    if (folder / "groundtruth.csv").exists():
        groundtruth, _ = _time_series(folder, "groundtruth.csv", GROUNDTRUTH, fastest=None)
    extras = {k: v for k, v in doc.items() if k not in _KNOWN_KEYS}
    return Dataset(
        name=name,
        camera=camera,
        landmark_ids=landmark_ids,
        landmarks=landmarks,
        bounds=bounds,
        frame_t=frame_t,
        frame_ids=frame_ids,
        detections=detections,
        attitude=attitude,
        altitude=altitude,
        velocity=velocity,
        groundtruth=groundtruth,
        extras=extras,
        frame_t_text=frame_text,
        markers=markers,
    )


# ----------------------------------------------------------------------------
# Writing
# ----------------------------------------------------------------------------


def fmt_float(x: float) -> str:
    """Shortest text that reads back as the same float (``inf``, ``-inf`` kept)."""
    return repr(float(x))


def json_ready(obj: Any) -> Any:
    """Plain Python for ``json.dumps(..., allow_nan=False)``: numpy converted, NaN/inf as None."""
    obj = to_builtin(obj)
    if isinstance(obj, dict):
        return {k: json_ready(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [json_ready(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def to_builtin(obj: Any) -> Any:
    """Recursively convert numpy scalars/arrays (and tuples) to plain Python."""
    if isinstance(obj, dict):
        return {str(k): to_builtin(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_builtin(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_builtin(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def csv_text(header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buf.getvalue()


def _series_text(header: Sequence[str], data: np.ndarray) -> str:
    """Numeric table as CSV (plain floats never need quoting); ``repr`` round-trips."""
    body = (",".join(map(repr, row)) for row in np.asarray(data, float).tolist())
    return "\n".join([",".join(header), *body]) + "\n"


def _point_landmarks(ds: Dataset) -> tuple[np.ndarray, np.ndarray]:
    """The landmarks written to ``landmarks:`` (marker corners are derived on reading)."""
    ids = np.asarray(ds.landmark_ids, np.int64)
    points = np.asarray(ds.landmarks, float).reshape(-1, 3)
    if ds.markers is None:
        return ids, points
    pairs = zip(ds.markers.corner_ids().tolist(), ds.markers.corner_points(), strict=True)
    corners = dict(pairs)
    keep = np.array([int(i) not in corners for i in ids], bool)
    for i, p in zip(ids[~keep].tolist(), points[~keep], strict=True):
        if not np.array_equal(p, corners[i]):
            raise DatasetError(
                f"dataset.yaml: landmark {i} is a corner of marker {i // CORNER_ID_FACTOR} but "
                "its position differs from the one the markers section gives"
            )
    return ids[keep], points[keep]


def _markers_doc(markers: MarkerSet) -> dict:
    """The ``markers:`` section (floats as they were read: ``repr`` round trip)."""
    return {
        "dictionary": markers.dictionary,
        "side": float(markers.side),
        "geometry_bound": float(markers.geometry_bound),
        "items": [
            {
                "id": int(m.id),
                "centre": np.asarray(m.centre, float).tolist(),
                "normal": np.asarray(m.normal, float).tolist(),
                "up": np.asarray(m.up, float).tolist(),
            }
            for m in markers.markers
        ],
    }


def _yaml_text(ds: Dataset) -> str:
    cam = ds.camera
    point_ids, points = _point_landmarks(ds)
    doc = {
        "format": FORMAT,
        "name": ds.name,
        "camera": {
            "width": int(cam.width),
            "height": int(cam.height),
            "fx": float(cam.fx),
            "fy": float(cam.fy),
            "cx": float(cam.cx),
            "cy": float(cam.cy),
            "distortion": cam.distortion.tolist(),
            "T_robot_camera": {"rotation": cam.R_rc.tolist(), "translation": cam.t_rc.tolist()},
        },
        "landmarks": [
            {"id": int(i), "x": float(p[0]), "y": float(p[1]), "z": float(p[2])}
            for i, p in zip(point_ids, points, strict=True)
        ],
        "bounds": {f.name: float(getattr(ds.bounds, f.name)) for f in fields(Bounds)},
    }
    if ds.markers is not None:
        doc["markers"] = _markers_doc(ds.markers)
    clash = set(ds.extras) & set(_KNOWN_KEYS)
    if clash:
        raise DatasetError(f"dataset.yaml: extras may not redefine spec keys {sorted(clash)}")
    doc.update(to_builtin(ds.extras))
    try:
        return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100)
    except yaml.YAMLError as exc:
        raise DatasetError(f"dataset.yaml: extras cannot be written as YAML ({exc})") from None


def _dataset_texts(ds: Dataset, detections: bool = True) -> dict[str, str]:
    """Every file of the dataset folder, as text (``detections.csv`` only if ``detections``)."""
    frame_rows = [[ds.frame_text(i), str(int(f))] for i, f in enumerate(ds.frame_ids)]
    det_rows = []
    for fid, (lids, uv) in zip(ds.frame_ids, ds.detections, strict=True):
        for lid, (u, v) in zip(lids, np.asarray(uv, float).reshape(-1, 2), strict=True):
            det_rows.append([str(int(fid)), str(int(lid)), fmt_float(u), fmt_float(v)])
    texts = {
        "dataset.yaml": _yaml_text(ds),
        "frames.csv": csv_text(FRAMES, frame_rows),
        "detections.csv": csv_text(DETECTIONS, det_rows),
        "attitude.csv": _series_text(ATTITUDE, ds.attitude),
        "altitude.csv": _series_text(ALTITUDE, ds.altitude),
        "velocity.csv": _series_text(VELOCITY, ds.velocity),
    }
    if ds.groundtruth is not None:
        texts["groundtruth.csv"] = _series_text(GROUNDTRUTH, ds.groundtruth)
    if not detections:
        del texts["detections.csv"]
    return texts


def write_folder(
    dest: str | os.PathLike,
    texts: dict[str, str],
    managed: Sequence[str],
    validate: Callable[[Path], object] | None = None,
) -> None:
    """Write ``texts`` (file name -> content) as folder ``dest``, all or nothing.

    The files go to a temporary sibling folder first, ``validate(tmp)`` may
    check them, then they are moved into place. Files of ``managed`` that are
    not in ``texts`` are removed from an existing ``dest`` (stale outputs);
    other files in ``dest`` are left alone. On any error nothing is changed.
    """
    dest = Path(dest)
    if dest.exists() and not dest.is_dir():
        raise DatasetError(f"{dest}: exists and is not a folder")
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.parent / f".{dest.name}.{uuid.uuid4().hex[:12]}.tmp"
    tmp.mkdir()  # honours the umask, unlike tempfile.mkdtemp
    try:
        for name, text in texts.items():
            (tmp / name).write_text(text, encoding="utf-8")
        if validate is not None:
            validate(tmp)
        if not dest.exists():
            os.rename(tmp, dest)
            return
        for name in texts:
            os.replace(tmp / name, dest / name)
        for name in set(managed) - set(texts):
            (dest / name).unlink(missing_ok=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_dataset(ds: Dataset, path: str | os.PathLike, *, detections: bool = True) -> None:
    """Write ``ds`` as a dataset folder (validated by reading it back).

    Parameters
    ----------
    ds : Dataset
    path : path-like
    detections : bool
        ``False`` writes no ``detections.csv`` (and removes a stale one): a
        dataset whose detections are still to be tracked from its images.

    Raises
    ------
    DatasetError
        If the dataset does not satisfy the format; nothing is written then.
    """

    def validate(folder: Path) -> Dataset:
        return load_dataset(folder, require_detections=detections)

    write_folder(path, _dataset_texts(ds, detections), DATASET_FILES, validate=validate)


def write_detections(ds: Dataset, folder: str | os.PathLike) -> Path:
    """Write ``ds.detections`` as ``folder/detections.csv`` atomically (temp file + rename)."""
    folder = Path(folder)
    rows = []
    for fid, (lids, uv) in zip(ds.frame_ids, ds.detections, strict=True):
        for lid, (u, v) in zip(lids, np.asarray(uv, float).reshape(-1, 2), strict=True):
            rows.append([str(int(fid)), str(int(lid)), fmt_float(u), fmt_float(v)])
    dest = folder / "detections.csv"
    tmp = folder / f".detections.{uuid.uuid4().hex[:12]}.tmp"
    try:
        tmp.write_text(csv_text(DETECTIONS, rows), encoding="utf-8")
        os.replace(tmp, dest)
    finally:
        tmp.unlink(missing_ok=True)
    return dest
