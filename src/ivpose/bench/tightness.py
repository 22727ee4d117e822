"""Hull tightness per paving setting: hull / sampled-feasible width, and time per frame.

Image-only frames (each solved from its own sensor prior, no prediction) of
a clean simulated flight (``paper-clean``: every error inside its bound).
For each frame, the feasible poses are sampled around the hull of the
loosest setting (:mod:`ivpose.evaluation.tightness`); each setting's hull
width is divided by the sampled hull width per axis (x, y, yaw). The table
gives the median ratio over the frames, the median time per frame and the
median number of contractions; optionally the codac-built solver of the
same CSP (:func:`ivpose.evaluation.reference.solve_frame_codac`) on the
first frames, from a bounded prior (1 m × 1 m × 20° around the truth).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ivpose.estimation.frame import FRAME_EPS, FRAME_LP, prior_box, solve_frame
from ivpose.evaluation.tightness import FrameProblem, hull_ratio, lost, sample_feasible
from ivpose.sets.paving import (
    DEFAULT_CENTRED,
    DEFAULT_EPS,
    DEFAULT_EPS_REL,
    DEFAULT_SHAVE,
)
from ivpose.sim.simulate import simulate


@dataclass(frozen=True)
class PavingSetting:
    """One paver setting: ε in x, y (m), yaw (deg), relative ε, shaves, roll/pitch ε (mrad),
    centred form of the contractor (0 off, 1 after HC4, 2 instead), LP on the extreme boxes."""

    eps_xy: float = float(FRAME_EPS[0])
    eps_yaw_deg: float = float(np.rad2deg(FRAME_EPS[5]))
    eps_rel: float = DEFAULT_EPS_REL
    shave: int = DEFAULT_SHAVE
    eps_att_mrad: float = float(1e3 * FRAME_EPS[3])
    centred: int = DEFAULT_CENTRED
    lp: bool = FRAME_LP

    @property
    def eps(self) -> np.ndarray:
        e = DEFAULT_EPS.copy()
        e[0] = e[1] = self.eps_xy
        e[5] = np.deg2rad(self.eps_yaw_deg)
        e[3] = e[4] = 1e-3 * self.eps_att_mrad
        return e

    @property
    def label(self) -> str:
        text = f"ε {100 * self.eps_xy:g} cm, {self.eps_yaw_deg:g}°"
        if np.isfinite(self.eps_att_mrad):
            text += f", att {self.eps_att_mrad:g} mrad"
        if self.eps_rel:
            text += f", rel {self.eps_rel:g}"
        if self.shave:
            text += f", shave {self.shave}"
        if self.centred:
            text += f", centred{'' if self.centred == 1 else ' only'}"
        if self.lp:
            text += ", LP"
        return text


#: The settings compared (the first is the previous default, the last the current one:
#: ``solve_frame``'s; the estimator keeps ε 2 cm, 0.5° without LP, the first row).
SETTINGS = (
    PavingSetting(0.02, 0.5, 0.0, 0, centred=0, lp=False),
    PavingSetting(0.01, 0.25, 0.0, 4, centred=0, lp=False),
    PavingSetting(0.02, 0.5, 0.0, 0, centred=1, lp=False),
    PavingSetting(0.02, 0.5, 0.0, 0, centred=0, lp=True),
    PavingSetting(0.06, 1.0, 0.0, 0, centred=0, lp=True),
    PavingSetting(0.06, 1.0, 0.0, 0, centred=1, lp=True),
    PavingSetting(0.10, 1.0, 0.0, 0, centred=0, lp=True),
    PavingSetting(0.15, 1.0, 0.0, 0, centred=0, lp=True),
    PavingSetting(0.10, 0.75, 0.0, 0, centred=0, lp=True),
)


def clean_frames(n_frames: int, seed: int = 5) -> list[tuple[FrameProblem, np.ndarray]]:
    """``n_frames`` frames spread over a ``paper-clean`` flight: (problem, true pose)."""
    ds = simulate("paper-clean", seed=seed)
    b = ds.bounds
    out = []
    for i in np.linspace(0, ds.n_frames - 1, n_frames).astype(int):
        ids, uv = ds.detections[i]
        if len(ids) < 3:
            continue
        z, roll, pitch = ds.sensor_prior(int(i))
        lo, hi = prior_box(z, roll, pitch, b.altitude, b.attitude)
        pts = ds.landmark_map.positions(ids)
        prob = FrameProblem(ds.camera, pts, np.asarray(uv, float), b.pixel, b.landmark, lo, hi)
        out.append((prob, ds.truth_at(float(ds.frame_t[i]))))
    return out


def _solve(prob: FrameProblem, s: PavingSetting, bounds: Any):
    t0, c0 = time.perf_counter(), time.process_time()
    sp = solve_frame(
        prob.camera, prob.landmarks, prob.uv, prob.prior_lo, prob.prior_hi, bounds, s.eps,
        eps_rel=s.eps_rel, shave=s.shave, centred=s.centred, lp=s.lp,
    )  # fmt: skip
    return sp, time.perf_counter() - t0, time.process_time() - c0


def run_tightness_bench(
    console: Any = None,
    n_frames: int = 20,
    settings: tuple[PavingSetting, ...] = SETTINGS,
    codac_frames: int = 3,
    codac_eps_xy: float = 0.01,
    seed: int = 5,
) -> dict:
    """Print and return the tightness table (one row per setting, plus codac)."""
    from rich import box
    from rich.console import Console
    from rich.table import Table

    from ivpose.model.bounds import Bounds

    console = Console() if console is None else console
    frames = clean_frames(n_frames, seed)
    bounds = Bounds(
        pixel=frames[0][0].pixel,
        landmark=frames[0][0].landmark,
        altitude=1.0,
        attitude=1.0,
        velocity=1.0,
        angular_rate=1.0,
    )  # fmt: skip  (only pixel and landmark enter solve_frame)
    _solve(frames[0][0], settings[0], bounds)  # compiled code loaded outside the timings
    rows: dict[str, dict] = {s.label: {"r": [], "ms": [], "cpu": [], "ctc": [], "lost": 0}
                             for s in settings}  # fmt: skip
    coverage_n = []
    for prob, _truth in frames:
        results = [(s, *_solve(prob, s, bounds)) for s in settings]
        hulls = [sp.hull() for _, sp, _, _ in results]
        ref = max(range(len(hulls)), key=lambda i: float(np.sum(hulls[i][1] - hulls[i][0])))
        samples = sample_feasible(prob, *hulls[ref])
        coverage_n.append(samples.shape[0])
        for (s, sp, wall, cpu), (h_lo, h_hi) in zip(results, hulls, strict=True):
            r = rows[s.label]
            r["r"].append(hull_ratio(h_lo, h_hi, samples))
            r["ms"].append(1e3 * wall)
            r["cpu"].append(1e3 * cpu)
            r["ctc"].append(sp.n_contractions)
            r["lost"] += lost(sp.lo, sp.hi, samples)
        rows.setdefault("_samples", {})[id(prob)] = samples
    sampled = rows.pop("_samples")
    out: dict[str, Any] = {}
    for s in settings:
        r = rows[s.label]
        med = np.median(np.array(r["r"]), axis=0)
        out[s.label] = {
            "setting": s,
            "ratio_x": float(med[0]),
            "ratio_y": float(med[1]),
            "ratio_yaw": float(med[2]),
            "ms_per_frame": float(np.median(r["ms"])),
            "cpu_ms_per_frame": float(np.median(r["cpu"])),
            "contractions": float(np.median(r["ctc"])),
            "lost_samples": r["lost"],
        }
    codac = None
    if codac_frames:
        codac = _codac_rows(frames[:codac_frames], sampled, bounds, codac_eps_xy, settings)
        out["codac"] = codac
    table = Table(
        box=box.SIMPLE_HEAD,
        title=f"Hull / sampled feasible, image-only frames of paper-clean (seed {seed}, "
        f"{len(frames)} frames, medians)",
        caption="ratio: paving hull width / hull of sampled feasible poses (witness-verified); "
        "lost: sampled feasible poses outside the paving (must be 0)",
    )
    for col in ("setting", "x", "y", "yaw", "ms/frame", "cpu ms", "ctc", "lost"):
        table.add_column(col, justify="left" if col == "setting" else "right", no_wrap=True)
    for label, r in out.items():
        if label == "codac":
            continue
        table.add_row(
            label, f"{r['ratio_x']:.3f}", f"{r['ratio_y']:.3f}", f"{r['ratio_yaw']:.3f}",
            f"{r['ms_per_frame']:.1f}", f"{r['cpu_ms_per_frame']:.1f}",
            f"{r['contractions']:.0f}", str(r["lost_samples"]),
        )  # fmt: skip
    console.print(table)
    console.print(
        f"sampled feasible poses per frame: median {int(np.median(coverage_n))}, "
        f"min {min(coverage_n)}",
        markup=False,
        highlight=False,
    )
    if codac:
        _print_codac(console, codac)
    return out


def _codac_rows(frames, sampled, bounds, eps_xy, settings) -> dict:
    """codac at ``eps_xy`` (and the matching yaw ε) vs each of our settings, same frames."""
    from ivpose.evaluation.reference import solve_frame_codac

    eps = DEFAULT_EPS.copy()
    eps[0] = eps[1] = eps_xy
    eps[5] = np.deg2rad(0.25) * eps_xy / 0.01  # codac's yaw ε: 0.25° per cm of x, y
    ratios, times, ours = [], [], {s.label: [] for s in settings}
    for prob, truth in frames:
        lo, hi = prob.prior_lo.copy(), prob.prior_hi.copy()
        lo[:2], hi[:2] = truth[:2] - 0.5, truth[:2] + 0.5
        lo[5], hi[5] = truth[5] - np.deg2rad(10.0), truth[5] + np.deg2rad(10.0)
        samples = sampled[id(prob)]
        t0 = time.process_time()
        h_lo, h_hi, _, _ = solve_frame_codac(
            prob.camera, prob.landmarks, prob.uv, lo, hi, bounds, eps
        )
        times.append(time.process_time() - t0)
        ratios.append(hull_ratio(h_lo, h_hi, samples))
        for s in settings:  # ours from the same bounded prior, CPU time
            t0 = time.process_time()
            sp = solve_frame(
                prob.camera, prob.landmarks, prob.uv, lo, hi, bounds, s.eps,
                eps_rel=s.eps_rel, shave=s.shave, centred=s.centred, lp=s.lp,
            )  # fmt: skip
            ours[s.label].append((time.process_time() - t0, hull_ratio(*sp.hull(), samples)))
    med = np.median(np.array(ratios), axis=0)
    return {
        "eps_xy": eps_xy,
        "n_frames": len(frames),
        "cpu_s_per_frame": float(np.median(times)),
        "ratio": tuple(float(v) for v in med),
        "ours": {
            label: {
                "cpu_s_per_frame": float(np.median([t for t, _ in v])),
                "ratio": tuple(float(x) for x in np.median(np.array([r for _, r in v]), axis=0)),
                "speedup": float(np.median([c / t for c, (t, _) in zip(times, v, strict=True)])),
            }
            for label, v in ours.items()
        },
    }


def _print_codac(console, c: dict) -> None:
    from rich import box
    from rich.table import Table

    table = Table(
        box=box.SIMPLE_HEAD,
        title=f"ours vs codac (ε {100 * c['eps_xy']:g} cm), {c['n_frames']} frames, "
        "bounded prior 1 m × 1 m × 20°, CPU time",
        caption="tighter: every ratio of ours ≤ codac's; speed-up: median of per-frame ratios",
    )
    for col in ("solver", "x", "y", "yaw", "cpu ms/frame", "codac / ours", "tighter"):
        table.add_column(col, justify="left" if col == "solver" else "right", no_wrap=True)
    cr = c["ratio"]
    table.add_row("codac", *(f"{v:.3f}" for v in cr), f"{1e3 * c['cpu_s_per_frame']:.0f}", "1",
                  "-")  # fmt: skip
    for label, o in c["ours"].items():
        r = o["ratio"]
        tighter = all(a <= b for a, b in zip(r, cr, strict=True))
        table.add_row(
            label, *(f"{v:.3f}" for v in r), f"{1e3 * o['cpu_s_per_frame']:.1f}",
            f"{o['speedup']:.0f}×", "yes" if tighter else "no",
        )  # fmt: skip
    console.print(table)
