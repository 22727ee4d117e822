"""The localization loop: soundness over flights, fault detection and restart."""

from __future__ import annotations

import dataclasses
import math
import tracemalloc

import numpy as np
import pytest

from ivpose.estimation import estimator as estimator_module
from ivpose.estimation.estimator import (
    Estimator,
    EstimatorConfig,
    FlightFeed,
    flight_epochs,
    point_estimate,
    point_estimates,
    predict_times,
    run_flight,
)
from ivpose.estimation.frame import prior_box, solve_frame
from ivpose.estimation.sensors import KEEP
from ivpose.evaluation.score import contains, score
from ivpose.model.angles import angle_contained, wrap_angle
from ivpose.model.angles import recentre_box as recentre_angles
from ivpose.model.measurements import Detections
from ivpose.sets.paving import DEFAULT_EPS
from ivpose.sim.simulate import simulate


def _updates(ds, config, n):
    """Statuses of the first ``n`` image epochs, fed one by one like a live system."""
    est = Estimator.for_flight(ds, config)
    feed = FlightFeed(ds, est)
    out = []
    for i in range(n):
        t = float(ds.frame_t[i])
        feed.until(t)
        ids, uv = ds.detections[i]
        out.append(est.update(t, Detections(ids, uv), int(ds.frame_ids[i])))
    return out


CLEAN_SECONDS = 12.0


@pytest.fixture(scope="module")
def clean_flight():
    return simulate("paper-clean", seed=3, duration=CLEAN_SECONDS)


@pytest.fixture(scope="module")
def clean_runs(clean_flight):
    with_pred, _ = run_flight(clean_flight, EstimatorConfig())
    without, _ = run_flight(clean_flight, EstimatorConfig(use_prediction=False, predict_rate=0))
    return with_pred, without


def _not_contained(ds, epochs):
    bad = []
    for e in epochs:
        if e.status != "ok" or e.lo is None:
            continue
        truth = ds.truth_at(e.t)
        inside = np.all((e.lo[:5] <= truth[:5]) & (truth[:5] <= e.hi[:5]))
        inside &= bool(angle_contained(e.lo[5], e.hi[5], truth[5]))
        if not inside:
            bad.append((e.t, e.kind))
    return bad


def test_clean_flight_with_prediction_is_sound(clean_flight, clean_runs):
    epochs, _ = clean_runs
    kinds = {e.kind for e in epochs}
    assert kinds == {"image", "predict"}
    assert [e.status for e in epochs if e.kind == "image"].count("fault") == 0
    assert _not_contained(clean_flight, epochs) == []
    assert sum(e.kind == "image" for e in epochs) == clean_flight.n_frames


def test_clean_flight_without_prediction_is_sound(clean_flight, clean_runs):
    _, epochs = clean_runs
    assert all(e.kind == "image" for e in epochs)
    assert all(e.status == "ok" for e in epochs)
    assert _not_contained(clean_flight, epochs) == []


def test_prediction_does_not_widen_image_domains(clean_flight, clean_runs):
    with_pred, without = clean_runs
    w_pred = score(clean_flight, with_pred).mean_width
    w_none = score(clean_flight, without).mean_width
    for axis in ("x", "y", "yaw"):
        assert w_pred[axis] <= w_none[axis] * (1 + 1e-9), axis


def test_lp_option_narrows_the_domains_and_keeps_the_truth(clean_flight, clean_runs):
    """``EstimatorConfig(lp=True)``: every ok epoch of the clean flight still holds the truth,
    and the mean x, y, yaw widths are narrower than the default's."""
    epochs, _ = run_flight(clean_flight, EstimatorConfig(lp=True))
    assert [e.status for e in epochs if e.kind == "image"].count("fault") == 0
    assert _not_contained(clean_flight, epochs) == []
    w_lp = score(clean_flight, epochs).mean_width
    w_default = score(clean_flight, clean_runs[0]).mean_width
    for axis in ("x", "y", "yaw"):
        assert w_lp[axis] < 0.97 * w_default[axis], axis


def test_rel_tol_trades_contraction_for_width_and_keeps_the_truth(clean_flight, clean_runs):
    """``EstimatorConfig(rel_tol=0.05)``, the image-only solver's threshold: more sweeps
    per box, so more HC4 work, and domains no wider on average than the default's (0.2);
    both hold the truth at every ok epoch."""
    epochs, _ = run_flight(clean_flight, EstimatorConfig(rel_tol=0.05))
    assert EstimatorConfig().rel_tol == 0.2
    assert _not_contained(clean_flight, epochs) == []
    w_tight = score(clean_flight, epochs).mean_width
    w_default = score(clean_flight, clean_runs[0]).mean_width
    assert sum(w_tight[a] / w_default[a] for a in ("x", "y", "yaw")) < 3.0
    with pytest.raises(ValueError):
        EstimatorConfig(rel_tol=1.0)
    with pytest.raises(ValueError):
        EstimatorConfig(rel_tol=-0.1)


@pytest.mark.parametrize("scenario", ["distorted", "sparse"])
@pytest.mark.slow
def test_other_clean_scenarios_are_sound(scenario):
    ds = simulate(scenario, seed=1, duration=8.0)
    epochs, stats = run_flight(ds, EstimatorConfig())
    assert stats.n_faults == 0
    assert _not_contained(ds, epochs) == []


@pytest.mark.slow
def test_paper_bursts_are_flagged_and_recovered():
    ds = simulate("paper", seed=0, duration=26.0)
    epochs, stats = run_flight(ds, EstimatorConfig())
    image = {e.frame: e for e in epochs if e.kind == "image"}
    frame_index = {int(f): i for i, f in enumerate(ds.frame_ids)}
    bursts = [f for f in ds.extras["injected_faults"] if f["kind"] == "burst"]
    assert bursts, "the paper scenario injects bursts around 16 s and 20 s"
    lm_index = {int(k): j for j, k in enumerate(ds.landmark_ids)}
    flagged = 0
    for fault in bursts:
        i = frame_index[fault["frame"]]
        ids, uv = ds.detections[i]
        z, roll, pitch = ds.sensor_prior(i)
        lo, hi = prior_box(z, roll, pitch, ds.bounds.altitude, ds.bounds.attitude)
        pts = ds.landmarks[[lm_index[int(k)] for k in ids]]
        # at the estimator's paving settings (ε 2 cm, 0.5°, no LP), not solve_frame's
        alone = solve_frame(ds.camera, pts, uv, lo, hi, ds.bounds, DEFAULT_EPS, lp=False)
        if alone.is_empty:
            # inconsistent even from the prior: the estimator must flag it
            assert image[fault["frame"]].status == "fault", fault
            flagged += 1
    assert flagged >= 1
    # recovery: the first frame after a fault that carries no injected fault is ok
    bad_frames = {f["frame"] for f in ds.extras["injected_faults"]}
    frames = list(ds.frame_ids)
    for k, f in enumerate(frames[:-1]):
        nxt = frames[k + 1]
        if image[f].status == "fault" and nxt not in bad_frames:
            assert image[nxt].status == "ok", (f, nxt)
    # the domain is sound wherever no out-of-bound detection was used since the
    # last restart (an undetected fault propagates through the prediction: the
    # paper's "missed detection" case)
    untainted, tainted = [], False
    for e in (e for e in epochs if e.kind == "image"):
        if e.status == "fault":
            tainted = False
            continue
        tainted |= e.frame in bad_frames
        if not tainted:
            untainted.append(e)
    assert len(untainted) > 0.3 * ds.n_frames
    assert _not_contained(ds, untainted) == []
    assert 0 < stats.n_faults < 0.2 * ds.n_frames


def test_fault_restarts_from_prior():
    ds = simulate("paper-clean", seed=5, duration=3.0)
    ids, uv = ds.detections[5]
    uv = uv.copy()
    uv[0] += 80.0  # far outside the bound: inconsistent with the others
    ds.detections[5] = (ids, uv)
    statuses = [e.status for e in _updates(ds, EstimatorConfig(predict_rate=0), 8)]
    assert statuses[5] == "fault"
    assert statuses[6] == "ok" and statuses[7] == "ok"


def test_zero_detections_give_a_sound_unbounded_domain():
    ds = simulate("paper-clean", seed=2, duration=2.0)
    ds.detections[0] = (np.empty(0, int), np.empty((0, 2)))
    (e,) = _updates(ds, EstimatorConfig(predict_rate=0), 1)
    assert e.status == "ok"
    assert math.isinf(e.hi[0]) and e.estimate is None
    truth = ds.truth_at(e.t)
    assert np.all((e.lo[:3] <= truth[:3]) & (truth[:3] <= e.hi[:3]))


def _roll_through_pi_flight():
    """Zero errors, hovering, roll from π - 0.004 to π + 0.004 rad in 1 s (rows wrapped)."""
    base = simulate("paper-clean", seed=0, duration=1.0)
    t = np.round(np.arange(11) * 0.1, 10)
    rate = 0.008
    poses = np.tile(base.truth_at(0.0), (len(t), 1))
    poses[:, 3] = math.pi - 0.004 + rate * t
    poses[:, 4] = 0.0  # level pitch: roll' = wx exactly
    detections = []
    for pose in poses:
        uv = base.camera.project(pose, base.landmarks)  # landmarks and pixels exact
        seen = base.camera.in_image(uv, margin=5.0)
        detections.append((base.landmark_ids[seen], uv[seen]))
    zeros = np.zeros((len(t), 1))
    velocity = np.hstack([t[:, None], zeros, zeros, zeros, zeros + rate, zeros, zeros])
    return dataclasses.replace(
        base,
        frame_t=t,
        frame_ids=np.arange(len(t)),
        frame_t_text=None,
        detections=detections,
        attitude=np.column_stack([t, wrap_angle(poses[:, 3]), poses[:, 4]]),
        altitude=np.column_stack([t, poses[:, 2]]),
        velocity=velocity,
        groundtruth=np.column_stack([t, poses[:, :3], wrap_angle(poses[:, 3:])]),
        extras={},
    )


@pytest.mark.parametrize("policy", ["restart", "retry", "relax", "guard", "guard-narrow"])
def test_roll_crossing_pi_is_consistent(policy):
    """Issue 11 item 2: the prior ∩ prediction follows the modulo-2π rule for roll too."""
    ds = _roll_through_pi_flight()
    assert ds.attitude[4, 1] > 3.14 and ds.attitude[6, 1] < -3.14  # the rows wrap
    assert all(len(ids) >= 4 for ids, _ in ds.detections)
    epochs, stats = run_flight(ds, EstimatorConfig(fault_policy=policy, predict_rate=20))
    assert stats.n_faults == 0
    assert all(e.status == "ok" and contains(e.lo, e.hi, ds.truth_at(e.t)) for e in epochs)
    for e in epochs:  # every angle interval kept centred in [-π, π)
        assert np.all(-math.pi <= 0.5 * (e.lo[3:] + e.hi[3:])) and np.all(
            0.5 * (e.lo[3:] + e.hi[3:]) < math.pi + 1e-12
        )


def test_recentre_angles_keeps_the_angle():
    rng = np.random.default_rng(0)
    for _ in range(200):
        c = rng.uniform(-40, 40)
        w = rng.uniform(0, 1)
        lo = np.zeros(6)
        hi = np.zeros(6)
        lo[5], hi[5] = c - w, c + w
        a = rng.uniform(c - w, c + w)
        recentre_angles(lo, hi)
        assert -math.pi <= 0.5 * (lo[5] + hi[5]) < math.pi + 1e-12
        assert angle_contained(lo[5], hi[5], a)


def test_point_estimate_and_predict_times():
    lo = np.array([0, 0, 0, 0, 0, 3.0])
    hi = np.array([1, 1, 1, 0, 0, 3.5])
    est = point_estimate(lo, hi)
    assert est[0] == 0.5 and -math.pi <= est[5] < math.pi
    assert point_estimate(np.full(6, -np.inf), np.full(6, np.inf)) is None
    times = predict_times(0.1, 0.2, 50.0)
    assert times and all(0.1 < t < 0.2 for t in times)
    assert np.allclose(np.diff(times), 0.02)


def test_point_estimate_is_the_wrapped_centre_bit_for_bit():
    """The compiled ``point_estimate`` and its batched form ``point_estimates`` (predict
    epochs) equal centre + ``wrap_angle`` of numpy, bit for bit; None where a bound is not
    finite."""
    rng = np.random.default_rng(5)
    los, his, refs = [], [], []
    for _ in range(2000):
        lo = rng.uniform(-50.0, 50.0, 6) * rng.choice([1e-9, 1.0, 1e6], 6)
        hi = lo + rng.uniform(0.0, 10.0, 6)
        ref = 0.5 * (lo + hi)
        ref[3:] = wrap_angle(ref[3:])
        assert np.array_equal(point_estimate(lo, hi), ref)
        los.append(lo), his.append(hi), refs.append(ref)
    for bad in (np.inf, -np.inf, np.nan):
        lo = np.zeros(6)
        lo[rng.integers(6)] = bad
        assert point_estimate(lo, np.ones(6)) is None
        assert point_estimate(np.zeros(6), -lo) is None
        los += [lo, np.zeros(6)]
        his += [np.ones(6), -lo]
        refs += [None, None]
    batched = point_estimates(np.array(los), np.array(his))
    assert len(batched) == len(refs)
    for got, ref in zip(batched, refs, strict=True):
        assert (got is None) if ref is None else np.array_equal(got, ref)


def test_config_rejects_bad_values():
    with pytest.raises(ValueError):
        EstimatorConfig(fault_policy="ignore")
    with pytest.raises(ValueError):
        EstimatorConfig(predict_rate=-1)


def test_memory_is_flat_in_the_number_of_epochs():
    """The loop keeps a constant state: peak memory does not grow with epochs."""
    ds = simulate("paper-clean", seed=4, duration=12.0)

    def peak(n_frames: int) -> int:
        tracemalloc.start()
        n = 0
        for e in flight_epochs(ds, EstimatorConfig()):
            n += e.kind == "image"
            if n >= n_frames:
                break
        _, top = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        return top

    peak(5)  # compile and warm caches first
    short, long = peak(20), peak(80)
    assert long < short * 1.5 + 200_000


def test_live_estimator_keeps_only_the_rows_it_can_still_use():
    """Sensor and velocity buffers stay bounded however long the flight (live use)."""
    ds = simulate("paper-clean", seed=4, duration=12.0)
    est = Estimator.for_flight(ds, EstimatorConfig(predict_rate=0))
    feed = FlightFeed(ds, est)
    sizes = []
    for i in range(ds.n_frames):
        t = float(ds.frame_t[i])
        feed.until(t)
        ids, uv = ds.detections[i]
        assert est.update(t, Detections(ids, uv), int(ds.frame_ids[i])).status == "ok"
        sizes.append((len(est.predictor.times), len(est.sensors.attitude.rows)))
    # rows no epoch can use are dropped every FORGET_PERIOD: at most that span, the
    # KEEP span of sensor rows and one frame gap are held, at the rows' rates
    span = estimator_module.FORGET_PERIOD + KEEP + float(np.diff(ds.frame_t).max())
    vel_rate = len(ds.velocity) / float(np.ptp(ds.velocity[:, 0]))
    att_rate = len(ds.attitude) / float(np.ptp(ds.attitude[:, 0]))
    assert len(ds.velocity) > 4 * vel_rate * span  # many more rows than the buffers keep
    assert max(n for n, _ in sizes) <= vel_rate * span + 2
    assert max(n for _, n in sizes) <= att_rate * span + 2


def test_rows_are_dropped_again_when_the_image_time_goes_back():
    """The drop period counts forward only: an image time before the last drop drops again
    (the memory stays bounded if a caller's clock restarts)."""
    ds = simulate("paper-clean", seed=4, duration=3.0)
    est = Estimator.for_flight(ds, EstimatorConfig(predict_rate=0))
    FlightFeed(ds, est).until(3.0)
    est._forget(2.5)
    kept = len(est.sensors.attitude.rows)
    est._forget(2.9)  # within the period: nothing dropped
    assert len(est.sensors.attitude.rows) == kept
    est._forget(1.0)  # back in time: a drop (of nothing newer than 1.0 - KEEP)
    assert est._forgot_at == 1.0
    est._forget(1.5)
    assert est._forgot_at == 1.0


def _live_epochs(ds, config):
    """The epochs of a live loop: rows fed up to each time, then one ``predict`` or ``update``."""
    est = Estimator.for_flight(ds, config)
    feed = FlightFeed(ds, est)
    out = []
    for i in range(ds.n_frames):
        t = float(ds.frame_t[i])
        if i > 0 and est.has_domain:
            for tp in predict_times(float(ds.frame_t[i - 1]), t, config.predict_rate):
                feed.until(tp)
                out.append(est.predict(tp))
        feed.until(t)
        ids, uv = ds.detections[i]
        out.append(est.update(t, Detections(ids, uv), int(ds.frame_ids[i])))
    return out


@pytest.mark.parametrize(
    ("flight", "policy"),
    [("roll", "restart"), ("roll", "relax"), ("paper", "restart"), ("paper", "guard")],
)
def test_batched_predict_epochs_equal_the_live_ones_bit_for_bit(flight, policy):
    """``flight_epochs`` computes each gap's predict epochs in one pass (``predict_many``,
    the rows fed up to the next image): the same epochs, bit for bit, as one
    ``predict(tp)`` per time with the rows fed up to each ``tp``, also when the roll
    crosses ±π (recentred by 2π between predict epochs) and with faults (``paper``)."""
    if flight == "roll":
        ds = _roll_through_pi_flight()
    else:
        ds = simulate("paper", seed=1, duration=8.0)
    config = EstimatorConfig(fault_policy=policy, predict_rate=20)
    batched = list(flight_epochs(ds, config))
    live = _live_epochs(ds, config)
    assert len(batched) == len(live) > ds.n_frames
    assert _same_epochs(batched, live)
    shifted = sum(a.kind == "predict" and a.lo[3] < 0.0 < ds.attitude[0, 1] for a in batched)
    assert flight != "roll" or shifted > 0  # some predict epochs were recentred past +π


def _same_epochs(a: list, b: list) -> bool:
    """Whether two epoch lists are equal field by field, arrays bit for bit."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        key = ("t", "kind", "status", "frame", "n_boxes", "extra")
        if [getattr(x, k) for k in key] != [getattr(y, k) for k in key]:
            return False
        for u, v in ((x.lo, y.lo), (x.hi, y.hi), (x.estimate, y.estimate)):
            if not ((u is None and v is None) or np.array_equal(u, v)):
                return False
    return True


@pytest.mark.parametrize("policy", ["restart", "guard"])
def test_rows_kept_longer_change_no_epoch(monkeypatch, policy):
    """Old rows are dropped at most every ``FORGET_PERIOD``: dropping them at every image,
    or never, gives the same epochs bit for bit (stale sensor rows, faults, restarts)."""
    ds = simulate("paper", seed=1, duration=8.0)
    config = EstimatorConfig(fault_policy=policy, predict_rate=20)
    runs = []
    for period in (0.0, estimator_module.FORGET_PERIOD, math.inf):
        monkeypatch.setattr(estimator_module, "FORGET_PERIOD", period)
        runs.append(list(flight_epochs(ds, config)))
    assert policy != "restart" or any(e.status == "fault" for e in runs[0])
    assert _same_epochs(runs[0], runs[1]) and _same_epochs(runs[0], runs[2])


def test_propagate_path_checks_its_times():
    ds = simulate("paper-clean", seed=0, duration=1.0)
    est = Estimator.for_flight(ds, EstimatorConfig())
    FlightFeed(ds, est).until(1.0)
    lo, hi = np.zeros(6), np.full(6, 0.1)
    with pytest.raises(ValueError, match="increase"):
        est.predictor.propagate_path(lo, hi, 0.5, [0.6, 0.6])
    with pytest.raises(ValueError, match="increase"):
        est.predictor.propagate_path(lo, hi, 0.5, [0.4])
    with pytest.raises(ValueError, match="finite"):
        est.predictor.propagate_path(lo, hi, 0.5, [np.nan])
    with pytest.raises(ValueError, match="finite"):
        est.predictor.propagate_path(lo, hi, np.inf, [])
    with pytest.raises(ValueError, match="before the first velocity row"):
        est.predictor.propagate_path(lo, hi, est.predictor.times[0] - 1.0, [0.6])
    out_lo, out_hi = est.predictor.propagate_path(lo, hi, 0.5, [0.6, 0.7])
    one_lo, one_hi = est.predictor.propagate(lo, hi, 0.5, 0.6)
    assert np.array_equal(out_lo[0], one_lo) and np.array_equal(out_hi[0], one_hi)


@pytest.mark.parametrize(
    "times",
    [
        [0.31, 0.33, 0.35],  # the compiled path
        np.array([0.31, 0.33, 0.35]),
        [0.33, 0.31, 0.35],  # not increasing
        [0.31, 0.31],  # repeated
        [0.31, float("nan"), 0.35],
        [0.2],  # before the domain's time
        [],
    ],
)
def test_predict_many_equals_one_predict_per_time(times):
    ds = simulate("paper-clean", seed=0, duration=1.0)

    def started():
        est = Estimator.for_flight(ds, EstimatorConfig())
        feed = FlightFeed(ds, est)
        t = float(ds.frame_t[2])
        feed.until(0.4)
        ids, uv = ds.detections[2]
        est.update(t, Detections(ids, uv))
        assert t < 0.31 and est.has_domain
        return est

    many = started().predict_many(times)
    one = started()
    each = [one.predict(t) for t in list(times)]
    assert len(many) == len(each)
    for a, b in zip(many, each, strict=True):
        assert a.t == b.t or (math.isnan(a.t) and math.isnan(b.t))
        assert np.array_equal(a.lo, b.lo) and np.array_equal(a.hi, b.hi)
        assert (a.estimate is None and b.estimate is None) or np.array_equal(a.estimate, b.estimate)
