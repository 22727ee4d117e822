"""Fiducial markers in the loop: the guaranteed check, corner constraints, render, track, run."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from ivpose.cli import app
from ivpose.estimation.estimator import EstimatorConfig, run_flight
from ivpose.estimation.frame import prior_box
from ivpose.evaluation.score import contains
from ivpose.evaluation.tracking import detection_errors, error_quantiles
from ivpose.io.dataset import load_dataset, write_dataset
from ivpose.sim.render import true_marker_set, write_flight_images
from ivpose.sim.simulate import simulate, simulate_with_truth
from ivpose.vision.markers import MarkerDetections, check_markers
from ivpose.vision.track import track
from tests.estimation.test_frame import SimFrame, check_frame, small_prior


@pytest.fixture(scope="module")
def flight():
    """Synthetic marker detections (within the bounds) of a short clean flight."""
    return simulate_with_truth("paper-clean", seed=2, duration=20.0, markers="aruco")


def _frame(ds, i: int) -> MarkerDetections:
    ids, uv = ds.detections[i]
    return MarkerDetections(ids[::4] // 1000, uv.reshape(-1, 4, 2))


def _box(ds, truth, i: int, dxy: float = 0.05, dyaw: float = np.deg2rad(1.0)):
    """A pose box that contains the truth of frame ``i`` (its sensor prior, x, y, yaw narrowed)."""
    z, roll, pitch = ds.sensor_prior(i)
    lo, hi = prior_box(z, roll, pitch, ds.bounds.altitude, ds.bounds.attitude)
    pose = truth.frame_pose[i]
    lo[[0, 1, 5]] = pose[[0, 1, 5]] - [dxy, dxy, dyaw]
    hi[[0, 1, 5]] = pose[[0, 1, 5]] + [dxy, dxy, dyaw]
    return lo, hi


def test_markers_within_their_bounds_pass(flight) -> None:
    ds, truth = flight
    for i in range(0, ds.n_frames, 9):
        lo, hi = _box(ds, truth, i)
        found = _frame(ds, i)
        chk = check_markers(ds.camera, ds.landmark_map, ds.markers, ds.bounds, found, lo, hi)
        assert chk.n_used == len(found.ids) and chk.n_faulty == 0
        assert np.array_equal(np.sort(chk.ids), np.sort(ds.detections[i][0]))


def test_check_never_refuses_a_marker_within_its_bounds(flight) -> None:
    """Soundness by sampling: corners and pixels at random inside their bounds, random boxes."""
    ds, truth = flight
    rng = np.random.default_rng(0)
    b = ds.bounds
    for _ in range(60):
        i = int(rng.integers(ds.n_frames))
        pose = truth.frame_pose[i]
        lo, hi = _box(ds, truth, i, rng.uniform(0.002, 0.3), np.deg2rad(rng.uniform(0.05, 5.0)))
        shift = rng.uniform(-1, 1, 3) * (hi - lo)[[0, 1, 5]] / 2  # truth anywhere in the box
        lo[[0, 1, 5]] += shift
        hi[[0, 1, 5]] += shift
        ids = ds.detections[i][0]
        corners = ds.landmark_map.positions(ids) + rng.uniform(-1, 1, (len(ids), 3)) * b.landmark
        sign = rng.choice([-1.0, 1.0], (len(ids), 2))
        uv = ds.camera.project(pose, corners) + sign * b.pixel * rng.uniform(
            0.9, 1.0, (len(ids), 2)
        )
        found = MarkerDetections(ids[::4] // 1000, uv.reshape(-1, 4, 2))
        chk = check_markers(ds.camera, ds.landmark_map, ds.markers, b, found, lo, hi)
        assert chk.n_faulty == 0, chk.rejections


def test_misread_unknown_and_duplicate_ids_are_not_used(flight) -> None:
    ds, truth = flight
    i = next(k for k in range(ds.n_frames) if len(ds.detections[k][0]) >= 16)
    lo, hi = _box(ds, truth, i)
    found = _frame(ds, i)
    swapped = found.ids.copy()
    swapped[[0, 1]] = swapped[[1, 0]]  # two ids misread as each other
    chk = check_markers(
        ds.camera, ds.landmark_map, ds.markers, ds.bounds,
        MarkerDetections(swapped, found.corners), lo, hi,
    )  # fmt: skip
    assert chk.n_faulty == 2 and chk.n_used == len(found.ids) - 2
    assert {r["reason"] for r in chk.rejections} == {"domain"}
    assert "outside its box" in chk.rejections[0]["detail"]
    ids = np.concatenate([found.ids, [40, found.ids[2]]])  # 40: not a marker of the dataset
    corners = np.concatenate([found.corners, found.corners[:1], found.corners[2:3]])
    chk = check_markers(
        ds.camera, ds.landmark_map, ds.markers, ds.bounds, MarkerDetections(ids, corners), lo, hi
    )
    assert chk.n_unknown == 1 and chk.n_duplicate == 2 and chk.n_faulty == 0
    assert chk.n_used == len(found.ids) - 1
    assert not np.isin(1000 * found.ids[2] + np.arange(4), chk.ids).any()


def test_four_corners_together_catch_what_single_boxes_miss(flight) -> None:
    """A marker whose corners each fit their box but not one common pose is refused."""
    ds, truth = flight
    i = next(k for k in range(ds.n_frames) if len(ds.detections[k][0]) >= 16)
    lo, hi = _box(ds, truth, i, dxy=0.3, dyaw=np.deg2rad(3.0))
    found = _frame(ds, i)
    c = found.corners[:1].copy()
    centre = c[0].mean(axis=0)
    c[0] = centre + 1.6 * (c[0] - centre)  # the marker seen 60 % larger than it can be
    chk = check_markers(
        ds.camera, ds.landmark_map, ds.markers, ds.bounds,
        MarkerDetections(found.ids[:1], c), lo, hi,
    )  # fmt: skip
    assert chk.n_faulty == 1, chk
    assert chk.rejections[0]["detail"].startswith("its four corners")  # each box alone passes


def test_corner_constraints_are_sound_by_sampling(flight) -> None:
    """Truth and sampled feasible poses are inside the domain of a marker frame."""
    ds, truth = flight
    rng = np.random.default_rng(4)
    for i in (3, 40, 90, 130):
        ids, uv = ds.detections[i]
        z, roll, pitch = ds.sensor_prior(i)
        lo, hi = prior_box(z, roll, pitch, ds.bounds.altitude, ds.bounds.attitude)
        fr = SimFrame(
            ds.camera, ds.landmark_map.positions(ids), uv, truth.frame_pose[i], ds.bounds, lo, hi
        )
        out = check_frame(rng, fr, *small_prior(rng, fr), n_samples=1500)
        assert out["bounded"] and out["n_feasible"] > 0


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """A short rendered marker flight, tracked with the aruco detector."""
    root = tmp_path_factory.mktemp("markers")
    ds = simulate("paper-clean", seed=7, duration=4.0, markers="apriltag")
    write_dataset(ds, root / "ds")
    write_flight_images(ds, root / "ds" / "images", seed=7)
    result = track(root / "ds" / "images", root / "ds", kind="aruco")
    return root, result


def test_render_track_run_contains_the_truth(rendered) -> None:
    root, result = rendered
    s = result.summary()
    assert s["faults"] == 0 and s["unknown_markers"] == 0 and s["faulty_markers"] == 0
    assert s["markers"] >= 3 * s["frames"] and s["corners"] == 4 * s["markers"]
    q = error_quantiles(detection_errors(result.dataset), result.dataset.bounds.pixel)
    assert q["wrong"] == 0 and q["within_bound"] == 1.0 and q["median"] < 0.6
    ds = load_dataset(root / "ds")
    assert ds.markers.dictionary == "DICT_APRILTAG_36h11"
    for (ids, _), (ids2, _) in zip(ds.detections, result.dataset.detections, strict=True):
        assert np.array_equal(ids, ids2)
    epochs, stats = run_flight(ds, EstimatorConfig(predict_rate=10.0))
    assert stats.n_faults == 0
    for e in epochs:
        assert e.status == "ok" and contains(e.lo, e.hi, ds.truth_at(e.t)), (e.t, e.kind)
    assert true_marker_set(ds).ids.tolist() == ds.markers.ids.tolist()


def test_cli_refuses_aruco_without_markers_and_unknown_options(tmp_path) -> None:
    runner = CliRunner()
    ds = simulate("paper-clean", duration=1.0)
    write_dataset(ds, tmp_path / "sq")
    write_flight_images(ds, tmp_path / "sq" / "images")
    before = (tmp_path / "sq" / "detections.csv").read_bytes()
    res = runner.invoke(
        app, ["track", str(tmp_path / "sq" / "images"), "--dataset", str(tmp_path / "sq"),
              "--detector", "aruco", "--quiet"],
    )  # fmt: skip
    assert res.exit_code == 2 and "no 'markers' section" in res.output.replace("\n", "")
    res = runner.invoke(
        app, ["track", str(tmp_path / "sq" / "images"), "--dataset", str(tmp_path / "sq"),
              "--detector", "blobs", "--quiet"],
    )  # fmt: skip
    assert res.exit_code == 2 and "blobs" in res.output
    assert (tmp_path / "sq" / "detections.csv").read_bytes() == before
    res = runner.invoke(
        app, ["simulate", "paper-clean", "--out", str(tmp_path / "m"), "--markers", "qr"]
    )
    assert res.exit_code == 2 and "unknown marker kind" in res.output
    assert not (tmp_path / "m").exists()
