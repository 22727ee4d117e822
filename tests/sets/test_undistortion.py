"""The Krawczyk undistortion enclosure keeps every preimage and is as tight as the paving.

``undistort_pixel_box`` (the frame constraints' enclosure, backed by
:func:`ivpose.sets.undistortion.undistort_boxes`) is checked against exact
samples of the preimage, against the previous 2-D branch and bound
(:func:`~ivpose.sets.undistortion.paving_undistort_boxes`) and against
``cv2.undistortPoints``.

Soundness is checked without trusting floating point: preimages of points of
the pixel box (corners, edges, interior) are found by Newton's method, then
kept only if the forward lens map, evaluated *exactly* in rational
arithmetic (``fractions.Fraction``), puts them inside the pixel box and the
model's disk. Boundary pixels are taken exactly on the box, so about half of
their Newton preimages pass the exact test with a margin of ~1e-16: an
enclosure that cut a side by more than that would fail.
"""

from __future__ import annotations

from fractions import Fraction

import cv2
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from ivpose.interval.fpu import ROUNDING_MODES, _libm, rounding_mode
from ivpose.model.camera import Camera
from ivpose.sets.contractors import distorted_pixel_boxes, monotone_radius, undistort_pixel_box
from ivpose.sets.undistortion import paving_undistort_boxes, undistort_boxes
from ivpose.sim.simulate import DISTORTED_CAMERA

#: Strong barrel lens: the radial map folds at r = 1/sqrt(1.2) = 0.913 (distorted radius 0.608),
#: inside the image of a 300 px focal length.
FOLD_CAMERA = Camera(640, 480, 300.0, 300.0, 319.5, 239.5, [-0.4, 0.0, 0.0, 0.0, 0.0])
#: k3 < 0: folds at 2.43, the corners of the square |a|, |b| <= r_max map back into the image.
FOLDING_LENS = Camera(640, 480, 500.0, 500.0, 319.5, 239.5, [-0.015, 0.074, 0.0, 0.0, -0.0095])


def random_lens_camera(rng: np.random.Generator) -> Camera:
    """Brown–Conrady coefficients in the ranges of calibrated real lenses."""
    dist = [
        rng.uniform(-0.4, 0.2),
        rng.uniform(-0.05, 0.25),
        rng.uniform(-2e-3, 2e-3),
        rng.uniform(-2e-3, 2e-3),
        rng.uniform(-0.05, 0.05),
    ]
    f = rng.uniform(350.0, 800.0)
    cx, cy = 319.5 + rng.uniform(-15, 15), 239.5 + rng.uniform(-15, 15)
    return Camera(640, 480, f, f * rng.uniform(0.98, 1.02), cx, cy, dist)


# ---------------------------------------------------------------------------
# Oracles
# ---------------------------------------------------------------------------


def paving_enclosure(cam: Camera, uv: np.ndarray, pb: float) -> np.ndarray:
    """The previous enclosure of the same distorted boxes (2-D branch and bound)."""
    boxes = distorted_pixel_boxes(cam, uv, pb)
    return paving_undistort_boxes(boxes, cam.distortion, monotone_radius(cam.distortion))


def distort(dist: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    k1, k2, p1, p2, k3 = dist
    s = a * a + b * b
    rad = 1.0 + s * (k1 + s * (k2 + s * k3))
    da = a * rad + 2 * p1 * a * b + p2 * (s + 2 * a * a)
    db = b * rad + p1 * (s + 2 * b * b) + 2 * p2 * a * b
    return da, db


def newton_undistort(dist: np.ndarray, ad: np.ndarray, bd: np.ndarray, iters: int = 60):
    """Float Newton inverse of the lens map from the distorted point; ``(a, b, residual)``."""
    k1, k2, p1, p2, k3 = dist
    a, b = np.array(ad, float), np.array(bd, float)
    for _ in range(iters):
        s = a * a + b * b
        rad = 1.0 + s * (k1 + s * (k2 + s * k3))
        drad = k1 + s * (2.0 * k2 + 3.0 * k3 * s)
        fa, fb = distort(dist, a, b)
        fa, fb = fa - ad, fb - bd
        j11 = rad + 2 * a * a * drad + 2 * p1 * b + 6 * p2 * a
        j12 = 2 * a * b * drad + 2 * p1 * a + 2 * p2 * b
        j22 = rad + 2 * b * b * drad + 6 * p1 * b + 2 * p2 * a
        det = j11 * j22 - j12 * j12
        a, b = a - (j22 * fa - j12 * fb) / det, b - (j11 * fb - j12 * fa) / det
    fa, fb = distort(dist, a, b)
    return a, b, np.hypot(fa - ad, fb - bd)


def exactly_inside(cam: Camera, r_max: float, a: float, b: float, u, v, pb) -> bool:
    """``(a, b)`` in the disk and its exact projection in ``[u ± pb] × [v ± pb]`` (rationals)."""
    F = Fraction
    k1, k2, p1, p2, k3 = (F(float(k)) for k in cam.distortion)
    A, B = F(float(a)), F(float(b))
    s = A * A + B * B
    if s > F(r_max) ** 2:
        return False
    rad = 1 + s * (k1 + s * (k2 + s * k3))
    da = A * rad + 2 * p1 * A * B + p2 * (s + 2 * A * A)
    db = B * rad + p1 * (s + 2 * B * B) + 2 * p2 * A * B
    uu, vv = F(cam.fx) * da + F(cam.cx), F(cam.fy) * db + F(cam.cy)
    U, V, PB = F(float(u)), F(float(v)), F(float(pb))
    return U - PB <= uu <= U + PB and V - PB <= vv <= V + PB


def box_points(rng: np.random.Generator, u: float, v: float, pb: float, n_edge=60, n_in=40):
    """Pixels of ``[u ± pb] × [v ± pb]``: the 4 corners and points on the 4 edges, each on
    the boundary and 1e-9 of ``pb`` inside it, and interior points."""
    t = np.linspace(-1.0, 1.0, n_edge)
    one = np.ones_like(t)
    du = np.concatenate([[-1, 1, -1, 1], t, one, t, -one])
    dv = np.concatenate([[-1, -1, 1, 1], -one, t, one, t])
    # on the boundary: the doubles nearest u ± pb (the exact test decides which side they are)
    pu = np.where(du == 1, u + pb, np.where(du == -1, u - pb, u + du * pb))
    pv = np.where(dv == 1, v + pb, np.where(dv == -1, v - pb, v + dv * pb))
    inner = 1.0 - 1e-9
    iu, iv = rng.uniform(-1, 1, (2, n_in))
    pu = np.concatenate([pu, u + du * pb * inner, u + iu * pb])
    pv = np.concatenate([pv, v + dv * pb * inner, v + iv * pb])
    return pu, pv


def exact_preimage_samples(rng, cam: Camera, u: float, v: float, pb: float):
    """Newton preimages of box points that are exactly feasible; arrays ``a, b``."""
    r_max = monotone_radius(cam.distortion)
    pu, pv = box_points(rng, u, v, pb)
    a, b, res = newton_undistort(cam.distortion, (pu - cam.cx) / cam.fx, (pv - cam.cy) / cam.fy)
    keep = [
        i
        for i in np.flatnonzero(np.isfinite(a) & np.isfinite(b) & (res < 1e-9))
        if exactly_inside(cam, r_max, a[i], b[i], u, v, pb)
    ]
    return a[keep], b[keep]


def assert_encloses(enc: np.ndarray, a: np.ndarray, b: np.ndarray, what: str) -> None:
    if a.size == 0:
        return
    assert enc[0] <= a.min() and a.max() <= enc[1], f"a outside: {what}"
    assert enc[2] <= b.min() and b.max() <= enc[3], f"b outside: {what}"


# ---------------------------------------------------------------------------
# (1) Against exact samples and against the paving enclosure
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(8))
def test_encloses_every_exact_preimage_sample(seed: int) -> None:
    """Random lenses, boxes of ±0.5..±5 px over the whole image: no sample is lost."""
    rng = np.random.default_rng(seed)
    cam = DISTORTED_CAMERA if seed == 0 else random_lens_camera(rng)
    r_max = monotone_radius(cam.distortion)
    n = 25
    uv = np.column_stack([rng.uniform(0, cam.width, n), rng.uniform(0, cam.height, n)])
    pb = rng.uniform(0.5, 5.0)
    enc = undistort_pixel_box(cam, uv, pb)
    n_checked = 0
    for i in range(n):
        a, b = exact_preimage_samples(rng, cam, uv[i, 0], uv[i, 1], pb)
        assert_encloses(enc[i], a, b, f"seed {seed}, box {i}")
        if a.size and np.max(np.hypot(a, b)) < 0.9 * r_max:
            n_checked += 1
            # tight: the hull of the samples is the hull of the preimage up to the sampling
            # of the edges (the sagitta between samples is below 1e-7 of the box here)
            w = enc[i, [1, 3]] - enc[i, [0, 2]]
            hull = np.array([np.ptp(a), np.ptp(b)])
            assert np.all(w <= hull * (1 + 2e-4) + 1e-9), f"loose {w / hull} (seed {seed}, {i})"
    assert n_checked >= n // 2


@pytest.mark.parametrize("seed", range(4))
def test_as_tight_as_the_paving_and_never_narrower(seed: int) -> None:
    """Where the paving is exact (a side within 1e-8 of a feasible sample) the new side is
    not inside it, and no new side is outside the paving's by more than 1e-8."""
    rng = np.random.default_rng(100 + seed)
    cam = DISTORTED_CAMERA if seed == 0 else random_lens_camera(rng)
    n = 12
    uv = np.column_stack([rng.uniform(0, cam.width, n), rng.uniform(0, cam.height, n)])
    pb = rng.uniform(0.5, 5.0)
    new = undistort_pixel_box(cam, uv, pb)
    old = paving_enclosure(cam, uv, pb)
    for i in range(n):
        a, b = exact_preimage_samples(rng, cam, uv[i, 0], uv[i, 1], pb)
        if a.size == 0:
            continue
        extremes = np.array([a.min(), a.max(), b.min(), b.max()])
        old_exact = np.abs(old[i] - extremes) <= 1e-8
        outer = np.array([-1.0, 1.0, -1.0, 1.0])  # +: outward
        assert np.all(((new[i] - old[i]) * outer >= -1e-8)[old_exact]), f"narrower ({seed}, {i})"
        assert np.all((new[i] - old[i]) * outer <= 1e-8), f"looser ({seed}, {i})"


def test_distorted_scenario_lens_tight_against_paving() -> None:
    """The simulator's distorted camera: every side within 1e-8 of the paving's."""
    rng = np.random.default_rng(7)
    cam = DISTORTED_CAMERA
    uv = np.column_stack([rng.uniform(0, cam.width, 20), rng.uniform(0, cam.height, 20)])
    for pb in (0.5, 4.5):
        new = undistort_pixel_box(cam, uv, pb)
        old = paving_enclosure(cam, uv, pb)
        np.testing.assert_allclose(new, old, rtol=0, atol=1e-8)


# ---------------------------------------------------------------------------
# (2) Against cv2.undistortPoints on points
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(3))
def test_degenerate_boxes_contain_cv2_and_newton_points(seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    cam = DISTORTED_CAMERA if seed == 0 else random_lens_camera(rng)
    n = 50
    uv = np.column_stack([rng.uniform(0, cam.width, n), rng.uniform(0, cam.height, n)])
    enc = undistort_pixel_box(cam, uv, 0.0)
    src = uv.reshape(-1, 1, 2)
    cv_default = cv2.undistortPoints(src, cam.K, cam.distortion).reshape(-1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    cv_conv = cv2.undistortPoints(src, cam.K, cam.distortion, None, None, None, criteria)
    cv_conv = cv_conv.reshape(-1, 2)
    ad, bd = (uv[:, 0] - cam.cx) / cam.fx, (uv[:, 1] - cam.cy) / cam.fy
    a, b, res = newton_undistort(cam.distortion, ad, bd)
    r_max = monotone_radius(cam.distortion)
    inside = (res < 1e-14) & (np.hypot(a, b) < 0.99 * r_max)
    assert inside.sum() >= n // 2

    def dist_to(enc_i, p):
        return max(enc_i[0] - p[0], p[0] - enc_i[1], enc_i[2] - p[1], p[1] - enc_i[3], 0.0)

    for i in np.flatnonzero(inside):
        e = enc[i]
        assert max(e[1] - e[0], e[3] - e[2]) < 1e-12, "a point's preimage is a point"
        # Newton is within ~1e-16 of the true preimage
        assert dist_to(e, (a[i], b[i])) <= 1e-14
        # cv2 converged: as accurate as its fixed-point iteration gets
        assert dist_to(e, cv_conv[i]) <= 1e-9
        # cv2 default (5 iterations): up to its own error
        err = np.hypot(*(cv_default[i] - (a[i], b[i])))
        assert dist_to(e, cv_default[i]) <= err + 1e-12


# ---------------------------------------------------------------------------
# (3) Properties
# ---------------------------------------------------------------------------


@st.composite
def lens_and_point(draw):
    dist = [
        draw(st.floats(-0.4, 0.2)),
        draw(st.floats(-0.05, 0.25)),
        draw(st.floats(-2e-3, 2e-3)),
        draw(st.floats(-2e-3, 2e-3)),
        draw(st.floats(-0.05, 0.05)),
    ]
    f = draw(st.floats(350.0, 800.0))
    cam = Camera(640, 480, f, f, 319.5, 239.5, dist)
    r_max = monotone_radius(cam.distortion)
    r = draw(st.floats(0.0, 0.999)) * min(r_max, 1.2)
    phi = draw(st.floats(-np.pi, np.pi))
    pb = draw(st.floats(0.5, 5.0))
    t = (draw(st.floats(-1.0, 1.0)), draw(st.floats(-1.0, 1.0)))
    return cam, r * np.cos(phi), r * np.sin(phi), pb, t


@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(lens_and_point())
def test_property_feasible_point_is_enclosed(args) -> None:
    """A point of the disk whose exact projection is in the box is in the enclosure."""
    cam, a, b, pb, t = args
    ad, bd = distort(cam.distortion, np.array(a), np.array(b))
    u = float(cam.fx * ad + cam.cx + t[0] * pb)
    v = float(cam.fy * bd + cam.cy + t[1] * pb)
    assume(exactly_inside(cam, monotone_radius(cam.distortion), a, b, u, v, pb))
    e = undistort_pixel_box(cam, np.array([u, v]), pb)[0]
    assert e[0] <= a <= e[1] and e[2] <= b <= e[3]


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(lens_and_point(), st.floats(0.1, 0.9))
def test_property_nested_boxes_nested_enclosures(args, shrink) -> None:
    """A smaller pixel box, same centre: an enclosure inside the bigger one (up to ``tol``)."""
    cam, a, b, pb, _ = args
    ad, bd = distort(cam.distortion, np.array(a), np.array(b))
    uv = np.array([cam.fx * ad + cam.cx, cam.fy * bd + cam.cy])
    big = undistort_pixel_box(cam, uv, pb)[0]
    small = undistort_pixel_box(cam, uv, pb * shrink)[0]
    assume(big[0] <= big[1] and big[2] <= big[3])
    slack = 2e-9
    assert big[0] - slack <= small[0] and small[1] <= big[1] + slack
    assert big[2] - slack <= small[2] and small[3] <= big[3] + slack


@pytest.mark.parametrize("mode", ["upward", "downward", "toward_zero"])
def test_caller_rounding_mode_does_not_matter(mode: str) -> None:
    """Same boxes in every rounding mode of the caller, whose mode is restored."""
    rng = np.random.default_rng(5)
    uv = np.column_stack([rng.uniform(0, 752, 10), rng.uniform(0, 480, 10)])
    ref = undistort_pixel_box(DISTORTED_CAMERA, uv, 4.5)
    boxes = distorted_pixel_boxes(DISTORTED_CAMERA, uv, 4.5)
    r_max = monotone_radius(DISTORTED_CAMERA.distortion)
    _libm.fesetround(ROUNDING_MODES[mode])
    try:
        got = undistort_pixel_box(DISTORTED_CAMERA, uv, 4.5)
        got_boxes = undistort_boxes(boxes, DISTORTED_CAMERA.distortion, r_max)
        assert rounding_mode() == ROUNDING_MODES[mode]
    finally:
        _libm.fesetround(ROUNDING_MODES["nearest"])
    np.testing.assert_array_equal(got, ref)
    np.testing.assert_array_equal(got_boxes, ref)


def test_undistorted_camera_is_affine_and_shapes() -> None:
    cam = Camera(640, 480, 600.0, 610.0, 319.5, 239.5)
    enc = undistort_pixel_box(cam, np.array([100.0, 50.0]), 4.5)
    assert enc.shape == (1, 4)
    want = [(95.5 - 319.5) / 600, (104.5 - 319.5) / 600, (45.5 - 239.5) / 610, (54.5 - 239.5) / 610]
    np.testing.assert_allclose(enc[0], want, rtol=1e-15)
    assert enc[0, 0] <= Fraction(95.5 - 319.5) / 600 and enc[0, 1] >= Fraction(104.5 - 319.5) / 600
    assert undistort_pixel_box(DISTORTED_CAMERA, np.empty((0, 2)), 4.5).shape == (0, 4)


# ---------------------------------------------------------------------------
# (4) The fold of the lens and the image border
# ---------------------------------------------------------------------------


def test_boxes_at_the_fold_are_sound() -> None:
    """Boxes around the distorted radius of the fold (0.608): preimages cut by the disk."""
    cam = FOLD_CAMERA
    rng = np.random.default_rng(11)
    n = 30
    rho = rng.uniform(0.57, 0.62, n)
    phi = rng.uniform(-np.pi, np.pi, n)
    uv = np.column_stack([cam.cx + cam.fx * rho * np.cos(phi), cam.cy + cam.fy * rho * np.sin(phi)])
    pb = 3.0
    enc = undistort_pixel_box(cam, uv, pb)
    old = paving_enclosure(cam, uv, pb)
    n_samples = 0
    for i in range(n):
        a, b = exact_preimage_samples(rng, cam, uv[i, 0], uv[i, 1], pb)
        n_samples += a.size
        assert_encloses(enc[i], a, b, f"fold box {i}")
        # as tight as the paving (the same branch and bound, from the box of step 2)
        if old[i, 0] <= old[i, 1]:
            outer = np.array([-1.0, 1.0, -1.0, 1.0])
            assert np.all((enc[i] - old[i]) * outer <= 1e-8), f"fold box {i}: looser"
        else:
            assert not (enc[i, 0] <= enc[i, 1] and enc[i, 2] <= enc[i, 3])
    assert n_samples > 1000


def test_box_past_the_fold_is_empty() -> None:
    """Distorted radius 0.66 > 0.608: no preimage in the disk, an empty enclosure."""
    cam = FOLD_CAMERA
    uv = np.array([[cam.cx + cam.fx * 0.66, cam.cy], [cam.cx, cam.cy - cam.fy * 0.66]])
    enc = undistort_pixel_box(cam, uv, 2.0)
    assert np.all(enc[:, 0] > enc[:, 1]) or np.all(enc[:, 2] > enc[:, 3])


def test_folding_lens_uses_the_disk_not_the_square() -> None:
    """The corners of ``|a|, |b| <= r_max`` map back into the image: kept out of the hull."""
    enc = undistort_pixel_box(FOLDING_LENS, np.array([[400.0, 300.0], [600.0, 50.0]]), 3.0)
    assert np.all(enc[:, 1] - enc[:, 0] < 0.05) and np.all(enc[:, 3] - enc[:, 2] < 0.05)
    rng = np.random.default_rng(2)
    for i, (u, v) in enumerate([(400.0, 300.0), (600.0, 50.0)]):
        a, b = exact_preimage_samples(rng, FOLDING_LENS, u, v, 3.0)
        assert a.size > 100
        assert_encloses(enc[i], a, b, f"folding lens box {i}")


@pytest.mark.parametrize("cam", [DISTORTED_CAMERA, FOLD_CAMERA], ids=["distorted", "fold"])
def test_boxes_straddling_the_image_border(cam: Camera) -> None:
    rng = np.random.default_rng(3)
    w, h = cam.width, cam.height
    uv = np.array(
        [[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1], [0, h / 2], [w / 2, 0], [w - 1, h / 3]],
        float,
    )
    uv += rng.uniform(-2, 2, uv.shape)
    for pb in (0.5, 5.0):
        enc = undistort_pixel_box(cam, uv, pb)
        for i in range(len(uv)):
            a, b = exact_preimage_samples(rng, cam, uv[i, 0], uv[i, 1], pb)
            assert_encloses(enc[i], a, b, f"border box {i}, pb {pb}")
