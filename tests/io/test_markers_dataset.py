"""The ``markers:`` extension of dataset.yaml: expansion into corners, round trip, refusals."""

from __future__ import annotations

import filecmp
import shutil
from pathlib import Path

import numpy as np
import pytest

from ivpose.io.dataset import DatasetError, load_dataset, write_dataset
from ivpose.model.flight import Dataset
from ivpose.sim.simulate import simulate
from tests.io.test_dataset import edit_yaml, refused


@pytest.fixture(scope="module")
def small() -> Dataset:
    """2 s of the clean paper flight with ArUco markers (6 markers, 24 corner landmarks)."""
    return simulate("paper-clean", duration=2.0, markers="aruco")


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory, small: Dataset) -> Path:
    path = tmp_path_factory.mktemp("template") / "flight"
    write_dataset(small, path)
    return path


@pytest.fixture
def folder(tmp_path: Path, template: Path) -> Path:
    return Path(shutil.copytree(template, tmp_path / "flight"))


def test_markers_expand_into_corner_landmarks(folder: Path, small: Dataset) -> None:
    ds = load_dataset(folder)
    assert ds.markers is not None and ds.markers.dictionary == "DICT_4X4_50"
    assert ds.markers.ids.tolist() == [1, 2, 3, 4, 5, 6]
    assert ds.landmark_ids.tolist() == [1000 * m + k for m in range(1, 7) for k in range(4)]
    assert np.array_equal(ds.landmarks, small.landmarks)  # bit for bit
    assert np.array_equal(ds.landmark_map.positions([3002])[0], ds.markers.corner_points()[10])
    n = sum(len(ids) for ids, _ in ds.detections)
    assert n > 0 and n % 4 == 0  # whole markers only
    assert all(np.isin(ids, ds.landmark_ids).all() for ids, _ in ds.detections)


def test_round_trip_is_byte_identical(folder: Path, tmp_path: Path) -> None:
    ds = load_dataset(folder)
    write_dataset(ds, tmp_path / "again")
    for name in ("dataset.yaml", "detections.csv", "frames.csv"):
        assert filecmp.cmp(folder / name, tmp_path / "again" / name, shallow=False), name
    text = (folder / "dataset.yaml").read_text()
    assert "landmarks: []" in text  # corners are derived, never written as point landmarks


def test_point_landmarks_and_markers_together(folder: Path) -> None:
    edit_yaml(folder, lambda d: d["landmarks"].append({"id": 7, "x": 1.0, "y": 2.0, "z": 0.5}))
    ds = load_dataset(folder)
    assert ds.landmark_ids[0] == 7 and len(ds.landmark_ids) == 25
    out = folder.parent / "out"
    write_dataset(ds, out)
    again = load_dataset(out)
    assert np.array_equal(again.landmark_ids, ds.landmark_ids)
    assert np.array_equal(again.landmarks, ds.landmarks)


def test_writer_refuses_edited_corner_positions(small: Dataset, tmp_path: Path) -> None:
    import dataclasses

    moved = small.landmarks.copy()
    moved[5, 0] += 0.01
    with pytest.raises(DatasetError, match="landmark 2001 is a corner of marker 2"):
        write_dataset(dataclasses.replace(small, landmarks=moved), tmp_path / "x")
    assert not (tmp_path / "x").exists()


def test_unknown_dictionary(folder: Path) -> None:
    edit_yaml(folder, lambda d: d["markers"].update(dictionary="DICT_4x4_50"))
    refused(folder, "dataset.yaml key 'markers.dictionary'", "unknown dictionary", "DICT_4X4_50")
    edit_yaml(folder, lambda d: d["markers"].update(dictionary="TAG_FAMILY_X"))
    refused(folder, "markers.dictionary", "unknown dictionary 'TAG_FAMILY_X'", "cv2.aruco")


def test_duplicate_marker_id(folder: Path) -> None:
    edit_yaml(folder, lambda d: d["markers"]["items"][3].update(id=2))
    refused(folder, "key 'markers.items[3].id'", "duplicate marker id 2", "markers.items[1]")


def test_corner_ids_clash_with_point_landmark(folder: Path) -> None:
    edit_yaml(folder, lambda d: d["landmarks"].append({"id": 3002, "x": 1, "y": 2, "z": 0.5}))
    refused(folder, "key 'markers.items[2].id'", "clash with landmark id 3002", "landmarks[0]")


def test_marker_id_outside_the_dictionary(folder: Path) -> None:
    edit_yaml(folder, lambda d: d["markers"]["items"][0].update(id=50))
    refused(folder, "markers.items[0].id", "not in DICT_4X4_50", "0..49")


def test_geometry_bound_must_be_covered_by_the_landmark_bound(folder: Path) -> None:
    edit_yaml(folder, lambda d: d["markers"].update(geometry_bound=0.002))
    refused(folder, "key 'markers.geometry_bound'", "larger than bounds.landmark", "raise")


@pytest.mark.parametrize(
    "key, value, fragments",
    [
        ("up", [-0.5, 0.1, 0.0], ("markers.items[0].up", "parallel")),
        ("normal", [0, 0, 0], ("markers.items[0].normal", "zero")),
        ("centre", [1, 2], ("markers.items[0].centre", "shape")),
        ("centre", [1, 2, float("nan")], ("markers.items[0].centre", "NaN")),
    ],
)
def test_bad_marker_pose(folder: Path, key: str, value, fragments) -> None:
    edit_yaml(folder, lambda d: d["markers"]["items"][0].update({key: value}))
    refused(folder, *fragments)


@pytest.mark.parametrize("key", ["dictionary", "side", "geometry_bound", "items"])
def test_missing_marker_key(folder: Path, key: str) -> None:
    edit_yaml(folder, lambda d: d["markers"].pop(key))
    refused(folder, f"markers.{key}'", "missing")


def test_non_positive_side(folder: Path) -> None:
    edit_yaml(folder, lambda d: d["markers"].update(side=0.0))
    refused(folder, "markers.side", "positive")


def test_detection_of_an_unknown_corner(folder: Path) -> None:
    path = folder / "detections.csv"
    rows = path.read_text().splitlines()
    cells = rows[1].split(",")
    cells[1] = "9003"
    rows[1] = ",".join(cells)
    path.write_text("\n".join(rows) + "\n")
    refused(folder, "detections.csv line 2", "unknown landmark id 9003", "marker corners")
