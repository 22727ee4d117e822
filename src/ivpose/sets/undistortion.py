"""Guaranteed undistortion of a pixel box: an enclosure of the inverse lens map.

A detection ``(u, v)`` with pixel error bound ``p`` says that the distorted
normalized coordinates ``D(a, b)`` of the landmark lie in the box
``[P] = ([u ± p] - cx) / fx × ([v ± p] - cy) / fy``, with ``D`` the
Brown–Conrady map (OpenCV's ``k1, k2, p1, p2, k3``)::

    D(a, b) = (a rad + ta, b rad + tb),   rad = 1 + k1 s + k2 s² + k3 s³,  s = a² + b²,
    ta = 2 p1 a b + p2 (s + 2 a²),        tb = p1 (s + 2 b²) + 2 p2 a b.

:func:`undistort_boxes` returns, for each ``[P]``, a box enclosing every
undistorted point ``(a, b)`` of the model's domain of validity, the disk
``a² + b² <= r_max²`` (``r_max`` from
:func:`ivpose.sets.contractors.monotone_radius`; points past it are assumed
not to be detected, see ``docs/solver.md``), with ``D(a, b) ∈ [P]``. The
frame constraints get it through
:func:`ivpose.sets.contractors.undistort_pixel_box`. It is the hull that the
previous 2-D branch and bound (:func:`paving_undistort_boxes`) found in
milliseconds, in microseconds, by these steps, each sound on its own (all
arithmetic is outward rounded with :mod:`ivpose.interval.core`):

1. **Initial box.** ``|t(a, b)| <= c_t s`` for a constant ``c_t`` of ``p1,
   p2``, so a preimage at radius ``r`` has
   ``|rad(r²)| r - c_t r² <= |p| <= |rad(r²)| r + c_t r²``. A per-lens table
   of interval bounds of both sides on 512 cells of ``[0, r_max]`` (with
   prefix maxima and suffix minima, searched by bisection) gives ``[r]``,
   then ``a ∈ ([Pa] ± ca r²) / rad([r]²)``, ``b`` likewise.
2. **Contraction.** The fixed-point form ``a = (Pa - ta) / rad``,
   ``b = (Pb - tb) / rad`` (boxes outside the disk dropped) and the
   Krawczyk operator ``K(X) = x̃ - C (D(x̃) - [P]) + (I - C J(X)) (X - x̃)``,
   ``C ≈ J(x̃)⁻¹``, which keeps every solution in ``X``.
3. **Exact hull where the map is proven regular.** If ``‖I - C J(X)‖∞ < 1``
   (every matrix of the interval Jacobian ``J(X)`` is then regular, so ``D``
   is injective on the convex box ``X`` and a local diffeomorphism) and ``X``
   lies in the open disk, the extreme points of the preimage lie on the
   preimage of the boundary of ``[P]`` (invariance of domain). Along an edge
   of ``[P]`` the preimage is a curve with ``dx/dt = J⁻¹ e``; where the sign
   of the relevant entry of ``adj(J)`` is constant over its enclosure, the
   coordinate is monotone and its extreme is at an end, a corner of ``[P]``,
   whose preimage is enclosed to a few ulps by an ε-inflated Krawczyk test
   (``K(X_ε) ⊆ X_ε`` proves a solution there, unique in ``X``). Where it is
   not (an edge crossing an axis: the curve is tangent to a side of the
   hull), the interior extremes are the zeros of
   ``G = (D_w - p_w, J12)``, enclosed by Krawczyk on ``G``; segments where
   that fails are bisected, best first, until the side is known to ``tol``.
4. **Elsewhere** (near the fold of the lens, where ``J`` becomes singular,
   or when the box reaches the disk's rim) each side of the hull by a
   best-first branch and bound on cells of the box of step 2: cells outside
   the disk dropped, the others contracted by the fixed-point form, the most
   extreme refined first down to ``tol``. Started from the whole square
   ``[-r_max, r_max]²`` this is the previous enclosure,
   :func:`paving_undistort_boxes` (kept as a reference).

Why by hand: no library of the project's stack (NumPy, SciPy, Numba; codac
only as an oracle) encloses the inverse of a parametric polynomial map over
a box in compiled, outward-rounded code.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit

from ivpose.interval.core import (
    add,
    div,
    iabs,
    intersect,
    mul,
    neg,
    scale,
    sqr,
    sqrt,
    sub,
)
from ivpose.interval.fpu import round_to_nearest
from ivpose.interval.rounding import (
    add_down,
    add_up,
    mul_down,
    mul_up,
)

INF = math.inf

#: Cells of the per-lens radius table of step 1.
_RADIUS_CELLS = 512
#: Pops of the best-first search over edge segments, per side of the hull (step 3).
_SIDE_BUDGET = 64
#: Cells per side of the branch and bound of step 4.
_BB_CELLS = 20000
#: Half-width of the ε box around a Newton point, relative to ``max(1, |x|)``.
_EPS_BOX = 1e-13

# Small vectors are tuples (passed by value: Numba refcounts every array
# argument of a call, which cost more than the arithmetic here).
# A box is (a_lo, a_hi, b_lo, b_hi), empty when a_lo > a_hi or b_lo > b_hi.
_EMPTY = (INF, -INF, INF, -INF)
# The lens tuple ``L`` (see _lens_constants).
_K1, _K2, _P1, _P2, _K3 = 0, 1, 2, 3, 4
_RMAX, _RMAX2_LO, _RMAX2_HI = 5, 6, 7
_3K3, _6P1, _6P2, _6K3 = 8, 10, 12, 14  # interval constants: (lo, hi) at i, i + 1
_CA, _CB, _CT = 16, 17, 18
# ``J``: the interval Jacobian (J11, J12 = J21, J22: lo, hi each) of D over a box.
# ``CM``: a preconditioner C (c11, c12, c21, c22) and M = I - C A (M11, M12, M21,
# M22: lo, hi each) for an interval matrix A; see _precondition.
_CM_NONE = (0.0,) * 12
# Per-node caches of step 3 (rows of the float array ``cache`` / entries of
# the int array ``state``, 0 = not computed): corner enclosures (rows 0-3,
# state 1 found / -1 none), each edge's preimage box and Jacobian (rows 4-7
# and 8-11, state 4-7: 1 / -1 none), zeros of G per edge (rows 12-15, state
# 8-11, see _critical_zeros).
_C_CORNER, _C_EDGE, _C_EDGE_J, _C_ZERO = 0, 4, 8, 12
_S_CORNER, _S_EDGE, _S_ZERO = 0, 4, 8
# Edge segments of the best-first search: rows of ``items``.
_I_V, _I_BOUND, _I_STATE, _I_EDGE = 8, 9, 10, 11
_OPEN, _FINAL, _SPLIT = 0.0, 1.0, 2.0  # to try the zeros of G, exact, to bisect


@njit(cache=True, error_model="numpy")
def _lens_constants(dist, r_max):
    """Outward-rounded constants of the lens used by every kernel below (array)."""
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    L = np.empty(19)
    L[_K1], L[_K2], L[_P1], L[_P2], L[_K3] = k1, k2, p1, p2, k3
    L[_RMAX] = r_max
    L[_RMAX2_LO] = mul_down(r_max, r_max)
    L[_RMAX2_HI] = mul_up(r_max, r_max)
    L[_3K3], L[_3K3 + 1] = scale(k3, 3.0, 3.0)
    L[_6P1], L[_6P1 + 1] = scale(p1, 6.0, 6.0)
    L[_6P2], L[_6P2 + 1] = scale(p2, 6.0, 6.0)
    L[_6K3], L[_6K3 + 1] = scale(k3, 6.0, 6.0)
    # |ta| <= (|p1| + 3 |p2|) s and |tb| <= (3 |p1| + |p2|) s since |2ab| <= s, s + 2a² <= 3s
    ca = add_up(abs(p1), mul_up(3.0, abs(p2)))
    cb = add_up(mul_up(3.0, abs(p1)), abs(p2))
    L[_CA], L[_CB] = ca, cb
    _, ct = sqrt(0.0, add_up(mul_up(ca, ca), mul_up(cb, cb)))
    L[_CT] = ct
    return L


# ---------------------------------------------------------------------------
# The lens map, its derivatives, in interval and in point arithmetic
# ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def distortion_terms(al, ah, bl, bh, k1, k2, p1, p2, k3):
    """Interval radial factor and tangential terms over the cell [a] x [b]."""
    a2l, a2h = sqr(al, ah)
    b2l, b2h = sqr(bl, bh)
    r2l, r2h = add(a2l, a2h, b2l, b2h)
    # Horner: 1 + r2 (k1 + r2 (k2 + r2 k3))
    tl, th = scale(k3, r2l, r2h)
    tl, th = add(tl, th, k2, k2)
    tl, th = mul(tl, th, r2l, r2h)
    tl, th = add(tl, th, k1, k1)
    tl, th = mul(tl, th, r2l, r2h)
    radl, radh = add(tl, th, 1.0, 1.0)
    abl, abh = mul(al, ah, bl, bh)
    # tangential a: 2 p1 a b + p2 (r2 + 2 a²); b: p1 (r2 + 2 b²) + 2 p2 a b
    u1l, u1h = scale(2.0 * p1, abl, abh)
    tmpl, tmph = scale(2.0, a2l, a2h)
    sl, sh = add(r2l, r2h, tmpl, tmph)
    u2l, u2h = scale(p2, sl, sh)
    tal, tah = add(u1l, u1h, u2l, u2h)
    tmpl, tmph = scale(2.0, b2l, b2h)
    sl, sh = add(r2l, r2h, tmpl, tmph)
    v1l, v1h = scale(p1, sl, sh)
    v2l, v2h = scale(2.0 * p2, abl, abh)
    tbl, tbh = add(v1l, v1h, v2l, v2h)
    return radl, radh, tal, tah, tbl, tbh


@njit(cache=True, error_model="numpy")
def _radial(sl, sh, L):
    """Interval ``rad(s) = 1 + s (k1 + s (k2 + s k3))``."""
    tl, th = scale(L[_K3], sl, sh)
    tl, th = add(tl, th, L[_K2], L[_K2])
    tl, th = mul(tl, th, sl, sh)
    tl, th = add(tl, th, L[_K1], L[_K1])
    tl, th = mul(tl, th, sl, sh)
    return add(tl, th, 1.0, 1.0)


@njit(cache=True, error_model="numpy")
def _drad(sl, sh, L):
    """Interval ``rad'(s) = k1 + s (2 k2 + 3 k3 s)``."""
    tl, th = mul(L[_3K3], L[_3K3 + 1], sl, sh)
    tl, th = add(tl, th, 2.0 * L[_K2], 2.0 * L[_K2])
    tl, th = mul(tl, th, sl, sh)
    return add(tl, th, L[_K1], L[_K1])


@njit(cache=True, error_model="numpy")
def _forward(X, L):
    """Interval ``D(X)``, a box."""
    al, ah, bl, bh = X
    radl, radh, tal, tah, tbl, tbh = distortion_terms(
        al, ah, bl, bh, L[_K1], L[_K2], L[_P1], L[_P2], L[_K3]
    )
    ml, mh = mul(al, ah, radl, radh)
    dal, dah = add(ml, mh, tal, tah)
    ml, mh = mul(bl, bh, radl, radh)
    dbl, dbh = add(ml, mh, tbl, tbh)
    return dal, dah, dbl, dbh


@njit(cache=True, error_model="numpy")
def _jacobian(X, L):
    """Interval Jacobian ``J`` of ``D`` over a box.

    ``J11 = rad + 2 a² rad' + 2 p1 b + 6 p2 a``,
    ``J12 = J21 = 2 a b rad' + 2 p1 a + 2 p2 b``,
    ``J22 = rad + 2 b² rad' + 6 p1 b + 2 p2 a``.
    """
    al, ah, bl, bh = X
    a2l, a2h = sqr(al, ah)
    b2l, b2h = sqr(bl, bh)
    sl, sh = add(a2l, a2h, b2l, b2h)
    radl, radh = _radial(sl, sh, L)
    drl, drh = _drad(sl, sh, L)
    p1, p2 = L[_P1], L[_P2]
    tl, th = mul(a2l, a2h, drl, drh)
    tl, th = scale(2.0, tl, th)
    j11l, j11h = add(radl, radh, tl, th)
    tl, th = scale(2.0 * p1, bl, bh)
    j11l, j11h = add(j11l, j11h, tl, th)
    tl, th = mul(L[_6P2], L[_6P2 + 1], al, ah)
    j11l, j11h = add(j11l, j11h, tl, th)
    tl, th = mul(b2l, b2h, drl, drh)
    tl, th = scale(2.0, tl, th)
    j22l, j22h = add(radl, radh, tl, th)
    tl, th = mul(L[_6P1], L[_6P1 + 1], bl, bh)
    j22l, j22h = add(j22l, j22h, tl, th)
    tl, th = scale(2.0 * p2, al, ah)
    j22l, j22h = add(j22l, j22h, tl, th)
    tl, th = mul(al, ah, bl, bh)
    tl, th = mul(tl, th, drl, drh)
    j12l, j12h = scale(2.0, tl, th)
    tl, th = scale(2.0 * p1, al, ah)
    j12l, j12h = add(j12l, j12h, tl, th)
    tl, th = scale(2.0 * p2, bl, bh)
    j12l, j12h = add(j12l, j12h, tl, th)
    return j11l, j11h, j12l, j12h, j22l, j22h


@njit(cache=True, error_model="numpy")
def _grad_j12(X, L):
    """Interval gradient of ``J12`` over a box.

    ``∂/∂a = 2 b rad' + 4 a² b rad'' + 2 p1``, ``∂/∂b = 2 a rad' + 4 a b² rad'' + 2 p2``,
    ``rad'' = 2 k2 + 6 k3 s``.
    """
    al, ah, bl, bh = X
    a2l, a2h = sqr(al, ah)
    b2l, b2h = sqr(bl, bh)
    sl, sh = add(a2l, a2h, b2l, b2h)
    drl, drh = _drad(sl, sh, L)
    tl, th = mul(L[_6K3], L[_6K3 + 1], sl, sh)
    ddl, ddh = add(tl, th, 2.0 * L[_K2], 2.0 * L[_K2])
    abl, abh = mul(al, ah, bl, bh)
    ql, qh = mul(abl, abh, ddl, ddh)  # a b rad''
    tl, th = mul(bl, bh, drl, drh)
    tl, th = scale(2.0, tl, th)
    ul, uh = mul(ql, qh, al, ah)
    ul, uh = scale(4.0, ul, uh)
    tl, th = add(tl, th, ul, uh)
    gal, gah = add(tl, th, 2.0 * L[_P1], 2.0 * L[_P1])
    tl, th = mul(al, ah, drl, drh)
    tl, th = scale(2.0, tl, th)
    ul, uh = mul(ql, qh, bl, bh)
    ul, uh = scale(4.0, ul, uh)
    tl, th = add(tl, th, ul, uh)
    gbl, gbh = add(tl, th, 2.0 * L[_P2], 2.0 * L[_P2])
    return gal, gah, gbl, gbh


@njit(cache=True, error_model="numpy")
def _forward_point(a, b, L):
    """``D(a, b)`` in floating point (for Newton guesses only, never for bounds)."""
    k1, k2, p1, p2, k3 = L[_K1], L[_K2], L[_P1], L[_P2], L[_K3]
    s = a * a + b * b
    rad = 1.0 + s * (k1 + s * (k2 + s * k3))
    da = a * rad + 2.0 * p1 * a * b + p2 * (s + 2.0 * a * a)
    db = b * rad + p1 * (s + 2.0 * b * b) + 2.0 * p2 * a * b
    return da, db


@njit(cache=True, error_model="numpy")
def _jacobian_point(a, b, L):
    """``J11, J12, J22`` of ``D`` at a point, in floating point (preconditioners)."""
    k1, k2, p1, p2, k3 = L[_K1], L[_K2], L[_P1], L[_P2], L[_K3]
    s = a * a + b * b
    rad = 1.0 + s * (k1 + s * (k2 + s * k3))
    drad = k1 + s * (2.0 * k2 + 3.0 * k3 * s)
    j11 = rad + 2.0 * a * a * drad + 2.0 * p1 * b + 6.0 * p2 * a
    j12 = 2.0 * a * b * drad + 2.0 * p1 * a + 2.0 * p2 * b
    j22 = rad + 2.0 * b * b * drad + 6.0 * p1 * b + 2.0 * p2 * a
    return j11, j12, j22


@njit(cache=True, error_model="numpy")
def _grad_j12_point(a, b, L):
    """Gradient of ``J12`` at a point, in floating point (preconditioner only)."""
    k1, k2, k3 = L[_K1], L[_K2], L[_K3]
    s = a * a + b * b
    drad = k1 + s * (2.0 * k2 + 3.0 * k3 * s)
    dd = 2.0 * k2 + 6.0 * k3 * s
    ga = 2.0 * b * drad + 4.0 * a * a * b * dd + 2.0 * L[_P1]
    gb = 2.0 * a * drad + 4.0 * a * b * b * dd + 2.0 * L[_P2]
    return ga, gb


# ---------------------------------------------------------------------------
# Boxes and the Krawczyk operator
# ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _is_box(X):
    return X[0] <= X[1] and X[2] <= X[3]


@njit(cache=True, error_model="numpy")
def _meet(X, K):
    """``X ∩ K`` (``_EMPTY`` if empty)."""
    al, ah = intersect(X[0], X[1], K[0], K[1])
    bl, bh = intersect(X[2], X[3], K[2], K[3])
    if not (al <= ah and bl <= bh):
        return _EMPTY
    return al, ah, bl, bh


@njit(cache=True, error_model="numpy")
def _width(X):
    return (X[1] - X[0]) + (X[3] - X[2])


@njit(cache=True, error_model="numpy")
def _mid(X):
    xa = min(max(0.5 * X[0] + 0.5 * X[1], X[0]), X[1])
    xb = min(max(0.5 * X[2] + 0.5 * X[3], X[2]), X[3])
    return xa, xb


@njit(cache=True, error_model="numpy")
def _mag(lo, hi):
    return max(abs(lo), abs(hi))


@njit(cache=True, error_model="numpy")
def _precondition(g11, g12, g21, g22, a11l, a11h, a12l, a12h, a21l, a21h, a22l, a22h):
    """``(‖M‖∞ bound, CM)``: ``C = G⁻¹`` for a point matrix ``G``, ``M = I - C A``.

    Any ``C`` is sound; ``C ≈ A(x̃)⁻¹`` makes ``K`` tight. A bound below 1
    proves ``C`` and every matrix of ``A`` regular. ``(inf, _CM_NONE)`` when
    ``G`` is singular.
    """
    det = g11 * g22 - g12 * g21
    if not (abs(det) > 1e-300) or not math.isfinite(det):
        return INF, _CM_NONE
    c11, c12, c21, c22 = g22 / det, -g12 / det, -g21 / det, g11 / det
    tl, th = add(*scale(c11, a11l, a11h), *scale(c12, a21l, a21h))
    m11l, m11h = sub(1.0, 1.0, tl, th)
    tl, th = add(*scale(c11, a12l, a12h), *scale(c12, a22l, a22h))
    m12l, m12h = neg(tl, th)
    tl, th = add(*scale(c21, a11l, a11h), *scale(c22, a21l, a21h))
    m21l, m21h = neg(tl, th)
    tl, th = add(*scale(c21, a12l, a12h), *scale(c22, a22l, a22h))
    m22l, m22h = sub(1.0, 1.0, tl, th)
    n1 = add_up(_mag(m11l, m11h), _mag(m12l, m12h))
    n2 = add_up(_mag(m21l, m21h), _mag(m22l, m22h))
    cm = (c11, c12, c21, c22, m11l, m11h, m12l, m12h, m21l, m21h, m22l, m22h)
    return max(n1, n2), cm


@njit(cache=True, error_model="numpy")
def _krawczyk_apply(X, xa, xb, f1l, f1h, f2l, f2h, CM):
    """``K = x̃ - C f(x̃) + M (X - x̃)`` for ``f(x̃) ∈ [f1] × [f2]``.

    Every zero of ``f`` in ``X`` is in ``K`` when ``M ⊇ I - C A`` for an
    interval matrix ``A`` that holds the Jacobian of ``f`` over a box
    containing ``X`` (mean value theorem, row by row).
    """
    dal, dah = sub(X[0], X[1], xa, xa)
    dbl, dbh = sub(X[2], X[3], xb, xb)
    tl, th = add(*scale(CM[0], f1l, f1h), *scale(CM[1], f2l, f2h))
    kl, kh = sub(xa, xa, tl, th)
    kl, kh = add(kl, kh, *mul(CM[4], CM[5], dal, dah))
    kal, kah = add(kl, kh, *mul(CM[6], CM[7], dbl, dbh))
    tl, th = add(*scale(CM[2], f1l, f1h), *scale(CM[3], f2l, f2h))
    kl, kh = sub(xb, xb, tl, th)
    kl, kh = add(kl, kh, *mul(CM[8], CM[9], dal, dah))
    kbl, kbh = add(kl, kh, *mul(CM[10], CM[11], dbl, dbh))
    return kal, kah, kbl, kbh


@njit(cache=True, error_model="numpy")
def _krawczyk_with(X, P, L, CM):
    """``K`` for ``D(x) ∈ P`` over ``X`` with a ``CM`` computed over a box ``⊇ X``."""
    xa, xb = _mid(X)
    dal, dah, dbl, dbh = _forward((xa, xa, xb, xb), L)
    fal, fah = sub(dal, dah, P[0], P[1])
    fbl, fbh = sub(dbl, dbh, P[2], P[3])
    return _krawczyk_apply(X, xa, xb, fal, fah, fbl, fbh, CM)


@njit(cache=True, error_model="numpy")
def _krawczyk(X, P, L):
    """Krawczyk operator for ``D(x) ∈ P``: ``(‖M‖∞ bound, K, J(X), CM)``.

    ``K`` encloses every solution in ``X`` (``K = X`` and the bound is
    ``inf`` when no preconditioner could be formed). A bound below 1 proves
    every matrix of ``J(X)`` regular.
    """
    xa, xb = _mid(X)
    j11, j12, j22 = _jacobian_point(xa, xb, L)
    J = _jacobian(X, L)
    norm, CM = _precondition(j11, j12, j12, j22, J[0], J[1], J[2], J[3], J[2], J[3], J[4], J[5])
    if norm == INF:
        return INF, X, J, CM
    return norm, _krawczyk_with(X, P, L, CM), J, CM


@njit(cache=True, error_model="numpy")
def _krawczyk_critical(X, w, pw, L):
    """Krawczyk for ``G(x) = (D_w(x) - pw, J12(x)) = 0`` over ``X``: ``(bound, K)``.

    Along the preimage of an edge of ``P`` where ``D_w = pw`` (the other
    coordinate varying), ``x_w`` has ``d x_w / dt = -J12 / det J``: its
    interior extremes are zeros of ``G``. ``K`` encloses all of them in ``X``.
    """
    xa, xb = _mid(X)
    j11, j12, j22 = _jacobian_point(xa, xb, L)
    ga, gb = _grad_j12_point(xa, xb, L)
    J = _jacobian(X, L)
    gal, gah, gbl, gbh = _grad_j12(X, L)
    if w == 0:
        norm, CM = _precondition(j11, j12, ga, gb, J[0], J[1], J[2], J[3], gal, gah, gbl, gbh)
    else:
        norm, CM = _precondition(j12, j22, ga, gb, J[2], J[3], J[4], J[5], gal, gah, gbl, gbh)
    if norm == INF:
        return INF, X
    pt = (xa, xa, xb, xb)
    dal, dah, dbl, dbh = _forward(pt, L)
    if w == 0:
        f1l, f1h = sub(dal, dah, pw, pw)
    else:
        f1l, f1h = sub(dbl, dbh, pw, pw)
    Jp = _jacobian(pt, L)
    return norm, _krawczyk_apply(X, xa, xb, f1l, f1h, Jp[2], Jp[3], CM)


# ---------------------------------------------------------------------------
# Steps 1-2: initial box and contraction
# ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _radius_table(L, n):
    """Per-lens table of bounds of ``|rad(r²)| r ∓ c_t r²`` on ``n`` cells of ``[0, r_max]``.

    ``L`` is the lens array. Rows: 0 cell ends (n + 1), 1 prefix maximum of
    row 3, 2 suffix minimum of row 4, 3 upper bound of ``|rad| r + c_t r²``
    on the cell, 4 lower bound of ``|rad| r - c_t r²`` on the cell.
    """
    r_max = L[_RMAX]
    T = np.full((5, n + 1), np.inf)
    for i in range(n + 1):
        T[0, i] = r_max * i / n
    T[0, 0], T[0, n] = 0.0, r_max
    for i in range(n):
        sl, sh = sqr(T[0, i], T[0, i + 1])
        radl, radh = _radial(sl, sh, L)
        al, ah = iabs(radl, radh)
        gl, gh = mul(al, ah, T[0, i], T[0, i + 1])
        tl, th = scale(L[_CT], sl, sh)
        _, T[3, i] = add(gl, gh, tl, th)
        T[4, i], _ = sub(gl, gh, tl, th)
    T[1, 0] = T[3, 0]
    for i in range(1, n):
        T[1, i] = max(T[1, i - 1], T[3, i])
    T[2, n - 1] = T[4, n - 1]
    for i in range(n - 2, -1, -1):
        T[2, i] = min(T[2, i + 1], T[4, i])
    return T


@njit(cache=True, error_model="numpy")
def _radius_range(rho_lo, rho_hi, T):
    """Hull ``[r_lo, r_hi]`` of the table cells that ``|p| ∈ [rho_lo, rho_hi]`` allows; NaN if none.

    A preimage of ``p`` at radius ``r`` has ``|rad| r - c_t r² <= |p| <= |rad| r + c_t r²``.
    The prefix maxima (suffix minima) exclude every cell before (after) the
    search position at once.
    """
    n = T.shape[1] - 1
    i = np.searchsorted(T[1, :n], rho_lo)
    while i < n and not (T[3, i] >= rho_lo and T[4, i] <= rho_hi):
        i += 1
    if i >= n:
        return math.nan, math.nan
    j = np.searchsorted(T[2, :n], rho_hi, side="right") - 1
    while j > i and not (T[3, j] >= rho_lo and T[4, j] <= rho_hi):
        j -= 1
    return T[0, i], T[0, j + 1]


@njit(cache=True, error_model="numpy")
def _initial_box(P, L, T):
    """Step 1: a box holding every preimage of ``P`` in the disk (``_EMPTY`` if none)."""
    a2l, a2h = sqr(P[0], P[1])
    b2l, b2h = sqr(P[2], P[3])
    sl, sh = add(a2l, a2h, b2l, b2h)
    rho_lo, rho_hi = sqrt(sl, sh)
    r_lo, r_hi = _radius_range(rho_lo, rho_hi, T)
    if math.isnan(r_lo):
        return _EMPTY
    X = (-r_hi, r_hi, -r_hi, r_hi)
    sl, sh = sqr(r_lo, r_hi)
    radl, radh = _radial(sl, sh, L)
    if not (radl > 0.0):
        return X
    # a rad = Pa - ta with |ta| <= ca s, b likewise
    ta = mul_up(L[_CA], sh)
    tb = mul_up(L[_CB], sh)
    nal, nah = div(*add(P[0], P[1], -ta, ta), radl, radh)
    nbl, nbh = div(*add(P[2], P[3], -tb, tb), radl, radh)
    return _meet(X, (nal, nah, nbl, nbh))


@njit(cache=True, error_model="numpy")
def _fixed_point(X, P, L):
    """One step of ``a ∈ (Pa - ta) / rad``, ``b ∈ (Pb - tb) / rad`` and the disk."""
    radl, radh, tal, tah, tbl, tbh = distortion_terms(
        X[0], X[1], X[2], X[3], L[_K1], L[_K2], L[_P1], L[_P2], L[_K3]
    )
    nal, nah = div(*sub(P[0], P[1], tal, tah), radl, radh)
    nbl, nbh = div(*sub(P[2], P[3], tbl, tbh), radl, radh)
    Y = _meet(X, (nal, nah, nbl, nbh))
    if not _is_box(Y):
        return _EMPTY
    a2l, _ = sqr(Y[0], Y[1])
    b2l, _ = sqr(Y[2], Y[3])
    if add_down(a2l, b2l) > L[_RMAX2_HI]:  # outside the disk
        return _EMPTY
    return Y


@njit(cache=True, error_model="numpy")
def _in_open_disk(X, L):
    _, a2h = sqr(X[0], X[1])
    _, b2h = sqr(X[2], X[3])
    return add_up(a2h, b2h) < L[_RMAX2_LO]


@njit(cache=True, error_model="numpy")
def _adj_sign(c, v, J, sgn):
    """Sign (+1, -1, 0 unknown) of ``d x_c / d P_v = adj(J)[c, v] / det J`` over a box.

    ``adj(J) = [[J22, -J12], [-J12, J11]]``; ``sgn`` is the sign of ``det J``.
    """
    if c != v:
        el, eh = -J[3], -J[2]
    elif c == 0:
        el, eh = J[4], J[5]
    else:
        el, eh = J[0], J[1]
    if sgn < 0:
        el, eh = -eh, -el
    if el > 0.0:
        return 1
    if eh < 0.0:
        return -1
    return 0


@njit(cache=True, error_model="numpy")
def _node_signs(J):
    """``(sgn, m00, m01, m11)``: sign of ``det J`` (0: unknown), signs of ``d x_c / d P_v``."""
    dl, dh = sub(*mul(J[0], J[1], J[4], J[5]), *sqr(J[2], J[3]))
    sgn = 1 if dl > 0.0 else (-1 if dh < 0.0 else 0)
    if sgn == 0:
        return 0, 0, 0, 0
    return sgn, _adj_sign(0, 0, J, sgn), _adj_sign(0, 1, J, sgn), _adj_sign(1, 1, J, sgn)


@njit(cache=True, error_model="numpy")
def _contract(X, P, L):
    """Step 2: ``(bound, X, J, CM)``, fixed-point and Krawczyk contraction of ``X``.

    ``J``, ``CM`` and the regularity bound are those of the last Krawczyk
    step, computed over a box that contains the returned ``X`` (``_EMPTY``
    when there is no preimage). Stops at a fixpoint, or as soon as step 3
    can use the node (regular, inside the open disk, every monotonicity sign
    known: the box then only serves to prove these).
    """
    norm, J, CM = INF, (0.0,) * 6, _CM_NONE
    for _ in range(12):
        w0 = _width(X)
        X = _fixed_point(X, P, L)
        if not _is_box(X):
            return INF, _EMPTY, J, CM
        norm, K, J, CM = _krawczyk(X, P, L)
        X = _meet(X, K)
        if not _is_box(X):
            return INF, _EMPTY, J, CM
        if norm < 1.0 and _in_open_disk(X, L):
            sgn, m00, m01, m11 = _node_signs(J)
            if sgn != 0 and m00 != 0 and m01 != 0 and m11 != 0:
                break
        if _width(X) > 0.98 * w0:
            break
    return norm, X, J, CM


# ---------------------------------------------------------------------------
# Step 3: the hull from the preimages of the edges of P
# ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _newton(pa, pb, xa, xb, L):
    """Floating-point Newton iteration for ``D(x) = (pa, pb)`` (a guess, not a bound)."""
    for _ in range(8):
        da, db = _forward_point(xa, xb, L)
        ra, rb = da - pa, db - pb
        j11, j12, j22 = _jacobian_point(xa, xb, L)
        det = j11 * j22 - j12 * j12
        if det == 0.0 or not math.isfinite(det):
            break
        sa = (j22 * ra - j12 * rb) / det
        sb = (j11 * rb - j12 * ra) / det
        xa -= sa
        xb -= sb
        if abs(sa) + abs(sb) <= 1e-15 * (abs(xa) + abs(xb)):
            break
    return xa, xb


@njit(cache=True, error_model="numpy")
def _point_enclosure(pa, pb, Y, L, CM):
    """``(found, Z)``: enclosure of the preimage in ``Y`` of the point ``(pa, pb)``.

    ``CM`` was computed over a box ``X ⊇ Y`` with ``‖M‖∞ < 1``: ``C`` is
    regular and ``D`` is injective on ``X``. A box ``X_ε ⊆ Y`` around a
    Newton point with ``K(X_ε) ⊆ X_ε`` then holds a solution (Brouwer), the
    only one in ``X``, so ``K(X_ε)`` encloses the preimage. When that test
    fails, Krawczyk is iterated from ``Y``.
    """
    Q = (pa, pa, pb, pb)
    xa, xb = _mid(Y)
    xa, xb = _newton(pa, pb, xa, xb, L)
    if math.isfinite(xa) and math.isfinite(xb):
        d = _EPS_BOX * max(1.0, abs(xa), abs(xb))
        Z = _meet(Y, (xa - d, xa + d, xb - d, xb + d))
        if _is_box(Z):
            K = _krawczyk_with(Z, Q, L, CM)
            if Z[0] <= K[0] and K[1] <= Z[1] and Z[2] <= K[2] and K[3] <= Z[3]:
                return True, K
    Z = Y
    for _ in range(12):
        w0 = _width(Z)
        _, K, _, _ = _krawczyk(Z, Q, L)
        Z = _meet(Z, K)
        if not _is_box(Z):
            return False, _EMPTY
        if _width(Z) > 0.98 * w0:
            break
    return True, Z


@njit(cache=True, error_model="numpy")
def _segment_contract(S, Y, L):
    """``(found, Y, J)``: Krawczyk contraction of ``Y`` to the preimage of the segment ``S``."""
    J = (0.0,) * 6
    for _ in range(8):
        w0 = _width(Y)
        _, K, J, _ = _krawczyk(Y, S, L)
        Y = _meet(Y, K)
        if not _is_box(Y):
            return False, Y, J
        if _width(Y) > 0.98 * w0:
            break
    return True, Y, J


@njit(cache=True, error_model="numpy")
def _critical_zeros(c, S, Y, L, tol):
    """``(status, Zc)``: the zeros in ``Y`` of ``G`` for the segment ``S`` with fixed ``P_c``.

    ``status`` 1: all in ``Zc``, narrower than ``tol`` in ``x_c``; 2: none
    (``x_c`` is monotone along the curve); -1: not resolved.
    """
    Zc = Y
    for _ in range(12):
        w0 = _width(Zc)
        _, K = _krawczyk_critical(Zc, c, S[2 * c], L)
        Zc = _meet(Zc, K)
        if not _is_box(Zc):
            return 2, Zc
        if _width(Zc) > 0.5 * w0:
            break
    return (1 if Zc[2 * c + 1] - Zc[2 * c] <= tol else -1), Zc


@njit(cache=True, error_model="numpy")
def _corner_slot(pa, pb, P):
    """Index 0..3 of a corner of ``P`` (for the cache), -1 for another point."""
    if (pa == P[0] or pa == P[1]) and (pb == P[2] or pb == P[3]):
        return (1 if pa == P[1] else 0) + (2 if pb == P[3] else 0)
    return -1


@njit(cache=True, error_model="numpy")
def _end_bound(side, pa, pb, Y, P, X, L, CM, cache, state):
    """``(found, bound)`` of ``side`` over the preimage of the point ``(pa, pb)`` in ``Y``.

    Corners of ``P`` are enclosed once per node (in ``X``) and cached.
    """
    slot = _corner_slot(pa, pb, P)
    if slot < 0:
        found, Z = _point_enclosure(pa, pb, Y, L, CM)
        return found, Z[side]
    if state[_S_CORNER + slot] == 0:
        found, Z = _point_enclosure(pa, pb, X, L, CM)
        state[_S_CORNER + slot] = 1 if found else -1
        for k in range(4):
            cache[_C_CORNER + slot, k] = Z[k]
    return state[_S_CORNER + slot] > 0, cache[_C_CORNER + slot, side]


@njit(cache=True, error_model="numpy")
def _segment_bound(side, v, m, S, Y, P, X, L, CM, status, Zc, cache, state):
    """``(found, bound)`` of ``side`` over the preimage curve of the segment ``S`` in ``Y``.

    The extremes of ``x_c`` along the curve are at its ends, or at zeros of
    ``G`` (``status`` 1: enclosed in ``Zc``). ``m`` is the sign of
    ``d x_c / d P_v`` if known (then only one end counts). The curve is
    connected to the preimages of its ends (``D`` is a local diffeomorphism
    on a box inside the open disk that holds every preimage): no preimage of
    an end, no preimage of the segment.
    """
    upper = (side & 1) == 1
    bound = Zc[side] if status == 1 else (-INF if upper else INF)
    for end in range(2):
        if m != 0 and (end == 1) != ((m > 0) == upper):
            continue
        pa = S[end] if v == 0 else S[0]
        pb = S[2 + end] if v == 1 else S[2]
        found, b = _end_bound(side, pa, pb, Y, P, X, L, CM, cache, state)
        if not found:
            return False, 0.0
        bound = max(bound, b) if upper else min(bound, b)
    return True, bound


@njit(cache=True, error_model="numpy")
def _push(items, n, S, Y, v, bound, item_state, edge):
    for k in range(4):
        items[n, k] = S[k]
        items[n, 4 + k] = Y[k]
    items[n, _I_V], items[n, _I_BOUND] = v, bound
    items[n, _I_STATE], items[n, _I_EDGE] = item_state, edge
    return n + 1


@njit(cache=True, error_model="numpy")
def _edge(e, P):
    """Edge ``e`` of ``P`` as a degenerate box and its varying coordinate."""
    if e == 0:  # bottom and top: Pa varies
        return (P[0], P[1], P[2], P[2]), 0
    if e == 1:
        return (P[0], P[1], P[3], P[3]), 0
    if e == 2:  # left and right: Pb varies
        return (P[0], P[0], P[2], P[3]), 1
    return (P[1], P[1], P[2], P[3]), 1


@njit(cache=True, error_model="numpy")
def _side_bound(side, P, X, sgn, msign, L, tol, CM, items, cache, state):
    """One side of the hull of the preimage of ``P`` in ``X``, best first over edge segments.

    Segments (at first the four edges of ``P``) whose ``x_c`` is monotone
    (``msign = (m00, m01, m11)`` over ``X``, or the sign over the segment's
    own box) are final with the bound at one end. The others are kept with
    the bound of their box, most extreme first; popped, they get the zeros
    of ``G`` (:func:`_critical_zeros`, cached per edge of the node) and
    become final, or are bisected. Returns ``±inf`` on the outer side when
    the preimage is empty.
    """
    c = side >> 1
    upper = (side & 1) == 1
    n = 0
    for e in range(4):
        S, v = _edge(e, P)
        if S[2 * v] == S[2 * v + 1]:
            m = 1  # a point: its only end
        elif c == v:
            m = msign[0] if c == 0 else msign[2]
        else:
            m = msign[1]
        Y = X
        if m == 0:
            if state[_S_EDGE + e] == 0:  # contract the edge's box once per node
                found, Y, J = _segment_contract(S, X, L)
                state[_S_EDGE + e] = 1 if found else -1
                for k in range(4):
                    cache[_C_EDGE + e, k] = Y[k]
                for k in range(6):
                    cache[_C_EDGE_J + e, k] = J[k]
            if state[_S_EDGE + e] < 0:
                continue
            r = _C_EDGE + e
            Y = (cache[r, 0], cache[r, 1], cache[r, 2], cache[r, 3])
            r = _C_EDGE_J + e
            J = (cache[r, 0], cache[r, 1], cache[r, 2], cache[r, 3], cache[r, 4], cache[r, 5])
            m = _adj_sign(c, v, J, sgn)
        if m != 0:
            found, bound = _segment_bound(side, v, m, S, Y, P, X, L, CM, 0, Y, cache, state)
            if found:
                n = _push(items, n, S, Y, v, bound, _FINAL, e)
        else:
            n = _push(items, n, S, Y, v, Y[side], _OPEN if c != v else _SPLIT, e)
    used = 0
    while n > 0:
        best = 0
        for i in range(1, n):
            if upper:
                if items[i, _I_BOUND] > items[best, _I_BOUND]:
                    best = i
            elif items[i, _I_BOUND] < items[best, _I_BOUND]:
                best = i
        item_state = items[best, _I_STATE]
        if item_state == _FINAL or used >= _SIDE_BUDGET or n + 2 > items.shape[0]:
            return items[best, _I_BOUND]
        S = (items[best, 0], items[best, 1], items[best, 2], items[best, 3])
        Y = (items[best, 4], items[best, 5], items[best, 6], items[best, 7])
        v = int(items[best, _I_V])
        e = int(items[best, _I_EDGE])
        n -= 1
        items[best] = items[n]
        used += 1
        if item_state == _OPEN:
            if e >= 0 and state[_S_ZERO + e] != 0:
                status = state[_S_ZERO + e]
                r = _C_ZERO + e
                Zc = (cache[r, 0], cache[r, 1], cache[r, 2], cache[r, 3])
            else:
                status, Zc = _critical_zeros(c, S, Y, L, tol)
                if e >= 0:
                    state[_S_ZERO + e] = status
                    for k in range(4):
                        cache[_C_ZERO + e, k] = Zc[k]
            if status > 0:
                found, bound = _segment_bound(
                    side, v, 0, S, Y, P, X, L, CM, status, Zc, cache, state
                )
                if found:
                    n = _push(items, n, S, Y, v, bound, _FINAL, e)
                continue
        mid = 0.5 * (S[2 * v] + S[2 * v + 1])
        for half in range(2):
            if v == 0:
                Sh = (S[0], mid, S[2], S[3]) if half == 0 else (mid, S[1], S[2], S[3])
            else:
                Sh = (S[0], S[1], S[2], mid) if half == 0 else (S[0], S[1], mid, S[3])
            found, Yh, J = _segment_contract(Sh, Y, L)
            if not found:
                continue
            m = 1 if Sh[2 * v] == Sh[2 * v + 1] else _adj_sign(c, v, J, sgn)
            if m != 0:
                found, bound = _segment_bound(side, v, m, Sh, Yh, P, X, L, CM, 0, Yh, cache, state)
                if found:
                    n = _push(items, n, Sh, Yh, v, bound, _FINAL, -1)
            else:
                final = Yh[2 * c + 1] - Yh[2 * c] <= tol
                item_state = _FINAL if final else (_OPEN if c != v else _SPLIT)
                n = _push(items, n, Sh, Yh, v, Yh[side], item_state, -1)
    return -INF if upper else INF


@njit(cache=True, error_model="numpy")
def _corner_hull(P, X, L, CM, msign, cache, state):
    """Step 3 when every ``x_c`` is monotone along every edge: the hull of corner preimages.

    Along edge ``e`` (``P_v`` varying) the extreme of ``x_c`` is at the end
    given by the sign of ``d x_c / d P_v``; an edge whose end has no
    preimage has none (see :func:`_segment_bound`).
    """
    for k in range(4):
        found, Z = _point_enclosure(P[k & 1], P[2 + (k >> 1)], X, L, CM)
        state[_S_CORNER + k] = 1 if found else -1
        for i in range(4):
            cache[_C_CORNER + k, i] = Z[i]
    a_lo, a_hi, b_lo, b_hi = INF, -INF, INF, -INF
    for side in range(4):
        c = side >> 1
        upper = (side & 1) == 1
        bound = -INF if upper else INF
        for e in range(4):
            v = 0 if e < 2 else 1
            m = (msign[0] if c == 0 else msign[2]) if c == v else msign[1]
            hi = 1 if (m > 0) == upper else 0
            # corner k: bit 0 the end in a (P0 / P1), bit 1 the end in b (P2 / P3)
            k = (hi + 2 * e) if e < 2 else (2 * hi + e - 2)
            if state[_S_CORNER + k] > 0:
                z = cache[_C_CORNER + k, side]
                bound = max(bound, z) if upper else min(bound, z)
        if side == 0:
            a_lo = bound
        elif side == 1:
            a_hi = bound
        elif side == 2:
            b_lo = bound
        else:
            b_hi = bound
    return a_lo, a_hi, b_lo, b_hi


@njit(cache=True, error_model="numpy")
def _regular_hull(P, X, L, tol, J, CM, items, cache, state):
    """Step 3 on a node: ``X`` inside the open disk, ``J``, ``CM`` from a regular Krawczyk step.

    Returns ``(known, H)``; ``known`` is False when the sign of ``det J`` over
    the box cannot be told (then the caller bisects).
    """
    sgn, m00, m01, m11 = _node_signs(J)
    if sgn == 0:
        return False, _EMPTY
    state[:] = 0
    if m00 != 0 and m01 != 0 and m11 != 0:
        return True, _meet(X, _corner_hull(P, X, L, CM, (m00, m01, m11), cache, state))
    msign = (m00, m01, m11)
    a_lo = _side_bound(0, P, X, sgn, msign, L, tol, CM, items, cache, state)
    a_hi = _side_bound(1, P, X, sgn, msign, L, tol, CM, items, cache, state)
    b_lo = _side_bound(2, P, X, sgn, msign, L, tol, CM, items, cache, state)
    b_hi = _side_bound(3, P, X, sgn, msign, L, tol, CM, items, cache, state)
    return True, _meet(X, (a_lo, a_hi, b_lo, b_hi))


# ---------------------------------------------------------------------------
# Step 4: best-first branch and bound on cells of a box (near the fold)
# ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _bb_contract(cell, P, L):
    """Fixed-point contraction of a cell (4,) with ``a rad + ta ∈ Pa``, ``b rad + tb ∈ Pb``.

    False when the cell holds no preimage: outside the disk (the corners of
    the square ``|a|, |b| <= r_max`` lie past the fold of a lens with
    negative high-order terms and would map back into the image), emptied by
    the contraction, or its image misses ``P``.
    """
    for _ in range(8):
        X = (cell[0], cell[1], cell[2], cell[3])
        Y = _fixed_point(X, P, L)
        if not _is_box(Y):
            return False
        cell[0], cell[1], cell[2], cell[3] = Y
        if _width(X) - _width(Y) <= 1e-3 * _width(Y):
            break
    D = _forward((cell[0], cell[1], cell[2], cell[3]), L)
    return not (D[1] < P[0] or D[0] > P[1] or D[3] < P[2] or D[2] > P[3])


@njit(cache=True, error_model="numpy")
def _bb_side(P, L, tol, side, cell0, cells, final):
    """One side of the hull of the preimage of ``P`` in the box ``cell0``, best first.

    ``side`` 0, 1, 2, 3: lower a, upper a, lower b, upper b. The work list
    (``cells``, ``final``: work space, its length is the budget) is ordered
    by the cell's bound on that side (most extreme first); a contracted cell
    narrower than ``tol`` is pushed back as final, and the first final cell
    popped gives the bound: every other cell, and hence every preimage, is on
    its inner side. On budget exhaustion the best bound of the remaining
    list is returned (still sound, less tight). ``±inf`` on the outer side
    when the preimage is empty.
    """
    max_cells = cells.shape[0] - 4
    for k in range(4):
        cells[0, k] = cell0[k]
    final[0] = False
    n = 1
    used = 0
    upper = side % 2 == 1
    while n > 0:
        best = 0
        for i in range(1, n):
            if upper:
                if cells[i, side] > cells[best, side]:
                    best = i
            elif cells[i, side] < cells[best, side]:
                best = i
        if final[best] or used >= max_cells:
            return cells[best, side]
        cell = cells[best].copy()
        n -= 1
        cells[best] = cells[n]
        final[best] = final[n]
        used += 1
        if not _bb_contract(cell, P, L):
            continue
        wa = cell[1] - cell[0]
        wb = cell[3] - cell[2]
        cells[n] = cell
        if max(wa, wb) <= tol:
            final[n] = True
            n += 1
            continue
        cells[n + 1] = cell
        if wa >= wb:
            m = 0.5 * (cell[0] + cell[1])
            cells[n, 1] = m
            cells[n + 1, 0] = m
        else:
            m = 0.5 * (cell[2] + cell[3])
            cells[n, 3] = m
            cells[n + 1, 2] = m
        final[n] = False
        final[n + 1] = False
        n += 2
    return -INF if upper else INF


@njit(cache=True, error_model="numpy")
def _bb_hull(P, L, tol, cell0, cells, final):
    """Hull of ``{(a, b) ∈ cell0 : a² + b² <= r_max², D(a, b) ∈ P}``, side by side.

    Each side by its own branch and bound (:func:`_bb_side`), which refines
    only the cells that can still move that side.
    """
    a_lo = _bb_side(P, L, tol, 0, cell0, cells, final)
    a_hi = _bb_side(P, L, tol, 1, cell0, cells, final)
    b_lo = _bb_side(P, L, tol, 2, cell0, cells, final)
    b_hi = _bb_side(P, L, tol, 3, cell0, cells, final)
    if not (a_lo <= a_hi and b_lo <= b_hi):
        return _EMPTY
    return a_lo, a_hi, b_lo, b_hi


# ---------------------------------------------------------------------------
# Driver: steps 1-4 for one pixel box, and the batch kernel
# ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _undistort_one(P, L, T, tol, items, cache, state, cells, final):
    """Hull of the preimages in the disk of the distorted box ``P`` (``_EMPTY`` if none)."""
    X = _initial_box(P, L, T)
    if not _is_box(X):
        return _EMPTY
    norm, X, J, CM = _contract(X, P, L)
    if not _is_box(X):
        return _EMPTY
    if norm < 1.0 and _in_open_disk(X, L):
        known, H = _regular_hull(P, X, L, tol, J, CM, items, cache, state)
        if known:
            return H
    return _bb_hull(P, L, tol, X, cells, final)  # step 4


@njit(cache=True, error_model="numpy")
def _undistort_boxes(P, L, T, tol):
    """Steps 1-4 for every row of ``P`` (k, 4); the hulls (k, 4), ``lo > hi`` when empty."""
    items = np.empty((2 * _SIDE_BUDGET + 8, 12))
    cache = np.empty((16, 6))
    state = np.zeros(12, dtype=np.int64)
    cells = np.empty((_BB_CELLS + 4, 4))
    final = np.zeros(_BB_CELLS + 4, dtype=np.bool_)
    out = np.empty_like(P)
    for i in range(P.shape[0]):
        box = (P[i, 0], P[i, 1], P[i, 2], P[i, 3])
        H = _undistort_one(box, L, T, tol, items, cache, state, cells, final)
        for k in range(4):
            out[i, k] = H[k]
    return out


@functools.lru_cache(maxsize=64)
def _lens_tables(distortion: tuple, r_max: float) -> tuple[tuple, np.ndarray]:
    """Constants (a tuple) and radius table of a lens (cached: one per camera)."""
    L = _lens_constants(np.array(distortion, float), r_max)
    return tuple(L.tolist()), _radius_table(L, _RADIUS_CELLS)


@round_to_nearest
def undistort_boxes(
    boxes: np.ndarray, distortion: np.ndarray, r_max: float, tol: float = 1e-9
) -> np.ndarray:
    """Hulls ``[a_lo, a_hi, b_lo, b_hi]`` (k, 4) of the preimages of distorted boxes.

    Parameters
    ----------
    boxes : ndarray, shape (k, 4)
        Boxes ``[P]`` of distorted normalized coordinates (``a_lo, a_hi,
        b_lo, b_hi``), e.g. :func:`ivpose.sets.contractors.distorted_pixel_boxes`.
    distortion : ndarray, shape (5,)
        ``k1, k2, p1, p2, k3``.
    r_max : float
        Radius of the domain (:func:`ivpose.sets.contractors.monotone_radius`).
    tol : float
        Slack allowed on a side of a hull that is reached neither at a
        corner of ``[P]`` nor at a critical point of an edge (normalized
        units); sides reached there, the usual case, are exact to a few ulps.

    Returns
    -------
    ndarray, shape (k, 4)
        Every ``(a, b)`` with ``a² + b² <= r_max²`` and ``D(a, b) ∈ [P]`` is
        in its row; ``lo > hi`` when there is none.
    """
    boxes = np.ascontiguousarray(boxes, dtype=float).reshape(-1, 4)
    dist = tuple(float(k) for k in np.asarray(distortion, float).reshape(5))
    L, T = _lens_tables(dist, float(r_max))
    return _undistort_boxes(boxes, L, T, float(tol))


# ---------------------------------------------------------------------------
# Reference: the previous enclosure (ms per box)
# ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _paving_boxes(P, L, tol, max_cells):
    cells = np.empty((max_cells + 4, 4))
    final = np.zeros(max_cells + 4, dtype=np.bool_)
    r = L[_RMAX]
    out = np.empty_like(P)
    for i in range(P.shape[0]):
        box = (P[i, 0], P[i, 1], P[i, 2], P[i, 3])
        H = _bb_hull(box, L, tol, (-r, r, -r, r), cells, final)
        for k in range(4):
            out[i, k] = H[k]
    return out


@round_to_nearest
def paving_undistort_boxes(
    boxes: np.ndarray,
    distortion: np.ndarray,
    r_max: float,
    tol: float = 1e-9,
    max_cells: int = 20000,
) -> np.ndarray:
    """The hulls of :func:`undistort_boxes` by the previous enclosure, for reference.

    Step 4 alone, from the whole square ``[-r_max, r_max]²``: a best-first
    branch and bound per side down to cells narrower than ``tol``, about
    10 ms per box. Kept as the oracle of ``tests/sets/test_undistortion.py``
    and the "before" of ``benchmarks/bench_undistort.py``.
    """
    boxes = np.ascontiguousarray(boxes, dtype=float).reshape(-1, 4)
    dist = tuple(float(k) for k in np.asarray(distortion, float).reshape(5))
    L, _ = _lens_tables(dist, float(r_max))
    return _paving_boxes(boxes, L, float(tol), int(max_cells))
