"""Throughput of ``ivpose campaign``: tasks per minute, 1 and 2 workers, overhead per task.

Run::

    .venv/bin/python benchmarks/bench_campaign.py --out /tmp/bench-campaign
    .venv/bin/python benchmarks/bench_campaign.py --out DIR --durations 10 --tasks 20

For each flight duration the same ``paper`` flights (seeds 1000, 1001, ...)
are run four ways, each into a fresh folder:

* *bare loop*: simulate, ivpose, EKF, PnP, PnP-RANSAC in this process (no files);
* *task loop*: :func:`ivpose.evaluation.campaign.run_task` in this process
  (the same work as a campaign task: result folders, read back, scores, summary);
* ``run_campaign`` on a local cluster of 1, then 2 worker processes (wall
  time including the cluster's start and stop, and each worker's warm-up).

The cluster's start and stop are also timed alone, its CPU use while idle
is measured (30 s, this process and the workers), and each worker's
warm-up (loading the compiled code, ``warmup_s`` in ``campaign.csv``) is
read back, so that the overhead per task (campaign minus task loop minus
start/stop minus warm-ups, per task) is what Dask adds per task. CPU seconds are
those of this process and of its finished children (the local cluster's
worker processes), which the machine's load does not inflate. Prints a
markdown table (copied into ``docs/campaign.md``) and the load average,
since the machine may be shared.
"""

from __future__ import annotations

import argparse
import csv
import os
import resource
import time
from pathlib import Path

from ivpose.estimation.estimator import EstimatorConfig
from ivpose.evaluation.campaign import open_client, quick_spec, run_campaign, run_task
from ivpose.evaluation.experiment import blind, run_baselines, run_ivpose, warm_up
from ivpose.sim.simulate import simulate

FIRST_SEED = 1000


def _load() -> str:
    return "/".join(f"{v:.1f}" for v in os.getloadavg())


def _cpu() -> float:
    """CPU seconds of this process and of its finished children (local worker processes)."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def _timed(fn):
    """Wall and CPU seconds of ``fn()`` (this process and its children), and its result."""
    t0, c0 = time.perf_counter(), _cpu()
    out = fn()
    return time.perf_counter() - t0, _cpu() - c0, out


def _bare(duration: float, n: int) -> None:
    config = EstimatorConfig()
    for seed in range(FIRST_SEED, FIRST_SEED + n):
        ds = blind(simulate("paper", seed=seed, duration=duration))
        run_ivpose(ds, config)
        run_baselines(ds)


def _cluster_start_stop(workers: int) -> tuple[float, float]:
    """Wall and CPU seconds to start and stop a local cluster (nothing run)."""

    def start_stop() -> None:
        with open_client(workers=workers):
            pass

    wall, cpu, _ = _timed(start_stop)
    return wall, cpu


def _idle_cpu(workers: int, seconds: float) -> float:
    """CPU seconds a local cluster burns while idle for ``seconds`` (client + workers)."""
    import psutil

    with open_client(workers=workers):
        procs = [psutil.Process(), *psutil.Process().children(recursive=True)]
        before = [sum(p.cpu_times()[:2]) for p in procs]
        time.sleep(seconds)
        after = [sum(p.cpu_times()[:2]) for p in procs]
    return sum(after) - sum(before)


def _warmups(folder: Path) -> float:
    """Sum of the workers' warm-up seconds of a campaign (one per worker process)."""
    with (folder / "campaign.csv").open(newline="", encoding="utf-8") as fh:
        return sum(float(r["warmup_s"]) for r in csv.DictReader(fh))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="Scratch folder (one subfolder per run).")
    parser.add_argument("--durations", type=float, nargs="+", default=[10.0, 77.0])
    parser.add_argument("--tasks", type=int, nargs="+", default=[20, 4], help="Per duration.")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    out = Path(args.out)
    warm_up(EstimatorConfig())
    start_stop = {w: _cluster_start_stop(w) for w in args.workers}
    print(f"cluster start + stop: {start_stop} s; load {_load()}", flush=True)
    idle = {w: _idle_cpu(w, 30.0) / 30.0 for w in args.workers}
    print(f"idle cluster: {idle} CPU s per s; load {_load()}", flush=True)
    rows = []
    for duration, n in zip(args.durations, args.tasks, strict=True):
        spec = quick_spec("paper", n, duration=duration, first_seed=FIRST_SEED)
        tag = f"{duration:g}s"
        bare, bare_cpu, _ = _timed(lambda d=duration, k=n: _bare(d, k))
        print(f"{tag}: bare loop {bare:.1f} s ({bare_cpu:.1f} s CPU); load {_load()}", flush=True)
        loop_dir = out / f"{tag}-loop"
        loop, loop_cpu, _ = _timed(
            lambda s=spec, d=loop_dir: [run_task(t, str(d)) for t in s.tasks()]
        )
        print(f"{tag}: task loop {loop:.1f} s ({loop_cpu:.1f} s CPU); load {_load()}", flush=True)
        walls, cpus, warm = {}, {}, {}
        for w in args.workers:
            folder = out / f"{tag}-dask{w}"
            walls[w], cpus[w], result = _timed(
                lambda s=spec, f=folder, k=w: run_campaign(s, f, workers=k)
            )
            assert result.n_ran == n and result.n_ok == n, result
            warm[w] = _warmups(folder)
            print(
                f"{tag}: campaign {w} worker(s) {walls[w]:.1f} s ({cpus[w]:.1f} s CPU, warm-ups "
                f"{warm[w]:.1f} s); load {_load()}",
                flush=True,
            )
        rows.append((duration, n, (bare, bare_cpu), (loop, loop_cpu), walls, cpus, warm))
    w1, wn = args.workers[0], args.workers[-1]
    head = ["flight", "tasks", "bare loop s (CPU)", "task loop s (CPU)"]
    head += [f"campaign {w}w s (CPU)" for w in args.workers]
    head += [f"tasks/min {w}w" for w in args.workers]
    head += [f"speed-up {wn}w/{w1}w", f"Dask per task s: wall / CPU ({w1}w)"]
    print("\n| " + " | ".join(head) + " |\n|" + "---|" * len(head))
    for duration, n, bare, loop, walls, cpus, warm in rows:
        cells = [f"{duration:g} s", str(n), f"{bare[0]:.1f} ({bare[1]:.1f})"]
        cells.append(f"{loop[0]:.1f} ({loop[1]:.1f})")
        cells += [f"{walls[w]:.1f} ({cpus[w]:.1f})" for w in args.workers]
        cells += [f"{60.0 * n / walls[w]:.1f}" for w in args.workers]
        cells.append(f"{walls[w1] / walls[wn]:.2f}")
        per_wall = (walls[w1] - loop[0] - start_stop[w1][0] - warm[w1]) / n
        per_cpu = (cpus[w1] - loop[1] - start_stop[w1][1]) / n  # warm-up CPU included
        cells.append(f"{per_wall:.2f} / {per_cpu:.2f}")
        print("| " + " | ".join(cells) + " |")
    print(f"\ncluster start + stop (wall, CPU s): {start_stop}")
    print(f"idle cluster (CPU s per s, client + workers): {idle}")
    print(f"load average at the end {_load()}")


if __name__ == "__main__":
    main()
