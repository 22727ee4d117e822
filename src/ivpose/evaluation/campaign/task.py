"""One campaign task, as run in a Dask worker: flight, estimators, scores, files.

:func:`run_task` simulates (or reads) the flight, localizes a blind copy
with ivpose and the baselines, writes their result folders, reads them
back, scores them and writes ``summary.json`` (one row of :data:`COLUMNS`)
atomically last; on any exception it writes ``failure.json`` instead.
"""

from __future__ import annotations

import json
import math
import os
import socket
import time
import traceback
import uuid
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ivpose import __version__
from ivpose.evaluation.campaign.spec import Task
from ivpose.evaluation.experiment import (
    blind,
    config_meta,
    fault_detection,
    flight_duration,
    run_baselines,
    run_ivpose,
    warm_up,
)
from ivpose.evaluation.score import score, sigma_containment
from ivpose.io.dataset import json_ready, write_dataset
from ivpose.io.results import read_results, write_results
from ivpose.model.flight import Dataset

if TYPE_CHECKING:  # pragma: no cover
    from ivpose.evaluation.experiment import RunOutput
    from ivpose.evaluation.score import Score

#: Format tag of ``summary.json``; a summary with another tag is re-run.
FORMAT = "ivpose-campaign-task/1"
SUMMARY = "summary.json"
FAILURE = "failure.json"
#: Standard deviations of the EKF's integrity box.
SIGMA_K = 3.0
METHODS = ("ivpose", "ekf", "pnp", "pnp-ransac")


# ----------------------------------------------------------------------------
# Running one task (in a worker)
# ----------------------------------------------------------------------------

STR, INT, FLOAT = "str", "int", "float"


def _method_columns(method: str) -> tuple[tuple[str, str], ...]:
    m = method.replace("-", "_")
    return (
        (f"{m}_n_scored", INT),
        (f"{m}_err2d_mean_cm", FLOAT),
        (f"{m}_err2d_p95_cm", FLOAT),
        (f"{m}_err2d_max_cm", FLOAT),
        (f"{m}_yaw_mean_deg", FLOAT),
        (f"{m}_yaw_max_deg", FLOAT),
        (f"{m}_wall_s", FLOAT),
        (f"{m}_cpu_s", FLOAT),
    )


#: Columns of ``campaign.csv`` (one row per task) and their types.
COLUMNS: tuple[tuple[str, str], ...] = (
    ("task_id", STR),
    ("folder", STR),
    ("scenario", STR),
    ("dataset", STR),
    ("seed", INT),
    ("duration_s", FLOAT),
    ("pixel_bound_px", FLOAT),
    ("altitude_bound_m", FLOAT),
    ("camera", STR),
    ("n_landmarks", INT),
    ("eps_x_m", FLOAT),
    ("eps_y_m", FLOAT),
    ("eps_yaw_deg", FLOAT),
    ("fault_policy", STR),
    # the flight
    ("n_frames", INT),
    ("flight_s", FLOAT),
    ("n_faulty_frames", INT),
    ("n_injected", INT),
    # ivpose: integrity counts and widths
    ("ivpose_n_image", INT),
    ("ivpose_n_faults", INT),
    ("ivpose_n_checked", INT),
    ("ivpose_n_contained", INT),
    ("ivpose_n_checked_image", INT),
    ("ivpose_n_contained_image", INT),
    ("ivpose_containment", FLOAT),
    ("ivpose_fault_rate", FLOAT),
    ("ivpose_n_detected", INT),
    ("ivpose_n_missed", INT),
    ("ivpose_n_false_alarms", INT),
    ("ivpose_width_x_cm", FLOAT),
    ("ivpose_width_y_cm", FLOAT),
    ("ivpose_width_yaw_deg", FLOAT),
    ("ivpose_rtf", FLOAT),
    *(c for m in METHODS for c in _method_columns(m)),
    ("ekf_n_3sigma", INT),
    ("ekf_n_in_3sigma", INT),
    ("warmup_s", FLOAT),
    ("task_wall_s", FLOAT),
    ("worker", STR),
)
COLUMN_NAMES = tuple(name for name, _ in COLUMNS)


def _scaled(v: float | None, k: float) -> float | None:
    return None if v is None or not math.isfinite(v) else v * k


def _method_row(method: str, sc: Score, run: RunOutput) -> dict[str, Any]:
    names = [name for name, _ in _method_columns(method)]
    values = [
        sc.n_scored,
        sc.err2d_cm["mean"],
        sc.err2d_cm["p95"],
        sc.err2d_cm["max"],
        sc.yaw_deg["mean"],
        sc.yaw_deg["max"],
        run.wall_time,
        run.cpu_time,
    ]
    return dict(zip(names, values, strict=True))


def _param_row(task: Task, ds: Dataset) -> dict[str, Any]:
    """The parameter columns, with the values actually used (defaults resolved)."""
    p = task.params
    return {
        "task_id": task.id,
        "folder": task.folder,
        "scenario": p.scenario,
        "dataset": p.dataset,
        "seed": p.seed,
        "duration_s": p.duration,
        "pixel_bound_px": ds.bounds.pixel,
        "altitude_bound_m": ds.bounds.altitude,
        "camera": p.camera,
        "n_landmarks": len(ds.landmark_ids),
        "eps_x_m": p.eps[0],
        "eps_y_m": p.eps[1],
        "eps_yaw_deg": p.eps[2],
        "fault_policy": p.fault_policy,
    }


def _localize(task: Task, folder: Path) -> dict[str, Any]:
    """Simulate or read, run, write the result folders, read them back, score: the row."""
    p = task.params
    ds = p.flight()
    config = p.config()
    warm = warm_up(config)  # compiled code loaded once per worker process, not timed
    if task.keep_dataset:
        write_dataset(ds, folder / "dataset")
    runs = [run_ivpose(blind(ds), config)]
    if p.baselines:
        runs += run_baselines(blind(ds))
    injected = ds.extras.get("injected_faults", []) or []
    row: dict[str, Any] = dict.fromkeys(COLUMN_NAMES)
    row.update(_param_row(task, ds))
    row.update(
        n_frames=int(ds.n_frames),
        flight_s=flight_duration(ds),
        n_faulty_frames=len({int(f["frame"]) for f in injected}),
        n_injected=len(injected),
        warmup_s=warm,
        worker=f"{socket.gethostname()}:{os.getpid()}",
    )
    for run in runs:
        meta = {
            "method": run.method,
            "task_id": task.id,
            "params": p.to_dict(),
            "wall_time_s": run.wall_time,
            "cpu_time_s": run.cpu_time,
            "info": run.info,
            **({"estimator": config_meta(config)} if run.method == "ivpose" else {}),
        }
        write_results(folder / run.method, ds, run.epochs, meta)
        epochs = read_results(folder / run.method)
        sc = score(ds, epochs)
        row.update(_method_row(run.method, sc, run))
        if run.method == "ekf":
            row["ekf_n_in_3sigma"], row["ekf_n_3sigma"] = sigma_containment(ds, epochs, SIGMA_K)
        if run.method == "ivpose":
            fd = fault_detection(ds, epochs)
            w = sc.mean_width
            row.update(
                ivpose_n_image=sc.n_image,
                ivpose_n_faults=sc.n_faults,
                ivpose_n_checked=sc.n_checked,
                ivpose_n_contained=sc.n_checked - sc.n_not_contained,
                ivpose_n_checked_image=sc.n_checked_image,
                ivpose_n_contained_image=_hits(sc.containment_rate_image, sc.n_checked_image),
                ivpose_containment=sc.containment_rate,
                ivpose_fault_rate=sc.fault_rate,
                ivpose_n_detected=fd["n_detected"],
                ivpose_n_missed=fd["n_missed"],
                ivpose_n_false_alarms=fd["n_false_alarms"],
                ivpose_width_x_cm=_scaled(w["x"], 100.0),
                ivpose_width_y_cm=_scaled(w["y"], 100.0),
                ivpose_width_yaw_deg=_scaled(w["yaw"], 180.0 / math.pi),
                ivpose_rtf=row["flight_s"] / run.wall_time if run.wall_time > 0 else None,
            )
    return json_ready(row)


def _hits(rate: float | None, n: int) -> int:
    """Epochs contained from a rate over ``n`` epochs (exact: the rate is ``hits / n``)."""
    return 0 if rate is None else round(rate * n)


def _write_json(path: Path, doc: dict) -> None:
    """Write JSON atomically (temporary file in the same folder, then rename)."""
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        tmp.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n", encoding="utf-8")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_failure(out_dir: str | os.PathLike, task: Task, error: str, tb: str) -> None:
    """Record a failed task: ``failure.json`` with its parameters and traceback."""
    folder = Path(out_dir) / task.folder
    folder.mkdir(parents=True, exist_ok=True)
    doc = {
        "format": FORMAT,
        "task_id": task.id,
        "folder": task.folder,
        "params": task.params.to_dict(),
        "error": error,
        "traceback": tb,
    }
    _write_json(folder / FAILURE, doc)


def run_task(task: Task, out_dir: str) -> dict[str, Any]:
    """Run one task in a worker; return a small status dict (the results stay on disk).

    Any exception of the task is caught and recorded in ``failure.json``
    with the task's parameters and traceback: one bad flight or setting
    must not stop a campaign of thousands.
    """
    t0 = time.perf_counter()
    folder = Path(out_dir) / task.folder
    folder.mkdir(parents=True, exist_ok=True)
    (folder / SUMMARY).unlink(missing_ok=True)  # a re-run is incomplete until it ends
    try:
        row = _localize(task, folder)
        row["task_wall_s"] = time.perf_counter() - t0 - row["warmup_s"]
        doc = {
            "format": FORMAT,
            "task_id": task.id,
            "params": task.params.to_dict(),
            "ivpose_version": __version__,
            "row": row,
        }
        _write_json(folder / SUMMARY, doc)  # last: a valid summary means a complete folder
        (folder / FAILURE).unlink(missing_ok=True)
        return {"task_id": task.id, "status": "ok", "wall_s": row["task_wall_s"]}
    except Exception as exc:  # noqa: BLE001 - recorded per task, see the docstring
        error = f"{type(exc).__name__}: {exc}"
        write_failure(out_dir, task, error, traceback.format_exc())
        return {
            "task_id": task.id,
            "status": "failed",
            "error": error,
            "wall_s": time.perf_counter() - t0,
        }


def read_summary(out_dir: str | os.PathLike, task: Task) -> dict | None:
    """The task's summary if it is complete and valid for the task's parameters, else None."""
    try:
        doc = json.loads((Path(out_dir) / task.folder / SUMMARY).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or doc.get("task_id") != task.id:
        return None
    if doc.get("params") != task.params.to_dict():
        return None
    row = doc.get("row")
    return doc if isinstance(row, dict) and tuple(row) == COLUMN_NAMES else None


def read_failure(out_dir: str | os.PathLike, task: Task) -> dict | None:
    """The task's ``failure.json`` (None if absent or unreadable)."""
    try:
        doc = json.loads((Path(out_dir) / task.folder / FAILURE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) and doc.get("task_id") == task.id else None
