"""Simulator: kinematics, projection, error statistics, bounds, CLI."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from typer.testing import CliRunner

from ivpose.cli import app
from ivpose.io.dataset import load_dataset
from ivpose.model.camera import euler_rates, euler_zyx_to_matrix
from ivpose.model.flight import Dataset
from ivpose.sim.simulate import (
    ALTITUDE_BOUNDS,
    CAMERAS,
    SCENARIOS,
    SimTruth,
    flight_state,
    simulate,
    simulate_with_truth,
)


@pytest.fixture(scope="module")
def paper() -> tuple[Dataset, SimTruth]:
    return simulate_with_truth("paper", seed=0)


@pytest.fixture(scope="module")
def clean() -> tuple[Dataset, SimTruth]:
    return simulate_with_truth("paper-clean", seed=1)


def pixel_errors(ds: Dataset) -> np.ndarray:
    """Measured minus true pixels from the dataset alone (truth rows + true landmarks)."""
    true_lm = {d["id"]: [d["x"], d["y"], d["z"]] for d in ds.extras["simulation"]["true_landmarks"]}
    gt_t = ds.groundtruth[:, 0]
    out = []
    for i, (ids, uv) in enumerate(ds.detections):
        if len(ids) == 0:
            continue
        k = int(np.flatnonzero(gt_t == ds.frame_t[i])[0])  # a truth row at every frame time
        pts = np.array([true_lm[int(j)] for j in ids])
        out.append(uv - ds.camera.project(ds.groundtruth[k, 1:], pts))
    return np.concatenate(out)


def test_paper_flight_shape(paper) -> None:
    ds, truth = paper
    assert ds.n_frames == 545
    assert ds.frame_t[0] == 0.0 and 76.8 < ds.frame_t[-1] < 77.0
    assert abs(ds.n_frames / 77.0 - 7.08) < 0.01
    assert len(ds.landmark_ids) == 6
    for arr in (ds.attitude, ds.altitude, ds.groundtruth):  # 100 Hz plus every frame time
        assert set(ds.frame_t) <= set(arr[:, 0])
        assert len(arr) >= 7701
    assert np.allclose(np.diff(ds.velocity[:, 0]), 0.01)
    pose = truth.fine.pose
    assert pose[:, 2].max() - pose[:, 2].min() > 0.8  # takeoff and landing
    assert pose[:, 1].min() < -2.9  # 3 m lateral move
    assert abs(np.degrees(pose[:, 5].max()) - 50.0) < 2.0  # 50 deg rotation
    assert np.abs(pose[-1, :2]).max() < 0.1  # home again
    tilt = np.degrees(np.abs(pose[:, 3:5]).max())
    assert 1.0 < tilt < 6.0  # a few degrees
    counts = np.array([len(ids) for ids, _ in ds.detections])
    assert counts.min() >= 3 and counts.mean() > 4.5  # most landmarks, most of the time


def test_kinematics_integrate_to_truth(paper) -> None:
    """Integrating the true body velocity and rates reproduces the true pose."""
    fine = paper[1].fine
    t = fine.t
    vw = np.column_stack([fine.v_b, fine.w_b])  # on the 1 kHz grid t = k / 1000

    def rhs(s: float, q: np.ndarray) -> np.ndarray:
        k = min(int(s * 1000.0), len(t) - 2)
        f = s * 1000.0 - k
        u = vw[k] * (1.0 - f) + vw[k + 1] * f  # linear interpolation of the fine truth
        return np.concatenate([euler_zyx_to_matrix(*q[3:]) @ u[:3], euler_rates(q[3], q[4], u[3:])])

    check = np.arange(0, len(t), 500)
    sol = solve_ivp(rhs, (0.0, t[-1]), fine.pose[0], t_eval=t[check], rtol=1e-9, atol=1e-10,
                    max_step=0.05)  # fmt: skip
    assert sol.success
    err = np.abs(sol.y.T - fine.pose[check])
    assert err[:, :3].max() < 1e-3  # mm
    assert err[:, 3:].max() < 1e-3  # mrad


def test_velocity_is_body_frame_derivative() -> None:
    t = np.array([14.0, 14.0 + 1e-6, 29.5, 29.5 + 1e-6, 45.0, 45.0 + 1e-6])
    s = flight_state(t)
    for a in (0, 2, 4):
        d = (s.pose[a + 1] - s.pose[a]) / 1e-6
        R = euler_zyx_to_matrix(*s.pose[a, 3:])
        assert np.allclose(d[:3], R @ s.v_b[a], atol=1e-5)
        assert np.allclose(d[3:], euler_rates(s.pose[a, 3], s.pose[a, 4], s.w_b[a]), atol=1e-5)


def test_groundtruth_rows_are_the_truth(paper) -> None:
    ds, truth = paper
    ms = np.round(ds.groundtruth[:, 0] * 1000).astype(int)
    assert np.array_equal(ds.groundtruth[:, 1:4], truth.fine.pose[ms, :3])
    assert np.allclose(ds.groundtruth[:, 4:], truth.fine.pose[ms, 3:], atol=1e-12)


@pytest.mark.parametrize("scenario", ["paper", "distorted"])
def test_projection_matches_opencv(scenario: str) -> None:
    ds, truth = simulate_with_truth(scenario, duration=20.0)
    cam = ds.camera
    n = 0
    for i, (ids, uv) in enumerate(ds.detections):
        if len(ids) == 0:
            continue
        R_cw, t_cw = cam.camera_pose_world(truth.frame_pose[i])
        pts = truth.landmarks[ids - 1]
        ref, _ = cv2.projectPoints(pts, cv2.Rodrigues(R_cw)[0], t_cw, cam.K, cam.distortion)
        ref = ref.reshape(-1, 2)
        assert np.allclose(truth.uv_true[i], ref, rtol=1e-9, atol=0.0)
        assert np.array_equal(uv, truth.uv_true[i] + truth.uv_error[i])
        assert cam.in_image(truth.uv_true[i]).all()
        n += len(ids)
    assert n > 100
    if scenario == "distorted":
        assert cam.has_distortion and len(ds.landmark_ids) == 10
        assert not np.allclose(cam.R_rc, SCENARIOS["paper"].camera.R_rc)


def test_only_visible_landmarks_detected(paper) -> None:
    ds, truth = paper
    cam = ds.camera
    for i in range(0, ds.n_frames, 7):
        uv = cam.project(truth.frame_pose[i], truth.landmarks)
        p_c = cam.world_to_camera(truth.frame_pose[i], truth.landmarks)
        visible = np.flatnonzero(cam.in_image(uv, 10.0) & (p_c[:, 2] > 0.1)) + 1
        assert np.array_equal(np.sort(ds.detections[i][0]), visible)


def test_paper_tracking_error_statistics(paper) -> None:
    ds, truth = paper
    err = pixel_errors(ds)
    assert np.allclose(err, np.concatenate([e for e in truth.uv_error if len(e)]), atol=1e-9)
    size = np.abs(err).max(axis=1)
    within = float(np.mean(size <= ds.bounds.pixel))
    assert 0.97 <= within <= 0.99
    faults = ds.extras["injected_faults"]
    assert len(faults) == int(np.sum(size > ds.bounds.pixel))  # every out-of-bound one recorded
    bursts = [f for f in faults if f["kind"] == "burst"]
    outliers = [f for f in faults if f["kind"] == "outlier"]
    assert all(20.0 <= f["error"] < 60.0 for f in bursts)
    assert all(5.0 <= f["error"] < 10.0 for f in outliers)
    assert 0.005 < len(outliers) / len(size) < 0.03
    starts = [b["t"] for b in ds.extras["simulation"]["bursts"]]
    assert any(15.5 <= s <= 17.0 for s in starts) and any(19.5 <= s <= 21.0 for s in starts)
    assert len(starts) == 6
    for b in ds.extras["simulation"]["bursts"]:  # one landmark, a few consecutive frames
        hits = [f for f in bursts if f["landmark_id"] == b["landmark_id"] and f["t"] >= b["t"]]
        frames = sorted(f["frame"] for f in hits)[: b["frames"]]
        assert 2 <= len(frames) <= 5 and frames == list(range(frames[0], frames[0] + len(frames)))


def test_injected_faults_match_detections(paper) -> None:
    ds, _ = paper
    for f in ds.extras["injected_faults"][::5]:
        i = int(np.flatnonzero(ds.frame_ids == f["frame"])[0])
        assert ds.frame_t[i] == f["t"]
        assert f["landmark_id"] in ds.detections[i][0]
        assert f["error"] == max(abs(f["du"]), abs(f["dv"])) > ds.bounds.pixel


def _inside(err: np.ndarray, bound: float) -> bool:
    return bool(np.all(np.abs(err) < bound))


def test_clean_every_error_strictly_inside(clean) -> None:
    ds, truth = clean
    b = ds.bounds
    assert _inside(pixel_errors(ds), b.pixel)
    assert ds.extras["injected_faults"] == []
    gt = {t: row for t, row in zip(ds.groundtruth[:, 0], ds.groundtruth[:, 1:], strict=True)}
    alt_true = np.array([gt[t][2] for t in ds.altitude[:, 0]])
    att_true = np.array([gt[t][3:5] for t in ds.attitude[:, 0]])
    assert _inside(ds.altitude[:, 1] - alt_true, b.altitude)
    assert _inside(ds.attitude[:, 1:] - att_true, b.attitude)
    true_lm = np.array([[d[c] for c in "xyz"] for d in ds.extras["simulation"]["true_landmarks"]])
    assert _inside(ds.landmarks - true_lm, b.landmark)
    # velocity promise on the 1 kHz grid: row i in force over [t_i, t_(i+1))
    fine = truth.fine
    k = np.searchsorted(ds.velocity[:, 0], fine.t, side="right") - 1
    row = ds.velocity[k, 1:]
    assert _inside(row[:, :3] - fine.v_b, b.velocity)
    assert _inside(row[:, 3:] - fine.w_b, b.angular_rate)
    # ... and at the next row's time too (closed intervals)
    nxt = np.round(ds.velocity[1:, 0] * 1000).astype(int)
    assert _inside(ds.velocity[:-1, 4:] - fine.w_b[nxt], b.angular_rate)


def test_sensor_noise_uses_most_of_the_bound(clean) -> None:
    """Errors are uniform inside +-0.8 bound (not degenerate, not beyond)."""
    ds, _ = clean
    gt = {t: row for t, row in zip(ds.groundtruth[:, 0], ds.groundtruth[:, 1:], strict=True)}
    att_err = ds.attitude[:, 1] - np.array([gt[t][3] for t in ds.attitude[:, 0]])
    frac = np.abs(att_err).max() / ds.bounds.attitude
    assert 0.79 < frac <= 0.8
    assert abs(np.mean(np.abs(att_err)) / (0.8 * ds.bounds.attitude) - 0.5) < 0.03


@pytest.mark.parametrize("alt", ALTITUDE_BOUNDS)
def test_altitude_bound_selectable(alt: float) -> None:
    ds = simulate("paper-clean", altitude_bound=alt, duration=3.0)
    assert ds.bounds.altitude == alt
    gt = {t: row for t, row in zip(ds.groundtruth[:, 0], ds.groundtruth[:, 1:], strict=True)}
    err = ds.altitude[:, 1] - np.array([gt[t][2] for t in ds.altitude[:, 0]])
    assert np.abs(err).max() <= 0.8 * alt and np.abs(err).max() > 0.6 * alt


def test_sparse_sees_zero_to_three() -> None:
    ds = simulate("sparse", seed=2)
    counts = np.bincount([len(ids) for ids, _ in ds.detections])
    assert len(counts) == 4 and counts.min() > 0  # 0, 1, 2 and 3 all occur


def test_bounds_of_the_paper() -> None:
    b = simulate("paper", duration=1.0).bounds
    assert (b.pixel, b.landmark, b.altitude, b.attitude, b.velocity, b.angular_rate) == (
        4.5, 0.001, 0.001, 0.002, 0.1, 0.005,
    )  # fmt: skip


def test_seed_determinism() -> None:
    a, b = simulate("paper", seed=5, duration=4.0), simulate("paper", seed=5, duration=4.0)
    c = simulate("paper", seed=6, duration=4.0)
    assert np.array_equal(a.velocity, b.velocity) and np.array_equal(a.landmarks, b.landmarks)
    assert not np.array_equal(a.velocity, c.velocity)


def test_duration_truncates() -> None:
    ds = simulate("paper", duration=5.0)
    assert ds.frame_t[-1] < 5.0 and ds.n_frames == 36
    assert ds.velocity[-1, 0] == 5.0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"scenario": "moon"}, "unknown scenario"),
        ({"scenario": "paper", "altitude_bound": -0.1}, "altitude bound"),
        ({"scenario": "paper", "duration": 0.0}, "duration"),
    ],
)
def test_bad_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        simulate(**kwargs)


def test_variant_pixel_bound_camera_landmarks() -> None:
    ds = simulate(
        "paper-clean", seed=3, duration=4.0, pixel_bound=6.0, camera="distorted", n_landmarks=4
    )
    assert ds.bounds.pixel == 6.0 and ds.camera.fx == CAMERAS["distorted"].fx
    assert ds.landmark_ids.tolist() == [1, 2, 3, 4]
    assert all(set(ids.tolist()) <= {1, 2, 3, 4} for ids, _ in ds.detections)
    err = np.abs(pixel_errors(ds)).max(axis=1)
    assert err.max() < 0.9 * 6.0 and err.max() > 4.5  # uniform in 0.9 x the new bound
    sim = ds.extras["simulation"]
    assert (sim["pixel_bound"], sim["camera"], sim["n_landmarks"]) == (6.0, "distorted", 4)
    assert "camera" not in simulate("paper-clean", duration=1.0).extras["simulation"]


def test_variant_pixel_bound_sets_the_injected_faults() -> None:
    """Tracking model: in-bound errors stay inside the new bound; beyond it, listed as faults."""
    ds = simulate("paper", seed=0, duration=30.0, pixel_bound=7.0)
    err = np.abs(pixel_errors(ds)).max(axis=1)
    faults = ds.extras["injected_faults"]
    assert len(faults) == int((err > 7.0).sum()) > 0
    assert min(f["error"] for f in faults) > 7.0
    assert (err <= 7.0).sum() and ((err > 4.5) & (err <= 7.0)).any()  # 5-7 px outliers: in bound


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"pixel_bound": 0.0}, "pixel bound"),
        ({"camera": "fisheye"}, "unknown camera"),
        ({"n_landmarks": 7}, "n_landmarks"),
        ({"n_landmarks": 2.0}, "n_landmarks"),
        ({"n_landmarks": True}, "n_landmarks"),
    ],
)
def test_bad_variant_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        simulate("paper", duration=1.0, **kwargs)


def test_simulate_is_fast() -> None:
    start = time.perf_counter()
    simulate("paper")
    assert time.perf_counter() - start < 5.0


def test_cli_simulate_writes_dataset(tmp_path: Path) -> None:
    out = tmp_path / "flight"
    res = CliRunner().invoke(
        app, ["simulate", "paper", "--out", str(out), "--seed", "4", "--duration", "3",
              "--altitude-bound", "0.05"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "wrote" in res.output and "22 frames" in res.output
    ds = load_dataset(out)
    assert ds.bounds.altitude == 0.05 and ds.extras["simulation"]["seed"] == 4


def test_cli_simulate_bad_input_exit_2(tmp_path: Path) -> None:
    out = tmp_path / "flight"
    res = CliRunner().invoke(app, ["simulate", "moon", "--out", str(out)])
    assert res.exit_code == 2
    assert "unknown scenario" in res.output
    assert not out.exists()
