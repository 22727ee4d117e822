"""A pose covariance as extension columns of ``epochs.csv`` (``cov_x_x`` ... ``cov_yaw_yaw``).

Point estimators with a Gaussian belief (the EKF) report their ``6 x 6``
covariance on each ``ok`` epoch as the 21 upper-triangular entries
``cov_<a>_<b>`` (``a`` before or equal to ``b`` in ``x, y, z, roll, pitch,
yaw``; SI units, radians). The scorer reads them back to measure the
integrity of that belief (3σ box, 99 % χ² ellipsoid, NEES).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ivpose.model.angles import AXES

_PAIRS = [(i, j) for i in range(6) for j in range(i, 6)]
#: The 21 column names, row by row of the upper triangle.
COV_COLUMNS = tuple(f"cov_{AXES[i]}_{AXES[j]}" for i, j in _PAIRS)


def covariance_columns(P: np.ndarray) -> dict[str, float]:
    """The upper triangle of a ``(6, 6)`` covariance as ``{cov_a_b: value}``."""
    P = np.asarray(P, float)
    return {name: float(P[i, j]) for name, (i, j) in zip(COV_COLUMNS, _PAIRS, strict=True)}


def covariance_from_columns(extra: Mapping) -> np.ndarray | None:
    """The symmetric ``(6, 6)`` covariance of an epoch's extension columns, or ``None``."""
    if not all(isinstance(extra.get(c), (int, float)) for c in COV_COLUMNS):
        return None
    P = np.empty((6, 6))
    for name, (i, j) in zip(COV_COLUMNS, _PAIRS, strict=True):
        P[i, j] = P[j, i] = float(extra[name])
    return P


__all__ = ["COV_COLUMNS", "covariance_columns", "covariance_from_columns"]
