"""Frame-by-frame PnP baseline (OpenCV), robot pose in the dataset convention.

Every image epoch is solved on its own, with no motion model and no sensor
other than the camera (the altitude and attitude rows are *not* used):

* ``ransac=False``: ``SOLVEPNP_SQPNP`` (no initial guess needed), refined by
  :func:`cv2.solvePnPRefineLM` (Levenberg-Marquardt on the reprojection
  error, i.e. the maximum-likelihood pose under Gaussian pixel noise). If
  SQPnP fails, or its refined RMS reprojection error exceeds the acceptance
  level (by default the RANSAC threshold below, 9 px), the fallbacks
  ``SOLVEPNP_ITERATIVE`` (OpenCV refuses it below 6 non-coplanar points),
  ``SOLVEPNP_EPNP`` and every ``SOLVEPNP_AP3P`` solution are refined too
  and the lowest refined RMS wins. (With four points SQPnP occasionally
  returns a far-off solution with 30-50 px RMS on the simulated flight.)
* ``ransac=True``: :func:`cv2.solvePnPRansac` with ``SOLVEPNP_AP3P`` minimal
  sets and a reprojection threshold of ``RANSAC_THRESHOLD_FACTOR x`` the
  pixel bound (default 2 x 4.5 px = 9 px); the pose is then re-solved on the
  inliers exactly as above (SQPnP + LM, fallbacks).

OpenCV returns the world -> camera transform ``p_c = R_cw p_w + t_cw``; it is
converted to the robot pose with ``T_robot_camera`` (``R_wr = R_wc R_rc^T``,
``t = c_w - R_wr t_rc``) and the Z-Y-X Euler convention of the spec
(:func:`robot_pose_from_camera`).

Frames with fewer than :data:`MIN_POINTS` (4) detections are skipped: their
epoch has ``status="fault"`` and ``estimate=None`` (in the result format a
fault row carries no estimate; here it means "no PnP solution", not "empty
solution set"). They are counted in ``counts["skipped"]``; frames where the
solver fails (or RANSAC keeps fewer than 4 inliers) are also ``fault`` and
counted in ``counts["failed"]``. Ground truth is never read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ivpose.model.camera import Camera, matrix_to_euler_zyx
from ivpose.model.epoch import Epoch
from ivpose.model.flight import Dataset

#: Fewest detections a frame needs to be solved.
MIN_POINTS = 4
#: RANSAC reprojection threshold, in multiples of the dataset's pixel bound.
RANSAC_THRESHOLD_FACTOR = 2.0
#: RANSAC iterations and confidence (OpenCV's defaults are 100 and 0.99).
RANSAC_ITERATIONS = 200
RANSAC_CONFIDENCE = 0.999

_LM_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-12)
#: Methods tried in turn (SQPnP first; the others only as fallbacks).
_METHODS = (
    (cv2.SOLVEPNP_SQPNP, "sqpnp"),
    (cv2.SOLVEPNP_ITERATIVE, "iterative"),
    (cv2.SOLVEPNP_EPNP, "epnp"),
    (cv2.SOLVEPNP_AP3P, "ap3p"),
)


@dataclass
class PnPSolution:
    """A PnP solution for one frame.

    Attributes
    ----------
    pose : ndarray, shape (6,)
        Robot pose ``(x, y, z, roll, pitch, yaw)``, yaw in ``[-pi, pi]``.
    R_cw, t_cw : ndarray
        World -> camera rotation ``(3, 3)`` and translation ``(3,)``.
    inliers : ndarray
        Indices of the detections used (all of them without RANSAC).
    rms : float
        RMS reprojection error of the used detections, pixels.
    method : str
        Method of the kept solution (``"sqpnp"``, ``"iterative"``, ``"epnp"``
        or ``"ap3p"``), prefixed by ``"ransac+"`` with RANSAC.
    """

    pose: np.ndarray
    R_cw: np.ndarray
    t_cw: np.ndarray
    inliers: np.ndarray
    rms: float
    method: str


def robot_pose_from_camera(camera: Camera, R_cw: np.ndarray, t_cw: np.ndarray) -> np.ndarray:
    """Robot pose from the world -> camera transform (inverse of ``camera_pose_world``).

    Parameters
    ----------
    camera : Camera
        Provides ``T_robot_camera`` (``R_rc``, ``t_rc``).
    R_cw, t_cw : ndarray
        ``p_c = R_cw p_w + t_cw`` (what OpenCV's ``rvec``/``tvec`` encode).

    Returns
    -------
    ndarray, shape (6,)
        ``(x, y, z, roll, pitch, yaw)`` with ``R_wr = Rz(yaw) Ry(pitch) Rx(roll)``.
    """
    R_cw = np.asarray(R_cw, float).reshape(3, 3)
    t_cw = np.asarray(t_cw, float).reshape(3)
    R_wc = R_cw.T
    c_w = -R_wc @ t_cw  # camera centre in W
    R_wr = R_wc @ camera.R_rc.T  # R_wc = R_wr R_rc
    position = c_w - R_wr @ camera.t_rc  # c_w = R_wr t_rc + t
    roll, pitch, yaw = matrix_to_euler_zyx(R_wr)
    return np.array([*position, roll, pitch, yaw])


def camera_from_robot_pose(camera: Camera, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV ``(rvec, tvec)`` of a robot pose (for ``cv2.projectPoints`` and guesses)."""
    R_cw, t_cw = camera.camera_pose_world(pose)
    rvec, _ = cv2.Rodrigues(R_cw)
    return rvec.reshape(3), t_cw.reshape(3)


def _rms(camera: Camera, obj: np.ndarray, img: np.ndarray, rvec, tvec) -> float:
    proj, _ = cv2.projectPoints(obj, rvec, tvec, camera.K, camera.distortion)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))


def _candidates(camera: Camera, obj: np.ndarray, img: np.ndarray, flag: int):
    """All solutions of one OpenCV PnP method (none if it fails)."""
    try:
        _, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, camera.K, camera.distortion, flags=flag)
    except cv2.error:
        return []
    return [
        (r.reshape(3, 1), t.reshape(3, 1))
        for r, t in zip(rvecs, tvecs, strict=True)
        if np.all(np.isfinite(r)) and np.all(np.isfinite(t))
    ]


def _refine(camera: Camera, obj: np.ndarray, img: np.ndarray, rvec, tvec):
    """LM refinement; ``(rms, rvec, tvec)`` (``rms`` inf if not finite)."""
    rvec, tvec = cv2.solvePnPRefineLM(
        obj, img, camera.K, camera.distortion, rvec.copy(), tvec.copy(), criteria=_LM_CRITERIA
    )
    if not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
        return math.inf, rvec, tvec
    return _rms(camera, obj, img, rvec, tvec), rvec, tvec


def _solve_all(camera: Camera, obj: np.ndarray, img: np.ndarray, accept_rms: float):
    """SQPnP + LM; fallbacks when it fails or its refined RMS exceeds ``accept_rms``.

    SQPnP occasionally returns a far-off local solution with four points
    (tens of pixels of RMS). Then ITERATIVE (needs 6 points for non-planar
    scenes), EPnP and all AP3P solutions are refined too and the lowest
    refined RMS wins. Returns ``(rms, rvec, tvec, method)`` or ``None``.
    """
    best = None
    for flag, name in _METHODS:
        for rvec, tvec in _candidates(camera, obj, img, flag):
            rms, rvec, tvec = _refine(camera, obj, img, rvec, tvec)
            if math.isfinite(rms) and (best is None or rms < best[0]):
                best = (rms, rvec, tvec, name)
        if best is not None and best[0] <= accept_rms:
            break
    return best


def solve_frame(
    camera: Camera,
    points_w: np.ndarray,
    uv: np.ndarray,
    ransac: bool = False,
    threshold: float = 9.0,
    accept_rms: float | None = None,
) -> PnPSolution | None:
    """Solve one frame's PnP problem and refine it with Levenberg-Marquardt.

    Parameters
    ----------
    camera : Camera
        Intrinsics, distortion and mounting.
    points_w : ndarray, shape (n, 3)
        World positions of the detected landmarks.
    uv : ndarray, shape (n, 2)
        Their measured pixels.
    ransac : bool
        Use :func:`cv2.solvePnPRansac` (AP3P minimal sets) to reject outliers.
    threshold : float
        RANSAC reprojection threshold, pixels.
    accept_rms : float, optional
        Refined RMS (pixels) above which the SQPnP solution is not trusted
        and the fallback methods are tried (default ``threshold``).

    Returns
    -------
    PnPSolution or None
        ``None`` with fewer than :data:`MIN_POINTS` points (or inliers) or
        when OpenCV fails.
    """
    accept_rms = float(threshold) if accept_rms is None else float(accept_rms)
    obj = np.ascontiguousarray(points_w, dtype=np.float64).reshape(-1, 3)
    img = np.ascontiguousarray(uv, dtype=np.float64).reshape(-1, 2)
    if len(obj) < MIN_POINTS:
        return None
    inliers = np.arange(len(obj))
    if ransac:
        try:
            ok, _, _, found = cv2.solvePnPRansac(
                obj,
                img,
                camera.K,
                camera.distortion,
                iterationsCount=RANSAC_ITERATIONS,
                reprojectionError=float(threshold),
                confidence=RANSAC_CONFIDENCE,
                flags=cv2.SOLVEPNP_AP3P,
            )
        except cv2.error:
            return None
        if not ok or found is None or len(found) < MIN_POINTS:
            return None
        inliers = np.sort(found.reshape(-1))
    sub_obj, sub_img = obj[inliers], img[inliers]
    best = _solve_all(camera, sub_obj, sub_img, accept_rms)
    if best is None:
        return None
    rms, rvec, tvec, method = best
    R_cw, _ = cv2.Rodrigues(rvec)
    t_cw = tvec.reshape(3)
    pose = robot_pose_from_camera(camera, R_cw, t_cw)
    return PnPSolution(pose, R_cw, t_cw, inliers, rms, ("ransac+" if ransac else "") + method)


def frame_points(dataset: Dataset, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Landmark ids ``(k,)``, world positions ``(k, 3)`` and pixels ``(k, 2)`` of frame ``i``."""
    ids, uv = dataset.detections[i]
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    pts = dataset.landmark_map.positions(ids)
    return ids, pts, np.asarray(uv, float).reshape(-1, 2)


def run_pnp(dataset: Dataset, ransac: bool = False) -> tuple[list[Epoch], dict[str, int]]:
    """PnP on every frame of a dataset.

    Parameters
    ----------
    dataset : Dataset
        The flight (ground truth, if any, is not read).
    ransac : bool
        Use the RANSAC variant (threshold ``2 x`` the pixel bound).

    Returns
    -------
    epochs : list of Epoch
        One ``kind="image"`` epoch per frame: ``status="ok"`` with the robot
        pose as ``estimate`` (``lo``/``hi`` ``None``), or ``status="fault"``
        with ``estimate=None`` when the frame was skipped or not solved.
        ``extra`` holds ``rms_px`` (reprojection RMS of the used detections)
        on ``ok`` epochs and ``pnp_fault`` (``"skipped"`` or ``"failed"``) on
        faults.
    counts : dict
        ``frames``, ``solved``, ``skipped`` (fewer than 4 detections) and
        ``failed`` (solver failure or fewer than 4 RANSAC inliers).
    """
    threshold = RANSAC_THRESHOLD_FACTOR * dataset.bounds.pixel
    if threshold <= 0.0:
        threshold = 2.0  # a zero pixel bound: fall back to 2 px
    counts = {"frames": dataset.n_frames, "solved": 0, "skipped": 0, "failed": 0}
    epochs: list[Epoch] = []
    for i in range(dataset.n_frames):
        t, frame = float(dataset.frame_t[i]), int(dataset.frame_ids[i])
        _, pts, uv = frame_points(dataset, i)
        sol = None
        if len(pts) < MIN_POINTS:
            reason = "skipped"
        else:
            sol = solve_frame(dataset.camera, pts, uv, ransac=ransac, threshold=threshold)
            reason = "solved" if sol is not None else "failed"
        counts[reason] += 1
        if sol is None:
            epochs.append(Epoch(t, frame, "image", "fault", 0, 0, extra={"pnp_fault": reason}))
        else:
            epochs.append(
                Epoch(
                    t,
                    frame,
                    "image",
                    "ok",
                    len(sol.inliers),
                    0,
                    estimate=sol.pose,
                    extra={"rms_px": sol.rms},
                )
            )
    return epochs, counts


__all__ = [
    "MIN_POINTS",
    "PnPSolution",
    "camera_from_robot_pose",
    "frame_points",
    "robot_pose_from_camera",
    "run_pnp",
    "solve_frame",
]
