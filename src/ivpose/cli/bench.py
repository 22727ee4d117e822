"""``ivpose bench``: the benchmarks, side by side with codac."""

from __future__ import annotations

from pathlib import Path

import typer

from ivpose.cli.app import app


@app.command("bench")
def bench_command(
    part: str = typer.Option(
        "all", "--part", help="all, interval, frame, flight, process or tightness."
    ),
    n_frames: int = typer.Option(20, "--frames", help="Frames for the frame benchmark."),
    duration: float | None = typer.Option(
        None, "--duration", help="Flight benchmark: only the first S seconds."
    ),
    baseline: str | None = typer.Option(
        None,
        "--baseline",
        help="Process benchmark: also run the ivpose in this source folder (another "
        "checkout's src/), alternating, and print the speed-ups.",
    ),
    repeat: int = typer.Option(2, "--repeat", help="Process benchmark: timed runs per code."),
) -> None:
    """Benchmarks, measured side by side in one run (ours vs codac)."""
    from rich.console import Console

    console = Console(width=max(Console().width, 170))  # wide tables stay readable
    from ivpose.bench.flight import pin_to_one_core

    parts = ("all", "interval", "frame", "flight", "process", "tightness")
    if part not in parts:
        raise typer.BadParameter(f"--part must be one of {', '.join(parts)}")
    cpu = pin_to_one_core()
    console.print(f"pinned to core {cpu}" if cpu is not None else "not pinned (no affinity)")
    if part in ("all", "interval"):
        from ivpose.bench.interval import run_interval_bench

        run_interval_bench(console)
    if part in ("all", "frame"):
        from ivpose.bench.frame import run_frame_bench

        run_frame_bench(console, n_frames=n_frames)
    if part in ("all", "flight"):
        from ivpose.bench.flight import run_flight_bench

        run_flight_bench(console, duration=duration)
    if part in ("all", "process"):
        from ivpose.bench.flight import run_process_bench

        if baseline is not None and not (Path(baseline) / "ivpose" / "__init__.py").is_file():
            raise typer.BadParameter(f"--baseline {baseline}: no ivpose/__init__.py in it")
        run_process_bench(console, duration=duration, baseline=baseline, repeat=repeat)
    if part in ("all", "tightness"):
        from ivpose.bench.tightness import run_tightness_bench

        run_tightness_bench(console, n_frames=n_frames)
