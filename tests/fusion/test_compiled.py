"""The compiled smoother passes and the vectorised hull test equal plain references."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ivpose.baselines.ekf import EKF, EKFConfig
from ivpose.fusion.hybrid import outside
from ivpose.fusion.smoother import propagate, rts_smooth, states_between
from ivpose.model.angles import TWO_PI, angle_contained, wrap_angle
from ivpose.sim.simulate import paper_bounds, simulate

_A = slice(3, 6)


def _correct_reference(state, predicted, F, x_next, P_next):
    """One RTS step, the textbook formulas in numpy."""
    C = np.linalg.solve(predicted.P, F @ state.P).T
    d = x_next - predicted.x
    d[_A] = wrap_angle(d[_A])
    x = state.x + C @ d
    x[_A] = wrap_angle(x[_A])
    P = state.P + C @ (P_next - predicted.P) @ C.T
    return x, 0.5 * (P + P.T)


def _states(rng, cam, n):
    cfg = EKFConfig.from_bounds(paper_bounds())
    out = []
    for _ in range(n):
        A = rng.normal(0, 0.05, (6, 6))
        x = np.concatenate([rng.normal(0, 1, 3), rng.uniform(-0.4, 0.4, 2), rng.uniform(-3, 3, 1)])
        out.append(EKF(cam, cfg, x, A @ A.T + 1e-5 * np.eye(6)))
    return out


@pytest.fixture(scope="module")
def flight():
    return simulate("paper-clean", seed=0, duration=2.0)


@pytest.mark.parametrize("seed", range(4))
def test_rts_chain_equals_the_step_by_step_reference(seed, flight):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 9))
    times = np.sort(rng.uniform(flight.frame_t[0], flight.frame_t[-1], n))
    states = _states(rng, flight.camera, n)
    got = rts_smooth(list(times), states, flight.velocity)
    x_s, P_s = states[-1].x, states[-1].P
    ref = [(x_s, P_s)]
    for k in range(n - 2, -1, -1):
        pred, F = propagate(states[k], flight.velocity, times[k], times[k + 1])
        x_s, P_s = _correct_reference(states[k], pred, F, x_s, P_s)
        ref.append((x_s, P_s))
    for (x, P), (xr, Pr) in zip(got, ref[::-1], strict=True):
        assert np.allclose(x, xr, rtol=0, atol=1e-12) and np.allclose(P, Pr, rtol=1e-10, atol=1e-16)
    assert n < 2 or not np.allclose(got[0][0], states[0].x)  # smoothing moved the first state


@pytest.mark.parametrize("seed", range(4))
def test_states_between_equals_the_node_by_node_reference(seed, flight):
    rng = np.random.default_rng(seed)
    (state,) = _states(rng, flight.camera, 1)
    t0 = float(flight.frame_t[1])
    t1 = t0 + 0.3
    times = list(np.sort(rng.uniform(t0, t1, int(rng.integers(1, 6)))))
    nodes, f, t = [], state, t0
    for tn in [*times, t1]:
        f, F = propagate(f, flight.velocity, t, tn)
        nodes.append((f, F))
        t = tn
    causal = states_between(state, t0, times, flight.velocity)
    for (x, P), (node, _) in zip(causal, nodes[:-1], strict=True):
        assert np.array_equal(x, node.x) and np.array_equal(P, node.P)
    x1 = nodes[-1][0].x + rng.normal(0, 0.01, 6)
    P1 = 0.5 * nodes[-1][0].P
    got = states_between(state, t0, times, flight.velocity, (t1, x1, P1))
    x_s, P_s, ref = x1, P1, []
    for k in range(len(times) - 1, -1, -1):
        x_s, P_s = _correct_reference(nodes[k][0], nodes[k + 1][0], nodes[k + 1][1], x_s, P_s)
        ref.append((x_s, P_s))
    for (x, P), (xr, Pr) in zip(got, ref[::-1], strict=True):
        assert np.allclose(x, xr, rtol=0, atol=1e-12) and np.allclose(P, Pr, rtol=1e-10, atol=1e-16)


def _outside_reference(x, lo, hi):
    """Coordinate by coordinate: clip positions, move an outside angle to the nearer end."""
    gap, proj = np.zeros(6), np.array(x, float)
    for k in range(6):
        if not (math.isfinite(lo[k]) and math.isfinite(hi[k])):
            continue
        if k < 3:
            proj[k] = min(max(x[k], lo[k]), hi[k])
            gap[k] = abs(proj[k] - x[k])
            continue
        if hi[k] - lo[k] >= TWO_PI or bool(angle_contained(lo[k], hi[k], x[k])):
            p = x[k]
        else:
            to_lo = abs(float(wrap_angle(lo[k] - x[k])))
            to_hi = abs(float(wrap_angle(x[k] - hi[k])))
            gap[k], p = (to_lo, lo[k]) if to_lo <= to_hi else (to_hi, hi[k])
        proj[k] = float(wrap_angle(p))
    return gap, proj


def test_vectorised_outside_equals_the_coordinate_by_coordinate_rule():
    rng = np.random.default_rng(3)
    n = 500
    centre = np.column_stack([rng.normal(0, 1, (n, 3)), rng.uniform(-4, 4, (n, 3))])
    width = rng.uniform(0.0, 1.0, (n, 6))
    width[rng.random((n, 6)) < 0.05] = 7.0  # an angle interval wider than 2 pi
    lo, hi = centre - width / 2, centre + width / 2
    lo[rng.random((n, 6)) < 0.05] = -np.inf  # unbounded coordinates
    hi[rng.random((n, 6)) < 0.05] = np.inf
    x = centre + rng.normal(0, 0.6, (n, 6)) * (rng.random((n, 1)) < 0.5)  # half at the centre
    x[:, 3:] = wrap_angle(x[:, 3:])
    x[0, 4] = np.nan
    gap, proj = outside(x, lo, hi)
    for i in range(n):
        g, p = _outside_reference(x[i], lo[i], hi[i])
        assert np.array_equal(gap[i], g, equal_nan=True), i
        assert np.array_equal(proj[i], p, equal_nan=True), i
    assert 0.2 < np.mean(np.any(gap > 0, axis=1)) < 0.99  # both cases are exercised
    one = outside(x[5], lo[5], hi[5])
    assert np.array_equal(one[0], gap[5]) and np.array_equal(one[1], proj[5])
