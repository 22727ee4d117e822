"""``ivpose bench``: speed measured side by side, never asserted.

Three parts, each a function that prints a rich table and returns numbers:

* the interval core, ours vs codac per operation
  (:func:`ivpose.bench.interval.run_interval_bench`);
* one frame, ours vs a codac-built solver of the same CSP
  (:func:`ivpose.bench.frame.run_frame_bench`);
* the whole ``paper`` flight, as a real-time factor with and without
  prediction, with a profile of where the time goes (:func:`run_flight_bench`);
* the whole ``ivpose run`` process (start-up, loading, scoring and writing
  included) on the ``paper`` and ``distorted`` flights, as real-time factors
  next to the estimator loop's own (``meta.wall_time_s``), with CPU times
  (:func:`run_process_bench`).
"""

from __future__ import annotations

import cProfile
import io
import json
import os
import pstats
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

from ivpose.estimation.estimator import EstimatorConfig, run_flight
from ivpose.evaluation.score import score
from ivpose.sim.simulate import simulate


def _profile_top(fn, n: int = 12) -> tuple[object, str]:
    prof = cProfile.Profile()
    result = prof.runcall(fn)
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(n)
    return result, buf.getvalue()


def run_flight_bench(
    console: Console | None = None,
    scenario: str = "paper",
    seed: int = 0,
    duration: float | None = None,
    profile: bool = True,
) -> dict:
    """Wall time of a whole simulated flight, with and without prediction.

    Numba compilation is excluded (a short warm-up flight runs first). The
    real-time factor is flight duration / wall time on one core.
    """
    console = console or Console()
    ds = simulate(scenario, seed=seed, duration=duration)
    run_flight(simulate(scenario, seed=seed, duration=2.0), EstimatorConfig())  # warm-up
    flight_s = float(ds.frame_t[-1] - ds.frame_t[0])
    rows = {}
    for name, cfg in (
        ("with prediction", EstimatorConfig()),
        ("no prediction", EstimatorConfig(use_prediction=False, predict_rate=0)),
    ):
        t0 = time.perf_counter()
        epochs, stats = run_flight(ds, cfg)
        wall = time.perf_counter() - t0
        sc = score(ds, epochs)
        rows[name] = {
            "wall_s": wall,
            "real_time_factor": flight_s / wall,
            "ms_per_frame": 1e3 * wall / ds.n_frames,
            "epochs": stats.n_epochs,
            "faults": stats.n_faults,
            "width_x_cm": 100 * (sc.mean_width["x"] or float("nan")),
            "width_y_cm": 100 * (sc.mean_width["y"] or float("nan")),
            "width_yaw_deg": 57.29577951308232 * (sc.mean_width["yaw"] or float("nan")),
            "containment": sc.containment_rate,
        }
    table = Table(title=f"whole flight: {scenario} ({ds.n_frames} frames, {flight_s:.0f} s)")
    for col in ("run", "wall s", "x real time", "ms/frame", "epochs", "faults",
                "x cm", "y cm", "yaw deg", "containment"):  # fmt: skip
        table.add_column(col, justify="right")
    for name, r in rows.items():
        table.add_row(
            name,
            f"{r['wall_s']:.2f}",
            f"{r['real_time_factor']:.0f}",
            f"{r['ms_per_frame']:.2f}",
            str(r["epochs"]),
            str(r["faults"]),
            f"{r['width_x_cm']:.1f}",
            f"{r['width_y_cm']:.1f}",
            f"{r['width_yaw_deg']:.2f}",
            "-" if r["containment"] is None else f"{100 * r['containment']:.2f} %",
        )
    console.print(table)
    if profile:
        _, text = _profile_top(lambda: run_flight(ds, EstimatorConfig()))
        console.print("[bold]profile (with prediction), top functions by own time:[/bold]")
        console.print(text, markup=False, highlight=False)
    return rows


#: Real-time-factor targets (issue 13): estimator loop, whole process.
LOOP_TARGET = 100.0
PROCESS_TARGET = 40.0


def pin_to_one_core() -> int | None:
    """Run this process (and its children) on one core; return it (None if unsupported)."""
    try:
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
    except (AttributeError, OSError):
        return None
    return cpu


def _timed_run(args: list[str], env: dict[str, str] | None = None) -> tuple[float, float]:
    """Wall and CPU (user + system) seconds of one child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def _code_env(src: str | os.PathLike) -> dict[str, str]:
    """The environment of a child that imports ``ivpose`` from the source folder ``src``."""
    return {**os.environ, "PYTHONPATH": str(Path(src).resolve())}


#: What every ``ivpose run`` pays before its first epoch, as a child process of its own: the
#: interpreter, the imports of the run path, Numba's CPU target (set up when the first cached
#: kernel is loaded; it imports ``scipy.linalg`` for BLAS) and reading the dataset.
_STARTUP_CODE = """
import sys
import rich.progress
from ivpose.cli import app
from ivpose.estimation.estimator import run_flight
from ivpose.estimation.protection import add_protection_levels
from ivpose.evaluation.score import score, summarize
from ivpose.fusion.hybrid import run_hybrid
from ivpose.interval.rounding import add_down
from ivpose.io.dataset import load_dataset
from ivpose.io.results import write_results
add_down(1.0, 2.0)
load_dataset(sys.argv[1])
"""


def run_process_bench(
    console: Console | None = None,
    scenarios: tuple[str, ...] = ("paper", "distorted"),
    seed: int = 0,
    repeat: int = 2,
    duration: float | None = None,
    baseline: str | os.PathLike | None = None,
) -> dict:
    """Whole ``python -m ivpose run`` processes on simulated flights, as real-time factors.

    Each flight is written to a temporary dataset folder; one untimed run
    loads (or compiles) the Numba cache, then ``repeat`` timed runs; the best
    is kept. ``loop`` is the estimator loop (``meta.wall_time_s`` of
    ``summary.json``), ``process`` the whole command (interpreter start-up,
    imports, loading, warm-up, scoring, writing).

    ``start-up``: the CPU of a child that only starts the interpreter,
    imports what ``ivpose run`` imports, loads one cached kernel (which sets
    up Numba's CPU target) and reads the dataset (:data:`_STARTUP_CODE`):
    the part of the process that no change to the estimator can remove.
    ``hybrid``: ``meta.hybrid_wall_s`` (the default point estimate).

    ``baseline``: the source folder (``.../src``) of another version of
    ivpose, run the same way, its runs alternating with this version's
    (read the ratios on a shared machine); the table then shows both and
    the speed-up (before / after) of each figure.
    """
    from ivpose.io.dataset import write_dataset

    console = console or Console()
    codes = {"after": _code_env(Path(__file__).resolve().parents[2])}
    if baseline is not None:
        codes = {"before": _code_env(baseline), **codes}
    rows: dict = {}
    with tempfile.TemporaryDirectory(prefix="ivpose-bench-") as tmp:
        for name in scenarios:
            ds = simulate(name, seed=seed, duration=duration)
            folder = Path(tmp) / name
            write_dataset(ds, folder)
            flight_s = float(ds.frame_t[-1] - ds.frame_t[0])
            runs: dict[str, list] = {code: [] for code in codes}
            args = {
                code: [sys.executable, "-m", "ivpose", "run", str(folder), "--out",
                       str(Path(tmp) / f"{name}-{code}"), "--quiet", "--force"]
                for code in codes
            }  # fmt: skip
            startup = [sys.executable, "-c", _STARTUP_CODE, str(folder)]
            for code, env in codes.items():  # the Numba cache is loaded (or compiled), untimed
                _timed_run(args[code], env)
            for _ in range(repeat):
                for code, env in codes.items():
                    wall, cpu = _timed_run(args[code], env)
                    summary = Path(tmp) / f"{name}-{code}" / "summary.json"
                    meta = json.loads(summary.read_text())["meta"]
                    start = _timed_run(startup, env)[1]
                    runs[code].append(
                        (float(meta["wall_time_s"]), wall, cpu, start, meta["hybrid_wall_s"])
                    )
            for code in codes:
                loop, wall, cpu, start, hybrid = (min(r[i] for r in runs[code]) for i in range(5))
                rows[(name, code)] = {
                    "flight_s": flight_s,
                    "loop_s": loop,
                    "hybrid_s": hybrid,
                    "startup_cpu_s": start,
                    "startup_share": start * PROCESS_TARGET / flight_s,
                    "loop_rtf": flight_s / loop,
                    "process_s": wall,
                    "process_cpu_s": cpu,
                    "process_rtf": flight_s / wall,
                    "process_cpu_rtf": flight_s / cpu,
                }
    title = (f"ivpose run, whole process (python -m ivpose run, best of {repeat}, warm Numba "
             "cache; targets: loop 100x, process 40x real time)")  # fmt: skip
    table = Table(title=title)
    for col in ("flight", "code", "s", "loop s", "loop ×rt", "vs 100×", "hybrid s",
                "start-up cpu s", "of 40× budget", "process s", "cpu s", "process ×rt",
                "cpu ×rt", "vs 40×"):  # fmt: skip
        table.add_column(col, justify="right")
    for (name, code), r in rows.items():
        table.add_row(
            name, code, f"{r['flight_s']:.0f}", f"{r['loop_s']:.2f}", f"{r['loop_rtf']:.0f}",
            f"{r['loop_rtf'] / LOOP_TARGET:.2f}", f"{r['hybrid_s']:.2f}",
            f"{r['startup_cpu_s']:.2f}", f"{100 * r['startup_share']:.0f} %",
            f"{r['process_s']:.2f}", f"{r['process_cpu_s']:.2f}", f"{r['process_rtf']:.0f}",
            f"{r['process_cpu_rtf']:.0f}", f"{r['process_rtf'] / PROCESS_TARGET:.2f}",
        )  # fmt: skip
        if code == "after" and (name, "before") in rows:
            b = rows[(name, "before")]
            table.add_row(
                name, "speed-up", "", f"{b['loop_s'] / r['loop_s']:.2f}×", "", "",
                f"{b['hybrid_s'] / max(r['hybrid_s'], 1e-9):.2f}×", "", "",
                f"{b['process_s'] / r['process_s']:.2f}×",
                f"{b['process_cpu_s'] / r['process_cpu_s']:.2f}×", "", "", "",
            )  # fmt: skip
    console.print(table)
    return rows
