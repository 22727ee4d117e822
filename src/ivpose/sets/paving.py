"""OuterSIVIA over batches of boxes, and the resulting subpaving.

Algorithm 1 of the paper: contract, keep the boxes narrower than ε, bisect
the others. The paver takes any :class:`~ivpose.sets.contractors.Contractor` and
processes the work list breadth-first, one batch per bisection level, so
that the compiled contractor runs on many boxes per call (the per-call
overhead of Python is paid once per level, not once per box).

Bisection rule: among the coordinates whose width exceeds their ε, split
the one with the largest width/ε ratio at its midpoint (ε carries the
units: metres for x, y, z, radians for angles, so the ratio is the number
of ε-cells across the box). Unbounded coordinates cannot be split at a
midpoint; while a box has an unbounded x or y, yaw is split instead, down
to quarter turns, and a box that is still unbounded then is kept as is: the
paving stays an outer approximation, only less informative.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ivpose.interval.fpu import round_to_nearest
from ivpose.sets.contractors import (
    Contractor,
    CtcBox,
    CtcIntersection,
    contract_frame_box,
    new_frame_work,
)
from ivpose.sets.linear import lp_contract, new_lp_scratch
from ivpose.sets.relaxed import contract_qrelaxed_batch
from ivpose.sets.subpaving import Subpaving

#: Default precision: 2 cm in x, y; z, roll, pitch not bisected; 0.5° in yaw (the
#: estimator's and OuterSIVIA's; the image-only solver's is ``frame.FRAME_EPS``).
DEFAULT_EPS = np.array([0.02, 0.02, np.inf, np.inf, np.inf, np.deg2rad(0.5)])
YAW = 5
UNBOUNDED_YAW_SPLIT = np.pi / 2
#: Initial rows of the hull paver's pool (it grows by doubling, up to ``max_boxes + 2``).
POOL_ROWS = 64
#: Width fraction of the slice that the hull paver's shaving tests on a face.
SHAVE_FRAC = 0.25
#: Hull paver defaults (docs/solver.md, "Hull tightness"): relative precision, shaves per face.
DEFAULT_EPS_REL = 0.0
DEFAULT_SHAVE = 0
#: Frame contractor's centred form (0 off, 1 after HC4, 2 instead of HC4 where it applies)
#: and LP contraction of the final extreme boxes (docs/solver.md, "Hull tightness"): off in
#: the pavers (the estimator's call), on in the image-only ``solve_frame``.
DEFAULT_CENTRED = 0
DEFAULT_LP = False


def _choose_split(lo: np.ndarray, hi: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """Coordinate to bisect per row (-1: nothing left to bisect); rule of :func:`_split_dim`."""
    return _split_dims(lo, hi, np.asarray(eps, float))


@round_to_nearest
def outer_sivia(
    ctc: Contractor,
    prior_lo: np.ndarray,
    prior_hi: np.ndarray,
    eps: np.ndarray | None = None,
    max_boxes: int = 20000,
) -> Subpaving:
    """Outer subpaving of the feasible set of ``ctc`` inside the prior box.

    Parameters
    ----------
    ctc : Contractor
        Any contractor on (n, dim) batches.
    prior_lo, prior_hi : ndarray (dim,)
        Initial domain; may hold infinite bounds.
    eps : ndarray (dim,), optional
        Precision per coordinate (``inf``: never bisect). Default
        :data:`DEFAULT_EPS`.
    max_boxes : int
        Budget of contracted boxes; beyond it the remaining boxes are kept
        unsplit (still sound).
    """
    eps = DEFAULT_EPS if eps is None else np.asarray(eps, float)
    work_lo = np.array(prior_lo, float).reshape(1, -1)
    work_hi = np.array(prior_hi, float).reshape(1, -1)
    done_lo, done_hi = [], []
    n_ctc = 0
    truncated = False
    while work_lo.shape[0]:
        keep = ctc(work_lo, work_hi)
        n_ctc += work_lo.shape[0]
        work_lo, work_hi = work_lo[keep], work_hi[keep]
        dim = _choose_split(work_lo, work_hi, eps)
        final = dim < 0
        if n_ctc + 2 * int((~final).sum()) > max_boxes:
            final[:] = True
            truncated = bool(np.any(dim >= 0))
        done_lo.append(work_lo[final])
        done_hi.append(work_hi[final])
        work_lo, work_hi, dim = work_lo[~final], work_hi[~final], dim[~final]
        if work_lo.shape[0] == 0:
            break
        rows = np.arange(work_lo.shape[0])
        mid = 0.5 * (work_lo[rows, dim] + work_hi[rows, dim])
        left_hi = work_hi.copy()
        left_hi[rows, dim] = mid
        right_lo = work_lo.copy()
        right_lo[rows, dim] = mid
        work_lo = np.concatenate([work_lo, right_lo])
        work_hi = np.concatenate([left_hi, work_hi])
    lo = np.concatenate(done_lo) if done_lo else np.empty((0, len(eps)))
    hi = np.concatenate(done_hi) if done_hi else np.empty((0, len(eps)))
    return Subpaving(lo, hi, n_contractions=n_ctc, truncated=truncated)


# ---------------------------------------------------------------------------
# Hull-directed paving: refine only the boxes that decide the hull
# ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _split_dim(lo, hi, eps):
    """Coordinate to bisect, -1 if the box is final.

    The coordinate with the largest width/ε ratio above 1. An unbounded box
    (x or y infinite) is split in yaw only, down to quarter turns: the
    line-of-sight contractor bounds x, y from the range, which yaw does not
    change, so finer yaw splits of unbounded boxes would only multiply them.
    """
    best, best_ratio = -1, 1.0
    unbounded = math.isinf(hi[0] - lo[0]) or math.isinf(hi[1] - lo[1])
    for k in range(lo.shape[0]):
        w = hi[k] - lo[k]
        if math.isinf(eps[k]) or math.isinf(w):
            continue
        r = w / eps[k]
        if r > best_ratio:
            best, best_ratio = k, r
    if unbounded:
        w = hi[YAW] - lo[YAW]
        if not math.isinf(w) and w > max(eps[YAW], UNBOUNDED_YAW_SPLIT):
            return YAW
        return -1
    return best


@njit(cache=True, error_model="numpy")
def _depth(lo, hi, eps):
    """Largest width/ε ratio of a box (small = deep in the bisection tree)."""
    r = 0.0
    for k in range(lo.shape[0]):
        w = hi[k] - lo[k]
        if not math.isinf(eps[k]):
            r = max(r, w / eps[k])
    return r


@njit(cache=True, error_model="numpy")
def _grow_rows(a, n, size):
    """A copy of the first ``n`` rows of ``a`` (2-D) with room for ``size`` rows."""
    out = np.empty((size, a.shape[1]), dtype=a.dtype)
    out[:n] = a[:n]
    return out


@njit(cache=True, error_model="numpy")
def _grow_flags(a, n, size):
    """A copy of the first ``n`` entries of ``a`` (1-D) with room for ``size``."""
    out = np.empty(size, dtype=a.dtype)
    out[:n] = a[:n]
    return out


@njit(cache=True, error_model="numpy")
def _remove_box(j, n, lo, hi, final, fresh, shaved, lp_done):
    """Remove box ``j`` of the ``n`` live ones (the last moves into its slot); the new ``n``."""
    n -= 1
    if j != n:
        lo[j] = lo[n]
        hi[j] = hi[n]
        final[j] = final[n]
        fresh[j] = fresh[n]
        shaved[j] = shaved[n]
        lp_done[j] = lp_done[n]
    return n


@njit(cache=True, error_model="numpy")
def _extreme_box(lo, hi, final, n, k, side, eps):
    """Index of the box with the most extreme bound of coordinate k (side 0: lower).

    Ties go to a final box if one attains the bound (the direction is then
    settled: no box can extend the hull further), else to the smallest box,
    so that refinement digs depth-first to a final box instead of refining a
    whole face of the domain.
    """
    j = -1
    for i in range(n):
        if j < 0:
            j = i
            continue
        a = lo[i, k] if side == 0 else -hi[i, k]
        b = lo[j, k] if side == 0 else -hi[j, k]
        if a < b:
            j = i
        elif a == b and not final[j]:
            if final[i] or _depth(lo[i], hi[i], eps) < _depth(lo[j], hi[j], eps):
                j = i
    return j


@njit(cache=True, error_model="numpy")
def _split_dims(lo, hi, eps):
    out = np.empty(lo.shape[0], dtype=np.int64)
    for i in range(lo.shape[0]):
        out[i] = _split_dim(lo[i], hi[i], eps)
    return out


@njit(cache=True, error_model="numpy")
def _contract_row(
    lo, hi, j, P, AB, RAY, M, t_rc, rel_tol, sweeps, bearing, attitude, q, inner, centred, work
):
    """Contract box ``j`` in place with the frame contractor (``q = 0``) or its q-relaxation.

    ``work``: the frame contractor's work arrays (:func:`new_frame_work`), shared by
    all the contractions of a paving.
    """
    if q == 0:
        return contract_frame_box(
            lo[j], hi[j], P, AB, RAY, M, t_rc, rel_tol, sweeps, bearing, attitude, centred, work
        )
    keep = contract_qrelaxed_batch(
        lo[j : j + 1], hi[j : j + 1], P, AB, RAY, M, t_rc, q, rel_tol, inner, sweeps,
        bearing, attitude,
    )  # fmt: skip
    return keep[0]


@njit(cache=True, error_model="numpy")
def _hull_paver_kernel(
    prior_lo,
    prior_hi,
    eps,
    max_boxes,
    P,
    AB,
    RAY,
    M,
    t_rc,
    rel_tol,
    sweeps,
    bearing,
    attitude,
    relax,
    q,
    inner_sweeps,
    centred,
    eps_rel,
    shave,
    shave_frac,
    lp,
):
    """Refine, one box at a time, the box that is extreme in some hull direction.

    Directions are the lower and upper bounds of every bisectable
    coordinate. The box with the most extreme bound in a direction is
    bisected, until in every direction the extreme box is final (narrower
    than ε). The halves of a bisection are contracted lazily: a box is
    contracted when it is first the extreme box of some direction, so a half
    that never reaches the hull's faces is never contracted (an uncontracted
    box still covers its feasible points). Boxes inside the hull are left
    unsplit: the pool stays an outer subpaving of the feasible set (every
    feasible point is in some box), and its hull is the one OuterSIVIA would
    give at the same ε, at a fraction of the contractions.

    ``eps_rel > 0``: the precision of coordinate k is
    ``min(eps[k], eps_rel · W_k)``, with ``W_k`` the current hull width
    (recomputed every round, so it tightens as the hull does). ``shave > 0``:
    once a direction's extreme box is final, up to ``shave`` slices of
    ``shave_frac`` of its width on that face are contracted; an empty slice
    moves the face inward (3B consistency on the boxes that define the hull),
    a non-empty one gives its contracted bound. Both only remove points that
    the contractor proves infeasible. With ``eps_rel = 0, shave = 0`` this is
    the plain hull paver.
    """
    dim = prior_lo.shape[0]
    cap = max_boxes + 2
    # the pool's arrays grow with it, up to cap rows (a paving holds a few tens of boxes:
    # allocating and zeroing cap rows per call would cost more than the contractions)
    size = min(cap, POOL_ROWS)
    lo = np.empty((size, dim))
    hi = np.empty((size, dim))
    final = np.zeros(size, dtype=np.bool_)
    # fresh: a bisection's child not contracted yet (contracted when it is first extreme)
    fresh = np.zeros(size, dtype=np.bool_)
    lo[0] = prior_lo
    hi[0] = prior_hi
    work = new_frame_work()
    keep = _contract_row(
        lo, hi, 0, P, AB, RAY, M, t_rc, rel_tol, sweeps, bearing, attitude, q, inner_sweeps,
        centred, work,
    )  # fmt: skip
    n_ctc = 1
    if not keep:
        return lo[:0], hi[:0], n_ctc, False
    n = 1
    final[0] = _split_dim(lo[0], hi[0], eps) < 0
    truncated = False
    eps_dir = eps.copy()
    # shaves done per box and direction (only final boxes are shaved, never bisected)
    shaved = np.zeros((size, 2 * dim), dtype=np.int64)
    eps_now = eps.copy()
    # LP contraction of final extreme boxes (once per box, in the bisected coordinates)
    lp_done = np.zeros(size, dtype=np.bool_)
    n_bis = 0
    for c in range(dim):
        if not math.isinf(eps[c]):
            n_bis += 1
    lp_dims = np.empty(n_bis, dtype=np.int64)
    n_bis = 0
    for c in range(dim):
        if not math.isinf(eps[c]):
            lp_dims[n_bis] = c
            n_bis += 1
    lps = new_lp_scratch(P.shape[0] if lp else 0)
    while True:
        # a round adds at most one box per direction and may use slot n as a spare
        if size < cap and size < n + 2 * dim + 2:
            size = min(cap, max(2 * size, n + 2 * dim + 2))
            lo = _grow_rows(lo, n, size)
            hi = _grow_rows(hi, n, size)
            shaved = _grow_rows(shaved, n, size)
            final = _grow_flags(final, n, size)
            fresh = _grow_flags(fresh, n, size)
            lp_done = _grow_flags(lp_done, n, size)
        progressed = False
        if eps_rel > 0.0:
            changed = False
            for c in range(dim):
                if math.isinf(eps[c]):
                    continue
                w = hi[:n, c].max() - lo[:n, c].min()
                e = eps[c] if math.isinf(w) else min(eps[c], eps_rel * w)
                if e < eps_now[c]:
                    eps_now[c] = e
                    changed = True
            if changed:
                for i in range(n):
                    final[i] = not fresh[i] and _split_dim(lo[i], hi[i], eps_now) < 0
        for k in range(dim):
            if math.isinf(eps[k]):
                continue
            for side in range(2):
                j = _extreme_box(lo, hi, final, n, k, side, eps_now)
                while j >= 0 and fresh[j]:
                    ok = _contract_row(
                        lo, hi, j, P, AB, RAY, M, t_rc, rel_tol, sweeps, bearing, attitude, q,
                        inner_sweeps, centred, work,
                    )  # fmt: skip
                    n_ctc += 1
                    progressed = True
                    if ok:
                        fresh[j] = False
                        final[j] = _split_dim(lo[j], hi[j], eps_now) < 0
                    else:
                        n = _remove_box(j, n, lo, hi, final, fresh, shaved, lp_done)
                        if n == 0:
                            return lo[:0], hi[:0], n_ctc, False
                    j = _extreme_box(lo, hi, final, n, k, side, eps_now)
                if j < 0:
                    continue
                if final[j] and lp and not lp_done[j] and q == 0:
                    lp_done[j] = True
                    n_ctc += 1
                    progressed = True
                    if not lp_contract(lo[j], hi[j], P, AB, M, t_rc, lp_dims, lps):
                        n = _remove_box(j, n, lo, hi, final, fresh, shaved, lp_done)
                        if n == 0:
                            return lo[:0], hi[:0], n_ctc, False
                    continue
                if final[j]:
                    d = 2 * k + side
                    if shaved[j, d] >= shave or n + 1 >= cap:
                        continue
                    w = hi[j, k] - lo[j, k]
                    cut = lo[j, k] + shave_frac * w if side == 0 else hi[j, k] - shave_frac * w
                    if not (w > 0.0 and lo[j, k] < cut < hi[j, k]):
                        shaved[j, d] = shave
                        continue
                    # the outer slice of box j on this face, contracted in the spare slot n
                    lo[n] = lo[j]
                    hi[n] = hi[j]
                    if side == 0:
                        hi[n, k] = cut
                    else:
                        lo[n, k] = cut
                    ok = _contract_row(
                        lo, hi, n, P, AB, RAY, M, t_rc, rel_tol, sweeps, bearing, attitude, q,
                        inner_sweeps, centred, work,
                    )  # fmt: skip
                    n_ctc += 1
                    if not ok:  # no feasible point in the slice: the face moves to the cut
                        if side == 0:
                            lo[j, k] = cut
                        else:
                            hi[j, k] = cut
                        shaved[j, d] += 1
                    else:  # every feasible point of box j is beyond the slice's bound
                        if side == 0:
                            lo[j, k] = max(lo[j, k], lo[n, k])
                        else:
                            hi[j, k] = min(hi[j, k], hi[n, k])
                        shaved[j, d] = shave
                    progressed = True
                    continue
                # the direction is settled when the extreme box is narrower than ε
                # in k and than relax·ε in the other coordinates
                for c in range(dim):
                    eps_dir[c] = eps_now[c] if c == k else eps_now[c] * relax
                s = _split_dim(lo[j], hi[j], eps_dir)
                if s < 0:
                    continue
                if n + 1 >= cap:
                    truncated = True
                    continue
                mid = 0.5 * (lo[j, s] + hi[j, s])
                # children: j keeps the lower half, n gets the upper half; both are
                # contracted when they are first extreme in some direction
                lo[n] = lo[j]
                hi[n] = hi[j]
                hi[j, s] = mid
                lo[n, s] = mid
                for c in (j, n):
                    fresh[c] = True
                    final[c] = False
                    shaved[c] = 0
                    lp_done[c] = False
                n += 1
                progressed = True
        if not progressed:
            break
    return lo[:n].copy(), hi[:n].copy(), n_ctc, truncated


@round_to_nearest
def hull_paving(
    ctc: Contractor,
    prior_lo: np.ndarray,
    prior_hi: np.ndarray,
    eps: np.ndarray | None = None,
    max_boxes: int = 20000,
    relax: float = 1.0,
    eps_rel: float = 0.0,
    shave: int = 0,
    shave_frac: float = SHAVE_FRAC,
    centred: int = DEFAULT_CENTRED,
    lp: bool = DEFAULT_LP,
) -> Subpaving:
    """Outer subpaving refined only where it decides the hull (compiled fast path).

    Same hull as :func:`outer_sivia` at the same ε (up to the order of the
    splits), far fewer contractions; the boxes inside the hull are left
    large. ``ctc`` must provide ``hull_kernel_args()`` (the frame
    contractors do); :func:`pave` chooses this paver when it can.

    ``relax > 1`` settles a hull direction as soon as its extreme box is
    narrower than ε along that direction and than ``relax·ε`` across it:
    fewer splits, a slightly wider hull, still an outer subpaving (measured
    on the paper flight with relax = 2: 1.3x faster, widths x/y/yaw +3/+6/+7 %).

    Tighter hulls (see ``docs/solver.md``, "Hull tightness"): ``eps_rel > 0``
    refines each coordinate to ``min(ε_k, eps_rel · hull width_k)``;
    ``shave > 0`` shaves the final extreme boxes (up to ``shave`` slices of
    ``shave_frac`` of their width per face). Both keep every feasible point.
    """
    eps = DEFAULT_EPS if eps is None else np.asarray(eps, float)
    if not relax >= 1.0:
        raise ValueError(f"relax must be >= 1, got {relax!r}")
    if not (eps_rel >= 0.0 and math.isfinite(eps_rel)):
        raise ValueError(f"eps_rel must be a finite number >= 0, got {eps_rel!r}")
    if int(shave) != shave or shave < 0:
        raise ValueError(f"shave must be an integer >= 0, got {shave!r}")
    if not 0.0 < shave_frac < 1.0:
        raise ValueError(f"shave_frac must be in (0, 1), got {shave_frac!r}")
    args = ctc.hull_kernel_args()
    if args[0].shape[0] == 0:  # no detection: the prior is the domain
        lo = np.array(prior_lo, float).reshape(1, -1)
        hi = np.array(prior_hi, float).reshape(1, -1)
        return Subpaving(lo, hi, n_contractions=0)
    lo, hi, n_ctc, truncated = _hull_paver_kernel(
        np.asarray(prior_lo, float),
        np.asarray(prior_hi, float),
        eps,
        int(max_boxes),
        *args[:9],
        float(relax),
        *args[9:],
        int(centred),
        float(eps_rel),
        int(shave),
        float(shave_frac),
        bool(lp),
    )
    return Subpaving(lo, hi, n_contractions=int(n_ctc), truncated=bool(truncated))


@round_to_nearest
def pave(
    x: tuple[np.ndarray, np.ndarray],
    ctc: Contractor,
    eps: np.ndarray | None = None,
    *,
    hull: bool = True,
    max_boxes: int = 20000,
    relax: float = 1.0,
    eps_rel: float = 0.0,
    shave: int = 0,
    centred: int = DEFAULT_CENTRED,
    lp: bool = DEFAULT_LP,
) -> Subpaving:
    """Outer subpaving of the set of ``ctc`` inside the box ``x = (lo, hi)``.

    The one entry point of the pavers, over any contractor (codac's
    ``pave(x, ctc, eps)``):

    - box contractors (:class:`~ivpose.sets.contractors.CtcBox`, e.g. a
      position fix) in an intersection ``ctc1 & CtcBox(...)`` are folded into
      ``x`` first (exact: contracting by a fixed box commutes with bisection);
    - ``hull=True`` (default) refines only the boxes that decide the hull:
      the compiled loop when the contractor provides ``hull_kernel_args()``
      (the frame contractor and its q-relaxation), else OuterSIVIA, which
      gives the same hull;
    - ``hull=False``: OuterSIVIA to ε everywhere (the shape of the set).

    Parameters
    ----------
    x : (ndarray, ndarray)
        Lower and upper corners of the initial box (infinite bounds allowed).
    ctc : Contractor
    eps : ndarray, optional
        Precision per coordinate (``inf``: never bisect); :data:`DEFAULT_EPS`.
    hull, max_boxes, relax, eps_rel, shave
        As above; ``max_boxes`` bounds the contractions (sound truncation),
        ``relax``, ``eps_rel`` and ``shave`` are the hull paver's settings
        (:func:`hull_paving`; OuterSIVIA ignores them).
    """
    lo = np.array(x[0], float)
    hi = np.array(x[1], float)
    parts = ctc.parts if isinstance(ctc, CtcIntersection) else [ctc]
    rest = []
    for part in parts:
        if isinstance(part, CtcBox):
            np.maximum(lo, part.box_lo, out=lo)
            np.minimum(hi, part.box_hi, out=hi)
        else:
            rest.append(part)
    if np.any(lo > hi):
        return Subpaving(np.empty((0, lo.size)), np.empty((0, lo.size)))
    if not rest:
        return Subpaving(lo.reshape(1, -1), hi.reshape(1, -1))
    core = rest[0] if len(rest) == 1 else CtcIntersection(rest)
    if hull and hasattr(core, "hull_kernel_args"):
        return hull_paving(
            core, lo, hi, eps, max_boxes, relax=relax, eps_rel=eps_rel, shave=shave,
            centred=centred, lp=lp,
        )  # fmt: skip
    return outer_sivia(core, lo, hi, eps, max_boxes)
