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
from fractions import Fraction

import numpy as np
from numba import njit

from ivpose.interval.core import (
    add,
    cos,
    cos_rev,
    div,
    div_nonzero,
    intersect,
    is_empty,
    mul,
    mul_rev,
    neg,
    scale,
    sin,
    sin_rev,
    sub,
)
from ivpose.interval.fpu import round_to_nearest
from ivpose.interval.rounding import (
    add_up,
    decimal_box,
    decimal_down,
    decimal_up,
    div_up,
    mul_up,
    sqrt_up,
    sub_down,
)
from ivpose.model.camera import Camera
from ivpose.sets.undistortion import undistort_boxes

INF = math.inf
X, Y, Z, ROLL, PITCH, YAW = range(6)
POSE_DIM = 6
#: The centred form runs on boxes whose angles are all narrower than this (rad)
#: and whose x, y are narrower than ``CENTRED_MAX_XY`` (m): beyond, its first-order
#: remainder is too wide to contract (docs/solver.md, "Centred form").
CENTRED_MAX_ANGLE = 0.1
CENTRED_MAX_XY = 1.0
#: Default slack of the undistortion enclosure (normalized units, see
#: :func:`~ivpose.sets.undistortion.undistort_boxes`).
UNDISTORT_TOL = 1e-9


# ---------------------------------------------------------------------------
# Undistortion of a pixel box: a guaranteed enclosure of normalized coords
# ---------------------------------------------------------------------------


def _first_nonpositive(
    c: tuple[Fraction, ...], s_cap: Fraction
) -> tuple[Fraction, Fraction | None]:
    """Bracket of the first ``s`` in ``[0, s_cap]`` where ``P(s) = sum c_i s^i <= 0``.

    ``P(0) > 0``. Exact rational branch and bound from left to right: over
    ``[a, b]`` (``a >= 0``) ``P`` lies in ``[P+(a) - P-(b), P+(b) - P-(a)]``,
    with ``P+`` and ``P-`` the polynomials of the positive and negative
    coefficients (both increasing on ``s >= 0``). Returns ``(s_lo, s_hi)``:
    ``P > 0`` on ``[0, s_lo)`` is proved, and ``P(s_hi) <= 0`` (exact
    evaluation), or ``s_hi = None`` when no such point was found (then
    ``s_lo = s_cap`` if ``P > 0`` was proved on the whole range; a root
    where ``P`` only touches 0 is never proved either way and stops
    ``s_lo`` there).
    """

    def ev(coef: tuple[Fraction, ...], s: Fraction) -> Fraction:
        acc = Fraction(0)
        for ci in reversed(coef):
            acc = acc * s + ci
        return acc

    pos = tuple(max(ci, Fraction(0)) for ci in c)
    neg = tuple(max(-ci, Fraction(0)) for ci in c)
    tol = s_cap / 2**62
    s_lo = Fraction(0)
    frozen = False
    stack = [(Fraction(0), s_cap)]
    while stack:
        a, b = stack.pop()
        if ev(c, a) <= 0:
            return s_lo, a
        if ev(pos, a) - ev(neg, b) > 0:
            if not frozen:
                s_lo = b
            continue
        if b - a <= tol:
            frozen = True  # undecided: P may vanish in [a, b]
            if ev(c, b) <= 0:
                return s_lo, b
            continue
        m = (a + b) / 2
        stack.append((m, b))
        stack.append((a, m))
    return s_lo, None


def _sqrt_bound(s: Fraction, up: bool) -> float:
    """The double just below (``up=False``) or above ``sqrt(s)`` for a rational ``s >= 0``."""
    r = math.sqrt(float(s))
    while Fraction(r) ** 2 > s:
        r = math.nextafter(r, -math.inf)
    while Fraction(math.nextafter(r, math.inf)) ** 2 <= s:
        r = math.nextafter(r, math.inf)
    if up and Fraction(r) ** 2 < s:
        r = math.nextafter(r, math.inf)
    return r


def _float_up(x: Fraction) -> float:
    """The smallest double >= ``x``."""
    f = float(x)
    return math.nextafter(f, math.inf) if Fraction(f) < x else f


def _coefficient_range(k: float) -> tuple[Fraction, Fraction]:
    """Exact bounds of the decimals that read as the coefficient ``k``.

    A coefficient that reads as 0 is taken as exactly 0 (the decimal is 0,
    or below 2.5e-324 in magnitude, meaningless in a lens model), so that a
    lens without distortion keeps the affine pinhole model.
    """
    if k == 0.0:
        return Fraction(0), Fraction(0)
    return Fraction(float(decimal_down(k))), Fraction(float(decimal_up(k)))


@round_to_nearest
def fold_radius(distortion: np.ndarray, r_cap: float = 3.0) -> tuple[float, float]:
    """Rigorous bounds ``(r_lo, r_hi)`` of the radius where radial distortion folds.

    The radial map ``r (1 + k1 r² + k2 r⁴ + k3 r⁶)`` increases while its
    derivative ``g(r) = 1 + 3 k1 r² + 5 k2 r⁴ + 7 k3 r⁶`` is positive; the
    fold ``r_f`` is the first ``r > 0`` where ``g(r) <= 0``, capped at
    ``r_cap``. The tangential terms do not enter this definition (as in
    OpenCV's undistortion). ``g`` is a cubic in ``s = r²`` whose coefficients
    ``3 k1, 5 k2, 7 k3`` multiply non-negative powers, so over every
    coefficient vector of decimals that read as ``distortion`` it lies
    between the cubic of the lowest and that of the highest coefficients:
    ``r_lo`` is proved below the fold of the lowest cubic (``g > 0`` on
    ``[0, r_lo]`` for every such lens), ``r_hi`` at or above the fold of the
    highest (``g(r_hi) <= 0`` for every such lens, or ``r_hi = r_cap``). The
    bracket is a few ulps wide except where ``g`` only touches zero.
    """
    k1, k2, _, _, k3 = (float(k) for k in np.asarray(distortion, float).reshape(5))
    ranges = [_coefficient_range(k) for k in (k1, k2, k3)]
    s_cap = Fraction(r_cap) ** 2
    low = (Fraction(1), 3 * ranges[0][0], 5 * ranges[1][0], 7 * ranges[2][0])
    high = (Fraction(1), 3 * ranges[0][1], 5 * ranges[1][1], 7 * ranges[2][1])
    s_lo, _ = _first_nonpositive(low, s_cap)
    _, s_hi = _first_nonpositive(high, s_cap)
    r_lo = min(_sqrt_bound(s_lo, up=False), r_cap)
    r_hi = r_cap if s_hi is None else min(_sqrt_bound(s_hi, up=True), r_cap)
    return r_lo, r_hi


def monotone_radius(distortion: np.ndarray, r_cap: float = 3.0) -> float:
    """Radius ``r_max`` of the undistortion domain: the upper bound of :func:`fold_radius`.

    The undistortion enclosure is computed over the disk ``a² + b² <= r_max²``: points
    farther from the optical axis (``r_cap = 3`` is 71.6° off-axis) or past
    the fold of the distortion polynomial are outside the model's domain of
    validity and are assumed not to be detected (OpenCV makes the same
    assumption when it undistorts). The upper bound is the sound side: the
    disk holds every point of the monotone domain (a larger disk only adds
    preimages), a few ulps past the fold at most.
    """
    return fold_radius(distortion, r_cap)[1]


@round_to_nearest
def undistort_pixel_box(
    camera: Camera, uv: np.ndarray, pixel_bound: float, tol: float = UNDISTORT_TOL
) -> np.ndarray:
    """Enclosures ``[a_lo, a_hi, b_lo, b_hi]`` (k, 4) of undistorted normalized coordinates.

    For each detection ``(u, v)``, every point of the disk
    ``a² + b² <= monotone_radius(camera.distortion)²`` whose OpenCV projection
    lies in ``[u ± pixel_bound] × [v ± pixel_bound]`` has pinhole normalized
    coordinates ``(X/Z, Y/Z)`` inside the returned box (a row with ``lo > hi``
    when there is none). Without distortion this is the affine map of the
    pixel box (outward rounded); with distortion, the Krawczyk enclosure of
    the inverse lens map of :func:`ivpose.sets.undistortion.undistort_boxes`
    (sound; never ``cv2.undistortPoints``, whose iteration carries no
    guarantee). ``tol``: see there.

    Every number is taken as the decimal it was read from, known only to
    within its neighbouring doubles (:func:`~ivpose.interval.rounding.decimal_box`):
    the pixel box is ``decimal_box(u, pixel_bound)``, the intrinsics are
    intervals, and the distorted box is widened by the largest effect of the
    coefficients' reading error over the domain (:func:`camera_model_errors`).
    """
    return _undistorted_pixel_boxes(camera, camera_model_errors(camera), uv, pixel_bound, tol)


def _undistorted_pixel_boxes(
    camera: Camera, model: CameraModelErrors, uv: np.ndarray, pixel_bound: float, tol: float
) -> np.ndarray:
    """:func:`undistort_pixel_box` with the camera's :func:`camera_model_errors` given."""
    out = _distorted_pixel_boxes(camera, model, uv, pixel_bound)
    if camera.has_distortion and out.shape[0]:
        out = undistort_boxes(out, camera.distortion, model.r_max, tol)
    return out


@round_to_nearest
def distorted_pixel_boxes(camera: Camera, uv: np.ndarray, pixel_bound: float) -> np.ndarray:
    """Boxes (k, 4) of the distorted normalized coordinates of the detections' pixel boxes.

    ``(decimal_box(u, pixel_bound) - [cx]) / [fx]`` and the same in ``v``,
    outward rounded, widened by the distortion coefficients' reading error
    (see :func:`undistort_pixel_box`); the input of
    :func:`~ivpose.sets.undistortion.undistort_boxes`.
    """
    return _distorted_pixel_boxes(camera, camera_model_errors(camera), uv, pixel_bound)


def _distorted_pixel_boxes(
    camera: Camera, model: CameraModelErrors, uv: np.ndarray, pixel_bound: float
) -> np.ndarray:
    """:func:`distorted_pixel_boxes` with the camera's :func:`camera_model_errors` given."""
    uv = np.atleast_2d(np.asarray(uv, float)).reshape(-1, 2)
    widen = model.distortion if camera.has_distortion else 0.0
    return _normalized_pixel_boxes(uv, pixel_bound, model.intr_lo, model.intr_hi, widen)


@njit(cache=True, error_model="numpy")
def _normalized_pixel_boxes(uv, p, intr_lo, intr_hi, widen):
    """``(decimal_box(u, p) - [cx]) / [fx]`` (and v), outward rounded, widened by ``widen``.

    ``intr_lo, intr_hi``: intervals of ``fx, fy, cx, cy``.
    """
    out = np.empty((uv.shape[0], 4))
    for i in range(uv.shape[0]):
        for c in range(2):
            pl, ph = decimal_box(uv[i, c], p)
            nl, nh = sub(pl, ph, intr_lo[2 + c], intr_hi[2 + c])
            nl, nh = div(nl, nh, intr_lo[c], intr_hi[c])
            out[i, 2 * c] = sub_down(nl, widen)
            out[i, 2 * c + 1] = add_up(nh, widen)
    return out


@dataclass(frozen=True)
class CameraModelErrors:
    """Bounds of what the reading errors of the camera's decimals do to the boxes.

    See :func:`camera_model_errors`; the arrays are read-only.
    """

    intr_lo: np.ndarray  # fx, fy, cx, cy: lower bounds of the decimals
    intr_hi: np.ndarray
    r_max: float  # radius of the undistortion domain (monotone_radius)
    distortion: float  # widening of the distorted normalized box
    rotation: float  # upper bound of ||R^T R_dec - I||_2
    translation: float  # upper bound of ||t_rc,dec - t_rc||_2
    R_lo: np.ndarray  # (3, 3) bounds of the decimals of R_rc
    R_hi: np.ndarray


def camera_model_errors(camera: Camera) -> CameraModelErrors:
    """Bounds of the camera model's reading errors (cached per camera)."""
    return _camera_model_errors_cached(
        tuple(float(x) for x in (camera.fx, camera.fy, camera.cx, camera.cy)),
        tuple(camera.distortion.tolist()),
        tuple(camera.R_rc.ravel().tolist()),
        tuple(camera.t_rc.tolist()),
    )


def _gap(x: float) -> Fraction:
    """Distance from ``x`` to its farther neighbouring double (bounds a decimal's reading error)."""
    f = Fraction(x)
    return max(Fraction(float(decimal_up(x))) - f, f - Fraction(float(decimal_down(x))))


@functools.lru_cache(maxsize=64)
@round_to_nearest
def _camera_model_errors_cached(
    intr: tuple[float, ...],
    dist: tuple[float, ...],
    rot: tuple[float, ...],
    trans: tuple[float, ...],
) -> CameraModelErrors:
    """Exact (rational) bounds of the camera's reading errors, rounded outward once.

    * Distortion: a point of the domain (``r <= r_max``) moves, when the
      coefficients change by at most their gaps ``g``, by at most
      ``g_k1 r³ + g_k2 r⁵ + g_k3 r⁷ + 3 (g_p1 + g_p2) r²`` in each distorted
      normalized coordinate (the partial derivatives ``a r²``, ``a r⁴``,
      ``a r⁶``, ``2ab``, ``r² + 2a²`` and those of ``b``, bounded on the
      disk); zero coefficients are exact (:func:`_coefficient_range`).
    * Rotation: the contractor uses ``M = R^T`` for ``R_dec^{-1}``, where
      ``R_dec`` is any matrix of decimals that read as ``R`` (orthonormal or
      not). ``M h = (R^T R_dec) p_c`` for the true camera-frame point
      ``p_c``; ``|(R^T R_dec - I)_ij| <= |(R^T R - I)_ij| + sum_k |R_ki| g_kj``
      and the Frobenius norm of these bounds bounds the spectral norm.
    * Translation: an error ``e`` of ``t_rc`` is the same as moving the
      landmark by ``R_wr e`` (``||R_wr e|| = ||e||``), so the landmark boxes
      are widened by ``||g_t||_2``.
    """
    intr_lo = np.array([decimal_down(x) for x in intr])
    intr_hi = np.array([decimal_up(x) for x in intr])
    r_max = monotone_radius(np.array(dist))
    r = Fraction(r_max)
    g = [_gap(k) if k != 0.0 else Fraction(0) for k in dist]
    dist_err = g[0] * r**3 + g[1] * r**5 + g[4] * r**7 + 3 * (g[2] + g[3]) * r**2
    R = [[Fraction(rot[3 * i + j]) for j in range(3)] for i in range(3)]
    G = [[_gap(rot[3 * i + j]) for j in range(3)] for i in range(3)]
    rot_sq = Fraction(0)
    for i in range(3):
        for j in range(3):
            rtr = sum(R[k][i] * R[k][j] for k in range(3)) - (1 if i == j else 0)
            b = abs(rtr) + sum(abs(R[k][i]) * G[k][j] for k in range(3))
            rot_sq += b * b
    trans_sq = sum(_gap(t) ** 2 for t in trans)
    R_lo = np.array([decimal_down(x) for x in rot]).reshape(3, 3)
    R_hi = np.array([decimal_up(x) for x in rot]).reshape(3, 3)
    for arr in (intr_lo, intr_hi, R_lo, R_hi):
        arr.flags.writeable = False
    return CameraModelErrors(
        intr_lo,
        intr_hi,
        r_max,
        _float_up(dist_err),
        _sqrt_bound(rot_sq, up=True),
        _sqrt_bound(trans_sq, up=True),
        R_lo,
        R_hi,
    )


# ---------------------------------------------------------------------------
# HC4 forward-backward contractor of one detection (pinhole side)
# ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _lin_row_backward(T, s, h, M, row):
    """Backward step of ``T[row] = sum_j M[row, j] h_j`` (``s[row, j] = M[row, j] h_j`` known).

    Whole arrays and a row index, not row views: no array is created per call.
    """
    for j in range(3):
        if M[row, j] == 0.0:
            continue
        rl, rh = T[row, 0], T[row, 1]
        for k in range(3):
            if k != j:
                rl, rh = sub(rl, rh, s[row, k, 0], s[row, k, 1])
        sl, sh = intersect(s[row, j, 0], s[row, j, 1], rl, rh)
        if is_empty(sl, sh):
            return False
        s[row, j, 0], s[row, j, 1] = sl, sh
        c = M[row, j]
        ql, qh = div(sl, sh, c, c)
        hl, hh = intersect(h[j, 0], h[j, 1], ql, qh)
        if is_empty(hl, hh):
            return False
        h[j, 0], h[j, 1] = hl, hh
    return True


@njit(cache=True, error_model="numpy")
def _mul_rev_in(bl, bh, cl, ch, xl, xh):
    """:func:`~ivpose.interval.core.mul_rev`, with its common case short.

    When ``[b]`` excludes zero (cos and sin of the angles, usually) ``mul_rev`` is
    ``[x] ∩ [c] / [b]``: its two-piece quotient has an empty second piece.
    """
    if (bl > 0.0 or bh < 0.0) and bl <= bh and cl <= ch and xl <= xh:
        ql, qh = div_nonzero(cl, ch, bl, bh)
        return intersect(xl, xh, ql, qh)
    return mul_rev(bl, bh, cl, ch, xl, xh)


@njit(cache=True, error_model="numpy")
def _narrows(xl, xh, yl, yh):
    """Whether ``[x] ∩ [y]`` may differ from ``[x]`` (True unless ``[y] ⊇ [x]``; True on NaN).

    HC4's backward pass skips a reverse step whose result node was not
    narrowed: a node ``[m]`` computed forward as ``[b] · [x]`` (outward
    rounded, so ``[m] ⊇ {b x}``) gives ``mul_rev(b', m, x') = x'`` for every
    ``[b'] ⊆ [b]``, ``[x'] ⊆ [x]`` (each ``x ∈ [x']`` has ``b x ∈ [m]``), and
    :func:`~ivpose.interval.core.mul_rev` returns a subset of ``[x']``; the
    same holds for a linear row ``T = Σ M_j h_j``. Skipping it gives the
    same bounds.
    """
    return not (yl <= xl and yh >= xh)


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
    return _hc4_row(
        lo, hi, np.ascontiguousarray(P).reshape((1, 3, 2)),
        np.ascontiguousarray(ab).reshape((1, 4)), 0, M, t_rc, contract_attitude, scratch,
    )  # fmt: skip


@njit(cache=True, error_model="numpy")
def _hc4_row(lo, hi, P, AB, d, M, t_rc, contract_attitude, scratch):
    """:func:`hc4_detection` of detection ``d`` of ``P`` (k, 3, 2), ``AB`` (k, 4).

    The frame contractor's call: indexing the frame's arrays here, not slicing
    them per detection, creates no array view per call.
    """
    xl, xh, yl, yh, zl, zh = lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]
    rl_, rh_, pl_, ph_, wl_, wh_ = lo[3], hi[3], lo[4], hi[4], lo[5], hi[5]
    # ---- forward
    d1l, d1h = sub(P[d, 0, 0], P[d, 0, 1], xl, xh)
    d2l, d2h = sub(P[d, 1, 0], P[d, 1, 1], yl, yh)
    d3l, d3h = sub(P[d, 2, 0], P[d, 2, 1], zl, zh)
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
    Al, Ah = intersect(Al, Ah, AB[d, 0], AB[d, 1])
    if is_empty(Al, Ah):
        return False
    Bl, Bh = div(T[1, 0], T[1, 1], Zl, Zh)
    Bl, Bh = intersect(Bl, Bh, AB[d, 2], AB[d, 3])
    if is_empty(Bl, Bh):
        return False
    # ---- backward through the projection
    ql, qh = mul(Al, Ah, Zl, Zh)
    nT0 = _narrows(T[0, 0], T[0, 1], ql, qh)
    T[0, 0], T[0, 1] = intersect(T[0, 0], T[0, 1], ql, qh)
    ql, qh = mul(Bl, Bh, Zl, Zh)
    nT1 = _narrows(T[1, 0], T[1, 1], ql, qh)
    T[1, 0], T[1, 1] = intersect(T[1, 0], T[1, 1], ql, qh)
    Zl, Zh = _mul_rev_in(Al, Ah, T[0, 0], T[0, 1], Zl, Zh)
    Zl, Zh = _mul_rev_in(Bl, Bh, T[1, 0], T[1, 1], Zl, Zh)
    if is_empty(T[0, 0], T[0, 1]) or is_empty(T[1, 0], T[1, 1]) or is_empty(Zl, Zh):
        return False
    nT2 = _narrows(T[2, 0], T[2, 1], Zl, Zh)
    T[2, 0], T[2, 1] = Zl, Zh
    # ---- backward through p_c = M h (a row whose T was not narrowed cannot narrow h)
    if nT0 and not _lin_row_backward(T, s, h, M, 0):
        return False
    if nT1 and not _lin_row_backward(T, s, h, M, 1):
        return False
    if nT2 and not _lin_row_backward(T, s, h, M, 2):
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
    n12 = _narrows(m12l, m12h, tmpl, tmph)
    m12l, m12h = intersect(m12l, m12h, tmpl, tmph)
    tmpl, tmph = sub(m12l, m12h, g3l, g3h)
    n11 = _narrows(m11l, m11h, tmpl, tmph)
    m11l, m11h = intersect(m11l, m11h, tmpl, tmph)
    tmpl, tmph = sub(g2l, g2h, m10l, m10h)
    n9 = _narrows(m9l, m9h, tmpl, tmph)
    m9l, m9h = intersect(m9l, m9h, tmpl, tmph)
    tmpl, tmph = sub(g2l, g2h, m9l, m9h)
    n10 = _narrows(m10l, m10h, tmpl, tmph)
    m10l, m10h = intersect(m10l, m10h, tmpl, tmph)
    if n12:
        f3l, f3h = _mul_rev_in(crl, crh, m12l, m12h, f3l, f3h)
    if n10:
        f3l, f3h = _mul_rev_in(srl, srh, m10l, m10h, f3l, f3h)
    if n11:
        e2l, e2h = _mul_rev_in(srl, srh, m11l, m11h, e2l, e2h)
    if n9:
        e2l, e2h = _mul_rev_in(crl, crh, m9l, m9h, e2l, e2h)
    if is_empty(f3l, f3h) or is_empty(e2l, e2h) or is_empty(m11l, m11h) or is_empty(m9l, m9h):
        return False
    if contract_attitude:
        if n12:
            crl, crh = _mul_rev_in(f3l, f3h, m12l, m12h, crl, crh)
        if n9:
            crl, crh = _mul_rev_in(e2l, e2h, m9l, m9h, crl, crh)
        if n10:
            srl, srh = _mul_rev_in(f3l, f3h, m10l, m10h, srl, srh)
        if n11:
            srl, srh = _mul_rev_in(e2l, e2h, m11l, m11h, srl, srh)
        rl_, rh_ = cos_rev(crl, crh, rl_, rh_)
        rl_, rh_ = sin_rev(srl, srh, rl_, rh_)
        if is_empty(rl_, rh_):
            return False
    # ---- backward through Ry(pitch)^T
    tmpl, tmph = sub(f3l, f3h, m8l, m8h)
    n7 = _narrows(m7l, m7h, tmpl, tmph)
    m7l, m7h = intersect(m7l, m7h, tmpl, tmph)
    tmpl, tmph = sub(f3l, f3h, m7l, m7h)
    n8 = _narrows(m8l, m8h, tmpl, tmph)
    m8l, m8h = intersect(m8l, m8h, tmpl, tmph)
    tmpl, tmph = add(f1l, f1h, m6l, m6h)
    n5 = _narrows(m5l, m5h, tmpl, tmph)
    m5l, m5h = intersect(m5l, m5h, tmpl, tmph)
    tmpl, tmph = sub(m5l, m5h, f1l, f1h)
    n6 = _narrows(m6l, m6h, tmpl, tmph)
    m6l, m6h = intersect(m6l, m6h, tmpl, tmph)
    if is_empty(m7l, m7h) or is_empty(m8l, m8h) or is_empty(m5l, m5h) or is_empty(m6l, m6h):
        return False
    if n8:
        d3l, d3h = _mul_rev_in(ctl, cth, m8l, m8h, d3l, d3h)
    if n6:
        d3l, d3h = _mul_rev_in(stl, sth, m6l, m6h, d3l, d3h)
    if n7:
        e1l, e1h = _mul_rev_in(stl, sth, m7l, m7h, e1l, e1h)
    if n5:
        e1l, e1h = _mul_rev_in(ctl, cth, m5l, m5h, e1l, e1h)
    if is_empty(d3l, d3h) or is_empty(e1l, e1h):
        return False
    if contract_attitude:
        if n8:
            ctl, cth = _mul_rev_in(d3l, d3h, m8l, m8h, ctl, cth)
        if n5:
            ctl, cth = _mul_rev_in(e1l, e1h, m5l, m5h, ctl, cth)
        if n6:
            stl, sth = _mul_rev_in(d3l, d3h, m6l, m6h, stl, sth)
        if n7:
            stl, sth = _mul_rev_in(e1l, e1h, m7l, m7h, stl, sth)
        pl_, ph_ = cos_rev(ctl, cth, pl_, ph_)
        pl_, ph_ = sin_rev(stl, sth, pl_, ph_)
        if is_empty(pl_, ph_):
            return False
    # ---- backward through Rz(yaw)^T
    tmpl, tmph = add(e2l, e2h, m3l, m3h)
    n4 = _narrows(m4l, m4h, tmpl, tmph)
    m4l, m4h = intersect(m4l, m4h, tmpl, tmph)
    tmpl, tmph = sub(m4l, m4h, e2l, e2h)
    n3 = _narrows(m3l, m3h, tmpl, tmph)
    m3l, m3h = intersect(m3l, m3h, tmpl, tmph)
    tmpl, tmph = sub(e1l, e1h, m2l, m2h)
    n1 = _narrows(m1l, m1h, tmpl, tmph)
    m1l, m1h = intersect(m1l, m1h, tmpl, tmph)
    tmpl, tmph = sub(e1l, e1h, m1l, m1h)
    n2 = _narrows(m2l, m2h, tmpl, tmph)
    m2l, m2h = intersect(m2l, m2h, tmpl, tmph)
    if is_empty(m4l, m4h) or is_empty(m3l, m3h) or is_empty(m1l, m1h) or is_empty(m2l, m2h):
        return False
    if n4:
        d2l, d2h = _mul_rev_in(csl, csh, m4l, m4h, d2l, d2h)
    if n2:
        d2l, d2h = _mul_rev_in(snl, snh, m2l, m2h, d2l, d2h)
    if n3:
        d1l, d1h = _mul_rev_in(snl, snh, m3l, m3h, d1l, d1h)
    if n1:
        d1l, d1h = _mul_rev_in(csl, csh, m1l, m1h, d1l, d1h)
    if is_empty(d1l, d1h) or is_empty(d2l, d2h):
        return False
    if n4:
        csl, csh = _mul_rev_in(d2l, d2h, m4l, m4h, csl, csh)
    if n1:
        csl, csh = _mul_rev_in(d1l, d1h, m1l, m1h, csl, csh)
    if n3:
        snl, snh = _mul_rev_in(d1l, d1h, m3l, m3h, snl, snh)
    if n2:
        snl, snh = _mul_rev_in(d2l, d2h, m2l, m2h, snl, snh)
    # projecting cos/sin back onto yaw is the costliest step; when the backward
    # pass did not narrow them it cannot narrow yaw either, so skip it
    if csl != trig[4, 0] or csh != trig[4, 1]:
        wl_, wh_ = cos_rev(csl, csh, wl_, wh_)
    if snl != trig[5, 0] or snh != trig[5, 1]:
        wl_, wh_ = sin_rev(snl, snh, wl_, wh_)
    if is_empty(wl_, wh_):
        return False
    # ---- backward through d = P - t
    tmpl, tmph = sub(P[d, 0, 0], P[d, 0, 1], d1l, d1h)
    xl, xh = intersect(xl, xh, tmpl, tmph)
    tmpl, tmph = sub(P[d, 1, 0], P[d, 1, 1], d2l, d2h)
    yl, yh = intersect(yl, yh, tmpl, tmph)
    tmpl, tmph = sub(P[d, 2, 0], P[d, 2, 1], d3l, d3h)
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
# Centred (mean-value) form of one detection: linear in t, first order in the angles
# ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _rotate_axis(axis, deriv, cl, ch, sl, sh, v, out):
    """``out = A v`` for intervals: ``A`` the rotation about ``axis`` or its derivative.

    ``[cl, ch]``, ``[sl, sh]`` enclose the cosine and sine of the angle;
    ``v, out`` (3, 2) interval vectors (``out`` must not alias ``v``). With
    ``(i, j)`` the other two axes in cyclic order, the rotation maps
    ``v_i -> c v_i - s v_j``, ``v_j -> s v_i + c v_j`` and keeps ``v_axis``;
    its derivative maps ``v_i -> -s v_i - c v_j``, ``v_j -> c v_i - s v_j``
    and ``v_axis -> 0``.
    """
    i = (axis + 1) % 3
    j = (axis + 2) % 3
    cil, cih = mul(cl, ch, v[i, 0], v[i, 1])
    cjl, cjh = mul(cl, ch, v[j, 0], v[j, 1])
    sil, sih = mul(sl, sh, v[i, 0], v[i, 1])
    sjl, sjh = mul(sl, sh, v[j, 0], v[j, 1])
    if deriv:
        out[axis, 0], out[axis, 1] = 0.0, 0.0
        tl, th = add(sil, sih, cjl, cjh)
        out[i, 0], out[i, 1] = neg(tl, th)
        out[j, 0], out[j, 1] = sub(cil, cih, sjl, sjh)
    else:
        out[axis, 0], out[axis, 1] = v[axis, 0], v[axis, 1]
        out[i, 0], out[i, 1] = sub(cil, cih, sjl, sjh)
        out[j, 0], out[j, 1] = add(sil, sih, cjl, cjh)


@njit(cache=True, error_model="numpy")
def new_centred_scratch():
    """Work arrays of :func:`centred_setup` and :func:`centred_detection`.

    ``om`` (3,): expansion angles; ``dl`` (3, 2): ``angle - om`` over the box;
    ``U`` (3, 3, 2): ``R(om) m_j`` for the rows ``m_j`` of ``M``; ``dU``
    (3, 3, 3, 2): ``∂R/∂angle_i m_j`` over the box; ``C`` (3, 2):
    ``m_j · t_rc``; ``trig`` (12, 2): cos, sin of the angles at ``om``
    (rows 0-5) and over the box (rows 6-11); ``tmp`` (3, 3, 2) work space;
    ``g`` (3, 3, 2): ``dU_ij · (P - t)`` of the current detection; ``work``
    (5, 6): the terms of one side.
    """
    om = np.empty(3)
    dl = np.empty((3, 2))
    U = np.empty((3, 3, 2))
    dU = np.empty((3, 3, 3, 2))
    C = np.empty((3, 2))
    trig = np.empty((12, 2))
    tmp = np.empty((3, 3, 2))
    g = np.empty((3, 3, 2))
    work = np.empty((5, 6))
    return om, dl, U, dU, C, trig, tmp, g, work


@njit(cache=True, error_model="numpy")
def centred_setup(lo, hi, M, t_rc, cs):
    """Prepare the centred form over the box ``lo, hi`` (6,); False if it cannot be used.

    The angles are expanded around the box's midpoint ``om``: ``U_j = R(om)
    m_j`` (interval trigonometry of the point angles) and ``dU_ij =
    ∂R/∂angle_i m_j`` over the whole angle box, with ``R = Rz(yaw) Ry(pitch)
    Rx(roll)`` and ``m_j`` the rows of ``M``. Needs a finite box.
    """
    om, dl, U, dU, C, trig, tmp, _, _ = cs
    for k in range(6):
        if not (math.isfinite(lo[k]) and math.isfinite(hi[k])):
            return False
    for a in range(3):
        al, ah = lo[3 + a], hi[3 + a]
        m = min(max(0.5 * (al + ah), al), ah)
        om[a] = m
        dl[a, 0], dl[a, 1] = sub(al, ah, m, m)
        trig[2 * a, 0], trig[2 * a, 1] = cos(m, m)
        trig[2 * a + 1, 0], trig[2 * a + 1, 1] = sin(m, m)
        trig[6 + 2 * a, 0], trig[6 + 2 * a, 1] = cos(al, ah)
        trig[7 + 2 * a, 0], trig[7 + 2 * a, 1] = sin(al, ah)
    v, w1, w2 = tmp[0], tmp[1], tmp[2]
    for j in range(3):
        tl, th = 0.0, 0.0
        for c in range(3):
            v[c, 0], v[c, 1] = M[j, c], M[j, c]
            pl, ph = scale(t_rc[c], M[j, c], M[j, c])
            tl, th = add(tl, th, pl, ph)
        C[j, 0], C[j, 1] = tl, th
        # angle a rotates about axis a (roll: x, pitch: y, yaw: z); R = Rz Ry Rx
        _rotate_axis(0, False, trig[0, 0], trig[0, 1], trig[1, 0], trig[1, 1], v, w1)
        _rotate_axis(1, False, trig[2, 0], trig[2, 1], trig[3, 0], trig[3, 1], w1, w2)
        _rotate_axis(2, False, trig[4, 0], trig[4, 1], trig[5, 0], trig[5, 1], w2, U[j])
        for i in range(3):  # ∂R/∂angle_i: differentiate the i-th factor, over the box
            _rotate_axis(0, i == 0, trig[6, 0], trig[6, 1], trig[7, 0], trig[7, 1], v, w1)
            _rotate_axis(1, i == 1, trig[8, 0], trig[8, 1], trig[9, 0], trig[9, 1], w1, w2)
            _rotate_axis(
                2, i == 2, trig[10, 0], trig[10, 1], trig[11, 0], trig[11, 1], w2, dU[i, j]
            )
    return True


@njit(cache=True, error_model="numpy")
def centred_side(lo, hi, P, v0, v1, v2, cs):
    """Contract ``lo, hi`` (6,) by ``v · p_c >= 0`` in its centred form; False if empty.

    ``p_c = M (R^T (P - t) - t_rc)`` and ``v = (v0, v1, v2)`` exact:
    ``v · p_c = F(t, angles) = u(angles) · (P - t) - v · C`` with ``u =
    Σ_j v_j R m_j``. By the mean-value theorem in the angles (``F`` is linear
    in ``t``), for every point of the box ``F ∈ Σ_k u_k(om) (P_k - t_k) -
    v · C + Σ_i G_i (angle_i - om_i)``, ``G_i = Σ_j v_j dU_ij · (P - t)``
    enclosing ``∂F/∂angle_i`` over the box (``cs[7]``, from
    :func:`centred_detection`). HC4 on that sum: each term is at least
    minus the upper bound of the others. Contracts x, y, z and the angles.
    """
    om, dl, U, _, C, _, _, g, work = cs
    # terms 0-2: u_k (P_k - t_k); 3-5: G_i (angle_i - om_i)
    tl, th, ul, uh, vv = work[0], work[1], work[2], work[3], work[4]
    vv[0], vv[1], vv[2] = v0, v1, v2
    ul[:] = 0.0
    uh[:] = 0.0
    cl, ch = 0.0, 0.0
    for j in range(3):
        vj = vv[j]
        if vj == 0.0:
            continue
        pl, ph = scale(-vj, C[j, 0], C[j, 1])
        cl, ch = add(cl, ch, pl, ph)
        for k in range(3):
            pl, ph = scale(vj, U[j, k, 0], U[j, k, 1])
            ul[k], uh[k] = add(ul[k], uh[k], pl, ph)
            pl, ph = scale(vj, g[k, j, 0], g[k, j, 1])
            ul[3 + k], uh[3 + k] = add(ul[3 + k], uh[3 + k], pl, ph)
    total = ch
    for k in range(6):
        if k < 3:
            xl, xh = sub(P[k, 0], P[k, 1], lo[k], hi[k])
        else:
            xl, xh = dl[k - 3, 0], dl[k - 3, 1]
        tl[k], th[k] = mul(ul[k], uh[k], xl, xh)
        total = add_up(total, th[k])
    if total < 0.0:
        return False
    if not math.isfinite(total):
        return True
    for k in range(6):
        low = sub_down(th[k], total)  # -(upper bound of the other terms)
        if not low > tl[k]:
            continue
        if k < 3:
            xl, xh = sub(P[k, 0], P[k, 1], lo[k], hi[k])
            xl, xh = mul_rev(ul[k], uh[k], low, th[k], xl, xh)
            if is_empty(xl, xh):
                return False
            nl, nh = sub(P[k, 0], P[k, 1], xl, xh)
            nl, nh = intersect(lo[k], hi[k], nl, nh)
        else:
            a = k - 3
            xl, xh = mul_rev(ul[k], uh[k], low, th[k], dl[a, 0], dl[a, 1])
            if is_empty(xl, xh):
                return False
            dl[a, 0], dl[a, 1] = xl, xh
            nl, nh = add(om[a], om[a], xl, xh)
            nl, nh = intersect(lo[k], hi[k], nl, nh)
        if is_empty(nl, nh):
            return False
        lo[k], hi[k] = nl, nh
    return True


@njit(cache=True, error_model="numpy")
def centred_gradients(lo, hi, P, cs):
    """Refresh ``angle - om`` and ``g_ij = dU_ij · (P - t)`` for the box and the landmark ``P``.

    ``g_ij`` encloses ``∂(m_j · R^T (P - t))/∂angle_i`` over the box (with
    the ``dU`` of :func:`centred_setup`, which must have been called on a box
    containing this one: its enclosures stay valid on sub-boxes).
    """
    om, dl, _, dU, _, _, _, g, _ = cs
    for a in range(3):
        dl[a, 0], dl[a, 1] = sub(lo[3 + a], hi[3 + a], om[a], om[a])
    d0l, d0h = sub(P[0, 0], P[0, 1], lo[0], hi[0])
    d1l, d1h = sub(P[1, 0], P[1, 1], lo[1], hi[1])
    d2l, d2h = sub(P[2, 0], P[2, 1], lo[2], hi[2])
    for i in range(3):
        for j in range(3):
            e = dU[i, j]
            sl, sh = mul(e[0, 0], e[0, 1], d0l, d0h)
            pl, ph = mul(e[1, 0], e[1, 1], d1l, d1h)
            sl, sh = add(sl, sh, pl, ph)
            pl, ph = mul(e[2, 0], e[2, 1], d2l, d2h)
            g[i, j, 0], g[i, j, 1] = add(sl, sh, pl, ph)


@njit(cache=True, error_model="numpy")
def centred_detection(lo, hi, P, ab, cs):
    """Contract ``lo, hi`` (6,) by one detection's image box in centred form; False if empty.

    The four sides ``X - a_lo Z >= 0``, ``a_hi Z - X >= 0``, ``Y - b_lo Z >=
    0``, ``b_hi Z - Y >= 0`` of ``X/Z ∈ [a]``, ``Y/Z ∈ [b]`` (``Z > 0``), each
    by :func:`centred_side`. :func:`centred_setup` must have been called on
    a box containing this one.
    """
    centred_gradients(lo, hi, P, cs)
    if math.isfinite(ab[0]) and not centred_side(lo, hi, P, 1.0, 0.0, -ab[0], cs):
        return False
    if math.isfinite(ab[1]) and not centred_side(lo, hi, P, -1.0, 0.0, ab[1], cs):
        return False
    if math.isfinite(ab[2]) and not centred_side(lo, hi, P, 0.0, 1.0, -ab[2], cs):
        return False
    if math.isfinite(ab[3]) and not centred_side(lo, hi, P, 0.0, -1.0, ab[3], cs):
        return False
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
    lo, hi, P, AB, RAY, M, t_rc, rel_tol, max_sweeps, use_bearing, contract_attitude,
    centred=0,
):  # fmt: skip
    """Contract every row of ``lo, hi`` (n, 6) by all detections, to a fixpoint.

    Returns a boolean mask of non-empty rows; each row as
    :func:`contract_frame_box`, with one set of work arrays for the batch.
    """
    n = lo.shape[0]
    keep = np.ones(n, dtype=np.bool_)
    work = new_frame_work()
    for i in range(n):
        keep[i] = contract_frame_box(
            lo[i], hi[i], P, AB, RAY, M, t_rc, rel_tol, max_sweeps, use_bearing,
            contract_attitude, centred, work,
        )  # fmt: skip
    return keep


@njit(cache=True, error_model="numpy")
def new_frame_work():
    """Work arrays of :func:`contract_frame_box`: HC4 and centred scratch, the box before a sweep.

    The trigonometric cache of the HC4 scratch (:func:`update_trig`) is keyed
    by the exact angle bounds, so one set serves any number of boxes and
    frames: a caller that contracts many boxes (the hull paver) allocates it
    once.
    """
    return new_scratch(), new_centred_scratch(), np.empty((2, 6))


@njit(cache=True, error_model="numpy")
def contract_frame_box(
    bl, bh, P, AB, RAY, M, t_rc, rel_tol, max_sweeps, use_bearing, contract_attitude, centred,
    work,
):  # fmt: skip
    """Contract one box ``bl, bh`` (6,) in place by all detections, to a fixpoint; False if empty.

    A sweep applies, for each detection, the bearing contractor then HC4;
    ``centred`` 1 adds, and 2 puts in HC4's place, the centred form of every
    detection (:func:`centred_detection`) on bounded boxes whose angles are
    narrower than :data:`CENTRED_MAX_ANGLE` (0: HC4 alone). Sweeps repeat
    until no coordinate of the box shrinks by more than ``rel_tol``
    (relative) or ``max_sweeps`` is reached. ``work``: from
    :func:`new_frame_work`.
    """
    k = P.shape[0]
    scratch, cs, old = work
    old_lo = old[0]
    old_hi = old[1]
    alive = True
    use_c = False
    for sweep in range(max_sweeps):
        old_lo[:] = bl
        old_hi[:] = bh
        # the line-of-sight contractor matters while x, y are wide (over a
        # metre) or unbounded; on smaller boxes HC4 alone contracts as much
        # (measured on 43 paper-like frames: same hulls to 0.1 mm, a third
        # less time from predicted priors)
        wide = bh[0] - bl[0] > 1.0 or bh[1] - bl[1] > 1.0
        bearing = use_bearing and ((sweep == 0 and wide) or math.isinf(bh[0] - bl[0]))
        # the centred form is set up once per box: its derivative enclosures
        # stay valid on the sub-boxes that the sweeps contract it to
        if centred > 0 and not use_c and _centred_applies(bl, bh):
            use_c = centred_setup(bl, bh, M, t_rc, cs)
        for j in range(k):
            if bearing and not bearing_detection(bl, bh, P[j], RAY[j], t_rc, scratch):
                alive = False
                break
            if use_c and centred == 2:
                if not centred_detection(bl, bh, P[j], AB[j], cs):
                    alive = False
                    break
                continue
            if not _hc4_row(bl, bh, P, AB, j, M, t_rc, contract_attitude, scratch):
                alive = False
                break
        if alive and use_c and centred == 1:
            for j in range(k):
                if not centred_detection(bl, bh, P[j], AB[j], cs):
                    alive = False
                    break
        if not alive or not _shrank(old_lo, old_hi, bl, bh, rel_tol):
            break
    return alive


@njit(cache=True, error_model="numpy")
def _centred_applies(lo, hi):
    """Whether the centred form is worth its cost on this box (bounded, narrow angles)."""
    for a in range(3, 6):
        if not hi[a] - lo[a] <= CENTRED_MAX_ANGLE:
            return False
    return hi[0] - lo[0] <= CENTRED_MAX_XY and hi[1] - lo[1] <= CENTRED_MAX_XY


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
def _rays(R_lo, R_hi, AB):
    """Interval rays ``[R_rc] (a, b, 1)`` (k, 3, 2) in the robot frame.

    ``[R_lo, R_hi]``: the entries of ``R_rc`` as intervals (the decimals they
    were read from); the ray of ``p_r - t_rc = R_rc p_c`` needs ``R_rc`` itself,
    not its inverse.
    """
    k = AB.shape[0]
    out = np.empty((k, 3, 2))
    for d in range(k):
        for i in range(3):
            tmpl, tmph = mul(R_lo[i, 0], R_hi[i, 0], AB[d, 0], AB[d, 1])
            tmp2l, tmp2h = mul(R_lo[i, 1], R_hi[i, 1], AB[d, 2], AB[d, 3])
            tl, th = add(tmpl, tmph, tmp2l, tmp2h)
            out[d, i, 0], out[d, i, 1] = add(tl, th, R_lo[i, 2], R_hi[i, 2])
    return out


@njit(cache=True, error_model="numpy")
def rotation_margins(al, ah, bl, bh, delta):
    """Margins ``(wa, wb)`` on normalized coordinates for a perturbed camera-frame point.

    If ``q = (I + E) p`` with ``||E||_2 <= delta``, ``p = Z (a, b, 1)``,
    ``Z > 0`` and ``(a, b)`` in ``[al, ah] × [bl, bh]``: ``q = Z ((a, b, 1)
    + w)`` with ``|w_i| <= eta = delta sqrt(1 + a² + b²)``, so ``q`` has a
    positive depth and normalized coordinates within ``wa = eta (1 + |a|) /
    (1 - eta)`` of ``a`` (``wb`` likewise). ``inf`` when ``eta >= 1``.
    """
    am = max(abs(al), abs(ah))
    bm = max(abs(bl), abs(bh))
    s = sqrt_up(add_up(add_up(1.0, mul_up(am, am)), mul_up(bm, bm)))
    eta = mul_up(delta, s)
    den = sub_down(1.0, eta)
    if not den > 0.0:
        return INF, INF
    return div_up(mul_up(eta, add_up(1.0, am)), den), div_up(mul_up(eta, add_up(1.0, bm)), den)


@njit(cache=True, error_model="numpy")
def _rotation_widened(AB, delta):
    """The enclosures ``AB`` (k, 4) widened for the contractor's ``M = R_rc^T``.

    ``M h = (R_rc^T R_dec) p_c`` for the true camera-frame point ``p_c``, and
    ``||R_rc^T R_dec - I||_2 <= delta`` (:func:`camera_model_errors`): the
    normalized coordinates of ``M h`` are within :func:`rotation_margins`
    of those of ``p_c``. Empty enclosures stay empty.
    """
    out = AB.copy()
    for d in range(AB.shape[0]):
        if AB[d, 0] > AB[d, 1] or AB[d, 2] > AB[d, 3]:
            continue
        wa, wb = rotation_margins(AB[d, 0], AB[d, 1], AB[d, 2], AB[d, 3], delta)
        out[d, 0], out[d, 1] = sub_down(AB[d, 0], wa), add_up(AB[d, 1], wa)
        out[d, 2], out[d, 3] = sub_down(AB[d, 2], wb), add_up(AB[d, 3], wb)
    return out


@round_to_nearest
def landmark_boxes(camera: Camera, landmarks_w: np.ndarray, landmark_bound: float) -> np.ndarray:
    """World boxes ``(k, 3, 2)`` of the landmarks: ``decimal_box(p, bound)`` widened for ``t_rc``.

    Each coordinate box contains ``P ± B`` for the decimals ``P``, ``B`` read
    as the coordinate and the bound, widened by the bound of the reading
    error of the camera translation (:func:`camera_model_errors`).
    """
    pts = np.ascontiguousarray(np.asarray(landmarks_w, float).reshape(-1, 3))
    return _landmark_boxes(pts, float(landmark_bound), camera_model_errors(camera).translation)


@njit(cache=True, error_model="numpy")
def _landmark_boxes(pts, bound, t):
    """``decimal_box(p, bound)`` of each coordinate of ``pts`` (k, 3), widened by ``t``
    outward: the boxes (k, 3, 2) of :func:`landmark_boxes`."""
    P = np.empty((pts.shape[0], 3, 2))
    for i in range(pts.shape[0]):
        for c in range(3):
            lo, hi = decimal_box(pts[i, c], bound)
            P[i, c, 0] = sub_down(lo, t)
            P[i, c, 1] = add_up(hi, t)
    return P


@dataclass
class FrameData:
    """Constant data of one frame's observation constraints (arrays for Numba)."""

    P: np.ndarray  # (k, 3, 2) landmark world boxes
    AB: np.ndarray  # (k, 4) undistorted normalized enclosures, widened for M
    RAY: np.ndarray  # (k, 3, 2) line-of-sight enclosures R_rc (a, b, 1), robot frame
    M: np.ndarray  # R_rc^T
    t_rc: np.ndarray

    @classmethod
    @round_to_nearest
    def build(
        cls,
        camera: Camera,
        landmarks_w: np.ndarray,
        uv: np.ndarray,
        pixel_bound: float,
        landmark_bound: float,
    ) -> FrameData:
        """The frame's constraint data, sound for the decimals the inputs were read from.

        ``P`` from :func:`landmark_boxes`; ``AB`` from
        :func:`undistort_pixel_box`, widened because the contractor inverts
        ``R_rc`` by its transpose (:func:`_rotation_widened`); ``RAY`` from
        the interval entries of ``R_rc``.
        """
        model = camera_model_errors(camera)
        pts = np.ascontiguousarray(np.asarray(landmarks_w, float).reshape(-1, 3))
        P = _landmark_boxes(pts, float(landmark_bound), model.translation)
        if pts.shape[0]:
            AB = _undistorted_pixel_boxes(camera, model, uv, pixel_bound, UNDISTORT_TOL)
        else:
            AB = np.empty((0, 4))
        RAY = _rays(model.R_lo, model.R_hi, AB)
        AB = _rotation_widened(AB, model.rotation)
        M = np.ascontiguousarray(camera.R_rc.T)
        return cls(P, AB, RAY, M, camera.t_rc.copy())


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

    @round_to_nearest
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
