"""Reproduce section V of Kenmogne, Drevelle & Marchand (IROS 2017) side by side.

:func:`run_paper_experiment` simulates the paper flight, localizes it with
ivpose (guaranteed prediction + set inversion, default settings), the EKF
and PnP baselines, then writes

* ``dataset/`` (and ``dataset-alt<b>/`` for the other altitude bounds):
  the simulated flights, ground truth included (for the scorer only);
* ``results/<name>/``: one result folder per run (:func:`ivpose.io.results.write_results`),
  its trajectory also as ``<name>.tum`` (evo labels a trajectory by its file name);
* ``figures/*.png``: Figures 6-9 of the paper and a 2-D error comparison;
* ``experiment.json`` and ``report.md``: Tables I and II beside the paper's
  numbers, the configuration, the seed(s) and the run times.

Honesty rules
-------------
* Estimators receive a *blind* copy of each dataset (:func:`blind`): no
  ground truth, no simulator metadata, no list of injected faults.
* Every measured number comes from :func:`ivpose.evaluation.score.score` run on the
  result folders read back from disk (:func:`ivpose.io.results.read_results`)
  against the dataset folder read back from disk.
* The only constants are the paper's reference values (:data:`PAPER_TABLE1`,
  :data:`PAPER_TABLE2`, :data:`PAPER_FAULT_RATE`), labelled "paper".

Seed sweep: with ``seeds=N`` the whole experiment is repeated for seeds
``seed, seed + 1, ..., seed + N - 1`` (runs in parallel processes) and the
tables report the mean and the sample standard deviation over seeds.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ivpose.evaluation.score import Score, contains, score, summarize
from ivpose.io.dataset import json_ready, load_dataset, write_dataset
from ivpose.io.results import read_results, write_results
from ivpose.model.epoch import Epoch
from ivpose.model.flight import Dataset
from ivpose.sim.simulate import ALTITUDE_BOUNDS, simulate

if TYPE_CHECKING:  # pragma: no cover
    from rich.console import Console

    from ivpose.estimation.estimator import EstimatorConfig

# ----------------------------------------------------------------------------
# The paper's reference values (the only constants of the comparison)
# ----------------------------------------------------------------------------

#: Table I of the paper: yaw (deg) and 2-D horizontal (cm) absolute errors.
PAPER_TABLE1: dict[str, dict[str, dict[str, float]]] = {
    "ivpose": {
        "yaw_deg": {"mean": 0.45, "median": 0.34, "p95": 1.26, "max": 2.21},
        "err2d_cm": {"mean": 3.65, "median": 3.15, "p95": 7.76, "max": 11.89},
    },
    "ekf": {
        "yaw_deg": {"mean": 0.64, "median": 0.51, "p95": 1.60, "max": 5.03},
        "err2d_cm": {"mean": 5.10, "median": 4.33, "p95": 11.84, "max": 28.33},
    },
}
#: Fraction of image epochs with an empty solution set in the paper's flight.
PAPER_FAULT_RATE = 0.026
#: Fraction of the paper's tracking errors within the 4.5 px bound.
PAPER_TRACKING_WITHIN_BOUND = 0.98
#: Table II of the paper, by altitude bound (m).
PAPER_TABLE2: dict[float, dict[str, float]] = {
    0.001: dict(err2d_mean_cm=3.65, yaw_mean_deg=0.45, x_width_cm=54.2, y_width_cm=40.8,
                yaw_width_deg=10.9),
    0.01: dict(err2d_mean_cm=3.75, yaw_mean_deg=0.45, x_width_cm=55.9, y_width_cm=43.0,
               yaw_width_deg=11.3),
    0.05: dict(err2d_mean_cm=4.14, yaw_mean_deg=0.46, x_width_cm=59.8, y_width_cm=47.6,
               yaw_width_deg=12.1),
    0.1: dict(err2d_mean_cm=4.43, yaw_mean_deg=0.50, x_width_cm=61.8, y_width_cm=49.8,
              yaw_width_deg=12.6),
}  # fmt: skip

#: Methods of Table I, in display order.
METHODS = ("ivpose", "hybrid", "ekf", "pnp", "pnp-ransac")
#: Scenarios whose Table I the paper experiment also measures (other tracker error models).
ERROR_MODELS = ("paper-clean", "paper-correlated")
#: Methods whose epochs carry the guaranteed domain (the same domains, two estimates).
HULL_METHODS = ("ivpose", "hybrid")
METHOD_LABELS = {
    "ivpose": "ivpose centre",
    "hybrid": "ivpose hybrid",
    "ekf": "EKF",
    "pnp": "PnP",
    "pnp-ransac": "PnP-RANSAC",
}
#: Figure files, relative to the output folder.
FIGURES = {
    "fig6": "figures/fig6_tracking_error.png",
    "fig7": "figures/fig7_subpaving_t0.png",
    "fig8": "figures/fig8_bounds.png",
    "fig9": "figures/fig9_faults.png",
    "fig_errors": "figures/fig_errors.png",
}
#: Reference altitude bound (Table I, first column of Table II), metres.
REFERENCE_ALTITUDE = 0.001

TABLE1_STATS = ("mean", "median", "p95", "max")
TABLE2_KEYS = ("err2d_mean_cm", "yaw_mean_deg", "x_width_cm", "y_width_cm", "yaw_width_deg")


def altitude_label(bound: float) -> str:
    """``0.001 -> '1mm'``, ``0.05 -> '5cm'`` (folder names and table headers)."""
    mm = bound * 1000.0
    if mm < 10.0 or not float(mm / 10.0).is_integer():
        return f"{mm:g}mm"
    return f"{mm / 10.0:g}cm"


def run_name(method: str, altitude_bound: float) -> str:
    """Result folder name of a run: ``ivpose``, ``ekf``, ... or ``ivpose-alt5cm``."""
    if math.isclose(altitude_bound, REFERENCE_ALTITUDE):
        return method
    return f"{method}-alt{altitude_label(altitude_bound)}"


def dataset_name(altitude_bound: float) -> str:
    """Dataset folder name: ``dataset`` for the reference bound, else ``dataset-alt5cm``."""
    if math.isclose(altitude_bound, REFERENCE_ALTITUDE):
        return "dataset"
    return f"dataset-alt{altitude_label(altitude_bound)}"


# ----------------------------------------------------------------------------
# Running the estimators (no ground truth in here)
# ----------------------------------------------------------------------------


def blind(ds: Dataset) -> Dataset:
    """Copy of ``ds`` with everything an estimator must not see removed.

    Ground truth, simulator metadata and the list of injected faults are
    dropped; camera, landmarks, bounds and sensor streams are kept.
    """
    return dataclasses.replace(ds, groundtruth=None, extras={})


@dataclass
class RunOutput:
    """One estimator run over one dataset (what a worker process sends back)."""

    method: str
    seed: int
    altitude_bound: float
    epochs: list[Epoch]
    wall_time: float
    cpu_time: float = math.nan
    info: dict = field(default_factory=dict)
    #: The error-model scenario of the run ("": the experiment's own flights).
    scenario: str = ""


@dataclass
class _Task:
    kind: str  # "ivpose" or "baselines"
    seed: int
    altitude_bound: float
    dataset: Dataset  # blind
    config: Any = None  # EstimatorConfig for ivpose
    scenario: str = ""  # an error-model scenario ("": the experiment's own flights)


def default_config() -> EstimatorConfig:
    """The estimator settings of the experiment: :class:`EstimatorConfig` defaults."""
    from ivpose.estimation.estimator import EstimatorConfig

    return EstimatorConfig()


def run_ivpose(ds: Dataset, config: EstimatorConfig) -> RunOutput:
    """Localize a (blind) dataset with the interval estimator."""
    from ivpose.estimation.estimator import run_flight
    from ivpose.estimation.protection import add_protection_levels

    if ds.groundtruth is not None:
        raise ValueError("run_ivpose takes a blind dataset (see blind())")
    cpu0 = time.process_time()
    epochs, stats = run_flight(ds, config)
    add_protection_levels(epochs)
    cpu = time.process_time() - cpu0
    info = {"n_epochs": stats.n_epochs, "n_image": stats.n_image, "n_faults": stats.n_faults}
    return RunOutput("ivpose", -1, ds.bounds.altitude, epochs, stats.wall_time, cpu, info)


def run_baselines(ds: Dataset) -> list[RunOutput]:
    """EKF, PnP and PnP-RANSAC on a (blind) dataset, each timed."""
    from ivpose.baselines.ekf import run_ekf
    from ivpose.baselines.pnp import run_pnp

    if ds.groundtruth is not None:
        raise ValueError("run_baselines takes a blind dataset (see blind())")
    outs = []
    t0, cpu0 = time.perf_counter(), time.process_time()
    epochs = run_ekf(ds)
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    outs.append(RunOutput("ekf", -1, ds.bounds.altitude, epochs, wall, cpu))
    for name, ransac in (("pnp", False), ("pnp-ransac", True)):
        t0, cpu0 = time.perf_counter(), time.process_time()
        epochs, counts = run_pnp(ds, ransac=ransac)
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
        outs.append(RunOutput(name, -1, ds.bounds.altitude, epochs, wall, cpu, dict(counts)))
    return outs


#: Per-process: seconds spent warming up the compiled code (None: not yet).
_WARMUP: dict[str, float] = {}


def warm_up(config: EstimatorConfig, scenario: str = "paper") -> float:
    """Compile / load the Numba code once per process, outside the timed runs.

    Runs the estimator on the first half second of a simulated flight (no
    relation to the data being localized). Returns the seconds it took the
    first time, 0 afterwards.
    """
    if "ivpose" in _WARMUP:
        return 0.0
    from ivpose.estimation.estimator import run_flight

    t0 = time.perf_counter()
    run_flight(blind(simulate(scenario, seed=0, duration=0.5)), config)
    _WARMUP["ivpose"] = time.perf_counter() - t0
    return _WARMUP["ivpose"]


def run_hybrid_output(ds: Dataset, ivpose: RunOutput) -> RunOutput:
    """The hybrid estimate (:func:`ivpose.fusion.hybrid.run_hybrid`) on ivpose's domains.

    Its time is ivpose's plus the filter's.
    """
    from ivpose.estimation.protection import add_protection_levels
    from ivpose.fusion.hybrid import run_hybrid

    if ds.groundtruth is not None:
        raise ValueError("run_hybrid_output takes a blind dataset (see blind())")
    t0, cpu0 = time.perf_counter(), time.process_time()
    epochs = add_protection_levels(run_hybrid(ds, ivpose.epochs))
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    info = {"hybrid_wall_s": wall, "n_reinit": sum(e.extra.get("hybrid_reinit", 0) for e in epochs)}
    return RunOutput(
        "hybrid", -1, ds.bounds.altitude, epochs, ivpose.wall_time + wall,
        ivpose.cpu_time + cpu, info,
    )  # fmt: skip


def _work(task: _Task) -> list[RunOutput]:
    """Worker entry point (module level so that it pickles)."""
    if task.kind == "ivpose":
        warm = warm_up(task.config)
        outs = [run_ivpose(task.dataset, task.config)]
        outs[0].info["warmup_s"] = warm
        if math.isclose(task.altitude_bound, REFERENCE_ALTITUDE):
            outs.append(run_hybrid_output(task.dataset, outs[0]))
    else:
        outs = run_baselines(task.dataset)
    for out in outs:
        out.seed, out.altitude_bound, out.scenario = task.seed, task.altitude_bound, task.scenario
    return outs


def _baselines_available() -> str | None:
    """None if the baselines import, else the reason they do not."""
    try:
        import ivpose.baselines.ekf  # noqa: F401
        import ivpose.baselines.pnp  # noqa: F401
    except ImportError as exc:  # pragma: no cover - only while baselines are missing
        return str(exc)
    return None


def _execute(
    tasks: list[_Task], jobs: int, on_done: Callable[[list[RunOutput]], None]
) -> list[RunOutput]:
    """Run the tasks, in ``jobs`` spawned processes when ``jobs > 1``."""
    outputs: list[RunOutput] = []
    if jobs <= 1 or len(tasks) <= 1:
        for task in tasks:
            outs = _work(task)
            on_done(outs)
            outputs += outs
        return outputs
    # the platform's default start method (fork on Linux up to Python 3.13): scripts
    # calling this need the usual ``if __name__ == "__main__":`` guard elsewhere
    with ProcessPoolExecutor(max_workers=min(jobs, len(tasks))) as pool:
        futures = [pool.submit(_work, task) for task in tasks]
        for fut in as_completed(futures):
            outs = fut.result()
            on_done(outs)
            outputs += outs
    return outputs


# ----------------------------------------------------------------------------
# Scoring (the only place that reads ground truth)
# ----------------------------------------------------------------------------


def flight_duration(ds: Dataset) -> float:
    """Time between the first and the last frame (s)."""
    return float(ds.frame_t[-1] - ds.frame_t[0]) if ds.n_frames > 1 else 0.0


def _per(num: float, den: float) -> float | None:
    return num / den if den > 0 and math.isfinite(den) else None


def table1_row(sc: Score, run: RunOutput, duration: float) -> dict[str, Any]:
    """Table I entries of one method from its :class:`Score` (and its run times)."""
    return {
        "yaw_deg": dict(sc.yaw_deg),
        "err2d_cm": dict(sc.err2d_cm),
        "fault_rate": sc.fault_rate,
        "n_faults": sc.n_faults,
        "n_image": sc.n_image,
        "n_scored": sc.n_scored,
        "containment_rate": sc.containment_rate,
        "containment_rate_image": sc.containment_rate_image,
        "covariance": sc.covariance,
        "protection": sc.protection,
        "wall_time_s": run.wall_time,
        "cpu_time_s": run.cpu_time,
        "real_time_factor": _per(duration, run.wall_time),
        "real_time_factor_cpu": _per(duration, run.cpu_time),
    }


def table2_row(sc: Score, run: RunOutput) -> dict[str, Any]:
    """Table II entries (mean errors, mean x/y/yaw widths) of one ivpose run."""
    w = sc.mean_width

    def scaled(v: float | None, k: float) -> float | None:
        return None if v is None else v * k

    return {
        "err2d_mean_cm": sc.err2d_cm["mean"],
        "yaw_mean_deg": sc.yaw_deg["mean"],
        "x_width_cm": scaled(w["x"], 100.0),
        "y_width_cm": scaled(w["y"], 100.0),
        "yaw_width_deg": scaled(w["yaw"], 180.0 / math.pi),
        "fault_rate": sc.fault_rate,
        "containment_rate": sc.containment_rate,
        "wall_time_s": run.wall_time,
        "cpu_time_s": run.cpu_time,
    }


def tracking_errors(ds: Dataset) -> dict[str, np.ndarray]:
    """Per-detection tracking error against the reprojection of the true pose.

    Like the paper (Fig. 6), the reference pixel is the landmark (at its
    surveyed position) projected from the ground-truth pose.

    Returns
    -------
    dict
        ``t`` (n,), ``landmark_id`` (n,), ``du``, ``dv`` (n,) in pixels.
    """
    ts, lids, errs = [], [], []
    for i, (ids, uv) in enumerate(ds.detections):
        truth = ds.truth_at(float(ds.frame_t[i]))
        if truth is None or len(ids) == 0:
            continue
        pts = ds.landmark_map.positions(ids)
        errs.append(np.asarray(uv, float) - ds.camera.project(truth, pts))
        ts.append(np.full(len(ids), float(ds.frame_t[i])))
        lids.append(np.asarray(ids, np.int64))
    if not errs:
        e = np.empty(0)
        return {"t": e, "landmark_id": e.astype(np.int64), "du": e, "dv": e}
    err = np.concatenate(errs)
    return {
        "t": np.concatenate(ts),
        "landmark_id": np.concatenate(lids),
        "du": err[:, 0],
        "dv": err[:, 1],
    }


def fault_detection(ds: Dataset, epochs: Sequence[Epoch]) -> dict[str, Any]:
    """Detected faults (empty sets) against the injected out-of-bound detections.

    A frame is *faulty* when at least one of its detections is outside the
    pixel bound (``ds.extras["injected_faults"]``); a *burst* frame when one
    of them is a tracker failure burst.
    """
    injected = ds.extras.get("injected_faults", []) or []
    faulty = {int(f["frame"]) for f in injected}
    burst = {int(f["frame"]) for f in injected if f.get("kind") == "burst"}
    flagged = {int(e.frame) for e in epochs if e.kind == "image" and e.status == "fault"}
    n_frames = sum(e.kind == "image" for e in epochs)
    return {
        "n_frames": n_frames,
        "n_faulty_frames": len(faulty),
        "n_burst_frames": len(burst),
        "n_flagged": len(flagged),
        "n_detected": len(flagged & faulty),
        "n_burst_detected": len(flagged & burst),
        "n_missed": len(faulty - flagged),
        "n_false_alarms": len(flagged - faulty),
        "n_injected_detections": len(injected),
    }


def in_bound_containment(ds: Dataset, epochs: Sequence[Epoch]) -> dict[str, Any]:
    """Containment of the ``ok`` image epochs whose measurements all respected their bounds.

    The guarantee holds when every measurement used respects its bound. The
    domain of an image epoch depends on every frame since the last restart
    (a fault: the next image epoch starts from its own prior) through the
    prediction, so an epoch counts as *in bounds* when no frame since then,
    itself included, carries an injected out-of-bound detection
    (``ds.extras["injected_faults"]``; sensor rows are always in bounds in the
    simulator). Returns the counts and rates of both groups.
    """
    bad = {int(f["frame"]) for f in ds.extras.get("injected_faults", []) or []}
    tainted = False
    hits = {True: [0, 0], False: [0, 0]}  # in bounds -> [contained, scored]
    for e in sorted((e for e in epochs if e.kind == "image"), key=lambda e: e.t):
        if not e.ok:
            tainted = False
            continue
        tainted |= int(e.frame) in bad
        truth = ds.truth_at(e.t)
        if truth is None or e.lo is None:
            continue
        inside = contains(np.asarray(e.lo, float), np.asarray(e.hi, float), truth)
        hits[not tainted][0] += int(inside)
        hits[not tainted][1] += 1
    return {
        "n_in_bounds": hits[True][1],
        "containment_rate_in_bounds": _per(hits[True][0], hits[True][1]),
        "n_out_of_bounds": hits[False][1],
        "containment_rate_out_of_bounds": _per(hits[False][0], hits[False][1]),
    }


def write_and_score(
    out: Path, run: RunOutput, ds: Dataset, ds_dir: Path, config_meta: dict, rel: str
) -> Score:
    """Write a run's result folder ``out/rel``, read it back and score it.

    ``ds`` is the dataset as read back from ``ds_dir`` (ground truth included).
    """
    duration = flight_duration(ds)
    meta = {
        "method": run.method,
        "seed": run.seed,
        "altitude_bound_m": run.altitude_bound,
        "wall_time_s": run.wall_time,
        "cpu_time_s": run.cpu_time,
        "real_time_factor": _per(duration, run.wall_time),
        "dataset": str(ds_dir.relative_to(out)),
        **({"estimator": config_meta} if run.method in HULL_METHODS else {}),
        **({"info": run.info} if run.info else {}),
    }
    folder = out / rel
    write_results(
        folder, ds, run.epochs, summarize(ds, run.epochs, meta), trajectory_name=folder.name
    )
    return score(ds, read_results(folder))


def config_meta(config: EstimatorConfig) -> dict[str, Any]:
    """The estimator settings as JSON-ready values (angles also in degrees)."""
    eps = np.asarray(config.eps, float)
    return {
        "eps": [float(v) if math.isfinite(v) else None for v in eps],
        "eps_x_cm": 100.0 * float(eps[0]),
        "eps_y_cm": 100.0 * float(eps[1]),
        "eps_yaw_deg": math.degrees(float(eps[5])),
        "use_prediction": bool(config.use_prediction),
        "predict_rate_hz": float(config.predict_rate),
        "fault_policy": config.fault_policy,
        "max_boxes": int(config.max_boxes),
        "max_step_s": float(getattr(config, "max_step", float("nan"))),
    }


# ----------------------------------------------------------------------------
# Seed sweep statistics
# ----------------------------------------------------------------------------


def flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}} -> {"a.b": 1}``."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def unflatten(d: dict[str, Any]) -> dict:
    """Inverse of :func:`flatten`."""
    out: dict = {}
    for key, v in d.items():
        node = out
        *parents, last = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[last] = v
    return out


def mean_std(rows: Sequence[dict]) -> dict:
    """Mean and sample standard deviation (ddof=1) of each numeric leaf over ``rows``.

    Leaves that are None or non-finite in a row are left out of that
    leaf's statistics; ``n`` counts the rows used.
    """
    flat = [flatten(r) for r in rows]
    keys = list(dict.fromkeys(k for f in flat for k in f))
    out = {}
    for k in keys:
        vals = [
            float(f[k])
            for f in flat
            if isinstance(f.get(k), (int, float)) and math.isfinite(float(f[k]))
        ]
        if not vals:
            out[k] = {"mean": None, "std": None, "n": 0}
            continue
        arr = np.array(vals)
        std = float(arr.std(ddof=1)) if arr.size > 1 else None
        out[k] = {"mean": float(arr.mean()), "std": std, "n": int(arr.size)}
    return unflatten(out)


# ----------------------------------------------------------------------------
# The experiment
# ----------------------------------------------------------------------------


def _say(console: Console | None, text: str) -> None:
    if console is not None:
        console.print(text, markup=False, highlight=False)


def _seed_dirs(out: Path, seed: int, primary: int) -> tuple[str, str]:
    """Relative prefixes of the dataset and result folders of a seed."""
    if seed == primary:
        return "", "results"
    return f"seeds/seed{seed}/", f"seeds/seed{seed}/results"


def run_paper_experiment(
    out_dir: str | Path,
    seed: int = 0,
    duration: float | None = None,
    seeds: int = 1,
    jobs: int = 2,
    console: Console | None = None,
    *,
    scenario: str = "paper",
    altitude_bounds: Sequence[float] = ALTITUDE_BOUNDS,
    config: EstimatorConfig | None = None,
    error_models: Sequence[str] = ERROR_MODELS,
) -> dict:
    """Run section V of the paper and write datasets, results, figures and report.

    Parameters
    ----------
    out_dir : str or Path
        Output folder (created; files of a previous run are replaced).
    seed : int
        First (primary) seed: its runs get the figures and the result
        folders ``results/<name>/``.
    duration : float, optional
        Keep only the first ``duration`` seconds of the 77 s flight.
    seeds : int
        Number of seeds ``seed, seed + 1, ...``; with more than one, the
        tables also report the mean and standard deviation over seeds.
    jobs : int
        Worker processes (``1``: run everything in this process).
    console : rich.console.Console, optional
        Where to print progress and the tables (None: silent).
    scenario : str
        Simulator scenario (default ``"paper"``).
    altitude_bounds : sequence of float
        Altitude bounds of Table II (m); must contain 0.001 (Table I).
    config : EstimatorConfig, optional
        Estimator settings (default :func:`default_config`).
    error_models : sequence of str
        Scenarios whose Table I is measured beside the main one (primary
        seed, ±1 mm): by default the paper flight without outliers and with
        time-correlated tracker errors (:data:`ERROR_MODELS`); datasets and
        results under ``error-models/<scenario>/``.

    Returns
    -------
    dict
        Everything written to ``experiment.json``: configuration, paper
        values, measured tables per seed, seed-sweep statistics, fault
        detection, tracking statistics, figures, folders and timings.
    """
    t_start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if seeds < 1:
        raise ValueError("seeds must be >= 1")
    altitude_bounds = tuple(float(b) for b in altitude_bounds)
    if not any(math.isclose(b, REFERENCE_ALTITUDE) for b in altitude_bounds):
        raise ValueError("altitude_bounds must contain 0.001 (the Table I flight)")
    config = config or default_config()
    cmeta = config_meta(config)
    seed_list = [seed + k for k in range(seeds)]
    baselines_missing = _baselines_available()

    # 1. simulate and write every dataset (ground truth included: for the scorer)
    datasets: dict[tuple[int, float], Dataset] = {}
    ds_dirs: dict[tuple[int, float], Path] = {}
    for s in seed_list:
        prefix, _ = _seed_dirs(out, s, seed)
        for b in altitude_bounds:
            ds = simulate(scenario, seed=s, altitude_bound=b, duration=duration)
            datasets[s, b] = ds
            ds_dirs[s, b] = out / f"{prefix}{dataset_name(b)}"
            write_dataset(ds, ds_dirs[s, b])
    em_sets: dict[str, Dataset] = {}
    em_dirs: dict[str, Path] = {}
    for em in error_models:
        em_sets[em] = simulate(em, seed=seed, duration=duration)
        em_dirs[em] = out / "error-models" / em / "dataset"
        write_dataset(em_sets[em], em_dirs[em])
    ref = datasets[seed, REFERENCE_ALTITUDE]
    _say(
        console,
        f"simulated {len(datasets)} flight(s) ({scenario}, seeds {seed_list[0]}..{seed_list[-1]}, "
        f"altitude bounds {', '.join(altitude_label(b) for b in altitude_bounds)}): "
        f"{ref.n_frames} frames over {flight_duration(ref):.1f} s each",
    )

    # 2. run the estimators on blind copies, longest tasks first
    tasks = [
        _Task("ivpose", s, b, blind(datasets[s, b]), config)
        for s in seed_list
        for b in altitude_bounds
    ]
    if baselines_missing is None:
        tasks += [
            _Task("baselines", s, REFERENCE_ALTITUDE, blind(datasets[s, REFERENCE_ALTITUDE]))
            for s in seed_list
        ]
    else:
        _say(console, f"warning: baselines unavailable ({baselines_missing}); ivpose only")
    for em, ds_em in em_sets.items():
        tasks.append(_Task("ivpose", seed, REFERENCE_ALTITUDE, blind(ds_em), config, em))
        if baselines_missing is None:
            tasks.append(_Task("baselines", seed, REFERENCE_ALTITUDE, blind(ds_em), scenario=em))
    # 3. as each run comes back: write its result folder, read it back and score it
    #    (in this process, overlapping the runs still going on in the workers)
    table1: dict[int, dict[str, dict]] = {s: {} for s in seed_list}
    table2: dict[int, dict[str, dict]] = {s: {} for s in seed_list}
    folders: dict[str, str] = {}
    loaded: dict[tuple[int, float], Dataset] = {}
    by_key: dict[tuple[int, float, str], RunOutput] = {}
    em_table: dict[str, dict[str, dict]] = {em: {} for em in error_models}
    n_done = [0]

    def record_error_model(o: RunOutput) -> None:
        ds_em = load_dataset(em_dirs[o.scenario])
        rel = f"error-models/{o.scenario}/results/{o.method}"
        sc = write_and_score(out, o, ds_em, em_dirs[o.scenario], cmeta, rel)
        em_table[o.scenario][o.method] = table1_row(sc, o, flight_duration(ds_em))
        if o.method in HULL_METHODS:
            em_table[o.scenario][o.method].update(in_bound_containment(ds_em, o.epochs))

    def record(o: RunOutput) -> None:
        if o.scenario:
            record_error_model(o)
            return
        s, b = o.seed, o.altitude_bound
        by_key[s, b, o.method] = o
        if (s, b) not in loaded:
            loaded[s, b] = load_dataset(ds_dirs[s, b])
        name = run_name(o.method, b)
        rel = f"{_seed_dirs(out, s, seed)[1]}/{name}"
        sc = write_and_score(out, o, loaded[s, b], ds_dirs[s, b], cmeta, rel)
        if math.isclose(b, REFERENCE_ALTITUDE):
            table1[s][o.method] = table1_row(sc, o, flight_duration(loaded[s, b]))
            if o.method in HULL_METHODS:
                table1[s][o.method].update(in_bound_containment(loaded[s, b], o.epochs))
        if o.method == "ivpose":
            table2[s][altitude_label(b)] = {"altitude_bound_m": b, **table2_row(sc, o)}
        if s == seed:
            folders[name] = rel

    def on_done(outs: list[RunOutput]) -> None:
        n_done[0] += 1
        tag = f"[{n_done[0]}/{len(tasks)}]"
        for k, o in enumerate(outs):
            record(o)
            ds_o = em_sets[o.scenario] if o.scenario else datasets[o.seed, o.altitude_bound]
            rtf = flight_duration(ds_o) / max(o.wall_time, 1e-9)
            name = (
                f"{o.scenario}/{o.method}" if o.scenario else run_name(o.method, o.altitude_bound)
            )
            _say(
                console,
                f"{tag if k == 0 else ' ' * len(tag)} {name} "
                f"(seed {o.seed}): {len(o.epochs)} epochs in {o.wall_time:.1f} s wall, "
                f"{o.cpu_time:.1f} s CPU ({rtf:.1f}x real time); scored",
            )

    # compile / load the Numba code once here: forked workers inherit it (and Fig. 7 needs it)
    t_warm = time.perf_counter()
    warm_up(config, scenario)
    warm_s = time.perf_counter() - t_warm
    _say(console, f"compiled / loaded the interval code in {warm_s:.1f} s (not timed below)")
    _say(console, f"running {len(tasks)} task(s) on {max(1, min(jobs, len(tasks)))} process(es)")
    t_runs = time.perf_counter()
    outputs = _execute(tasks, jobs, on_done)
    runs_wall = time.perf_counter() - t_runs
    table1 = {s: {m: table1[s][m] for m in METHODS if m in table1[s]} for s in seed_list}
    table2 = {
        s: {altitude_label(b): table2[s][altitude_label(b)] for b in altitude_bounds}
        for s in seed_list
    }
    folders = {
        run_name(m, b): folders[run_name(m, b)]
        for m in METHODS
        for b in altitude_bounds
        if run_name(m, b) in folders
    }
    faults_by_seed = {
        s: fault_detection(
            datasets[s, REFERENCE_ALTITUDE], by_key[s, REFERENCE_ALTITUDE, "ivpose"].epochs
        )
        for s in seed_list
    }

    # 4. figures of the primary seed (the scorer's side: ground truth allowed)
    from ivpose.evaluation import figures

    ds_ref = loaded[seed, REFERENCE_ALTITUDE]
    runs_ref = {m: read_results(out / folders[m]) for m in METHODS if m in folders}
    track = tracking_errors(ds_ref)
    (out / "figures").mkdir(exist_ok=True)
    figures.fig_tracking_error(out / FIGURES["fig6"], track, ds_ref.bounds.pixel)
    paving = _paving_t0(blind(ds_ref), config)
    figures.fig_subpaving(
        out / FIGURES["fig7"], paving.lo, paving.hi, ds_ref.truth_at(float(ds_ref.frame_t[0]))
    )
    figures.fig_bounds(out / FIGURES["fig8"], ds_ref, runs_ref["ivpose"])
    injected = ds_ref.extras.get("injected_faults", []) or []
    figures.fig_faults(out / FIGURES["fig9"], ds_ref, runs_ref["ivpose"], injected, track)
    figures.fig_errors(
        out / FIGURES["fig_errors"], ds_ref, {METHOD_LABELS[m]: e for m, e in runs_ref.items()}
    )
    err_inf = np.maximum(np.abs(track["du"]), np.abs(track["dv"]))
    tracking = {
        "n_detections": int(err_inf.size),
        "within_bound": float(np.mean(err_inf <= ds_ref.bounds.pixel)) if err_inf.size else None,
        "max_px": float(err_inf.max()) if err_inf.size else None,
        "median_px": float(np.median(err_inf)) if err_inf.size else None,
    }
    frame0 = int(ds_ref.frame_ids[0])
    paving_info = {
        "frame": frame0,
        "injected_faults": [
            {"landmark_id": int(f["landmark_id"]), "error_px": float(f["error"])}
            for f in injected
            if int(f["frame"]) == frame0
        ],
        "n_boxes": paving.n_boxes,
        "hull_lo": paving.hull()[0].tolist() if paving.n_boxes else None,
        "hull_hi": paving.hull()[1].tolist() if paving.n_boxes else None,
        "contains_truth": bool(paving.contains(ds_ref.truth_at(float(ds_ref.frame_t[0]))))
        if paving.n_boxes
        else False,
    }

    # 5. tables, sweep statistics, report
    result: dict[str, Any] = {
        "experiment": "paper",
        "scenario": scenario,
        "seed": seed,
        "seeds": seed_list,
        "jobs": jobs,
        "duration_s": flight_duration(ref),
        "requested_duration_s": duration,
        "n_frames": int(ref.n_frames),
        "altitude_bounds_m": list(altitude_bounds),
        "bounds": dataclasses.asdict(ref.bounds),
        "config": cmeta,
        "baselines_missing": baselines_missing,
        "paper": {
            "table1": PAPER_TABLE1,
            "table2": {altitude_label(b): v for b, v in PAPER_TABLE2.items()},
            "fault_rate": PAPER_FAULT_RATE,
            "tracking_within_bound": PAPER_TRACKING_WITHIN_BOUND,
        },
        "table1": {str(s): table1[s] for s in seed_list},
        "table2": {str(s): table2[s] for s in seed_list},
        "error_models": {
            em: {m: em_table[em][m] for m in METHODS if m in em_table[em]} for em in error_models
        },
        "sweep": None,
        "tracking": tracking,
        "fault_detection": faults_by_seed[seed],
        "subpaving_t0": paving_info,
        "figures": dict(FIGURES),
        "results": folders,
        "datasets": {
            altitude_label(b): str(ds_dirs[seed, b].relative_to(out)) for b in altitude_bounds
        },
        "timing": {},
    }
    if seeds > 1:
        result["sweep"] = {
            "table1": mean_std([table1[s] for s in seed_list]),
            "table2": mean_std([table2[s] for s in seed_list]),
            "fault_detection": mean_std([faults_by_seed[s] for s in seed_list]),
        }
    total = time.perf_counter() - t_start
    result["timing"] = {
        "total_wall_s": total,
        "warmup_s": warm_s,
        "estimator_runs_wall_s": runs_wall,
        "runs": {
            f"{o.scenario + '/' if o.scenario else ''}{run_name(o.method, o.altitude_bound)}"
            f"@seed{o.seed}": {
                "wall_s": o.wall_time,
                "cpu_s": o.cpu_time,
                "warmup_s": o.info.get("warmup_s"),
            }
            for o in outputs
        },
    }
    from ivpose.evaluation import report

    result = json_ready(result)
    (out / "experiment.json").write_text(
        json.dumps(result, indent=2, allow_nan=False) + "\n", encoding="utf-8"
    )
    report.write_report(out / "report.md", result)
    if console is not None:
        report.print_tables(console, result)
        _say(console, f"wrote {out / 'report.md'} and {out / 'experiment.json'} ({total:.1f} s)")
    return result


def _paving_t0(ds: Dataset, config: EstimatorConfig):
    """The subpaving of the first image epoch, from its prior alone (Fig. 7).

    Solved with OuterSIVIA refined to ε everywhere (``mode="full"``), as in
    the paper's figure; the estimator's hull-directed paving leaves interior
    boxes unsplit and would not show the shape of the domain.
    """
    from ivpose.estimation.estimator import Estimator, FlightFeed
    from ivpose.estimation.frame import solve_frame

    ids, uv = ds.detections[0]
    t0 = float(ds.frame_t[0])
    est = Estimator.for_flight(ds, config)
    FlightFeed(ds, est).until(t0)
    lo, hi = est.prior(t0)
    pts = ds.landmark_map.positions(ids)
    return solve_frame(
        ds.camera, pts, uv, lo, hi, ds.bounds, eps=config.eps, max_boxes=config.max_boxes,
        mode="full",
    )  # fmt: skip
