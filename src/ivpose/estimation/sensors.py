"""Sensor rows as they arrive, and the boxes they give at an image time.

The estimator buffers the attitude and altitude rows (and optional position
fixes) it is given and forgets the ones no later epoch can use, so that a
live run keeps bounded memory. :meth:`SensorRows.prior` applies the dataset
rule (shared/spec/dataset.md): the row at the image time, else the latest
row before it, at most :data:`~ivpose.model.measurements.SENSOR_MAX_AGE` old;
an older row only promises the value at its own time, so its box is carried
to the image time by guaranteed integration of the kinematics.
"""

from __future__ import annotations

import numpy as np

from ivpose.estimation.frame import prior_box
from ivpose.estimation.prediction import Predictor
from ivpose.estimation.rowstore import RowStore
from ivpose.interval.fpu import round_to_nearest
from ivpose.interval.rounding import decimal_box
from ivpose.model.angles import PITCH, ROLL, YAW, Z, covers_circle, intersect_boxes
from ivpose.model.bounds import Bounds
from ivpose.model.measurements import (
    SENSOR_MAX_AGE,
    AltitudeRow,
    AttitudeRow,
    PositionFix,
    latest_row,
)

#: How long rows older than the latest image are kept (the prior looks back
#: at most twice :data:`SENSOR_MAX_AGE`: a stale altitude row and the attitude
#: row before it).
KEEP = 4.0 * SENSOR_MAX_AGE


class RowBuffer:
    """Time-stamped rows ``(n, w)`` (time first), appended in increasing time order."""

    def __init__(self, width: int, name: str) -> None:
        self._store = RowStore((width,))
        self.width = width
        self.name = name

    @property
    def rows(self) -> np.ndarray:
        """The rows kept, ``(n, w)`` (a view, valid until the next :meth:`extend`)."""
        return self._store.view(0)

    def extend(self, rows: np.ndarray) -> None:
        """Append rows ``(m, w)``; times must increase strictly."""
        rows = np.asarray(rows, float).reshape(-1, self.width)
        if rows.shape[0] == 0:
            return
        ordered = (rows[1:, 0] > rows[:-1, 0]).all() if rows.shape[0] > 1 else True
        if len(self._store):
            ordered = ordered and rows[0, 0] > self.rows[-1, 0]
        if not ordered:
            raise ValueError(f"{self.name} times must increase strictly (row at t={rows[0, 0]!r})")
        self._store.append(rows)

    def _extend_sorted(self, rows: np.ndarray) -> None:
        """Append rows ``(m, w)`` whose times the caller checked to increase strictly."""
        if len(self._store) and not rows[0, 0] > self.rows[-1, 0]:
            raise ValueError(f"{self.name} times must increase strictly (row at t={rows[0, 0]!r})")
        self._store.append(rows)

    def latest(self, t: float) -> int | None:
        """Index of the spec's row for time ``t``, ``None`` when none is recent enough."""
        return latest_row(self.rows[:, 0], t)

    def discard_before(self, t: float) -> None:
        """Forget the rows older than ``t``, keeping the latest one before ``t``."""
        k = int(np.searchsorted(self.rows[:, 0], t, side="right")) - 1
        if k > 0:
            self._store.drop_front(k)

    @property
    def oldest(self) -> float:
        """Time of the oldest row kept (``inf`` when empty)."""
        return float(self.rows[0, 0]) if len(self._store) else np.inf


class SensorRows:
    """The attitude, altitude and position-fix rows an estimator has been given.

    Parameters
    ----------
    bounds : Bounds
        ``altitude`` and ``attitude`` half-widths of the rows.
    """

    def __init__(self, bounds: Bounds) -> None:
        self.bounds = bounds
        self.attitude = RowBuffer(3, "attitude")
        self.altitude = RowBuffer(2, "altitude")
        self.fixes = RowBuffer(5, "position fix")  # t, x, y, z, bound

    def add(self, row: AttitudeRow | AltitudeRow | PositionFix) -> None:
        """One row (any kind but velocity, which goes to the predictor)."""
        if isinstance(row, AttitudeRow):
            self.attitude.extend(np.array([[row.t, row.roll, row.pitch]]))
        elif isinstance(row, AltitudeRow):
            self.altitude.extend(np.array([[row.t, row.z]]))
        elif isinstance(row, PositionFix):
            self.fixes.extend(np.array([[row.t, *row.xyz, row.bound]]))
        else:
            raise TypeError(f"not a sensor row: {row!r}")

    def extend(self, name: str, rows: np.ndarray) -> None:
        """Rows of one kind in the dataset layout (attitude: t, roll, pitch; altitude: t, z)."""
        {"attitude": self.attitude, "altitude": self.altitude}[name].extend(rows)

    def discard_before(self, t: float) -> float:
        """Forget the rows no image epoch after ``t`` can use; the oldest time still needed."""
        for buf in (self.attitude, self.altitude, self.fixes):
            buf.discard_before(t - KEEP)
        return min(t - KEEP, self.attitude.oldest, self.altitude.oldest, self.fixes.oldest)

    def rows_at(self, t: float) -> tuple[int, int]:
        """Indices ``(altitude row, attitude row)`` the spec's rule uses at ``t``."""
        k_alt = self.altitude.latest(t)
        k_att = self.attitude.latest(t)
        if k_alt is None or k_att is None:
            which = "altitude" if k_alt is None else "attitude"
            raise ValueError(f"t={t!r}: no {which} row within {SENSOR_MAX_AGE} s before it")
        return k_alt, k_att

    @round_to_nearest
    def prior(self, t: float, predictor: Predictor | None) -> tuple[np.ndarray, np.ndarray]:
        """Prior box at ``t`` from the altitude and attitude rows.

        A row at ``t`` gives its value ± bound (:func:`prior_box`), exactly.
        An older row promises the value only at its own time, so its box is
        carried to ``t`` by guaranteed integration of the kinematics with the
        velocity rows ± bounds (``predictor``). z', roll' and pitch' do not
        depend on x, y or yaw, which start unbounded. The rows are applied in
        time order, each intersected with the box propagated from the earlier
        ones; when the attitude row is newer than a stale altitude row, the
        latest attitude row at or before the altitude row (at most 0.05 s
        older) also bounds the tilt, hence z', in between.

        A coordinate whose rows all precede the first velocity row (no motion
        bound) is unknown: z unbounded, roll or pitch any angle (``[-π, π]``).

        Returns
        -------
        lo, hi : ndarray (6,)
            x, y unbounded and yaw any angle.
        """
        b = self.bounds
        k_alt, k_att = self.rows_at(t)
        t_alt, z = (float(v) for v in self.altitude.rows[k_alt, :2])
        t_att, roll, pitch = (float(v) for v in self.attitude.rows[k_att, :3])
        lo, hi = prior_box(z, roll, pitch, b.altitude, b.attitude)
        if t_alt == t and t_att == t:
            return lo, hi
        rows = [(t_alt, (Z,), lo, hi), (t_att, (ROLL, PITCH), lo, hi)]
        if t_alt < t_att:
            att = self.attitude.rows
            k = int(np.searchsorted(att[:, 0], t_alt, side="right")) - 1
            if k >= 0 and t_alt - att[k, 0] <= SENSOR_MAX_AGE:
                r_lo, r_hi = prior_box(z, att[k, 1], att[k, 2], b.altitude, b.attitude)
                rows.append((float(att[k, 0]), (ROLL, PITCH), r_lo, r_hi))
        q_lo, q_hi = np.full(6, -np.inf), np.full(6, np.inf)
        t_q = None
        for t_row, coords, r_lo, r_hi in sorted(rows, key=lambda row: row[0]):
            if predictor is None or t_row < predictor.times[0]:
                continue  # no velocity row bounds the motion since: the row cannot be carried
            if t_q is not None and t_row > t_q:
                q_lo, q_hi = predictor.propagate(q_lo, q_hi, t_q, t_row)
            t_q = t_row
            q_lo, q_hi = intersect_boxes(q_lo, q_hi, *_only(coords, r_lo, r_hi))
        if t_q is not None and t > t_q:
            q_lo, q_hi = predictor.propagate(q_lo, q_hi, t_q, t)
        for t_row, coords, _, _ in rows[:2]:
            if t_row == t:
                continue  # measured at the image time: the row's own box
            for c in coords:
                lo[c], hi[c] = q_lo[c], q_hi[c]
                if c != Z and covers_circle(lo[c], hi[c]):
                    lo[c], hi[c] = lo[YAW], hi[YAW]  # any angle, as the prior's yaw
        return lo, hi

    @round_to_nearest
    def position_box(
        self, t: float, predictor: Predictor | None
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Pose box at ``t`` from the latest position fix (x, y, z ± bound), or None.

        The fix must be at most :data:`SENSOR_MAX_AGE` old; an older-than-``t``
        fix is carried to ``t`` by the predictor like a stale sensor row (and
        is unused when no velocity row covers its time).
        """
        k = self.fixes.latest(t)
        if k is None:
            return None
        t_fix, bound = float(self.fixes.rows[k, 0]), float(self.fixes.rows[k, 4])
        xyz = self.fixes.rows[k, 1:4]
        lo, hi = np.full(6, -np.inf), np.full(6, np.inf)
        for c in range(3):  # sound for the decimals the fix was given in
            lo[c], hi[c] = decimal_box(float(xyz[c]), bound)
        if t_fix < t:
            if predictor is None or t_fix < predictor.times[0]:
                return None
            lo, hi = predictor.propagate(lo, hi, t_fix, t)
        return lo, hi


def _only(coords: tuple[int, ...], lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The box ``[lo, hi]`` on ``coords``, unbounded elsewhere."""
    o_lo, o_hi = np.full(6, -np.inf), np.full(6, np.inf)
    idx = list(coords)
    o_lo[idx], o_hi[idx] = lo[idx], hi[idx]
    return o_lo, o_hi
