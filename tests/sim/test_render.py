"""Renderer: distortion inverse, determinism, truth, the images folder, the CLI flag."""

from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from ivpose.cli import app
from ivpose.io.dataset import load_dataset
from ivpose.io.images import INDEX_HEADER
from ivpose.model.camera import normalized_to_pixels, pixels_to_normalized
from ivpose.sim.render import RenderConfig, Renderer, Scene, true_landmarks, write_flight_images
from ivpose.sim.simulate import DISTORTED_CAMERA, PAPER_CAMERA, PAPER_LANDMARKS, simulate

POSE0 = np.array([0.0, 0.0, 0.15, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def paper_renderer() -> Renderer:
    return Renderer(PAPER_CAMERA, Scene(np.array(PAPER_LANDMARKS), seed=3), seed=3)


def test_undistort_inverts_the_spec_model() -> None:
    cam = DISTORTED_CAMERA
    uu, vv = np.meshgrid(np.arange(-0.5, cam.width, 5.0), np.arange(-0.5, cam.height, 5.0))
    uv = np.column_stack([uu.ravel(), vv.ravel()])
    back = normalized_to_pixels(cam, pixels_to_normalized(cam, uv))
    assert np.abs(back - uv).max() < 1e-9
    # and the forward model is the camera's (cv2.projectPoints convention)
    ab = pixels_to_normalized(cam, uv[:50])
    pts = np.column_stack([ab, np.ones(len(ab))])
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.K, cam.distortion)
    assert np.abs(ref.reshape(-1, 2) - uv[:50]).max() < 1e-6


def test_scene_squares_face_the_start() -> None:
    scene = Scene(np.array(PAPER_LANDMARKS))
    corners = scene.square_corners()
    assert corners.shape == (6, 4, 3)
    for k, p in enumerate(PAPER_LANDMARKS):
        c = corners[k]
        assert np.allclose(c.mean(axis=0), np.array(p) + 1e-4 * scene.normals[k], atol=1e-9)
        sides = np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1)
        assert np.allclose(sides, 0.20)
        to_start = -np.array([p[0], p[1], 0.0])
        assert np.dot(scene.normals[k], to_start / np.linalg.norm(to_start)) > 0.999


def test_render_is_deterministic_and_seeded(paper_renderer) -> None:
    a, truth = paper_renderer.render(POSE0, t=0.5, frame=7)
    b, _ = paper_renderer.render(POSE0, t=0.5, frame=7)
    c, _ = paper_renderer.render(POSE0, t=0.5, frame=8)
    assert a.shape == (480, 640) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)  # noise is per frame
    other = Renderer(PAPER_CAMERA, Scene(np.array(PAPER_LANDMARKS), seed=4), seed=4)
    assert not np.array_equal(a, other.render(POSE0, t=0.5, frame=7)[0])
    assert np.allclose(truth.uv, PAPER_CAMERA.project(POSE0, np.array(PAPER_LANDMARKS)))


def test_squares_are_bright_where_the_truth_says(paper_renderer) -> None:
    quiet = Renderer(
        PAPER_CAMERA,
        paper_renderer.scene,
        RenderConfig(shake_prob=0.0, exposure_amplitude=0.0, exposure_jitter=0.0),
    )
    img, truth = quiet.render(POSE0)
    background = np.median(img)
    assert truth.visible.sum() >= 5
    for k in np.flatnonzero(truth.visible):
        u, v = np.round(truth.uv[k]).astype(int)
        if k == 3:  # landmark 4 is behind landmark 1's stand from the start
            continue
        assert img[v, u] > background + 60


def test_distorted_render_and_empty_scene() -> None:
    r = Renderer(DISTORTED_CAMERA, Scene(np.array(PAPER_LANDMARKS)), seed=1)
    img, truth = r.render(POSE0)
    assert img.shape == (480, 752)
    assert r.cw > DISTORTED_CAMERA.width  # the pinhole canvas covers the undistorted sensor
    empty = Renderer(PAPER_CAMERA, Scene(np.zeros((0, 3))), seed=1)
    img, truth = empty.render(POSE0)
    assert img.shape == (480, 640) and truth.uv.shape == (0, 2)


def test_flight_images_folder(tmp_path) -> None:
    ds = simulate("paper-clean", seed=2, duration=0.5)
    n = write_flight_images(ds, tmp_path / "images", seed=2)
    assert n == ds.n_frames
    with open(tmp_path / "images" / "index.csv") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == INDEX_HEADER
    assert [int(r[0]) for r in rows[1:]] == ds.frame_ids.tolist()
    assert [r[1] for r in rows[1:]] == [ds.frame_text(i) for i in range(ds.n_frames)]
    first = (tmp_path / "images" / rows[1][2]).read_bytes()
    write_flight_images(ds, tmp_path / "images", seed=2)  # replaced, same bytes
    assert (tmp_path / "images" / rows[1][2]).read_bytes() == first
    assert not list(tmp_path.glob(".images*"))  # no temporary folder left
    assert np.allclose(true_landmarks(ds), np.array(PAPER_LANDMARKS))


def test_cli_simulate_images_flag(tmp_path) -> None:
    runner = CliRunner()
    plain = tmp_path / "plain"
    res = runner.invoke(app, ["simulate", "paper-clean", "--out", str(plain), "--duration", "0.3"])
    assert res.exit_code == 0, res.output
    assert not (plain / "images").exists()  # unchanged without the flag
    out = tmp_path / "with"
    res = runner.invoke(
        app, ["simulate", "paper-clean", "--out", str(out), "--duration", "0.3", "--images"]
    )
    assert res.exit_code == 0, res.output
    ds = load_dataset(out)
    assert len(list((out / "images").glob("*.png"))) == ds.n_frames
    assert (out / "images" / "index.csv").is_file()
    # the dataset itself is the same as without the flag
    for name in ("frames.csv", "detections.csv", "velocity.csv"):
        assert (out / name).read_text() == (plain / name).read_text()
