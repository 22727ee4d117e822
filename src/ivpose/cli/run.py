"""``ivpose run``: guaranteed pose domains of a dataset, written as a result folder."""

from __future__ import annotations

from typing import Annotated

import typer

from ivpose.cli.app import FORCE_HELP, app, compile_notice, fail
from ivpose.fusion import Estimate


def _parse_eps(text: str | None):
    """``--eps "x,y,yaw_deg"`` -> the 6-vector of paving precisions."""
    import math

    from ivpose.sets.paving import DEFAULT_EPS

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
        "--q-max bad detections), strict-prediction, guard (every frame also tolerates one "
        "undetected bad detection: keeps the truth, domains wider) or guard-narrow (guard's "
        "domain carried, the strict one reported); docs/robustness.md says which to use when.",
    ),
    q_max: int = typer.Option(
        2, "--q-max", help="Most detections the q-relaxed policies may discard per frame."
    ),
    hull_relax: float = typer.Option(
        1.0, "--hull-relax", help="1: exact hull at eps; 2: ~1.3x faster, hulls a few % wider."
    ),
    estimate: Annotated[
        Estimate,
        typer.Option(
            "--estimate",
            help="Point estimate in x..yaw: hybrid (the EKF kept inside the guaranteed domain, "
            "smoothed over the flight; the centre goes to centre_* columns), hybrid-causal (the "
            "same filter, not smoothed: what a live system has) or centre (the domain's centre).",
        ),
    ] = Estimate.HYBRID,
    eps_rel: float | None = typer.Option(
        None, "--eps-rel", help="Relative paving precision: min(eps, EPS_REL x hull width)."
    ),
    shave: int | None = typer.Option(
        None, "--shave", help="Slices shaved off each final extreme box per face (0: off)."
    ),
    rel_tol: float | None = typer.Option(
        None,
        "--rel-tol",
        help="Fixpoint threshold of the frame contractor: sweeps stop when no coordinate "
        "shrinks by more than this fraction of its width (default 0.2).",
    ),
    lp: bool = typer.Option(
        False,
        "--lp",
        help="LP contraction of the hull's faces: hulls within ~10 % of the "
        "feasible set; off by default (docs/solver.md: narrower domains miss the truth more "
        "often after undetected outliers).",
    ),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
    force: bool = typer.Option(False, "--force", help=FORCE_HELP.format("result folder")),
) -> None:
    """Localize a flight: a guaranteed pose domain at every epoch."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from ivpose.estimation.estimator import EstimatorConfig, check_run_size, run_flight
    from ivpose.estimation.protection import add_protection_levels
    from ivpose.evaluation.score import score, summarize
    from ivpose.io.dataset import load_dataset
    from ivpose.io.output import RESULT_FOLDER, check_output_folder
    from ivpose.io.results import write_results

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
            **({} if eps_rel is None else {"eps_rel": eps_rel}),
            **({} if shave is None else {"shave": shave}),
            **({} if rel_tol is None else {"rel_tol": rel_tol}),
            lp=lp,
        )
        check_run_size(ds, config)
    except ValueError as exc:
        fail(exc)
    warmup_s = _warm_up(console, config, distorted=ds.camera.has_distortion)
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
    hybrid_s = 0.0
    if estimate is not Estimate.CENTRE:
        from ivpose.fusion.hybrid import run_hybrid

        t_h = time.perf_counter()
        epochs = run_hybrid(ds, epochs, smooth=estimate is Estimate.HYBRID)
        hybrid_s = time.perf_counter() - t_h
    add_protection_levels(epochs)
    duration = float(ds.frame_t[-1] - ds.frame_t[0]) if ds.n_frames > 1 else 0.0
    meta = {
        "wall_time_s": stats.wall_time,
        "real_time_factor": duration / stats.wall_time if stats.wall_time > 0 else None,
        "prediction": not no_prediction,
        "predict_rate_hz": config.predict_rate,
        "eps": config.eps.tolist(),
        "fault_policy": fault_policy,
        "estimate": str(estimate),
        "hybrid_wall_s": hybrid_s,
        "eps_rel": config.eps_rel,
        "shave": config.shave,
        "rel_tol": config.rel_tol,
        "lp": config.lp,
        "warmup_s": warmup_s,
    }
    try:
        scores = score(ds, epochs)
        summary = write_results(out, ds, epochs, summarize(ds, epochs, meta, scores))
    except ValueError as exc:
        fail(exc)
    _print_run_summary(console, out, scores, stats, duration)
    for warning in summary["warnings"]:
        console.print(f"warning: {warning}", style="yellow", markup=False, highlight=False)


def _warm_up(console, config, distorted: bool = False) -> float:
    """Compile or load the Numba code before the timed loop; say so on a first run.

    A camera with distortion also needs the undistortion kernels: the warm-up
    flight is then the ``distorted`` scenario (which runs every kernel of the
    ``paper`` one too), so that they are not compiled inside the timed loop.
    """
    import time

    from ivpose.evaluation.experiment import warm_up

    compile_notice(console)
    t0 = time.perf_counter()
    warm_up(config, scenario="distorted" if distorted else "paper")
    return time.perf_counter() - t0


def _print_run_summary(console, out: str, scores, stats, duration: float) -> None:
    rtf = duration / stats.wall_time if stats.wall_time > 0 else float("inf")
    console.print(
        f"wrote {out}: {stats.n_epochs} epochs ({stats.n_image} image), "
        f"{stats.n_faults} faults, {stats.wall_time:.2f} s wall = {rtf:.0f}x real time",
        markup=False,
        highlight=False,
    )
    scores.print(console)
