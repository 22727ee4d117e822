"""Angle intervals modulo 2π: intersection, shifts and re-centring against exact arithmetic.

The oracle is rational arithmetic (``fractions.Fraction``) with π enclosed
to 40 decimal digits: a statement "``x + 2jπ`` lies in ``[lo, hi]``" is
checked for every π of that enclosure, so it is exact up to 1e-39.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from ivpose.model import angles
from ivpose.model.angles import ANGLES, TWO_PI
from ivpose.model.angles import intersect_boxes as intersect_angles
from ivpose.model.angles import recentre_box as recentre_angles

PI_LO = Fraction("3.1415926535897932384626433832795028841971")
PI_HI = Fraction("3.1415926535897932384626433832795028841972")


def _turns(x: Fraction | float, j: int) -> tuple[Fraction, Fraction]:
    """Rational enclosure of ``x + 2jπ``."""
    a, b = Fraction(x) + 2 * j * PI_LO, Fraction(x) + 2 * j * PI_HI
    return min(a, b), max(a, b)


def _surely_in(x: Fraction | float, j: int, lo: float, hi: float) -> bool:
    """``x + 2jπ ∈ [lo, hi]``, for every π of the enclosure."""
    a, b = _turns(x, j)
    return Fraction(lo) <= a and b <= Fraction(hi)


def _contains_mod_2pi(lo: float, hi: float, x: float) -> bool:
    """Some representative ``x + 2jπ`` surely lies in ``[lo, hi]``."""
    if lo > hi:
        return False
    if math.isinf(lo) or math.isinf(hi):
        return True  # a half-line holds every angle
    j0 = round((0.5 * lo + 0.5 * hi - x) / (2 * math.pi))
    return any(_surely_in(x, j, lo, hi) for j in range(j0 - 2, j0 + 3))


# --- 2kπ and shifts ------------------------------------------------------------

K_VALUES = [1, 2, 3, 7, 10, 123, 1000, 10**6, 12345679, 10**9, 2**40, 2**50, 10**15]


@pytest.mark.parametrize("k", [0] + K_VALUES + [-k for k in K_VALUES])
def test_two_k_pi_encloses_the_exact_multiple(k: int) -> None:
    lo, hi = angles.two_k_pi(k)
    a, b = _turns(0.0, k)
    assert Fraction(lo) <= a and b <= Fraction(hi)
    # and is tight: within the product roundings of k·[fl(2π), next double]
    assert hi - lo <= abs(k) * 3e-15 + 1e-300


def test_two_k_pi_refuses_non_integers() -> None:
    for bad in (0.5, math.inf, math.nan, 2**60 + 1):
        with pytest.raises(ValueError):
            angles.two_k_pi(bad)


@pytest.mark.parametrize("k", [0] + K_VALUES + [-k for k in K_VALUES])
def test_shift_encloses_the_exact_shift(k: int) -> None:
    rng = np.random.default_rng(abs(k) % 1000)
    for _ in range(50):
        lo = float(rng.uniform(-10.0, 10.0))
        hi = lo + float(rng.uniform(0.0, 1.0))
        s_lo, s_hi = angles.shift(lo, hi, k)
        assert Fraction(s_lo) <= _turns(lo, k)[0] and _turns(hi, k)[1] <= Fraction(s_hi)


def _check_recentred(lo: float, hi: float, r_lo: float, r_hi: float) -> None:
    """``[r]`` is ``[lo, hi] - 2jπ`` for some j, outward, centred in [-π, π)."""
    j = round((0.5 * lo + 0.5 * hi - 0.5 * r_lo - 0.5 * r_hi) / (2 * math.pi))
    assert Fraction(r_lo) <= _turns(lo, -j)[0], (lo, hi, j)
    assert _turns(hi, -j)[1] <= Fraction(r_hi), (lo, hi, j)
    # centred and widened only by the enclosure of 2jπ, up to the roundings of the input
    # (which dominate for the largest turns, where the input's ulp is 1 or more)
    tol = 1e-12 + abs(j) * 2e-15 + 4 * float(np.spacing(abs(lo) + abs(hi)))
    assert -math.pi - tol <= 0.5 * (r_lo + r_hi) < math.pi + tol
    assert (r_hi - r_lo) - (hi - lo) <= tol


@pytest.mark.parametrize("k", K_VALUES + [-k for k in K_VALUES])
def test_recentre_angles_keeps_every_angle_for_many_turns(k: int) -> None:
    """Issue 11 item 4: the re-centring shift is an outward enclosure of 2kπ.

    ``k·fl(2π)`` is ``k·2.45e-16`` short of ``2kπ``; widening the result by
    one ulp does not cover that, so the old ``recentre_yaw`` lost angles.
    """
    rng = np.random.default_rng(abs(k) % 997)
    for _ in range(30):
        c = float(rng.uniform(-3.0, 3.0)) + k * 2.0 * math.pi
        w = float(rng.uniform(0.0, 0.2))
        lo, hi = np.zeros(6), np.zeros(6)
        for n, axis in enumerate(ANGLES):
            lo[axis], hi[axis] = c - w + n, c + w + n
        before_lo, before_hi = lo.copy(), hi.copy()
        recentre_angles(lo, hi)
        for axis in ANGLES:
            _check_recentred(before_lo[axis], before_hi[axis], lo[axis], hi[axis])
        assert np.array_equal(lo[:3], before_lo[:3]) and np.array_equal(hi[:3], before_hi[:3])


@settings(max_examples=400, deadline=None, derandomize=True, database=None)
@given(
    centre=st.one_of(
        st.floats(-40.0, 40.0), st.floats(-1e15, 1e15), st.sampled_from([math.pi, -math.pi])
    ),
    width=st.floats(0.0, 7.0),
    other=st.sampled_from([0.0, math.inf, -math.inf]),
)
def test_recentre_box_is_the_scalar_recentre_bit_for_bit(centre, width, other) -> None:
    """``recentre_box`` (compiled, also the predictor's pass) = the scalar ``recentre`` of
    each angle, to the bit; positions untouched."""
    lo = np.array([0.0, 0.0, 0.0, centre - width / 2, 0.1 + other, centre])
    hi = np.array([1.0, 1.0, 1.0, centre + width / 2, 0.2 + abs(other), centre + width])
    b_lo, b_hi = lo.copy(), hi.copy()
    recentre_angles(b_lo, b_hi)
    for c in range(6):
        want = angles.recentre(float(lo[c]), float(hi[c])) if c in ANGLES else (lo[c], hi[c])
        assert (b_lo[c], b_hi[c]) == want


def test_recentre_leaves_centred_and_unbounded_intervals_unchanged() -> None:
    assert angles.recentre(-3.0, 3.1) == (-3.0, 3.1)
    assert angles.recentre(-math.inf, 1.0) == (-math.inf, 1.0)


# --- intersection modulo 2π -----------------------------------------------------


def test_roll_across_pi_meets_its_wrapped_measurement() -> None:
    """A predicted roll past +π and a measured roll wrapped to -π share angles."""
    lo, hi = angles.intersect(math.pi - 0.005, math.pi + 0.001, -math.pi + 0.0005, -math.pi + 0.003)
    assert math.pi + 0.0004 < lo < math.pi + 0.0006 and hi == math.pi + 0.001
    assert angles.intersect(0.0, 1.0, 2.0, 3.0) == angles.EMPTY
    assert angles.intersect(0.0, 1.0, 2.0 + 2 * math.pi, 3.0 + 2 * math.pi) == angles.EMPTY


def test_two_pieces_give_their_hull_and_covering_sets_constrain_nothing() -> None:
    # [5, 7] meets [0, 6] as [5, 6] and as [0, 7 - 2π]: the hull is [0, 6]
    assert angles.intersect(0.0, 6.0, 5.0, 7.0) == (0.0, 6.0)
    pi_hi = float(np.nextafter(np.pi, np.inf))
    assert angles.covers_circle(-pi_hi, pi_hi)
    assert not angles.covers_circle(-math.pi, math.pi)  # fl(2π) is short of 2π
    assert angles.intersect(1.0, 1.5, -pi_hi, pi_hi) == (1.0, 1.5)
    assert angles.intersect(-math.inf, math.inf, 1.0, 1.5) == (1.0, 1.5)
    assert angles.intersect(3.0, 2.0, 1.0, 1.5) == angles.EMPTY


def test_intersect_angles_box() -> None:
    a_lo = np.array([0.0, -np.inf, 1.0, math.pi - 0.01, 0.1, 2.0])
    a_hi = np.array([1.0, np.inf, 2.0, math.pi + 0.01, 0.2, 2.5])
    pi_hi = float(np.nextafter(np.pi, np.inf))
    b_lo = np.array([0.5, 3.0, 1.5, -math.pi - 0.001, 0.15, -pi_hi])
    b_hi = np.array([2.0, 4.0, 3.0, -math.pi + 0.005, 0.3, pi_hi])
    lo, hi = intersect_angles(a_lo, a_hi, b_lo, b_hi)
    assert list(lo[:3]) == [0.5, 3.0, 1.5] and list(hi[:3]) == [1.0, 4.0, 2.0]
    # the measured roll shifted by 2π: [π - 0.001, π + 0.005], inside the predicted one
    assert abs(lo[3] - (math.pi - 0.001)) < 1e-14 and abs(hi[3] - (math.pi + 0.005)) < 1e-14
    assert (lo[4], hi[4]) == (0.15, 0.2) and (lo[5], hi[5]) == (2.0, 2.5)


finite = st.floats(-60.0, 60.0, allow_nan=False)
width = st.one_of(st.floats(0.0, 8.0), st.just(math.inf), st.just(2 * math.pi))
fraction = st.floats(0.0, 1.0)


@settings(max_examples=400, deadline=None)
@given(
    a_lo=finite,
    a_w=width,
    u=fraction,
    m=st.one_of(st.integers(-6, 6), st.integers(-(10**6), 10**6)),
    d_lo=st.floats(0.0, 4.0),
    d_hi=st.floats(0.0, 4.0),
    swap=st.booleans(),
)
def test_intersection_keeps_every_common_angle(a_lo, a_w, u, m, d_lo, d_hi, swap) -> None:
    """An angle x in [a] and (modulo 2π) in [b] is in the result modulo 2π."""
    a_hi = a_lo + a_w
    x = min(a_hi, a_lo + u * (a_hi - a_lo)) if math.isfinite(a_w) else a_lo + 8 * u
    c = x + m * 2.0 * math.pi  # near the representative x + 2mπ
    b_lo, b_hi = c - d_lo, c + d_hi
    assume(_surely_in(x, m, b_lo, b_hi))
    if swap:  # x lies in [b] - 2mπ: the same statement with the roles exchanged
        (a_lo, a_hi), (b_lo, b_hi) = (b_lo, b_hi), (a_lo, a_hi)
    lo, hi = angles.intersect(a_lo, a_hi, b_lo, b_hi)
    assert _contains_mod_2pi(lo, hi, x), (a_lo, a_hi, b_lo, b_hi, x, lo, hi)
    # and the result never exceeds either operand where that one constrains
    if not angles.covers_circle(a_lo, a_hi):
        assert a_lo <= lo and hi <= a_hi
    elif not angles.covers_circle(b_lo, b_hi):
        assert (lo, hi) == (b_lo, b_hi)


bound = st.one_of(
    st.floats(-60.0, 60.0),
    st.floats(-1e16, 1e16),
    st.sampled_from([math.inf, -math.inf, math.pi, -math.pi, 2.0**50, -(2.0**50)]),
)


turns = st.one_of(st.integers(-3, 3), st.integers(-(10**9), 10**9))
offset = st.floats(-1e-6, 1e-6)


@settings(max_examples=500, deadline=None)
@given(
    a=st.lists(bound, min_size=6, max_size=6),
    b=st.lists(bound, min_size=6, max_size=6),
    m=st.lists(turns, min_size=3, max_size=3),
    d=st.lists(offset, min_size=6, max_size=6),
    near=st.booleans(),
)
def test_intersect_boxes_is_the_scalar_intersect_bit_for_bit(a, b, m, d, near) -> None:
    """``intersect_boxes`` = the scalar ``intersect`` of each angle, to the bit, on any
    bounds (empty, covering, unbounded, past 2**50) and on ``[b]`` within 1e-6 of
    ``[a] + 2mπ`` (the shifted bounds decide); positions as reals."""
    a_lo, a_hi = np.array(a[:3] * 2), np.array(a[3:] * 2)
    b_lo, b_hi = np.array(b[:3] * 2), np.array(b[3:] * 2)
    if near:  # finite [a], [b] its copy m turns away, give or take 1e-6 at each end
        a_lo = np.nan_to_num(a_lo, posinf=1.0, neginf=-1.0) % 6.0
        a_hi = a_lo + np.abs(np.nan_to_num(a_hi, posinf=1.0, neginf=-1.0)) % 6.0
        turn = np.array(m * 2) * TWO_PI
        b_lo, b_hi = a_lo + turn + np.array(d[:3] * 2), a_hi + turn + np.array(d[3:] * 2)
    lo, hi = intersect_angles(a_lo, a_hi, b_lo, b_hi)
    for c in range(6):
        if c in ANGLES:
            want = angles.intersect(a_lo[c], a_hi[c], b_lo[c], b_hi[c])
        else:
            want = (max(a_lo[c], b_lo[c]), min(a_hi[c], b_hi[c]))
        assert (lo[c], hi[c]) == want, (c, a_lo[c], a_hi[c], b_lo[c], b_hi[c])


def test_intersection_refuses_nan_bounds() -> None:
    with pytest.raises(ValueError, match="NaN"):
        angles.intersect(0.0, math.nan, 0.0, 1.0)
    lo, hi = np.zeros(6), np.ones(6)
    nan_hi = hi.copy()
    nan_hi[5] = math.nan
    with pytest.raises(ValueError, match="NaN"):
        intersect_angles(lo, hi, lo, nan_hi)


@settings(max_examples=300, deadline=None)
@given(a_lo=finite, a_w=st.floats(0.0, 6.0), b_lo=finite, b_w=st.floats(0.0, 6.0), u=fraction)
def test_intersection_of_unrelated_sets(a_lo, a_w, b_lo, b_w, u) -> None:
    """Random pairs: a point of [a] shared with [b] modulo 2π survives; an empty answer is right."""
    a_hi, b_hi = a_lo + a_w, b_lo + b_w
    x = min(a_hi, a_lo + u * a_w)
    lo, hi = angles.intersect(a_lo, a_hi, b_lo, b_hi)
    if _contains_mod_2pi(b_lo, b_hi, x):
        assert _contains_mod_2pi(lo, hi, x)
    if lo > hi:  # empty: no representative of [b] meets [a] (checked at both ends of [a])
        for end in (a_lo, a_hi):
            assert not _contains_mod_2pi(b_lo, b_hi, end)
