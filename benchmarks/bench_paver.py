"""The estimator's hull-paver calls replayed: this checkout's kernel against another's.

Run::

    .venv/bin/python benchmarks/bench_paver.py                          # paper and distorted
    .venv/bin/python benchmarks/bench_paver.py --baseline ../old/src --repeat 5

The estimator runs once on each simulated 77 s flight (seed 0) with this
checkout's code, recording the arguments of every call of
``ivpose.sets.paving._hull_paver_kernel`` (545 per flight) and its outputs.
The recorded calls are then replayed through the kernel, best of
``--repeat`` CPU times; with ``--baseline`` the same recorded inputs also go
through the other checkout's kernel in a child process (its Numba cache
loaded by an untimed replay first), the two alternating. Prints the CPU
time, the contraction count, the time per contraction, and whether each
version's outputs (boxes and counts) are bit-identical to the recording.
"""

from __future__ import annotations

import argparse
import ast
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def record(scenario: str) -> list[tuple[tuple, tuple]]:
    """``(args, outputs)`` of every hull-paver call of the estimator on the flight."""
    import ivpose.sets.paving as paving
    from ivpose.estimation.estimator import EstimatorConfig, run_flight
    from ivpose.sim.simulate import simulate

    kernel = paving._hull_paver_kernel
    calls = []

    def recording(*args):
        out = kernel(*args)
        calls.append((tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args), out))
        return out

    paving._hull_paver_kernel = recording
    try:
        run_flight(simulate(scenario, seed=0), EstimatorConfig())
    finally:
        paving._hull_paver_kernel = kernel
    return calls


def replay(calls: list, repeat: int) -> tuple[float, int, bool]:
    """Best CPU time of replaying ``calls``, contractions, outputs identical to the recording."""
    from ivpose.sets.paving import _hull_paver_kernel as kernel

    kernel(*calls[0][0])  # the Numba cache is loaded outside the timing
    best, outs = float("inf"), []
    for _ in range(repeat):
        t0 = time.process_time()
        outs = [kernel(*args) for args, _ in calls]
        best = min(best, time.process_time() - t0)
    same = all(
        np.array_equal(o[0], r[0]) and np.array_equal(o[1], r[1]) and o[2] == r[2]
        for o, (_, r) in zip(outs, calls, strict=True)
    )
    return best, sum(int(o[2]) for o in outs), same


def _child(path: str, repeat: int) -> None:
    with open(path, "rb") as f:
        calls = pickle.load(f)
    print(repr(replay(calls, repeat)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", action="append", help="paper, distorted (default: both)")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--baseline", help="src folder of another checkout of ivpose")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _child(args.child, args.repeat)
        return
    for scenario in args.scenario or ["paper", "distorted"]:
        calls = record(scenario)
        rows = {}
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "calls.pkl"
            path.write_bytes(pickle.dumps(calls))
            env = {**os.environ, "PYTHONPATH": str(Path(args.baseline or ".").resolve())}
            command = [sys.executable, __file__, "--child", str(path), "--repeat"]
            for _ in range(2 if args.baseline else 1):  # alternate: before, after, before, after
                if args.baseline:
                    out = subprocess.run(
                        [*command, str(args.repeat)], env=env, check=True,
                        capture_output=True, text=True,
                    ).stdout  # fmt: skip
                    before = ast.literal_eval(out.strip().splitlines()[-1])
                    rows.setdefault("before", []).append(before)
                rows.setdefault("after", []).append(replay(calls, args.repeat))
        print(f"{scenario}: {len(calls)} paver calls")
        for code, runs in rows.items():
            cpu = min(r[0] for r in runs)
            n, same = runs[0][1], all(r[2] for r in runs)
            print(f"  {code:6s} {cpu:.3f} s CPU, {n} contractions, {1e6 * cpu / n:.1f} us each, "
                  f"outputs identical to the recording: {same}")  # fmt: skip
        if "before" in rows:
            ratio = min(r[0] for r in rows["before"]) / min(r[0] for r in rows["after"])
            print(f"  speed-up {ratio:.2f}x")


if __name__ == "__main__":
    main()
