"""``ivpose score``: a result folder against the dataset's ground truth."""

from __future__ import annotations

import typer

from ivpose.cli.app import app, fail


@app.command("score")
def score_command(
    dataset: str = typer.Argument(..., help="Dataset folder."),
    result: str = typer.Argument(..., help="Result folder written by 'ivpose run'."),
) -> None:
    """Score a result folder against the dataset's ground truth."""
    from rich.console import Console

    from ivpose.evaluation.score import score
    from ivpose.io.dataset import load_dataset
    from ivpose.io.results import check_epochs, read_results

    try:
        ds = load_dataset(dataset)
        epochs = read_results(result)
        check_epochs(ds, epochs)
    except ValueError as exc:
        fail(exc)
    score(ds, epochs).print(Console())
