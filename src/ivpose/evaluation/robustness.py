"""Fault policies side by side: ``ivpose experiment robustness --out DIR``.

:func:`run_robustness_experiment` simulates the ``paper``, ``paper-hard``
and ``paper-clean`` flights, localizes each with every fault policy of
:class:`ivpose.estimation.estimator.EstimatorConfig` (``restart``, ``retry``,
``relax``, ``strict-prediction``, ``guard``, ``guard-narrow``), and writes
to ``DIR``:

* ``datasets/<scenario>/``: the simulated flights (ground truth and the
  list of injected faults included, for the scorer only);
* ``results/<scenario>/<policy>/``: one result folder per run;
* ``robustness.json`` and ``robustness.md``: the tables below, the
  configuration and the run times.

Honesty rules (as in :mod:`ivpose.evaluation.experiment`): the estimator gets a blind
copy of the dataset (:func:`ivpose.evaluation.experiment.blind`: no ground truth, no
injected-fault list); every number is computed from the result folders
read back from disk against the dataset read back from disk.

Measures per scenario and policy
--------------------------------
* containment: fraction of ``ok`` epochs (image + predict, image only, and
  image epochs whose own detections respect their bounds) whose hull
  contains the truth (:func:`ivpose.evaluation.score.score`), also split by
  the ``integrity`` flag (``nominal`` / ``conditional``);
* fault rate (image epochs with status ``fault``) and relaxed rate (``ok``
  image epochs with ``q > 0``);
* isolation precision and recall: the isolated detections
  ``(frame, landmark_id)`` of all image rows (``isolated`` column) against
  the injected out-of-bound detections (``ds.extras["injected_faults"]``);
  recall is also given for bursts only (20-60 px tracker failures, most of
  the 5-10 px outliers are geometrically undetectable);
* loss episodes: runs of consecutive ``ok`` image epochs whose hull misses
  the truth (an undetected fault and its propagation through the
  prediction; fault epochs inside a run neither end nor extend it), their
  number, mean and longest length in frames, and how many start at a frame
  with 0, 1, 2+ injected faults;
* the limits of any bounded-error method (:func:`fault_limits`, per
  dataset): faulty frames whose detections are all consistent with the
  truth's ε-neighbourhood;
* frame flags: frames flagged (fault or relaxed) against frames holding an
  injected fault (precision / recall);
* mean hull widths (image epochs; x and yaw of the predict epochs) and
  Table I errors (2-D cm, yaw deg: mean, median, p95, max).

``restart`` and ``retry`` are run with ``isolate=True``: their fault rows
also name the detections the q-relaxed search proves faulty (diagnostic
columns only; their domains are those of the default configuration).
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ivpose.evaluation.score import contains, score, summarize
from ivpose.io.dataset import json_ready, load_dataset, write_dataset
from ivpose.io.results import read_results, write_results
from ivpose.model.epoch import Epoch
from ivpose.model.flight import Dataset
from ivpose.sim.simulate import simulate

if TYPE_CHECKING:  # pragma: no cover
    from rich.console import Console

    from ivpose.estimation.estimator import EstimatorConfig

#: Scenarios and policies of the comparison, in display order.
SCENARIOS = ("paper", "paper-hard", "paper-clean")
POLICIES = ("restart", "retry", "relax", "strict-prediction", "guard", "guard-narrow")
STATS = ("mean", "median", "p95", "max")


def policy_config(policy: str, q_max: int = 2) -> EstimatorConfig:
    """Estimator settings of a run: defaults, the policy, ``q_max``, isolation on."""
    from ivpose.estimation.estimator import EstimatorConfig

    return EstimatorConfig(fault_policy=policy, q_max=q_max, isolate=True)


# ----------------------------------------------------------------------------
# Running (blind datasets only)
# ----------------------------------------------------------------------------


@dataclass
class _Task:
    scenario: str
    policy: str
    dataset: Dataset  # blind
    q_max: int


_WARM: dict[str, float] = {}


def _warm_up(q_max: int) -> float:
    """Compile / load the Numba code once per process (not timed)."""
    if "done" in _WARM:
        return 0.0
    from ivpose.estimation.estimator import run_flight
    from ivpose.evaluation.experiment import blind

    t0 = time.perf_counter()
    ds = blind(simulate("paper-hard", seed=0, duration=0.6))
    # one detection far out of its bound: the relaxed paths get compiled too
    ids, uv = ds.detections[1]
    uv = uv.copy()
    uv[0, 0] += 60.0 if uv[0, 0] < ds.camera.cx else -60.0
    ds.detections[1] = (ids, uv)
    for policy in ("restart", "relax", "strict-prediction"):
        run_flight(ds, policy_config(policy, q_max))
    _WARM["done"] = time.perf_counter() - t0
    return _WARM["done"]


def _work(task: _Task) -> tuple[str, str, list[Epoch], float, float]:
    """Worker: localize one blind dataset with one policy."""
    from ivpose.estimation.estimator import run_flight

    if task.dataset.groundtruth is not None or task.dataset.extras:
        raise ValueError("the estimator must get a blind dataset")
    warm = _warm_up(task.q_max)
    epochs, stats = run_flight(task.dataset, policy_config(task.policy, task.q_max))
    return task.scenario, task.policy, epochs, stats.wall_time, warm


# ----------------------------------------------------------------------------
# Scoring (the only place that reads ground truth and injected faults)
# ----------------------------------------------------------------------------


def isolated_detections(epochs: Sequence[Epoch]) -> set[tuple[int, int]]:
    """``(frame, landmark_id)`` of every detection named in an ``isolated`` cell."""
    out = set()
    for e in epochs:
        if e.kind != "image" or e.frame is None:
            continue
        cell = e.extra.get("isolated")
        if cell is None or cell == "":
            continue
        out |= {(int(e.frame), int(tok)) for tok in str(cell).split(";") if tok != ""}
    return out


def _ratio(num: int, den: int) -> float | None:
    return num / den if den else None


def _q(e: Epoch) -> int:
    q = e.extra.get("q")
    return 0 if q is None or q == "" else int(q)


def robustness_metrics(ds: Dataset, epochs: Sequence[Epoch]) -> dict[str, Any]:
    """Integrity and isolation measures of one run (see the module docs).

    Parameters
    ----------
    ds : Dataset
        With ground truth and ``extras["injected_faults"]``.
    epochs : list of Epoch
        The run, as read back from its result folder.
    """
    injected = ds.extras.get("injected_faults", []) or []
    faults = {(int(f["frame"]), int(f["landmark_id"])) for f in injected}
    bursts = {(int(f["frame"]), int(f["landmark_id"])) for f in injected if f["kind"] == "burst"}
    faulty_frames = {fr for fr, _ in faults}
    image = [e for e in epochs if e.kind == "image"]
    ok = [e for e in image if e.status == "ok"]
    relaxed = [e for e in ok if _q(e) > 0]
    iso = isolated_detections(epochs)
    flagged = {int(e.frame) for e in image if e.status == "fault" or _q(e) > 0}
    by_flag: dict[str, list[int]] = {"nominal": [0, 0], "conditional": [0, 0]}
    for e in epochs:
        flag = e.extra.get("integrity", "nominal")
        if e.status != "ok" or e.lo is None or flag not in by_flag:
            continue
        truth = ds.truth_at(e.t)
        if truth is None:
            continue
        by_flag[flag][0] += int(contains(np.asarray(e.lo), np.asarray(e.hi), truth))
        by_flag[flag][1] += 1
    inbound = [  # ok image epochs whose own detections all respect their bounds
        e for e in ok if e.lo is not None and int(e.frame) not in faulty_frames
    ]
    n_in = sum(contains(np.asarray(e.lo), np.asarray(e.hi), ds.truth_at(e.t)) for e in inbound)
    predict = [e for e in epochs if e.kind == "predict" and e.status == "ok" and e.lo is not None]
    p_width = np.mean([np.subtract(e.hi, e.lo) for e in predict], axis=0) if predict else None
    runs, run = [], 0  # lengths of the runs of consecutive ok image epochs missing the truth
    for e in image:
        truth = ds.truth_at(e.t) if e.status == "ok" and e.lo is not None else None
        if truth is not None and not contains(np.asarray(e.lo), np.asarray(e.hi), truth):
            run += 1
            continue
        if run:
            runs.append(run)
        run = 0 if e.status == "ok" else run
    if run:
        runs.append(run)
    per_frame = Counter(fr for fr, _ in faults)
    starts = Counter(min(per_frame.get(fr, 0), 2) for fr in loss_starts(ds, image))
    return {
        "n_image": len(image),
        "containment_inbound": _ratio(int(n_in), len(inbound)),
        "n_inbound": len(inbound),
        "predict_width_x_cm": None if p_width is None else 100.0 * float(p_width[0]),
        "predict_width_yaw_deg": None if p_width is None else math.degrees(float(p_width[5])),
        "n_loss_episodes": len(runs),
        "loss_starts_by_faults": {"0": starts[0], "1": starts[1], "2+": starts[2]},
        "mean_loss_frames": float(np.mean(runs)) if runs else None,
        "max_loss_frames": max(runs) if runs else 0,
        "n_relaxed": len(relaxed),
        "relaxed_rate": _ratio(len(relaxed), len(image)),
        "n_conditional": by_flag["conditional"][1],
        "containment_nominal": _ratio(*by_flag["nominal"]),
        "containment_conditional": _ratio(*by_flag["conditional"]),
        "n_injected": len(faults),
        "n_injected_bursts": len(bursts),
        "n_isolated": len(iso),
        "n_isolated_true": len(iso & faults),
        "isolation_precision": _ratio(len(iso & faults), len(iso)),
        "isolation_recall": _ratio(len(iso & faults), len(faults)),
        "isolation_recall_bursts": _ratio(len(iso & bursts), len(bursts)),
        "n_flagged_frames": len(flagged),
        "flag_precision": _ratio(len(flagged & faulty_frames), len(flagged)),
        "flag_recall": _ratio(len(flagged & faulty_frames), len(faulty_frames)),
        "q_histogram": {str(q): sum(_q(e) == q for e in ok) for q in sorted({_q(e) for e in ok})},
    }


def loss_starts(ds: Dataset, image: Sequence[Epoch]) -> list[int]:
    """Frames where a loss run begins (an ok image epoch missing the truth after one holding it)."""
    out, lost = [], False
    for e in image:
        if e.status != "ok" or e.lo is None:
            continue
        miss = not contains(np.asarray(e.lo), np.asarray(e.hi), ds.truth_at(e.t))
        if miss and not lost:
            out.append(int(e.frame))
        lost = miss
    return out


def fault_limits(ds: Dataset, eps: np.ndarray | None = None) -> dict[str, Any]:
    """How many injected faults no bounded-error method could detect (ground truth used).

    For each frame holding an injected out-of-bound detection, the strict set
    of all its detections is paved inside the neighbourhood of the true pose
    (x, y, yaw within ε of the paver, z, roll, pitch within their sensor
    bounds). Non-empty means the out-of-bound detections are consistent
    with poses as close to the truth as the paver resolves: no test of
    these measurements against their bounds can reveal them, and the same
    measurements are consistent with shifted poses, which is how an
    undetected fault moves a domain away from the truth.

    Returns
    -------
    dict
        ``n_faulty_frames``, ``n_multi`` (frames with two or more
        out-of-bound detections), ``n_invisible`` (consistent with the
        truth's neighbourhood) and ``n_invisible_multi``.
    """
    from ivpose.estimation.relaxed import solve_frame_relaxed
    from ivpose.sets.contractors import FrameData
    from ivpose.sets.paving import DEFAULT_EPS

    eps = DEFAULT_EPS if eps is None else np.asarray(eps, float)
    injected = ds.extras.get("injected_faults", []) or []
    per_frame = Counter(int(f["frame"]) for f in injected)
    row_of = {int(fr): i for i, fr in enumerate(ds.frame_ids)}
    b = ds.bounds
    r = np.array([eps[0], eps[1], b.altitude, b.attitude, b.attitude, eps[5]])
    n_invisible = n_invisible_multi = 0
    for fr, n in sorted(per_frame.items()):
        i = row_of[fr]
        ids, uv = ds.detections[i]
        truth = ds.truth_at(float(ds.frame_t[i]))
        data = FrameData.build(ds.camera, ds.landmark_map.positions(ids), uv, b.pixel, b.landmark)
        sp = solve_frame_relaxed(data, truth - r, truth + r, 0, eps)
        if not sp.is_empty:
            n_invisible += 1
            n_invisible_multi += n >= 2
    return {
        "n_faulty_frames": len(per_frame),
        "n_multi": sum(n >= 2 for n in per_frame.values()),
        "n_invisible": n_invisible,
        "n_invisible_multi": n_invisible_multi,
    }


def score_run(ds: Dataset, epochs: Sequence[Epoch]) -> dict[str, Any]:
    """Score (:func:`ivpose.evaluation.score.score`) and robustness measures of one run."""
    sc = score(ds, list(epochs))
    w = sc.mean_width
    return {
        "containment": sc.containment_rate,
        "containment_image": sc.containment_rate_image,
        "n_not_contained": sc.n_not_contained,
        "fault_rate": sc.fault_rate,
        "n_faults": sc.n_faults,
        "width_x_cm": None if w["x"] is None else 100.0 * w["x"],
        "width_y_cm": None if w["y"] is None else 100.0 * w["y"],
        "width_yaw_deg": None if w["yaw"] is None else math.degrees(w["yaw"]),
        "err2d_cm": sc.err2d_cm,
        "yaw_deg": sc.yaw_deg,
        **robustness_metrics(ds, epochs),
    }


# ----------------------------------------------------------------------------
# Tables
# ----------------------------------------------------------------------------


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100.0 * v:.1f}"


def _num(v: float | None, digits: int = 2) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def tables(result: dict) -> list[tuple[str, list[str], list[list[str]]]]:
    """The two tables (integrity, accuracy) as text cells: (title, header, rows)."""
    head1 = [
        "scenario", "policy", "contain %", "contain img %", "contain in-bound img %", "fault %",
        "relaxed %",
        "cond. epochs", "contain cond. %", "loss runs", "mean/max frames",
        "runs from 0/1/2+ faults", "iso prec %",
        "iso recall %", "burst recall %", "flag prec %", "flag recall %",
    ]  # fmt: skip
    head2 = [
        "scenario", "policy", "x width cm", "y width cm", "yaw width deg", "pred x width cm",
        "pred yaw width deg",
        *(f"2D {s} cm" for s in STATS), *(f"yaw {s} deg" for s in STATS), "wall s",
    ]  # fmt: skip
    rows1, rows2 = [], []
    for run in result["runs"]:
        m = run["metrics"]
        rows1.append([
            run["scenario"], run["policy"], _pct(m["containment"]), _pct(m["containment_image"]),
            _pct(m["containment_inbound"]), _pct(m["fault_rate"]), _pct(m["relaxed_rate"]),
            str(m["n_conditional"]),
            _pct(m["containment_conditional"]), str(m["n_loss_episodes"]),
            f"{_num(m['mean_loss_frames'], 1)} / {m['max_loss_frames']}",
            "/".join(str(m["loss_starts_by_faults"][k]) for k in ("0", "1", "2+")),
            _pct(m["isolation_precision"]),
            _pct(m["isolation_recall"]), _pct(m["isolation_recall_bursts"]),
            _pct(m["flag_precision"]), _pct(m["flag_recall"]),
        ])  # fmt: skip
        rows2.append([
            run["scenario"], run["policy"], _num(m["width_x_cm"], 1), _num(m["width_y_cm"], 1),
            _num(m["width_yaw_deg"], 2), _num(m["predict_width_x_cm"], 1),
            _num(m["predict_width_yaw_deg"], 2), *(_num(m["err2d_cm"][s]) for s in STATS),
            *(_num(m["yaw_deg"][s]) for s in STATS), _num(run["wall_time_s"], 1),
        ])  # fmt: skip
    return [
        ("Integrity and fault isolation", head1, rows1),
        ("Domain widths and Table I errors", head2, rows2),
    ]


def _duration_text(duration: float | None) -> str:
    return "the whole 77 s flight" if duration is None else f"the first {duration:g} s"


def markdown(result: dict) -> str:
    """``robustness.md``: the configuration, the two tables and the injected faults."""
    cfg = result["config"]
    lines = [
        "# Fault policies: integrity, isolation and accuracy",
        "",
        f"Command: `{result['command']}`",
        "",
        f"Seed {cfg['seed']}, {_duration_text(cfg['duration_s'])}, q_max {cfg['q_max']}, "
        f"estimator defaults otherwise (ε, predict rate). Measured "
        f"{result['date']}; warm-up (compilation) {result['warmup_s']:.1f} s, not in `wall s`.",
        "",
    ]
    for name, info in result["datasets"].items():
        lines.append(
            f"- `{name}`: {info['n_frames']} frames, {info['n_injected']} injected out-of-bound "
            f"detections ({info['n_bursts']} burst, {info['n_outliers']} outlier) in "
            f"{info['n_faulty_frames']} frames ({info['limits']['n_multi']} with two or more); "
            f"in {info['limits']['n_invisible']} of these frames "
            f"({info['limits']['n_invisible_multi']} with two or more) every detection is "
            "consistent with a pose within ε of the truth (undetectable by any bounded-error test)"
        )
    lines.append("")
    for title, head, rows in tables(result):
        lines += [f"## {title}", "", "| " + " | ".join(head) + " |"]
        lines.append("|" + "|".join("---" for _ in head) + "|")
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        lines.append("")
    lines += [
        "Definitions: docs/robustness.md. `contain` is over ok image and predict epochs, "
        "`contain img` over ok image epochs; `cond.` epochs carry the integrity flag "
        "`conditional` (guaranteed only under the 'at most q faulty detections' assumption "
        "of the relaxed epochs since the last restart). Isolation precision/recall are per "
        "detection against the injected out-of-bound detections; flags per frame (fault or "
        "relaxed).",
        "",
    ]
    return "\n".join(lines)


def print_tables(result: dict, console: Console) -> None:
    """The two tables in the terminal (rich)."""
    from rich.table import Table

    for title, head, rows in tables(result):
        table = Table(title=title)
        for i, h in enumerate(head):
            table.add_column(h, justify="left" if i < 2 else "right")
        for r in rows:
            table.add_row(*r)
        console.print(table)


# ----------------------------------------------------------------------------
# The experiment
# ----------------------------------------------------------------------------


def _say(console: Console | None, text: str) -> None:
    if console is not None:
        console.print(text, markup=False, highlight=False)


def run_robustness_experiment(
    out_dir: str | Path,
    seed: int = 0,
    duration: float | None = None,
    q_max: int = 2,
    jobs: int = 2,
    console: Console | None = None,
    scenarios: Sequence[str] = SCENARIOS,
    policies: Sequence[str] = POLICIES,
) -> dict:
    """Run every policy on every scenario; write the datasets, results and report.

    Parameters
    ----------
    out_dir : path
        Output folder (created).
    seed : int
        Simulation seed.
    duration : float, optional
        Keep only the first ``duration`` seconds of the flights.
    q_max : int
        Largest number of faulty detections per frame for the relaxed policies.
    jobs : int
        Worker processes.
    console : rich Console, optional
        Progress and the tables.
    scenarios, policies : sequences of str

    Returns
    -------
    dict
        The content of ``robustness.json``.
    """
    from ivpose.evaluation.experiment import blind
    from ivpose.interval.fpu import ensure_round_to_nearest

    ensure_round_to_nearest()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    datasets: dict[str, Dataset] = {}
    info: dict[str, dict] = {}
    tasks = []
    for sc in scenarios:
        folder = out / "datasets" / sc
        write_dataset(simulate(sc, seed=seed, duration=duration), folder)
        ds = datasets[sc] = load_dataset(folder)
        inj = ds.extras.get("injected_faults", []) or []
        info[sc] = {
            "n_frames": int(ds.n_frames),
            "n_injected": len(inj),
            "n_bursts": sum(f["kind"] == "burst" for f in inj),
            "n_outliers": sum(f["kind"] != "burst" for f in inj),
            "n_faulty_frames": len({f["frame"] for f in inj}),
            "limits": fault_limits(ds),
        }
        tasks += [_Task(sc, p, blind(ds), q_max) for p in policies]
    t_warm = time.perf_counter()
    _warm_up(q_max)
    warm = time.perf_counter() - t_warm
    _say(console, f"compiled / loaded the interval code in {warm:.1f} s (not timed below)")
    runs: dict[tuple[str, str], dict] = {}

    def done(sc: str, policy: str, epochs: list[Epoch], wall: float) -> None:
        folder = out / "results" / sc / policy
        meta = {"scenario": sc, "policy": policy, "q_max": q_max, "wall_time_s": wall}
        write_results(folder, datasets[sc], epochs, summarize(datasets[sc], epochs, meta))
        back = read_results(folder)
        runs[sc, policy] = {
            "scenario": sc,
            "policy": policy,
            "wall_time_s": wall,
            "results": str(folder.relative_to(out)),
            "metrics": json_ready(score_run(datasets[sc], back)),
        }
        _say(console, f"{sc} / {policy}: {wall:.1f} s")

    if jobs <= 1:
        for task in tasks:
            sc, policy, epochs, wall, _ = _work(task)
            done(sc, policy, epochs, wall)
    else:
        with ProcessPoolExecutor(max_workers=min(jobs, len(tasks))) as pool:
            futures = [pool.submit(_work, task) for task in tasks]
            for fut in as_completed(futures):
                sc, policy, epochs, wall, _ = fut.result()
                done(sc, policy, epochs, wall)
    ordered = [runs[sc, p] for sc in scenarios for p in policies]
    dur = "" if duration is None else f" --duration {duration:g}"
    result = {
        "command": f"ivpose experiment robustness --out {out_dir} --seed {seed}{dur} "
        f"--q-max {q_max} --jobs {jobs}",
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "config": {"seed": seed, "duration_s": duration, "q_max": q_max, "jobs": jobs},
        "warmup_s": warm,
        "datasets": info,
        "runs": ordered,
    }
    (out / "robustness.json").write_text(json.dumps(json_ready(result), indent=2) + "\n")
    (out / "robustness.md").write_text(markdown(result))
    if console is not None:
        print_tables(result, console)
        _say(console, f"wrote {out / 'robustness.md'} and {out / 'robustness.json'}")
    return result
