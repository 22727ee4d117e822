"""Strict dataset reader: every refusal, the accepted extensions, round trips."""

from __future__ import annotations

import filecmp
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from ivpose.io.dataset import DatasetError, load_dataset, write_dataset
from ivpose.model.bounds import Bounds
from ivpose.model.flight import Dataset
from ivpose.sim.simulate import simulate

# ---------------------------------------------------------------------------
# helpers: one valid small dataset, and edits that break exactly one thing
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small() -> Dataset:
    """2 s of the clean paper flight: 15 frames, 201 sensor rows."""
    return simulate("paper-clean", duration=2.0)


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory, small: Dataset) -> Path:
    path = tmp_path_factory.mktemp("template") / "flight"
    write_dataset(small, path)
    return path


@pytest.fixture
def folder(tmp_path: Path, template: Path) -> Path:
    """A fresh copy of the valid small dataset folder, for one test to break."""
    return Path(shutil.copytree(template, tmp_path / "flight"))


def lines(path: Path) -> list[str]:
    return path.read_text().splitlines()


def put_lines(path: Path, new: list[str]) -> None:
    path.write_text("\n".join(new) + "\n")


def set_cell(path: Path, lineno: int, col: int, value: str) -> None:
    """Replace column ``col`` of line ``lineno`` (1-based) of a CSV file."""
    rows = lines(path)
    cells = rows[lineno - 1].split(",")
    cells[col] = value
    rows[lineno - 1] = ",".join(cells)
    put_lines(path, rows)


def edit_yaml(folder: Path, change) -> None:
    path = folder / "dataset.yaml"
    doc = yaml.safe_load(path.read_text())
    change(doc)
    path.write_text(yaml.safe_dump(doc, sort_keys=False))


def refused(folder: Path, *fragments: str) -> str:
    """Loading must fail; the message must contain every fragment."""
    with pytest.raises(DatasetError) as info:
        load_dataset(folder)
    msg = str(info.value)
    for frag in fragments:
        assert frag in msg, msg
    return msg


def test_valid_folder_loads(folder: Path, small: Dataset) -> None:
    ds = load_dataset(folder)
    assert ds.n_frames == small.n_frames == 15
    assert np.array_equal(ds.frame_t, small.frame_t)


# ---------------------------------------------------------------------------
# refusals
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name",
    [
        "dataset.yaml",
        "frames.csv",
        "detections.csv",
        "attitude.csv",
        "altitude.csv",
        "velocity.csv",
    ],
)
def test_missing_file(folder: Path, name: str) -> None:
    (folder / name).unlink()
    refused(folder, f"{name}: file is missing")


def test_detections_optional_on_request(folder: Path, small: Dataset, tmp_path: Path) -> None:
    """A dataset whose detections are still to be tracked from its images."""
    (folder / "detections.csv").unlink()
    refused(folder, "detections.csv: file is missing", "ivpose track")
    ds = load_dataset(folder, require_detections=False)
    assert len(ds.detections) == ds.n_frames
    assert all(len(ids) == 0 and uv.shape == (0, 2) for ids, uv in ds.detections)
    # a detections.csv that is there is still validated
    (folder / "detections.csv").write_text("frame,landmark_id,u,v\n0,99,1.0,2.0\n")
    with pytest.raises(DatasetError, match="unknown landmark id 99"):
        load_dataset(folder, require_detections=False)
    # the writer leaves it out (and removes a stale one) on request
    write_dataset(small, tmp_path / "w", detections=False)
    assert not (tmp_path / "w" / "detections.csv").exists()
    write_dataset(small, tmp_path / "w")
    write_dataset(small, tmp_path / "w", detections=False)
    assert not (tmp_path / "w" / "detections.csv").exists()
    assert load_dataset(tmp_path / "w", require_detections=False).n_frames == small.n_frames


@pytest.mark.parametrize(
    "name, header, problem",
    [
        ("frames.csv", "t", "missing column 'frame'"),
        ("frames.csv", "time,frame", "misnamed column 't'"),
        ("frames.csv", "frame,t", "misordered columns"),
        ("detections.csv", "frame,landmark,u,v", "misnamed column 'landmark_id'"),
        ("velocity.csv", "t,vx,vy,vz,wx,wz,wy", "misordered columns"),
        ("attitude.csv", "t,pitch,roll", "misordered columns"),
        ("altitude.csv", "t,Z", "misnamed column 'z'"),
    ],
)
def test_bad_header(folder: Path, name: str, header: str, problem: str) -> None:
    rows = lines(folder / name)
    if header.count(",") < rows[0].count(","):  # keep the field count consistent
        rows = [",".join(r.split(",")[: header.count(",") + 1]) for r in rows]
    rows[0] = header
    put_lines(folder / name, rows)
    refused(folder, f"{name} line 1", problem)


def test_header_not_on_first_data_line(folder: Path) -> None:
    rows = lines(folder / "altitude.csv")
    put_lines(folder / "altitude.csv", rows[1:2] + rows)
    refused(folder, "altitude.csv line 1", "misnamed column 't'")


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "NaN"])
def test_non_finite_value(folder: Path, value: str) -> None:
    set_cell(folder / "attitude.csv", 5, 2, value)
    refused(folder, "attitude.csv line 5", "NaN and infinite values are refused")


def test_non_finite_pixel(folder: Path) -> None:
    set_cell(folder / "detections.csv", 3, 3, "nan")
    refused(folder, "detections.csv line 3", "v is nan")


def test_not_a_number(folder: Path) -> None:
    set_cell(folder / "velocity.csv", 4, 1, "fast")
    refused(folder, "velocity.csv line 4", "vx 'fast' is not a number")


def test_wrong_field_count(folder: Path) -> None:
    rows = lines(folder / "altitude.csv")
    rows[6] += ",1.0"
    put_lines(folder / "altitude.csv", rows)
    refused(folder, "altitude.csv line 7", "3 fields, the header has 2")


def test_empty_value(folder: Path) -> None:
    set_cell(folder / "frames.csv", 3, 0, "")
    refused(folder, "frames.csv line 3", "empty value in column 't'")


def test_frame_t_not_increasing(folder: Path) -> None:
    rows = lines(folder / "frames.csv")
    rows[6], rows[7] = rows[7], rows[6]  # lines 7 and 8
    put_lines(folder / "frames.csv", rows)
    t7, t8 = rows[6].split(",")[0], rows[7].split(",")[0]
    refused(folder, "frames.csv line 8", f"t is not increasing ({t8} after {t7})")


@pytest.mark.parametrize("name", ["attitude.csv", "altitude.csv", "velocity.csv"])
def test_sensor_t_repeated(folder: Path, name: str) -> None:
    t = lines(folder / name)[9].split(",")[0]
    set_cell(folder / name, 11, 0, t)
    refused(folder, f"{name} line 11", "t is not increasing")


def test_groundtruth_t_not_increasing(folder: Path) -> None:
    set_cell(folder / "groundtruth.csv", 4, 0, "-1.0")
    refused(folder, "groundtruth.csv line 4", "t is not increasing")


def test_duplicate_frame(folder: Path) -> None:
    set_cell(folder / "frames.csv", 5, 1, "2")  # line 4 has frame 2
    refused(folder, "frames.csv line 5", "duplicate frame 2 (first at line 4)")


def test_negative_frame(folder: Path) -> None:
    set_cell(folder / "frames.csv", 2, 1, "-1")
    refused(folder, "frames.csv line 2", "frame -1 is negative")


def test_non_integer_frame(folder: Path) -> None:
    set_cell(folder / "frames.csv", 2, 1, "0.5")
    refused(folder, "frames.csv line 2", "frame '0.5' is not an integer")


def test_no_frames(folder: Path) -> None:
    put_lines(folder / "frames.csv", ["t,frame"])
    refused(folder, "frames.csv", "no frames")


def test_unknown_landmark_in_detections(folder: Path) -> None:
    set_cell(folder / "detections.csv", 4, 1, "99")
    refused(folder, "detections.csv line 4", "unknown landmark id 99")


def test_detection_of_unknown_frame(folder: Path) -> None:
    set_cell(folder / "detections.csv", 6, 0, "1234")
    refused(folder, "detections.csv line 6", "frame 1234 is not in frames.csv")


def test_duplicate_landmark_id(folder: Path) -> None:
    edit_yaml(folder, lambda d: d["landmarks"][2].update(id=d["landmarks"][0]["id"]))
    refused(folder, "dataset.yaml", "'landmarks[2].id'", "duplicate landmark id 1")


def test_landmark_missing_coordinate(folder: Path) -> None:
    edit_yaml(folder, lambda d: d["landmarks"][1].pop("z"))
    refused(folder, "dataset.yaml", "'landmarks[1].z'", "is missing")


@pytest.mark.parametrize("key", ["pixel", "landmark", "altitude", "attitude", "velocity"])
def test_negative_bound(folder: Path, key: str) -> None:
    edit_yaml(folder, lambda d: d["bounds"].update({key: -0.5}))
    refused(folder, "dataset.yaml", f"'bounds.{key}'", "is negative")


@pytest.mark.parametrize("key", ["angular_rate", "pixel"])
def test_missing_bound(folder: Path, key: str) -> None:
    edit_yaml(folder, lambda d: d["bounds"].pop(key))
    refused(folder, "dataset.yaml", f"'bounds.{key}'", "is missing")


def test_non_numeric_bound(folder: Path) -> None:
    edit_yaml(folder, lambda d: d["bounds"].update(velocity="big"))
    refused(folder, "dataset.yaml", "'bounds.velocity'", "is not a number")


@pytest.mark.parametrize("key", ["width", "fx", "cy", "T_robot_camera"])
def test_missing_camera_key(folder: Path, key: str) -> None:
    edit_yaml(folder, lambda d: d["camera"].pop(key))
    refused(folder, "dataset.yaml", f"'camera.{key}'", "is missing")


def test_missing_camera_translation(folder: Path) -> None:
    edit_yaml(folder, lambda d: d["camera"]["T_robot_camera"].pop("translation"))
    refused(folder, "'camera.T_robot_camera.translation'", "is missing")


def test_camera_rotation_not_orthonormal(folder: Path) -> None:
    edit_yaml(folder, lambda d: d["camera"]["T_robot_camera"].update(rotation=np.eye(3).tolist()))
    put = yaml.safe_load((folder / "dataset.yaml").read_text())
    put["camera"]["T_robot_camera"]["rotation"][0][0] = 2.0
    (folder / "dataset.yaml").write_text(yaml.safe_dump(put))
    refused(folder, "'camera.T_robot_camera.rotation'", "not a rotation matrix")


def test_bad_distortion_length(folder: Path) -> None:
    edit_yaml(folder, lambda d: d["camera"].update(distortion=[0.1, 0.0]))
    refused(folder, "'camera.distortion'", "expected (5,)")


def test_missing_section(folder: Path) -> None:
    edit_yaml(folder, lambda d: d.pop("landmarks"))
    refused(folder, "dataset.yaml key 'landmarks'", "is missing")


def test_malformed_yaml(folder: Path) -> None:
    text = (folder / "dataset.yaml").read_text().splitlines()
    text[3] = "  height: [480"
    (folder / "dataset.yaml").write_text("\n".join(text))
    msg = refused(folder, "dataset.yaml line", "malformed YAML")
    assert re.search(r"dataset.yaml line \d+", msg)


def test_yaml_not_a_mapping(folder: Path) -> None:
    (folder / "dataset.yaml").write_text("- just\n- a list\n")
    refused(folder, "dataset.yaml", "top level must be a mapping")


@pytest.mark.parametrize("value", ["ivpose-dataset/2", "ivpose/1", 1])
def test_wrong_format(folder: Path, value) -> None:
    edit_yaml(folder, lambda d: d.update(format=value))
    refused(folder, "dataset.yaml key 'format'", "expected 'ivpose-dataset/1'")


def test_missing_format(folder: Path) -> None:
    edit_yaml(folder, lambda d: d.pop("format"))
    refused(folder, "dataset.yaml key 'format'", "is missing")


def _drop_rows_before(path: Path, t_frame: float, window: float) -> None:
    rows = lines(path)
    keep = [rows[0]] + [
        r for r in rows[1:] if not t_frame - window < float(r.split(",")[0]) <= t_frame
    ]
    put_lines(path, keep)


@pytest.mark.parametrize("name", ["attitude.csv", "altitude.csv"])
def test_frame_without_sensor_row(folder: Path, small: Dataset, name: str) -> None:
    t5 = float(small.frame_t[5])
    _drop_rows_before(folder / name, t5, 0.06)
    refused(folder, "frames.csv line 7", f"no {name} row within 0.05 s", f"({name} line")


@pytest.mark.parametrize("t_frame, ok", [("0.71", True), ("0.7101", False)])
def test_sensor_row_50ms_limit(folder: Path, t_frame: str, ok: bool) -> None:
    """Frame 5 moved to ``t_frame``; attitude rows in (0.66, 0.72) removed."""
    set_cell(folder / "frames.csv", 7, 0, t_frame)
    rows = lines(folder / "attitude.csv")
    kept = [rows[0]] + [r for r in rows[1:] if not 0.66 < float(r.split(",")[0]) < 0.72]
    put_lines(folder / "attitude.csv", kept)
    if not ok:
        refused(folder, "frames.csv line 7", "no attitude.csv row within 0.05 s", "t=0.66")
        return
    ds = load_dataset(folder)
    row = next(r for r in kept[1:] if r.startswith("0.66,"))
    assert ds.sensor_prior(5)[1:] == tuple(float(x) for x in row.split(",")[1:])


def test_velocity_starts_after_first_frame(folder: Path) -> None:
    rows = lines(folder / "velocity.csv")
    put_lines(folder / "velocity.csv", [rows[0]] + rows[2:])
    refused(folder, "velocity.csv line 2", "after the first frame time", "frames.csv line 2")


def test_velocity_empty(folder: Path) -> None:
    put_lines(folder / "velocity.csv", ["t,vx,vy,vz,wx,wy,wz"])
    refused(folder, "velocity.csv", "no rows")


def test_empty_csv_file(folder: Path) -> None:
    (folder / "altitude.csv").write_text("# only a comment\n\n")
    refused(folder, "altitude.csv", "no header line")


# ---------------------------------------------------------------------------
# accepted extensions (meaning unchanged)
# ---------------------------------------------------------------------------


def test_blank_and_comment_lines_ignored(folder: Path, small: Dataset) -> None:
    for name in ("frames.csv", "detections.csv", "attitude.csv", "velocity.csv"):
        rows = lines(folder / name)
        put_lines(folder / name, ["# recorded by hand", "", rows[0], "  ", "# x", *rows[1:], ""])
    ds = load_dataset(folder)
    assert np.array_equal(ds.frame_t, small.frame_t)
    assert np.array_equal(ds.velocity, small.velocity)
    assert all(
        np.array_equal(a[1], b[1]) for a, b in zip(ds.detections, small.detections, strict=True)
    )


def test_line_numbers_count_skipped_lines(folder: Path) -> None:
    rows = lines(folder / "frames.csv")
    put_lines(folder / "frames.csv", ["# comment", "", *rows])
    set_cell(folder / "frames.csv", 6, 1, "-3")  # 4th data row
    refused(folder, "frames.csv line 6", "negative")


def test_extra_columns_and_keys_accepted(folder: Path, small: Dataset) -> None:
    rows = lines(folder / "altitude.csv")
    put_lines(folder / "altitude.csv", [rows[0] + ",sensor"] + [r + ",baro" for r in rows[1:]])
    edit_yaml(folder, lambda d: d.update(operator="jane"))
    edit_yaml(folder, lambda d: d["camera"].update(model="pinhole"))
    ds = load_dataset(folder)
    assert np.array_equal(ds.altitude, small.altitude)
    assert ds.extras["operator"] == "jane"


def test_optional_distortion_and_groundtruth(folder: Path) -> None:
    edit_yaml(folder, lambda d: d["camera"].pop("distortion"))
    (folder / "groundtruth.csv").unlink()
    ds = load_dataset(folder)
    assert np.array_equal(ds.camera.distortion, np.zeros(5))
    assert ds.groundtruth is None and ds.truth_at(0.5) is None


def test_utf8_bom_and_crlf(folder: Path, small: Dataset) -> None:
    path = folder / "frames.csv"
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes().replace(b"\n", b"\r\n"))
    assert np.array_equal(load_dataset(folder).frame_t, small.frame_t)


def test_numeric_yaml_string_bound(folder: Path) -> None:
    text = (folder / "dataset.yaml").read_text().replace("landmark: 0.001", "landmark: 1e-3")
    (folder / "dataset.yaml").write_text(text)
    assert load_dataset(folder).bounds.landmark == 0.001


# ---------------------------------------------------------------------------
# accessors
# ---------------------------------------------------------------------------


def test_sensor_prior_uses_row_at_frame_time(small: Dataset) -> None:
    for i in range(small.n_frames):
        t = small.frame_t[i]
        k = int(np.flatnonzero(small.attitude[:, 0] == t)[0])
        j = int(np.flatnonzero(small.altitude[:, 0] == t)[0])
        assert small.sensor_prior(i) == (small.altitude[j, 1], *small.attitude[k, 1:])


def test_sensor_prior_latest_before(folder: Path, small: Dataset) -> None:
    t3 = float(small.frame_t[3])  # 0.424; drop the row at 0.424 -> the one at 0.42
    rows = lines(folder / "altitude.csv")
    put_lines(folder / "altitude.csv", [r for r in rows if not r.startswith(f"{t3!r},")])
    ds = load_dataset(folder)
    z = ds.sensor_prior(3)[0]
    assert z == ds.altitude[np.flatnonzero(ds.altitude[:, 0] == 0.42)[0], 1]


def test_velocity_at_row_in_force(small: Dataset) -> None:
    v = small.velocity
    assert np.array_equal(small.velocity_at(v[3, 0]), v[3, 1:])
    assert np.array_equal(small.velocity_at((v[3, 0] + v[4, 0]) / 2), v[3, 1:])
    assert np.array_equal(small.velocity_at(v[4, 0] - 1e-12), v[3, 1:])
    assert np.array_equal(small.velocity_at(v[-1, 0] + 5.0), v[-1, 1:])
    with pytest.raises(ValueError):
        small.velocity_at(v[0, 0] - 0.001)


def _tiny(groundtruth: np.ndarray) -> Dataset:
    from ivpose.model.camera import Camera

    return Dataset(
        name="tiny",
        camera=Camera(640, 480, 600.0, 600.0, 319.5, 239.5),
        landmark_ids=np.array([1]),
        landmarks=np.zeros((1, 3)),
        bounds=Bounds(1.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        frame_t=np.array([0.0]),
        frame_ids=np.array([0]),
        detections=[(np.zeros(0, int), np.zeros((0, 2)))],
        attitude=np.zeros((1, 3)),
        altitude=np.zeros((1, 2)),
        velocity=np.zeros((1, 7)),
        groundtruth=groundtruth,
    )


def test_truth_at_unwraps_angles() -> None:
    gt = np.array([[0.0, 0, 0, 0, 0, 0, 3.1], [1.0, 2, 4, 6, 0, 0, -3.1]])
    ds = _tiny(gt)
    mid = ds.truth_at(0.5)
    assert np.allclose(mid[:3], [1, 2, 3])
    assert abs(abs(mid[5]) - np.pi) < 1e-12  # through pi, not through 0
    q = ds.truth_at(0.25)
    assert np.isclose(q[5], 3.1 + 0.25 * (2 * np.pi - 6.2))
    assert ds.truth_at(1.5) is None and ds.truth_at(-0.1) is None


def test_landmark_position(small: Dataset) -> None:
    assert np.array_equal(small.landmark_position(3), small.landmarks[2])
    with pytest.raises(KeyError):
        small.landmark_position(42)


# ---------------------------------------------------------------------------
# writing and round trips
# ---------------------------------------------------------------------------


def assert_same(a: Dataset, b: Dataset) -> None:
    assert a.name == b.name
    for f in ("width", "height", "fx", "fy", "cx", "cy"):
        assert getattr(a.camera, f) == getattr(b.camera, f)
    for f in ("distortion", "R_rc", "t_rc"):
        assert np.array_equal(getattr(a.camera, f), getattr(b.camera, f))
    assert a.bounds == b.bounds
    for f in ("landmark_ids", "landmarks", "frame_t", "frame_ids", "attitude", "altitude"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
    assert np.array_equal(a.velocity, b.velocity)
    assert (a.groundtruth is None) == (b.groundtruth is None)
    if a.groundtruth is not None:
        assert np.array_equal(a.groundtruth, b.groundtruth)
    assert len(a.detections) == len(b.detections)
    for (ia, ua), (ib, ub) in zip(a.detections, b.detections, strict=True):
        assert np.array_equal(ia, ib) and np.array_equal(ua, ub)
    assert a.extras == b.extras
    assert [a.frame_text(i) for i in range(a.n_frames)] == [
        b.frame_text(i) for i in range(b.n_frames)
    ]


@pytest.mark.parametrize("scenario, duration", [("paper", None), ("distorted", 6.0)])
def test_round_trip(tmp_path: Path, scenario: str, duration: float | None) -> None:
    ds0 = simulate(scenario, seed=3, duration=duration)
    write_dataset(ds0, tmp_path / "a")
    ds1 = load_dataset(tmp_path / "a")
    write_dataset(ds1, tmp_path / "b")
    ds2 = load_dataset(tmp_path / "b")
    assert_same(ds0, ds1)
    assert_same(ds1, ds2)
    assert ds1.frame_t_text == ds0.frame_t_text
    assert ds1.frame_t_text[:3] == ["0.000", "0.141", "0.283"]
    for name in ("dataset.yaml", "frames.csv", "detections.csv", "velocity.csv"):
        assert filecmp.cmp(tmp_path / "a" / name, tmp_path / "b" / name, shallow=False)


def test_frame_text_preserved_as_written(folder: Path) -> None:
    rows = lines(folder / "frames.csv")
    rows[1] = "0.0000," + rows[1].split(",")[1]  # same float, different text
    put_lines(folder / "frames.csv", rows)
    ds = load_dataset(folder)
    assert ds.frame_t_text[0] == "0.0000"
    write_dataset(ds, folder.parent / "again")
    assert lines(folder.parent / "again" / "frames.csv")[1].startswith("0.0000,")


def test_write_refuses_invalid_and_writes_nothing(tmp_path: Path, small: Dataset) -> None:
    bad = simulate("paper-clean", duration=2.0)
    bad.velocity = bad.velocity[1:]  # first velocity row after the first frame
    with pytest.raises(DatasetError, match="velocity.csv line 2"):
        write_dataset(bad, tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


def test_write_over_existing_folder(tmp_path: Path, small: Dataset) -> None:
    dest = tmp_path / "flight"
    write_dataset(small, dest)
    (dest / "notes.txt").write_text("keep me")
    no_truth = simulate("paper-clean", duration=1.0)
    no_truth.groundtruth = None
    write_dataset(no_truth, dest)
    assert (dest / "notes.txt").read_text() == "keep me"
    assert not (dest / "groundtruth.csv").exists()  # stale file of the old dataset removed
    assert load_dataset(dest).n_frames == no_truth.n_frames
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flight"]


def test_failed_write_leaves_existing_folder_untouched(tmp_path: Path, small: Dataset) -> None:
    dest = tmp_path / "flight"
    write_dataset(small, dest)
    before = {p.name: p.read_bytes() for p in dest.iterdir()}
    bad = simulate("paper-clean", duration=1.0)
    bad.bounds = Bounds(-1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(DatasetError, match="bounds.pixel"):
        write_dataset(bad, dest)
    assert {p.name: p.read_bytes() for p in dest.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flight"]


def test_truth_at_follows_replaced_groundtruth() -> None:
    ds = _tiny(np.array([[0.0, 0, 0, 0, 0, 0, 0], [1.0, 2, 0, 0, 0, 0, 0]]))
    assert ds.truth_at(0.5)[0] == 1.0
    ds.groundtruth = np.array([[0.0, 10, 0, 0, 0, 0, 0], [1.0, 20, 0, 0, 0, 0, 0]])
    assert ds.truth_at(0.5)[0] == 15.0


def test_extras_not_yaml_writes_nothing(tmp_path: Path) -> None:
    ds = simulate("paper-clean", duration=1.0)
    ds.extras = {"handle": object()}
    with pytest.raises(DatasetError, match="extras cannot be written as YAML"):
        write_dataset(ds, tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


def test_not_a_folder(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="dataset folder not found"):
        load_dataset(tmp_path / "nowhere")


# ---------------------------------------------------------------------------
# plausibility rules: data the syntax allows but no real flight produces
# ---------------------------------------------------------------------------

TIMED = ("frames.csv", "attitude.csv", "altitude.csv", "velocity.csv", "groundtruth.csv")


def map_times(folder: Path, change, names=TIMED) -> None:
    """Rewrite the ``t`` column (first) of the given files with ``change(float) -> text``."""
    for name in names:
        rows = lines(folder / name)
        out = [rows[0]]
        for row in rows[1:]:
            cells = row.split(",")
            cells[0] = change(float(cells[0]))
            out.append(",".join(cells))
        put_lines(folder / name, out)


def test_relative_nanoseconds_refused(folder: Path) -> None:
    map_times(folder, lambda t: str(round(t * 1e9)))
    refused(folder, "frames.csv line 3", "median spacing", "looks like nanoseconds: divide by 1e9")


def test_absolute_nanoseconds_refused(folder: Path) -> None:
    map_times(folder, lambda t: str(1_700_000_000_000_000_000 + round(t * 1e9)))
    refused(folder, "frames.csv line 3", "looks like nanoseconds: divide by 1e9")


def test_absolute_nanoseconds_single_frame_refused(folder: Path) -> None:
    put_lines(folder / "frames.csv", lines(folder / "frames.csv")[:2])
    map_times(folder, lambda t: str(1_700_000_000_000_000_000 + round(t * 1e9)), ["frames.csv"])
    refused(folder, "frames.csv line 2", "more than 1e+11 s", "nanoseconds", "divide by 1e9")


def test_relative_microseconds_refused(folder: Path) -> None:
    map_times(folder, lambda t: str(round(t * 1e6)))
    refused(folder, "frames.csv line 3", "looks like microseconds: divide by 1e6")


def test_sensor_stream_in_nanoseconds_refused(folder: Path) -> None:
    """Frames in seconds, velocity in ns: its first row would be used for the whole flight."""
    map_times(folder, lambda t: str(round(t * 1e9)), ["velocity.csv"])
    refused(folder, "velocity.csv line 3", "sensor stream", "looks like nanoseconds")


def test_unix_time_in_seconds_accepted(folder: Path, small: Dataset) -> None:
    map_times(folder, lambda t: repr(t + 1.7e9))
    ds = load_dataset(folder)
    assert np.array_equal(ds.frame_t, small.frame_t + 1.7e9)


def test_mirrored_camera_rotation_refused(folder: Path) -> None:
    mirrored = [[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]  # orthonormal, det -1
    edit_yaml(folder, lambda d: d["camera"]["T_robot_camera"].update(rotation=mirrored))
    refused(folder, "'camera.T_robot_camera.rotation'", "determinant -1", "mirrored")


def test_attitude_in_degrees_refused(tmp_path: Path) -> None:
    ds = simulate("paper-clean", duration=20.0)
    ds.attitude[:, 1:] = np.degrees(ds.attitude[:, 1:])
    folder = tmp_path / "deg"
    with pytest.raises(DatasetError, match="degrees"):
        write_dataset(ds, folder)  # validated by load_dataset: refused, nothing written
    assert not folder.exists()


@pytest.mark.parametrize("col, value, name", [(1, "175.0", "roll"), (2, "2.5", "pitch")])
def test_attitude_outside_angle_range_refused(folder: Path, col: int, value: str, name: str):
    set_cell(folder / "attitude.csv", 5, col, value)
    refused(folder, "attitude.csv line 5", f"{name} {value} is outside", "degrees")


def test_roll_at_pi_within_bound_accepted(folder: Path) -> None:
    set_cell(folder / "attitude.csv", 5, 1, "3.1425")  # pi + 9e-5, bound 0.002
    set_cell(folder / "attitude.csv", 6, 2, "-1.5717")  # -pi/2 - 9e-4
    load_dataset(folder)


@pytest.mark.parametrize("key", ["pixel", "altitude", "attitude"])
def test_zero_bound_refused(folder: Path, key: str) -> None:
    edit_yaml(folder, lambda d: d["bounds"].update({key: 0.0}))
    refused(folder, f"'bounds.{key}'", "is 0, which no real sensor meets")


def test_zero_landmark_and_velocity_bounds_accepted(folder: Path) -> None:
    edit_yaml(folder, lambda d: d["bounds"].update(landmark=0, velocity=0, angular_rate=0))
    b = load_dataset(folder).bounds
    assert b.landmark == b.velocity == b.angular_rate == 0.0


def test_detection_far_outside_image_refused(folder: Path) -> None:
    set_cell(folder / "detections.csv", 4, 2, "-5000")
    set_cell(folder / "detections.csv", 4, 3, "99999")
    refused(folder, "detections.csv line 4", "(-5000, 99999) is outside the 640x480 image")


@pytest.mark.parametrize(
    "col, value, ok",
    [(2, "-4.9", True), (2, "-5.1", False), (3, "483.9", True), (3, "484.1", False)],
)
def test_detection_outside_image_limit(folder: Path, col: int, value: str, ok: bool) -> None:
    """The image is [-0.5, 639.5] x [-0.5, 479.5]; the pixel bound is 4.5."""
    set_cell(folder / "detections.csv", 6, col, value)
    if ok:
        load_dataset(folder)
    else:
        refused(folder, "detections.csv line 6", "by more than bounds.pixel (4.5 px)")


def _table_or_error(read, path: Path, expected, keep_extra: bool, required: set[str]):
    try:
        t = read(path, expected, keep_extra, required)
    except DatasetError as exc:
        return str(exc)
    return t.name, t.columns, t.lines


def test_column_reader_matches_the_csv_module_on_plain_files(tmp_path: Path) -> None:
    """Same table, or the same first error (file, line, message), as the line-by-line reader."""
    from ivpose.io.dataset import _read_plain_table, _read_with_csv

    rng = np.random.default_rng(7)
    expected = ("t", "a", "b")
    cells = ["1", "2.5", "", " ", " 3 ", "x", "-0", "1e3"]
    n_errors = 0
    for trial in range(300):
        header = ["t", "a", "b"] + (["extra"] if trial % 3 == 0 else [])
        if trial % 17 == 0:
            header = ["t", "b", "a"]
        out = ["# comment", ",".join(header)]
        for _ in range(int(rng.integers(0, 6))):
            width = len(header) + (int(rng.integers(-1, 2)) if rng.random() < 0.15 else 0)
            out.append(",".join(str(rng.choice(cells)) for _ in range(max(width, 1))))
            if rng.random() < 0.1:
                out.append("   ")
        path = tmp_path / f"f{trial}.csv"
        path.write_text("\n".join(out) + "\n", encoding="utf-8")
        required = {"t", "a"} if trial % 2 else set(expected)
        keep = trial % 4 == 1
        fast = _table_or_error(_read_plain_table, path, expected, keep, required)
        slow = _table_or_error(_read_with_csv, path, expected, keep, required)
        assert fast == slow, path.read_text()
        n_errors += isinstance(slow, str)
    assert 30 < n_errors < 270  # both outcomes were exercised
    # quoted fields are left to the csv module
    path = tmp_path / "quoted.csv"
    path.write_text('t,a,b\n1,"2",3\n', encoding="utf-8")
    assert _read_plain_table(path, expected, False, set(expected)) is None
