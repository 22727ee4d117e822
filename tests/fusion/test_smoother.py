"""The Rauch-Tung-Striebel smoother: exact on a linear chain, consistent with the filter."""

from __future__ import annotations

import numpy as np
import pytest

from ivpose.baselines.ekf import EKF, EKFConfig
from ivpose.fusion.smoother import propagate, rts_smooth
from ivpose.sim.simulate import paper_bounds, simulate


def _linear_chain(rng, n: int, dt: float):
    """Filter states of a random walk (zero velocity and rates: F = I; Q_k = Gamma Q_u Gamma^T
    with Gamma = blockdiag(I, E(roll_k, pitch_k)) dt) observed directly with noise, and the
    inputs of the batch problem (each Q_k read off the filter's own prediction)."""
    cam = simulate("paper-clean", seed=0, duration=0.2).camera
    cfg = EKFConfig.from_bounds(paper_bounds())
    P0 = np.diag(rng.uniform(0.01, 0.1, 6) ** 2)
    x0 = rng.normal(0.0, 0.05, 6)
    velocity = np.column_stack([np.arange(n) * dt, np.zeros((n, 6))])
    R = np.diag(rng.uniform(0.005, 0.05, 6) ** 2)
    zs = rng.normal(0.0, 0.1, (n, 6))
    f = EKF(cam, cfg, x0, P0)
    states, Qs = [], []
    for k in range(n):
        if k:
            P = f.P.copy()
            assert np.array_equal(f.predict(dt, np.zeros(6)), np.eye(6))
            Qs.append(f.P - P)
        f.update(zs[k] - f.x, np.eye(6), R)
        states.append(EKF(cam, cfg, f.x.copy(), f.P.copy()))
    return states, velocity, (x0, P0, Qs, R, zs)


def _batch(x0, P0, Qs, R, zs) -> np.ndarray:
    """MAP of the whole linear-Gaussian chain by one least-squares solve (information form)."""
    n = len(zs)
    A = np.zeros((6 * n, 6 * n))
    b = np.zeros(6 * n)
    Pi, Ri = np.linalg.inv(P0), np.linalg.inv(R)
    A[:6, :6] += Pi
    b[:6] += Pi @ x0
    for k in range(n):
        s = slice(6 * k, 6 * k + 6)
        A[s, s] += Ri
        b[s] += Ri @ zs[k]
        if k:
            Qi = np.linalg.inv(Qs[k - 1])
            p = slice(6 * (k - 1), 6 * k)
            A[s, s] += Qi
            A[p, p] += Qi
            A[s, p] -= Qi
            A[p, s] -= Qi
    return np.linalg.solve(A, b).reshape(n, 6)


@pytest.mark.parametrize("seed", range(4))
def test_rts_equals_the_batch_solution_on_a_linear_chain(seed):
    rng = np.random.default_rng(seed)
    dt = 0.1
    states, velocity, problem = _linear_chain(rng, 12, dt)
    times = [k * dt for k in range(12)]
    got = np.array([x for x, _ in rts_smooth(times, states, velocity)])
    assert np.allclose(got, _batch(*problem), atol=1e-10, rtol=0)
    assert np.array_equal(got[-1], states[-1].x)  # the last smoothed state is the filter's


def test_smoothed_covariance_is_no_larger_than_the_filters():
    states, velocity, _ = _linear_chain(np.random.default_rng(7), 10, 0.1)
    out = rts_smooth([k * 0.1 for k in range(10)], states, velocity)
    for (_, P), f in zip(out, states, strict=True):
        assert np.all(np.linalg.eigvalsh(f.P - P) >= -1e-15)
        assert np.allclose(P, P.T)


def test_propagate_matches_the_filter_prediction_and_its_jacobian():
    """``propagate`` is the filter's own prediction over the velocity rows (split at rows),
    and its F is d x(t1) / d x(t0) (central differences)."""
    ds = simulate("paper-clean", seed=0, duration=1.0)
    cfg = EKFConfig.from_bounds(ds.bounds)
    f = EKF(ds.camera, cfg, np.array([0.1, -0.2, 1.0, 0.05, -0.03, 2.9]))
    t0, t1 = float(ds.frame_t[2]), float(ds.frame_t[4])
    before = (f.x.copy(), f.P.copy())
    out, F = propagate(f, ds.velocity, t0, t1)
    assert np.array_equal(f.x, before[0]) and np.array_equal(f.P, before[1])  # untouched
    num = np.empty((6, 6))
    for j in range(6):
        h = np.zeros(6)
        h[j] = 1e-6
        a, _ = propagate(EKF(ds.camera, cfg, f.x + h), ds.velocity, t0, t1)
        b, _ = propagate(EKF(ds.camera, cfg, f.x - h), ds.velocity, t0, t1)
        num[:, j] = (a.x - b.x) / 2e-6
    assert np.allclose(F, num, atol=1e-6)
    assert out.P[0, 0] > f.P[0, 0]  # process noise added


def test_states_between_runs_the_recursion_through_the_intermediate_times():
    """Smoothed states at times between two filter states: the backward pass through the
    intermediate nodes equals the direct RTS formula at each time (one prediction from the time
    to the next filter state); without the later state, the filter's prediction."""
    from ivpose.fusion.smoother import correct, states_between

    ds = simulate("paper-clean", seed=0, duration=1.0)
    cfg = EKFConfig.from_bounds(ds.bounds)
    f = EKF(ds.camera, cfg, np.array([0.1, -0.2, 1.0, 0.05, -0.03, 2.9]))
    t0, t1 = float(ds.frame_t[2]), float(ds.frame_t[3])
    times = list(np.linspace(t0, t1, 5)[1:-1])
    later, _ = propagate(f, ds.velocity, t0, t1)
    x1 = later.x + np.array([0.01, -0.02, 0.0, 0.001, 0.0, -0.002])  # as if measured at t1
    P1 = 0.5 * later.P
    got = states_between(f, t0, times, ds.velocity, (t1, x1, P1))
    for t, (x, P) in zip(times, got, strict=True):
        at_t, _ = propagate(f, ds.velocity, t0, t)
        pred, F = propagate(at_t, ds.velocity, t, t1)
        x_ref, P_ref = correct(at_t, pred, F, x1, P1)
        assert np.allclose(x, x_ref, atol=1e-9) and np.allclose(P, P_ref, atol=1e-12)
        assert not np.allclose(x, at_t.x, atol=1e-6)  # the later state moved it
    causal = states_between(f, t0, times, ds.velocity)
    for t, (x, _) in zip(times, causal, strict=True):
        assert np.allclose(x, propagate(f, ds.velocity, t0, t)[0].x, atol=1e-12)
