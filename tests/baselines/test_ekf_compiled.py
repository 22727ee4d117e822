"""The EKF's compiled paths equal straightforward numpy references on random inputs.

The references are the plain per-step formulas (one numpy expression per
equation, one Python call per span, per detection and per Gauss-Newton
iteration) that the compiled kernels replace.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ivpose.baselines.ekf import (
    EKF,
    EKFConfig,
    _wrap,
    reprojection_jacobian,
    velocity_segments,
)
from ivpose.model.angles import wrap_angle
from ivpose.model.bounds import Bounds

_A = slice(3, 6)
BOUNDS = Bounds(pixel=1.0, landmark=0.02, altitude=0.05, attitude=0.02, velocity=0.1,
                angular_rate=0.05)  # fmt: skip


def _velocity(rng, n: int) -> np.ndarray:
    """``n`` velocity rows at irregular times (2-15 ms apart)."""
    t = np.cumsum(rng.uniform(0.002, 0.015, n))
    return np.column_stack([t, rng.normal(0.0, 0.5, (n, 3)), rng.normal(0.0, 0.3, (n, 3))])


def _segments_reference(velocity, t0, t1):
    """Spans of constant input, written out as the row semantics say."""
    if t1 <= t0 or len(velocity) == 0:
        return []
    times = velocity[:, 0]
    k = max(0, int(np.searchsorted(times, t0, side="right")) - 1)
    out, t = [], t0
    while t < t1:
        end = times[k + 1] if k + 1 < len(times) else math.inf
        stop = min(end, t1)
        if stop > t:
            out.append((stop - t, velocity[k, 1:]))
        t = stop
        k += 1
    return out


def test_wrap_is_wrap_angle_bit_for_bit():
    rng = np.random.default_rng(0)
    a = np.concatenate([rng.uniform(-50, 50, 2000), [-np.pi, np.pi, 0.0, -0.0, 1e-300, 7e3]])
    assert np.array_equal([_wrap(float(v)) for v in a], wrap_angle(a))


@pytest.mark.parametrize("seed", range(5))
def test_velocity_segments_equal_the_row_semantics(seed):
    rng = np.random.default_rng(seed)
    vel = _velocity(rng, 40)
    for _ in range(30):
        t0, t1 = np.sort(rng.uniform(vel[0, 0] - 0.05, vel[-1, 0] + 0.05, 2))
        if rng.random() < 0.2:
            t0 = float(vel[rng.integers(len(vel)), 0])  # on a row time
        got = list(velocity_segments(vel, t0, t1))
        ref = _segments_reference(vel, t0, t1)
        assert len(got) == len(ref)
        for (dt, u), (dt_r, u_r) in zip(got, ref, strict=True):
            assert dt == dt_r and np.array_equal(u, u_r)


@pytest.mark.parametrize("seed", range(5))
def test_multi_span_propagation_equals_repeated_single_predictions(seed, cameras):
    rng = np.random.default_rng(seed)
    vel = _velocity(rng, 60)
    cfg = EKFConfig.from_bounds(BOUNDS, max_step=rng.choice([0.004, 0.01]))
    x0 = np.concatenate([rng.normal(0, 2, 3), rng.uniform(-0.5, 0.5, 2), rng.uniform(-3, 3, 1)])
    A = rng.normal(0, 0.1, (6, 6))
    P0 = A @ A.T + 1e-4 * np.eye(6)
    t0, t1 = np.sort(rng.uniform(vel[0, 0], vel[-1, 0], 2))
    multi = EKF(cameras["forward"], cfg, x0, P0)
    F = multi.propagate(vel, t0, t1)
    single = EKF(cameras["forward"], cfg, x0, P0)
    F_ref = np.eye(6)
    for dt, u in velocity_segments(vel, t0, t1):
        F_ref = single.predict(dt, u) @ F_ref
    assert np.array_equal(multi.x, single.x) and np.array_equal(multi.P, single.P)
    assert np.allclose(F, F_ref, rtol=1e-13, atol=1e-15)
    assert not np.allclose(F, np.eye(6))  # something was propagated


def _predict_reference(x, P, u, dt, cfg):
    """One span of RK2 sub-steps with its exact Jacobians (numpy, the documented formulas)."""
    from ivpose.baselines.ekf import kinematics

    n = max(1, math.ceil(dt / cfg.max_step - 1e-9))
    h = dt / n
    eye = np.eye(6)
    F, gamma = np.eye(6), np.zeros((6, 6))
    Q_u = np.diag([cfg.sigma_velocity**2] * 3 + [cfg.sigma_rate**2] * 3)
    for _ in range(n):
        f0, A0, G0 = kinematics(x, u)
        f_mid, A1, G1 = kinematics(x + 0.5 * h * f0, u)
        Fk = eye + h * (A1 @ (eye + 0.5 * h * A0))
        gamma = Fk @ gamma + h * (G1 + 0.5 * h * (A1 @ G0))
        F = Fk @ F
        x = x + h * f_mid
    x[_A] = wrap_angle(x[_A])
    P = F @ P @ F.T + gamma @ Q_u @ gamma.T
    return x, 0.5 * (P + P.T), F


def _rotation_reference(roll, pitch, yaw):
    c, s = np.cos, np.sin
    rx = np.array([[1, 0, 0], [0, c(roll), -s(roll)], [0, s(roll), c(roll)]])
    ry = np.array([[c(pitch), 0, s(pitch)], [0, 1, 0], [-s(pitch), 0, c(pitch)]])
    rz = np.array([[c(yaw), -s(yaw), 0], [s(yaw), c(yaw), 0], [0, 0, 1]])
    return rz @ ry @ rx


@pytest.mark.parametrize("seed", range(5))
def test_compiled_prediction_equals_the_numpy_formulas(seed, cameras):
    rng = np.random.default_rng(seed)
    cfg = EKFConfig.from_bounds(BOUNDS)
    x = np.concatenate([rng.normal(0, 2, 3), rng.uniform(-0.6, 0.6, 2), rng.uniform(-3, 3, 1)])
    u = np.concatenate([rng.normal(0, 1, 3), rng.normal(0, 0.5, 3)])
    A = rng.normal(0, 0.1, (6, 6))
    P = A @ A.T
    dt = float(rng.uniform(0.001, 0.05))
    ekf = EKF(cameras["forward"], cfg, x, P)
    F = ekf.predict(dt, u)
    x_ref, P_ref, F_ref = _predict_reference(x.copy(), P, u, dt, cfg)
    assert np.allclose(ekf.x, x_ref, rtol=0, atol=1e-14)
    assert np.allclose(ekf.P, P_ref, rtol=1e-12, atol=1e-16)
    assert np.allclose(F, F_ref, rtol=1e-12, atol=1e-15)
    # the rotation behind it is Rz Ry Rx
    from ivpose.baselines.ekf import _rotations_kernel

    R, *_ = _rotations_kernel(*x[3:])
    assert np.allclose(R, _rotation_reference(*x[3:]), rtol=0, atol=1e-15)


# ----------------------------------------------------------------------------
# The gated iterated frame update
# ----------------------------------------------------------------------------


def _pixel_cov(cfg, J_point):
    return cfg.sigma_pixel**2 * np.eye(2) + cfg.sigma_landmark**2 * (
        J_point @ J_point.transpose(0, 2, 1)
    )


def _nis_reference(ekf, pts, uv, x, P):
    pred, J, J_point, depth = reprojection_jacobian(ekf.camera, x, pts)
    y = uv - pred
    S = J @ P @ J.transpose(0, 2, 1) + _pixel_cov(ekf.config, J_point)
    nis = np.full(len(y), math.inf)
    ok = (depth > 1e-6) & np.all(np.isfinite(y), axis=1)
    if ok.any():
        sol = np.linalg.solve(S[ok], y[ok][:, :, None])[:, :, 0]
        nis[ok] = np.einsum("ij,ij->i", y[ok], sol)
    return nis


def _iterated_reference(ekf, x0, P0, pts, uv, start):
    cfg = ekf.config
    x, n = start.copy(), len(pts)
    for _ in range(max(1, cfg.iterations)):
        pred, J, J_point, depth = reprojection_jacobian(ekf.camera, x, pts)
        if np.any(depth <= 1e-6) or not np.all(np.isfinite(pred)):
            return None
        H = J.reshape(2 * n, 6)
        R = np.zeros((2 * n, 2 * n))
        for j, C in enumerate(_pixel_cov(cfg, J_point)):
            R[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] = C
        dx = x - x0
        dx[_A] = wrap_angle(dx[_A])
        y = (uv - pred).reshape(-1) + H @ dx
        K = np.linalg.solve(H @ P0 @ H.T + R, H @ P0).T
        x_new = x0 + K @ y
        x_new[_A] = wrap_angle(x_new[_A])
        step = x_new - x
        step[_A] = wrap_angle(step[_A])
        x = x_new
        if np.max(np.abs(step)) < cfg.iteration_tol:
            break
    IKH = np.eye(6) - K @ H
    P = IKH @ P0 @ IKH.T + K @ R @ K.T
    return x, 0.5 * (P + P.T)


def _landmarks_reference(ekf, pts, uv):
    x0, P0 = ekf.x.copy(), ekf.P.copy()
    accepted = np.zeros(len(pts), bool)
    nis = np.full(len(pts), math.inf)
    x, P = x0, P0
    for j in np.argsort(_nis_reference(ekf, pts, uv, x0, P0), kind="stable"):
        nis[j] = _nis_reference(ekf, pts[j : j + 1], uv[j : j + 1], x, P)[0]
        if not nis[j] <= ekf.config.gate:
            continue
        accepted[j] = True
        post = _iterated_reference(ekf, x0, P0, pts[accepted], uv[accepted], x)
        if post is None:
            accepted[j] = False
            continue
        x, P = post
    return accepted, nis, x, P


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("name", ["forward", "distorted"])
def test_frame_update_equals_the_numpy_reference(seed, name, cameras):
    """Random poses, landmarks (some behind the camera), pixel noise and gross outliers."""
    rng = np.random.default_rng(seed)
    cam = cameras[name]
    cfg = EKFConfig.from_bounds(BOUNDS)
    truth = np.array([0.0, 0.0, 1.0, 0.02, -0.03, 0.1]) + rng.normal(0, 0.05, 6)
    k = int(rng.integers(1, 9))
    pts = np.column_stack(
        [rng.uniform(2.0, 7.0, k), rng.uniform(-1.5, 1.5, k), rng.uniform(0.0, 2.0, k)]
    )
    if seed % 4 == 3:
        pts[0, 0] = -3.0  # behind the camera
    uv = reprojection_jacobian(cam, truth, pts)[0] + rng.normal(0, 0.5, (k, 2))
    uv[rng.random(k) < 0.25] += rng.normal(0, 30, 2)  # outliers for the gate
    prior = truth + np.concatenate([rng.normal(0, 0.05, 3), rng.normal(0, 0.02, 3)])
    ekf = EKF(cam, cfg, prior)
    ref = _landmarks_reference(ekf, pts, uv)
    accepted, nis = ekf.update_landmarks(pts, uv)
    assert np.array_equal(accepted, ref[0])
    assert np.allclose(nis, ref[1], rtol=1e-9, atol=1e-12)
    assert np.allclose(ekf.x, ref[2], rtol=0, atol=1e-11)
    assert np.allclose(ekf.P, ref[3], rtol=1e-9, atol=1e-15)
    if accepted.any():
        assert not np.allclose(ekf.x, prior)  # an update happened
    # and the iterated update alone, from a poor start
    start = prior + np.concatenate([rng.normal(0, 0.1, 3), rng.normal(0, 0.03, 3)])
    got = ekf.iterated_update(prior, cfg.initial_covariance(), pts, uv, start=start)
    want = _iterated_reference(ekf, prior, cfg.initial_covariance(), pts, uv, start)
    assert (got is None) == (want is None)
    if got is not None:
        assert np.allclose(got[0], want[0], rtol=0, atol=1e-11)
        assert np.allclose(got[1], want[1], rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("seed", range(4))
def test_generic_and_sensor_updates_equal_the_numpy_reference(seed, cameras):
    rng = np.random.default_rng(seed)
    cfg = EKFConfig.from_bounds(BOUNDS)
    x = np.concatenate([rng.normal(0, 1, 3), rng.uniform(-0.5, 0.5, 2), [3.1]])
    A = rng.normal(0, 0.1, (6, 6))
    P = A @ A.T + 1e-4 * np.eye(6)
    z, roll, pitch = x[2] + 0.05, x[3] + 2 * np.pi - 0.01, x[4] - 0.02
    ekf = EKF(cameras["forward"], cfg, x, P)
    ekf.update_sensors(z, roll, None if seed % 2 else pitch)
    rows = [2, 3] + ([] if seed % 2 else [4])
    y = np.array(
        [z - x[2], *wrap_angle(np.array([roll, pitch])[: len(rows) - 1] - x[3 : 2 + len(rows)])]
    )
    H = np.eye(6)[rows]
    R = np.diag([cfg.sigma_altitude**2] + [cfg.sigma_attitude**2] * (len(rows) - 1))
    S = H @ P @ H.T + R
    K = np.linalg.solve(S, H @ P).T
    x_ref = x + K @ y
    x_ref[_A] = wrap_angle(x_ref[_A])
    IKH = np.eye(6) - K @ H
    P_ref = IKH @ P @ IKH.T + K @ R @ K.T
    assert np.allclose(ekf.x, x_ref, rtol=0, atol=1e-13)
    assert np.allclose(ekf.P, 0.5 * (P_ref + P_ref.T), rtol=1e-10, atol=1e-16)
    ok, nis = ekf.update(np.array([0.1]), np.eye(6)[:1], np.eye(1) * 1e-2, gate=1e-3)
    assert not ok and nis == pytest.approx(0.01 / (ekf.P[0, 0] + 1e-2), rel=1e-12)
