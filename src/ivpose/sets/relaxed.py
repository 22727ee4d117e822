"""q-relaxed set inversion and fault isolation (issue 8).

The paper's frame solver intersects the constraints of all N detections of
a frame: one detection outside its pixel bound makes the solution set
empty (a *detected* fault) or, worse, shifts it away from the truth (an
*undetected* fault, section V-B). This module computes the set of poses
consistent with **all but at most q** detections,

    S_q = { p : p violates at most q of the N observation constraints },

which contains the true pose whenever at most q detections are faulty,
whatever the faulty ones are and whatever their errors. ``S_0`` is the
strict solution set of :func:`ivpose.estimation.frame.solve_frame`.

q-relaxed intersection contractor
---------------------------------
No subset of detections is enumerated. A box ``[p]`` is contracted by each
detection *alone* (line of sight + HC4 of that detection, to a small
fixpoint), giving N boxes ``[p]_j``, some possibly empty. Every point of
``S_q ∩ [p]`` lies in at least ``N - q`` of them, so per coordinate it lies
in the set of reals covered by at least ``N - q`` of the projected
intervals; the contracted box is the product of the hulls of these sets
(:func:`qinter_interval`; the projection algorithm of Jaulin's q-relaxed
intersection, the one codac's ``qinter``/``CtcQInter`` implement). The box
is empty when more than ``q`` detections give an empty box, or when some
coordinate has no point covered ``N - q`` times. The step is repeated
while the box shrinks (each pass is sound from the previous box).

With ``q = 0`` the contractor *is* the strict frame contractor
(:func:`ivpose.sets.contractors.contract_frame_batch`), so the relaxed solver
at ``q = 0`` returns exactly the strict result.

codac's meaning of q (checked on codac 2.1.2 by introspection and on
small cases in ``tests/test_robust.py``): ``codac.qinter(q, boxes)`` and
``codac.CtcQInter(q, ctcs)`` take q as the *maximum number of violated*
boxes/contractors (a point must be in at least ``len - q`` of them), the
same q as here. Older codac 2 sources documented the opposite ("in at
least q boxes"), as IBEX's ``CtcQInter`` does.

Fault isolation
---------------
:func:`solve_frame_robust` searches the smallest ``q <= q_max`` whose
relaxed set is non-empty. A detection is *isolated* when it is
inconsistent with every box of the retained subpaving (contracting the box
by that detection alone gives the empty set, :func:`inconsistent_detections`).
Under the assumption "at most q detections are faulty" the truth is in the
subpaving, so an isolated detection is proved faulty: isolation has no
false positive under that assumption. The domain is then refined: the
isolated detections are dropped and the remaining ones solved with
``q - n_isolated`` (the strict hull paver when that is 0), from the hull
of the relaxed domain. This is sound under the same assumption (every
point of ``S_q`` violates all isolated detections, hence at most
``q - n_isolated`` of the others) and usually much tighter. If the
refined set is empty, ``S_q`` itself was empty (its outer approximation
was not tight) and the search goes on with ``q + 1``.

What is guaranteed: the smallest consistent q can be *smaller* than the
true number of faults (faults that are mutually consistent go
undetected, exactly as at q = 0 in the paper); the result is guaranteed
only under "at most q faulty detections in this frame" (see
docs/robustness.md for the integrity flags of the estimator).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ivpose.interval.fpu import round_to_nearest
from ivpose.sets.contractors import (
    Contractor,
    FrameData,
    _shrank,
    bearing_detection,
    contract_frame_batch,
    hc4_detection,
    new_scratch,
)
from ivpose.sets.subpaving import Subpaving

INF = math.inf
POSE_DIM = 6
# ---------------------------------------------------------------------------
# q-relaxed intersection of intervals and boxes
# ---------------------------------------------------------------------------


@njit(cache=True)
def qinter_interval(L, U, alive, p):
    """Hull of the reals covered by at least ``p`` of the intervals ``[L_j, U_j]``.

    Parameters
    ----------
    L, U : ndarray (n,)
        Interval bounds (closed; ``±inf`` allowed).
    alive : ndarray (n,) of bool
        Intervals to use (the others are empty).
    p : int
        Required coverage (``p >= 1``).

    Returns
    -------
    (float, float)
        ``(lo, hi)``, or ``(inf, -inf)`` when no real is covered ``p`` times.
        The lower bound is a lower end ``L_i`` (coverage only increases at
        lower ends) and the upper bound an upper end ``U_i``; both are found
        by counting, for each candidate, the intervals that contain it
        (O(n²), n is a handful of detections).
    """
    n = L.shape[0]
    lo = INF
    hi = -INF
    for i in range(n):
        if not alive[i]:
            continue
        x = L[i]
        if x < lo:
            c = 0
            for j in range(n):
                if alive[j] and L[j] <= x and x <= U[j]:
                    c += 1
            if c >= p:
                lo = x
        y = U[i]
        if y > hi:
            c = 0
            for j in range(n):
                if alive[j] and L[j] <= y and y <= U[j]:
                    c += 1
            if c >= p:
                hi = y
    if lo > hi:
        return INF, -INF
    return lo, hi


@njit(cache=True)
def qinter_box(blo, bhi, alive, q, out_lo, out_hi):
    """q-relaxed intersection of the boxes ``blo[j], bhi[j]`` (n, dim), into ``out_*``.

    ``q`` is the largest number of boxes a point may be outside of (codac's
    convention, see the module docs). Returns False when the result is
    empty (more than ``q`` boxes empty, or a coordinate without coverage).
    ``q >= n`` leaves ``out_*`` unchanged (no constraint).
    """
    n = blo.shape[0]
    p = n - q
    if p <= 0:
        return True
    m = 0
    for j in range(n):
        if alive[j]:
            m += 1
    if m < p:
        return False
    for k in range(blo.shape[1]):
        lo, hi = qinter_interval(blo[:, k], bhi[:, k], alive, p)
        if lo > hi:
            return False
        out_lo[k] = max(out_lo[k], lo)
        out_hi[k] = min(out_hi[k], hi)
        if out_lo[k] > out_hi[k]:
            return False
    return True


# ---------------------------------------------------------------------------
# Contractors of one detection and the q-relaxed frame contractor
# ---------------------------------------------------------------------------


@njit(cache=True)
def contract_detection(
    bl, bh, P, ab, ray, M, t_rc, rel_tol, max_sweeps, use_bearing, contract_attitude, scratch
):
    """Contract one box (``bl, bh`` (6,), in place) by one detection alone, to a fixpoint.

    A sweep is the line-of-sight contractor (first sweep, or while x is
    unbounded) then HC4, as in :func:`ivpose.sets.contractors.contract_frame_batch`
    with a single detection. Returns False when the box is proved empty.
    """
    old_lo = np.empty(6)
    old_hi = np.empty(6)
    for sweep in range(max_sweeps):
        old_lo[:] = bl
        old_hi[:] = bh
        if use_bearing and (sweep == 0 or math.isinf(bh[0] - bl[0])):
            if not bearing_detection(bl, bh, P, ray, t_rc, scratch):
                return False
        if not hc4_detection(bl, bh, P, ab, M, t_rc, contract_attitude, scratch):
            return False
        if not _shrank(old_lo, old_hi, bl, bh, rel_tol):
            break
    return True


@njit(cache=True)
def qrelaxed_once(bl, bh, P, AB, RAY, M, t_rc, q, rel_tol, inner_sweeps, use_bearing, ca, scratch):
    """One q-relaxed step on one box (in place): N single-detection contractions + q-inter."""
    k = P.shape[0]
    blo = np.empty((k, 6))
    bhi = np.empty((k, 6))
    alive = np.ones(k, dtype=np.bool_)
    dead = 0
    for j in range(k):
        blo[j] = bl
        bhi[j] = bh
        if not contract_detection(
            blo[j], bhi[j], P[j], AB[j], RAY[j], M, t_rc, rel_tol, inner_sweeps, use_bearing, ca,
            scratch,
        ):  # fmt: skip
            alive[j] = False
            dead += 1
            if dead > q:
                return False
    return qinter_box(blo, bhi, alive, q, bl, bh)


@njit(cache=True)
def contract_qrelaxed_batch(
    lo, hi, P, AB, RAY, M, t_rc, q, rel_tol, inner_sweeps, max_sweeps, use_bearing, ca
):
    """q-relaxed contraction of every row of ``lo, hi`` (n, 6), in place.

    Parameters
    ----------
    lo, hi : ndarray (n, 6)
        Boxes, contracted in place.
    P, AB, RAY, M, t_rc
        Frame data (:class:`ivpose.sets.contractors.FrameData`).
    q : int
        Largest number of violated detections; 0 is the strict contractor.
    rel_tol : float
        Fixpoint threshold (relative shrink per coordinate).
    inner_sweeps : int
        Fixpoint sweeps of each single-detection contraction.
    max_sweeps : int
        Repetitions of the whole q-relaxed step.
    use_bearing, ca : bool
        Line-of-sight contractor; contract roll and pitch.

    Returns
    -------
    ndarray (n,) of bool
        Rows that may still hold a pose of ``S_q``.
    """
    n = lo.shape[0]
    if q <= 0:
        return contract_frame_batch(
            lo, hi, P, AB, RAY, M, t_rc, rel_tol, max_sweeps, use_bearing, ca
        )
    keep = np.ones(n, dtype=np.bool_)
    if q >= P.shape[0]:
        return keep
    scratch = new_scratch()
    old_lo = np.empty(6)
    old_hi = np.empty(6)
    for i in range(n):
        bl = lo[i]
        bh = hi[i]
        for _ in range(max_sweeps):
            old_lo[:] = bl
            old_hi[:] = bh
            if not qrelaxed_once(
                bl, bh, P, AB, RAY, M, t_rc, q, rel_tol, inner_sweeps, use_bearing, ca, scratch
            ):
                keep[i] = False
                break
            if not _shrank(old_lo, old_hi, bl, bh, rel_tol):
                break
    return keep


@njit(cache=True)
def detection_consistency(lo, hi, P, AB, RAY, M, t_rc, rel_tol, inner_sweeps, use_bearing, ca):
    """``(n, k)`` matrix: may box i hold a pose consistent with detection j alone?

    False is a proof: contracting a copy of box i by detection j alone
    gave the empty set.
    """
    n = lo.shape[0]
    k = P.shape[0]
    out = np.zeros((n, k), dtype=np.bool_)
    scratch = new_scratch()
    bl = np.empty(6)
    bh = np.empty(6)
    for i in range(n):
        for j in range(k):
            bl[:] = lo[i]
            bh[:] = hi[i]
            out[i, j] = contract_detection(
                bl, bh, P[j], AB[j], RAY[j], M, t_rc, rel_tol, inner_sweeps, use_bearing, ca,
                scratch,
            )  # fmt: skip
    return out


class CtcQFrame(Contractor):
    """q-relaxed frame contractor: poses violating at most ``q`` detections.

    Parameters
    ----------
    data : FrameData
    q : int
        Largest number of violated detections (0: the strict :class:`CtcFrame`).
    rel_tol : float
        Fixpoint threshold (relative shrink per coordinate and sweep).
    inner_sweeps : int
        Fixpoint sweeps of each single-detection contraction.
    max_sweeps : int
        Repetitions of the q-relaxed step.
    use_bearing, contract_attitude : bool
        As for :class:`ivpose.sets.contractors.CtcFrame`.
    """

    def __init__(
        self,
        data: FrameData,
        q: int,
        rel_tol: float = 0.05,
        inner_sweeps: int = 4,
        max_sweeps: int = 20,
        use_bearing: bool = True,
        contract_attitude: bool = False,
    ):
        if q < 0:
            raise ValueError(f"q must be >= 0, got {q}")
        self.data = data
        self.q = int(q)
        self.rel_tol = rel_tol
        self.inner_sweeps = inner_sweeps
        self.max_sweeps = max_sweeps
        self.use_bearing = use_bearing
        self.contract_attitude = contract_attitude

    def hull_kernel_args(self) -> tuple:
        """The arguments of the compiled hull paver (:func:`ivpose.sets.paving.pave`)."""
        d = self.data
        return (
            d.P, d.AB, d.RAY, d.M, d.t_rc, self.rel_tol, self.max_sweeps, self.use_bearing,
            self.contract_attitude, self.q, self.inner_sweeps,
        )  # fmt: skip

    @round_to_nearest
    def __call__(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        d = self.data
        if d.P.shape[0] == 0:
            return np.all(lo <= hi, axis=1)
        return contract_qrelaxed_batch(
            lo, hi, d.P, d.AB, d.RAY, d.M, d.t_rc, self.q, self.rel_tol, self.inner_sweeps,
            self.max_sweeps, self.use_bearing, self.contract_attitude,
        )  # fmt: skip


# ---------------------------------------------------------------------------
# Solvers
# ---------------------------------------------------------------------------


@round_to_nearest
def inconsistent_detections(
    data: FrameData, paving: Subpaving, rel_tol: float = 0.05, inner_sweeps: int = 4
) -> np.ndarray:
    """Detections proved inconsistent with every box of ``paving`` (bool mask (k,)).

    Detection j is *isolated* when contracting each box of the subpaving by
    detection j alone gives the empty set. An empty subpaving isolates
    nothing (there is no retained domain to contradict).
    """
    k = data.P.shape[0]
    if paving.is_empty or k == 0:
        return np.zeros(k, dtype=bool)
    cons = detection_consistency(
        np.ascontiguousarray(paving.lo), np.ascontiguousarray(paving.hi), data.P, data.AB,
        data.RAY, data.M, data.t_rc, rel_tol, inner_sweeps, True, False,
    )  # fmt: skip
    return ~cons.any(axis=0)


def subset(data: FrameData, keep: np.ndarray) -> FrameData:
    """The frame data restricted to the detections ``keep`` (bool mask or indices)."""
    return FrameData(
        np.ascontiguousarray(data.P[keep]),
        np.ascontiguousarray(data.AB[keep]),
        np.ascontiguousarray(data.RAY[keep]),
        data.M,
        data.t_rc,
    )
