"""Tests of the guaranteed prediction (``ivpose.estimation.prediction``).

The reference trajectories are integrated with RK4 on the *point*
kinematics of :mod:`ivpose.model.camera` (``euler_zyx_to_matrix``,
``euler_rates``), so that they share no code with the interval kernels.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ivpose.estimation.prediction import Predictor, _rot, step
from ivpose.model.camera import euler_rates, euler_zyx_to_matrix

PAPER_BOUNDS = np.array([0.1, 0.1, 0.1, 0.005, 0.005, 0.005])
PAPER_HALF_WIDTHS = np.array([0.25, 0.25, 0.001, 0.002, 0.002, math.radians(5.0)])
ROW_DT = 0.01  # 100 Hz velocity rows, as the simulator writes them
OUT_DT = 0.02  # 50 Hz predict epochs


# --- point reference ------------------------------------------------------------


def kinematics(q: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``q' = f(q, u)`` for columns of ``q`` (6, M) and ``u`` (6, M)."""
    rot = euler_zyx_to_matrix(q[3], q[4], q[5])  # (3, 3, M)
    dp = np.einsum("ijm,jm->im", rot, u[:3])
    da = euler_rates(q[3], q[4], u[3:])
    return np.concatenate([dp, da])


def rk4(q: np.ndarray, u_of_t, t0: float, t1: float, max_h: float = 0.002) -> np.ndarray:
    """RK4 from ``t0`` to ``t1`` with an input ``u_of_t(t) -> (6, M)`` smooth on ``[t0, t1]``."""
    n = max(1, math.ceil((t1 - t0) / max_h))
    h = (t1 - t0) / n
    for k in range(n):
        t = t0 + k * h
        k1 = kinematics(q, u_of_t(t))
        k2 = kinematics(q + 0.5 * h * k1, u_of_t(t + 0.5 * h))
        k3 = kinematics(q + 0.5 * h * k2, u_of_t(t + 0.5 * h))
        k4 = kinematics(q + h * k3, u_of_t(t + h))
        q = q + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return q


def assert_inside(q: np.ndarray, lo: np.ndarray, hi: np.ndarray, what: str) -> None:
    below = lo[:, None] - q
    above = q - hi[:, None]
    worst = max(float(below.max()), float(above.max()))
    assert worst <= 0.0, (
        f"{what}: true state outside the predicted box by {worst:.3g} "
        f"(coordinate {int(np.argmax(np.maximum(below, above).max(axis=1)))})"
    )


# --- random scenarios -------------------------------------------------------------


def _nominal_rows(rng: np.random.Generator, times: np.ndarray, fast: bool) -> np.ndarray:
    """Measured values of the velocity rows: a typical smooth motion, sampled."""
    t = times
    ph = rng.uniform(0, 2 * np.pi, 6)
    speed = rng.uniform(0.1, 0.5)
    yaw_rate = rng.uniform(-0.3, 0.3) * (4.0 if fast else 1.0)
    tilt_rate = 0.3 if fast else 0.02
    return np.column_stack(
        [
            speed + 0.1 * np.sin(0.7 * t + ph[0]),
            0.1 * np.cos(1.3 * t + ph[1]),
            0.05 * np.sin(2.0 * t + ph[2]),
            tilt_rate * np.sin(3.0 * t + ph[3]),
            tilt_rate * np.cos(2.5 * t + ph[4]),
            yaw_rate + 0.05 * np.sin(t + ph[5]),
        ]
    )


def _start_box(rng: np.random.Generator, fast: bool) -> tuple[np.ndarray, np.ndarray]:
    centre = np.array(
        [
            rng.uniform(-3, 3),
            rng.uniform(-3, 3),
            rng.uniform(0.5, 2.0),
            rng.uniform(-0.3, 0.3) if fast else rng.uniform(-0.05, 0.05),
            rng.uniform(-0.3, 0.3) if fast else rng.uniform(-0.05, 0.05),
            rng.uniform(-3.5, 3.5),  # across the ±pi "seam": angles are not wrapped
        ]
    )
    half = PAPER_HALF_WIDTHS * rng.uniform(0.5, 1.5, 6)
    return centre - half, centre + half


def _start_points(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray, m: int):
    """Uniform points, a third of them at corners (where extremes start)."""
    frac = rng.uniform(size=(6, m))
    corner = rng.uniform(size=m) < 1.0 / 3.0
    frac[:, corner] = rng.integers(0, 2, size=(6, int(corner.sum())))
    return lo[:, None] + (hi - lo)[:, None] * frac


def _run_scenario(seed: int, mode: str, m: int, tight: bool = True, horizon: float = 1.5) -> None:
    """Chain 50 Hz propagations and check every RK4 trajectory at every epoch.

    ``mode``: ``pwc`` piecewise-constant errors jumping at random times
    (mostly bang-bang), ``smooth`` smooth errors on piecewise-constant rows,
    ``smooth1`` a single velocity row and smooth errors (smooth input).
    """
    rng = np.random.default_rng(seed)
    fast = seed % 3 == 2
    b = PAPER_BOUNDS
    if mode == "smooth1":
        row_t = np.array([0.0])
    else:
        row_t = np.arange(0.0, horizon + 0.1, ROW_DT)
    meas = _nominal_rows(rng, row_t, fast)
    velocity = np.column_stack([row_t, meas])
    pred = Predictor(velocity, b[0], b[3], tight=tight)
    lo, hi = _start_box(rng, fast)
    q = _start_points(rng, lo, hi, m)

    t0 = float(rng.uniform(0.0, ROW_DT))
    out_t = t0 + OUT_DT * np.arange(1, round(horizon / OUT_DT) + 1)
    if mode == "pwc":
        switches = np.sort(rng.uniform(t0, out_t[-1], rng.poisson(40 * horizon)))
        n_int = switches.size + 1
        bang = rng.uniform(size=(n_int, 6, m)) < 0.8
        e = (
            np.where(
                bang,
                np.sign(rng.uniform(-1, 1, (n_int, 6, m))),
                rng.uniform(-1, 1, (n_int, 6, m)),
            )
            * b[None, :, None]
        )
    else:
        switches = np.empty(0)
        omega = rng.uniform(0.0, 40.0, (6, m))
        phase = rng.uniform(0, 2 * np.pi, (6, m))
        amp = rng.uniform(0.5, 1.0, (6, m)) * b[:, None]

    breaks = np.unique(np.concatenate([row_t[(row_t > t0) & (row_t < out_t[-1])], switches]))
    t = t0
    box_lo, box_hi = lo, hi
    for t_out in out_t:
        t_prev = t
        seg_ends = np.append(breaks[(breaks > t) & (breaks < t_out)], t_out)
        for t_end in seg_ends:
            mid = 0.5 * (t + t_end)
            row = int(np.searchsorted(row_t, mid, side="right")) - 1
            if mode == "pwc":
                e_seg = e[int(np.searchsorted(switches, mid, side="right"))]

                def u_of_t(_t, e_seg=e_seg, row=row):
                    return meas[row][:, None] + e_seg
            else:

                def u_of_t(s, row=row):
                    return meas[row][:, None] + amp * np.sin(omega * s + phase)

            q = rk4(q, u_of_t, t, t_end)
            t = t_end
        box_lo, box_hi = pred.propagate(box_lo, box_hi, t_prev, t)
        assert_inside(q, box_lo, box_hi, f"seed {seed} {mode} t={t:.3f}")
    assert np.all(np.isfinite(box_lo)) and np.all(np.isfinite(box_hi))


@pytest.mark.parametrize(
    "seed,mode",
    [(0, "pwc"), (1, "pwc"), (2, "pwc"), (3, "pwc"), (4, "smooth"), (5, "smooth")]
    + [(6, "smooth1"), (8, "smooth1")],
)
def test_random_trajectories_stay_inside(seed: int, mode: str) -> None:
    """8 scenarios x 450 RK4 trajectories, checked at 75 epochs (50 Hz over 1.5 s)."""
    _run_scenario(seed, mode, m=450)


@pytest.mark.parametrize("seed,mode", [(10, "pwc"), (11, "smooth"), (14, "pwc")])
def test_random_trajectories_naive_evaluation(seed: int, mode: str) -> None:
    """The naive (``tight=False``) evaluation is sound too."""
    _run_scenario(seed, mode, m=150, tight=False, horizon=1.0)


def test_close_to_the_reachable_hull() -> None:
    """Against bang-bang trajectories (constant extreme inputs, possibly switching
    once, from the corners), which reach the extremes: a 1 s prediction with the
    paper's bounds is within 0.5 % (position, yaw) and 4 % (roll, pitch) of
    their hull."""
    rng = np.random.default_rng(1)
    lo = np.array([-0.25, -0.25, 0.999, -0.002, -0.002, -0.087])
    hi = -lo
    hi[2] = 1.001
    u = np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.2])
    b = PAPER_BOUNDS
    m = 3000
    q = lo[:, None] + (hi - lo)[:, None] * rng.integers(0, 2, (6, m))
    e1 = np.sign(rng.uniform(-1, 1, (6, m))) * b[:, None]
    e2 = np.sign(rng.uniform(-1, 1, (6, m))) * b[:, None]
    switch = 0.5
    q = rk4(q, lambda _t: u[:, None] + e1, 0.0, switch, max_h=0.005)
    q = rk4(q, lambda _t: u[:, None] + e2, switch, 1.0, max_h=0.005)
    o_lo, o_hi = step(lo, hi, u - b, u + b, 1.0)
    assert_inside(q, o_lo, o_hi, "bang-bang")
    ratio = (o_hi - o_lo) / (q.max(axis=1) - q.min(axis=1))
    assert np.all(ratio[[0, 1, 2, 5]] < 1.005), ratio
    assert np.all(ratio[[3, 4]] < 1.04), ratio


def test_tight_is_not_wider_than_naive() -> None:
    rng = np.random.default_rng(7)
    for _ in range(20):
        lo, hi = _start_box(rng, fast=True)
        u = _nominal_rows(rng, np.zeros(1), fast=True)[0]
        t_lo, t_hi = step(lo, hi, u - PAPER_BOUNDS, u + PAPER_BOUNDS, 1.0)
        n_lo, n_hi = step(lo, hi, u - PAPER_BOUNDS, u + PAPER_BOUNDS, 1.0, tight=False)
        assert np.all(t_hi - t_lo <= (n_hi - n_lo) * (1 + 1e-9) + 1e-12)


# --- rotation ranges ----------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(
    a=st.floats(-10, 10),
    wa=st.floats(0, 3.5),
    x=st.floats(-2, 2),
    wx=st.floats(0, 1),
    y=st.floats(-2, 2),
    wy=st.floats(0, 1),
    zero=st.sampled_from(["none", "x", "y", "angle"]),
)
def test_rotation_range_encloses_samples(a, wa, x, wx, y, wy, zero) -> None:
    if zero == "x":
        x, wx = 0.0, 0.0
    elif zero == "y":
        y, wy = 0.0, 0.0
    elif zero == "angle":
        a = 0.0
    for tight in (True, False):
        ul, uh, vl, vh = _rot(a, a + wa, x, x + wx, y, y + wy, tight)
        aa = np.linspace(a, a + wa, 97)[:, None, None]
        xx = np.linspace(x, x + wx, 5)[None, :, None]
        yy = np.linspace(y, y + wy, 5)[None, None, :]
        g = xx * np.cos(aa) - yy * np.sin(aa)
        h = xx * np.sin(aa) + yy * np.cos(aa)
        assert ul <= g.min() and g.max() <= uh
        assert vl <= h.min() and h.max() <= vh
        if tight and wa < 3.0:
            # exact up to the sampling (from a width of 3 rad on, the naive form is used)
            gap = 0.5 * wa * (abs(x) + abs(y) + wx + wy) * (wa / 96) + 1e-12
            assert (uh - ul) - (g.max() - g.min()) <= gap + 1e-9
            assert (vh - vl) - (h.max() - h.min()) <= gap + 1e-9


# --- degenerate boxes ---------------------------------------------------------------


def _planar_exact(q0: np.ndarray, vx: float, vy: float, wz: float, t: float) -> np.ndarray:
    """Closed form for roll = pitch = 0, body rates (0, 0, wz), velocity (vx, vy, 0)."""
    y0 = q0[5]
    y1 = y0 + wz * t
    x = q0[0] + (vx * (math.sin(y1) - math.sin(y0)) + vy * (math.cos(y1) - math.cos(y0))) / wz
    y = q0[1] + (-vx * (math.cos(y1) - math.cos(y0)) + vy * (math.sin(y1) - math.sin(y0))) / wz
    return np.array([x, y, q0[2], 0.0, 0.0, y1])


def test_point_start_zero_bounds_planar_exact() -> None:
    q0 = np.array([1.0, -2.0, 1.5, 0.0, 0.0, 3.0])
    u = np.array([0.3, -0.1, 0.0, 0.0, 0.0, 0.4])
    widths = []
    for max_step in (0.04, 0.02, 0.01, 0.005, 0.0025):
        lo, hi = step(q0, q0, u, u, 1.0, max_step)
        exact = _planar_exact(q0, u[0], u[1], u[5], 1.0)
        assert np.all(lo <= exact) and np.all(exact <= hi), (max_step, lo, exact, hi)
        widths.append(hi - lo)
    for coarse, fine in zip(widths, widths[1:], strict=False):
        assert np.all(fine <= 1.05 * coarse + 1e-12)  # rounding accumulates with steps
    # first order: the width halves with the step
    assert np.all(widths[-1][:2] <= 0.1 * widths[0][:2])
    assert np.all(widths[-1] < 1e-3)


def test_point_start_zero_bounds_general_rotation() -> None:
    q0 = np.array([0.0, 0.0, 1.0, 0.2, -0.3, 1.0])
    u = np.array([0.4, -0.2, 0.1, 0.3, -0.2, 0.5])
    ref = rk4(q0[:, None], lambda _t: u[:, None], 0.0, 1.5, max_h=1e-3)[:, 0]
    widths = []
    for max_step in (0.04, 0.02, 0.01, 0.005):
        lo, hi = step(q0, q0, u, u, 1.5, max_step)
        assert np.all(lo <= ref) and np.all(ref <= hi), (max_step, lo, ref, hi)
        widths.append(hi - lo)
    for coarse, fine in zip(widths, widths[1:], strict=False):
        assert np.all(fine <= 1.05 * coarse + 1e-12)  # rounding accumulates with steps
    assert np.all(widths[-1] <= 0.2 * widths[0] + 1e-12)


def test_zero_duration_and_constant_state() -> None:
    lo = np.array([0.0, 1.0, 2.0, 0.1, 0.2, 0.3])
    hi = lo + 0.01
    u = np.zeros(6)
    out_lo, out_hi = step(lo, hi, u, u, 0.0)
    assert np.array_equal(out_lo, lo) and np.array_equal(out_hi, hi)
    out_lo, out_hi = step(lo, hi, u, u, 1.0)  # at rest: the box does not move
    assert np.all(out_lo <= lo) and np.all(out_hi >= hi)
    assert np.allclose(out_lo, lo, atol=1e-12) and np.allclose(out_hi, hi, atol=1e-12)


# --- unbounded coordinates and singularities ----------------------------------------


def test_unbounded_xy_stay_unbounded_others_unchanged() -> None:
    lo = np.array([-0.25, -0.25, 0.999, -0.002, -0.002, -0.087])
    hi = np.array([0.25, 0.25, 1.001, 0.002, 0.002, 0.087])
    u = np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.2])
    f_lo, f_hi = step(lo, hi, u - PAPER_BOUNDS, u + PAPER_BOUNDS, 1.0)
    lo_u, hi_u = lo.copy(), hi.copy()
    lo_u[:2], hi_u[:2] = -np.inf, np.inf
    i_lo, i_hi = step(lo_u, hi_u, u - PAPER_BOUNDS, u + PAPER_BOUNDS, 1.0)
    assert np.all(i_lo[:2] == -np.inf) and np.all(i_hi[:2] == np.inf)
    assert np.all(np.isfinite(i_lo[2:])) and np.all(np.isfinite(i_hi[2:]))
    assert np.array_equal(i_lo[2:], f_lo[2:]) and np.array_equal(i_hi[2:], f_hi[2:])
    # half-unbounded x: the finite side moves, the infinite one stays
    lo_h = lo.copy()
    lo_h[0] = -np.inf
    h_lo, h_hi = step(lo_h, hi, u - PAPER_BOUNDS, u + PAPER_BOUNDS, 1.0)
    assert h_lo[0] == -np.inf and h_hi[0] == f_hi[0]


def test_unknown_yaw_keeps_position_finite() -> None:
    lo = np.array([0.0, 0.0, 1.0, -0.002, -0.002, -np.inf])
    hi = np.array([0.0, 0.0, 1.0, 0.002, 0.002, np.inf])
    u = np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.2])
    o_lo, o_hi = step(lo, hi, u - PAPER_BOUNDS, u + PAPER_BOUNDS, 1.0)
    assert o_lo[5] == -np.inf and o_hi[5] == np.inf
    speed = np.linalg.norm(np.abs(u[:3]) + PAPER_BOUNDS[:3])  # |R v| <= |v|
    assert np.all(np.abs(o_lo[:2]) <= speed + 1e-9) and np.all(np.abs(o_hi[:2]) <= speed + 1e-9)
    assert np.all(np.isfinite(o_lo[:5])) and np.all(np.isfinite(o_hi[:5]))


def test_pitch_reaching_half_pi_gives_unbounded_roll_and_yaw() -> None:
    lo = np.array([0.0, 0.0, 1.0, -0.01, 1.50, 0.0])
    hi = np.array([0.1, 0.1, 1.1, 0.01, 1.65, 0.1])
    u = np.array([0.3, 0.0, 0.0, 0.0, 0.01, 0.2])
    o_lo, o_hi = step(lo, hi, u - PAPER_BOUNDS, u + PAPER_BOUNDS, 0.2)
    for k in (3, 5):
        assert o_lo[k] == -np.inf and o_hi[k] == np.inf
    assert np.all(np.isfinite(o_lo[[0, 1, 2, 4]])) and np.all(np.isfinite(o_hi[[0, 1, 2, 4]]))
    assert o_lo[4] <= lo[4] and o_hi[4] >= hi[4]


def test_near_singular_pitch_shrinks_the_step_and_stays_sound() -> None:
    """tan(pitch) ~ 50 and a fast yaw rate: roll spins at ~hundreds of rad/s."""
    rng = np.random.default_rng(3)
    lo = np.array([0.0, 0.0, 1.0, -0.01, 1.55, 0.0])
    hi = np.array([0.01, 0.01, 1.01, 0.01, 1.551, 0.01])
    u = np.array([0.3, 0.0, 0.0, 0.0, 0.0, 5.0])
    b = PAPER_BOUNDS
    o_lo, o_hi = step(lo, hi, u - b, u + b, 0.05)
    q = _start_points(rng, lo, hi, 200)
    e = rng.uniform(-1, 1, (6, 200)) * b[:, None]
    ref = rk4(q, lambda _t: u[:, None] + e, 0.0, 0.05, max_h=1e-5)
    assert_inside(ref, o_lo, o_hi, "near-singular pitch")


# --- Predictor ----------------------------------------------------------------------


def _rows() -> np.ndarray:
    t = np.array([0.0, 0.1, 0.25])
    return np.column_stack(
        [t, [0.3, 0.1, -0.2], [0.0, 0.2, 0.0], [0.0, 0.0, 0.1]]
        + [[0.0, 0.01, 0.0], [0.0, 0.0, -0.02], [0.2, -0.3, 0.1]]
    )


def test_propagate_splits_at_row_boundaries() -> None:
    vel = _rows()
    pred = Predictor(vel, 0.1, 0.005)
    lo = np.array([0.0, 0.0, 1.0, -0.002, -0.002, 0.5])
    hi = np.array([0.5, 0.5, 1.002, 0.002, 0.002, 0.6])
    lo_in, hi_in = lo.copy(), hi.copy()
    p_lo, p_hi = pred.propagate(lo, hi, 0.05, 0.4)  # rows 0, 1 and the last one onwards
    assert np.array_equal(lo, lo_in) and np.array_equal(hi, hi_in)  # inputs untouched

    def box(i):
        return pred.input_box(vel[i, 0])

    s_lo, s_hi = step(lo, hi, *box(0), 0.1 - 0.05)
    s_lo, s_hi = step(s_lo, s_hi, *box(1), 0.25 - 0.1)
    s_lo, s_hi = step(s_lo, s_hi, *box(2), 0.4 - 0.25)
    assert np.allclose(p_lo, s_lo, rtol=0, atol=1e-12)
    assert np.allclose(p_hi, s_hi, rtol=0, atol=1e-12)
    # using the first row's box throughout is a different (here, wrong) answer
    w_lo, _ = step(lo, hi, *box(0), 0.35)
    assert not np.allclose(w_lo, p_lo, atol=1e-3)


def test_absolute_timestamps() -> None:
    """Unix-epoch times (ulp 2.4e-7 s): same result as times from 0, no hang."""
    vel = _rows()
    shifted = vel.copy()
    shifted[:, 0] += 1.7e9
    lo = np.array([0.0, 0.0, 1.0, -0.002, -0.002, 0.5])
    hi = np.array([0.5, 0.5, 1.002, 0.002, 0.002, 0.6])
    a_lo, a_hi = Predictor(vel, 0.1, 0.005).propagate(lo, hi, 0.05, 0.4)
    b_lo, b_hi = Predictor(shifted, 0.1, 0.005).propagate(lo, hi, 1.7e9 + 0.05, 1.7e9 + 0.4)
    assert np.allclose(a_lo, b_lo, atol=1e-6) and np.allclose(a_hi, b_hi, atol=1e-6)
    # a step far below the spacing of doubles there still terminates
    c_lo, c_hi = Predictor(shifted, 0.1, 0.005, max_step=1e-9).propagate(
        lo, hi, 1.7e9 + 0.05, 1.7e9 + 0.05 + 2e-6
    )
    assert np.all(np.isfinite(c_lo)) and np.all(c_hi - c_lo >= hi - lo)
    assert np.all(np.abs(c_lo - lo) < 1e-5)


def test_input_boxes_are_outward_rounded() -> None:
    vel = np.array([[0.0, 0.3, 0.1, -0.7, 0.1, 0.2, 0.3]])
    pred = Predictor(vel, 0.1, 0.005)
    lo, hi = pred.input_box(0.0)
    from fractions import Fraction as F

    for k in range(6):
        b = F(0.1) if k < 3 else F(0.005)
        assert F(lo[k]) <= F(vel[0, k + 1]) - b
        assert F(hi[k]) >= F(vel[0, k + 1]) + b


def test_propagate_argument_checks() -> None:
    pred = Predictor(_rows(), 0.1, 0.005)
    lo, hi = np.zeros(6), np.ones(6) * 0.01
    with pytest.raises(ValueError, match="before the first velocity row"):
        pred.propagate(lo, hi, -0.01, 0.1)
    with pytest.raises(ValueError, match="backwards"):
        pred.propagate(lo, hi, 0.2, 0.1)
    with pytest.raises(ValueError, match="NaN"):
        pred.propagate(np.full(6, np.nan), hi, 0.0, 0.1)
    with pytest.raises(ValueError, match="shape"):
        pred.propagate(np.zeros(5), hi, 0.0, 0.1)
    same_lo, same_hi = pred.propagate(lo, hi, 0.1, 0.1)
    assert np.array_equal(same_lo, lo) and np.array_equal(same_hi, hi)
    e_lo, e_hi = pred.propagate(np.ones(6), np.zeros(6), 0.0, 0.1)  # empty in, empty out
    assert np.all(e_lo > e_hi)
    with pytest.raises(ValueError):
        Predictor(_rows()[::-1], 0.1, 0.005)
    with pytest.raises(ValueError):
        Predictor(_rows(), -0.1, 0.005)
    with pytest.raises(ValueError):
        step(lo, hi, np.zeros(6), np.zeros(6), 0.1, max_step=0.0)


# --- codac -----------------------------------------------------------------------------


def _codac_field(codac, r, p, y, vx, vy, vz, wx, wy, wz):
    sin, cos, tan = codac.sin, codac.cos, codac.tan
    qq = wy * sin(r) + wz * cos(r)
    return codac.vec(
        cos(y) * cos(p) * vx
        + (cos(y) * sin(p) * sin(r) - sin(y) * cos(r)) * vy
        + (cos(y) * sin(p) * cos(r) + sin(y) * sin(r)) * vz,
        sin(y) * cos(p) * vx
        + (sin(y) * sin(p) * sin(r) + cos(y) * cos(r)) * vy
        + (sin(y) * sin(p) * cos(r) - cos(y) * sin(r)) * vz,
        -sin(p) * vx + cos(p) * sin(r) * vy + cos(p) * cos(r) * vz,
        wx + tan(p) * qq,
        wy * cos(r) - wz * sin(r),
        qq / cos(p),
    )


def test_not_wider_than_codac_ctcderiv_fixed_point() -> None:
    """codac's tool for a differential inclusion: the tube constraint ``x' ∈ v``
    (CtcDeriv) with ``v = f(x, [u])`` re-evaluated slice by slice until a fixed
    point. Same guarantee as ours (any measurable input); ours is not wider."""
    codac = pytest.importorskip("codac")
    lo = np.array([-0.25, -0.25, 0.999, -0.002, -0.002, -0.087])
    hi = -lo
    hi[2] = 1.001
    u = np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.2])
    b = PAPER_BOUNDS
    horizon = 0.5

    xv = codac.VectorVar(12)
    f = codac.AnalyticFunction([xv], _codac_field(codac, *(xv[k] for k in range(3, 12))))
    u_box = codac.IntervalVector([[a - c, a + c] for a, c in zip(u, b, strict=True)])
    tdomain = codac.create_tdomain(codac.Interval(0.0, horizon), 0.02)
    x = codac.SlicedTube(
        tdomain, codac.IntervalVector([[a - 10.0, c + 10.0] for a, c in zip(lo, hi, strict=True)])
    )
    x.set(codac.IntervalVector([[a, c] for a, c in zip(lo, hi, strict=True)]), 0.0)
    v = codac.SlicedTube(tdomain, codac.IntervalVector(6))
    ctc = codac.CtcDeriv()
    previous = None
    for _ in range(12):
        for sx, sv in zip(x, v, strict=True):
            if not sx.is_gate():
                sv.set(f.eval(codac.cart_prod(sx.codomain(), u_box)))
        ctc.contract(x, v)
        gate = x(horizon)
        widths = np.array([gate[k].diam() for k in range(6)])
        if previous is not None and np.array_equal(widths, previous):
            break
        previous = widths
    c_lo = np.array([gate[k].lb() for k in range(6)])
    c_hi = np.array([gate[k].ub() for k in range(6)])
    assert np.all(np.isfinite(c_lo)) and np.all(c_hi - c_lo < 1.0)  # it converged

    o_lo, o_hi = step(lo, hi, u - b, u + b, horizon)
    assert np.all(o_hi - o_lo <= (c_hi - c_lo) * (1 + 1e-5))
    # the exact rotation ranges win on the position
    assert o_hi[0] - o_lo[0] < 0.998 * (c_hi[0] - c_lo[0])
    assert o_hi[1] - o_lo[1] < c_hi[1] - c_lo[1]
    rng = np.random.default_rng(0)
    q = _start_points(rng, lo, hi, 200)
    e = np.sign(rng.uniform(-1, 1, (6, 200))) * b[:, None]
    ref = rk4(q, lambda _t: u[:, None] + e, 0.0, horizon)
    assert_inside(ref, o_lo, o_hi, "ours")
    assert_inside(ref, c_lo, c_hi, "codac")
