"""Synthetic camera frames of a simulated flight (no 3-D engine).

``ivpose simulate SCENARIO --out DIR --images`` writes, next to the dataset,
``DIR/images/000123.png`` (8-bit grey PNG, one per frame) and
``DIR/images/index.csv`` (``frame,t,file``; ``t`` is the text of
``frames.csv``). The images are a deterministic function of the dataset and
the seed.

The scene
---------
* A room (floor, ceiling, four walls: :data:`ROOM`) with procedural
  textures: floor tiles with grout and value noise, wall panels with noise
  and a few grey posters (distractors: rectangles, but never as bright as a
  landmark square), a darker ceiling. Lighting: ambient plus a soft fall-off
  around one ceiling lamp (:data:`LIGHT`).
* One cube per landmark (side :data:`CUBE_SIZE`), on a thin stand down to
  the floor when it floats. The landmark is the centre of a white
  :data:`SQUARE_SIZE` square on one vertical face; that face looks
  horizontally at the start position (:data:`ivpose.sim.simulate.FACING`, the paper's room
  layout). Cube faces are darker grey, shaded by the lamp.
* With fiducial markers (:meth:`Scene.of_markers`) each cube carries one
  marker instead of its square: the ``cv2.aruco`` pattern on a white quiet
  zone, painted through the homography of its projected corners
  (:func:`_paint_marker`); the landmarks are the marker corners.

Rendering
---------
1. **Background** by ray casting: for every pixel of a pinhole canvas, the
   viewing ray is intersected with the room box (the camera is inside it,
   so the exit plane is the nearest positive crossing) and the texture is
   sampled there. Three mipmap levels (1, 4, 16 cm texels) are blended by
   the pixel footprint against aliasing at grazing angles.
2. **Objects** are convex polygons (back-face culled cube faces, stand
   faces, squares) clipped at a near plane, projected with the pinhole
   model onto a 2x super-sampled canvas and painted back to front: objects
   by decreasing distance, inside an object faces then its square
   (``cv2.fillConvexPoly`` anti-aliased with 1/16 px vertices; squares are
   shrunk by the measured 0.72 canvas-pixel dilation of OpenCV's AA fill so
   that their edges land where the geometry says). The canvas is then
   averaged down to 1x (``INTER_AREA``).
3. **Distortion**: the pinhole canvas is resampled into the distorted image
   with an inverse map (for every distorted pixel, its undistorted
   normalized coordinates by Newton's method on the spec's Brown-Conrady
   model, then ``cv2.remap``), the ``initUndistortRectifyMap`` approach. The
   canvas is made large enough to cover the undistorted image of the whole
   sensor. Without distortion the canvas is the image itself.
4. **Camera effects**: symmetric linear motion blur (the image motion of a
   point 3 m ahead during a 20 ms exposure, plus a random shake in 8 % of
   the frames; a symmetric kernel does not move a square's centre),
   vignetting, a slowly varying exposure gain with per-frame jitter, then
   read + shot noise and 8-bit quantization (bright squares may saturate).

The true pixel of a landmark in a frame is exactly
``camera.project(true_pose, true_landmark)`` (the spec's model), which is
what :class:`FrameTruth` returns.
"""

from __future__ import annotations

import functools
import math
import os
import shutil
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ivpose.io.images import image_name, write_index
from ivpose.model.camera import (
    Camera,
    euler_zyx_to_matrix,
    pixels_to_normalized,
    undistort_normalized,
)
from ivpose.model.markers import Marker, MarkerSet, marker_axes
from ivpose.sim.simulate import facing_normal

#: Room box ``x0, x1, y0, y1, z0, z1`` (m): floor at z = 0.
ROOM = (-3.0, 9.0, -7.0, 5.0, 0.0, 3.2)
#: Side of the white landmark squares (m), as in the paper.
SQUARE_SIZE = 0.20
#: Side of the cubes carrying the squares (m).
CUBE_SIZE = 0.26
#: Width of the stands under floating cubes (m).
STAND_SIZE = 0.025
#: Ceiling lamp position (m).
LIGHT = np.array([0.5, -1.0, 3.0])
#: Albedo of the squares, of the cubes (range) and of the stands.
SQUARE_ALBEDO = 0.92
CUBE_ALBEDO = (0.22, 0.40)
STAND_ALBEDO = 0.18
#: Radiance 1.0 is this grey level before exposure gain.
GREY_SCALE = 215.0
#: Texture resolution (m per texel).
TEXTURE_RES = 0.01
#: Super-sampling factor of the polygon canvas.
SUPERSAMPLE = 2
#: Dilation of ``cv2.fillConvexPoly`` anti-aliased fill, in canvas pixels (measured).
AA_DILATION = 0.72
NEAR = 0.02
#: White margin around a marker's black border (m each side): the quiet zone detectors need.
MARKER_MARGIN = 0.025
#: Albedo of the black cells of a marker (printed black is not 0).
MARKER_BLACK_ALBEDO = 0.05
#: Texture resolutions of a marker (texels per module), chosen per frame by projected size.
MARKER_TEXELS = (1, 2, 4, 8, 16, 32, 64)
# ----------------------------------------------------------------------------
# Scene
# ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Polygon:
    """A planar convex polygon of the scene (world coordinates)."""

    vertices: np.ndarray  # (k, 3), counter-clockwise seen from the outside
    normal: np.ndarray  # (3,) outward unit normal
    albedo: float
    is_square: bool = False


@dataclass(frozen=True)
class SceneObject:
    """One cube with its stand and its square; drawn as a unit."""

    landmark: int  # index into the landmark list
    centre: np.ndarray  # cube centre (3,)
    faces: tuple[Polygon, ...]
    stand: tuple[Polygon, ...]
    square: Polygon  # the white square, or a marker's white quiet zone
    bottom: float  # z of the cube's bottom face
    marker: MarkerFace | None = None


@dataclass(frozen=True)
class MarkerFace:
    """A marker printed on a cube face: its id, its four world corners, its textures."""

    id: int
    corners: np.ndarray  # (4, 3) in cv2.aruco order: top left, top right, bottom right, bottom left
    textures: tuple[np.ndarray, ...]  # 0/1 float32 images, MARKER_TEXELS texels per module
    modules: int  # cells per side, black border included


def _marker_textures(dictionary: str, marker_id: int) -> tuple[tuple[np.ndarray, ...], int]:
    """The canonical marker image at each resolution of :data:`MARKER_TEXELS` (0 black, 1 white)."""
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    modules = int(d.markerSize) + 2  # one black border cell on each side
    textures = tuple(
        (cv2.aruco.generateImageMarker(d, int(marker_id), modules * k, borderBits=1) / 255.0)
        .astype(np.float32)
        for k in MARKER_TEXELS
    )  # fmt: skip
    return textures, modules


def _box_faces(centre: np.ndarray, axes: np.ndarray, half: np.ndarray, albedo: float):
    """Six outward faces of an oriented box (``axes`` rows: unit x, y, z of the box)."""
    faces = []
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        for sign in (1.0, -1.0):
            n = sign * axes[k]
            c = centre + half[k] * n
            u, v = half[i] * axes[i], half[j] * axes[j]
            quad = np.array([c - u - v, c + u - v, c + u + v, c - u + v])
            if sign < 0:
                quad = quad[::-1]
            faces.append(Polygon(quad, n, albedo))
    return tuple(faces)


@dataclass(frozen=True)
class Scene:
    """Room, cubes and squares of a flight.

    Parameters
    ----------
    landmarks : ndarray (L, 3)
        True square centres (world, m); with ``markers``, the true marker
        corners (:meth:`of_markers`).
    seed : int
        Seeds the cube albedos and the room textures.
    markers : MarkerSet, optional
        True markers, one per cube, printed instead of the white squares.
    """

    landmarks: np.ndarray
    seed: int = 0
    markers: MarkerSet | None = None
    objects: tuple[SceneObject, ...] = field(init=False)
    normals: np.ndarray = field(init=False)

    @classmethod
    def of_markers(cls, markers: MarkerSet, seed: int = 0) -> Scene:
        """A scene of one cube per marker; its landmarks are the marker corners."""
        return cls(markers.corner_points(), seed, markers)

    def _placements(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, Marker | None]]:
        """Per cube: face centre, outward normal, face "up" axis, and its marker if any."""
        z_up = np.array([0.0, 0.0, 1.0])
        if self.markers is None:
            return [(p, facing_normal(p), z_up, None) for p in self.landmarks]
        out = []
        for m in self.markers.markers:
            axes = marker_axes(m.normal, m.up)
            out.append((np.asarray(m.centre, float), axes[2], axes[1], m))
        return out

    def __post_init__(self) -> None:
        lm = np.asarray(self.landmarks, float).reshape(-1, 3)
        object.__setattr__(self, "landmarks", lm)
        placements = self._placements()
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 101]))
        albedo = rng.uniform(*CUBE_ALBEDO, len(placements))
        objs, normals = [], []
        for k, (p, n, z_up, marker) in enumerate(placements):
            e = np.cross(z_up, n)
            axes = np.array([n, e, z_up])
            h = CUBE_SIZE / 2.0
            centre = p - h * n
            faces = _box_faces(centre, axes, np.full(3, h), float(albedo[k]))
            q = SQUARE_SIZE / 2.0
            face = None
            if marker is not None:
                q = self.markers.side / 2.0 + MARKER_MARGIN
                textures, modules = _marker_textures(self.markers.dictionary, marker.id)
                printed = marker.corners(self.markers.side) + 2e-4 * n  # on the quiet zone
                face = MarkerFace(marker.id, printed, textures, modules)
            sq = p + 1e-4 * n  # a tenth of a millimetre proud of the face
            corners = np.array(
                [sq - q * e - q * z_up, sq + q * e - q * z_up, sq + q * e + q * z_up]
                + [sq - q * e + q * z_up]
            )
            square = Polygon(corners, n, SQUARE_ALBEDO, is_square=True)
            bottom = centre[2] - h
            stand: tuple[Polygon, ...] = ()
            if bottom > 0.01:
                sc = np.array([centre[0], centre[1], bottom / 2.0])
                half = np.array([STAND_SIZE / 2, STAND_SIZE / 2, bottom / 2.0])
                stand = _box_faces(sc, axes, half, STAND_ALBEDO)
            objs.append(SceneObject(k, centre, faces, stand, square, bottom, face))
            normals.append(n)
        object.__setattr__(self, "objects", tuple(objs))
        object.__setattr__(self, "normals", np.array(normals).reshape(-1, 3))

    def square_corners(self) -> np.ndarray:
        """``(n, 4, 3)`` corners of each cube's square (or marker), in cyclic order."""
        if self.markers is not None:
            return np.array([o.marker.corners for o in self.objects]).reshape(-1, 4, 3)
        return np.array([o.square.vertices for o in self.objects]).reshape(-1, 4, 3)


# ----------------------------------------------------------------------------
# Textures
# ----------------------------------------------------------------------------


def _value_noise(rng: np.random.Generator, shape: tuple[int, int], cell_px: float) -> np.ndarray:
    """Smooth noise in [-1, 1] with features of about ``cell_px`` texels."""
    gh = max(2, int(math.ceil(shape[0] / cell_px)) + 1)
    gw = max(2, int(math.ceil(shape[1] / cell_px)) + 1)
    grid = rng.uniform(-1.0, 1.0, (gh, gw)).astype(np.float32)
    return cv2.resize(grid, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)


def _noise(rng, shape, octaves=((80.0, 0.5), (25.0, 0.3), (6.0, 0.2))) -> np.ndarray:
    return sum(w * _value_noise(rng, shape, c) for c, w in octaves)


def _floor_texture(rng, h: int, w: int) -> np.ndarray:
    tile = int(0.6 / TEXTURE_RES)
    yy, xx = np.arange(h)[:, None], np.arange(w)[None, :]
    checker = ((yy // tile + xx // tile) % 2).astype(np.float32)
    tex = 0.30 + 0.07 * checker + 0.05 * _noise(rng, (h, w))
    grout = (yy % tile < 2) | (xx % tile < 2)
    tex[grout] = 0.15
    return tex


def _wall_texture(rng, h: int, w: int) -> np.ndarray:
    tex = 0.42 + 0.06 * _noise(rng, (h, w))
    panel = int(1.2 / TEXTURE_RES)
    tex[:, (np.arange(w) % panel) < 2] = 0.25
    skirting = int(0.12 / TEXTURE_RES)
    tex[h - skirting :, :] = 0.2  # row 0 is the top of the wall
    for _ in range(3):  # grey posters: quadrilaterals, but dimmer than any square
        ph, pw = (int(rng.uniform(0.3, 0.9) / TEXTURE_RES) for _ in range(2))
        r0 = int(rng.uniform(0.4, 1.6) / TEXTURE_RES)
        c0 = int(rng.uniform(0, w - pw))
        tex[r0 : r0 + ph, c0 : c0 + pw] = rng.uniform(0.5, 0.58)
    return tex


class _Room:
    """Texture atlas of the six room planes with footprint-selected blur levels."""

    LEVELS = (1, 4, 16)  # texels of level 0 per texel of each level (mipmap)

    def __init__(self, seed: int):
        rng = np.random.default_rng(np.random.SeedSequence([seed, 202]))
        x0, x1, y0, y1, z0, z1 = ROOM
        self.box = np.array(ROOM)
        nx, ny, nz = (int(round(d / TEXTURE_RES)) for d in (x1 - x0, y1 - y0, z1 - z0))
        w = max(nx, ny)
        # planes: 0 floor, 1 ceiling (x, y); 2 wall x0, 3 wall x1 (y, z); 4 wall y0, 5 y1 (x, z)
        blocks = [
            _floor_texture(rng, ny, nx),
            0.22 + 0.03 * _noise(rng, (ny, nx)),
            _wall_texture(rng, nz, ny),
            _wall_texture(rng, nz, ny),
            _wall_texture(rng, nz, nx),
            _wall_texture(rng, nz, nx),
        ]
        self.offsets = []
        rows = 0
        for b in blocks:
            self.offsets.append(rows)
            rows += b.shape[0] + 16
        rows += (-rows) % 16
        atlas = np.zeros((rows, w + 16 + (-(w + 16)) % 16), np.float32)
        for b, off in zip(blocks, self.offsets, strict=True):
            atlas[off : off + b.shape[0], : b.shape[1]] = b
        self.levels = [
            cv2.resize(
                atlas, (atlas.shape[1] // f, atlas.shape[0] // f), interpolation=cv2.INTER_AREA
            )
            if f > 1
            else atlas
            for f in self.LEVELS
        ]
        self.n = (nx, ny, nz)

    def shade(
        self,
        c_w: np.ndarray,
        d: tuple[np.ndarray, np.ndarray, np.ndarray],
        norm2: np.ndarray,
        focal: float,
    ) -> np.ndarray:
        """Radiance of the room along rays ``c_w + s d`` (``d``: x, y, z images, float32).

        ``norm2`` is ``|d|^2`` per pixel and ``focal`` the focal length in
        pixels (for the footprint of a pixel on the hit plane).
        """
        x0, x1, y0, y1, z0, z1 = self.box
        big = np.float32(1e30)
        with np.errstate(divide="ignore", invalid="ignore"):
            s_axes = []
            for k, (lo, hi) in enumerate(((x0, x1), (y0, y1), (z0, z1))):
                dk = d[k]
                sk = np.where(dk > 0, (hi - c_w[k]) / dk, (lo - c_w[k]) / dk)
                s_axes.append(np.where(np.abs(dk) > 1e-12, sk, big).astype(np.float32))
        sx, sy, sz = s_axes
        on_x = (sx <= sy) & (sx <= sz)
        on_y = ~on_x & (sy <= sz)
        on_z = ~on_x & ~on_y
        s = np.minimum(np.minimum(sx, sy), sz)
        hx = c_w[0] + s * d[0]
        hy = c_w[1] + s * d[1]
        hz = c_w[2] + s * d[2]
        inv = np.float32(1.0 / TEXTURE_RES)
        off = self.offsets
        # plane blocks as in __init__
        col = np.where(on_x, (hy - y0) * inv, (hx - x0) * inv).astype(np.float32)
        row_wall = (z1 - hz) * inv
        row = np.where(on_z, (hy - y0) * inv, row_wall)
        row += np.where(
            on_z,
            np.where(d[2] > 0, off[1], off[0]),
            np.where(on_x, np.where(d[0] > 0, off[3], off[2]), np.where(d[1] > 0, off[5], off[4])),
        )
        row = row.astype(np.float32)
        d_axis = np.abs(np.where(on_x, d[0], np.where(on_y, d[1], d[2])))
        # footprint of a pixel in texels: distance x pixel angle / cos(incidence)
        fp = s * norm2 / (np.maximum(d_axis, 0.05 * np.sqrt(norm2)) * focal) * inv
        samples = [
            cv2.remap(
                lv, (col + 0.5) / f - 0.5, (row + 0.5) / f - 0.5, cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REFLECT,
            )
            for lv, f in zip(self.levels, self.LEVELS, strict=True)
        ]  # fmt: skip
        # blend levels by footprint: < 1.5 texel -> level 0, ~4 -> level 1, > 16 -> level 2
        w1 = np.clip((fp - 1.5) / 2.5, 0.0, 1.0)
        w2 = np.clip((fp - 4.0) / 12.0, 0.0, 1.0)
        tex = samples[0] + w1 * (samples[1] - samples[0] + w2 * (samples[2] - samples[1]))
        dist2 = (hx - LIGHT[0]) ** 2 + (hy - LIGHT[1]) ** 2 + (hz - LIGHT[2]) ** 2
        light = 0.55 + 0.65 / (1.0 + dist2 / 16.0)
        return (tex * light).astype(np.float32)


@functools.lru_cache(maxsize=4)
def _room(seed: int) -> _Room:
    """Room textures of a seed (shared by the renderers of that seed; read-only)."""
    return _Room(seed)


# ----------------------------------------------------------------------------
# Renderer
# ----------------------------------------------------------------------------


@dataclass(frozen=True)
class RenderConfig:
    """Camera effects (set a field to 0 to switch it off).

    Attributes
    ----------
    exposure_time : float
        Exposure duration (s) for the motion blur of the real motion.
    shake_prob : float
        Probability of an extra random blur (hand-shake like) in a frame.
    shake_px : tuple
        Range of the length of that extra blur (px).
    exposure_amplitude : float
        Amplitude of the log exposure gain (slow sinusoids).
    exposure_jitter : float
        Per-frame standard deviation of the log gain.
    read_noise : float
        Read noise standard deviation (grey levels).
    shot_noise : float
        Shot noise variance per grey level.
    vignetting : float
        Relative darkening at the image corners.
    """

    exposure_time: float = 0.02
    shake_prob: float = 0.08
    shake_px: tuple[float, float] = (3.0, 8.0)
    exposure_amplitude: float = 0.18
    exposure_jitter: float = 0.02
    read_noise: float = 2.0
    shot_noise: float = 0.04
    vignetting: float = 0.22


@dataclass
class FrameTruth:
    """What the renderer knows about one frame.

    Attributes
    ----------
    pose : ndarray (6,)
        True pose at the frame time.
    uv : ndarray (L, 2)
        True pixel of every landmark (``camera.project``); NaN behind the camera.
    visible : ndarray (L,) of bool
        The square's four corners are in the image (1 px margin) in front
        of the camera and its face is turned to the camera (occlusion by
        another cube is not checked).
    gain : float
        Exposure gain of the frame.
    blur_px : float
        Length of the motion-blur kernel (px), 0 when none.
    """

    pose: np.ndarray
    uv: np.ndarray
    visible: np.ndarray
    gain: float
    blur_px: float


def _clip_near(p_c: np.ndarray, near: float = NEAR) -> np.ndarray:
    """Sutherland-Hodgman clip of a camera-frame polygon against ``Z >= near``."""
    out = []
    n = len(p_c)
    for i in range(n):
        a, b = p_c[i], p_c[(i + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            s = (near - a[2]) / (b[2] - a[2])
            out.append(a + s * (b - a))
    return np.array(out).reshape(-1, 3)


def _shrink(poly: np.ndarray, d: float) -> np.ndarray:
    """Offset a convex 2-D polygon inward by ``d`` (each edge moved along its normal)."""
    n = len(poly)
    area = 0.5 * np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    if abs(area) < 1e-9 or n < 3:
        return poly
    s = 1.0 if area > 0 else -1.0
    edges = np.roll(poly, -1, axis=0) - poly
    length = np.linalg.norm(edges, axis=1)
    if np.any(length < 1e-9):
        return poly
    normals = s * np.column_stack([-edges[:, 1], edges[:, 0]]) / length[:, None]
    base = poly + d * normals
    out = np.empty_like(poly)
    for i in range(n):
        p1, e1 = base[i - 1], edges[i - 1]
        p2, e2 = base[i], edges[i]
        m = np.array([[e1[0], -e2[0]], [e1[1], -e2[1]]])
        if abs(np.linalg.det(m)) < 1e-12:
            out[i] = poly[i]
            continue
        st = np.linalg.solve(m, p2 - p1)
        out[i] = p1 + st[0] * e1
    return out


def _line_kernel(vec: np.ndarray) -> np.ndarray:
    """Normalized, centre-symmetric line kernel of extent ``vec`` (px)."""
    length = float(np.hypot(*vec))
    size = 2 * int(math.ceil(length / 2.0)) + 3
    k = np.zeros((size, size), np.float32)
    c = (size - 1) / 2.0
    n = max(8, int(4 * length))
    for s in np.linspace(-0.5, 0.5, n):
        x, y = c + s * vec[0], c + s * vec[1]
        x0, y0 = int(math.floor(x)), int(math.floor(y))
        fx, fy = x - x0, y - y0
        k[y0, x0] += (1 - fx) * (1 - fy)
        k[y0, x0 + 1] += fx * (1 - fy)
        k[y0 + 1, x0] += (1 - fx) * fy
        k[y0 + 1, x0 + 1] += fx * fy
    k = 0.5 * (k + k[::-1, ::-1])  # exactly symmetric: no shift of the centre
    return k / k.sum()


def _paint_marker(canvas: np.ndarray, px: np.ndarray, white: float, face: MarkerFace) -> None:
    """Paint a marker's texture into the super-sampled canvas through its homography.

    The texture level is the largest at most as fine as the projected cells
    (magnified 1-2x, so bilinear sampling does not alias); texel centres
    are at integers, so the texture spans ``[-0.5, n - 0.5]`` and its edges
    map exactly onto the projected corners. Coverage is a warped mask of
    ones (0 outside), so the outer edge is anti-aliased like the fill.
    """
    edge = max(float(np.linalg.norm(px[(k + 1) % 4] - px[k])) for k in range(4))
    per_module = edge / face.modules
    level = max([j for j, k in enumerate(MARKER_TEXELS) if k <= per_module], default=0)
    tex = face.textures[level]
    n = tex.shape[0]
    src = np.array([[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]])
    h, w = canvas.shape
    x0, y0 = (max(int(math.floor(px[:, k].min())) - 2, 0) for k in (0, 1))
    x1 = min(int(math.ceil(px[:, 0].max())) + 3, w)
    y1 = min(int(math.ceil(px[:, 1].max())) + 3, h)
    if x1 <= x0 or y1 <= y0:
        return
    H = cv2.getPerspectiveTransform(src.astype(np.float32), (px - [x0, y0]).astype(np.float32))
    size = (x1 - x0, y1 - y0)
    value = cv2.warpPerspective(tex, H, size, flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_REPLICATE)  # fmt: skip
    alpha = cv2.warpPerspective(np.ones_like(tex), H, size, flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)  # fmt: skip
    black = white * MARKER_BLACK_ALBEDO / SQUARE_ALBEDO
    grey = black + (white - black) * value
    roi = canvas[y0:y1, x0:x1].astype(np.float32)
    canvas[y0:y1, x0:x1] = np.clip(np.round(roi + alpha * (grey - roi)), 0, 255).astype(np.uint8)


class Renderer:
    """Renders the scene seen by ``camera`` from a pose.

    Parameters
    ----------
    camera : Camera
    scene : Scene
    config : RenderConfig, optional
    seed : int
        Seeds the per-frame noise, exposure and shake.
    """

    def __init__(
        self, camera: Camera, scene: Scene, config: RenderConfig | None = None, seed: int = 0
    ):
        self.camera = camera
        self.scene = scene
        self.config = config or RenderConfig()
        self.seed = int(seed)
        self.room = _room(scene.seed)
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 303]))
        self._phases = rng.uniform(0, 2 * np.pi, 3)
        self._setup_canvas()

    def _setup_canvas(self) -> None:
        cam = self.camera
        w, h = cam.width, cam.height
        if cam.has_distortion:
            # undistorted extent of the sensor: sample its border densely
            t = np.linspace(0.0, 1.0, 400)
            u_edge, v_edge = -0.5 + t * w, -0.5 + t * h
            border = np.concatenate(
                [
                    np.column_stack([np.full_like(v_edge, -0.5), v_edge]),
                    np.column_stack([np.full_like(v_edge, w - 0.5), v_edge]),
                    np.column_stack([u_edge, np.full_like(u_edge, -0.5)]),
                    np.column_stack([u_edge, np.full_like(u_edge, h - 0.5)]),
                ]
            )
            ab = pixels_to_normalized(cam, border)
            margin = 4.0
            u_lo = cam.fx * ab[:, 0].min() - margin
            u_hi = cam.fx * ab[:, 0].max() + margin
            v_lo = cam.fy * ab[:, 1].min() - margin
            v_hi = cam.fy * ab[:, 1].max() + margin
            self.cw = int(math.ceil(u_hi - u_lo))
            self.ch = int(math.ceil(v_hi - v_lo))
            self.ccx, self.ccy = -u_lo, -v_lo
            uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
            a, b = undistort_normalized(cam, (uu - cam.cx) / cam.fx, (vv - cam.cy) / cam.fy)
            self.map_x = (cam.fx * a + self.ccx).astype(np.float32)
            self.map_y = (cam.fy * b + self.ccy).astype(np.float32)
        else:
            self.cw, self.ch = w, h
            self.ccx, self.ccy = cam.cx, cam.cy
            self.map_x = self.map_y = None
        uu, vv = np.meshgrid(np.arange(self.cw, dtype=float), np.arange(self.ch, dtype=float))
        self.ray_a = ((uu - self.ccx) / cam.fx).astype(np.float32)
        self.ray_b = ((vv - self.ccy) / cam.fy).astype(np.float32)
        self.ray_n2 = (self.ray_a**2 + self.ray_b**2 + 1.0).astype(np.float32)
        ru = (np.arange(w) - cam.cx) / max(cam.cx, 1.0)
        rv = (np.arange(h) - cam.cy) / max(cam.cy, 1.0)
        r2 = (ru[None, :] ** 2 + rv[:, None] ** 2) / 2.0
        self.vignette = (1.0 - self.config.vignetting * r2).astype(np.float32)

    # -- pieces ---------------------------------------------------------------

    def _camera_world(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``R_wc`` and the camera centre in W."""
        R_wr = euler_zyx_to_matrix(pose[3], pose[4], pose[5])
        return R_wr @ self.camera.R_rc, R_wr @ self.camera.t_rc + pose[:3]

    def _canvas_px(self, p_c: np.ndarray) -> np.ndarray:
        """Super-sampled canvas pixels of camera-frame points (Z > 0)."""
        s = SUPERSAMPLE
        u = self.camera.fx * p_c[:, 0] / p_c[:, 2] + self.ccx
        v = self.camera.fy * p_c[:, 1] / p_c[:, 2] + self.ccy
        return np.column_stack([s * (u + 0.5) - 0.5, s * (v + 0.5) - 0.5])

    def _polygon_jobs(self, pose: np.ndarray, R_wc: np.ndarray, c_w: np.ndarray):
        """Back to front list of ``(canvas polygon, grey level, marker face or None)``.

        A marker job's polygon is its four printed corners on the canvas and
        its grey level the white level (the black level is derived).
        """
        jobs = []
        order = sorted(self.scene.objects, key=lambda o: -float(np.linalg.norm(o.centre - c_w)))
        for obj in order:
            below = c_w[2] < obj.bottom
            groups = (obj.faces, obj.stand) if below else (obj.stand, obj.faces)
            polys = [p for g in groups for p in g] + [obj.square]
            for poly in polys:
                centre = poly.vertices.mean(axis=0)
                if np.dot(poly.normal, c_w - centre) <= 0.0:
                    continue  # back face
                to_light = LIGHT - centre
                lam = max(0.0, float(np.dot(poly.normal, to_light / np.linalg.norm(to_light))))
                grey = GREY_SCALE * poly.albedo * (0.45 + 0.55 * lam)
                p_c = (poly.vertices - c_w) @ R_wc
                p_c = _clip_near(p_c)
                if len(p_c) < 3:
                    continue
                px = self._canvas_px(p_c)
                if poly.is_square:
                    px = _shrink(px, AA_DILATION)
                jobs.append((px, grey, None))
                if poly.is_square and obj.marker is not None:
                    m_c = (obj.marker.corners - c_w) @ R_wc
                    if np.all(m_c[:, 2] >= NEAR):  # else only its quiet zone (clipped) is drawn
                        jobs.append((self._canvas_px(m_c), grey, obj.marker))
        return jobs

    def exposure_gain(self, t: float, rng: np.random.Generator) -> float:
        """Slowly varying exposure gain with per-frame jitter."""
        cfg = self.config
        ph = self._phases
        log_g = cfg.exposure_amplitude * (
            0.7 * math.sin(2 * math.pi * t / 9.3 + ph[0])
            + 0.3 * math.sin(2 * math.pi * t / 2.9 + ph[1])
        )
        log_g += cfg.exposure_jitter * float(rng.normal())
        return math.exp(log_g)

    # -- the frame --------------------------------------------------------------

    def render(
        self,
        pose: np.ndarray,
        t: float = 0.0,
        frame: int = 0,
        pose_at: Callable[[float], np.ndarray] | None = None,
    ) -> tuple[np.ndarray, FrameTruth]:
        """Render one frame.

        Parameters
        ----------
        pose : ndarray (6,)
            True pose at the frame time.
        t : float
            Frame time (exposure gain, motion blur).
        frame : int
            Frame number (seeds this frame's noise: same seed, same image).
        pose_at : callable, optional
            True pose at any time, for the motion blur of the real motion
            over the exposure (no such blur without it).

        Returns
        -------
        image : ndarray (height, width) uint8
        truth : FrameTruth
        """
        cam, cfg = self.camera, self.config
        pose = np.asarray(pose, float)
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 404, int(frame)]))
        R_wc, c_w = self._camera_world(pose)
        # 1. background at 1x, up-sampled to the super-sampled canvas
        R = R_wc.astype(np.float32)
        d_w = tuple(R[k, 0] * self.ray_a + R[k, 1] * self.ray_b + R[k, 2] for k in range(3))
        bg = self.room.shade(c_w.astype(np.float32), d_w, self.ray_n2, float(cam.fx))
        s = SUPERSAMPLE
        canvas = cv2.resize(
            np.clip(bg * GREY_SCALE, 0, 255).astype(np.uint8),
            (self.cw * s, self.ch * s),
            interpolation=cv2.INTER_LINEAR,
        )
        # 2. polygons, back to front
        for px, grey, marker in self._polygon_jobs(pose, R_wc, c_w):
            if marker is not None:
                _paint_marker(canvas, px, grey, marker)
                continue
            pts = np.round(px * 16.0).astype(np.int64)
            if np.abs(pts).max() >= 2**30:
                pts = np.clip(pts, -(2**30), 2**30)
            cv2.fillConvexPoly(
                canvas, pts.astype(np.int32), int(round(grey)), lineType=cv2.LINE_AA, shift=4
            )
        img = cv2.resize(
            canvas.astype(np.float32), (self.cw, self.ch), interpolation=cv2.INTER_AREA
        )
        # 3. distortion
        if self.map_x is not None:
            img = cv2.remap(img, self.map_x, self.map_y, cv2.INTER_LINEAR, cv2.BORDER_REPLICATE)
        # 4. camera effects
        blur = np.zeros(2)
        if pose_at is not None and cfg.exposure_time > 0:
            ahead = (R_wc @ np.array([0.0, 0.0, 3.0]) + c_w)[None, :]
            half = cfg.exposure_time / 2.0
            p0 = cam.project(pose_at(t - half), ahead)[0]
            p1 = cam.project(pose_at(t + half), ahead)[0]
            if np.all(np.isfinite(p0)) and np.all(np.isfinite(p1)):
                blur += p1 - p0
        if cfg.shake_prob > 0 and rng.random() < cfg.shake_prob:
            ang = rng.uniform(0, np.pi)
            blur += rng.uniform(*cfg.shake_px) * np.array([math.cos(ang), math.sin(ang)])
        blur_px = float(np.hypot(*blur))
        if blur_px >= 1.0:
            img = cv2.filter2D(img, -1, _line_kernel(blur), borderType=cv2.BORDER_REPLICATE)
        else:
            blur_px = 0.0
        gain = self.exposure_gain(t, rng)
        img = img * np.float32(gain) * self.vignette
        sigma = np.sqrt(np.float32(cfg.read_noise**2) + cfg.shot_noise * np.maximum(img, 0.0))
        img += sigma * rng.standard_normal(img.shape, dtype=np.float32)
        image = np.clip(np.round(img), 0, 255).astype(np.uint8)
        return image, self.truth(pose, gain, blur_px)

    def truth(self, pose: np.ndarray, gain: float = 1.0, blur_px: float = 0.0) -> FrameTruth:
        """True pixels and visibility of the squares (or marker corners) from ``pose``."""
        cam = self.camera
        uv = cam.project(pose, self.scene.landmarks)
        corners = self.scene.square_corners()
        L = len(corners)
        c_pix = cam.project(pose, corners.reshape(-1, 3))
        in_img = cam.in_image(c_pix, margin=1.0).reshape(L, 4).all(axis=1)
        p_c = cam.world_to_camera(pose, corners.reshape(-1, 3)).reshape(L, 4, 3)
        front = (p_c[:, :, 2] > NEAR).all(axis=1)
        _, c_w = self._camera_world(pose)
        facing = np.einsum("ij,ij->i", self.scene.normals, c_w - corners.mean(axis=1)) > 0
        visible = in_img & front & facing
        if self.scene.markers is not None:  # one flag per corner landmark
            visible = np.repeat(visible, 4)
        return FrameTruth(pose.copy(), uv, visible, gain, blur_px)


# ----------------------------------------------------------------------------
# A whole flight
# ----------------------------------------------------------------------------


def true_landmarks(ds) -> np.ndarray:
    """True landmark positions of a simulated dataset (``simulation.true_landmarks``).

    Falls back to the dataset's (measured) landmarks for other datasets.
    """
    sim = ds.extras.get("simulation") if isinstance(ds.extras, dict) else None
    if isinstance(sim, dict) and sim.get("true_landmarks"):
        by_id = {int(d["id"]): (d["x"], d["y"], d["z"]) for d in sim["true_landmarks"]}
        if all(int(i) in by_id for i in ds.landmark_ids):
            return np.array([by_id[int(i)] for i in ds.landmark_ids], float)
    return np.asarray(ds.landmarks, float).copy()


def true_marker_set(ds) -> MarkerSet | None:
    """True markers of a simulated dataset (``simulation.true_markers``), else ``ds.markers``."""
    if ds.markers is None:
        return None
    sim = ds.extras.get("simulation") if isinstance(ds.extras, dict) else None
    items = sim.get("true_markers") if isinstance(sim, dict) else None
    if not items:
        return ds.markers
    true = tuple(
        Marker(int(d["id"]), np.array(d["centre"], float), np.array(d["normal"], float),
               np.array(d["up"], float))
        for d in items
    )  # fmt: skip
    m = ds.markers
    return MarkerSet(m.dictionary, m.side, m.geometry_bound, true)


def write_flight_images(
    ds,
    folder: str | os.PathLike,
    seed: int = 0,
    config: RenderConfig | None = None,
    on_frame: Callable[[int, int], None] | None = None,
) -> int:
    """Render every frame of a simulated dataset into ``folder`` (all or nothing).

    Parameters
    ----------
    ds : Dataset
        A dataset with ground truth at every frame time (``ivpose simulate``).
    folder : path-like
        Output folder (``DIR/images``); replaced if it exists.
    seed : int
        Seeds the scene textures and every frame's camera effects.
    config : RenderConfig, optional
    on_frame : callable, optional
        Progress callback ``on_frame(done, total)``.

    Returns
    -------
    int
        Number of images written.
    """
    if ds.groundtruth is None:
        raise ValueError("rendering needs ground truth (groundtruth.csv) at every frame time")
    folder = Path(folder)
    markers = true_marker_set(ds)
    scene = Scene(true_landmarks(ds), seed) if markers is None else Scene.of_markers(markers, seed)
    renderer = Renderer(ds.camera, scene, config, seed=seed)
    t0, t1 = float(ds.groundtruth[0, 0]), float(ds.groundtruth[-1, 0])

    def pose_at(t: float) -> np.ndarray:
        return ds.truth_at(min(max(t, t0), t1))

    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = folder.parent / f".{folder.name}.{uuid.uuid4().hex[:12]}.tmp"
    tmp.mkdir()
    try:
        rows = []
        for i in range(ds.n_frames):
            t = float(ds.frame_t[i])
            pose = ds.truth_at(t)
            if pose is None:
                raise ValueError(f"no ground truth at frame time t={ds.frame_text(i)}")
            image, _ = renderer.render(pose, t, int(ds.frame_ids[i]), pose_at)
            name = image_name(int(ds.frame_ids[i]))
            if not cv2.imwrite(str(tmp / name), image, [cv2.IMWRITE_PNG_COMPRESSION, 1]):
                raise OSError(f"{tmp / name}: cannot write image")
            rows.append((str(int(ds.frame_ids[i])), ds.frame_text(i), name))
            if on_frame is not None:
                on_frame(i + 1, ds.n_frames)
        write_index(tmp, rows)
        if folder.exists():
            old = folder.parent / f".{folder.name}.{uuid.uuid4().hex[:12]}.old"
            os.rename(folder, old)
            os.rename(tmp, folder)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, folder)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return len(rows)
