"""Command line interface: ``ivpose run|simulate|score|bench|experiment``.

Each command is a thin wrapper: the work is done by library functions so
that everything the CLI does is also scriptable from Python.
"""

from __future__ import annotations

import typer

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Guaranteed image-based UAV localization with interval methods.",
)


def _print_version(value: bool) -> None:
    if value:
        from ivpose import __version__

        typer.echo(f"ivpose {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: bool = typer.Option(
        False, "--version", callback=_print_version, is_eager=True, help="Print the version."
    ),
) -> None:
    """Guaranteed image-based UAV localization with interval methods."""


_FORCE_HELP = "Overwrite an existing {} (other folders are always refused)."


# --- simulate / score (owner: dataset, results, score, simulate) -------------


def _fail(exc: Exception) -> None:
    """Print ``exc`` in red on stderr and exit with code 2."""
    from rich.console import Console

    Console(stderr=True).print(f"error: {exc}", style="red", markup=False, highlight=False)
    raise typer.Exit(2)


@app.command("simulate")
def simulate_command(
    scenario: str = typer.Argument(..., help="paper, paper-clean, distorted or sparse."),
    out: str = typer.Option(..., "--out", help="Dataset folder to write."),
    seed: int = typer.Option(0, "--seed", help="Seed of every random draw."),
    altitude_bound: float | None = typer.Option(
        None, "--altitude-bound", help="Altitude bound in m (paper: 0.001, 0.01, 0.05, 0.1)."
    ),
    duration: float | None = typer.Option(
        None, "--duration", help="Keep only the first S seconds of the 77 s flight."
    ),
    images: bool = typer.Option(
        False, "--images", help="Also render the camera frames into OUT/images (PNG + index.csv)."
    ),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP.format("dataset folder")),
) -> None:
    """Simulate a flight and write it as a dataset folder."""
    from rich.console import Console

    from ivpose.dataset import write_dataset
    from ivpose.io.output import DATASET_FOLDER, check_output_folder
    from ivpose.simulate import simulate

    try:
        check_output_folder(out, DATASET_FOLDER, force=force)
        ds = simulate(scenario, seed=seed, altitude_bound=altitude_bound, duration=duration)
        write_dataset(ds, out)
    except ValueError as exc:  # DatasetError is a ValueError
        _fail(exc)
    n_det = sum(len(ids) for ids, _ in ds.detections)
    faults = ds.extras.get("injected_faults", [])
    Console().print(
        f"wrote {out}: scenario {scenario} (seed {seed}), {ds.n_frames} frames over "
        f"{ds.frame_t[-1]:.1f} s, {len(ds.landmark_ids)} landmarks, {n_det} detections, "
        f"{len(ds.velocity)} velocity rows, {len(faults)} injected out-of-bound detections",
        markup=False,
        highlight=False,
    )
    if images:
        _simulate_images(ds, out, seed)


@app.command("score")
def score_command(
    dataset: str = typer.Argument(..., help="Dataset folder."),
    result: str = typer.Argument(..., help="Result folder written by 'ivpose run'."),
) -> None:
    """Score a result folder against the dataset's ground truth."""
    from rich.console import Console

    from ivpose.dataset import load_dataset
    from ivpose.results import check_epochs, read_results
    from ivpose.score import score

    try:
        ds = load_dataset(dataset)
        epochs = read_results(result)
        check_epochs(ds, epochs)
    except ValueError as exc:
        _fail(exc)
    score(ds, epochs).print(Console())


# --- end simulate / score -----------------------------------------------------

# --- run (owner: estimator) ----------------------------------------------------


def _parse_eps(text: str | None):
    """``--eps "x,y,yaw_deg"`` -> the 6-vector of paving precisions."""
    import math

    from ivpose.paving import DEFAULT_EPS

    eps = DEFAULT_EPS.copy()
    if text is None:
        return eps
    try:
        parts = [float(p) for p in text.split(",")]
    except ValueError:
        parts = []
    if len(parts) != 3 or not all(math.isfinite(p) and p > 0 for p in parts):
        raise ValueError(
            f"--eps {text!r}: expected three positive numbers x_m,y_m,yaw_deg "
            "(e.g. --eps 0.02,0.02,0.5)"
        )
    eps[0], eps[1] = parts[0], parts[1]
    eps[5] = parts[2] * 3.141592653589793 / 180.0
    return eps


@app.command("run")
def run_command(
    dataset: str = typer.Argument(..., help="Dataset folder (docs/dataset-format.md)."),
    out: str = typer.Option(..., "--out", help="Result folder to write."),
    no_prediction: bool = typer.Option(
        False, "--no-prediction", help="Solve every image epoch from its prior alone."
    ),
    rate: float = typer.Option(50.0, "--rate", help="Rate of predict epochs between images (Hz)."),
    eps: str | None = typer.Option(
        None, "--eps", help='Paving precision "x_m,y_m,yaw_deg" (default "0.02,0.02,0.5").'
    ),
    fault_policy: str = typer.Option(
        "restart",
        "--fault-policy",
        help="restart (paper), retry (re-solve from the prior), relax (tolerate up to "
        "--q-max bad detections) or strict-prediction (docs/robustness.md).",
    ),
    q_max: int = typer.Option(2, "--q-max", help="Most detections relax may discard per frame."),
    hull_relax: float = typer.Option(
        1.0, "--hull-relax", help="1: exact hull at eps; 2: ~1.3x faster, hulls a few % wider."
    ),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP.format("result folder")),
) -> None:
    """Localize a flight: a guaranteed pose domain at every epoch."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from ivpose.dataset import load_dataset
    from ivpose.estimator import EstimatorConfig, check_run_size, run_flight
    from ivpose.io.output import RESULT_FOLDER, check_output_folder
    from ivpose.results import write_results

    console = Console()
    try:
        check_output_folder(out, RESULT_FOLDER, force=force, inputs=[dataset])
        ds = load_dataset(dataset)
        config = EstimatorConfig(
            eps=_parse_eps(eps),
            use_prediction=not no_prediction,
            predict_rate=0.0 if no_prediction else rate,
            fault_policy=fault_policy,
            q_max=q_max,
            hull_relax=hull_relax,
        )
        check_run_size(ds, config)
    except ValueError as exc:
        _fail(exc)
    warmup_s = _warm_up(console, config)
    columns = (
        TextColumn("[bold]localizing"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} frames"),
        TextColumn("{task.fields[rate]:.0f} epochs/s"),
        TextColumn("faults {task.fields[faults]}"),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=console, disable=quiet, transient=False) as progress:
        task = progress.add_task("run", total=ds.n_frames, rate=0.0, faults=0)
        import time

        start = time.perf_counter()

        def on_epoch(epoch, stats) -> None:
            if epoch.kind == "image":
                elapsed = max(time.perf_counter() - start, 1e-9)
                progress.update(
                    task,
                    completed=stats.n_image,
                    rate=stats.n_epochs / elapsed,
                    faults=stats.n_faults,
                )

        epochs, stats = run_flight(ds, config, on_epoch=on_epoch)
    duration = float(ds.frame_t[-1] - ds.frame_t[0]) if ds.n_frames > 1 else 0.0
    meta = {
        "wall_time_s": stats.wall_time,
        "real_time_factor": duration / stats.wall_time if stats.wall_time > 0 else None,
        "prediction": not no_prediction,
        "predict_rate_hz": config.predict_rate,
        "eps": config.eps.tolist(),
        "fault_policy": fault_policy,
        "warmup_s": warmup_s,
    }
    try:
        summary = write_results(out, ds, epochs, meta)
    except ValueError as exc:
        _fail(exc)
    _print_run_summary(console, out, ds, epochs, stats, duration)
    for warning in summary["warnings"]:
        console.print(f"warning: {warning}", style="yellow", markup=False, highlight=False)


def _warm_up(console, config) -> float:
    """Compile or load the Numba code before the timed loop; say so on a first run."""
    import time

    from ivpose.estimator import needs_compiling
    from ivpose.experiment import warm_up

    if needs_compiling():
        console.print(
            "compiling the interval code (first run only, 1-3 minutes; not timed)...",
            markup=False,
            highlight=False,
        )
    t0 = time.perf_counter()
    warm_up(config)
    return time.perf_counter() - t0


def _print_run_summary(console, out: str, ds, epochs, stats, duration: float) -> None:
    from ivpose.score import score

    rtf = duration / stats.wall_time if stats.wall_time > 0 else float("inf")
    console.print(
        f"wrote {out}: {stats.n_epochs} epochs ({stats.n_image} image), "
        f"{stats.n_faults} faults, {stats.wall_time:.2f} s wall = {rtf:.0f}x real time",
        markup=False,
        highlight=False,
    )
    score(ds, epochs).print(console)


# --- end run --------------------------------------------------------------------

# --- bench (owner: estimator) --------------------------------------------------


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
        from ivpose.interval.bench import run_interval_bench

        run_interval_bench(console)
    if part in ("all", "frame"):
        from ivpose.bench_frame import run_frame_bench

        run_frame_bench(console, n_frames=n_frames)
    if part in ("all", "flight"):
        from ivpose.bench import run_flight_bench

        run_flight_bench(console, duration=duration)


# --- end bench ------------------------------------------------------------------

# --- experiment (owner: experiment, figures, report) ----------------------------

experiment_app = typer.Typer(
    no_args_is_help=True, help="Reproduce the paper's experiments (tables, figures, report)."
)
app.add_typer(experiment_app, name="experiment")


@experiment_app.command("paper")
def experiment_paper_command(
    out: str = typer.Option(..., "--out", help="Output folder (report.md, figures, results)."),
    seed: int = typer.Option(0, "--seed", help="First seed of the simulated flight."),
    seeds: int = typer.Option(1, "--seeds", min=1, help="Seeds to run (mean ± std over them)."),
    duration: float | None = typer.Option(
        None, "--duration", help="Keep only the first S seconds of the 77 s flight."
    ),
    jobs: int = typer.Option(2, "--jobs", min=1, help="Worker processes."),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP.format("experiment folder")),
) -> None:
    """Section V of Kenmogne et al. 2017: Tables I, II and Figures 6-9, side by side."""
    from rich.console import Console

    from ivpose.experiment import run_paper_experiment
    from ivpose.io.output import PAPER_EXPERIMENT_FOLDER, check_output_folder

    console = Console()
    if not console.is_terminal:  # piped (e.g. make demo | tee): room for the tables
        console = Console(width=140)
    try:
        check_output_folder(out, PAPER_EXPERIMENT_FOLDER, force=force)
        run_paper_experiment(
            out, seed=seed, duration=duration, seeds=seeds, jobs=jobs, console=console
        )
    except ValueError as exc:
        _fail(exc)


# --- end experiment -------------------------------------------------------------

# --- experiment robustness (owner: robust) ---------------------------------------


@experiment_app.command("robustness")
def experiment_robustness_command(
    out: str = typer.Option(..., "--out", help="Output folder (robustness.md, results)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the simulated flights."),
    duration: float | None = typer.Option(
        None, "--duration", help="Keep only the first S seconds of the 77 s flights."
    ),
    q_max: int = typer.Option(
        2, "--q-max", min=0, help="Most faulty detections per frame the relaxed policies accept."
    ),
    jobs: int = typer.Option(2, "--jobs", min=1, help="Worker processes."),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP.format("experiment folder")),
) -> None:
    """Fault policies (restart, retry, relax, strict-prediction) on paper and paper-hard."""
    from rich.console import Console

    from ivpose.io.output import ROBUSTNESS_EXPERIMENT_FOLDER, check_output_folder
    from ivpose.robustness_experiment import run_robustness_experiment

    console = Console()
    if not console.is_terminal:  # piped: room for the tables
        console = Console(width=180)
    try:
        check_output_folder(out, ROBUSTNESS_EXPERIMENT_FOLDER, force=force)
        run_robustness_experiment(
            out, seed=seed, duration=duration, q_max=q_max, jobs=jobs, console=console
        )
    except ValueError as exc:
        _fail(exc)


# --- end experiment robustness ----------------------------------------------------


# --- track (owner: render, vision, track) ----------------------------------------


def _simulate_images(ds, out: str, seed: int) -> None:
    """``ivpose simulate --images``: render the frames into ``OUT/images``."""
    from pathlib import Path

    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from ivpose.render import write_flight_images

    console = Console()
    folder = Path(out) / "images"
    columns = (
        TextColumn("[bold]rendering"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
    )
    try:
        with Progress(*columns, TimeElapsedColumn(), console=console, transient=True) as bar:
            task = bar.add_task("render", total=ds.n_frames)
            n = write_flight_images(
                ds, folder, seed=seed, on_frame=lambda k, _: bar.update(task, completed=k)
            )
    except (ValueError, OSError) as exc:
        _fail(exc)
    console.print(f"wrote {folder}: {n} frames (PNG) + index.csv", markup=False, highlight=False)


@app.command("track")
def track_command(
    frames: str = typer.Argument(..., help="Frames folder with index.csv (e.g. DIR/images)."),
    dataset: str = typer.Option(
        ..., "--dataset", help="Dataset folder; detections.csv is replaced."
    ),
    fig: str | None = typer.Option(
        None, "--fig", help="Also write the tracking-error figure (paper's Fig. 6) to this PNG."
    ),
    skip_bad_images: bool = typer.Option(
        False, "--skip-bad-images", help="A missing/corrupt image gives no detection (counted)."
    ),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing --fig file."),
) -> None:
    """Detect the squares in the frames, associate them, write DIR/detections.csv."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from ivpose.dataset import load_dataset
    from ivpose.io.output import check_output_file
    from ivpose.track import error_quantiles, fig_detector_error, track, tracking_errors

    console = Console()
    try:
        if fig is not None:
            check_output_file(fig, force=force, inputs=[dataset], option="--fig")
        n_frames = load_dataset(dataset).n_frames
    except ValueError as exc:
        _fail(exc)
    columns = (
        TextColumn("[bold]tracking"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} frames"),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=console, disable=quiet, transient=True) as bar:
        task = bar.add_task("track", total=n_frames)
        try:
            result = track(
                frames, dataset, skip_bad_images=skip_bad_images,
                on_frame=lambda rec: bar.advance(task),
            )  # fmt: skip
        except ValueError as exc:  # DatasetError, TrackError
            _fail(exc)
    s = result.summary()
    methods = ", ".join(f"{k} {v}" for k, v in sorted(s["methods"].items()))
    lines = [
        f"wrote {dataset}/detections.csv: {s['frames']} frames, {s['squares']} squares, "
        f"{s['assigned']} assigned, {s['ambiguous']} ambiguous and {s['outside']} outside every "
        f"box (dropped), {s['faults']} faults, {s['bad_images']} bad images",
        f"association: {methods}; {s['solver_calls']} consistency checks",
        f"per frame: read {1e3 * s['time_read_per_frame']:.1f} ms, "
        f"detect {1e3 * s['time_detect_per_frame']:.1f} ms, associate "
        f"{1e3 * s['time_associate_per_frame']:.1f} ms, estimator "
        f"{1e3 * s['time_update_per_frame']:.1f} ms (vision share {100 * s['vision_share']:.0f} %,"
        f" {s['real_time_factor_total']:.2f}x real time)",
    ]
    errors = tracking_errors(result)
    if errors is not None and len(errors["du"]):
        q = error_quantiles(errors, result.dataset.bounds.pixel)
        lines.append(
            f"vs ground truth: max(|du|,|dv|) median {q['median']:.2f} px, 90 % {q['q90']:.2f}, "
            f"98 % {q['q98']:.2f}, max {q['max']:.2f}; {100 * q['within_bound']:.1f} % within "
            f"{result.dataset.bounds.pixel:g} px; {q['wrong']} wrong associations"
        )
    if fig is not None:
        path = fig_detector_error(fig, result)
        lines.append(f"wrote {path}" if path else "no ground truth: no figure")
    for line in lines:
        console.print(line, markup=False, highlight=False)


# --- end track --------------------------------------------------------------------


def main() -> None:  # pragma: no cover - entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
