"""Camera and rigid-body geometry (point, non-interval versions).

Conventions are those of ``docs/dataset-format.md``:

* pose ``q = (x, y, z, roll, pitch, yaw)``, ``R_wr = Rz(yaw) Ry(pitch) Rx(roll)``
  maps robot coordinates to world coordinates, ``p_w = R_wr p_r + t``;
* camera frame is OpenCV's (x right, y down, z forward);
  ``T_robot_camera`` maps camera to robot coordinates, ``p_r = R_rc p_c + t_rc``;
* projection is OpenCV's pinhole + Brown-Conrady model (k1, k2, p1, p2, k3),
  i.e. exactly what ``cv2.projectPoints`` computes.

The interval versions of these maps live in :mod:`ivpose.sets.contractors`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Rotation camera -> robot of a forward-looking camera at the robot origin.
R_FORWARD = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def euler_zyx_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation matrix ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (robot -> world)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def matrix_to_euler_zyx(rot: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`euler_zyx_to_matrix` (pitch in [-pi/2, pi/2])."""
    pitch = float(np.arcsin(np.clip(-rot[2, 0], -1.0, 1.0)))
    roll = float(np.arctan2(rot[2, 1], rot[2, 2]))
    yaw = float(np.arctan2(rot[1, 0], rot[0, 0]))
    return roll, pitch, yaw


def euler_rates(roll: float, pitch: float, omega: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler angle rates (roll', pitch', yaw') from body rates ``omega``."""
    wx, wy, wz = omega
    sr, cr = np.sin(roll), np.cos(roll)
    q = wy * sr + wz * cr
    return np.array([wx + np.tan(pitch) * q, wy * cr - wz * sr, q / np.cos(pitch)])


@dataclass(frozen=True)
class Camera:
    """Calibrated pinhole camera with OpenCV distortion, mounted on the robot.

    Parameters
    ----------
    width, height : int
        Image size in pixels.
    fx, fy, cx, cy : float
        Intrinsics in pixels (origin at the centre of the top-left pixel).
    distortion : ndarray, shape (5,)
        ``k1, k2, p1, p2, k3`` as in OpenCV.
    R_rc : ndarray, shape (3, 3)
        Rotation camera -> robot.
    t_rc : ndarray, shape (3,)
        Position of the camera centre in the robot frame, metres.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: np.ndarray = field(default_factory=lambda: np.zeros(5))
    R_rc: np.ndarray = field(default_factory=lambda: R_FORWARD.copy())
    t_rc: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        object.__setattr__(self, "distortion", np.asarray(self.distortion, float).reshape(5))
        object.__setattr__(self, "R_rc", np.asarray(self.R_rc, float).reshape(3, 3))
        object.__setattr__(self, "t_rc", np.asarray(self.t_rc, float).reshape(3))
        if not np.allclose(self.R_rc @ self.R_rc.T, np.eye(3), atol=1e-9):
            raise ValueError("T_robot_camera.rotation is not a rotation matrix")
        det = float(np.linalg.det(self.R_rc))
        if not abs(det - 1.0) <= 1e-6:
            raise ValueError(
                f"T_robot_camera.rotation has determinant {det:.6g}, not +1: a reflection "
                "(a mirrored mount, or one axis with the wrong sign), not a rotation"
            )

    @property
    def K(self) -> np.ndarray:
        """Intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def has_distortion(self) -> bool:
        return any(k != 0.0 for k in self.distortion.tolist())

    def world_to_camera(self, pose: np.ndarray, points_w: np.ndarray) -> np.ndarray:
        """Camera coordinates of world points ``points_w`` (n, 3) seen from ``pose``."""
        pose = np.asarray(pose, float)
        R_wr = euler_zyx_to_matrix(pose[3], pose[4], pose[5])
        p_r = (np.asarray(points_w, float) - pose[:3]) @ R_wr  # = R_wr^T (p_w - t)
        return (p_r - self.t_rc) @ self.R_rc  # = R_rc^T (p_r - t_rc)

    def distort(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Apply Brown-Conrady distortion to normalized coordinates."""
        k1, k2, p1, p2, k3 = self.distortion
        r2 = a * a + b * b
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        ad = a * radial + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a)
        bd = b * radial + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b
        return ad, bd

    def project_camera(self, p_c: np.ndarray) -> np.ndarray:
        """Pixels (n, 2) of camera-frame points (n, 3); NaN where ``Z <= 0``."""
        p_c = np.atleast_2d(np.asarray(p_c, float))
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            a = p_c[:, 0] / p_c[:, 2]
            b = p_c[:, 1] / p_c[:, 2]
            ad, bd = self.distort(a, b)  # inf/NaN rows (Z = 0) are masked below
        uv = np.column_stack([self.fx * ad + self.cx, self.fy * bd + self.cy])
        uv[p_c[:, 2] <= 0.0] = np.nan
        return uv

    def project(self, pose: np.ndarray, points_w: np.ndarray) -> np.ndarray:
        """Pixels (n, 2) of world points seen from ``pose``; NaN behind the camera."""
        return self.project_camera(self.world_to_camera(pose, points_w))

    def in_image(self, uv: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Mask of pixels inside the image (``margin`` pixels from the border)."""
        u, v = uv[:, 0], uv[:, 1]
        ok = np.isfinite(u) & np.isfinite(v)
        return (
            ok
            & (u >= -0.5 + margin)
            & (u <= self.width - 0.5 - margin)
            & (v >= -0.5 + margin)
            & (v <= self.height - 0.5 - margin)
        )

    def camera_pose_world(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World->camera rotation and translation (``rvec`` input for OpenCV)."""
        pose = np.asarray(pose, float)
        R_wr = euler_zyx_to_matrix(pose[3], pose[4], pose[5])
        R_wc = R_wr @ self.R_rc
        c_w = R_wr @ self.t_rc + pose[:3]
        R_cw = R_wc.T
        return R_cw, -R_cw @ c_w


# ----------------------------------------------------------------------------
# Pixels <-> normalized coordinates (measurement side: floating point, not guaranteed)
# ----------------------------------------------------------------------------


def undistort_normalized(
    camera: Camera, ad: np.ndarray, bd: np.ndarray, iterations: int = 50
) -> tuple[np.ndarray, np.ndarray]:
    """Invert the Brown-Conrady distortion by Newton's method.

    Parameters
    ----------
    camera : Camera
    ad, bd : ndarray
        Distorted normalized coordinates ``((u - cx) / fx, (v - cy) / fy)``.
    iterations : int
        Largest number of Newton steps (stops at a 1e-14 residual).

    Returns
    -------
    a, b : ndarray
        Undistorted normalized coordinates with ``distort(a, b) = (ad, bd)``
        to about 1e-12 inside the model's monotone domain.
    """
    ad = np.asarray(ad, float)
    bd = np.asarray(bd, float)
    if not camera.has_distortion:
        return ad.copy(), bd.copy()
    k1, k2, p1, p2, k3 = camera.distortion
    a, b = ad.copy(), bd.copy()
    for _ in range(iterations):
        r2 = a * a + b * b
        rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        drad = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
        fa, fb = camera.distort(a, b)
        ra, rb = fa - ad, fb - bd
        if np.all(np.abs(ra) <= 1e-14) and np.all(np.abs(rb) <= 1e-14):
            break
        j11 = rad + 2.0 * a * a * drad + 2.0 * p1 * b + 6.0 * p2 * a
        j12 = 2.0 * a * b * drad + 2.0 * p1 * a + 2.0 * p2 * b
        j21 = 2.0 * a * b * drad + 2.0 * p1 * a + 2.0 * p2 * b
        j22 = rad + 2.0 * b * b * drad + 6.0 * p1 * b + 2.0 * p2 * a
        det = j11 * j22 - j12 * j21
        a = a - (j22 * ra - j12 * rb) / det
        b = b - (-j21 * ra + j11 * rb) / det
    return a, b


def pixels_to_normalized(camera: Camera, uv: np.ndarray) -> np.ndarray:
    """Undistorted normalized coordinates ``(n, 2)`` of pixels ``uv`` ``(n, 2)``."""
    uv = np.atleast_2d(np.asarray(uv, float))
    a, b = undistort_normalized(
        camera, (uv[:, 0] - camera.cx) / camera.fx, (uv[:, 1] - camera.cy) / camera.fy
    )
    return np.column_stack([a, b])


def normalized_to_pixels(camera: Camera, ab: np.ndarray) -> np.ndarray:
    """Pixels ``(n, 2)`` of undistorted normalized coordinates (distortion applied)."""
    ab = np.atleast_2d(np.asarray(ab, float))
    ad, bd = camera.distort(ab[:, 0], ab[:, 1])
    return np.column_stack([camera.fx * ad + camera.cx, camera.fy * bd + camera.cy])
