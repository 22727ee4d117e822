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
re-initialised (``hybrid_suspect = 1``); its estimate is reported as is
and may then lie outside the hull (the protection levels still bound its
error whenever the hull holds the truth). Predict epochs get the last image
state propagated with the measured velocities (:meth:`EKF.predict` on a copy)
and projected into their own hull. Ground truth is never read.

The reported estimate lies in the hull, so its error is within the
protection levels whenever the domain holds the truth, and is the filter's
whenever the filter agrees with the domain.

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
import math
from collections.abc import Sequence

import numpy as np

from ivpose.baselines.ekf import EKF, EKFConfig, integrate_pose, run_ekf
from ivpose.fusion import Estimate
from ivpose.model.angles import TWO_PI, angle_contained, wrap_angle
from ivpose.model.epoch import Epoch
from ivpose.model.flight import Dataset

#: Centre columns written next to a hybrid estimate (the spec's default estimate).
CENTRE_COLUMNS = tuple(f"centre_{ax}" for ax in ("x", "y", "z", "roll", "pitch", "yaw"))
#: Smallest standard deviation of a re-initialised filter (m, rad).
MIN_SIGMA = 1e-6


def _angle_gap(a: float, lo: float, hi: float) -> tuple[float, float]:
    """Distance (rad) from angle ``a`` to ``[lo, hi]`` modulo 2π, and the nearest point."""
    if hi - lo >= TWO_PI or bool(angle_contained(lo, hi, a)):
        return 0.0, a
    to_lo = abs(float(wrap_angle(lo - a)))
    to_hi = abs(float(wrap_angle(a - hi)))
    return (to_lo, lo) if to_lo <= to_hi else (to_hi, hi)


def outside(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per coordinate, the distance from ``x`` to ``[lo, hi]`` and the projection of ``x``.

    Unbounded coordinates (an infinite bound; an angle interval 2π wide or
    more) have distance 0 and are left unchanged. Angles follow the
    modulo-2π rule and the projection is wrapped to ``[-π, π)``.
    """
    gap = np.zeros(6)
    proj = np.asarray(x, float).copy()
    for k in range(3):
        if math.isfinite(lo[k]) and math.isfinite(hi[k]):
            proj[k] = min(max(proj[k], lo[k]), hi[k])
            gap[k] = abs(proj[k] - x[k])
    for k in range(3, 6):
        if math.isfinite(lo[k]) and math.isfinite(hi[k]):
            gap[k], p = _angle_gap(float(x[k]), float(lo[k]), float(hi[k]))
            proj[k] = float(wrap_angle(p))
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
            else:
                gap, proj = outside(ekf.x, lo, hi)
                sd = np.sqrt(np.clip(np.diag(ekf.P), 0.0, None))
                if np.any(gap > self.n_sigma * sd):
                    ekf = _reinit(ekf, lo, hi, gap, proj)
                    info["hybrid_reinit"] = 1
                elif np.any(gap > 0.0):
                    ekf.x = proj
                    info["hybrid_projected"] = 1
        if ekf is not None:
            self.states[i] = _snapshot(ekf)
        return ekf, info


def _snapshot(ekf: EKF) -> EKF:
    """An independent copy of the filter's state (camera and configuration shared)."""
    f = copy.copy(ekf)
    f.x, f.P = ekf.x.copy(), ekf.P.copy()
    return f


class _StatePropagator:
    """The state of an image's filter predicted to later times, integrated once.

    :meth:`at` returns what ``ekf.predict(dt, u)`` over
    :func:`~ivpose.baselines.ekf.velocity_segments` from the image time would
    give for the state (the same segments, sub-steps and floats), without the
    covariance. The state at the end of each whole velocity row is kept, so a
    run of increasing times integrates each row once instead of once per time.
    """

    def __init__(self, velocity: np.ndarray) -> None:
        self.velocity = velocity
        self.times = velocity[:, 0]
        self.source: tuple[float, EKF] | None = None

    def start(self, t0: float, ekf: EKF) -> None:
        """Propagate from the state of ``ekf`` at ``t0`` from now on."""
        self.source = (t0, ekf)
        self.max_step = ekf.config.max_step
        self.t, self.x = t0, ekf.x.copy()
        # the row in force at t0 (before the first row: the first row)
        self.k = max(0, int(np.searchsorted(self.times, t0, side="right")) - 1)

    def at(self, t: float) -> np.ndarray:
        """The state at ``t`` (a new array)."""
        if len(self.velocity) == 0:
            return self.x.copy()
        if t < self.t:  # an earlier time: from the image state again
            self.start(*self.source)
        times, last = self.times, len(self.times) - 1
        while self.k < last and times[self.k + 1] <= t:
            end = float(times[self.k + 1])
            if end > self.t:
                self.x = integrate_pose(
                    self.x, end - self.t, self.velocity[self.k, 1:], self.max_step
                )
                self.t = end
            self.k += 1
        if t > self.t:
            u = self.velocity[self.k, 1:]
            return integrate_pose(self.x.copy(), t - self.t, u, self.max_step)
        return self.x.copy()


def run_hybrid(
    ds: Dataset,
    set_epochs: Sequence[Epoch],
    config: EKFConfig | None = None,
    n_sigma: float = 3.0,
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
        Re-initialisation threshold (see :class:`DomainConstraint`).

    Returns
    -------
    list of Epoch
        Copies of ``set_epochs`` (same domains, statuses and extension
        columns). On ``ok`` epochs with a hull the estimate is the hybrid's,
        in the hull; ``centre_x … centre_yaw`` hold the set estimator's own
        estimate (when it has one); ``hybrid_projected`` (1: the filter was
        moved into the hull), ``hybrid_suspect`` (1: left unconstrained,
        see :class:`DomainConstraint`; the estimate may lie outside the hull)
        and, on image epochs, ``hybrid_reinit`` (1: it was re-initialised
        from the domain). Where the filter has no state yet the set
        estimator's estimate is kept.
    """
    cfg = EKFConfig.from_bounds(ds.bounds) if config is None else config
    frame_index = {int(f): i for i, f in enumerate(ds.frame_ids)}
    domains = {
        frame_index[int(e.frame)]: (np.asarray(e.lo, float), np.asarray(e.hi, float))
        for e in set_epochs
        if e.kind == "image" and e.ok and e.lo is not None
    }
    hook = DomainConstraint(ds.camera, cfg, domains, n_sigma)
    filt = {int(e.frame): e for e in run_ekf(ds, cfg, after_frame=hook)}
    out: list[Epoch] = []
    last: tuple[float, EKF] | None = None  # the latest image state before a predict epoch
    propagator = _StatePropagator(ds.velocity)
    suspect = False
    for e in set_epochs:  # in time order (run_flight's order)
        new = copy.copy(e)
        new.extra = dict(e.extra)
        if e.kind == "image":
            i = frame_index[int(e.frame)]
            last = (float(ds.frame_t[i]), hook.states[i]) if i in hook.states else None
            if last is not None:
                propagator.start(*last)
            suspect = i in hook.suspect
        if not (e.ok and e.lo is not None):
            out.append(new)
            continue
        lo, hi = np.asarray(e.lo, float), np.asarray(e.hi, float)
        if e.kind == "image":
            f = filt[int(e.frame)]
            x = None if f.estimate is None else np.asarray(f.estimate, float)
            new.extra["hybrid_reinit"] = int(f.extra.get("hybrid_reinit", 0))
            new.extra["hybrid_projected"] = int(f.extra.get("hybrid_projected", 0))
            new.extra["hybrid_suspect"] = int(f.extra.get("hybrid_suspect", 0))
        else:
            x = None if last is None else propagator.at(float(e.t))
            projected = 0
            if x is not None and not suspect:
                gap, x = outside(x, lo, hi)
                projected = int(np.any(gap > 0.0))
            new.extra["hybrid_projected"] = projected
            new.extra["hybrid_suspect"] = int(suspect)
        if e.estimate is not None:
            new.extra.update(zip(CENTRE_COLUMNS, map(float, e.estimate), strict=True))
        if x is not None and np.all(np.isfinite(x)):
            new.estimate = x
        out.append(new)
    return out


__all__ = ["CENTRE_COLUMNS", "DomainConstraint", "Estimate", "outside", "run_hybrid"]
