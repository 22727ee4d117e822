"""Scorer: angle containment modulo 2 pi, fault rate, statistics on a tiny case, CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rich.console import Console
from typer.testing import CliRunner

from ivpose.cli import app
from ivpose.evaluation.score import SD_COLUMNS, score, sigma_containment, stats, summarize
from ivpose.io.dataset import write_dataset
from ivpose.io.results import write_results
from ivpose.model.angles import angle_contained, wrap_angle
from ivpose.model.bounds import Bounds
from ivpose.model.camera import Camera
from ivpose.model.epoch import Epoch
from ivpose.model.flight import Dataset

PI = np.pi


@pytest.mark.parametrize(
    "lo, hi, a, expected",
    [
        (3.0, 3.5, -3.0, True),  # -3.0 + 2 pi = 3.283 crosses +pi
        (-3.5, -3.0, 3.0, True),  # 3.0 - 2 pi = -3.283 crosses -pi
        (3.0, 3.5, 3.0, True),  # on the bound
        (3.0, 3.5, 2.99, False),
        (0.0, 1.0, 2.0, False),
        (0.0, 1.0, 1.0 + 2 * PI, True),
        (0.0, 1.0, 0.5 - 4 * PI, True),
        (-10.0, -10.0 + 2 * PI, 1.234, True),  # a full turn contains everything
        (-np.inf, 0.0, 1.0, True),
        (1.0, np.inf, 0.0, True),
        (1.0, 0.5, 0.7, False),  # empty interval
        (0.0, 1.0, np.nan, False),
    ],
)
def test_angle_contained(lo: float, hi: float, a: float, expected: bool) -> None:
    assert bool(angle_contained(lo, hi, a)) is expected


def test_angle_contained_vectorized() -> None:
    lo = np.array([3.0, 0.0, -0.1])
    hi = np.array([3.5, 1.0, 0.1])
    a = np.array([-3.0, 2.0, 2 * PI])
    assert angle_contained(lo, hi, a).tolist() == [True, False, True]


def test_wrap_angle() -> None:
    d = np.array([PI, -PI, 1.5 * PI, -1.5 * PI, 0.1, 2 * PI + 0.2])
    assert np.allclose(wrap_angle(d), [-PI, -PI, -0.5 * PI, 0.5 * PI, 0.1, 0.2])
    assert np.all((wrap_angle(d) >= -PI) & (wrap_angle(d) < PI))


def test_stats() -> None:
    s = stats([0.0, 5.0, 12.0])
    assert s == {
        "mean": pytest.approx(17 / 3),
        "median": 5.0,
        "p95": pytest.approx(11.3),
        "max": 12.0,
    }
    assert all(np.isnan(v) for v in stats([]).values())


# ---------------------------------------------------------------------------
# a tiny hand-checkable run: 4 frames at t = 0, 1, 2, 3
# ---------------------------------------------------------------------------

DEG = PI / 180.0
# t, x, y, z, roll, pitch, yaw; yaw crosses +-pi between t=2 and t=3
GT = np.array([
    [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
    [1.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0],
    [2.0, 2.0, 0.0, 1.0, 0.0, 0.0, 178 * DEG],
    [3.0, 3.0, 0.0, 1.0, 0.0, 0.0, -178 * DEG],
])  # fmt: skip


def tiny(groundtruth: np.ndarray | None = GT) -> Dataset:
    n = 4
    return Dataset(
        name="tiny",
        camera=Camera(640, 480, 600.0, 600.0, 319.5, 239.5),
        landmark_ids=np.array([1]),
        landmarks=np.array([[5.0, 0.0, 1.0]]),
        bounds=Bounds(4.5, 0.001, 0.001, 0.002, 0.1, 0.005),
        frame_t=np.arange(n, dtype=float),
        frame_ids=np.arange(n),
        detections=[(np.array([1]), np.array([[320.0, 240.0]])) for _ in range(n)],
        attitude=np.column_stack([np.arange(n, dtype=float), np.zeros((n, 2))]),
        altitude=np.column_stack([np.arange(n, dtype=float), np.ones(n)]),
        velocity=np.column_stack([np.arange(n, dtype=float), np.ones(n), np.zeros((n, 5))]),
        groundtruth=groundtruth,
        frame_t_text=["0", "1", "2", "3"],
    )


def box(centre, half) -> tuple[np.ndarray, np.ndarray]:
    c, h = np.asarray(centre, float), np.asarray(half, float)
    return c - h, c + h


HALF = [0.1, 0.2, 0.01, 0.01, 0.01, 0.05]


def tiny_epochs() -> list[Epoch]:
    # frame 0: hull contains truth; estimate off by (3, 4) cm and +1 deg yaw
    lo0, hi0 = box([0, 0, 1, 0, 0, 0], HALF)
    e0 = Epoch(0.0, 0, "image", "ok", 1, 3, lo0, hi0, np.array([0.03, 0.04, 1, 0, 0, 1 * DEG]))
    # frame 1: hull misses the truth in x; estimate exact but yaw -2 deg
    lo1, hi1 = box([1.5, 0, 1, 0, 0, 0], HALF)
    e1 = Epoch(1.0, 1, "image", "ok", 1, 3, lo1, hi1, np.array([1.0, 0, 1, 0, 0, -2 * DEG]))
    # frame 2: fault
    e2 = Epoch(2.0, 2, "image", "fault", 1, 0, None, None, None)
    # frame 3: point estimator (no hull), 12 cm off in y, yaw 179 deg vs truth -178 deg: 3 deg
    e3 = Epoch(3.0, 3, "image", "ok", 1, 0, None, None, np.array([3.0, 0.12, 1, 0, 0, 179 * DEG]))
    # predict at 2.5: truth yaw is +-180 deg there, hull yaw [3.0, 3.5] contains it
    lo_p = np.array([2.4, -0.1, 0.9, -0.1, -0.1, 3.0])
    hi_p = np.array([2.6, 0.1, 1.1, 0.1, 0.1, 3.5])
    p0 = Epoch(2.5, None, "predict", "ok", 0, 1, lo_p, hi_p, (lo_p + hi_p) / 2)
    # predict at 0.5 with the yaw interval past -pi: [-3.5, -3.0] does not contain 0
    lo_q, hi_q = box([0.5, 0, 1, 0, 0, -3.25], HALF[:5] + [0.25])
    p1 = Epoch(0.5, None, "predict", "ok", 0, 1, lo_q, hi_q, None)
    p2 = Epoch(1.5, None, "predict", "fault", 0, 0, None, None, None)
    return [e0, p1, e1, p2, p0, e2, e3]


def test_tiny_counts_and_fault_rate() -> None:
    s = score(tiny(), tiny_epochs())
    assert (s.n_epochs, s.n_image, s.n_predict) == (7, 4, 3)
    assert (s.n_faults, s.n_predict_faults) == (1, 1)
    assert s.fault_rate == 0.25


def test_tiny_containment() -> None:
    s = score(tiny(), tiny_epochs())
    assert s.containment_rate_image == 0.5  # frame 0 in, frame 1 out, frame 3 has no hull
    assert s.containment_rate_predict == 0.5  # t=2.5 in (yaw across pi), t=0.5 out
    assert s.containment_rate == 0.5
    assert s.n_not_contained == 2 and s.not_contained_t == [0.5, 1.0]
    assert (s.n_checked, s.n_checked_image) == (4, 2)  # the denominators of those rates


def test_sigma_containment() -> None:
    """The k-sigma box of a point estimate, per axis, angles wrapped."""

    def sd(values) -> dict:
        return dict(zip(SD_COLUMNS, values, strict=True))

    unit = [0.01] * 6
    epochs = [
        # 2.9 sigma off in x: inside at k = 3
        Epoch(0.0, 0, "image", "ok", 1, 0, estimate=np.array([0.029, 0, 1, 0, 0, 0]),
              extra=sd(unit)),
        # 0.02 off in x, sd 0.005: 4 sigma, outside
        Epoch(1.0, 1, "image", "ok", 1, 0, estimate=np.array([1.02, 0, 1, 0, 0, 0]),
              extra=sd([0.005] + unit[1:])),
        # yaw 179 deg vs truth 178 deg: 1 deg off; sd 0.01 rad: 1.7 sigma, inside
        Epoch(2.0, 2, "image", "ok", 1, 0, estimate=np.array([2.0, 0, 1, 0, 0, 179 * DEG]),
              extra=sd(unit)),
        # yaw 178 deg vs truth -178 deg: 4 deg across +-pi (not 356): 7 sigma, outside
        Epoch(3.0, 3, "image", "ok", 1, 0, estimate=np.array([3.0, 0, 1, 0, 0, 178 * DEG]),
              extra=sd(unit)),
        Epoch(3.0, None, "predict", "ok", 0, 0, estimate=np.zeros(6), extra=sd(unit)),
    ]  # fmt: skip
    assert sigma_containment(tiny(), epochs, k=3.0) == (2, 4)
    assert sigma_containment(tiny(), epochs, k=8.0) == (4, 4)
    no_sd = [Epoch(0.0, 0, "image", "ok", 1, 0, estimate=np.array([0, 0, 1, 0, 0, 0.0]))]
    assert sigma_containment(tiny(), no_sd) == (0, 0)  # no standard deviations, not checked
    assert sigma_containment(tiny(groundtruth=None), epochs) == (0, 0)


def test_tiny_widths() -> None:
    s = score(tiny(), tiny_epochs())
    expected = 2 * np.array(HALF)  # frames 0 and 1 only (ok image epochs with a hull)
    assert [s.mean_width[a] for a in ("x", "y", "z", "roll", "pitch", "yaw")] == pytest.approx(
        expected
    )
    assert all(v == 0 for v in s.n_unbounded.values())


def test_tiny_error_stats() -> None:
    s = score(tiny(), tiny_epochs())
    assert s.n_scored == 3
    assert s.err2d_cm["mean"] == pytest.approx((5 + 0 + 12) / 3)
    assert s.err2d_cm["median"] == pytest.approx(5.0)
    assert s.err2d_cm["p95"] == pytest.approx(5 + 0.9 * 7)
    assert s.err2d_cm["max"] == pytest.approx(12.0)
    assert s.yaw_deg["mean"] == pytest.approx(2.0)  # 1, 2 and 3 deg (wrapped)
    assert s.yaw_deg["max"] == pytest.approx(3.0)


def test_unbounded_widths_counted_apart() -> None:
    epochs = tiny_epochs()
    epochs[0].lo = epochs[0].lo.copy()
    epochs[0].lo[0] = -np.inf
    s = score(tiny(), epochs)
    assert s.n_unbounded["x"] == 1 and s.mean_width["x"] == pytest.approx(0.2)
    assert s.containment_rate_image == 0.5


def test_without_truth() -> None:
    s = score(tiny(groundtruth=None), tiny_epochs())
    assert not s.has_truth and s.containment_rate is None
    d = s.to_dict()
    assert "err2d_cm" not in d and d["fault_rate"] == 0.25


def test_to_dict_is_json_clean() -> None:
    import json

    epochs = [e for e in tiny_epochs() if e.kind == "image"]
    for e in epochs:
        e.estimate = None
    d = score(tiny(), epochs).to_dict()
    assert d["err2d_cm"]["mean"] is None  # NaN -> null
    json.dumps(d, allow_nan=False)


def test_print_table() -> None:
    console = Console(record=True, width=100)
    score(tiny(), tiny_epochs()).print(console)
    text = console.export_text()
    assert "25.00 %" in text and "containment (predict)" in text and "20.00 cm" in text


def test_cli_score(tmp_path: Path) -> None:
    ds = tiny()
    write_dataset(ds, tmp_path / "ds")
    write_results(tmp_path / "res", ds, tiny_epochs(), summarize(ds, tiny_epochs(), {}))
    res = CliRunner().invoke(app, ["score", str(tmp_path / "ds"), str(tmp_path / "res")])
    assert res.exit_code == 0, res.output
    assert "image faults" in res.output and "1 (25.00 %)" in res.output


def test_cli_score_bad_input(tmp_path: Path) -> None:
    ds = tiny()
    write_dataset(ds, tmp_path / "ds")
    (tmp_path / "ds" / "frames.csv").write_text("t,frame\n0,0\n1,0\n")
    res = CliRunner().invoke(app, ["score", str(tmp_path / "ds"), str(tmp_path / "nowhere")])
    assert res.exit_code == 2
    assert "frames.csv line 3: duplicate frame 0" in res.output


# ---------------------------------------------------------------------------
# stated covariance (EKF) and protection levels
# ---------------------------------------------------------------------------


def test_chi2_constants_match_scipy() -> None:
    from scipy.stats import chi2

    from ivpose.evaluation.score import CHI2_6DOF_99, CHI2_6DOF_INTERVAL_99

    assert CHI2_6DOF_99 == pytest.approx(chi2.ppf(0.99, 6), rel=1e-12)
    assert CHI2_6DOF_INTERVAL_99 == pytest.approx(chi2.ppf([0.005, 0.995], 6), rel=1e-12)


def _cov_epoch(t: float, frame: int, offset_sd: list[float], sd: float = 0.01) -> Epoch:
    """A point-estimator epoch at the truth of ``tiny()`` offset by ``offset_sd`` sigmas."""
    from ivpose.model.covariance import covariance_columns

    truth = GT[int(t), 1:]
    est = truth + np.asarray(offset_sd, float) * sd
    extra = covariance_columns(np.eye(6) * sd**2)
    return Epoch(t, frame, "image", "ok", 1, 0, None, None, est, extra)


def test_covariance_integrity_counts_box_ellipsoid_and_nees() -> None:
    off = [
        [2, 0, 0, 0, 0, 0],  # inside the 3σ box, NEES 4
        [3.5, 0, 0, 0, 0, 0],  # outside the box, NEES 12.25 < 16.81: inside the ellipsoid
        [2.5, 2.5, 2.5, 0, 0, 0],  # inside the box, NEES 18.75: outside the ellipsoid
        [0, 0, 0, 0, 0, 0.5],  # yaw at frame 3 (truth -178 deg): NEES 0.25, below the interval
    ]
    epochs = [_cov_epoch(float(i), i, o) for i, o in enumerate(off)]
    s = score(tiny(), epochs)
    c = s.covariance
    assert c is not None and c["n_epochs"] == 4
    assert c["box3sigma_rate"] == 0.75
    assert c["chi2_99_rate"] == 0.75
    assert c["nees_mean"] == pytest.approx((4 + 12.25 + 18.75 + 0.25) / 4)
    assert c["nees_in_interval_rate"] == 0.5  # 4 and 12.25
    assert score(tiny(), tiny_epochs()).covariance is None  # no cov columns: nothing claimed


def test_covariance_integrity_wraps_angles() -> None:
    # yaw estimate 2 pi away from truth plus 1 sigma: an error of 1 sigma, not 2 pi
    e = _cov_epoch(3.0, 3, [0, 0, 0, 0, 0, 1])
    e.estimate[5] += 2 * PI
    assert score(tiny(), [e]).covariance["box3sigma_rate"] == 1.0


def test_protection_summary_in_score_and_print() -> None:
    from ivpose.estimation.protection import add_protection_levels

    epochs = add_protection_levels(tiny_epochs())
    s = score(tiny(), epochs)
    p = s.protection
    # ok image epochs with a hull and an estimate: frames 0 and 1
    assert p["n_epochs"] == 2
    # frame 0: estimate (0.03, 0.04) in [-0.1, 0.1] x [-0.2, 0.2] -> farthest corner (-0.1, -0.2)
    hpl0 = np.hypot(0.13, 0.24)
    hpl1 = np.hypot(0.6, 0.2)  # frame 1: estimate x = 1.0 in [1.4, 1.6] (outside the hull)
    assert p["hpl_m"] == pytest.approx((hpl0 + hpl1) / 2)
    # frame 1 misses the truth in x but its estimate is exact: no level exceeded
    assert p["n_exceeded"] == 0
    text_console = Console(record=True, width=120)
    s.print(text_console)
    assert "mean protection level" in text_console.export_text()
    assert "protection" in s.to_dict()


def test_vectorized_score_matches_per_epoch_scoring() -> None:
    """The vectorized scorer gives what scoring epoch by epoch (``truth_at``) gives."""
    from ivpose.estimation.estimator import EstimatorConfig, run_flight
    from ivpose.evaluation.score import contains
    from ivpose.sim.simulate import simulate

    ds = simulate("paper", seed=3, duration=4.0)
    epochs, _ = run_flight(ds, EstimatorConfig())
    # shift some hulls off the truth so that misses are scored too
    for e in epochs[::7]:
        if e.status == "ok" and e.lo is not None:
            e.lo, e.hi = e.lo + 0.5, e.hi + 0.5
    sc = score(ds, epochs)
    hit = {"image": [0, 0], "predict": [0, 0]}
    missed, err2d = [], []
    for e in epochs:
        truth = ds.truth_at(e.t) if e.status == "ok" else None
        if truth is None:
            continue
        assert np.array_equal(truth, ds.truth_at_many(np.array([e.t]))[0])
        if e.lo is not None:
            inside = contains(e.lo, e.hi, truth)
            hit[e.kind][0] += inside
            hit[e.kind][1] += 1
            if not inside:
                missed.append(e.t)
        if e.kind == "image" and e.estimate is not None:
            err2d.append(100.0 * np.hypot(*(e.estimate[:2] - truth[:2])))
    assert sc.containment_rate_image == hit["image"][0] / hit["image"][1]
    assert sc.containment_rate_predict == hit["predict"][0] / hit["predict"][1]
    assert sc.not_contained_t == missed and len(missed) > 0
    assert sc.n_scored == len(err2d)
    assert sc.err2d_cm == stats(err2d)
    assert ds.truth_at_many(np.array([-1.0, 1e9])).shape == (2, 6)
    assert np.isnan(ds.truth_at_many(np.array([-1.0, 1e9]))).all()
