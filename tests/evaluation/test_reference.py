"""ivpose's frame solver against the codac reference (same CSP, same prior, same ε).

Two ivpose configurations are compared with codac's ``CtcInverse`` + ``pave``:

* **like-for-like**: OuterSIVIA with the frame contractor contracting all six
  variables (``contract_attitude=True``), the CSP codac solves;
* **plain**: :func:`ivpose.estimation.frame.solve_frame` without the LP
  contraction (``lp=False``: the estimator's paving), whose contractor leaves roll
  and pitch to their prior (the IMU box);
* **default**: ``solve_frame`` with its LP contraction of the extreme boxes,
  which is meant to be tighter than HC4-based pavings: only held to be never
  wider than codac's by more than the plain tolerance (one-sided), and sound
  (codac's sampled feasible poses inside it).

Tolerance, per frame and per bisected coordinate (x, y, yaw)::

    |w_ivpose - w_codac| <= 3 % of w_codac + 1.5 ε     (like-for-like)
    |w_ivpose - w_codac| <= 3 % of w_codac + 3 ε       (plain)
     w_ivpose - w_codac  <= 3 % of w_codac + 3 ε       (default, LP)

The hull of an outer subpaving is quantized by its boxes: each side lies
somewhere within about one ε-wide box of the true extreme, depending on
where the bisections fall. codac's paver cuts at 0.49 of the width,
ivpose's at 0.5, and the fixpoint rules differ (volume vs per-coordinate),
so the two hulls differ by up to about one ε per side with equivalent
contractors: over 80 frames the like-for-like difference stayed within
1.13 ε, the mean relative difference within 1 %. The default configuration
is systematically wider in x (mean +2.7 %, up to +23 % = 2.5 ε on single
frames over the same 80 frames), the price of not contracting roll and
pitch. The mean relative difference over the frames is held to 3 %
(like-for-like) and 6 % (plain; default: at most +6 %), which would
reveal a systematic loss.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

pytest.importorskip("codac")

from ivpose.bench.frame import local_prior, paper_frame  # noqa: E402
from ivpose.estimation.frame import solve_frame  # noqa: E402
from ivpose.evaluation.reference import (  # noqa: E402
    coordinate_scales,
    normalized_image_boxes,
    solve_frame_codac,
)
from ivpose.model.camera import Camera  # noqa: E402
from ivpose.sets.contractors import CtcFrame, FrameData, undistort_pixel_box  # noqa: E402
from ivpose.sets.paving import DEFAULT_EPS, outer_sivia  # noqa: E402
from ivpose.sets.subpaving import Subpaving

COORDS = (0, 1, 5)  # x, y, yaw: the bisected coordinates
REL_TOL = 0.03
EPS_TOL = 1.5
DEFAULT_EPS_TOL = 3.0
MEAN_REL_TOL_LIKE = 0.03
MEAN_REL_TOL_DEFAULT = 0.06


def _feasible(fr, q: np.ndarray) -> np.ndarray:
    """Poses (m, 6) whose reprojections (nominal landmarks) are in every pixel box.

    Vectorized pinhole projection with SciPy rotations (the camera is undistorted).
    """
    cam = fr.camera
    R = Rotation.from_euler("ZYX", q[:, [5, 4, 3]]).as_matrix()  # Rz Ry Rx
    d = fr.landmarks[None] - q[:, None, :3]
    p_c = (np.einsum("mji,mkj->mki", R, d) - cam.t_rc) @ cam.R_rc
    Z = p_c[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = cam.fx * p_c[..., 0] / Z + cam.cx
        v = cam.fy * p_c[..., 1] / Z + cam.cy
    inside = (np.abs(u - fr.uv[None, :, 0]) <= fr.bounds.pixel - 1e-6) & (
        np.abs(v - fr.uv[None, :, 1]) <= fr.bounds.pixel - 1e-6
    )
    return np.all(inside & (Z > 0), axis=1)


def _in_prior(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.all((lo <= q) & (q <= hi), axis=1)


def _contains(sp: Subpaving, q: np.ndarray) -> np.ndarray:
    out = np.zeros(q.shape[0], dtype=bool)
    for s in range(0, q.shape[0], 256):
        p = q[s : s + 256, None]
        out[s : s + 256] = np.any(np.all((sp.lo[None] <= p) & (p <= sp.hi[None]), axis=2), axis=1)
    return out


def _sample_boxes(rng: np.random.Generator, sp: Subpaving, per_box: int) -> np.ndarray:
    idx = np.repeat(np.arange(sp.n_boxes), per_box)
    return rng.uniform(sp.lo[idx], sp.hi[idx])


# ---------------------------------------------------------------------------
# The reference itself
# ---------------------------------------------------------------------------


def test_normalized_boxes_match_ivpose() -> None:
    cam = Camera(640, 480, 600.0, 590.0, 319.5, 239.5)
    uv = np.random.default_rng(0).uniform(0, 640, (20, 2))
    ref = normalized_image_boxes(cam, uv, 4.5)
    ours = undistort_pixel_box(cam, uv, 4.5)
    np.testing.assert_allclose(ref, ours, rtol=0, atol=1e-15)
    # outward: below / above the round-to-nearest value, up to its half-ulp error
    a_lo = (uv[:, 0] - 4.5 - 319.5) / 600.0
    b_hi = (uv[:, 1] + 4.5 - 239.5) / 590.0
    assert np.all(ref[:, 0] <= np.nextafter(a_lo, np.inf))
    assert np.all(ref[:, 3] >= np.nextafter(b_hi, -np.inf))
    assert np.all(ref[:, 1] - ref[:, 0] >= 9.0 / 600.0 * (1 - 1e-12))


def test_scales_make_infinite_eps_unsplittable() -> None:
    lo = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    hi = np.array([1.0, 1.0, 1.002, 0.004, 0.004, 0.3])
    s = coordinate_scales(lo, hi, DEFAULT_EPS)
    np.testing.assert_array_equal(s[[0, 1, 5]], DEFAULT_EPS[[0, 1, 5]])
    assert np.all((hi - lo)[2:5] / s[2:5] < 1.0)


def test_reference_refuses_what_it_cannot_do() -> None:
    fr = paper_frame(np.random.default_rng(0))
    with pytest.raises(ValueError, match="bounded"):
        solve_frame_codac(fr.camera, fr.landmarks, fr.uv, fr.prior_lo, fr.prior_hi, fr.bounds)
    cam = Camera(640, 480, 600.0, 600.0, 319.5, 239.5, [-0.2, 0.05, 0, 0, 0])
    with pytest.raises(ValueError, match="undistorted"):
        solve_frame_codac(cam, fr.landmarks, fr.uv, *local_prior(fr), fr.bounds)


def test_reference_contains_truth_and_detects_inconsistency() -> None:
    fr = paper_frame(np.random.default_rng(1))
    lo, hi = local_prior(fr)
    h_lo, h_hi, n, boxes = solve_frame_codac(fr.camera, fr.landmarks, fr.uv, lo, hi, fr.bounds)
    assert n == boxes.n_boxes > 0 and boxes.contains(fr.pose)
    assert np.all(h_lo <= fr.pose) and np.all(fr.pose <= h_hi)
    assert np.all(boxes.hi[:, COORDS] - boxes.lo[:, COORDS] <= DEFAULT_EPS[list(COORDS)] * 1.0001)
    bad = fr.uv.copy()
    bad[2, 0] += 60.0
    h_lo, _, n, boxes = solve_frame_codac(fr.camera, fr.landmarks, bad, lo, hi, fr.bounds)
    assert n == 0 and boxes.is_empty and np.all(np.isnan(h_lo))


# ---------------------------------------------------------------------------
# Agreement
# ---------------------------------------------------------------------------


@pytest.mark.slow
def test_agreement_with_codac() -> None:
    frames = np.random.default_rng(2017)
    rng = np.random.default_rng(1)  # sampling, kept apart so that the frames are fixed
    eps = DEFAULT_EPS
    k = list(COORDS)
    rel = {"like": [], "plain": [], "default": []}
    for i in range(10):
        fr = paper_frame(frames)
        lo, hi = local_prior(fr)
        c_lo, c_hi, n, theirs = solve_frame_codac(
            fr.camera, fr.landmarks, fr.uv, lo, hi, fr.bounds, eps
        )
        w_c = (c_hi - c_lo)[k]
        data = FrameData.build(fr.camera, fr.landmarks, fr.uv, fr.bounds.pixel, fr.bounds.landmark)
        like = outer_sivia(CtcFrame(data, contract_attitude=True), lo, hi, eps)
        ours = solve_frame(fr.camera, fr.landmarks, fr.uv, lo, hi, fr.bounds, eps)
        plain = solve_frame(fr.camera, fr.landmarks, fr.uv, lo, hi, fr.bounds, eps, lp=False)
        assert theirs.contains(fr.pose) and ours.contains(fr.pose) and like.contains(fr.pose)
        assert plain.contains(fr.pose)
        variants = (
            ("like", like, EPS_TOL),
            ("plain", plain, DEFAULT_EPS_TOL),
            ("default", ours, DEFAULT_EPS_TOL),
        )
        for name, sp, n_eps in variants:
            o_lo, o_hi = sp.hull()
            w_o = (o_hi - o_lo)[k]
            tol = REL_TOL * w_c + n_eps * eps[k]
            diff = w_o - w_c if name == "default" else np.abs(w_o - w_c)
            assert np.all(diff <= tol), (
                f"frame {i} ({name}): widths ivpose {w_o}, codac {w_c} (m, m, rad), tolerance {tol}"
            )
            rel[name].append(w_o / w_c - 1.0)
        # no point of codac's subpaving that is feasible is missing from ours
        q = _sample_boxes(rng, theirs, 96)
        q = q[_in_prior(q, lo, hi) & _feasible(fr, q)]
        assert q.shape[0] > 20
        missing = q[~_contains(ours, q)]
        assert missing.shape[0] == 0, f"frame {i}: feasible pose {missing[0]} missing from ivpose"
        # and the other way round (validates the oracle)
        q = _sample_boxes(rng, like, 96)
        q = q[_in_prior(q, lo, hi) & _feasible(fr, q)]
        missing = q[~_contains(theirs, q)]
        assert missing.shape[0] == 0, f"frame {i}: feasible pose {missing[0]} missing from codac"
    limits = (
        ("like", MEAN_REL_TOL_LIKE),
        ("plain", MEAN_REL_TOL_DEFAULT),
        ("default", MEAN_REL_TOL_DEFAULT),
    )
    for name, limit in limits:
        mean = np.mean(rel[name], axis=0)
        dev = mean if name == "default" else np.abs(mean)
        assert np.all(dev <= limit), f"{name}: mean relative width difference {mean}"


def test_frame_bench_smoke() -> None:
    import io

    from rich.console import Console

    from ivpose.bench.frame import ROWS, run_frame_bench

    buf = io.StringIO()
    out = run_frame_bench(Console(file=buf, width=120), n_frames=1)
    text = buf.getvalue()
    assert "codac" in text and "speed ratio" in text and "profile" in text
    for key in ROWS:
        assert out[key]["n_frames"] == 1 and out[key]["truth_inside"]
    assert out["speed_ratio_local"] > 1.0
    p = out["profile"]
    assert 0.0 < p["contractor_s"] <= p["total_s"]
