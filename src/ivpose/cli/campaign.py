"""``ivpose campaign``: Monte-Carlo campaigns on Dask (docs/campaign.md)."""

from __future__ import annotations

import typer

from ivpose.cli.app import app, fail


@app.command("campaign")
def campaign_command(
    spec: str | None = typer.Argument(
        None, help="Campaign spec (YAML, docs/campaign.md); or the quick form --scenario."
    ),
    out: str = typer.Option(..., "--out", help="Campaign folder; complete tasks are skipped."),
    scenario: str | None = typer.Option(None, "--scenario", help="Quick form: the scenario."),
    seeds: int | None = typer.Option(None, "--seeds", min=1, help="Quick form: N seeds."),
    first_seed: int | None = typer.Option(
        None, "--first-seed", min=0, help="Quick form: the first seed (default 0)."
    ),
    duration: float | None = typer.Option(
        None, "--duration", help="Quick form: only the first S seconds of the 77 s flight."
    ),
    no_baselines: bool = typer.Option(
        False, "--no-baselines", help="Quick form: ivpose only (no EKF, no PnP)."
    ),
    scheduler: str | None = typer.Option(
        None, "--scheduler", help="Dask scheduler address or file (default: a local cluster)."
    ),
    workers: int | None = typer.Option(
        None, "--workers", min=1, help="Local cluster: worker processes (default: the cores)."
    ),
    memory_limit: str | None = typer.Option(
        None, "--memory-limit", help="Local cluster: memory bound per worker (default 2GiB)."
    ),
) -> None:
    """Monte-Carlo campaign on Dask: containment, faults, errors with 95 % intervals."""
    from rich.console import Console

    from ivpose.evaluation.campaign import CampaignError, load_spec, quick_spec, run_campaign

    console = Console()
    if not console.is_terminal:  # piped: room for the tables
        console = Console(width=180)
    quick = (seeds, first_seed, duration)
    try:
        if (spec is None) == (scenario is None):
            raise ValueError("give a SPEC file or --scenario (the quick form), not both")
        if spec is not None and (no_baselines or any(v is not None for v in quick)):
            raise ValueError(
                "--seeds, --first-seed, --duration and --no-baselines belong to the quick form"
            )
        if scheduler is not None and (workers is not None or memory_limit is not None):
            raise ValueError("--workers and --memory-limit set up the local cluster only")
        campaign = (
            load_spec(spec)
            if spec is not None
            else quick_spec(scenario, seeds or 1, duration, first_seed or 0, not no_baselines)
        )
        local = {} if memory_limit is None else {"memory_limit": memory_limit}
        result = run_campaign(
            campaign, out, scheduler=scheduler, workers=workers, console=console, **local
        )
    except (ValueError, CampaignError) as exc:  # CampaignSpecError is a ValueError
        fail(exc)
    if result.n_failed or result.n_missing:
        raise typer.Exit(1)
