"""White-square detector and guaranteed landmark association.

Detector (:func:`detect_squares`)
--------------------------------
The landmarks are the centres of white squares on darker cube faces. For a
grey image:

1. a global threshold halfway between the median grey level and the
   99.9th percentile (at least 30 levels above the median), robust to the
   exposure changes because both move with the gain;
2. external contours of the bright regions, simplified by
   ``cv2.approxPolyDP`` (tolerance 4 % of the perimeter, which absorbs the
   curvature of edges under lens distortion); kept if convex with four
   vertices, large enough, not touching the image border, filling their
   quadrilateral, with a side ratio of at least ``min_aspect`` (rejects the
   slivers of a square cut by a stand in front of it) and at least
   ``min_contrast`` times brighter than the ring around them (rejects grey
   posters and floor tiles);
3. corners refined by ``cv2.cornerSubPix``;
4. the centre is the intersection of the diagonals. Under a pinhole camera
   that intersection is the exact image of the square's centre (a
   projective map preserves incidence; the centroid of the projected
   quadrilateral is not the projected centre). With lens distortion the
   corners are undistorted first (Newton's method on the spec's model: this
   is measurement, not part of the guarantee), the diagonals intersected in
   normalized coordinates and the intersection distorted back to pixels.

The error of the detector against the true projection is measured by
``ivpose track`` (with ground truth) and by ``tests/test_vision.py``.

Association (:func:`associate`)
-------------------------------
All squares look alike; which landmark is which comes from the estimator's
domain, with a guarantee:

* **Projection boxes.** For each landmark, the interval extension of the
  projection (pose box x landmark box, outward rounded with
  :mod:`ivpose.interval.core`, including the distortion polynomial) gives a
  pixel box that surely contains its true projection; enlarged by the pixel
  bound it surely contains its detection. Corner projection of the pose box
  would not be sound (rotations are not monotone), interval arithmetic is.
  A landmark whose depth interval may be non-positive gets the whole plane.
* **Candidates.** Detection ``d`` may be landmark ``l`` only if it lies in
  ``l``'s enlarged box (if every detection respects the pixel bound).
* **Box rule.** ``d`` is assigned to ``l`` when ``l`` is its only candidate
  and ``d`` is the only detection in ``l``'s box. Two detections in the
  same box, or a detection in two boxes, are ambiguous.
* **Slices** (when the box rule leaves ambiguities and the domain is
  bounded): the domain box is cut into slices in x, y and yaw; a slice
  where an already assigned detection falls outside its landmark's box
  cannot hold the true pose and is dropped; the candidates are recomputed
  over the remaining slices and the box rule applied again. The hull box
  of a domain is much larger than the domain (x, y and yaw are
  correlated), this recovers most of that correlation at the cost of a few
  dozen interval projections.
* **Search** (at the start, after a fault restart, or when ambiguities
  remain): enumerate every injective assignment of the detections to
  their candidates, depth first, pruning every partial assignment proved
  inconsistent with the domain. On a bounded domain the proof is a
  bisection of x, y and yaw with the forward interval projection (every
  sub-box has a detection outside its landmark's box); from an unbounded
  prior it is the frame solver (the contractor and hull paver of
  :func:`ivpose.estimation.frame.solve_frame`, coarse precision). Both only prune
  what is provably empty, so the true assignment is never pruned and a
  detection that gets the same landmark in *every* consistent complete
  assignment surely is that landmark; the others are dropped and counted
  ambiguous. Certain assignments are checked only together with the next
  uncertain one. The search stops early once every detection is already
  ambiguous, and gives up (keeping only the box rule's assignments) past
  a budget of checks. If no complete
  assignment is consistent (a detection out of its bound, or a spurious
  square), the box rule's assignments are kept and the estimator decides
  (usually a fault).

Both rules assume that every detection is the image of some landmark
within the pixel bound; what the detector achieves is measured, not
assumed (98 % within 4.5 px in the paper).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from numba import njit

from ivpose.interval.core import add, cos, div, mul, scale, sin, sub
from ivpose.interval.fpu import round_to_nearest
from ivpose.interval.rounding import add_up, decimal_up, div_up, sub_down
from ivpose.model.camera import Camera, normalized_to_pixels, pixels_to_normalized
from ivpose.sets.contractors import (
    camera_model_errors,
    landmark_boxes,
    rotation_margins,
)
from ivpose.sets.undistortion import distortion_terms

# ----------------------------------------------------------------------------
# Detector
# ----------------------------------------------------------------------------


@dataclass(frozen=True)
class DetectorConfig:
    """Settings of :func:`detect_squares`.

    Attributes
    ----------
    min_area : float
        Smallest square area (px²).
    max_area_fraction : float
        Largest square area as a fraction of the image.
    border : float
        Squares with a contour point closer than this to the border are dropped (px).
    approx_tolerance : float
        ``approxPolyDP`` tolerance as a fraction of the perimeter.
    min_fill : float
        Smallest ratio contour area / quadrilateral area.
    min_aspect : float
        Smallest ratio of the mean lengths of the two pairs of opposite sides.
    min_contrast : float
        Smallest ratio of the mean grey inside to the mean grey of the ring around.
    sibling_gap : float
        A bright region with the same top and bottom (or left and right)
        within 20 %, closer than this many square sizes, means the square is
        cut by an occluder (a stand in front of it): both pieces are dropped,
        their centres would be off by half the hidden width.
    threshold_fraction : float
        Threshold between the median (0) and the 99.9th percentile (1).
    """

    min_area: float = 40.0
    max_area_fraction: float = 0.2
    border: float = 2.0
    approx_tolerance: float = 0.04
    min_fill: float = 0.85
    min_aspect: float = 0.5
    min_contrast: float = 1.6
    sibling_gap: float = 1.0
    threshold_fraction: float = 0.5


@dataclass
class Squares:
    """Squares found in one image.

    Attributes
    ----------
    centres : ndarray (k, 2)
        Pixel of each square's centre (intersection of the diagonals).
    corners : ndarray (k, 4, 2)
        Refined corners, in cyclic order.
    area : ndarray (k,)
        Area of the quadrilateral (px²).
    contrast : ndarray (k,)
        Mean grey inside / mean grey of the surrounding ring.
    """

    centres: np.ndarray
    corners: np.ndarray
    area: np.ndarray
    contrast: np.ndarray

    def __len__(self) -> int:
        return int(self.centres.shape[0])

    @classmethod
    def empty(cls) -> Squares:
        return cls(np.zeros((0, 2)), np.zeros((0, 4, 2)), np.zeros(0), np.zeros(0))


def _to_grey(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    if img.ndim != 2:
        raise ValueError(f"expected a grey or BGR image, got shape {img.shape}")
    if img.dtype != np.uint8:
        img = np.clip(img, 0, 255).astype(np.uint8)
    return img


def _percentile_u8(grey: np.ndarray, q: float) -> float:
    hist = cv2.calcHist([grey], [0], None, [256], [0, 256]).ravel()
    cdf = np.cumsum(hist)
    return float(np.searchsorted(cdf, q * cdf[-1]))


def _ring_contrast(grey: np.ndarray, quad: np.ndarray) -> float:
    """Mean grey inside the shrunk quad / mean grey in a ring around it."""
    c = quad.mean(axis=0)
    outer = c + 1.35 * (quad - c)
    x0, y0 = np.floor(outer.min(axis=0)).astype(int) - 1
    x1, y1 = np.ceil(outer.max(axis=0)).astype(int) + 2
    h, w = grey.shape
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    roi = grey[y0:y1, x0:x1]
    off = np.array([x0, y0])

    def mask(scale_: float) -> np.ndarray:
        m = np.zeros(roi.shape, np.uint8)
        pts = np.round((c + scale_ * (quad - c) - off) * 16).astype(np.int32)
        cv2.fillConvexPoly(m, pts, 255, lineType=cv2.LINE_8, shift=4)
        return m

    inner = mask(0.7)
    ring = cv2.subtract(mask(1.35), mask(1.12))
    if not inner.any() or not ring.any():
        return 0.0
    m_in = cv2.mean(roi, inner)[0]
    m_ring = cv2.mean(roi, ring)[0]
    return m_in / max(m_ring, 1.0)


def _has_sibling(box: tuple, boxes: list[tuple], gap: float) -> bool:
    """Whether a bright region shares two opposite edges with ``box`` next to it.

    Boxes are ``(x, y, w, h)`` bounding rectangles. Two pieces of one square
    split by a thin occluder have the same top and bottom (vertical
    occluder) or the same left and right (horizontal occluder).
    """
    x, y, w, h = box
    for other in boxes:
        if other == box:
            continue
        xo, yo, wo, ho = other
        tol_v = 0.2 * h + 1.0
        same_rows = abs(yo - y) <= tol_v and abs((yo + ho) - (y + h)) <= tol_v
        dx = max(xo - (x + w), x - (xo + wo))
        if same_rows and dx <= gap * h:
            return True
        tol_h = 0.2 * w + 1.0
        same_cols = abs(xo - x) <= tol_h and abs((xo + wo) - (x + w)) <= tol_h
        dy = max(yo - (y + h), y - (yo + ho))
        if same_cols and dy <= gap * w:
            return True
    return False


def _diagonal_centre(camera: Camera | None, corners: np.ndarray) -> np.ndarray | None:
    """Intersection of the diagonals (0-2, 1-3), in undistorted normalized coords."""
    if camera is not None and camera.has_distortion:
        p = pixels_to_normalized(camera, corners)
    else:
        p = corners.astype(float)
    d1, d2 = p[2] - p[0], p[3] - p[1]
    m = np.array([[d1[0], -d2[0]], [d1[1], -d2[1]]])
    det = np.linalg.det(m)
    if abs(det) < 1e-12 * max(1.0, float(np.abs(m).max()) ** 2):
        return None
    s, r = np.linalg.solve(m, p[1] - p[0])
    if not (0.0 < s < 1.0 and 0.0 < r < 1.0):
        return None
    x = p[0] + s * d1
    if camera is not None and camera.has_distortion:
        return normalized_to_pixels(camera, x[None, :])[0]
    return x


def detect_squares(
    image: np.ndarray, camera: Camera | None = None, config: DetectorConfig | None = None
) -> Squares:
    """Find the white squares of an image.

    Parameters
    ----------
    image : ndarray
        Grey (h, w) or BGR (h, w, 3) image.
    camera : Camera, optional
        Needed for lens distortion (centres computed in undistorted coordinates).
    config : DetectorConfig, optional

    Returns
    -------
    Squares
        Possibly empty (a black frame, a frame without squares).
    """
    cfg = config or DetectorConfig()
    grey = _to_grey(image)
    h, w = grey.shape
    if h < 8 or w < 8:
        return Squares.empty()
    med = _percentile_u8(grey, 0.5)
    top = _percentile_u8(grey, 0.999)
    thr = med + cfg.threshold_fraction * (top - med)
    thr = max(thr, med + 30.0)
    if thr >= 255.0:
        return Squares.empty()
    _, binary = cv2.threshold(grey, thr, 255, cv2.THRESH_BINARY)
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    grey_f = grey.astype(np.float32)
    boxes = [tuple(int(v) for v in cv2.boundingRect(c)) for c in contours if len(c) >= 3]
    centres, corners, areas, contrasts = [], [], [], []
    for cnt in contours:
        area = cv2.contourArea(cnt)
        if area < cfg.min_area or area > cfg.max_area_fraction * h * w:
            continue
        pts = cnt.reshape(-1, 2)
        if (
            pts[:, 0].min() < cfg.border
            or pts[:, 1].min() < cfg.border
            or pts[:, 0].max() > w - 1 - cfg.border
            or pts[:, 1].max() > h - 1 - cfg.border
        ):
            continue
        peri = cv2.arcLength(cnt, True)
        quad = cv2.approxPolyDP(cnt, cfg.approx_tolerance * peri, True)
        if len(quad) != 4 or not cv2.isContourConvex(quad):
            continue
        quad = quad.reshape(4, 2).astype(np.float32)
        q_area = cv2.contourArea(quad)
        if q_area <= 0 or area / q_area < cfg.min_fill:
            continue
        sides = np.linalg.norm(np.roll(quad, -1, axis=0) - quad, axis=1)
        pair_a, pair_b = sides[0] + sides[2], sides[1] + sides[3]
        if min(pair_a, pair_b) < cfg.min_aspect * max(pair_a, pair_b):
            continue
        contrast = _ring_contrast(grey, quad)
        if contrast < cfg.min_contrast:
            continue
        if cfg.sibling_gap > 0 and _has_sibling(
            tuple(int(v) for v in cv2.boundingRect(cnt)), boxes, cfg.sibling_gap
        ):
            continue
        half = int(np.clip(round(0.12 * sides.min()), 2, 5))
        refined = cv2.cornerSubPix(
            grey_f,
            quad.reshape(-1, 1, 2).copy(),
            (half, half),
            (-1, -1),
            (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 0.01),
        ).reshape(4, 2)
        if np.max(np.linalg.norm(refined - quad, axis=1)) > 0.3 * sides.min() + 1.0:
            refined = quad  # cornerSubPix wandered off: keep the polygon's corners
        centre = _diagonal_centre(camera, refined.astype(float))
        if centre is None or not np.all(np.isfinite(centre)):
            continue
        centres.append(centre)
        corners.append(refined.astype(float))
        areas.append(q_area)
        contrasts.append(contrast)
    if not centres:
        return Squares.empty()
    return Squares(np.array(centres), np.array(corners), np.array(areas), np.array(contrasts))


# ----------------------------------------------------------------------------
# Interval projection of the landmarks over a pose box
# ----------------------------------------------------------------------------

#: Status of a landmark's projection box.
BEHIND, BOUNDED, UNBOUNDED = 0, 1, 2


@njit(cache=True)
def _trig(lo, hi, trig):
    """Interval cos/sin of roll, pitch, yaw into ``trig`` (6, 2)."""
    for a in range(3):
        trig[2 * a, 0], trig[2 * a, 1] = cos(lo[3 + a], hi[3 + a])
        trig[2 * a + 1, 0], trig[2 * a + 1, 1] = sin(lo[3 + a], hi[3 + a])


@njit(cache=True)
def _project_one(lo, hi, trig, P, M, t_rc, model, dist, has_dist, pixel):
    """Enlarged pixel box ``(status, u_lo, u_hi, v_lo, v_hi)`` of one landmark box ``P`` (3, 2).

    ``model`` (10,): the intervals of ``fx, fy, cx, cy`` (lower bounds then
    upper bounds), the bound ``delta`` of ``||R_rc^T R_dec - I||`` and the
    distortion reading error (:func:`~ivpose.sets.contractors.camera_model_errors`).
    """
    crl, crh, srl, srh = trig[0, 0], trig[0, 1], trig[1, 0], trig[1, 1]
    cpl, cph, spl, sph = trig[2, 0], trig[2, 1], trig[3, 0], trig[3, 1]
    cyl, cyh, syl, syh = trig[4, 0], trig[4, 1], trig[5, 0], trig[5, 1]
    d1l, d1h = sub(P[0, 0], P[0, 1], lo[0], hi[0])
    d2l, d2h = sub(P[1, 0], P[1, 1], lo[1], hi[1])
    d3l, d3h = sub(P[2, 0], P[2, 1], lo[2], hi[2])
    # R_wr^T = Rx(-roll) Ry(-pitch) Rz(-yaw)
    al, ah = mul(cyl, cyh, d1l, d1h)
    bl, bh = mul(syl, syh, d2l, d2h)
    e1l, e1h = add(al, ah, bl, bh)
    al, ah = mul(cyl, cyh, d2l, d2h)
    bl, bh = mul(syl, syh, d1l, d1h)
    e2l, e2h = sub(al, ah, bl, bh)
    al, ah = mul(cpl, cph, e1l, e1h)
    bl, bh = mul(spl, sph, d3l, d3h)
    f1l, f1h = sub(al, ah, bl, bh)
    al, ah = mul(spl, sph, e1l, e1h)
    bl, bh = mul(cpl, cph, d3l, d3h)
    f3l, f3h = add(al, ah, bl, bh)
    al, ah = mul(crl, crh, e2l, e2h)
    bl, bh = mul(srl, srh, f3l, f3h)
    g2l, g2h = add(al, ah, bl, bh)
    al, ah = mul(crl, crh, f3l, f3h)
    bl, bh = mul(srl, srh, e2l, e2h)
    g3l, g3h = sub(al, ah, bl, bh)
    h0l, h0h = sub(f1l, f1h, t_rc[0], t_rc[0])
    h1l, h1h = sub(g2l, g2h, t_rc[1], t_rc[1])
    h2l, h2h = sub(g3l, g3h, t_rc[2], t_rc[2])
    cam = np.empty((3, 2))
    for row in range(3):
        tl, th = scale(M[row, 0], h0l, h0h)
        sl, sh = scale(M[row, 1], h1l, h1h)
        tl, th = add(tl, th, sl, sh)
        sl, sh = scale(M[row, 2], h2l, h2h)
        cam[row, 0], cam[row, 1] = add(tl, th, sl, sh)
    Zl, Zh = cam[2, 0], cam[2, 1]
    if not (Zh > 0.0):
        return 0, 0.0, 0.0, 0.0, 0.0  # surely behind the camera: cannot be detected
    if not (Zl > 0.0):
        return 2, -math.inf, math.inf, -math.inf, math.inf  # depth may be ~0: unbounded
    al, ah = div(cam[0, 0], cam[0, 1], Zl, Zh)
    bl, bh = div(cam[1, 0], cam[1, 1], Zl, Zh)
    # M h = (I + E) p_c: p_c = (I + E)^-1 M h, ||(I + E)^-1 - I|| <= delta / (1 - delta)
    delta = model[8]
    wa, wb = rotation_margins(al, ah, bl, bh, div_up(delta, sub_down(1.0, delta)))
    al, ah, bl, bh = sub_down(al, wa), add_up(ah, wa), sub_down(bl, wb), add_up(bh, wb)
    if has_dist:
        k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
        radl, radh, tal, tah, tbl, tbh = distortion_terms(al, ah, bl, bh, k1, k2, p1, p2, k3)
        ml, mh = mul(al, ah, radl, radh)
        nal, nah = add(ml, mh, tal, tah)
        ml, mh = mul(bl, bh, radl, radh)
        nbl, nbh = add(ml, mh, tbl, tbh)
        e = model[9]  # reading error of the coefficients (points inside the domain)
        al, ah, bl, bh = sub_down(nal, e), add_up(nah, e), sub_down(nbl, e), add_up(nbh, e)
    ul, uh = mul(model[0], model[4], al, ah)
    ul, uh = add(ul, uh, model[2], model[6])
    vl, vh = mul(model[1], model[5], bl, bh)
    vl, vh = add(vl, vh, model[3], model[7])
    # a detection read from a decimal D within the bound lands in [lo, hi] (monotone rounding)
    pixel = decimal_up(pixel)
    ul, uh = add(ul, uh, -pixel, pixel)
    vl, vh = add(vl, vh, -pixel, pixel)
    if ul == -math.inf or uh == math.inf or vl == -math.inf or vh == math.inf:
        return 2, -math.inf, math.inf, -math.inf, math.inf
    return 1, ul, uh, vl, vh


@njit(cache=True)
def _projection_boxes_kernel(lo, hi, P, M, t_rc, model, dist, has_dist, pixel, out, status):
    """Enlarged pixel boxes of the landmarks (``P`` (L, 3, 2) world boxes) over a pose box."""
    trig = np.empty((6, 2))
    _trig(lo, hi, trig)
    for i in range(P.shape[0]):
        st, ul, uh, vl, vh = _project_one(lo, hi, trig, P[i], M, t_rc, model, dist, has_dist, pixel)
        status[i] = st
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = ul, uh, vl, vh


@njit(cache=True)
def _forward_consistent(lo, hi, P, uv, M, t_rc, model, dist, has_dist, pixel, eps, max_boxes):
    """Whether the detections ``uv`` (k, 2) of landmark boxes ``P`` (k, 3, 2) may fit ``[lo, hi]``.

    Depth-first bisection of x, y and yaw: a box is rejected when a detection
    lies outside its landmark's enlarged projection box (sound), kept and
    split otherwise. Returns False only when every box was rejected (the
    assignment is proved inconsistent); True as soon as a box narrower than
    ``eps`` (x, y, yaw) survives, when the budget is spent, or when x or y
    is unbounded (undecided).
    """
    dims = (0, 1, 5)
    for k in dims:
        if not (math.isfinite(lo[k]) and math.isfinite(hi[k])):
            return True
    stack_lo = np.empty((64 + 2 * max_boxes, 6))
    stack_hi = np.empty((64 + 2 * max_boxes, 6))
    stack_lo[0] = lo
    stack_hi[0] = hi
    n = 1
    used = 0
    trig = np.empty((6, 2))
    while n > 0:
        n -= 1
        blo = stack_lo[n].copy()
        bhi = stack_hi[n].copy()
        used += 1
        if used > max_boxes:
            return True
        _trig(blo, bhi, trig)
        ok = True
        for j in range(P.shape[0]):
            st, ul, uh, vl, vh = _project_one(
                blo, bhi, trig, P[j], M, t_rc, model, dist, has_dist, pixel
            )
            if st == 0 or (st == 1 and not (ul <= uv[j, 0] <= uh and vl <= uv[j, 1] <= vh)):
                ok = False
                break
        if not ok:
            continue
        best, ratio = -1, 1.0
        for m in range(3):
            k = dims[m]
            r = (bhi[k] - blo[k]) / eps[m]
            if r > ratio:
                best, ratio = k, r
        if best < 0:
            return True  # a small box where every detection fits
        mid = 0.5 * (blo[best] + bhi[best])
        stack_lo[n] = blo
        stack_hi[n] = bhi
        stack_hi[n, best] = mid
        stack_lo[n + 1] = blo
        stack_hi[n + 1] = bhi
        stack_lo[n + 1, best] = mid
        n += 2
    return False


def _model_array(camera: Camera) -> np.ndarray:
    """The ``model`` argument of :func:`_project_one`."""
    m = camera_model_errors(camera)
    return np.concatenate([m.intr_lo, m.intr_hi, [m.rotation, m.distortion]])


@round_to_nearest
def projection_boxes(
    camera: Camera,
    landmarks: np.ndarray,
    landmark_bound: float,
    pixel_bound: float,
    lo: np.ndarray,
    hi: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel boxes that surely contain the detection of each landmark.

    For every pose in ``[lo, hi]`` and every landmark position within
    ``landmark_bound`` of ``landmarks[i]``, the spec's projection (with
    distortion) lies in box ``i`` shrunk by ``pixel_bound``; a detection
    respecting its bound therefore lies in box ``i``. Interval arithmetic
    with outward rounding (:mod:`ivpose.interval.core`): sound for any box,
    including yaw intervals past ±π.

    Parameters
    ----------
    camera : Camera
    landmarks : ndarray (L, 3)
    landmark_bound, pixel_bound : float
        Half-widths (m, px).
    lo, hi : ndarray (6,)
        Pose box (may be unbounded).

    Returns
    -------
    boxes : ndarray (L, 4)
        ``u_lo, u_hi, v_lo, v_hi`` (meaningful where ``status == BOUNDED``).
    status : ndarray (L,) of int
        :data:`BEHIND` (surely behind the camera: never detected),
        :data:`BOUNDED`, or :data:`UNBOUNDED` (the box is the whole plane).
    """
    lm = np.asarray(landmarks, float).reshape(-1, 3)
    P = landmark_boxes(camera, lm, landmark_bound)
    out = np.full((len(lm), 4), np.nan)
    status = np.zeros(len(lm), np.int64)
    _projection_boxes_kernel(
        np.asarray(lo, float),
        np.asarray(hi, float),
        P,
        np.ascontiguousarray(camera.R_rc.T),
        camera.t_rc,
        _model_array(camera),
        camera.distortion,
        camera.has_distortion,
        float(pixel_bound),
        out,
        status,
    )
    out[status != BOUNDED] = np.array([-np.inf, np.inf, -np.inf, np.inf])
    out[status == BEHIND] = np.nan
    return out, status


def candidates(uv: np.ndarray, boxes: np.ndarray, status: np.ndarray) -> list[np.ndarray]:
    """For each detection, the landmark indices whose enlarged box contains it."""
    uv = np.asarray(uv, float).reshape(-1, 2)
    inside = (
        (status[None, :] != BEHIND)
        & (uv[:, :1] >= boxes[None, :, 0])
        & (uv[:, :1] <= boxes[None, :, 1])
        & (uv[:, 1:] >= boxes[None, :, 2])
        & (uv[:, 1:] <= boxes[None, :, 3])
    )
    return [np.flatnonzero(row) for row in inside]


# ----------------------------------------------------------------------------
# Association
# ----------------------------------------------------------------------------

#: Coarse paving precision of the consistency checks of the search.
SEARCH_EPS = np.array([0.1, 0.1, np.inf, np.inf, np.inf, np.deg2rad(2.0)])
#: Precision (x, y, yaw) of the forward checks on bounded domains.
FORWARD_EPS = np.array([0.01, 0.01, np.deg2rad(0.1)])


@dataclass(frozen=True)
class AssociationConfig:
    """Settings of :func:`associate`.

    Attributes
    ----------
    search : bool
        Run the consistency search when the box rule leaves detections
        ambiguous (always needed at the start and after a fault).
    max_solves : int
        Budget of frame-solver calls of the search per frame.
    search_eps : ndarray (6,)
        Paving precision of the consistency checks (coarse is still sound:
        a check only ever prunes a provably inconsistent assignment).
    search_max_boxes : int
        Box budget of each check.
    forward_eps, forward_max_boxes
        Precision (x m, y m, yaw rad) and budget of the checks on a bounded
        domain (bisection + forward interval projection, no solver).
    slices_yaw, slices_xy : int
        When the box rule leaves ambiguities, the domain is cut into
        ``slices_xy² x slices_yaw`` sub-boxes (x, y, yaw); those where a
        certain detection falls outside its landmark's box are dropped and
        the candidates recomputed over the others (0 = off).
    """

    search: bool = True
    max_solves: int = 400
    search_eps: np.ndarray = field(default_factory=lambda: SEARCH_EPS.copy())
    search_max_boxes: int = 1500
    forward_eps: np.ndarray = field(default_factory=lambda: FORWARD_EPS.copy())
    forward_max_boxes: int = 4000
    slices_yaw: int = 8
    slices_xy: int = 3


@dataclass
class Association:
    """Assignment of one frame's detections to landmarks.

    Attributes
    ----------
    index : ndarray (k,)
        Indices of the assigned detections (into the frame's detections).
    landmarks : ndarray (k,)
        Landmark indices (into the landmark list) they are assigned to.
    n_detections : int
    n_outside : int
        Detections in no landmark's box (cannot be any landmark within the bounds).
    n_ambiguous : int
        Other detections left unassigned.
    method : str
        ``"none"`` (no detection), ``"boxes"`` (box rule alone), ``"search"``
        (consensus of the consistent assignments), ``"budget"`` (search
        budget exceeded: box rule), ``"inconsistent"`` (no consistent
        complete assignment: box rule).
    n_solves : int
        Frame-solver calls of the search.
    n_solutions : int
        Consistent complete assignments found (search only; early stop may
        leave it below the true count once all detections are ambiguous).
    """

    index: np.ndarray
    landmarks: np.ndarray
    n_detections: int
    n_outside: int = 0
    n_ambiguous: int = 0
    method: str = "none"
    n_solves: int = 0
    n_solutions: int = 0


def _box_rule(cands: list[np.ndarray]) -> dict[int, int]:
    """Detection -> landmark when it is the only candidate both ways."""
    count: dict[int, int] = {}
    for c in cands:
        for lm in c.tolist():
            count[lm] = count.get(lm, 0) + 1
    return {d: int(c[0]) for d, c in enumerate(cands) if len(c) == 1 and count[int(c[0])] == 1}


class _Search:
    """Depth-first enumeration of the consistent injective assignments."""

    def __init__(
        self,
        solve,
        cands: list[np.ndarray],
        dets: list[int],
        max_solves: int,
        certain: dict[int, int] | None = None,
    ):
        self.solve = solve
        self.cands = cands
        self.certain = certain or {}
        # certain assignments first (never checked alone), then by number of candidates
        self.order = sorted(dets, key=lambda d: (d not in self.certain, len(cands[d]), d))
        self.max_solves = max_solves
        self.n_solves = 0
        self.solutions: list[dict[int, int]] = []
        self.seen: dict[int, set[int]] = {d: set() for d in dets}
        self.over_budget = False
        self.all_ambiguous = False

    def run(self) -> None:
        self._dfs(0, {})

    def _dfs(self, depth: int, assign: dict[int, int]) -> None:
        if depth == len(self.order):
            self.solutions.append(dict(assign))
            for d, lm in assign.items():
                self.seen[d].add(lm)
            self.all_ambiguous = all(len(s) > 1 for s in self.seen.values())
            return
        d = self.order[depth]
        used = set(assign.values())
        for lm in self.cands[d].tolist():
            if lm in used:
                continue
            assign[d] = lm
            if d in self.certain:  # surely right: checked with the next uncertain one
                self._dfs(depth + 1, assign)
                del assign[d]
                continue
            if self.n_solves >= self.max_solves:
                self.over_budget = True
                del assign[d]
                return
            self.n_solves += 1
            if self.solve(assign):
                self._dfs(depth + 1, assign)
            del assign[d]
            if self.over_budget or self.all_ambiguous:
                return


class _FrameContext:
    """Consistency by the frame solver (any domain, needed when x, y are unbounded).

    The undistortion enclosures of the detections and the landmark boxes are
    computed once per frame (``FrameData.build`` would redo the undistortion
    paving of every detection at every check); a check is then the frame
    solver's contractor and hull paver on a subset, what
    :func:`ivpose.estimation.frame.solve_frame` runs.
    """

    def __init__(self, camera: Camera, lm: np.ndarray, uv: np.ndarray, bounds, cfg):
        from ivpose.sets.contractors import FrameData

        self.cfg = cfg
        self.base = FrameData.build(
            camera, np.zeros((len(uv), 3)), uv, bounds.pixel, bounds.landmark
        )
        self.P = landmark_boxes(camera, lm, bounds.landmark)

    def contractor(self, assign: dict[int, int]):
        from ivpose.sets.contractors import CtcFrame, FrameData

        ds = sorted(assign)
        ls = [assign[d] for d in ds]
        b = self.base
        return CtcFrame(FrameData(self.P[ls], b.AB[ds], b.RAY[ds], b.M, b.t_rc), rel_tol=0.05)

    @round_to_nearest
    def consistent(self, assign: dict[int, int], lo: np.ndarray, hi: np.ndarray) -> bool:
        """False when the frame solver proves ``assign`` inconsistent in ``[lo, hi]``."""
        from ivpose.sets.paving import hull_paving

        cfg = self.cfg
        sp = hull_paving(self.contractor(assign), lo, hi, cfg.search_eps, cfg.search_max_boxes)
        return not sp.is_empty


class _ForwardCheck:
    """Consistency by bisection and forward interval projection (bounded domains).

    No undistortion of the pixel boxes is needed (the distortion is applied
    forward), which makes it much cheaper than the frame solver on distorted
    cameras; it can only decide on a bounded domain.
    """

    def __init__(self, camera: Camera, lm: np.ndarray, uv: np.ndarray, bounds, cfg):
        self.P = landmark_boxes(camera, lm, bounds.landmark)
        self.uv = np.ascontiguousarray(uv, dtype=float)
        self.args = (
            np.ascontiguousarray(camera.R_rc.T),
            camera.t_rc,
            _model_array(camera),
            camera.distortion,
            camera.has_distortion,
            float(bounds.pixel),
            np.asarray(cfg.forward_eps, float),
            int(cfg.forward_max_boxes),
        )

    @round_to_nearest
    def consistent(self, assign: dict[int, int], lo: np.ndarray, hi: np.ndarray) -> bool:
        ds = sorted(assign)
        ls = [assign[d] for d in ds]
        return bool(_forward_consistent(lo, hi, self.P[ls], self.uv[ds], *self.args))


def _slices(lo: np.ndarray, hi: np.ndarray, n_yaw: int, n_xy: int) -> tuple[np.ndarray, np.ndarray]:
    """Split a bounded pose box into ``n_xy`` x ``n_xy`` x ``n_yaw`` sub-boxes (x, y, yaw)."""
    edges = [np.linspace(lo[k], hi[k], m + 1) for k, m in ((0, n_xy), (1, n_xy), (5, n_yaw))]
    for k, e in zip((0, 1, 5), edges, strict=True):
        e[0], e[-1] = lo[k], hi[k]  # exact outer bounds
    blo, bhi = [], []
    for i in range(n_xy):
        for j in range(n_xy):
            for m in range(n_yaw):
                a, b = lo.copy(), hi.copy()
                a[0], b[0] = edges[0][i], edges[0][i + 1]
                a[1], b[1] = edges[1][j], edges[1][j + 1]
                a[5], b[5] = edges[2][m], edges[2][m + 1]
                blo.append(a)
                bhi.append(b)
    return np.array(blo), np.array(bhi)


def _refined_candidates(camera, lm, uv, bounds, lo, hi, certain, cands, cfg):
    """Candidates over the slices of ``[lo, hi]`` that agree with the certain assignments.

    The box is cut into slices (x, y, yaw); a slice is kept only if every
    certain detection lies in its landmark's projection box over the slice
    (the slice holding the true pose always passes). The candidates are
    recomputed as the union over the kept slices: a subset of those of the
    whole box (inclusion isotonicity), without the pose combinations the
    certain detections exclude (x, y and yaw are strongly correlated in a
    domain, its hull box is not).
    """
    blo, bhi = _slices(lo, hi, cfg.slices_yaw, cfg.slices_xy)
    ds = np.array(sorted(certain), np.int64)
    ls = np.array([certain[d] for d in ds.tolist()], np.int64)
    inside = np.zeros((len(uv), len(lm)), bool)
    for a, b in zip(blo, bhi, strict=True):
        boxes, status = projection_boxes(camera, lm, bounds.landmark, bounds.pixel, a, b)
        bx = boxes[ls]
        ok = (
            (status[ls] != BEHIND)
            & (bx[:, 0] <= uv[ds, 0])
            & (uv[ds, 0] <= bx[:, 1])
            & (bx[:, 2] <= uv[ds, 1])
            & (uv[ds, 1] <= bx[:, 3])
        )
        if not ok.all():
            continue
        for d, c in enumerate(candidates(uv, boxes, status)):
            inside[d, c] = True
    return [np.intersect1d(np.flatnonzero(inside[d]), cands[d]) for d in range(len(uv))]


def associate(
    camera: Camera,
    landmarks: np.ndarray,
    bounds,
    uv: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    config: AssociationConfig | None = None,
) -> Association:
    """Assign detections to landmarks using a sound pose domain (see the module docs).

    Parameters
    ----------
    camera : Camera
    landmarks : ndarray (L, 3)
        Nominal landmark positions (± ``bounds.landmark``).
    bounds : Bounds
        Uses ``pixel`` and ``landmark`` (and the frame solver uses them too).
    uv : ndarray (n, 2)
        The frame's detections.
    lo, hi : ndarray (6,)
        A box that contains the true pose (the predicted domain ∩ the
        sensor prior, or the prior alone at a restart).
    config : AssociationConfig, optional

    Returns
    -------
    Association
    """
    cfg = config or AssociationConfig()
    uv = np.asarray(uv, float).reshape(-1, 2)
    n = len(uv)
    if n == 0:
        return Association(np.zeros(0, np.int64), np.zeros(0, np.int64), 0)
    lm = np.asarray(landmarks, float).reshape(-1, 3)
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    boxes, status = projection_boxes(camera, lm, bounds.landmark, bounds.pixel, lo, hi)
    cands = candidates(uv, boxes, status)
    rule = _box_rule(cands)
    n_inside = sum(len(c) > 0 for c in cands)
    bounded = bool(np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)))
    if rule and len(rule) < n_inside and bounded and cfg.slices_yaw > 0:
        cands = _refined_candidates(camera, lm, uv, bounds, lo, hi, rule, cands, cfg)
        rule = _box_rule(cands)
    inside = [d for d in range(n) if len(cands[d]) > 0]
    method = "boxes"
    chosen = dict(rule)
    n_solves = n_solutions = 0
    if len(rule) < len(inside) and cfg.search:
        ctx = (_ForwardCheck if bounded else _FrameContext)(camera, lm, uv, bounds, cfg)
        search = _Search(
            lambda assign: ctx.consistent(assign, lo, hi), cands, inside, cfg.max_solves, rule
        )
        search.run()
        n_solves, n_solutions = search.n_solves, len(search.solutions)
        if search.over_budget:
            method = "budget"
        elif not search.solutions:
            method = "inconsistent"
        else:
            method = "search"
            chosen = {d: next(iter(s)) for d, s in search.seen.items() if len(s) == 1}
    index = np.array(sorted(chosen), np.int64)
    return Association(
        index=index,
        landmarks=np.array([chosen[d] for d in index.tolist()], np.int64),
        n_detections=n,
        n_outside=n - len(inside),
        n_ambiguous=len(inside) - len(chosen),
        method=method,
        n_solves=n_solves,
        n_solutions=n_solutions,
    )
