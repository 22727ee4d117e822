"""The localization loop of the paper (Fig. 4), as a streaming estimator.

Read it like a filter (filterpy's ``predict()`` / ``update(z)``): measurements
go in as arguments, guaranteed domains come out, no dataset needed::

    est = Estimator(camera, landmarks, bounds)
    est.add(VelocityRow(t, v, w), AttitudeRow(t, roll, pitch), AltitudeRow(t, z))
    epoch = est.predict(t)                        # a predict epoch (or None)
    epoch = est.update(t, Detections(ids, uv))    # an image epoch: ok or fault

Sensor rows are given as they arrive (:meth:`Estimator.add`); each epoch uses
the rows it has, and the estimator forgets the rows no later epoch can use,
so memory stays bounded over any flight. :func:`run_flight` is a thin loop
that feeds a recorded :class:`~ivpose.model.flight.Dataset` through it.

The state is a box (the hull of the last pose domain) and its time. At an
image epoch the prior box comes from the altitude and attitude rows (± bounds,
x and y unbounded, yaw free; a row older than the image is propagated to the
image time, :func:`~ivpose.estimation.sensors.sensor_prior_box`); unless the
estimator is restarting, it is intersected with the domain predicted by
guaranteed integration of the kinematics; optional position fixes add a box
contractor; the frame solver then computes the outer subpaving. An empty
subpaving means the measurements are inconsistent with their bounds: the
epoch is a ``fault`` and, by the paper's rule, the next image epoch restarts
from its prior alone.

Angles are sets of reals: an interval may extend past ±π and contains an
angle when it contains one of its representatives ``a + 2kπ`` (the spec's
rule). Roll, pitch and yaw intervals are intersected modulo 2π
(:func:`ivpose.model.angles.intersect_boxes`); the prior's yaw is any angle, so
it constrains nothing once a predicted yaw interval narrower than 2π exists.
Angle intervals are shifted by outward-rounded multiples of 2π to keep their
centre in [-π, π) (:func:`ivpose.model.angles.recentre_box`).

Fault policies (:class:`FaultPolicy`): ``restart`` (the paper's, default) and
``retry`` as above; ``relax`` and ``strict-prediction`` solve an inconsistent
frame with the q-relaxed solver (poses violating at most q detections,
smallest q ≤ ``q_max``), report the detections proved faulty and an integrity
flag; ``guard`` and ``guard-narrow`` also tolerate one undetected faulty
detection on every frame with at least four (see docs/robustness.md).
"""

from __future__ import annotations

import bisect
import math
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from numba import njit

from ivpose.estimation.frame import solve_frame_data
from ivpose.estimation.prediction import Predictor, _row_boxes
from ivpose.estimation.relaxed import (
    RELAXED_EPS_FACTOR,
    GuardResult,
    RobustResult,
    solve_frame_relaxed,
    solve_guarded,
    solve_robust_data,
)
from ivpose.estimation.sensors import SensorRows
from ivpose.interval.fpu import round_to_nearest
from ivpose.model.angles import ANGLES, TWO_PI, intersect_boxes, recentre_box
from ivpose.model.bounds import Bounds
from ivpose.model.camera import Camera
from ivpose.model.epoch import Epoch, EpochKind, EpochStatus
from ivpose.model.flight import Dataset
from ivpose.model.landmarks import Landmarks
from ivpose.model.measurements import Detections, SensorRow, VelocityRow
from ivpose.sets.contractors import Contractor, CtcBox, CtcFrame, FrameData
from ivpose.sets.paving import DEFAULT_EPS, DEFAULT_EPS_REL, DEFAULT_LP, DEFAULT_SHAVE
from ivpose.sets.subpaving import Subpaving


class FaultPolicy(str, Enum):
    """What an image epoch does when its measurements are inconsistent (docs/robustness.md)."""

    #: The paper's: a fault epoch, the next image epoch starts from its prior alone.
    RESTART = "restart"
    #: Re-solve the same epoch from its prior alone before declaring a fault.
    RETRY = "retry"
    #: Solve with the smallest q <= q_max violated detections (the prediction is kept).
    RELAX = "relax"
    #: Like relax, but a frame consistent alone and not with the prediction is a fault.
    STRICT_PREDICTION = "strict-prediction"
    #: Tolerate one more faulty detection than the frame shows (``S_(q+1)``); when
    #: the prediction needs more than the frame alone, the union of both.
    GUARD = "guard"
    #: As guard for the carried domain, but the epoch reports the strict set
    #: ``S_0`` when it is non-empty (narrower; an undetected fault costs that
    #: epoch, not the following ones).
    GUARD_NARROW = "guard-narrow"

    def __str__(self) -> str:
        return str(self.value)

    @property
    def relaxed(self) -> bool:
        """Whether the policy solves with the q-relaxed solver (extension columns)."""
        return self in (
            FaultPolicy.RELAX,
            FaultPolicy.STRICT_PREDICTION,
            FaultPolicy.GUARD,
            FaultPolicy.GUARD_NARROW,
        )

    @property
    def guarded(self) -> bool:
        """Whether the policy tolerates one undetected faulty detection per frame."""
        return self in (FaultPolicy.GUARD, FaultPolicy.GUARD_NARROW)


EMPTY_PAVING = Subpaving(np.empty((0, 6)), np.empty((0, 6)))
#: Fixpoint threshold of the frame contractor in the estimator (relative shrink per
#: sweep): 0.2 instead of the image-only solver's 0.05 costs 15-17 % less loop time for
#: domains about 1 % wider (docs/estimator.md, "Whole process", has the table).
ESTIMATOR_REL_TOL = 0.2
#: Most predict epochs one run may emit: each costs about 4 kB of memory while
#: the result folder is written, so this keeps a run under 1 GB (66 min of
#: flight at the default 50 Hz; the paper's 77 s flight has 3850).
MAX_PREDICT_EPOCHS = 200_000
#: Most integration steps (frame time span / ``max_step``) of one run with
#: prediction: 10 million steps of 0.02 s are 55 h of flight.
MAX_INTEGRATION_STEPS = 10_000_000
#: Rows no later epoch can use are dropped at most this often (s of image time): the
#: memory kept is that of this span more of rows, and an image epoch seldom pays the drop.
FORGET_PERIOD = 1.0
#: The guarded policies never leave fewer detections than this (two determine
#: x, y and yaw; a third makes the frame redundant).
GUARD_MIN_KEPT = 3


def _union(a: GuardResult, b: GuardResult) -> GuardResult:
    """Hull of two guarded domains (both hypotheses kept); isolated by both only."""
    return GuardResult(
        np.minimum(a.lo, b.lo), np.maximum(a.hi, b.hi), max(a.level, b.level), min(a.q, b.q),
        a.isolated & b.isolated, None, a.n_solves + b.n_solves,
    )  # fmt: skip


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
        Rate (Hz) of the ``predict`` epochs :func:`run_flight` emits between
        images; 0 = none.
    fault_policy : FaultPolicy
        See :class:`FaultPolicy` (plain strings are accepted).
    max_step : float
        Largest integration step of the guaranteed prediction (s).
    q_max : int
        Largest number of faulty detections per frame the relaxed policies
        accept.
    isolate : bool
        With ``restart`` or ``retry``: on fault epochs also run the q-relaxed
        search to name the faulty detections (diagnostic columns only, the
        domains are unchanged). Always on for the relaxed policies.
    q_guard : int
        With ``guard`` / ``guard-narrow``: faulty detections every frame's
        domain tolerates beyond those the frame shows (0 = relax through
        leave-out unions).
    hull_relax : float
        Paver setting traded for speed (see :func:`ivpose.sets.paving.pave`):
        1 = the exact OuterSIVIA hull at ε (default), 2 = about 1.3x faster
        with hulls a few percent wider.
    eps_rel : float
        Relative precision of the hull paver: each bisected coordinate is
        refined to ``min(eps, eps_rel · hull width)`` (0: off).
    shave : int
        Slices shaved off each face's final extreme box (0: off); see
        :func:`ivpose.sets.paving.hull_paving` and docs/solver.md.
    rel_tol : float
        Fixpoint threshold of the frame contractor on each box: its sweeps
        stop when no coordinate shrinks by more than this fraction of its
        width (:data:`ESTIMATOR_REL_TOL`; the image-only solver's is
        ``frame.FRAME_REL_TOL``). Any value keeps every feasible pose.
    lp : bool
        LP contraction of the final extreme boxes of the hull paver
        (:mod:`ivpose.sets.linear`): hulls within ~10 % of the feasible set,
        at about the same cost. Off by default: on flights with undetected
        out-of-bound detections the narrower domains miss the truth more
        often (docs/solver.md); in-bound guarantees are the same.
    """

    eps: np.ndarray = field(default_factory=lambda: DEFAULT_EPS.copy())
    max_boxes: int = 20000
    use_prediction: bool = True
    predict_rate: float = 50.0
    fault_policy: FaultPolicy = FaultPolicy.RESTART
    max_step: float = 0.02
    q_max: int = 2
    isolate: bool = False
    hull_relax: float = 1.0
    eps_rel: float = DEFAULT_EPS_REL
    shave: int = DEFAULT_SHAVE
    q_guard: int = 1
    lp: bool = DEFAULT_LP
    rel_tol: float = ESTIMATOR_REL_TOL

    def __post_init__(self) -> None:
        if not (0.0 <= self.rel_tol < 1.0):
            raise ValueError("rel_tol must be in [0, 1)")
        if not self.hull_relax >= 1.0:
            raise ValueError("hull_relax must be >= 1")
        if not (0.0 <= self.eps_rel < 1.0):
            raise ValueError("eps_rel must be in [0, 1)")
        if int(self.shave) != self.shave or self.shave < 0:
            raise ValueError("shave must be an integer >= 0")
        self.shave = int(self.shave)
        self.eps = np.asarray(self.eps, float).reshape(6)
        try:
            self.fault_policy = FaultPolicy(self.fault_policy)
        except ValueError:
            names = ", ".join(p.value for p in FaultPolicy)
            raise ValueError(f"fault_policy must be one of {names}") from None
        if int(self.q_max) != self.q_max or self.q_max < 0:
            raise ValueError("q_max must be an integer >= 0")
        self.q_max = int(self.q_max)
        if int(self.q_guard) != self.q_guard or not 0 <= self.q_guard <= self.q_max:
            raise ValueError("q_guard must be an integer in [0, q_max]")
        self.q_guard = int(self.q_guard)
        if self.predict_rate < 0:
            raise ValueError("predict_rate must be >= 0")


def point_estimate(lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
    """Centre of the hull (angles wrapped to [-π, π)), or None when a bound is infinite."""
    est, finite = _centres_kernel(
        np.asarray(lo, float).reshape(1, 6), np.asarray(hi, float).reshape(1, 6)
    )
    return est[0] if finite[0] else None


def point_estimates(lo: np.ndarray, hi: np.ndarray) -> list[np.ndarray | None]:
    """:func:`point_estimate` of each row of ``lo, hi`` (m, 6), computed together (same bits)."""
    est, finite = _centres_kernel(np.asarray(lo, float), np.asarray(hi, float))
    return [row if ok else None for row, ok in zip(est, finite.tolist(), strict=True)]


@njit(cache=True, error_model="numpy")
def _centres_kernel(lo, hi):
    """Centres of the rows of ``lo, hi`` (m, 6), angles wrapped as :func:`wrap_angle` does;
    and whether each row's bounds are finite.

    Compiled: one call for all the predict epochs of a gap; ``%`` on floats
    floors as Python's and NumPy's do (the same bits as
    :func:`~ivpose.model.angles.wrap_angle`, tested).
    """
    m = lo.shape[0]
    est = np.empty((m, 6))
    finite = np.ones(m, dtype=np.bool_)
    for i in range(m):
        for c in range(6):
            if not (math.isfinite(lo[i, c]) and math.isfinite(hi[i, c])):
                finite[i] = False
            est[i, c] = 0.5 * (lo[i, c] + hi[i, c])
        for c in ANGLES:
            est[i, c] = (est[i, c] + math.pi) % TWO_PI - math.pi
    return est, finite


class Estimator:
    """Guaranteed pose domain, live: ``add`` sensor rows, ``predict`` and ``update``.

    Parameters
    ----------
    camera : Camera
        Intrinsics, distortion and mounting.
    landmarks : Landmarks
        World positions by id (:attr:`ivpose.model.flight.Dataset.landmark_map`).
    bounds : Bounds
        Error bounds of every measurement.
    config : EstimatorConfig, optional
    """

    def __init__(
        self,
        camera: Camera,
        landmarks: Landmarks,
        bounds: Bounds,
        config: EstimatorConfig | None = None,
    ) -> None:
        self.camera = camera
        self.landmarks = landmarks
        self.bounds = bounds
        self.config = config or EstimatorConfig()
        self.predictor: Predictor | None = None
        self.sensors = SensorRows(bounds)
        self.lo: np.ndarray | None = None  # current domain (hull), None when unknown
        self.hi: np.ndarray | None = None
        self.t: float | None = None
        self.last_paving: Subpaving | None = None
        #: Detections assumed faulty by relaxed epochs since the last restart.
        self.q_assumed = 0
        self._forgot_at: float | None = None  # image time of the last drop of old rows

    @classmethod
    def for_flight(cls, flight: Dataset, config: EstimatorConfig | None = None) -> Estimator:
        """An estimator with a recorded flight's camera, landmarks and bounds (no rows yet)."""
        return cls(flight.camera, flight.landmark_map, flight.bounds, config)

    # -- measurements in ---------------------------------------------------------

    @round_to_nearest
    def add(self, *rows: SensorRow) -> None:
        """Sensor rows as they arrive (each kind in increasing time order)."""
        for row in rows:
            if isinstance(row, VelocityRow):
                self.add_velocity(np.concatenate([[row.t], row.v, row.w]).reshape(1, 7))
            else:
                self.sensors.add(row)

    @round_to_nearest
    def add_velocity(self, rows: np.ndarray) -> None:
        """Velocity rows ``(m, 7)`` ``t, vx, vy, vz, wx, wy, wz`` (the ``velocity.csv`` layout)."""
        rows = np.asarray(rows, float).reshape(-1, 7)
        if rows.shape[0] == 0:
            return
        if self.predictor is None:
            b = self.bounds
            self.predictor = Predictor(
                rows, b.velocity, b.angular_rate, max_step=self.config.max_step
            )
        else:
            self.predictor.extend(rows)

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
        lo, hi = self.lo.copy(), self.hi.copy()
        return self._predict_epoch(t, lo, hi, point_estimate(lo, hi))

    @round_to_nearest
    def predict_many(self, times: Iterable[float]) -> list[Epoch]:
        """:meth:`predict` at each of ``times``: the same epochs, in one compiled pass.

        Finite times increasing strictly from the current domain's are
        propagated from one to the next as successive :meth:`predict` calls do
        (:meth:`Predictor.propagate_path`); other sequences are handed to
        :meth:`predict` one by one.
        """
        ts = [float(t) for t in times]
        if not self.has_domain or not self.config.use_prediction or not ts:
            return []
        path = (
            self.predictor is not None
            and self.t is not None
            and all(map(math.isfinite, ts))
            and ts[0] > self.t
            and all(b > a for a, b in zip(ts, ts[1:], strict=False))
        )
        if not path:
            epochs = (self.predict(t) for t in ts)
            return [e for e in epochs if e is not None]
        out_lo, out_hi = self.predictor.propagate_path(self.lo, self.hi, self.t, ts)
        self.lo, self.hi, self.t = out_lo[-1].copy(), out_hi[-1].copy(), ts[-1]
        rows = zip(ts, out_lo, out_hi, point_estimates(out_lo, out_hi), strict=True)
        return [self._predict_epoch(t, lo, hi, est) for t, lo, hi, est in rows]

    def _predict_epoch(
        self, t: float, lo: np.ndarray, hi: np.ndarray, estimate: np.ndarray | None
    ) -> Epoch:
        """The ``predict`` epoch of the domain ``[lo, hi]`` at ``t`` (arrays kept, not copied)."""
        return Epoch(
            t=t,
            frame=None,
            kind=EpochKind.PREDICT,
            status=EpochStatus.OK,
            n_landmarks=0,
            n_boxes=1,
            lo=lo,
            hi=hi,
            estimate=estimate,
            extra=self._integrity() if self.config.fault_policy.relaxed else {},
        )

    @round_to_nearest
    def update(self, t: float, detections: Detections, frame: int | None = None) -> Epoch:
        """Set inversion at an image epoch.

        Parameters
        ----------
        t : float
            Image time (s).
        detections : Detections
            Landmark ids and pixels of the image.
        frame : int, optional
            Frame number written in the epoch (``epochs.csv``'s ``frame``).
        """
        t = float(t)
        start_lo, start_hi, p_lo, p_hi = self._start(t)
        data = self._frame_data(detections)
        if self.config.fault_policy.guarded:
            epoch = self._update_guarded(t, frame, detections, data, start_lo, start_hi, p_lo, p_hi)
        elif self.config.fault_policy.relaxed:
            epoch = self._update_relaxed(t, frame, detections, data, start_lo, start_hi, p_lo, p_hi)
        else:
            epoch = self._update_strict(t, frame, detections, data, start_lo, start_hi, p_lo, p_hi)
        self._forget(t)
        return epoch

    # -- the starting box of an image epoch (also used by ivpose.vision.track) ----

    def prior(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Prior box at ``t`` from the sensor rows (:meth:`SensorRows.prior`)."""
        return self.sensors.prior(t, self.predictor)

    @round_to_nearest
    def domain(self, t: float) -> tuple[np.ndarray, np.ndarray, bool]:
        """The box an image epoch at ``t`` starts from, and whether it is the prior alone.

        The current domain propagated to ``t`` (the state advances, so a
        following :meth:`update` does not integrate again), intersected with
        the prior; the prior alone at the start, after a fault and without
        prediction. An empty intersection (the prediction contradicts the
        prior) is returned as is: the update will be a fault.
        """
        lo, hi, p_lo, _ = self._start(t)
        return lo, hi, lo is p_lo

    def _start(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Starting box and prior box of an image epoch at ``t`` (the same arrays: prior alone)."""
        p_lo, p_hi = self.prior(t)
        if not (self.has_domain and self.config.use_prediction):
            return p_lo, p_hi, p_lo, p_hi
        self.propagate_to(t)
        lo, hi = intersect_boxes(self.lo, self.hi, p_lo, p_hi)
        return lo, hi, p_lo, p_hi

    @round_to_nearest
    def propagate_to(self, t: float) -> None:
        """Propagate the current domain to time ``t`` (no-op if unknown or not later)."""
        if self.has_domain and self.t is not None and t > self.t:
            if self.predictor is None:
                raise ValueError(f"no velocity row to propagate the domain to t={t!r}")
            self.lo, self.hi = self.predictor.propagate(self.lo, self.hi, self.t, t)
            recentre_box(self.lo, self.hi)
            self.t = t

    # -- image epochs ------------------------------------------------------------

    def _update_strict(self, t, frame, dets, data, start_lo, start_hi, p_lo, p_hi) -> Epoch:
        """Image epoch under ``restart`` or ``retry``."""
        cfg = self.config
        from_prediction = self.has_domain and cfg.use_prediction
        ctc = self._contractor(t, data)
        paving = self._solve(ctc, start_lo, start_hi)
        if paving.is_empty and from_prediction and cfg.fault_policy is FaultPolicy.RETRY:
            paving = self._solve(ctc, p_lo, p_hi)
        self.last_paving = paving
        if paving.is_empty:
            self.reset()
            extra = self._diagnose(data, dets, start_lo, start_hi) if cfg.isolate else {}
            return Epoch(t, frame, EpochKind.IMAGE, EpochStatus.FAULT, len(dets), 0, extra=extra)
        lo, hi = paving.hull()
        recentre_box(lo, hi)
        self.lo, self.hi, self.t = lo, hi, t
        return self._image_epoch(t, frame, len(dets), paving, {})

    def _update_relaxed(self, t, frame, dets, data, start_lo, start_hi, p_lo, p_hi) -> Epoch:
        """Image epoch under ``relax`` or ``strict-prediction``."""
        cfg = self.config
        from_prediction = self.has_domain and cfg.use_prediction
        start_lo, start_hi = self._with_fixes(t, start_lo, start_hi)
        res = self._robust(data, start_lo, start_hi, 0, cfg.q_max)
        reason = "inconsistent"
        strict = cfg.fault_policy is FaultPolicy.STRICT_PREDICTION
        if strict and from_prediction and res.q != 0:
            # the prediction never justifies more relaxation than the frame alone
            # needs: a frame alone consistent with fewer violated detections than
            # with the prediction proves the prediction wrong (an earlier
            # undetected fault, or a fault of this frame that fits its prior)
            q_alone = cfg.q_max if res.q is None else res.q - 1
            if self._consistent(data, *self._with_fixes(t, p_lo, p_hi), q_alone):
                reason = "prediction"
                res = RobustResult(EMPTY_PAVING, None, np.zeros(len(dets), dtype=bool))
        self.last_paving = res.paving
        if res.is_empty:
            self.reset()
            self.last_paving = EMPTY_PAVING
            extra = {**self._isolation(dets.ids, res), "fault": reason}
            return Epoch(t, frame, EpochKind.IMAGE, EpochStatus.FAULT, len(dets), 0, extra=extra)
        lo, hi = res.paving.hull()
        recentre_box(lo, hi)
        self.lo, self.hi, self.t = lo, hi, t
        self.q_assumed += int(res.q)
        extra = {**self._isolation(dets.ids, res), **self._integrity()}
        return self._image_epoch(t, frame, len(dets) - res.n_isolated, res.paving, extra)

    def _update_guarded(self, t, frame, dets, data, start_lo, start_hi, p_lo, p_hi) -> Epoch:
        """Image epoch under ``guard`` or ``guard-narrow`` (docs/robustness.md)."""
        cfg = self.config
        from_prediction = self.has_domain and cfg.use_prediction
        start_lo, start_hi = self._with_fixes(t, start_lo, start_hi)
        res = self._guarded(data, start_lo, start_hi, cfg.q_max)
        if from_prediction and (res.is_empty or res.q > 0):
            # does the frame alone need fewer faulty detections than with the
            # prediction? Then either the prediction lost the truth (an earlier
            # undetected fault) or this frame has more faults than it shows: the
            # union of both hypotheses keeps the truth
            q_alone = cfg.q_max if res.is_empty else res.q - 1
            alone = self._guarded(data, *self._with_fixes(t, p_lo, p_hi), q_alone)
            if not alone.is_empty:
                res = alone if res.is_empty else _union(res, alone)
        isolation = {
            "q": res.q,
            "n_isolated": res.n_isolated,
            "isolated": ";".join(str(int(k)) for k in np.asarray(dets.ids)[res.isolated]) or None,
        }
        if res.is_empty:
            self.reset()
            self.last_paving = EMPTY_PAVING
            extra = {**isolation, "q_guard": None, "fault": "inconsistent"}
            return Epoch(t, frame, EpochKind.IMAGE, EpochStatus.FAULT, len(dets), 0, extra=extra)
        lo, hi = res.lo.copy(), res.hi.copy()
        recentre_box(lo, hi)
        self.lo, self.hi, self.t = lo, hi, t
        self.q_assumed += int(res.q)
        self.last_paving = Subpaving(lo[None, :], hi[None, :])
        extra = {**isolation, "q_guard": res.level, **self._integrity()}
        epoch = self._image_epoch(t, frame, len(dets) - res.n_isolated, self.last_paving, extra)
        if cfg.fault_policy is FaultPolicy.GUARD_NARROW and res.strict is not None:
            s_lo, s_hi = res.strict[0].copy(), res.strict[1].copy()
            recentre_box(s_lo, s_hi)
            epoch.lo, epoch.hi = s_lo, s_hi
            epoch.estimate = point_estimate(s_lo, s_hi)
        return epoch

    def _image_epoch(self, t, frame, n_used: int, paving: Subpaving, extra: dict) -> Epoch:
        return Epoch(
            t=t,
            frame=frame,
            kind=EpochKind.IMAGE,
            status=EpochStatus.OK,
            n_landmarks=n_used,
            n_boxes=paving.n_boxes,
            lo=self.lo.copy(),
            hi=self.hi.copy(),
            estimate=point_estimate(self.lo, self.hi),
            extra=extra,
        )

    # -- constraints ---------------------------------------------------------------

    def _frame_data(self, dets: Detections) -> FrameData:
        """Constraint data of an image's detections (landmarks looked up by id)."""
        b = self.bounds
        points = self.landmarks.positions(dets.ids)
        return FrameData.build(self.camera, points, dets.uv, b.pixel, b.landmark)

    def _fix_box(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Box of the position fixes at ``t`` (None without a usable fix)."""
        return self.sensors.position_box(t, self.predictor)

    def _contractor(self, t: float, data: FrameData) -> Contractor:
        """The image's constraints: the frame contractor, ∩ the position-fix box if any."""
        ctc: Contractor = CtcFrame(data, rel_tol=self.config.rel_tol)
        fix = self._fix_box(t)
        if fix is not None:
            ctc = ctc & CtcBox(*fix)
        return ctc

    def _with_fixes(self, t: float, lo: np.ndarray, hi: np.ndarray):
        """``[lo, hi]`` ∩ the position-fix box (the relaxed solvers take boxes)."""
        fix = self._fix_box(t)
        if fix is None:
            return lo, hi
        return np.maximum(lo, fix[0]), np.minimum(hi, fix[1])

    def _solve(self, ctc: Contractor, lo: np.ndarray, hi: np.ndarray) -> Subpaving:
        if np.any(lo > hi):
            return EMPTY_PAVING
        cfg = self.config
        return solve_frame_data(
            ctc, lo, hi, cfg.eps, cfg.max_boxes, cfg.hull_relax, cfg.eps_rel, cfg.shave,
            lp=bool(cfg.lp),
        )  # fmt: skip

    # -- relaxed policies (docs/robustness.md) ---------------------------------

    def _robust(
        self, data: FrameData, lo: np.ndarray, hi: np.ndarray, q_min: int, q_max: int
    ) -> RobustResult:
        """Smallest q in ``[q_min, q_max]`` with a non-empty relaxed set, isolation, domain."""
        cfg = self.config
        if np.any(lo > hi):
            return RobustResult(EMPTY_PAVING, None, np.zeros(data.P.shape[0], dtype=bool))
        return solve_robust_data(
            data, lo, hi, q_max=q_max, q_min=q_min, eps=cfg.eps, max_boxes=cfg.max_boxes,
            rel_tol=cfg.rel_tol,
        )  # fmt: skip

    def _guarded(self, data: FrameData, lo: np.ndarray, hi: np.ndarray, q_max: int) -> GuardResult:
        """The guarded domain of the frame in ``[lo, hi]`` (:func:`solve_guarded`)."""
        cfg = self.config
        return solve_guarded(
            data, lo, hi, q_guard=cfg.q_guard, q_max=q_max, min_kept=GUARD_MIN_KEPT,
            eps=cfg.eps, max_boxes=cfg.max_boxes, rel_tol=cfg.rel_tol,
        )  # fmt: skip

    def _consistent(self, data: FrameData, lo: np.ndarray, hi: np.ndarray, q: int) -> bool:
        """Whether the q-relaxed set of the frame in ``[lo, hi]`` may be non-empty."""
        cfg = self.config
        if np.any(lo > hi):
            return False
        eps = cfg.eps if q == 0 else cfg.eps * RELAXED_EPS_FACTOR
        return not solve_frame_relaxed(data, lo, hi, q, eps, cfg.max_boxes, cfg.rel_tol).is_empty

    def _diagnose(self, data: FrameData, dets: Detections, lo, hi) -> dict:
        """Fault-row diagnosis for ``restart``/``retry`` with ``isolate`` (domain unused)."""
        res = self._robust(data, lo, hi, 1, self.config.q_max)
        return {**self._isolation(dets.ids, res), "fault": "inconsistent"}

    @staticmethod
    def _isolation(ids: np.ndarray, res: RobustResult) -> dict:
        """Extension columns ``q``, ``n_isolated``, ``isolated`` (landmark ids)."""
        iso = [str(int(k)) for k in np.asarray(ids)[res.isolated]]
        return {"q": res.q, "n_isolated": len(iso), "isolated": ";".join(iso) or None}

    def _integrity(self) -> dict:
        """Extension columns ``integrity`` and ``q_assumed`` of the current domain."""
        flag = "nominal" if self.q_assumed == 0 else "conditional"
        return {"integrity": flag, "q_assumed": self.q_assumed}

    # -- bounded memory ------------------------------------------------------------

    def _forget(self, t: float) -> None:
        """Drop the rows no epoch after ``t`` can use (state and sensor rows).

        At most every :data:`FORGET_PERIOD` of image time (and whenever the
        image time goes back, e.g. a new flight on the same estimator): rows
        kept longer change no result (every lookup is by time), only the
        memory held.
        """
        if self._forgot_at is not None and 0.0 <= t - self._forgot_at < FORGET_PERIOD:
            return
        self._forgot_at = t
        oldest = self.sensors.discard_before(t)
        if self.predictor is not None:
            keep_from = oldest if self.t is None else min(oldest, self.t)
            self.predictor.discard_before(keep_from)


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


def flight_epochs(flight: Dataset, config: EstimatorConfig | None = None) -> Iterator[Epoch]:
    """All epochs of a recorded flight in time order, fed to an :class:`Estimator`.

    Before each image epoch at time ``t`` the estimator receives the rows
    with time ``<= t`` it has not seen, as a live system would; predict
    epochs come at ``predict_rate`` between images, computed together
    (:meth:`Estimator.predict_many`) once the rows up to the image are in: a
    predict epoch at ``tp`` integrates only the velocity rows before ``tp``,
    so they are the epochs of ``predict(tp)`` calls with the rows fed up to
    each ``tp``.
    """
    est = Estimator.for_flight(flight, config)
    cfg = est.config
    feed = FlightFeed(flight, est)
    for i in range(flight.n_frames):
        t = float(flight.frame_t[i])
        # the rows up to the image at once: a predict epoch at tp integrates only the
        # velocity rows before tp, so the later ones change none of the gap's epochs
        feed.until(t)
        if i > 0 and cfg.predict_rate > 0 and est.has_domain and cfg.use_prediction:
            times = predict_times(float(flight.frame_t[i - 1]), t, cfg.predict_rate)
            if times:
                yield from est.predict_many(times)
        ids, uv = flight.detections[i]
        yield est.update(t, Detections(ids, uv), int(flight.frame_ids[i]))


class FlightFeed:
    """Hands a recorded flight's sensor rows to an estimator, up to a time, as they would arrive.

    ``feed.until(t)`` gives the estimator every velocity, attitude and
    altitude row with time ``<= t`` it has not been given yet.
    """

    def __init__(self, flight: Dataset, est: Estimator) -> None:
        self.flight, self.est = flight, est
        self.next = {"velocity": 0, "attitude": 0, "altitude": 0}
        self.tables = {
            "velocity": flight.velocity, "attitude": flight.attitude, "altitude": flight.altitude,
        }  # fmt: skip
        # increasing times as floats: the next stop by bisection of the list (the
        # searchsorted of the rest when not sorted)
        self.times = {
            name: (t.tolist() if t.size < 2 or bool((t[1:] > t[:-1]).all()) else None)
            for name, t in ((n, np.asarray(tab[:, 0], float)) for n, tab in self.tables.items())
        }
        # a table checked once (increasing times; finite velocities) is handed over without
        # the per-arrival checks, the velocity boxes computed once for the whole table
        # (row by row, the same boxes); otherwise the checked path raises as it would live
        vel = self.tables["velocity"]
        self.checked = {
            "velocity": self.times["velocity"] is not None and vel.ndim == 2 and vel.shape[1] == 7
            and bool(np.isfinite(vel).all()),
            "attitude": self.times["attitude"] is not None and flight.attitude.shape[1] == 3,
            "altitude": self.times["altitude"] is not None and flight.altitude.shape[1] == 2,
        }  # fmt: skip
        self.velocity_boxes: tuple[np.ndarray, np.ndarray] | None = None

    def _velocity_boxes(self, predictor: Predictor) -> tuple[np.ndarray, np.ndarray]:
        """Input boxes of every velocity row with the predictor's bounds (computed once)."""
        if self.velocity_boxes is None:
            vb, wb = predictor.velocity_bound, predictor.rate_bound
            self.velocity_boxes = _velocity_boxes(self.tables["velocity"], vb, wb)
        return self.velocity_boxes

    def until(self, t: float) -> None:
        est = self.est
        for name, table in self.tables.items():
            start = self.next[name]
            times = self.times[name]
            if times is None or t != t:  # unsorted times, or a NaN t
                stop = int(np.searchsorted(table[:, 0], t, side="right"))
            else:  # searchsorted(side="right") on the sorted times
                stop = bisect.bisect_right(times, t)
            if stop > start:
                if name == "velocity":
                    if est.predictor is None or not self.checked["velocity"]:
                        est.add_velocity(table[start:stop])
                    else:
                        lo, hi = self._velocity_boxes(est.predictor)
                        est.predictor._extend_boxes(
                            table[start:stop, 0], lo[start:stop], hi[start:stop]
                        )
                elif self.checked[name]:
                    getattr(est.sensors, name)._extend_sorted(table[start:stop])
                else:
                    est.sensors.extend(name, table[start:stop])
                self.next[name] = stop


@round_to_nearest
def _velocity_boxes(velocity: np.ndarray, velocity_bound: float, rate_bound: float):
    """The predictor's input boxes of every velocity row (as :meth:`Predictor.extend`)."""
    return _row_boxes(
        np.ascontiguousarray(velocity[:, 1:]), float(velocity_bound), float(rate_bound)
    )


def check_run_size(flight: Dataset, config: EstimatorConfig) -> None:
    """Refuse, before any work, a run whose output or integration exceeds the limits.

    A run emits up to ``predict_rate`` x (time span of the frames) predict
    epochs (:data:`MAX_PREDICT_EPOCHS`) and integrates the kinematics over
    that span in steps of ``max_step`` (:data:`MAX_INTEGRATION_STEPS`).

    Raises
    ------
    ValueError
        Naming the setting to change and the likely cause (times not in seconds).
    """
    if not config.use_prediction or flight.n_frames < 2:
        return
    span = float(flight.frame_t[-1] - flight.frame_t[0])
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
    from ivpose.estimation import prediction
    from ivpose.sets import contractors, paving

    kernels = (
        paving._hull_paver_kernel,
        contractors.contract_frame_batch,
        prediction._propagate_kernel,
    )
    return bool(uncached_kernels(kernels))


@dataclass
class RunStats:
    """Counters of a run (for progress display and the summary's meta)."""

    n_epochs: int = 0
    n_image: int = 0
    n_faults: int = 0
    wall_time: float = 0.0


def run_flight(
    flight: Dataset,
    config: EstimatorConfig | None = None,
    on_epoch: Callable[[Epoch, RunStats], None] | None = None,
) -> tuple[list[Epoch], RunStats]:
    """Run the estimator over a whole recorded flight.

    Parameters
    ----------
    flight : Dataset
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
    config = config or EstimatorConfig()
    check_run_size(flight, config)
    stats = RunStats()
    epochs: list[Epoch] = []
    t0 = time.perf_counter()
    for epoch in flight_epochs(flight, config):
        epochs.append(epoch)
        stats.n_epochs += 1
        if epoch.kind is EpochKind.IMAGE:
            stats.n_image += 1
            stats.n_faults += epoch.status is EpochStatus.FAULT
        if on_epoch is not None:
            on_epoch(epoch, stats)
    stats.wall_time = time.perf_counter() - t0
    return epochs, stats
