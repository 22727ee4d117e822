"""``ivpose bench --part process``: the whole-process figures and the start-up floor."""

from __future__ import annotations

import io

from rich.console import Console

from ivpose.bench.flight import run_process_bench


def test_process_bench_reports_the_start_up_floor_below_the_whole_process() -> None:
    out = io.StringIO()
    rows = run_process_bench(
        Console(file=out, width=250), scenarios=("paper",), repeat=1, duration=1.0
    )
    r = rows[("paper", "after")]
    assert 0.0 < r["loop_s"] < r["process_s"]
    assert 0.0 <= r["hybrid_s"] < r["process_s"]
    # the floor is a part of the process: interpreter, imports, Numba's target, the dataset
    assert 0.0 < r["startup_cpu_s"] < r["process_cpu_s"]
    assert abs(r["startup_share"] - r["startup_cpu_s"] * 40.0 / r["flight_s"]) < 1e-12
    assert "start-up cpu s" in out.getvalue()
