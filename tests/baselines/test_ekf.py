"""Tests of the EKF baseline: Jacobians, prediction, gating, (re-)initialisation, accuracy."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from ivpose.baselines.ekf import (
    CHI2_2DOF_99,
    EKF,
    EKFConfig,
    kinematics,
    pixel_jacobian,
    reprojection_jacobian,
    run_ekf,
    sigma_from_bound,
    velocity_segments,
)
from ivpose.baselines.pnp import camera_from_robot_pose
from ivpose.io.results import check_epochs
from ivpose.model.angles import wrap_angle
from ivpose.model.bounds import Bounds

POS_TOL = 1e-3  # sub-millimetre
ANG_TOL = np.radians(0.01)


def _err(est, truth) -> tuple[float, float]:
    d = np.asarray(est, float) - np.asarray(truth, float)
    return float(np.max(np.abs(d[:3]))), float(np.max(np.abs(wrap_angle(d[3:]))))


def _random_views(cam, rng, n_poses=20, n_points=8):
    """Poses and world points in front of the camera (depth 1-8 m, inside ~0.8 rad)."""
    for _ in range(n_poses):
        pose = np.concatenate(
            [rng.uniform(-3, 3, 3), rng.uniform(-0.5, 0.5, 2), rng.uniform(-np.pi, np.pi, 1)]
        )
        p_c = np.column_stack(
            [rng.uniform(-0.6, 0.6, (n_points, 2)), np.ones(n_points)]
        ) * rng.uniform(1.0, 8.0, (n_points, 1))
        R_cw, t_cw = cam.camera_pose_world(pose)
        yield pose, (p_c - t_cw) @ R_cw  # R_cw^T (p_c - t_cw)


# ----------------------------------------------------------------------------
# Jacobians
# ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["distorted", "forward"])
def test_reprojection_jacobian_matches_central_differences(cameras, name):
    cam = cameras[name]
    rng = np.random.default_rng(7)
    h = 1e-6
    for pose, pts in _random_views(cam, rng):
        uv, J, J_point, depth = reprojection_jacobian(cam, pose, pts)
        assert np.all(depth > 0.5)
        assert np.allclose(uv, cam.project(pose, pts), rtol=0, atol=1e-9)
        J_fd = np.empty_like(J)
        for k in range(6):
            dp = np.zeros(6)
            dp[k] = h
            J_fd[:, :, k] = (cam.project(pose + dp, pts) - cam.project(pose - dp, pts)) / (2 * h)
        scale = np.max(np.abs(J), axis=2, keepdims=True)  # per pixel row
        assert np.max(np.abs(J - J_fd) / scale) < 1e-6
        Jp_fd = np.empty_like(J_point)
        for k in range(3):
            dq = np.zeros(3)
            dq[k] = h
            Jp_fd[:, :, k] = (cam.project(pose, pts + dq) - cam.project(pose, pts - dq)) / (2 * h)
        assert np.max(np.abs(J_point - Jp_fd) / scale) < 1e-6
        assert np.allclose(J_point, -J[:, :, :3], rtol=0, atol=1e-9)


def test_pixel_jacobian_matches_cv2_projectpoints(cameras):
    """OpenCV's d(uv)/d(tvec) is d(uv)/d(p_c), since p_c = R p_w + tvec."""
    cam = cameras["distorted"]
    rng = np.random.default_rng(3)
    for pose, pts in _random_views(cam, rng, n_poses=10):
        rvec, tvec = camera_from_robot_pose(cam, pose)
        proj, jac = cv2.projectPoints(pts, rvec, tvec, cam.K, cam.distortion)
        uv, J_c = pixel_jacobian(cam, cam.world_to_camera(pose, pts))
        assert np.allclose(uv, proj.reshape(-1, 2), rtol=0, atol=1e-8)
        cv_dt = jac[:, 3:6].reshape(-1, 2, 3)
        assert np.allclose(J_c, cv_dt, rtol=1e-8, atol=1e-8 * np.abs(cv_dt).max())


def test_kinematics_jacobians_match_central_differences():
    rng = np.random.default_rng(5)
    h = 1e-6
    for _ in range(20):
        x = np.concatenate([rng.normal(size=3), rng.uniform(-1.0, 1.0, 3)])
        u = rng.normal(size=6)
        f, A, G = kinematics(x, u)
        A_fd = np.column_stack(
            [
                (kinematics(x + h * e, u)[0] - kinematics(x - h * e, u)[0]) / (2 * h)
                for e in np.eye(6)
            ]
        )
        G_fd = np.column_stack(
            [
                (kinematics(x, u + h * e)[0] - kinematics(x, u - h * e)[0]) / (2 * h)
                for e in np.eye(6)
            ]
        )
        assert np.allclose(A, A_fd, atol=1e-7 * max(1.0, np.abs(A).max()))
        assert np.allclose(G, G_fd, atol=1e-7 * max(1.0, np.abs(G).max()))


# ----------------------------------------------------------------------------
# Filter mechanics
# ----------------------------------------------------------------------------


def test_sigma_from_uniform_bound():
    assert sigma_from_bound(3.0) == pytest.approx(math.sqrt(3.0))
    b = Bounds(
        pixel=4.5, landmark=1e-3, altitude=1e-2, attitude=2e-3, velocity=0.1, angular_rate=5e-3
    )
    cfg = EKFConfig.from_bounds(b, gate=5.99)
    expected = np.array([4.5, 1e-3, 1e-2, 2e-3, 0.1, 5e-3]) / math.sqrt(3.0)
    got = [
        cfg.sigma_pixel,
        cfg.sigma_landmark,
        cfg.sigma_altitude,
        cfg.sigma_attitude,
        cfg.sigma_velocity,
        cfg.sigma_rate,
    ]
    assert np.allclose(got, expected) and cfg.gate == 5.99
    assert EKFConfig.from_bounds(b).gate == CHI2_2DOF_99


def test_velocity_segments_follow_row_semantics():
    vel = np.array([[0.0, 1, 0, 0, 0, 0, 0], [0.1, 2, 0, 0, 0, 0, 0], [0.25, 3, 0, 0, 0, 0, 0]])
    segs = list(velocity_segments(vel, 0.05, 0.4))
    assert [round(dt, 12) for dt, _ in segs] == [0.05, 0.15, 0.15]
    assert [u[0] for _, u in segs] == [1, 2, 3]
    assert list(velocity_segments(vel, 0.3, 0.3)) == []
    assert [u[0] for _, u in velocity_segments(vel, 0.1, 0.2)] == [2]


def test_predict_matches_fine_integration_and_grows_covariance(cameras, rk4):
    cfg = EKFConfig.from_bounds(
        Bounds(
            pixel=4.5, landmark=1e-3, altitude=1e-3, attitude=2e-3, velocity=0.1, angular_rate=5e-3
        )
    )
    x0 = np.array([1.0, -2.0, 1.5, 0.2, -0.3, 3.0])
    u = np.array([0.5, -0.2, 0.1, 0.1, -0.05, 0.3])
    ekf = EKF(cameras["forward"], cfg, x0, P0=np.eye(6) * 1e-6)
    for _ in range(10):
        ekf.predict(0.1, u)
    ref = rk4(x0, u, 1e-3, 1000)
    assert np.allclose(ekf.x[:3], ref[:3], atol=1e-6)
    assert np.allclose(wrap_angle(ekf.x[3:] - ref[3:]), 0.0, atol=1e-6)
    assert -np.pi <= ekf.x[5] < np.pi  # yaw wrapped (3.0 + 0.3 rad/s * 1 s > pi)
    assert np.all(np.diag(ekf.P) > 1e-6) and np.allclose(ekf.P, ekf.P.T)
    # one span of 0.1 s: position variance grows by sigma_v^2 dt^2 per axis (P0 ~ 0)
    e2 = EKF(ekf.camera, cfg, np.zeros(6), P0=np.zeros((6, 6)))
    e2.predict(0.1, np.zeros(6))
    assert np.allclose(np.diag(e2.P)[:3], (cfg.sigma_velocity * 0.1) ** 2)


def test_predict_covariance_matches_finite_differences(cameras):
    """``F`` and the input gain ``G_sum`` of a long span agree with d x(t) / d(x0, u)."""
    b = Bounds(pixel=1.0, landmark=0.0, altitude=0.1, attitude=0.1, velocity=0.3, angular_rate=0.2)
    x0 = np.array([0.5, 1.0, 1.2, 0.3, -0.2, 2.9])
    u = np.array([0.8, -0.4, 0.2, 0.3, -0.2, 0.6])
    dt, h = 1.5, 1e-6

    def propagate(x, uu, cfg):
        ekf = EKF(cameras["forward"], cfg, x, P0=np.zeros((6, 6)))
        ekf.predict(dt, uu)
        return ekf

    cfg = EKFConfig.from_bounds(b)

    def diff(a, c):
        d = a - c
        d[3:] = wrap_angle(d[3:])
        return d

    G_fd = np.column_stack(
        [diff(propagate(x0, u + h * e, cfg).x, propagate(x0, u - h * e, cfg).x) / (2 * h)
         for e in np.eye(6)]
    )  # fmt: skip
    Q_u = np.diag([cfg.sigma_velocity**2] * 3 + [cfg.sigma_rate**2] * 3)
    assert np.allclose(propagate(x0, u, cfg).P, G_fd @ Q_u @ G_fd.T, rtol=1e-4, atol=1e-10)
    quiet = replace(cfg, sigma_velocity=0.0, sigma_rate=0.0)
    F_fd = np.column_stack(
        [diff(propagate(x0 + h * e, u, quiet).x, propagate(x0 - h * e, u, quiet).x) / (2 * h)
         for e in np.eye(6)]
    )  # fmt: skip
    P0 = np.diag([0.1, 0.2, 0.3, 0.01, 0.02, 0.03])
    ekf = EKF(cameras["forward"], quiet, x0, P0=P0)
    ekf.predict(dt, u)
    assert np.allclose(ekf.P, F_fd @ P0 @ F_fd.T, rtol=1e-4, atol=1e-10)


def test_update_wraps_angles_and_gates(cameras):
    cfg = EKFConfig.from_bounds(
        Bounds(
            pixel=1.0, landmark=0.0, altitude=0.01, attitude=0.01, velocity=0.1, angular_rate=0.01
        )
    )
    ekf = EKF(cameras["forward"], cfg, np.array([0, 0, 1, 0, 0, np.pi - 0.01]))
    ekf.update_sensors(roll=2 * np.pi + 0.01)  # same angle as 0.01: no jump of 2 pi
    assert abs(ekf.x[3] - 0.01) < 1e-3
    ok, nis = ekf.update(np.array([100.0, 0.0]), np.eye(6)[:2], np.eye(2), gate=CHI2_2DOF_99)
    assert not ok and nis > CHI2_2DOF_99


# ----------------------------------------------------------------------------
# Whole runs on exact synthetic flights
# ----------------------------------------------------------------------------


def _tight_config(ds):
    """Small sigmas for noise-free data (allowed in this test only)."""
    return EKFConfig.from_bounds(
        Bounds(pixel=1e-4, landmark=1e-7, altitude=1e-6, attitude=1e-6, velocity=1e-4,
               angular_rate=1e-5)
    )  # fmt: skip


@pytest.mark.parametrize("name", ["forward", "distorted"])
def test_noise_free_flight_converges_to_truth(flight, cameras, name):
    ds, truth = flight(cameras[name])
    epochs = run_ekf(ds, _tight_config(ds))
    check_epochs(ds, epochs)
    assert [e.kind for e in epochs] == ["image"] * ds.n_frames
    assert all(e.status == "ok" and e.lo is None and e.hi is None for e in epochs)
    assert epochs[0].extra["reinit"] == 1 and sum(e.extra["reinit"] for e in epochs) == 1
    for e, p in list(zip(epochs, truth, strict=True))[3:]:
        pos, ang = _err(e.estimate, p)
        assert pos < POS_TOL and ang < ANG_TOL, (e.t, pos, np.degrees(ang))
        assert e.extra["n_gated"] == 0


@pytest.mark.parametrize("name", ["forward", "distorted"])
@pytest.mark.parametrize("tight", [False, True])
def test_converges_from_a_wrong_initial_pose(flight, cameras, name, tight):
    """Start 0.3 m / 8 deg off (inside the generous P0): converged within a few frames.

    With pixel sigmas of 1e-4 px no linearisation from 0.3 m away can pass a
    9.21 gate, so the tight variant runs ungated.
    """
    ds, truth = flight(cameras[name])
    offset = np.array([0.3, -0.25, 0.1, np.radians(3), np.radians(-3), np.radians(8)])
    if tight:
        cfg = replace(_tight_config(ds), gate=math.inf)
    else:
        cfg = EKFConfig.from_bounds(ds.bounds)
    epochs = run_ekf(ds, cfg, x0=truth[0] + offset)
    assert sum(e.extra["reinit"] for e in epochs) == 1  # no PnP re-initialisation
    assert sum(e.extra["n_gated"] for e in epochs) == 0
    for e, p in list(zip(epochs, truth, strict=True))[5:]:
        pos, ang = _err(e.estimate, p)
        assert pos < POS_TOL and ang < ANG_TOL, (e.t, pos, np.degrees(ang))


def test_iterated_update_removes_linearisation_bias(flight):
    """One iteration is the plain EKF update (checked against ``update``); ten remove its bias."""
    ds, truth = flight()
    ids, uv = ds.detections[0]
    pts = ds.landmarks[ids - 1]
    x0 = truth[0] + np.array([0.3, -0.25, 0.1, np.radians(3), np.radians(-3), np.radians(8)])
    post = {}
    for n in (1, 10):
        ekf = EKF(ds.camera, EKFConfig.from_bounds(ds.bounds, iterations=n), x0)
        post[n] = ekf.iterated_update(ekf.x, ekf.P, pts, uv)
    plain = EKF(ds.camera, EKFConfig.from_bounds(ds.bounds), x0)
    pred, J, J_point, _ = reprojection_jacobian(ds.camera, x0, pts)
    R = np.zeros((2 * len(pts),) * 2)
    for j, Jp in enumerate(J_point):
        R[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] = plain._pixel_covariance(Jp[None])[0]
    plain.update((uv - pred).reshape(-1), J.reshape(-1, 6), R)
    assert np.allclose(post[1][0], plain.x, atol=1e-12) and np.allclose(post[1][1], plain.P)
    err1, err10 = _err(post[1][0], truth[0])[0], _err(post[10][0], truth[0])[0]
    assert err1 > 0.01 and err10 < 0.1 * err1


def test_default_tuning_gates_a_gross_outlier(flight):
    """With the bound-derived sigmas, a 40 px error is rejected and harmless."""

    def hook(i, ids, uv):
        if i == 10:
            uv = uv.copy()
            uv[0] += (40.0, -30.0)
        return ids, uv

    ds, truth = flight(detections_hook=hook)
    epochs = run_ekf(ds)
    assert epochs[10].extra["n_gated"] == 1
    assert sum(e.extra.get("n_gated", 0) for e in epochs) == 1
    for e, p in zip(epochs[3:], truth[3:], strict=True):
        pos, ang = _err(e.estimate, p)
        assert pos < 0.01 and ang < np.radians(0.2), (e.t, pos)


def test_frames_before_initialisation_are_faults(flight):
    ds, truth = flight(detections_hook=lambda i, ids, uv: (ids[:3], uv[:3]) if i < 4 else (ids, uv))
    epochs = run_ekf(ds, _tight_config(ds))
    check_epochs(ds, epochs)
    for e in epochs[:4]:
        assert e.status == "fault" and e.estimate is None
    assert epochs[4].status == "ok" and epochs[4].extra["reinit"] == 1
    assert _err(epochs[-1].estimate, truth[-1])[0] < POS_TOL


def test_divergence_triggers_pnp_reinitialisation(flight):
    # the true pose jumps by 0.6 m at t = 1.4 s while the velocity rows show nothing
    ds, truth = flight(jump=(1400, np.array([0.6, -0.4, 0.0, 0.0, 0.0, 0.0])))
    cfg = EKFConfig.from_bounds(ds.bounds)
    epochs = run_ekf(ds, cfg)
    k = int(np.searchsorted(ds.frame_t, 1.4))
    gated = [e.extra["n_gated"] == len(ds.detections[i][0]) for i, e in enumerate(epochs)]
    assert all(gated[k : k + cfg.reinit_after])  # the jump is gated out ...
    reinit = [i for i, e in enumerate(epochs) if e.extra["reinit"]]
    assert reinit == [0, k + cfg.reinit_after]  # ... until PnP re-initialises
    for e, p in zip(
        epochs[k + cfg.reinit_after + 3 :], truth[k + cfg.reinit_after + 3 :], strict=True
    ):
        assert _err(e.estimate, p)[0] < 0.01


def test_does_not_read_ground_truth(flight):
    ds, _ = flight()
    a = run_ekf(ds)
    ds.groundtruth = None
    b = run_ekf(ds)
    assert all(np.array_equal(x.estimate, y.estimate) for x, y in zip(a, b, strict=True))


def test_simulated_paper_clean_flight():
    simulate = pytest.importorskip("ivpose.sim.simulate").simulate
    ds = simulate("paper-clean", seed=0, duration=20.0)
    epochs = run_ekf(ds)
    check_epochs(ds, epochs)
    ok = [e for e in epochs if e.status == "ok"]
    assert len(ok) >= 0.9 * len(epochs)
    assert all(np.all(np.isfinite(e.estimate)) for e in ok)
    err2d, yaw = [], []
    for e in ok:
        truth = ds.truth_at(e.t)
        err2d.append(np.hypot(*(e.estimate[:2] - truth[:2])))
        yaw.append(abs(wrap_angle(e.estimate[5] - truth[5])))
    assert np.mean(err2d) < 0.20 and np.max(err2d) < 0.5
    assert np.degrees(np.mean(yaw)) < 2.0


def test_epochs_carry_their_covariance(flight, tmp_path):
    """Every ok epoch states its full covariance (symmetric, positive definite, matching
    sd_*); it survives the result folder and the scorer measures its integrity."""
    from ivpose.evaluation.score import score
    from ivpose.io.results import read_results, write_results
    from ivpose.model.covariance import covariance_from_columns

    ds, _ = flight()
    epochs = run_ekf(ds)
    ok = [e for e in epochs if e.status == "ok"]
    assert ok
    for e in ok:
        P = covariance_from_columns(e.extra)
        assert P is not None and np.all(np.linalg.eigvalsh(P) > 0)
        sd = [e.extra[f"sd_{ax}"] for ax in ("x", "y", "z", "roll", "pitch", "yaw")]
        assert np.allclose(np.sqrt(np.diag(P)), sd, rtol=1e-12)
    write_results(tmp_path / "r", ds, epochs, {})
    back = read_results(tmp_path / "r")
    c = score(ds, back).covariance
    assert c is not None and c["n_epochs"] == len(ok)
    assert 0.0 <= c["box3sigma_rate"] <= 1.0 and c["nees_mean"] > 0.0


def _pixel_jacobian_numpy(camera, p_c):
    """The array formulation of ``pixel_jacobian`` (the reference of its compiled loop)."""
    X, Y, Z = p_c[:, 0], p_c[:, 1], p_c[:, 2]
    a, b = X / Z, Y / Z
    k1, k2, p1, p2, k3 = camera.distortion
    r2 = a * a + b * b
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    d_radial = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3)
    ad = a * radial + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a)
    bd = b * radial + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b
    dad_da = radial + 2.0 * a * a * d_radial + 2.0 * p1 * b + 6.0 * p2 * a
    cross = 2.0 * a * b * d_radial + 2.0 * p1 * a + 2.0 * p2 * b
    dbd_db = radial + 2.0 * b * b * d_radial + 6.0 * p1 * b + 2.0 * p2 * a
    iz = 1.0 / Z
    J = np.empty((len(p_c), 2, 3))
    J[:, 0, 0] = camera.fx * dad_da * iz
    J[:, 0, 1] = camera.fx * cross * iz
    J[:, 0, 2] = -camera.fx * (dad_da * a + cross * b) * iz
    J[:, 1, 0] = camera.fy * cross * iz
    J[:, 1, 1] = camera.fy * dbd_db * iz
    J[:, 1, 2] = -camera.fy * (cross * a + dbd_db * b) * iz
    uv = np.column_stack([camera.fx * ad + camera.cx, camera.fy * bd + camera.cy])
    return uv, J


def test_compiled_pixel_jacobian_gives_the_floats_of_the_array_formulation():
    """Bit for bit (the EKF's estimates, hence the hybrid's, do not move)."""
    from ivpose.model.camera import Camera

    rng = np.random.default_rng(11)
    for trial in range(40):
        dist = rng.normal(0.0, 0.1, 5) * (trial % 4 != 0)
        cam = Camera(
            width=640, height=480, fx=float(rng.uniform(300, 900)), fy=float(rng.uniform(300, 900)),
            cx=float(rng.uniform(200, 400)), cy=float(rng.uniform(150, 300)), distortion=dist,
        )  # fmt: skip
        p_c = np.column_stack([rng.normal(0, 1, 9), rng.normal(0, 1, 9), rng.uniform(0.5, 9, 9)])
        uv, J = pixel_jacobian(cam, p_c)
        uv_ref, J_ref = _pixel_jacobian_numpy(cam, p_c)
        assert uv.tobytes() == uv_ref.tobytes() and J.tobytes() == J_ref.tobytes()
