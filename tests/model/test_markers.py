"""Marker geometry: corner order and ids, orientation checks, the dictionary table."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ivpose.model.markers import (
    DICTIONARIES,
    Marker,
    MarkerSet,
    corner_id,
    marker_axes,
)


def test_dictionary_table_matches_cv2_aruco() -> None:
    for name, n_ids in DICTIONARIES.items():
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
        assert d.bytesList.shape[0] == n_ids, name


def test_corners_in_aruco_order_on_a_wall_facing_minus_x() -> None:
    # a marker on a wall at x = 4, read from the origin: looking along +x with z up,
    # the viewer's right is -y
    m = Marker(7, np.array([4.0, 0.0, 1.0]), np.array([-1.0, 0.0, 0.0]), np.array([0, 0, 1.0]))
    c = m.corners(0.2)
    expected = np.array(
        [[4.0, 0.1, 1.1], [4.0, -0.1, 1.1], [4.0, -0.1, 0.9], [4.0, 0.1, 0.9]]
    )  # top left, top right, bottom right, bottom left as seen by that viewer
    assert np.allclose(c, expected)
    axes = marker_axes(m.normal, m.up)
    assert np.allclose(axes @ axes.T, np.eye(3)) and np.isclose(np.linalg.det(axes), 1.0)


def test_up_is_projected_into_the_plane_and_sides_are_exact() -> None:
    m = Marker(1, np.zeros(3), np.array([0.0, -2.0, 0.0]), np.array([0.3, 0.5, 1.0]))
    c = m.corners(0.25)
    sides = np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1)
    assert np.allclose(sides, 0.25)
    assert np.allclose(c[:, 1], 0.0)  # all in the plane y = 0
    assert np.allclose(c.mean(axis=0), 0.0)


@pytest.mark.parametrize(
    "normal, up", [([0, 0, 0], [0, 0, 1]), ([0, 0, 1], [0, 0, 2]), ([1, 0, 0], [0, 0, 0])]
)
def test_degenerate_orientation_is_refused(normal, up) -> None:
    with pytest.raises(ValueError, match="normal|up"):
        marker_axes(np.array(normal, float), np.array(up, float))


def test_corner_ids_and_points_follow_the_markers() -> None:
    ms = MarkerSet(
        "DICT_4X4_50",
        0.2,
        0.001,
        (
            Marker(3, np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 0, 1.0])),
            Marker(12, np.ones(3), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])),
        ),
    )
    assert ms.corner_ids().tolist() == [3000, 3001, 3002, 3003, 12000, 12001, 12002, 12003]
    assert corner_id(12, 2) == 12002
    pts = ms.corner_points()
    assert pts.shape == (8, 3)
    assert np.allclose(pts[4:].mean(axis=0), 1.0)
