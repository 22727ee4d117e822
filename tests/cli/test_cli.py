"""The command line: output checks before any work, run limits, warnings, options."""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

import ivpose
from ivpose import uncached_kernels
from ivpose.cli import app
from ivpose.estimation.estimator import (
    MAX_INTEGRATION_STEPS,
    MAX_PREDICT_EPOCHS,
    EstimatorConfig,
    check_run_size,
    needs_compiling,
    run_flight,
)
from ivpose.io.dataset import load_dataset, write_dataset
from ivpose.io.output import (
    DATASET_FOLDER,
    RESULT_FOLDER,
    OutputError,
    check_output_file,
    check_output_folder,
)
from ivpose.sim.simulate import simulate


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """1 s of the clean paper flight (8 frames) as a dataset folder."""
    path = tmp_path_factory.mktemp("cli") / "flight"
    write_dataset(simulate("paper-clean", duration=1.0), path)
    return path


@pytest.fixture
def flight(tmp_path: Path, template: Path) -> Path:
    return Path(shutil.copytree(template, tmp_path / "flight"))


def invoke(*args: str):
    """Run ``ivpose ARGS`` on a wide terminal (rich does not wrap the messages)."""
    return CliRunner().invoke(app, [str(a) for a in args], env={"COLUMNS": "1000"})


def text(res) -> str:
    """The output on one line."""
    return res.output.replace("\n", " ")


def snapshot(folder: Path) -> dict[str, tuple[bytes, int]]:
    """Content and mtime of every file below ``folder``."""
    return {
        str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mtime_ns)
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture
def no_work(monkeypatch: pytest.MonkeyPatch) -> None:
    """Any estimator work fails the test: refusals must come before it."""

    def forbidden(*args, **kwargs):
        raise AssertionError("work started before the refusal")

    monkeypatch.setattr("ivpose.estimation.estimator.run_flight", forbidden)
    monkeypatch.setattr("ivpose.evaluation.experiment.warm_up", forbidden)
    monkeypatch.setattr("ivpose.evaluation.experiment.run_paper_experiment", forbidden)
    monkeypatch.setattr("ivpose.evaluation.robustness.run_robustness_experiment", forbidden)
    monkeypatch.setattr("ivpose.sim.simulate.simulate", forbidden)


# ---------------------------------------------------------------------------
# --out / --fig: refused before any work, nothing written
# ---------------------------------------------------------------------------


def test_run_out_non_empty_folder_refused(flight: Path, tmp_path: Path, no_work) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    before = snapshot(out)
    res = invoke("run", flight, "--out", out)
    assert res.exit_code == 2, res.output
    assert "not empty and is not an ivpose result folder" in text(res)
    assert snapshot(out) == before


def test_run_out_dataset_folder_refused(flight: Path, no_work) -> None:
    before = snapshot(flight)
    res = invoke("run", flight, "--out", flight)
    assert res.exit_code == 2, res.output
    assert f"--out {flight}: is the dataset folder being read" in text(res)
    assert snapshot(flight) == before


def test_run_out_plain_file_refused(flight: Path, tmp_path: Path, no_work) -> None:
    out = tmp_path / "result.txt"
    out.write_text("not a folder")
    before = out.stat().st_mtime_ns
    res = invoke("run", flight, "--out", out)
    assert res.exit_code == 2, res.output
    assert "is a file, not a folder" in text(res)
    assert out.read_text() == "not a folder" and out.stat().st_mtime_ns == before


def test_experiment_out_plain_file_refused(tmp_path: Path, no_work) -> None:
    out = tmp_path / "report"
    out.write_text("x")
    for kind in ("paper", "robustness"):
        res = invoke("experiment", kind, "--out", out)
        assert res.exit_code == 2, (kind, res.output, res.exception)
        assert "is a file, not a folder" in text(res)
    assert out.read_text() == "x"


def test_experiment_out_foreign_folder_refused(flight: Path, no_work) -> None:
    before = snapshot(flight)
    res = invoke("experiment", "robustness", "--out", flight)
    assert res.exit_code == 2 and "not an ivpose robustness experiment folder" in text(res)
    res = invoke("experiment", "paper", "--out", flight)
    assert res.exit_code == 2 and "not an ivpose paper experiment folder" in text(res)
    assert snapshot(flight) == before


def test_simulate_out_existing_dataset_needs_force(flight: Path, tmp_path: Path) -> None:
    before = snapshot(flight)
    res = invoke("simulate", "paper-clean", "--out", flight, "--duration", "0.3")
    assert res.exit_code == 2 and "existing dataset folder" in text(res) and "--force" in text(res)
    assert snapshot(flight) == before
    other = tmp_path / "other"
    other.mkdir()
    (other / "a.txt").write_text("a")
    res = invoke("simulate", "paper-clean", "--out", other, "--duration", "0.3", "--force")
    assert res.exit_code == 2 and "not an ivpose dataset folder" in text(res)
    res = invoke("simulate", "paper-clean", "--out", flight, "--duration", "0.3", "--force")
    assert res.exit_code == 0, res.output
    assert load_dataset(flight).n_frames == 3


def test_track_fig_on_a_folder_refused(flight: Path, tmp_path: Path, no_work) -> None:
    before = snapshot(flight)
    res = invoke("track", tmp_path / "images", "--dataset", flight, "--fig", tmp_path)
    assert res.exit_code == 2 and f"--fig {tmp_path}: is a folder" in text(res)
    res = invoke("track", tmp_path / "images", "--dataset", flight, "--fig", flight / "frames.csv")
    assert res.exit_code == 2 and "--fig" in text(res)
    assert snapshot(flight) == before


def test_output_folder_rules(flight: Path, tmp_path: Path) -> None:
    inside = flight / "result"  # a new folder inside the dataset: its files are not mixed
    assert check_output_folder(inside, RESULT_FOLDER, inputs=[flight]) == inside
    empty = tmp_path / "empty"
    empty.mkdir()
    check_output_folder(empty, RESULT_FOLDER)
    with pytest.raises(OutputError, match="is a file, not a folder"):
        check_output_folder(flight / "frames.csv" / "sub", RESULT_FOLDER)
    with pytest.raises(OutputError, match="existing dataset folder"):
        check_output_folder(flight, DATASET_FOLDER)
    for force in (False, True):  # --force never allows a foreign folder or the dataset
        with pytest.raises(OutputError, match="not an ivpose result folder"):
            check_output_folder(flight, RESULT_FOLDER, force=force)
        with pytest.raises(OutputError, match="is the dataset folder being read"):
            check_output_folder(flight, RESULT_FOLDER, force=force, inputs=[flight])
    assert check_output_folder(flight, DATASET_FOLDER, force=True) == flight
    with pytest.raises(OutputError, match="the file exists"):
        check_output_file(flight / "frames.csv", option="--fig")
    with pytest.raises(OutputError, match="a file of the dataset being read"):
        check_output_file(flight / "frames.csv", option="--fig", force=True, inputs=[flight])


def test_run_result_folder_needs_force(flight: Path, tmp_path: Path) -> None:
    out = tmp_path / "result"
    res = invoke("run", flight, "--out", out, "--no-prediction", "--quiet")
    assert res.exit_code == 0, res.output
    before = snapshot(out)
    res = invoke("run", flight, "--out", out, "--quiet")
    assert res.exit_code == 2 and "existing result folder" in text(res) and "--force" in text(res)
    assert snapshot(out) == before
    res = invoke("run", flight, "--out", out, "--quiet", "--rate", "20", "--force")
    assert res.exit_code == 0, res.output
    epochs = (out / "epochs.csv").read_text()
    assert epochs != before["epochs.csv"][0].decode() and ",predict," in epochs


def test_run_lp_option(flight: Path, tmp_path: Path) -> None:
    """``--lp`` is recorded in summary.json and gives domains no wider on average."""
    widths = {}
    for opt in ([], ["--lp"]):
        out = tmp_path / ("lp" if opt else "plain")
        res = invoke("run", flight, "--out", out, "--no-prediction", "--quiet", *opt)
        assert res.exit_code == 0, res.output
        summary = json.loads((out / "summary.json").read_text())
        assert summary["meta"]["lp"] is bool(opt)
        widths[bool(opt)] = summary["mean_width"]["x"]
    assert widths[True] < widths[False]


@pytest.mark.parametrize("cold", [True, False])
def test_run_says_compiling_on_a_cold_cache(
    flight: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, cold: bool
) -> None:
    monkeypatch.setattr("ivpose.estimation.estimator.needs_compiling", lambda: cold)
    out = tmp_path / "result"
    res = invoke("run", flight, "--out", out, "--no-prediction", "--quiet")
    assert res.exit_code == 0, res.output
    assert ("compiling the interval code (first run only" in text(res)) == cold
    summary = json.loads((out / "summary.json").read_text())
    assert summary["meta"]["warmup_s"] >= 0.0 and summary["meta"]["wall_time_s"] > 0.0
    assert summary["warnings"] == [] and "warning" not in res.output  # a clean flight


# ---------------------------------------------------------------------------
# run limits, fault warning
# ---------------------------------------------------------------------------


def _move_last_frame(folder: Path, t: float) -> None:
    """Move the last frame to ``t`` with attitude and altitude rows at that time."""
    rows = (folder / "frames.csv").read_text().splitlines()
    rows[-1] = f"{t!r},{rows[-1].split(',')[1]}"
    (folder / "frames.csv").write_text("\n".join(rows) + "\n")
    for name in ("attitude.csv", "altitude.csv"):
        rows = (folder / name).read_text().splitlines()
        rows.append(",".join([repr(t), *rows[-1].split(",")[1:]]))
        (folder / name).write_text("\n".join(rows) + "\n")


def test_run_long_gap_high_rate_refused(flight: Path, tmp_path: Path, no_work) -> None:
    gap = 1.01 * MAX_PREDICT_EPOCHS / 50.0  # a 67 min gap: 202 000 predict epochs at 50 Hz
    _move_last_frame(flight, gap)
    load_dataset(flight)  # a valid dataset: the run is what is too large
    out = tmp_path / "r"
    res = invoke("run", flight, "--out", out, "--rate", "50")
    assert res.exit_code == 2, res.output
    assert "predict epochs, more than the limit" in text(res) and "--rate" in text(res)
    assert not out.exists()


def test_run_flight_checks_size_before_any_epoch(flight: Path) -> None:
    _move_last_frame(flight, 1.01 * MAX_PREDICT_EPOCHS / 50.0)
    ds = load_dataset(flight)

    def on_epoch(epoch, stats):
        raise AssertionError("an epoch was computed")

    with pytest.raises(ValueError, match="predict epochs"):
        run_flight(ds, EstimatorConfig(predict_rate=50.0), on_epoch=on_epoch)
    check_run_size(ds, EstimatorConfig(predict_rate=10.0))  # 40 000 epochs: fine
    check_run_size(ds, EstimatorConfig(use_prediction=False, predict_rate=0.0))
    long = 1.01 * MAX_INTEGRATION_STEPS * 0.02
    ds.frame_t = np.array([0.0, long])
    with pytest.raises(ValueError, match="integration steps"):
        check_run_size(ds, EstimatorConfig(predict_rate=0.0))


def test_mostly_faults_warned(flight: Path, tmp_path: Path) -> None:
    doc = yaml.safe_load((flight / "dataset.yaml").read_text())
    doc["bounds"]["pixel"] = 0.05  # far below the 4 px errors of the detections
    (flight / "dataset.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    out = tmp_path / "r"
    res = invoke("run", flight, "--out", out, "--quiet", "--no-prediction")
    assert res.exit_code == 0, res.output
    assert "warning: 8 of 8 image epochs (100 %) are faults, more than half" in text(res)
    assert "bounds.pixel" in text(res) and "camera.T_robot_camera" in text(res)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_faults"] == 8 and len(summary["warnings"]) == 1
    assert "more than half" in summary["warnings"][0]


# ---------------------------------------------------------------------------
# options
# ---------------------------------------------------------------------------


def test_version() -> None:
    res = invoke("--version")
    assert res.exit_code == 0 and res.output.strip() == f"ivpose {ivpose.__version__}"


@pytest.mark.parametrize("value", ["a,b,c", "1,2", "0.02,0.02,-1", "nan,1,1"])
def test_eps_error_names_the_option(flight: Path, tmp_path: Path, value: str, no_work) -> None:
    res = invoke("run", flight, "--out", tmp_path / "r", "--eps", value)
    assert res.exit_code == 2, res.output
    assert f"--eps '{value}': expected three positive numbers x_m,y_m,yaw_deg" in text(res)
    assert not (tmp_path / "r").exists()


def test_uncached_kernels_detects_a_cold_cache(tmp_path: Path) -> None:
    source = tmp_path / "cold_module.py"
    source.write_text(
        "from numba import njit\n\n@njit(cache=True)\ndef twice(x):\n    return 2 * x\n"
    )
    spec = importlib.util.spec_from_file_location("cold_module", source)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    index = Path(module.twice._cache._cache_file._index_path)
    try:
        assert uncached_kernels([module.twice]) == ["twice"]
        assert module.twice(21) == 42  # compiles and writes the cache
        assert uncached_kernels([module.twice]) == []
    finally:
        shutil.rmtree(index.parent, ignore_errors=True)


def test_needs_compiling_false_once_compiled() -> None:
    from ivpose.evaluation.experiment import warm_up

    warm_up(EstimatorConfig())
    assert needs_compiling() is False


@pytest.mark.parametrize(("scenario", "expected"), [("distorted", "distorted"), ("paper", "paper")])
def test_run_warms_up_the_kernels_its_camera_needs(
    scenario: str, expected: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A distorted camera's undistortion kernels are compiled before the timed loop."""
    write_dataset(simulate(scenario, duration=0.3), tmp_path / "flight")
    seen = []

    def warm_up(config, scenario="paper"):
        seen.append(scenario)
        return 0.0

    monkeypatch.setattr("ivpose.evaluation.experiment.warm_up", warm_up)
    res = invoke("run", tmp_path / "flight", "--out", tmp_path / "out", "--quiet",
                 "--estimate", "centre")  # fmt: skip
    assert res.exit_code == 0, res.output
    assert seen == [expected]
