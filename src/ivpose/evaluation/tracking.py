"""The image pipeline against the truth: detector errors of a tracked flight (Fig. 6).

For simulated flights the reference is the projection of the true landmark
positions (``simulation.true_landmarks``) from the true pose; a detection is
``wrong`` when another landmark's true projection is nearer.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ivpose.evaluation.figures import fig_tracking_error
from ivpose.model.flight import Dataset
from ivpose.sim.render import true_landmarks


def detection_errors(ds: Dataset) -> dict[str, np.ndarray] | None:
    """Errors of the assigned detections against the true reprojection (paper's Fig. 6).

    Uses the dataset's ground truth and, for simulated flights, the true
    landmark positions (``simulation.true_landmarks``). A detection is
    counted ``wrong`` when the nearest true projection of any landmark is
    not its assigned landmark's.

    Returns
    -------
    dict or None
        Arrays ``t, frame, landmark_id, du, dv, wrong``; ``None`` without
        ground truth.
    """
    if ds.groundtruth is None:
        return None
    lm = true_landmarks(ds)
    out: dict[str, list] = {k: [] for k in ("t", "frame", "landmark_id", "du", "dv", "wrong")}
    for i, (ids, uv) in enumerate(ds.detections):
        if len(ids) == 0:
            continue
        pose = ds.truth_at(float(ds.frame_t[i]))
        if pose is None:
            continue
        proj = ds.camera.project(pose, lm)
        for lid, p in zip(ids.tolist(), uv, strict=True):
            j = int(ds.landmark_map.index([lid])[0])
            d = np.linalg.norm(proj - p, axis=1)
            d[~np.isfinite(d)] = np.inf
            out["t"].append(float(ds.frame_t[i]))
            out["frame"].append(int(ds.frame_ids[i]))
            out["landmark_id"].append(int(lid))
            out["du"].append(float(p[0] - proj[j, 0]))
            out["dv"].append(float(p[1] - proj[j, 1]))
            out["wrong"].append(bool(np.argmin(d) != j))
    return {k: np.asarray(v) for k, v in out.items()}


def error_quantiles(errors: dict[str, np.ndarray], bound: float) -> dict:
    """Quantiles of ``max(|du|, |dv|)`` and the fraction within ``bound``."""
    e = np.maximum(np.abs(errors["du"]), np.abs(errors["dv"]))
    if e.size == 0:
        return {"n": 0}
    q = np.quantile(e, [0.5, 0.9, 0.98, 1.0])
    return {
        "n": int(e.size),
        "median": float(q[0]),
        "q90": float(q[1]),
        "q98": float(q[2]),
        "max": float(q[3]),
        "within_bound": float(np.mean(e <= bound)),
        "wrong": int(np.sum(errors["wrong"])),
    }


def fig_detector_error(path: str | os.PathLike, ds: Dataset) -> Path | None:
    """The paper's Fig. 6 for the image pipeline: errors of the assigned detections vs time."""
    errors = detection_errors(ds)
    if errors is None:
        return None
    return fig_tracking_error(path, errors, ds.bounds.pixel)
