"""Whole-frame soundness of ``solve_frame`` by simulation and sampling.

For seeded random frames (random poses, 4-12 landmarks 2-10 m in front of
the camera, lens distortion, tilted and offset cameras, bounded errors
strictly inside the bounds):

* the true pose is in the subpaving and in its hull;
* every pose found feasible by sampling (all reprojections inside their
  pixel boxes, in front of the camera, in the prior) is in the subpaving;
* inconsistent frames (one detection 40+ px outside its bound) are mostly
  proved empty, consistent ones never;
* frames with 0, 1 or 2 detections return a sound domain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from ivpose.estimation.frame import PI_HI, prior_box, solve_frame
from ivpose.interval.rounding import decimal_box
from ivpose.model.camera import R_FORWARD, Camera
from ivpose.sets.contractors import CtcFrame, FrameData, monotone_radius
from ivpose.sets.paving import DEFAULT_EPS
from ivpose.sets.subpaving import Subpaving

TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class Bounds:
    pixel: float
    landmark: float
    altitude: float
    attitude: float


@dataclass
class SimFrame:
    camera: Camera
    landmarks: np.ndarray  # nominal
    uv: np.ndarray
    pose: np.ndarray
    bounds: Bounds
    prior_lo: np.ndarray
    prior_hi: np.ndarray

    def solve(
        self,
        lo: np.ndarray | None = None,
        hi: np.ndarray | None = None,
        mode: str = "hull",
        **paver: float,
    ) -> Subpaving:
        lo = self.prior_lo if lo is None else lo
        hi = self.prior_hi if hi is None else hi
        return solve_frame(
            self.camera, self.landmarks, self.uv, lo, hi, self.bounds, mode=mode, **paver
        )


# ---------------------------------------------------------------------------
# Vectorized point geometry (independent of ivpose.model.camera)
# ---------------------------------------------------------------------------


def rot_zyx(q: np.ndarray) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` for poses (m, 6) -> (m, 3, 3), via SciPy."""
    return Rotation.from_euler("ZYX", q[:, [5, 4, 3]]).as_matrix()


def project_many(cam: Camera, q: np.ndarray, pts: np.ndarray):
    """Pixels (m, k, 2), depths (m, k) and normalized (a, b) (m, k, 2) of ``pts`` from ``q``."""
    R = rot_zyx(q)
    d = pts[None, :, :] - q[:, None, :3]  # (m, k, 3)
    p_r = np.einsum("mji,mkj->mki", R, d)  # R^T d
    p_c = (p_r - cam.t_rc) @ cam.R_rc  # R_rc^T (p_r - t_rc)
    Z = p_c[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        a, b = p_c[..., 0] / Z, p_c[..., 1] / Z
        k1, k2, p1, p2, k3 = cam.distortion
        r2 = a * a + b * b
        rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        ad = a * rad + 2 * p1 * a * b + p2 * (r2 + 2 * a * a)
        bd = b * rad + p1 * (r2 + 2 * b * b) + 2 * p2 * a * b
    uv = np.stack([cam.fx * ad + cam.cx, cam.fy * bd + cam.cy], axis=-1)
    return uv, Z, np.stack([a, b], axis=-1)


def feasible(frame: SimFrame, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Poses (m, 6) satisfying every constraint with the nominal landmarks.

    A small margin (1e-6 px) keeps float rounding of this check on the safe
    side; with distortion, the undistorted point must be inside the
    enclosure's domain of validity ``a² + b² <= monotone_radius²``.
    """
    inside_prior = np.all((lo <= q) & (q <= hi), axis=1)
    if frame.landmarks.shape[0] == 0:
        return inside_prior
    uv, Z, ab = project_many(frame.camera, q, frame.landmarks)
    err = np.abs(uv - frame.uv[None])
    ok = np.all(err <= frame.bounds.pixel - 1e-6, axis=(1, 2)) & np.all(Z > 0, axis=1)
    if frame.camera.has_distortion:
        r = np.hypot(ab[..., 0], ab[..., 1])
        ok &= np.all(r <= monotone_radius(frame.camera.distortion), axis=1)
    return ok & inside_prior


def contains_many(sp: Subpaving, q: np.ndarray) -> np.ndarray:
    """``sp.contains`` for many points, angles modulo 2π (yaw may be shifted by ±2π)."""
    out = np.zeros(q.shape[0], dtype=bool)
    for shift in (0.0, TWO_PI, -TWO_PI):
        p = q.copy()
        p[:, 5] += shift
        for s in range(0, sp.n_boxes, 512):
            lo, hi = sp.lo[s : s + 512], sp.hi[s : s + 512]
            out |= np.any(
                np.all((lo[None] <= p[:, None]) & (p[:, None] <= hi[None]), axis=2), axis=1
            )
    return out


# ---------------------------------------------------------------------------
# Random frames
# ---------------------------------------------------------------------------


def random_camera(rng: np.random.Generator, distorted: bool, tilted: bool, offset: bool) -> Camera:
    dist = np.zeros(5)
    if distorted:
        dist = np.array(
            [
                rng.uniform(-0.3, 0.05),
                rng.uniform(0.0, 0.1),
                rng.uniform(-1e-3, 1e-3),
                rng.uniform(-1e-3, 1e-3),
                rng.uniform(0.0, 0.005),
            ]
        )
    R_rc = R_FORWARD
    if tilted:
        R_rc = Rotation.from_euler("ZYX", rng.uniform(-0.35, 0.35, 3)).as_matrix() @ R_FORWARD
    t_rc = rng.uniform(-0.15, 0.15, 3) if offset else np.zeros(3)
    f = rng.uniform(400.0, 800.0)
    return Camera(640, 480, f, f * rng.uniform(0.99, 1.01), 319.5, 239.5, dist, R_rc, t_rc)


def random_frame(
    rng: np.random.Generator,
    k: int | None = None,
    distorted: bool | None = None,
    noise: float = 0.95,
) -> SimFrame:
    """A random frame whose measurements all respect their bounds (by ``noise`` < 1)."""
    if distorted is None:
        distorted = bool(rng.random() < 0.3)
    cam = random_camera(rng, distorted, bool(rng.random() < 0.5), bool(rng.random() < 0.5))
    k = int(rng.integers(4, 13)) if k is None else k
    pose = np.array(
        [
            rng.uniform(-5, 5),
            rng.uniform(-5, 5),
            rng.uniform(0.5, 3.0),
            np.deg2rad(rng.uniform(-8, 8)),
            np.deg2rad(rng.uniform(-8, 8)),
            rng.uniform(-np.pi, np.pi),
        ]
    )
    r_max = monotone_radius(cam.distortion)
    # landmarks: normalized directions whose pixels are in the image, 2-10 m deep
    ab = np.empty((0, 2))
    while ab.shape[0] < k:
        cand = rng.uniform(-0.9, 0.9, (64, 2))
        z1 = np.column_stack([cand, np.ones(64)])
        uv = cam.project_camera(z1)
        ok = cam.in_image(uv, margin=10.0) & (np.hypot(cand[:, 0], cand[:, 1]) <= 0.9 * r_max)
        ab = np.concatenate([ab, cand[ok]])
    Z = rng.uniform(2.0, 10.0, k)
    p_c = np.column_stack([ab[:k] * Z[:, None], Z])
    R_wr = rot_zyx(pose[None])[0]
    lm_true = (p_c @ cam.R_rc.T + cam.t_rc) @ R_wr.T + pose[:3]
    bounds = Bounds(
        pixel=rng.uniform(1.0, 5.0),
        landmark=rng.choice([0.0, rng.uniform(0.0, 0.005)]),
        altitude=rng.uniform(0.001, 0.05),
        attitude=rng.uniform(0.001, 0.005),
    )
    uv = cam.project(pose, lm_true) + rng.uniform(-noise, noise, (k, 2)) * bounds.pixel
    lm = lm_true + rng.uniform(-noise, noise, (k, 3)) * bounds.landmark
    z, roll, pitch = pose[2:5] + rng.uniform(-noise, noise, 3) * np.array(
        [bounds.altitude, bounds.attitude, bounds.attitude]
    )
    plo, phi = prior_box(z, roll, pitch, bounds.altitude, bounds.attitude)
    return SimFrame(cam, lm, uv, pose, bounds, plo, phi)


def small_prior(rng: np.random.Generator, fr: SimFrame) -> tuple[np.ndarray, np.ndarray]:
    """x, y within 5 cm - 1 m and yaw within 1-20° of the truth (asymmetric)."""
    lo, hi = fr.prior_lo.copy(), fr.prior_hi.copy()
    lo[:2] = fr.pose[:2] - rng.uniform(0.05, 1.0, 2)
    hi[:2] = fr.pose[:2] + rng.uniform(0.05, 1.0, 2)
    lo[5] = fr.pose[5] - np.deg2rad(rng.uniform(1.0, 20.0))
    hi[5] = fr.pose[5] + np.deg2rad(rng.uniform(1.0, 20.0))
    return lo, hi


def sample_feasible(
    rng: np.random.Generator, fr: SimFrame, sp: Subpaving, lo: np.ndarray, hi: np.ndarray, n: int
) -> np.ndarray:
    """Feasible poses by rejection sampling around the hull (inflated) and the truth."""
    h_lo, h_hi = sp.hull()
    w = np.maximum(h_hi - h_lo, [0.02, 0.02, 0, 0, 0, np.deg2rad(0.5)])
    s_lo = np.maximum(h_lo - 0.5 * w, lo)
    s_hi = np.minimum(h_hi + 0.5 * w, hi)
    s_lo[2:5], s_hi[2:5] = lo[2:5], hi[2:5]
    q_box = rng.uniform(s_lo, s_hi, (n, 6))
    q_near = fr.pose + rng.normal(0.0, 1.0, (n, 6)) * np.concatenate(
        [w[:2] / 3, [0, 0, 0], w[5:] / 3]
    )
    q_near[:, 2:5] = rng.uniform(lo[2:5], hi[2:5], (n, 3))
    q = np.concatenate([q_box, q_near])
    return q[feasible(fr, q, lo, hi)]


def boundary_samples(
    rng: np.random.Generator,
    fr: SimFrame,
    start: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    n: int,
) -> np.ndarray:
    """Feasible poses next to the boundary of the feasible set.

    From a feasible ``start``, ``n`` random rays (scaled to ``hi - lo``) are
    bisected 40 times between a feasible and an infeasible point; the last
    feasible point of each ray is returned. These are the points that an
    over-eager contractor would cut first.
    """
    w = np.where(np.isfinite(hi - lo), hi - lo, 10.0)
    u = rng.normal(0.0, 1.0, (n, 6)) * w
    t_lo = np.zeros(n)
    t_hi = np.ones(n)
    # the far end must be infeasible (outside the sampling box it is)
    for _ in range(40):
        t = 0.5 * (t_lo + t_hi)
        ok = feasible(fr, start + t[:, None] * u, lo, hi)
        t_lo = np.where(ok, t, t_lo)
        t_hi = np.where(ok, t_hi, t)
    q = start + t_lo[:, None] * u
    return q[feasible(fr, q, lo, hi)]


def check_frame(
    rng: np.random.Generator,
    fr: SimFrame,
    lo=None,
    hi=None,
    n_samples=3000,
    mode="hull",
    **paver: float,
) -> dict:
    lo = fr.prior_lo if lo is None else lo
    hi = fr.prior_hi if hi is None else hi
    sp = fr.solve(lo, hi, mode, **paver)
    assert not sp.is_empty, "consistent frame proved empty"
    assert contains_many(sp, fr.pose[None])[0], "true pose not in the subpaving"
    h_lo, h_hi = sp.hull()
    assert np.all(h_lo <= fr.pose) and np.all(fr.pose <= h_hi), "true pose not in the hull"
    n_feasible = 0
    bounded = bool(np.all(np.isfinite(h_lo)) and np.all(np.isfinite(h_hi)))
    if bounded:
        q = sample_feasible(rng, fr, sp, lo, hi, n_samples)
        # boundary points, from a feasible start (the truth is feasible only up
        # to the landmark errors, which this check leaves out)
        starts = q if not feasible(fr, fr.pose[None], lo, hi)[0] else fr.pose[None]
        if starts.shape[0]:
            s_lo = np.maximum(h_lo - (h_hi - h_lo), lo)
            s_hi = np.minimum(h_hi + (h_hi - h_lo), hi)
            q = np.concatenate(
                [q, boundary_samples(rng, fr, starts[0], s_lo, s_hi, n_samples // 3)]
            )
        n_feasible = q.shape[0]
        missing = q[~contains_many(sp, q)]
        assert missing.shape[0] == 0, f"feasible pose outside the subpaving: {missing[0].tolist()}"
        # sharper than the paving (whose boxes span pixels of reprojection): the
        # frame contractor on boxes 1e-9 wide around each feasible pose keeps it
        if q.shape[0]:
            assert_contractor_keeps(fr, q)
    return {"n_feasible": n_feasible, "bounded": bounded, "subpaving": sp}


def assert_contractor_keeps(fr: SimFrame, q: np.ndarray) -> None:
    data = FrameData.build(fr.camera, fr.landmarks, fr.uv, fr.bounds.pixel, fr.bounds.landmark)
    half = 1e-9 * np.maximum(1.0, np.abs(q))
    lo, hi = q - half, q + half
    keep = CtcFrame(data)(lo, hi)
    bad = ~keep | ~np.all((lo <= q) & (q <= hi), axis=1)
    assert not np.any(bad), f"contractor removed the feasible pose {q[np.argmax(bad)].tolist()}"


# ---------------------------------------------------------------------------
# Tests
# ---------------------------------------------------------------------------


def test_feasibility_check_is_consistent_with_the_camera() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        fr = random_frame(rng, noise=0.0)
        uv, Z, _ = project_many(fr.camera, fr.pose[None], fr.landmarks)
        np.testing.assert_allclose(uv[0], fr.camera.project(fr.pose, fr.landmarks), atol=1e-9)
        assert feasible(fr, fr.pose[None], fr.prior_lo, fr.prior_hi)[0]
        moved = fr.pose.copy()
        moved[0] += 1.0
        assert not feasible(fr, moved[None], fr.prior_lo, fr.prior_hi)[0]


@pytest.mark.slow
def test_soundness_paper_prior_random_frames() -> None:
    """Hundreds of frames from the paper prior (x, y unbounded, yaw in [-π, π])."""
    rng = np.random.default_rng(20170924)
    n_frames, n_feasible, n_bounded = 100, 0, 0
    for i in range(n_frames):
        fr = random_frame(rng)
        mode = "full" if i % 3 == 0 else "hull"  # OuterSIVIA and the hull-directed paver
        try:
            out = check_frame(rng, fr, n_samples=1500, mode=mode)
        except AssertionError as exc:
            raise AssertionError(f"frame {i}: {exc}") from exc
        n_feasible += out["n_feasible"]
        n_bounded += out["bounded"]
    assert n_bounded >= 0.95 * n_frames  # 4+ landmarks bound x, y almost always
    assert n_feasible > 200 * n_frames  # the sampling test had teeth


@pytest.mark.slow
def test_soundness_small_prior_random_frames() -> None:
    rng = np.random.default_rng(42)
    n_frames, n_feasible = 70, 0
    for i in range(n_frames):
        fr = random_frame(rng)
        lo, hi = small_prior(rng, fr)
        mode = "full" if i % 3 == 0 else "hull"
        try:
            out = check_frame(rng, fr, lo, hi, n_samples=1500, mode=mode)
        except AssertionError as exc:
            raise AssertionError(f"frame {i}: {exc}") from exc
        n_feasible += out["n_feasible"]
    assert n_feasible > 200 * n_frames


@pytest.mark.parametrize(
    "paver", [{"shave": 4}, {"eps_rel": 0.08}, {"eps_rel": 0.05, "shave": 4}, {"shave": 0}]
)
def test_tight_paver_settings_keep_sampled_feasible_poses(paver: dict) -> None:
    """Shaving and the relative ε never lose a feasible pose (sampled inside and on the boundary).

    Paper and small priors, distorted, tilted and offset cameras; the same
    sampling check as the default solver's, plus the witness sampler of
    :mod:`ivpose.evaluation.tightness`, whose extreme search ends on the
    faces of the feasible set that shaving moves.
    """
    from ivpose.evaluation.tightness import FrameProblem, lost, sample_feasible

    rng = np.random.default_rng(1313)
    n_feasible = 0
    for i in range(12):
        fr = random_frame(rng)
        lo, hi = (fr.prior_lo, fr.prior_hi) if i % 2 else small_prior(rng, fr)
        try:
            out = check_frame(rng, fr, lo, hi, n_samples=800, **paver)
        except AssertionError as exc:
            raise AssertionError(f"frame {i}: {exc}") from exc
        n_feasible += out["n_feasible"]
        sp = out["subpaving"]
        h_lo, h_hi = sp.hull()
        if not out["bounded"]:
            continue
        prob = FrameProblem(
            fr.camera, fr.landmarks, fr.uv, fr.bounds.pixel, fr.bounds.landmark, lo, hi
        )
        q = sample_feasible(prob, h_lo, h_hi, n_uniform=4000, chain_steps=5, seed=i)
        n_feasible += q.shape[0]
        assert lost(sp.lo, sp.hi, q) == 0, f"frame {i}: a sampled feasible pose is outside"
    assert n_feasible > 3000  # the check had teeth


def test_hull_paving_hull_equals_outer_sivia_hull() -> None:
    """The hull-directed paver's claim: the hull of OuterSIVIA at the same ε.

    Measured identical (to the bit) in x, y, yaw on every frame we tried; asserted to
    half an ε.
    """
    rng = np.random.default_rng(11)
    for i in range(16):
        fr = random_frame(rng)
        lo, hi = (fr.prior_lo, fr.prior_hi) if i % 2 else small_prior(rng, fr)
        h = fr.solve(lo, hi, "hull", shave=0, lp=False, eps=DEFAULT_EPS)  # plain hull paver
        f = fr.solve(lo, hi, "full")
        assert h.n_contractions < f.n_contractions
        (a, b), (a2, b2) = h.hull(), f.hull()
        # bisected coordinates only: z (contracted, never bisected) can come out
        # wider from the hull paver, whose inner boxes stay large
        k = [0, 1, 5]
        tol = 0.5 * DEFAULT_EPS[k]
        assert np.all(np.abs(a - a2)[k] <= tol) and np.all(np.abs(b - b2)[k] <= tol), f"frame {i}"


def test_unknown_mode_is_refused() -> None:
    fr = random_frame(np.random.default_rng(0))
    with pytest.raises(ValueError):
        fr.solve(mode="nope")


def test_soundness_distorted_frames() -> None:
    """Distorted, tilted, offset cameras: a quick always-run subset."""
    rng = np.random.default_rng(7)
    for i in range(15):
        fr = random_frame(rng, distorted=True)
        try:
            check_frame(rng, fr, *small_prior(rng, fr), n_samples=1500)
        except AssertionError as exc:
            raise AssertionError(f"frame {i}: {exc}") from exc


def test_soundness_noise_at_the_bound() -> None:
    """Errors up to 0.999 of the bound: the truth sits near the edge of the feasible set."""
    rng = np.random.default_rng(99)
    for i in range(20):
        fr = random_frame(rng, noise=0.999)
        sp = fr.solve(*small_prior(rng, fr))
        assert contains_many(sp, fr.pose[None])[0], f"frame {i}"


def _inconsistent(rng: np.random.Generator, fr: SimFrame) -> SimFrame:
    """Move one detection 40-80 px beyond its bound (one axis; the other anywhere)."""
    uv = fr.uv.copy()
    j = int(rng.integers(len(uv)))
    axis = int(rng.integers(2))
    uv[j, axis] += rng.choice([-1.0, 1.0]) * (fr.bounds.pixel + rng.uniform(40.0, 80.0))
    uv[j, 1 - axis] += rng.uniform(-1.0, 1.0) * 40.0
    return SimFrame(fr.camera, fr.landmarks, uv, fr.pose, fr.bounds, fr.prior_lo, fr.prior_hi)


@pytest.mark.slow
def test_inconsistent_frames_are_mostly_empty_consistent_never() -> None:
    rng = np.random.default_rng(1234)
    n, n_empty = 60, 0
    for i in range(n):
        fr = random_frame(rng, k=int(rng.integers(5, 13)))
        assert not fr.solve().is_empty, f"consistent frame {i} proved empty"
        n_empty += _inconsistent(rng, fr).solve().is_empty
    assert n_empty >= 0.9 * n, f"only {n_empty}/{n} inconsistent frames detected"


@pytest.mark.parametrize("k", [0, 1, 2])
def test_few_detections_are_sound(k: int) -> None:
    rng = np.random.default_rng(300 + k)
    for i in range(4):
        fr = random_frame(rng)
        fr = SimFrame(
            fr.camera,
            fr.landmarks[:k],
            fr.uv[:k],
            fr.pose,
            fr.bounds,
            fr.prior_lo,
            fr.prior_hi,
        )
        sp = fr.solve()
        assert not sp.is_empty, f"k={k}, frame {i}"
        assert contains_many(sp, fr.pose[None])[0], f"k={k}, frame {i}"
        h_lo, h_hi = sp.hull()
        assert np.all(h_lo <= fr.pose) and np.all(fr.pose <= h_hi)
        if k == 0:  # no information: x, y stay unbounded, yaw covers the circle
            assert np.all(np.isinf(h_lo[:2])) and np.all(np.isinf(h_hi[:2]))
            assert h_lo[5] <= -np.pi and h_hi[5] >= np.pi
        # sampled feasible poses around the truth are kept
        q = fr.pose + rng.normal(0, 1, (3000, 6)) * [0.3, 0.3, 0, 0, 0, 0.1]
        q = q[feasible(fr, q, fr.prior_lo, fr.prior_hi)]
        assert np.all(contains_many(sp, q)), f"k={k}, frame {i}"


def test_paper_prior_domain_is_informative() -> None:
    """Sanity on the paper setting: six landmarks give a domain of a few decimetres."""
    from ivpose.bench.frame import paper_frame

    rng = np.random.default_rng(5)
    for _ in range(3):
        fr = paper_frame(rng)
        sp = solve_frame(fr.camera, fr.landmarks, fr.uv, fr.prior_lo, fr.prior_hi, fr.bounds)
        lo, hi = sp.hull()
        assert sp.contains(fr.pose)
        assert np.all(hi[:2] - lo[:2] < 1.0) and hi[5] - lo[5] < np.deg2rad(10.0)
        assert not sp.truncated
        assert np.all(hi[:2] - lo[:2] > DEFAULT_EPS[:2])


def _horizontal_frame() -> SimFrame:
    """Six landmarks at the camera's height: every line of sight may be horizontal."""
    rng = np.random.default_rng(8)
    cam = Camera(640, 480, 600.0, 600.0, 319.5, 239.5)
    pose = np.array([0.3, -0.2, 1.0, 0.0, 0.0, 0.2])
    ab = np.column_stack([rng.uniform(-0.4, 0.4, 6), np.zeros(6)])
    Z = rng.uniform(3.0, 8.0, 6)
    p_c = np.column_stack([ab * Z[:, None], Z])
    lm = (p_c @ cam.R_rc.T + cam.t_rc) @ rot_zyx(pose[None])[0].T + pose[:3]
    bounds = Bounds(2.0, 0.001, 0.001, 0.002)
    uv = cam.project(pose, lm) + rng.uniform(-0.9, 0.9, (6, 2)) * bounds.pixel
    plo, phi = prior_box(*pose[2:5], bounds.altitude, bounds.attitude)
    return SimFrame(cam, lm, uv, pose, bounds, plo, phi)


def test_horizontal_lines_of_sight_are_sound() -> None:
    """The bearing row gives no range when a line of sight can be horizontal."""
    rng = np.random.default_rng(9)
    fr = _horizontal_frame()
    check_frame(rng, fr)  # paper prior: sound (x, y may stay unbounded)
    out = check_frame(rng, fr, *small_prior(rng, fr))
    assert out["bounded"] and out["n_feasible"] > 0


@pytest.mark.xfail(
    strict=True,
    reason="known limitation: from unbounded x, y only the line-of-sight contractor bounds the "
    "position, and it needs a line of sight that cannot be horizontal; with all landmarks at "
    "the camera's height the domain stays unbounded although the feasible set is bounded",
)
def test_horizontal_lines_of_sight_are_informative() -> None:
    fr = _horizontal_frame()
    lo, hi = fr.solve().hull()
    assert np.all(np.isfinite(hi[:2] - lo[:2]))


def test_default_hull_is_within_ten_percent_of_the_sampled_feasible_set() -> None:
    """Issue 13's target: image-only hull / sampled feasible hull <= 1.10 in x, y, yaw.

    Four image-only frames of ``paper-clean`` (the tightness bench's); the
    sampled hull is inside the true one, so the ratio bounds the
    overestimation from above. No sampled pose may be outside the paving.
    The feasible poses are sampled around the hull of the previous default
    (ε 2 cm, 0.5°, HC4 only, which gave 1.22 / 1.17 / 1.19), as in the bench.
    """
    from ivpose.bench.tightness import clean_frames
    from ivpose.evaluation.tightness import hull_ratio, lost, sample_feasible

    ratios = []
    for prob, truth in clean_frames(4, seed=5):
        b = Bounds(pixel=prob.pixel, landmark=prob.landmark, altitude=0.0, attitude=0.0)
        args = (prob.camera, prob.landmarks, prob.uv, prob.prior_lo, prob.prior_hi, b)
        sp = solve_frame(*args)
        assert contains_many(sp, truth[None])[0]
        loose = solve_frame(*args, DEFAULT_EPS, lp=False)
        samples = sample_feasible(prob, *loose.hull())
        assert lost(sp.lo, sp.hi, samples) == 0
        ratios.append(hull_ratio(*sp.hull(), samples))
    median = np.median(np.array(ratios), axis=0)
    assert np.all(median <= 1.10), f"median hull / sampled-hull ratios (x, y, yaw) {median}"


@settings(max_examples=300, deadline=None)
@given(
    values=st.lists(st.floats(-1e6, 1e6), min_size=3, max_size=3),
    bounds=st.lists(st.floats(0.0, 10.0), min_size=2, max_size=2),
)
def test_prior_box_is_the_decimal_box_of_each_measurement(values, bounds) -> None:
    """The compiled prior box: x, y unbounded, z / roll / pitch their ``decimal_box``, yaw
    ``[-PI_HI, PI_HI]`` with ``PI_HI`` above π (exact rational check)."""
    z, roll, pitch = values
    alt, att = bounds
    lo, hi = prior_box(z, roll, pitch, alt, att)
    want = [decimal_box(z, alt), decimal_box(roll, att), decimal_box(pitch, att)]
    assert list(lo[:2]) == [-np.inf, -np.inf] and list(hi[:2]) == [np.inf, np.inf]
    assert [(lo[c], hi[c]) for c in (2, 3, 4)] == want
    assert (lo[5], hi[5]) == (-PI_HI, PI_HI)
    # π = 3.14159265358979323846264338327950288...: above it, below PI_HI
    assert Fraction(PI_HI) > Fraction("3.14159265358979323846264338327950289") > Fraction(math.pi)
