"""Detector accuracy on rendered frames, degenerate images, interval projection, association."""

from __future__ import annotations

import numpy as np
import pytest

from ivpose.estimation.frame import prior_box
from ivpose.model.bounds import Bounds
from ivpose.model.camera import Camera
from ivpose.sim.render import Renderer, Scene
from ivpose.sim.simulate import (
    DISTORTED_CAMERA,
    PAPER_CAMERA,
    PAPER_LANDMARKS,
    simulate_with_truth,
)
from ivpose.vision.squares import (
    BEHIND,
    BOUNDED,
    UNBOUNDED,
    AssociationConfig,
    associate,
    candidates,
    detect_squares,
    projection_boxes,
)

BOUND = 4.5


def _rendered(scenario: str, step: int):
    """Detector errors on every ``step``-th frame of a rendered clean flight."""
    ds, truth = simulate_with_truth(scenario, seed=5)
    r = Renderer(ds.camera, Scene(truth.landmarks, seed=5), seed=5)
    t_end = float(ds.groundtruth[-1, 0])

    def pose_at(t: float) -> np.ndarray:
        return ds.truth_at(min(max(t, 0.0), t_end))

    errors, n_visible, n_found, far = [], 0, 0, 0
    for i in range(0, ds.n_frames, step):
        img, ft = r.render(truth.frame_pose[i], float(ds.frame_t[i]), i, pose_at)
        sq = detect_squares(img, ds.camera)
        n_visible += int(ft.visible.sum())
        for c in sq.centres:
            d = np.linalg.norm(ft.uv - c, axis=1)
            d[~np.isfinite(d)] = np.inf
            k = int(np.argmin(d))
            if d[k] > 15.0:
                far += 1  # not near any landmark: a false detection
                continue
            n_found += 1
            errors.append(np.abs(c - ft.uv[k]).max())
    return np.array(errors), n_visible, n_found, far


@pytest.fixture(scope="module")
def paper_errors():
    return _rendered("paper-clean", 12)


@pytest.fixture(scope="module")
def distorted_errors():
    return _rendered("distorted", 20)


@pytest.mark.parametrize("which", ["paper_errors", "distorted_errors"])
def test_detector_error_quantiles(which, request) -> None:
    errors, n_visible, n_found, far = request.getfixturevalue(which)
    assert far == 0
    assert n_found >= 0.8 * n_visible  # occluded squares are dropped, not many more
    # the paper's blob tracker: 98 % within 4.5 px; ours must do at least that
    assert np.mean(errors <= BOUND) >= 0.98
    assert np.quantile(errors, 0.5) < 0.5
    assert np.quantile(errors, 0.9) < 1.5


def test_degenerate_images_give_no_detection() -> None:
    cam = PAPER_CAMERA
    rng = np.random.default_rng(0)
    assert len(detect_squares(np.zeros((480, 640), np.uint8), cam)) == 0
    assert len(detect_squares(np.full((480, 640), 255, np.uint8), cam)) == 0
    assert len(detect_squares(rng.integers(0, 256, (480, 640), dtype=np.uint8), cam)) == 0
    assert len(detect_squares(np.zeros((4, 4), np.uint8), cam)) == 0
    colour = np.zeros((480, 640, 3), np.uint8)
    colour[200:240, 300:340] = 230  # one white square on black, BGR
    sq = detect_squares(colour, cam)
    assert len(sq) == 1 and np.allclose(sq.centres[0], [319.5, 219.5], atol=0.3)
    # a room without any cube
    img, _ = Renderer(cam, Scene(np.zeros((0, 3))), seed=2).render(
        np.array([0.0, 0.0, 0.15, 0.0, 0.0, 0.0])
    )
    assert len(detect_squares(img, cam)) == 0
    with pytest.raises(ValueError, match="grey or BGR"):
        detect_squares(np.zeros((5, 5, 2), np.uint8), cam)


def test_centre_is_the_diagonal_intersection_not_the_centroid() -> None:
    # a strongly foreshortened quadrilateral: the centroid is off, the diagonals are exact
    cam = Camera(640, 480, 600.0, 600.0, 319.5, 239.5)
    img = np.full((480, 640), 40, np.uint8)
    pose = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    import cv2

    c = np.array([1.0, 0.0, 0.0])
    n = np.array([-np.cos(1.0), np.sin(1.0), 0.0])  # 57 deg oblique
    e = np.cross([0.0, 0.0, 1.0], n)
    z = np.array([0.0, 0.0, 1.0])
    corners = np.array([c - 0.1 * e - 0.1 * z, c + 0.1 * e - 0.1 * z, c + 0.1 * e + 0.1 * z])
    corners = np.vstack([corners, c - 0.1 * e + 0.1 * z])
    px = cam.project(pose, corners)
    big = np.zeros((960, 1280), np.uint8)
    cv2.fillConvexPoly(big, np.round((2 * (px + 0.5) - 0.5) * 16).astype(np.int32), 230, 16, 4)
    img = np.maximum(img, cv2.resize(big, (640, 480), interpolation=cv2.INTER_AREA))
    sq = detect_squares(img, cam)
    true = cam.project(pose, c[None, :])[0]
    assert len(sq) == 1
    assert np.abs(sq.centres[0] - true).max() < 0.5
    assert np.abs(px.mean(axis=0) - true).max() > 1.0  # what a centroid would report


@pytest.mark.parametrize("camera", [PAPER_CAMERA, DISTORTED_CAMERA], ids=["pinhole", "distorted"])
def test_projection_boxes_are_sound(camera) -> None:
    rng = np.random.default_rng(1)
    lm = np.array(PAPER_LANDMARKS)
    bound = 0.001
    for trial in range(40):
        centre = np.array(
            [rng.uniform(-0.5, 1.0), rng.uniform(-3.0, 0.5), rng.uniform(0.1, 1.5)]
            + [rng.normal(0, 0.05), rng.normal(0, 0.05), rng.uniform(-4.0, 4.0)]
        )
        half = np.array([0.3, 0.3, 0.01, 0.01, 0.01, 0.2]) * rng.uniform(0.01, 1.0)
        if trial % 10 == 0:
            half[5] = 4.0  # yaw wider than 2 pi
        lo, hi = centre - half, centre + half
        boxes, status = projection_boxes(camera, lm, bound, 0.0, lo, hi)
        for _ in range(60):
            pose = rng.uniform(lo, hi)
            pts = lm + rng.uniform(-bound, bound, lm.shape)
            p_c = camera.world_to_camera(pose, pts)
            uv = camera.project(pose, pts)
            for k in range(len(lm)):
                if p_c[k, 2] <= 0:
                    continue  # behind the camera: never detected, any status is fine
                assert status[k] != BEHIND
                if status[k] == BOUNDED:
                    assert boxes[k, 0] <= uv[k, 0] <= boxes[k, 1]
                    assert boxes[k, 2] <= uv[k, 1] <= boxes[k, 3]


def test_projection_box_status_and_enlargement() -> None:
    cam = PAPER_CAMERA
    lm = np.array([[3.0, 0.0, 0.1], [-3.0, 0.0, 0.1], [0.05, 0.0, 0.1]])
    pose = np.array([0.0, 0.0, 0.15, 0.0, 0.0, 0.0])
    boxes, status = projection_boxes(cam, lm, 0.0, 0.0, pose, pose)
    assert status.tolist() == [BOUNDED, BEHIND, BEHIND]
    wide_lo, wide_hi = pose - [0.2, 0, 0, 0, 0, 0], pose + [0.2, 0, 0, 0, 0, 0]
    _, status = projection_boxes(cam, lm, 0.0, 0.0, wide_lo, wide_hi)
    assert status[2] == UNBOUNDED  # depth interval contains 0
    b0, _ = projection_boxes(cam, lm[:1], 0.0, 0.0, pose, pose)
    b1, _ = projection_boxes(cam, lm[:1], 0.0, 4.5, pose, pose)
    assert np.allclose(b1[0] - b0[0], [-4.5, 4.5, -4.5, 4.5])
    uv = cam.project(pose, lm[:1])[0]
    assert b0[0, 0] <= uv[0] <= b0[0, 1] and b0[0, 1] - b0[0, 0] < 1e-9
    assert [c.tolist() for c in candidates(np.array([uv, uv + 10]), b1, np.array([1]))] == [
        [0],
        [],
    ]


def _frame(scenario: str, i: int):
    ds, truth = simulate_with_truth(scenario, seed=3, duration=2.0)
    z, roll, pitch = ds.sensor_prior(i)
    b = ds.bounds
    lo, hi = prior_box(z, roll, pitch, b.altitude, b.attitude)
    return ds, truth, lo, hi


def test_association_from_the_prior_finds_the_unique_assignment() -> None:
    ds, truth, lo, hi = _frame("paper-clean", 0)
    ids, uv = ds.detections[0]
    perm = np.random.default_rng(4).permutation(len(ids))
    a = associate(ds.camera, ds.landmarks, ds.bounds, uv[perm], lo, hi)
    assert a.method == "search" and a.n_solutions == 1
    assert len(a.index) == len(ids) and a.n_ambiguous == 0
    assert np.array_equal(ds.landmark_ids[a.landmarks], ids[perm][a.index])


def test_association_with_too_few_detections_drops_them() -> None:
    # one detection from an unbounded prior: several landmarks fit, none is assigned
    ds, truth, lo, hi = _frame("paper-clean", 0)
    ids, uv = ds.detections[0]
    a = associate(ds.camera, ds.landmarks, ds.bounds, uv[:1], lo, hi)
    assert len(a.index) == 0 and a.n_ambiguous == 1
    assert a.method == "search" and a.n_solutions >= 2
    # without the search the box rule alone assigns nothing either
    a = associate(ds.camera, ds.landmarks, ds.bounds, uv, lo, hi, AssociationConfig(search=False))
    assert len(a.index) == 0 and a.n_ambiguous == len(uv)


def test_association_box_rule_with_a_tight_domain() -> None:
    ds, truth, _, _ = _frame("paper-clean", 3)
    pose = truth.frame_pose[3]
    lo, hi = pose - 0.002, pose + 0.002
    ids, uv = ds.detections[3]
    a = associate(ds.camera, ds.landmarks, ds.bounds, uv[::-1], lo, hi)
    assert a.method == "boxes" and a.n_solves == 0
    assert np.array_equal(ds.landmark_ids[a.landmarks], ids[::-1][a.index])
    # a stray detection far from every landmark is outside every box
    stray = np.vstack([uv, [[5.0, 470.0]]])
    a = associate(ds.camera, ds.landmarks, ds.bounds, stray, lo, hi)
    assert a.n_outside == 1 and len(a.index) == len(uv)


def test_association_of_two_detections_in_one_box_is_ambiguous() -> None:
    cam = PAPER_CAMERA
    lm = np.array([[4.0, 0.0, 0.1]])
    pose = np.array([0.0, 0.0, 0.15, 0.0, 0.0, 0.0])
    uv0 = cam.project(pose, lm)[0]
    bounds = Bounds(4.5, 0.001, 0.001, 0.002, 0.1, 0.005)
    uv = np.array([uv0 + [1.0, 0.0], uv0 - [1.0, 0.0]])
    a = associate(cam, lm, bounds, uv, pose - 1e-3, pose + 1e-3)
    # no injective assignment of two detections to one landmark: box rule, nothing assigned
    assert len(a.index) == 0 and a.method == "inconsistent"
    assert a.n_ambiguous == 2
