"""Fiducial markers (ArUco, AprilTag) as landmarks: four corners with derived ids.

A square marker of side ``side`` (the outer edge of its black border) lies in
the plane through ``centre`` with unit ``normal`` (pointing out of the printed
face, toward a camera that can read it). ``up`` gives the direction of the
top edge of the marker's canonical image; only its component in the marker
plane is used. The marker frame is ``x = right = up × normal``, ``y = up``,
``z = normal`` (right-handed), and its corners are, in the order in which
``cv2.aruco`` returns them (clockwise in the image, from the top left)::

    0: centre + side/2 (-x + y)     1: centre + side/2 (+x + y)
    3: centre + side/2 (-x - y)     2: centre + side/2 (+x - y)

Corner ``k`` of marker ``m`` is the landmark :func:`corner_id` ``(m, k) =
1000 m + k``. Each corner is an ordinary point landmark: its detection is a
pixel box, its world position a box of ``± bounds.landmark``, which must
cover the marker's geometry error ``geometry_bound`` (docs/dataset-format.md,
"Fiducial markers").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Landmark id of corner ``k`` of marker ``m``: ``CORNER_ID_FACTOR * m + k``.
CORNER_ID_FACTOR = 1000
#: Corners per marker, in ``cv2.aruco`` order (top left, top right, bottom right, bottom left).
N_CORNERS = 4
#: The ``cv2.aruco`` predefined dictionaries and their number of marker ids.
DICTIONARIES: dict[str, int] = {
    "DICT_4X4_50": 50,
    "DICT_4X4_100": 100,
    "DICT_4X4_250": 250,
    "DICT_4X4_1000": 1000,
    "DICT_5X5_50": 50,
    "DICT_5X5_100": 100,
    "DICT_5X5_250": 250,
    "DICT_5X5_1000": 1000,
    "DICT_6X6_50": 50,
    "DICT_6X6_100": 100,
    "DICT_6X6_250": 250,
    "DICT_6X6_1000": 1000,
    "DICT_7X7_50": 50,
    "DICT_7X7_100": 100,
    "DICT_7X7_250": 250,
    "DICT_7X7_1000": 1000,
    "DICT_ARUCO_ORIGINAL": 1024,
    "DICT_APRILTAG_16h5": 30,
    "DICT_APRILTAG_25h9": 35,
    "DICT_APRILTAG_36h10": 2320,
    "DICT_APRILTAG_36h11": 587,
    "DICT_ARUCO_MIP_36h12": 250,
}
#: Smallest sine of the angle between ``normal`` and ``up`` (about 5.7 degrees).
MIN_UP_SINE = 0.1
_CORNER_SIGNS = np.array([[-1.0, 1.0], [1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]])


def corner_id(marker_id: int, k: int) -> int:
    """Landmark id of corner ``k`` (0..3) of marker ``marker_id``."""
    return CORNER_ID_FACTOR * int(marker_id) + int(k)


def marker_axes(normal: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rows ``x (right), y (up), z (normal)`` of the marker frame, orthonormal.

    Raises
    ------
    ValueError
        If ``normal`` is zero or ``up`` is (nearly) parallel to it.
    """
    n = np.asarray(normal, float).reshape(3)
    u = np.asarray(up, float).reshape(3)
    n_len = float(np.linalg.norm(n))
    if not n_len > 0.0:
        raise ValueError("normal is the zero vector")
    n = n / n_len
    u_len = float(np.linalg.norm(u))
    u_plane = u - np.dot(u, n) * n
    if not u_len > 0.0 or np.linalg.norm(u_plane) < MIN_UP_SINE * u_len:
        raise ValueError("up is zero or (nearly) parallel to normal: it must lie in the plane")
    y = u_plane / np.linalg.norm(u_plane)
    return np.array([np.cross(y, n), y, n])


@dataclass(frozen=True)
class Marker:
    """One marker: id, centre (m) and orientation (``normal``, ``up``, as given)."""

    id: int
    centre: np.ndarray
    normal: np.ndarray
    up: np.ndarray

    def corners(self, side: float) -> np.ndarray:
        """``(4, 3)`` world corners in ``cv2.aruco`` order."""
        axes = marker_axes(self.normal, self.up)
        half = 0.5 * float(side)
        offsets = half * (_CORNER_SIGNS[:, :1] * axes[0] + _CORNER_SIGNS[:, 1:] * axes[1])
        return np.asarray(self.centre, float).reshape(1, 3) + offsets


@dataclass(frozen=True)
class MarkerSet:
    """The markers of a dataset (the ``markers:`` section of ``dataset.yaml``).

    Attributes
    ----------
    dictionary : str
        A key of :data:`DICTIONARIES` (``cv2.aruco`` name).
    side : float
        Side of every marker (m), outer edge of the black border.
    geometry_bound : float
        Bound (m) on each world coordinate of each true corner around the
        nominal corner derived here (print scale, flatness, mounting position
        and angle); at most ``bounds.landmark``.
    markers : tuple of Marker
        Unique ids.
    """

    dictionary: str
    side: float
    geometry_bound: float
    markers: tuple[Marker, ...]

    @property
    def ids(self) -> np.ndarray:
        """Marker ids ``(M,)``."""
        return np.array([m.id for m in self.markers], np.int64)

    def corner_ids(self) -> np.ndarray:
        """Landmark ids ``(4M,)`` of the corners, marker by marker."""
        return np.array(
            [corner_id(m.id, k) for m in self.markers for k in range(N_CORNERS)], np.int64
        )

    def corner_points(self) -> np.ndarray:
        """World positions ``(4M, 3)`` of the corners, in :meth:`corner_ids` order."""
        if not self.markers:
            return np.zeros((0, 3))
        return np.concatenate([m.corners(self.side) for m in self.markers])
