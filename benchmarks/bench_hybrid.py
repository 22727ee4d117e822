"""Point estimates side by side: the hybrid, its causal filter, the domain centre, EKF, EKF-RTS.

Run::

    .venv/bin/python benchmarks/bench_hybrid.py          # paper, paper-clean, paper-correlated
    .venv/bin/python benchmarks/bench_hybrid.py --scenario paper --seed 3

For each scenario (77 s, the given seed) the estimators run on the blind copy
of the flight and are scored against its ground truth by
:func:`ivpose.evaluation.score.score`. Two error columns: over each method's
own ``ok`` image epochs, and over the epochs where every method has an
estimate (the set estimator writes none on its fault epochs). Prints a
markdown table (copied into ``docs/estimator.md``).
"""

from __future__ import annotations

import argparse
import math

from ivpose.baselines.ekf import run_ekf
from ivpose.estimation.estimator import EstimatorConfig, run_flight
from ivpose.estimation.protection import add_protection_levels
from ivpose.evaluation.experiment import blind
from ivpose.evaluation.score import score
from ivpose.fusion.hybrid import run_hybrid
from ivpose.fusion.smoother import run_rts
from ivpose.sim.simulate import simulate

SCENARIOS = ("paper", "paper-clean", "paper-correlated")


def _image_with_estimate(epochs) -> set[int]:
    return {int(e.frame) for e in epochs if e.kind == "image" and e.ok and e.estimate is not None}


def _fmt(d: dict) -> str:
    return f"{d['mean']:.3f} / {d['max']:.2f}"


def measure(scenario: str, seed: int) -> list[str]:
    """Markdown rows of one scenario."""
    ds = simulate(scenario, seed=seed)
    bd = blind(ds)
    centre, _ = run_flight(bd, EstimatorConfig())
    methods = {
        "hybrid (smoothed, default)": add_protection_levels(run_hybrid(bd, centre)),
        "hybrid-causal": add_protection_levels(run_hybrid(bd, centre, smooth=False)),
        "domain centre": add_protection_levels(centre),
        "EKF": run_ekf(bd),
        "EKF-RTS (no domain)": run_rts(bd),
    }
    common = set.intersection(*(_image_with_estimate(v) for v in methods.values()))
    rows = []
    for name, epochs in methods.items():
        own = score(ds, epochs)
        shared = score(ds, [e for e in epochs if e.kind != "image" or int(e.frame) in common])
        cont = own.containment_rate
        if cont is None and own.covariance is not None:
            cont_txt = f"3σ box {100 * own.covariance['box3sigma_rate']:.1f} %"
        else:
            cont_txt = "-" if cont is None else f"domain {100 * cont:.1f} %"
        pl = own.protection
        pl_txt = "-"
        if pl is not None:
            pl_txt = f"{100 * pl['hpl_m']:.1f} / {math.degrees(pl['ypl_rad']):.2f}"
        pl_txt += "" if pl is None else f" (exceeded {pl['n_exceeded']})"
        rows.append(
            f"| {scenario} | {name} | {_fmt(own.err2d_cm)} | {_fmt(own.yaw_deg)} | "
            f"{shared.err2d_cm['mean']:.3f} ({shared.n_scored}) | "
            f"{shared.yaw_deg['mean']:.4f} | {cont_txt} | {pl_txt} |"
        )
    return rows


def main() -> None:
    """Print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", action="append", choices=SCENARIOS)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    print(
        "| scenario | method | 2-D mean / max (cm) | yaw mean / max (°) | 2-D mean on common "
        "epochs (n) | yaw mean on common (°) | stated uncertainty holds the truth | "
        "mean HPL cm / YPL ° |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for sc in args.scenario or SCENARIOS:
        for row in measure(sc, args.seed):
            print(row, flush=True)


if __name__ == "__main__":
    main()
