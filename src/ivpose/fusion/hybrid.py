"""The hybrid point estimate: a filter kept inside the guaranteed domain.

The project's EKF (:mod:`ivpose.baselines.ekf`) runs alongside the set
estimator on the same measurements. After each frame's updates the filter is
confronted with that frame's guaranteed domain (the hull of the set
estimator's image epoch, which holds the true pose whenever every measurement
respects its bound):

* **inside**: nothing changes;
* **outside, by at most** ``n_sigma`` of its own standard deviations on every
  bounded coordinate: its state is *projected* into the hull (each coordinate
  clipped to ``[lo, hi]``; an angle outside its interval modulo 2π moves to
  the nearer end, then is wrapped to ``[-π, π)``), covariance unchanged, and
  the filter continues from there (``hybrid_projected = 1``);
* **outside by more** on some coordinate (the domain proves the filter
  wrong): the filter is *re-initialised* at its projection into the hull,
  each bounded variance widened to ``max(P_kk, width² / 12) + gap²``
  (``hybrid_reinit = 1``); not initialised yet while the domain is bounded:
  started at the hull centre with the covariance of the uniform law on the
  hull, ``diag(width² / 12)``.

Coordinates the domain does not bound, and frames where the set estimator
reports a fault, leave the filter alone. So do *suspect* frames: when the
EKF's gate rejects a detection, that detection may be out of its bound, and
the set estimator may have used it without noticing (its domain is then not
guaranteed and can be far from the truth, until its next restart). From such
a frame on, and for ``hold`` frames after the last rejection (default 10,
about 1.4 s at the paper's frame rate, chosen a priori), or until the set
estimator restarts (a fault frame), the filter is neither projected nor
re-initialised (``hybrid_suspect = 1``).

**Reported estimate.** By default (``smooth=True``) the constrained filter's
states are then smoothed over the whole flight by a Rauch-Tung-Striebel pass
(:mod:`ivpose.fusion.smoother`; chains end at re-initialisations), which also
uses the measurements after each epoch; predict epochs get the smoothed state
at their own time. ``smooth=False`` reports the causal filter instead (what
a live system has at each instant; predict epochs get the last image state
propagated with the measured velocities). The reported state is then
confronted with the epoch's hull once more: inside, it is reported as is;
outside by at most ``n_sigma`` of its own standard deviations on every
bounded coordinate, it is clipped into the hull (``hybrid_projected = 1``);
outside by more, the two disagree beyond what the filter allows and one of
them is wrong (a domain built on an out-of-bound detection that no gate
caught, or a filter gone astray): the state is reported unclipped and the
epoch says so (``hybrid_conflict = 1``). Suspect epochs are reported
unclipped too. An estimate outside the hull is still covered by the
protection levels (:mod:`ivpose.estimation.protection`) whenever the hull
holds the truth. Ground truth is never read.

Why a layer of its own (``fusion``): it needs both the set estimator's
output (``estimation``) and the EKF (``baselines``), which are independent
layers. Moving the EKF into ``estimation`` would tie the guaranteed layer to
OpenCV (the EKF starts from PnP) and to a filter with no guarantee; putting
the hybrid in ``evaluation`` would make ``ivpose run`` depend on the scoring
layer. ``run_ekf`` takes a hook (``after_frame``) so that the EKF loop is not
duplicated here.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import numpy as np

from ivpose.baselines.ekf import EKF, EKFConfig, run_ekf
from ivpose.fusion import Estimate
from ivpose.fusion.smoother import smooth_flight, snapshot, states_between
from ivpose.model.angles import TWO_PI, angle_contained, wrap_angle
from ivpose.model.epoch import Epoch
from ivpose.model.flight import Dataset

#: Centre columns written next to a hybrid estimate (the spec's default estimate).
CENTRE_COLUMNS = tuple(f"centre_{ax}" for ax in ("x", "y", "z", "roll", "pitch", "yaw"))
#: Smallest standard deviation of a re-initialised filter (m, rad).
MIN_SIGMA = 1e-6


def outside(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per coordinate, the distance from ``x`` to ``[lo, hi]`` and the projection of ``x``.

    Unbounded coordinates (an infinite bound; an angle interval 2π wide or
    more) have distance 0 and are left unchanged. Angles follow the
    modulo-2π rule: an angle outside its interval moves to the nearer end;
    the projection of a bounded angle is wrapped to ``[-π, π)``.

    Parameters
    ----------
    x, lo, hi : ndarray, shape (..., 6)
        Poses and boxes, broadcast together (one call for a whole flight).

    Returns
    -------
    gap, proj : ndarray, shape (..., 6)
    """
    x, lo, hi = (np.asarray(v, float) for v in (x, lo, hi))
    if not x.shape == lo.shape == hi.shape:
        x, lo, hi = np.broadcast_arrays(x, lo, hi)
    bounded = np.isfinite(lo) & np.isfinite(hi)
    with np.errstate(invalid="ignore"):
        p = np.minimum(np.maximum(x[..., :3], lo[..., :3]), hi[..., :3])
        pos_gap = np.abs(p - x[..., :3])
        a, a_lo, a_hi = x[..., 3:], lo[..., 3:], hi[..., 3:]
        free = (a_hi - a_lo >= TWO_PI) | angle_contained(a_lo, a_hi, a)
        to_lo = np.abs(wrap_angle(a_lo - a))
        to_hi = np.abs(wrap_angle(a - a_hi))
        nearer_lo = to_lo <= to_hi
        ang_gap = np.where(free, 0.0, np.where(nearer_lo, to_lo, to_hi))
        q = wrap_angle(np.where(free, a, np.where(nearer_lo, a_lo, a_hi)))
    gap = np.where(bounded, np.concatenate([pos_gap, ang_gap], axis=-1), 0.0)
    proj = np.where(bounded, np.concatenate([p, q], axis=-1), x)
    return gap, proj


def _bounded(lo: np.ndarray, hi: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)))


def _from_domain(camera, config: EKFConfig, lo: np.ndarray, hi: np.ndarray) -> EKF:
    """A filter at the hull centre with the covariance of the uniform law on the hull."""
    x0 = 0.5 * (lo + hi)
    x0[3:] = wrap_angle(x0[3:])
    return EKF(camera, config, x0, np.diag(np.maximum((hi - lo) ** 2 / 12.0, MIN_SIGMA**2)))


def _reinit(ekf: EKF, lo: np.ndarray, hi: np.ndarray, gap: np.ndarray, proj: np.ndarray) -> EKF:
    """Re-initialise a filter the domain proved wrong: at its projection, covariance widened.

    The state moves to the nearest point of the hull (the smallest correction
    the domain demands; a jump to the centre would carry the whole error of
    a domain built on an undetected out-of-bound detection). Each bounded
    coordinate's variance becomes ``max(P_kk, width^2 / 12) + gap^2`` (at least
    the uniform law on the hull, plus the error the filter was shown to
    have), correlations dropped, so that the next measurements re-estimate it.
    """
    bounded = np.isfinite(lo) & np.isfinite(hi)
    width2 = np.where(bounded, (hi - lo) ** 2, 0.0)
    var = np.diag(ekf.P).copy()
    var[bounded] = np.maximum(var, width2 / 12.0)[bounded] + gap[bounded] ** 2
    return EKF(ekf.camera, ekf.config, proj, np.diag(np.maximum(var, MIN_SIGMA**2)))


class DomainConstraint:
    """``run_ekf`` hook keeping the filter inside the guaranteed domain of each frame.

    Parameters
    ----------
    camera : Camera
    config : EKFConfig
    domains : dict
        Frame index -> hull ``(lo, hi)`` of the set estimator's ok image epoch.
    n_sigma : float
        A filter farther outside the hull than ``n_sigma`` of its standard
        deviations on some coordinate is re-initialised from the domain.
    hold : int
        Frames after a gated detection during which the domain is suspect.
    """

    def __init__(
        self, camera, config: EKFConfig, domains: dict, n_sigma: float = 3.0, hold: int = 10
    ) -> None:
        self.camera, self.config, self.domains, self.n_sigma = camera, config, domains, n_sigma
        self.hold = hold
        self.suspect_until = -1  # last frame index of the current suspicion
        self.states: dict[int, EKF] = {}  # frame index -> filter after the constraint
        self.suspect: set[int] = set()  # frame indices left unconstrained

    def __call__(self, i: int, ekf: EKF | None, n_gated: int = 0) -> tuple[EKF | None, dict]:
        info = {"hybrid_reinit": 0, "hybrid_projected": 0, "hybrid_suspect": 0}
        dom = self.domains.get(i)
        if dom is None:  # a fault: the set estimator restarts from its prior
            self.suspect_until = -1
        elif n_gated > 0:
            self.suspect_until = i + self.hold
        if dom is not None and i <= self.suspect_until:
            info["hybrid_suspect"] = 1
            self.suspect.add(i)
        elif dom is not None:
            lo, hi = dom
            if ekf is None or not ekf.healthy:
                if _bounded(lo, hi):
                    ekf = _from_domain(self.camera, self.config, lo, hi)
                    info["hybrid_reinit"] = 1
            elif not np.all((lo <= ekf.x) & (ekf.x <= hi)):  # inside: no gap, outside not needed
                gap, proj = outside(ekf.x, lo, hi)
                sd = np.sqrt(np.clip(np.diag(ekf.P), 0.0, None))
                if np.any(gap > self.n_sigma * sd):
                    ekf = _reinit(ekf, lo, hi, gap, proj)
                    info["hybrid_reinit"] = 1
                elif np.any(gap > 0.0):
                    ekf.x = proj
                    info["hybrid_projected"] = 1
        if ekf is not None:
            self.states[i] = snapshot(ekf)
        return ekf, info


class _Track:
    """The filter's (or the smoother's) state at every epoch of the flight."""

    def __init__(self, ds: Dataset, states: dict[int, EKF], filt: Sequence[Epoch], smooth: bool):
        self.ds, self.states = ds, states
        self.next: dict[int, int] = {}  # frame index -> next frame index of its chain
        self.smoothed: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        if smooth:
            self.smoothed, self.next = smooth_flight(ds.frame_t, ds.velocity, states, filt)

    def at_frame(self, i: int) -> tuple[np.ndarray, np.ndarray] | None:
        """``(x, P)`` at frame ``i`` (smoothed when smoothing), ``None`` without a state."""
        if i in self.smoothed:
            return self.smoothed[i]
        return (self.states[i].x, self.states[i].P) if i in self.states else None

    def between(self, i: int, times: Sequence[float]) -> list[tuple[np.ndarray, np.ndarray]]:
        """``(x, P)`` at each of the increasing ``times`` after frame ``i``, before the next."""
        if i not in self.states:
            return [None] * len(times)
        j = self.next.get(i)  # None: no later state of the same chain, the filter's prediction
        after = None if j is None else (float(self.ds.frame_t[j]), *self.smoothed[j])
        t0 = float(self.ds.frame_t[i])
        return states_between(self.states[i], t0, times, self.ds.velocity, after)


def _predict_states(track: _Track, set_epochs: Sequence[Epoch], frame_index: dict) -> dict:
    """Epoch position -> ``(x, P)`` for the ok predict epochs with a hull (or ``None``)."""
    groups: dict[int, list[int]] = {}  # frame index -> positions of its predict epochs
    last = -1
    for n, e in enumerate(set_epochs):
        if e.kind == "image":
            last = frame_index[int(e.frame)]
        elif e.ok and e.lo is not None and last >= 0:
            groups.setdefault(last, []).append(n)
    out: dict[int, tuple[np.ndarray, np.ndarray] | None] = {}
    for i, positions in groups.items():
        times = [float(set_epochs[n].t) for n in positions]
        out.update(zip(positions, track.between(i, times), strict=True))
    return out


def run_hybrid(
    ds: Dataset,
    set_epochs: Sequence[Epoch],
    config: EKFConfig | None = None,
    n_sigma: float = 3.0,
    smooth: bool = True,
) -> list[Epoch]:
    """The set estimator's epochs with the hybrid point estimate.

    Parameters
    ----------
    ds : Dataset
        The flight (ground truth, if any, is never read).
    set_epochs : sequence of Epoch
        The set estimator's output on ``ds`` (:func:`ivpose.estimation.estimator.run_flight`).
    config : EKFConfig, optional
        EKF settings (default: from the dataset's bounds, as the baseline).
    n_sigma : float
        Re-initialisation threshold (see :class:`DomainConstraint`), and the
        largest gap to the hull, in the reported state's standard
        deviations, that is clipped.
    smooth : bool
        Report the Rauch-Tung-Striebel smoothing of the constrained filter
        over the whole flight (:mod:`ivpose.fusion.smoother`; it uses the
        measurements after each epoch too) instead of the causal filter.

    Returns
    -------
    list of Epoch
        Copies of ``set_epochs`` (same domains, statuses and extension
        columns). On ``ok`` epochs with a hull the estimate is the hybrid's,
        in the hull; ``centre_x … centre_yaw`` hold the set estimator's own
        estimate (when it has one); ``hybrid_projected`` (1: the reported
        estimate was moved into the hull), ``hybrid_conflict`` (1: it lies
        outside the hull by more than ``n_sigma`` of its standard
        deviations and was left there), ``hybrid_suspect`` (1: left
        unconstrained, see :class:`DomainConstraint`; the estimate may lie
        outside the hull) and, on image epochs, ``hybrid_reinit`` (1: the
        filter was re-initialised from the domain). Where the filter has no
        state yet the set estimator's estimate is kept.
    """
    cfg = EKFConfig.from_bounds(ds.bounds) if config is None else config
    frame_index = {int(f): i for i, f in enumerate(ds.frame_ids)}
    domains = {
        frame_index[int(e.frame)]: (np.asarray(e.lo, float), np.asarray(e.hi, float))
        for e in set_epochs
        if e.kind == "image" and e.ok and e.lo is not None
    }
    hook = DomainConstraint(ds.camera, cfg, domains, n_sigma)
    filt = run_ekf(ds, cfg, after_frame=hook)
    track = _Track(ds, hook.states, filt, smooth)
    between = _predict_states(track, set_epochs, frame_index)
    # the reported states, confronted with their hulls in one vectorised call
    rows: list[tuple[int, int, tuple[np.ndarray, np.ndarray] | None]] = []
    last = -1  # index of the latest frame at or before the epoch
    for n, e in enumerate(set_epochs):  # in time order (run_flight's order)
        if e.kind == "image":
            last = frame_index[int(e.frame)]
        if e.ok and e.lo is not None:
            rows.append((n, last, track.at_frame(last) if e.kind == "image" else between.get(n)))
    with_state = [r for r in rows if r[2] is not None]
    verdict: dict[int, tuple[np.ndarray, int, int]] = {}  # position -> (x, projected, conflict)
    if with_state:
        x = np.array([s[0] for _, _, s in with_state], float)
        P = np.array([s[1] for _, _, s in with_state], float)
        sd = np.sqrt(np.clip(np.diagonal(P, axis1=1, axis2=2), 0.0, None))
        lo = np.array([set_epochs[n].lo for n, _, _ in with_state], float)
        hi = np.array([set_epochs[n].hi for n, _, _ in with_state], float)
        gap, proj = outside(x, lo, hi)
        moved = np.any(gap > 0.0, axis=1)
        far = np.any(gap > n_sigma * sd, axis=1)
        for k, (n, i, _) in enumerate(with_state):
            if i in hook.suspect or not moved[k]:
                verdict[n] = (x[k], 0, 0)
            elif far[k]:
                verdict[n] = (x[k], 0, 1)
            else:
                verdict[n] = (proj[k], 1, 0)
    frame_of = {n: i for n, i, _ in rows}
    out: list[Epoch] = []
    for n, e in enumerate(set_epochs):
        new = copy.copy(e)
        new.extra = dict(e.extra)
        out.append(new)
        if n not in frame_of:
            continue
        i = frame_of[n]
        if e.kind == "image":
            new.extra["hybrid_reinit"] = int(filt[i].extra.get("hybrid_reinit", 0))
        est, projected, conflict = verdict.get(n, (None, 0, 0))
        new.extra["hybrid_projected"] = projected
        new.extra["hybrid_conflict"] = conflict
        new.extra["hybrid_suspect"] = int(i in hook.suspect)
        if e.estimate is not None:
            new.extra.update(zip(CENTRE_COLUMNS, map(float, e.estimate), strict=True))
        if est is not None and np.all(np.isfinite(est)):
            new.estimate = est
    return out


__all__ = ["CENTRE_COLUMNS", "DomainConstraint", "Estimate", "outside", "run_hybrid"]
