"""Protection levels bound the true error of the estimate whenever the hull holds the truth."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ivpose.estimation.estimator import EstimatorConfig, run_flight
from ivpose.estimation.protection import (
    PI_UP,
    add_protection_levels,
    protection_levels,
    yaw_reach,
)
from ivpose.evaluation.score import contains, score, true_errors
from ivpose.model.angles import TWO_PI, wrap_angle
from ivpose.sim.simulate import simulate

coord = st.floats(-50.0, 50.0, allow_nan=False)
half = st.floats(0.0, 5.0, allow_nan=False)
unit = st.floats(0.0, 1.0)


@st.composite
def box_estimate_truth(draw):
    """A box (yaw possibly past ±π, up to 7 rad wide), any estimate, a truth in the box."""
    centre = np.array([draw(coord) for _ in range(3)] + [draw(st.floats(-4.0, 4.0))] * 3)
    halfw = np.array([draw(half) for _ in range(3)] + [draw(st.floats(0.0, 3.5))] * 3)
    lo, hi = centre - halfw, centre + halfw
    est = np.array([draw(coord) for _ in range(3)] + [draw(st.floats(-4.0, 4.0))] * 3)
    if draw(st.booleans()):  # an estimate inside the box (the hybrid and the centre)
        est = lo + np.array([draw(unit) for _ in range(6)]) * (hi - lo)
    corner = draw(st.booleans())
    s = np.array([float(draw(st.booleans())) if corner else draw(unit) for _ in range(6)])
    truth = lo + s * (hi - lo)
    truth = np.clip(truth, lo, hi)
    truth[5] += TWO_PI * draw(st.integers(-2, 2))  # another representative of the same angle
    return lo, hi, est, truth


def _exact_horizontal_sq(est, truth) -> Fraction:
    dx = Fraction(est[0]) - Fraction(truth[0])
    dy = Fraction(est[1]) - Fraction(truth[1])
    return dx**2 + dy**2


@settings(max_examples=400, deadline=None)
@given(box_estimate_truth())
def test_true_error_never_exceeds_the_levels(sample):
    lo, hi, est, truth = sample
    pl = protection_levels(lo, hi, est)
    # horizontal and vertical: exact rational arithmetic, no rounding in the check
    assert _exact_horizontal_sq(est, truth) <= Fraction(pl["hpl"]) ** 2
    assert abs(Fraction(est[2]) - Fraction(truth[2])) <= Fraction(pl["vpl"])
    assert abs(float(wrap_angle(est[5] - truth[5]))) <= pl["ypl"] <= PI_UP


@settings(max_examples=200, deadline=None)
@given(box_estimate_truth())
def test_levels_are_attained_at_a_corner(sample):
    """Tight: the farthest corner's error equals the level up to a few ulps."""
    lo, hi, est, _ = sample
    pl = protection_levels(lo, hi, est)
    dx = max(abs(lo[0] - est[0]), abs(hi[0] - est[0]))
    dy = max(abs(lo[1] - est[1]), abs(hi[1] - est[1]))
    assert math.isclose(pl["hpl"], math.hypot(dx, dy), rel_tol=1e-12, abs_tol=1e-300)
    grid = np.linspace(lo[5], hi[5], 20001)
    reach = float(np.max(np.abs(wrap_angle(grid - est[5]))))
    assert reach <= pl["ypl"] <= reach + 1e-3 + 1e-9


def test_yaw_level_modulo_two_pi():
    # [3.1, 3.2] seen from -3.1: differences 6.2 .. 6.3 rad, i.e. -0.083 .. 0.017 modulo 2π
    assert abs(yaw_reach(3.1, 3.2, -3.1) - (TWO_PI - 6.2)) < 1e-9
    assert math.isclose(yaw_reach(3.1, 3.2, -3.1), yaw_reach(3.1 - TWO_PI, 3.2 - TWO_PI, -3.1))
    assert abs(yaw_reach(-0.1, 0.2, 0.0) - 0.2) < 1e-12
    assert yaw_reach(-3.1, 3.0, 0.1) == PI_UP  # holds 0.1 - π
    assert abs(yaw_reach(-3.0, 3.0, 0.1) - 3.1) < 1e-9  # does not: 0.1 ± π are outside
    assert yaw_reach(-4.0, 4.0, 1.0) == PI_UP  # covers the circle
    assert yaw_reach(-math.inf, 0.0, 0.0) == PI_UP


def test_infinite_bounds_give_infinite_levels():
    lo = np.array([-np.inf, 0.0, 0.9, 0.0, 0.0, -np.pi])
    hi = np.array([np.inf, 1.0, 1.1, 0.1, 0.1, np.pi])
    pl = protection_levels(lo, hi, np.array([0.0, 0.5, 1.0, 0.05, 0.05, 0.0]))
    assert pl["hpl"] == math.inf and abs(pl["vpl"] - 0.1) < 1e-12 and pl["ypl"] == PI_UP


def test_simulated_flight_levels_bound_the_error():
    """paper flight (its outliers included), 8 s: every ok epoch that contains the truth
    has its true errors within its levels, and the summary reports them."""
    ds = simulate("paper", seed=0, duration=8.0)
    epochs, _ = run_flight(ds, EstimatorConfig())
    add_protection_levels(epochs)
    n_checked = 0
    for e in epochs:
        if not e.ok or e.estimate is None:
            continue
        assert all(k in e.extra for k in ("hpl", "vpl", "ypl"))
        truth = ds.truth_at(e.t)
        if contains(e.lo, e.hi, truth):
            h, v, y = true_errors(e.estimate, truth)
            assert h <= e.extra["hpl"] and v <= e.extra["vpl"] and y <= e.extra["ypl"]
            n_checked += 1
    assert n_checked > 100
    sc = score(ds, epochs)
    assert sc.protection is not None and sc.protection["n_epochs"] == sc.n_image - sc.n_faults
    assert sc.protection["hpl_m"] >= sc.protection["mean_true_error"]["horizontal_m"]
    assert "hpl_m" in sc.to_dict()["protection"]
