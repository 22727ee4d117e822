"""Frames folders: ``index.csv`` (``frame,t,file``) and the images it lists.

``index.csv`` has one row per image: ``t`` is the text of the frame's time
exactly as ``frames.csv`` has it, ``file`` the image's name relative to the
folder (``000123.png``, :func:`image_name`). ``ivpose simulate --images``
and ``ivpose import rosbag`` write such a folder (:func:`write_index`),
``ivpose track`` reads it (:func:`read_index`, :func:`load_image`).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ivpose.io.dataset import DatasetError

INDEX_NAME = "index.csv"
INDEX_HEADER = ("frame", "t", "file")


def image_name(frame: int) -> str:
    """File name of a frame's image: ``000123.png``."""
    return f"{int(frame):06d}.png"


def write_index(folder: str | os.PathLike, rows: Iterable[tuple[str, str, str]]) -> Path:
    """Write ``folder/index.csv`` from ``(frame, t text, file)`` rows; return its path."""
    path = Path(folder) / INDEX_NAME
    with open(path, "w", encoding="utf-8", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(INDEX_HEADER)
        writer.writerows(rows)
    return path


class ImageError(DatasetError):
    """Bad frames folder or image; the message names the file and the problem."""


@dataclass(frozen=True)
class FrameImage:
    """One row of ``index.csv``."""

    frame: int
    t_text: str
    path: Path
    line: int


def read_index(frames: str | os.PathLike) -> list[FrameImage]:
    """Rows of a frames folder's ``index.csv`` (``FRAMES`` may also be the file itself).

    Raises
    ------
    ImageError
        Missing file, wrong header, bad or duplicate frame number, bad time.
    """
    path = Path(frames)
    index = path / INDEX_NAME if path.is_dir() else path
    if not index.is_file():
        raise ImageError(f"{index}: frames index not found (expected {INDEX_NAME})")
    folder = index.parent
    rows: list[FrameImage] = []
    seen: dict[int, int] = {}
    with open(index, encoding="utf-8-sig", newline="") as fh:
        lines = [(k, ln) for k, ln in enumerate(fh.read().splitlines(), 1) if ln.strip()]
    lines = [(k, ln) for k, ln in lines if not ln.lstrip().startswith("#")]
    if not lines:
        raise ImageError(f"{index}: empty file (expected header {','.join(INDEX_HEADER)})")
    k0, head = lines[0]
    header = [h.strip() for h in next(csv.reader([head]))]
    if header[: len(INDEX_HEADER)] != list(INDEX_HEADER):
        raise ImageError(
            f"{index} line {k0}: header is {','.join(header)!r}, "
            f"expected {','.join(INDEX_HEADER)!r}"
        )
    for k, ln in lines[1:]:
        cells = [c.strip() for c in next(csv.reader([ln]))]
        if len(cells) < 3:
            raise ImageError(f"{index} line {k}: expected 3 columns frame,t,file")
        try:
            frame = int(cells[0])
        except ValueError:
            raise ImageError(f"{index} line {k}: frame {cells[0]!r} is not an integer") from None
        if frame < 0:
            raise ImageError(f"{index} line {k}: frame {frame} is negative")
        try:
            t = float(cells[1])
        except ValueError:
            raise ImageError(f"{index} line {k}: t {cells[1]!r} is not a number") from None
        if not math.isfinite(t):
            raise ImageError(f"{index} line {k}: t {cells[1]!r} is not finite")
        if frame in seen:
            raise ImageError(
                f"{index} line {k}: duplicate frame {frame} (first at line {seen[frame]})"
            )
        seen[frame] = k
        rows.append(FrameImage(frame, cells[1], folder / cells[2], k))
    return rows


def load_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image as grey uint8.

    Raises
    ------
    ImageError
        When the file is missing, empty or cannot be decoded.
    """
    path = Path(path)
    if not path.is_file():
        raise ImageError(f"{path}: image not found")
    data = np.fromfile(path, dtype=np.uint8)
    image = None
    if data.size:
        level = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)  # our message suffices
        try:
            image = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE)
        finally:
            cv2.utils.logging.setLogLevel(level)
    if image is None or image.size == 0:
        raise ImageError(f"{path}: cannot decode image (corrupt or not an image file)")
    return image
