"""Campaign statistics and report, streamed from the task summaries on disk.

:func:`aggregate` reads ``tasks/*/summary.json`` one at a time into
``campaign.csv`` (and ``campaign.parquet``) and per-setting
:class:`GroupStats`; :func:`write_report` and :func:`print_report` show
them: containment, fault, missed-fault and false-alarm rates and the EKF
±3σ containment with Clopper-Pearson 95 % intervals, widths, errors and run
times per flight.
"""

from __future__ import annotations

import json
import os
import uuid
from collections import Counter, defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ivpose.evaluation.campaign.spec import GRID_KEYS, CampaignSpec, Task, TaskParams
from ivpose.evaluation.campaign.task import (
    COLUMN_NAMES,
    COLUMNS,
    FAILURE,
    FLOAT,
    INT,
    STR,
    read_failure,
    read_summary,
)
from ivpose.io.dataset import fmt_float, json_ready

if TYPE_CHECKING:  # pragma: no cover
    from rich.console import Console


# ----------------------------------------------------------------------------
# Statistics
# ----------------------------------------------------------------------------


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper-Pearson) confidence interval of a binomial proportion ``k / n``.

    The bounds are beta quantiles: ``B(a/2; k, n-k+1)`` and
    ``B(1-a/2; k+1, n-k)``, with 0 and 1 at ``k = 0`` and ``k = n``: the
    textbook form, two ``scipy.stats.beta.ppf`` calls (the tests check it
    against ``scipy.stats.binomtest(k, n).proportion_ci(method="exact")``).
    """
    from scipy.stats import beta

    if not (n > 0 and 0 <= k <= n):
        raise ValueError(f"need 0 <= k <= n and n > 0, got k={k}, n={n}")
    alpha = 1.0 - level
    lo = 0.0 if k == 0 else float(beta.ppf(alpha / 2.0, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1.0 - alpha / 2.0, k + 1, n - k))
    return lo, hi


@dataclass
class Proportion:
    """``k`` successes out of ``n`` with its Clopper-Pearson 95 % interval."""

    k: int
    n: int

    @property
    def rate(self) -> float | None:
        return self.k / self.n if self.n else None

    @property
    def interval(self) -> tuple[float, float] | None:
        return clopper_pearson(self.k, self.n) if self.n else None

    def to_dict(self) -> dict[str, Any]:
        return {"k": self.k, "n": self.n, "rate": self.rate, "ci95": self.interval}

    def text(self) -> str:
        """``99.95 % [99.90, 99.98]`` (percent), ``-`` when ``n = 0``."""
        if not self.n:
            return "-"
        lo, hi = self.interval
        return f"{_pct(self.rate)} % [{_pct(lo)}, {_pct(hi)}]"


def _pct(x: float) -> str:
    """Percent with 2 decimals, more when that would print 0 or 100 for a value strictly between."""
    for digits in range(2, 7):
        text = f"{100.0 * x:.{digits}f}"
        if 0.0 < x < 1.0 and float(text) in (0.0, 100.0):
            continue
        break
    return "100" if x == 1.0 else ("0" if x == 0.0 else text)


#: Integer columns summed over a group's flights.
_COUNTS = tuple(n for n, kind in COLUMNS if kind == INT and n not in ("seed", "n_landmarks"))
_VALUES = tuple(n for n, kind in COLUMNS if kind == FLOAT)


@dataclass
class GroupStats:
    """Statistics of the flights of one setting (every parameter but the seed)."""

    params: dict[str, Any]
    flights: int = 0
    flights_checked: int = 0  # flights with at least one containment check
    flights_contained: int = 0  # ... whose every checked epoch contains the truth
    counts: Counter = field(default_factory=Counter)
    values: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))

    def add(self, row: dict[str, Any]) -> None:
        self.flights += 1
        for name in _COUNTS:
            self.counts[name] += row[name] or 0
        for name in _VALUES:
            if row[name] is not None:
                self.values[name].append(float(row[name]))
        if row["ivpose_n_checked"]:
            self.flights_checked += 1
            self.flights_contained += row["ivpose_n_contained"] == row["ivpose_n_checked"]

    def mean(self, name: str) -> float | None:
        v = self.values.get(name)
        return float(np.mean(v)) if v else None

    def max(self, name: str) -> float | None:
        v = self.values.get(name)
        return float(np.max(v)) if v else None

    def proportions(self) -> dict[str, Proportion]:
        c = self.counts
        return {
            "containment": Proportion(c["ivpose_n_contained"], c["ivpose_n_checked"]),
            "containment_image": Proportion(
                c["ivpose_n_contained_image"], c["ivpose_n_checked_image"]
            ),
            "flights_contained": Proportion(self.flights_contained, self.flights_checked),
            "fault_rate": Proportion(c["ivpose_n_faults"], c["ivpose_n_image"]),
            "missed_faults": Proportion(c["ivpose_n_missed"], c["n_faulty_frames"]),
            "false_alarms": Proportion(
                c["ivpose_n_false_alarms"], c["ivpose_n_image"] - c["n_faulty_frames"]
            ),
            "ekf_3sigma": Proportion(c["ekf_n_in_3sigma"], c["ekf_n_3sigma"]),
        }

    def to_dict(self) -> dict[str, Any]:
        """Everything the report shows, JSON-ready."""
        flight_s, ivpose_s = sum(self.values["flight_s"]), sum(self.values["ivpose_wall_s"])
        return json_ready(
            {
                "params": self.params,
                "flights": self.flights,
                **{k: p.to_dict() for k, p in self.proportions().items()},
                "mean": {n: self.mean(n) for n in _VALUES},
                "max": {n: self.max(n) for n in _VALUES},
                "real_time_factor": flight_s / ivpose_s if ivpose_s > 0 else None,
            }
        )


def group_key(p: TaskParams) -> tuple:
    """Tasks of one setting: every parameter but the seed (dataset folders pooled)."""
    d = p.to_dict()
    d.pop("seed")
    d["dataset"] = "datasets" if d.pop("dataset") is not None else None
    return tuple(json.dumps(d[k]) for k in sorted(d))


# ----------------------------------------------------------------------------
# Aggregation (streamed from the summaries on disk)
# ----------------------------------------------------------------------------


def _csv_text(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return fmt_float(value)
    return str(value)


@dataclass
class Aggregate:
    """What :func:`aggregate` found on disk."""

    groups: list[GroupStats]
    n_ok: int
    failures: list[dict]
    missing: list[Task]
    csv: Path
    parquet: Path | None


def _parquet_writer(path: Path):
    """A :class:`pyarrow.parquet.ParquetWriter` with the campaign schema, or None."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None, None
    types = {STR: pa.string(), INT: pa.int64(), FLOAT: pa.float64()}
    schema = pa.schema([(name, types[kind]) for name, kind in COLUMNS])
    return pq.ParquetWriter(path, schema), lambda rows: pa.Table.from_pylist(rows, schema=schema)


def aggregate(out_dir: str | os.PathLike, tasks: Sequence[Task], batch: int = 512) -> Aggregate:
    """Stream every task's summary into ``campaign.csv`` (+ Parquet) and group statistics.

    Rows are read one at a time from ``DIR/tasks/*/summary.json`` (in task
    order) and written out at once; only the per-group statistics stay in
    memory. Tasks without a valid summary are listed as failures (with
    their ``failure.json``) or as missing.
    """
    import csv

    out = Path(out_dir)
    csv_path, pq_path = out / "campaign.csv", out / "campaign.parquet"
    tmp_csv = out / f".campaign.csv.{uuid.uuid4().hex[:8]}.tmp"
    tmp_pq = out / f".campaign.parquet.{uuid.uuid4().hex[:8]}.tmp"
    groups: dict[tuple, GroupStats] = {}
    failures: list[dict] = []
    missing: list[Task] = []
    n_ok = 0
    writer_pq, to_table = _parquet_writer(tmp_pq)
    pending: list[dict] = []
    try:
        with tmp_csv.open("w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh, lineterminator="\n")
            writer.writerow(COLUMN_NAMES)
            for task in tasks:
                doc = read_summary(out, task)
                if doc is None:
                    fail = read_failure(out, task)
                    (failures.append(fail) if fail is not None else missing.append(task))
                    continue
                row = doc["row"]
                n_ok += 1
                writer.writerow([_csv_text(row[c]) for c in COLUMN_NAMES])
                key = group_key(task.params)
                if key not in groups:
                    groups[key] = GroupStats(_group_params(task.params))
                groups[key].add(row)
                if writer_pq is not None:
                    pending.append(row)
                    if len(pending) >= batch:
                        writer_pq.write_table(to_table(pending))
                        pending.clear()
        if writer_pq is not None:
            if pending:
                writer_pq.write_table(to_table(pending))
            writer_pq.close()
            writer_pq = None
            os.replace(tmp_pq, pq_path)
        os.replace(tmp_csv, csv_path)
    finally:
        if writer_pq is not None:
            writer_pq.close()
        tmp_csv.unlink(missing_ok=True)
        tmp_pq.unlink(missing_ok=True)
    parquet = pq_path if to_table is not None else None
    return Aggregate(list(groups.values()), n_ok, failures, missing, csv_path, parquet)


def _group_params(p: TaskParams) -> dict[str, Any]:
    d = p.to_dict()
    d.pop("seed")
    if d.pop("dataset") is not None:
        d["scenario"] = "datasets"
    return d


# ----------------------------------------------------------------------------
# The report
# ----------------------------------------------------------------------------


def _labels(groups: Sequence[GroupStats]) -> list[str]:
    """Short names of the settings: the scenario plus every parameter that varies."""
    keys = [
        k
        for k in (*GRID_KEYS, "baselines")
        if len({json.dumps(g.params.get(k)) for g in groups}) > 1
    ]
    out = []
    for g in groups:
        parts = [str(g.params["scenario"])]
        for k in keys:
            v = g.params.get(k)
            if k == "eps" and v is not None:
                v = "/".join(f"{x:g}" for x in v)
            parts.append(f"{k}={'default' if v is None else v}")
        out.append(" ".join(parts))
    return out


def _num(v: float | None, digits: int = 2) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def report_tables(groups: Sequence[GroupStats]) -> list[tuple[str, list[str], list[list[str]]]]:
    """The report's tables: ``(title, header, rows)``, one row per setting."""
    labels = _labels(groups)
    integrity, ekf, accuracy, timing = [], [], [], []
    for label, g in zip(labels, groups, strict=True):
        p = g.proportions()
        integrity.append(
            [
                label,
                str(g.flights),
                f"{p['containment'].n}",
                p["containment"].text(),
                p["flights_contained"].text(),
                p["fault_rate"].text(),
                p["missed_faults"].text(),
                p["false_alarms"].text(),
            ]
        )
        ekf.append([label, f"{p['ekf_3sigma'].n}", p["ekf_3sigma"].text()])
        errors = " / ".join(
            f"{_num(g.mean(f'{m}_err2d_mean_cm'))} ({_num(g.max(f'{m}_err2d_max_cm'), 1)})"
            for m in ("ivpose", "ekf", "pnp", "pnp_ransac")
        )
        accuracy.append(
            [
                label,
                _num(g.mean("ivpose_width_x_cm")),
                _num(g.mean("ivpose_width_y_cm")),
                _num(g.mean("ivpose_width_yaw_deg")),
                errors,
                f"{_num(g.mean('ivpose_yaw_mean_deg'))} / {_num(g.mean('ekf_yaw_mean_deg'))}",
            ]
        )
        rtf = g.to_dict()["real_time_factor"]
        timing.append(
            [
                label,
                _num(g.mean("flight_s"), 1),
                f"{_num(g.mean('ivpose_wall_s'))} ({_num(g.max('ivpose_wall_s'))})",
                _num(rtf, 1),
                _num(g.mean("ekf_wall_s"), 3),
                _num(g.mean("pnp_wall_s"), 3),
                _num(g.mean("task_wall_s")),
                _num(g.max("warmup_s"), 1),
            ]
        )
    ci = "[95 % CI]"
    return [
        (
            "Integrity (ivpose)",
            [
                "setting",
                "flights",
                "epochs checked",
                f"containment {ci}",
                f"flights fully contained {ci}",
                f"image fault rate {ci}",
                f"missed faults {ci}",
                f"false alarms {ci}",
            ],
            integrity,
        ),
        ("EKF ±3σ containment (all six axes)", ["setting", "epochs", f"inside ±3σ {ci}"], ekf),
        (
            "Widths and errors (mean over flights)",
            [
                "setting",
                "x width cm",
                "y width cm",
                "yaw width deg",
                "2-D error cm: ivpose / EKF / PnP / PnP-RANSAC (worst)",
                "yaw error deg: ivpose / EKF",
            ],
            accuracy,
        ),
        (
            "Run time per flight (s)",
            [
                "setting",
                "flight",
                "ivpose (max)",
                "real-time factor",
                "EKF",
                "PnP",
                "task (no warm-up)",
                "warm-up (max)",
            ],
            timing,
        ),
    ]


NOTES = """\
## How to read it

- **[95 % CI]**: the exact Clopper–Pearson interval of k successes out of n.
  Flights (seeds) are independent, so the *flights fully contained* interval
  is exact. Epochs of one flight are not (the prediction carries a domain from
  one epoch to the next): the epoch-level intervals treat them as independent
  draws and are narrower than the truth.
- **containment**: ok ivpose epochs (image and predict) whose hull contains the
  true pose. The guarantee holds when every measurement respects its bound; in
  scenarios with injected faults (`paper`) an undetected out-of-bound
  detection may legitimately cost containment.
- **missed faults**: frames with an injected out-of-bound detection that ivpose
  did not flag as a fault (an outlier just beyond the bound can be consistent
  with the others). **false alarms**: fault epochs at frames without one (in
  `paper`, a frame right after a missed fault can be inconsistent with the
  predicted domain; with every error inside its bound there must be none).
- **EKF ±3σ**: ok EKF image epochs whose error is within three of the filter's
  standard deviations on all six axes: the integrity a Gaussian filter claims.
- Run times are measured inside the workers (wall clock); the warm-up (loading
  the compiled interval code once per worker process) is not in them.
"""


def write_report(path: Path, spec: CampaignSpec, agg: Aggregate, header: list[str]) -> None:
    """``report.md``: header lines, the tables of :func:`report_tables`, failures, notes."""
    lines = [f"# Campaign `{spec.name}`", "", *header, ""]
    for title, head, rows in report_tables(agg.groups):
        lines += [f"## {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        lines.append("")
    if agg.failures:
        lines += ["## Failures", ""]
        for f in agg.failures:
            params = json.dumps({k: v for k, v in f["params"].items() if v is not None})
            lines.append(
                f"- `{f['folder']}`: {f['error']}  \n  parameters `{params}`; "
                f"traceback in `{f['folder']}/{FAILURE}`"
            )
        lines.append("")
    if agg.missing:
        lines += [
            "## Missing",
            "",
            f"{len(agg.missing)} task(s) have neither a summary nor a "
            "failure record (interrupted): re-run the same command to complete them.",
            "",
        ]
    lines.append(NOTES)
    path.write_text("\n".join(lines), encoding="utf-8")


def print_report(console: Console, agg: Aggregate) -> None:
    """The report's tables (and failures) as rich tables."""
    from rich.table import Table

    for title, head, rows in report_tables(agg.groups):
        table = Table(title=title, show_header=True)
        for k, name in enumerate(head):
            table.add_column(name, justify="left" if k == 0 else "right")
        for r in rows:
            table.add_row(*r)
        console.print(table)
    for f in agg.failures:
        console.print(
            f"failed: {f['folder']}: {f['error']}", style="red", markup=False, highlight=False
        )
