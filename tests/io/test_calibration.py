"""Calibration files (OpenCV FileStorage, ROS camera_info, Kalibr) -> the camera: block."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from ivpose.cli import app
from ivpose.io.calibration import CalibrationError, Intrinsics, camera_yaml, read_calibration
from ivpose.io.dataset import parse_camera

K = np.array([[612.5, 0.0, 318.25], [0.0, 611.75, 241.5], [0.0, 0.0, 1.0]])
D5 = np.array([-0.281, 0.0742, 0.00113, -0.00051, 0.0123])
EXPECTED = Intrinsics(752, 480, 612.5, 611.75, 318.25, 241.5, tuple(D5.tolist()))


def opencv_file(path: Path, dist=D5, fisheye: int | None = 0, K=K, **extra) -> Path:
    """The layout of OpenCV's calibration sample, written by cv2.FileStorage."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("calibration_time", "Thu Dec 17 10:00:00 2026")
    fs.write("nr_of_frames", 25)
    fs.write("image_width", extra.get("width", 752))
    fs.write("image_height", 480)
    fs.write("board_width", 9)
    fs.write("board_height", 6)
    fs.write("square_size", 0.025)
    fs.write("flags", 0)
    if fisheye is not None:
        fs.write("fisheye_model", fisheye)
    fs.write("camera_matrix", np.asarray(K, float))
    fs.write("distortion_coefficients", np.asarray(dist, float).reshape(-1, 1))
    fs.write("avg_reprojection_error", 0.21)
    fs.release()
    return path


ROS = """\
image_width: 752
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [612.5, 0.0, 318.25, 0.0, 611.75, 241.5, 0.0, 0.0, 1.0]
distortion_model: {model}
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.281, 0.0742, 0.00113, -0.00051, 0.0123]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [612.5, 0.0, 318.25, 0.0, 0.0, 611.75, 241.5, 0.0, 0.0, 0.0, 1.0, 0.0]
"""

KALIBR = """\
cam0:
  cam_overlaps: [1]
  camera_model: {model}
  distortion_coeffs: [-0.281, 0.0742, 0.00113, -0.00051]
  distortion_model: {dmodel}
  intrinsics: [612.5, 611.75, 318.25, 241.5]
  resolution: [752, 480]
  rostopic: /cam0/image_raw
  T_cam_imu:
  - [0.0148, -0.9998, 0.0041, -0.0216]
  - [0.9998, 0.0148, 0.0257, -0.0646]
  - [-0.0257, 0.0045, 0.9996, 0.0098]
  - [0.0, 0.0, 0.0, 1.0]
  timeshift_cam_imu: 0.0
"""

KALIBR_CAM1 = """\
cam1:
  camera_model: pinhole
  distortion_coeffs: [0.0, 0.0, 0.0, 0.0]
  distortion_model: radtan
  intrinsics: [400.0, 400.0, 376.0, 240.0]
  resolution: [752, 480]
"""


@pytest.mark.parametrize("suffix", ["yml", "xml"])
def test_opencv_filestorage(tmp_path, suffix) -> None:
    path = opencv_file(tmp_path / f"out_camera_data.{suffix}")
    head = path.read_text()[:40]
    assert head.startswith("%YAML" if suffix == "yml" else "<?xml")
    if suffix == "yml":
        with pytest.raises(yaml.YAMLError):  # not plain YAML: the reader must not use safe_load
            yaml.safe_load(path.read_text())
    got = read_calibration(path)
    assert got == EXPECTED and "OpenCV FileStorage" in got.source


def test_opencv_old_header_and_four_or_eight_coefficients(tmp_path) -> None:
    path = opencv_file(tmp_path / "c.yml", dist=D5[:4])
    assert read_calibration(path).distortion == (*D5[:4].tolist(), 0.0)
    # OpenCV 3/4 wrote "%YAML:1.0", which no YAML 1.1 parser accepts
    text = path.read_text().replace("%YAML 1.2", "%YAML:1.0", 1)
    old = tmp_path / "old.yml"
    old.write_text(text)
    assert read_calibration(old).distortion[:4] == tuple(D5[:4].tolist())
    eight = np.concatenate([D5, np.zeros(3)])
    assert read_calibration(opencv_file(tmp_path / "c8.yml", dist=eight)) == EXPECTED
    rational = np.concatenate([D5, [0.1, 0.0, 0.0]])
    with pytest.raises(CalibrationError, match=r"non-zero k4\.\.k6 \(rational model\)"):
        read_calibration(opencv_file(tmp_path / "r.yml", dist=rational))


def test_ros_camera_info_yaml(tmp_path) -> None:
    path = tmp_path / "camera.yaml"
    path.write_text(ROS.format(model="plumb_bob"))
    got = read_calibration(path)
    assert got == EXPECTED and "ROS camera_info" in got.source


def test_kalibr_camchain(tmp_path) -> None:
    path = tmp_path / "camchain.yaml"
    path.write_text(KALIBR.format(model="pinhole", dmodel="radtan"))
    got = read_calibration(path)
    assert got == Intrinsics(752, 480, 612.5, 611.75, 318.25, 241.5, (*D5[:4].tolist(), 0.0))
    two = tmp_path / "two.yaml"
    two.write_text(KALIBR.format(model="pinhole", dmodel="radtan") + KALIBR_CAM1)
    with pytest.raises(CalibrationError, match=r"2 cameras \(cam0, cam1\); choose one"):
        read_calibration(two)
    assert read_calibration(two, camera="cam1").fx == 400.0
    with pytest.raises(CalibrationError, match="no camera 'cam7'"):
        read_calibration(two, camera="cam7")


@pytest.mark.parametrize(
    "layout, model, fragment",
    [
        ("kalibr", ("pinhole", "equidistant"), "'cam0.distortion_model': 'equidistant'"),
        ("kalibr", ("pinhole", "fov"), "'fov' is not supported"),
        ("kalibr", ("omni", "radtan"), "'cam0.camera_model': 'omni' is not supported"),
        ("kalibr", ("ds", "none"), "'ds' is not supported"),
        ("ros", "equidistant", "'distortion_model': 'equidistant' is not supported"),
        ("ros", "rational_polynomial", "'rational_polynomial' is not supported"),
        ("opencv", "fisheye", "'fisheye_model': 1: the fisheye (equidistant) model"),
    ],
)
def test_other_models_refused_by_name(tmp_path, layout, model, fragment) -> None:
    path = tmp_path / "calib.yaml"
    if layout == "kalibr":
        path.write_text(KALIBR.format(model=model[0], dmodel=model[1]))
    elif layout == "ros":
        path.write_text(ROS.format(model=model))
    else:
        opencv_file(path, dist=D5[:4], fisheye=1)
    with pytest.raises(CalibrationError) as info:
        read_calibration(path)
    assert fragment in str(info.value) and str(info.value).startswith("calib.yaml")


@pytest.mark.parametrize(
    "edit, fragment",
    [
        (lambda t: t.replace("0.0, 318.25", "0.5, 318.25"), "skew 0.5 is not zero"),
        (lambda t: t.replace("612.5, 0.0, 318.25", "-612.5, 0.0, 318.25"), "must be positive"),
        (lambda t: t.replace("image_width: 752", "image_width: 752.5"), "not a positive integer"),
        (lambda t: t.replace("image_height: 480\n", ""), "'image_height': is missing"),
        (lambda t: t.replace("  cols: 5", "  cols: 4"), "5 values for a 1x4 matrix"),
        (lambda t: t.replace("cols: 5", "cols: 4").replace(", 0.0123]", "]"),
         "plumb_bob has 5 coefficients, got 4"),
        (lambda t: t.replace("0.0, 0.0, 1.0]\ndistortion", "0.0, 0.0, 2.0]\ndistortion"),
         "is not of the form [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]"),
        (lambda t: t.replace("[612.5, 0.0, 318.25, 0.0", "[.nan, 0.0, 318.25, 0.0"),
         "contains NaN or infinite values"),
        (lambda t: t.replace("data: [612.5, 0.0, 318.25, 0.0, 611", "data: [x, 0, 0, 0, 611"),
         "'camera_matrix.data': is not a list of numbers"),
        (lambda t: "image_width: [752\n", "line 2: malformed YAML"),
        (lambda t: "just: text\n", "not a calibration file ivpose reads"),
    ],
)  # fmt: skip
def test_bad_files_name_file_key_and_problem(tmp_path, edit, fragment) -> None:
    path = tmp_path / "camera.yaml"
    path.write_text(edit(ROS.format(model="plumb_bob")))
    with pytest.raises(CalibrationError) as info:
        read_calibration(path)
    assert fragment in str(info.value) and str(info.value).startswith("camera.yaml")


def test_malformed_opencv_file_and_missing_file(tmp_path) -> None:
    path = opencv_file(tmp_path / "c.yml")
    path.write_text(path.read_text().replace("data: [ 612.5, 0.,", "data: [ 612.5 0.,"))
    with pytest.raises(CalibrationError, match=r"c.yml line \d+: malformed"):
        read_calibration(path)
    with pytest.raises(CalibrationError, match="nope.yml: file is missing"):
        read_calibration(tmp_path / "nope.yml")
    fs = cv2.FileStorage(str(tmp_path / "k.xml"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.release()
    with pytest.raises(CalibrationError, match="'image_height': is missing or not an integer"):
        read_calibration(tmp_path / "k.xml")


def test_camera_block_is_the_spec_and_the_cli_writes_it(tmp_path) -> None:
    calib = opencv_file(tmp_path / "out_camera_data.xml")
    res = CliRunner().invoke(app, ["import", "camera", str(calib)])
    assert res.exit_code == 0, res.output
    doc = yaml.safe_load(res.output)
    assert list(doc) == ["camera"]
    assert doc["camera"] == {"width": 752, "height": 480, "fx": 612.5, "fy": 611.75, "cx": 318.25,
                             "cy": 241.5, "distortion": D5.tolist()}  # fmt: skip
    assert "T_robot_camera" in res.output  # the commented template
    # with the mounting added, the dataset reader takes the block as it is
    mount = {"rotation": [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], "translation": [0.1, 0, 0]}
    cam = parse_camera({**doc["camera"], "T_robot_camera": mount})
    assert (cam.width, cam.fx, cam.cy) == (752, 612.5, 241.5)
    assert np.array_equal(cam.distortion, D5)
    out = tmp_path / "camera_block.yaml"
    res = CliRunner().invoke(app, ["import", "camera", str(calib), "--out", str(out)])
    assert res.exit_code == 0 and yaml.safe_load(out.read_text()) == doc
    assert out.read_text() == camera_yaml(read_calibration(calib))
    res = CliRunner().invoke(app, ["import", "camera", str(calib), "--out", str(out)])
    assert res.exit_code == 2 and "pass --force" in " ".join(res.output.split())
    res = CliRunner().invoke(app, ["import", "camera", str(calib), "--out", str(out), "--force"])
    assert res.exit_code == 0 and yaml.safe_load(out.read_text()) == doc
    bad = tmp_path / "fish.yml"
    opencv_file(bad, dist=D5[:4], fisheye=1)
    res = CliRunner().invoke(app, ["import", "camera", str(bad), "--out", str(tmp_path / "x")])
    assert res.exit_code == 2 and "fisheye" in res.output and not (tmp_path / "x").exists()
