"""Undistortion of pixel boxes: the Krawczyk enclosure against the 2-D paving, in one run.

Run::

    .venv/bin/python benchmarks/bench_undistort.py             # distorted flight, all detections
    .venv/bin/python benchmarks/bench_undistort.py --old-max 500  # paving on the first 500 only

Times both enclosures on the detections of the ``distorted`` scenario (seed 0,
its 4.5 px pixel bound), one call per frame as the frame solver makes them,
and on random boxes (±0.5..±5 px over the whole image) of random real-lens
cameras; prints per-detection times (process CPU time, less sensitive than
wall time to other jobs on the machine), their ratio, and the quantiles of
the width ratio new / paving per axis. Prints markdown tables.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ivpose.model.camera import Camera
from ivpose.sets.contractors import distorted_pixel_boxes, monotone_radius, undistort_pixel_box
from ivpose.sets.undistortion import paving_undistort_boxes
from ivpose.sim.simulate import simulate

QUANTILES = (0.0, 0.01, 0.5, 0.99, 1.0)


def paving_enclosure(cam: Camera, uv: np.ndarray, pb: float) -> np.ndarray:
    """The previous enclosure (2-D branch and bound) of the same distorted boxes."""
    boxes = distorted_pixel_boxes(cam, uv, pb)
    return paving_undistort_boxes(boxes, cam.distortion, monotone_radius(cam.distortion))


def _time_frames(fn, cam: Camera, frames: list[np.ndarray], pb: float) -> tuple[float, list]:
    out = []
    t0 = time.process_time()
    for uv in frames:
        out.append(fn(cam, uv, pb))
    return time.process_time() - t0, out


def _ratios(new: np.ndarray, old: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ok = (old[:, 0] <= old[:, 1]) & (old[:, 2] <= old[:, 3])
    ra = (new[ok, 1] - new[ok, 0]) / (old[ok, 1] - old[ok, 0])
    rb = (new[ok, 3] - new[ok, 2]) / (old[ok, 3] - old[ok, 2])
    return ra, rb


def _quantile_row(name: str, r: np.ndarray) -> str:
    q = np.quantile(r, QUANTILES) - 1.0
    return f"| {name} | {r.size} | " + " | ".join(f"{v:+.1e}" for v in q) + " |"


def _random_camera(rng: np.random.Generator) -> Camera:
    dist = [
        rng.uniform(-0.4, 0.2),
        rng.uniform(-0.05, 0.25),
        rng.uniform(-2e-3, 2e-3),
        rng.uniform(-2e-3, 2e-3),
        rng.uniform(-0.05, 0.05),
    ]
    f = rng.uniform(350.0, 800.0)
    return Camera(640, 480, f, f, 319.5, 239.5, dist)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--old-max", type=int, default=0, help="paving on the first N detections")
    ap.add_argument("--random-boxes", type=int, default=400)
    args = ap.parse_args()

    ds = simulate("distorted", seed=0)
    cam, pb = ds.camera, ds.bounds.pixel
    frames = [np.asarray(uv, float).reshape(-1, 2) for _, uv in ds.detections if len(uv)]
    n_det = sum(len(f) for f in frames)
    # compile / warm up both
    undistort_pixel_box(cam, frames[0], pb)
    paving_enclosure(cam, frames[0][:1], pb)

    t_new, new = _time_frames(undistort_pixel_box, cam, frames, pb)
    old_frames = frames
    if args.old_max:
        old_frames, left = [], args.old_max
        for f in frames:
            if left <= 0:
                break
            old_frames.append(f[:left])
            left -= len(f)
    n_old = sum(len(f) for f in old_frames)
    t_old, old = _time_frames(paving_enclosure, cam, old_frames, pb)
    all_new = np.concatenate(new)
    t0 = time.process_time()
    undistort_pixel_box(cam, np.concatenate(frames), pb)
    t_batch = time.process_time() - t0

    print(f"## distorted scenario (seed 0): {len(frames)} frames, {n_det} detections, ±{pb} px\n")
    print("| enclosure | detections | µs / detection | ratio |")
    print("| --- | --- | --- | --- |")
    us_new, us_old = 1e6 * t_new / n_det, 1e6 * t_old / n_old
    print(f"| paving (before) | {n_old} | {us_old:.0f} | 1 |")
    ratio = us_old / us_new
    print(f"| Krawczyk (undistort_pixel_box), per frame | {n_det} | {us_new:.1f} | {ratio:.0f}× |")
    us_b = 1e6 * t_batch / n_det
    print(f"| Krawczyk, one batch call | {n_det} | {us_b:.1f} | {us_old / us_b:.0f}× |")

    ra, rb = _ratios(all_new[:n_old], np.concatenate(old))
    print("\nwidth ratio new / paving minus 1, quantiles " + ", ".join(str(q) for q in QUANTILES))
    print("(negative: the new enclosure is narrower)\n")
    print("| axis | n | " + " | ".join(f"q{q:g}" for q in QUANTILES) + " |")
    print("| --- | --- |" + " --- |" * len(QUANTILES))
    print(_quantile_row("a (distorted flight)", ra))
    print(_quantile_row("b (distorted flight)", rb))

    rng = np.random.default_rng(0)
    rows_a, rows_b, t_n, t_o, n_r = [], [], 0.0, 0.0, 0
    per_cam = 20
    for _ in range(max(1, args.random_boxes // per_cam)):
        c = _random_camera(rng)
        uv = np.column_stack([rng.uniform(0, c.width, per_cam), rng.uniform(0, c.height, per_cam)])
        p = rng.uniform(0.5, 5.0)
        undistort_pixel_box(c, uv[:1], p)  # per-lens table, outside the timing
        t0 = time.process_time()
        nb = undistort_pixel_box(c, uv, p)
        t1 = time.process_time()
        ob = paving_enclosure(c, uv, p)
        t2 = time.process_time()
        t_n, t_o, n_r = t_n + t1 - t0, t_o + t2 - t1, n_r + per_cam
        a, b = _ratios(nb, ob)
        rows_a.append(a)
        rows_b.append(b)
    print(_quantile_row("a (random lenses, ±0.5..5 px)", np.concatenate(rows_a)))
    print(_quantile_row("b (random lenses, ±0.5..5 px)", np.concatenate(rows_b)))
    print(
        f"\nrandom lenses: {n_r} boxes, Krawczyk {1e6 * t_n / n_r:.1f} µs / box, "
        f"paving {1e6 * t_o / n_r:.0f} µs / box ({t_o / t_n:.0f}×)"
    )


if __name__ == "__main__":
    main()
