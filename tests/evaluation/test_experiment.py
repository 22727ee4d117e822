"""The paper experiment: files, figures, tables and their agreement with the scorer."""

from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from typer.testing import CliRunner

from ivpose.cli import app
from ivpose.evaluation import report
from ivpose.evaluation.experiment import (
    FIGURES,
    METHODS,
    PAPER_TABLE1,
    PAPER_TABLE2,
    RunOutput,
    altitude_label,
    blind,
    dataset_name,
    mean_std,
    run_baselines,
    run_ivpose,
    run_name,
    run_paper_experiment,
    write_and_score,
)
from ivpose.evaluation.score import score
from ivpose.io.dataset import load_dataset, write_dataset
from ivpose.io.results import read_results
from ivpose.model.epoch import Epoch
from ivpose.sim.simulate import ALTITUDE_BOUNDS, simulate

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
DURATION = 6.0


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> tuple[Path, dict, str]:
    """``ivpose experiment paper`` on a 6 s flight, one seed, two processes."""
    out = tmp_path_factory.mktemp("experiment") / "demo"
    result = CliRunner().invoke(
        app,
        ["experiment", "paper", "--out", str(out), "--duration", str(DURATION), "--jobs", "2"],
    )
    assert result.exit_code == 0, result.output + repr(result.exception)
    data = json.loads((out / "experiment.json").read_text())
    return out, data, result.output


def _table1(data: dict) -> dict:
    return data["table1"][str(data["seed"])]


def _table2(data: dict) -> dict:
    return data["table2"][str(data["seed"])]


# ----------------------------------------------------------------------------
# Small pieces (fast)
# ----------------------------------------------------------------------------


def test_names():
    assert [altitude_label(b) for b in ALTITUDE_BOUNDS] == ["1mm", "1cm", "5cm", "10cm"]
    assert run_name("ivpose", 0.001) == "ivpose"
    assert run_name("ivpose", 0.05) == "ivpose-alt5cm"
    assert dataset_name(0.001) == "dataset" and dataset_name(0.1) == "dataset-alt10cm"


def test_mean_std_over_seeds():
    rows = [{"a": {"x": 1.0}, "b": None}, {"a": {"x": 3.0}, "b": 2.0}]
    st = mean_std(rows)
    assert st["a"]["x"] == {"mean": 2.0, "std": pytest.approx(math.sqrt(2.0)), "n": 2}
    assert st["b"] == {"mean": 2.0, "std": None, "n": 1}


def test_fmt():
    assert report.fmt(None) == "-"
    assert report.fmt(1.234) == "1.23"
    assert report.fmt(0.026, 1, pct=True) == "2.6 %"
    assert report.fmt({"mean": 1.0, "std": 0.5, "n": 2}) == "1.00 ± 0.50"


def test_estimators_get_no_ground_truth():
    ds = simulate("paper", seed=3, duration=1.0)
    b = blind(ds)
    assert b.groundtruth is None and b.extras == {} and b.truth_at(0.0) is None
    assert ds.groundtruth is not None and ds.extras["injected_faults"] is not None
    from ivpose.estimation.estimator import EstimatorConfig

    with pytest.raises(ValueError, match="blind"):
        run_ivpose(ds, EstimatorConfig())
    with pytest.raises(ValueError, match="blind"):
        run_baselines(ds)


def test_run_folder_has_both_evo_sides_named_after_the_method(tmp_path):
    """``results/<name>/<name>.tum`` (evo's label) beside ``estimate.tum`` and
    ``groundtruth.tum``."""
    write_dataset(simulate("paper", seed=3, duration=1.0), tmp_path / "dataset")
    ds = load_dataset(tmp_path / "dataset")
    epochs = []
    for t, f in zip(ds.frame_t.tolist(), ds.frame_ids.tolist(), strict=True):
        truth = ds.truth_at(t)
        epochs.append(Epoch(t, f, "image", "ok", 4, 1, truth - 0.1, truth + 0.1, truth))
    run = RunOutput("ekf", 3, 0.001, epochs, wall_time=1.0)
    sc = write_and_score(tmp_path, run, ds, tmp_path / "dataset", {}, "results/ekf")
    folder = tmp_path / "results" / "ekf"
    estimate = (folder / "estimate.tum").read_text()
    assert len(estimate.splitlines()) == ds.n_frames == sc.n_image
    assert (folder / "ekf.tum").read_text() == estimate
    assert len((folder / "groundtruth.tum").read_text().splitlines()) == len(ds.groundtruth)


# ----------------------------------------------------------------------------
# The command on a short flight
# ----------------------------------------------------------------------------


@pytest.mark.slow
def test_command_writes_every_file(demo):
    out, data, output = demo
    assert (out / "report.md").stat().st_size > 0
    for name in [*METHODS, *(run_name("ivpose", b) for b in ALTITUDE_BOUNDS)]:
        for f in ("epochs.csv", "estimate.tum", "summary.json", "groundtruth.tum"):
            assert (out / "results" / name / f).is_file(), (name, f)
        folder = out / "results" / name  # evo labels a trajectory by its file name
        assert (folder / f"{name}.tum").read_text() == (folder / "estimate.tum").read_text()
        assert data["results"][name] == f"results/{name}"
    for b in ALTITUDE_BOUNDS:
        ds = load_dataset(out / dataset_name(b))
        assert ds.bounds.altitude == b and ds.groundtruth is not None
        assert 0 < ds.frame_t[-1] < DURATION
    # it says what it did
    assert "report.md" in output and "Table I" in output and "Table II" in output
    assert "paper" in output


@pytest.mark.slow
@pytest.mark.parametrize("key", sorted(FIGURES))
def test_figures_are_valid_pngs(demo, key):
    out, data, _ = demo
    path = out / data["figures"][key]
    raw = path.read_bytes()
    assert len(raw) > 1000 and raw[:8] == PNG_SIGNATURE
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
    assert float(np.std(img[..., :3])) > 0.01  # not a blank canvas
    assert f"]({data['figures'][key]})" in (out / "report.md").read_text()


@pytest.mark.slow
def test_tables_hold_finite_numbers(demo):
    _, data, _ = demo
    t1 = _table1(data)
    assert set(t1) == set(METHODS)
    for method, row in t1.items():
        for key in ("yaw_deg", "err2d_cm"):
            for stat in ("mean", "median", "p95", "max"):
                assert math.isfinite(row[key][stat]), (method, key, stat)
        assert 0.0 <= row["fault_rate"] <= 1.0
        assert row["wall_time_s"] > 0 and row["real_time_factor"] > 0
    assert 0.0 < t1["ivpose"]["containment_rate"] <= 1.0
    t2 = _table2(data)
    assert set(t2) == {altitude_label(b) for b in ALTITUDE_BOUNDS}
    for row in t2.values():
        for key in PAPER_TABLE2[0.001]:
            assert math.isfinite(row[key]) and row[key] >= 0.0
    assert data["timing"]["total_wall_s"] > 0


@pytest.mark.slow
def test_table1_equals_the_scorer_on_the_written_folders(demo):
    out, data, _ = demo
    ds = load_dataset(out / "dataset")
    t1 = _table1(data)
    text = (out / "report.md").read_text()
    for method in METHODS:
        sc = score(ds, read_results(out / "results" / method))
        row = t1[method]
        assert row["yaw_deg"] == sc.yaw_deg and row["err2d_cm"] == sc.err2d_cm
        assert row["fault_rate"] == sc.fault_rate
        assert row["containment_rate"] == sc.containment_rate
        summary = json.loads((out / "results" / method / "summary.json").read_text())
        assert summary["err2d_cm"] == pytest.approx(sc.err2d_cm, rel=0, abs=0)
        # the report prints exactly these numbers, next to the paper's
        label = report.LABELS[method]
        for key, what in (("yaw_deg", "yaw (deg)"), ("err2d_cm", "2D horizontal (cm)")):
            cells = " | ".join(report.fmt(getattr(sc, key)[s]) for s in report.STATS)
            assert f"| {label}: {what} | {cells} |" in text
            if method in PAPER_TABLE1:
                ref = " | ".join(report.fmt(PAPER_TABLE1[method][key][s]) for s in report.STATS)
                assert f"| {report.PAPER_LABELS[method]}: {what} | {ref} |" in text
    assert "| paper: ours: yaw (deg) | 0.45 | 0.34 | 1.26 | 2.21 |" in text
    assert "| paper: EKF: 2D horizontal (cm) | 5.10 | 4.33 | 11.84 | 28.33 |" in text


@pytest.mark.slow
def test_table2_equals_the_scorer(demo):
    out, data, _ = demo
    t2 = _table2(data)
    text = (out / "report.md").read_text()
    for b in ALTITUDE_BOUNDS:
        ds = load_dataset(out / dataset_name(b))
        sc = score(ds, read_results(out / "results" / run_name("ivpose", b)))
        row = t2[altitude_label(b)]
        assert row["err2d_mean_cm"] == sc.err2d_cm["mean"]
        assert row["yaw_mean_deg"] == sc.yaw_deg["mean"]
        assert row["x_width_cm"] == pytest.approx(100.0 * sc.mean_width["x"], rel=1e-15)
        assert row["y_width_cm"] == pytest.approx(100.0 * sc.mean_width["y"], rel=1e-15)
        assert row["yaw_width_deg"] == pytest.approx(math.degrees(sc.mean_width["yaw"]), rel=1e-15)
    cells = " | ".join(report.fmt(t2[altitude_label(b)]["x_width_cm"], 1) for b in ALTITUDE_BOUNDS)
    assert f"| x domain width (cm) | {cells} |" in text
    assert "|   paper | 54.2 | 55.9 | 59.8 | 61.8 |" in text


@pytest.mark.slow
def test_fault_detection_matches_the_result_folder(demo):
    out, data, _ = demo
    ds = load_dataset(out / "dataset")
    epochs = read_results(out / "results" / "ivpose")
    flagged = {e.frame for e in epochs if e.kind == "image" and e.status == "fault"}
    injected = {f["frame"] for f in ds.extras["injected_faults"]}
    f = data["fault_detection"]
    assert f["n_flagged"] == len(flagged) == _table1(data)["ivpose"]["n_faults"]
    assert f["n_detected"] + f["n_false_alarms"] == f["n_flagged"]
    assert f["n_detected"] + f["n_missed"] == f["n_faulty_frames"] == len(injected)


@pytest.mark.slow
def test_seed_sweep(tmp_path):
    out = tmp_path / "sweep"
    bounds = (0.001, 0.1)
    data = run_paper_experiment(out, seed=5, seeds=2, duration=2.0, jobs=2,
                                altitude_bounds=bounds, error_models=())  # fmt: skip
    assert data["seeds"] == [5, 6]
    assert (out / "results" / "ivpose" / "epochs.csv").is_file()
    assert (out / "seeds" / "seed6" / "results" / "ivpose-alt10cm" / "epochs.csv").is_file()
    ds6 = load_dataset(out / "seeds" / "seed6" / "dataset")
    sc6 = score(ds6, read_results(out / "seeds" / "seed6" / "results" / "ekf"))
    assert data["table1"]["6"]["ekf"]["err2d_cm"] == sc6.err2d_cm
    vals = [data["table1"][s]["ivpose"]["err2d_cm"]["mean"] for s in ("5", "6")]
    sweep = data["sweep"]["table1"]["ivpose"]["err2d_cm"]["mean"]
    assert sweep["mean"] == pytest.approx(np.mean(vals))
    assert sweep["std"] == pytest.approx(np.std(vals, ddof=1))
    assert sweep["n"] == 2
    text = (out / "report.md").read_text()
    assert "Seed sweep (2 seeds: 5..6)" in text and " ± " in text


@pytest.mark.slow
def test_table1_on_each_error_model(demo):
    """The experiment also scores every method on the clean and the correlated-error flights,
    from result folders read back, and the report shows them beside the main flight."""
    out, data, _ = demo
    ems = data["error_models"]
    assert set(ems) == {"paper-clean", "paper-correlated"}
    for em, tab in ems.items():
        assert {"ivpose", "hybrid", "ekf", "pnp-ransac"} <= set(tab)
        ds = load_dataset(out / "error-models" / em / "dataset")
        assert ds.extras["simulation"]["scenario"] == em
        for m in ("hybrid", "ekf"):
            sc = score(ds, read_results(out / "error-models" / em / "results" / m))
            assert tab[m]["err2d_cm"] == sc.err2d_cm
        assert tab["hybrid"]["containment_rate"] == tab["ivpose"]["containment_rate"] == 1.0
    text = (out / "report.md").read_text()
    assert "Table I on each tracker error model" in text
    assert text.count("| paper-correlated |") == len(ems["paper-correlated"])


def test_in_bound_containment_taints_until_the_next_fault():
    """An epoch after an out-of-bound frame is out of bounds until a fault restarts."""
    from ivpose.evaluation.experiment import in_bound_containment
    from ivpose.model.epoch import Epoch

    ds = simulate("paper-clean", seed=0, duration=1.0)
    n = 6
    ds.extras = {"injected_faults": [{"frame": 1, "landmark_id": 1, "kind": "outlier"}]}
    epochs = []
    for i in range(n):
        t = float(ds.frame_t[i])
        truth = ds.truth_at(t)
        # frames 2 and 4 miss the truth; frame 3 is a fault (restart)
        off = 1.0 if i in (2, 4) else 0.0
        lo, hi = truth - 0.1 + off, truth + 0.1 + off
        status = "fault" if i == 3 else "ok"
        epochs.append(
            Epoch(t, i, "image", status, 4, 1, *(None, None) if i == 3 else (lo, hi), None)
        )
    r = in_bound_containment(ds, epochs)
    # in bounds: 0, 4, 5 (4 misses); out of bounds: 1 (the outlier frame) and 2 (after it)
    assert (r["n_in_bounds"], r["n_out_of_bounds"]) == (3, 2)
    assert r["containment_rate_in_bounds"] == pytest.approx(2 / 3)
    assert r["containment_rate_out_of_bounds"] == pytest.approx(1 / 2)


@pytest.mark.slow
def test_integrity_columns_in_table1_and_report(demo):
    """Table I states the EKF's integrity, ivpose's in-bound containment, protection levels,
    and the hybrid shares ivpose's domains; the report shows them and Fig. 7's frame status."""
    out, data, _ = demo
    t1 = _table1(data)
    cov = t1["ekf"]["covariance"]
    assert cov is not None and 0.0 <= cov["box3sigma_rate"] <= 1.0 and cov["nees_mean"] > 0
    assert t1["hybrid"]["containment_rate"] == t1["ivpose"]["containment_rate"]
    for m in ("ivpose", "hybrid"):
        assert t1[m]["containment_rate_in_bounds"] == 1.0  # the guarantee, on this flight
        assert t1[m]["protection"]["n_exceeded"] <= t1[m]["n_image"]
        assert t1[m]["protection"]["hpl_m"] > t1[m]["protection"]["mean_true_error"]["horizontal_m"]
    text = (out / "report.md").read_text()
    assert "Table I (integrity)" in text and "±3σ box of its covariance" in text
    info = data["subpaving_t0"]
    caption = "this frame has an injected out-of-bound detection"
    assert (caption in text) == bool(info["injected_faults"])
    clean = "every detection of this frame within its bound"
    assert (clean in text) != bool(info["injected_faults"])
    ds = load_dataset(out / "dataset")
    frame0 = [f for f in ds.extras["injected_faults"] if f["frame"] == int(ds.frame_ids[0])]
    assert len(frame0) == len(info["injected_faults"])
