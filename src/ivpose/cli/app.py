"""What every command shares: the Typer app, the error exit, the --force help."""

from __future__ import annotations

import typer

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Guaranteed image-based UAV localization with interval methods.",
)

#: Help of every command's ``--force``.
FORCE_HELP = "Overwrite an existing {} (other folders are always refused)."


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


def fail(exc: Exception) -> None:
    """Print ``exc`` in red on stderr and exit with code 2."""
    from rich.console import Console

    Console(stderr=True).print(f"error: {exc}", style="red", markup=False, highlight=False)
    raise typer.Exit(2)


def compile_notice(console) -> None:
    """Say so on ``console`` when the interval code must be compiled first (a first run)."""
    from ivpose.estimation.estimator import needs_compiling

    if needs_compiling():
        console.print(
            "compiling the interval code (first run only, 1-3 minutes; not timed)...",
            markup=False,
            highlight=False,
        )
