"""Running a campaign on Dask: a local cluster or an existing scheduler, unchanged.

:func:`run_campaign` skips the tasks whose summary is complete, submits the
others (:func:`execute`, longest flights first; workers send back only a
small status dict), shows a rich progress bar, then aggregates and reports
(:mod:`ivpose.evaluation.campaign.report`).
"""

from __future__ import annotations

import logging
import os
import time
import traceback
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import yaml

from ivpose.evaluation.campaign.report import aggregate, print_report, write_report
from ivpose.evaluation.campaign.spec import CampaignSpec, Task
from ivpose.evaluation.campaign.task import read_summary, run_task, write_failure
from ivpose.io.output import FolderKind, check_output_folder
from ivpose.sim.simulate import PAPER_DURATION

if TYPE_CHECKING:  # pragma: no cover
    from distributed import Client
    from rich.console import Console

#: Format tag of ``DIR/campaign.yaml``, the marker of a campaign folder.
CAMPAIGN_FORMAT = "ivpose-campaign/1"
#: Default memory bound of one local worker (a 77 s task peaks at 0.3 GiB, imports included).
DEFAULT_MEMORY_LIMIT = "2GiB"


class CampaignError(RuntimeError):
    """The campaign could not run (no scheduler, no worker, ...)."""


# ----------------------------------------------------------------------------
# Running a campaign
# ----------------------------------------------------------------------------


@dataclass
class CampaignResult:
    """What :func:`run_campaign` did (the results themselves are on disk)."""

    out: Path
    n_tasks: int
    n_skipped: int  # complete from an earlier run
    n_ran: int
    n_ok: int  # valid summaries after this run
    n_failed: int
    n_missing: int
    wall_s: float
    cluster: str
    groups: list[dict]
    failures: list[dict]
    ran: list[str]  # ids of the tasks run this time
    report: Path
    csv: Path
    parquet: Path | None


@contextmanager
def open_client(
    scheduler: str | None = None,
    workers: int | None = None,
    memory_limit: str | float | None = DEFAULT_MEMORY_LIMIT,
    processes: bool = True,
    timeout: float = 60.0,
) -> Iterator[tuple[Client, str]]:
    """A Dask client: to ``scheduler`` (address or scheduler file), else a local cluster.

    The local cluster has ``workers`` (default: the cores) single-threaded
    worker processes on 127.0.0.1, each bounded to ``memory_limit`` (the
    nanny restarts a worker beyond it; its task is then reported failed),
    and no dashboard. Yields the client and a one-line description.
    """
    from distributed import Client, LocalCluster

    if scheduler is not None:
        kw = {"scheduler_file": scheduler} if Path(scheduler).is_file() else {"address": scheduler}
        try:
            client = Client(**kw, timeout=timeout)
        except (OSError, TimeoutError) as exc:
            raise CampaignError(
                f"cannot connect to the Dask scheduler {scheduler!r} ({exc}; likely cause: it is "
                "not running, or the address is not tcp://HOST:PORT)"
            ) from None
        with client:
            try:
                client.wait_for_workers(1, timeout=timeout)
            except TimeoutError:
                raise CampaignError(
                    f"no Dask worker joined the scheduler {scheduler!r} within {timeout:g} s "
                    "(start some with `dask worker ADDRESS`)"
                ) from None
            n = len(client.scheduler_info()["workers"])
            yield client, f"scheduler {client.scheduler.address} ({n} worker(s) at start)"
        return
    n = workers or os.cpu_count() or 1
    with (
        LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=processes,
            memory_limit=memory_limit if processes else 0,  # threads: this process's memory
            host="127.0.0.1" if processes else None,  # threads talk in-process (inproc://)
            dashboard_address=None,
            silence_logs=logging.ERROR,
        ) as cluster,
        Client(cluster) as client,
    ):
        kind = "processes" if processes else "threads"
        bound = f", {memory_limit} each" if processes and memory_limit else ""
        yield client, f"local cluster, {n} worker {kind}{bound}"


def _progress(console: Console | None, total: int):
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("[bold]campaign"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("failed {task.fields[failed]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        disable=console is None,
    )


def _say(console: Console | None, text: str) -> None:
    if console is not None:
        console.print(text, markup=False, highlight=False)


def execute(
    client: Client,
    tasks: Sequence[Task],
    out_dir: str | os.PathLike,
    on_done: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Submit the tasks (longest flights first) and collect their status dicts.

    A task whose worker died (memory limit, crash) comes back as a Dask
    error: it is recorded in its ``failure.json`` here, in the client.
    """
    from distributed import as_completed

    out = str(Path(out_dir).resolve())
    run = uuid.uuid4().hex[:8]
    by_key = {}
    futures = []
    for task in tasks:
        dur = task.params.duration
        priority = int(dur if dur is not None else PAPER_DURATION)
        fut = client.submit(run_task, task, out, key=f"ivpose-{task.id}-{run}", priority=priority)
        by_key[fut.key] = task
        futures.append(fut)
    statuses = []
    for fut in as_completed(futures):
        task = by_key[fut.key]
        if fut.status == "finished":
            status = fut.result()
        else:
            exc = fut.exception()
            error = f"{type(exc).__name__}: {exc}"
            tb = "".join(traceback.format_tb(fut.traceback())) + error
            write_failure(out, task, error, tb)
            status = {"task_id": task.id, "status": "failed", "error": error, "wall_s": None}
        fut.release()
        statuses.append(status)
        if on_done is not None:
            on_done(status)
    return statuses


def _is_campaign_yaml(path: Path) -> bool:
    """``campaign.yaml`` written by :func:`run_campaign` (its ``format`` key)."""
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return False
    return isinstance(doc, dict) and doc.get("format") == CAMPAIGN_FORMAT


#: ``ivpose campaign``: a folder with the ``campaign.yaml`` of an earlier run.
CAMPAIGN_FOLDER = FolderKind("campaign folder", "campaign.yaml", _is_campaign_yaml)


def _start_folder(out: Path, spec: CampaignSpec) -> None:
    """Create the campaign folder and write the resolved spec into it."""
    out.mkdir(parents=True, exist_ok=True)
    doc = {"format": CAMPAIGN_FORMAT, **spec.to_dict()}
    (out / "campaign.yaml").write_text(
        f"# resolved spec of {spec.source}\n" + yaml.safe_dump(doc, sort_keys=False),
        encoding="utf-8",
    )


def _compile_here(console: Console | None, params) -> None:
    """Compile the interval code once in this process before the local workers start.

    The workers then load it from Numba's on-disk cache (seconds) instead
    of each compiling it at the same time (minutes, on a first run).
    """
    from ivpose.estimation.estimator import needs_compiling
    from ivpose.evaluation.experiment import warm_up

    if needs_compiling():
        _say(console, "compiling the interval code (first run only, 1-3 minutes)...")
        warm_up(params.config())


def run_campaign(
    spec: CampaignSpec,
    out_dir: str | os.PathLike,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    memory_limit: str | float | None = DEFAULT_MEMORY_LIMIT,
    processes: bool = True,
    timeout: float = 60.0,
    console: Console | None = None,
) -> CampaignResult:
    """Run the campaign's incomplete tasks on Dask, then aggregate and report.

    Parameters
    ----------
    spec : CampaignSpec
        From :func:`load_spec`, :func:`parse_spec` or :func:`quick_spec`.
    out_dir : path-like
        Campaign folder; tasks with a valid summary there are skipped.
    scheduler : str, optional
        Address (``tcp://HOST:PORT``) or scheduler file of a running Dask
        cluster; default: a :class:`~distributed.LocalCluster`.
    workers, memory_limit, processes
        Local cluster only: worker count (default: the cores), memory bound
        per worker, processes (True) or threads in this process (False).
    timeout : float
        Seconds to wait for the scheduler to answer and for a first worker.
    console : rich.console.Console, optional
        Progress bar and tables (None: silent).

    Returns
    -------
    CampaignResult
    """
    t0 = time.perf_counter()
    tasks = spec.tasks()
    # an existing campaign folder is the normal case (resume); any other non-empty one is not
    out = check_output_folder(out_dir, CAMPAIGN_FOLDER, force=True, inputs=spec.datasets)
    todo = [t for t in tasks if read_summary(out, t) is None]
    n_skipped = len(tasks) - len(todo)
    _say(
        console,
        f"campaign {spec.name}: {len(tasks)} task(s), {n_skipped} complete, {len(todo)} to run",
    )
    cluster = "none (nothing to run)"
    statuses: list[dict] = []
    t_run = time.perf_counter()
    if todo and scheduler is None:
        _compile_here(console, todo[0].params)
    if todo:
        # the folder is created once the cluster is up: a bad address leaves nothing behind
        with open_client(scheduler, workers, memory_limit, processes, timeout) as (client, cluster):
            _say(console, f"running on {cluster}")
            _start_folder(out, spec)
            with _progress(console, len(todo)) as bar:
                job = bar.add_task("tasks", total=len(todo), failed=0)
                n_failed = [0]

                def on_done(status: dict) -> None:
                    n_failed[0] += status["status"] != "ok"
                    bar.update(job, advance=1, failed=n_failed[0])

                statuses = execute(client, todo, out, on_done)
    else:
        _start_folder(out, spec)
    run_s = time.perf_counter() - t_run
    agg = aggregate(out, tasks)
    wall = time.perf_counter() - t0
    n_ran = len(statuses)
    header = [
        f"Spec: `{spec.source}` (resolved in `campaign.yaml`). {len(tasks)} task(s): "
        f"{agg.n_ok} complete, {len(agg.failures)} failed, {len(agg.missing)} missing.",
        (
            f"This run: {n_ran} task(s) run, {n_skipped} skipped as complete; {run_s:.1f} s "
            f"(cluster start included) on {cluster} = {60.0 * n_ran / run_s:.1f} tasks/min."
            if n_ran
            else f"This run: nothing to run, {n_skipped} task(s) skipped as complete."
        ),
        "One row per task in `campaign.csv`"
        + (" and `campaign.parquet`" if agg.parquet else "")
        + "; result folders, `summary.json` and `failure.json` under `tasks/`.",
    ]
    write_report(out / "report.md", spec, agg, header)
    if console is not None:
        print_report(console, agg)
        _say(console, f"wrote {out / 'report.md'} and {agg.csv} ({wall:.1f} s)")
    return CampaignResult(
        out=out,
        n_tasks=len(tasks),
        n_skipped=n_skipped,
        n_ran=n_ran,
        n_ok=agg.n_ok,
        n_failed=len(agg.failures),
        n_missing=len(agg.missing),
        wall_s=wall,
        cluster=cluster,
        groups=[g.to_dict() for g in agg.groups],
        failures=agg.failures,
        ran=[s["task_id"] for s in statuses],
        report=out / "report.md",
        csv=agg.csv,
        parquet=agg.parquet,
    )
