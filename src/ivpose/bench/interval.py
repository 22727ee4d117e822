"""Interval micro-benchmark: ivpose batched form vs NumPy vectorized vs codac.

:func:`run_interval_bench` times, for batches of 1, 100 and 10,000
intervals, the cost per interval operation of

* **ivpose**: :mod:`ivpose.interval.batch` (one compiled loop per call over
  the whole batch, calling the scalar core function; includes the Python
  call and the allocation of the result arrays);
* **NumPy**: a plain vectorized NumPy version of the same operation (outward
  rounding by ``nextafter``, i.e. one ulp looser than tightest, written for
  the benchmark inputs; not used by ivpose, only for comparison);
* **codac**: codac's Python binding (``codac.Interval`` operators and
  functions, ``codac.MulOp.bwd``/``codac.SinOp.bwd`` for the reverse
  operations) in a Python loop over the batch, codac having no elementwise
  vectorized interval operations for these.

All three run on the same inputs in the same process, side by side. Times
are the best of several samples, in nanoseconds of thread CPU time per
interval (``time.thread_time_ns``: time spent waiting for a CPU on a busy
machine is not counted); the three implementations are sampled in turn
(interleaved) so that a change of the machine load affects them alike. codac sets
the process to upward rounding (it relies on it); its runs are done in
that mode and round-to-nearest, which ivpose's error-free rounding needs,
is restored afterwards. ``ivpose
bench`` calls :func:`run_interval_bench`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from ivpose.interval import batch
from ivpose.interval.batch import IntervalArray
from ivpose.interval.fpu import _libm, ensure_round_to_nearest, rounding_mode

OPS = ("add", "mul", "div", "sqr", "sin", "mul_rev", "sin_rev")
SIZES = (1, 100, 10_000)
_NEG = -np.inf
_POS = np.inf


# --- inputs -------------------------------------------------------------------------


def make_inputs(n: int, seed: int = 0) -> dict[str, IntervalArray]:
    """Random operands of ``n`` intervals: moderate widths, mixed signs.

    ``x`` and ``y`` have centres ~ N(0, 3) and widths ~ U(0, 2) (so some
    divisors contain zero); ``c = y * x`` widened, and ``s`` a sub-range of
    sin(x), so that the reverse operations have work to do.
    """
    rng = np.random.default_rng(seed)

    def iv(scale: float = 3.0, width: float = 2.0) -> IntervalArray:
        lo = rng.normal(0.0, scale, n)
        return IntervalArray(lo, lo + rng.uniform(0.0, width, n))

    x = iv()
    y = iv()
    x0 = IntervalArray(x.mid)
    c = batch.mul(y, x0) + IntervalArray(-0.5, 0.5)
    t = rng.uniform(-1.0, 0.8, n)
    s = IntervalArray(t, t + 0.2)
    xw = IntervalArray(x.lo * 5.0, x.lo * 5.0 + 10.0)
    return {"x": x, "y": y, "c": c, "s": s, "xw": xw}


# (operation) -> names of the operands in make_inputs
ARGS = {
    "add": ("x", "y"),
    "mul": ("x", "y"),
    "div": ("x", "y"),
    "sqr": ("x",),
    "sin": ("x",),
    "mul_rev": ("y", "c", "x"),
    "sin_rev": ("s", "xw"),
}


# --- ivpose batched -------------------------------------------------------------------

IVPOSE: dict[str, Callable] = {
    "add": batch.add,
    "mul": batch.mul,
    "div": batch.div,
    "sqr": batch.sqr,
    "sin": batch.sin,
    "mul_rev": batch.mul_rev,
    "sin_rev": batch.sin_rev,
}


# --- plain NumPy vectorized -------------------------------------------------------------


def _down(v: np.ndarray) -> np.ndarray:
    return np.nextafter(v, _NEG)


def _up(v: np.ndarray) -> np.ndarray:
    return np.nextafter(v, _POS)


def _np_mul(al, ah, bl, bh):
    with np.errstate(invalid="ignore"):
        p = np.stack([al * bl, al * bh, ah * bl, ah * bh])
    p = np.nan_to_num(p, nan=0.0, posinf=_POS, neginf=_NEG)  # 0 * inf = 0
    return _down(p.min(axis=0)), _up(p.max(axis=0))


def _np_div(al, ah, bl, bh):
    zero_in_b = (bl <= 0.0) & (bh >= 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.stack([al / bl, al / bh, ah / bl, ah / bh])
    lo = np.where(zero_in_b, _NEG, _down(q.min(axis=0)))
    hi = np.where(zero_in_b, _POS, _up(q.max(axis=0)))
    return lo, hi


def _np_sqr(al, ah):
    a2 = al * al
    b2 = ah * ah
    lo = np.where(al >= 0.0, a2, np.where(ah <= 0.0, b2, 0.0))
    hi = np.maximum(a2, b2)
    return np.where(lo > 0.0, _down(lo), 0.0), _up(hi)


def _np_sin(al, ah):
    two_pi = 2.0 * math.pi

    def has(phase):
        k = np.ceil((al - phase) / two_pi)
        return phase + k * two_pi <= ah

    fa = np.sin(al)
    fb = np.sin(ah)
    lo = _down(_down(np.minimum(fa, fb)))
    hi = _up(_up(np.maximum(fa, fb)))
    full = (ah - al) >= two_pi
    hi = np.where(full | has(math.pi / 2), 1.0, np.minimum(hi, 1.0))
    lo = np.where(full | has(-math.pi / 2), -1.0, np.maximum(lo, -1.0))
    return lo, hi


def _np_mul_rev(bl, bh, cl, ch, xl, xh):
    """{x in X : b*x in C}: C/B when 0 is not in B, else the two half-lines."""
    zb = (bl <= 0.0) & (bh >= 0.0)
    zc = (cl <= 0.0) & (ch >= 0.0)
    ql, qh = _np_div(cl, ch, bl, bh)
    # 0 in the interior of b and c excludes 0: (-inf, u] U [v, inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        pos_c = cl > 0.0
        u = np.where(pos_c, _up(cl / bl), _up(ch / bh))
        v = np.where(pos_c, _down(cl / bh), _down(ch / bl))
    p1l, p1h = xl, np.minimum(xh, u)
    p2l, p2h = np.maximum(xl, v), xh
    e1 = p1l > p1h
    e2 = p2l > p2h
    hl = np.where(e1, p2l, p1l)
    hh = np.where(e2, p1h, p2h)
    split_l = np.where(e1 & e2, _POS, hl)
    split_h = np.where(e1 & e2, _NEG, hh)
    rl = np.where(zb, np.where(zc, xl, split_l), np.maximum(xl, ql))
    rh = np.where(zb, np.where(zc, xh, split_h), np.minimum(xh, qh))
    return rl, rh


NUMPY: dict[str, Callable] = {
    "add": lambda a, b: (_down(a.lo + b.lo), _up(a.hi + b.hi)),
    "mul": lambda a, b: _np_mul(a.lo, a.hi, b.lo, b.hi),
    "div": lambda a, b: _np_div(a.lo, a.hi, b.lo, b.hi),
    "sqr": lambda a: _np_sqr(a.lo, a.hi),
    "sin": lambda a: _np_sin(a.lo, a.hi),
    "mul_rev": lambda b, c, x: _np_mul_rev(b.lo, b.hi, c.lo, c.hi, x.lo, x.hi),
}


# --- codac -----------------------------------------------------------------------------


def _codac():
    """codac and the rounding mode it runs in (it sets upward rounding itself)."""
    try:
        import codac
    except ImportError:  # pragma: no cover - codac is a test dependency
        return None, 0
    codac.sin(codac.Interval(0.0, 1.0))  # codac (re)sets its mode in its functions
    mode = rounding_mode()
    ensure_round_to_nearest()
    return codac, mode


def _in_mode(mode: int, fn: Callable[[], object]) -> Callable[[], object]:
    """``fn`` run in the rounding ``mode`` (set once, outside the timed calls)."""

    def run() -> object:
        return fn()

    run.mode = mode  # type: ignore[attr-defined]
    return run


def _codac_lists(codac, arrays: Sequence[IntervalArray]) -> list[list]:
    return [
        [codac.Interval(float(a), float(b)) for a, b in zip(x.lo, x.hi, strict=True)]
        for x in arrays
    ]


def _codac_runner(codac, op: str, lists: list[list]) -> Callable[[], list]:
    """A zero-argument callable running ``op`` over the batch with codac."""
    if op in ("add", "mul", "div"):
        a, b = lists
        f = {"add": lambda u, v: u + v, "mul": lambda u, v: u * v, "div": lambda u, v: u / v}[op]
        return lambda: [f(u, v) for u, v in zip(a, b, strict=True)]
    if op in ("sqr", "sin"):
        (a,) = lists
        fn = codac.sqr if op == "sqr" else codac.sin
        return lambda: [fn(u) for u in a]
    if op == "mul_rev":
        b, c, x = lists
        bwd = codac.MulOp.bwd
        xs = [codac.Interval(u) for u in x]  # contracted in place: our own copies
        bs = [codac.Interval(u) for u in b]

        def run_mul_rev() -> list:
            for ci, bi, xi in zip(c, bs, xs, strict=True):
                bwd(ci, bi, xi)
            return xs

        return run_mul_rev
    if op == "sin_rev":
        s, x = lists
        bwd = codac.SinOp.bwd
        xs = [codac.Interval(u) for u in x]

        def run_sin_rev() -> list:
            for si, xi in zip(s, xs, strict=True):
                bwd(si, xi)
            return xs

        return run_sin_rev
    raise KeyError(op)


# --- timing -----------------------------------------------------------------------------


class _Timer:
    """Times one implementation: ``inner`` calls per sample, best sample kept.

    A callable made by :func:`_in_mode` runs in its rounding mode; the mode
    is back to round-to-nearest after each sample.
    """

    def __init__(self, fn: Callable[[], object], n: int, budget_ns: float) -> None:
        self.fn = fn
        self.n = n
        self.mode = getattr(fn, "mode", 0)
        self.best = math.inf
        t0 = time.thread_time_ns()
        self._call(1)
        once = max(time.thread_time_ns() - t0, 1)
        self.inner = max(1, int(budget_ns / once))

    def _call(self, inner: int) -> float:
        if self.mode:
            _libm.fesetround(self.mode)
        try:
            fn = self.fn
            t0 = time.thread_time_ns()
            for _ in range(inner):
                fn()
            return (time.thread_time_ns() - t0) / inner
        finally:
            ensure_round_to_nearest()

    def sample(self) -> None:
        self.best = min(self.best, self._call(self.inner))

    @property
    def ns(self) -> float:
        """Best time per interval (ns)."""
        return self.best / self.n


def _interleaved(timers: Sequence[_Timer | None], repeats: int) -> list[float]:
    """Sample the timers in turn, ``repeats`` rounds, so that a change of the
    machine load affects all of them alike; NaN for a missing timer."""
    for _ in range(repeats):
        for t in timers:
            if t is not None:
                t.sample()
    return [math.nan if t is None else t.ns for t in timers]


def _agreement(ours: IntervalArray, codac_results: list) -> tuple[float, float]:
    """Fraction of elements with equal bounds, and of codac results ⊇ ours."""
    lo = np.array([r.lb() if not r.is_empty() else np.inf for r in codac_results])
    hi = np.array([r.ub() if not r.is_empty() else -np.inf for r in codac_results])
    equal = (lo == ours.lo) & (hi == ours.hi)
    superset = (lo <= ours.lo) & (hi >= ours.hi) | ours.is_empty
    return float(equal.mean()), float(superset.mean())


def measure(
    sizes: Sequence[int] = SIZES,
    ops: Sequence[str] = OPS,
    repeats: int = 5,
    budget_ms: float = 10.0,
    seed: int = 0,
) -> list[dict]:
    """Run the measurements; one row per (operation, batch size).

    Returns
    -------
    list of dict
        Keys: ``op``, ``n``, ``ivpose_ns``, ``numpy_ns`` (NaN if no NumPy
        version), ``codac_ns`` (NaN without codac), ``codac_equal`` and
        ``codac_superset`` (fractions over the batch, largest batch only).
    """
    ensure_round_to_nearest()
    codac, codac_mode = _codac()
    budget_ns = budget_ms * 1e6
    rows = []
    # compile (or load from cache) every loop first
    warm = make_inputs(2, seed)
    for op in ops:
        IVPOSE[op](*[warm[k] for k in ARGS[op]])
    for n in sizes:
        data = make_inputs(n, seed)
        for op in ops:
            args = [data[k] for k in ARGS[op]]
            row: dict = {"op": op, "n": n}
            t_ours = _Timer(lambda op=op, args=args: IVPOSE[op](*args), n, budget_ns)
            t_np = None
            if op in NUMPY:
                t_np = _Timer(lambda op=op, args=args: NUMPY[op](*args), n, budget_ns)
            t_codac = None
            if codac is not None:
                lists = _codac_lists(codac, args)
                # in-place reverse operations are re-run on already contracted
                # copies: contraction is idempotent, the arithmetic is the same
                run = _in_mode(codac_mode, _codac_runner(codac, op, lists))
                t_codac = _Timer(run, n, budget_ns)
            row["ivpose_ns"], row["numpy_ns"], row["codac_ns"] = _interleaved(
                [t_ours, t_np, t_codac], repeats
            )
            row["codac_equal"] = math.nan
            row["codac_superset"] = math.nan
            if codac is not None and n == max(sizes):
                fresh = _codac_runner(codac, op, _codac_lists(codac, args))
                _libm.fesetround(codac_mode)
                try:
                    theirs = fresh()
                finally:
                    ensure_round_to_nearest()
                eq, sup = _agreement(IVPOSE[op](*args), theirs)
                row["codac_equal"] = eq
                row["codac_superset"] = sup
            rows.append(row)
    return rows


def _fmt_ns(v: float) -> str:
    if math.isnan(v):
        return "—"
    return f"{v:,.0f}" if v >= 100 else f"{v:.1f}"


def _fmt_ratio(num: float, den: float) -> str:
    if math.isnan(num) or math.isnan(den) or den <= 0:
        return "—"
    return f"{num / den:.1f}×"


def run_interval_bench(console=None, **kwargs) -> list[dict]:
    """Measure and print the interval benchmark table (rich).

    Parameters
    ----------
    console : rich.console.Console, optional
        Where to print (a new console by default).
    **kwargs
        Passed to :func:`measure` (``sizes``, ``ops``, ``repeats``,
        ``budget_ms``, ``seed``).

    Returns
    -------
    list of dict
        The rows of :func:`measure`.
    """
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    t0 = time.perf_counter()
    rows = measure(**kwargs)
    elapsed = time.perf_counter() - t0
    table = Table(
        title="Interval operations: ns of CPU time per interval (best of samples)",
        caption="ivpose = compiled batched loop; NumPy = vectorized nextafter version; "
        "codac = Python loop over codac.Interval. Ratios: time of the other / ivpose.",
    )
    for col in ("operation", "batch", "ivpose", "NumPy", "codac", "codac/ivpose", "NumPy/ivpose"):
        table.add_column(col, justify="left" if col == "operation" else "right")
    for r in rows:
        table.add_row(
            r["op"],
            f"{r['n']:,}",
            _fmt_ns(r["ivpose_ns"]),
            _fmt_ns(r["numpy_ns"]),
            _fmt_ns(r["codac_ns"]),
            _fmt_ratio(r["codac_ns"], r["ivpose_ns"]),
            _fmt_ratio(r["numpy_ns"], r["ivpose_ns"]),
        )
    console.print(table)
    agree = [r for r in rows if not math.isnan(r["codac_equal"])]
    if agree:
        parts = [
            f"{r['op']} {100 * r['codac_equal']:.0f}% equal / {100 * r['codac_superset']:.0f}% ⊇"
            for r in agree
        ]
        console.print(
            f"Agreement with codac on {agree[0]['n']:,} intervals (codac result equal to ours /"
            " containing ours): " + ", ".join(parts)
        )
    console.print(f"[dim]benchmark time {elapsed:.1f} s[/dim]")
    return rows


__all__ = ["OPS", "SIZES", "make_inputs", "measure", "run_interval_bench"]


if __name__ == "__main__":  # python -m ivpose.bench.interval
    run_interval_bench()
