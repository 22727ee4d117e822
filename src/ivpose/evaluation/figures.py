"""Figures of the paper experiment (matplotlib, Agg backend, PNG files).

* :func:`fig_tracking_error` - Fig. 6: per-detection tracking error over time;
* :func:`fig_subpaving` - Fig. 7: the subpaving at t = 0 on x-y and yaw-y;
* :func:`fig_bounds` - Fig. 8: domain bounds and midpoint error relative to truth;
* :func:`fig_faults` - Fig. 9: fault detections against injected tracking failures;
* :func:`fig_errors` - 2-D error over time of every method.

These functions read ground truth: they are on the scorer's side of the
experiment, never called by an estimator.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PatchCollection  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from ivpose.evaluation.score import horizontal_error, pose_error  # noqa: E402
from ivpose.model.epoch import Epoch  # noqa: E402
from ivpose.model.flight import Dataset  # noqa: E402

DPI = 120
#: Pixel errors below this are drawn at it (log axes).
FLOOR_PX = 0.01


def _log_axis(ax: plt.Axes) -> None:
    """Log y axis from :data:`FLOOR_PX` with plain-number tick labels."""
    from matplotlib.ticker import FuncFormatter

    ax.set_yscale("log")
    ax.set_ylim(bottom=FLOOR_PX)
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))


def _save(fig: plt.Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def fig_tracking_error(path: str | Path, track: Mapping[str, np.ndarray], bound: float) -> Path:
    """Fig. 6: ``|du|`` and ``|dv|`` of every detection vs time, with the pixel bound.

    Parameters
    ----------
    path : str or Path
        PNG file to write.
    track : mapping
        ``t``, ``landmark_id``, ``du``, ``dv`` arrays (see
        :func:`ivpose.evaluation.experiment.tracking_errors`).
    bound : float
        Pixel error bound (px).
    """
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True, constrained_layout=True)
    t, lid = np.asarray(track["t"]), np.asarray(track["landmark_id"])
    ids = np.unique(lid)
    cmap = plt.get_cmap("tab10")
    for ax, key, name in ((axes[0], "du", "u"), (axes[1], "dv", "v")):
        err = np.abs(np.asarray(track[key], float))
        for n, k in enumerate(ids):
            m = lid == k
            y = np.maximum(err[m], FLOOR_PX)
            ax.plot(t[m], y, ".", ms=3, color=cmap(n % 10), label=f"landmark {k}")
        ax.axhline(bound, color="red", ls="--", lw=1.2, label=f"bound {bound:g} px")
        _log_axis(ax)
        ax.set_ylabel(f"|{name} error| (px)")
        ax.grid(True, alpha=0.3)
        within = float(np.mean(err <= bound)) if err.size else float("nan")
        ax.set_title(f"{name}: {100 * within:.1f} % of detections within ±{bound:g} px", fontsize=9)
    axes[1].set_xlabel("time (s)")
    axes[0].legend(fontsize=7, ncol=4, loc="lower left", bbox_to_anchor=(0.0, 1.12))
    fig.suptitle("Fig. 6 - tracking error vs reprojection of the true pose")
    return _save(fig, path)


def _rectangles(ax: plt.Axes, lo: np.ndarray, hi: np.ndarray, **kw) -> int:
    """Draw finite boxes ``(n, 2)`` as rectangles; return how many were drawn."""
    ok = np.all(np.isfinite(lo) & np.isfinite(hi), axis=1)
    rects = [Rectangle(tuple(a), *(b - a)) for a, b in zip(lo[ok], hi[ok], strict=True)]
    ax.add_collection(PatchCollection(rects, **kw))
    if ok.any():
        pad = 0.05 * np.maximum(hi[ok].max(0) - lo[ok].min(0), 1e-9)
        ax.set_xlim(lo[ok, 0].min() - pad[0], hi[ok, 0].max() + pad[0])
        ax.set_ylim(lo[ok, 1].min() - pad[1], hi[ok, 1].max() + pad[1])
    return int(ok.sum())


def fig_subpaving(
    path: str | Path, lo: np.ndarray, hi: np.ndarray, truth: np.ndarray | None
) -> Path:
    """Fig. 7: the subpaving ``(n, 6)`` projected on x-y and yaw-y, true pose marked."""
    lo, hi = np.asarray(lo, float).reshape(-1, 6), np.asarray(hi, float).reshape(-1, 6)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5), constrained_layout=True)
    style = dict(facecolor="#9ecae1", edgecolor="#08519c", linewidth=0.4, alpha=0.6)
    deg = 180.0 / math.pi
    cm = 100.0
    n = _rectangles(axes[0], lo[:, [0, 1]] * cm, hi[:, [0, 1]] * cm, **style)
    _rectangles(
        axes[1],
        np.column_stack([lo[:, 5] * deg, lo[:, 1] * cm]),
        np.column_stack([hi[:, 5] * deg, hi[:, 1] * cm]),
        **style,
    )
    if truth is not None:
        kw = dict(marker="*", color="red", ms=12, ls="none", label="ground truth")
        axes[0].plot(truth[0] * cm, truth[1] * cm, **kw)
        axes[1].plot(truth[5] * deg, truth[1] * cm, **kw)
    axes[0].plot([], [], "s", color=style["facecolor"], mec=style["edgecolor"], label="boxes")
    axes[0].set(xlabel="x (cm)", ylabel="y (cm)", title="projection on x, y")
    axes[1].set(xlabel="yaw ψ (deg)", ylabel="y (cm)", title="projection on ψ, y")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    fig.suptitle(f"Fig. 7 - pose subpaving at t = 0 s ({n} boxes of {len(lo)} drawn)")
    return _save(fig, path)


def fig_bounds(path: str | Path, ds: Dataset, epochs: Sequence[Epoch]) -> Path:
    """Fig. 8: x, y, yaw bounds and midpoint minus truth at image epochs (gaps at faults)."""
    pe = pose_error(ds, epochs)
    t = pe["t"]
    fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True, constrained_layout=True)
    for ax, key, unit in zip(axes, ("x", "y", "yaw"), ("cm", "cm", "deg"), strict=True):
        d = pe[key]
        ax.plot(t, d["hi"], color="tab:blue", lw=0.9, label="domain bounds")
        ax.plot(t, d["lo"], color="tab:blue", lw=0.9)
        ax.plot(t, d["mid"], color="black", lw=0.9, label="midpoint error")
        ax.axhline(0.0, color="grey", lw=0.6)
        name = "ψ" if key == "yaw" else key
        ax.set_ylabel(f"{name} - truth ({unit})")
        ax.grid(True, alpha=0.3)
    faults = [e.t for e in epochs if e.kind == "image" and e.status == "fault"]
    for ax in axes:
        for tf in faults:
            ax.axvline(tf, color="red", alpha=0.25, lw=0.8)
    axes[0].plot([], [], color="red", alpha=0.5, label="fault (empty set)")
    axes[0].legend(fontsize=8, loc="upper right", ncol=3)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Fig. 8 - pose domain relative to ground truth (image epochs)")
    return _save(fig, path)


def fig_faults(
    path: str | Path,
    ds: Dataset,
    epochs: Sequence[Epoch],
    injected: Sequence[Mapping],
    track: Mapping[str, np.ndarray] | None = None,
) -> Path:
    """Fig. 9: detected faults (empty sets) against the injected out-of-bound detections."""
    fig, axes = plt.subplots(2, 1, figsize=(9, 5), sharex=True, constrained_layout=True)
    bound = ds.bounds.pixel
    ax = axes[0]
    if track is not None and len(track["t"]):
        err = np.maximum(np.abs(track["du"]), np.abs(track["dv"]))
        ax.plot(
            track["t"], np.maximum(err, FLOOR_PX), ".", ms=2, color="0.6", label="all detections"
        )
    for kind, color in (("outlier", "tab:orange"), ("burst", "tab:red")):
        sel = [f for f in injected if f.get("kind") == kind]
        if sel:
            ax.plot(
                [f["t"] for f in sel], [f["error"] for f in sel], "o", ms=4, color=color,
                label=f"injected {kind} ({len(sel)})",
            )  # fmt: skip
    ax.axhline(bound, color="red", ls="--", lw=1.0, label=f"bound {bound:g} px")
    _log_axis(ax)
    ax.set_ylabel("max(|du|, |dv|) (px)")
    ax.legend(fontsize=7, loc="lower left", bbox_to_anchor=(0.0, 1.02), ncol=4)
    ax.grid(True, alpha=0.3)
    ax = axes[1]
    image = [e for e in epochs if e.kind == "image"]
    t = np.array([e.t for e in image])
    flag = np.array([e.status == "fault" for e in image], float)
    ax.step(t, flag, where="mid", color="tab:blue", lw=0.8)
    ax.plot(t[flag > 0], flag[flag > 0], "o", ms=4, color="tab:blue",
            label="fault detected (empty set)")  # fmt: skip
    frames = {int(f["frame"]) for f in injected}
    t_inj = [e.t for e in image if e.frame in frames]
    ax.plot(t_inj, np.full(len(t_inj), 1.15), "v", ms=4, color="tab:red",
            label="frame with an injected failure")  # fmt: skip
    ax.set_ylim(-0.1, 1.35)
    ax.set_yticks([0, 1], ["ok", "fault"])
    ax.set_ylabel("detection")
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=7, loc="lower left", bbox_to_anchor=(0.0, 1.02), ncol=2)
    ax.grid(True, alpha=0.3)
    rate = flag.mean() if flag.size else float("nan")
    fig.suptitle(
        f"Fig. 9 - fault detection ({int(flag.sum())} faults, {100 * rate:.1f} % of epochs)"
    )
    return _save(fig, path)


def fig_errors(path: str | Path, ds: Dataset, runs: Mapping[str, Sequence[Epoch]]) -> Path:
    """2-D horizontal error over time of each method (label -> epochs)."""
    fig, ax = plt.subplots(figsize=(9, 4.2), constrained_layout=True)
    for label, epochs in runs.items():
        t, err = horizontal_error(ds, epochs)
        ok = np.isfinite(err)
        mean = float(err[ok].mean()) if ok.any() else float("nan")
        ax.plot(t, err, lw=0.9, label=f"{label} (mean {mean:.2f} cm)")
    ax.set_yscale("log")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("2-D horizontal error (cm)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title("2-D error of the point estimates (gaps: fault / no solution)")
    return _save(fig, path)
