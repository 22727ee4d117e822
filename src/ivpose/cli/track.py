"""``ivpose track``: camera frames to ``detections.csv``."""

from __future__ import annotations

import typer

from ivpose.cli.app import app, compile_notice, fail

#: Rejected markers listed one by one in the summary (the rest are counted).
MAX_REPORTED = 10


@app.command("track")
def track_command(
    frames: str = typer.Argument(..., help="Frames folder with index.csv (e.g. DIR/images)."),
    dataset: str = typer.Option(
        ..., "--dataset", help="Dataset folder; detections.csv is written (or replaced)."
    ),
    fig: str | None = typer.Option(
        None, "--fig", help="Also write the tracking-error figure (paper's Fig. 6) to this PNG."
    ),
    skip_bad_images: bool = typer.Option(
        False, "--skip-bad-images", help="A missing/corrupt image gives no detection (counted)."
    ),
    detector: str = typer.Option(
        "squares",
        "--detector",
        help="squares (white squares, guaranteed association) or aruco (the dataset's fiducial "
        "markers, dictionary from dataset.yaml, checked against the domain).",
    ),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing --fig file."),
) -> None:
    """Detect the squares (or markers) in the frames, associate them, write DIR/detections.csv."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from ivpose.evaluation.tracking import detection_errors, error_quantiles, fig_detector_error
    from ivpose.io.dataset import load_dataset
    from ivpose.io.output import check_output_file
    from ivpose.vision.track import DETECTORS, track

    console = Console()
    if detector not in DETECTORS:
        fail(ValueError(f"--detector {detector!r}: choose from {', '.join(DETECTORS)}"))
    try:
        if fig is not None:
            check_output_file(fig, force=force, inputs=[dataset], option="--fig")
        n_frames = load_dataset(dataset, require_detections=False).n_frames
    except ValueError as exc:
        fail(exc)
    compile_notice(console)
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
                on_frame=lambda rec: bar.advance(task), kind=detector,
            )  # fmt: skip
        except ValueError as exc:  # DatasetError, ImageError
            fail(exc)
    s = result.summary()
    methods = ", ".join(f"{k} {v}" for k, v in sorted(s["methods"].items()))
    lines = [
        f"wrote {dataset}/detections.csv: {s['frames']} frames, {s['squares']} squares, "
        f"{s['assigned']} assigned, {s['ambiguous']} ambiguous and {s['outside']} outside every "
        f"box (dropped), {s['faults']} faults, {s['bad_images']} bad images",
        f"association: {methods}; {s['solver_calls']} consistency checks",
    ]
    if detector == "aruco":
        lines = [
            f"wrote {dataset}/detections.csv: {s['frames']} frames, {s['markers']} markers found, "
            f"{s['corners']} corners used; not used: {s['unknown_markers']} unknown ids, "
            f"{s['duplicate_markers']} duplicate ids, {s['faulty_markers']} refused by the "
            f"domain check; {s['faults']} faults, {s['bad_images']} bad images",
        ]
        lines += [
            f"  frame {r['frame']} (t={r['t']:.3f}): marker {r['marker_id']} {r['reason']}: "
            f"{r['detail']}"
            for r in result.rejections[:MAX_REPORTED]
        ]
        if len(result.rejections) > MAX_REPORTED:
            lines.append(f"  ... {len(result.rejections) - MAX_REPORTED} more")
    lines += [
        f"per frame: read {1e3 * s['time_read_per_frame']:.1f} ms, "
        f"detect {1e3 * s['time_detect_per_frame']:.1f} ms, associate "
        f"{1e3 * s['time_associate_per_frame']:.1f} ms, estimator "
        f"{1e3 * s['time_update_per_frame']:.1f} ms (vision share {100 * s['vision_share']:.0f} %,"
        f" {s['real_time_factor_total']:.2f}x real time)",
    ]
    errors = detection_errors(result.dataset)
    if errors is not None and len(errors["du"]):
        q = error_quantiles(errors, result.dataset.bounds.pixel)
        lines.append(
            f"vs ground truth: max(|du|,|dv|) median {q['median']:.2f} px, 90 % {q['q90']:.2f}, "
            f"98 % {q['q98']:.2f}, max {q['max']:.2f}; {100 * q['within_bound']:.1f} % within "
            f"{result.dataset.bounds.pixel:g} px; {q['wrong']} wrong associations"
        )
    if fig is not None:
        path = fig_detector_error(fig, result.dataset)
        lines.append(f"wrote {path}" if path else "no ground truth: no figure")
    for line in lines:
        console.print(line, markup=False, highlight=False)
