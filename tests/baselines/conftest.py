"""Tiny exact synthetic flights for the baseline tests (independent of ivpose.sim.simulate).

The truth is the spec's kinematics integrated with RK4 at 1 ms from body
velocities and rates that are constant over each 10 ms velocity row, so the
velocity rows are exact by construction; pixels are exact
:meth:`Camera.project` values (optionally perturbed), sensors exact.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
import pytest

from ivpose.model.angles import wrap_angle
from ivpose.model.bounds import Bounds
from ivpose.model.camera import R_FORWARD, Camera, euler_rates, euler_zyx_to_matrix
from ivpose.model.flight import Dataset

FORWARD_CAMERA = Camera(
    width=640, height=480, fx=600.0, fy=600.0, cx=319.5, cy=239.5,
    R_rc=R_FORWARD, t_rc=np.array([0.1, 0.0, -0.05]),
)  # fmt: skip


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


#: Tilted (10 deg down, 4 deg left), offset camera with barrel distortion.
DISTORTED_CAMERA = Camera(
    width=752, height=480, fx=460.0, fy=458.0, cx=371.2, cy=243.9,
    distortion=np.array([-0.28, 0.075, 0.0008, -0.0004, 0.01]),
    R_rc=_rot_z(np.radians(4.0)) @ _rot_y(np.radians(10.0)) @ R_FORWARD,
    t_rc=np.array([0.12, 0.03, -0.06]),
)  # fmt: skip

LANDMARKS = np.array(
    [
        [3.1, -0.6, 0.85],
        [3.7, -1.3, 0.30],
        [4.2, 0.7, 1.45],
        [4.8, -0.9, 0.10],
        [5.4, -1.8, 0.70],
        [5.9, -0.2, 1.20],
        [4.5, 1.2, 0.50],
        [6.3, 0.9, 1.70],
    ]
)

START = np.array([0.0, 0.0, 1.0, 0.02, -0.03, 0.1])
EXACT_BOUNDS = Bounds(
    pixel=4.5, landmark=0.001, altitude=0.001, attitude=0.002, velocity=0.1, angular_rate=0.005
)


def body_input(t: float) -> np.ndarray:
    """Smooth body velocity and rates ``(vx, vy, vz, wx, wy, wz)`` at ``t``."""
    return np.array(
        [
            0.3 + 0.1 * np.sin(t),
            0.2 * np.cos(0.7 * t),
            0.05 * np.sin(1.3 * t),
            0.05 * np.sin(t),
            0.04 * np.cos(0.8 * t),
            0.1 * np.sin(0.5 * t),
        ]
    )


def pose_rate(pose: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The spec's kinematics."""
    R = euler_zyx_to_matrix(pose[3], pose[4], pose[5])
    return np.concatenate([R @ u[:3], euler_rates(pose[3], pose[4], u[3:])])


def integrate(pose: np.ndarray, u: np.ndarray, dt: float, n: int) -> np.ndarray:
    """``n`` RK4 steps of ``dt`` with constant input ``u``."""
    x = np.asarray(pose, float).copy()
    for _ in range(n):
        k1 = pose_rate(x, u)
        k2 = pose_rate(x + 0.5 * dt * k1, u)
        k3 = pose_rate(x + 0.5 * dt * k2, u)
        k4 = pose_rate(x + dt * k3, u)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


@functools.lru_cache(maxsize=16)
def _trajectory(duration_ms: int, start: tuple, jump: tuple | None):
    """Rows (ms), true pose per row time and velocity rows (cached: RK4 in Python is slow)."""
    row_ms = 10
    rows = np.arange(0, duration_ms + 1, row_ms)
    pose = np.array(start, float)
    poses = {0: pose.copy()}
    velocity = []
    for t_ms in rows:
        u = body_input(t_ms / 1000.0)
        velocity.append([t_ms / 1000.0, *u])
        if jump is not None and t_ms == jump[0]:
            pose = pose + np.array(jump[1])
            poses[int(t_ms)] = pose.copy()
        if t_ms < rows[-1]:
            pose = integrate(pose, u, 0.001, row_ms)
            poses[int(t_ms) + row_ms] = pose.copy()
    return rows, poses, np.array(velocity)


def build_flight(
    camera: Camera = FORWARD_CAMERA,
    duration_ms: int = 3000,
    frame_ms: int = 140,
    landmarks: np.ndarray = LANDMARKS,
    bounds: Bounds = EXACT_BOUNDS,
    start: np.ndarray = START,
    detections_hook: Callable[[int, np.ndarray, np.ndarray], tuple] | None = None,
    jump: tuple[int, np.ndarray] | None = None,
) -> tuple[Dataset, np.ndarray]:
    """Exact synthetic flight; returns the dataset and the true pose at each frame.

    Parameters
    ----------
    detections_hook : callable, optional
        ``hook(frame_index, ids, uv) -> (ids, uv)`` to drop or corrupt detections.
    jump : (int, ndarray), optional
        ``(t_ms, delta)``: the true pose jumps by ``delta`` at ``t_ms`` (a
        teleport the velocity rows do not show), to provoke divergence.
    """
    jump_key = None if jump is None else (int(jump[0]), tuple(np.asarray(jump[1], float)))
    rows, poses, velocity = _trajectory(int(duration_ms), tuple(np.asarray(start, float)), jump_key)
    frames_ms = np.arange(0, duration_ms, frame_ms)
    truth = np.array([poses[int(t)] for t in frames_ms])
    ids_all = np.arange(1, len(landmarks) + 1)
    detections = []
    for i, p in enumerate(truth):
        uv = camera.project(p, landmarks)
        p_c = camera.world_to_camera(p, landmarks)
        mask = (p_c[:, 2] > 0.1) & camera.in_image(uv, 5.0)
        ids, uv = ids_all[mask], uv[mask]
        if detections_hook is not None:
            ids, uv = detections_hook(i, ids, uv)
        detections.append((np.asarray(ids, np.int64), np.asarray(uv, float).reshape(-1, 2)))
    sens_t = rows / 1000.0
    sens = np.array([poses[int(t)] for t in rows])
    ds = Dataset(
        name="synthetic",
        camera=camera,
        landmark_ids=ids_all.astype(np.int64),
        landmarks=np.asarray(landmarks, float),
        bounds=bounds,
        frame_t=frames_ms / 1000.0,
        frame_ids=np.arange(len(frames_ms), dtype=np.int64),
        detections=detections,
        attitude=np.column_stack([sens_t, sens[:, 3:5]]),
        altitude=np.column_stack([sens_t, sens[:, 2]]),
        velocity=velocity.copy(),
        groundtruth=np.column_stack([sens_t, sens[:, :3], wrap_angle(sens[:, 3:])]),
    )
    return ds, truth


@pytest.fixture
def flight() -> Callable[..., tuple[Dataset, np.ndarray]]:
    """The :func:`build_flight` builder."""
    return build_flight


@pytest.fixture
def cameras() -> dict[str, Camera]:
    """The forward test camera and a tilted, offset, distorted one."""
    return {"forward": FORWARD_CAMERA, "distorted": DISTORTED_CAMERA}


@pytest.fixture
def rk4() -> Callable[[np.ndarray, np.ndarray, float, int], np.ndarray]:
    """The reference integrator :func:`integrate` of the spec kinematics."""
    return integrate
