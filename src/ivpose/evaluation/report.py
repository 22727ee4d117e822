"""``report.md`` and rich tables of the paper experiment.

Both are rendered from the ``experiment.json`` dict returned by
:func:`ivpose.evaluation.experiment.run_paper_experiment`, through the same table
builders (:func:`table1`, :func:`table1_extra`, :func:`table2`), so the
terminal and the report cannot disagree. Measured cells hold one seed's
value, or ``mean ± std`` over the seeds of a sweep; rows labelled "paper"
hold the paper's published values.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from rich.console import Console

#: A table: title, header, rows (all cells already formatted as text).
Table = tuple[str, list[str], list[list[str]]]

LABELS = {
    "ivpose": "ivpose centre (ours)",
    "hybrid": "ivpose hybrid (ours)",
    "ekf": "EKF",
    "pnp": "PnP",
    "pnp-ransac": "PnP-RANSAC",
}
#: What each method states about its error (the uncertainty whose containment is measured).
STATED = {
    "ivpose": "guaranteed domain (hull)",
    "hybrid": "guaranteed domain (hull)",
    "ekf": "±3σ box of its covariance",
    "pnp": "nothing",
    "pnp-ransac": "nothing",
}
PAPER_LABELS = {"ivpose": "paper: ours", "ekf": "paper: EKF"}
STATS = ("mean", "median", "p95", "max")
TABLE2_ROWS = (
    ("err2d_mean_cm", "mean 2D error (cm)", 2),
    ("yaw_mean_deg", "mean yaw error (deg)", 2),
    ("x_width_cm", "x domain width (cm)", 1),
    ("y_width_cm", "y domain width (cm)", 1),
    ("yaw_width_deg", "yaw domain width (deg)", 1),
)


def fmt(value: Any, digits: int = 2, pct: bool = False) -> str:
    """Format a number, ``None`` (``-``) or a sweep leaf ``{"mean", "std"}`` (``m ± s``)."""
    scale = 100.0 if pct else 1.0
    unit = " %" if pct else ""
    if isinstance(value, dict):
        m, s = value.get("mean"), value.get("std")
        if m is None:
            return "-"
        if s is None:
            return f"{m * scale:.{digits}f}{unit}"
        return f"{m * scale:.{digits}f} ± {s * scale:.{digits}f}{unit}"
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value * scale:.{digits}f}{unit}"


def _source(result: dict, sweep: bool, name: str) -> dict:
    """Table ``name`` of the primary seed, or its sweep statistics."""
    if sweep:
        return (result.get("sweep") or {}).get(name) or {}
    return result[name][str(result["seed"])]


def table1(result: dict, sweep: bool = False) -> Table:
    """Table I: yaw and 2-D horizontal absolute errors, measured beside the paper's."""
    tab = _source(result, sweep, "table1")
    paper = result["paper"]["table1"]
    rows = []
    for method in LABELS:
        if method not in tab:
            continue
        for key, what in (("yaw_deg", "yaw (deg)"), ("err2d_cm", "2D horizontal (cm)")):
            rows.append([f"{LABELS[method]}: {what}", *(fmt(tab[method][key][s]) for s in STATS)])
            if method in paper:
                rows.append(
                    [
                        f"{PAPER_LABELS[method]}: {what}",
                        *(fmt(paper[method][key][s]) for s in STATS),
                    ]
                )
    n = len(result["seeds"])
    title = "Table I - horizontal position and yaw absolute errors"
    title += f" (mean ± std over {n} seeds)" if sweep else f" (seed {result['seed']})"
    return title, ["error", "mean", "median", "95 %", "max"], rows


def table1_extra(result: dict, sweep: bool = False) -> Table:
    """Containment, fault rate and run time of each method of Table I."""
    tab = _source(result, sweep, "table1")
    d = 1 if sweep else 2  # decimals of percentages
    rows = []
    for method in LABELS:
        if method not in tab:
            continue
        r = tab[method]
        cov = r.get("covariance") or {}
        box = cov.get("box3sigma_rate")  # a point estimator's stated uncertainty (EKF)
        row = [
            LABELS[method],
            fmt(r["containment_rate"] if box is None else box, d, pct=True),
            fmt(r["containment_rate_image"] if box is None else box, d, pct=True),
            fmt(r.get("containment_rate_in_bounds"), d, pct=True),
            fmt(cov.get("chi2_99_rate"), d, pct=True),
            fmt(cov.get("nees_mean"), 1),
            fmt(r["fault_rate"], d, pct=True),
            fmt(r["n_faults"], 1 if sweep else 0),
            fmt(r["n_image"], 0),
            fmt(r["wall_time_s"], 2),
            fmt(r.get("cpu_time_s"), 2),
            fmt(r["real_time_factor"], 1),
            fmt(r.get("real_time_factor_cpu"), 1),
        ]
        rows.append(row)
    paper_fault = fmt(result["paper"]["fault_rate"], 1, pct=True)
    rows.append(["paper: ours", *["-"] * 5, paper_fault, "-", "545", "-", "-", "-", "-"])
    header = [
        "method", "contained (all)", "contained (image)", "contained (in-bound epochs)",
        "χ² 99 % ellipsoid", "NEES mean", "fault rate", "faults", "images",
        "wall (s)", "CPU (s)", "x real time (wall)", "x real time (CPU)",
    ]  # fmt: skip
    if sweep:  # narrower: no image count, no wall-clock columns (they measure the load)
        keep = [0, 1, 2, 3, 4, 5, 6, 7, 10, 12]
        header = [header[j] for j in keep]
        rows = [[r[j] for j in keep] for r in rows]
    title = "Table I (cont.) - guarantee, faults (empty set / no solution) and run time"
    title += " (mean ± std)" if sweep else ""
    return title, header, rows


def table_integrity(result: dict, sweep: bool = False) -> Table:
    """What each method states about its error, how often it holds, protection levels."""
    tab = _source(result, sweep, "table1")
    d = 1 if sweep else 2
    rows = []
    for method in LABELS:
        if method not in tab:
            continue
        r = tab[method]
        cov = r.get("covariance") or {}
        pl = r.get("protection") or {}
        err = pl.get("mean_true_error") or {}
        holds = cov.get("box3sigma_rate") if cov else r.get("containment_rate_image")
        rows.append(
            [
                LABELS[method],
                STATED[method],
                fmt(holds, d, pct=True),
                fmt(r.get("containment_rate_in_bounds"), d, pct=True),
                fmt(r.get("containment_rate_out_of_bounds"), d, pct=True),
                fmt(cov.get("nees_in_interval_rate"), d, pct=True),
                _scaled(pl.get("hpl_m"), 100.0),
                _scaled(err.get("horizontal_m"), 100.0),
                _scaled(pl.get("ypl_rad"), 180.0 / math.pi),
                _scaled(err.get("yaw_rad"), 180.0 / math.pi),
                fmt(pl.get("n_exceeded"), 1 if sweep else 0),
            ]
        )
    header = [
        "method", "stated uncertainty", "holds the truth (image)", "in-bound epochs",
        "other epochs", "NEES in 99 % interval", "mean HPL (cm)", "mean 2D error (cm)",
        "mean YPL (deg)", "mean yaw error (deg)", "error > level",
    ]  # fmt: skip
    title = "Table I (integrity) - stated uncertainty, containment and protection levels"
    title += " (mean ± std)" if sweep else ""
    return title, header, rows


def table_error_models(result: dict) -> Table:
    """Table I on each tracker error model: errors, stated uncertainty, protection levels.

    The experiment's own flight (primary seed, ±1 mm) first, then each
    scenario of ``result["error_models"]``.
    """
    blocks = {result["scenario"]: result["table1"][str(result["seed"])]}
    blocks.update(result.get("error_models") or {})
    rows = []
    for scenario, tab in blocks.items():
        for method in LABELS:
            if method not in tab:
                continue
            r = tab[method]
            cov = r.get("covariance") or {}
            pl = r.get("protection") or {}
            holds = cov.get("box3sigma_rate") if cov else r.get("containment_rate_image")
            rows.append(
                [
                    scenario,
                    LABELS[method],
                    f"{fmt(r['err2d_cm']['mean'])} / {fmt(r['err2d_cm']['max'])}",
                    f"{fmt(r['yaw_deg']['mean'], 3)} / {fmt(r['yaw_deg']['max'])}",
                    f"{STATED[method]}: {fmt(holds, 2, pct=True)}"
                    if STATED[method] != "nothing"
                    else "nothing",
                    fmt(r.get("containment_rate_in_bounds"), 2, pct=True),
                    _scaled(pl.get("hpl_m"), 100.0),
                    _scaled(pl.get("ypl_rad"), 180.0 / math.pi),
                    fmt(pl.get("n_exceeded"), 0),
                ]
            )
    header = [
        "scenario", "method", "2D error mean / max (cm)", "yaw error mean / max (deg)",
        "stated uncertainty holds the truth (image)", "in-bound epochs", "mean HPL (cm)",
        "mean YPL (deg)", "error > level",
    ]  # fmt: skip
    title = f"Table I on each tracker error model (seed {result['seed']}, ±1 mm)"
    return title, header, rows


def _scaled(value: Any, k: float) -> str:
    """``fmt`` of ``value * k`` (plain numbers or sweep leaves)."""
    if isinstance(value, dict):
        m, sd = value.get("mean"), value.get("std")
        value = {"mean": None if m is None else m * k, "std": None if sd is None else sd * k}
        return fmt(value)
    return fmt(None if value is None else value * k)


def table2(result: dict, sweep: bool = False) -> Table:
    """Table II: mean errors and domain widths for each altitude bound, beside the paper's."""
    tab = _source(result, sweep, "table2")
    paper = result["paper"]["table2"]
    labels = [k for k in paper if k in tab] + [k for k in tab if k not in paper]
    rows = []
    for key, name, digits in TABLE2_ROWS:
        rows.append([name, *(fmt(tab[b][key], digits) for b in labels)])
        rows.append(
            ["  paper", *(fmt(paper[b][key], digits) if b in paper else "-" for b in labels)]
        )
    d = 1 if sweep else 2
    rows.append(["fault rate", *(fmt(tab[b]["fault_rate"], d, pct=True) for b in labels)])
    rows.append(["containment", *(fmt(tab[b]["containment_rate"], d, pct=True) for b in labels)])
    rows.append(["wall time (s)", *(fmt(tab[b]["wall_time_s"], 1) for b in labels)])
    rows.append(["CPU time (s)", *(fmt(tab[b].get("cpu_time_s"), 1) for b in labels)])
    title = "Table II - mean error and domain width w.r.t. the altitude uncertainty"
    title += " (mean ± std)" if sweep else f" (seed {result['seed']})"
    return title, ["altitude uncertainty", *(f"±{_pretty(b)}" for b in labels)], rows


def _pretty(label: str) -> str:
    """``'1mm' -> '1 mm'``."""
    for unit in ("mm", "cm"):
        if label.endswith(unit):
            return f"{label[: -len(unit)]} {unit}"
    return label


def tables(result: dict) -> list[Table]:
    """Every table of the report, in order."""
    out = [table1(result), table1_extra(result), table_integrity(result)]
    if result.get("error_models"):
        out.append(table_error_models(result))
    out.append(table2(result))
    if result.get("sweep"):
        out += [
            table1(result, True), table1_extra(result, True), table_integrity(result, True),
            table2(result, True),
        ]  # fmt: skip
    return out


def markdown_table(table: Table) -> str:
    """A table as GitHub markdown (title in bold above it)."""
    title, header, rows = table
    lines = [f"**{title}**", "", "| " + " | ".join(header) + " |"]
    lines.append("|" + "|".join([" --- "] + [" ---: "] * (len(header) - 1)) + "|")
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def print_tables(console: Console, result: dict) -> None:
    """Print every table of the report as a rich table."""
    from rich.table import Table as RichTable

    for title, header, rows in tables(result):
        t = RichTable(title=title, title_justify="left")
        for j, h in enumerate(header):
            t.add_column(h, justify="left" if j == 0 else "right")
        for r in rows:
            paper = r[0].lstrip().startswith("paper")
            t.add_row(*r, style="dim italic" if paper else None)
        console.print(t)


def _config_lines(result: dict) -> list[str]:
    c, b = result["config"], result["bounds"]
    seeds = result["seeds"]
    seed_text = str(seeds[0]) if len(seeds) == 1 else f"{seeds[0]}..{seeds[-1]} ({len(seeds)})"
    eps_z = "not bisected" if c["eps"][2] is None else f"{c['eps'][2]} m"
    return [
        f"- scenario: `{result['scenario']}` (simulated), seed(s): {seed_text}",
        f"- flight: {result['duration_s']:.2f} s, {result['n_frames']} image frames",
        f"- bounds: pixel ±{b['pixel']:g} px, landmarks ±{1000 * b['landmark']:g} mm, "
        f"attitude ±{b['attitude']:g} rad, velocity ±{b['velocity']:g} m/s, "
        f"angular rate ±{b['angular_rate']:g} rad/s, altitude "
        + ", ".join(f"±{_pretty(k)}" for k in result["datasets"]),
        f"- paving precision eps: x {c['eps_x_cm']:g} cm, y {c['eps_y_cm']:g} cm, "
        f"yaw {c['eps_yaw_deg']:g} deg (z, roll, pitch {eps_z}), at most {c['max_boxes']} "
        "contractions per frame",
        f"- prediction: {'on' if c['use_prediction'] else 'off'}, "
        f"{c['predict_rate_hz']:g} Hz predict epochs, integration step ≤ {c['max_step_s']:g} s; "
        f"fault policy `{c['fault_policy']}`",
        f"- processes: {result['jobs']}",
    ]


def _timing_lines(result: dict) -> list[str]:
    tm = result["timing"]
    t1 = result["table1"][str(result["seed"])]
    lines = [
        f"- total run time of the experiment: {tm['total_wall_s']:.1f} s "
        f"(estimator runs {tm['estimator_runs_wall_s']:.1f} s wall, {result['jobs']} processes; "
        f"Numba compile / cache load {fmt(tm.get('warmup_s'), 1)} s, outside the timed runs)",
    ]
    if "ivpose" in t1:
        r = t1["ivpose"]
        lines.append(
            f"- ivpose (±1 mm): {fmt(r['wall_time_s'], 1)} s wall, "
            f"{fmt(r.get('cpu_time_s'), 1)} s CPU for {result['duration_s']:.1f} s of flight = "
            f"{fmt(r['real_time_factor'], 1)}x real time by the wall clock, "
            f"{fmt(r.get('real_time_factor_cpu'), 1)}x by CPU time (the worker processes "
            "share the machine with each other and with other users; CPU time excludes that)"
        )
    return lines


def _fault_lines(result: dict) -> list[str]:
    f = result["fault_detection"]
    tr = result["tracking"]
    within = fmt(tr["within_bound"], 1, pct=True)
    paper_within = fmt(result["paper"]["tracking_within_bound"], 0, pct=True)
    return [
        f"- tracking errors within ±{result['bounds']['pixel']:g} px: {within} of "
        f"{tr['n_detections']} detections (paper: {paper_within}); "
        f"largest {fmt(tr['max_px'], 1)} px",
        f"- frames with an out-of-bound detection: {f['n_faulty_frames']} "
        f"({f['n_burst_frames']} with a tracker-failure burst)",
        f"- faults detected (empty set): {f['n_flagged']} of {f['n_frames']} image epochs; "
        f"{f['n_detected']} on faulty frames ({f['n_burst_detected']} of the "
        f"{f['n_burst_frames']} burst frames), {f['n_missed']} faulty frames missed, "
        f"{f['n_false_alarms']} on frames without an out-of-bound detection",
    ]


def _ranking_lines(result: dict) -> list[str]:
    """Which method has the lowest mean 2-D error here, and in the paper (data-driven)."""
    t1 = result["table1"][str(result["seed"])]
    means = {m: r["err2d_cm"]["mean"] for m, r in t1.items() if r["err2d_cm"]["mean"] is not None}
    if not means:
        return []
    order = sorted(means, key=means.get)
    ranked = ", ".join(f"{LABELS[m]} {means[m]:.2f} cm" for m in order)
    paper = result["paper"]["table1"]
    paper_order = sorted(paper, key=lambda m: paper[m]["err2d_cm"]["mean"])
    paper_ranked = ", ".join(
        f"{LABELS[m]} {paper[m]['err2d_cm']['mean']:.2f} cm" for m in paper_order
    )
    same = [m for m in order if m in paper] == paper_order
    return [
        f"Mean 2-D error, lowest first (seed {result['seed']}): {ranked}. "
        f"Paper: {paper_ranked}. The paper's ranking of ivpose and the EKF is "
        + ("reproduced." if same else "**not** reproduced on this simulated flight.")
    ]


def render(result: dict) -> str:
    """The whole ``report.md`` text."""
    seeds = result["seeds"]
    cmd = f"ivpose experiment paper --out DIR --seed {result['seed']}"
    if len(seeds) > 1:
        cmd += f" --seeds {len(seeds)}"
    if result.get("requested_duration_s") is not None:
        cmd += f" --duration {result['requested_duration_s']:g}"
    parts = [
        "# Paper experiment: Kenmogne, Drevelle & Marchand, IROS 2017, section V",
        "",
        "Simulated reproduction of the paper's flight, localized by ivpose (interval "
        "set inversion with guaranteed prediction), an EKF and frame-by-frame PnP. "
        "Every measured number is computed by `ivpose.evaluation.score` from the result folders "
        "below, read back from disk, against the dataset's ground truth; the estimators "
        "never see the ground truth. Rows labelled *paper* are the published values "
        "(a real flight, not this simulation).",
        "",
        f"Re-run: `{cmd}`",
        "",
        "## Configuration",
        "",
        *_config_lines(result),
        "",
        "## Run time",
        "",
        *_timing_lines(result),
        "",
    ]
    if result.get("baselines_missing"):
        parts += [f"> Baselines unavailable: {result['baselines_missing']}", ""]
    parts += [
        "## Table I",
        "",
        markdown_table(table1(result)),
        markdown_table(table1_extra(result)),
        markdown_table(table_integrity(result)),
    ]
    if result.get("error_models"):
        parts += [
            markdown_table(table_error_models(result)),
            "The same estimators on the same flight plan with other tracker error models: "
            + ", ".join(f"`{em}`" for em in result["error_models"])
            + " (`paper-clean`: every error within its bound, no outlier; `paper-correlated`: "
            "per landmark and axis a Gauss-Markov bias, 1.6 px, 1.5 s, plus 0.5 px jitter, "
            "clipped to the bound, like a blob tracker). Datasets and results in "
            "`error-models/<scenario>/`.",
            "",
        ]
    parts += [*_ranking_lines(result), ""]
    parts += [
        "Containment: fraction of `ok` epochs whose stated uncertainty holds the true pose: "
        "the hull of the guaranteed domain (ivpose; the centre and the hybrid share it), the "
        "±3σ box of the covariance (EKF; also its 99 % χ² ellipsoid, 6 degrees of freedom, and "
        "its NEES, 6 when consistent); PnP states nothing. *In-bound epochs*: ivpose's image "
        "epochs for which no frame since the last restart (fault), itself included, has an "
        "injected out-of-bound detection - the epochs the guarantee is about; *other epochs* "
        "used an out-of-bound detection that was not detected. Protection levels (HPL, YPL) "
        "bound the error of the reported estimate whenever the domain holds the truth; "
        "*error > level* counts the ok epochs where the error exceeded one (only possible "
        "outside the guarantee). Fault rate: image epochs with an empty solution set (ivpose), "
        "without an initialised filter (EKF) or without a PnP solution (PnP). The hybrid is the "
        "same EKF kept inside the guaranteed domain and smoothed over the flight (RTS: each "
        "epoch also uses the later measurements, which the causal EKF cannot; `ivpose run "
        "--estimate hybrid-causal` reports the unsmoothed filter).",
        "",
        "## Fault detection (ivpose, ±1 mm)",
        "",
        *_fault_lines(result),
        "",
        "## Table II",
        "",
        markdown_table(table2(result)),
    ]
    if result.get("sweep"):
        parts += [
            f"## Seed sweep ({len(seeds)} seeds: {seeds[0]}..{seeds[-1]})",
            "",
            "Mean ± sample standard deviation (ddof = 1) over seeds.",
            "",
            markdown_table(table1(result, True)),
            markdown_table(table1_extra(result, True)),
            markdown_table(table_integrity(result, True)),
            markdown_table(table2(result, True)),
        ]
        fd = result["sweep"].get("fault_detection") or {}
        if fd:
            parts += [
                f"Fault detection per seed: {fmt(fd['n_flagged'], 1)} faults flagged, "
                f"{fmt(fd['n_detected'], 1)} on faulty frames, {fmt(fd['n_missed'], 1)} faulty "
                f"frames missed, {fmt(fd['n_false_alarms'], 1)} false alarms, out of "
                f"{fmt(fd['n_faulty_frames'], 1)} faulty frames.",
                "",
            ]
    figs = result["figures"]
    captions = {
        "fig6": "Fig. 6 - tracking error of every detection against the reprojection of "
        "the true pose, with the ±4.5 px bound",
        "fig7": "Fig. 7 - pose subpaving at t = 0 s projected on x-y and ψ-y, true pose marked"
        + _fig7_note(result.get("subpaving_t0") or {}, result["bounds"]["pixel"]),
        "fig8": "Fig. 8 - bounds (blue) and midpoint error (black) of x, y, ψ relative to "
        "the ground truth at image epochs; gaps are faults",
        "fig9": "Fig. 9 - fault detections (empty sets) against the injected tracking failures",
        "fig_errors": "2-D horizontal error over time: ivpose vs EKF vs PnP",
    }
    parts += ["## Figures", ""]
    for key, rel in figs.items():
        parts += [f"### {captions.get(key, key)}", "", f"![{key}]({rel})", ""]
    parts += ["## Result folders", ""]
    parts += [f"- `{rel}/` - {name}" for name, rel in result["results"].items()]
    parts += [
        f"- `{rel}/` - dataset, altitude ±{_pretty(k)}" for k, rel in result["datasets"].items()
    ]
    if len(seeds) > 1:
        parts += [f"- `seeds/seed<N>/` - datasets and results of seeds {seeds[1]}..{seeds[-1]}"]
    parts += ["- `experiment.json` - every number of this report", ""]
    return "\n".join(parts)


def _fig7_note(info: dict, bound: float) -> str:
    """Whether Fig. 7's frame holds an injected out-of-bound detection (and the truth)."""
    faults = info.get("injected_faults")
    if faults is None:
        return ""
    if not faults:
        return " (every detection of this frame within its bound)"
    what = ", ".join(f"landmark {f['landmark_id']}: {f['error_px']:.1f} px" for f in faults)
    held = "holds" if info.get("contains_truth") else "does not hold"
    return (
        f" - this frame has an injected out-of-bound detection ({what}, bound "
        f"±{bound:g} px), so the guarantee does not apply; the subpaving {held} the truth"
    )


def write_report(path: str | Path, result: dict) -> Path:
    """Write ``report.md``; return its path."""
    path = Path(path)
    path.write_text(render(result), encoding="utf-8")
    return path
