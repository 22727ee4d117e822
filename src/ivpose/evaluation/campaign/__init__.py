"""Monte-Carlo campaigns on Dask: scenarios x seeds x parameter grids, with intervals.

A campaign is a list of independent *tasks*, one per flight and setting
(:mod:`~ivpose.evaluation.campaign.spec`). Each task
(:mod:`~ivpose.evaluation.campaign.task`) simulates (or reads) a flight,
localizes it with ivpose and the EKF and PnP baselines, scores the result
folders it wrote and read back, and writes ``DIR/tasks/<label>-<id>/``:

* ``ivpose/``, ``ekf/``, ``pnp/``, ``pnp-ransac/``: result folders
  (:func:`ivpose.io.results.write_results`), and ``dataset/`` with
  ``keep_datasets: true``;
* ``summary.json``: one row of parameters and scores, written atomically
  *last*, so that a folder with a valid summary is complete;
* ``failure.json`` instead when the task raised: its parameters and the
  traceback (the campaign goes on).

The task id is a hash of the task's parameters: re-running a campaign into
the same ``DIR`` skips every task whose summary is valid for the same
parameters (resume after an interruption, or extend a grid). Workers send
back only a small status dict; :mod:`~ivpose.evaluation.campaign.report`
streams the summaries from disk into ``DIR/campaign.csv`` (and
``campaign.parquet``) and ``DIR/report.md``: containment, fault and
missed-fault rates with Clopper-Pearson 95 % intervals, widths, errors, EKF
±3σ containment and run times.

Tasks run on ``dask.distributed`` (:mod:`~ivpose.evaluation.campaign.run`):
a :class:`~distributed.LocalCluster` (one single-threaded worker process per
core, memory bounded per worker) unless a scheduler address is given, in
which case the campaign runs unchanged on that cluster. The workers and the
client must share ``DIR``.
"""

from __future__ import annotations

from ivpose.evaluation.campaign.report import Proportion, aggregate, clopper_pearson
from ivpose.evaluation.campaign.run import (
    DEFAULT_MEMORY_LIMIT,
    CampaignError,
    CampaignResult,
    open_client,
    run_campaign,
)
from ivpose.evaluation.campaign.spec import (
    CampaignSpec,
    CampaignSpecError,
    Task,
    TaskParams,
    load_spec,
    parse_spec,
    quick_spec,
)
from ivpose.evaluation.campaign.task import COLUMNS, read_failure, read_summary, run_task

__all__ = [
    "COLUMNS",
    "DEFAULT_MEMORY_LIMIT",
    "CampaignError",
    "CampaignResult",
    "CampaignSpec",
    "CampaignSpecError",
    "Proportion",
    "Task",
    "TaskParams",
    "aggregate",
    "clopper_pearson",
    "load_spec",
    "open_client",
    "parse_spec",
    "quick_spec",
    "read_failure",
    "read_summary",
    "run_campaign",
    "run_task",
]
