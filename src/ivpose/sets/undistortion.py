"""Guaranteed undistortion of a pixel box: an enclosure of the inverse lens map.

A detection ``(u, v)`` with pixel error bound ``p`` says that the distorted
normalized coordinates ``D(a, b)`` of the landmark lie in the box
``[P] = ([u ± p] - cx) / fx × ([v ± p] - cy) / fy``, with ``D`` the
Brown–Conrady map (OpenCV's ``k1, k2, p1, p2, k3``)::

    D(a, b) = (a rad + ta, b rad + tb),   rad = 1 + k1 s + k2 s² + k3 s³,  s = a² + b²,
    ta = 2 p1 a b + p2 (s + 2 a²),        tb = p1 (s + 2 b²) + 2 p2 a b.

:func:`undistort_pixel_box` returns a box enclosing every undistorted point
``(a, b)`` of the model's domain of validity, the disk ``a² + b² <= r_max²``
(``r_max`` from :func:`ivpose.contractors.monotone_radius`; points past it are
assumed not to be detected, see ``docs/solver.md``), with ``D(a, b) ∈ [P]``.
It is the same enclosure as the branch and bound of
:func:`ivpose.contractors.undistort_pixel_box`, in microseconds instead of
milliseconds, by these steps, each sound on its own (all arithmetic is
outward rounded with :mod:`ivpose.interval.core`):

1. **Initial box.** ``|t(a, b)| <= c_t s`` for a constant ``c_t`` of ``p1,
   p2``, so every preimage has its radius ``r`` in the set where
   ``|rad(r²)| r ± c_t r²`` can reach ``|[P]|``: a one-dimensional branch and
   prune over ``[0, r_max]`` gives ``[r]``, and then
   ``a ∈ ([Pa] ± ca r²) / rad([r]²)``, ``b`` likewise.
2. **Contraction.** The fixed-point form ``a = (Pa - ta) / rad``,
   ``b = (Pb - tb) / rad`` (intersected with the box, cells outside the disk
   dropped), then the Krawczyk operator
   ``K(X) = x̃ - C (D(x̃) - [P]) + (I - C J(X)) (X - x̃)``, ``C ≈ J(x̃)⁻¹``, which
   keeps every solution in ``X``.
3. **Exact hull where the map is proven regular.** If ``‖I - C J(X)‖∞ < 1``
   (every matrix of the interval Jacobian ``J(X)`` is then regular, so ``D``
   is injective on the convex box ``X`` and a local diffeomorphism) and ``X``
   lies in the open disk, the extreme points of the preimage lie on the
   preimage of the boundary of ``[P]`` (invariance of domain). Along an edge
   of ``[P]`` the preimage is a curve with ``dx/dt = J⁻¹ e``; where the sign
   of the relevant entry of ``adj(J)`` is constant over its enclosure, the
   coordinate is monotone and its extreme is at an end, a corner of ``[P]``,
   whose preimage is enclosed to a few ulps by an ε-inflated Krawczyk test
   (``K(X_ε) ⊆ X_ε`` proves a solution there, unique in ``X``). Only edge
   segments where monotonicity cannot be proven (a preimage curve tangent to
   a side of the hull) are bisected, best first, until the side is known to
   ``tol``.
4. **Elsewhere** (near the fold of the lens, where ``J`` becomes singular,
   or when the box reaches the disk's rim) the pixel box is bisected and
   steps 2–3 are applied to the halves, within a budget; a half that stays
   irregular contributes its contracted box.

Why by hand: no library encloses the inverse of a parametric polynomial map
over a box with outward rounding in compiled code (codac's ``CtcInverse``
on the whole disk is what the old paving did, at milliseconds per box).
"""

from __future__ import annotations

import functools
import math
from collections import namedtuple

import numpy as np
from numba import njit

from ..camera import Camera
from ..contractors import distortion_terms, monotone_radius
from ..interval.core import (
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
from ..interval.fpu import ensure_round_to_nearest
from ..interval.rounding import (
    add_down,
    add_up,
    div_down,
    div_up,
    mul_down,
    mul_up,
    sub_down,
    sub_up,
)

INF = math.inf

#: Cells of the per-lens radius table of step 1.
_RADIUS_CELLS = 512
#: Bisections of edge segments per side of the hull (step 3).
_SIDE_BUDGET = 64
#: Sub-boxes of the pixel box contracted per detection in step 4.
_NODE_BUDGET = 256
#: Half-width of the ε box around a Newton point, relative to ``max(1, |x|)``.
_EPS_BOX = 1e-13

# Layout of the lens constant array ``L`` (see _lens_constants).
_K1, _K2, _P1, _P2, _K3 = 0, 1, 2, 3, 4
_RMAX, _RMAX2_LO, _RMAX2_HI = 5, 6, 7
_3K3, _6P1, _6P2 = 8, 10, 12  # interval constants: (lo, hi) at i, i + 1
_CA, _CB, _CT = 14, 15, 16


@njit(cache=True, error_model="numpy")
def _lens_constants(dist, r_max):
    """Outward-rounded constants of the lens used by every kernel below."""
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    L = np.empty(17)
    L[_K1], L[_K2], L[_P1], L[_P2], L[_K3] = k1, k2, p1, p2, k3
    L[_RMAX] = r_max
    L[_RMAX2_LO] = mul_down(r_max, r_max)
    L[_RMAX2_HI] = mul_up(r_max, r_max)
    L[_3K3], L[_3K3 + 1] = scale(k3, 3.0, 3.0)
    L[_6P1], L[_6P1 + 1] = scale(p1, 6.0, 6.0)
    L[_6P2], L[_6P2 + 1] = scale(p2, 6.0, 6.0)
    # |ta| <= (|p1| + 3 |p2|) s and |tb| <= (3 |p1| + |p2|) s since |2ab| <= s, s + 2a² <= 3s
    ca = add_up(abs(p1), mul_up(3.0, abs(p2)))
    cb = add_up(mul_up(3.0, abs(p1)), abs(p2))
    L[_CA], L[_CB] = ca, cb
    _, ct = sqrt(0.0, add_up(mul_up(ca, ca), mul_up(cb, cb)))
    L[_CT] = ct
    return L


#: Work space of one call (allocated once per batch, reused for every box):
#: ``stack`` (sub-boxes of step 4: distorted box, start box), ``items``
#: (edge segments of step 3: segment, preimage box, varying coordinate,
#: bound, final flag), ``prow`` (one item), ``corners``/``cstate`` (cached
#: corner enclosures of the current node: box, 1 found / -1 none / 0 not yet),
#: ``msign`` (monotonicity signs over the node), ``W``/``W2`` (Krawczyk data,
#: see :func:`_krawczyk`) and 4-vectors.
_Work = namedtuple(
    "_Work",
    "stack items prow corners cstate msign W W2 P X K Z H Q S Y",
)


@njit(cache=True, error_model="numpy")
def _new_work():
    v = np.empty
    return _Work(
        v((_NODE_BUDGET + 2, 8)),
        v((2 * _SIDE_BUDGET + 8, 11)),
        v(11),
        v((4, 4)),
        np.zeros(4, dtype=np.int64),
        np.zeros((2, 2), dtype=np.int64),
        v(17),
        v(17),
        v(4),
        v(4),
        v(4),
        v(4),
        v(4),
        v(4),
        v(4),
        v(4),
    )


# ---------------------------------------------------------------------------
# The lens map, its Jacobian, in interval and in point arithmetic
# ---------------------------------------------------------------------------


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
def _forward(al, ah, bl, bh, L):
    """Interval ``D([a], [b])``."""
    radl, radh, tal, tah, tbl, tbh = distortion_terms(
        al, ah, bl, bh, L[_K1], L[_K2], L[_P1], L[_P2], L[_K3]
    )
    ml, mh = mul(al, ah, radl, radh)
    dal, dah = add(ml, mh, tal, tah)
    ml, mh = mul(bl, bh, radl, radh)
    dbl, dbh = add(ml, mh, tbl, tbh)
    return dal, dah, dbl, dbh


@njit(cache=True, error_model="numpy")
def _jacobian(al, ah, bl, bh, L):
    """Interval Jacobian of ``D`` over a box: ``J11, J12 (= J21), J22``.

    ``J11 = rad + 2 a² rad' + 2 p1 b + 6 p2 a``,
    ``J12 = 2 a b rad' + 2 p1 a + 2 p2 b``,
    ``J22 = rad + 2 b² rad' + 6 p1 b + 2 p2 a``, with ``rad' = d rad / d s``.
    """
    a2l, a2h = sqr(al, ah)
    b2l, b2h = sqr(bl, bh)
    sl, sh = add(a2l, a2h, b2l, b2h)
    radl, radh = _radial(sl, sh, L)
    # rad' = k1 + s (2 k2 + 3 k3 s)
    tl, th = mul(L[_3K3], L[_3K3 + 1], sl, sh)
    tl, th = add(tl, th, 2.0 * L[_K2], 2.0 * L[_K2])
    tl, th = mul(tl, th, sl, sh)
    drl, drh = add(tl, th, L[_K1], L[_K1])
    p1, p2 = L[_P1], L[_P2]
    # J11
    tl, th = mul(a2l, a2h, drl, drh)
    tl, th = scale(2.0, tl, th)
    j11l, j11h = add(radl, radh, tl, th)
    tl, th = scale(2.0 * p1, bl, bh)
    j11l, j11h = add(j11l, j11h, tl, th)
    tl, th = mul(L[_6P2], L[_6P2 + 1], al, ah)
    j11l, j11h = add(j11l, j11h, tl, th)
    # J22
    tl, th = mul(b2l, b2h, drl, drh)
    tl, th = scale(2.0, tl, th)
    j22l, j22h = add(radl, radh, tl, th)
    tl, th = mul(L[_6P1], L[_6P1 + 1], bl, bh)
    j22l, j22h = add(j22l, j22h, tl, th)
    tl, th = scale(2.0 * p2, al, ah)
    j22l, j22h = add(j22l, j22h, tl, th)
    # J12
    tl, th = mul(al, ah, bl, bh)
    tl, th = mul(tl, th, drl, drh)
    j12l, j12h = scale(2.0, tl, th)
    tl, th = scale(2.0 * p1, al, ah)
    j12l, j12h = add(j12l, j12h, tl, th)
    tl, th = scale(2.0 * p2, bl, bh)
    j12l, j12h = add(j12l, j12h, tl, th)
    return j11l, j11h, j12l, j12h, j22l, j22h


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


# ---------------------------------------------------------------------------
# Contractors of a box X of (a, b) for a box P of distorted coordinates
# ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _mag(lo, hi):
    return max(abs(lo), abs(hi))


@njit(cache=True, error_model="numpy")
def _krawczyk_with(X, P, L, W, K):
    """``K = x̃ - C (D(x̃) - P) + M (X - x̃)`` with ``C``, ``M ⊇ I - C J(X)`` given in ``W``.

    Every solution in ``X`` of ``D(x) ∈ P`` is in ``K`` when ``M`` was computed
    over a box containing ``X`` (mean value theorem, row by row).
    """
    xa = min(max(0.5 * X[0] + 0.5 * X[1], X[0]), X[1])
    xb = min(max(0.5 * X[2] + 0.5 * X[3], X[2]), X[3])
    c11, c12, c22 = W[6], W[7], W[8]
    dal, dah, dbl, dbh = _forward(xa, xa, xb, xb, L)
    fal, fah = sub(dal, dah, P[0], P[1])
    fbl, fbh = sub(dbl, dbh, P[2], P[3])
    dal, dah = sub(X[0], X[1], xa, xa)
    dbl, dbh = sub(X[2], X[3], xb, xb)
    tl, th = scale(c11, fal, fah)
    ul, uh = scale(c12, fbl, fbh)
    tl, th = add(tl, th, ul, uh)
    kl, kh = sub(xa, xa, tl, th)
    tl, th = mul(W[9], W[10], dal, dah)
    kl, kh = add(kl, kh, tl, th)
    tl, th = mul(W[11], W[12], dbl, dbh)
    K[0], K[1] = add(kl, kh, tl, th)
    tl, th = scale(c12, fal, fah)
    ul, uh = scale(c22, fbl, fbh)
    tl, th = add(tl, th, ul, uh)
    kl, kh = sub(xb, xb, tl, th)
    tl, th = mul(W[13], W[14], dal, dah)
    kl, kh = add(kl, kh, tl, th)
    tl, th = mul(W[15], W[16], dbl, dbh)
    K[2], K[3] = add(kl, kh, tl, th)


@njit(cache=True, error_model="numpy")
def _krawczyk(X, P, L, K, W):
    """Krawczyk operator: ``K`` (4,) encloses every solution in ``X`` of ``D(x) ∈ P``.

    ``W`` (17,) receives ``J(X)`` (intervals J11, J12, J22), the
    preconditioner ``C ≈ J(x̃)⁻¹`` (c11, c12, c22; symmetric like ``J``) and
    ``M = I - C J(X)`` (intervals M11, M12, M21, M22). Returns an upper bound
    of ``‖M‖∞`` (``inf`` when no preconditioner could be formed; ``K`` is then
    ``X``). A bound below 1 proves every matrix of ``J(X)`` regular.
    """
    xa = min(max(0.5 * X[0] + 0.5 * X[1], X[0]), X[1])
    xb = min(max(0.5 * X[2] + 0.5 * X[3], X[2]), X[3])
    j11, j12, j22 = _jacobian_point(xa, xb, L)
    det = j11 * j22 - j12 * j12
    if not (abs(det) > 1e-300) or not math.isfinite(det):
        K[:] = X
        return INF
    c11, c12, c22 = j22 / det, -j12 / det, j11 / det  # any C is sound, a good one is tight
    J11l, J11h, J12l, J12h, J22l, J22h = _jacobian(X[0], X[1], X[2], X[3], L)
    W[0], W[1], W[2], W[3], W[4], W[5] = J11l, J11h, J12l, J12h, J22l, J22h
    W[6], W[7], W[8] = c11, c12, c22
    tl, th = scale(c11, J11l, J11h)
    ul, uh = scale(c12, J12l, J12h)
    tl, th = add(tl, th, ul, uh)
    W[9], W[10] = sub(1.0, 1.0, tl, th)
    tl, th = scale(c11, J12l, J12h)
    ul, uh = scale(c12, J22l, J22h)
    tl, th = add(tl, th, ul, uh)
    W[11], W[12] = neg(tl, th)
    tl, th = scale(c12, J11l, J11h)
    ul, uh = scale(c22, J12l, J12h)
    tl, th = add(tl, th, ul, uh)
    W[13], W[14] = neg(tl, th)
    tl, th = scale(c12, J12l, J12h)
    ul, uh = scale(c22, J22l, J22h)
    tl, th = add(tl, th, ul, uh)
    W[15], W[16] = sub(1.0, 1.0, tl, th)
    _krawczyk_with(X, P, L, W, K)
    n1 = add_up(_mag(W[9], W[10]), _mag(W[11], W[12]))
    n2 = add_up(_mag(W[13], W[14]), _mag(W[15], W[16]))
    return max(n1, n2)


@njit(cache=True, error_model="numpy")
def _intersect_into(X, K):
    """``X ∩= K``; False if empty."""
    X[0], X[1] = intersect(X[0], X[1], K[0], K[1])
    X[2], X[3] = intersect(X[2], X[3], K[2], K[3])
    return X[0] <= X[1] and X[2] <= X[3]


@njit(cache=True, error_model="numpy")
def _fixed_point(X, P, L):
    """One step of ``a ∈ (Pa - ta) / rad``, ``b ∈ (Pb - tb) / rad`` and the disk; False if empty."""
    radl, radh, tal, tah, tbl, tbh = distortion_terms(
        X[0], X[1], X[2], X[3], L[_K1], L[_K2], L[_P1], L[_P2], L[_K3]
    )
    nl, nh = sub(P[0], P[1], tal, tah)
    nl, nh = div(nl, nh, radl, radh)
    al, ah = intersect(X[0], X[1], nl, nh)
    nl, nh = sub(P[2], P[3], tbl, tbh)
    nl, nh = div(nl, nh, radl, radh)
    bl, bh = intersect(X[2], X[3], nl, nh)
    X[0], X[1], X[2], X[3] = al, ah, bl, bh
    if not (al <= ah and bl <= bh):
        return False
    a2l, _ = sqr(al, ah)
    b2l, _ = sqr(bl, bh)
    return not (add_down(a2l, b2l) > L[_RMAX2_HI])


@njit(cache=True, error_model="numpy")
def _width(X):
    return (X[1] - X[0]) + (X[3] - X[2])


@njit(cache=True, error_model="numpy")
def _contract(X, P, L, K, W, msign):
    """Fixed-point then Krawczyk contraction of ``X`` (``X`` empty: ``X[0] > X[1]``).

    Returns the regularity bound of the last Krawczyk step; ``W`` holds that
    step's ``J``, ``C`` and ``M``, computed over a box that contains the
    returned ``X``. Krawczyk stops at a fixpoint, or as soon as step 3 can
    use the node (regular, inside the open disk, every monotonicity sign
    known: the box then only serves to prove these).
    """
    for _ in range(8):
        w0 = _width(X)
        if not _fixed_point(X, P, L):
            X[0], X[1] = INF, -INF
            return INF
        if _width(X) > 0.8 * w0:
            break
    norm = INF
    for _ in range(8):
        w0 = _width(X)
        norm = _krawczyk(X, P, L, K, W)
        if not _intersect_into(X, K):
            X[0], X[1] = INF, -INF
            return INF
        if _width(X) > 0.98 * w0:
            break
        if norm < 1.0 and _node_signs(W, msign) != 0 and _in_open_disk(X, L):
            if msign[0, 0] != 0 and msign[0, 1] != 0 and msign[1, 1] != 0:
                break
    return norm


@njit(cache=True, error_model="numpy")
def _node_signs(W, msign):
    """Sign of ``det J`` over the box of ``W`` (0: unknown); fills ``msign`` (see _adj_sign)."""
    pl, ph = mul(W[0], W[1], W[4], W[5])
    ql, qh = sqr(W[2], W[3])
    dl, dh = sub(pl, ph, ql, qh)
    sgn = 1 if dl > 0.0 else (-1 if dh < 0.0 else 0)
    for c in range(2):
        for v in range(2):
            msign[c, v] = _adj_sign(c, v, W[0], W[1], W[2], W[3], W[4], W[5], sgn) if sgn else 0
    return sgn


@njit(cache=True, error_model="numpy")
def _in_open_disk(X, L):
    _, a2h = sqr(X[0], X[1])
    _, b2h = sqr(X[2], X[3])
    return add_up(a2h, b2h) < L[_RMAX2_LO]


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
def _point_enclosure(pa, pb, Y, L, W, Z, K, W2, Q):
    """Enclosure ``Z`` of the preimage in ``Y`` of the point ``(pa, pb)``; False if none.

    ``W`` holds ``C`` and ``M ⊇ I - C J(X)`` for a box ``X ⊇ Y`` with
    ``‖M‖∞ < 1``: ``C`` is regular and ``D`` is injective on ``X``. A box
    ``X_ε ⊆ Y`` around a Newton point with ``K(X_ε) ⊆ X_ε`` then holds a
    solution (Brouwer), the only one in ``X``, so ``K(X_ε)`` encloses the
    preimage. When that test fails, Krawczyk is iterated from ``Y`` (``W2``,
    ``Q`` work space).
    """
    Q[0], Q[1], Q[2], Q[3] = pa, pa, pb, pb
    xa, xb = _newton(pa, pb, 0.5 * (Y[0] + Y[1]), 0.5 * (Y[2] + Y[3]), L)
    if math.isfinite(xa) and math.isfinite(xb):
        d = _EPS_BOX * max(1.0, abs(xa), abs(xb))
        Z[0], Z[1] = intersect(Y[0], Y[1], xa - d, xa + d)
        Z[2], Z[3] = intersect(Y[2], Y[3], xb - d, xb + d)
        if Z[0] <= Z[1] and Z[2] <= Z[3]:
            _krawczyk_with(Z, Q, L, W, K)
            if Z[0] <= K[0] and K[1] <= Z[1] and Z[2] <= K[2] and K[3] <= Z[3]:
                Z[:] = K
                return True
    Z[:] = Y
    for _ in range(12):
        w0 = _width(Z)
        _krawczyk(Z, Q, L, K, W2)
        if not _intersect_into(Z, K):
            return False
        if _width(Z) > 0.98 * w0:
            break
    return True


# ---------------------------------------------------------------------------
# Step 3: the hull from the preimages of the edges of P
# ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _adj_sign(c, v, j11l, j11h, j12l, j12h, j22l, j22h, sgn):
    """Sign (+1, -1, 0 unknown) of ``d x_c / d P_v = adj(J)[c, v] / det J`` over a box.

    ``adj(J) = [[J22, -J12], [-J12, J11]]``; ``sgn`` is the sign of ``det J``.
    """
    if c != v:
        el, eh = -j12h, -j12l
    elif c == 0:
        el, eh = j22l, j22h
    else:
        el, eh = j11l, j11h
    if sgn < 0:
        el, eh = -eh, -el
    if el > 0.0:
        return 1
    if eh < 0.0:
        return -1
    return 0


@njit(cache=True, error_model="numpy")
def _corner_slot(pa, pb, P):
    """Index 0..3 of a corner of ``P`` (for the cache), -1 for another point."""
    if (pa == P[0] or pa == P[1]) and (pb == P[2] or pb == P[3]):
        return (1 if pa == P[1] else 0) + (2 if pb == P[3] else 0)
    return -1


@njit(cache=True, error_model="numpy")
def _eval_segment(side, v, m0, S, Y, P, sgn, L, tol, corners, cstate, W, Z, K, W2, Q):
    """Bound of one side of the hull over the preimage of the edge segment ``S``.

    ``v`` is the coordinate of ``P`` that varies along ``S``, ``m0`` the sign
    of ``d x_c / d P_v`` if known (0 if not), ``Y`` (in/out) encloses the
    preimage of ``S``. Returns ``(found, bound, final)``: ``found`` False when
    the segment has no preimage; ``final`` when the bound is exact (a
    monotone coordinate has its extreme at an end of the segment) or known
    to ``tol``. The preimage of a segment is a curve connected to the
    preimages of its ends (``D`` is a local diffeomorphism on a box inside
    the open disk that holds every preimage): no preimage of the end, no
    preimage of the segment.
    """
    c = side >> 1
    upper = (side & 1) == 1
    m = 1 if S[2 * v] == S[2 * v + 1] else m0
    if m == 0:
        for _ in range(8):
            w0 = _width(Y)
            _krawczyk(Y, S, L, K, W2)
            if not _intersect_into(Y, K):
                return False, 0.0, True
            if _width(Y) > 0.98 * w0:
                break
        m = _adj_sign(c, v, W2[0], W2[1], W2[2], W2[3], W2[4], W2[5], sgn)
    if m == 0:
        return True, Y[side], Y[2 * c + 1] - Y[2 * c] <= tol
    hi_end = (m > 0) == upper
    pa = S[1] if (v == 0 and hi_end) else S[0]
    pb = S[3] if (v == 1 and hi_end) else S[2]
    slot = _corner_slot(pa, pb, P)
    if slot >= 0 and cstate[slot] != 0:
        return cstate[slot] > 0, corners[slot, side], True
    found = _point_enclosure(pa, pb, Y, L, W, Z, K, W2, Q)
    if slot >= 0:
        cstate[slot] = 1 if found else -1
        corners[slot] = Z
    return found, Z[side], True


@njit(cache=True, error_model="numpy")
def _side_bound(side, P, X, sgn, msign, L, tol, work):
    """One side of the hull of the preimage of ``P`` in ``X``, best first over edge segments.

    ``msign[c, v]``: sign of ``d x_c / d P_v`` over ``X`` (0 if unknown).
    ``work``: see ``_Work``. Returns ``±inf`` on the outer side when the
    preimage is empty.
    """
    corners, cstate, items, prow = work.corners, work.cstate, work.items, work.prow
    W, Z, K, W2, Q, S, Y = work.W, work.Z, work.K, work.W2, work.Q, work.S, work.Y
    c = side >> 1
    upper = (side & 1) == 1
    n = 0
    for e in range(4):
        v = 0 if e < 2 else 1
        if e < 2:  # bottom and top edges: Pa varies
            S[0], S[1] = P[0], P[1]
            S[2] = S[3] = P[2] if e == 0 else P[3]
        else:  # left and right edges: Pb varies
            S[0] = S[1] = P[0] if e == 2 else P[1]
            S[2], S[3] = P[2], P[3]
        Y[:] = X
        found, bound, final = _eval_segment(
            side, v, msign[c, v], S, Y, P, sgn, L, tol, corners, cstate, W, Z, K, W2, Q
        )
        if found:
            items[n, 0:4] = S
            items[n, 4:8] = Y
            items[n, 8], items[n, 9], items[n, 10] = v, bound, 1.0 if final else 0.0
            n += 1
    used = 0
    while n > 0:
        best = 0
        for i in range(1, n):
            if upper:
                if items[i, 9] > items[best, 9]:
                    best = i
            elif items[i, 9] < items[best, 9]:
                best = i
        if items[best, 10] != 0.0 or used >= _SIDE_BUDGET or n + 2 > items.shape[0]:
            return items[best, 9]
        prow[:] = items[best]
        n -= 1
        items[best] = items[n]
        used += 1
        v = int(prow[8])
        mid = 0.5 * (prow[2 * v] + prow[2 * v + 1])
        for half in range(2):
            S[:] = prow[0:4]
            S[2 * v + 1 - half] = mid
            Y[:] = prow[4:8]
            found, bound, final = _eval_segment(
                side, v, 0, S, Y, P, sgn, L, tol, corners, cstate, W, Z, K, W2, Q
            )
            if found:
                items[n, 0:4] = S
                items[n, 4:8] = Y
                items[n, 8], items[n, 9], items[n, 10] = v, bound, 1.0 if final else 0.0
                n += 1
    return -INF if upper else INF


@njit(cache=True, error_model="numpy")
def _regular_hull(P, X, L, tol, out, work):
    """Step 3 on a node: ``X`` inside the open disk, ``work.W`` from a regular Krawczyk step.

    Returns ``(known, nonempty)``; ``known`` is False when the sign of
    ``det J`` over the box cannot be told (then the caller bisects).
    """
    msign = work.msign
    sgn = _node_signs(work.W, msign)
    if sgn == 0:
        return False, False
    work.cstate[:] = 0
    for side in range(4):
        out[side] = _side_bound(side, P, X, sgn, msign, L, tol, work)
    out[0], out[1] = intersect(out[0], out[1], X[0], X[1])
    out[2], out[3] = intersect(out[2], out[3], X[2], X[3])
    return True, out[0] <= out[1] and out[2] <= out[3]


# ---------------------------------------------------------------------------
# Step 1: a sound initial box from the radial structure
# ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _radius_table(L, n):
    """Per-lens table of bounds of ``|rad(r²)| r ∓ c_t r²`` on ``n`` cells of ``[0, r_max]``.

    Rows: 0 cell ends (n + 1), 1 prefix maximum of row 3, 2 suffix minimum
    of row 4, 3 upper bound of ``|rad| r + c_t r²`` on the cell, 4 lower
    bound of ``|rad| r - c_t r²`` on the cell.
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
def _initial_box(P, L, T, X):
    """Step 1: a box holding every preimage of ``P`` in the disk; False if there is none."""
    a2l, a2h = sqr(P[0], P[1])
    b2l, b2h = sqr(P[2], P[3])
    sl, sh = add(a2l, a2h, b2l, b2h)
    rho_lo, rho_hi = sqrt(sl, sh)
    r_lo, r_hi = _radius_range(rho_lo, rho_hi, T)
    if math.isnan(r_lo):
        return False
    X[0], X[1], X[2], X[3] = -r_hi, r_hi, -r_hi, r_hi
    sl, sh = sqr(r_lo, r_hi)
    radl, radh = _radial(sl, sh, L)
    if radl > 0.0:
        # a rad = Pa - ta with |ta| <= ca s, b likewise
        ta = mul_up(L[_CA], sh)
        tb = mul_up(L[_CB], sh)
        nl, nh = add(P[0], P[1], -ta, ta)
        nl, nh = div(nl, nh, radl, radh)
        X[0], X[1] = intersect(X[0], X[1], nl, nh)
        nl, nh = add(P[2], P[3], -tb, tb)
        nl, nh = div(nl, nh, radl, radh)
        X[2], X[3] = intersect(X[2], X[3], nl, nh)
    return X[0] <= X[1] and X[2] <= X[3]


# ---------------------------------------------------------------------------
# Driver: steps 1-4 for one pixel box, and the batch kernel
# ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _undistort_one(P0, L, T, tol, out, work):
    """Hull ``out`` (4,) of the preimages in the disk of the distorted box ``P0``."""
    out[0], out[1], out[2], out[3] = INF, -INF, INF, -INF
    stack, P, X, K, W, H = work.stack, work.P, work.X, work.K, work.W, work.H
    if not _initial_box(P0, L, T, X):
        return
    stack[0, 0:4] = P0
    stack[0, 4:8] = X
    n = 1
    nodes = 0
    while n > 0:
        n -= 1
        P[:] = stack[n, 0:4]
        X[:] = stack[n, 4:8]
        nodes += 1
        if nodes <= _NODE_BUDGET:
            norm = _contract(X, P, L, K, W, work.msign)
            if not (X[0] <= X[1]):
                continue
            if norm < 1.0 and _in_open_disk(X, L):
                known, nonempty = _regular_hull(P, X, L, tol, H, work)
                if known:
                    if nonempty:
                        out[0], out[1] = min(out[0], H[0]), max(out[1], H[1])
                        out[2], out[3] = min(out[2], H[2]), max(out[3], H[3])
                    continue
            # step 4: bisect the distorted box; the halves start from X
            v = 0 if (P[1] - P[0]) >= (P[3] - P[2]) else 1
            mid = 0.5 * (P[2 * v] + P[2 * v + 1])
            if nodes + n < _NODE_BUDGET and P[2 * v] < mid < P[2 * v + 1]:
                for half in range(2):
                    stack[n, 0:4] = P
                    stack[n, 2 * v + 1 - half] = mid
                    stack[n, 4:8] = X
                    n += 1
                continue
        # out of budget, or a point that stays irregular: its (sound) enclosure X
        out[0], out[1] = min(out[0], X[0]), max(out[1], X[1])
        out[2], out[3] = min(out[2], X[2]), max(out[3], X[3])


@njit(cache=True, error_model="numpy")
def _normalized_boxes(uv, p, cx, cy, fx, fy):
    """Outward-rounded ``((u ± p) - cx) / fx`` and ``((v ± p) - cy) / fy`` per row."""
    out = np.empty((uv.shape[0], 4))
    for i in range(uv.shape[0]):
        u, v = uv[i, 0], uv[i, 1]
        out[i, 0] = div_down(sub_down(sub_down(u, p), cx), fx)
        out[i, 1] = div_up(sub_up(add_up(u, p), cx), fx)
        out[i, 2] = div_down(sub_down(sub_down(v, p), cy), fy)
        out[i, 3] = div_up(sub_up(add_up(v, p), cy), fy)
    return out


@njit(cache=True, error_model="numpy")
def _undistort_boxes(P, L, T, tol):
    """Steps 1-4 for every row of ``P`` (k, 4); the hulls (k, 4), ``lo > hi`` when empty."""
    work = _new_work()
    out = np.empty_like(P)
    row = np.empty(4)
    for i in range(P.shape[0]):
        _undistort_one(P[i], L, T, tol, row, work)
        out[i] = row
    return out


@functools.lru_cache(maxsize=64)
def _lens_tables(distortion: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Constants and radius table of a lens (cached: one per camera)."""
    r_max = float(monotone_radius(np.array(distortion)))
    L = _lens_constants(np.array(distortion, float), r_max)
    return L, _radius_table(L, _RADIUS_CELLS)


def undistort_pixel_box(
    camera: Camera, uv: np.ndarray, pixel_bound: float, tol: float = 1e-9
) -> np.ndarray:
    """Enclosures ``[a_lo, a_hi, b_lo, b_hi]`` (k, 4) of undistorted normalized coordinates.

    For each detection ``(u, v)``, every point of the disk
    ``a² + b² <= monotone_radius(camera.distortion)²`` whose OpenCV projection
    lies in ``[u ± pixel_bound] × [v ± pixel_bound]`` has its pinhole
    normalized coordinates ``(X/Z, Y/Z)`` inside the returned box (a row with
    ``lo > hi`` when there is none). Without distortion this is the affine
    map of the pixel box (outward rounded).

    Parameters
    ----------
    camera : Camera
    uv : ndarray, shape (k, 2) or (2,)
        Detected pixels.
    pixel_bound : float
        Half-width of the pixel box, pixels.
    tol : float
        Slack allowed on a side of the hull that is not reached at a corner
        of the pixel box (normalized units). Sides reached at a corner, the
        usual case, are exact to a few ulps whatever ``tol``.

    Returns
    -------
    ndarray, shape (k, 4)
    """
    ensure_round_to_nearest()  # the error-free directed rounding needs it
    uv = np.atleast_2d(np.asarray(uv, float)).reshape(-1, 2)
    boxes = _normalized_boxes(uv, float(pixel_bound), camera.cx, camera.cy, camera.fx, camera.fy)
    if not camera.has_distortion or boxes.shape[0] == 0:
        return boxes
    L, T = _lens_tables(tuple(camera.distortion.tolist()))
    return _undistort_boxes(boxes, L, T, float(tol))
