"""Measurements as they arrive: what the streaming estimator takes.

Each type carries its own time and the values a sensor gave; the error
bounds come from :class:`~ivpose.model.bounds.Bounds` (or, for the optional
position fix, with the measurement). Semantics are the dataset contract's
(``shared/spec/dataset.md``, "Sensor semantics"):

- :class:`Detections`: at the image time, the true projection of landmark
  ``ids[j]`` lies in ``uv[j] ± pixel``;
- :class:`AttitudeRow`, :class:`AltitudeRow`: at ``t`` the true roll and
  pitch (or z) lie in the value ± bound;
- :class:`VelocityRow`: over ``[t, t_next)`` (until the next row) the true
  body-frame velocity and rate lie in the value ± bounds;
- :class:`PositionFix`: at ``t`` the true position lies in ``xyz ± bound``
  (e.g. a GNSS or motion-capture fix; not in the dataset format, off unless
  given to the estimator).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Maximum age of the attitude/altitude row used for an image (the spec's rule).
SENSOR_MAX_AGE = 0.05
#: Slack on :data:`SENSOR_MAX_AGE` for decimal times (``3.05 - 3.0`` is not 0.05).
AGE_SLACK = 1e-9


def latest_row(times: np.ndarray, t: float) -> int | None:
    """Index of the row the spec's rule uses at ``t``, ``None`` if none qualifies.

    The row at ``t``, else the latest row before it, at most
    :data:`SENSOR_MAX_AGE` old.
    """
    k = int(times.searchsorted(t, side="right")) - 1
    if k < 0 or t - float(times[k]) > SENSOR_MAX_AGE + AGE_SLACK:
        return None
    return k


def _frozen_array(obj: object, name: str, value: object, shape: tuple[int, ...], dtype) -> None:
    arr = np.array(value, dtype=dtype).reshape(shape)
    arr.setflags(write=False)
    object.__setattr__(obj, name, arr)


@dataclass(frozen=True, eq=False)
class Detections:
    """Point detections of one image: landmark ids ``(k,)`` and pixels ``(k, 2)``."""

    ids: np.ndarray
    uv: np.ndarray

    def __post_init__(self) -> None:
        _frozen_array(self, "ids", self.ids, (-1,), np.int64)
        _frozen_array(self, "uv", self.uv, (-1, 2), float)
        if len(self.ids) != len(self.uv):
            raise ValueError(f"{len(self.ids)} landmark ids for {len(self.uv)} pixels")

    @classmethod
    def none(cls) -> Detections:
        """An image without detections."""
        return cls(np.zeros(0, np.int64), np.zeros((0, 2)))

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True)
class AttitudeRow:
    """Roll and pitch (rad) measured at ``t`` (s)."""

    t: float
    roll: float
    pitch: float


@dataclass(frozen=True)
class AltitudeRow:
    """Altitude ``z`` (m, world frame, up) measured at ``t`` (s)."""

    t: float
    z: float


@dataclass(frozen=True, eq=False)
class VelocityRow:
    """Body-frame linear velocity ``v`` (m/s) and rate ``w`` (rad/s), in force from ``t``."""

    t: float
    v: np.ndarray
    w: np.ndarray

    def __post_init__(self) -> None:
        _frozen_array(self, "v", self.v, (3,), float)
        _frozen_array(self, "w", self.w, (3,), float)

    @classmethod
    def from_row(cls, row: np.ndarray) -> VelocityRow:
        """From a ``velocity.csv`` row ``t, vx, vy, vz, wx, wy, wz``."""
        return cls(float(row[0]), row[1:4], row[4:7])


@dataclass(frozen=True, eq=False)
class PositionFix:
    """Absolute position ``xyz`` (m, world frame) at ``t``, each coordinate within ± ``bound``."""

    t: float
    xyz: np.ndarray
    bound: float

    def __post_init__(self) -> None:
        _frozen_array(self, "xyz", self.xyz, (3,), float)
        if not (np.isfinite(self.xyz).all() and self.bound >= 0 and np.isfinite(self.bound)):
            raise ValueError("a position fix needs finite coordinates and a finite bound >= 0")


#: Sensor rows the estimator buffers until an epoch needs them.
SensorRow = AttitudeRow | AltitudeRow | VelocityRow | PositionFix
