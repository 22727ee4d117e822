"""Pose coordinates and the spec's rule for angles: sets of reals, compared modulo 2π.

An angle interval ``[lo, hi]`` (``lo <= hi``, possibly past ±π) contains the
angle ``a`` when ``a + 2kπ ∈ [lo, hi]`` for some integer ``k``
(shared/spec/dataset.md, "Angles as intervals").

Scalar helpers on one angle interval, which never lose an angle under that
rule: :func:`two_k_pi` (outward enclosure of ``2kπ``), :func:`shift`,
:func:`recentre` (the same set with its centre in ``[-π, π)``),
:func:`covers_circle` and :func:`intersect`; and their pose-box forms
:func:`intersect_boxes`, :func:`recentre_box`. ``2π`` is not a double: it lies
strictly between the consecutive doubles ``TWO_PI_LO = fl(2π)`` (``2.45e-16``
short) and ``TWO_PI_HI``, so ``2kπ`` is enclosed by ``k·[TWO_PI_LO, TWO_PI_HI]``
multiplied with directed rounding (:mod:`ivpose.interval.rounding`), in
round-to-nearest whatever the caller's mode
(:func:`~ivpose.interval.fpu.round_to_nearest`). The enclosure of ``2kπ``
and the intersection are compiled once (:func:`two_k_pi_kernel`,
``_intersect_kernel``) and shared by the scalar helpers and the compiled
pose-box forms (:func:`intersect_angles_kernel`; :func:`recentre_box_kernel`,
which also serves the predictor's multi-epoch pass): one implementation each.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ivpose.interval.core import TWO_PI_HI, TWO_PI_LO
from ivpose.interval.fpu import round_to_nearest
from ivpose.interval.rounding import add_down, add_up, mul_down, mul_up

#: Indices of the pose coordinates ``q = (x, y, z, roll, pitch, yaw)``.
X, Y, Z, ROLL, PITCH, YAW = range(6)
POSE_DIM = 6
#: The angle coordinates.
ANGLES = (ROLL, PITCH, YAW)
#: Names of the pose coordinates, in order (the columns of ``epochs.csv``).
AXES = ("x", "y", "z", "roll", "pitch", "yaw")
#: The double nearest to 2π (for display and point arithmetic; enclosures use
#: the directed bounds of :mod:`ivpose.interval`).
TWO_PI = 2.0 * math.pi


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles (or angle differences) to ``[-pi, pi)``."""
    return (np.asarray(a, float) + np.pi) % TWO_PI - np.pi


def angle_contained(lo, hi, a) -> np.ndarray:
    """Whether ``a + 2 k pi`` lies in ``[lo, hi]`` for some integer ``k``.

    Parameters
    ----------
    lo, hi, a : array_like
        Interval bounds (``lo <= hi``, may extend past +-pi or be infinite)
        and angles, broadcast together.

    Returns
    -------
    ndarray of bool
        ``False`` for empty intervals (``lo > hi``) and NaNs.
    """
    lo, hi, a = np.broadcast_arrays(*(np.asarray(v, float) for v in (lo, hi, a)))
    with np.errstate(invalid="ignore"):
        wide = (hi - lo) >= TWO_PI
        k = np.ceil((lo - a) / TWO_PI)  # smallest k with a + 2 k pi >= lo
        inside = (a + k * TWO_PI) <= hi
    ok = np.isfinite(a) & (lo <= hi)
    return np.asarray(ok & (wide | (np.isfinite(lo) & inside)))


def pose_contained(lo: np.ndarray, hi: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Whether boxes ``[lo, hi]`` (..., 6) contain ``pose`` (..., 6), angles modulo 2π."""
    lo, hi, pose = (np.asarray(v, float) for v in (lo, hi, pose))
    pos = np.all((lo[..., :3] <= pose[..., :3]) & (pose[..., :3] <= hi[..., :3]), axis=-1)
    ang = np.all(angle_contained(lo[..., 3:], hi[..., 3:], pose[..., 3:]), axis=-1)
    return np.asarray(pos & ang)


EMPTY = (math.inf, -math.inf)
#: Beyond this magnitude the number of turns ``x / 2π`` is not computed reliably.
_MAX_TURN_ARG = 2.0**50


@round_to_nearest
def two_k_pi(k: int) -> tuple[float, float]:
    """Outward enclosure ``[lo, hi]`` of ``2kπ`` (``(0, 0)`` for ``k = 0``)."""
    kf = float(k)
    if not math.isfinite(kf) or kf != k or kf != math.floor(kf):
        raise ValueError(f"k must be an integer exactly representable as a float, got {k!r}")
    return two_k_pi_kernel(kf)


@njit(cache=True, error_model="numpy")
def two_k_pi_kernel(k: float) -> tuple[float, float]:
    """:func:`two_k_pi` of a float holding an integer, compiled (no check of ``k``).

    For callers in round-to-nearest: :func:`two_k_pi`, and the compiled
    angle rules (:func:`intersect_angles_kernel`, :func:`recentre_box_kernel`).
    """
    if k >= 0.0:
        return mul_down(k, TWO_PI_LO), mul_up(k, TWO_PI_HI)
    return mul_down(k, TWO_PI_HI), mul_up(k, TWO_PI_LO)


@round_to_nearest
def shift(lo: float, hi: float, k: int) -> tuple[float, float]:
    """Enclosure of ``[lo, hi] + 2kπ`` (outward rounded; unchanged for ``k = 0``)."""
    if k == 0:
        return lo, hi
    s_lo, s_hi = two_k_pi(k)
    return add_down(lo, s_lo), add_up(hi, s_hi)


@round_to_nearest
def recentre(lo: float, hi: float) -> tuple[float, float]:
    """The set ``[lo, hi]`` shifted by ``2kπ`` so that its centre lies in ``[-π, π)``.

    The shift is outward rounded, so the result holds every angle of the
    input (modulo 2π). Intervals with an infinite bound are returned as is.
    """
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return lo, hi
    k = math.floor((0.5 * lo + 0.5 * hi + math.pi) / TWO_PI_LO)
    return shift(lo, hi, -k)


@round_to_nearest
def covers_circle(lo: float, hi: float) -> bool:
    """Whether ``[lo, hi]`` certainly holds every angle (its width is at least 2π)."""
    return lo <= hi and add_down(hi, -lo) >= TWO_PI_HI


@round_to_nearest
def intersect(a_lo: float, a_hi: float, b_lo: float, b_hi: float) -> tuple[float, float]:
    """An interval holding every angle that lies in both ``[a]`` and ``[b]`` modulo 2π.

    The result is the hull of the pieces ``[a] ∩ ([b] + 2kπ)`` over every
    integer ``k`` (each shift outward rounded), so it lies in ``[a]``'s
    representative. When ``[a]`` holds every angle the result is ``[b]``;
    when only ``[b]`` does, ``[a]``. Either operand alone is always a sound
    answer, and is returned where the number of turns cannot be computed
    reliably (bounds beyond ``2**50``).

    Parameters
    ----------
    a_lo, a_hi, b_lo, b_hi : float
        Bounds (possibly infinite, not NaN); ``lo > hi`` is the empty set.

    Returns
    -------
    lo, hi : float
        ``(inf, -inf)`` when the two sets share no angle.
    """
    a_lo, a_hi, b_lo, b_hi = float(a_lo), float(a_hi), float(b_lo), float(b_hi)
    if math.isnan(a_lo) or math.isnan(a_hi) or math.isnan(b_lo) or math.isnan(b_hi):
        raise ValueError("angle interval bounds must not be NaN")
    return _intersect_kernel(a_lo, a_hi, b_lo, b_hi)


@njit(cache=True, error_model="numpy")
def _intersect_kernel(a_lo, a_hi, b_lo, b_hi):
    """:func:`intersect` on bounds that are not NaN, compiled (also for the pose-box form)."""
    if a_lo > a_hi or b_lo > b_hi:
        return math.inf, -math.inf
    if add_down(a_hi, -a_lo) >= TWO_PI_HI:  # [a] covers the circle
        return b_lo, b_hi
    if add_down(b_hi, -b_lo) >= TWO_PI_HI:
        return a_lo, a_hi
    # both are now finite and narrower than 2π plus a few ulps
    if max(abs(a_lo), abs(a_hi), abs(b_lo), abs(b_hi)) > _MAX_TURN_ARG:
        return a_lo, a_hi
    # [b] + 2kπ meets [a] only for (a_lo - b_hi)/2π <= k <= (a_hi - b_lo)/2π; the
    # quotients are within 0.1 of those reals here, so one more k each side suffices
    k = np.ceil((a_lo - b_hi) / TWO_PI_LO) - 1.0
    k_last = np.floor((a_hi - b_lo) / TWO_PI_LO) + 1.0
    lo, hi = math.inf, -math.inf
    while k <= k_last:
        s_lo, s_hi = b_lo, b_hi
        if k != 0.0:
            t_lo, t_hi = two_k_pi_kernel(k)
            s_lo, s_hi = add_down(b_lo, t_lo), add_up(b_hi, t_hi)
        p_lo, p_hi = max(a_lo, s_lo), min(a_hi, s_hi)
        if p_lo <= p_hi:
            lo, hi = min(lo, p_lo), max(hi, p_hi)
        k += 1.0
    return lo, hi


@round_to_nearest
def intersect_boxes(
    a_lo: np.ndarray, a_hi: np.ndarray, b_lo: np.ndarray, b_hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pose box ``[a] ∩ [b]``, roll, pitch and yaw modulo 2π (in ``[a]``'s representative).

    Positions are intersected as reals; each angle with :func:`intersect`
    (an angle interval holding every angle stands for no constraint). Empty
    coordinates have ``lo > hi``.
    """
    a_lo, a_hi, b_lo, b_hi = (np.asarray(v, float) for v in (a_lo, a_hi, b_lo, b_hi))
    lo = np.maximum(a_lo, b_lo)
    hi = np.minimum(a_hi, b_hi)
    if not intersect_angles_kernel(a_lo, a_hi, b_lo, b_hi, lo, hi):
        raise ValueError("angle interval bounds must not be NaN")
    return lo, hi


@njit(cache=True, error_model="numpy")
def intersect_angles_kernel(a_lo, a_hi, b_lo, b_hi, lo, hi) -> bool:
    """:func:`intersect` of roll, pitch and yaw into ``lo, hi``, compiled; False on a NaN bound.

    For callers in round-to-nearest (:func:`intersect_boxes`).
    """
    for c in ANGLES:
        if np.isnan(a_lo[c]) or np.isnan(a_hi[c]) or np.isnan(b_lo[c]) or np.isnan(b_hi[c]):
            return False
        lo[c], hi[c] = _intersect_kernel(a_lo[c], a_hi[c], b_lo[c], b_hi[c])
    return True


@round_to_nearest
def recentre_box(lo: np.ndarray, hi: np.ndarray) -> None:
    """Shift roll, pitch and yaw by 2kπ each so that their centres lie in [-π, π) (in place).

    The shifts are outward-rounded enclosures of 2kπ: each coordinate as
    :func:`recentre`, in :func:`recentre_box_kernel`.
    """
    recentre_box_kernel(lo, hi)


@njit(cache=True, error_model="numpy")
def recentre_box_kernel(lo: np.ndarray, hi: np.ndarray) -> None:
    """:func:`recentre` of roll, pitch and yaw, compiled (in place; the same bits).

    For callers in round-to-nearest (:func:`recentre_box`, the predictor's
    compiled passes): ``k`` is floored in floating point (exact, as
    ``math.floor`` of a double), ``2kπ`` enclosed by :func:`two_k_pi_kernel` and
    added as :func:`shift` does.
    """
    for c in ANGLES:
        a, b = lo[c], hi[c]
        if not (math.isfinite(a) and math.isfinite(b)):
            continue
        k = -np.floor((0.5 * a + 0.5 * b + math.pi) / TWO_PI_LO)
        if k == 0.0:
            continue
        s_lo, s_hi = two_k_pi_kernel(k)
        lo[c], hi[c] = add_down(a, s_lo), add_up(b, s_hi)
