"""Camera geometry against OpenCV and SciPy (independent implementations)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ivpose.model.camera import (
    R_FORWARD,
    Camera,
    euler_zyx_to_matrix,
    matrix_to_euler_zyx,
)


def _random_camera(rng: np.random.Generator, distorted: bool, tilted: bool) -> Camera:
    dist = np.zeros(5)
    if distorted:
        dist = np.array(
            [
                rng.uniform(-0.4, 0.2),
                rng.uniform(-0.1, 0.15),
                rng.uniform(-2e-3, 2e-3),
                rng.uniform(-2e-3, 2e-3),
                rng.uniform(-0.02, 0.02),
            ]
        )
    R_rc = R_FORWARD
    t_rc = np.zeros(3)
    if tilted:
        tilt = Rotation.from_euler("ZYX", rng.uniform(-0.4, 0.4, 3)).as_matrix()
        R_rc = tilt @ R_FORWARD
        t_rc = rng.uniform(-0.2, 0.2, 3)
    return Camera(
        width=int(rng.integers(320, 1280)),
        height=int(rng.integers(240, 960)),
        fx=rng.uniform(300.0, 1000.0),
        fy=rng.uniform(300.0, 1000.0),
        cx=rng.uniform(150.0, 500.0),
        cy=rng.uniform(100.0, 400.0),
        distortion=dist,
        R_rc=R_rc,
        t_rc=t_rc,
    )


def _random_pose(rng: np.random.Generator) -> np.ndarray:
    return np.concatenate(
        [
            rng.uniform(-10.0, 10.0, 3),
            rng.uniform(-0.5, 0.5, 2),
            [rng.uniform(-np.pi, np.pi)],
        ]
    )


def _points_in_front(rng: np.random.Generator, cam: Camera, pose: np.ndarray, n: int) -> np.ndarray:
    """World points 0.5-20 m in front of the camera, within ±0.8 normalized units."""
    Z = rng.uniform(0.5, 20.0, n)
    ab = rng.uniform(-0.8, 0.8, (n, 2))
    p_c = np.column_stack([ab * Z[:, None], Z])
    R_wr = euler_zyx_to_matrix(*pose[3:])
    p_r = p_c @ cam.R_rc.T + cam.t_rc
    return p_r @ R_wr.T + pose[:3]


@pytest.mark.parametrize("distorted", [False, True])
@pytest.mark.parametrize("tilted", [False, True])
def test_project_matches_opencv(distorted: bool, tilted: bool) -> None:
    rng = np.random.default_rng(1000 + 2 * distorted + tilted)
    for _ in range(50):
        cam = _random_camera(rng, distorted, tilted)
        pose = _random_pose(rng)
        pts = _points_in_front(rng, cam, pose, 40)
        R_cw, t_cw = cam.camera_pose_world(pose)
        rvec, _ = cv2.Rodrigues(R_cw)
        ref, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), rvec, t_cw, cam.K, cam.distortion)
        ref = ref.reshape(-1, 2)
        ours = cam.project(pose, pts)
        np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def test_camera_pose_world_is_world_to_camera() -> None:
    rng = np.random.default_rng(7)
    for _ in range(50):
        cam = _random_camera(rng, False, True)
        pose = _random_pose(rng)
        pts = rng.uniform(-20.0, 20.0, (10, 3))
        R_cw, t_cw = cam.camera_pose_world(pose)
        np.testing.assert_allclose(pts @ R_cw.T + t_cw, cam.world_to_camera(pose, pts), atol=1e-12)
        # camera centre maps to the origin
        c_w = -R_cw.T @ t_cw
        np.testing.assert_allclose(cam.world_to_camera(pose, c_w[None]), 0.0, atol=1e-12)


def test_behind_camera_is_nan() -> None:
    cam = Camera(640, 480, 600.0, 600.0, 319.5, 239.5)
    pose = np.zeros(6)
    # forward camera: the optical axis is the robot's +x
    uv = cam.project(pose, np.array([[5.0, 0.0, 0.0], [-5.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))
    np.testing.assert_allclose(uv[0], [319.5, 239.5])
    assert np.all(np.isnan(uv[1])) and np.all(np.isnan(uv[2]))


def test_forward_camera_axes() -> None:
    """Spec: camera x right (robot -y), y down (robot -z), z forward (robot +x)."""
    cam = Camera(640, 480, 600.0, 600.0, 319.5, 239.5)
    uv = cam.project(np.zeros(6), np.array([[5.0, -1.0, 0.0], [5.0, 0.0, -1.0]]))
    assert uv[0, 0] > cam.cx and abs(uv[0, 1] - cam.cy) < 1e-9  # right
    assert uv[1, 1] > cam.cy and abs(uv[1, 0] - cam.cx) < 1e-9  # down


def test_euler_matches_scipy() -> None:
    rng = np.random.default_rng(3)
    for _ in range(500):
        roll, yaw = rng.uniform(-np.pi, np.pi, 2)
        pitch = rng.uniform(-np.pi / 2, np.pi / 2)
        ref = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
        R = euler_zyx_to_matrix(roll, pitch, yaw)
        np.testing.assert_allclose(R, ref, atol=1e-14)
        back = matrix_to_euler_zyx(R)
        np.testing.assert_allclose(back, [roll, pitch, yaw], atol=1e-9)


def test_camera_rejects_non_rotation() -> None:
    with pytest.raises(ValueError):
        Camera(640, 480, 600.0, 600.0, 319.5, 239.5, R_rc=2.0 * np.eye(3))
