"""Guaranteed prediction of the pose domain between images (paper, section IV-C).

Between two images the pose ``q = (x, y, z, roll, pitch, yaw)`` obeys the
differential inclusion ``q' ∈ f(q, [u])`` where ``u = (v_b, ω_b)`` is the
body-frame velocity and angular rate, known only to lie in a box ``[u]``
(measured value ± bound, one box per velocity row) and otherwise *any*
measurable function of time::

    d(x, y, z)/dt = R_wr(roll, pitch, yaw) · v_b,      R_wr = Rz(yaw) Ry(pitch) Rx(roll)
    roll'  = ωx + tan(pitch) (ωy sin(roll) + ωz cos(roll))
    pitch' = ωy cos(roll) − ωz sin(roll)
    yaw'   = (ωy sin(roll) + ωz cos(roll)) / cos(pitch)

The paper delegates this to "guaranteed integration" (its reference [19]:
validated Runge–Kutta, Alexandre dit Sandretto & Chapoutot 2016, the DynIBEX
library). Validated Runge–Kutta and Lohner/Taylor methods of order ``p > 1``
need ``f`` to be ``C^p`` *along the trajectory*, i.e. a smooth input; here
the input is only measurable, so we use the method that stays valid for
differential inclusions: a first-order interval Taylor (Euler) step on an
a-priori enclosure.

Method (one sub-step of length ``h``, ``h`` an interval ``[hl, hh]`` so that
the sub-steps cover ``[t0, t1]`` exactly despite rounding):

1. **A-priori enclosure** (Picard–Lindelöf test). Find a box ``[a~]`` of
   (roll, pitch) with ``[a0] + [0, hh]·f_att([a~], [ω])  ⊂  interior([a~])``
   by inflate-and-retry from ``[a0] + [0, hh]·f_att([a0], [ω])``; on failure
   after a few retries ``h`` is halved, and below ``max_step / 1024`` the
   coordinates that still fail are set to the whole real line (sound).
   Then every solution from ``[a0]`` stays in ``[a~]`` over ``[0, h]``: let
   ``s*`` be the last time up to which it stayed in ``[a~]``; then
   ``a(s*) = a0 + ∫_0^{s*} f ∈ [a0] + [0, hh]·f([a~]) ⊂ interior([a~])``
   and, solutions being continuous, it stays in ``[a~]`` a little longer:
   ``s* = h``. (Solutions are taken in Carathéodory's sense, absolutely
   continuous, with ``u`` measurable.) The attitude rates do not depend on yaw nor position, and
   the position rate does not depend on position, so only (roll, pitch) need
   the test; yaw's enclosure is ``[yaw0] + [0, hh]·f_yaw([a~], [ω])`` and the
   position needs no enclosure at all (this is the "attitude enclosure only"
   variant, and it is why unbounded x, y stay harmless).
2. **Picard refinement**. The enclosure is replaced by
   ``([a0] + [0, hh]·f([a~])) ∩ [a~]`` (``n_refine`` times, default 1):
   still an enclosure of the trajectory over the step, and tighter (this
   is what a tube fixed point, e.g. codac's ``CtcDeriv`` iterated with
   ``v = f(x, [u])``, converges to).
3. **Euler step**. ``[q](t + h) = [q0] + [h]·f([q~], [u])``. Sound because
   ``q(t+h) − q(t) = ∫_0^h f(q(s), u(s)) ds`` and the integrand lies, for
   almost every ``s``, in the box ``f([q~], [u])``; the integral of a
   measurable function with values in a convex set ``C`` is in ``h·C``
   (it is ``h`` times an average of points of ``C``). No smoothness of
   ``u`` is used: inputs may jump at any time inside a step.

Order: the method is first order. The local excess over the exact
reachable box is ``O(h²)`` (the spread of ``f`` over the motion within one
step), hence ``O(h)`` over a fixed horizon; with ``h = 0.02 s`` it is far
below the width the input bounds themselves create (see
``docs/prediction.md``). A higher-order Taylor or Runge–Kutta remainder
would need derivatives of ``u``, which a measurable input does not have.

Tight evaluation of ``f``: each rotation (``R_wr = Rz Ry Rx`` and the map
``(ωz, ωy) ↦ (ωy sin r + ωz cos r, ωy cos r − ωz sin r)``) is applied as a
2-D rotation of a box by an angle interval. Naive interval arithmetic loses
the dependency between ``cos a`` and ``sin a``; since the rotated vector is
linear in the box, its exact range is the hull over the four box corners,
and for one corner each component is a sinusoid in ``a`` whose extrema
(``±|corner|``) lie where the other component changes sign. This is exact up
to an a-priori rounding bound and cheaper than the naive form (about 140 ns
against 180 ns per rotation). ``tight=False`` keeps the naive evaluation.
Measured: within 0.6 % (position, yaw) and 2.3 % (roll, pitch) of the
sampled reachable hull over 1 s; the naive form loses up to 1 % more on x.

Angles are sets of reals: yaw may leave ``[-π, π]`` and is never wrapped. If
the pitch box reaches ``±π/2``, ``tan`` and ``1 / cos`` are unbounded and
roll and yaw become ``(-inf, inf)``; x, y, z stay finite (``|R_ij| <= 1``).
Infinite bounds of x and y pass through unchanged.

All numerics are ``@njit(cache=True)`` on ``(lo, hi)`` pairs from
:mod:`ivpose.interval.core` (outward rounded).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ivpose.estimation.rowstore import RowStore
from ivpose.interval import core as ia
from ivpose.interval.fpu import round_to_nearest
from ivpose.interval.rounding import add_down, add_up, decimal_box, next_up
from ivpose.model.angles import recentre_box_kernel

__all__ = ["Predictor", "step"]

INF = math.inf
_MAX_PICARD = 8  # inflate-and-retry iterations before halving the step
_MIN_STEP_FRACTION = 1.0 / 1024.0  # below max_step * this, fall back to unbounded angles


# --- interval rotations --------------------------------------------------------


@njit(cache=True)
def _rot_naive(al, ah, xl, xh, yl, yh):
    """Naive enclosure of ``(X cos a − Y sin a, X sin a + Y cos a)``."""
    cl, ch = ia.cos(al, ah)
    sl, sh = ia.sin(al, ah)
    p1l, p1h = ia.mul(cl, ch, xl, xh)
    p2l, p2h = ia.mul(sl, sh, yl, yh)
    ul, uh = ia.sub(p1l, p1h, p2l, p2h)
    p3l, p3h = ia.mul(sl, sh, xl, xh)
    p4l, p4h = ia.mul(cl, ch, yl, yh)
    vl, vh = ia.add(p3l, p3h, p4l, p4h)
    return ul, uh, vl, vh


#: Relative error bound of ``x cos a - y sin a`` (and ``x sin a + y cos a``)
#: evaluated in binary64 with libm sin/cos, relative to ``|x| + |y|``: libm is
#: trusted to 4 ulp (2 ulp documented, as in :mod:`ivpose.interval.rounding`),
#: i.e. ``4 * 2**-52 = 8.9e-16``, plus three roundings of ``2**-53`` each
#: (two products, one sum): ``1.2e-15``. We use ``2e-15``, which also absorbs
#: the rounding of ``value ± bound`` itself (at most ``2**-53 * (|x| + |y|)``).
_ROT_REL = 2e-15
_ROT_ABS = 1e-300  # underflow of the products (absolute error <= 2**-1074 each)
#: Statuses of :func:`_propagate_path_kernel` for times it does not take.
PATH_NOT_FINITE, PATH_NOT_INCREASING, PATH_BEFORE_ROWS = -1, -2, -3


@njit(cache=True)
def _norm_up(x: float, y: float) -> float:
    """Upper bound of ``|(x, y)|``, scaled so that no square under- or overflows.

    ``m sqrt(1 + s²)`` with ``m = max(|x|, |y|)``, ``s = min / m``: five
    roundings of at most ``2**-53`` each, covered by the factor ``1 + 4e-15``.
    """
    ax = abs(x)
    ay = abs(y)
    m = max(ax, ay)
    if m == 0.0:
        return 0.0
    s = min(ax, ay) / m
    return m * math.sqrt(1.0 + s * s) * (1.0 + 4e-15) + _ROT_ABS


@njit(cache=True)
def _extreme(ul, uh, dl, dh, gl, gh, r):
    """Add the critical value ``±r`` to ``[ul, uh]`` when it may lie at an end.

    ``[dl, dh]`` encloses the companion component (whose zeros are the
    critical points of this one) at an end of the angle interval, ``[gl,
    gh]`` this component there. An ambiguous sign of the companion means a
    critical point (where the component is ``±r``) may sit at that end; its
    sign is the sign of the component there, since ``g² + h² = r²``.
    """
    if dl <= 0.0 <= dh:
        if gl > 0.0:
            uh = max(uh, r)
        elif gh < 0.0:
            ul = min(ul, -r)
        else:
            ul = min(ul, -r)
            uh = max(uh, r)
    return ul, uh


@njit(cache=True)
def _rot_corners(al, ah, xl, xh, yl, yh):
    """Range of ``(g, h) = (X cos a − Y sin a, X sin a + Y cos a)`` over the box, by corners.

    For fixed ``a`` the map is linear in ``(X, Y)``, so its extremes over the
    box are at the four corners. For a corner, ``g' = -h`` and ``h' = g``
    (derivatives in ``a``), and ``g² + h² = r²``: over ``[al, ah]`` (width
    below 3 < π, so each component has at most one critical point) the range
    of ``g`` is the hull of its end values and of ``±r`` where ``h`` changes
    sign (``+r`` from ``h < 0`` to ``h > 0``, ``-r`` the other way); same
    for ``h`` with ``g``. End values are computed in binary64 and widened by
    the a-priori error bound ``_ROT_REL * (|X| + |Y|)``. Bounds must be finite.
    """
    c0 = math.cos(al)
    s0 = math.sin(al)
    c1 = math.cos(ah)
    s1 = math.sin(ah)
    ul = INF
    uh = -INF
    vl = INF
    vh = -INF
    for i in range(2):
        x = xl if i == 0 else xh
        for j in range(2):
            y = yl if j == 0 else yh
            e = _ROT_REL * (abs(x) + abs(y)) + _ROT_ABS
            g0 = x * c0 - y * s0
            h0 = x * s0 + y * c0
            g1 = x * c1 - y * s1
            h1 = x * s1 + y * c1
            g0l, g0h, h0l, h0h = g0 - e, g0 + e, h0 - e, h0 + e
            g1l, g1h, h1l, h1h = g1 - e, g1 + e, h1 - e, h1 + e
            cgl = min(g0l, g1l)
            cgh = max(g0h, g1h)
            chl = min(h0l, h1l)
            chh = max(h0h, h1h)
            max_g = h0h < 0.0 and h1l > 0.0
            min_g = h0l > 0.0 and h1h < 0.0
            max_h = g0l > 0.0 and g1h < 0.0
            min_h = g0h < 0.0 and g1l > 0.0
            amb_h = (h0l <= 0.0 <= h0h) or (h1l <= 0.0 <= h1h)
            amb_g = (g0l <= 0.0 <= g0h) or (g1l <= 0.0 <= g1h)
            if max_g or min_g or max_h or min_h or amb_h or amb_g:
                r = _norm_up(x, y)
                if max_g:
                    cgh = max(cgh, r)
                if min_g:
                    cgl = min(cgl, -r)
                if max_h:
                    chh = max(chh, r)
                if min_h:
                    chl = min(chl, -r)
                cgl, cgh = _extreme(cgl, cgh, h0l, h0h, g0l, g0h, r)
                cgl, cgh = _extreme(cgl, cgh, h1l, h1h, g1l, g1h, r)
                chl, chh = _extreme(chl, chh, g0l, g0h, h0l, h0h, r)
                chl, chh = _extreme(chl, chh, g1l, g1h, h1l, h1h, r)
            ul = min(ul, cgl)
            uh = max(uh, cgh)
            vl = min(vl, chl)
            vh = max(vh, chh)
    return ul, uh, vl, vh


@njit(cache=True)
def _rot(al, ah, xl, xh, yl, yh, tight):
    """Enclosure of the box ``[X] × [Y]`` rotated by any angle of ``[a]``."""
    if not tight:
        return _rot_naive(al, ah, xl, xh, yl, yh)
    if not (math.isfinite(xl) and math.isfinite(xh) and math.isfinite(yl) and math.isfinite(yh)):
        return _rot_naive(al, ah, xl, xh, yl, yh)
    if math.isfinite(al) and math.isfinite(ah) and ah - al < 3.0:
        return _rot_corners(al, ah, xl, xh, yl, yh)
    # wide or unbounded angle: both components are within the largest corner norm
    ul, uh, vl, vh = _rot_naive(al, ah, xl, xh, yl, yh)
    r = max(max(_norm_up(xl, yl), _norm_up(xl, yh)), max(_norm_up(xh, yl), _norm_up(xh, yh)))
    return max(ul, -r), min(uh, r), max(vl, -r), min(vh, r)


# --- the vector field ------------------------------------------------------------


@njit(cache=True)
def _f_att(rl, rh, pl, ph, u_lo, u_hi, tight):
    """Euler-angle rates (roll', pitch', yaw') over roll, pitch boxes and rates ``[ω]``."""
    wxl, wxh = u_lo[3], u_hi[3]
    wyl, wyh = u_lo[4], u_hi[4]
    wzl, wzh = u_lo[5], u_hi[5]
    # (q, pitch') = (wz cos r + wy sin r, wy cos r - wz sin r): (wz, wy) rotated by -roll
    ql, qh, dpl, dph = _rot(-rh, -rl, wzl, wzh, wyl, wyh, tight)
    tl, th = ia.tan(pl, ph)
    tql, tqh = ia.mul(tl, th, ql, qh)
    drl, drh = ia.add(wxl, wxh, tql, tqh)
    cpl, cph = ia.cos(pl, ph)
    dyl, dyh = ia.div(ql, qh, cpl, cph)
    return drl, drh, dpl, dph, dyl, dyh


@njit(cache=True)
def _f_pos(rl, rh, pl, ph, yl, yh, u_lo, u_hi, tight):
    """World velocity ``R_wr · v_b`` over attitude boxes and ``[v_b]``."""
    vxl, vxh = u_lo[0], u_hi[0]
    vyl, vyh = u_lo[1], u_hi[1]
    vzl, vzh = u_lo[2], u_hi[2]
    # Rx(roll): (vy, vz) -> (by, s)
    byl, byh, sl, sh = _rot(rl, rh, vyl, vyh, vzl, vzh, tight)
    # Ry(pitch): (vx, s) -> (bx, bz) is a rotation by -pitch
    bxl, bxh, bzl, bzh = _rot(-ph, -pl, vxl, vxh, sl, sh, tight)
    # Rz(yaw): (bx, by) -> (x', y')
    dxl, dxh, dyl, dyh = _rot(yl, yh, bxl, bxh, byl, byh, tight)
    return dxl, dxh, dyl, dyh, bzl, bzh


# --- one validated step ----------------------------------------------------------


@njit(cache=True)
def _inflate(lo, hi):
    """Candidate enclosure slightly wider than ``[lo, hi]`` (need not be rounded)."""
    d = 0.1 * (hi - lo) + 1e-12 + 1e-15 * max(abs(lo), abs(hi))
    if not math.isfinite(d):
        return lo if lo == -INF else -INF, hi if hi == INF else INF
    return lo - d, hi + d


@njit(cache=True)
def _inside(nl, nh, cl, ch) -> bool:
    """``[nl, nh]`` in the interior of ``[cl, ch]`` (an infinite end counts as interior)."""
    return (nl > cl or cl == -INF) and (nh < ch or ch == INF)


@njit(cache=True)
def _substep(q_lo, q_hi, u_lo, u_hi, hl, hh, tight, force, n_refine) -> bool:
    """One Euler step of exact length in ``[hl, hh]``, in place; False if Picard failed.

    With ``force`` the step never fails: coordinates whose a-priori test
    still fails are replaced by the real line.
    """
    r0l, r0h = q_lo[3], q_hi[3]
    p0l, p0h = q_lo[4], q_hi[4]
    y0l, y0h = q_lo[5], q_hi[5]
    # first guess: the Euler tube from the initial box, inflated
    frl, frh, fpl, fph, fyl, fyh = _f_att(r0l, r0h, p0l, p0h, u_lo, u_hi, tight)
    il, ih = ia.mul(0.0, hh, frl, frh)
    crl, crh = _inflate(*ia.add(r0l, r0h, il, ih))
    il, ih = ia.mul(0.0, hh, fpl, fph)
    cpl, cph = _inflate(*ia.add(p0l, p0h, il, ih))
    ok = False
    n_rl = n_rh = n_pl = n_ph = 0.0
    rounds = _MAX_PICARD + (3 if force else 0)
    for it in range(rounds):
        frl, frh, fpl, fph, fyl, fyh = _f_att(crl, crh, cpl, cph, u_lo, u_hi, tight)
        il, ih = ia.mul(0.0, hh, frl, frh)
        n_rl, n_rh = ia.add(r0l, r0h, il, ih)
        il, ih = ia.mul(0.0, hh, fpl, fph)
        n_pl, n_ph = ia.add(p0l, p0h, il, ih)
        in_r = _inside(n_rl, n_rh, crl, crh)
        in_p = _inside(n_pl, n_ph, cpl, cph)
        if in_r and in_p:
            ok = True
            break
        if force and it >= _MAX_PICARD:
            # give up on the failing coordinates: the real line is an enclosure
            if not in_r:
                crl, crh = -INF, INF
            if not in_p:
                cpl, cph = -INF, INF
            continue
        hrl, hrh = ia.hull(crl, crh, n_rl, n_rh)
        crl, crh = _inflate(hrl, hrh)
        hpl, hph = ia.hull(cpl, cph, n_pl, n_ph)
        cpl, cph = _inflate(hpl, hph)
    if not ok:
        return False
    # every solution stays in [n_r] x [n_p] over the step (and in yaw's tube)
    crl, crh, cpl, cph = n_rl, n_rh, n_pl, n_ph
    il, ih = ia.mul(0.0, hh, fyl, fyh)
    cyl, cyh = ia.add(y0l, y0h, il, ih)
    for _ in range(n_refine):
        frl, frh, fpl, fph, fyl, fyh = _f_att(crl, crh, cpl, cph, u_lo, u_hi, tight)
        il, ih = ia.mul(0.0, hh, frl, frh)
        crl, crh = ia.intersect(crl, crh, *ia.add(r0l, r0h, il, ih))
        il, ih = ia.mul(0.0, hh, fpl, fph)
        cpl, cph = ia.intersect(cpl, cph, *ia.add(p0l, p0h, il, ih))
        il, ih = ia.mul(0.0, hh, fyl, fyh)
        cyl, cyh = ia.intersect(cyl, cyh, *ia.add(y0l, y0h, il, ih))
    frl, frh, fpl, fph, fyl, fyh = _f_att(crl, crh, cpl, cph, u_lo, u_hi, tight)
    fxl, fxh, fyyl, fyyh, fzl, fzh = _f_pos(crl, crh, cpl, cph, cyl, cyh, u_lo, u_hi, tight)
    # Euler step q1 = q0 + [h] f([q~], [u]), attitude also kept inside its tube
    il, ih = ia.mul(hl, hh, fxl, fxh)
    q_lo[0], q_hi[0] = ia.add(q_lo[0], q_hi[0], il, ih)
    il, ih = ia.mul(hl, hh, fyyl, fyyh)
    q_lo[1], q_hi[1] = ia.add(q_lo[1], q_hi[1], il, ih)
    il, ih = ia.mul(hl, hh, fzl, fzh)
    q_lo[2], q_hi[2] = ia.add(q_lo[2], q_hi[2], il, ih)
    il, ih = ia.mul(hl, hh, frl, frh)
    q_lo[3], q_hi[3] = ia.intersect(crl, crh, *ia.add(r0l, r0h, il, ih))
    il, ih = ia.mul(hl, hh, fpl, fph)
    q_lo[4], q_hi[4] = ia.intersect(cpl, cph, *ia.add(p0l, p0h, il, ih))
    il, ih = ia.mul(hl, hh, fyl, fyh)
    q_lo[5], q_hi[5] = ia.intersect(cyl, cyh, *ia.add(y0l, y0h, il, ih))
    return True


@njit(cache=True)
def _advance(q_lo, q_hi, u_lo, u_hi, ta, tb, max_step, tight, n_refine) -> None:
    """Propagate ``[q]`` in place from ``ta`` to ``tb`` with the constant input box ``[u]``.

    Sub-steps of (at most) ``max_step``; the step is halved where the
    a-priori test fails, and doubled back afterwards.
    """
    span = tb - ta
    if not (span > 0.0):
        return
    n = max(1.0, math.ceil(span / max_step))
    h_nom = span / n
    h_min = h_nom * _MIN_STEP_FRACTION
    h_try = h_nom
    t = ta
    while t < tb:
        if tb - t <= h_try * (1.0 + 1e-9):
            t_next = tb
        else:
            t_next = t + h_try
            if t_next <= t:  # h_try below the spacing of doubles near t
                t_next = min(next_up(t), tb)
        hl = add_down(t_next, -t)  # the exact step length t_next - t is in [hl, hh]
        hh = add_up(t_next, -t)
        force = h_try <= h_min
        if _substep(q_lo, q_hi, u_lo, u_hi, hl, hh, tight, force, n_refine):
            t = t_next
            if h_try < h_nom:
                h_try = min(2.0 * h_try, h_nom)
        else:
            h_try = 0.5 * h_try


@njit(cache=True)
def _check_box(lo, hi) -> int:
    """0: a non-empty box; 1: empty (some ``lo > hi``); 2: a NaN bound."""
    status = 0
    for k in range(lo.shape[0]):
        if math.isnan(lo[k]) or math.isnan(hi[k]):
            return 2
        if lo[k] > hi[k]:
            status = 1
    return status


@njit(cache=True)
def _set_empty(lo, hi) -> None:
    for k in range(lo.shape[0]):
        lo[k] = INF
        hi[k] = -INF


@njit(cache=True)
def _step_kernel(q_lo, q_hi, u_lo, u_hi, dt, max_step, tight, n_refine) -> int:
    """In-place :func:`step`; returns 2 on a NaN bound, else 0."""
    s = max(_check_box(q_lo, q_hi), _check_box(u_lo, u_hi))
    if s == 2:
        return 2
    if s == 1:
        _set_empty(q_lo, q_hi)
        return 0
    _advance(q_lo, q_hi, u_lo, u_hi, 0.0, dt, max_step, tight, n_refine)
    return 0


@njit(cache=True)
def _propagate_kernel(q_lo, q_hi, t0, t1, times, rows_lo, rows_hi, max_step, tight, n_refine):
    """In-place propagation from ``t0`` to ``t1`` (``times[0] <= t0``) through the rows."""
    s = _check_box(q_lo, q_hi)
    if s == 2:
        return 2
    if s == 1:
        _set_empty(q_lo, q_hi)
        return 0
    n = times.shape[0]
    i = np.searchsorted(times, t0, side="right") - 1
    t = t0
    while t < t1:
        seg_end = t1
        if i + 1 < n and times[i + 1] < t1:
            seg_end = times[i + 1]
        _advance(q_lo, q_hi, rows_lo[i], rows_hi[i], t, seg_end, max_step, tight, n_refine)
        t = seg_end
        i += 1
    return 0


@njit(cache=True)
def _propagate_path_kernel(
    q_lo, q_hi, t0, targets, times, rows_lo, rows_hi, max_step, tight, n_refine, out_lo, out_hi
):  # fmt: skip
    """:func:`_propagate_kernel` from ``t0`` to each of ``targets`` in turn, recentred after each.

    Row ``m`` of ``out_lo, out_hi`` is the box at ``targets[m]``, propagated from
    the box at ``targets[m - 1]`` (``t0`` for the first) and then recentred
    (:func:`~ivpose.model.angles.recentre_box_kernel`): what successive
    ``propagate`` and ``recentre_box`` calls give, bit for bit. Returns the
    first non-zero status of :func:`_propagate_kernel`, else 0; before any
    work, :data:`PATH_NOT_FINITE`, :data:`PATH_NOT_INCREASING` or
    :data:`PATH_BEFORE_ROWS` for times it does not take.
    """
    if not math.isfinite(t0):
        return PATH_NOT_FINITE
    for m in range(targets.shape[0]):
        if not math.isfinite(targets[m]):
            return PATH_NOT_FINITE
    t = t0
    for m in range(targets.shape[0]):
        if not targets[m] > t:
            return PATH_NOT_INCREASING
        t = targets[m]
    if t0 < times[0]:
        return PATH_BEFORE_ROWS
    t = t0
    for m in range(targets.shape[0]):
        s = _propagate_kernel(
            q_lo, q_hi, t, targets[m], times, rows_lo, rows_hi, max_step, tight, n_refine
        )
        if s != 0:
            return s
        recentre_box_kernel(q_lo, q_hi)
        out_lo[m] = q_lo
        out_hi[m] = q_hi
        t = targets[m]
    return 0


@njit(cache=True)
def _row_boxes(values, vel_bound, rate_bound):
    """``value ± bound`` boxes, shape (n, 6) each, sound for the decimals read
    (:func:`~ivpose.interval.rounding.decimal_box`)."""
    n = values.shape[0]
    lo = np.empty((n, 6))
    hi = np.empty((n, 6))
    for i in range(n):
        for k in range(6):
            b = vel_bound if k < 3 else rate_bound
            lo[i, k], hi[i, k] = decimal_box(values[i, k], b)
    return lo, hi


# --- public API --------------------------------------------------------------------


def _as_box(lo: np.ndarray, hi: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Fresh float64 copies of shape (6,) (the kernels work in place)."""
    lo = np.array(lo, dtype=np.float64)
    hi = np.array(hi, dtype=np.float64)
    if lo.shape != (6,) or hi.shape != (6,):
        raise ValueError(f"{name} bounds must have shape (6,), got {lo.shape} and {hi.shape}")
    return lo, hi


def _check_step(max_step: float) -> float:
    max_step = float(max_step)
    if not (max_step > 0.0 and math.isfinite(max_step)):
        raise ValueError(f"max_step must be positive and finite, got {max_step!r}")
    return max_step


@round_to_nearest
def step(
    lo: np.ndarray,
    hi: np.ndarray,
    u_lo: np.ndarray,
    u_hi: np.ndarray,
    dt: float,
    max_step: float = 0.02,
    *,
    tight: bool = True,
    n_refine: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Enclosure of the pose at ``t + dt`` for a constant input box over ``[t, t + dt]``.

    Parameters
    ----------
    lo, hi : ndarray, shape (6,)
        Pose box ``(x, y, z, roll, pitch, yaw)`` at ``t``. Infinite bounds
        are allowed (x, y stay infinite; infinite angles give unbounded
        rates where they enter).
    u_lo, u_hi : ndarray, shape (6,)
        Box of the input ``(vx, vy, vz, wx, wy, wz)`` (body frame), valid
        over the whole step; the true input is any measurable function with
        values in it.
    dt : float
        Duration (s), ``>= 0``.
    max_step : float
        Largest Euler sub-step (s).
    tight : bool
        Use the exact (corner) range of the rotations (default); False uses
        naive interval evaluation.
    n_refine : int
        Picard refinements of the a-priori enclosure per sub-step.

    Returns
    -------
    lo, hi : ndarray, shape (6,)
        Outer enclosure of every state reachable at ``t + dt`` from
        ``[lo, hi]``. Angles are not wrapped. An empty input gives an empty
        box (``lo = inf``, ``hi = -inf``).
    """
    q_lo, q_hi = _as_box(lo, hi, "state")
    ul, uh = _as_box(u_lo, u_hi, "input")
    dt = float(dt)
    if not (dt >= 0.0 and math.isfinite(dt)):
        raise ValueError(f"dt must be finite and >= 0, got {dt!r}")
    if _step_kernel(q_lo, q_hi, ul, uh, dt, _check_step(max_step), bool(tight), int(n_refine)):
        raise ValueError("state or input bounds contain NaN")
    return q_lo, q_hi


class Predictor:
    """Guaranteed propagation of pose boxes through a flight's velocity rows.

    Parameters
    ----------
    velocity : ndarray, shape (n, 7)
        Rows ``t, vx, vy, vz, wx, wy, wz`` (``t`` strictly increasing). Row
        ``i`` promises the true input within ``value ± bound`` over
        ``[t_i, t_{i+1})``; the last row holds from its time onwards.
    velocity_bound : float
        Half-width on each linear velocity component (m/s).
    angular_rate_bound : float
        Half-width on each angular rate component (rad/s).
    max_step : float
        Largest Euler sub-step (s); steps also split at row boundaries.
    tight, n_refine
        As in :func:`step`.
    """

    @round_to_nearest
    def __init__(
        self,
        velocity: np.ndarray,
        velocity_bound: float,
        angular_rate_bound: float,
        max_step: float = 0.02,
        *,
        tight: bool = True,
        n_refine: int = 1,
    ) -> None:
        vel = np.array(velocity, dtype=np.float64)
        if vel.ndim != 2 or vel.shape[1] != 7 or vel.shape[0] == 0:
            raise ValueError(f"velocity must have shape (n, 7) with n >= 1, got {vel.shape}")
        if not np.isfinite(vel).all():
            raise ValueError("velocity rows contain NaN or infinite values")
        if vel.shape[0] > 1 and not (np.diff(vel[:, 0]) > 0).all():
            raise ValueError("velocity times must be strictly increasing")
        vb, wb = float(velocity_bound), float(angular_rate_bound)
        if not (vb >= 0.0 and wb >= 0.0 and math.isfinite(vb) and math.isfinite(wb)):
            raise ValueError("velocity and angular-rate bounds must be finite and >= 0")
        self.velocity_bound, self.rate_bound = vb, wb
        # times, lower and upper input boxes of the rows kept (views: times, rows_lo, rows_hi)
        self._rows = RowStore((), (6,), (6,))
        self._rows.append(vel[:, 0], *_row_boxes(np.ascontiguousarray(vel[:, 1:]), vb, wb))
        self.max_step = _check_step(max_step)
        self.tight = bool(tight)
        self.n_refine = int(n_refine)

    @round_to_nearest
    def extend(self, velocity: np.ndarray) -> None:
        """Append velocity rows ``(m, 7)`` as they arrive (times after the last row's).

        Row ``i`` holds until the next one; the previously last row, which
        held "from its time onwards", now ends where the first new row begins.
        """
        vel = np.array(velocity, dtype=np.float64).reshape(-1, 7)
        if vel.shape[0] == 0:
            return
        if not np.isfinite(vel).all():
            raise ValueError("velocity rows contain NaN or infinite values")
        ordered = vel[0, 0] > self.times[-1]
        if vel.shape[0] > 1:
            ordered = ordered and (vel[1:, 0] > vel[:-1, 0]).all()
        if not ordered:
            raise ValueError(
                f"velocity times must be strictly increasing (row at t={vel[0, 0]!r} after "
                f"t={self.times[-1]!r})"
            )
        lo, hi = _row_boxes(np.ascontiguousarray(vel[:, 1:]), self.velocity_bound, self.rate_bound)
        self._rows.append(vel[:, 0], lo, hi)

    def _extend_boxes(self, times: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        """Append rows whose input boxes are already computed (:class:`FlightFeed`).

        ``times`` must increase strictly and ``lo, hi`` be ``_row_boxes`` of
        the rows with this predictor's bounds (the caller checked the whole
        table once); only the join with the rows kept is checked here.
        """
        if not times[0] > self.times[-1]:
            raise ValueError(
                f"velocity times must be strictly increasing (row at t={times[0]!r} after "
                f"t={self.times[-1]!r})"
            )
        self._rows.append(times, lo, hi)

    @property
    def times(self) -> np.ndarray:
        """Times of the rows kept (a view, valid until the next :meth:`extend`)."""
        return self._rows.view(0)

    @property
    def rows_lo(self) -> np.ndarray:
        """Lower corners ``(n, 6)`` of the rows' input boxes."""
        return self._rows.view(1)

    @property
    def rows_hi(self) -> np.ndarray:
        """Upper corners ``(n, 6)`` of the rows' input boxes."""
        return self._rows.view(2)

    def discard_before(self, t: float) -> None:
        """Forget the rows that end before ``t`` (the row in force at ``t`` is kept).

        A live estimator calls this with the oldest time it may still
        propagate from, so that memory stays bounded over any flight length.
        """
        i = int(np.searchsorted(self.times, t, side="right")) - 1
        if i > 0:
            self._rows.drop_front(i)

    def input_box(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The input box ``[u]`` in force at time ``t``."""
        i = int(np.searchsorted(self.times, t, side="right")) - 1
        if i < 0:
            raise ValueError(f"t={t!r} is before the first velocity row ({self.times[0]!r})")
        return self.rows_lo[i].copy(), self.rows_hi[i].copy()

    @round_to_nearest
    def propagate(
        self, lo: np.ndarray, hi: np.ndarray, t0: float, t1: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Enclosure at ``t1`` of all states in ``[lo, hi]`` at ``t0``.

        Parameters
        ----------
        lo, hi : ndarray, shape (6,)
            Pose box at ``t0``.
        t0, t1 : float
            Times, ``times[0] <= t0 <= t1``. The integration splits at every
            velocity row boundary in between.

        Returns
        -------
        lo, hi : ndarray, shape (6,)
            New arrays (the inputs are not modified).
        """
        q_lo, q_hi = _as_box(lo, hi, "state")
        t0, t1 = float(t0), float(t1)
        if not (math.isfinite(t0) and math.isfinite(t1)):
            raise ValueError("t0 and t1 must be finite")
        if t1 < t0:
            raise ValueError(f"cannot propagate backwards (t0={t0!r} > t1={t1!r})")
        if t0 < self.times[0]:
            raise ValueError(f"t0={t0!r} is before the first velocity row ({self.times[0]!r})")
        status = _propagate_kernel(
            q_lo,
            q_hi,
            t0,
            t1,
            self.times,
            self.rows_lo,
            self.rows_hi,
            self.max_step,
            self.tight,
            self.n_refine,
        )
        if status:
            raise ValueError("state bounds contain NaN")
        return q_lo, q_hi

    @round_to_nearest
    def propagate_path(
        self, lo: np.ndarray, hi: np.ndarray, t0: float, targets: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Boxes at each of ``targets``, propagated in turn and recentred, in one compiled pass.

        Row ``m`` is what :meth:`propagate` from the box at ``targets[m - 1]``
        (``t0`` for the first) followed by
        :func:`~ivpose.model.angles.recentre_box` gives, bit for bit: the
        estimator's predict epochs between two images.

        Parameters
        ----------
        lo, hi : ndarray, shape (6,)
            Pose box at ``t0``.
        t0 : float
        targets : ndarray, shape (m,)
            Finite times, strictly increasing, the first after ``t0``.

        Returns
        -------
        lo, hi : ndarray, shape (m, 6)
        """
        q_lo, q_hi = _as_box(lo, hi, "state")
        t0 = float(t0)
        ts = np.array(targets, dtype=np.float64).reshape(-1)
        out_lo = np.empty((ts.size, 6))
        out_hi = np.empty((ts.size, 6))
        times = self.times
        # the kernel checks the times first (a few comparisons instead of NumPy calls)
        status = _propagate_path_kernel(
            q_lo, q_hi, t0, ts, times, self.rows_lo, self.rows_hi, self.max_step,
            self.tight, self.n_refine, out_lo, out_hi,
        )  # fmt: skip
        if status == PATH_NOT_FINITE:
            raise ValueError("t0 and the target times must be finite")
        if status == PATH_NOT_INCREASING:
            raise ValueError("target times must increase strictly from t0")
        if status == PATH_BEFORE_ROWS:
            raise ValueError(f"t0={t0!r} is before the first velocity row ({times[0]!r})")
        if status:
            raise ValueError("state bounds contain NaN")
        return out_lo, out_hi
