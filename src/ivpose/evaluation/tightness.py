"""How tight is a hull? Hull of the paving against the hull of sampled feasible poses.

A pose is *feasible* for one frame when, for every detection, some point of
the landmark's box (nominal position ± ``bounds.landmark``) projects, in
front of the camera, into the detection's pixel box (``uv ± bounds.pixel``),
and z, roll, pitch lie in the prior. :func:`sample_feasible` finds feasible
poses with exact floating-point projection (:meth:`Camera.project_camera`,
distortion included) and returns them; each one is a verified witness (a
concrete landmark point per detection), so their hull is *inside* the true
feasible set's hull, and ``paving width / sampled width`` is an upper bound
on the solver's overestimation ratio.

The sampler works in the box ``[hull ± margin · width]`` (the paving's hull,
which holds every feasible pose, widened so that a loose hull cannot hide a
sampler that stays inside it), in three stages:

1. rejection sampling, uniform in that box;
2. hit-and-run with shrinking chords from the feasible points found
   (mixes along the thin, correlated set);
3. extreme search: from the extreme sample of each direction (lower and
   upper x, y, yaw), steps along random directions that increase that
   coordinate, with step lengths on a geometric grid, kept when feasible,
   until a round gains nothing.

The landmark witness of a detection is tried among the nominal position and
the eight corners of its box (the projection's extremes over a box this small
are at corners to first order); a pose for which none of those projects in
the pixel box (less 1e-6 px, against rounding) is rejected (this can only
drop feasible poses, never accept an infeasible one). Coverage is reported
by :func:`coverage`: the widths reached before and after stage 3, and with
twice the effort.

Why hand-written: the feasibility test is the dataset's own camera model
applied to batches of poses, and the extremes need a search tailored to a
thin 6-D set; no general sampler (MCMC packages) knows the pixel boxes.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np

from ivpose.model.angles import pose_contained
from ivpose.model.camera import Camera
from ivpose.sets.contractors import monotone_radius

#: Axes whose widths are compared (x, y, yaw).
TIGHT_AXES = (0, 1, 5)
#: Pixels kept from the bound so that float rounding of the check errs on the safe side.
PIXEL_MARGIN = 1e-6
#: Pixels beyond the bound past which the landmark-box corners are not tried
#: (a millimetre box moves a landmark 2 m away by under 1 px at f = 600 px;
#: skipping can only drop feasible poses).
CORNER_SLACK = 2.0


def _rotations(q: np.ndarray) -> np.ndarray:
    """``R_wr = Rz(yaw) Ry(pitch) Rx(roll)`` for poses (n, 6) -> (n, 3, 3)."""
    cr, sr = np.cos(q[:, 3]), np.sin(q[:, 3])
    cp, sp = np.cos(q[:, 4]), np.sin(q[:, 4])
    cy, sy = np.cos(q[:, 5]), np.sin(q[:, 5])
    R = np.empty((q.shape[0], 3, 3))
    R[:, 0, 0] = cy * cp
    R[:, 0, 1] = cy * sp * sr - sy * cr
    R[:, 0, 2] = cy * sp * cr + sy * sr
    R[:, 1, 0] = sy * cp
    R[:, 1, 1] = sy * sp * sr + cy * cr
    R[:, 1, 2] = sy * sp * cr - cy * sr
    R[:, 2, 0] = -sp
    R[:, 2, 1] = cp * sr
    R[:, 2, 2] = cp * cr
    return R


@dataclass
class FrameProblem:
    """One frame's constraints, as the solver sees them.

    Attributes
    ----------
    camera : Camera
    landmarks : ndarray (k, 3)
        Nominal landmark positions of the detections.
    uv : ndarray (k, 2)
        Detections (pixels).
    pixel, landmark : float
        Error bounds.
    prior_lo, prior_hi : ndarray (6,)
        The prior box (z, roll, pitch bounded).
    """

    camera: Camera
    landmarks: np.ndarray
    uv: np.ndarray
    pixel: float
    landmark: float
    prior_lo: np.ndarray
    prior_hi: np.ndarray

    def __post_init__(self) -> None:
        corners = np.array(list(product((-1.0, 1.0), repeat=3)))
        self._offsets = np.vstack([np.zeros((1, 3)), corners]) * self.landmark  # (9, 3)

    def feasible(self, q: np.ndarray) -> np.ndarray:
        """Mask (n,) of poses (n, 6) with a verified witness for every detection."""
        q = np.atleast_2d(q)
        ok = np.all((q >= self.prior_lo) & (q <= self.prior_hi), axis=1)
        ok[:] &= np.all(np.isfinite(q), axis=1)
        if not ok.any():
            return ok
        idx = np.flatnonzero(ok)
        R = _rotations(q[idx])
        cam = self.camera
        r_max = monotone_radius(cam.distortion) if cam.has_distortion else np.inf
        for j in range(self.landmarks.shape[0]):
            alive = np.zeros(idx.size, dtype=bool)
            near = np.ones(idx.size, dtype=bool)  # worth trying the corners
            for n_off, off in enumerate(self._offsets):
                sub = np.flatnonzero(~alive & near)
                if sub.size == 0:
                    break
                d = self.landmarks[j] + off - q[idx[sub], :3]  # (m, 3) world offsets
                p_r = np.einsum("nji,nj->ni", R[sub], d) - cam.t_rc  # R_wr^T d - t_rc
                p_c = p_r @ cam.R_rc  # R_rc^T p_r, row-wise
                uv = cam.project_camera(p_c)
                with np.errstate(divide="ignore", invalid="ignore"):
                    # the solver's model: undistorted points inside the lens's monotone disk
                    r = np.hypot(p_c[:, 0] / p_c[:, 2], p_c[:, 1] / p_c[:, 2])
                    err = np.max(np.abs(uv - self.uv[j]), axis=1)
                    alive[sub] = (err <= self.pixel - PIXEL_MARGIN) & (r <= r_max)
                    if n_off == 0:  # a corner moves the pixel by well under CORNER_SLACK
                        near[sub] = err <= self.pixel + CORNER_SLACK
            ok[idx[~alive]] = False
            idx, R = idx[alive], R[alive]
            if idx.size == 0:
                break
        return ok


def _sample_box(
    problem: FrameProblem, hull_lo: np.ndarray, hull_hi: np.ndarray, margin: float
) -> tuple[np.ndarray, np.ndarray]:
    w = hull_hi - hull_lo
    lo = np.maximum(hull_lo - margin * w, problem.prior_lo)
    hi = np.minimum(hull_hi + margin * w, problem.prior_hi)
    return lo, hi


def _hit_and_run(problem, pts, lo, hi, steps, rng) -> list[np.ndarray]:
    """Shrinking-chord hit-and-run chains from every point of ``pts`` (scaled by the box)."""
    w = hi - lo
    x = pts.copy()
    found = []
    for _ in range(steps):
        d = rng.normal(size=x.shape) * w
        # chord of the box along d through x
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (lo - x) / d
            t2 = (hi - x) / d
        tmin = np.nanmax(np.where(d != 0, np.minimum(t1, t2), -np.inf), axis=1)
        tmax = np.nanmin(np.where(d != 0, np.maximum(t1, t2), np.inf), axis=1)
        a, b = tmin.copy(), tmax.copy()
        pending = np.ones(x.shape[0], dtype=bool)
        for _ in range(12):  # shrink the chord toward x (t = 0) on every rejection
            if not pending.any():
                break
            t = rng.uniform(a, b)
            cand = x + t[:, None] * d
            ok = pending & problem.feasible(cand)
            x[ok] = cand[ok]
            found.append(cand[ok])
            rej = pending & ~ok
            a = np.where(rej & (t < 0), t, a)
            b = np.where(rej & (t >= 0), t, b)
            pending = rej
    return found


def _push_extremes(problem, pts, lo, hi, rng, n_dirs=64, rounds=40) -> list[np.ndarray]:
    """Move the extreme feasible point of each direction outward while it stays feasible."""
    w = hi - lo
    scales = np.geomspace(1e-4, 0.5, 14)
    found = []
    for k in TIGHT_AXES:
        for sign in (-1.0, 1.0):
            best = pts[np.argmax(sign * pts[:, k])].copy()
            for _ in range(rounds):
                d = rng.normal(size=(n_dirs, 6)) * w
                d[:, k] = sign * np.abs(d[:, k]) + sign * w[k]
                cand = (best[None, None, :] + scales[None, :, None] * d[:, None, :]).reshape(-1, 6)
                ok = problem.feasible(cand)
                if not ok.any():
                    break
                good = cand[ok]
                top = good[np.argmax(sign * good[:, k])]
                keep = rng.choice(good.shape[0], min(32, good.shape[0]), replace=False)
                found.append(np.vstack([good[keep], top]))
                if sign * (top[k] - best[k]) <= 1e-9 * max(w[k], 1e-12):
                    break
                best = top
    return found


def sample_feasible(
    problem: FrameProblem,
    hull_lo: np.ndarray,
    hull_hi: np.ndarray,
    n_uniform: int = 40000,
    chain_steps: int = 30,
    margin: float = 0.1,
    seed: int = 0,
    push: bool = True,
) -> np.ndarray:
    """Feasible poses (m, 6) of one frame, found around the paving hull (see the module doc).

    Parameters
    ----------
    problem : FrameProblem
    hull_lo, hull_hi : ndarray (6,)
        The hull of an outer paving of the frame (bounded).
    n_uniform : int
        Uniform draws in the sampling box (stage 1).
    chain_steps : int
        Hit-and-run steps per chain (stage 2; one chain per feasible draw, at most 256).
    margin : float
        The sampling box is the hull widened by ``margin`` of its width per side.
    seed : int
    push : bool
        Run the extreme search (stage 3).
    """
    rng = np.random.default_rng(seed)
    lo, hi = _sample_box(problem, np.asarray(hull_lo, float), np.asarray(hull_hi, float), margin)
    draws = rng.uniform(lo, hi, (n_uniform, 6))
    pts = draws[problem.feasible(draws)]
    if pts.shape[0] == 0:
        return pts
    starts = pts[rng.choice(pts.shape[0], min(256, pts.shape[0]), replace=False)]
    found = [pts, *_hit_and_run(problem, starts, lo, hi, chain_steps, rng)]
    pts = np.vstack(found)
    if push:
        pts = np.vstack([pts, *_push_extremes(problem, pts, lo, hi, rng)])
    return pts


def lost(lo: np.ndarray, hi: np.ndarray, samples: np.ndarray, chunk: int = 2000) -> int:
    """How many ``samples`` (m, 6) lie in none of the boxes ``lo, hi`` (n, 6), angles mod 2π."""
    n_lost = 0
    for i in range(0, samples.shape[0], chunk):
        s = samples[i : i + chunk, None, :]
        n_lost += int(np.sum(~pose_contained(lo[None], hi[None], s).any(axis=1)))
    return n_lost


def hull_ratio(
    hull_lo: np.ndarray, hull_hi: np.ndarray, samples: np.ndarray
) -> tuple[float, float, float]:
    """Paving hull width over sampled-feasible hull width, for x, y and yaw."""
    s_w = samples.max(axis=0) - samples.min(axis=0)
    h_w = np.asarray(hull_hi, float) - np.asarray(hull_lo, float)
    return tuple(float(h_w[k] / s_w[k]) for k in TIGHT_AXES)


def coverage(
    problem: FrameProblem, hull_lo: np.ndarray, hull_hi: np.ndarray, seed: int = 0
) -> dict[str, tuple[float, float, float]]:
    """Sampled widths (x, y, yaw) per stage, relative to the full sampler's, and at 2× effort.

    ``no_push`` < 1 says how much the extreme search adds; ``double`` ≈ 1 says
    that twice the draws and steps find no wider set.
    """
    full = sample_feasible(problem, hull_lo, hull_hi, seed=seed)
    ref = full.max(axis=0) - full.min(axis=0)
    out = {}
    for name, kw in (
        ("no_push", {"push": False}),
        ("double", {"n_uniform": 80000, "chain_steps": 60, "seed": seed + 1}),
    ):
        kw.setdefault("seed", seed)
        s = sample_feasible(problem, hull_lo, hull_hi, **kw)
        w = s.max(axis=0) - s.min(axis=0)
        out[name] = tuple(float(w[k] / ref[k]) for k in TIGHT_AXES)
    return out
