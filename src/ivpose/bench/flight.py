"""``ivpose bench``: speed measured side by side, never asserted.

Three parts, each a function that prints a rich table and returns numbers:

* the interval core, ours vs codac per operation
  (:func:`ivpose.bench.interval.run_interval_bench`);
* one frame, ours vs a codac-built solver of the same CSP
  (:func:`ivpose.bench.frame.run_frame_bench`);
* the whole ``paper`` flight, as a real-time factor with and without
  prediction, with a profile of where the time goes (:func:`run_flight_bench`).
"""

from __future__ import annotations

import cProfile
import io
import pstats
import time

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
