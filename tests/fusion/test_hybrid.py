"""The hybrid estimate: the EKF kept inside the guaranteed domain, without ground truth."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ivpose.baselines.ekf import EKF, EKFConfig
from ivpose.estimation.estimator import EstimatorConfig, run_flight
from ivpose.estimation.protection import add_protection_levels
from ivpose.evaluation.score import contains, true_errors
from ivpose.fusion.hybrid import CENTRE_COLUMNS, DomainConstraint, outside, run_hybrid
from ivpose.model.angles import angle_contained
from ivpose.sim.simulate import paper_bounds, simulate

LO = np.array([0.0, 1.0, 0.9, -0.01, -0.01, -3.3])
HI = np.array([0.2, 1.2, 1.1, 0.01, 0.01, -3.2])  # yaw [-3.3, -3.2] = [2.98, 3.08] mod 2π


def test_outside_clips_positions_and_angles_modulo_two_pi():
    x = np.array([0.1, 1.5, 1.0, 0.02, 0.0, 3.1])
    gap, proj = outside(x, LO, HI)
    assert gap[0] == 0.0 and proj[0] == 0.1
    assert gap[1] == pytest.approx(0.3) and proj[1] == 1.2
    assert gap[3] == pytest.approx(0.01) and proj[3] == pytest.approx(0.01)
    # 3.1 is 0.0168 rad past the interval's end -3.2 + 2π = 3.0832, not 6.3 rad away
    assert gap[5] == pytest.approx(3.1 - (-3.2 + 2 * math.pi))
    assert proj[5] == pytest.approx(-3.2 + 2 * math.pi) and -math.pi <= proj[5] < math.pi
    assert bool(angle_contained(LO[5], HI[5], proj[5] - 1e-12)) or gap[5] > 0
    # inside modulo 2π: unchanged
    inside = np.array([0.1, 1.1, 1.0, 0.0, 0.0, 3.0])
    gap, proj = outside(inside, LO, HI)
    assert np.all(gap == 0.0) and np.array_equal(proj, inside)


def test_outside_leaves_unbounded_coordinates_alone():
    lo, hi = LO.copy(), HI.copy()
    lo[0], hi[5] = -np.inf, lo[5] + 7.0  # x unbounded below, yaw interval wider than 2π
    x = np.array([-5.0, 1.1, 1.0, 0.0, 0.0, 1.0])
    gap, proj = outside(x, lo, hi)
    assert gap[0] == 0.0 and proj[0] == -5.0 and gap[5] == 0.0 and proj[5] == 1.0


def _filter(x, sd):
    cam = simulate("paper-clean", seed=0, duration=0.2).camera
    cfg = EKFConfig.from_bounds(paper_bounds())
    return EKF(cam, cfg, np.asarray(x, float), np.diag(np.square(sd))), cam, cfg


def test_constraint_projects_within_n_sigma_and_reinitialises_beyond():
    sd = [0.1, 0.1, 0.01, 0.01, 0.01, 0.05]
    ekf, cam, cfg = _filter([0.25, 1.1, 1.0, 0.0, 0.0, 3.05], sd)  # 5 cm = 0.5 σ outside in x
    hook = DomainConstraint(cam, cfg, {0: (LO, HI)})
    out, info = hook(0, ekf)
    assert info == {"hybrid_reinit": 0, "hybrid_projected": 1, "hybrid_suspect": 0}
    assert out.x[0] == 0.2 and np.array_equal(out.P, np.diag(np.square(sd)))
    ekf, _, _ = _filter([0.6, 1.1, 1.0, 0.0, 0.0, 3.05], sd)  # 40 cm = 4 σ outside: proven wrong
    out, info = hook(0, ekf)
    assert info["hybrid_reinit"] == 1
    assert out.x[0] == 0.2 and out.x[1] == 1.1  # moved to the nearest point of the hull
    # x: max(0.1², 0.2²/12) + 0.4² (the error it was shown to have); y: max(0.1², 0.2²/12)
    assert np.allclose(np.diag(out.P)[:2], [0.01 + 0.16, 0.01])
    # no filter yet, bounded domain: started from it; fault frame (no domain): untouched
    out, info = hook(0, None)
    assert out is not None and info["hybrid_reinit"] == 1
    assert hook(1, None) == (None, {"hybrid_reinit": 0, "hybrid_projected": 0, "hybrid_suspect": 0})


def test_constraint_leaves_the_filter_alone_after_a_gated_detection():
    """A gated detection may be out of bound and the domain built with it: suspect for
    ``hold`` frames, or until the set estimator restarts (a frame without a domain)."""
    sd = [0.1, 0.1, 0.01, 0.01, 0.01, 0.05]
    ekf, cam, cfg = _filter([0.6, 1.1, 1.0, 0.0, 0.0, 3.05], sd)
    domains = {k: (LO, HI) for k in (0, 1, 2, 4)}
    hook = DomainConstraint(cam, cfg, domains, hold=5)
    out, info = hook(0, ekf, 1)  # 4 σ outside, but the EKF just rejected a detection
    assert info["hybrid_suspect"] == 1 and info["hybrid_reinit"] == 0 and out.x[0] == 0.6
    assert hook(1, out, 0)[1]["hybrid_suspect"] == 1  # still within hold
    hook(3, out, 0)  # frame 3: a fault of the set estimator (no domain): restart
    out, info = hook(4, out, 0)
    assert info["hybrid_suspect"] == 0 and info["hybrid_reinit"] == 1 and out.x[0] == 0.2


@pytest.fixture(scope="module")
def flight():
    ds = simulate("paper", seed=0, duration=6.0)
    blind = dataclasses.replace(ds, groundtruth=None, extras={})
    epochs, _ = run_flight(blind, EstimatorConfig())
    return ds, blind, epochs


def test_hybrid_estimate_stays_in_the_domain_and_keeps_the_domains(flight):
    ds, blind, epochs = flight
    hyb = add_protection_levels(run_hybrid(blind, epochs))
    assert len(hyb) == len(epochs)
    n_ok = 0
    for h, e in zip(hyb, epochs, strict=True):
        assert (h.t, h.kind, h.status) == (e.t, e.kind, e.status)
        if not (e.ok and e.lo is not None):
            continue
        assert np.array_equal(h.lo, e.lo) and np.array_equal(h.hi, e.hi)
        assert h.extra["hybrid_suspect"] or contains(h.lo, h.hi, h.estimate), (h.t, h.kind)
        assert [h.extra[c] for c in CENTRE_COLUMNS] == pytest.approx(list(e.estimate), abs=0)
        # the levels bound the hybrid's own error wherever the domain holds the truth
        truth = ds.truth_at(h.t)
        if contains(h.lo, h.hi, truth):
            err = true_errors(h.estimate, truth)
            assert err[0] <= h.extra["hpl"] and err[2] <= h.extra["ypl"]
        n_ok += 1
    assert n_ok > 100
    assert sum(h.extra.get("hybrid_suspect", 0) for h in hyb) < 0.5 * n_ok
    image = [h for h in hyb if h.kind == "image" and h.ok]
    assert all("hybrid_reinit" in h.extra for h in image)


def test_hybrid_never_reads_ground_truth(flight):
    ds, blind, epochs = flight
    a = run_hybrid(blind, epochs)
    b = run_hybrid(ds, epochs)  # the same flight with ground truth and injected faults
    for x, y in zip(a, b, strict=True):
        assert (x.estimate is None and y.estimate is None) or np.array_equal(x.estimate, y.estimate)


def test_cli_run_estimate_option(tmp_path):
    """--estimate hybrid (default) writes the hybrid in x..yaw and the centre in centre_*;
    --estimate centre writes the centre; both carry protection levels; a bad value exits 2."""
    from typer.testing import CliRunner

    from ivpose.cli import app
    from ivpose.io.dataset import write_dataset
    from ivpose.io.results import read_results

    write_dataset(simulate("paper-clean", seed=2, duration=2.0), tmp_path / "ds")
    runner = CliRunner()
    out = {}
    for opt in ([], ["--estimate", "centre"]):
        name = "hybrid" if not opt else "centre"
        res = runner.invoke(
            app, ["run", str(tmp_path / "ds"), "--out", str(tmp_path / name), "--quiet", *opt]
        )
        assert res.exit_code == 0, res.output
        out[name] = [e for e in read_results(tmp_path / name) if e.ok]
    for h, c in zip(out["hybrid"], out["centre"], strict=True):
        assert [h.extra[k] for k in CENTRE_COLUMNS] == pytest.approx(list(c.estimate), rel=1e-15)
        assert "centre_x" not in c.extra and all(k in c.extra for k in ("hpl", "vpl", "ypl"))
        assert h.extra["hybrid_suspect"] or contains(h.lo, h.hi, h.estimate)
    assert any(not np.allclose(h.estimate, c.estimate) for h, c in zip(*out.values(), strict=True))
    bad = runner.invoke(app, ["run", str(tmp_path / "ds"), "--out", str(tmp_path / "x"),
                              "--estimate", "mean"])  # fmt: skip
    assert bad.exit_code == 2 and not (tmp_path / "x").exists()


def test_predict_epoch_states_equal_the_filters_predictions_bit_for_bit():
    """The cached propagation of predict epochs gives exactly ``EKF.predict``'s states."""
    from ivpose.baselines.ekf import velocity_segments
    from ivpose.fusion.hybrid import _StatePropagator

    rng = np.random.default_rng(3)
    times = np.cumsum(rng.uniform(0.004, 0.03, 60)) + 1.0
    rates = rng.normal(0.0, 0.5, (60, 3))
    velocity = np.column_stack([times, rng.normal(0.0, 1.0, (60, 3)), rates])
    cfg = EKFConfig.from_bounds(paper_bounds())
    ekf = EKF(None, cfg, np.array([0.3, -0.2, 1.0, 0.1, -0.05, 3.1]))
    prop = _StatePropagator(velocity)
    t0 = float(times[3]) + 0.001
    prop.start(t0, ekf)
    # increasing times, some on row times, past the last row, then an earlier time again
    queries = [t0, t0 + 0.002, float(times[5]), float(times[5]) + 1e-9, float(times[20]) - 1e-3,
               float(times[59]), float(times[59]) + 0.5, float(times[8])]  # fmt: skip
    for t in queries:
        ref = EKF(None, cfg, ekf.x)
        for dt, u in velocity_segments(velocity, t0, t):
            ref.predict(dt, u)
        assert prop.at(t).tobytes() == ref.x.tobytes(), t
    # before the first row: the first row holds
    prop.start(0.5, ekf)
    ref = EKF(None, cfg, ekf.x)
    for dt, u in velocity_segments(velocity, 0.5, float(times[2]) + 0.01):
        ref.predict(dt, u)
    assert prop.at(float(times[2]) + 0.01).tobytes() == ref.x.tobytes()
