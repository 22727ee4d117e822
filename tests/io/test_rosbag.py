"""ROS bags -> datasets: real bags written with rosbags, imported, tracked, localized."""

from __future__ import annotations

import csv
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from ivpose.cli import app
from ivpose.estimation.estimator import EstimatorConfig, run_flight
from ivpose.evaluation.score import contains
from ivpose.io.dataset import load_dataset
from ivpose.io.images import read_index
from ivpose.io.output import OutputError
from ivpose.io.results import read_results
from ivpose.io.rosbag import (
    ATTITUDE_SLACK,
    BagImportError,
    import_rosbag,
    is_ned_frame,
    seconds_text,
    select_topics,
)
from ivpose.model.measurements import SENSOR_MAX_AGE
from ivpose.vision.track import track

from .bags import T0_NS, Msg, base_yaml, flight_messages, write_bag

# ----------------------------------------------------------------------------
# Simulated flights with rendered frames, through the whole chain
# ----------------------------------------------------------------------------


def _same_as_simulated(out: Path, sim_dir: Path, float32_altitude: bool = False) -> None:
    """The imported dataset is the simulated one: times, sensors, images, camera.

    ``sensor_msgs/Range`` carries a float32: then the altitudes are the sim's, rounded.
    """
    ds = load_dataset(out, require_detections=False)
    sim = load_dataset(sim_dir)
    assert not (out / "detections.csv").exists()
    assert np.array_equal(ds.frame_t, sim.frame_t) and np.array_equal(ds.frame_ids, sim.frame_ids)
    alt = sim.altitude[:, 1].astype(np.float32) if float32_altitude else sim.altitude[:, 1]
    assert np.array_equal(ds.altitude[:, 0], sim.altitude[:, 0])
    assert np.array_equal(ds.altitude[:, 1], alt) and np.array_equal(ds.velocity, sim.velocity)
    assert np.array_equal(ds.attitude[:, 0], sim.attitude[:, 0])
    assert np.abs(ds.attitude[:, 1:] - sim.attitude[:, 1:]).max() < 1e-14
    assert np.abs(ds.groundtruth - sim.groundtruth).max() < 1e-14
    assert ds.bounds.attitude == sim.bounds.attitude + ATTITUDE_SLACK
    for key in ("width", "height", "fx", "fy", "cx", "cy"):
        assert getattr(ds.camera, key) == getattr(sim.camera, key)
    assert np.array_equal(ds.camera.distortion, sim.camera.distortion)
    assert np.array_equal(ds.camera.R_rc, sim.camera.R_rc)
    # images/ exactly as 'ivpose simulate --images' lays it out
    with open(out / "images" / "index.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["frame", "t", "file"]
    assert [r[1] for r in rows[1:]] == ds.frame_t_text
    assert [r[2] for r in rows[1:]] == [f"{f:06d}.png" for f in ds.frame_ids]
    for row in read_index(out / "images"):
        mine = cv2.imread(str(row.path), cv2.IMREAD_UNCHANGED)
        theirs = cv2.imread(str(sim_dir / "images" / row.path.name), cv2.IMREAD_UNCHANGED)
        assert mine.dtype == np.uint8 and mine.ndim == 2 and np.array_equal(mine, theirs)


def _truth_in_every_ok_domain(epochs, sim) -> None:
    ok = [e for e in epochs if e.status == "ok"]
    assert len([e for e in ok if e.kind == "image"]) == sim.n_frames  # no fault either
    for e in ok:
        assert contains(e.lo, e.hi, sim.truth_at(e.t)), (e.t, e.kind)


def test_ros2_sqlite3_bag_to_poses_with_the_cli(rendered_flight, tmp_path) -> None:
    """bag -> import -> track -> run, as a user types it; the truth is in every ok domain."""
    sim, sim_dir = rendered_flight
    bag = write_bag(tmp_path / "flight_bag", 2, flight_messages(sim, sim_dir / "images"))
    base = base_yaml(sim, tmp_path / "BASE.yaml")
    out, result = tmp_path / "ds", tmp_path / "result"
    runner = CliRunner()
    res = runner.invoke(app, ["import", "rosbag", str(bag), "--base", str(base), "--out", str(out)])
    assert res.exit_code == 0, res.output
    said = " ".join(res.output.split())  # rich wraps long lines
    assert (
        f"{sim.n_frames} frames over" in said
        and "frames/s" in said
        and "next: ivpose track" in said
    )
    _same_as_simulated(out, sim_dir)
    res = runner.invoke(app, ["track", str(out / "images"), "--dataset", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    said = " ".join(res.output.split())
    assert "0 faults" in said and "0 wrong associations" in said
    res = runner.invoke(app, ["run", str(out), "--out", str(result), "--quiet"])
    assert res.exit_code == 0, res.output
    _truth_in_every_ok_domain(read_results(result), load_dataset(sim_dir))
    # evo's two sides
    gt = np.loadtxt(result / "groundtruth.tum", delimiter=" ", ndmin=2)
    est = np.loadtxt(result / "estimate.tum", delimiter=" ", ndmin=2)
    assert len(est) == sim.n_frames and set(est[:, 0]) <= set(gt[:, 0])


def test_ros1_bag_bgr8_and_range_to_poses(rendered_flight, tmp_path) -> None:
    sim, sim_dir = rendered_flight
    messages = flight_messages(sim, sim_dir / "images", image="bgr8", altitude="range")
    bag = write_bag(tmp_path / "flight.bag", 1, messages)
    report = import_rosbag(bag, base_yaml(sim, tmp_path / "BASE.yaml"), tmp_path / "ds")
    assert report.n_frames == sim.n_frames and report.topics["altitude"] == "/range"
    assert report.clock == "absolute" and report.origin_ns == T0_NS
    _same_as_simulated(tmp_path / "ds", sim_dir, float32_altitude=True)
    result = track(tmp_path / "ds" / "images", tmp_path / "ds")
    assert result.summary()["faults"] == 0 and result.summary()["assigned"] >= 4 * sim.n_frames
    epochs, _ = run_flight(load_dataset(tmp_path / "ds"), EstimatorConfig(predict_rate=10.0))
    _truth_in_every_ok_domain(epochs, load_dataset(sim_dir))


def test_real_100hz_sensors_stale_rows_stay_sound(rendered_flight, tmp_path) -> None:
    """IMU and altimeter at 100 Hz only: frames use real rows up to 10 ms old, never invented
    ones, and the estimator still contains the truth in every ok domain."""
    sim, sim_dir = rendered_flight
    messages = flight_messages(sim, sim_dir / "images", rows_at_frames=False)
    bag = write_bag(tmp_path / "bag", 2, messages)
    import_rosbag(bag, base_yaml(sim, tmp_path / "BASE.yaml"), tmp_path / "ds")
    ds = load_dataset(tmp_path / "ds", require_detections=False)
    assert np.array_equal(ds.attitude[:, 0], np.arange(0, 301) / 100.0)  # the 100 Hz rows only
    ages = [float(t) - ds.altitude[ds.sensor_rows(i)[0], 0] for i, t in enumerate(ds.frame_t)]
    assert max(ages) > 0.005 and max(ages) < 0.01  # stale rows are used, as they are
    track(tmp_path / "ds" / "images", tmp_path / "ds")
    epochs, _ = run_flight(load_dataset(tmp_path / "ds"), EstimatorConfig(predict_rate=10.0))
    _truth_in_every_ok_domain(epochs, load_dataset(sim_dir))


def test_ros2_mcap_compressed_images_and_intrinsics_from_base(rendered_flight, tmp_path) -> None:
    sim, sim_dir = rendered_flight
    messages = flight_messages(sim, sim_dir / "images", image="png", camera_info=False)
    bag = write_bag(tmp_path / "mcap_bag", 2, messages, storage="mcap")
    base = base_yaml(sim, tmp_path / "BASE.yaml", intrinsics=True)
    report = import_rosbag(bag, base, tmp_path / "ds")
    assert report.topics["camera_info"] is None
    _same_as_simulated(tmp_path / "ds", sim_dir)
    # without intrinsics in BASE.yaml nor a camera_info topic: refused, nothing written
    with pytest.raises(BagImportError, match="camera.fx': is missing and there is no camera_info"):
        import_rosbag(bag, base_yaml(sim, tmp_path / "B2.yaml"), tmp_path / "ds2")
    assert not (tmp_path / "ds2").exists()


# ----------------------------------------------------------------------------
# A tiny flight written by hand, and every way to break it
# ----------------------------------------------------------------------------

W, H = 16, 12
K = [[20.0, 0.0, 7.5], [0.0, 20.0, 5.5], [0.0, 0.0, 1.0]]
D = [-0.1, 0.01, 0.0, 0.0, 0.0]


def tiny(n_frames: int = 6, sensor_hz: int = 100, offset_ms: int = 0) -> list[Msg]:
    """Frames at 10 Hz from t = 0.02 s; IMU, altitude, velocity at ``sensor_hz`` from 0."""
    msgs = []
    for k in range(n_frames):
        ns = T0_NS + (20 + 100 * k) * 10**6
        grey = np.full((H, W), 10 * k, np.uint8)
        msgs.append(Msg("/cam/image", "sensor_msgs/msg/Image", ns,
                        lambda b, ns=ns, g=grey: b.image(ns, g)))  # fmt: skip
        msgs.append(Msg("/cam/info", "sensor_msgs/msg/CameraInfo", ns,
                        lambda b, ns=ns: b.camera_info(ns, W, H, K, D)))  # fmt: skip
    step = 1000 // sensor_hz
    for ms in range(offset_ms, 100 * n_frames + 100, step):
        ns = T0_NS + ms * 10**6
        msgs.append(Msg("/imu", "sensor_msgs/msg/Imu", ns,
                        lambda b, ns=ns, t=ms: b.imu(ns, 0.001 * t, -0.002 * t, 0.3)))  # fmt: skip
        msgs.append(Msg("/alt", "geometry_msgs/msg/PointStamped", ns,
                        lambda b, ns=ns, t=ms: b.point(ns, 1.0 + 0.001 * t)))  # fmt: skip
        msgs.append(Msg("/vel", "geometry_msgs/msg/TwistStamped", ns,
                        lambda b, ns=ns: b.twist(ns, [0.1, 0, 0, 0, 0, 0.01])))  # fmt: skip
    return msgs


def tiny_base(path: Path, **extra) -> Path:
    doc = {
        "camera": {
            "T_robot_camera": {
                "rotation": [[0, 0, 1], [-1, 0, 0], [0, -1, 0]],
                "translation": [0.0, 0.0, 0.0],
            }
        },
        "landmarks": [{"id": 1, "x": 5.0, "y": 0.0, "z": 1.0}],
        "bounds": {
            "pixel": 4.5,
            "landmark": 0.001,
            "altitude": 0.01,
            "attitude": 0.002,
            "velocity": 0.1,
            "angular_rate": 0.005,
        },  # fmt: skip
        **extra,
    }
    path.write_text(yaml.safe_dump(doc))
    return path


def replace(msgs: list[Msg], topic: str, k: int, build) -> list[Msg]:
    """Message ``k`` of ``topic`` built by ``build(b, ns)`` instead."""
    out, seen = [], 0
    for m in msgs:
        if m.topic == topic:
            if seen == k:
                m = Msg(m.topic, m.msgtype, m.ns, lambda b, ns=m.ns: build(b, ns))
            seen += 1
        out.append(m)
    return out


def test_tiny_flight_imports(tmp_path) -> None:
    bag = write_bag(tmp_path / "b", 2, tiny())
    report = import_rosbag(bag / "b.db3", tiny_base(tmp_path / "BASE.yaml"), tmp_path / "ds")
    ds = load_dataset(tmp_path / "ds", require_detections=False)
    assert report.n_frames == ds.n_frames == 6 and report.warnings == []
    assert ds.frame_t_text == ["0.02", "0.12", "0.22", "0.32", "0.42", "0.52"]
    assert (ds.camera.width, ds.camera.height, ds.camera.fx, ds.camera.cx) == (W, H, 20.0, 7.5)
    assert np.array_equal(ds.camera.distortion, D)
    k = np.searchsorted(ds.attitude[:, 0], 0.32)
    assert np.allclose(ds.attitude[k], [0.32, 0.32, -0.64], rtol=0, atol=1e-15)
    assert ds.extras["import"]["origin_ns"] == T0_NS and ds.extras["import"]["clock"] == "absolute"
    grey = cv2.imread(str(tmp_path / "ds" / "images" / "000003.png"), cv2.IMREAD_UNCHANGED)
    assert grey.shape == (H, W) and np.all(grey == 30)


def test_sensor_rows_are_the_real_ones(tmp_path) -> None:
    """No row is invented at a frame time: each frame uses the latest real row, < 0.05 s old."""
    bag = write_bag(tmp_path / "b", 2, tiny(sensor_hz=50, offset_ms=3))
    import_rosbag(bag, tiny_base(tmp_path / "BASE.yaml"), tmp_path / "ds")
    ds = load_dataset(tmp_path / "ds", require_detections=False)
    assert ds.extras["import"]["origin_ns"] == T0_NS + 3 * 10**6  # t = 0: the earliest stamp
    real = np.arange(0, 697, 20) / 1000.0  # the sensor stamps, 3 ms before the frames' grid
    for table in (ds.attitude, ds.altitude, ds.velocity):
        assert np.array_equal(table[:, 0], real)
        assert not set(table[:, 0]) & set(ds.frame_t)
    for i, t in enumerate(ds.frame_t):
        z, _, _ = ds.sensor_prior(i)
        row = ds.altitude[np.flatnonzero(ds.altitude[:, 1] == z)[0]]
        assert 0 < t - row[0] <= SENSOR_MAX_AGE


def test_frame_without_a_recent_row_is_refused_or_dropped(tmp_path) -> None:
    msgs = [m for m in tiny() if not (m.topic == "/imu" and 250 <= (m.ns - T0_NS) // 10**6 < 330)]
    bag = write_bag(tmp_path / "b", 2, msgs)
    base = tiny_base(tmp_path / "BASE.yaml")
    with pytest.raises(BagImportError) as info:
        import_rosbag(bag, base, tmp_path / "ds")
    msg = str(info.value)
    assert "topic /cam/image message 3" in msg and "/imu (imu)" in msg and "0.080 s before" in msg
    assert not (tmp_path / "ds").exists()
    report = import_rosbag(bag, base, tmp_path / "ds", drop_uncovered_frames=True)
    assert report.dropped_frames == [3] and "dropped 1 frame" in report.warnings[0]
    ds = load_dataset(tmp_path / "ds", require_detections=False)
    assert ds.frame_ids.tolist() == [0, 1, 2, 4, 5]
    assert [r.frame for r in read_index(tmp_path / "ds" / "images")] == [0, 1, 2, 4, 5]
    assert not (tmp_path / "ds" / "images" / "000003.png").exists()


def test_velocity_gap_is_warned(tmp_path) -> None:
    msgs = [m for m in tiny() if not (m.topic == "/vel" and 200 < (m.ns - T0_NS) // 10**6 < 400)]
    bag = write_bag(tmp_path / "b", 2, msgs)
    report = import_rosbag(bag, tiny_base(tmp_path / "BASE.yaml"), tmp_path / "ds")
    assert len(report.warnings) == 1 and "held longer than 0.05 s" in report.warnings[0]
    assert "0.200 s from message 20" in report.warnings[0]


@pytest.mark.parametrize("encoding, expected", [("rgb8", 60), ("bgr8", 23), ("mono8", 200)])
def test_colour_images_become_grey_in_the_right_channel_order(tmp_path, encoding, expected):
    """A pixel (200, 0, 0) is red in rgb8 and blue in bgr8: different greys."""

    def red(b, ns):
        msg = b.image(ns, np.zeros((H, W), np.uint8), encoding)
        data = np.zeros((H, W, 3 if encoding != "mono8" else 1), np.uint8)
        data[..., 0] = 200
        msg.data = data.reshape(-1)
        return msg

    msgs = tiny()
    for k in range(6):
        msgs = replace(msgs, "/cam/image", k, red)
    bag = write_bag(tmp_path / "b.bag", 1, msgs)
    import_rosbag(bag, tiny_base(tmp_path / "BASE.yaml"), tmp_path / "ds")
    grey = cv2.imread(str(tmp_path / "ds" / "images" / "000000.png"), cv2.IMREAD_UNCHANGED)
    assert np.all(grey == expected)  # 0.299 x 200 (red) or 0.114 x 200 (blue), rounded


def _bad(case: str, tmp_path: Path) -> tuple[list[Msg], dict, dict]:
    """(messages, topic options, BASE.yaml extras) of one bad input."""
    msgs, topics, extra = tiny(), {}, {}
    blank = np.zeros((H, W), np.uint8)
    edits = {  # case -> (topic, message index, builder)
        "encoding": ("/cam/image", 2, lambda b, ns: b.image(ns, blank, "mono16")),
        "stamps backwards": ("/imu", 3, lambda b, ns: b.imu(ns - 25 * 10**6, 0.0, 0.0)),
        "stamp repeated": ("/cam/image", 4, lambda b, ns: b.image(ns - 100 * 10**6, blank)),
        "zero stamp": ("/vel", 5, lambda b, ns: b.twist(0, [0] * 6)),
        "camera_info size": ("/cam/info", 0, lambda b, ns: b.camera_info(ns, W + 4, H, K, D)),
        "camera_info changes": ("/cam/info", 3, lambda b, ns: b.camera_info(ns, W, H, K, [0] * 5)),
        "image size changes": (
            "/cam/image", 1, lambda b, ns: b.image(ns, np.zeros((H, W + 2), np.uint8))
        ),
        "equidistant": (
            "/cam/info", 0, lambda b, ns: b.camera_info(ns, W, H, K, D[:4], "equidistant")
        ),
        "ned frame": ("/vel", 0, lambda b, ns: b.twist(ns, [0] * 6, "base_link_frd")),
        "no orientation": ("/imu", 7, lambda b, ns: b.imu(ns, 0.0, 0.0, covariance0=-1.0)),
        "nan": ("/alt", 8, lambda b, ns: b.point(ns, float("nan"))),
    }  # fmt: skip
    if case in edits:
        msgs = replace(msgs, *edits[case])
    elif case == "missing topic":
        msgs = [m for m in msgs if m.topic != "/imu"]
    elif case == "unexpected type":
        topics = {"imu": "/alt"}
    elif case == "no such topic":
        topics = {"velocity": "/odom"}
    elif case == "two candidates":
        msgs += [Msg("/imu2", m.msgtype, m.ns, m.build) for m in msgs if m.topic == "/imu"]
    elif case == "mixed clocks":
        msgs = [
            Msg(m.topic, m.msgtype, m.ns, lambda b, ns=m.ns - T0_NS + 10**9: b.twist(ns, [0] * 6))
            if m.topic == "/vel" else m
            for m in msgs
        ]  # fmt: skip
    elif case == "base NED":
        extra = {"frame_convention": "NED"}
    return msgs, topics, extra


BAD = {  # case -> fragments the message must contain
    "missing topic": [
        "no topic of type sensor_msgs/msg/Imu",
        "/alt (geometry_msgs/msg/PointStamped)",
    ],
    "unexpected type": [
        "topic /alt is geometry_msgs/msg/PointStamped",
        "expected sensor_msgs/msg/Imu",
        "--imu-topic",
    ],
    "no such topic": ["--velocity-topic /odom: no such topic"],
    "two candidates": ["2 topics of type sensor_msgs/msg/Imu: /imu, /imu2", "--imu-topic"],
    "encoding": ["topic /cam/image message 2", "encoding 'mono16' is not supported"],
    "stamps backwards": ["topic /imu message 3", "is not after message 2's", "backwards"],
    "stamp repeated": ["topic /cam/image message 4", "is not after message 3's"],
    "zero stamp": ["topic /vel message 5", "header stamp is zero"],
    "camera_info size": [
        "topic /cam/info message 0",
        "size 20x12 differs from the images of /cam/image (16x12)",
    ],
    "camera_info changes": ["topic /cam/info message 3", "differs from topic /cam/info message 0"],
    "image size changes": ["topic /cam/image message 1", "image is 18x12"],
    "equidistant": ["topic /cam/info message 0", "distortion model 'equidistant' is not supported"],
    "ned frame": ["topic /vel message 0", "'base_link_frd' is NED/FRD"],
    "no orientation": ["topic /imu message 7", "orientation_covariance[0] = -1"],
    "nan": ["topic /alt message 8", "z is nan"],
    "mixed clocks": ["mix absolute (Unix) and relative", "/vel starts at 1.0 s (relative)"],
    "base NED": ["BASE.yaml key 'frame_convention'", "NED/FRD data are refused"],
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_refused_naming_topic_and_message_and_writes_nothing(tmp_path, case):
    msgs, topics, extra = _bad(case, tmp_path)
    bag = write_bag(tmp_path / "bag", 2, msgs)
    base = tiny_base(tmp_path / "BASE.yaml", **extra)
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(BagImportError) as info:
        import_rosbag(bag, base, tmp_path / "ds", topics)
    for fragment in BAD[case]:
        assert fragment in str(info.value), str(info.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no output, no temporary left


def test_cli_refusal_exit_code_2(tmp_path) -> None:
    msgs, _, _ = _bad("encoding", tmp_path)
    bag = write_bag(tmp_path / "bag.bag", 1, msgs)
    res = CliRunner().invoke(
        app,
        ["import", "rosbag", str(bag), "--base", str(tiny_base(tmp_path / "B.yaml")),
         "--out", str(tmp_path / "ds"), "--quiet"],
    )  # fmt: skip
    assert res.exit_code == 2
    assert "topic /cam/image message 2" in res.output and "mono16" in res.output
    assert not (tmp_path / "ds").exists()


def test_base_yaml_errors(tmp_path) -> None:
    bag = write_bag(tmp_path / "bag", 2, tiny())
    base = tiny_base(tmp_path / "BASE.yaml")
    doc = yaml.safe_load(base.read_text())
    del doc["camera"]["T_robot_camera"]
    (tmp_path / "B1.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(BagImportError, match="B1.yaml key 'camera.T_robot_camera': is missing"):
        import_rosbag(bag, tmp_path / "B1.yaml", tmp_path / "ds")
    doc = yaml.safe_load(base.read_text())
    doc["camera"]["fx"] = 21.0  # the camera_info says 20
    (tmp_path / "B2.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(BagImportError, match="B2.yaml key 'camera.fx': 21.0 differs from the cam"):
        import_rosbag(bag, tmp_path / "B2.yaml", tmp_path / "ds")
    # ... unless the camera_info is left out: then BASE.yaml's intrinsics are used
    doc["camera"].update(cx=7.5, cy=5.5, fy=20.0)
    (tmp_path / "B3.yaml").write_text(yaml.safe_dump(doc))
    import_rosbag(bag, tmp_path / "B3.yaml", tmp_path / "ds", {"camera_info": "none"})
    assert load_dataset(tmp_path / "ds", require_detections=False).camera.fx == 21.0
    doc["bounds"]["pixel"] = -1
    (tmp_path / "B4.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(BagImportError, match="B4.yaml key 'bounds.pixel': -1.0 is negative"):
        import_rosbag(bag, tmp_path / "B4.yaml", tmp_path / "ds2")


def test_existing_output_is_refused_or_replaced(tmp_path) -> None:
    """main's output rules: a dataset folder needs --force, a foreign folder is refused."""
    bag = write_bag(tmp_path / "bag", 2, tiny())
    base = tiny_base(tmp_path / "BASE.yaml")
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "notes.txt").write_text("mine\n")
    with pytest.raises(OutputError, match="not empty and is not an ivpose dataset folder"):
        import_rosbag(bag, base, tmp_path / "foreign", force=True)
    import_rosbag(bag, base, tmp_path / "ds")
    (tmp_path / "ds" / "detections.csv").write_text("frame,landmark_id,u,v\n")  # tracked since
    (tmp_path / "ds" / "result").mkdir()  # a result folder inside the dataset folder
    (tmp_path / "ds" / "images" / "999999.png").write_bytes(b"old")
    with pytest.raises(OutputError, match="existing dataset folder .* pass --force"):
        import_rosbag(bag, base, tmp_path / "ds")
    assert (tmp_path / "ds" / "detections.csv").exists()
    msgs = [m for m in tiny(n_frames=4)]
    import_rosbag(write_bag(tmp_path / "bag4", 2, msgs), base, tmp_path / "ds", force=True)
    assert not (tmp_path / "ds" / "detections.csv").exists()  # stale: the frames changed
    assert (tmp_path / "ds" / "result").is_dir()  # other files are left alone
    assert sorted(p.name for p in (tmp_path / "ds" / "images").iterdir()) == [
        "000000.png", "000001.png", "000002.png", "000003.png", "index.csv",
    ]  # fmt: skip
    assert load_dataset(tmp_path / "ds", require_detections=False).n_frames == 4
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left
    assert not [p for p in (tmp_path / "ds").iterdir() if p.name.startswith(".")]


def test_topic_selection() -> None:
    bag = {"/a": "sensor_msgs/msg/Image", "/i": "sensor_msgs/msg/Imu",
           "/r": "sensor_msgs/msg/Range", "/v": "geometry_msgs/msg/TwistStamped",
           "/p1": "geometry_msgs/msg/PoseStamped",
           "/p2": "geometry_msgs/msg/PoseStamped"}  # fmt: skip
    with pytest.raises(BagImportError, match="2 topics of type geometry_msgs/msg/PoseStamped"):
        select_topics(bag)
    got = select_topics(bag, {"groundtruth": "/p2"})
    assert got == {"image": "/a", "camera_info": None, "imu": "/i", "altitude": "/r",
                   "velocity": "/v", "groundtruth": "/p2"}  # fmt: skip
    assert select_topics(bag, {"groundtruth": "none"})["groundtruth"] is None
    with pytest.raises(BagImportError, match="the imu topic is required"):
        select_topics(bag, {"imu": "none", "groundtruth": "none"})
    with pytest.raises(BagImportError, match="unknown topic role"):
        select_topics(bag, {"odometry": "/v"})


def test_ned_frames_and_stamp_text() -> None:
    for name in ("odom_ned", "map/NED", "base_link_frd", "ned", "uav1/ned_odom"):
        assert is_ned_frame(name), name
    for name in ("map", "odom", "base_link", "planned_path", "kennedy", "camera_frame"):
        assert not is_ned_frame(name), name
    rng = np.random.default_rng(0)
    for ns in [0, 1, 10**9, 1_500_000_000, *rng.integers(0, 2**53, 1000).tolist()]:
        text = seconds_text(ns)
        assert float(text) == ns / 1e9  # both correctly rounded: frames.csv and the CSV rows agree
        s, frac = text.split(".")
        assert int(s) * 10**9 + int(frac.ljust(9, "0")) == ns  # exact decimal


def test_bag_timestamps_follow_the_header_not_the_log_time(tmp_path) -> None:
    """Messages logged late keep their header stamps (the time of the measurement)."""
    msgs = [Msg(m.topic, m.msgtype, m.ns + (7 * 10**6 if m.topic == "/cam/image" else 0), m.build)
            for m in tiny()]  # fmt: skip
    bag = write_bag(tmp_path / "b", 2, msgs)
    import_rosbag(bag, tiny_base(tmp_path / "BASE.yaml"), tmp_path / "ds")
    ds = load_dataset(tmp_path / "ds", require_detections=False)
    assert ds.frame_t_text[:2] == ["0.02", "0.12"]
