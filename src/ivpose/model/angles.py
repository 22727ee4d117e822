"""Pose coordinates and the spec's rule for angles: sets of reals, compared modulo 2π.

An angle interval ``[lo, hi]`` (``lo <= hi``, possibly past ±π) contains the
angle ``a`` when ``a + 2kπ ∈ [lo, hi]`` for some integer ``k``
(shared/spec/dataset.md, "Angles as intervals").
"""

from __future__ import annotations

import math

import numpy as np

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
