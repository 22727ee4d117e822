"""Landmarks by id: the one lookup from a detection's landmark id to its world position."""

from __future__ import annotations

import numpy as np


class Landmarks:
    """Landmark ids ``(L,)`` and world positions ``(L, 3)``, looked up by id.

    Parameters
    ----------
    ids : array-like of int
        Unique landmark ids.
    points : array-like, shape (L, 3)
        World coordinates (m), in the order of ``ids``.
    """

    def __init__(self, ids: np.ndarray, points: np.ndarray) -> None:
        self.ids = np.asarray(ids, np.int64).reshape(-1)
        self.points = np.asarray(points, float).reshape(-1, 3)
        if len(self.ids) != len(self.points):
            raise ValueError(f"{len(self.ids)} landmark ids for {len(self.points)} positions")
        self._row = {int(k): j for j, k in enumerate(self.ids)}
        if len(self._row) != len(self.ids):
            raise ValueError("landmark ids must be unique")

    def __len__(self) -> int:
        return len(self.ids)

    def __contains__(self, lid: object) -> bool:
        return isinstance(lid, (int, np.integer)) and int(lid) in self._row

    def index(self, ids: np.ndarray) -> np.ndarray:
        """Row of each id ``(k,)`` (``KeyError`` naming the first unknown id)."""
        try:
            return np.array([self._row[int(k)] for k in np.asarray(ids).reshape(-1)], np.int64)
        except KeyError as exc:
            raise KeyError(f"unknown landmark id {exc.args[0]}") from None

    def positions(self, ids: np.ndarray) -> np.ndarray:
        """World positions ``(k, 3)`` of the landmarks ``ids``."""
        return self.points[self.index(ids)].reshape(-1, 3)
