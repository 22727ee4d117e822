"""Real ROS 1 / ROS 2 bags written with rosbags, from simulated flights or by hand.

No mock of the formats: :func:`write_bag` writes with ``rosbags``' own writers and
serializers, and the importer reads the files back.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from ivpose.model.flight import Dataset

#: Bag stamps start here (absolute Unix time, ns): dataset t = 0.
T0_NS = 1_700_000_000 * 10**9


@dataclass
class Msg:
    """One message to write: topic, type, log time (ns) and a builder of the message."""

    topic: str
    msgtype: str
    ns: int
    build: Callable[[Builders], Any]


class Builders:
    """Message constructors of one typestore (ROS 1 and ROS 2 field names differ)."""

    def __init__(self, ros: int):
        from rosbags.typesys import Stores, get_typestore

        self.ros = ros
        self.ts = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
        self.T = self.ts.types

    def header(self, ns: int, frame_id: str = "base_link") -> Any:
        T = self.T
        stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        extra = {"seq": 0} if self.ros == 1 else {}
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id, **extra)

    def image(self, ns: int, grey: np.ndarray, encoding: str = "mono8", frame_id="camera"):
        if encoding == "mono8":
            data = grey
        elif encoding in ("bgr8", "rgb8"):
            data = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
        else:  # e.g. mono16: two bytes per pixel
            data = grey.astype(np.uint16) * 256
        h, w = grey.shape
        raw = np.ascontiguousarray(data).view(np.uint8).reshape(-1)
        return self.T["sensor_msgs/msg/Image"](
            header=self.header(ns, frame_id), height=h, width=w, encoding=encoding,
            is_bigendian=0, step=raw.size // h, data=raw,
        )  # fmt: skip

    def compressed(self, ns: int, grey: np.ndarray, fmt: str = "png", frame_id="camera"):
        ok, buf = cv2.imencode(f".{fmt}", grey)
        assert ok
        return self.T["sensor_msgs/msg/CompressedImage"](
            header=self.header(ns, frame_id), format=fmt, data=buf.reshape(-1)
        )

    def camera_info(self, ns: int, width, height, K, D, model="plumb_bob", frame_id="camera"):
        T = self.T
        K = np.asarray(K, float).reshape(-1)
        D = np.asarray(D, float).reshape(-1)
        P = np.array([K[0], 0, K[2], 0, 0, K[4], K[5], 0, 0, 0, 1, 0], float)
        roi = T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        mats = dict(zip("dkrp", (D, K, np.eye(3).reshape(-1), P), strict=True))
        if self.ros == 1:
            mats = {k.upper(): v for k, v in mats.items()}
        return T["sensor_msgs/msg/CameraInfo"](
            header=self.header(ns, frame_id), height=height, width=width,
            distortion_model=model, binning_x=0, binning_y=0, roi=roi, **mats,
        )  # fmt: skip

    def quaternion(self, roll: float, pitch: float, yaw: float) -> Any:
        x, y, z, w = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
        return self.T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)

    def vector(self, x: float, y: float, z: float, kind: str = "Vector3") -> Any:
        return self.T[f"geometry_msgs/msg/{kind}"](x=float(x), y=float(y), z=float(z))

    def imu(self, ns, roll, pitch, yaw=0.0, frame_id="base_link", covariance0=0.0):
        cov = np.zeros(9)
        cov[0] = covariance0
        return self.T["sensor_msgs/msg/Imu"](
            header=self.header(ns, frame_id), orientation=self.quaternion(roll, pitch, yaw),
            orientation_covariance=cov, angular_velocity=self.vector(0, 0, 0),
            angular_velocity_covariance=np.zeros(9), linear_acceleration=self.vector(0, 0, 9.81),
            linear_acceleration_covariance=np.zeros(9),
        )  # fmt: skip

    def point(self, ns: int, z: float, frame_id: str = "map") -> Any:
        return self.T["geometry_msgs/msg/PointStamped"](
            header=self.header(ns, frame_id), point=self.vector(0.0, 0.0, z, "Point")
        )

    def range(self, ns: int, r: float, frame_id: str = "rangefinder") -> Any:
        return self.T["sensor_msgs/msg/Range"](
            header=self.header(ns, frame_id), radiation_type=1, field_of_view=0.05,
            min_range=0.05, max_range=8.0, range=float(r),
        )  # fmt: skip

    def twist(self, ns: int, v: Iterable[float], frame_id: str = "base_link") -> Any:
        vx, vy, vz, wx, wy, wz = v
        twist = self.T["geometry_msgs/msg/Twist"](
            linear=self.vector(vx, vy, vz), angular=self.vector(wx, wy, wz)
        )
        return self.T["geometry_msgs/msg/TwistStamped"](
            header=self.header(ns, frame_id), twist=twist
        )

    def pose(self, ns: int, q: Iterable[float], frame_id: str = "map") -> Any:
        x, y, z, roll, pitch, yaw = q
        pose = self.T["geometry_msgs/msg/Pose"](
            position=self.vector(x, y, z, "Point"), orientation=self.quaternion(roll, pitch, yaw)
        )
        return self.T["geometry_msgs/msg/PoseStamped"](header=self.header(ns, frame_id), pose=pose)


def write_bag(path: Path, ros: int, messages: Iterable[Msg], storage: str = "sqlite3") -> Path:
    """Write ``messages`` (in log-time order) as a ROS 1 ``.bag`` or a ROS 2 bag folder."""
    b = Builders(ros)
    if ros == 1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
        serialize = b.ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=9, storage_plugin=plugin)
        serialize = b.ts.serialize_cdr
    conns: dict[tuple[str, str], Any] = {}
    with writer:
        for m in sorted(messages, key=lambda m: m.ns):
            key = (m.topic, m.msgtype)
            if key not in conns:
                conns[key] = writer.add_connection(m.topic, m.msgtype, typestore=b.ts)
            writer.write(conns[key], m.ns, serialize(m.build(b), m.msgtype))
    return path


def ns_of(t: float) -> int:
    """Bag stamp of dataset time ``t`` (the simulator's times are whole milliseconds)."""
    return T0_NS + round(t * 1000) * 10**6


def flight_messages(
    ds: Dataset,
    images: Path | None,
    *,
    image: str = "mono8",
    camera_info: bool = True,
    altitude: str = "point",
    groundtruth: bool = True,
    rows_at_frames: bool = True,
) -> list[Msg]:
    """A simulated flight as bag messages: every frame and sensor row at its own time.

    ``image``: an ``Image`` encoding, or ``"png"``/``"jpg"`` for
    ``CompressedImage``; ``images``: the rendered frames (``None``: a black
    image per frame); ``rows_at_frames=False``: the IMU and the altimeter at
    100 Hz only, as a real one (the simulator also has a row at every frame
    time, which a frame then uses; without them it uses a row up to 10 ms old).
    """

    def kept(t: float) -> bool:
        return rows_at_frames or round(t * 1000) % 10 == 0

    cam = ds.camera
    K = [[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]]
    out = []
    for i, fid in enumerate(ds.frame_ids.tolist()):
        ns = ns_of(float(ds.frame_t[i]))
        path = None if images is None else images / f"{fid:06d}.png"

        def build(b, ns=ns, path=path):
            grey = np.zeros((cam.height, cam.width), np.uint8)
            if path is not None:
                grey = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            if image in ("png", "jpg"):
                return b.compressed(ns, grey, image)
            return b.image(ns, grey, image)

        kind = "CompressedImage" if image in ("png", "jpg") else "Image"
        out.append(Msg("/camera/image", f"sensor_msgs/msg/{kind}", ns, build))
        if camera_info:
            out.append(
                Msg(
                    "/camera/camera_info", "sensor_msgs/msg/CameraInfo", ns,
                    lambda b, ns=ns: b.camera_info(ns, cam.width, cam.height, K, cam.distortion),
                )
            )  # fmt: skip
    yaw = {}
    if ds.groundtruth is not None:
        gt = ds.groundtruth
        yaw = {round(t * 1000): y for t, y in zip(gt[:, 0], gt[:, 6], strict=True)}
    for t, roll, pitch in ds.attitude.tolist():
        if not kept(t):
            continue
        ns = ns_of(t)
        y = yaw.get(round(t * 1000), 0.0)
        out.append(
            Msg("/imu", "sensor_msgs/msg/Imu", ns,
                lambda b, ns=ns, r=roll, p=pitch, y=y: b.imu(ns, r, p, y))
        )  # fmt: skip
    for t, z in ds.altitude.tolist():
        if not kept(t):
            continue
        ns = ns_of(t)
        if altitude == "range":
            out.append(
                Msg("/range", "sensor_msgs/msg/Range", ns, lambda b, ns=ns, z=z: b.range(ns, z))
            )
        else:
            out.append(
                Msg("/altitude", "geometry_msgs/msg/PointStamped", ns,
                    lambda b, ns=ns, z=z: b.point(ns, z))
            )  # fmt: skip
    for row in ds.velocity.tolist():
        ns = ns_of(row[0])
        out.append(
            Msg("/velocity", "geometry_msgs/msg/TwistStamped", ns,
                lambda b, ns=ns, v=row[1:]: b.twist(ns, v))
        )  # fmt: skip
    if groundtruth and ds.groundtruth is not None:
        for row in ds.groundtruth.tolist():
            ns = ns_of(row[0])
            out.append(
                Msg("/groundtruth", "geometry_msgs/msg/PoseStamped", ns,
                    lambda b, ns=ns, q=row[1:]: b.pose(ns, q))
            )  # fmt: skip
    return out


def base_yaml(ds: Dataset, path: Path, intrinsics: bool = False, **extra: Any) -> Path:
    """BASE.yaml of a flight: landmarks, bounds, camera mounting (intrinsics on request)."""
    cam = ds.camera
    camera: dict[str, Any] = {
        "T_robot_camera": {"rotation": cam.R_rc.tolist(), "translation": cam.t_rc.tolist()}
    }
    if intrinsics:
        camera.update(
            width=cam.width, height=cam.height, fx=cam.fx, fy=cam.fy, cx=cam.cx, cy=cam.cy,
            distortion=cam.distortion.tolist(),
        )  # fmt: skip
    doc = {
        "format": "ivpose-dataset/1",
        "name": "imported",
        "camera": camera,
        "landmarks": [
            {"id": int(i), "x": float(p[0]), "y": float(p[1]), "z": float(p[2])}
            for i, p in zip(ds.landmark_ids, ds.landmarks, strict=True)
        ],
        "bounds": {k: float(v) for k, v in vars(ds.bounds).items()},
        **extra,
    }
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path
