"""Contractors on batches of pose boxes.

A contractor takes boxes and returns sub-boxes that keep every feasible
point (IBEX/codac semantics). Here a *batch* of boxes is a pair of arrays
``lo, hi`` of shape ``(n, 6)`` over ``q = (x, y, z, roll, pitch, yaw)``;
contractors shrink them **in place** and return a boolean mask of the rows
that are still non-empty. They compose like codac's: ``c1 & c2`` applies
both, ``Fixpoint(c)`` repeats ``c`` until the boxes stop shrinking.

Why a hand-written, Numba-compiled HC4 instead of codac's ``CtcInverse``:
SIVIA contracts thousands of boxes per frame, and codac costs about 1 ms
per box for one frame (six landmarks); the compiled version below is two
orders of magnitude faster on the same constraint (see ``ivpose bench``),
with the same forward-backward algorithm on the same expression graph.

The observation constraint of one detection is, with ``p_w`` the landmark,
``t = (x, y, z)`` and ``R_wr = Rz(yaw) Ry(pitch) Rx(roll)``::

    p_c = R_rc^T (R_wr^T (p_w - t) - t_rc),   Z_c > 0,
    a = X_c / Z_c ∈ [a],   b = Y_c / Z_c ∈ [b]

where ``[a] × [b]`` encloses the *undistorted* normalized coordinates of
every pixel in the detection's pixel box (see :func:`undistort_pixel_box`).

Distortion is handled on the image side: the pixel box is mapped once per
detection to a guaranteed enclosure of normalized pinhole coordinates, and
the pose contractor works on the pinhole model. This is sound (every pose
whose distorted projection lands in the pixel box has its pinhole
projection in the enclosure) and keeps the per-box cost of the paver
independent of the distortion model; contracting through the degree-7
distortion polynomial for every box would multiply the work per box and
widen the result through the dependency effect.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ivpose.interval.core import (
    add,
    cos,
    cos_rev,
    div,
    intersect,
    is_empty,
    mul,
    mul_rev,
    scale,
    sin,
    sin_rev,
    sqr,
    sub,
)
from ivpose.interval.rounding import add_down, add_up, div_down, div_up, sub_down, sub_up
from ivpose.model.camera import Camera

INF = math.inf
X, Y, Z, ROLL, PITCH, YAW = range(6)
POSE_DIM = 6


# ---------------------------------------------------------------------------
# Undistortion of a pixel box: a guaranteed enclosure of normalized coords
# ---------------------------------------------------------------------------


def monotone_radius(distortion: np.ndarray, r_cap: float = 3.0) -> float:
    """Radius up to which radial distortion ``r (1 + k1 r² + k2 r⁴ + k3 r⁶)`` increases.

    The undistortion enclosure is computed over the disk ``a² + b² <= r_max²``: points
    farther from the optical axis (``r_cap = 3`` is 71.6° off-axis) or past
    the fold of the distortion polynomial are outside the model's domain of
    validity and are assumed not to be detected (OpenCV makes the same
    assumption when it undistorts).
    """
    k1, k2, _, _, k3 = np.asarray(distortion, float)
    r = np.linspace(0.0, r_cap, 30001)
    r2 = r * r
    deriv = 1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2**2 + 7.0 * k3 * r2**3
    bad = np.nonzero(deriv <= 0.0)[0]
    if bad.size == 0:
        return r_cap
    return float(r[max(bad[0] - 1, 1)])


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
def _contract_undistort(cell, adl, adh, bdl, bdh, k1, k2, p1, p2, k3, r_max):
    """Fixed-point contraction of a cell with a·rad + ta ∈ [ad], b·rad + tb ∈ [bd].

    Cells entirely outside the model's disk ``a² + b² <= r_max²`` are dropped:
    the corners of the square ``|a|, |b| <= r_max`` lie past the fold of a
    lens with negative high-order terms and would map back into the image.
    """
    for _ in range(8):
        al, ah, bl, bh = cell[0], cell[1], cell[2], cell[3]
        a2l, _ = sqr(al, ah)
        b2l, _ = sqr(bl, bh)
        if add_down(a2l, b2l) > r_max * r_max * (1.0 + 1e-15):
            return False
        radl, radh, tal, tah, tbl, tbh = distortion_terms(al, ah, bl, bh, k1, k2, p1, p2, k3)
        # forward check and backward: a ∈ ([ad] - ta) / rad
        nl, nh = sub(adl, adh, tal, tah)
        nl, nh = div(nl, nh, radl, radh)
        nal, nah = intersect(al, ah, nl, nh)
        if is_empty(nal, nah):
            return False
        nl, nh = sub(bdl, bdh, tbl, tbh)
        nl, nh = div(nl, nh, radl, radh)
        nbl, nbh = intersect(bl, bh, nl, nh)
        if is_empty(nbl, nbh):
            return False
        shrink = (ah - al) - (nah - nal) + (bh - bl) - (nbh - nbl)
        cell[0], cell[1], cell[2], cell[3] = nal, nah, nbl, nbh
        if shrink <= 1e-3 * ((nah - nal) + (nbh - nbl)):
            break
    # final forward check of the distortion image of the cell
    al, ah, bl, bh = cell[0], cell[1], cell[2], cell[3]
    radl, radh, tal, tah, tbl, tbh = distortion_terms(al, ah, bl, bh, k1, k2, p1, p2, k3)
    tmpl, tmph = mul(al, ah, radl, radh)
    ul, uh = add(tmpl, tmph, tal, tah)
    tmpl, tmph = mul(bl, bh, radl, radh)
    vl, vh = add(tmpl, tmph, tbl, tbh)
    return not (uh < adl or ul > adh or vh < bdl or vl > bdh)


@njit(cache=True, error_model="numpy")
def _undistort_side(adl, adh, bdl, bdh, k1, k2, p1, p2, k3, r_max, tol, max_cells, side):
    """One side of the hull of the preimage, by best-first branch and bound.

    ``side`` 0, 1, 2, 3: lower a, upper a, lower b, upper b. The work list is
    ordered by the cell's bound on that side (smallest lower bound first for
    a lower side, largest upper bound first for an upper side); a contracted
    cell narrower than ``tol`` is pushed back as final, and the first final
    cell popped gives the bound: every other cell, and hence every point of
    the preimage, is on the inner side of it. On budget exhaustion the best
    bound of the remaining list is returned (still sound, less tight).
    Returns ``±inf`` on the outer side when the preimage is empty.
    """
    cells = np.empty((max_cells + 4, 4))
    final = np.zeros(max_cells + 4, dtype=np.bool_)
    cells[0, 0], cells[0, 1], cells[0, 2], cells[0, 3] = -r_max, r_max, -r_max, r_max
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
        if not _contract_undistort(cell, adl, adh, bdl, bdh, k1, k2, p1, p2, k3, r_max):
            continue
        wa = cell[1] - cell[0]
        wb = cell[3] - cell[2]
        if max(wa, wb) <= tol:
            cells[n] = cell
            final[n] = True
            n += 1
            continue
        cells[n] = cell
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
def _undistort_box(adl, adh, bdl, bdh, dist, r_max, tol, max_cells):
    """Hull of {(a, b) in [-r_max, r_max]² : D(a, b) ∈ [ad] × [bd]}.

    Each of the four sides is bounded by its own best-first branch and bound
    (:func:`_undistort_side`), which refines only the cells that can still
    move that side: a depth-first paving of the whole preimage boundary down
    to ``tol`` ran out of its cell budget on ordinary lenses and then
    returned almost the whole domain.
    """
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    hl = np.empty(4)
    for side in range(4):
        hl[side] = _undistort_side(
            adl, adh, bdl, bdh, k1, k2, p1, p2, k3, r_max, tol, max_cells, side
        )
    return hl


def undistort_pixel_box(
    camera: Camera, uv: np.ndarray, pixel_bound: float, tol: float = 1e-9
) -> np.ndarray:
    """Enclosures ``[a_lo, a_hi, b_lo, b_hi]`` (k, 4) of undistorted normalized coordinates.

    For each detection ``(u, v)``, every point whose OpenCV projection lies in
    ``[u ± pixel_bound] × [v ± pixel_bound]`` has pinhole normalized
    coordinates ``(X/Z, Y/Z)`` inside the returned box. Without distortion
    this is the affine map of the pixel box (outward rounded); with
    distortion, a 2-D interval paving of the inverse image (sound; never
    ``cv2.undistortPoints``, whose iteration carries no guarantee).
    """
    uv = np.atleast_2d(np.asarray(uv, float)).reshape(-1, 2)
    out = _normalized_pixel_boxes(uv, pixel_bound, camera.cx, camera.cy, camera.fx, camera.fy)
    if camera.has_distortion:
        r_max = _monotone_radius_cached(tuple(camera.distortion))
        for i in range(out.shape[0]):
            out[i] = _undistort_box(*out[i], camera.distortion, r_max, tol, 20000)
    return out


@njit(cache=True, error_model="numpy")
def _normalized_pixel_boxes(uv, p, cx, cy, fx, fy):
    """Outward-rounded ``((u ± p) - cx) / fx`` and ``((v ± p) - cy) / fy`` per row."""
    out = np.empty((uv.shape[0], 4))
    for i in range(uv.shape[0]):
        u, v = uv[i, 0], uv[i, 1]
        out[i, 0] = div_down(sub_down(sub_down(u, p), cx), fx)
        out[i, 1] = div_up(sub_up(add_up(u, p), cx), fx)
        out[i, 2] = div_down(sub_down(sub_down(v, p), cy), fy)
        out[i, 3] = div_up(sub_up(add_up(v, p), cy), fy)
    return out


@functools.lru_cache(maxsize=64)
def _monotone_radius_cached(distortion: tuple) -> float:
    return monotone_radius(np.array(distortion))


# ---------------------------------------------------------------------------
# HC4 forward-backward contractor of one detection (pinhole side)
# ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _lin_row_backward(T, s, h, M, row):
    """Backward step of ``T = sum_j M[row, j] h_j`` (s_j = M h_j already known)."""
    for j in range(3):
        if M[row, j] == 0.0:
            continue
        rl, rh = T[0], T[1]
        for k in range(3):
            if k != j:
                rl, rh = sub(rl, rh, s[k, 0], s[k, 1])
        sl, sh = intersect(s[j, 0], s[j, 1], rl, rh)
        if is_empty(sl, sh):
            return False
        s[j, 0], s[j, 1] = sl, sh
        c = M[row, j]
        ql, qh = div(sl, sh, c, c)
        hl, hh = intersect(h[j, 0], h[j, 1], ql, qh)
        if is_empty(hl, hh):
            return False
        h[j, 0], h[j, 1] = hl, hh
    return True


@njit(cache=True, error_model="numpy")
def update_trig(lo, hi, trig, key):
    """Refresh interval cos/sin of roll, pitch, yaw in ``trig`` (6, 2) if the angles changed.

    ``trig`` rows: cos roll, sin roll, cos pitch, sin pitch, cos yaw, sin yaw;
    ``key`` (6,) caches the angle bounds they were computed for.
    """
    for a in range(3):
        al, ah = lo[3 + a], hi[3 + a]
        if key[2 * a] == al and key[2 * a + 1] == ah:
            continue
        key[2 * a], key[2 * a + 1] = al, ah
        trig[2 * a, 0], trig[2 * a, 1] = cos(al, ah)
        trig[2 * a + 1, 0], trig[2 * a + 1, 1] = sin(al, ah)


@njit(cache=True, error_model="numpy")
def new_scratch():
    """Work arrays for :func:`hc4_detection` and :func:`bearing_detection`."""
    trig = np.empty((6, 2))
    key = np.full(6, np.nan)
    h = np.empty((3, 2))
    s = np.empty((3, 3, 2))
    T = np.empty((3, 2))
    return trig, key, h, s, T


@njit(cache=True, error_model="numpy")
def hc4_detection(lo, hi, P, ab, M, t_rc, contract_attitude, scratch):
    """Contract one pose box (``lo``, ``hi`` of shape (6,), in place) by one detection.

    Parameters
    ----------
    lo, hi : ndarray (6,)
        Pose box, modified in place.
    P : ndarray (3, 2)
        Landmark world box, rows ``[lo, hi]`` for x, y, z.
    ab : ndarray (4,)
        Undistorted normalized enclosure ``a_lo, a_hi, b_lo, b_hi``.
    M : ndarray (3, 3)
        ``R_rc^T`` (robot -> camera rotation).
    t_rc : ndarray (3,)
        Camera centre in the robot frame.
    contract_attitude : bool
        Also project back onto roll and pitch (they usually come from a tight
        IMU prior, where this gains nothing, so the default is off).
    scratch : tuple
        Work arrays from :func:`new_scratch` (no allocation per call).

    Returns
    -------
    bool
        False when the box is proved infeasible (empty).
    """
    xl, xh, yl, yh, zl, zh = lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]
    rl_, rh_, pl_, ph_, wl_, wh_ = lo[3], hi[3], lo[4], hi[4], lo[5], hi[5]
    # ---- forward
    d1l, d1h = sub(P[0, 0], P[0, 1], xl, xh)
    d2l, d2h = sub(P[1, 0], P[1, 1], yl, yh)
    d3l, d3h = sub(P[2, 0], P[2, 1], zl, zh)
    trig, key, h, s, T = scratch
    update_trig(lo, hi, trig, key)
    csl, csh = trig[4, 0], trig[4, 1]
    snl, snh = trig[5, 0], trig[5, 1]
    m1l, m1h = mul(csl, csh, d1l, d1h)
    m2l, m2h = mul(snl, snh, d2l, d2h)
    e1l, e1h = add(m1l, m1h, m2l, m2h)
    m3l, m3h = mul(snl, snh, d1l, d1h)
    m4l, m4h = mul(csl, csh, d2l, d2h)
    e2l, e2h = sub(m4l, m4h, m3l, m3h)
    ctl, cth = trig[2, 0], trig[2, 1]
    stl, sth = trig[3, 0], trig[3, 1]
    m5l, m5h = mul(ctl, cth, e1l, e1h)
    m6l, m6h = mul(stl, sth, d3l, d3h)
    f1l, f1h = sub(m5l, m5h, m6l, m6h)
    m7l, m7h = mul(stl, sth, e1l, e1h)
    m8l, m8h = mul(ctl, cth, d3l, d3h)
    f3l, f3h = add(m7l, m7h, m8l, m8h)
    crl, crh = trig[0, 0], trig[0, 1]
    srl, srh = trig[1, 0], trig[1, 1]
    m9l, m9h = mul(crl, crh, e2l, e2h)
    m10l, m10h = mul(srl, srh, f3l, f3h)
    g2l, g2h = add(m9l, m9h, m10l, m10h)
    m11l, m11h = mul(srl, srh, e2l, e2h)
    m12l, m12h = mul(crl, crh, f3l, f3h)
    g3l, g3h = sub(m12l, m12h, m11l, m11h)
    # h = p_r - t_rc ; p_r = (f1, g2, g3)
    h[0, 0], h[0, 1] = sub(f1l, f1h, t_rc[0], t_rc[0])
    h[1, 0], h[1, 1] = sub(g2l, g2h, t_rc[1], t_rc[1])
    h[2, 0], h[2, 1] = sub(g3l, g3h, t_rc[2], t_rc[2])
    # s[row, j] = M[row, j] * h_j ; T = camera coordinates X, Y, Z
    for row in range(3):
        tl, th = 0.0, 0.0
        for j in range(3):
            s[row, j, 0], s[row, j, 1] = scale(M[row, j], h[j, 0], h[j, 1])
            tl, th = add(tl, th, s[row, j, 0], s[row, j, 1])
        T[row, 0], T[row, 1] = tl, th
    # ---- constraints: Z > 0, X/Z in [a], Y/Z in [b]
    Zl, Zh = intersect(T[2, 0], T[2, 1], 0.0, INF)
    if is_empty(Zl, Zh) or Zh <= 0.0:
        return False
    Al, Ah = div(T[0, 0], T[0, 1], Zl, Zh)
    Al, Ah = intersect(Al, Ah, ab[0], ab[1])
    if is_empty(Al, Ah):
        return False
    Bl, Bh = div(T[1, 0], T[1, 1], Zl, Zh)
    Bl, Bh = intersect(Bl, Bh, ab[2], ab[3])
    if is_empty(Bl, Bh):
        return False
    # ---- backward through the projection
    ql, qh = mul(Al, Ah, Zl, Zh)
    T[0, 0], T[0, 1] = intersect(T[0, 0], T[0, 1], ql, qh)
    ql, qh = mul(Bl, Bh, Zl, Zh)
    T[1, 0], T[1, 1] = intersect(T[1, 0], T[1, 1], ql, qh)
    Zl, Zh = mul_rev(Al, Ah, T[0, 0], T[0, 1], Zl, Zh)
    Zl, Zh = mul_rev(Bl, Bh, T[1, 0], T[1, 1], Zl, Zh)
    if is_empty(T[0, 0], T[0, 1]) or is_empty(T[1, 0], T[1, 1]) or is_empty(Zl, Zh):
        return False
    T[2, 0], T[2, 1] = Zl, Zh
    # ---- backward through p_c = M h
    for row in range(3):
        row_s = s[row]
        if not _lin_row_backward(T[row], row_s, h, M, row):
            return False
    # h -> p_r
    tmpl, tmph = add(h[0, 0], h[0, 1], t_rc[0], t_rc[0])
    f1l, f1h = intersect(f1l, f1h, tmpl, tmph)
    tmpl, tmph = add(h[1, 0], h[1, 1], t_rc[1], t_rc[1])
    g2l, g2h = intersect(g2l, g2h, tmpl, tmph)
    tmpl, tmph = add(h[2, 0], h[2, 1], t_rc[2], t_rc[2])
    g3l, g3h = intersect(g3l, g3h, tmpl, tmph)
    if is_empty(f1l, f1h) or is_empty(g2l, g2h) or is_empty(g3l, g3h):
        return False
    # ---- backward through Rx(roll)^T
    tmpl, tmph = add(g3l, g3h, m11l, m11h)
    m12l, m12h = intersect(m12l, m12h, tmpl, tmph)
    tmpl, tmph = sub(m12l, m12h, g3l, g3h)
    m11l, m11h = intersect(m11l, m11h, tmpl, tmph)
    tmpl, tmph = sub(g2l, g2h, m10l, m10h)
    m9l, m9h = intersect(m9l, m9h, tmpl, tmph)
    tmpl, tmph = sub(g2l, g2h, m9l, m9h)
    m10l, m10h = intersect(m10l, m10h, tmpl, tmph)
    f3l, f3h = mul_rev(crl, crh, m12l, m12h, f3l, f3h)
    f3l, f3h = mul_rev(srl, srh, m10l, m10h, f3l, f3h)
    e2l, e2h = mul_rev(srl, srh, m11l, m11h, e2l, e2h)
    e2l, e2h = mul_rev(crl, crh, m9l, m9h, e2l, e2h)
    if is_empty(f3l, f3h) or is_empty(e2l, e2h) or is_empty(m11l, m11h) or is_empty(m9l, m9h):
        return False
    if contract_attitude:
        crl, crh = mul_rev(f3l, f3h, m12l, m12h, crl, crh)
        crl, crh = mul_rev(e2l, e2h, m9l, m9h, crl, crh)
        srl, srh = mul_rev(f3l, f3h, m10l, m10h, srl, srh)
        srl, srh = mul_rev(e2l, e2h, m11l, m11h, srl, srh)
        rl_, rh_ = cos_rev(crl, crh, rl_, rh_)
        rl_, rh_ = sin_rev(srl, srh, rl_, rh_)
        if is_empty(rl_, rh_):
            return False
    # ---- backward through Ry(pitch)^T
    tmpl, tmph = sub(f3l, f3h, m8l, m8h)
    m7l, m7h = intersect(m7l, m7h, tmpl, tmph)
    tmpl, tmph = sub(f3l, f3h, m7l, m7h)
    m8l, m8h = intersect(m8l, m8h, tmpl, tmph)
    tmpl, tmph = add(f1l, f1h, m6l, m6h)
    m5l, m5h = intersect(m5l, m5h, tmpl, tmph)
    tmpl, tmph = sub(m5l, m5h, f1l, f1h)
    m6l, m6h = intersect(m6l, m6h, tmpl, tmph)
    if is_empty(m7l, m7h) or is_empty(m8l, m8h) or is_empty(m5l, m5h) or is_empty(m6l, m6h):
        return False
    d3l, d3h = mul_rev(ctl, cth, m8l, m8h, d3l, d3h)
    d3l, d3h = mul_rev(stl, sth, m6l, m6h, d3l, d3h)
    e1l, e1h = mul_rev(stl, sth, m7l, m7h, e1l, e1h)
    e1l, e1h = mul_rev(ctl, cth, m5l, m5h, e1l, e1h)
    if is_empty(d3l, d3h) or is_empty(e1l, e1h):
        return False
    if contract_attitude:
        ctl, cth = mul_rev(d3l, d3h, m8l, m8h, ctl, cth)
        ctl, cth = mul_rev(e1l, e1h, m5l, m5h, ctl, cth)
        stl, sth = mul_rev(d3l, d3h, m6l, m6h, stl, sth)
        stl, sth = mul_rev(e1l, e1h, m7l, m7h, stl, sth)
        pl_, ph_ = cos_rev(ctl, cth, pl_, ph_)
        pl_, ph_ = sin_rev(stl, sth, pl_, ph_)
        if is_empty(pl_, ph_):
            return False
    # ---- backward through Rz(yaw)^T
    tmpl, tmph = add(e2l, e2h, m3l, m3h)
    m4l, m4h = intersect(m4l, m4h, tmpl, tmph)
    tmpl, tmph = sub(m4l, m4h, e2l, e2h)
    m3l, m3h = intersect(m3l, m3h, tmpl, tmph)
    tmpl, tmph = sub(e1l, e1h, m2l, m2h)
    m1l, m1h = intersect(m1l, m1h, tmpl, tmph)
    tmpl, tmph = sub(e1l, e1h, m1l, m1h)
    m2l, m2h = intersect(m2l, m2h, tmpl, tmph)
    if is_empty(m4l, m4h) or is_empty(m3l, m3h) or is_empty(m1l, m1h) or is_empty(m2l, m2h):
        return False
    d2l, d2h = mul_rev(csl, csh, m4l, m4h, d2l, d2h)
    d2l, d2h = mul_rev(snl, snh, m2l, m2h, d2l, d2h)
    d1l, d1h = mul_rev(snl, snh, m3l, m3h, d1l, d1h)
    d1l, d1h = mul_rev(csl, csh, m1l, m1h, d1l, d1h)
    if is_empty(d1l, d1h) or is_empty(d2l, d2h):
        return False
    csl, csh = mul_rev(d2l, d2h, m4l, m4h, csl, csh)
    csl, csh = mul_rev(d1l, d1h, m1l, m1h, csl, csh)
    snl, snh = mul_rev(d1l, d1h, m3l, m3h, snl, snh)
    snl, snh = mul_rev(d2l, d2h, m2l, m2h, snl, snh)
    # projecting cos/sin back onto yaw is the costliest step; when the backward
    # pass did not narrow them it cannot narrow yaw either, so skip it
    if csl != trig[4, 0] or csh != trig[4, 1]:
        wl_, wh_ = cos_rev(csl, csh, wl_, wh_)
    if snl != trig[5, 0] or snh != trig[5, 1]:
        wl_, wh_ = sin_rev(snl, snh, wl_, wh_)
    if is_empty(wl_, wh_):
        return False
    # ---- backward through d = P - t
    tmpl, tmph = sub(P[0, 0], P[0, 1], d1l, d1h)
    xl, xh = intersect(xl, xh, tmpl, tmph)
    tmpl, tmph = sub(P[1, 0], P[1, 1], d2l, d2h)
    yl, yh = intersect(yl, yh, tmpl, tmph)
    tmpl, tmph = sub(P[2, 0], P[2, 1], d3l, d3h)
    zl, zh = intersect(zl, zh, tmpl, tmph)
    if is_empty(xl, xh) or is_empty(yl, yh) or is_empty(zl, zh):
        return False
    lo[0], hi[0], lo[1], hi[1], lo[2], hi[2] = xl, xh, yl, yh, zl, zh
    lo[3], hi[3], lo[4], hi[4], lo[5], hi[5] = rl_, rh_, pl_, ph_, wl_, wh_
    return True


# ---------------------------------------------------------------------------
# Bearing contractor: the same constraint written along the line of sight
# ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _rot_zyx_row(trig, v0l, v0h, v1l, v1h, v2l, v2h, row):
    """Row ``row`` of the interval product ``Rz(yaw) Ry(pitch) Rx(roll) v``."""
    crl, crh, srl, srh = trig[0, 0], trig[0, 1], trig[1, 0], trig[1, 1]
    cpl, cph, spl, sph = trig[2, 0], trig[2, 1], trig[3, 0], trig[3, 1]
    # Rx
    tmpl, tmph = mul(crl, crh, v1l, v1h)
    tmp2l, tmp2h = mul(srl, srh, v2l, v2h)
    a2l, a2h = sub(tmpl, tmph, tmp2l, tmp2h)
    tmpl, tmph = mul(srl, srh, v1l, v1h)
    tmp2l, tmp2h = mul(crl, crh, v2l, v2h)
    a3l, a3h = add(tmpl, tmph, tmp2l, tmp2h)
    # Ry
    if row == 2:
        tmpl, tmph = mul(cpl, cph, a3l, a3h)
        tmp2l, tmp2h = mul(spl, sph, v0l, v0h)
        return sub(tmpl, tmph, tmp2l, tmp2h)
    tmpl, tmph = mul(cpl, cph, v0l, v0h)
    tmp2l, tmp2h = mul(spl, sph, a3l, a3h)
    b1l, b1h = add(tmpl, tmph, tmp2l, tmp2h)
    # Rz
    cwl, cwh, swl, swh = trig[4, 0], trig[4, 1], trig[5, 0], trig[5, 1]
    if row == 0:
        tmpl, tmph = mul(cwl, cwh, b1l, b1h)
        tmp2l, tmp2h = mul(swl, swh, a2l, a2h)
        return sub(tmpl, tmph, tmp2l, tmp2h)
    tmpl, tmph = mul(swl, swh, b1l, b1h)
    tmp2l, tmp2h = mul(cwl, cwh, a2l, a2h)
    return add(tmpl, tmph, tmp2l, tmp2h)


@njit(cache=True, error_model="numpy")
def bearing_detection(lo, hi, P, ray, t_rc, scratch):
    """Contract x, y of a pose box along the detection's line of sight.

    With ``w = R_wr ray`` the ray direction (``ray = R_rc (a, b, 1)``, an
    interval vector in the robot frame) and ``o = R_wr t_rc`` the camera
    offset, ``P - t - o = Z w`` with ``Z > 0``. The vertical row gives
    ``Z = (P_z - z - o_z) / w_z`` independently of yaw (Rz keeps the
    vertical), then ``x = P_x - o_x - Z w_x`` and the same for y. This is an
    equivalent decomposition of the observation constraint, contracted
    forward only; it is what bounds x and y when the prior leaves them
    unbounded, where HC4 on the camera-frame graph cannot.
    """
    trig = scratch[0]
    update_trig(lo, hi, trig, scratch[1])
    r0l, r0h, r1l, r1h, r2l, r2h = ray[0, 0], ray[0, 1], ray[1, 0], ray[1, 1], ray[2, 0], ray[2, 1]
    t0, t1, t2 = t_rc[0], t_rc[1], t_rc[2]
    wzl, wzh = _rot_zyx_row(trig, r0l, r0h, r1l, r1h, r2l, r2h, 2)
    ozl, ozh = _rot_zyx_row(trig, t0, t0, t1, t1, t2, t2, 2)
    tmpl, tmph = sub(P[2, 0], P[2, 1], lo[2], hi[2])
    nzl, nzh = sub(tmpl, tmph, ozl, ozh)
    Zl, Zh = div(nzl, nzh, wzl, wzh)
    Zl, Zh = intersect(Zl, Zh, 0.0, INF)
    if is_empty(Zl, Zh):
        return False
    if math.isinf(Zh):
        return True  # ray near horizontal: no bound on the range from this row
    for i in range(2):
        wl, wh = _rot_zyx_row(trig, r0l, r0h, r1l, r1h, r2l, r2h, i)
        ol, oh = _rot_zyx_row(trig, t0, t0, t1, t1, t2, t2, i)
        ql, qh = sub(P[i, 0], P[i, 1], ol, oh)
        tmpl, tmph = mul(Zl, Zh, wl, wh)
        ql, qh = sub(ql, qh, tmpl, tmph)
        nl, nh = intersect(lo[i], hi[i], ql, qh)
        if is_empty(nl, nh):
            return False
        lo[i], hi[i] = nl, nh
    return True


# ---------------------------------------------------------------------------
# Frame contractor: all detections of a frame, to a fixpoint, over a batch
# ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _shrank(old_lo, old_hi, lo, hi, rel_tol):
    """Whether some coordinate shrank by more than ``rel_tol`` of its width."""
    for k in range(6):
        w_old = old_hi[k] - old_lo[k]
        w_new = hi[k] - lo[k]
        if math.isinf(w_old):
            if not math.isinf(w_new):
                return True
            continue
        if w_old - w_new > rel_tol * w_old:
            return True
    return False


@njit(cache=True, error_model="numpy")
def contract_frame_batch(
    lo, hi, P, AB, RAY, M, t_rc, rel_tol, max_sweeps, use_bearing, contract_attitude
):
    """Contract every row of ``lo, hi`` (n, 6) by all detections, to a fixpoint.

    Returns a boolean mask of non-empty rows. A sweep applies, for each
    detection, the bearing contractor then HC4; sweeps repeat until no
    coordinate of the box shrinks by more than ``rel_tol`` (relative) or
    ``max_sweeps`` is reached.
    """
    n = lo.shape[0]
    k = P.shape[0]
    keep = np.ones(n, dtype=np.bool_)
    old_lo = np.empty(6)
    old_hi = np.empty(6)
    scratch = new_scratch()
    for i in range(n):
        bl = lo[i]
        bh = hi[i]
        alive = True
        for sweep in range(max_sweeps):
            old_lo[:] = bl
            old_hi[:] = bh
            # the line-of-sight contractor matters while x, y are wide (over a
            # metre) or unbounded; on smaller boxes HC4 alone contracts as much
            # (measured on 43 paper-like frames: same hulls to 0.1 mm, a third
            # less time from predicted priors)
            wide = bh[0] - bl[0] > 1.0 or bh[1] - bl[1] > 1.0
            bearing = use_bearing and ((sweep == 0 and wide) or math.isinf(bh[0] - bl[0]))
            for j in range(k):
                if bearing and not bearing_detection(bl, bh, P[j], RAY[j], t_rc, scratch):
                    alive = False
                    break
                if not hc4_detection(bl, bh, P[j], AB[j], M, t_rc, contract_attitude, scratch):
                    alive = False
                    break
            if not alive or not _shrank(old_lo, old_hi, bl, bh, rel_tol):
                break
        keep[i] = alive
    return keep


# ---------------------------------------------------------------------------
# Composable contractor objects
# ---------------------------------------------------------------------------


class Contractor:
    """Base class: ``ctc(lo, hi)`` contracts the (n, dim) batch in place.

    Returns the mask of rows that may still hold feasible points. Rows
    outside the mask are garbage and must be dropped by the caller.
    """

    def __call__(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def __and__(self, other: Contractor) -> Contractor:
        return CtcIntersection([self, other])


class CtcIntersection(Contractor):
    """Apply several contractors in sequence (their intersection)."""

    def __init__(self, parts: list[Contractor]):
        self.parts: list[Contractor] = []
        for p in parts:
            self.parts.extend(p.parts if isinstance(p, CtcIntersection) else [p])

    def __call__(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        keep = np.ones(lo.shape[0], dtype=bool)
        for part in self.parts:
            idx = np.nonzero(keep)[0]
            if idx.size == 0:
                break
            sub_lo, sub_hi = lo[idx], hi[idx]
            ok = part(sub_lo, sub_hi)
            lo[idx], hi[idx] = sub_lo, sub_hi
            keep[idx] = ok
        return keep


class CtcFixpoint(Contractor):
    """Repeat a contractor until no row shrinks by more than ``rel_tol``."""

    def __init__(self, inner: Contractor, rel_tol: float = 0.01, max_iter: int = 50):
        self.inner, self.rel_tol, self.max_iter = inner, rel_tol, max_iter

    def __call__(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        keep = np.ones(lo.shape[0], dtype=bool)
        active = np.arange(lo.shape[0])
        for _ in range(self.max_iter):
            if active.size == 0:
                break
            a_lo, a_hi = lo[active].copy(), hi[active].copy()
            ok = self.inner(a_lo, a_hi)
            w_old = hi[active] - lo[active]
            w_new = a_hi - a_lo
            with np.errstate(invalid="ignore"):
                gain = np.where(
                    np.isinf(w_old), ~np.isinf(w_new), w_old - w_new > self.rel_tol * w_old
                )
            lo[active], hi[active] = a_lo, a_hi
            keep[active[~ok]] = False
            active = active[ok & gain.any(axis=1)]
        return keep


class CtcBox(Contractor):
    """Intersection with a fixed box (e.g. a prior or a predicted domain)."""

    def __init__(self, box_lo: np.ndarray, box_hi: np.ndarray):
        self.box_lo = np.asarray(box_lo, float)
        self.box_hi = np.asarray(box_hi, float)

    def __call__(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        np.maximum(lo, self.box_lo, out=lo)
        np.minimum(hi, self.box_hi, out=hi)
        return np.all(lo <= hi, axis=1)


@njit(cache=True, error_model="numpy")
def _rays(R_rc, AB):
    """Interval rays ``R_rc (a, b, 1)`` (k, 3, 2) in the robot frame."""
    k = AB.shape[0]
    out = np.empty((k, 3, 2))
    for d in range(k):
        for i in range(3):
            tmpl, tmph = scale(R_rc[i, 0], AB[d, 0], AB[d, 1])
            tmp2l, tmp2h = scale(R_rc[i, 1], AB[d, 2], AB[d, 3])
            tl, th = add(tmpl, tmph, tmp2l, tmp2h)
            out[d, i, 0], out[d, i, 1] = add(tl, th, R_rc[i, 2], R_rc[i, 2])
    return out


@dataclass
class FrameData:
    """Constant data of one frame's observation constraints (arrays for Numba)."""

    P: np.ndarray  # (k, 3, 2) landmark world boxes
    AB: np.ndarray  # (k, 4) undistorted normalized enclosures
    RAY: np.ndarray  # (k, 3, 2) line-of-sight enclosures R_rc (a, b, 1), robot frame
    M: np.ndarray  # R_rc^T
    t_rc: np.ndarray

    @classmethod
    def build(
        cls,
        camera: Camera,
        landmarks_w: np.ndarray,
        uv: np.ndarray,
        pixel_bound: float,
        landmark_bound: float,
    ) -> FrameData:
        landmarks_w = np.asarray(landmarks_w, float).reshape(-1, 3)
        k = landmarks_w.shape[0]
        P = np.empty((k, 3, 2))
        P[:, :, 0] = [[sub_down(c, landmark_bound) for c in row] for row in landmarks_w] if k else 0
        P[:, :, 1] = [[add_up(c, landmark_bound) for c in row] for row in landmarks_w] if k else 0
        AB = undistort_pixel_box(camera, uv, pixel_bound) if k else np.empty((0, 4))
        R_rc = np.ascontiguousarray(camera.R_rc)
        return cls(P, AB, _rays(R_rc, AB), np.ascontiguousarray(R_rc.T), camera.t_rc.copy())


class CtcFrame(Contractor):
    """All detections of one frame: bearing + HC4 per detection, to a fixpoint.

    Parameters
    ----------
    data : FrameData
    rel_tol : float
        Fixpoint threshold: stop when no coordinate shrinks by more than this
        fraction of its width in a sweep.
    max_sweeps : int
    use_bearing : bool
        Include the line-of-sight contractor (needed from unbounded priors).
    contract_attitude : bool
        Also contract roll and pitch (off by default: they come from the IMU).
    """

    def __init__(
        self,
        data: FrameData,
        rel_tol: float = 0.01,
        max_sweeps: int = 10,
        use_bearing: bool = True,
        contract_attitude: bool = False,
    ):
        self.data = data
        self.rel_tol = rel_tol
        self.max_sweeps = max_sweeps
        self.use_bearing = use_bearing
        self.contract_attitude = contract_attitude

    def hull_kernel_args(self) -> tuple:
        """The arguments of the compiled hull paver (:func:`ivpose.sets.paving.pave`).

        The fast path of the frame contractor: the paver runs the same
        contraction as :meth:`__call__` inside one compiled loop (``q = 0``).
        """
        d = self.data
        return (
            d.P, d.AB, d.RAY, d.M, d.t_rc, self.rel_tol, self.max_sweeps, self.use_bearing,
            self.contract_attitude, 0, 0,
        )  # fmt: skip

    def __call__(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        d = self.data
        if d.P.shape[0] == 0:
            return np.all(lo <= hi, axis=1)
        return contract_frame_batch(
            lo,
            hi,
            d.P,
            d.AB,
            d.RAY,
            d.M,
            d.t_rc,
            self.rel_tol,
            self.max_sweeps,
            self.use_bearing,
            self.contract_attitude,
        )
