"""Frames with faulty detections: the smallest q, the faulty detections, the domain.

The q-relaxed contractors are :mod:`ivpose.sets.relaxed`; this module
searches the smallest number q of violated detections that makes a frame
consistent, names the detections proved faulty under that assumption
(isolation) and re-solves without them (docs/robustness.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations

import numpy as np

from ivpose.estimation.frame import FRAME_REL_TOL
from ivpose.interval.fpu import round_to_nearest
from ivpose.model.angles import POSE_DIM
from ivpose.model.bounds import ErrorBounds
from ivpose.model.camera import Camera
from ivpose.sets.contractors import CtcFrame, FrameData
from ivpose.sets.paving import DEFAULT_EPS, pave
from ivpose.sets.relaxed import CtcQFrame, inconsistent_detections, subset
from ivpose.sets.subpaving import Subpaving

#: The q-relaxed pavings (existence test, isolation) run at this multiple of ε.
RELAXED_EPS_FACTOR = 2.0


@round_to_nearest
def solve_frame_relaxed(
    data: FrameData,
    prior_lo: np.ndarray,
    prior_hi: np.ndarray,
    q: int,
    eps: np.ndarray | None = None,
    max_boxes: int = 20000,
    rel_tol: float = FRAME_REL_TOL,
) -> Subpaving:
    """Outer subpaving of ``S_q`` (poses violating at most ``q`` detections) in the prior.

    ``q = 0`` is the strict solver (the hull paver (:func:`ivpose.sets.paving.pave`) with
    :class:`~ivpose.sets.contractors.CtcFrame`, the same call as
    :func:`ivpose.estimation.frame.solve_frame`); ``q > 0`` runs OuterSIVIA with
    :class:`CtcQFrame` (the compiled hull paver is wired to the strict
    contractor, see docs/robustness.md).
    """
    eps = DEFAULT_EPS if eps is None else np.asarray(eps, float)
    x = (prior_lo, prior_hi)
    if q <= 0:
        return pave(x, CtcFrame(data, rel_tol=rel_tol), eps, max_boxes=max_boxes)
    return pave(x, CtcQFrame(data, q, rel_tol=rel_tol), eps, hull=False, max_boxes=max_boxes)


@dataclass
class RobustResult:
    """Outcome of :func:`solve_frame_robust`.

    Attributes
    ----------
    paving : Subpaving
        The retained domain (empty when no ``q <= q_max`` is consistent).
    q : int or None
        Smallest number of violated detections making the frame consistent
        (``None``: more than ``q_max``). The domain is guaranteed under "at
        most q detections of this frame are faulty".
    isolated : ndarray of bool (k,)
        Detections proved inconsistent with the q-relaxed domain (faulty
        under that assumption).
    relaxed : Subpaving or None
        The q-relaxed subpaving before refinement (``None`` for ``q = 0``).
    n_solves : int
        Pavings computed (the cost of the search).
    """

    paving: Subpaving
    q: int | None
    isolated: np.ndarray
    relaxed: Subpaving | None = None
    n_solves: int = 0
    meta: dict = field(default_factory=dict)

    @property
    def is_empty(self) -> bool:
        return self.paving.is_empty

    @property
    def n_isolated(self) -> int:
        return int(np.count_nonzero(self.isolated))


def _empty_paving() -> Subpaving:
    return Subpaving(np.empty((0, POSE_DIM)), np.empty((0, POSE_DIM)))


@round_to_nearest
def solve_robust_data(
    data: FrameData,
    prior_lo: np.ndarray,
    prior_hi: np.ndarray,
    q_max: int = 2,
    q_min: int = 0,
    eps: np.ndarray | None = None,
    max_boxes: int = 20000,
    relaxed_eps_factor: float = RELAXED_EPS_FACTOR,
    refine: bool = True,
    rel_tol: float = FRAME_REL_TOL,
) -> RobustResult:
    """Smallest consistent q, isolation and refined domain, from prepared frame data.

    Parameters
    ----------
    data : FrameData
        The frame's constraints (:meth:`FrameData.build`).
    prior_lo, prior_hi : ndarray (6,)
        Initial domain (may be empty: ``lo > hi`` gives ``q = None``).
    q_max, q_min : int
        The search runs over ``q = q_min, ..., min(q_max, k)``.
    eps, max_boxes, relaxed_eps_factor, refine
        As for :func:`solve_frame_robust`.
    rel_tol : float
        Fixpoint threshold of the contractors.

    Returns
    -------
    RobustResult
    """
    eps = DEFAULT_EPS if eps is None else np.asarray(eps, float)
    k = data.P.shape[0]
    prior_lo = np.asarray(prior_lo, float)
    prior_hi = np.asarray(prior_hi, float)
    none = np.zeros(k, dtype=bool)
    n_solves = 0
    if np.any(prior_lo > prior_hi):
        return RobustResult(_empty_paving(), None, none)
    for q in range(max(q_min, 0), min(q_max, k) + 1):
        if q == 0:
            sp = solve_frame_relaxed(data, prior_lo, prior_hi, 0, eps, max_boxes, rel_tol)
            n_solves += 1
            if not sp.is_empty:
                return RobustResult(sp, 0, none, None, n_solves)
            continue
        relaxed = solve_frame_relaxed(
            data, prior_lo, prior_hi, q, eps * relaxed_eps_factor, max_boxes, rel_tol
        )
        n_solves += 1
        if relaxed.is_empty:
            continue
        isolated = inconsistent_detections(data, relaxed, rel_tol)
        n_iso = int(isolated.sum())
        if not refine or n_iso == 0:
            if relaxed_eps_factor != 1.0 and refine:
                # no detection to drop: pave S_q again at the requested precision
                relaxed = solve_frame_relaxed(data, prior_lo, prior_hi, q, eps, max_boxes, rel_tol)
                n_solves += 1
                if relaxed.is_empty:
                    continue
                isolated = inconsistent_detections(data, relaxed, rel_tol)
            return RobustResult(relaxed, q, isolated, relaxed, n_solves)
        h_lo, h_hi = relaxed.hull()
        start_lo = np.maximum(prior_lo, h_lo)
        start_hi = np.minimum(prior_hi, h_hi)
        rest = subset(data, ~isolated)
        q_rest = max(q - n_iso, 0)
        refined = solve_frame_relaxed(rest, start_lo, start_hi, q_rest, eps, max_boxes, rel_tol)
        n_solves += 1
        if refined.is_empty:
            # S_q was empty after all (its outer paving was not tight): try q + 1
            continue
        return RobustResult(refined, q, isolated, relaxed, n_solves, {"q_rest": q_rest})
    return RobustResult(_empty_paving(), None, none, None, n_solves)


@round_to_nearest
def solve_frame_robust(
    camera: Camera,
    landmarks_w: np.ndarray,
    uv: np.ndarray,
    prior_lo: np.ndarray,
    prior_hi: np.ndarray,
    bounds: ErrorBounds,
    q_max: int = 2,
    eps: np.ndarray | None = None,
    max_boxes: int = 20000,
    relaxed_eps_factor: float = RELAXED_EPS_FACTOR,
    refine: bool = True,
) -> RobustResult:
    """Pose domain of a frame with up to ``q_max`` faulty detections, and the faulty ones.

    Parameters
    ----------
    camera : Camera
    landmarks_w : ndarray (k, 3)
        Nominal landmark positions (± ``bounds.landmark``).
    uv : ndarray (k, 2)
        Detections (± ``bounds.pixel``).
    prior_lo, prior_hi : ndarray (6,)
        Initial domain (:func:`ivpose.estimation.frame.prior_box`, possibly ∩ a prediction).
    bounds : ErrorBounds
    q_max : int
        Largest number of faulty detections searched for.
    eps : ndarray (6,), optional
        Precision of the returned domain.
    max_boxes : int
        Budget per paving (sound truncation).
    relaxed_eps_factor : float
        The q-relaxed pavings (existence test and isolation) are computed at
        ``eps × relaxed_eps_factor``; the refined domain at ``eps``.
    refine : bool
        Re-solve without the isolated detections (see the module docs).

    Returns
    -------
    RobustResult
        ``q = 0`` with the strict domain when the frame is consistent;
        otherwise the smallest consistent ``q``, the isolated detections and
        the refined domain; ``q = None`` and an empty domain when more than
        ``q_max`` detections would have to be faulty.
    """
    data = FrameData.build(camera, landmarks_w, uv, bounds.pixel, bounds.landmark)
    return solve_robust_data(
        data, prior_lo, prior_hi, q_max=q_max, eps=eps, max_boxes=max_boxes,
        relaxed_eps_factor=relaxed_eps_factor, refine=refine,
    )  # fmt: skip


@dataclass
class GuardResult:
    """Outcome of :func:`solve_guarded`.

    Attributes
    ----------
    lo, hi : ndarray (6,) or None
        Hull of ``S_level`` (None when no level ``<= q_max`` is consistent).
    level : int or None
        Number of violated detections the domain tolerates.
    q : int or None
        Smallest number of violated detections making the frame consistent
        (``<= level``; None when none ``<= q_max`` does).
    isolated : ndarray of bool (k,)
        Detections dropped by every consistent hypothesis of the level (proved
        faulty under "at most ``level`` faulty detections").
    strict : (ndarray, ndarray) or None
        Hull of the strict set ``S_0`` when it is non-empty.
    n_solves : int
        Strict pavings computed.
    """

    lo: np.ndarray | None
    hi: np.ndarray | None
    level: int | None
    q: int | None
    isolated: np.ndarray
    strict: tuple[np.ndarray, np.ndarray] | None = None
    n_solves: int = 0

    @property
    def is_empty(self) -> bool:
        return self.lo is None

    @property
    def n_isolated(self) -> int:
        return int(np.count_nonzero(self.isolated))


def _leave_out_union(
    data: FrameData,
    lo: np.ndarray,
    hi: np.ndarray,
    q: int,
    eps: np.ndarray,
    max_boxes: int,
    rel_tol: float,
) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray, int]:
    """Hull of ``S_q`` as the union of the strict sets leaving out each q detections.

    ``S_q`` (poses violating at most q detections) is exactly the union over
    the subsets D of q detections of the strict set of the others. Each
    strict set is paved by the compiled hull paver, so its hull is exact at
    ε: for q = 1 and 5-6 detections this is several times faster, and
    tighter, than OuterSIVIA over the q-relaxed contractor (``CtcQFrame``
    projects the q-intersection per coordinate). Detection j is isolated
    when every non-empty member leaves j out.
    """
    k = data.P.shape[0]
    los, his, drops = [], [], []
    n = 0
    for drop in combinations(range(k), q):
        keep = np.ones(k, dtype=bool)
        keep[list(drop)] = False
        sp = solve_frame_relaxed(subset(data, keep), lo, hi, 0, eps, max_boxes, rel_tol)
        n += 1
        if not sp.is_empty:
            a, b = sp.hull()
            los.append(a)
            his.append(b)
            drops.append(set(drop))
    isolated = np.zeros(k, dtype=bool)
    if not los:
        return None, None, isolated, n
    isolated[sorted(set.intersection(*drops))] = True
    return np.min(los, axis=0), np.max(his, axis=0), isolated, n


@round_to_nearest
def solve_guarded(
    data: FrameData,
    prior_lo: np.ndarray,
    prior_hi: np.ndarray,
    q_guard: int = 1,
    q_max: int = 2,
    min_kept: int = 3,
    eps: np.ndarray | None = None,
    max_boxes: int = 20000,
    rel_tol: float = FRAME_REL_TOL,
) -> GuardResult:
    """Domain of a frame that tolerates ``q_guard`` more faulty detections than it shows.

    The smallest ``q* <= q_max`` with ``S_q*`` non-empty is searched
    (:func:`_leave_out_union`: the strict set, then the leave-one-out union,
    ...); the domain is the hull of ``S_level``, ``level = q* + q_guard``
    (at most ``k - min_kept``). A frame with at most ``level`` faulty
    detections keeps the truth, however consistent a faulty detection is
    with a wrong pose (the undetected faults of the strict solver): on a
    consistent frame one undetected fault, on a frame with one detected
    fault (a burst) one more (an outlier in the same frame). ``min_kept``
    detections always remain (two determine x, y and yaw; three leave one
    redundant). The isolated detections are those of ``S_q*`` (proved
    faulty under "at most q* faulty detections", as for ``relax``).

    Parameters
    ----------
    data : FrameData
    prior_lo, prior_hi : ndarray (6,)
        Starting box (may be empty: ``lo > hi`` gives an empty result).
    q_guard, q_max, min_kept : int
    eps : ndarray (6,), optional
    max_boxes : int
    rel_tol : float
        Fixpoint threshold of the frame contractor (every strict solve).

    Returns
    -------
    GuardResult
    """
    eps = DEFAULT_EPS if eps is None else np.asarray(eps, float)
    k = data.P.shape[0]
    lo = np.asarray(prior_lo, float)
    hi = np.asarray(prior_hi, float)
    none = np.zeros(k, dtype=bool)
    if np.any(lo > hi):
        return GuardResult(None, None, None, None, none)
    n_solves = 0
    for q in range(min(q_max, k) + 1):
        l_lo, l_hi, isolated, n = _leave_out_union(data, lo, hi, q, eps, max_boxes, rel_tol)
        n_solves += n
        if l_lo is None:
            continue
        strict = (l_lo, l_hi) if q == 0 else None
        level = max(q, min(q + q_guard, k - min_kept))
        if level > q:  # a superset of S_q, hence non-empty
            l_lo, l_hi, _, n = _leave_out_union(data, lo, hi, level, eps, max_boxes, rel_tol)
            n_solves += n
        return GuardResult(l_lo, l_hi, level, q, isolated, strict, n_solves)
    return GuardResult(None, None, None, None, none, None, n_solves)
