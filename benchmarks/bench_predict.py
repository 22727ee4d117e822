"""Benchmark of ``ivpose.estimation.prediction``: box growth, tightness, timing, codac comparison.

Run::

    .venv/bin/python benchmarks/bench_predict.py            # everything (~1 min)
    .venv/bin/python benchmarks/bench_predict.py --no-codac # without the codac part

Prints markdown tables (copied into ``docs/prediction.md``).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from ivpose.estimation.prediction import Predictor, _propagate_kernel, step
from ivpose.model.camera import euler_rates, euler_zyx_to_matrix

BOUNDS = np.array([0.1, 0.1, 0.1, 0.005, 0.005, 0.005])  # paper: ±0.1 m/s, ±0.005 rad/s
U_TYPICAL = np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.2])  # 0.3 m/s forward, 0.2 rad/s yaw rate
POINT = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
BOX_LO = np.array([-0.25, -0.25, 0.999, -0.002, -0.002, -math.radians(5.0)])
BOX_HI = np.array([0.25, 0.25, 1.001, 0.002, 0.002, math.radians(5.0)])
NAMES = ["x (m)", "y (m)", "z (m)", "roll (mrad)", "pitch (mrad)", "yaw (mrad)"]
SCALE = np.array([1, 1, 1, 1e3, 1e3, 1e3])


def _fmt(w: np.ndarray) -> str:
    return " | ".join(f"{v:.4f}" if k < 3 else f"{v:.2f}" for k, v in enumerate(w * SCALE))


def _kin(q: np.ndarray, u: np.ndarray) -> np.ndarray:
    rot = euler_zyx_to_matrix(q[3], q[4], q[5])
    return np.concatenate([np.einsum("ijm,jm->im", rot, u[:3]), euler_rates(q[3], q[4], u[3:])])


def _bang_bang_hull(lo, hi, horizon, m=6000, seed=0):
    """Inner estimate of the reachable hull: corners, extreme inputs switching once."""
    rng = np.random.default_rng(seed)
    q = lo[:, None] + (hi - lo)[:, None] * rng.integers(0, 2, (6, m))
    e1 = np.sign(rng.uniform(-1, 1, (6, m))) * BOUNDS[:, None]
    e2 = np.sign(rng.uniform(-1, 1, (6, m))) * BOUNDS[:, None]
    switch = rng.uniform(0, horizon, m)
    n = 400
    h = horizon / n
    for k in range(n):
        t = k * h
        uu = U_TYPICAL[:, None] + np.where(t + 0.5 * h < switch, e1, e2)
        k1 = _kin(q, uu)
        k2 = _kin(q + 0.5 * h * k1, uu)
        k3 = _kin(q + 0.5 * h * k2, uu)
        k4 = _kin(q + h * k3, uu)
        q = q + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return q.max(axis=1) - q.min(axis=1)


def growth() -> None:
    u_lo, u_hi = U_TYPICAL - BOUNDS, U_TYPICAL + BOUNDS
    print("\n## Box width over a 1 s prediction (max_step 0.02 s)\n")
    print("| start | t (s) | " + " | ".join(NAMES) + " |")
    print("|---|---|" + "---|" * 6)
    for name, lo, hi in (("point", POINT, POINT), ("paper box", BOX_LO, BOX_HI)):
        print(f"| {name} | 0 | {_fmt(hi - lo)} |")
        for t in (0.14, 0.5, 1.0):
            o_lo, o_hi = step(lo, hi, u_lo, u_hi, t)
            print(f"| {name} | {t} | {_fmt(o_hi - o_lo)} |")
    print("\n## Tightness at 1 s: ratio to the bang-bang inner hull (6000 RK4 trajectories)\n")
    print("| start | variant | " + " | ".join(NAMES) + " |")
    print("|---|---|" + "---|" * 6)
    for name, lo, hi in (("point", POINT, POINT), ("paper box", BOX_LO, BOX_HI)):
        inner = _bang_bang_hull(lo, hi, 1.0)
        print(f"| {name} | inner hull (width) | {_fmt(inner)} |")
        for label, kw in (
            ("tight, h=0.02", {}),
            ("naive, h=0.02", {"tight": False}),
            ("tight, h=0.02, no refinement", {"n_refine": 0}),
            ("tight, h=0.005", {"max_step": 0.005}),
            ("tight, h=0.001", {"max_step": 0.001}),
        ):
            o_lo, o_hi = step(lo, hi, u_lo, u_hi, 1.0, **kw)
            ratio = (o_hi - o_lo) / inner
            print(f"| {name} | {label} | " + " | ".join(f"{r:.4f}" for r in ratio) + " |")


def timing(n: int = 4000) -> None:
    t_rows = np.arange(0.0, 100.0, 0.01)  # 100 Hz rows, as the simulator writes them
    vel = np.column_stack([t_rows] + [np.full_like(t_rows, v) for v in U_TYPICAL])
    pred = Predictor(vel, BOUNDS[0], BOUNDS[3])
    starts = np.random.default_rng(0).uniform(0.0, 90.0, n)
    print("\n## Time per call (100 Hz velocity rows, max_step 0.02 s)\n")
    print("| span | rows crossed | Predictor.propagate (median) | kernel only (median) |")
    print("|---|---|---|---|")
    for span in (0.02, 0.14, 1.0):
        pred.propagate(BOX_LO, BOX_HI, 0.0, span)  # compile / warm
        per = np.empty(n)
        ker = np.empty(n)
        for k, t0 in enumerate(starts):
            a = time.perf_counter()
            pred.propagate(BOX_LO, BOX_HI, t0, t0 + span)
            per[k] = time.perf_counter() - a
            lo, hi = BOX_LO.copy(), BOX_HI.copy()
            a = time.perf_counter()
            _propagate_kernel(
                lo, hi, t0, t0 + span, pred.times, pred.rows_lo, pred.rows_hi, 0.02, True, 0
            )
            ker[k] = time.perf_counter() - a
        print(
            f"| {span} s | {round(span / 0.01)} | {np.median(per) * 1e6:.1f} µs "
            f"| {np.median(ker) * 1e6:.1f} µs |"
        )


def codac_comparison(horizon: float = 1.0) -> None:
    try:
        import codac
    except ImportError:
        print("\ncodac not installed: comparison skipped")
        return
    version = getattr(codac, "__version__", "?")
    print(f"\n## codac {version} (CtcLohner, CtcDeriv) vs ivpose, paper box, {horizon} s\n")
    sin, cos, tan = codac.sin, codac.cos, codac.tan

    def field(r, p, y, vx, vy, vz, wx, wy, wz):
        qq = wy * sin(r) + wz * cos(r)
        return codac.vec(
            cos(y) * cos(p) * vx
            + (cos(y) * sin(p) * sin(r) - sin(y) * cos(r)) * vy
            + (cos(y) * sin(p) * cos(r) + sin(y) * sin(r)) * vz,
            sin(y) * cos(p) * vx
            + (sin(y) * sin(p) * sin(r) + cos(y) * cos(r)) * vy
            + (sin(y) * sin(p) * cos(r) - cos(y) * sin(r)) * vz,
            -sin(p) * vx + cos(p) * sin(r) * vy + cos(p) * cos(r) * vz,
            wx + tan(p) * qq,
            wy * cos(r) - wz * sin(r),
            qq / cos(p),
        )

    box0 = [[a, b] for a, b in zip(BOX_LO, BOX_HI, strict=True)]
    u_box = [[a - c, a + c] for a, c in zip(U_TYPICAL, BOUNDS, strict=True)]
    rows = []
    # (a) inputs as constant states (u' = 0): 12-D; codac's vec() takes <= 10 terms, so pad
    x = codac.VectorVar(12)
    pad = codac.Matrix(np.vstack([np.eye(6), np.zeros((6, 6))]))
    f12 = codac.AnalyticFunction([x], pad * field(*(x[k] for k in range(3, 12))))
    # (b) inputs as interval constants inside f: 6-D
    x6 = codac.VectorVar(6)
    consts = [codac.Interval(a, b) for a, b in u_box]
    f6 = codac.AnalyticFunction([x6], field(x6[3], x6[4], x6[5], *consts))
    for label, f, dim, init in (
        ("CtcLohner, u as constant states (12-D)", f12, 12, box0 + u_box),
        ("CtcLohner, u as interval constants in f (6-D)", f6, 6, box0),
    ):
        for dt in (0.02, 0.01):
            tube = codac.SlicedTube(
                codac.create_tdomain(codac.Interval(0, horizon), dt), codac.IntervalVector(dim)
            )
            tube.set(codac.IntervalVector(init), 0.0)
            a = time.perf_counter()
            tube = codac.CtcLohner(f).contract(tube, codac.TimePropag.FWD)
            el = time.perf_counter() - a
            gate = tube(horizon)
            w = np.array([gate[k].diam() for k in range(6)])
            rows.append((f"{label}, slices {dt}", w, el))
    # (c) the inclusion in codac: tube constraint x' ∈ v (CtcDeriv), v = f(x, [u]) per slice
    u_iv = codac.IntervalVector(u_box)
    f_xu = codac.AnalyticFunction([x], field(*(x[k] for k in range(3, 12))))
    for dt in (0.02, 0.01):
        tdomain = codac.create_tdomain(codac.Interval(0, horizon), dt)
        wide = [[a - 10.0, b + 10.0] for a, b in box0]
        tube = codac.SlicedTube(tdomain, codac.IntervalVector(wide))
        tube.set(codac.IntervalVector(box0), 0.0)
        v = codac.SlicedTube(tdomain, codac.IntervalVector(6))
        ctc = codac.CtcDeriv()
        a = time.perf_counter()
        previous = None
        for _ in range(20):
            for sx, sv in zip(tube, v, strict=True):
                if not sx.is_gate():
                    sv.set(f_xu.eval(codac.cart_prod(sx.codomain(), u_iv)))
            ctc.contract(tube, v)
            gate = tube(horizon)
            w = np.array([gate[k].diam() for k in range(6)])
            if previous is not None and np.array_equal(w, previous):
                break
            previous = w
        rows.append(
            (f"CtcDeriv fixed point, x' ∈ f(x, [u]), slices {dt}", w, time.perf_counter() - a)
        )
    for dt in (0.02, 0.01):
        a = time.perf_counter()
        o_lo, o_hi = step(BOX_LO, BOX_HI, U_TYPICAL - BOUNDS, U_TYPICAL + BOUNDS, horizon, dt)
        rows.append(
            (
                f"ivpose.estimation.prediction.step, max_step {dt}",
                o_hi - o_lo,
                time.perf_counter() - a,
            )
        )
        o_lo, o_hi = step(
            BOX_LO, BOX_HI, U_TYPICAL - BOUNDS, U_TYPICAL + BOUNDS, horizon, dt, tight=False
        )
        rows.append(
            (f"ivpose.estimation.prediction.step, naive, max_step {dt}", o_hi - o_lo, float("nan"))
        )
    inner = _bang_bang_hull(BOX_LO, BOX_HI, horizon)
    rows.append(("bang-bang inner hull (RK4 samples)", inner, float("nan")))
    print("| method | " + " | ".join(NAMES) + " | time |")
    print("|---|" + "---|" * 7)
    for label, w, el in rows:
        shown = "–" if math.isnan(el) else f"{el * 1e3:.2f} ms"
        print(f"| {label} | {_fmt(w)} | {shown} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-codac", action="store_true")
    args = ap.parse_args()
    growth()
    timing()
    if not args.no_codac:
        codac_comparison()


if __name__ == "__main__":
    main()
