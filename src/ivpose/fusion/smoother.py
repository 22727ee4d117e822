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
non-linear kinematics over that step's velocity rows, and angles wrap.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import numpy as np

from ivpose.baselines.ekf import EKF, EKFConfig, run_ekf, velocity_segments
from ivpose.model.angles import wrap_angle
from ivpose.model.covariance import covariance_columns
from ivpose.model.epoch import Epoch
from ivpose.model.flight import Dataset

_ANGLES = slice(3, 6)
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
    F = np.eye(6)
    for dt, u in velocity_segments(velocity, t0, t1):
        F = f.predict(dt, u) @ F
    return f, F


def _difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a - b`` with the angle components wrapped to ``[-pi, pi)``."""
    d = np.asarray(a, float) - np.asarray(b, float)
    d[_ANGLES] = wrap_angle(d[_ANGLES])
    return d


def smoothing_gain(state: EKF, predicted: EKF, F: np.ndarray) -> np.ndarray:
    """``C = P F^T (P^-)^{-1}`` (``P^-`` symmetric positive definite)."""
    return np.linalg.solve(predicted.P, F @ state.P).T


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
    C = smoothing_gain(state, predicted, F)
    x = state.x + C @ _difference(x_next, predicted.x)
    x[_ANGLES] = wrap_angle(x[_ANGLES])
    P = state.P + C @ (P_next - predicted.P) @ C.T
    return x, 0.5 * (P + P.T)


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
    n = len(states)
    if n == 0:
        return []
    out: list[tuple[np.ndarray, np.ndarray]] = [(np.empty(0), np.empty(0))] * n
    out[-1] = (states[-1].x.copy(), states[-1].P.copy())
    for k in range(n - 2, -1, -1):
        predicted, F = propagate(states[k], velocity, float(times[k]), float(times[k + 1]))
        out[k] = correct(states[k], predicted, F, *out[k + 1])
    return out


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
    nodes: list[EKF] = []
    jacobians: list[np.ndarray] = []  # F of the span ending at each node
    f, t = state, float(t0)
    for tn in [*map(float, times), *([] if after is None else [float(after[0])])]:
        f, F = propagate(f, velocity, t, tn)
        nodes.append(f)
        jacobians.append(F)
        t = tn
    if after is None:
        return [(n.x, n.P) for n in nodes]
    x_s, P_s = after[1], after[2]
    out: list[tuple[np.ndarray, np.ndarray]] = []
    for k in range(len(times) - 1, -1, -1):
        x_s, P_s = correct(nodes[k], nodes[k + 1], jacobians[k + 1], x_s, P_s)
        out.append((x_s, P_s))
    return out[::-1]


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
