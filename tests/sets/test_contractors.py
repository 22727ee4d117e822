"""Contractors never lose a feasible point; undistortion encloses the true inverse.

Feasible points are built, not searched: a pose and true landmarks are drawn,
the landmarks are projected with the camera model, and the measurements
(pixels, nominal landmark positions) are perturbed strictly inside their
bounds, so the drawn pose is a feasible point of the CSP by construction.
Any box containing it must still contain it after contraction.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from types import SimpleNamespace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from ivpose.estimation.frame import solve_frame
from ivpose.model.camera import R_FORWARD, Camera, euler_zyx_to_matrix
from ivpose.sets.contractors import (
    CtcBox,
    CtcFixpoint,
    CtcFrame,
    CtcIntersection,
    FrameData,
    bearing_detection,
    fold_radius,
    hc4_detection,
    monotone_radius,
    new_scratch,
    undistort_pixel_box,
)

SETTINGS = settings(max_examples=100, deadline=None, derandomize=True, database=None)


# ---------------------------------------------------------------------------
# Feasible configurations
# ---------------------------------------------------------------------------


def random_camera(rng: np.random.Generator, distorted: bool, tilted: bool) -> Camera:
    """A random camera; distortion keeps ``|a|, |b| <= 0.7`` inside the monotone domain."""
    dist = np.zeros(5)
    if distorted:
        dist = np.array(
            [
                rng.uniform(-0.35, 0.15),
                rng.uniform(0.0, 0.12),
                rng.uniform(-2e-3, 2e-3),
                rng.uniform(-2e-3, 2e-3),
                rng.uniform(0.0, 0.01),  # k3 < 0 folds the lens: see test_folding_lens
            ]
        )
    R_rc, t_rc = R_FORWARD, np.zeros(3)
    if tilted:
        R_rc = Rotation.from_euler("ZYX", rng.uniform(-0.35, 0.35, 3)).as_matrix() @ R_FORWARD
        t_rc = rng.uniform(-0.15, 0.15, 3)
    f = rng.uniform(300.0, 900.0)
    return Camera(640, 480, f, f * rng.uniform(0.98, 1.02), 319.5, 239.5, dist, R_rc, t_rc)


@dataclass
class Config:
    camera: Camera
    pose: np.ndarray
    landmarks: np.ndarray  # nominal (measured) world positions
    uv: np.ndarray  # measured pixels
    pixel_bound: float
    landmark_bound: float

    def data(self) -> FrameData:
        return FrameData.build(
            self.camera, self.landmarks, self.uv, self.pixel_bound, self.landmark_bound
        )


def random_pose(rng: np.random.Generator) -> np.ndarray:
    return np.array(
        [
            rng.uniform(-20.0, 20.0),
            rng.uniform(-20.0, 20.0),
            rng.uniform(0.2, 5.0),
            rng.uniform(-0.3, 0.3),
            rng.uniform(-0.3, 0.3),
            rng.uniform(-np.pi, np.pi),
        ]
    )


def landmarks_in_view(
    rng: np.random.Generator, cam: Camera, pose: np.ndarray, k: int, reach: float = 0.6
) -> np.ndarray:
    """``k`` true world points 2-10 m in front of the camera, ``|X/Z|, |Y/Z| <= reach``."""
    Z = rng.uniform(2.0, 10.0, k)
    ab = rng.uniform(-reach, reach, (k, 2))
    p_c = np.column_stack([ab * Z[:, None], Z])
    p_r = p_c @ cam.R_rc.T + cam.t_rc
    return p_r @ euler_zyx_to_matrix(*pose[3:]).T + pose[:3]


def feasible_config(
    rng: np.random.Generator, k: int, distorted: bool, tilted: bool, frac: float | None = None
) -> Config:
    """Measurements perturbed by up to ``frac`` of their bounds (default: 0.95 or 0.9999)."""
    frac = float(rng.choice([0.95, 0.9999])) if frac is None else frac
    cam = random_camera(rng, distorted, tilted)
    pose = random_pose(rng)
    lm_true = landmarks_in_view(rng, cam, pose, k)
    pixel_bound = rng.uniform(0.3, 6.0)
    landmark_bound = rng.choice([0.0, rng.uniform(0.0, 0.02)])
    uv = cam.project(pose, lm_true) + rng.uniform(-frac, frac, (k, 2)) * pixel_bound
    lm = lm_true + rng.uniform(-frac, frac, (k, 3)) * landmark_bound
    return Config(cam, pose, lm, uv, pixel_bound, landmark_bound)


def box_around(
    rng: np.random.Generator, point: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` random boxes containing ``point`` (some with unbounded x, y; yaw up to ±π)."""
    scale = np.array([3.0, 3.0, 0.5, 0.2, 0.2, np.pi])
    lo = point - rng.uniform(0.0, 1.0, (n, 6)) ** 2 * scale
    hi = point + rng.uniform(0.0, 1.0, (n, 6)) ** 2 * scale
    unbounded = rng.random((n, 2)) < 0.2
    lo[:, :2][unbounded] = -np.inf
    hi[:, :2][rng.random((n, 2)) < 0.2] = np.inf
    degenerate = rng.random((n, 6)) < 0.05  # point intervals occur after bisection
    lo[degenerate] = hi[degenerate] = np.broadcast_to(point, (n, 6))[degenerate]
    # a quarter of tight boxes (1e-9 to 1e-4 of the scale): there HC4 is nearly
    # exact, so a contractor that cuts into the feasible set is caught
    tight = rng.random(n) < 0.25
    half = scale * 10.0 ** rng.uniform(-9.0, -4.0, (n, 1))
    lo[tight] = (point - half * rng.uniform(0.0, 1.0, (n, 6)))[tight]
    hi[tight] = (point + half * rng.uniform(0.0, 1.0, (n, 6)))[tight]
    return lo, hi


def inside(lo: np.ndarray, hi: np.ndarray, point: np.ndarray) -> np.ndarray:
    return np.all((lo <= point) & (point <= hi), axis=-1)


# ---------------------------------------------------------------------------
# Soundness of each contractor on feasible points
# ---------------------------------------------------------------------------


@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    distorted=st.booleans(),
    tilted=st.booleans(),
    attitude=st.booleans(),
)
def test_hc4_detection_keeps_feasible_point(seed, distorted, tilted, attitude) -> None:
    rng = np.random.default_rng(seed)
    cfg = feasible_config(rng, 1, distorted, tilted)
    d = cfg.data()
    scratch = new_scratch()
    lo, hi = box_around(rng, cfg.pose, 8)
    for i in range(lo.shape[0]):
        bl, bh = lo[i].copy(), hi[i].copy()
        ok = hc4_detection(bl, bh, d.P[0], d.AB[0], d.M, d.t_rc, attitude, scratch)
        assert ok, f"feasible box emptied (seed {seed})"
        assert inside(bl, bh, cfg.pose), f"feasible point removed (seed {seed}, box {i})"
        assert np.all(bl >= lo[i]) and np.all(bh <= hi[i]), "contractor enlarged the box"


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), distorted=st.booleans(), tilted=st.booleans())
def test_bearing_detection_keeps_feasible_point(seed, distorted, tilted) -> None:
    rng = np.random.default_rng(seed)
    cfg = feasible_config(rng, 1, distorted, tilted)
    d = cfg.data()
    scratch = new_scratch()
    lo, hi = box_around(rng, cfg.pose, 8)
    for i in range(lo.shape[0]):
        bl, bh = lo[i].copy(), hi[i].copy()
        ok = bearing_detection(bl, bh, d.P[0], d.RAY[0], d.t_rc, scratch)
        assert ok, f"feasible box emptied (seed {seed})"
        assert inside(bl, bh, cfg.pose), f"feasible point removed (seed {seed}, box {i})"
        assert np.all(bl >= lo[i]) and np.all(bh <= hi[i]), "contractor enlarged the box"


@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    k=st.integers(1, 12),
    distorted=st.booleans(),
    tilted=st.booleans(),
    bearing=st.booleans(),
    attitude=st.booleans(),
)
def test_frame_contractors_keep_feasible_point(seed, k, distorted, tilted, bearing, attitude):
    rng = np.random.default_rng(seed)
    cfg = feasible_config(rng, min(k, 6) if distorted else k, distorted, tilted)
    d = cfg.data()
    lo0, hi0 = box_around(rng, cfg.pose, 16)
    # a few boxes that do not contain the point: their fate is free, but they
    # must not disturb the others in the batch
    far_lo, far_hi = box_around(rng, cfg.pose + np.array([5.0, -5.0, 0, 0, 0, 1.0]), 4)
    lo0, hi0 = np.concatenate([lo0, far_lo]), np.concatenate([hi0, far_hi])
    has_point = inside(lo0, hi0, cfg.pose)
    frame = CtcFrame(d, use_bearing=bearing, contract_attitude=attitude)
    prior = CtcBox(cfg.pose - np.array([4.0, 4.0, 1.0, 0.5, 0.5, 4.0]), np.full(6, np.inf))
    contractors = {
        "CtcFrame": frame,
        "&": frame & prior,
        "CtcIntersection": CtcIntersection([prior, frame, frame]),
        "CtcFixpoint": CtcFixpoint(frame & prior, rel_tol=0.0, max_iter=5),
        "CtcFixpoint(&)": CtcFixpoint(CtcFrame(d, max_sweeps=1) & CtcFixpoint(frame)),
    }
    for name, ctc in contractors.items():
        lo, hi = lo0.copy(), hi0.copy()
        keep = ctc(lo, hi)
        assert keep.dtype == bool and keep.shape == (lo.shape[0],)
        assert np.all(keep[has_point]), f"{name}: feasible box emptied (seed {seed})"
        assert np.all(inside(lo, hi, cfg.pose)[has_point]), f"{name}: point removed (seed {seed})"
        assert np.all(lo[keep] >= lo0[keep]) and np.all(hi[keep] <= hi0[keep]), name


def test_contractors_contract_infeasible_boxes() -> None:
    """Sanity: boxes far from every feasible pose are often proved empty."""
    rng = np.random.default_rng(11)
    n_trials, n_empty, n_shrunk = 200, 0, 0
    for _ in range(n_trials):
        cfg = feasible_config(rng, int(rng.integers(4, 10)), bool(rng.random() < 0.15), True)
        offset = np.concatenate(
            [rng.choice([-1, 1], 2) * rng.uniform(1.0, 4.0, 2), [0, 0, 0], [rng.uniform(0.3, 1.0)]]
        )
        centre = cfg.pose + offset
        half = np.array([0.3, 0.3, 0.01, 0.01, 0.01, 0.05])
        lo, hi = (centre - half)[None], (centre + half)[None]
        keep = CtcFrame(cfg.data())(lo, hi)
        n_empty += int(not keep[0])
        n_shrunk += int(keep[0] and np.any(hi - lo < 2 * half * 0.99))
    assert n_empty >= 0.9 * n_trials, f"only {n_empty}/{n_trials} infeasible boxes proved empty"


def test_frame_contractor_bounds_xy_from_unbounded_prior() -> None:
    """With yaw known, the line-of-sight contractor bounds x, y; HC4 alone cannot."""
    rng = np.random.default_rng(5)
    cfg = feasible_config(rng, 6, False, False)
    lo = np.array([-np.inf, -np.inf, *cfg.pose[2:5] - 0.001, cfg.pose[5] - 0.005])
    hi = np.array([np.inf, np.inf, *cfg.pose[2:5] + 0.001, cfg.pose[5] + 0.005])
    a_lo, a_hi = lo[None].copy(), hi[None].copy()
    assert CtcFrame(cfg.data())(a_lo, a_hi)[0]
    assert np.all(np.isfinite(a_lo[0, :2])) and np.all(np.isfinite(a_hi[0, :2]))
    assert inside(a_lo[0], a_hi[0], cfg.pose)
    b_lo, b_hi = lo[None].copy(), hi[None].copy()
    assert CtcFrame(cfg.data(), use_bearing=False)(b_lo, b_hi)[0]
    assert not np.all(np.isfinite(b_lo[0, :2]))


def test_empty_frame_contractor_is_identity() -> None:
    cam = Camera(640, 480, 600.0, 600.0, 319.5, 239.5)
    d = FrameData.build(cam, np.empty((0, 3)), np.empty((0, 2)), 4.5, 0.001)
    lo = np.array([[-np.inf, -1, 0, 0, 0, -np.pi], [1, 1, 1, 1, 1, 1]], float)
    hi = np.array([[np.inf, 1, 1, 0.1, 0.1, np.pi], [0, 2, 2, 2, 2, 2]], float)
    keep = CtcFrame(d)(lo.copy(), hi.copy())
    assert keep.tolist() == [True, False]


# ---------------------------------------------------------------------------
# Undistortion enclosure
# ---------------------------------------------------------------------------


def _distort(dist: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    k1, k2, p1, p2, k3 = dist
    r2 = a * a + b * b
    rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return (
        a * rad + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a),
        b * rad + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b,
    )


def _undistort_newton(dist: np.ndarray, ad: np.ndarray, bd: np.ndarray, iters: int = 100):
    """Solve ``D(a, b) = (ad, bd)`` by Newton's method from ``(ad, bd)`` (vectorized)."""
    k1, k2, p1, p2, k3 = dist
    a, b = ad.copy(), bd.copy()
    for _ in range(iters):
        r2 = a * a + b * b
        rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        drad = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d rad / d r2
        fa, fb = _distort(dist, a, b)
        fa, fb = fa - ad, fb - bd
        # Jacobian of D
        j11 = rad + 2.0 * a * a * drad + 2.0 * p1 * b + 6.0 * p2 * a
        j12 = 2.0 * a * b * drad + 2.0 * p1 * a + 2.0 * p2 * b
        j21 = 2.0 * a * b * drad + 2.0 * p1 * a + 2.0 * p2 * b
        j22 = rad + 2.0 * b * b * drad + 6.0 * p1 * b + 2.0 * p2 * a
        det = j11 * j22 - j12 * j21
        a = a - (j22 * fa - j12 * fb) / det
        b = b - (-j21 * fa + j11 * fb) / det
    fa, fb = _distort(dist, a, b)
    return a, b, np.hypot(fa - ad, fb - bd)


def test_newton_helper_inverts_distortion() -> None:
    rng = np.random.default_rng(0)
    dist = np.array([-0.28, 0.075, 0.0008, -0.0004, 0.0])
    a, b = rng.uniform(-0.7, 0.7, (2, 1000))
    ad, bd = _distort(dist, a, b)
    a2, b2, res = _undistort_newton(dist, ad, bd)
    assert np.max(res) < 1e-14
    np.testing.assert_allclose(a2, a, atol=1e-12)
    np.testing.assert_allclose(b2, b, atol=1e-12)


@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_undistort_pixel_box_encloses_newton_truth(seed) -> None:
    rng = np.random.default_rng(seed)
    cam = random_camera(rng, True, False)
    if rng.random() < 0.3:  # the paper's simulated lens
        cam = Camera(752, 480, 460.0, 458.0, 371.2, 243.9, [-0.28, 0.075, 0.0008, -0.0004, 0.0])
    r_max = monotone_radius(cam.distortion)
    k = 4
    uv = np.column_stack([rng.uniform(0, cam.width, k), rng.uniform(0, cam.height, k)])
    pb = rng.uniform(0.3, 8.0)
    enc = undistort_pixel_box(cam, uv, pb)
    for i in range(k):
        # interior samples, and the border (corners included) at 1 - 1e-6 of the bound
        t = np.concatenate([rng.uniform(-1, 1, (400, 2)), rng.choice([-1, 1], (200, 2))])
        t[400:, 0] *= np.where(rng.random(200) < 0.5, 1.0, rng.uniform(-1, 1, 200))
        t *= 1.0 - 1e-6
        u, v = uv[i, 0] + t[:, 0] * pb, uv[i, 1] + t[:, 1] * pb
        ad, bd = (u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy
        a, b, res = _undistort_newton(cam.distortion, ad, bd)
        ok = (res < 1e-13) & (np.hypot(a, b) <= r_max)
        # no converged root in the domain: the pixel is past the fold of the lens
        # (assumed undetectable); the enclosure may then be empty
        a, b = a[ok], b[ok]
        assert np.all((enc[i, 0] <= a) & (a <= enc[i, 1])), f"a outside (seed {seed}, det {i})"
        assert np.all((enc[i, 2] <= b) & (b <= enc[i, 3])), f"b outside (seed {seed}, det {i})"


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_undistort_pixel_box_forward_check(seed) -> None:
    """Every normalized point whose distorted pixel is in the box lies in the enclosure."""
    rng = np.random.default_rng(seed)
    cam = random_camera(rng, True, False)
    uv = np.column_stack([rng.uniform(0, cam.width, 4), rng.uniform(0, cam.height, 4)])
    pb = rng.uniform(0.3, 8.0)
    enc = undistort_pixel_box(cam, uv, pb)
    for i in range(4):
        c = 0.5 * (enc[i, [0, 2]] + enc[i, [1, 3]])
        w = enc[i, [1, 3]] - enc[i, [0, 2]]
        assert np.all(w > 0) and np.all(w < 1.0)
        ab = c + rng.uniform(-0.75, 0.75, (4000, 2)) * w  # 1.5 × the enclosure
        ad, bd = _distort(cam.distortion, ab[:, 0], ab[:, 1])
        u, v = cam.fx * ad + cam.cx, cam.fy * bd + cam.cy
        hit = (np.abs(u - uv[i, 0]) < pb * (1 - 1e-9)) & (np.abs(v - uv[i, 1]) < pb * (1 - 1e-9))
        assert hit.sum() > 100
        a, b = ab[hit, 0], ab[hit, 1]
        assert np.all((enc[i, 0] <= a) & (a <= enc[i, 1])), f"seed {seed}"
        assert np.all((enc[i, 2] <= b) & (b <= enc[i, 3])), f"seed {seed}"
        # and the enclosure is tight: the exact hull of the preimage is the hull
        # of the preimage of the pixel box's boundary (the lens map is a
        # homeomorphism on its monotone disk), found by Newton on 2,000 points
        t = np.linspace(-1.0, 1.0, 500)
        one = np.ones_like(t)
        du = np.concatenate([t, one, -t, -one]) * pb
        dv = np.concatenate([-one, t, one, -t]) * pb
        ad_b = (uv[i, 0] + du - cam.cx) / cam.fx
        bd_b = (uv[i, 1] + dv - cam.cy) / cam.fy
        a_b, b_b, res = _undistort_newton(cam.distortion, ad_b, bd_b)
        assert np.all(res < 1e-12)
        exact = np.array([a_b.max() - a_b.min(), b_b.max() - b_b.min()])
        assert np.all(w <= exact * 1.01 + 1e-9), f"loose enclosure {w / exact} (seed {seed})"


def test_undistorted_camera_box_is_affine() -> None:
    cam = Camera(640, 480, 600.0, 610.0, 319.5, 239.5)
    enc = undistort_pixel_box(cam, np.array([[100.0, 50.0]]), 4.5)[0]
    np.testing.assert_allclose(
        enc,
        [(95.5 - 319.5) / 600, (104.5 - 319.5) / 600, (45.5 - 239.5) / 610, (54.5 - 239.5) / 610],
    )
    assert enc[0] <= (95.5 - 319.5) / 600 and enc[1] >= (104.5 - 319.5) / 600


def test_monotone_radius() -> None:
    assert monotone_radius(np.zeros(5)) == 3.0
    assert fold_radius(np.zeros(5)) == (3.0, 3.0)
    # 1 + 3 k1 r^2 = 0 at r^2 = 1 / (3 |k1|) (radial r (1 + k1 r^2) folds there)
    k1 = -1.0 / 3.0
    r_lo, r_hi = fold_radius(np.array([k1, 0.0, 0.0, 0.0, 0.0]))
    s_fold = 1 / (3 * -Fraction(k1))
    assert Fraction(r_lo) ** 2 <= s_fold <= Fraction(r_hi) ** 2
    assert r_hi - r_lo < 1e-15
    assert monotone_radius(np.array([k1, 0.0, 0.0, 0.0, 0.0])) == r_hi


def _radial_derivative(dist, s: Fraction) -> Fraction:
    """``1 + 3 k1 s + 5 k2 s² + 7 k3 s³`` (``s = r²``), exact for the float coefficients."""
    k1, k2, k3 = (Fraction(float(dist[i])) for i in (0, 1, 4))
    return 1 + 3 * k1 * s + 5 * k2 * s**2 + 7 * k3 * s**3


def test_fold_radius_brackets_the_fold_of_every_lens() -> None:
    """``g > 0`` up to ``r_lo`` and ``g(r_hi) <= 0`` (exactly), a few ulps apart."""
    lenses = [
        [-0.2, 0.0, 0.0, 0.0, 0.0],
        [-0.015, 0.074, 0.0, 0.0, -0.0095],  # FOLDING_LENS: folds through k3 < 0
        [0.1, -0.05, 1e-3, -1e-3, 0.001],
        [-0.41, 0.12, 0.0, 0.0, -0.03],
    ]
    for dist in lenses:
        r_lo, r_hi = fold_radius(np.array(dist))
        assert 0.0 < r_hi - r_lo < 1e-14, dist
        s_lo = Fraction(r_lo) ** 2
        assert all(_radial_derivative(dist, s_lo * i / 2000) > 0 for i in range(2001)), dist
        assert _radial_derivative(dist, Fraction(r_hi) ** 2) <= 0, dist
    # no fold below the cap: the whole r_cap disk
    assert fold_radius(np.array([-0.3, 0.1, 1e-3, 1e-3, 0.0])) == (3.0, 3.0)


def test_landmark_between_grid_radius_and_fold_is_kept() -> None:
    """Regression: the domain radius was the grid point before the fold, up to 1e-4 short.

    With ``k1 = -0.2`` the radial map folds at ``r = 1/sqrt(0.6) = 1.2909944...``;
    the grid gave 1.2909. A point at ``r = 1.29095`` (inside the monotone domain)
    must be in the undistortion enclosure of its own pixel box.
    """
    k1 = -0.2
    cam = Camera(1280, 480, 500.0, 500.0, 639.5, 239.5, [k1, 0.0, 0.0, 0.0, 0.0])
    a0 = 1.29095
    assert Fraction(a0) ** 2 < 1 / (-3 * Fraction(k1))  # before the fold
    ad = Fraction(a0) * (1 + Fraction(k1) * Fraction(a0) ** 2)  # exact distorted coordinate
    u = float(Fraction(cam.fx) * ad + Fraction(cam.cx))  # within 1e-13 px of the exact pixel
    enc = undistort_pixel_box(cam, np.array([[u, cam.cy]]), 0.5)[0]
    assert enc[0] <= a0 <= enc[1]
    assert enc[2] <= 0.0 <= enc[3]


def test_undistortion_contains_the_exact_preimage_of_decimal_pixels() -> None:
    """Distorted lens, intrinsics and pixels written as decimals: exact preimages are kept.

    Points ``(a, b)`` are chosen, their exact pixels computed in rational arithmetic
    with the decimal coefficients and intrinsics, and the detections written as the
    decimal of a pixel-box corner: the point lies on the border of its box.
    """
    dec = {"fx": "512.3", "fy": "511.9", "cx": "320.7", "cy": "241.1"}
    kd = ["-0.273", "0.0917", "0.0013", "-0.0007", "-0.0121"]
    cam = Camera(
        640, 480, *(float(dec[k]) for k in ("fx", "fy", "cx", "cy")), [float(k) for k in kd]
    )
    K = [Fraction(k) for k in kd]
    fx, fy, cx, cy = (Fraction(dec[k]) for k in ("fx", "fy", "cx", "cy"))
    p = Fraction("0.3")
    rng = np.random.default_rng(3)
    for a, b in rng.uniform(-0.55, 0.55, (12, 2)):
        A, B = Fraction(a), Fraction(b)
        r2 = A * A + B * B
        rad = 1 + K[0] * r2 + K[1] * r2**2 + K[4] * r2**3
        ad = A * rad + 2 * K[2] * A * B + K[3] * (r2 + 2 * A * A)
        bd = B * rad + K[2] * (r2 + 2 * B * B) + 2 * K[3] * A * B
        # the detection's decimal puts the exact pixel at a corner of its box
        su, sv = rng.choice([-1, 1], 2)
        u_dec, v_dec = fx * ad + cx + su * p, fy * bd + cy + sv * p
        uv = np.array([[float(u_dec), float(v_dec)]])
        enc = undistort_pixel_box(cam, uv, float(p))[0]
        assert Fraction(enc[0]) <= A <= Fraction(enc[1]) and Fraction(enc[2]) <= B <= Fraction(
            enc[3]
        )


def _inverse(R: list[list[Fraction]]) -> list[list[Fraction]]:
    """Exact inverse of a 3x3 rational matrix (adjugate over determinant)."""
    c = [[R[(j + 1) % 3][(i + 1) % 3] * R[(j + 2) % 3][(i + 2) % 3]
          - R[(j + 1) % 3][(i + 2) % 3] * R[(j + 2) % 3][(i + 1) % 3] for j in range(3)]
         for i in range(3)]  # fmt: skip
    det = sum(R[0][k] * c[k][0] for k in range(3))
    return [[c[i][j] / det for j in range(3)] for i in range(3)]


def test_rotation_not_quite_orthonormal_keeps_the_truth() -> None:
    """Regression: ``R_rc`` 1e-10 off orthonormal is accepted, but its transpose was its inverse.

    Projections are made with the exact given matrix (``p_c = R_rc^-1 (p_r - t_rc)``
    in rational arithmetic) and each detection is put at the edge of its pixel box,
    on the side away from the projection through ``R_rc^T``: the true pose must
    survive the frame contractor and the solver.
    """
    rng = np.random.default_rng(5)
    R0 = Rotation.from_euler("ZYX", [0.2, -0.1, 0.05]).as_matrix() @ R_FORWARD
    R = R0 + 1e-10 * rng.standard_normal((3, 3))
    t_rc = np.array([0.1, 0.02, -0.05])
    cam = Camera(640, 480, 600.0, 600.0, 319.5, 239.5, R_rc=R, t_rc=t_rc)
    truth = np.array([0.2, -0.1, 1.0, 0.0, 0.0, 0.0])  # level: R_wr = I exactly
    lm = np.array([[5.0, 0.7, 1.3], [4.0, -1.1, 0.4], [6.0, 0.2, 2.1], [3.5, 0.9, 0.8],
                   [7.0, -2.0, 1.7], [4.5, 1.8, 0.2]])  # fmt: skip
    Rf = [[Fraction(x) for x in row] for row in R.tolist()]
    Ri = _inverse(Rf)
    p = 0.5
    uv = np.empty((len(lm), 2))
    for n, pw in enumerate(lm):
        h = [Fraction(pw[i]) - Fraction(truth[i]) - Fraction(t_rc[i]) for i in range(3)]
        pc = [sum(Ri[i][j] * h[j] for j in range(3)) for i in range(3)]
        pc_t = [sum(Rf[j][i] * h[j] for j in range(3)) for i in range(3)]  # R^T h
        for c, (f, cc) in enumerate(((cam.fx, cam.cx), (cam.fy, cam.cy))):
            true_px = Fraction(f) * pc[c] / pc[2] + Fraction(cc)
            old_px = Fraction(f) * pc_t[c] / pc_t[2] + Fraction(cc)
            assert abs(old_px - true_px) > 1e-9  # the two models differ visibly
            edge = float(true_px - p) if old_px > true_px else float(true_px + p)
            if old_px > true_px and Fraction(edge) + p < true_px:
                edge = np.nextafter(edge, np.inf)
            if old_px < true_px and Fraction(edge) - p > true_px:
                edge = np.nextafter(edge, -np.inf)
            uv[n, c] = edge
            assert abs(Fraction(edge) - true_px) <= p  # the detection respects its bound
    data = FrameData.build(cam, lm, uv, p, 0.0)
    lo, hi = truth[None].copy(), truth[None].copy()
    assert CtcFrame(data)(lo, hi)[0]
    prior_lo, prior_hi = truth - 1e-9, truth + 1e-9
    sp = solve_frame(cam, lm, uv, prior_lo, prior_hi, SimpleNamespace(pixel=p, landmark=0.0))
    assert sp.contains(truth)


FOLDING_LENS = Camera(640, 480, 500.0, 500.0, 319.5, 239.5, [-0.015, 0.074, 0.0, 0.0, -0.0095])


def test_folding_lens_is_sound() -> None:
    """k3 < 0: the radial factor folds back past ``monotone_radius`` (here 2.43)."""
    cam = FOLDING_LENS
    rng = np.random.default_rng(2)
    uv = np.array([[400.0, 300.0], [600.0, 50.0]])
    enc = undistort_pixel_box(cam, uv, 3.0)
    for i in range(2):
        t = rng.uniform(-1, 1, (500, 2)) * (1 - 1e-6) * 3.0
        ad, bd = (uv[i, 0] + t[:, 0] - cam.cx) / cam.fx, (uv[i, 1] + t[:, 1] - cam.cy) / cam.fy
        a, b, res = _undistort_newton(cam.distortion, ad, bd)
        assert np.all(res < 1e-13)
        assert np.all((enc[i, 0] <= a) & (a <= enc[i, 1]) & (enc[i, 2] <= b) & (b <= enc[i, 3]))


def test_folding_lens_is_tight() -> None:
    """The disk domain keeps the past-the-fold corners of the square out of the hull."""
    enc = undistort_pixel_box(FOLDING_LENS, np.array([[400.0, 300.0]]), 3.0)[0]
    assert enc[1] - enc[0] < 0.05 and enc[3] - enc[2] < 0.05
