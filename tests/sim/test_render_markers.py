"""Simulated and rendered fiducial markers: cv2.aruco reads them, corners within the bound."""

from __future__ import annotations

import numpy as np
import pytest

from ivpose.sim.render import Renderer, Scene, true_marker_set
from ivpose.sim.simulate import MARKER_KINDS, simulate, simulate_with_truth
from ivpose.vision.markers import detect_markers, marker_detector


@pytest.mark.parametrize("kind", sorted(MARKER_KINDS))
def test_simulated_marker_dataset_is_within_its_bounds(kind: str) -> None:
    ds, truth = simulate_with_truth("paper-clean", seed=3, duration=3.0, markers=kind)
    assert ds.markers.dictionary == MARKER_KINDS[kind]
    true = true_marker_set(ds)
    err = np.abs(ds.markers.corner_points() - true.corner_points())
    assert 0 < err.max() <= 0.8 * ds.markers.geometry_bound
    assert np.array_equal(truth.landmarks, true.corner_points())
    for (ids, _), e in zip(ds.detections, truth.uv_error, strict=True):
        assert len(ids) % 4 == 0
        assert np.all(ids.reshape(-1, 4) % 1000 == np.arange(4))  # whole markers, in order
        assert np.all(np.abs(e) < 0.9 * ds.bounds.pixel)
    assert sum(len(ids) for ids, _ in ds.detections) >= 4 * 4 * ds.n_frames


def test_unknown_marker_kind_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown marker kind 'qr'"):
        simulate("paper-clean", duration=1.0, markers="qr")


@pytest.mark.parametrize("kind", sorted(MARKER_KINDS))
def test_rendered_markers_are_read_with_their_ids_and_corners(kind: str) -> None:
    ds = simulate("paper-clean", seed=5, duration=30.0, markers=kind)
    markers = true_marker_set(ds)
    renderer = Renderer(ds.camera, Scene.of_markers(markers, seed=5), seed=5)
    detector = marker_detector(markers.dictionary)
    t_end = float(ds.groundtruth[-1, 0])
    n_visible = n_found = 0
    errors = []
    for i in range(0, ds.n_frames, 12):  # ground, take-off, lateral move, yaw
        t = float(ds.frame_t[i])
        image, truth = renderer.render(
            ds.truth_at(t), t, i, lambda s: ds.truth_at(min(max(s, 0.0), t_end))
        )
        found = detect_markers(image, detector)
        visible = {m.id for j, m in enumerate(markers.markers) if truth.visible[4 * j]}
        assert set(found.ids.tolist()) <= visible, (i, found.ids, visible)
        n_visible += len(visible)
        n_found += len(found.ids)
        for mid, corners in zip(found.ids.tolist(), found.corners, strict=True):
            j = mid - 1
            errors.append(np.abs(corners - truth.uv[4 * j : 4 * j + 4]).max(axis=1))
    e = np.concatenate(errors)
    assert n_found >= 0.75 * n_visible
    assert np.median(e) < 0.6
    assert np.quantile(e, 0.98) < 0.6 * ds.bounds.pixel
    assert e.max() <= ds.bounds.pixel


def test_blank_and_square_scenes_have_no_markers() -> None:
    ds = simulate("paper-clean", seed=5, duration=1.0)
    renderer = Renderer(ds.camera, Scene(ds.landmarks, seed=5), seed=5)
    image, _ = renderer.render(ds.truth_at(0.0), 0.0, 0)
    for name in ("DICT_4X4_50", "DICT_APRILTAG_36h11"):
        detector = marker_detector(name)
        assert len(detect_markers(image, detector).ids) == 0
        assert len(detect_markers(np.zeros_like(image), detector).ids) == 0
