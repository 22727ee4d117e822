"""The frame's linear relaxation and LP contraction never lose a feasible pose.

* every row ``ā · (z - m) >= β`` of :func:`relaxation_rows` is implied by its
  side of the image box at *every* pose of the box and every landmark point
  of its box: checked in exact rational arithmetic (the rotation by
  rigorous Taylor bounds of sin and cos), so the centred form's remainder
  cannot be too small by even one rounding;
* :func:`lp_lower_bound` is a lower bound for *any* multipliers ``y >= 0``
  (checked exactly at feasible points), so the float simplex cannot make the
  LP contraction unsound;
* :func:`lp_contract` and :func:`centred_detection` keep a feasible pose in
  boxes around it (hypothesis), and do contract.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ivpose.sets.contractors import (
    centred_detection,
    centred_setup,
    new_centred_scratch,
)
from ivpose.sets.linear import (
    lp_contract,
    lp_lower_bound,
    new_lp_scratch,
    relaxation_rows,
)
from tests.sets.test_contractors import box_around, feasible_config, inside

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True, database=None)
EXACT = settings(max_examples=30, deadline=None, derandomize=True, database=None)
#: Half-widths of the boxes the paver's final boxes look like (m, m, m, rad, rad, rad).
SMALL = np.array([0.05, 0.05, 0.002, 0.003, 0.003, 0.02])


def small_boxes(rng: np.random.Generator, point: np.ndarray, n: int):
    """``n`` boxes of up to :data:`SMALL` around ``point`` (off-centre), containing it."""
    lo = point - rng.uniform(0.0, 1.0, (n, 6)) * SMALL * rng.uniform(0.05, 1.0, (n, 1))
    hi = point + rng.uniform(0.0, 1.0, (n, 6)) * SMALL * rng.uniform(0.05, 1.0, (n, 1))
    return lo, hi


# ---------------------------------------------------------------------------
# Exact rational arithmetic
# ---------------------------------------------------------------------------

#: Rational sin/cos below are within this of the true values (Taylor remainder).
TRIG_ERR = Fraction(1, 10**40)


def _sin_cos(x: Fraction) -> tuple[Fraction, Fraction]:
    """sin and cos of ``|x| <= 4`` to within :data:`TRIG_ERR` (alternating Taylor series).

    Past ``n > |x|`` the terms decrease, so the error is below the first
    omitted term; 80 terms make that far below ``TRIG_ERR``. The sums are
    then rounded to a multiple of ``2**-200`` (an error below ``2**-200``,
    far below ``TRIG_ERR / 10``): exact arithmetic on the 80-term sums, whose
    denominators have thousands of bits, would cost more than the rest of the
    check.
    """
    assert abs(x) <= 4
    s, c = Fraction(0), Fraction(0)
    term = Fraction(1)  # x^n / n!
    for n in range(80):
        if n % 4 == 0:
            c += term
        elif n % 4 == 1:
            s += term
        elif n % 4 == 2:
            c -= term
        else:
            s -= term
        term = term * x / (n + 1)
    assert abs(term) < TRIG_ERR / 10
    return _round_dyadic(s), _round_dyadic(c)


def _round_dyadic(x: Fraction) -> Fraction:
    """``x`` rounded to the nearest multiple of ``2**-200``."""
    return Fraction(round(x * 2**200), 2**200)


def _rotation(q) -> list[list[Fraction]]:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` with rational sin/cos."""
    sr, cr = _sin_cos(q[3])
    sp, cp = _sin_cos(q[4])
    sy, cy = _sin_cos(q[5])
    return [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]


def _side_value(v, M, t_rc, R, q, P) -> tuple[Fraction, Fraction]:
    """``v · M (R^T (P - t) - t_rc)``, ``R = _rotation(q)``, and a bound of its error."""
    d = [P[i] - q[i] for i in range(3)]
    p_r = [sum(R[i][k] * d[i] for i in range(3)) - t_rc[k] for k in range(3)]
    p_c = [sum(M[r][k] * p_r[k] for k in range(3)) for r in range(3)]
    value = sum(v[r] * p_c[r] for r in range(3))
    # each R entry is off by at most 7 TRIG_ERR (products of three values within TRIG_ERR of
    # numbers of modulus <= 1)
    scale = sum(abs(v[r]) * sum(abs(M[r][k]) for k in range(3)) for r in range(3))
    err = 7 * TRIG_ERR * scale * 3 * sum(abs(x) for x in d)
    return value, err


def _fr(x) -> list[Fraction]:
    return [Fraction(float(a)) for a in np.ravel(x)]


# ---------------------------------------------------------------------------
# Tests
# ---------------------------------------------------------------------------


@EXACT
@given(seed=st.integers(0, 2**32 - 1), distorted=st.booleans(), tilted=st.booleans())
def test_rows_hold_exactly_everywhere_in_the_box(seed, distorted, tilted) -> None:
    """``ā · (z - m) - β >= F(z)`` for any z in the box and P in its box (exact)."""
    rng = np.random.default_rng(seed)
    k = int(rng.integers(1, 4))
    cfg = feasible_config(rng, k, distorted, tilted)
    d = cfg.data()
    M = [_fr(row) for row in d.M]
    t_rc = _fr(d.t_rc)
    cs = new_centred_scratch()
    A, beta = np.empty((4 * k, 6)), np.empty(4 * k)
    for lo, hi in zip(*small_boxes(rng, cfg.pose, 3), strict=True):
        n = relaxation_rows(lo, hi, d.P, d.AB, d.M, d.t_rc, cs, A, beta)
        assert n == 4 * k
        m = np.minimum(np.maximum(0.5 * (lo + hi), lo), hi)
        for _ in range(3):
            z = _fr(lo + rng.uniform(0.0, 1.0, 6) * (hi - lo))
            z = [min(max(zi, Fraction(a)), Fraction(b)) for zi, a, b in zip(z, lo, hi, strict=True)]
            w = [zi - Fraction(float(mi)) for zi, mi in zip(z, m, strict=True)]
            R = _rotation(z)
            for j in range(k):
                u = [Fraction(rng.uniform()) for _ in range(3)]
                P = [
                    Fraction(a) + ui * (Fraction(b) - Fraction(a))
                    for (a, b), ui in zip(d.P[j], u, strict=True)
                ]
                ab = d.AB[j]
                sides = ((1, 0, -ab[0]), (-1, 0, ab[1]), (0, 1, -ab[2]), (0, -1, ab[3]))
                for s, v in enumerate(sides):
                    r = 4 * j + s
                    row = sum(Fraction(float(A[r, c])) * w[c] for c in range(6)) - Fraction(beta[r])
                    value, err = _side_value(_fr(v), M, t_rc, R, z, P)
                    gap = float(value + err - row)
                    assert row >= value + err, f"seed {seed}: row {r} below its side by {gap}"


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), distorted=st.booleans(), tilted=st.booleans())
def test_lp_bound_holds_for_any_multipliers(seed, distorted, tilted) -> None:
    """``c · w >= lp_lower_bound(y)`` at a feasible pose for random ``y >= 0`` and ``c`` (exact)."""
    rng = np.random.default_rng(seed)
    k = int(rng.integers(1, 7))
    cfg = feasible_config(rng, k, distorted, tilted)
    d = cfg.data()
    cs = new_centred_scratch()
    A, beta = np.empty((4 * k, 6)), np.empty(4 * k)
    for lo, hi in zip(*small_boxes(rng, cfg.pose, 4), strict=True):
        n = relaxation_rows(lo, hi, d.P, d.AB, d.M, d.t_rc, cs, A, beta)
        m = np.minimum(np.maximum(0.5 * (lo + hi), lo), hi)
        wl, wh = np.nextafter(lo - m, -np.inf), np.nextafter(hi - m, np.inf)
        w = [Fraction(float(p)) - Fraction(float(mi)) for p, mi in zip(cfg.pose, m, strict=True)]
        for _ in range(4):
            y = rng.exponential(1.0, n) * (rng.random(n) < 0.5)
            c = np.zeros(6) if rng.random() < 0.3 else rng.normal(size=6)
            bound = lp_lower_bound(A, beta, n, y, wl, wh, c)
            exact = sum(Fraction(float(c[i])) * w[i] for i in range(6))
            assert Fraction(bound) <= exact, f"seed {seed}: bound {bound} above {float(exact)}"


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), distorted=st.booleans(), tilted=st.booleans())
def test_lp_contract_keeps_feasible_point(seed, distorted, tilted) -> None:
    rng = np.random.default_rng(seed)
    k = int(rng.integers(1, 10))
    cfg = feasible_config(rng, k, distorted, tilted)
    d = cfg.data()
    lps = new_lp_scratch(k)
    dims = np.array([0, 1, 5])
    big_lo, big_hi = box_around(rng, cfg.pose, 4)
    s_lo, s_hi = small_boxes(rng, cfg.pose, 12)
    for lo0, hi0 in zip(np.vstack([big_lo, s_lo]), np.vstack([big_hi, s_hi]), strict=True):
        lo, hi = lo0.copy(), hi0.copy()
        assert lp_contract(lo, hi, d.P, d.AB, d.M, d.t_rc, dims, lps), f"seed {seed}: emptied"
        assert inside(lo, hi, cfg.pose), f"seed {seed}: feasible pose removed"
        assert np.all(lo >= lo0) and np.all(hi <= hi0)


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), distorted=st.booleans(), tilted=st.booleans())
def test_centred_detection_keeps_feasible_point(seed, distorted, tilted) -> None:
    rng = np.random.default_rng(seed)
    cfg = feasible_config(rng, 1, distorted, tilted)
    d = cfg.data()
    cs = new_centred_scratch()
    big_lo, big_hi = box_around(rng, cfg.pose, 6)
    s_lo, s_hi = small_boxes(rng, cfg.pose, 6)
    for lo0, hi0 in zip(np.vstack([big_lo, s_lo]), np.vstack([big_hi, s_hi]), strict=True):
        lo, hi = lo0.copy(), hi0.copy()
        if not centred_setup(lo, hi, d.M, d.t_rc, cs):
            assert not np.all(np.isfinite(lo0) & np.isfinite(hi0))
            continue
        for _ in range(2):  # a second pass on the contracted box, same set-up
            assert centred_detection(lo, hi, d.P[0], d.AB[0], cs), f"seed {seed}: emptied"
            assert inside(lo, hi, cfg.pose), f"seed {seed}: feasible pose removed"
        assert np.all(lo >= lo0) and np.all(hi <= hi0)


def test_lp_contracts_and_proves_boxes_empty() -> None:
    """The LP has teeth: it narrows small feasible boxes and empties boxes beside the set."""
    rng = np.random.default_rng(2017)
    dims = np.array([0, 1, 5])
    n_narrowed = n_empty = 0
    for _ in range(40):
        cfg = feasible_config(rng, 6, False, True, frac=0.5)
        d = cfg.data()
        lps = new_lp_scratch(6)
        half = np.array([0.2, 0.2, 0.001, 0.002, 0.002, 0.03])
        lo, hi = cfg.pose - half, cfg.pose + half
        w0 = hi - lo
        assert lp_contract(lo, hi, d.P, d.AB, d.M, d.t_rc, dims, lps)
        n_narrowed += bool(np.any((hi - lo)[dims] < 0.9 * w0[dims]))
        off = cfg.pose + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.3])
        n_empty += not lp_contract(off - half, off + half, d.P, d.AB, d.M, d.t_rc, dims, lps)
    assert n_narrowed >= 30 and n_empty >= 35, (n_narrowed, n_empty)
