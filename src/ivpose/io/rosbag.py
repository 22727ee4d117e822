"""ROS bags -> spec dataset folders (``ivpose import rosbag BAG --base BASE.yaml --out DIR``).

Reads ROS 1 ``.bag`` files and ROS 2 bag folders (sqlite3 or mcap) with
:class:`rosbags.highlevel.AnyReader` (no ROS installation needed; message
types come from the definitions stored in the bag, or the ROS 2 Humble
typestore for old bags that have none) and writes a dataset folder of the
spec (``docs/import.md``) with ``images/`` and ``images/index.csv`` as
``ivpose simulate --images`` writes them, and no ``detections.csv``
(``ivpose track`` writes it).

Topics, one per role (``TOPIC_TYPES``); each defaults to the one topic of
an accepted type when there is exactly one:

* ``image``: ``sensor_msgs/Image`` (mono8, bgr8, rgb8) or
  ``sensor_msgs/CompressedImage``, written as 8-bit grey PNG;
* ``camera_info``: ``sensor_msgs/CameraInfo`` (plumb_bob), optional: the
  camera intrinsics and distortion (else from ``BASE.yaml``);
* ``imu``: ``sensor_msgs/Imu`` orientation -> ``attitude.csv`` (Z-Y-X roll, pitch);
* ``altitude``: ``geometry_msgs/PointStamped`` (z) or ``sensor_msgs/Range``
  -> ``altitude.csv``;
* ``velocity``: ``geometry_msgs/TwistStamped`` -> ``velocity.csv`` (body frame);
* ``groundtruth``: ``geometry_msgs/PoseStamped``, optional -> ``groundtruth.csv``.

Frames are REP 103's (world ENU z up, body FLU), which are the spec's; data
whose frame ids say NED or FRD are refused (:func:`is_ned_frame`). Times are
header stamps, in seconds since the earliest imported stamp (``origin_ns``
in the ``import:`` block of ``dataset.yaml``). Sensor rows are the real
messages at their real times: none is invented at a frame time; a frame
without an attitude or altitude row at most 0.05 s before it is refused (or
dropped on request), as the spec's reader rule requires.

The bag is streamed: images are decoded and written as they come, sensor
messages are kept as packed numbers; everything goes to a temporary folder
that is moved to ``DIR`` only when the whole dataset is valid.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import shutil
import time
import uuid
from array import array
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from ivpose.io.calibration import CalibrationError, Intrinsics, intrinsics_from_matrix
from ivpose.io.dataset import (
    DATASET_FILES,
    FORMAT,
    DatasetError,
    parse_bounds,
    parse_camera,
    parse_landmarks,
    read_yaml,
    write_dataset,
)
from ivpose.io.images import image_name, write_index
from ivpose.io.output import DATASET_FOLDER, check_output_folder
from ivpose.model.angles import wrap_angle
from ivpose.model.bounds import Bounds
from ivpose.model.camera import Camera
from ivpose.model.flight import Dataset
from ivpose.model.measurements import SENSOR_MAX_AGE

#: Accepted message types per role (rosbags names ROS 1 types the ROS 2 way).
TOPIC_TYPES: dict[str, tuple[str, ...]] = {
    "image": ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"),
    "camera_info": ("sensor_msgs/msg/CameraInfo",),
    "imu": ("sensor_msgs/msg/Imu",),
    "altitude": ("geometry_msgs/msg/PointStamped", "sensor_msgs/msg/Range"),
    "velocity": ("geometry_msgs/msg/TwistStamped",),
    "groundtruth": ("geometry_msgs/msg/PoseStamped",),
}
#: Roles the dataset cannot do without.
REQUIRED = ("image", "imu", "altitude", "velocity")
#: Command-line option of each role (for messages).
OPTION = {role: f"--{role.replace('_', '-')}-topic" for role in TOPIC_TYPES}
#: Value of a topic option that leaves an optional role out.
NONE = "none"
#: ``sensor_msgs/Image`` encodings read, with their channel count.
ENCODINGS = {"mono8": 1, "bgr8": 3, "rgb8": 3}
#: Tokens of a frame id that mean a NED world or an FRD body frame.
NED_TOKENS = ("ned", "frd")
#: Values of the ``frame_convention`` key of BASE.yaml.
REP103 = ("rep103", "enu", "flu")
#: Stamps at or after this (ns; 2001-09-09) are absolute (Unix) time, earlier ones relative.
ABSOLUTE_NS = 10**18
#: Added to the attitude bound: the quaternion -> Z-Y-X angle conversion is exact to a few
#: ulps (~1e-15 rad) away from gimbal lock; this covers it with a wide margin.
ATTITUDE_SLACK = 1e-12
_MAX_AGE_NS = round(SENSOR_MAX_AGE * 1e9)


class BagImportError(DatasetError):
    """Bag or BASE.yaml refused; the message names the topic and message index, or the key."""


def is_ned_frame(frame_id: str) -> bool:
    """Whether a frame id says NED (world) or FRD (body): a token ``ned`` or ``frd``.

    Tokens are the runs of letters and digits, so ``odom_ned``, ``map/NED``
    and ``base_link_frd`` are NED-style and ``planned_path`` is not.
    """
    return any(tok in NED_TOKENS for tok in re.split(r"[^a-z0-9]+", frame_id.lower()))


def seconds_text(ns: int) -> str:
    """Exact decimal text of ``ns`` nanoseconds in seconds (``1500000000`` -> ``1.5``)."""
    s, r = divmod(int(ns), 10**9)
    return f"{s}.{f'{r:09d}'.rstrip('0') or '0'}"


# ----------------------------------------------------------------------------
# Topics
# ----------------------------------------------------------------------------


def select_topics(
    available: Mapping[str, str | None], requested: Mapping[str, str | None] | None = None
) -> dict[str, str | None]:
    """The topic of each role.

    Parameters
    ----------
    available : mapping
        Topic name -> message type (``None``: several types on one topic).
    requested : mapping, optional
        Role -> topic name, or ``"none"`` to leave an optional role out;
        a missing or ``None`` entry picks the one topic of an accepted type.

    Raises
    ------
    BagImportError
        A requested topic that is not in the bag or has another type, a
        required role without a topic, or several candidates for a role.
    """
    requested = dict(requested or {})
    unknown = set(requested) - set(TOPIC_TYPES)
    if unknown:
        raise BagImportError(f"unknown topic role(s) {sorted(unknown)}")
    chosen: dict[str, str | None] = {}
    for role, types in TOPIC_TYPES.items():
        want = requested.get(role)
        accepted = " or ".join(types)
        if want == NONE:
            if role in REQUIRED:
                raise BagImportError(f"{OPTION[role]} {NONE}: the {role} topic is required")
            chosen[role] = None
            continue
        if want is not None:
            if want not in available:
                raise BagImportError(
                    f"{OPTION[role]} {want}: no such topic in the bag "
                    f"(topics: {', '.join(sorted(available)) or 'none'})"
                )
            if available[want] not in types:
                raise BagImportError(
                    f"topic {want} is {available[want] or 'of several message types'}, "
                    f"expected {accepted} ({OPTION[role]})"
                )
            chosen[role] = want
            continue
        candidates = sorted(t for t, typ in available.items() if typ in types)
        if len(candidates) > 1:
            raise BagImportError(
                f"{len(candidates)} topics of type {accepted}: {', '.join(candidates)}; "
                f"choose one with {OPTION[role]}"
            )
        if not candidates and role in REQUIRED:
            raise BagImportError(
                f"no topic of type {accepted} in the bag (the {role} topic is required; topics: "
                f"{', '.join(f'{t} ({typ})' for t, typ in sorted(available.items())) or 'none'})"
            )
        chosen[role] = candidates[0] if candidates else None
    return chosen  # the roles' types are disjoint: no topic serves two roles


# ----------------------------------------------------------------------------
# BASE.yaml
# ----------------------------------------------------------------------------


@dataclass
class Base:
    """BASE.yaml: the spec's ``dataset.yaml``, camera intrinsics optional."""

    name: str | None
    camera: dict
    landmark_ids: np.ndarray
    landmarks: np.ndarray
    bounds: Bounds
    extras: dict
    file: str = "BASE.yaml"


def _relabel(exc: DatasetError, name: str) -> BagImportError:
    """:mod:`ivpose.io.dataset`'s parsers say ``dataset.yaml``; here the file is BASE.yaml."""
    return BagImportError(str(exc).replace("dataset.yaml", name, 1))


def read_base(path: str | os.PathLike) -> Base:
    """Read BASE.yaml: landmarks, bounds, camera mounting (and intrinsics, optionally).

    Raises
    ------
    BagImportError
        Naming BASE.yaml's key and the problem; also for a ``frame_convention``
        other than REP 103 (``NED`` is refused, not converted).
    """
    path = Path(path)
    try:
        doc = read_yaml(path)
        if doc.get("format") is not None and doc["format"] != FORMAT:
            raise DatasetError(
                f"dataset.yaml key 'format': is {doc['format']!r}, expected {FORMAT!r}"
            )
        camera = doc.get("camera")
        if not isinstance(camera, dict) or camera.get("T_robot_camera") is None:
            raise DatasetError(
                "dataset.yaml key 'camera.T_robot_camera': is missing (the camera's mounting "
                "on the robot is not in the bag)"
            )
        ids, landmarks = parse_landmarks(doc.get("landmarks"))
        bounds = parse_bounds(doc.get("bounds"))
    except DatasetError as exc:
        raise _relabel(exc, path.name) from None
    convention = doc.get("frame_convention", "REP103")
    if str(convention).lower().replace(" ", "") not in REP103:
        raise BagImportError(
            f"{path.name} key 'frame_convention': {convention!r}: only REP 103 data (world ENU, "
            "z up; body FLU) can be imported; NED/FRD data are refused rather than converted"
        )
    known = ("format", "name", "camera", "landmarks", "bounds")
    extras = {k: v for k, v in doc.items() if k not in known}
    name = None if doc.get("name") is None else str(doc["name"])
    return Base(name, dict(camera), ids, landmarks, bounds, extras, path.name)


def merge_camera(
    base: Base, info: Intrinsics | None, image_size: tuple[int, int], where: str
) -> Camera:
    """The dataset camera: BASE.yaml's keys, the camera_info's intrinsics, the image size.

    A key given by both BASE.yaml and the camera_info must agree (relative
    1e-9); width and height must be the images'.
    """
    cam = dict(base.camera)
    if info is not None:
        for key, value in info.camera_block().items():
            if key in cam and cam[key] is not None:
                mine = np.asarray(cam[key], float)
                if mine.shape != np.shape(value) or not np.allclose(mine, value, 1e-9, 1e-12):
                    raise BagImportError(
                        f"{base.file} key 'camera.{key}': {cam[key]!r} differs from the "
                        f"camera_info ({value!r}); remove it from {base.file}, or pass "
                        f"--camera-info-topic {NONE} to use {base.file}'s intrinsics"
                    )
            cam[key] = value
    width, height = image_size
    for key, value in (("width", width), ("height", height)):
        cam.setdefault(key, value)
        if cam[key] != value:
            raise BagImportError(
                f"{base.file} key 'camera.{key}': {cam[key]!r}, but the images of {where} are "
                f"{width}x{height}"
            )
    missing = [k for k in ("fx", "fy", "cx", "cy") if cam.get(k) is None]
    if missing:
        raise BagImportError(
            f"{base.file} key 'camera.{missing[0]}': is missing and there is no camera_info topic "
            "(give the intrinsics in BASE.yaml, e.g. from 'ivpose import camera', or a "
            "--camera-info-topic)"
        )
    try:
        return parse_camera(cam)
    except DatasetError as exc:
        raise _relabel(exc, base.file) from None


# ----------------------------------------------------------------------------
# Messages
# ----------------------------------------------------------------------------


def stamp_ns(msg: Any) -> int:
    """Header stamp of a message in integer nanoseconds."""
    st = msg.header.stamp
    return int(st.sec) * 10**9 + int(st.nanosec)


def image_to_grey(msg: Any, msgtype: str, where: str) -> np.ndarray:
    """``sensor_msgs/Image`` (mono8, bgr8, rgb8) or ``CompressedImage`` -> grey uint8."""
    if msgtype.endswith("CompressedImage"):
        if "compresseddepth" in msg.format.lower():
            raise BagImportError(f"{where}: compressedDepth images are not supported")
        data = np.asarray(msg.data, np.uint8)
        level = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)  # our message suffices
        try:
            grey = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if data.size else None
        finally:
            cv2.utils.logging.setLogLevel(level)
        if grey is None or grey.size == 0:
            raise BagImportError(f"{where}: cannot decode the compressed image ({msg.format!r})")
        return grey
    enc = msg.encoding
    if enc not in ENCODINGS:
        raise BagImportError(
            f"{where}: image encoding {enc!r} is not supported (supported: "
            f"{', '.join(ENCODINGS)}, or sensor_msgs/CompressedImage)"
        )
    ch, h, w, step = ENCODINGS[enc], int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, np.uint8)
    if h <= 0 or w <= 0 or step < w * ch or data.size < step * h:
        raise BagImportError(
            f"{where}: {w}x{h} {enc} image with step {step} and {data.size} bytes is inconsistent"
        )
    rows = data[: step * h].reshape(h, step)[:, : w * ch]
    if ch == 1:
        return np.ascontiguousarray(rows)
    code = cv2.COLOR_BGR2GRAY if enc == "bgr8" else cv2.COLOR_RGB2GRAY
    return cv2.cvtColor(rows.reshape(h, w, 3), code)


def camera_info_intrinsics(msg: Any, where: str) -> Intrinsics:
    """``sensor_msgs/CameraInfo`` (plumb_bob, no binning, full ROI) -> :class:`Intrinsics`."""
    if msg.distortion_model != "plumb_bob":
        hint = ""
        if not msg.distortion_model:  # what an uncalibrated driver publishes
            hint = f"; uncalibrated? intrinsics in BASE.yaml and --camera-info-topic {NONE}"
        raise BagImportError(
            f"{where}: distortion model {msg.distortion_model!r} is not supported (only "
            f"plumb_bob, the spec's (k1, k2, p1, p2, k3) model){hint}"
        )
    K = msg.k if hasattr(msg, "k") else msg.K  # ROS 2 lower case, ROS 1 upper case
    D = msg.d if hasattr(msg, "d") else msg.D
    if np.asarray(D).size != 5:
        raise BagImportError(f"{where}: plumb_bob has 5 coefficients, D has {np.asarray(D).size}")
    if max(int(msg.binning_x), 1) != 1 or max(int(msg.binning_y), 1) != 1:
        raise BagImportError(f"{where}: binning {msg.binning_x}x{msg.binning_y} is not supported")
    roi = msg.roi
    if (roi.width or roi.height) and (
        roi.x_offset or roi.y_offset or (roi.width, roi.height) != (msg.width, msg.height)
    ):
        raise BagImportError(f"{where}: a region of interest is not supported")
    try:
        return intrinsics_from_matrix(
            int(msg.width), int(msg.height), K, D, where, f"camera_info ({where})",
            ("width", "height", "K", "D"),
        )  # fmt: skip
    except CalibrationError as exc:
        raise BagImportError(str(exc)) from None


def _finite(where: str, **values: float) -> None:
    for key, v in values.items():
        if not math.isfinite(v):
            raise BagImportError(f"{where}: {key} is {v} (NaN and infinite values are refused)")


def _unit_quaternion(q: Any, where: str, key: str) -> tuple[float, float, float, float]:
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not (math.isfinite(n) and abs(n - 1.0) <= 1e-3):
        raise BagImportError(f"{where}: {key} quaternion has norm {n!r}, not 1")
    return x, y, z, w


class _Series:
    """One topic's rows, packed: integer stamps and ``width`` floats per row (memory flat)."""

    def __init__(self, topic: str, width: int):
        self.topic = topic
        self.width = width
        self.stamps = array("q")
        self.index = array("q")  # message index of each row
        self.values = array("d")

    def add(self, stamp: int, k: int, values: tuple[float, ...]) -> None:
        self.stamps.append(stamp)
        self.index.append(k)
        self.values.extend(values)

    def __len__(self) -> int:
        return len(self.stamps)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        values = np.asarray(self.values, float).reshape(len(self.stamps), self.width)
        return np.asarray(self.stamps, np.int64), values


# ----------------------------------------------------------------------------
# The import
# ----------------------------------------------------------------------------


@dataclass
class ImportReport:
    """What :func:`import_rosbag` wrote."""

    out: Path
    topics: dict[str, str | None]
    n_frames: int
    rows: dict[str, int]
    n_messages: int
    origin_ns: int
    clock: str
    duration: float
    seconds: float
    dropped_frames: list[int] = field(default_factory=list)
    skipped_ranges: int = 0
    warnings: list[str] = field(default_factory=list)

    @property
    def frames_per_second(self) -> float:
        """Import speed (frames written per second of wall time)."""
        return self.n_frames / self.seconds if self.seconds > 0 else math.inf


class _Collector:
    """Per-message checks and packing, while the bag streams."""

    def __init__(self, topics: dict[str, str | None], images: Path):
        self.topics = topics
        self.images = images
        self.series = {
            "imu": _Series(topics["imu"], 4),
            "altitude": _Series(topics["altitude"], 1),
            "velocity": _Series(topics["velocity"], 6),
            "groundtruth": _Series(topics["groundtruth"] or "", 7),
            "image": _Series(topics["image"], 0),
        }
        self.last: dict[str, tuple[int, int]] = {}
        self.checked_ids: set[str] = set()
        self.image_size: tuple[int, int] | None = None
        self.info: Intrinsics | None = None
        self.info_where = ""
        self.skipped_ranges = 0

    def stamp(self, topic: str, k: int, msg: Any, where: str) -> int:
        frame_id = str(msg.header.frame_id)
        if frame_id not in self.checked_ids:
            if is_ned_frame(frame_id):
                raise BagImportError(
                    f"{where}: frame_id {frame_id!r} is NED/FRD; only REP 103 data (world ENU, "
                    "body FLU) can be imported, NED data are refused rather than converted"
                )
            self.checked_ids.add(frame_id)
        ns = stamp_ns(msg)
        if ns == 0:
            raise BagImportError(f"{where}: header stamp is zero (not set by the publisher)")
        prev = self.last.get(topic)
        if prev is not None and ns <= prev[0]:
            raise BagImportError(
                f"{where}: header stamp {seconds_text(ns)} s is not after message {prev[1]}'s "
                f"{seconds_text(prev[0])} s (stamps going backwards or repeated)"
            )
        self.last[topic] = (ns, k)
        return ns

    def check_size(self) -> None:
        if self.info is None or self.image_size is None:
            return
        if (self.info.width, self.info.height) != self.image_size:
            w, h = self.image_size
            raise BagImportError(
                f"{self.info_where}: camera_info size {self.info.width}x{self.info.height} "
                f"differs from the images of {self.topics['image']} ({w}x{h})"
            )

    def add(self, role: str, msgtype: str, msg: Any, k: int, where: str) -> None:
        if role == "camera_info":
            info = camera_info_intrinsics(msg, where)
            if self.info is None:
                self.info, self.info_where = info, where
                self.check_size()
            elif info != self.info:
                raise BagImportError(
                    f"{where}: camera_info differs from {self.info_where}'s (a changing "
                    "calibration is not supported)"
                )
            return
        ns = self.stamp(self.topics[role], k, msg, where)
        if role == "image":
            self.add_image(msg, msgtype, ns, k, where)
        elif role == "imu":
            if float(msg.orientation_covariance[0]) == -1.0:
                raise BagImportError(
                    f"{where}: no orientation (orientation_covariance[0] = -1): attitude needs it"
                )
            self.series["imu"].add(ns, k, _unit_quaternion(msg.orientation, where, "orientation"))
        elif role == "altitude":
            self.add_altitude(msg, msgtype, ns, k, where)
        elif role == "velocity":
            lin, ang = msg.twist.linear, msg.twist.angular
            v = tuple(float(x) for x in (lin.x, lin.y, lin.z, ang.x, ang.y, ang.z))
            _finite(where, **dict(zip(("vx", "vy", "vz", "wx", "wy", "wz"), v, strict=True)))
            self.series["velocity"].add(ns, k, v)
        else:  # groundtruth
            p = msg.pose.position
            xyz = (float(p.x), float(p.y), float(p.z))
            _finite(where, x=xyz[0], y=xyz[1], z=xyz[2])
            q = _unit_quaternion(msg.pose.orientation, where, "orientation")
            self.series["groundtruth"].add(ns, k, xyz + q)

    def add_image(self, msg: Any, msgtype: str, ns: int, k: int, where: str) -> None:
        grey = image_to_grey(msg, msgtype, where)
        size = (grey.shape[1], grey.shape[0])
        if self.image_size is None:
            self.image_size = size
            self.check_size()
        elif size != self.image_size:
            raise BagImportError(
                f"{where}: image is {size[0]}x{size[1]}, the earlier images are "
                f"{self.image_size[0]}x{self.image_size[1]}"
            )
        path = self.images / image_name(k)
        if not cv2.imwrite(str(path), grey, [cv2.IMWRITE_PNG_COMPRESSION, 1]):
            raise OSError(f"{path}: cannot write image")
        self.series["image"].add(ns, k, ())

    def add_altitude(self, msg: Any, msgtype: str, ns: int, k: int, where: str) -> None:
        if msgtype.endswith("Range"):
            r = float(msg.range)
            # REP 117: +-inf, NaN or outside [min_range, max_range] is "no reading", not an error
            if not (math.isfinite(r) and float(msg.min_range) <= r <= float(msg.max_range)):
                self.skipped_ranges += 1
                return
            self.series["altitude"].add(ns, k, (r,))
            return
        z = float(msg.point.z)
        _finite(where, z=z)
        self.series["altitude"].add(ns, k, (z,))


def _coverage(
    frames: np.ndarray, series: _Series, role: str, image_topic: str, frame_index: np.ndarray
) -> tuple[np.ndarray, str | None]:
    """Frames with a row of ``series`` at most 0.05 s at or before them (the spec's rule).

    Returns the mask of covered frames and the message of the first uncovered one.
    """
    stamps, _ = series.arrays()
    j = np.searchsorted(stamps, frames, side="right") - 1
    ok = j >= 0
    if role != "velocity":  # velocity: the row in force; attitude, altitude: at most 0.05 s old
        ok &= frames - stamps[np.maximum(j, 0)] <= _MAX_AGE_NS
    if ok.all():
        return ok, None
    i = int(np.flatnonzero(~ok)[0])
    if j[i] < 0:
        latest = f"its first message is {(stamps[0] - frames[i]) / 1e9:.3f} s after the frame"
        if role == "velocity":
            latest = "velocity must cover every frame time; " + latest
    else:
        latest = (
            f"latest earlier is message {series.index[j[i]]}, "
            f"{(frames[i] - stamps[j[i]]) / 1e9:.3f} s before"
        )
    rule = "in force at" if role == "velocity" else "within 0.05 s at or before"
    return ok, (
        f"topic {image_topic} message {frame_index[i]}: no {series.topic} ({role}) message "
        f"{rule} the frame ({latest}); --drop-uncovered-frames drops such frames"
    )


def _velocity_gaps(frames: np.ndarray, series: _Series) -> str | None:
    """Warning for velocity rows held longer than 0.05 s within the frames' span."""
    stamps, _ = series.arrays()
    ends = np.append(stamps[1:], frames[-1])
    starts = stamps
    inside = (ends > frames[0]) & (starts < frames[-1])
    gaps = np.where(inside, np.minimum(ends, frames[-1]) - np.maximum(starts, frames[0]), 0)
    long = np.flatnonzero(gaps > _MAX_AGE_NS)
    if long.size == 0:
        return None
    worst = int(long[np.argmax(gaps[long])])
    return (
        f"{series.topic}: {long.size} velocity row(s) held longer than 0.05 s between frames, "
        f"the longest {gaps[worst] / 1e9:.3f} s from message {series.index[worst]}: each row "
        "promises its bounds over its whole interval (docs/import.md)"
    )


def _clock(firsts: dict[str, int]) -> str:
    """``absolute`` (Unix time) or ``relative`` (e.g. sim time) for every topic, or refuse."""
    kinds = {topic: "absolute" if ns >= ABSOLUTE_NS else "relative" for topic, ns in firsts.items()}
    if len(set(kinds.values())) > 1:
        listing = ", ".join(
            f"{t} starts at {seconds_text(firsts[t])} s ({k})" for t, k in sorted(kinds.items())
        )
        raise BagImportError(
            f"topics mix absolute (Unix) and relative (e.g. sim time) header stamps: {listing}"
        )
    return next(iter(kinds.values()))


def _bag_path(bag: Path) -> Path:
    """A ROS 1 ``.bag`` file, or a ROS 2 bag folder (also given by its .db3/.mcap file)."""
    folder = bag.parent
    if bag.is_file() and bag.suffix in (".db3", ".mcap") and (folder / "metadata.yaml").exists():
        return folder
    return bag


def import_rosbag(
    bag: str | os.PathLike,
    base: str | os.PathLike,
    out: str | os.PathLike,
    topics: Mapping[str, str | None] | None = None,
    *,
    drop_uncovered_frames: bool = False,
    force: bool = False,
    on_progress: Callable[[int, int, int], None] | None = None,
) -> ImportReport:
    """Import a ROS 1 or ROS 2 bag as a spec dataset folder with images.

    Parameters
    ----------
    bag : path-like
        ROS 1 ``.bag`` file or ROS 2 bag folder (sqlite3 or mcap).
    base : path-like
        BASE.yaml: the spec's ``dataset.yaml`` (landmarks, bounds, camera
        mounting; intrinsics optional with a camera_info topic).
    out : path-like
        Dataset folder to create.
    topics : mapping, optional
        Role (``image``, ``camera_info``, ``imu``, ``altitude``, ``velocity``,
        ``groundtruth``) -> topic, or ``"none"`` for an optional role; missing
        roles default to the one topic of an accepted type.
    drop_uncovered_frames : bool
        Drop the frames without an attitude or altitude row at most 0.05 s
        before them, or before the first velocity row (default: refuse).
    force : bool
        Accept an existing dataset folder ``out``: its dataset files and its
        ``images/`` are replaced, other files are left alone. Other non-empty
        folders are always refused (:func:`ivpose.io.output.check_output_folder`).
    on_progress : callable, optional
        ``on_progress(messages done, messages total, frames written)``.

    Returns
    -------
    ImportReport

    Raises
    ------
    BagImportError
        Bad BASE.yaml, missing or ambiguous topic, wrong type, unsupported
        encoding or model, stamps going backwards, size mismatch, NED data,
        uncovered frames: the message names the topic and the message index.
        Nothing is written then.
    OutputError
        ``out`` may not be written (checked before anything is read).
    """
    start = time.perf_counter()
    bag, out = _bag_path(Path(bag)), Path(out)
    check_output_folder(out, DATASET_FOLDER, force=force)
    if not bag.exists():
        raise BagImportError(f"{bag}: bag not found")
    meta = read_base(base)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = out.parent / f".{out.name}.{uuid.uuid4().hex[:12]}.tmp"
    (staging / "images").mkdir(parents=True)
    try:
        try:
            col, counts = _stream(bag, topics, staging / "images", on_progress)
            report = _finish(bag, meta, staging, col, drop_uncovered_frames, counts)
        except BagImportError as exc:  # name the bag, unless BASE.yaml is at fault
            if str(exc).startswith(meta.file):
                raise
            raise BagImportError(f"{bag.name}: {exc}") from None
        _move_into_place(staging, out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    report.out = out
    report.seconds = time.perf_counter() - start
    return report


def _move_into_place(staging: Path, out: Path) -> None:
    """Rename ``staging`` to ``out``; into an existing (empty or dataset) folder, move the
    dataset files and ``images/`` in and remove stale dataset files, leaving others alone."""
    if not out.exists():
        os.rename(staging, out)
        return
    for name in DATASET_FILES:
        if (staging / name).exists():
            os.replace(staging / name, out / name)
        else:  # e.g. the detections.csv of an earlier import, tracked since
            (out / name).unlink(missing_ok=True)
    old = out / f".images.{uuid.uuid4().hex[:12]}.old"
    if (out / "images").exists():
        os.rename(out / "images", old)
    os.rename(staging / "images", out / "images")
    shutil.rmtree(old, ignore_errors=True)


def _stream(
    bag: Path,
    topics: Mapping[str, str | None] | None,
    images: Path,
    on_progress: Callable[[int, int, int], None] | None,
) -> tuple[_Collector, dict[str, int]]:
    """Read the chosen topics in the bag's order; images go to ``images`` as they come."""
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    try:
        reader = AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except (AnyReaderError, OSError, ValueError) as exc:
        raise BagImportError(f"cannot read the bag ({exc})") from None
    try:
        available = {name: info.msgtype for name, info in reader.topics.items()}
        chosen = select_topics(available, topics)
        role_of = {t: r for r, t in chosen.items() if t is not None}
        conns = [c for c in reader.connections if c.topic in role_of]
        total = sum(c.msgcount for c in conns)
        col = _Collector(chosen, images)
        counts = dict.fromkeys(role_of, 0)
        for done, (conn, _, raw) in enumerate(reader.messages(connections=conns), 1):
            topic = conn.topic
            k = counts[topic]
            counts[topic] += 1
            where = f"topic {topic} message {k}"
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except AnyReaderError as exc:
                raise BagImportError(f"{where}: cannot be deserialized ({exc})") from None
            col.add(role_of[topic], conn.msgtype, msg, k, where)
            if on_progress is not None:
                on_progress(done, total, len(col.series["image"]))
    finally:
        reader.close()
    return col, counts


def _finish(
    bag: Path,
    meta: Base,
    staging: Path,
    col: _Collector,
    drop: bool,
    counts: dict[str, int],
) -> ImportReport:
    """Coverage and clock checks, then the dataset files into ``staging``."""
    topics = col.topics
    for role in REQUIRED:
        if len(col.series[role]) == 0:
            extra = " (every Range reading was out of range)" if col.skipped_ranges else ""
            raise BagImportError(f"topic {topics[role]}: no {role} message{extra}")
    used = {r: s for r, s in col.series.items() if len(s)}
    clock = _clock({s.topic: int(s.stamps[0]) for s in used.values()})
    origin = min(int(s.stamps[0]) for s in used.values())
    frames, _ = col.series["image"].arrays()
    frame_ids = np.asarray(col.series["image"].index, np.int64)
    keep = np.ones(len(frames), bool)
    for role in ("imu", "altitude", "velocity"):
        ok, problem = _coverage(frames, col.series[role], role, topics["image"], frame_ids)
        if problem is not None and not drop:
            raise BagImportError(problem)
        keep &= ok
    if not keep.any():
        raise BagImportError(
            f"topic {topics['image']}: no frame has the attitude, altitude and velocity rows "
            "it needs (the sensor topics do not overlap the images in time)"
        )
    dropped = frame_ids[~keep].tolist()
    for fid in dropped:
        (staging / "images" / image_name(fid)).unlink()
    frames, frame_ids = frames[keep], frame_ids[keep]
    warnings = []
    if dropped:
        warnings.append(f"dropped {len(dropped)} frame(s) without sensor rows: {dropped[:10]}")
    gap = _velocity_gaps(frames, col.series["velocity"])
    if gap:
        warnings.append(gap)
    if col.skipped_ranges:
        warnings.append(
            f"{topics['altitude']}: {col.skipped_ranges} Range reading(s) out of "
            "[min_range, max_range] skipped (REP 117: no reading)"
        )
    span = max(int(s.stamps[-1]) for s in used.values()) - origin
    if span >= 2**53:  # float seconds then lose nanoseconds
        raise BagImportError(f"{bag}: header stamps span {span / 1e9:.0f} s, too long")

    def seconds(series: _Series) -> tuple[np.ndarray, np.ndarray]:
        stamps, values = series.arrays()
        return (stamps - origin).astype(np.float64) / 1e9, values

    t_att, quat = seconds(col.series["imu"])
    ypr = Rotation.from_quat(quat).as_euler("ZYX")  # yaw, pitch, roll of Rz Ry Rx
    attitude = np.column_stack([t_att, ypr[:, 2], ypr[:, 1]])
    t_alt, z = seconds(col.series["altitude"])
    t_vel, vel = seconds(col.series["velocity"])
    groundtruth = None
    if len(col.series["groundtruth"]):
        t_gt, pq = seconds(col.series["groundtruth"])
        gypr = Rotation.from_quat(pq[:, 3:]).as_euler("ZYX")
        angles = wrap_angle(np.column_stack([gypr[:, 2], gypr[:, 1], gypr[:, 0]]))
        groundtruth = np.column_stack([t_gt, pq[:, :3], angles])
    camera = merge_camera(meta, col.info, col.image_size, f"topic {topics['image']}")
    texts = [seconds_text(int(f) - origin) for f in frames]
    extras = dict(meta.extras)
    extras["import"] = {
        "source": bag.name,
        "origin_ns": origin,
        "clock": clock,
        "topics": {r: t for r, t in topics.items() if t is not None},
        "messages": {t: n for t, n in sorted(counts.items())},
        "dropped_frames": len(dropped),
        "attitude_bound_widened_by": ATTITUDE_SLACK,
    }
    ds = Dataset(
        name=meta.name or bag.stem,
        camera=camera,
        landmark_ids=meta.landmark_ids,
        landmarks=meta.landmarks,
        bounds=dataclasses.replace(meta.bounds, attitude=meta.bounds.attitude + ATTITUDE_SLACK),
        frame_t=np.array([float(x) for x in texts]),
        frame_ids=frame_ids,
        detections=[(np.zeros(0, np.int64), np.zeros((0, 2))) for _ in frame_ids],
        attitude=attitude,
        altitude=np.column_stack([t_alt, z[:, 0]]),
        velocity=np.column_stack([t_vel, vel]),
        groundtruth=groundtruth,
        extras=extras,
        frame_t_text=texts,
    )
    write_dataset(ds, staging, detections=False)
    write_index(
        staging / "images",
        ((str(int(f)), t, image_name(int(f))) for f, t in zip(frame_ids, texts, strict=True)),
    )
    return ImportReport(
        out=staging,
        topics=dict(topics),
        n_frames=len(frame_ids),
        rows={
            "attitude": len(attitude),
            "altitude": len(t_alt),
            "velocity": len(t_vel),
            "groundtruth": 0 if groundtruth is None else len(groundtruth),
        },
        n_messages=sum(counts.values()),
        origin_ns=origin,
        clock=clock,
        duration=float(frames[-1] - frames[0]) / 1e9,
        seconds=0.0,
        dropped_frames=dropped,
        skipped_ranges=col.skipped_ranges,
        warnings=warnings,
    )
