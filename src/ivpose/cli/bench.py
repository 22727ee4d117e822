"""``ivpose bench``: the benchmarks, side by side with codac."""

from __future__ import annotations

import typer

from ivpose.cli.app import app


@app.command("bench")
def bench_command(
    part: str = typer.Option("all", "--part", help="all, interval, frame or flight."),
    n_frames: int = typer.Option(20, "--frames", help="Frames for the frame benchmark."),
    duration: float | None = typer.Option(
        None, "--duration", help="Flight benchmark: only the first S seconds."
    ),
) -> None:
    """Benchmarks, measured side by side in one run (ours vs codac)."""
    from rich.console import Console

    console = Console(width=max(Console().width, 130))  # wide tables stay readable
    if part not in ("all", "interval", "frame", "flight"):
        raise typer.BadParameter("--part must be all, interval, frame or flight")
    if part in ("all", "interval"):
        from ivpose.bench.interval import run_interval_bench

        run_interval_bench(console)
    if part in ("all", "frame"):
        from ivpose.bench.frame import run_frame_bench

        run_frame_bench(console, n_frames=n_frames)
    if part in ("all", "flight"):
        from ivpose.bench.flight import run_flight_bench

        run_flight_bench(console, duration=duration)
