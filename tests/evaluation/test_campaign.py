"""Campaigns on Dask: spec, task ids, in-process and localhost clusters, resume, failures."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
import yaml
from scipy.stats import binomtest
from typer.testing import CliRunner

from ivpose.cli import app
from ivpose.evaluation.campaign import (
    COLUMNS,
    CampaignError,
    CampaignSpecError,
    Proportion,
    clopper_pearson,
    load_spec,
    parse_spec,
    quick_spec,
    read_summary,
    run_campaign,
)
from ivpose.evaluation.campaign.report import GroupStats
from ivpose.io.dataset import write_dataset
from ivpose.io.output import OutputError
from ivpose.sim.simulate import simulate

DURATION = 2.5
COLUMN_NAMES = [name for name, _ in COLUMNS]
#: Columns that depend on the machine (time, process), not on the parameters.
TIMING = {"warmup_s", "task_wall_s", "worker", "ivpose_rtf"} | {
    c for c in COLUMN_NAMES if c.endswith(("_wall_s", "_cpu_s"))
}


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


# ----------------------------------------------------------------------------
# Statistics and specs (no cluster)
# ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "k, n",
    [(0, 1), (1, 1), (0, 10), (3, 10), (10, 10), (997, 1000), (1000, 1000), (0, 5000),
     (12345, 20000), (1, 2)],
)  # fmt: skip
def test_clopper_pearson_is_scipy_exact_interval(k: int, n: int) -> None:
    lo, hi = clopper_pearson(k, n)
    ref = binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
    assert lo == pytest.approx(ref.low, rel=1e-9, abs=1e-12)
    assert hi == pytest.approx(ref.high, rel=1e-9, abs=1e-12)
    assert lo <= k / n <= hi


def test_clopper_pearson_closed_forms_and_text() -> None:
    # k = 0: the upper bound solves (1 - p)^n = 0.025; k = n: the lower bound p^n = 0.025
    assert clopper_pearson(0, 20) == (0.0, pytest.approx(1.0 - 0.025 ** (1 / 20)))
    assert clopper_pearson(20, 20) == (pytest.approx(0.025 ** (1 / 20)), 1.0)
    assert Proportion(1000, 1000).text() == "100 % [99.63, 100]"
    assert Proportion(112400, 112400).text() == "100 % [99.997, 100]"  # not [100, 100]
    assert Proportion(0, 200000).text() == "0 % [0, 0.002]"
    assert Proportion(0, 0).text() == "-" and Proportion(0, 0).rate is None
    for k, n in ((-1, 3), (4, 3), (0, 0)):
        with pytest.raises(ValueError):
            clopper_pearson(k, n)


def test_tasks_ids_and_folders() -> None:
    grid = {"pixel_bound": [4.5, "6"], "eps": [[0.02, 0.02, 0.5], [0.05, 0.05, 1]]}
    doc = {"scenarios": ["paper-clean", "sparse"], "seeds": {"first": 5, "count": 3}, "grid": grid}
    tasks = parse_spec(doc).tasks()
    assert len(tasks) == 2 * 3 * 2 * 2
    ids = [t.id for t in tasks]
    assert len(set(ids)) == len(ids) and all(len(i) == 16 for i in ids)
    assert ids == [t.id for t in parse_spec(doc).tasks()]  # stable: a hash of the parameters
    first = tasks[0]
    assert first.folder == f"tasks/paper-clean-seed5-{first.id}"
    assert (first.params.pixel_bound, first.params.eps) == (4.5, (0.02, 0.02, 0.5))
    assert {t.params.pixel_bound for t in tasks} == {4.5, 6.0}  # "6": a YAML string number
    assert replace(first.params, seed=6).task_id != first.id
    assert replace(first.params, eps=(0.02, 0.02, 0.6)).task_id != first.id
    quick = quick_spec("paper", 3, duration=10.0, first_seed=2).tasks()
    assert [t.params.seed for t in quick] == [2, 3, 4] and quick[0].params.baselines
    assert not quick_spec("paper", 1, baselines=False).tasks()[0].params.baselines
    assert {(t.params.duration, t.params.fault_policy) for t in quick} == {(10.0, "restart")}


@pytest.mark.parametrize(
    "doc, expected",
    [
        ({"scenarios": ["papr"], "seeds": 2}, ["key 'scenarios[0]'", "'papr'", "'paper'?"]),
        ({"scenario": "paper", "seeds": 2}, ["key 'scenario'", "unknown key", "'scenarios'?"]),
        ({"scenarios": [["paper"]], "seeds": 2}, ["key 'scenarios[0]'", "unknown value"]),
        ({"scenarios": "paper"}, ["key 'seeds'", "missing"]),
        ({"scenarios": "paper", "seeds": True}, ["key 'seeds'", "integer"]),
        ({"scenarios": "paper", "seeds": {"first": 0, "cnt": 4}}, ["'seeds.cnt'", "'count'?"]),
        ({"scenarios": "paper", "seeds": 2, "grid": {"eps": 0.02}},
         ["key 'grid.eps'", "[x_m, y_m, yaw_deg]", "three numbers"]),
        ({"scenarios": "paper", "seeds": 2, "grid": {"pixel_bound": [4.5, -1]}},
         ["key 'grid.pixel_bound[1]'", "positive number", "-1"]),
        ({"scenarios": "paper", "seeds": 2, "grid": {"pixel_bound": [4.5, 4.5]}},
         ["key 'grid.pixel_bound'", "listed twice"]),
        ({"scenarios": "paper", "seeds": 2, "grid": {"n_landmarks": 8}},
         ["key 'grid.n_landmarks'", "exceeds the 6 landmarks of scenario 'paper'"]),
        ({"scenarios": "paper", "seeds": 2, "grid": {"fault_policy": "reboot"}},
         ["key 'grid.fault_policy'", "'reboot'", "restart"]),
        ({"scenarios": "paper", "seeds": 2, "grid": {"camera": "fisheye"}},
         ["key 'grid.camera'", "'fisheye'", "distorted"]),
        ({"scenarios": "paper", "seeds": 2, "grid": {"duration": []}},
         ["key 'grid.duration'", "empty list"]),
        ({"scenarios": "paper", "seeds": 2, "grid": {"duraton": 5}},
         ["'grid.duraton'", "'duration'?"]),
        ({"datasets": "nowhere"},
         ["key 'datasets'", "not a dataset folder", "relative to the spec"]),
        ({"seeds": 3}, ["key 'scenarios'", "nothing to run"]),
        (["paper"], ["top level must be a mapping"]),
    ],
)  # fmt: skip
def test_spec_errors_name_key_and_cause(doc, expected: list[str], tmp_path: Path) -> None:
    with pytest.raises(CampaignSpecError) as info:
        parse_spec(doc, "my-spec.yaml", base=tmp_path)
    message = str(info.value)
    assert message.startswith("my-spec.yaml: ")
    for part in expected:
        assert part in message


def test_spec_file_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("scenarios: [paper\nseeds: 2\ngrid: {duration: 3}\n", encoding="utf-8")
    with pytest.raises(CampaignSpecError, match=r"bad\.yaml line \d: malformed YAML"):
        load_spec(bad)
    with pytest.raises(CampaignSpecError, match="cannot be read"):
        load_spec(tmp_path / "missing.yaml")


def test_cli_bad_input_exit_2_and_nothing_written(tmp_path: Path) -> None:
    spec = tmp_path / "spec.yaml"
    spec.write_text("scenarios: [paper]\nseeds: 2\ngrid: {pixel_bound: zero}\n", encoding="utf-8")
    out = tmp_path / "out"
    runner = CliRunner()
    cases = [
        [str(spec), "--out", str(out)],
        ["--out", str(out)],  # neither a spec nor --scenario
        [str(spec), "--scenario", "paper", "--out", str(out)],
        ["--scenario", "moon", "--seeds", "2", "--out", str(out)],
        [str(spec), "--seeds", "3", "--out", str(out)],
        [str(spec), "--no-baselines", "--out", str(out)],
        [
            "--scenario",
            "paper",
            "--scheduler",
            "tcp://127.0.0.1:1",
            "--workers",
            "2",
            "--out",
            str(out),
        ],
    ]
    for args in cases:
        result = runner.invoke(app, ["campaign", *args])
        assert result.exit_code == 2, (args, result.output)
        assert "error:" in result.output
        assert not out.exists()
    result = runner.invoke(app, ["campaign", str(spec), "--out", str(out)])
    assert "grid.pixel_bound" in result.output and "positive number" in result.output


def test_output_folder_rules(tmp_path: Path, corrupt_dataset: Path) -> None:
    """Only a new, empty or earlier campaign folder is written to (main's output rules)."""
    spec = quick_spec("paper-clean", 1, duration=1.0)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine", encoding="utf-8")
    (tmp_path / "file").write_text("x", encoding="utf-8")
    with pytest.raises(OutputError, match="not empty and is not an ivpose campaign folder"):
        run_campaign(spec, foreign, processes=False)
    with pytest.raises(OutputError, match="is a file"):
        run_campaign(spec, tmp_path / "file", processes=False)
    with_dataset = parse_spec({"datasets": [str(corrupt_dataset)]})
    with pytest.raises(OutputError, match="is the dataset folder being read"):
        run_campaign(with_dataset, corrupt_dataset, processes=False)
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]
    result = CliRunner().invoke(app, ["campaign", "--scenario", "paper", "--out", str(foreign)])
    assert result.exit_code == 2 and "campaign folder" in result.output


def test_unreachable_scheduler_is_a_clear_error(tmp_path: Path) -> None:
    spec = quick_spec("paper-clean", 1, duration=1.0)
    with pytest.raises(CampaignError, match="cannot connect to the Dask scheduler"):
        run_campaign(spec, tmp_path / "out", scheduler="tcp://127.0.0.1:1", timeout=2.0)
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------------
# A small campaign on an in-process local cluster
# ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def corrupt_dataset(tmp_path_factory) -> Path:
    """A dataset folder whose detections.csv has a non-number: its task must fail."""
    folder = tmp_path_factory.mktemp("corrupt") / "broken-flight"
    write_dataset(simulate("paper-clean", seed=9, duration=1.0), folder)
    path = folder / "detections.csv"
    lines = path.read_text(encoding="utf-8").splitlines()
    cells = lines[2].split(",")
    cells[2] = "not-a-number"
    lines[2] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return folder


@pytest.fixture(scope="module")
def campaign(tmp_path_factory, corrupt_dataset):
    """paper-clean, 2 seeds x 2 pixel bounds of 2.5 s, plus one broken dataset folder."""
    root = tmp_path_factory.mktemp("campaign")
    spec_path = root / "spec.yaml"
    spec_path.write_text(
        yaml.safe_dump({
            "name": "test", "scenarios": ["paper-clean"], "seeds": 2,
            "grid": {"duration": DURATION, "pixel_bound": [4.5, 6.0]},
            "datasets": [str(corrupt_dataset)],
        }),
        encoding="utf-8",
    )  # fmt: skip
    spec = load_spec(spec_path)
    out = root / "out"
    result = run_campaign(spec, out, workers=2, processes=False)
    return spec, out, result


def test_campaign_rows_parquet_and_guarantee(campaign) -> None:
    spec, out, result = campaign
    assert (result.n_tasks, result.n_ran, result.n_skipped) == (5, 5, 0)
    assert (result.n_ok, result.n_failed, result.n_missing) == (4, 1, 0)
    rows = read_csv(out / "campaign.csv")
    assert list(rows[0]) == COLUMN_NAMES and len(rows) == 4
    assert {(r["seed"], r["pixel_bound_px"]) for r in rows} == {
        (s, p) for s in ("0", "1") for p in ("4.5", "6.0")
    }
    for r in rows:
        # paper-clean: every error inside its bound, so every domain holds the truth
        assert int(r["ivpose_n_checked"]) > 100
        assert r["ivpose_n_contained"] == r["ivpose_n_checked"]
        assert r["ivpose_n_faults"] == "0" and r["ivpose_n_false_alarms"] == "0"
        assert 0 < int(r["ekf_n_in_3sigma"]) <= int(r["ekf_n_3sigma"]) == int(r["n_frames"])
        assert float(r["pnp_err2d_mean_cm"]) > 0 and r["duration_s"] == str(DURATION)
        assert int(r["worker"].rsplit(":", 1)[1]) == os.getpid()  # threads of this process
    width = {(r["seed"], r["pixel_bound_px"]): float(r["ivpose_width_x_cm"]) for r in rows}
    assert all(width[s, "6.0"] > width[s, "4.5"] for s in ("0", "1"))  # the bound reached ivpose
    import pyarrow.parquet as pq

    table = pq.read_table(out / "campaign.parquet").to_pylist()
    assert [t["task_id"] for t in table] == [r["task_id"] for r in rows]
    assert [t["ivpose_n_contained"] for t in table] == [int(r["ivpose_n_contained"]) for r in rows]
    assert all(t["camera"] is None and t["seed"] in (0, 1) for t in table)


def test_report_intervals_come_from_the_rows(campaign) -> None:
    _, out, result = campaign
    rows = read_csv(out / "campaign.csv")
    report = (out / "report.md").read_text(encoding="utf-8")
    assert len(result.groups) == 2  # the two pixel bounds
    for pixel in ("4.5", "6.0"):
        mine = [r for r in rows if r["pixel_bound_px"] == pixel]
        k = sum(int(r["ivpose_n_contained"]) for r in mine)
        n = sum(int(r["ivpose_n_checked"]) for r in mine)
        ekf = Proportion(
            sum(int(r["ekf_n_in_3sigma"]) for r in mine), sum(int(r["ekf_n_3sigma"]) for r in mine)
        )
        head = f"| paper-clean pixel_bound={pixel} | 2 | {n} |"
        line = next(ln for ln in report.splitlines() if ln.startswith(head))
        assert Proportion(k, n).text() in line and "100 % [" in line
        assert Proportion(2, 2).text() in line  # both flights fully contained
        assert any(ekf.text() in ln for ln in report.splitlines() if f"={pixel} |" in ln)
        group = next(g for g in result.groups if g["params"]["pixel_bound"] == float(pixel))
        assert (group["containment"]["k"], group["containment"]["n"]) == (k, n)
        assert group["containment"]["ci95"][0] == pytest.approx(clopper_pearson(k, n)[0])


def test_failed_task_reported_with_parameters(campaign, corrupt_dataset) -> None:
    _, out, result = campaign
    (failure,) = result.failures
    assert failure["params"]["dataset"] == str(corrupt_dataset.resolve())
    assert failure["params"]["scenario"] is None and failure["params"]["seed"] is None
    assert "detections.csv" in failure["error"] and "DatasetError" in failure["traceback"]
    on_disk = json.loads((out / failure["folder"] / "failure.json").read_text(encoding="utf-8"))
    assert on_disk == failure
    assert not (out / failure["folder"] / "summary.json").exists()
    report = (out / "report.md").read_text(encoding="utf-8")
    failures = report.split("## Failures", 1)[1]
    assert failure["folder"] in failures and "detections.csv" in failures
    assert str(corrupt_dataset.resolve()) in failures


def test_resume_reruns_only_the_deleted_task(campaign, tmp_path: Path) -> None:
    spec, out, _ = campaign
    spec = replace(spec, datasets=())  # the four simulated tasks, all complete
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    tasks = spec.tasks()
    victim = tasks[2]
    before = {t.id: (copy / t.folder / "summary.json").stat().st_mtime_ns for t in tasks}
    old_rows = {r["task_id"]: r for r in read_csv(copy / "campaign.csv")}
    (copy / victim.folder / "summary.json").unlink()
    result = run_campaign(spec, copy, workers=1, processes=False)
    assert result.ran == [victim.id] and (result.n_skipped, result.n_ok) == (3, 4)
    for t in tasks:
        mtime = (copy / t.folder / "summary.json").stat().st_mtime_ns
        assert (mtime == before[t.id]) is (t is not victim)
    new_rows = {r["task_id"]: r for r in read_csv(copy / "campaign.csv")}
    assert set(new_rows) == {t.id for t in tasks}
    for name in set(COLUMN_NAMES) - TIMING:  # same parameters, same seed: same scores
        assert new_rows[victim.id][name] == old_rows[victim.id][name], name
    again = run_campaign(spec, copy, workers=1, processes=False)
    assert again.ran == [] and again.n_skipped == 4


def test_summary_validity(campaign, tmp_path: Path) -> None:
    """Truncated, stale (other parameters) or foreign summaries are not complete."""
    spec, out, _ = campaign
    task = spec.tasks()[0]
    copy = tmp_path / "out"
    shutil.copytree(out / task.folder, copy / task.folder)
    path = copy / task.folder / "summary.json"
    good = json.loads(path.read_text(encoding="utf-8"))
    assert read_summary(copy, task)["row"]["task_id"] == task.id
    text = path.read_text(encoding="utf-8")
    path.write_text(text[: len(text) // 2], encoding="utf-8")
    assert read_summary(copy, task) is None
    for change in (
        {"params": {**good["params"], "pixel_bound": 5.0}},
        {"format": "ivpose-campaign-task/0"},
        {"task_id": "0" * 16},
        {"row": {k: v for k, v in good["row"].items() if k != "ivpose_n_checked"}},
    ):
        path.write_text(json.dumps({**good, **change}), encoding="utf-8")
        assert read_summary(copy, task) is None, change
    path.write_text(json.dumps(good), encoding="utf-8")
    assert read_summary(copy, task) is not None


def test_dask_error_recorded_by_the_client(tmp_path: Path, monkeypatch) -> None:
    """A task that dies outside its own try (e.g. a killed worker) is recorded by the client."""
    import ivpose.evaluation.campaign.run as run_module

    def dies(task, out_dir):
        raise MemoryError("worker killed")

    monkeypatch.setattr(run_module, "run_task", dies)
    spec = quick_spec("paper-clean", 2, duration=1.0)
    result = run_campaign(spec, tmp_path / "out", workers=1, processes=False)
    assert (result.n_ran, result.n_ok, result.n_failed) == (2, 0, 2)
    for failure, task in zip(result.failures, spec.tasks(), strict=True):
        assert failure["params"] == task.params.to_dict()
        assert failure["error"] == "MemoryError: worker killed"
        assert "in dies" in failure["traceback"]
    assert "## Failures" in (tmp_path / "out" / "report.md").read_text(encoding="utf-8")


def test_group_stats_pools_counts() -> None:
    row = dict.fromkeys(COLUMN_NAMES)
    g = GroupStats({"scenario": "x"})
    g.add({**row, "ivpose_n_checked": 10, "ivpose_n_contained": 10, "flight_s": 2.0})
    g.add({**row, "ivpose_n_checked": 5, "ivpose_n_contained": 4, "flight_s": 4.0})
    p = g.proportions()
    assert (p["containment"].k, p["containment"].n) == (14, 15)
    assert (p["flights_contained"].k, p["flights_contained"].n) == (1, 2)
    assert g.mean("flight_s") == 3.0 and p["ekf_3sigma"].n == 0


# ----------------------------------------------------------------------------
# The command line (local cluster of worker processes) and a localhost cluster
# ----------------------------------------------------------------------------


def test_cli_quick_form(tmp_path: Path) -> None:
    out = tmp_path / "quick"
    args = [
        "campaign",
        "--scenario",
        "paper-clean",
        "--seeds",
        "2",
        "--duration",
        "1.5",
        "--no-baselines",
        "--out",
        str(out),
        "--workers",
        "1",
        "--memory-limit",
        "1GiB",
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output + repr(result.exception)
    assert "local cluster, 1 worker processes, 1GiB each" in result.output
    rows = read_csv(out / "campaign.csv")
    assert [r["seed"] for r in rows] == ["0", "1"]
    assert all(int(r["worker"].rsplit(":", 1)[1]) != os.getpid() for r in rows)
    assert all(r["ekf_n_3sigma"] == r["pnp_err2d_mean_cm"] == "" for r in rows)  # ivpose only
    assert all(r["ivpose_n_contained"] == r["ivpose_n_checked"] != "0" for r in rows)
    assert "Integrity (ivpose)" in result.output and (out / "report.md").is_file()


def _wait_for(predicate, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise TimeoutError(f"{what} not ready within {timeout} s")
        time.sleep(0.2)


def _stop(proc: subprocess.Popen) -> None:
    """Stop a process started with its own session (and its children: the nanny's worker)."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


@pytest.fixture
def localhost_cluster(tmp_path: Path):
    """``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1; yields the address."""
    dask = Path(sys.executable).with_name("dask")
    info = tmp_path / "scheduler.json"
    log = (tmp_path / "dask.log").open("w")
    procs: list[subprocess.Popen] = []

    def start(*args: str) -> None:
        procs.append(subprocess.Popen(
            [str(dask), *args], stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        ))  # fmt: skip

    try:
        start("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
              "--scheduler-file", str(info), "--idle-timeout", "300")  # fmt: skip
        _wait_for(lambda: info.is_file() and info.stat().st_size > 0, 60, "dask scheduler")
        address = json.loads(info.read_text(encoding="utf-8"))["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for name in ("w0", "w1"):
            start("worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--nworkers", "1",
                  "--memory-limit", "1GiB", "--no-dashboard", "--name", name,
                  "--death-timeout", "60")  # fmt: skip
        yield address
    finally:
        for proc in reversed(procs):
            _stop(proc)
        log.close()


def test_same_campaign_on_a_localhost_cluster(campaign, localhost_cluster, tmp_path: Path) -> None:
    spec, out, _ = campaign
    spec = replace(spec, datasets=())
    result = run_campaign(spec, tmp_path / "remote", scheduler=localhost_cluster)
    assert (result.n_ran, result.n_ok, result.n_failed) == (4, 4, 0)
    assert result.cluster.startswith(f"scheduler {localhost_cluster}")
    local = {r["task_id"]: r for r in read_csv(out / "campaign.csv")}
    remote = read_csv(tmp_path / "remote" / "campaign.csv")
    assert {r["task_id"] for r in remote} == {t.id for t in spec.tasks()}
    for r in remote:  # the same tasks, elsewhere: the same scores
        assert int(r["worker"].rsplit(":", 1)[1]) != os.getpid()
        for name in set(COLUMN_NAMES) - TIMING:
            assert r[name] == local[r["task_id"]][name], name


def test_documented_example_spec() -> None:
    spec = load_spec(Path(__file__).parents[2] / "docs" / "campaign-example.yaml")
    tasks = spec.tasks()
    assert len(tasks) == 800 and len({t.id for t in tasks}) == 800
    assert {t.params.fault_policy for t in tasks} == {"restart", "relax"}
    assert {t.params.duration for t in tasks} == {20.0}


def test_spec_reuses_the_quick_form_tasks() -> None:
    """docs/campaign-paper200.yaml extends the quick form: its paper tasks are the same."""
    spec = load_spec(Path(__file__).parents[2] / "docs" / "campaign-paper200.yaml")
    quick = {t.id for t in quick_spec("paper", 200, duration=10).tasks()}
    ids = [t.id for t in spec.tasks()]
    assert len(ids) == 400 and quick == set(ids[:200]) and not quick & set(ids[200:])
