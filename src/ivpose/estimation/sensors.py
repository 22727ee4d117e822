"""Sensor rows as they arrive, and the sensor prior box at an image time.

The estimator buffers the attitude and altitude rows (and optional position
fixes) it is given and forgets the ones no epoch can still use, so that a
live run keeps bounded memory. :meth:`SensorRows.prior` applies the dataset
rule (shared/spec/dataset.md): the row at the image time, else the latest
row before it, at most :data:`SENSOR_MAX_AGE` old.
"""

from __future__ import annotations

import numpy as np

from ivpose.model.measurements import SENSOR_MAX_AGE, latest_row

#: How long rows are kept after a newer one arrived (s).
KEEP = 4.0 * SENSOR_MAX_AGE


class RowBuffer:
    """Time-stamped rows ``(n, w)`` (time first), appended in increasing time order."""

    def __init__(self, width: int, name: str) -> None:
        self.rows = np.empty((0, width))
        self.name = name

    def extend(self, rows: np.ndarray) -> None:
        """Append rows ``(m, w)``; times must increase strictly."""
        rows = np.asarray(rows, float).reshape(-1, self.rows.shape[1])
        if rows.shape[0] == 0:
            return
        times = np.concatenate([self.rows[-1:, 0], rows[:, 0]])
        if not (np.diff(times) > 0).all():
            raise ValueError(f"{self.name} times must increase strictly (row at t={rows[0, 0]!r})")
        self.rows = np.concatenate([self.rows, rows])

    def latest(self, t: float) -> int | None:
        """Index of the spec's row for time ``t``, ``None`` when none is recent enough."""
        return latest_row(self.rows[:, 0], t)

    def discard_before(self, t: float) -> None:
        """Forget the rows older than ``t``, keeping the latest one before ``t``."""
        k = int(np.searchsorted(self.rows[:, 0], t, side="right")) - 1
        if k > 0:
            self.rows = self.rows[k:].copy()
