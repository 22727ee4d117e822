"""The bounded-error model: half-widths of every measurement error."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True)
class Bounds:
    """Half-widths of the bounded-error model (SI units, all non-negative)."""

    pixel: float
    landmark: float
    altitude: float
    attitude: float
    velocity: float
    angular_rate: float


class ErrorBounds(Protocol):
    """Anything with ``pixel`` and ``landmark`` half-widths (e.g. :class:`Bounds`)."""

    pixel: float
    landmark: float
