"""A union of boxes enclosing a feasible set: what every paver returns."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Subpaving:
    """A union of boxes enclosing the feasible set.

    Attributes
    ----------
    lo, hi : ndarray (n, dim)
        The boxes; ``n == 0`` means the feasible set is empty.
    n_contractions : int
        Number of box contractions the paver performed.
    truncated : bool
        True when the box budget stopped bisection before ε was reached
        (the result is still an outer approximation).
    """

    lo: np.ndarray
    hi: np.ndarray
    n_contractions: int = 0
    truncated: bool = False
    meta: dict = field(default_factory=dict)

    @property
    def n_boxes(self) -> int:
        return int(self.lo.shape[0])

    @property
    def is_empty(self) -> bool:
        return self.n_boxes == 0

    def hull(self) -> tuple[np.ndarray, np.ndarray]:
        """Interval hull of the boxes (NaN arrays if empty)."""
        if self.is_empty:
            nan = np.full(self.lo.shape[1], np.nan)
            return nan, nan.copy()
        return self.lo.min(axis=0), self.hi.max(axis=0)

    def contains(self, point: np.ndarray, angles: tuple[int, ...] = (3, 4, 5)) -> bool:
        """Whether a point lies in some box of the paving.

        Coordinates listed in ``angles`` follow the spec's rule: the angle
        ``a`` is in ``[lo, hi]`` when ``a + 2kπ`` is, for some integer k.
        """
        p = np.broadcast_to(np.asarray(point, float), self.lo.shape).copy()
        for k in angles:
            if k < p.shape[1]:
                # the representative of p[k] mod 2π closest above each box's lower bound
                turns = np.ceil((self.lo[:, k] - p[:, k]) / (2 * np.pi))
                p[:, k] = p[:, k] + np.where(np.isfinite(turns), turns, 0.0) * 2 * np.pi
        return bool(np.any(np.all((self.lo <= p) & (p <= self.hi), axis=1)))

    def projection(self, dims: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """2-D projection: (n, 2) lower and upper corners on ``dims`` (for plots)."""
        i, j = dims
        return self.lo[:, [i, j]], self.hi[:, [i, j]]

    def components(self) -> list[np.ndarray]:
        """Connected components (boxes that touch or overlap), as index arrays."""
        n = self.n_boxes
        parent = np.arange(n)

        def find(a: int) -> int:
            while parent[a] != a:
                parent[a] = parent[parent[a]]
                a = parent[a]
            return a

        for a in range(n):
            touch = np.all((self.lo <= self.hi[a]) & (self.lo[a] <= self.hi), axis=1)
            for b in np.nonzero(touch)[0]:
                ra, rb = find(a), find(int(b))
                if ra != rb:
                    parent[rb] = ra
        roots = np.array([find(a) for a in range(n)], dtype=int)
        return [np.nonzero(roots == r)[0] for r in np.unique(roots)]
