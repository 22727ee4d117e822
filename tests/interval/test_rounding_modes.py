"""Box-building entry points are right whatever the caller's rounding mode (issue 11).

Importing codac switches the process to upward rounding; the error-free
transformations of :mod:`ivpose.interval.rounding` are exact only in
round-to-nearest. Every public entry point that builds or contracts boxes
must give the same bits in every mode and hand the caller's mode back.
The boxes built from measured values are checked against exact rational
arithmetic on the decimals as written (``Fraction("4.1")``): each must
contain ``value ± bound`` exactly.
"""

from __future__ import annotations

import functools
import importlib
import json
import os
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from fractions import Fraction
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from numba.core.dispatcher import Dispatcher

from ivpose.estimation.estimator import EstimatorConfig, run_flight
from ivpose.estimation.frame import prior_box, solve_frame
from ivpose.estimation.prediction import Predictor, step
from ivpose.estimation.relaxed import solve_frame_relaxed, solve_frame_robust, solve_guarded
from ivpose.estimation.sensors import SensorRows
from ivpose.interval.fpu import (
    FE_TONEAREST,
    ROUNDING_MODES,
    _libm,
    nearest_rounding,
    round_to_nearest,
    rounding_mode,
)
from ivpose.model.angles import intersect_boxes as intersect_angles
from ivpose.model.angles import recentre_box as recentre_angles
from ivpose.model.bounds import Bounds
from ivpose.model.camera import Camera
from ivpose.model.measurements import PositionFix
from ivpose.sets.contractors import CtcFrame, FrameData, undistort_pixel_box
from ivpose.sets.relaxed import CtcQFrame, inconsistent_detections
from ivpose.sim.simulate import simulate
from ivpose.vision.squares import projection_boxes

MODES = sorted(ROUNDING_MODES)
COARSE_EPS = np.array([0.1, 0.1, np.inf, np.inf, np.inf, np.deg2rad(2.0)])


@contextmanager
def caller_mode(name: str) -> Iterator[None]:
    """Run the body in rounding mode ``name``, then return to round-to-nearest."""
    _libm.fesetround(ROUNDING_MODES[name])
    try:
        yield
    finally:
        _libm.fesetround(FE_TONEAREST)


def _dec(rng: np.random.Generator, lo: float, hi: float, digits: int, n: int) -> list[str]:
    """``n`` random decimal strings in ``[lo, hi]`` with ``digits`` decimals."""
    return [f"{x:.{digits}f}" for x in rng.uniform(lo, hi, n)]


@functools.lru_cache(maxsize=1)
def inputs() -> SimpleNamespace:
    """A frame, sensor rows and bounds written as decimals (strings), and their floats."""
    with nearest_rounding():  # the same inputs whatever mode the first caller is in
        return _make_inputs()


def _make_inputs() -> SimpleNamespace:
    rng = np.random.default_rng(11)
    intr = ["600.3", "599.7", "319.1", "240.3"]
    cam = Camera(640, 480, *(float(s) for s in intr), t_rc=[0.1, 0.0, -0.05])
    truth = np.array([0.1, -0.2, 1.0, 0.01, -0.02, 0.05])
    lm_s = np.array(
        [_dec(rng, 3.0, 8.0, 4, 30), _dec(rng, -2.0, 2.0, 4, 30), _dec(rng, 0.0, 2.0, 4, 30)]
    ).T
    lm = lm_s.astype(float)
    uv_true = cam.project(truth, lm)
    uv_s = np.array(
        [[f"{x:.3f}" for x in row] for row in uv_true + rng.uniform(-0.5, 0.5, (30, 2))]
    )
    bounds_s = {
        "pixel": "0.7",
        "landmark": "0.003",
        "altitude": "0.001",
        "attitude": "0.002",
        "velocity": "0.1",
        "angular_rate": "0.005",
    }
    vel_s = np.array([_dec(rng, -1.5, 1.5, 6, 200) for _ in range(6)]).T
    att_s = np.array([_dec(rng, -0.1, 0.1, 6, 50), _dec(rng, -0.1, 0.1, 6, 50)]).T
    z_s = np.array(_dec(rng, 0.5, 2.0, 6, 50))
    return SimpleNamespace(
        cam=cam,
        intr=intr,
        truth=truth,
        lm_s=lm_s,
        lm=lm,
        uv_s=uv_s,
        uv=uv_s.astype(float),
        bounds_s=bounds_s,
        bounds=SimpleNamespace(**{k: float(v) for k, v in bounds_s.items()}),
        times=np.arange(200) / 64.0,  # exact binary times (the time stamps are not at issue)
        vel_s=vel_s,
        vel=vel_s.astype(float),
        att_s=att_s,
        z_s=z_s,
    )


def _outside(lo: np.ndarray, hi: np.ndarray, exact_lo, exact_hi) -> int:
    """Number of bounds with ``lo > exact_lo`` or ``hi < exact_hi`` (exact comparisons)."""
    bad = 0
    for a, b, ea, eb in zip(
        np.ravel(lo), np.ravel(hi), np.ravel(exact_lo), np.ravel(exact_hi), strict=True
    ):
        bad += Fraction(float(a)) > ea
        bad += Fraction(float(b)) < eb
    return bad


def exact_violations() -> dict[str, int]:
    """Bounds of the boxes built from the decimal inputs that miss ``value ± bound``.

    Runs in the caller's rounding mode (the subprocess test calls it right
    after ``import codac``). Each count is over every bound of that kind.
    """
    d = inputs()
    F = Fraction
    b = {k: F(v) for k, v in d.bounds_s.items()}
    fx, fy, cx, cy = (F(s) for s in d.intr)
    out = {}
    # landmark boxes (FrameData.build)
    data = FrameData.build(d.cam, d.lm, d.uv, d.bounds.pixel, d.bounds.landmark)
    L = np.vectorize(F, otypes=[object])(d.lm_s)
    out["landmark"] = _outside(
        data.P[:, :, 0], data.P[:, :, 1], L - b["landmark"], L + b["landmark"]
    )
    # pixel boxes, normalized (undistort_pixel_box, and FrameData's enclosures)
    U = np.vectorize(F, otypes=[object])(d.uv_s)
    a_lo, a_hi = (U[:, 0] - b["pixel"] - cx) / fx, (U[:, 0] + b["pixel"] - cx) / fx
    b_lo, b_hi = (U[:, 1] - b["pixel"] - cy) / fy, (U[:, 1] + b["pixel"] - cy) / fy
    exact_lo = np.column_stack([a_lo, b_lo])
    exact_hi = np.column_stack([a_hi, b_hi])
    ab = undistort_pixel_box(d.cam, d.uv, d.bounds.pixel)
    out["pixel"] = _outside(ab[:, [0, 2]], ab[:, [1, 3]], exact_lo, exact_hi)
    out["frame_pixel"] = _outside(data.AB[:, [0, 2]], data.AB[:, [1, 3]], exact_lo, exact_hi)
    # velocity and rate boxes (Predictor.__init__)
    pred = Predictor(np.column_stack([d.times, d.vel]), d.bounds.velocity, d.bounds.angular_rate)
    V = np.vectorize(F, otypes=[object])(d.vel_s)
    B = np.array([b["velocity"]] * 3 + [b["angular_rate"]] * 3, dtype=object)
    out["velocity"] = _outside(pred.rows_lo, pred.rows_hi, V - B, V + B)
    # prior boxes (solver.prior_box)
    bad = 0
    for z, (roll, pitch) in zip(d.z_s, d.att_s, strict=True):
        lo, hi = prior_box(
            float(z), float(roll), float(pitch), d.bounds.altitude, d.bounds.attitude
        )
        m = np.array([F(z), F(roll), F(pitch)], dtype=object)
        w = np.array([b["altitude"], b["attitude"], b["attitude"]], dtype=object)
        bad += _outside(lo[2:5], hi[2:5], m - w, m + w)
    out["prior"] = bad
    # position fixes (SensorRows.position_box, at the fix time)
    sensors = SensorRows(Bounds(**vars(d.bounds)))
    bad = 0
    for k, row in enumerate(d.lm_s[:10]):
        sensors.add(PositionFix(float(k), row.astype(float), d.bounds.landmark))
        lo, hi = sensors.position_box(float(k), None)
        X = np.array([F(c) for c in row], dtype=object)
        bad += _outside(lo[:3], hi[:3], X - b["landmark"], X + b["landmark"])
    out["position_fix"] = bad
    # propagation through the rows from an exactly level, non-rotating state: the
    # reachable x, y, z at t1 are x0 + sum dt_i [V_i - B, V_i + B] (rates are 0)
    rows = np.column_stack([d.times, d.vel[:, :3], np.zeros((200, 3))])
    pred = Predictor(rows, d.bounds.velocity, 0.0)
    q0 = np.array([0.1, -0.2, 1.0, 0.0, 0.0, 0.0])
    t1 = float(d.times[-1])
    lo, hi = pred.propagate(q0, q0, 0.0, t1)
    dt = np.array([F(t) for t in np.diff(d.times)], dtype=object)
    V3 = V[:-1, :3]
    exact_lo = np.array([F(float(x)) for x in q0[:3]], dtype=object) + dt @ (V3 - b["velocity"])
    exact_hi = np.array([F(float(x)) for x in q0[:3]], dtype=object) + dt @ (V3 + b["velocity"])
    out["propagate"] = _outside(lo[:3], hi[:3], exact_lo, exact_hi)
    # one step with a float input box (step)
    u_lo = np.array([0.3, -0.7, 0.11, 0.0, 0.0, 0.0])
    u_hi = np.array([0.5, -0.1, 0.13, 0.0, 0.0, 0.0])
    lo, hi = step(q0, q0, u_lo, u_hi, 0.1)
    base = np.array([F(float(x)) for x in q0[:3]], dtype=object)
    exact_lo = base + F(0.1) * np.array([F(float(x)) for x in u_lo[:3]], dtype=object)
    exact_hi = base + F(0.1) * np.array([F(float(x)) for x in u_hi[:3]], dtype=object)
    out["step"] = _outside(lo[:3], hi[:3], exact_lo, exact_hi)
    return out


def test_inputs_are_inexact_decimals() -> None:
    """The check is meaningful: most decimals are not doubles."""
    d = inputs()
    inexact = sum(Fraction(s) != Fraction(float(s)) for s in d.lm_s.ravel())
    assert inexact > 80


@pytest.mark.parametrize("mode", MODES)
def test_boxes_contain_the_decimals_in_every_mode(mode: str) -> None:
    """Landmark, pixel, velocity, prior, position-fix and propagated boxes: value ± bound."""
    with caller_mode(mode):
        counts = exact_violations()
        after = rounding_mode()
    assert after == ROUNDING_MODES[mode]
    assert counts == dict.fromkeys(counts, 0)


@functools.lru_cache(maxsize=1)
def _frame_inputs() -> SimpleNamespace:
    """Inputs of :func:`_results`, computed once in round-to-nearest."""
    with nearest_rounding():
        d = inputs()
        seen = d.cam.in_image(d.cam.project(d.truth, d.lm))
        lm, uv = d.lm[seen][:8], d.uv[seen][:8]
        half = np.array([0.5, 0.5, 0.01, 0.003, 0.003, 0.05])
        box_lo = np.repeat((d.truth - half)[None], 3, axis=0)
        box_hi = np.repeat((d.truth + half)[None], 3, axis=0)
        box_lo[1, 0] += 0.3
        box_hi[2, 5] -= 0.04
        bad = uv.copy()
        bad[0] += 40.0
        turned_lo, turned_hi = box_lo[0].copy(), box_hi[0].copy()
        turned_lo[5] += 7.3
        turned_hi[5] += 7.3
        return SimpleNamespace(
            lm=lm, uv=uv, bad=bad, box_lo=box_lo, box_hi=box_hi, turned=(turned_lo, turned_hi)
        )


def _results() -> dict[str, np.ndarray]:
    """The arrays every guarded entry point returns on fixed inputs."""
    d = inputs()
    f = _frame_inputs()
    b = d.bounds
    lm, uv, box_lo, box_hi = f.lm, f.uv, f.box_lo, f.box_hi
    res: dict[str, np.ndarray] = {}
    data = FrameData.build(d.cam, lm, uv, b.pixel, b.landmark)
    res["P"], res["AB"], res["RAY"] = data.P, data.AB, data.RAY
    dist_cam = Camera(640, 480, 600.0, 600.0, 319.5, 239.5, [-0.21, 0.05, 1e-3, -2e-3, -0.01])
    res["undistort"] = undistort_pixel_box(dist_cam, uv[:3], b.pixel)
    lo, hi = prior_box(1.0, 0.01, -0.02, b.altitude, b.attitude)
    res["prior_lo"], res["prior_hi"] = lo, hi
    for name, ctc in (("ctc", CtcFrame(data)), ("qctc", CtcQFrame(data, 1))):
        c_lo, c_hi = box_lo.copy(), box_hi.copy()
        res[name + "_keep"] = ctc(c_lo, c_hi)
        res[name + "_lo"], res[name + "_hi"] = c_lo, c_hi
    for mode_ in ("hull", "full"):
        sp = solve_frame(d.cam, lm, uv, lo, hi, b, eps=COARSE_EPS, mode=mode_)
        res[mode_ + "_lo"], res[mode_ + "_hi"] = sp.lo, sp.hi
    relaxed = solve_frame_relaxed(data, lo, hi, 1, COARSE_EPS)
    res["relaxed_lo"], res["relaxed_hi"] = relaxed.lo, relaxed.hi
    res["isolated"] = inconsistent_detections(data, relaxed)
    robust = solve_frame_robust(d.cam, lm, f.bad, lo, hi, b, q_max=1, eps=COARSE_EPS)
    res["robust_lo"], res["robust_hi"] = robust.paving.lo, robust.paving.hi
    guarded = solve_guarded(data, lo, hi, q_max=1, eps=COARSE_EPS)
    res["guarded_lo"], res["guarded_hi"] = guarded.lo, guarded.hi
    pred = Predictor(np.column_stack([d.times, d.vel]), b.velocity, b.angular_rate)
    res["rows_lo"], res["rows_hi"] = pred.rows_lo, pred.rows_hi
    res["prop_lo"], res["prop_hi"] = pred.propagate(box_lo[0], box_hi[0], 0.0, 0.37)
    res["step_lo"], res["step_hi"] = step(
        box_lo[0], box_hi[0], pred.rows_lo[3], pred.rows_hi[3], 0.1
    )
    y_lo, y_hi = f.turned[0].copy(), f.turned[1].copy()
    recentre_angles(y_lo, y_hi)
    res["recentred"] = np.concatenate([y_lo, y_hi])
    res["intersected"] = np.concatenate(intersect_angles(y_lo, y_hi, *f.turned))
    res["proj"] = projection_boxes(d.cam, d.lm, b.landmark, b.pixel, box_lo[0], box_hi[0])[0]
    return res


@functools.lru_cache(maxsize=1)
def _nearest_results() -> dict[str, np.ndarray]:
    with nearest_rounding():
        return _results()


@functools.lru_cache(maxsize=1)
def _dataset():
    with nearest_rounding():
        return simulate("paper", seed=0, duration=1.5)


def _flight() -> list:
    epochs, _ = run_flight(_dataset(), EstimatorConfig(eps=COARSE_EPS, predict_rate=10.0))
    return [(e.t, e.kind, e.status, e.lo, e.hi) for e in epochs]


@pytest.mark.parametrize("mode", [m for m in MODES if m != "nearest"])
def test_entry_points_give_the_same_bits_in_every_mode(mode: str) -> None:
    """Frame data, contractors, solvers, predictor, estimator, association: identical results."""
    expected = _nearest_results()
    with caller_mode(mode):
        got = _results()
        after = rounding_mode()
    assert after == ROUNDING_MODES[mode]
    assert got.keys() == expected.keys()
    for key, value in expected.items():
        np.testing.assert_array_equal(got[key], value, err_msg=key)
    # the known frame really is solved (the comparison is not between empty sets)
    assert expected["hull_lo"].shape[0] > 0 and expected["robust_lo"].shape[0] > 0
    assert expected["guarded_lo"] is not None


def test_estimator_run_is_the_same_upward() -> None:
    """A short flight (image and predict epochs) gives the same domains upward."""
    with nearest_rounding():
        expected = _flight()
    with caller_mode("upward"):
        got = _flight()
        after = rounding_mode()
    assert after == ROUNDING_MODES["upward"]
    assert len(got) == len(expected) > 5
    for (t, kind, status, lo, hi), (t2, kind2, status2, lo2, hi2) in zip(
        got, expected, strict=True
    ):
        assert (t, kind, status) == (t2, kind2, status2)
        np.testing.assert_array_equal(lo, lo2)
        np.testing.assert_array_equal(hi, hi2)


@pytest.mark.parametrize("mode", MODES)
def test_guard_sets_nearest_and_restores_the_caller_mode(mode: str) -> None:
    seen = []

    @round_to_nearest
    def probe(fail: bool) -> int:
        seen.append(rounding_mode())
        if fail:
            raise RuntimeError("boom")
        return 1

    with caller_mode(mode):
        assert probe(False) == 1
        assert rounding_mode() == ROUNDING_MODES[mode]
        with pytest.raises(RuntimeError):
            probe(True)
        assert rounding_mode() == ROUNDING_MODES[mode]
        with nearest_rounding():
            seen.append(rounding_mode())
        assert rounding_mode() == ROUNDING_MODES[mode]
    assert seen == [FE_TONEAREST] * 3


#: Modules whose Python entry points call compiled kernels.
KERNEL_CALLERS = (
    "ivpose.sets.contractors",
    "ivpose.sets.relaxed",
    "ivpose.sets.paving",
    "ivpose.estimation.frame",
    "ivpose.estimation.prediction",
    "ivpose.estimation.relaxed",
    "ivpose.estimation.sensors",
    "ivpose.estimation.estimator",
    "ivpose.model.angles",
    "ivpose.vision.squares",
)


def test_compiled_kernels_are_entered_in_nearest(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every compiled kernel the entry points call runs in round-to-nearest, caller upward.

    The kernels are already compiled (a first run in round-to-nearest), then
    each one a module's Python code can call is wrapped by a spy that records
    the mode it is entered in.
    """
    _nearest_results()
    with nearest_rounding():
        _flight()
    seen: list[tuple[str, int]] = []

    def spy(name: str, kernel):
        def wrapped(*args, **kwargs):
            seen.append((name, rounding_mode()))
            return kernel(*args, **kwargs)

        return wrapped

    for module_name in KERNEL_CALLERS:
        module = importlib.import_module(module_name)
        for name, obj in list(vars(module).items()):
            if isinstance(obj, Dispatcher):
                monkeypatch.setattr(module, name, spy(f"{module_name}.{name}", obj))
    with caller_mode("upward"):
        _results()
        _flight()
    assert len({name for name, _ in seen}) > 10
    assert sorted({name for name, mode in seen if mode != FE_TONEAREST}) == []


def test_after_import_codac() -> None:
    """In a fresh process, right after ``import codac`` (which leaves upward rounding)."""
    pytest.importorskip("codac")
    script = (
        "import json, sys\n"
        "import codac\n"
        "from ivpose.interval.fpu import rounding_mode\n"
        "mode = rounding_mode()\n"
        f"sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        "import test_rounding_modes as t\n"
        "counts = t.exact_violations()\n"
        "print(json.dumps({'mode': mode, 'after': rounding_mode(), 'counts': counts}))\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=900
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["mode"] == ROUNDING_MODES["upward"]  # codac still does this
    assert report["after"] == report["mode"]  # ivpose gave the caller's mode back
    assert report["counts"] == dict.fromkeys(report["counts"], 0), report["counts"]
