"""Fusion of the guaranteed domain with a filter: the hybrid point estimate.

:class:`Estimate` lives here (no heavy imports) so that the command line can
offer it as an option; the filter itself is :mod:`ivpose.fusion.hybrid`.
"""

from __future__ import annotations

from enum import Enum


class Estimate(str, Enum):
    """Which point estimate ``ivpose run`` writes in the ``x … yaw`` columns.

    ``hybrid``: the EKF kept inside the guaranteed domain and smoothed over
    the flight (:func:`ivpose.fusion.hybrid.run_hybrid`); ``hybrid-causal``:
    the same filter without the smoother (at each epoch, only the
    measurements up to it: what a live system has); ``centre``: the centre
    of the domain's hull (the spec's default).
    """

    HYBRID = "hybrid"
    HYBRID_CAUSAL = "hybrid-causal"
    CENTRE = "centre"

    def __str__(self) -> str:
        return str(self.value)


__all__ = ["Estimate"]
