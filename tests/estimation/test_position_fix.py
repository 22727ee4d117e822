"""A new sensor as one measurement type and one contractor: the position fix (GNSS box)."""

from __future__ import annotations

import numpy as np
import pytest

from ivpose.estimation.estimator import Estimator, EstimatorConfig, FlightFeed, run_flight
from ivpose.evaluation.score import contains
from ivpose.model.measurements import Detections, PositionFix
from ivpose.sim.simulate import simulate

BOUND = 0.03


@pytest.fixture(scope="module")
def flight():
    return simulate("paper-clean", seed=7, duration=4.0)


def _run_with_fixes(ds, fix_of, config=None):
    """Image epochs of a live loop that adds ``fix_of(i)`` (or nothing) before frame ``i``."""
    est = Estimator.for_flight(ds, config or EstimatorConfig(predict_rate=0))
    feed = FlightFeed(ds, est)
    epochs = []
    for i in range(ds.n_frames):
        t = float(ds.frame_t[i])
        fix = fix_of(i, t)
        if fix is not None:
            est.add(fix)
        feed.until(t)
        ids, uv = ds.detections[i]
        epochs.append(est.update(t, Detections(ids, uv), int(ds.frame_ids[i])))
    return epochs


def _truthful_fix(ds, rng, t_fix):
    truth = ds.truth_at(t_fix)
    return PositionFix(t_fix, truth[:3] + rng.uniform(-BOUND, BOUND, 3), BOUND)


def test_fixes_keep_the_truth_and_narrow_the_domain(flight) -> None:
    rng = np.random.default_rng(0)
    plain = _run_with_fixes(flight, lambda i, t: None)
    fixed = _run_with_fixes(flight, lambda i, t: _truthful_fix(flight, rng, t))
    assert all(e.ok and contains(e.lo, e.hi, flight.truth_at(e.t)) for e in fixed)
    w_plain = np.mean([e.hi[0] - e.lo[0] for e in plain[1:]])
    w_fixed = np.mean([e.hi[0] - e.lo[0] for e in fixed[1:]])
    assert w_fixed < w_plain
    assert max(e.hi[0] - e.lo[0] for e in fixed) <= 2 * BOUND + 1e-9
    z_fixed = [e.hi[2] - e.lo[2] for e in fixed]
    assert max(z_fixed) <= max(e.hi[2] - e.lo[2] for e in plain) + 1e-12


def test_a_stale_fix_is_carried_to_the_image_time(flight) -> None:
    """A fix 30 ms older than the image holds at its own time; the domain still holds the truth."""
    rng = np.random.default_rng(1)

    def fix_of(i: int, t: float):
        return _truthful_fix(flight, rng, t - 0.03) if i > 0 else None

    epochs = _run_with_fixes(flight, fix_of)
    assert all(e.ok and contains(e.lo, e.hi, flight.truth_at(e.t)) for e in epochs)


def test_an_impossible_fix_is_a_fault(flight) -> None:
    def fix_of(i: int, t: float):
        if i != 5:
            return None
        return PositionFix(t, flight.truth_at(t)[:3] + np.array([1.0, 0.0, 0.0]), BOUND)

    epochs = _run_with_fixes(flight, fix_of)
    assert epochs[5].status == "fault"
    assert all(e.ok for k, e in enumerate(epochs) if k != 5)


def test_without_fixes_the_estimator_is_unchanged(flight) -> None:
    cfg = EstimatorConfig(predict_rate=0)
    live = _run_with_fixes(flight, lambda i, t: None, cfg)
    recorded, _ = run_flight(flight, cfg)
    for a, b in zip(live, recorded, strict=True):
        assert np.array_equal(a.lo, b.lo) and np.array_equal(a.hi, b.hi)


def test_position_fix_rejects_bad_values() -> None:
    with pytest.raises(ValueError):
        PositionFix(0.0, [0.0, np.nan, 0.0], 0.1)
    with pytest.raises(ValueError):
        PositionFix(0.0, [0.0, 0.0, 0.0], -1.0)
