"""Extended Kalman filter baseline on the 6-DoF pose (the EKF of Table I).

Why our own filter and not ``filterpy``
---------------------------------------
``filterpy`` has had no release since 1.4.5 (2018) and its ``ExtendedKalmanFilter``
only offers one batch ``update(z, HJacobian, Hx)``: it has no per-measurement
gating, no iterated update, no angle wrapping, and its ``predict`` is linear
(``F x + B u``), so the non-linear kinematics, the gated iterated landmark
updates and the PnP re-initialisation below would all be written outside it
anyway. Owning the filter keeps every equation visible and testable (the
reprojection Jacobian is checked against finite differences and
``cv2.projectPoints``).

The hot paths are compiled with Numba (``_*_kernel``): a prediction over
all the velocity rows between two times (:meth:`EKF.propagate`), the gated
iterated update of one frame (:meth:`EKF.update_landmarks`, all its
Gauss-Newton iterations, reprojections, Jacobians, gains and gating in one
call) and the generic update. The hybrid estimate and its smoother run
them ~10^4 times per flight, where per-call numpy on 6x6 to 12x12 matrices
cost more than the arithmetic; the methods are thin wrappers around the
kernels (one implementation of each computation).

Model
-----
State ``x = (x, y, z, roll, pitch, yaw)`` (the pose of the spec), covariance ``P``.

* **Prediction** with the measured body velocity ``v_b`` and rates ``w_b``
  (the spec's kinematics): ``d(x,y,z)/dt = R_wr(roll, pitch, yaw) v_b`` and
  ``(roll, pitch, yaw)' = E(roll, pitch) w_b``. :meth:`EKF.predict` integrates
  one span of constant input with midpoint (RK2) sub-steps of at most
  ``max_step`` and propagates ``P`` with the exact Jacobians of that
  integration. Process noise: the velocity error is bounded over a whole
  velocity row, i.e. it may be a constant offset over the row, so one span
  ``dt`` adds ``Q = Gamma diag(s_v^2, s_w^2) Gamma^T`` with
  ``Gamma = d x(t + dt) / d u ~ blockdiag(R_wr, E) dt``, i.e. a standard
  deviation growing like ``s dt`` (not ``s sqrt(dt)``: that would assume white
  noise inside the row); rows are taken as independent of each other.
* **Updates** at each image epoch, in this order:

  1. altitude, roll and pitch (linear, one 3-D update, not gated: the
     altimeter and the attitude filter are trusted, as the interval method
     trusts them for its prior);
  2. the landmark reprojections, each a 2-D measurement (OpenCV pinhole +
     Brown-Conrady model, analytic Jacobian :func:`reprojection_jacobian`),
     gated one by one: a detection is rejected when its normalised
     innovation squared exceeds the chi-square gate (2 dof, 99 %: 9.21).
     Detections are tested in increasing order of their innovation against
     the prior, so likely outliers are tested last, against the posterior of
     the detections already accepted; that posterior is an *iterated* EKF
     update (Gauss-Newton on the MAP cost, :meth:`EKF.iterated_update`),
     which removes the linearisation bias a plain EKF update leaves after a
     poor initial pose (:meth:`EKF.iterated_update` with ``iterations=1`` is
     the plain EKF update). The landmark position error is included in the
     pixel covariance through ``d uv / d p_w``.
  All updates use the Joseph form; angle innovations and state angles are
  wrapped to ``[-pi, pi)``.

Uniform bound -> standard deviation
-----------------------------------
The dataset gives half-widths ``b`` of bounded errors. A reasonable Gaussian
user takes the standard deviation of the uniform distribution on ``[-b, b]``:
``sigma = b / sqrt(3)``. It is used for pixels, landmark coordinates,
altitude, attitude, velocity and angular rate (:meth:`EKFConfig.from_bounds`).

Initialisation and re-initialisation (no ground truth, ever)
-----------------------------------------------------------
The filter starts at the first frame where RANSAC PnP
(:func:`ivpose.baselines.pnp.solve_frame`) succeeds, with a generous
diagonal covariance (0.5 m, 0.2 rad by default); that frame is then also
updated normally. Frames before it are ``fault`` epochs with no estimate.
Divergence: when ``reinit_after`` (default 3) consecutive frames that have
detections see all of them gated out, the filter is re-initialised from PnP
on the next such frame with at least 4 detections (the epoch carries
``extra["reinit"] = 1``). A non-finite state also triggers a re-initialisation.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from ivpose.baselines.pnp import MIN_POINTS, frame_points, solve_frame
from ivpose.baselines.smallmat import mm, mm6, mm_t, mv, sandwich, sandwich6, solve
from ivpose.model.angles import TWO_PI, wrap_angle
from ivpose.model.bounds import Bounds
from ivpose.model.camera import Camera
from ivpose.model.covariance import covariance_columns
from ivpose.model.epoch import Epoch
from ivpose.model.flight import Dataset

#: Chi-square 99 % quantile with 2 degrees of freedom.
CHI2_2DOF_99 = 9.21
_SQRT3 = math.sqrt(3.0)
_ANGLES = slice(3, 6)
_AXES = ("x", "y", "z", "roll", "pitch", "yaw")


def sigma_from_bound(bound: float) -> float:
    """Standard deviation ``bound / sqrt(3)`` of the uniform law on ``[-bound, bound]``."""
    return float(bound) / _SQRT3


# ----------------------------------------------------------------------------
# Geometry: rotation derivatives, kinematics, reprojection Jacobian
# ----------------------------------------------------------------------------


def kinematics(x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose derivative ``f(x, u)``, its state Jacobian ``A`` and input Jacobian ``G``.

    Parameters
    ----------
    x : ndarray, shape (6,)
        Pose.
    u : ndarray, shape (6,)
        Body velocity ``(vx, vy, vz)`` and rates ``(wx, wy, wz)``.
    """
    return _kinematics_kernel(
        np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(u, dtype=float)
    )


@njit(cache=True)
def _right_rx(M: np.ndarray, cr: float, sr: float, derivative: bool) -> np.ndarray:
    """``M Rx(roll)`` (or ``M dRx/droll``) for a 3x3 ``M``, with ``cr, sr = cos, sin(roll)``."""
    out = np.empty((3, 3))
    for i in range(3):
        if derivative:  # dRx = [[0, 0, 0], [0, -sr, -cr], [0, cr, -sr]]
            out[i, 0] = 0.0
            out[i, 1] = M[i, 2] * cr - M[i, 1] * sr
            out[i, 2] = -M[i, 1] * cr - M[i, 2] * sr
        else:  # Rx = [[1, 0, 0], [0, cr, -sr], [0, sr, cr]]
            out[i, 0] = M[i, 0]
            out[i, 1] = M[i, 1] * cr + M[i, 2] * sr
            out[i, 2] = M[i, 2] * cr - M[i, 1] * sr
    return out


@njit(cache=True)
def _rotations_kernel(roll: float, pitch: float, yaw: float) -> tuple[np.ndarray, ...]:
    """``R_wr = Rz(yaw) Ry(pitch) Rx(roll)`` and its partial derivatives w.r.t. the three angles."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    zy = np.empty((3, 3))  # Rz Ry
    zy[0, 0], zy[0, 1], zy[0, 2] = cy * cp, -sy, cy * sp
    zy[1, 0], zy[1, 1], zy[1, 2] = sy * cp, cy, sy * sp
    zy[2, 0], zy[2, 1], zy[2, 2] = -sp, 0.0, cp
    z_dy = np.empty((3, 3))  # Rz dRy/dpitch
    z_dy[0, 0], z_dy[0, 1], z_dy[0, 2] = -cy * sp, 0.0, cy * cp
    z_dy[1, 0], z_dy[1, 1], z_dy[1, 2] = -sy * sp, 0.0, sy * cp
    z_dy[2, 0], z_dy[2, 1], z_dy[2, 2] = -cp, 0.0, -sp
    dz_y = np.zeros((3, 3))  # dRz/dyaw Ry
    dz_y[0, 0], dz_y[0, 1], dz_y[0, 2] = -sy * cp, -cy, -sy * sp
    dz_y[1, 0], dz_y[1, 1], dz_y[1, 2] = cy * cp, -sy, cy * sp
    return (
        _right_rx(zy, cr, sr, False),
        _right_rx(zy, cr, sr, True),
        _right_rx(z_dy, cr, sr, False),
        _right_rx(dz_y, cr, sr, False),
    )


@njit(cache=True)
def _kinematics_kernel(x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`kinematics` (compiled: :func:`_predict_kernel` calls it twice per sub-step)."""
    cr, sr = math.cos(x[3]), math.sin(x[3])
    cp, sp, tp = math.cos(x[4]), math.sin(x[4]), math.tan(x[4])
    R, dRr, dRp, dRy = _rotations_kernel(x[3], x[4], x[5])
    q = u[4] * sr + u[5] * cr
    dq = u[4] * cr - u[5] * sr
    A = np.zeros((6, 6))
    G = np.zeros((6, 6))
    f = np.empty(6)
    for i in range(3):
        A[i, 3] = dRr[i, 0] * u[0] + dRr[i, 1] * u[1] + dRr[i, 2] * u[2]
        A[i, 4] = dRp[i, 0] * u[0] + dRp[i, 1] * u[1] + dRp[i, 2] * u[2]
        A[i, 5] = dRy[i, 0] * u[0] + dRy[i, 1] * u[1] + dRy[i, 2] * u[2]
        f[i] = R[i, 0] * u[0] + R[i, 1] * u[1] + R[i, 2] * u[2]
        for j in range(3):
            G[i, j] = R[i, j]
    A[3, 3], A[3, 4] = tp * dq, q / cp**2
    A[4, 3] = -q
    A[5, 3], A[5, 4] = dq / cp, q * sp / cp**2
    # E(roll, pitch) = [[1, sr tp, cr tp], [0, cr, -sr], [0, sr / cp, cr / cp]]
    G[3, 3], G[3, 4], G[3, 5] = 1.0, sr * tp, cr * tp
    G[4, 3], G[4, 4], G[4, 5] = 0.0, cr, -sr
    G[5, 3], G[5, 4], G[5, 5] = 0.0, sr / cp, cr / cp
    for i in range(3, 6):
        f[i] = G[i, 3] * u[3] + G[i, 4] * u[4] + G[i, 5] * u[5]
    return f, A, G


@njit(cache=True)
def _predict_kernel(
    x: np.ndarray, P: np.ndarray, u: np.ndarray, dt: float, max_step: float, Q_u: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State (angles not wrapped), covariance and ``F`` after :meth:`EKF.predict`'s sub-steps."""
    n = max(1, math.ceil(dt / max_step - 1e-9))
    h = dt / n
    half = 0.5 * h
    F = np.eye(6)
    gamma = np.zeros((6, 6))
    x = x.copy()
    x_mid = np.empty(6)
    M = np.empty((6, 6))
    for _ in range(n):
        f0, A0, G0 = _kinematics_kernel(x, u)
        for i in range(6):
            x_mid[i] = x[i] + half * f0[i]
        f_mid, A1, G1 = _kinematics_kernel(x_mid, u)
        # exact Jacobians of the midpoint step x + h f(x + h/2 f(x, u), u):
        # Fk = I + h A1 (I + h/2 A0), Gk = h (G1 + h/2 A1 G0)
        for i in range(6):
            for j in range(6):
                M[i, j] = (1.0 if i == j else 0.0) + half * A0[i, j]
        Fk = mm6(A1, M)
        Gk = mm6(A1, G0)
        for i in range(6):
            for j in range(6):
                Fk[i, j] = (1.0 if i == j else 0.0) + h * Fk[i, j]
                Gk[i, j] = h * (G1[i, j] + half * Gk[i, j])
        # an input error constant over the span accumulates as Fk gamma + Gk
        gamma = mm6(Fk, gamma)
        for i in range(6):
            for j in range(6):
                gamma[i, j] += Gk[i, j]
        F = mm6(Fk, F)
        for i in range(6):
            x[i] += h * f_mid[i]
    P = sandwich6(F, P) + sandwich6(gamma, Q_u)
    return x, 0.5 * (P + P.T), F


@njit(cache=True)
def _wrap(a: float) -> float:
    """:func:`~ivpose.model.angles.wrap_angle` of one angle (its formula; Numba cannot call it)."""
    return (a + math.pi) % TWO_PI - math.pi


@njit(cache=True)
def wrap_angles(x: np.ndarray) -> None:
    """Wrap the angle components ``x[3:6]`` of a state in place (compiled; for the smoother too)."""
    for k in range(3, 6):
        x[k] = _wrap(x[k])


@njit(cache=True)
def _predict_span_kernel(
    x: np.ndarray, P: np.ndarray, u: np.ndarray, dt: float, max_step: float, Q_u: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:meth:`EKF.predict` of one span: new ``x`` (angles wrapped), ``P`` and ``F``."""
    if dt <= 0.0:
        return x.copy(), P.copy(), np.eye(6)
    x, P, F = _predict_kernel(x, P, u, dt, max_step, Q_u)
    wrap_angles(x)
    return x, P, F


@njit(cache=True)
def _segments_kernel(times: np.ndarray, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
    """Row index and length of each span of :func:`velocity_segments`."""
    n = times.shape[0]
    if not t1 > t0 or n == 0:
        return np.empty(0, np.int64), np.empty(0)
    k = max(0, np.searchsorted(times, t0, side="right") - 1)
    # rows visited: k, then rows starting before t1
    size = min(n - k, max(1, np.searchsorted(times, t1, side="right") - k + 1))
    rows = np.empty(size, np.int64)
    dts = np.empty(size)
    m = 0
    t = t0
    while t < t1:
        end = times[k + 1] if k + 1 < n else math.inf
        stop = min(end, t1)
        if stop > t:
            rows[m] = k
            dts[m] = stop - t
            m += 1
        t = stop
        k += 1
    return rows[:m], dts[:m]


@njit(cache=True)
def propagate_kernel(
    x: np.ndarray,
    P: np.ndarray,
    velocity: np.ndarray,
    t0: float,
    t1: float,
    max_step: float,
    Q_u: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:meth:`EKF.propagate`: one :func:`_predict_span_kernel` per velocity span of ``[t0, t1)``."""
    rows, dts = _segments_kernel(velocity[:, 0], t0, t1)
    x, P = x.copy(), P.copy()
    F = np.eye(6)
    for m in range(rows.shape[0]):
        u = np.ascontiguousarray(velocity[rows[m], 1:])
        x, P, F_span = _predict_span_kernel(x, P, u, dts[m], max_step, Q_u)
        F = mm6(F_span, F)
    return x, P, F


@njit(cache=True, error_model="numpy")
def _pixel_kernel(
    p_c: np.ndarray, fx: float, fy: float, cx: float, cy: float, dist: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`pixel_jacobian`'s formulas, compiled (IEEE results at ``Z = 0``, no exception)."""
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    n = p_c.shape[0]
    uv = np.empty((n, 2))
    J = np.empty((n, 2, 3))
    for i in range(n):
        iz = 1.0 / p_c[i, 2]
        a, b = p_c[i, 0] * iz, p_c[i, 1] * iz
        r2 = a * a + b * b
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        d_radial = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3)  # d radial / d r2
        ad = a * radial + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a)
        bd = b * radial + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b
        # d(a', b') / d(a, b)
        dad_da = radial + 2.0 * a * a * d_radial + 2.0 * p1 * b + 6.0 * p2 * a
        cross = 2.0 * a * b * d_radial + 2.0 * p1 * a + 2.0 * p2 * b  # da'/db = db'/da
        dbd_db = radial + 2.0 * b * b * d_radial + 6.0 * p1 * b + 2.0 * p2 * a
        # chain with d(a, b) / d(X, Y, Z) = [[1/Z, 0, -a/Z], [0, 1/Z, -b/Z]] and the focal lengths
        J[i, 0, 0] = fx * dad_da * iz
        J[i, 0, 1] = fx * cross * iz
        J[i, 0, 2] = -fx * (dad_da * a + cross * b) * iz
        J[i, 1, 0] = fy * cross * iz
        J[i, 1, 1] = fy * dbd_db * iz
        J[i, 1, 2] = -fy * (cross * a + dbd_db * b) * iz
        uv[i, 0] = fx * ad + cx
        uv[i, 1] = fy * bd + cy
    return uv, J


@njit(cache=True, error_model="numpy")
def _reprojection_kernel(
    pose: np.ndarray,
    pts: np.ndarray,
    R_rc: np.ndarray,
    t_rc: np.ndarray,
    intrinsics: np.ndarray,
    dist: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`reprojection_jacobian`, compiled (``intrinsics = (fx, fy, cx, cy)``)."""
    R, dRr, dRp, dRy = _rotations_kernel(pose[3], pose[4], pose[5])
    n = pts.shape[0]
    d = np.empty((n, 3))
    for i in range(n):
        for a in range(3):
            d[i, a] = pts[i, a] - pose[a]
    p_c = mm(mm(d, R) - t_rc, R_rc)  # R_cr (R^T d - t_rc)
    uv, J_c = _pixel_kernel(p_c, intrinsics[0], intrinsics[1], intrinsics[2], intrinsics[3], dist)
    M = mm(np.ascontiguousarray(R_rc.T), np.ascontiguousarray(R.T))  # d p_c / d p_w
    J_pose = np.empty((n, 2, 6))
    J_point = np.empty((n, 2, 3))
    dpc = np.empty((3, 6))
    dpc[:, 0:3] = -M
    w = np.empty(3)
    for i in range(n):
        for col, dR in ((3, dRr), (4, dRp), (5, dRy)):
            for b in range(3):  # d^T dR
                w[b] = d[i, 0] * dR[0, b] + d[i, 1] * dR[1, b] + d[i, 2] * dR[2, b]
            for c in range(3):  # R_cr dR^T d
                dpc[c, col] = w[0] * R_rc[0, c] + w[1] * R_rc[1, c] + w[2] * R_rc[2, c]
        for r in range(2):  # J_c[i] @ dpc and J_c[i] @ M
            for j in range(6):
                J_pose[i, r, j] = J_c[i, r, 0] * dpc[0, j] + J_c[i, r, 1] * dpc[1, j]
                J_pose[i, r, j] += J_c[i, r, 2] * dpc[2, j]
            for j in range(3):
                J_point[i, r, j] = J_c[i, r, 0] * M[0, j] + J_c[i, r, 1] * M[1, j]
                J_point[i, r, j] += J_c[i, r, 2] * M[2, j]
    return uv, J_pose, J_point, p_c[:, 2].copy()


@njit(cache=True, error_model="numpy")
def _pixel_covariance_kernel(
    J_point: np.ndarray, var_pixel: float, var_landmark: float
) -> np.ndarray:
    """``(n, 2, 2)`` pixel covariances ``var_pixel I + var_landmark J_point J_point^T``."""
    n = J_point.shape[0]
    out = np.empty((n, 2, 2))
    for i in range(n):
        for a in range(2):
            for b in range(2):
                s = J_point[i, a, 0] * J_point[i, b, 0]
                s += J_point[i, a, 1] * J_point[i, b, 1]
                s += J_point[i, a, 2] * J_point[i, b, 2]
                out[i, a, b] = var_landmark * s + (var_pixel if a == b else 0.0)
    return out


@njit(cache=True, error_model="numpy")
def _update_kernel(
    x: np.ndarray, P: np.ndarray, y: np.ndarray, H: np.ndarray, R: np.ndarray, gate: float
) -> tuple[bool, float, np.ndarray, np.ndarray]:
    """:meth:`EKF.update`: ``(accepted, nis, x, P)`` (``x``, ``P`` unchanged when rejected)."""
    S = sandwich(H, P) + R
    if not (np.all(np.isfinite(S)) and np.all(np.isfinite(y))):
        return False, np.nan, x, P
    m = y.shape[0]
    ok, S_inv_y = solve(S, y.reshape(m, 1))
    if not ok:
        return False, np.inf, x, P
    nis = 0.0
    for i in range(m):
        nis += y[i] * S_inv_y[i, 0]
    if not np.isfinite(nis) or nis > gate:
        return False, nis, x, P
    K = np.ascontiguousarray(solve(S, mm(H, P))[1].T)  # P H^T S^-1 (S, P symmetric)
    x_new = x + mv(K, y)
    wrap_angles(x_new)
    IKH = np.eye(6) - mm(K, H)
    P_new = sandwich(IKH, P) + sandwich(K, R)  # Joseph form
    return True, nis, x_new, 0.5 * (P_new + P_new.T)


@njit(cache=True, error_model="numpy")
def _sensors_kernel(
    x: np.ndarray, P: np.ndarray, values: np.ndarray, used: np.ndarray, var: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`EKF.update_sensors`: rows ``z, roll, pitch`` (where ``used``) of one update."""
    m = int(used.sum())
    y = np.empty(m)
    H = np.zeros((m, 6))
    R = np.zeros((m, m))
    r = 0
    for k in range(3):
        if used[k]:
            d = values[k] - x[2 + k]
            y[r] = d if k == 0 else _wrap(d)  # z, then the angles roll and pitch
            H[r, 2 + k] = 1.0
            R[r, r] = var[k]
            r += 1
    _, _, x, P = _update_kernel(x, P, y, H, R, np.inf)
    return x, P


@njit(cache=True)
def _healthy_kernel(x: np.ndarray, P: np.ndarray) -> bool:
    """:attr:`EKF.healthy`."""
    for i in range(6):
        if not (np.isfinite(x[i]) and P[i, i] > 0.0):
            return False
        for j in range(6):
            if not np.isfinite(P[i, j]):
                return False
    return True


@njit(cache=True, error_model="numpy")
def _nis_kernel(
    x: np.ndarray,
    P: np.ndarray,
    pts: np.ndarray,
    uv: np.ndarray,
    R_rc: np.ndarray,
    t_rc: np.ndarray,
    intrinsics: np.ndarray,
    dist: np.ndarray,
    var_pixel: float,
    var_landmark: float,
) -> np.ndarray:
    """Normalised innovations squared ``(n,)`` of detections at ``(x, P)`` (inf if behind)."""
    pred, J, J_point, depth = _reprojection_kernel(x, pts, R_rc, t_rc, intrinsics, dist)
    C = _pixel_covariance_kernel(J_point, var_pixel, var_landmark)
    nis = np.full(pts.shape[0], np.inf)
    for i in range(pts.shape[0]):
        y = uv[i] - pred[i]
        if not (depth[i] > 1e-6 and np.isfinite(y[0]) and np.isfinite(y[1])):
            continue
        S = sandwich(J[i], P) + C[i]
        nis[i] = _quadratic_2x2(S, y)
    return nis


@njit(cache=True, error_model="numpy")
def _quadratic_2x2(S: np.ndarray, y: np.ndarray) -> float:
    """``y^T S^-1 y`` for a 2x2 ``S`` (Gaussian elimination, partial pivoting; inf if singular)."""
    i, j = (0, 1) if abs(S[0, 0]) >= abs(S[1, 0]) else (1, 0)
    if S[i, 0] == 0.0:
        return np.inf
    m = S[j, 0] / S[i, 0]
    u = S[j, 1] - m * S[i, 1]
    if u == 0.0:
        return np.inf
    s1 = (y[j] - m * y[i]) / u
    s0 = (y[i] - S[i, 1] * s1) / S[i, 0]
    return y[0] * s0 + y[1] * s1


@njit(cache=True, error_model="numpy")
def _iterated_kernel(
    x0: np.ndarray,
    P0: np.ndarray,
    start: np.ndarray,
    pts: np.ndarray,
    uv: np.ndarray,
    R_rc: np.ndarray,
    t_rc: np.ndarray,
    intrinsics: np.ndarray,
    dist: np.ndarray,
    var_pixel: float,
    var_landmark: float,
    iterations: int,
    tol: float,
) -> tuple[bool, np.ndarray, np.ndarray]:
    """:meth:`EKF.iterated_update`: ``(ok, x, P)`` (``ok`` False: behind the camera, singular)."""
    n = pts.shape[0]
    m = 2 * n
    x = start.copy()
    H = np.empty((m, 6))
    R = np.zeros((m, m))  # block diagonal: pixel covariance of each detection
    K = np.zeros((6, m))
    for _ in range(max(1, iterations)):
        pred, J, J_point, depth = _reprojection_kernel(x, pts, R_rc, t_rc, intrinsics, dist)
        for i in range(n):
            if depth[i] <= 1e-6 or not (np.isfinite(pred[i, 0]) and np.isfinite(pred[i, 1])):
                return False, x0.copy(), P0.copy()
        C = _pixel_covariance_kernel(J_point, var_pixel, var_landmark)
        for i in range(n):
            for a in range(2):
                H[2 * i + a] = J[i, a]
                R[2 * i + a, 2 * i : 2 * i + 2] = C[i, a]
        dx = x - x0
        wrap_angles(dx)
        y = (uv - pred).reshape(m) + mv(H, dx)
        HP = mm(H, P0)
        S = mm_t(HP, H) + R
        if not np.all(np.isfinite(S)):
            return False, x0.copy(), P0.copy()
        ok, S_inv_HP = solve(S, HP)
        if not ok:
            return False, x0.copy(), P0.copy()
        K = np.ascontiguousarray(S_inv_HP.T)
        x_new = x0 + mv(K, y)
        wrap_angles(x_new)
        step = x_new - x
        wrap_angles(step)
        x = x_new
        if np.max(np.abs(step)) < tol:
            break
    IKH = np.eye(6) - mm(K, H)
    P = sandwich(IKH, P0) + sandwich(K, R)
    return True, x, 0.5 * (P + P.T)


@njit(cache=True, error_model="numpy")
def _landmarks_kernel(
    x0: np.ndarray,
    P0: np.ndarray,
    pts: np.ndarray,
    uv: np.ndarray,
    R_rc: np.ndarray,
    t_rc: np.ndarray,
    intrinsics: np.ndarray,
    dist: np.ndarray,
    var_pixel: float,
    var_landmark: float,
    gate: float,
    iterations: int,
    tol: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:meth:`EKF.update_landmarks`: ``(accepted, nis, x, P)``."""
    cam = (R_rc, t_rc, intrinsics, dist)
    k = pts.shape[0]
    prior_nis = _nis_kernel(x0, P0, pts, uv, *cam, var_pixel, var_landmark)
    accepted = np.zeros(k, np.bool_)
    nis = np.full(k, np.inf)
    x, P = x0.copy(), P0.copy()
    for j in np.argsort(prior_nis, kind="mergesort"):  # stable, as numpy's "stable"
        nis[j] = _nis_kernel(x, P, pts[j : j + 1], uv[j : j + 1], *cam, var_pixel, var_landmark)[0]
        if not nis[j] <= gate:
            continue
        accepted[j] = True
        ok, x_post, P_post = _iterated_kernel(
            x0, P0, x, pts[accepted], uv[accepted], *cam, var_pixel, var_landmark, iterations, tol
        )
        if not ok:
            accepted[j] = False
            continue
        x, P = x_post, P_post
    return accepted, nis, x, P


def _camera_arrays(camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(R_rc, t_rc, (fx, fy, cx, cy), distortion)`` as the kernels take them."""
    return (
        np.ascontiguousarray(camera.R_rc, dtype=float),
        np.ascontiguousarray(camera.t_rc, dtype=float),
        np.array([camera.fx, camera.fy, camera.cx, camera.cy], float),
        np.ascontiguousarray(camera.distortion, dtype=float),
    )


def pixel_jacobian(camera: Camera, p_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of camera-frame points and their Jacobian w.r.t. the camera coordinates.

    Chain: ``p_c -> (a, b) = (X/Z, Y/Z) -> (a', b')`` (Brown-Conrady) ``-> (u, v)``.

    Parameters
    ----------
    camera : Camera
        Intrinsics and distortion.
    p_c : ndarray, shape (n, 3)
        Points in the camera frame (``Z > 0`` for a meaningful result).

    Returns
    -------
    uv : ndarray, shape (n, 2)
    J : ndarray, shape (n, 2, 3)
        ``d(u, v) / d(X, Y, Z)``.
    """
    p_c = np.ascontiguousarray(np.atleast_2d(np.asarray(p_c, float)))
    return _pixel_kernel(p_c, camera.fx, camera.fy, camera.cx, camera.cy, camera.distortion)


def reprojection_jacobian(
    camera: Camera, pose: np.ndarray, points_w: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Reprojected pixels and their analytic Jacobians w.r.t. the pose and the landmarks.

    Chain: pose -> camera coordinates ``p_c = R_rc^T (R_wr^T (p_w - t) - t_rc)``
    -> normalised -> distorted -> pixels (:func:`pixel_jacobian`), with
    ``d p_c / d t = -R_rc^T R_wr^T`` and
    ``d p_c / d angle = R_rc^T (d R_wr / d angle)^T (p_w - t)``.

    Parameters
    ----------
    camera : Camera
        Intrinsics, distortion and mounting.
    pose : ndarray, shape (6,)
        Robot pose.
    points_w : ndarray, shape (n, 3)
        World points.

    Returns
    -------
    uv : ndarray, shape (n, 2)
        Pixels (as :meth:`Camera.project`, but not NaN behind the camera).
    J_pose : ndarray, shape (n, 2, 6)
        ``d(u, v) / d(x, y, z, roll, pitch, yaw)``.
    J_point : ndarray, shape (n, 2, 3)
        ``d(u, v) / d p_w`` (equals ``-J_pose[:, :, :3]``).
    depth : ndarray, shape (n,)
        ``Z`` of each point in the camera frame.
    """
    pose = np.ascontiguousarray(pose, dtype=float)
    pts = np.ascontiguousarray(np.atleast_2d(np.asarray(points_w, float)))
    return _reprojection_kernel(pose, pts, *_camera_arrays(camera))


# ----------------------------------------------------------------------------
# The filter
# ----------------------------------------------------------------------------


@dataclass(frozen=True)
class EKFConfig:
    """Noise and tuning of the EKF (standard deviations in SI units).

    Build it with :meth:`from_bounds` (``sigma = bound / sqrt(3)``), then
    override fields with :func:`dataclasses.replace` if needed.
    """

    sigma_pixel: float
    sigma_landmark: float
    sigma_altitude: float
    sigma_attitude: float
    sigma_velocity: float
    sigma_rate: float
    #: Chi-square gate of a detection's normalised innovation squared (2 dof).
    gate: float = CHI2_2DOF_99
    #: Initial standard deviations after a PnP (re-)initialisation.
    init_sigma_position: float = 0.5
    init_sigma_angle: float = 0.2
    #: Consecutive frames with every detection gated out before re-initialising.
    reinit_after: int = 3
    #: Gauss-Newton iterations of the landmark update (1: plain EKF) and their tolerance.
    iterations: int = 10
    iteration_tol: float = 1e-9
    #: Longest integration sub-step, s.
    max_step: float = 0.01
    use_altitude: bool = True
    use_attitude: bool = True

    @classmethod
    def from_bounds(cls, bounds: Bounds, **overrides) -> EKFConfig:
        """Standard deviations ``b / sqrt(3)`` of the dataset's uniform bounds ``b``."""
        cfg = cls(
            sigma_pixel=sigma_from_bound(bounds.pixel),
            sigma_landmark=sigma_from_bound(bounds.landmark),
            sigma_altitude=sigma_from_bound(bounds.altitude),
            sigma_attitude=sigma_from_bound(bounds.attitude),
            sigma_velocity=sigma_from_bound(bounds.velocity),
            sigma_rate=sigma_from_bound(bounds.angular_rate),
        )
        return replace(cfg, **overrides)

    def initial_covariance(self) -> np.ndarray:
        """Diagonal ``P0`` used at (re-)initialisation."""
        return np.diag([self.init_sigma_position**2] * 3 + [self.init_sigma_angle**2] * 3)


class EKF:
    """Extended Kalman filter on the pose ``(x, y, z, roll, pitch, yaw)``.

    Parameters
    ----------
    camera : Camera
        The robot's camera (for landmark updates).
    config : EKFConfig
        Noise standard deviations and tuning.
    x0 : ndarray, shape (6,)
        Initial pose.
    P0 : ndarray, shape (6, 6), optional
        Initial covariance (default :meth:`EKFConfig.initial_covariance`).

    Attributes
    ----------
    x : ndarray, shape (6,)
        State estimate (angles in ``[-pi, pi)``).
    P : ndarray, shape (6, 6)
        State covariance.
    """

    def __init__(
        self, camera: Camera, config: EKFConfig, x0: np.ndarray, P0: np.ndarray | None = None
    ) -> None:
        self.camera = camera
        self.config = config
        self.x = np.asarray(x0, float).copy()
        self.x[_ANGLES] = wrap_angle(self.x[_ANGLES])
        self.P = config.initial_covariance() if P0 is None else np.array(P0, float)
        sv, sw = config.sigma_velocity, config.sigma_rate
        self.Q_u = np.diag([sv**2] * 3 + [sw**2] * 3)
        self._camera = _camera_arrays(camera)

    # -- prediction -------------------------------------------------------

    def predict(self, dt: float, u: np.ndarray) -> np.ndarray:
        """Propagate over ``dt`` seconds of constant input ``u = (v_b, w_b)``.

        Midpoint (RK2) sub-steps of at most ``config.max_step``;
        ``P <- F P F^T + Gamma Q_u Gamma^T`` with ``F = d x(t+dt) / d x(t)`` and
        ``Gamma = d x(t+dt) / d u`` the exact Jacobians of the discrete
        integration (``Gamma ~ G dt``: the input error is constant over the span).

        Returns
        -------
        ndarray, shape (6, 6)
            The transition Jacobian ``F`` of the span (the identity when
            ``dt <= 0``), e.g. for a Rauch-Tung-Striebel smoother.
        """
        if dt <= 0.0:
            return np.eye(6)
        u = np.ascontiguousarray(u, dtype=float)
        self.x, self.P, F = _predict_span_kernel(
            self.x, self.P, u, float(dt), self.config.max_step, self.Q_u
        )
        return F

    def propagate(self, velocity: np.ndarray, t0: float, t1: float) -> np.ndarray:
        """:meth:`predict` over each span of :func:`velocity_segments` ``(velocity, t0, t1)``.

        One compiled call for all the spans (the filter and the smoother
        propagate between every pair of epochs).

        Returns
        -------
        ndarray, shape (6, 6)
            The transition Jacobian ``F = d x(t1) / d x(t0)`` (the product of
            the spans'; the identity when there is none).
        """
        velocity = np.ascontiguousarray(velocity, dtype=float).reshape(-1, 7)
        self.x, self.P, F = propagate_kernel(
            self.x, self.P, velocity, float(t0), float(t1), self.config.max_step, self.Q_u
        )
        return F

    # -- generic update ---------------------------------------------------

    def update(
        self,
        y: np.ndarray,
        H: np.ndarray,
        R: np.ndarray,
        gate: float | None = None,
    ) -> tuple[bool, float]:
        """Kalman update with innovation ``y`` and measurement Jacobian ``H``.

        Parameters
        ----------
        y : ndarray, shape (m,)
            Innovation ``z - h(x)`` (angles already wrapped by the caller).
        H : ndarray, shape (m, 6)
            ``d h / d x`` at the current state.
        R : ndarray, shape (m, m)
            Measurement covariance (plus any other uncertainty to add to ``S``).
        gate : float, optional
            Reject the measurement when ``y^T S^-1 y > gate``.

        Returns
        -------
        accepted : bool
        nis : float
            Normalised innovation squared ``y^T S^-1 y`` (inf when ``S`` is
            singular, NaN when it or ``y`` is not finite).
        """
        y = np.ascontiguousarray(np.atleast_1d(np.asarray(y, float)))
        H = np.ascontiguousarray(np.atleast_2d(np.asarray(H, float)))
        R = np.ascontiguousarray(np.broadcast_to(np.asarray(R, float), (len(y), len(y))))
        ok, nis, self.x, self.P = _update_kernel(
            self.x, self.P, y, H, R, math.inf if gate is None else float(gate)
        )
        return bool(ok), float(nis)

    # -- measurement models -----------------------------------------------

    def update_sensors(
        self, z: float | None = None, roll: float | None = None, pitch: float | None = None
    ) -> None:
        """Linear update with measured altitude, roll and pitch (any may be ``None``)."""
        cfg = self.config
        meas = (z, roll, pitch)
        used = np.array([m is not None for m in meas])
        if used.any():
            values = np.array([math.nan if m is None else float(m) for m in meas])
            var = np.array([cfg.sigma_altitude**2, cfg.sigma_attitude**2, cfg.sigma_attitude**2])
            self.x, self.P = _sensors_kernel(self.x, self.P, values, used, var)

    def _variances(self) -> tuple[float, float]:
        """Pixel and landmark-coordinate variances."""
        return self.config.sigma_pixel**2, self.config.sigma_landmark**2

    def _pixel_covariance(self, J_point: np.ndarray) -> np.ndarray:
        """``(n, 2, 2)`` pixel covariances: pixel noise plus the landmark error mapped to pixels."""
        J_point = np.ascontiguousarray(J_point, dtype=float).reshape(-1, 2, 3)
        return _pixel_covariance_kernel(J_point, *self._variances())

    def iterated_update(
        self,
        x0: np.ndarray,
        P0: np.ndarray,
        points_w: np.ndarray,
        uv: np.ndarray,
        start: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Iterated-EKF update of the prior ``(x0, P0)`` with detections (all used, no gating).

        Gauss-Newton on the MAP cost
        ``|x - x0|^2_P0 + sum |uv - h(x)|^2_R``: iterate
        ``x <- x0 + K (uv - h(x) + H (x - x0))`` with ``H = dh/dx`` at ``x``,
        ``K = P0 H^T (H P0 H^T + R)^-1``, from ``start`` (default ``x0``), at most
        ``config.iterations`` times; then ``P = (I - K H) P0 (I - K H)^T + K R K^T``.
        With ``iterations=1`` and ``start=x0`` this is the plain EKF update.

        Returns
        -------
        (x, P) or None
            ``None`` if a landmark falls behind the camera or ``S`` is singular.
        """
        cfg = self.config
        x0 = np.ascontiguousarray(x0, dtype=float)
        start = x0 if start is None else np.ascontiguousarray(start, dtype=float)
        ok, x, P = _iterated_kernel(
            x0, np.ascontiguousarray(P0, dtype=float), start,
            np.ascontiguousarray(points_w, dtype=float).reshape(-1, 3),
            np.ascontiguousarray(uv, dtype=float).reshape(-1, 2),
            *self._camera, *self._variances(), int(cfg.iterations), float(cfg.iteration_tol),
        )  # fmt: skip
        return (x, P) if ok else None

    def update_landmarks(
        self, points_w: np.ndarray, uv: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Gated (iterated) update with the detections of one frame.

        Detections are tested one by one, in increasing order of their
        normalised innovation squared (NIS) against the prior. Each is gated
        (``NIS > config.gate``: rejected) against the posterior of the
        detections accepted so far, and on acceptance the posterior is
        recomputed from the prior with all accepted detections by
        :meth:`iterated_update` (warm-started at the current posterior). The
        end result is the MAP pose of the prior and the accepted detections.

        Parameters
        ----------
        points_w : ndarray, shape (k, 3)
            World positions of the detected landmarks.
        uv : ndarray, shape (k, 2)
            Measured pixels.

        Returns
        -------
        accepted : ndarray of bool, shape (k,)
        nis : ndarray, shape (k,)
            NIS of each detection when it was tested (inf if behind the camera).
        """
        cfg = self.config
        accepted, nis, self.x, self.P = _landmarks_kernel(
            self.x, self.P,
            np.ascontiguousarray(points_w, dtype=float).reshape(-1, 3),
            np.ascontiguousarray(uv, dtype=float).reshape(-1, 2),
            *self._camera, *self._variances(), float(cfg.gate), int(cfg.iterations),
            float(cfg.iteration_tol),
        )  # fmt: skip
        return accepted, nis

    @property
    def healthy(self) -> bool:
        """Finite state and covariance with a positive diagonal."""
        return bool(_healthy_kernel(self.x, self.P))


# ----------------------------------------------------------------------------
# Running on a dataset
# ----------------------------------------------------------------------------


def velocity_segments(
    velocity: np.ndarray, t0: float, t1: float
) -> Iterator[tuple[float, np.ndarray]]:
    """Spans ``(dt, u)`` of constant measured input covering ``[t0, t1)``.

    Row ``i`` of ``velocity`` (``t, vx, vy, vz, wx, wy, wz``) holds over
    ``[t_i, t_(i+1))``, the last row until ``t1``; before the first row the
    first row is used.
    """
    velocity = np.asarray(velocity, float).reshape(-1, 7)
    rows, dts = _segments_kernel(np.ascontiguousarray(velocity[:, 0]), float(t0), float(t1))
    for k, dt in zip(rows, dts, strict=True):
        yield float(dt), velocity[k, 1:]


def run_ekf(
    dataset: Dataset,
    config: EKFConfig | None = None,
    x0: np.ndarray | None = None,
    after_frame: Callable[[int, EKF | None, int], tuple[EKF | None, dict]] | None = None,
) -> list[Epoch]:
    """Run the EKF over a dataset: one ``image`` epoch per frame.

    Parameters
    ----------
    dataset : Dataset
        The flight (its ground truth, if any, is never read).
    config : EKFConfig, optional
        Default :meth:`EKFConfig.from_bounds` of the dataset's bounds.
    x0 : ndarray, shape (6,), optional
        Initial pose at the first frame (covariance
        :meth:`EKFConfig.initial_covariance`), e.g. a surveyed take-off pose.
        Default: PnP at the first frame where it succeeds. Comparisons must
        not pass ground truth here (the tests use it to check convergence).
    after_frame : callable, optional
        ``after_frame(i, ekf, n_gated) -> (ekf, extra)``, called after the
        updates of frame ``i`` with the filter (``None`` while uninitialised)
        and the number of detections its gate rejected in that frame. It may
        change the filter's state, replace it or initialise it (a constrained
        filter: :mod:`ivpose.fusion.hybrid`); ``extra`` is added to the epoch.

    Returns
    -------
    list of Epoch
        ``kind="image"``; ``status="ok"`` with ``estimate`` = the filter state
        after the frame's updates (``lo``/``hi`` ``None``, ``n_boxes`` 0,
        ``n_landmarks`` = accepted detections), or ``status="fault"`` with no
        estimate before the first (re-)initialisation. ``extra``: ``n_gated``
        (detections rejected by the gate), ``reinit`` (1 on the frames where
        the filter was (re-)initialised) and, on ``ok`` epochs, the filter's
        standard deviations ``sd_x ... sd_yaw`` and its covariance
        ``cov_x_x ... cov_yaw_yaw`` (:mod:`ivpose.model.covariance`).
    """
    cfg = EKFConfig.from_bounds(dataset.bounds) if config is None else config
    threshold = 2.0 * dataset.bounds.pixel if dataset.bounds.pixel > 0 else 2.0
    ekf: EKF | None = None
    if x0 is not None and dataset.n_frames:
        ekf = EKF(dataset.camera, cfg, np.asarray(x0, float))
    t_prev = float(dataset.frame_t[0]) if dataset.n_frames else 0.0
    starved = 0  # consecutive frames whose detections were all gated out
    epochs: list[Epoch] = []
    for i in range(dataset.n_frames):
        t, frame = float(dataset.frame_t[i]), int(dataset.frame_ids[i])
        _, pts, uv = frame_points(dataset, i)
        if ekf is not None:
            ekf.propagate(dataset.velocity, t_prev, t)
            if not ekf.healthy:
                ekf = None
        t_prev = t
        reinit = int(i == 0 and ekf is not None)
        need_init = ekf is None or (starved >= cfg.reinit_after and len(pts) >= MIN_POINTS)
        if need_init and len(pts) >= MIN_POINTS:
            sol = solve_frame(dataset.camera, pts, uv, ransac=True, threshold=threshold)
            if sol is not None:
                ekf = EKF(dataset.camera, cfg, sol.pose)
                reinit, starved = 1, 0
        accepted = np.zeros(0, bool)
        if ekf is not None:
            z, roll, pitch = dataset.sensor_prior(i)
            ekf.update_sensors(
                z if cfg.use_altitude else None,
                roll if cfg.use_attitude else None,
                pitch if cfg.use_attitude else None,
            )
            if len(pts):
                accepted, _ = ekf.update_landmarks(pts, uv)
                starved = starved + 1 if not accepted.any() else 0
            if not ekf.healthy:
                ekf = None
        info: dict = {}
        if after_frame is not None:
            ekf, info = after_frame(i, ekf, int((~accepted).sum()))
        if ekf is None:
            epochs.append(Epoch(t, frame, "image", "fault", 0, 0, extra={"reinit": reinit, **info}))
            continue
        epochs.append(
            Epoch(
                t,
                frame,
                "image",
                "ok",
                int(accepted.sum()),
                0,
                estimate=ekf.x.copy(),
                extra={
                    "n_gated": int((~accepted).sum()),
                    "reinit": reinit,
                    **{f"sd_{ax}": float(np.sqrt(ekf.P[k, k])) for k, ax in enumerate(_AXES)},
                    **covariance_columns(ekf.P),
                    **info,
                },
            )
        )
    return epochs


__all__ = [
    "CHI2_2DOF_99",
    "EKF",
    "EKFConfig",
    "kinematics",
    "pixel_jacobian",
    "reprojection_jacobian",
    "run_ekf",
    "sigma_from_bound",
    "velocity_segments",
]
