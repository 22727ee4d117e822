"""Rauch-Tung-Striebel smoothing of the EKF over a flight.

The causal filter of :mod:`ivpose.baselines.ekf` estimates the pose at frame
``k`` from the measurements up to ``k``. Once a flight has been recorded, the
measurements after ``k`` also say where the drone was at ``k``; the RTS
smoother (Rauch, Tung & Striebel 1965; Särkkä, *Bayesian Filtering and
Smoothing*, 2013, §8.2 for the extended form) adds them with one backward
pass over the filter's stored states:

.. math::

    C_k = P_k F_k^T (P^-_{k+1})^{-1}, \\quad
    x^s_k = x_k + C_k (x^s_{k+1} - x^-_{k+1}), \\quad
    P^s_k = P_k + C_k (P^s_{k+1} - P^-_{k+1}) C_k^T,

where ``(x_k, P_k)`` is the filter after frame ``k``'s updates, ``x^-_{k+1},
P^-_{k+1}`` its prediction to frame ``k + 1`` and ``F_k`` the transition
Jacobian of that prediction (:meth:`EKF.predict`). The prediction is
recomputed here from the stored state (the same deterministic integration the
filter ran), so the filter loop stores nothing more than its states. A chain
ends where the filter was re-initialised: the next state is not a prediction
of the previous one.

Why by hand: ``filterpy``'s ``rts_smoother`` takes one constant linear ``F``
and ``Q`` for every step; here each step's ``F`` and ``Q`` come from the
non-linear kinematics over that step's velocity rows, and angles wrap. The
backward passes are compiled with Numba (``_rts_kernel``, ``_between_kernel``:
a whole chain per call, each step's prediction by the filter's own compiled
propagation), since per-step Python on 6x6 matrices cost far more than the
arithmetic over the ~4,000 epochs of a flight.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import numpy as np
from numba import njit

from ivpose.baselines.ekf import EKF, EKFConfig, propagate_kernel, run_ekf, wrap_angles
from ivpose.baselines.smallmat import mm6, mv, sandwich6, solve
from ivpose.model.covariance import covariance_columns
from ivpose.model.epoch import Epoch
from ivpose.model.flight import Dataset

_AXES = ("x", "y", "z", "roll", "pitch", "yaw")


def snapshot(ekf: EKF) -> EKF:
    """An independent copy of the filter's state (camera and configuration shared)."""
    f = copy.copy(ekf)
    f.x, f.P = ekf.x.copy(), ekf.P.copy()
    return f


def propagate(ekf: EKF, velocity: np.ndarray, t0: float, t1: float) -> tuple[EKF, np.ndarray]:
    """A copy of ``ekf`` (at ``t0``) predicted to ``t1``, and the transition Jacobian.

    Parameters
    ----------
    ekf : EKF
        The filter at ``t0`` (not modified).
    velocity : ndarray, shape (n, 7)
        The dataset's velocity rows (:func:`velocity_segments`).
    t0, t1 : float
        Start and end times (s).

    Returns
    -------
    (EKF, ndarray)
        The predicted filter and ``F = d x(t1) / d x(t0)``, shape ``(6, 6)``.
    """
    f = snapshot(ekf)
    return f, f.propagate(velocity, t0, t1)


@njit(cache=True, error_model="numpy")
def _gain_kernel(P: np.ndarray, P_pred: np.ndarray, F: np.ndarray) -> np.ndarray:
    """:func:`smoothing_gain`."""
    return np.ascontiguousarray(solve(P_pred, mm6(F, P))[1].T)  # P_pred positive definite


@njit(cache=True, error_model="numpy")
def _correct_kernel(
    x: np.ndarray,
    P: np.ndarray,
    x_pred: np.ndarray,
    P_pred: np.ndarray,
    F: np.ndarray,
    x_next: np.ndarray,
    P_next: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`correct` on arrays."""
    C = _gain_kernel(P, P_pred, F)
    d = x_next - x_pred
    wrap_angles(d)
    x_s = x + mv(C, d)
    wrap_angles(x_s)
    P_s = P + sandwich6(C, P_next - P_pred)
    return x_s, 0.5 * (P_s + P_s.T)


@njit(cache=True, error_model="numpy")
def _rts_kernel(
    times: np.ndarray,
    xs: np.ndarray,
    Ps: np.ndarray,
    velocity: np.ndarray,
    max_steps: np.ndarray,
    Q_us: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rts_smooth` on arrays (state ``k``'s own ``max_step`` and ``Q_u``)."""
    n = xs.shape[0]
    out_x, out_P = xs.copy(), Ps.copy()
    for k in range(n - 2, -1, -1):
        x_pred, P_pred, F = propagate_kernel(
            xs[k], Ps[k], velocity, times[k], times[k + 1], max_steps[k], Q_us[k]
        )
        out_x[k], out_P[k] = _correct_kernel(
            xs[k], Ps[k], x_pred, P_pred, F, out_x[k + 1], out_P[k + 1]
        )
    return out_x, out_P


@njit(cache=True, error_model="numpy")
def _between_kernel(
    x: np.ndarray,
    P: np.ndarray,
    t0: float,
    nodes: np.ndarray,
    velocity: np.ndarray,
    max_step: float,
    Q_u: np.ndarray,
    smooth: bool,
    x_after: np.ndarray,
    P_after: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`states_between` on arrays (``nodes`` ends with ``t1`` when ``smooth``)."""
    m = nodes.shape[0]
    xs, Ps, Fs = np.empty((m, 6)), np.empty((m, 6, 6)), np.empty((m, 6, 6))
    t = t0
    for k in range(m):
        x, P, F = propagate_kernel(x, P, velocity, t, nodes[k], max_step, Q_u)
        xs[k], Ps[k], Fs[k] = x, P, F
        t = nodes[k]
    if not smooth:
        return xs, Ps
    out_x, out_P = np.empty((m - 1, 6)), np.empty((m - 1, 6, 6))
    x_s, P_s = x_after, P_after
    for k in range(m - 2, -1, -1):
        x_s, P_s = _correct_kernel(xs[k], Ps[k], xs[k + 1], Ps[k + 1], Fs[k + 1], x_s, P_s)
        out_x[k], out_P[k] = x_s, P_s
    return out_x, out_P


def smoothing_gain(state: EKF, predicted: EKF, F: np.ndarray) -> np.ndarray:
    """``C = P F^T (P^-)^{-1}`` (``P^-`` symmetric positive definite)."""
    return _gain_kernel(*(np.ascontiguousarray(a, dtype=float) for a in (state.P, predicted.P, F)))


def correct(
    state: EKF, predicted: EKF, F: np.ndarray, x_next: np.ndarray, P_next: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """One backward RTS step: the smoothed ``(x, P)`` at ``state``'s time.

    Parameters
    ----------
    state : EKF
        The filter at this time.
    predicted : EKF
        ``state`` predicted to the next smoothed time (:func:`propagate`).
    F : ndarray, shape (6, 6)
        Transition Jacobian of that prediction.
    x_next, P_next : ndarray
        The smoothed state and covariance at the next time.
    """
    arrays = (state.x, state.P, predicted.x, predicted.P, F, x_next, P_next)
    return _correct_kernel(*(np.ascontiguousarray(a, dtype=float) for a in arrays))


def rts_smooth(
    times: Sequence[float], states: Sequence[EKF], velocity: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Smoothed states of one chain of filter states.

    Parameters
    ----------
    times : sequence of float
        Increasing times of the states (s).
    states : sequence of EKF
        The filter after each time's updates; ``states[k + 1]`` must be
        ``states[k]`` predicted with ``velocity`` and then updated (no
        re-initialisation in between).
    velocity : ndarray, shape (n, 7)
        The dataset's velocity rows.

    Returns
    -------
    list of (x, P)
        The smoothed state and covariance at each time; the last one is the
        filter's.
    """
    if len(states) == 0:
        return []
    xs, Ps = _rts_kernel(
        np.asarray(times, float),
        np.array([s.x for s in states], float),
        np.array([s.P for s in states], float),
        np.ascontiguousarray(velocity, dtype=float).reshape(-1, 7),
        np.array([s.config.max_step for s in states], float),
        np.array([s.Q_u for s in states], float),
    )
    return list(zip(xs, Ps, strict=True))


def states_between(
    state: EKF,
    t0: float,
    times: Sequence[float],
    velocity: np.ndarray,
    after: tuple[float, np.ndarray, np.ndarray] | None = None,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The states at ``times``, between two filter states, smoothed when the later one is known.

    The filter is predicted through ``t0 < times[0] < ... < times[-1]`` (each
    span once). With ``after = (t1, x_s, P_s)``, the smoothed state at the
    next filter time ``t1 > times[-1]``, the RTS recursion then runs backward
    through the same nodes (no measurement between them), so each time gets
    the smoothed state; without it, the filter's prediction.

    Parameters
    ----------
    state : EKF
        The filter at ``t0``.
    t0 : float
        Its time (s).
    times : sequence of float
        Increasing times after ``t0`` (and before ``t1``).
    velocity : ndarray, shape (n, 7)
        The dataset's velocity rows.
    after : tuple, optional
        ``(t1, x, P)``: the smoothed state at the next filter time.

    Returns
    -------
    list of (x, P)
        One per time.
    """
    nodes = [*map(float, times), *([] if after is None else [float(after[0])])]
    x_after, P_after = (np.zeros(6), np.zeros((6, 6))) if after is None else after[1:]
    xs, Ps = _between_kernel(
        state.x, state.P, float(t0), np.array(nodes, float),
        np.ascontiguousarray(velocity, dtype=float).reshape(-1, 7),
        float(state.config.max_step), state.Q_u, after is not None,
        np.ascontiguousarray(x_after, dtype=float), np.ascontiguousarray(P_after, dtype=float),
    )  # fmt: skip
    return list(zip(xs, Ps, strict=True))


def filter_chains(states: dict[int, EKF], filt: Sequence[Epoch]) -> list[list[int]]:
    """Runs of frame indices whose filter state is the prediction-and-update of the previous.

    Parameters
    ----------
    states : dict
        Frame index -> the filter after that frame (frames without one are absent).
    filt : sequence of Epoch
        :func:`run_ekf`'s epochs, one per frame: a run restarts at a
        re-initialisation (the EKF's own from PnP, ``extra["reinit"]``, or the
        hybrid's from the domain, ``extra["hybrid_reinit"]``).
    """
    chains: list[list[int]] = []
    run: list[int] = []
    for i, e in enumerate(filt):
        restart = e.extra.get("reinit", 0) or e.extra.get("hybrid_reinit", 0)
        if i not in states or restart:
            if run:
                chains.append(run)
            run = [i] if i in states else []
        else:
            run.append(i)
    if run:
        chains.append(run)
    return chains


def smooth_flight(
    frame_t: np.ndarray, velocity: np.ndarray, states: dict[int, EKF], filt: Sequence[Epoch]
) -> tuple[dict[int, tuple[np.ndarray, np.ndarray]], dict[int, int]]:
    """Smoothed ``(x, P)`` of every frame with a filter state, chain by chain.

    Returns the smoothed states (frame index -> ``(x, P)``) and, for every
    frame but the last of its chain, the next frame index of the chain.
    """
    smoothed: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    following: dict[int, int] = {}
    for chain in filter_chains(states, filt):
        times = [float(frame_t[i]) for i in chain]
        got = rts_smooth(times, [states[i] for i in chain], velocity)
        smoothed.update(zip(chain, got, strict=True))
        following.update(zip(chain[:-1], chain[1:], strict=True))
    return smoothed, following


def run_rts(dataset: Dataset, config: EKFConfig | None = None) -> list[Epoch]:
    """The EKF baseline smoothed over the flight (EKF-RTS, no domain involved).

    Parameters
    ----------
    dataset : Dataset
        The flight (its ground truth, if any, is never read).
    config : EKFConfig, optional
        As :func:`run_ekf`.

    Returns
    -------
    list of Epoch
        :func:`run_ekf`'s epochs with the smoothed state as the estimate and
        the smoothed covariance in ``sd_*`` / ``cov_*``.
    """
    states: dict[int, EKF] = {}

    def record(i: int, ekf: EKF | None, n_gated: int) -> tuple[EKF | None, dict]:
        if ekf is not None:
            states[i] = snapshot(ekf)
        return ekf, {}

    epochs = run_ekf(dataset, config, after_frame=record)
    smoothed, _ = smooth_flight(dataset.frame_t, dataset.velocity, states, epochs)
    for i, (x, P) in smoothed.items():
        e = epochs[i]
        e.estimate = x
        e.extra.update({f"sd_{ax}": float(np.sqrt(P[k, k])) for k, ax in enumerate(_AXES)})
        e.extra.update(covariance_columns(P))
    return epochs


__all__ = [
    "correct",
    "filter_chains",
    "propagate",
    "rts_smooth",
    "run_rts",
    "smooth_flight",
    "smoothing_gain",
    "snapshot",
    "states_between",
]
