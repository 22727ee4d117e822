"""Scenario simulator: a quadrotor flight like section V of Kenmogne et al. 2017.

The flight is defined analytically (smooth minimum-snap steps plus a gentle
hover wobble), so the true pose, body velocity and body rates are exact at
any time and satisfy the kinematics of the spec by construction:

* ``v_b = R_wr^T dp/dt``;
* ``w_b`` is the inverse of the Z-Y-X Euler-rate relation applied to the
  analytic Euler rates;
* roll and pitch tilt the thrust along the acceleration (a quadrotor).

Sensors are sampled from that truth and perturbed inside their bounds
(see ``docs/dataset-format.md``, "How the simulator draws its noise").
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ivpose.model.angles import wrap_angle
from ivpose.model.bounds import Bounds
from ivpose.model.camera import R_FORWARD, Camera, euler_zyx_to_matrix
from ivpose.model.flight import Dataset
from ivpose.model.markers import Marker, MarkerSet, marker_axes

G = 9.81
#: Length of the paper flight (s) and its number of image frames.
PAPER_DURATION = 77.0
PAPER_FRAMES = 545
#: Fraction of a bound the ordinary sensor errors stay within.
NOISE_FRACTION = 0.8
#: Standard deviation of the in-bound tracking error (truncated Gaussian), pixels.
TRACKING_SIGMA = 1.5
#: A landmark is detected only this many pixels inside the image border.
IMAGE_MARGIN = 10.0
ALTITUDE_BOUNDS = (0.001, 0.01, 0.05, 0.1)
#: Landmark faces (squares or markers) look horizontally at this (x, y) point: the start.
FACING = (0.0, 0.0)
#: ``--markers`` kinds and their ``cv2.aruco`` dictionaries.
MARKER_KINDS = {"aruco": "DICT_4X4_50", "apriltag": "DICT_APRILTAG_36h11"}
#: Side of the simulated markers (m, outer edge of the black border), as the squares.
MARKER_SIDE = 0.20

_SENSOR_MS = 10  # 100 Hz sensors
_DEG = np.pi / 180.0

# ----------------------------------------------------------------------------
# Smooth analytic signals: arrays (4, n) of value and first three derivatives
# ----------------------------------------------------------------------------

#: Minimum-snap step 0 -> 1 on [0, 1]: zero velocity, acceleration and jerk at both ends.
_STEP = np.polynomial.Polynomial([0, 0, 0, 0, 35, -84, 70, -20])
_STEP_DERIVS = [_STEP.deriv(k) for k in range(4)]


def _steps(t: np.ndarray, base: float, steps: tuple[tuple[float, float, float], ...]):
    """Sum of minimum-snap steps ``(t0, t1, delta)`` on top of ``base``."""
    out = np.zeros((4, t.size))
    out[0] = base
    for t0, t1, delta in steps:
        span = t1 - t0
        tau = np.clip((t - t0) / span, 0.0, 1.0)
        for k in range(4):
            out[k] += delta * _STEP_DERIVS[k](tau) / span**k
    return out


def _sines(t: np.ndarray, terms: tuple[tuple[float, float, float], ...]) -> np.ndarray:
    """Sum of ``a sin(2 pi f t + phase)`` terms ``(a, f, phase)``."""
    out = np.zeros((4, t.size))
    for a, f, phase in terms:
        w = 2.0 * np.pi * f
        arg = w * t + phase
        out += a * np.array(
            [np.sin(arg), w * np.cos(arg), -(w**2) * np.sin(arg), -(w**3) * np.cos(arg)]
        )
    return out


def _product(f: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Derivatives of ``f g`` by the Leibniz rule."""
    binom = ((1,), (1, 1), (1, 2, 1), (1, 3, 3, 1))
    return np.array([sum(c * f[j] * g[k - j] for j, c in enumerate(binom[k])) for k in range(4)])


# ----------------------------------------------------------------------------
# The paper flight
# ----------------------------------------------------------------------------

Z_GROUND = 0.15
Z_HOVER = 1.10
TAKEOFF = (3.0, 8.0)
LANDING = (58.0, 66.0)


@dataclass(frozen=True)
class Flight:
    """Analytic flight plan: minimum-snap steps ``(t0, t1, delta)`` per axis."""

    x: tuple = ((11.0, 18.0, 0.4), (40.0, 50.0, -0.4))
    y: tuple = ((11.0, 18.0, -3.0), (40.0, 50.0, 3.0))
    z: tuple = ((*TAKEOFF, Z_HOVER - Z_GROUND), (*LANDING, Z_GROUND - Z_HOVER))
    yaw: tuple = ((24.0, 34.0, 50.0 * _DEG), (40.0, 50.0, -50.0 * _DEG))
    #: Hover wobble ``(amplitude, frequency, phase)``, faded in/out with take-off/landing.
    wobble_x: tuple = ((0.04, 0.13, 0.3), (0.02, 0.31, 1.1))
    wobble_y: tuple = ((0.03, 0.17, 2.0), (0.015, 0.43, 0.0))
    wobble_z: tuple = ((0.02, 0.23, 0.7),)
    wobble_yaw: tuple = ((0.6 * _DEG, 0.19, 0.4),)


@dataclass
class FlightState:
    """True state at times ``t``: pose ``(n, 6)``, body velocity and rates ``(n, 3)``."""

    t: np.ndarray
    pose: np.ndarray
    v_b: np.ndarray
    w_b: np.ndarray


def _airborne(t: np.ndarray) -> np.ndarray:
    """0 on the ground, 1 in the air, smooth in between."""
    return _steps(t, 0.0, ((*TAKEOFF, 1.0), (*LANDING, -1.0)))


def _position(t: np.ndarray, plan: Flight) -> np.ndarray:
    """Position derivatives ``(4, 3, n)``."""
    env = _airborne(t)
    axes = []
    for base, steps, wob in (
        (0.0, plan.x, plan.wobble_x),
        (0.0, plan.y, plan.wobble_y),
        (Z_GROUND, plan.z, plan.wobble_z),
    ):
        axes.append(_steps(t, base, steps) + _product(env, _sines(t, wob)))
    return np.stack(axes, axis=1)


def _tilt(acc: np.ndarray, jerk: np.ndarray, yaw: np.ndarray, yaw_rate: np.ndarray):
    """Roll, pitch and their rates aligning body ``z`` with ``acc + g e_z``."""
    fx, fy, fz = acc[0], acc[1], acc[2] + G
    dfx, dfy, dfz = jerk
    c, s = np.cos(yaw), np.sin(yaw)
    hx, hy = c * fx + s * fy, -s * fx + c * fy
    dhx = c * dfx + s * dfy + yaw_rate * hy
    dhy = -s * dfx + c * dfy - yaw_rate * hx
    norm = np.sqrt(fx**2 + fy**2 + fz**2)
    dnorm = (fx * dfx + fy * dfy + fz * dfz) / norm
    roll = np.arcsin(-hy / norm)
    droll = -(dhy * norm - hy * dnorm) / norm**2 / np.cos(roll)
    pitch = np.arctan2(hx, fz)
    dpitch = (fz * dhx - hx * dfz) / (hx**2 + fz**2)
    return roll, pitch, droll, dpitch


def body_rates(roll, pitch, droll, dpitch, dyaw) -> np.ndarray:
    """Body rates ``(n, 3)`` from Z-Y-X Euler angles and rates (inverse of the spec relation)."""
    sr, cr, sp, cp = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
    wx = droll - sp * dyaw
    wy = cr * dpitch + sr * cp * dyaw
    wz = -sr * dpitch + cr * cp * dyaw
    return np.column_stack([wx, wy, wz])


def flight_state(t: np.ndarray, plan: Flight | None = None) -> FlightState:
    """Exact true state of the flight at times ``t`` (seconds).

    Parameters
    ----------
    t : ndarray
        Times, any order.
    plan : Flight, optional
        The flight plan (default: the paper flight).
    """
    plan = plan or Flight()
    t = np.asarray(t, float).ravel()
    pos = _position(t, plan)
    yaw = _steps(t, 0.0, plan.yaw) + _product(_airborne(t), _sines(t, plan.wobble_yaw))
    roll, pitch, droll, dpitch = _tilt(pos[2], pos[3], yaw[0], yaw[1])
    pose = np.column_stack([pos[0].T, roll, pitch, yaw[0]])
    R = euler_zyx_to_matrix(roll, pitch, yaw[0])  # (3, 3, n)
    v_b = np.einsum("jin,jn->ni", R, pos[1])  # R_wr^T dp/dt
    w_b = body_rates(roll, pitch, droll, dpitch, yaw[1])
    return FlightState(t=t, pose=pose, v_b=v_b, w_b=w_b)


# ----------------------------------------------------------------------------
# Scenarios
# ----------------------------------------------------------------------------


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


PAPER_CAMERA = Camera(
    width=640, height=480, fx=600.0, fy=600.0, cx=319.5, cy=239.5,
    distortion=np.zeros(5), R_rc=R_FORWARD, t_rc=np.array([0.10, 0.0, -0.05]),
)  # fmt: skip

#: Tilted (8 deg down, 3 deg left), offset camera with barrel distortion.
DISTORTED_CAMERA = Camera(
    width=752, height=480, fx=460.0, fy=458.0, cx=371.2, cy=243.9,
    distortion=np.array([-0.28, 0.075, 0.0008, -0.0004, 0.0]),
    R_rc=_rot_z(3.0 * _DEG) @ _rot_y(8.0 * _DEG) @ R_FORWARD,
    t_rc=np.array([0.12, 0.03, -0.06]),
)  # fmt: skip

#: Centres of the 20 cm squares on the six cubes, 3-6 m in front of the start.
PAPER_LANDMARKS = (
    (3.1, -0.6, 0.85),
    (3.7, -1.6, 0.30),
    (4.2, 0.7, 1.45),
    (4.8, -0.9, 0.10),
    (5.4, -2.3, 0.70),
    (5.9, -0.2, 1.20),
)

DISTORTED_LANDMARKS = PAPER_LANDMARKS + (
    (3.4, 1.4, 0.50),
    (4.5, -3.2, 1.10),
    (5.2, 1.8, 0.25),
    (6.3, -3.6, 0.40),
)

SPARSE_LANDMARKS = ((3.6, -0.8, 0.6), (4.6, 0.5, 1.3), (5.6, -2.4, 0.3))

#: Cameras a scenario's own camera can be swapped for (``simulate(..., camera=NAME)``).
CAMERAS: dict[str, Camera] = {"paper": PAPER_CAMERA, "distorted": DISTORTED_CAMERA}


@dataclass(frozen=True)
class Scenario:
    """What to simulate: camera, true landmarks (ids 1..L) and pixel error model.

    ``pixel_model`` is ``"tracking"`` (truncated Gaussian inside the bound,
    plus out-of-bound outliers at ``outlier_rate`` and bursts) or
    ``"uniform"`` (uniform strictly inside ``uniform_fraction * pixel``).
    """

    description: str
    camera: Camera
    landmarks: tuple
    pixel_model: str = "uniform"
    uniform_fraction: float = 0.9
    outlier_rate: float = 0.0
    fixed_bursts: tuple = ()
    n_random_bursts: int = 0
    detect_prob: float = 1.0
    flight: Flight = field(default_factory=Flight)


SCENARIOS: dict[str, Scenario] = {
    "paper": Scenario(
        "Section V flight: 77 s, 545 frames, six cubes; blob-tracker errors "
        "(98% within 4.5 px, 5-10 px outliers, 20-60 px bursts near 16 s, 20 s and 4 more)",
        PAPER_CAMERA,
        PAPER_LANDMARKS,
        pixel_model="tracking",
        outlier_rate=0.015,
        fixed_bursts=(16.0, 20.0),
        n_random_bursts=4,
    ),
    "paper-hard": Scenario(
        "paper flight, more and longer tracking failures: 5-10 px outliers at rate 0.025; "
        "overlapping 20-60 px bursts (often two landmarks at once, up to ~2 s) near 16, 20, "
        "30 and 45 s, and 8 more bursts",
        PAPER_CAMERA,
        PAPER_LANDMARKS,
        pixel_model="tracking",
        outlier_rate=0.025,
        fixed_bursts=(16.0, 16.4, 16.8, 17.2, 20.0, 20.3, 30.0, 30.4, 30.8, 45.0, 45.3),
        n_random_bursts=8,
    ),
    "paper-clean": Scenario(
        "paper flight, every error strictly inside its bound (pixels uniform in 0.9 x bound)",
        PAPER_CAMERA,
        PAPER_LANDMARKS,
    ),
    "distorted": Scenario(
        "paper flight, tilted offset camera with lens distortion, 10 landmarks, errors in bounds",
        DISTORTED_CAMERA,
        DISTORTED_LANDMARKS,
    ),
    "sparse": Scenario(
        "paper flight, 3 landmarks, each detected with probability 0.6: 0-3 per frame",
        PAPER_CAMERA,
        SPARSE_LANDMARKS,
        detect_prob=0.6,
    ),
}


def paper_bounds(altitude: float = 0.001) -> Bounds:
    """The bounds of section V (altitude selectable, Table II)."""
    return Bounds(
        pixel=4.5, landmark=0.001, altitude=altitude, attitude=0.002, velocity=0.1,
        angular_rate=0.005,
    )  # fmt: skip


# ----------------------------------------------------------------------------
# Simulation
# ----------------------------------------------------------------------------


@dataclass
class SimTruth:
    """Everything true behind a simulated dataset (for tests and diagnostics).

    Attributes
    ----------
    fine : FlightState
        The true state on the 1 kHz grid ``t = 0, 0.001, ...``.
    landmarks : ndarray
        ``(L, 3)`` true landmark positions (dataset order).
    frame_pose : ndarray
        ``(F, 6)`` true pose at each frame time.
    uv_true, uv_error : list of ndarray
        Per frame, ``(k, 2)`` true pixels and measured-minus-true errors of the
        detections, in ``detections.csv`` order.
    """

    fine: FlightState
    landmarks: np.ndarray
    frame_pose: np.ndarray
    uv_true: list
    uv_error: list


@dataclass
class _Clock:
    """All time grids, in integer milliseconds (so unions and lookups are exact)."""

    end: int
    frames: np.ndarray
    grid: np.ndarray  # 100 Hz sensor rows
    sensor: np.ndarray  # grid plus every frame time

    @classmethod
    def make(cls, duration: float) -> _Clock:
        end = int(round(duration * 1000.0))
        k = np.arange(int(end * PAPER_FRAMES / (PAPER_DURATION * 1000.0)) + 2)
        frames = np.round(k * PAPER_DURATION * 1000.0 / PAPER_FRAMES).astype(np.int64)
        frames = frames[frames < end] if end > 0 else frames[:1]
        grid = np.arange(0, end + 1, _SENSOR_MS, dtype=np.int64)
        return cls(end, frames, grid, np.union1d(grid, frames))


def _uniform(rng: np.random.Generator, half: float | np.ndarray, shape) -> np.ndarray:
    """Uniform in ``[-half, half)``, i.e. strictly inside the closed bound."""
    return rng.uniform(-1.0, 1.0, shape) * half


def _truncnorm(rng: np.random.Generator, sigma: float, limit: float, shape) -> np.ndarray:
    """Gaussian ``N(0, sigma)`` redrawn until ``|x| < limit``."""
    x = rng.normal(0.0, sigma, shape)
    bad = np.abs(x) >= limit
    while bad.any():
        x[bad] = rng.normal(0.0, sigma, int(bad.sum()))
        bad = np.abs(x) >= limit
    return x


def _velocity_rows(
    rng: np.random.Generator, fine: FlightState, clock: _Clock, bounds: Bounds
) -> np.ndarray:
    """Velocity rows whose promise holds on the fine grid by construction.

    Each row takes the midrange of the true values over its closed interval
    ``[t_i, t_(i+1)]`` plus noise inside the margin left to ``0.8 * bound``.
    """
    true = np.column_stack([fine.v_b, fine.w_b])
    limit = NOISE_FRACTION * np.array([bounds.velocity] * 3 + [bounds.angular_rate] * 3)
    starts = clock.grid
    hi = np.maximum.reduceat(true, starts, axis=0)
    lo = np.minimum.reduceat(true, starts, axis=0)
    hi[:-1] = np.maximum(hi[:-1], true[starts[1:]])
    lo[:-1] = np.minimum(lo[:-1], true[starts[1:]])
    margin = limit - (hi - lo) / 2.0
    if np.any(margin <= 0.0):
        raise RuntimeError("true velocity varies more than the bound within one 10 ms row")
    meas = (hi + lo) / 2.0 + _uniform(rng, margin, margin.shape)
    if np.any(np.maximum(hi - meas, meas - lo) > limit):
        raise RuntimeError("simulated velocity row violates its bound on the fine grid")
    return np.column_stack([starts / 1000.0, meas])


def _visible(cam: Camera, pose: np.ndarray, landmarks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """True pixels ``(L, 2)`` and the mask of landmarks a tracker could see."""
    p_c = cam.world_to_camera(pose, landmarks)
    uv = cam.project_camera(p_c)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.hypot(p_c[:, 0], p_c[:, 1]) / p_c[:, 2]
    mask = (p_c[:, 2] > 0.1) & (r < 1.5) & cam.in_image(uv, IMAGE_MARGIN)
    return uv, mask


@dataclass
class _Burst:
    t: float
    landmark: int  # index into the landmark list
    frames: list = field(default_factory=list)  # frame indices


def _burst_times(rng: np.random.Generator, sc: Scenario, duration: float) -> list[float]:
    """Fixed burst times plus random ones at least 3 s from each other."""
    times = [t for t in sc.fixed_bursts if t < duration]
    lo, hi = 4.0, min(PAPER_DURATION - 3.0, duration - 1.0)
    for _ in range(sc.n_random_bursts):
        for _try in range(1000):
            t = float(rng.uniform(lo, hi)) if hi > lo else None
            if t is not None and all(abs(t - s) >= 3.0 for s in times):
                times.append(t)
                break
    return sorted(times)


def _toward_centre(cam: Camera, uv: np.ndarray) -> np.ndarray:
    """Signs (2,) moving a pixel toward the image centre."""
    return np.where(uv < np.array([cam.cx, cam.cy]), 1.0, -1.0)


def _big_error(rng, cam: Camera, uv: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Out-of-bound error: one axis in ``[lo, hi)`` px, the other up to half of it."""
    axis = int(rng.integers(2))
    mag = rng.uniform(lo, hi)
    err = np.empty(2)
    err[axis] = mag
    err[1 - axis] = rng.uniform(0.0, 0.5) * mag
    return err * _toward_centre(cam, uv)


def _detect(rng: np.random.Generator, sc: Scenario, frame_pose: np.ndarray, lm: np.ndarray):
    """Per frame: indices of detected landmarks and their true pixels."""
    idx, uvs = [], []
    for pose in frame_pose:
        uv, mask = _visible(sc.camera, pose, lm)
        if sc.detect_prob < 1.0:
            mask &= rng.random(len(lm)) < sc.detect_prob
        sel = np.flatnonzero(mask)
        idx.append(sel)
        uvs.append(uv[sel])
    return idx, uvs


def _plan_bursts(rng, sc: Scenario, duration: float, t_frames: np.ndarray, idx: list) -> list:
    """Place each burst on one landmark for 2-5 consecutive frames that see it."""
    bursts = []
    for tb in _burst_times(rng, sc, duration):
        i0 = int(np.searchsorted(t_frames, tb))
        while i0 < len(idx) and len(idx[i0]) == 0:
            i0 += 1
        if i0 >= len(idx):
            continue
        burst = _Burst(tb, landmark=int(rng.choice(idx[i0])))
        length = int(rng.integers(2, 6))
        i = i0
        while i < len(idx) and len(burst.frames) < length and burst.landmark in idx[i]:
            burst.frames.append(i)
            i += 1
        bursts.append(burst)
    return bursts


def _pixel_errors(rng, sc: Scenario, bounds: Bounds, idx, uvs, bursts) -> list[np.ndarray]:
    """Measured-minus-true pixel errors per frame (see the module docs)."""
    if sc.pixel_model == "uniform":
        return [_uniform(rng, sc.uniform_fraction * bounds.pixel, uv.shape) for uv in uvs]
    errors = [_truncnorm(rng, TRACKING_SIGMA, bounds.pixel, uv.shape) for uv in uvs]
    in_burst = {(i, b.landmark) for b in bursts for i in b.frames}
    for i, (sel, uv) in enumerate(zip(idx, uvs, strict=True)):
        for j, lm_index in enumerate(sel):
            if (i, int(lm_index)) in in_burst:
                errors[i][j] = _big_error(rng, sc.camera, uv[j], 20.0, 60.0)
            elif rng.random() < sc.outlier_rate:
                errors[i][j] = _big_error(rng, sc.camera, uv[j], 5.0, 10.0)
    return errors


def _faults(ds_frames: np.ndarray, t_frames, idx, errors, bounds, bursts, ids) -> list[dict]:
    """Every out-of-bound detection: frame, landmark id, time, error."""
    burst_of = {(i, b.landmark): n for n, b in enumerate(bursts) for i in b.frames}
    out = []
    for i, (sel, err) in enumerate(zip(idx, errors, strict=True)):
        for lm_index, (du, dv) in zip(sel, err, strict=True):
            size = max(abs(du), abs(dv))
            if size <= bounds.pixel:
                continue
            lid = int(ids[lm_index])
            out.append({
                "frame": int(ds_frames[i]), "landmark_id": lid, "t": float(t_frames[i]),
                "du": float(du), "dv": float(dv), "error": float(size),
                "kind": "burst" if (i, int(lm_index)) in burst_of else "outlier",
            })  # fmt: skip
    return out


def _check_args(scenario: str, altitude_bound: float | None, duration: float | None):
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r} (choose from {', '.join(SCENARIOS)})")
    alt = 0.001 if altitude_bound is None else float(altitude_bound)
    if not (np.isfinite(alt) and alt > 0.0):
        raise ValueError(f"altitude bound must be positive, got {altitude_bound!r}")
    dur = PAPER_DURATION if duration is None else float(duration)
    if not (np.isfinite(dur) and dur > 0.0):
        raise ValueError(f"duration must be positive, got {duration!r}")
    return SCENARIOS[scenario], paper_bounds(alt), dur


def _variant(
    sc: Scenario,
    bounds: Bounds,
    pixel_bound: float | None,
    camera: str | None,
    n_landmarks: int | None,
) -> tuple[Scenario, Bounds]:
    """The scenario and bounds with the optional overrides of :func:`simulate_with_truth`."""
    if pixel_bound is not None:
        pixel = float(pixel_bound)
        if not (np.isfinite(pixel) and pixel > 0.0):
            raise ValueError(f"pixel bound must be positive, got {pixel_bound!r}")
        bounds = replace(bounds, pixel=pixel)
    if camera is not None:
        if camera not in CAMERAS:
            raise ValueError(f"unknown camera {camera!r} (choose from {', '.join(CAMERAS)})")
        sc = replace(sc, camera=CAMERAS[camera])
    if n_landmarks is not None:
        n = len(sc.landmarks)
        whole = isinstance(n_landmarks, (int, np.integer)) and not isinstance(n_landmarks, bool)
        if not (whole and 1 <= n_landmarks <= n):
            raise ValueError(f"n_landmarks must be an integer in 1..{n}, got {n_landmarks!r}")
        sc = replace(sc, landmarks=sc.landmarks[: int(n_landmarks)])
    return sc, bounds


def _sensor_rows(rng, fine: FlightState, clock: _Clock, bounds: Bounds):
    """Attitude and altitude rows (100 Hz plus every frame time) and ground truth."""
    t = clock.sensor / 1000.0
    pose = fine.pose[clock.sensor]
    att = pose[:, 3:5] + _uniform(rng, NOISE_FRACTION * bounds.attitude, (len(t), 2))
    alt = pose[:, 2] + _uniform(rng, NOISE_FRACTION * bounds.altitude, len(t))
    truth = np.column_stack([t, pose[:, :3], wrap_angle(pose[:, 3:])])
    return np.column_stack([t, att]), np.column_stack([t, alt]), truth


def _metadata(name, sc, seed, dur, lm, bursts, t_frames, ids, overrides: dict) -> dict:
    """The ``simulation:`` extension block of dataset.yaml (``overrides``: those given)."""
    return {
        "generator": "ivpose.sim.simulate",
        "scenario": name,
        "seed": int(seed),
        "duration": dur,
        "description": sc.description,
        "noise": {
            "sensors": f"uniform in +-{NOISE_FRACTION} x bound (velocity: row midrange + "
            "uniform in the margin left to 0.8 x bound over the row interval)",
            "pixels": (
                f"truncated Gaussian sigma={TRACKING_SIGMA} px inside +-pixel bound; "
                f"outliers 5-10 px with rate {sc.outlier_rate}; bursts of 20-60 px"
                if sc.pixel_model == "tracking"
                else f"uniform in +-{sc.uniform_fraction} x pixel bound"
            ),
        },
        "true_landmarks": [
            {"id": int(i), "x": float(p[0]), "y": float(p[1]), "z": float(p[2])}
            for i, p in zip(ids, lm, strict=True)
        ],
        "bursts": [
            {
                "t": float(t_frames[b.frames[0]]),
                "landmark_id": int(ids[b.landmark]),
                "frames": len(b.frames),
            }
            for b in bursts
            if b.frames
        ],
        **{k: v for k, v in overrides.items() if v is not None},
    }


def facing_normal(p: np.ndarray) -> np.ndarray:
    """Horizontal unit normal of a landmark face at ``p`` that looks at :data:`FACING`."""
    n = np.array([FACING[0] - p[0], FACING[1] - p[1], 0.0])
    length = float(np.linalg.norm(n))
    return n / length if length > 1e-9 else np.array([-1.0, 0.0, 0.0])


def true_markers(points: np.ndarray) -> tuple[Marker, ...]:
    """Marker ``k + 1`` centred on scenario landmark ``k``, upright, facing :data:`FACING`."""
    z_up = np.array([0.0, 0.0, 1.0])
    return tuple(Marker(k + 1, np.array(p, float), facing_normal(p), z_up) for k, p in
                 enumerate(points))  # fmt: skip


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix of ``angle`` about the unit ``axis`` (Rodrigues)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def _measured_markers(rng, markers: tuple[Marker, ...], side: float, bound: float):
    """Nominal markers whose corners lie within ``NOISE_FRACTION * bound`` of the true ones.

    Centre error uniform in ``± 0.5 bound`` per coordinate and a rotation about
    a random axis whose corner displacement is at most ``0.3 bound``: each
    corner coordinate moves by less than ``0.8 bound`` (checked).
    """
    out = []
    radius = side / np.sqrt(2.0)
    for m in markers:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        rot = _rotation(axis, rng.uniform(0.0, 0.3 * bound / radius))
        centre = m.centre + _uniform(rng, 0.5 * bound, 3)
        nominal = Marker(m.id, centre, rot @ m.normal, rot @ m.up)
        if np.abs(nominal.corners(side) - m.corners(side)).max() > NOISE_FRACTION * bound:
            raise RuntimeError("simulated marker geometry error exceeds its bound")
        out.append(nominal)
    return tuple(out)


def _marker_masks(sc: Scenario, frame_pose, idx, uvs, markers: tuple[Marker, ...]):
    """Keep a marker's corners only when all four are seen and its face is turned to the camera."""
    out_idx, out_uv = [], []
    centres = np.array([m.centre for m in markers]).reshape(-1, 3)
    normals = np.array([marker_axes(m.normal, m.up)[2] for m in markers]).reshape(-1, 3)
    for pose, sel, uv in zip(frame_pose, idx, uvs, strict=True):
        cam_w = euler_zyx_to_matrix(*pose[3:]) @ sc.camera.t_rc + pose[:3]
        facing = np.einsum("ij,ij->i", normals, cam_w - centres) > 0.0
        seen = np.zeros(4 * len(markers), bool)
        seen[sel] = True
        whole = seen.reshape(-1, 4).all(axis=1) & facing
        keep = whole[sel // 4]
        out_idx.append(sel[keep])
        out_uv.append(uv[keep])
    return out_idx, out_uv


def simulate_with_truth(
    scenario: str,
    seed: int = 0,
    altitude_bound: float | None = None,
    duration: float | None = None,
    markers: str | None = None,
    *,
    pixel_bound: float | None = None,
    camera: str | None = None,
    n_landmarks: int | None = None,
) -> tuple[Dataset, SimTruth]:
    """Simulate a scenario; return the dataset and the truth behind it.

    Parameters
    ----------
    scenario : str
        A key of :data:`SCENARIOS`.
    seed : int
        Seed of every random draw (same seed, same dataset).
    altitude_bound : float, optional
        Altitude error bound in metres (default 0.001; the paper also uses
        0.01, 0.05 and 0.1).
    duration : float, optional
        Keep only the first ``duration`` seconds of the 77 s flight.
    markers : str, optional
        ``"aruco"`` or ``"apriltag"`` (:data:`MARKER_KINDS`): the scenario's
        landmarks become fiducial markers (ids 1..L, centred on them, facing
        the start, side :data:`MARKER_SIDE`, geometry bound
        ``bounds.landmark``) and the landmarks are their corners.
    pixel_bound : float, optional
        Pixel error bound (default 4.5 px). In-bound errors stay inside it
        (uniform model: within ``uniform_fraction`` of it; tracking model:
        the 1.5 px Gaussian truncated at it); outliers and bursts keep their
        5-10 and 20-60 px, and ``injected_faults`` lists those beyond it.
    camera : str, optional
        A key of :data:`CAMERAS` replacing the scenario's camera.
    n_landmarks : int, optional
        Keep only the scenario's first ``n_landmarks`` landmarks (markers).

    Without the keyword options the dataset is the scenario's, draw for draw.
    """
    sc, bounds, dur = _check_args(scenario, altitude_bound, duration)
    sc, bounds = _variant(sc, bounds, pixel_bound, camera, n_landmarks)
    if markers is not None and markers not in MARKER_KINDS:
        raise ValueError(f"unknown marker kind {markers!r} (choose from {', '.join(MARKER_KINDS)})")
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(7)]
    clock = _Clock.make(dur)
    fine = flight_state(np.arange(clock.end + 1) / 1000.0, sc.flight)
    t_frames = clock.frames / 1000.0
    frame_pose = fine.pose[clock.frames]
    lm = np.array(sc.landmarks, float)
    ids = np.arange(1, len(lm) + 1, dtype=np.int64)
    marker_set = None
    if markers is not None:
        truth_markers = true_markers(lm)
        true_set = MarkerSet(MARKER_KINDS[markers], MARKER_SIDE, bounds.landmark, truth_markers)
        lm, ids = true_set.corner_points(), true_set.corner_ids()
        rng_markers = np.random.default_rng(np.random.SeedSequence([seed, 505]))
        nominal = _measured_markers(rng_markers, truth_markers, MARKER_SIDE, bounds.landmark)
        marker_set = MarkerSet(true_set.dictionary, MARKER_SIDE, bounds.landmark, nominal)
    idx, uv_true = _detect(rngs[0], sc, frame_pose, lm)
    if marker_set is not None:
        idx, uv_true = _marker_masks(sc, frame_pose, idx, uv_true, truth_markers)
    bursts = _plan_bursts(rngs[1], sc, dur, t_frames, idx)
    errors = _pixel_errors(rngs[2], sc, bounds, idx, uv_true, bursts)
    attitude, altitude, truth = _sensor_rows(rngs[3], fine, clock, bounds)
    velocity = _velocity_rows(rngs[4], fine, clock, bounds)
    lm_meas = lm + _uniform(rngs[5], NOISE_FRACTION * bounds.landmark, lm.shape)
    frame_ids = np.arange(len(t_frames), dtype=np.int64)
    overrides = {
        "pixel_bound": None if pixel_bound is None else bounds.pixel,
        "camera": camera,
        "n_landmarks": None if n_landmarks is None else len(sc.landmarks),
    }
    extras = {
        "simulation": _metadata(scenario, sc, seed, dur, lm, bursts, t_frames, ids, overrides),
        "injected_faults": _faults(frame_ids, t_frames, idx, errors, bounds, bursts, ids),
    }
    if marker_set is not None:
        lm_meas = marker_set.corner_points()
        extras["simulation"]["true_markers"] = [
            {"id": m.id, "centre": m.centre.tolist(), "normal": m.normal.tolist(),
             "up": m.up.tolist()}
            for m in truth_markers
        ]  # fmt: skip
    ds = Dataset(
        name=f"sim-{scenario}-seed{seed}",
        camera=sc.camera,
        landmark_ids=ids,
        landmarks=lm_meas,
        bounds=bounds,
        frame_t=t_frames,
        frame_ids=frame_ids,
        detections=[(ids[sel], u + e) for sel, u, e in zip(idx, uv_true, errors, strict=True)],
        attitude=attitude,
        altitude=altitude,
        velocity=velocity,
        groundtruth=truth,
        extras=extras,
        frame_t_text=[f"{ms // 1000}.{ms % 1000:03d}" for ms in clock.frames.tolist()],
        markers=marker_set,
    )
    return ds, SimTruth(fine, lm, frame_pose, uv_true, errors)


def simulate(
    scenario: str,
    seed: int = 0,
    altitude_bound: float | None = None,
    duration: float | None = None,
    markers: str | None = None,
    *,
    pixel_bound: float | None = None,
    camera: str | None = None,
    n_landmarks: int | None = None,
) -> Dataset:
    """Simulate a scenario of :data:`SCENARIOS` (see :func:`simulate_with_truth`)."""
    variant = {"pixel_bound": pixel_bound, "camera": camera, "n_landmarks": n_landmarks}
    return simulate_with_truth(scenario, seed, altitude_bound, duration, markers, **variant)[0]
