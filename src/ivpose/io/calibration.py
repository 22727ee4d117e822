"""Camera calibration files -> the spec's ``camera:`` block.

:func:`read_calibration` reads the three layouts a drone user is likely to
have, and refuses the others with a message naming the file, the key and
the problem:

* **OpenCV FileStorage** YAML or XML, as OpenCV's calibration sample writes
  it (``image_width``, ``image_height``, ``camera_matrix``,
  ``distortion_coefficients``, ``fisheye_model``). Read with
  ``cv2.FileStorage``: its YAML (``%YAML:1.0`` header, ``!!opencv-matrix``
  tags) is not plain YAML, which ``yaml.safe_load`` refuses.
* **ROS camera_info YAML**, as ``camera_calibration`` writes it
  (``image_width``, ``image_height``, ``camera_matrix: {rows, cols, data}``,
  ``distortion_model: plumb_bob``, ``distortion_coefficients``). Plain YAML.
* **Kalibr camchain YAML** (``cam0: {camera_model: pinhole, intrinsics: [fu,
  fv, pu, pv], distortion_model: radtan, distortion_coeffs: [k1, k2, r1,
  r2], resolution: [w, h]}``). Plain YAML.

The spec's camera is the OpenCV pinhole with Brown-Conrady distortion
``(k1, k2, p1, p2, k3)`` and no skew: ROS ``plumb_bob``, Kalibr ``radtan``
(``k3 = 0``) and OpenCV's 4- or 5-coefficient model are that model. Other
models (fisheye / equidistant, rational polynomial, thin prism, omni,
double sphere, ...) are refused by name rather than approximated.

Calibration files do not say how the camera is mounted on the robot, so the
block written by :func:`camera_yaml` leaves ``T_robot_camera`` to the user
(a commented template). :func:`import_camera` is ``ivpose import camera``.
"""

from __future__ import annotations

import os
import re
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from ivpose.io.dataset import DatasetError
from ivpose.io.output import check_output_file

#: Distortion models of the spec (Brown-Conrady k1, k2, p1, p2, k3), by layout.
ROS_MODELS = ("plumb_bob",)
KALIBR_MODELS = ("radtan", "none")


class CalibrationError(DatasetError):
    """Calibration file refused; the message names the file, the key and the problem."""


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics and Brown-Conrady distortion of one camera.

    Attributes
    ----------
    width, height : int
        Image size (pixels).
    fx, fy, cx, cy : float
        Focal lengths and principal point (pixels).
    distortion : tuple of float
        ``(k1, k2, p1, p2, k3)``.
    source : str
        Where they come from (file and layout), for messages and comments; not
        compared by ``==``.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float, float]
    source: str = field(default="", compare=False)

    def camera_block(self) -> dict[str, Any]:
        """The intrinsic keys of the spec's ``camera:`` block."""
        return {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "distortion": list(self.distortion),
        }


def intrinsics_from_matrix(
    width: Any,
    height: Any,
    K: Any,
    D: Any,
    where: str,
    source: str = "",
    keys: tuple[str, str, str, str] = ("image_width", "image_height", "K", "D"),
) -> Intrinsics:
    """Check a camera matrix and distortion vector and make :class:`Intrinsics`.

    Parameters
    ----------
    width, height : number
        Image size; positive integers.
    K : array-like
        ``(3, 3)`` (or 9 values, row-major) camera matrix ``[[fx, 0, cx], [0,
        fy, cy], [0, 0, 1]]``: no skew (the spec's model has none).
    D : array-like
        ``(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4[, tx, ty]]]])``: 4, 5, 8,
        12 or 14 values (OpenCV's layouts); beyond ``k3`` they must be zero.
    where : str
        Prefix of error messages (file, or topic and message index).
    source : str
        Copied to :attr:`Intrinsics.source`.
    keys : tuple of str
        Names of the four inputs in error messages.
    """
    kw, kh, kk, kd = keys

    def fail(key: str, problem: str) -> CalibrationError:
        return CalibrationError(f"{where} key '{key}': {problem}")

    size = []
    for key, value in ((kw, width), (kh, height)):
        if value is None:
            raise fail(key, "is missing")
        if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
            raise fail(key, f"{value!r} is not an integer")
        if not float(value).is_integer() or value <= 0:
            raise fail(key, f"{value!r} is not a positive integer")
        size.append(int(value))
    try:
        k = np.asarray(K, dtype=float)
        d = np.asarray(D, dtype=float).ravel()
    except (TypeError, ValueError):
        raise fail(kk, "is not a matrix of numbers") from None
    if k.size != 9:
        raise fail(kk, f"has {k.size} values, expected a 3x3 matrix")
    k = k.reshape(3, 3)
    if not (np.all(np.isfinite(k)) and np.all(np.isfinite(d))):
        raise fail(kk if not np.all(np.isfinite(k)) else kd, "contains NaN or infinite values")
    fx, fy, cx, cy, skew = (float(k[i, j]) for i, j in ((0, 0), (1, 1), (0, 2), (1, 2), (0, 1)))
    if fx <= 0 or fy <= 0:
        raise fail(kk, f"fx={fx!r}, fy={fy!r}: focal lengths must be positive")
    if skew != 0.0:
        raise fail(kk, f"skew {skew!r} is not zero (the spec's camera model has no skew)")
    if k[1, 0] != 0.0 or not np.array_equal(k[2], [0.0, 0.0, 1.0]):
        raise fail(kk, f"{k.tolist()} is not of the form [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]")
    if d.size not in (0, 4, 5, 8, 12, 14):
        raise fail(kd, f"has {d.size} coefficients, expected 4, 5, 8, 12 or 14 (OpenCV's layouts)")
    if d.size > 5 and np.any(d[5:] != 0.0):
        terms = "k4..k6 (rational model)" if np.any(d[5:8] != 0.0) else "s1..s4 / tau (prism, tilt)"
        raise fail(kd, f"non-zero {terms}: only (k1, k2, p1, p2, k3) are in the spec's model")
    dist = np.zeros(5)
    dist[: min(d.size, 5)] = d[:5]
    return Intrinsics(size[0], size[1], fx, fy, cx, cy, tuple(dist.tolist()), source)


# ----------------------------------------------------------------------------
# The three layouts
# ----------------------------------------------------------------------------


def _is_filestorage(path: Path, text: str) -> bool:
    """OpenCV's own YAML dialect or XML (not plain YAML)."""
    head = text.lstrip()[:200]
    return (
        path.suffix.lower() == ".xml"
        or head.startswith(("<?xml", "<opencv_storage"))
        or head.startswith("%YAML:")  # OpenCV's header; a YAML 1.1 parser refuses it
        or "!!opencv-matrix" in text
    )


def _filestorage_error(name: str, exc: Exception) -> CalibrationError:
    """``cv2.error`` text ``... in function 'file(3): problem'`` -> file, line, problem.

    The Python binding may raise a ``SystemError`` whose cause is the ``cv2.error``.
    """
    msg = str(exc.__cause__ or exc)
    hit = re.search(r"\((\d+)\): ([^'\n]*)", msg)
    if hit:
        return CalibrationError(f"{name} line {hit.group(1)}: malformed ({hit.group(2).strip()})")
    return CalibrationError(f"{name}: OpenCV FileStorage cannot read it ({msg.strip()[:200]})")


def _read_filestorage(path: Path) -> Intrinsics:
    """OpenCV calibration sample output (YAML or XML) via ``cv2.FileStorage``."""
    name = path.name
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)  # our message suffices
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:
        raise _filestorage_error(name, exc) from None
    finally:
        cv2.utils.logging.setLogLevel(level)
    try:
        if not fs.isOpened():
            raise CalibrationError(f"{name}: OpenCV FileStorage cannot open it")
        node = fs.getNode("fisheye_model")
        if not node.empty() and node.isInt() and int(node.real()) != 0:
            raise CalibrationError(
                f"{name} key 'fisheye_model': {int(node.real())}: the fisheye (equidistant) "
                "model is not supported (the spec's camera is the pinhole with "
                "(k1, k2, p1, p2, k3) distortion)"
            )
        values: dict[str, Any] = {}
        for key in ("image_width", "image_height"):
            node = fs.getNode(key)
            if node.empty() or not node.isInt():
                raise CalibrationError(f"{name} key '{key}': is missing or not an integer")
            values[key] = int(node.real())
        for key in ("camera_matrix", "distortion_coefficients"):
            node = fs.getNode(key)
            mat = None if node.empty() else node.mat()
            if mat is None:
                raise CalibrationError(f"{name} key '{key}': is missing or not an opencv-matrix")
            values[key] = mat
    finally:
        fs.release()
    return intrinsics_from_matrix(
        values["image_width"], values["image_height"], values["camera_matrix"],
        values["distortion_coefficients"], name, f"{name} (OpenCV FileStorage)",
        ("image_width", "image_height", "camera_matrix", "distortion_coefficients"),
    )  # fmt: skip


def _matrix_data(doc: dict, key: str, name: str) -> np.ndarray:
    """A ROS-style ``{rows, cols, data}`` matrix."""
    node = doc.get(key)
    if not isinstance(node, dict) or "data" not in node:
        raise CalibrationError(f"{name} key '{key}': is missing or not {{rows, cols, data}}")
    try:
        data = np.asarray(node["data"], dtype=float).ravel()
    except (TypeError, ValueError):
        raise CalibrationError(f"{name} key '{key}.data': is not a list of numbers") from None
    rows, cols = node.get("rows"), node.get("cols")
    if isinstance(rows, int) and isinstance(cols, int) and rows * cols != data.size:
        raise CalibrationError(f"{name} key '{key}': {data.size} values for a {rows}x{cols} matrix")
    return data


def _read_ros(doc: dict, name: str) -> Intrinsics:
    """``camera_calibration``'s camera_info YAML."""
    model = doc.get("distortion_model")
    if model not in ROS_MODELS:
        raise CalibrationError(
            f"{name} key 'distortion_model': {model!r} is not supported (only plumb_bob, the "
            "spec's (k1, k2, p1, p2, k3) model)"
        )
    D = _matrix_data(doc, "distortion_coefficients", name)
    if D.size != 5:
        raise CalibrationError(
            f"{name} key 'distortion_coefficients': plumb_bob has 5 coefficients, got {D.size}"
        )
    K = _matrix_data(doc, "camera_matrix", name)
    return intrinsics_from_matrix(
        doc.get("image_width"), doc.get("image_height"), K, D, name,
        f"{name} (ROS camera_info)",
        ("image_width", "image_height", "camera_matrix", "distortion_coefficients"),
    )  # fmt: skip


def _kalibr_cameras(doc: dict) -> list[str]:
    return [k for k, v in doc.items() if re.fullmatch(r"cam\d+", str(k)) and isinstance(v, dict)]


def _read_kalibr(doc: dict, name: str, camera: str | None) -> Intrinsics:
    """A Kalibr camchain: one camera ``camN`` (pinhole, radtan)."""
    cams = _kalibr_cameras(doc)
    if camera is None:
        if len(cams) != 1:
            raise CalibrationError(
                f"{name}: {len(cams)} cameras ({', '.join(cams)}); choose one (--camera)"
            )
        camera = cams[0]
    if camera not in cams:
        raise CalibrationError(f"{name}: no camera {camera!r} (cameras: {', '.join(cams)})")
    cam = doc[camera]
    model = cam.get("camera_model")
    if model != "pinhole":
        raise CalibrationError(
            f"{name} key '{camera}.camera_model': {model!r} is not supported (only pinhole)"
        )
    dmodel = cam.get("distortion_model")
    if dmodel not in KALIBR_MODELS:
        raise CalibrationError(
            f"{name} key '{camera}.distortion_model': {dmodel!r} is not supported (only radtan, "
            "the spec's (k1, k2, p1, p2) model, or none)"
        )
    where = f"{name} key '{camera}"

    def numbers(key: str, n: int) -> np.ndarray:
        value = cam.get(key, [] if key == "distortion_coeffs" and dmodel == "none" else None)
        try:
            arr = np.asarray(value, dtype=float).ravel()
        except (TypeError, ValueError):
            arr = None
        if arr is None or value is None or arr.size != n:
            raise CalibrationError(f"{where}.{key}': expected {n} numbers, got {value!r}")
        return arr

    fu, fv, pu, pv = numbers("intrinsics", 4)
    coeffs = numbers("distortion_coeffs", 0 if dmodel == "none" else 4)
    w, h = numbers("resolution", 2)
    K = [[fu, 0.0, pu], [0.0, fv, pv], [0.0, 0.0, 1.0]]
    return intrinsics_from_matrix(
        w, h, K, coeffs, name, f"{name} (Kalibr {camera})",
        (f"{camera}.resolution", f"{camera}.resolution", f"{camera}.intrinsics",
         f"{camera}.distortion_coeffs"),
    )  # fmt: skip


def read_calibration(path: str | os.PathLike, camera: str | None = None) -> Intrinsics:
    """Read a calibration file: OpenCV FileStorage (YAML/XML), ROS camera_info or Kalibr.

    Parameters
    ----------
    path : path-like
        The calibration file.
    camera : str, optional
        Kalibr camchains: which camera (``cam0``, ...); default the only one.

    Raises
    ------
    CalibrationError
        Unknown layout, unsupported model (named), missing or bad key.
    """
    path = Path(path)
    name = path.name
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise CalibrationError(f"{name}: file is missing ({path})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{name}: cannot be read ({exc})") from None
    if _is_filestorage(path, text):
        return _read_filestorage(path)
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise CalibrationError(f"{name}{where}: malformed YAML ({problem})") from None
    if isinstance(doc, dict) and _kalibr_cameras(doc):
        return _read_kalibr(doc, name, camera)
    if isinstance(doc, dict) and "camera_matrix" in doc and "distortion_model" in doc:
        return _read_ros(doc, name)
    raise CalibrationError(
        f"{name}: not a calibration file ivpose reads: expected an OpenCV FileStorage file "
        "(camera_matrix, distortion_coefficients), a ROS camera_info YAML (camera_matrix, "
        "distortion_model) or a Kalibr camchain (cam0: intrinsics, distortion_coeffs)"
    )


#: Commented template of the mounting, which no calibration file gives.
_MOUNT_TEMPLATE = """\
  # T_robot_camera is required and is not in calibration files: the camera's
  # mounting on the robot, p_r = R_rc p_c + t_rc (docs/dataset-format.md).
  # For example a forward-looking camera at the robot origin:
  # T_robot_camera:
  #   rotation: [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
  #   translation: [0.0, 0.0, 0.0]
"""


def camera_yaml(intr: Intrinsics) -> str:
    """The spec's ``camera:`` block as YAML text (``T_robot_camera`` left to the user)."""
    body = yaml.safe_dump(
        {"camera": intr.camera_block()}, sort_keys=False, default_flow_style=None, width=100
    )
    head = f"# camera intrinsics from {intr.source}\n" if intr.source else ""
    return head + body + _MOUNT_TEMPLATE


def import_camera(
    path: str | os.PathLike,
    out: str | os.PathLike | None = None,
    camera: str | None = None,
    *,
    force: bool = False,
) -> str:
    """``ivpose import camera``: a calibration file -> the ``camera:`` block text.

    Parameters
    ----------
    path : path-like
        OpenCV FileStorage YAML/XML, ROS camera_info YAML or Kalibr camchain.
    out : path-like, optional
        Also write the block to this file (atomically: a temporary file
        renamed into place); checked before the calibration is read.
    camera : str, optional
        Kalibr camchains: which camera (``cam0``, ...).
    force : bool
        Overwrite an existing ``out``.

    Returns
    -------
    str
        The block, as :func:`camera_yaml` gives it.

    Raises
    ------
    CalibrationError
        Bad calibration file (nothing written).
    OutputError
        ``out`` may not be written (an existing file without ``force``, a folder).
    """
    if out is not None:
        check_output_file(out, force=force, option="--out")
    text = camera_yaml(read_calibration(path, camera))
    if out is not None:
        dest = Path(out)
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp = dest.parent / f".{dest.name}.{uuid.uuid4().hex[:12]}.tmp"
        try:
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, dest)
        finally:
            tmp.unlink(missing_ok=True)
    return text
