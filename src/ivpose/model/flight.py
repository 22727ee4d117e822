"""One flight in memory: camera, landmarks, bounds, image epochs and sensor streams.

The dataset folder format (shared/spec/dataset.md) is read and written by
:mod:`ivpose.io.dataset`; this type is what the rest of the library uses.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ivpose.model.angles import wrap_angle
from ivpose.model.bounds import Bounds
from ivpose.model.camera import Camera
from ivpose.model.landmarks import Landmarks
from ivpose.model.markers import MarkerSet
from ivpose.model.measurements import latest_row


@dataclass(eq=False)
class Dataset:
    """One flight: camera, landmarks, bounds, image epochs and sensor streams.

    Parameters
    ----------
    name : str
        Free text from ``dataset.yaml``.
    camera : Camera
        Intrinsics, distortion and mounting.
    landmark_ids, landmarks : ndarray
        ``(L,)`` ids and ``(L, 3)`` world positions, in ``dataset.yaml`` order.
    bounds : Bounds
        Error bounds.
    frame_t, frame_ids : ndarray
        ``(F,)`` image epoch times and frame numbers, as in ``frames.csv``.
    detections : list of (ndarray, ndarray)
        Per frame index: landmark ids ``(k,)`` and pixels ``(k, 2)``.
    attitude, altitude, velocity : ndarray
        ``(n, 3)`` t, roll, pitch; ``(n, 2)`` t, z; ``(n, 7)`` t, v_b, w_b.
    groundtruth : ndarray or None
        ``(n, 7)`` t, x, y, z, roll, pitch, yaw.
    extras : dict
        Top-level ``dataset.yaml`` keys outside the spec (e.g. ``simulation``,
        ``injected_faults``); written back unchanged.
    frame_t_text : list of str or None
        The ``t`` text of each ``frames.csv`` row (``None``: use ``repr``).
    markers : MarkerSet or None
        Fiducial markers (``markers:`` of ``dataset.yaml``). Their corners are
        also in ``landmark_ids`` / ``landmarks``, after the point landmarks
        (:mod:`ivpose.model.markers`).
    """

    name: str
    camera: Camera
    landmark_ids: np.ndarray
    landmarks: np.ndarray
    bounds: Bounds
    frame_t: np.ndarray
    frame_ids: np.ndarray
    detections: list[tuple[np.ndarray, np.ndarray]]
    attitude: np.ndarray
    altitude: np.ndarray
    velocity: np.ndarray
    groundtruth: np.ndarray | None
    extras: dict = field(default_factory=dict)
    frame_t_text: list[str] | None = None
    markers: MarkerSet | None = None
    _truth_cache: tuple | None = field(default=None, init=False, repr=False)

    @property
    def n_frames(self) -> int:
        """Number of image epochs."""
        return len(self.frame_t)

    def frame_text(self, i: int) -> str:
        """The ``t`` of frame index ``i`` as text, exactly as ``frames.csv`` has it."""
        if self.frame_t_text is not None:
            return self.frame_t_text[i]
        return repr(float(self.frame_t[i]))

    @cached_property
    def landmark_map(self) -> Landmarks:
        """The landmarks by id (the one id -> position lookup)."""
        return Landmarks(self.landmark_ids, self.landmarks)

    def landmark_position(self, lid: int) -> np.ndarray:
        """World position ``(3,)`` of landmark ``lid`` (``KeyError`` if unknown)."""
        return self.landmark_map.positions([lid])[0].copy()

    def sensor_rows(self, i: int) -> tuple[int, int]:
        """Indices ``(altitude row, attitude row)`` the spec's rule uses for frame index ``i``.

        The row at the frame time, else the latest row before it, at most
        0.05 s old. An older row only promises the value at its own time (the
        estimator carries it to the frame time,
        :meth:`ivpose.estimation.sensors.SensorRows.prior`).
        """
        t = float(self.frame_t[i])
        k_alt = latest_row(self.altitude[:, 0], t)
        k_att = latest_row(self.attitude[:, 0], t)
        if k_alt is None or k_att is None:
            which = "altitude" if k_alt is None else "attitude"
            raise ValueError(f"frame index {i} (t={t!r}): no {which} row within 0.05 s")
        return k_alt, k_att

    def sensor_prior(self, i: int) -> tuple[float, float, float]:
        """Measured ``(z, roll, pitch)`` of the rows used for frame index ``i`` (at their times)."""
        k_alt, k_att = self.sensor_rows(i)
        z = float(self.altitude[k_alt, 1])
        return z, float(self.attitude[k_att, 1]), float(self.attitude[k_att, 2])

    def velocity_at(self, t: float) -> np.ndarray:
        """Velocity row ``(6,)`` in force at ``t`` (row i covers ``[t_i, t_(i+1))``)."""
        k = int(np.searchsorted(self.velocity[:, 0], t, side="right")) - 1
        if k < 0:
            raise ValueError(f"t={t!r} is before the first velocity row")
        return self.velocity[k, 1:].copy()

    def truth_at(self, t: float) -> np.ndarray | None:
        """Ground-truth pose ``(6,)`` linearly interpolated at ``t``.

        Angles are unwrapped before interpolating and wrapped to ``[-pi, pi)``
        after. ``None`` without ground truth or outside its time range.
        """
        pose = self.truth_at_many(np.array([t], float))
        return None if pose is None or np.isnan(pose[0, 0]) else pose[0]

    def truth_at_many(self, t: np.ndarray) -> np.ndarray | None:
        """Ground-truth poses ``(n, 6)`` at the times ``t`` ``(n,)``, as :meth:`truth_at`.

        One interpolation per coordinate over all the times at once; rows
        outside the ground truth's time range are NaN. ``None`` without
        ground truth.
        """
        gt = self.groundtruth
        if gt is None or len(gt) == 0:
            return None
        if self._truth_cache is None or self._truth_cache[0] is not gt:
            unwrapped = gt.copy()
            unwrapped[:, 4:] = np.unwrap(gt[:, 4:], axis=0)
            self._truth_cache = (gt, unwrapped)
        u = self._truth_cache[1]
        t = np.asarray(t, float).reshape(-1)
        pose = np.column_stack([np.interp(t, u[:, 0], u[:, c]) for c in range(1, 7)])
        pose = pose.reshape(-1, 6)
        pose[:, 3:] = wrap_angle(pose[:, 3:])
        pose[~((gt[0, 0] <= t) & (t <= gt[-1, 0]))] = np.nan
        return pose
