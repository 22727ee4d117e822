"""Frame benchmark: ivpose's solver against the codac reference on paper-like frames.

:func:`run_frame_bench` draws seeded paper-like frames (six landmarks,
4.5 px bound, 640×480, f = 600 px, forward camera; the section V setting)
and measures, in one run, for ivpose (:func:`ivpose.estimation.frame.solve_frame`)
and codac (:func:`ivpose.evaluation.reference.solve_frame_codac`) at the same ε:

* the median time per frame, from the paper prior (x, y unbounded, yaw in
  [-π, π]) and from a local prior 1 m × 1 m × 20° around the truth;
* the median number of boxes and the median hull widths (x, y in cm, yaw
  in degrees);
* the speed ratio codac / ivpose.

ivpose is run with both pavers: the default hull-directed paver
(:func:`ivpose.sets.paving.hull_paving`) and OuterSIVIA (``mode="full"``), the
algorithm codac's ``pave`` implements. codac cannot start from unbounded
x, y; its "paper prior" row starts from the paper prior with x, y clipped to
``±FULL_PRIOR_XY`` m around the origin (the landmark field is inside).

:func:`paper_frame` (the frame generator) is also used by the test-suite.
"""

from __future__ import annotations

import cProfile
import pstats
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ivpose.estimation.frame import prior_box, solve_frame
from ivpose.model.camera import Camera
from ivpose.sets.contractors import CtcFrame, FrameData
from ivpose.sets.paving import DEFAULT_EPS, outer_sivia
from ivpose.sim.simulate import PAPER_CAMERA, PAPER_LANDMARKS, paper_bounds

#: Half-size of the x, y box codac starts from in place of the unbounded paper prior, m.
FULL_PRIOR_XY = 10.0
#: Local prior half-widths: 0.5 m in x and y, 10° in yaw (a 1 m × 1 m × 20° box).
LOCAL_HALF_XY = 0.5
LOCAL_HALF_YAW = np.deg2rad(10.0)


@dataclass
class Frame:
    """One simulated frame with its truth.

    Attributes
    ----------
    camera : Camera
    landmarks : ndarray (k, 3)
        Nominal (measured) landmark positions given to the solvers.
    uv : ndarray (k, 2)
        Measured detections.
    pose : ndarray (6,)
        True pose.
    bounds : Any
        ``dataset.Bounds`` used to draw the errors.
    prior_lo, prior_hi : ndarray (6,)
        The paper prior (x, y unbounded, yaw [-π, π], measured z, roll, pitch ± bounds).
    """

    camera: Camera
    landmarks: np.ndarray
    uv: np.ndarray
    pose: np.ndarray
    bounds: Any
    prior_lo: np.ndarray
    prior_hi: np.ndarray


def paper_frame(rng: np.random.Generator, noise_fraction: float = 0.9) -> Frame:
    """A seeded paper-like frame: all six cubes visible, errors strictly inside the bounds.

    The pose is drawn around the section V hover (x ∈ [-0.5, 0.5], y ∈ [-3, 0.5],
    z ∈ [0.8, 1.4], roll, pitch within ±3°, yaw within ±50°) until the six
    landmarks are in the image 10 px from the border. Pixel errors are
    uniform in ``noise_fraction × 4.5`` px; landmark, altitude and attitude
    errors uniform in 0.8 × their bounds.
    """
    cam = PAPER_CAMERA
    lm_true = np.array(PAPER_LANDMARKS, float)
    bounds = paper_bounds()
    while True:
        pose = np.array(
            [
                rng.uniform(-0.5, 0.5),
                rng.uniform(-3.0, 0.5),
                rng.uniform(0.8, 1.4),
                np.deg2rad(rng.uniform(-3.0, 3.0)),
                np.deg2rad(rng.uniform(-3.0, 3.0)),
                np.deg2rad(rng.uniform(-50.0, 50.0)),
            ]
        )
        uv_true = cam.project(pose, lm_true)
        if np.all(cam.in_image(uv_true, margin=10.0)):
            break
    uv = uv_true + rng.uniform(-1.0, 1.0, uv_true.shape) * noise_fraction * bounds.pixel
    lm = lm_true + rng.uniform(-1.0, 1.0, lm_true.shape) * 0.8 * bounds.landmark
    z, roll, pitch = pose[2:5] + rng.uniform(-1.0, 1.0, 3) * 0.8 * np.array(
        [bounds.altitude, bounds.attitude, bounds.attitude]
    )
    plo, phi = prior_box(z, roll, pitch, bounds.altitude, bounds.attitude)
    return Frame(cam, lm, uv, pose, bounds, plo, phi)


def local_prior(
    frame: Frame, half_xy: float = LOCAL_HALF_XY, half_yaw: float = LOCAL_HALF_YAW
) -> tuple[np.ndarray, np.ndarray]:
    """The paper prior with x, y and yaw restricted to a box around the truth."""
    lo, hi = frame.prior_lo.copy(), frame.prior_hi.copy()
    lo[:2], hi[:2] = frame.pose[:2] - half_xy, frame.pose[:2] + half_xy
    lo[5], hi[5] = frame.pose[5] - half_yaw, frame.pose[5] + half_yaw
    return lo, hi


def bounded_full_prior(
    frame: Frame, half_xy: float = FULL_PRIOR_XY
) -> tuple[np.ndarray, np.ndarray]:
    """The paper prior with x, y clipped to ``[-half_xy, half_xy]`` (for codac)."""
    lo, hi = frame.prior_lo.copy(), frame.prior_hi.copy()
    lo[:2], hi[:2] = -half_xy, half_xy
    return lo, hi


def _widths(lo: np.ndarray, hi: np.ndarray) -> tuple[float, float, float]:
    """Hull widths: x, y in cm, yaw in degrees."""
    w = hi - lo
    return float(w[0] * 100.0), float(w[1] * 100.0), float(np.rad2deg(w[5]))


def _run_ours(
    frame: Frame, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray, mode: str = "hull"
) -> dict:
    t0 = time.perf_counter()
    sp = solve_frame(frame.camera, frame.landmarks, frame.uv, lo, hi, frame.bounds, eps, mode=mode)
    dt = time.perf_counter() - t0
    h_lo, h_hi = sp.hull()
    return {
        "time": dt,
        "boxes": sp.n_boxes,
        "contractions": sp.n_contractions,
        "widths": _widths(h_lo, h_hi),
        "truth": sp.contains(frame.pose),
    }


def _run_codac(frame: Frame, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray) -> dict:
    from ivpose.evaluation.reference import solve_frame_codac

    t0 = time.perf_counter()
    h_lo, h_hi, n, boxes = solve_frame_codac(
        frame.camera, frame.landmarks, frame.uv, lo, hi, frame.bounds, eps
    )
    dt = time.perf_counter() - t0
    return {
        "time": dt,
        "boxes": n,
        "contractions": None,
        "widths": _widths(h_lo, h_hi),
        "truth": boxes.contains(frame.pose),
    }


def _summary(runs: list[dict]) -> dict:
    if not runs:
        return {}
    w = np.array([r["widths"] for r in runs])
    ctc = [r["contractions"] for r in runs if r["contractions"] is not None]
    return {
        "n_frames": len(runs),
        "median_time_s": float(np.median([r["time"] for r in runs])),
        "median_boxes": float(np.median([r["boxes"] for r in runs])),
        "median_contractions": float(np.median(ctc)) if ctc else None,
        "median_width_x_cm": float(np.median(w[:, 0])),
        "median_width_y_cm": float(np.median(w[:, 1])),
        "median_width_yaw_deg": float(np.median(w[:, 2])),
        "truth_inside": bool(all(r["truth"] for r in runs)),
    }


def profile_breakdown(frame: Frame, eps: np.ndarray | None = None) -> dict[str, float]:
    """Where one paper-prior OuterSIVIA solve spends its time (cProfile).

    Returns seconds in total (``outer_sivia``), in the compiled frame
    contractor (``CtcFrame.__call__``, i.e. ``contract_frame_batch``), in
    the bisection choice (``_choose_split``) and in the rest of the Python
    paver (splitting, concatenation, bookkeeping). The default hull-directed
    paver runs entirely in compiled code and has no Python overhead to
    profile.
    """
    eps = DEFAULT_EPS if eps is None else eps
    data = FrameData.build(
        frame.camera, frame.landmarks, frame.uv, frame.bounds.pixel, frame.bounds.landmark
    )
    ctc = CtcFrame(data)
    outer_sivia(ctc, frame.prior_lo, frame.prior_hi, eps)  # warm-up (JIT)
    prof = cProfile.Profile()
    prof.enable()
    outer_sivia(ctc, frame.prior_lo, frame.prior_hi, eps)
    prof.disable()
    stats = pstats.Stats(prof).stats  # {(file, line, name): (cc, nc, tt, ct, callers)}

    def cumulative(name: str, file_part: str) -> float:
        return sum(v[3] for k, v in stats.items() if k[2] == name and file_part in k[0])

    total = cumulative("outer_sivia", "paving")
    contractor = cumulative("__call__", "contractors")
    split = cumulative("_choose_split", "paving")
    return {
        "total_s": float(total),
        "contractor_s": float(contractor),
        "choose_split_s": float(split),
        "paver_overhead_s": float(total - contractor),
    }


#: Rows of the benchmark: key -> (solver, paving, prior).
ROWS = {
    "ours_full": ("ivpose", "hull", "paper"),
    "sivia_full": ("ivpose", "SIVIA", "paper"),
    "codac_full": ("codac", "pave", f"±{FULL_PRIOR_XY:g} m"),
    "ours_local": ("ivpose", "hull", "local"),
    "sivia_local": ("ivpose", "SIVIA", "local"),
    "codac_local": ("codac", "pave", "local"),
}


def run_frame_bench(
    console: Any = None,
    n_frames: int = 20,
    seed: int = 2017,
    eps: np.ndarray | None = None,
    codac_frames: int | None = None,
    with_codac: bool = True,
) -> dict:
    """Benchmark in one run; print a rich table; return the numbers.

    Parameters
    ----------
    console : rich.console.Console, optional
        Where to print (a new console if None).
    n_frames : int
        Number of seeded paper-like frames.
    seed : int
    eps : ndarray (6,), optional
        Paving precision for every solver, default :data:`ivpose.sets.paving.DEFAULT_EPS`.
    codac_frames : int, optional
        Run codac on the first ``codac_frames`` frames only (default: all).
    with_codac : bool
        Skip codac entirely when False (e.g. codac not installed).

    Returns
    -------
    dict
        One summary per row of :data:`ROWS` (``median_time_s``,
        ``median_boxes``, ``median_contractions``,
        ``median_width_{x_cm,y_cm,yaw_deg}``, ``n_frames``, ``truth_inside``),
        plus ``speed_ratio_local`` / ``speed_ratio_full`` (codac time over
        ivpose time, median of per-frame ratios, for the default paver and
        ``..._sivia`` for OuterSIVIA), ``profile`` (see
        :func:`profile_breakdown`), ``eps`` and ``seed``.
    """
    from rich import box
    from rich.console import Console
    from rich.table import Table

    console = Console() if console is None else console
    eps = DEFAULT_EPS if eps is None else np.asarray(eps, float)
    rng = np.random.default_rng(seed)
    frames = [paper_frame(rng) for _ in range(n_frames)]
    n_codac = n_frames if codac_frames is None else min(codac_frames, n_frames)
    # JIT warm-up outside the timings
    for mode in ("hull", "full"):
        _run_ours(frames[0], frames[0].prior_lo, frames[0].prior_hi, eps, mode)
    runs: dict[str, list[dict]] = {key: [] for key in ROWS}
    for i, fr in enumerate(frames):
        local = local_prior(fr)
        runs["ours_full"].append(_run_ours(fr, fr.prior_lo, fr.prior_hi, eps, "hull"))
        runs["sivia_full"].append(_run_ours(fr, fr.prior_lo, fr.prior_hi, eps, "full"))
        runs["ours_local"].append(_run_ours(fr, *local, eps, "hull"))
        runs["sivia_local"].append(_run_ours(fr, *local, eps, "full"))
        if with_codac and i < n_codac:
            runs["codac_full"].append(_run_codac(fr, *bounded_full_prior(fr), eps))
            runs["codac_local"].append(_run_codac(fr, *local, eps))
    out: dict[str, Any] = {key: _summary(v) for key, v in runs.items()}

    def ratio(codac_key: str, ours_key: str) -> float:
        pairs = zip(runs[codac_key], runs[ours_key][:n_codac], strict=False)
        return float(np.median([c["time"] / o["time"] for c, o in pairs]))

    if with_codac:
        for prior in ("full", "local"):
            out[f"speed_ratio_{prior}"] = ratio(f"codac_{prior}", f"ours_{prior}")
            out[f"speed_ratio_{prior}_sivia"] = ratio(f"codac_{prior}", f"sivia_{prior}")
    out["profile"] = profile_breakdown(frames[0], eps)
    out["eps"] = eps.tolist()
    out["seed"] = seed

    table = Table(
        box=box.SIMPLE_HEAD,
        pad_edge=False,
        title=f"Frame solver, paper-like frames (seed {seed}, same ε for all)",
        caption=(
            "paper: x, y unbounded, yaw in [-π, π]; "
            f"±{FULL_PRIOR_XY:g} m: the paper prior with x, y clipped (codac); "
            "local: 1 m × 1 m × 20° "
            "around the truth; hull: hull-directed paver (default), SIVIA: OuterSIVIA"
        ),
    )
    for col in ("solver", "paving", "prior"):
        table.add_column(col, no_wrap=True)
    for col in ("n", "ms", "boxes", "ctc", "x cm", "y cm", "yaw °", "truth"):
        table.add_column(col, justify="right", no_wrap=True)
    for key, (solver, paving, prior) in ROWS.items():
        s = out[key]
        if not s:
            continue
        table.add_row(
            solver,
            paving,
            prior,
            str(s["n_frames"]),
            f"{1000.0 * s['median_time_s']:.{1 if s['median_time_s'] < 0.1 else 0}f}",
            f"{s['median_boxes']:.0f}",
            "-" if s["median_contractions"] is None else f"{s['median_contractions']:.0f}",
            f"{s['median_width_x_cm']:.1f}",
            f"{s['median_width_y_cm']:.1f}",
            f"{s['median_width_yaw_deg']:.2f}",
            "all" if s["truth_inside"] else "NO",
        )
    console.print(table)
    if with_codac:
        console.print(
            "speed ratio codac / ivpose (median of per-frame ratios): "
            f"paper prior {out['speed_ratio_full']:.0f}× (OuterSIVIA "
            f"{out['speed_ratio_full_sivia']:.0f}×), local prior "
            f"{out['speed_ratio_local']:.0f}× (OuterSIVIA {out['speed_ratio_local_sivia']:.0f}×); "
            f"codac's paper-prior row starts from x, y in ±{FULL_PRIOR_XY:g} m"
        )
    p = out["profile"]
    console.print(
        f"profile (OuterSIVIA, one paper-prior frame, cProfile): total "
        f"{1000 * p['total_s']:.1f} ms, contractor {1000 * p['contractor_s']:.1f} ms "
        f"({100 * p['contractor_s'] / p['total_s']:.0f} %), Python paver overhead "
        f"{1000 * p['paver_overhead_s']:.1f} ms (of which bisection choice "
        f"{1000 * p['choose_split_s']:.1f} ms)"
    )
    return out
