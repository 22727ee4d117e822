"""The guarded fault policies: one undetected faulty detection per frame loses nothing."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ivpose.estimation.estimator import EstimatorConfig, run_flight
from ivpose.estimation.frame import prior_box
from ivpose.estimation.relaxed import solve_frame_relaxed, solve_guarded
from ivpose.evaluation.score import contains, score
from ivpose.sets.contractors import FrameData
from ivpose.sim.simulate import simulate_with_truth

SECONDS = 10.0
#: Every this many frames one detection gets a 6-9 px error (the tracker's
#: outliers, bound 4.5 px): mostly consistent with a shifted pose, hence
#: undetected by the strict solver.
FAULT_EVERY = 4


def _missed(ds, epochs) -> list[tuple[float, str]]:
    return [
        (e.t, e.kind)
        for e in epochs
        if e.status == "ok" and not contains(e.lo, e.hi, ds.truth_at(e.t))
    ]


@pytest.fixture(scope="module")
def clean_flight():
    return simulate_with_truth("paper-clean", seed=4, duration=SECONDS)


@pytest.fixture(scope="module")
def faulty_flight(clean_flight):
    """The clean flight with one out-of-bound detection in every 4th frame (>= 4 seen)."""
    ds, truth = clean_flight
    rng = np.random.default_rng(7)
    detections, injected = list(ds.detections), []
    centre = np.array([ds.camera.cx, ds.camera.cy])
    for i in range(0, ds.n_frames, FAULT_EVERY):
        ids, uv = detections[i]
        if len(ids) < 4:
            continue
        j = int(rng.integers(len(ids)))
        err = rng.uniform(6.0, 9.0) * np.where(truth.uv_true[i][j] < centre, 1.0, -1.0)
        err[int(rng.integers(2))] *= rng.uniform(0.0, 0.5)
        uv = truth.uv_true[i].copy() + truth.uv_error[i]
        uv[j] = truth.uv_true[i][j] + err
        detections[i] = (ids, uv)
        injected.append({"frame": i, "landmark_id": int(ids[j]), "kind": "outlier"})
    assert len(injected) >= 10
    return dataclasses.replace(ds, detections=detections, extras={"injected_faults": injected})


@pytest.fixture(scope="module")
def runs(clean_flight, faulty_flight):
    out = {}
    for name, ds in (("clean", clean_flight[0]), ("faulty", faulty_flight)):
        for policy in ("restart", "guard", "guard-narrow"):
            out[name, policy] = run_flight(ds, EstimatorConfig(fault_policy=policy))[0]
    return out


def test_guard_keeps_the_truth_through_undetected_faults(faulty_flight, runs):
    ds = faulty_flight
    # the paper's policy loses the truth: undetected faults shift the domain and
    # the prediction carries the error to the following epochs
    restart = score(ds, runs["faulty", "restart"])
    assert restart.containment_rate < 0.99
    # at most one faulty detection per frame: the guarded domain always holds the
    # truth (image and predict epochs), and no epoch is lost
    guard = runs["faulty", "guard"]
    assert _missed(ds, guard) == []
    assert score(ds, guard).n_faults == 0
    # guard-narrow reports the strict set (an undetected fault may cost its own
    # image epoch) but carries the guarded domain: nothing propagates
    narrow = runs["faulty", "guard-narrow"]
    faulty_frames = {f["frame"] for f in ds.extras["injected_faults"]}
    assert all(e.frame in faulty_frames for e in narrow if e.kind == "image" and e.status == "ok"
               and not contains(e.lo, e.hi, ds.truth_at(e.t)))  # fmt: skip
    assert all(kind == "image" for _, kind in _missed(ds, narrow))
    assert score(ds, narrow).containment_rate > restart.containment_rate


@pytest.mark.parametrize("policy", ["guard", "guard-narrow"])
def test_guard_is_sound_on_a_clean_flight(clean_flight, runs, policy):
    ds = clean_flight[0]
    epochs = runs["clean", policy]
    assert score(ds, epochs).n_faults == 0
    assert _missed(ds, epochs) == []
    image = [e for e in epochs if e.kind == "image"]
    assert all(e.extra["q"] == 0 and e.extra["integrity"] == "nominal" for e in image)
    assert {e.extra["q_guard"] for e in image} <= {0, 1}


def test_guard_narrow_widths_on_a_clean_flight(clean_flight, runs):
    """guard-narrow's image domains stay within 20 % (x) of the paper's; guard pays more."""
    ds = clean_flight[0]
    restart = score(ds, runs["clean", "restart"]).mean_width
    narrow = score(ds, runs["clean", "guard-narrow"]).mean_width
    guard = score(ds, runs["clean", "guard"]).mean_width
    assert narrow["x"] <= 1.2 * restart["x"]
    assert restart["x"] <= narrow["x"] <= guard["x"]


def test_solve_guarded_tolerates_and_isolates(clean_flight):
    ds, truth = clean_flight
    i = next(k for k in range(ds.n_frames) if len(ds.detections[k][0]) >= 5)
    ids, uv = ds.detections[i]
    b = ds.bounds
    z, roll, pitch = ds.sensor_prior(i)
    lo, hi = prior_box(z, roll, pitch, b.altitude, b.attitude)
    points = ds.landmark_map.positions(ids)
    data = FrameData.build(ds.camera, points, uv, b.pixel, b.landmark)
    strict = solve_frame_relaxed(data, lo, hi, 0)
    res = solve_guarded(data, lo, hi, q_guard=1, q_max=2)
    assert (res.level, res.q, res.n_isolated) == (1, 0, 0)
    s_lo, s_hi = strict.hull()
    assert np.all(res.lo <= s_lo) and np.all(res.hi >= s_hi)
    np.testing.assert_array_equal(res.strict[0], s_lo)
    # a gross error on one detection: proved faulty, and the truth is kept
    bad = uv.copy()
    bad[0] += np.where(bad[0] < [ds.camera.cx, ds.camera.cy], 60.0, -60.0)
    res = solve_guarded(FrameData.build(ds.camera, points, bad, b.pixel, b.landmark), lo, hi)
    assert res.q == 1 and res.level == min(2, len(ids) - 3) and res.strict is None
    assert res.isolated.tolist() == [True] + [False] * (len(ids) - 1)
    assert contains(res.lo, res.hi, truth.frame_pose[i])
