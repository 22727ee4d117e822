"""``ivpose import rosbag|camera``: real flights in (ROS bags, camera calibration files).

The module is ``import_`` because ``import`` is a Python keyword; the command is ``import``.
"""

from __future__ import annotations

import typer

from ivpose.cli.app import FORCE_HELP, app, fail

import_app = typer.Typer(
    no_args_is_help=True, help="Bring real flights in: ROS bags and camera calibration files."
)
app.add_typer(import_app, name="import")

_TOPIC_HELP = "Default: the one topic of type {}; 'none' leaves it out."


@import_app.command("rosbag")
def import_rosbag_command(
    bag: str = typer.Argument(..., help="ROS 1 .bag file or ROS 2 bag folder (sqlite3, mcap)."),
    base: str = typer.Option(
        ..., "--base", help="BASE.yaml: landmarks, bounds, camera mounting (docs/import.md)."
    ),
    out: str = typer.Option(..., "--out", help="Dataset folder to create (with images/)."),
    image_topic: str | None = typer.Option(
        None, "--image-topic", help="sensor_msgs/Image (mono8, bgr8, rgb8) or CompressedImage."
    ),
    camera_info_topic: str | None = typer.Option(
        None, "--camera-info-topic", help=_TOPIC_HELP.format("sensor_msgs/CameraInfo")
    ),
    imu_topic: str | None = typer.Option(None, "--imu-topic", help="sensor_msgs/Imu (attitude)."),
    altitude_topic: str | None = typer.Option(
        None, "--altitude-topic", help="geometry_msgs/PointStamped (z) or sensor_msgs/Range."
    ),
    velocity_topic: str | None = typer.Option(
        None, "--velocity-topic", help="geometry_msgs/TwistStamped in the body frame."
    ),
    groundtruth_topic: str | None = typer.Option(
        None, "--groundtruth-topic", help=_TOPIC_HELP.format("geometry_msgs/PoseStamped")
    ),
    drop_uncovered_frames: bool = typer.Option(
        False, "--drop-uncovered-frames", help="Drop frames without sensor rows (default: refuse)."
    ),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
    force: bool = typer.Option(False, "--force", help=FORCE_HELP.format("dataset folder")),
) -> None:
    """A ROS bag -> a dataset folder with images (then: ivpose track, ivpose run)."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from ivpose.io.rosbag import import_rosbag

    console = Console()
    topics = {
        "image": image_topic,
        "camera_info": camera_info_topic,
        "imu": imu_topic,
        "altitude": altitude_topic,
        "velocity": velocity_topic,
        "groundtruth": groundtruth_topic,
    }
    columns = (
        TextColumn("[bold]importing"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} messages, {task.fields[frames]} frames"),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=console, disable=quiet, transient=True) as bar:
        task = bar.add_task("import", total=None, frames=0)

        def on_progress(done: int, total: int, frames: int) -> None:
            bar.update(task, completed=done, total=total, frames=frames)

        try:
            rep = import_rosbag(
                bag, base, out, topics, drop_uncovered_frames=drop_uncovered_frames,
                force=force, on_progress=on_progress,
            )  # fmt: skip
        except (ValueError, OSError) as exc:  # BagImportError, OutputError are ValueErrors
            fail(exc)
    rows = ", ".join(f"{k} {v}" for k, v in rep.rows.items())
    used = ", ".join(f"{k} {v}" for k, v in rep.topics.items() if v is not None)
    lines = [
        f"wrote {out}: {rep.n_frames} frames over {rep.duration:.2f} s, rows: {rows}; "
        f"{rep.n_messages} messages in {rep.seconds:.2f} s ({rep.frames_per_second:.0f} frames/s)",
        f"topics: {used}; t = 0 at header stamp {rep.origin_ns} ns ({rep.clock} clock)",
    ]
    for line in lines:
        console.print(line, markup=False, highlight=False)
    for warning in rep.warnings:
        console.print(f"warning: {warning}", style="yellow", markup=False, highlight=False)
    console.print(f"next: ivpose track {out}/images --dataset {out}", markup=False, highlight=False)


@import_app.command("camera")
def import_camera_command(
    file: str = typer.Argument(
        ..., help="OpenCV FileStorage YAML/XML, ROS camera_info YAML or Kalibr camchain YAML."
    ),
    out: str | None = typer.Option(None, "--out", help="Write the block here (default: stdout)."),
    camera: str | None = typer.Option(
        None, "--camera", help="Kalibr: which camera (cam0, ...); default the only one."
    ),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing --out file."),
) -> None:
    """A calibration file -> the dataset.yaml camera: block (intrinsics, distortion)."""
    from rich.console import Console

    from ivpose.io.calibration import import_camera

    try:
        text = import_camera(file, out, camera, force=force)
    except (ValueError, OSError) as exc:  # CalibrationError, OutputError are ValueErrors
        fail(exc)
    if out is None:
        typer.echo(text, nl=False)
        return
    Console(stderr=True).print(
        f"wrote {out}: add the camera's mounting (T_robot_camera) before use",
        markup=False, highlight=False,
    )  # fmt: skip
