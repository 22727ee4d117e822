"""The localization loop of the paper (Fig. 4): predict between images, invert at images.

Read it like a filter::

    est = Estimator(dataset)
    for epoch in est.run():        # or, by hand:
        ...                        # est.predict(t) -> Epoch ; est.update(i) -> Epoch

The state is a box (the hull of the last pose domain) and its time. At an
image epoch the prior box comes from that epoch's altitude and attitude
rows (± bounds, x and y unbounded, yaw free; a row older than the frame is
propagated to the frame time, :func:`sensor_prior_box`); unless the
estimator is restarting, it is intersected with the domain predicted by
guaranteed integration of the kinematics; the frame solver then computes
the outer subpaving. An empty subpaving means the measurements are
inconsistent with their bounds: the epoch is a ``fault`` and, by the
paper's rule, the next image epoch restarts from its prior alone.

Angles are sets of reals: an interval may extend past ±π and contains an
angle when it contains one of its representatives ``a + 2kπ`` (the spec's
rule). Roll, pitch and yaw intervals are intersected modulo 2π
(:func:`ivpose.angles.intersect`); the prior's yaw is any angle, so it
constrains nothing once a predicted yaw interval narrower than 2π exists.
Angle intervals are shifted by outward-rounded multiples of 2π to keep
their centre in [-π, π) (:func:`recentre_angles`).

Fault policies (``EstimatorConfig.fault_policy``): ``restart`` (the paper's,
default) and ``retry`` as above; ``relax`` and ``strict-prediction`` solve
an inconsistent frame with the q-relaxed solver of :mod:`ivpose.robust`
(poses violating at most q detections, smallest q ≤ ``q_max``), report
the detections proved faulty and an integrity flag (see
docs/robustness.md).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from . import angles
from .contractors import FrameData
from .dataset import SENSOR_MAX_AGE, Dataset
from .interval.fpu import round_to_nearest
from .paving import DEFAULT_EPS, Subpaving
from .predict import Predictor
from .results import Epoch
from .robust import RELAXED_EPS_FACTOR, RobustResult, solve_frame_relaxed, solve_robust_data
from .solver import prior_box, solve_frame

Z, ROLL, PITCH, YAW = 2, 3, 4, 5
ANGLES = (ROLL, PITCH, YAW)
TWO_PI = 2.0 * math.pi
FAULT_POLICIES = ("restart", "retry", "relax", "strict-prediction")
#: Policies solved with the q-relaxed solver (extension columns, docs/robustness.md).
ROBUST_POLICIES = ("relax", "strict-prediction")
EMPTY_PAVING = Subpaving(np.empty((0, 6)), np.empty((0, 6)))
#: Most predict epochs one run may emit: each costs about 4 kB of memory while
#: the result folder is written, so this keeps a run under 1 GB (66 min of
#: flight at the default 50 Hz; the paper's 77 s flight has 3850).
MAX_PREDICT_EPOCHS = 200_000
#: Most integration steps (frame time span / ``max_step``) of one run with
#: prediction: 10 million steps of 0.02 s are 55 h of flight.
MAX_INTEGRATION_STEPS = 10_000_000


@dataclass
class EstimatorConfig:
    """Settings of :class:`Estimator`.

    Attributes
    ----------
    eps : ndarray (6,)
        Paving precision (m, m, m, rad, rad, rad); ``inf`` = never bisect.
    max_boxes : int
        Contraction budget per frame (sound truncation beyond it).
    use_prediction : bool
        Propagate the domain between images (False: every image epoch is
        solved from its prior alone, the frame-by-frame soundness check).
    predict_rate : float
        Rate (Hz) of the ``predict`` epochs emitted between images; 0 = none.
    fault_policy : str
        ``"restart"`` (the paper's): a fault epoch is reported and the next
        image epoch starts from its prior alone. ``"retry"``: when the
        predicted domain makes the frame inconsistent, solve the same
        epoch again from its prior alone before declaring a fault.
        ``"relax"``: an inconsistent frame is solved with the smallest
        q ≤ ``q_max`` violated detections that makes it consistent (the
        prediction is kept); a fault only beyond ``q_max``.
        ``"strict-prediction"``: like ``relax`` for a frame inconsistent
        by itself, but a frame consistent alone (at its own smallest q)
        and inconsistent with the predicted domain is a fault, and the
        next image epoch restarts from its prior.
    max_step : float
        Largest integration step of the guaranteed prediction (s).
    q_max : int
        Largest number of faulty detections per frame the relaxed policies
        accept.
    isolate : bool
        With ``restart`` or ``retry``: on fault epochs also run the q-relaxed
        search to name the faulty detections (diagnostic columns only, the
        domains are unchanged). Always on for the relaxed policies.
    hull_relax : float
        Paver setting traded for speed (see :func:`ivpose.solver.solve_frame`):
        1 = the exact OuterSIVIA hull at ε (default), 2 = about 1.3x faster
        with hulls a few percent wider.
    """

    eps: np.ndarray = field(default_factory=lambda: DEFAULT_EPS.copy())
    max_boxes: int = 20000
    use_prediction: bool = True
    predict_rate: float = 50.0
    fault_policy: str = "restart"
    max_step: float = 0.02
    q_max: int = 2
    isolate: bool = False
    hull_relax: float = 1.0

    def __post_init__(self) -> None:
        if not self.hull_relax >= 1.0:
            raise ValueError("hull_relax must be >= 1")
        self.eps = np.asarray(self.eps, float).reshape(6)
        if self.fault_policy not in FAULT_POLICIES:
            raise ValueError(f"fault_policy must be one of {FAULT_POLICIES}")
        if int(self.q_max) != self.q_max or self.q_max < 0:
            raise ValueError("q_max must be an integer >= 0")
        self.q_max = int(self.q_max)
        if self.predict_rate < 0:
            raise ValueError("predict_rate must be >= 0")


@round_to_nearest
def recentre_angles(lo: np.ndarray, hi: np.ndarray) -> None:
    """Shift roll, pitch and yaw by 2kπ each so that their centres lie in [-π, π) (in place).

    The shifts are outward-rounded enclosures of 2kπ (:func:`ivpose.angles.recentre`).
    """
    for c in ANGLES:
        lo[c], hi[c] = angles.recentre(float(lo[c]), float(hi[c]))


@round_to_nearest
def intersect_angles(
    a_lo: np.ndarray, a_hi: np.ndarray, b_lo: np.ndarray, b_hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Box ``[a] ∩ [b]``, roll, pitch and yaw modulo 2π (in ``[a]``'s representative).

    Positions are intersected as reals; each angle with
    :func:`ivpose.angles.intersect` (an angle interval holding every angle
    stands for no constraint). Empty coordinates have ``lo > hi``.
    """
    lo = np.maximum(a_lo, b_lo)
    hi = np.minimum(a_hi, b_hi)
    for c in ANGLES:
        lo[c], hi[c] = angles.intersect(
            float(a_lo[c]), float(a_hi[c]), float(b_lo[c]), float(b_hi[c])
        )
    return lo, hi


@round_to_nearest
def sensor_prior_box(ds: Dataset, i: int, predictor: Predictor) -> tuple[np.ndarray, np.ndarray]:
    """Prior box at the time of frame index ``i`` from its altitude and attitude rows.

    The rows are those of the spec rule (:meth:`ivpose.dataset.Dataset.sensor_rows`):
    at the frame time, else the latest before it, at most 0.05 s old. A row
    at the frame time gives its value ± bound (:func:`ivpose.solver.prior_box`),
    exactly. An older row promises the value only at its own time, so its
    box is carried to the frame time by guaranteed integration of the
    kinematics with the velocity rows ± bounds (``predictor``). z', roll'
    and pitch' do not depend on x, y or yaw, which start unbounded. The rows
    are applied in time order, each intersected with the box propagated from
    the earlier ones; when the attitude row is newer than a stale altitude
    row, the latest attitude row at or before the altitude row (at most
    0.05 s older) also bounds the tilt, hence z', in between.

    A coordinate whose rows all precede the first velocity row (no motion
    bound) is unknown: z unbounded, roll or pitch any angle (``[-π, π]``).

    Parameters
    ----------
    ds : Dataset
    i : int
        Frame index.
    predictor : Predictor
        Guaranteed integration through ``ds.velocity`` with its bounds.

    Returns
    -------
    lo, hi : ndarray (6,)
        x, y unbounded and yaw any angle, as :func:`~ivpose.solver.prior_box`.
    """
    t = float(ds.frame_t[i])
    b = ds.bounds
    k_alt, k_att = ds.sensor_rows(i)
    t_alt, z = (float(v) for v in ds.altitude[k_alt, :2])
    t_att, roll, pitch = (float(v) for v in ds.attitude[k_att, :3])
    lo, hi = prior_box(z, roll, pitch, b.altitude, b.attitude)
    if t_alt == t and t_att == t:
        return lo, hi
    rows = [(t_alt, (Z,), lo, hi), (t_att, (ROLL, PITCH), lo, hi)]
    if t_alt < t_att:
        k = int(np.searchsorted(ds.attitude[:, 0], t_alt, side="right")) - 1
        if k >= 0 and t_alt - ds.attitude[k, 0] <= SENSOR_MAX_AGE:
            _, r, p = ds.attitude[k, :3]
            r_lo, r_hi = prior_box(z, r, p, b.altitude, b.attitude)
            rows.append((float(ds.attitude[k, 0]), (ROLL, PITCH), r_lo, r_hi))
    q_lo, q_hi = np.full(6, -np.inf), np.full(6, np.inf)
    t_q = None
    for t_row, coords, r_lo, r_hi in sorted(rows, key=lambda row: row[0]):
        if t_row < predictor.times[0]:
            continue  # no velocity row bounds the motion since: the row cannot be carried
        if t_q is not None and t_row > t_q:
            q_lo, q_hi = predictor.propagate(q_lo, q_hi, t_q, t_row)
        t_q = t_row
        q_lo, q_hi = intersect_angles(q_lo, q_hi, *_only(coords, r_lo, r_hi))
    if t_q is not None and t > t_q:
        q_lo, q_hi = predictor.propagate(q_lo, q_hi, t_q, t)
    for t_row, coords, _, _ in rows[:2]:
        if t_row == t:
            continue  # measured at the frame time: the row's own box
        for c in coords:
            lo[c], hi[c] = q_lo[c], q_hi[c]
            if c != Z and angles.covers_circle(lo[c], hi[c]):
                lo[c], hi[c] = lo[YAW], hi[YAW]  # any angle, as the prior's yaw
    return lo, hi


def _only(coords: tuple[int, ...], lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The box ``[lo, hi]`` on ``coords``, unbounded elsewhere."""
    o_lo, o_hi = np.full(6, -np.inf), np.full(6, np.inf)
    idx = list(coords)
    o_lo[idx], o_hi[idx] = lo[idx], hi[idx]
    return o_lo, o_hi


def point_estimate(lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
    """Centre of the hull (angles wrapped to [-π, π)), or None when a bound is infinite."""
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        return None
    est = 0.5 * (lo + hi)
    est[3:] = (est[3:] + math.pi) % TWO_PI - math.pi
    return est


class Estimator:
    """Guaranteed pose domain over a flight: ``predict`` between images, ``update`` at images.

    Parameters
    ----------
    dataset : Dataset
        Camera, landmarks, bounds and sensor streams (ground truth unused).
    config : EstimatorConfig, optional
    """

    def __init__(self, dataset: Dataset, config: EstimatorConfig | None = None):
        self.ds = dataset
        self.config = config or EstimatorConfig()
        b = dataset.bounds
        self.predictor = Predictor(
            dataset.velocity, b.velocity, b.angular_rate, max_step=self.config.max_step
        )
        self._lm_index = {int(lid): k for k, lid in enumerate(dataset.landmark_ids)}
        self.lo: np.ndarray | None = None  # current domain (hull), None when unknown
        self.hi: np.ndarray | None = None
        self.t: float | None = None
        self.last_paving: Subpaving | None = None
        #: Detections assumed faulty by relaxed epochs since the last restart.
        self.q_assumed = 0

    # -- state ---------------------------------------------------------------

    @property
    def has_domain(self) -> bool:
        return self.lo is not None

    def reset(self) -> None:
        """Forget the domain: the next update starts from its prior alone."""
        self.lo = self.hi = self.t = None
        self.q_assumed = 0

    # -- the two steps ---------------------------------------------------------

    @round_to_nearest
    def predict(self, t: float) -> Epoch | None:
        """Propagate the domain to time ``t``; a ``predict`` epoch, or None if unknown."""
        if not self.has_domain or not self.config.use_prediction:
            return None
        self.propagate_to(t)
        return Epoch(
            t=t,
            frame=None,
            kind="predict",
            status="ok",
            n_landmarks=0,
            n_boxes=1,
            lo=self.lo.copy(),
            hi=self.hi.copy(),
            estimate=point_estimate(self.lo, self.hi),
            extra=self._integrity() if self.config.fault_policy in ROBUST_POLICIES else {},
        )

    @round_to_nearest
    def update(self, i: int) -> Epoch:
        """Set inversion at the image epoch of frame index ``i``."""
        ds, cfg = self.ds, self.config
        if cfg.fault_policy in ROBUST_POLICIES:
            return self._update_robust(i)
        t = float(ds.frame_t[i])
        ids, uv = ds.detections[i]
        p_lo, p_hi = self.prior(i)
        start_lo, start_hi = p_lo, p_hi
        from_prediction = self.has_domain and cfg.use_prediction
        if from_prediction:
            self.propagate_to(t)
            start_lo, start_hi = self.intersect_prior(p_lo, p_hi)
        paving = self._solve(ids, uv, start_lo, start_hi)
        if paving.is_empty and from_prediction and cfg.fault_policy == "retry":
            paving = self._solve(ids, uv, p_lo, p_hi)
        self.last_paving = paving
        if paving.is_empty:
            self.reset()
            extra = self._diagnose(ids, uv, start_lo, start_hi) if cfg.isolate else {}
            return Epoch(t, int(ds.frame_ids[i]), "image", "fault", len(ids), 0, extra=extra)
        lo, hi = paving.hull()
        recentre_angles(lo, hi)
        self.lo, self.hi, self.t = lo, hi, t
        return Epoch(
            t=t,
            frame=int(ds.frame_ids[i]),
            kind="image",
            status="ok",
            n_landmarks=len(ids),
            n_boxes=paving.n_boxes,
            lo=lo.copy(),
            hi=hi.copy(),
            estimate=point_estimate(lo, hi),
            extra={},
        )

    def run(self) -> Iterator[Epoch]:
        """All epochs of the flight in time order (image and predict epochs)."""
        ds, rate = self.ds, self.config.predict_rate
        for i in range(ds.n_frames):
            if i > 0 and rate > 0 and self.has_domain and self.config.use_prediction:
                for t in predict_times(float(ds.frame_t[i - 1]), float(ds.frame_t[i]), rate):
                    epoch = self.predict(t)
                    if epoch is not None:
                        yield epoch
            yield self.update(i)

    # -- relaxed policies (docs/robustness.md) ---------------------------------

    def _update_robust(self, i: int) -> Epoch:
        """Image epoch under ``relax`` or ``strict-prediction``."""
        ds, cfg = self.ds, self.config
        t = float(ds.frame_t[i])
        frame = int(ds.frame_ids[i])
        ids, uv = ds.detections[i]
        data = self._frame_data(ids, uv)
        p_lo, p_hi = self.prior(i)
        start_lo, start_hi = p_lo, p_hi
        from_prediction = self.has_domain and cfg.use_prediction
        if from_prediction:
            self.propagate_to(t)
            start_lo, start_hi = self.intersect_prior(p_lo, p_hi)
        res = self._robust(data, start_lo, start_hi, 0, cfg.q_max)
        reason = "inconsistent"
        if cfg.fault_policy == "strict-prediction" and from_prediction and res.q != 0:
            # the prediction never justifies more relaxation than the frame alone
            # needs: a frame alone consistent with fewer violated detections than
            # with the prediction proves the prediction wrong (an earlier
            # undetected fault, or a fault of this frame that fits its prior)
            q_alone = cfg.q_max if res.q is None else res.q - 1
            if self._consistent(data, p_lo, p_hi, q_alone):
                reason = "prediction"
                res = RobustResult(EMPTY_PAVING, None, np.zeros(len(ids), dtype=bool))
        self.last_paving = res.paving
        if res.is_empty:
            return self._fault_epoch(t, frame, ids, res, reason)
        lo, hi = res.paving.hull()
        recentre_angles(lo, hi)
        self.lo, self.hi, self.t = lo, hi, t
        self.q_assumed += int(res.q)
        return Epoch(
            t=t,
            frame=frame,
            kind="image",
            status="ok",
            n_landmarks=len(ids) - res.n_isolated,
            n_boxes=res.paving.n_boxes,
            lo=lo.copy(),
            hi=hi.copy(),
            estimate=point_estimate(lo, hi),
            extra={**self._isolation(ids, res), **self._integrity()},
        )

    def _fault_epoch(
        self, t: float, frame: int, ids: np.ndarray, res: RobustResult, reason: str
    ) -> Epoch:
        """A fault row with the diagnosis columns; the domain is forgotten (restart)."""
        self.reset()
        self.last_paving = EMPTY_PAVING
        extra = {**self._isolation(ids, res), "fault": reason}
        return Epoch(t, frame, "image", "fault", len(ids), 0, extra=extra)

    def _robust(
        self, data: FrameData, lo: np.ndarray, hi: np.ndarray, q_min: int, q_max: int
    ) -> RobustResult:
        """Smallest q in ``[q_min, q_max]`` with a non-empty relaxed set, isolation, domain."""
        cfg = self.config
        return solve_robust_data(
            data, lo, hi, q_max=q_max, q_min=q_min, eps=cfg.eps, max_boxes=cfg.max_boxes
        )

    def _consistent(self, data: FrameData, lo: np.ndarray, hi: np.ndarray, q: int) -> bool:
        """Whether the q-relaxed set of the frame in ``[lo, hi]`` may be non-empty."""
        cfg = self.config
        eps = cfg.eps if q == 0 else cfg.eps * RELAXED_EPS_FACTOR
        return not solve_frame_relaxed(data, lo, hi, q, eps, cfg.max_boxes).is_empty

    def _diagnose(self, ids: np.ndarray, uv: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> dict:
        """Fault-row diagnosis for ``restart``/``retry`` with ``isolate`` (domain unused)."""
        res = self._robust(self._frame_data(ids, uv), lo, hi, 1, self.config.q_max)
        return {**self._isolation(ids, res), "fault": "inconsistent"}

    @staticmethod
    def _isolation(ids: np.ndarray, res: RobustResult) -> dict:
        """Extension columns ``q``, ``n_isolated``, ``isolated`` (landmark ids)."""
        iso = [str(int(k)) for k in np.asarray(ids)[res.isolated]]
        return {"q": res.q, "n_isolated": len(iso), "isolated": ";".join(iso) or None}

    def _integrity(self) -> dict:
        """Extension columns ``integrity`` and ``q_assumed`` of the current domain."""
        flag = "nominal" if self.q_assumed == 0 else "conditional"
        return {"integrity": flag, "q_assumed": self.q_assumed}

    def _frame_data(self, ids: np.ndarray, uv: np.ndarray) -> FrameData:
        """Constraint data of a frame's detections (landmarks looked up by id)."""
        pts = (
            self.ds.landmarks[[self._lm_index[int(k)] for k in ids]]
            if len(ids)
            else np.empty((0, 3))
        )
        b = self.ds.bounds
        return FrameData.build(self.ds.camera, pts, uv, b.pixel, b.landmark)

    # -- the starting box of an image epoch (also used by ivpose.track) --------

    def prior(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Prior box at the time of frame index ``i`` (:func:`sensor_prior_box`)."""
        return sensor_prior_box(self.ds, i, self.predictor)

    def propagate_to(self, t: float) -> None:
        """Propagate the current domain to time ``t`` (no-op if unknown or not later)."""
        if self.has_domain and self.t is not None and t > self.t:
            self.lo, self.hi = self.predictor.propagate(self.lo, self.hi, self.t, t)
            recentre_angles(self.lo, self.hi)
            self.t = t

    def intersect_prior(self, p_lo: np.ndarray, p_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predicted domain ∩ prior, angles modulo 2π (:func:`intersect_angles`).

        The prior's yaw is any angle, so the predicted yaw is kept unless it
        holds every angle itself.
        """
        return intersect_angles(self.lo, self.hi, p_lo, p_hi)

    # -- helpers ---------------------------------------------------------------

    def _solve(self, ids: np.ndarray, uv: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> Subpaving:
        if np.any(lo > hi):
            return Subpaving(np.empty((0, 6)), np.empty((0, 6)))
        pts = (
            self.ds.landmarks[[self._lm_index[int(k)] for k in ids]]
            if len(ids)
            else np.empty((0, 3))
        )
        return solve_frame(
            self.ds.camera,
            pts,
            uv,
            lo,
            hi,
            self.ds.bounds,
            eps=self.config.eps,
            max_boxes=self.config.max_boxes,
            hull_relax=self.config.hull_relax,
        )


@round_to_nearest
def predict_times(t0: float, t1: float, rate: float) -> list[float]:
    """Times ``k / rate`` strictly between ``t0`` and ``t1``."""
    k0 = math.floor(t0 * rate) + 1
    times = []
    k = k0
    while k / rate < t1:
        if k / rate > t0:
            times.append(k / rate)
        k += 1
    return times


def check_run_size(dataset: Dataset, config: EstimatorConfig) -> None:
    """Refuse, before any work, a run whose output or integration exceeds the limits.

    A run emits up to ``predict_rate`` x (time span of the frames) predict
    epochs (:data:`MAX_PREDICT_EPOCHS`) and integrates the kinematics over
    that span in steps of ``max_step`` (:data:`MAX_INTEGRATION_STEPS`).

    Raises
    ------
    ValueError
        Naming the setting to change and the likely cause (times not in seconds).
    """
    if not config.use_prediction or dataset.n_frames < 2:
        return
    span = float(dataset.frame_t[-1] - dataset.frame_t[0])
    cause = "check that the times of frames.csv are seconds and have no long gap"
    n_predict = span * config.predict_rate
    if n_predict > MAX_PREDICT_EPOCHS:
        raise ValueError(
            f"predict rate {config.predict_rate:g} Hz (--rate) over the {span:.6g} s spanned by "
            f"frames.csv gives up to {n_predict:.3g} predict epochs, more than the limit of "
            f"{MAX_PREDICT_EPOCHS} (memory): lower the rate (0: none), or {cause}"
        )
    n_steps = span / config.max_step
    if n_steps > MAX_INTEGRATION_STEPS:
        raise ValueError(
            f"the {span:.6g} s spanned by frames.csv take {n_steps:.3g} integration steps of "
            f"{config.max_step:g} s, more than the limit of {MAX_INTEGRATION_STEPS}: "
            f"{cause}, or run without prediction (--no-prediction)"
        )


def needs_compiling() -> bool:
    """Whether the estimator's main Numba kernels are not cached yet (a first run)."""
    from ivpose import uncached_kernels

    from . import contractors, paving, predict

    kernels = (
        paving._hull_paver_kernel,
        contractors.contract_frame_batch,
        predict._propagate_kernel,
    )
    return bool(uncached_kernels(kernels))


@dataclass
class RunStats:
    """Counters of a run (for progress display and the summary's meta)."""

    n_epochs: int = 0
    n_image: int = 0
    n_faults: int = 0
    wall_time: float = 0.0
    solve_time: float = 0.0


def run_flight(
    dataset: Dataset,
    config: EstimatorConfig | None = None,
    on_epoch=None,
) -> tuple[list[Epoch], RunStats]:
    """Run the estimator over a whole dataset.

    Parameters
    ----------
    dataset : Dataset
    config : EstimatorConfig, optional
    on_epoch : callable, optional
        Called as ``on_epoch(epoch, stats)`` after each epoch (progress bars).

    Returns
    -------
    epochs : list of Epoch
        In time order, one image epoch per frame.
    stats : RunStats

    Raises
    ------
    ValueError
        Before any work, when the run exceeds the limits of :func:`check_run_size`.
    """
    import time

    config = config or EstimatorConfig()
    check_run_size(dataset, config)
    est = Estimator(dataset, config)
    stats = RunStats()
    epochs: list[Epoch] = []
    t0 = time.perf_counter()
    for epoch in est.run():
        epochs.append(epoch)
        stats.n_epochs += 1
        if epoch.kind == "image":
            stats.n_image += 1
            stats.n_faults += epoch.status == "fault"
        if on_epoch is not None:
            on_epoch(epoch, stats)
    stats.wall_time = time.perf_counter() - t0
    return epochs, stats
