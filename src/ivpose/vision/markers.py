"""Fiducial markers in images: ``cv2.aruco`` detection, then a guaranteed check.

Markers carry their identity, so there is nothing to associate: a detected
marker ``m`` gives four corner detections of the landmarks ``1000 m + k``
(:mod:`ivpose.model.markers`). What the identity does not guarantee is that
the detection is right (a misread id, a corner pulled by an occluder). Each
identified marker is therefore checked against a box that surely contains
the true pose (the estimator's domain at the frame time, ∩ the prior):

1. **Corner boxes.** The interval projection of each corner's landmark box
   over the pose box, enlarged by the pixel bound
   (:func:`ivpose.vision.squares.projection_boxes`): a corner detection
   within its bounds lies in it.
2. **Four corners together.** On a bounded box, bisection of x, y and yaw
   with the forward interval projection (the association's consistency
   check): the marker is refused when no sub-box fits its four corners at
   once.

A marker that fails is a fault of that detection under the bounded-error
model (or of the domain, after an earlier undetected fault): it is reported
and not used. Both checks only refuse what is provably inconsistent, so a
marker whose corners respect their bounds is never refused. Ids the dataset
does not list are reported and skipped, and an id seen twice in one image
(at most one copy can be the real marker) drops every copy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ivpose.model.bounds import ErrorBounds
from ivpose.model.camera import Camera
from ivpose.model.landmarks import Landmarks
from ivpose.model.markers import N_CORNERS, MarkerSet, corner_id
from ivpose.vision.squares import (
    BEHIND,
    FORWARD_EPS,
    AssociationConfig,
    _ForwardCheck,  # the association's four-corner consistency kernel, reused as is
    projection_boxes,
)


@dataclass(frozen=True)
class MarkerConfig:
    """Settings of :func:`marker_detector` and :func:`check_markers`.

    Attributes
    ----------
    refine_window : int
        Half-size (px) of the ``cv2.aruco`` sub-pixel corner refinement window.
    refine_iterations : int
        Its iteration limit.
    refine_accuracy : float
        Its stopping accuracy (px).
    forward_eps : ndarray (3,)
        Precision (x m, y m, yaw rad) of the four-corner check.
    forward_max_boxes : int
        Box budget of that check (past it the marker is kept: sound).
    """

    refine_window: int = 5
    refine_iterations: int = 30
    refine_accuracy: float = 0.01
    forward_eps: np.ndarray = field(default_factory=lambda: FORWARD_EPS.copy())
    forward_max_boxes: int = 2000


def marker_detector(dictionary: str, config: MarkerConfig | None = None) -> cv2.aruco.ArucoDetector:
    """An ``ArucoDetector`` of a predefined dictionary with sub-pixel corner refinement."""
    cfg = config or MarkerConfig()
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = int(cfg.refine_window)
    params.cornerRefinementMaxIterations = int(cfg.refine_iterations)
    params.cornerRefinementMinAccuracy = float(cfg.refine_accuracy)
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    return cv2.aruco.ArucoDetector(d, params)


@dataclass
class MarkerDetections:
    """Markers found in one image: ids ``(m,)`` and corners ``(m, 4, 2)`` (cv2.aruco order)."""

    ids: np.ndarray
    corners: np.ndarray


def detect_markers(image: np.ndarray, detector: cv2.aruco.ArucoDetector) -> MarkerDetections:
    """Identified markers of a grey image (pixel centres at integers, as the spec's pixels)."""
    corners, ids, _ = detector.detectMarkers(image)
    if ids is None or len(ids) == 0:
        return MarkerDetections(np.zeros(0, np.int64), np.zeros((0, N_CORNERS, 2)))
    c = np.array([np.asarray(x, float).reshape(N_CORNERS, 2) for x in corners])
    return MarkerDetections(np.asarray(ids, np.int64).reshape(-1), c)


@dataclass
class MarkerCheck:
    """Outcome of :func:`check_markers` for one image.

    Attributes
    ----------
    ids : ndarray (k,)
        Corner landmark ids of the accepted markers (4 per marker).
    uv : ndarray (k, 2)
        Their detected pixels.
    n_markers, n_used, n_unknown, n_duplicate, n_faulty : int
        Markers found, accepted, with an id not in the dataset, with an id
        seen more than once, refused by the check.
    rejections : list of dict
        One per marker not used: ``marker_id``, ``reason`` (``unknown``,
        ``duplicate``, ``domain``) and ``detail``.
    """

    ids: np.ndarray
    uv: np.ndarray
    n_markers: int
    n_used: int = 0
    n_unknown: int = 0
    n_duplicate: int = 0
    n_faulty: int = 0
    rejections: list[dict] = field(default_factory=list)


def _outside(uv: np.ndarray, box: np.ndarray, status: int) -> bool:
    """Whether pixel ``uv`` is outside the enlarged projection box (or surely behind)."""
    if status == BEHIND:
        return True
    return not (box[0] <= uv[0] <= box[1] and box[2] <= uv[1] <= box[3])


def check_markers(
    camera: Camera,
    landmarks: Landmarks,
    markers: MarkerSet,
    bounds: ErrorBounds,
    found: MarkerDetections,
    lo: np.ndarray,
    hi: np.ndarray,
    config: MarkerConfig | None = None,
) -> MarkerCheck:
    """The corner detections of the markers that can be where they were seen.

    Parameters
    ----------
    camera : Camera
    landmarks : Landmarks
        The dataset's landmarks (marker corners included), nominal positions.
    markers : MarkerSet
        The dataset's markers (which ids exist).
    bounds : Bounds
        ``pixel`` and ``landmark`` half-widths.
    found : MarkerDetections
    lo, hi : ndarray (6,)
        A box that contains the true pose (may be unbounded).
    config : MarkerConfig, optional

    Returns
    -------
    MarkerCheck
    """
    cfg = config or MarkerConfig()
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    known = set(markers.ids.tolist())
    seen, counts = found.ids.tolist(), {}
    for mid in seen:
        counts[mid] = counts.get(mid, 0) + 1
    out = MarkerCheck(np.zeros(0, np.int64), np.zeros((0, 2)), len(seen))
    ids, uvs = [], []
    bounded = bool(np.all(np.isfinite(lo[[0, 1, 5]])) and np.all(np.isfinite(hi[[0, 1, 5]])))
    assoc_cfg = AssociationConfig(
        forward_eps=np.asarray(cfg.forward_eps, float), forward_max_boxes=cfg.forward_max_boxes
    )
    all_four = dict(enumerate(range(N_CORNERS)))
    for mid, uv in zip(seen, found.corners, strict=True):
        if mid not in known:
            out.n_unknown += 1
            out.rejections.append(
                {"marker_id": mid, "reason": "unknown", "detail": "id not in dataset.yaml markers"}
            )
            continue
        if counts[mid] > 1:
            out.n_duplicate += 1
            out.rejections.append(
                {"marker_id": mid, "reason": "duplicate", "detail": f"seen {counts[mid]} times"}
            )
            continue
        cids = np.array([corner_id(mid, k) for k in range(N_CORNERS)], np.int64)
        points = landmarks.positions(cids)
        boxes, status = projection_boxes(camera, points, bounds.landmark, bounds.pixel, lo, hi)
        bad = [k for k in range(N_CORNERS) if _outside(uv[k], boxes[k], int(status[k]))]
        detail = ""
        if bad:
            k = bad[0]
            b = boxes[k]
            detail = (
                f"corner {k} at ({uv[k, 0]:.1f}, {uv[k, 1]:.1f}) is outside its box "
                f"u [{b[0]:.1f}, {b[1]:.1f}], v [{b[2]:.1f}, {b[3]:.1f}]"
            )
        elif bounded:
            check = _ForwardCheck(camera, points, uv, bounds, assoc_cfg)
            if not check.consistent(all_four, lo, hi):
                detail = "its four corners fit no single pose of the domain"
        if detail:
            out.n_faulty += 1
            out.rejections.append({"marker_id": mid, "reason": "domain", "detail": detail})
            continue
        ids.append(cids)
        uvs.append(uv)
        out.n_used += 1
    if ids:
        out.ids = np.concatenate(ids)
        out.uv = np.concatenate(uvs).reshape(-1, 2)
    return out
