"""``ivpose experiment paper|robustness``: the paper's tables and figures, the policies."""

from __future__ import annotations

import typer

from ivpose.cli.app import FORCE_HELP, app, fail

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
    force: bool = typer.Option(False, "--force", help=FORCE_HELP.format("experiment folder")),
) -> None:
    """Section V of Kenmogne et al. 2017: Tables I, II and Figures 6-9, side by side."""
    from rich.console import Console

    from ivpose.evaluation.experiment import run_paper_experiment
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
        fail(exc)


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
    force: bool = typer.Option(False, "--force", help=FORCE_HELP.format("experiment folder")),
) -> None:
    """Every fault policy on the paper, paper-hard and paper-clean flights."""
    from rich.console import Console

    from ivpose.evaluation.robustness import run_robustness_experiment
    from ivpose.io.output import ROBUSTNESS_EXPERIMENT_FOLDER, check_output_folder

    console = Console()
    if not console.is_terminal:  # piped: room for the tables
        console = Console(width=180)
    try:
        check_output_folder(out, ROBUSTNESS_EXPERIMENT_FOLDER, force=force)
        run_robustness_experiment(
            out, seed=seed, duration=duration, q_max=q_max, jobs=jobs, console=console
        )
    except ValueError as exc:
        fail(exc)
