"""The output of every estimator: one :class:`Epoch` per row of ``epochs.csv``."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np


class Vocabulary(str, Enum):
    """A closed set of words that is written to files as its value (``"image"``, ...)."""

    def __str__(self) -> str:
        return str(self.value)


class EpochKind(Vocabulary):
    """``image``: set inversion with a frame's detections; ``predict``: propagated."""

    IMAGE = "image"
    PREDICT = "predict"


class EpochStatus(Vocabulary):
    """``ok``: a non-empty domain; ``fault``: the measurements are inconsistent (empty set)."""

    OK = "ok"
    FAULT = "fault"


@dataclass
class Epoch:
    """One output epoch (a row of ``epochs.csv``).

    Parameters
    ----------
    t : float
        Epoch time; for image epochs the frame's time.
    frame : int or None
        Frame number for image epochs, ``None`` for predict epochs.
    kind : EpochKind
        ``"image"`` or ``"predict"`` (plain strings are accepted and converted).
    status : EpochStatus
        ``"ok"`` or ``"fault"`` (empty solution set).
    n_landmarks, n_boxes : int
        Detections used, boxes in the outer subpaving.
    lo, hi : ndarray or None
        ``(6,)`` hull of the pose domain; ``None`` on faults or for point
        estimators. ``+-inf`` allowed, NaN not.
    estimate : ndarray or None
        ``(6,)`` finite point estimate, or ``None`` (empty columns).
    extra : dict
        Extension columns, written after the spec columns.
    """

    t: float
    frame: int | None
    kind: EpochKind
    status: EpochStatus
    n_landmarks: int
    n_boxes: int
    lo: np.ndarray | None = None
    hi: np.ndarray | None = None
    estimate: np.ndarray | None = None
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.kind, EpochKind):
            self.kind = EpochKind(self.kind)
        if not isinstance(self.status, EpochStatus):
            self.status = EpochStatus(self.status)

    @property
    def ok(self) -> bool:
        """Whether the epoch has a domain (status ``ok``)."""
        return self.status is EpochStatus.OK
