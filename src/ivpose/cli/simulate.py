"""``ivpose simulate``: a scenario's flight as a dataset folder (and its rendered frames)."""

from __future__ import annotations

import typer

from ivpose.cli.app import FORCE_HELP, app, fail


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
    markers: str | None = typer.Option(
        None,
        "--markers",
        help="aruco or apriltag: fiducial markers (DICT_4X4_50, DICT_APRILTAG_36h11) instead of "
        "white squares; the landmarks are their corners.",
    ),
    force: bool = typer.Option(False, "--force", help=FORCE_HELP.format("dataset folder")),
) -> None:
    """Simulate a flight and write it as a dataset folder."""
    from rich.console import Console

    from ivpose.io.dataset import write_dataset
    from ivpose.io.output import DATASET_FOLDER, check_output_folder
    from ivpose.sim.simulate import simulate

    try:
        check_output_folder(out, DATASET_FOLDER, force=force)
        ds = simulate(
            scenario, seed=seed, altitude_bound=altitude_bound, duration=duration, markers=markers
        )
        write_dataset(ds, out)
    except ValueError as exc:  # DatasetError is a ValueError
        fail(exc)
    n_det = sum(len(ids) for ids, _ in ds.detections)
    faults = ds.extras.get("injected_faults", [])
    marker_text = ""
    if ds.markers is not None:
        marker_text = f" (corners of {len(ds.markers.markers)} {ds.markers.dictionary} markers)"
    Console().print(
        f"wrote {out}: scenario {scenario} (seed {seed}), {ds.n_frames} frames over "
        f"{ds.frame_t[-1]:.1f} s, {len(ds.landmark_ids)} landmarks{marker_text}, "
        f"{n_det} detections, "
        f"{len(ds.velocity)} velocity rows, {len(faults)} injected out-of-bound detections",
        markup=False,
        highlight=False,
    )
    if images:
        _simulate_images(ds, out, seed)


def _simulate_images(ds, out: str, seed: int) -> None:
    """``ivpose simulate --images``: render the frames into ``OUT/images``."""
    from pathlib import Path

    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from ivpose.sim.render import write_flight_images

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
        fail(exc)
    console.print(f"wrote {folder}: {n} frames (PNG) + index.csv", markup=False, highlight=False)
