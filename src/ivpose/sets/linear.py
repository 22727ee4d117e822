"""Linear relaxation of a frame on a small box, and its rigorous LP bounds.

On a box narrow enough that the centred form of every detection is tight
(:func:`ivpose.sets.contractors.centred_setup`), each side of each image box
``v · p_c >= 0`` is implied, for every pose ``z`` of the box, by one linear
inequality with point coefficients in ``w = z - m`` (``m`` the box's
midpoint)::

    ā · w >= β,   β = -(F0_hi + Σ_k rad_k r_k)

where ``F0 + Σ_k [a_k] w_k`` is the centred form (``[a_k]`` the interval
coefficients, ``ā_k`` any point of them, ``rad_k`` bounds ``|a_k - ā_k|``,
``r_k`` bounds ``|w_k|`` on the box). Propagating each row alone (HC4) is
blind to the correlations between detections; the linear program over all
rows gives the box's extent in x, y, yaw as the whole frame allows it.

The LP is solved in floating point (dense tableau simplex with Bland's
rule, :func:`simplex_duals`), which only supplies multipliers ``y >= 0``;
the bound itself is rigorous for *any* ``y >= 0`` (Neumaier and
Shcherbina, "Safe bounds in linear and mixed-integer linear programming",
2004): for every ``w`` of the box satisfying the rows,

    c · w >= min_{w in box} (c - Σ_r y_r ā_r) · w + Σ_r y_r β_r,

evaluated with outward rounding (:func:`lp_lower_bound`). A wrong or
inaccurate simplex can make the bound weaker, never unsound. Why by hand:
this runs inside the compiled hull paver, thousands of tiny LPs (6
variables, 4 rows per detection) per second, where a call to a library
solver would cost more than the whole frame.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ivpose.interval.core import add, mul, scale, sub
from ivpose.interval.rounding import add_down, add_up, mul_down, mul_up, sub_up
from ivpose.sets.contractors import centred_gradients, centred_setup, new_centred_scratch

#: Pivot and feasibility tolerances of the float simplex (only its tightness depends on them).
PIVOT_TOL = 1e-12
FEAS_TOL = 1e-10
MAX_PIVOTS = 400
#: LP rounds per box, and the relative shrink of a coordinate that triggers another one.
LP_ROUNDS = 2
LP_REPEAT = 0.3


@njit(cache=True, error_model="numpy")
def _row(lo, hi, P, v0, v1, v2, cs, A, beta, r):
    """Row ``r`` of the relaxation for the side ``v · p_c >= 0``; False if it cannot be formed."""
    om, _, U, _, C, _, _, g, _ = cs
    # F0 = Σ_k u_k (P_k - m_k) - v · C, coefficients [a_k] = -u_k (k < 3), G_i (angles)
    f0l, f0h = 0.0, 0.0
    vv = (v0, v1, v2)
    radsum = 0.0
    for k in range(6):
        al, ah = 0.0, 0.0
        for j in range(3):
            vj = vv[j]
            if vj == 0.0:
                continue
            src = U[j, k] if k < 3 else g[k - 3, j]
            pl, ph = scale(vj, src[0], src[1])
            al, ah = add(al, ah, pl, ph)
        if k < 3:
            m = 0.5 * (lo[k] + hi[k])
            m = min(max(m, lo[k]), hi[k])
            dl, dh = sub(P[k, 0], P[k, 1], m, m)
            pl, ph = mul(al, ah, dl, dh)
            f0l, f0h = add(f0l, f0h, pl, ph)
            al, ah = -ah, -al  # coefficient of w_k = t_k - m_k
        else:
            m = om[k - 3]
        if not (math.isfinite(al) and math.isfinite(ah)):
            return False
        a_mid = 0.5 * (al + ah)
        rad = max(sub_up(a_mid, al), sub_up(ah, a_mid))
        r_k = max(sub_up(m, lo[k]), sub_up(hi[k], m))
        A[r, k] = a_mid
        radsum = add_up(radsum, mul_up(rad, r_k))
    for j in range(3):
        if vv[j] != 0.0:
            pl, ph = scale(-vv[j], C[j, 0], C[j, 1])
            f0l, f0h = add(f0l, f0h, pl, ph)
    b = -add_up(f0h, radsum)
    if not math.isfinite(b):
        return False
    beta[r] = b
    return True


@njit(cache=True, error_model="numpy")
def relaxation_rows(lo, hi, P, AB, M, t_rc, cs, A, beta):
    """Rows ``A w >= beta`` (returns their number, -1 if the box is not suitable).

    ``A`` (4k, 6), ``beta`` (4k,) are filled for every finite side of every
    detection; ``w = z - m`` with ``m`` the midpoint of the box (angles: the
    expansion point ``om`` of :func:`centred_setup`, the same midpoint).
    """
    if not centred_setup(lo, hi, M, t_rc, cs):
        return -1
    n = 0
    for d in range(P.shape[0]):
        centred_gradients(lo, hi, P[d], cs)
        ab = AB[d]
        for s in range(4):
            bound = ab[s]
            if not math.isfinite(bound):
                continue
            if s == 0:
                ok = _row(lo, hi, P[d], 1.0, 0.0, -bound, cs, A, beta, n)
            elif s == 1:
                ok = _row(lo, hi, P[d], -1.0, 0.0, bound, cs, A, beta, n)
            elif s == 2:
                ok = _row(lo, hi, P[d], 0.0, 1.0, -bound, cs, A, beta, n)
            else:
                ok = _row(lo, hi, P[d], 0.0, -1.0, bound, cs, A, beta, n)
            if ok:
                n += 1
    return n


@njit(cache=True, error_model="numpy")
def _pivot(T, basis, r, c):
    """Gauss-Jordan pivot of the tableau ``T`` on row ``r``, column ``c``."""
    T[r] /= T[r, c]
    for i in range(T.shape[0]):
        if i != r and T[i, c] != 0.0:
            T[i] -= T[i, c] * T[r]
    basis[r] = c


@njit(cache=True, error_model="numpy")
def _run(T, basis, n_enter):
    """Simplex iterations on ``T`` (objective in the last row).

    Dantzig's rule (most negative reduced cost), Bland's rule (first
    negative one, a cycle-free rule) after ``MAX_PIVOTS // 4`` pivots. Only
    the first ``n_enter`` columns may enter. Returns False if the pivot
    budget ran out or the objective is unbounded.
    """
    R = T.shape[0] - 1
    N = T.shape[1] - 1
    for it in range(MAX_PIVOTS):
        c = -1
        best_d = -FEAS_TOL
        for j in range(n_enter):
            if T[R, j] < best_d:
                c = j
                best_d = T[R, j]
                if it >= MAX_PIVOTS // 4:
                    break
        if c < 0:
            return True
        r = -1
        best = math.inf
        for i in range(R):
            if T[i, c] > PIVOT_TOL:
                q = T[i, N] / T[i, c]
                if q < best - 1e-15 or (q <= best + 1e-15 and r >= 0 and basis[i] < basis[r]):
                    best = q
                    r = i
        if r < 0:
            return False
        _pivot(T, basis, r, c)
    return False


@njit(cache=True, error_model="numpy")
def simplex_start(A, beta, n, wl, wh, T, basis, y):
    """Tableau of ``A w >= beta``, ``wl <= w <= wh`` at a feasible basis (phase 1).

    Variables ``v = w - wl`` in ``[0, h]``; rows ``-A v + s = A wl - beta``
    then ``v + s = h``; rows with a negative right-hand side are negated and
    given an artificial variable, which phase 1 drives out. ``T`` must have
    ``n + 7`` rows and ``7 + 2 (n + 6)`` columns (6 variables). Returns 1 at
    a feasible basis, 2 when the float LP looks infeasible (``y`` (n,) then
    holds phase 1's multipliers, a candidate Farkas certificate for
    :func:`lp_lower_bound` with ``c = 0``), 0 on failure.
    """
    dim = A.shape[1]
    R = n + dim
    N = dim + R + R  # structural, slacks, artificials
    T[: R + 1, : N + 1] = 0.0
    any_art = False
    for i in range(R):
        if i < n:
            rhs = -beta[i]
            for j in range(dim):
                T[i, j] = -A[i, j]
                rhs += A[i, j] * wl[j]
        else:
            T[i, i - n] = 1.0
            rhs = wh[i - n] - wl[i - n]
        T[i, dim + i] = 1.0
        T[i, N] = rhs
        if rhs < 0.0:
            T[i, : N + 1] = -T[i, : N + 1]
            T[i, dim + R + i] = 1.0
            basis[i] = dim + R + i
            T[R, : N + 1] -= T[i, : N + 1]
            any_art = True
        else:
            basis[i] = dim + i
    if not any_art:
        return 1
    for i in range(R):
        T[R, dim + R + i] = 0.0
    if not _run(T[: R + 1, : N + 1], basis, dim + R):
        return 0
    scale_b = 1.0
    for i in range(R):
        scale_b = max(scale_b, abs(T[i, N]))
    if -T[R, N] > FEAS_TOL * scale_b:
        for i in range(n):
            y[i] = max(T[R, dim + i], 0.0)
        return 2
    return 1


@njit(cache=True, error_model="numpy")
def simplex_duals(T, basis, n, c, y):
    """Float multipliers ``y >= 0`` (n,) of ``min c·w`` from a feasible tableau (phase 2).

    ``T``, ``basis`` from :func:`simplex_start` (or a previous call: the
    optimal basis of one objective is a feasible start for the next).
    Returns True at an optimum; ``y`` is then the reduced cost of each
    row's slack (negating a row negates both its slack column and its
    dual). Nothing here needs to be exact: the bound of
    :func:`lp_lower_bound` is rigorous for any ``y >= 0``.
    """
    dim = c.shape[0]
    R = n + dim
    N = dim + R + R
    Tv = T[: R + 1, : N + 1]
    Tv[R] = 0.0
    for j in range(dim):
        Tv[R, j] = c[j]
    for i in range(R):
        b = basis[i]
        if b < dim and c[b] != 0.0:
            Tv[R] -= c[b] * Tv[i]
    if not _run(Tv, basis, dim + R):
        return False
    for i in range(n):
        y[i] = max(Tv[R, dim + i], 0.0)
    return True


@njit(cache=True, error_model="numpy")
def lp_lower_bound(A, beta, n, y, wl, wh, c):
    """Rigorous lower bound of ``c · w`` over ``{w in [wl, wh] : A w >= beta}``.

    For any ``y >= 0``: ``c·w >= (c - Σ y_r A_r)·w + Σ y_r beta_r`` on that
    set, and the right-hand side is bounded below over the box with outward
    rounding. ``-inf`` when a product overflows.
    """
    dim = A.shape[1]
    acc = 0.0
    for j in range(dim):
        rl, rh = c[j], c[j]
        for r in range(n):
            if y[r] != 0.0:
                pl, ph = scale(-y[r], A[r, j], A[r, j])
                rl, rh = add(rl, rh, pl, ph)
        pl, _ = mul(rl, rh, wl[j], wh[j])
        acc = add_down(acc, pl)
    for r in range(n):
        if y[r] != 0.0:
            acc = add_down(acc, mul_down(y[r], beta[r]))
    return acc if math.isfinite(acc) else -math.inf


@njit(cache=True, error_model="numpy")
def new_lp_scratch(n_det):
    """Work arrays of :func:`lp_contract` for up to ``n_det`` detections."""
    n = 4 * n_det
    A = np.empty((n, 6))
    beta = np.empty(n)
    y = np.empty(n)
    T = np.empty((n + 7, 7 + 2 * (n + 6)))
    basis = np.empty(n + 6, dtype=np.int64)
    return A, beta, y, T, basis, new_centred_scratch()


@njit(cache=True, error_model="numpy")
def lp_contract(lo, hi, P, AB, M, t_rc, dims, lps, rounds=LP_ROUNDS):
    """Contract ``lo, hi`` (6,) in place in the coordinates ``dims`` by the frame's LP.

    Returns False only when the box is proved empty: a lower bound above an
    upper bound, or phase 1's multipliers ``y`` with ``0 >= min_box(-Σ y_r
    A_r · w) + Σ y_r beta_r > 0`` (a rigorous Farkas certificate). Each
    bound is ``m_k ± lp_lower_bound`` with the multipliers of the float
    simplex (one phase 1, then one warm-started phase 2 per bound); the box
    is left unchanged where the simplex fails. The relaxation is rebuilt on
    the contracted box (tighter: narrower angles, a nearer centre) up to
    ``rounds`` times while some coordinate of ``dims`` loses more than
    :data:`LP_REPEAT` of its width.
    """
    A, beta, y, T, basis, cs = lps
    dim = 6
    m = np.empty(dim)
    wl = np.empty(dim)
    wh = np.empty(dim)
    c = np.zeros(dim)
    w0 = np.empty(dim)
    for _ in range(rounds):
        n = relaxation_rows(lo, hi, P, AB, M, t_rc, cs, A, beta)
        if n <= 0:
            return True
        for k in range(dim):
            w0[k] = hi[k] - lo[k]
            mk = 0.5 * (lo[k] + hi[k])
            m[k] = min(max(mk, lo[k]), hi[k])
            wl[k], wh[k] = sub(lo[k], hi[k], m[k], m[k])
        c[:] = 0.0
        status = simplex_start(A, beta, n, wl, wh, T, basis, y)
        if status == 2:  # proved empty if 0 = 0·w >= (a positive rigorous bound)
            return not lp_lower_bound(A, beta, n, y, wl, wh, c) > 0.0
        if status != 1:
            return True
        for k in dims:
            for side in range(2):
                c[:] = 0.0
                c[k] = 1.0 if side == 0 else -1.0
                if not simplex_duals(T, basis, n, c, y):
                    continue
                bnd = lp_lower_bound(A, beta, n, y, wl, wh, c)
                if not math.isfinite(bnd):
                    continue
                if side == 0:
                    new = add_down(m[k], bnd)
                    if new > lo[k]:
                        lo[k] = new
                else:
                    new = sub_up(m[k], bnd)
                    if new < hi[k]:
                        hi[k] = new
                if lo[k] > hi[k]:
                    return False
                wl[k], wh[k] = sub(lo[k], hi[k], m[k], m[k])
        again = False
        for k in dims:
            if hi[k] - lo[k] < (1.0 - LP_REPEAT) * w0[k]:
                again = True
        if not again:
            break
    return True
