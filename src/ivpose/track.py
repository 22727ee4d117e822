"""From camera frames to ``detections.csv``: detection + guaranteed association in the loop.

``ivpose track FRAMES --dataset DIR`` reads the frames listed in
``FRAMES/index.csv`` (``frame,t,file``, as written by ``ivpose simulate
--images``) and the dataset folder ``DIR`` (camera, landmarks, bounds,
sensor streams, ``frames.csv``), and writes the spec's ``detections.csv``
into ``DIR`` (atomically: a temporary file renamed over the old one).

Association needs the predicted pose domain, so the estimator runs inside
the tracker, frame by frame (:func:`track_frames`):

1. detect the squares of the frame (:func:`ivpose.vision.detect_squares`);
2. the association domain: the estimator's last domain propagated to the
   frame time by guaranteed integration, intersected with the frame's
   sensor prior (z, roll, pitch); the prior alone at the start and after a
   fault (x, y unbounded, any yaw);
3. associate (:func:`ivpose.vision.associate`): box rule on the interval
   projection boxes, consistency search when it is not enough;
4. hand the assigned detections to the estimator's image update (which
   reuses the propagated domain, so nothing is integrated twice).

``ivpose run DIR`` afterwards recomputes the domains from the written
detections (its own predict epochs and all).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .dataset import DETECTIONS, Dataset, DatasetError, csv_text, fmt_float, load_dataset
from .estimator import Estimator, EstimatorConfig
from .render import INDEX_HEADER, INDEX_NAME, true_landmarks
from .results import Epoch
from .vision import AssociationConfig, DetectorConfig, associate, detect_squares


class TrackError(DatasetError):
    """Bad frames folder or image; the message names the file and the problem."""


# ----------------------------------------------------------------------------
# Frames folder
# ----------------------------------------------------------------------------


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
    TrackError
        Missing file, wrong header, bad or duplicate frame number, bad time.
    """
    path = Path(frames)
    index = path / INDEX_NAME if path.is_dir() else path
    if not index.is_file():
        raise TrackError(f"{index}: frames index not found (expected {INDEX_NAME})")
    folder = index.parent
    rows: list[FrameImage] = []
    seen: dict[int, int] = {}
    with open(index, encoding="utf-8-sig", newline="") as fh:
        lines = [(k, ln) for k, ln in enumerate(fh.read().splitlines(), 1) if ln.strip()]
    lines = [(k, ln) for k, ln in lines if not ln.lstrip().startswith("#")]
    if not lines:
        raise TrackError(f"{index}: empty file (expected header {','.join(INDEX_HEADER)})")
    k0, head = lines[0]
    header = [h.strip() for h in next(csv.reader([head]))]
    if header[: len(INDEX_HEADER)] != list(INDEX_HEADER):
        raise TrackError(
            f"{index} line {k0}: header is {','.join(header)!r}, "
            f"expected {','.join(INDEX_HEADER)!r}"
        )
    for k, ln in lines[1:]:
        cells = [c.strip() for c in next(csv.reader([ln]))]
        if len(cells) < 3:
            raise TrackError(f"{index} line {k}: expected 3 columns frame,t,file")
        try:
            frame = int(cells[0])
        except ValueError:
            raise TrackError(f"{index} line {k}: frame {cells[0]!r} is not an integer") from None
        if frame < 0:
            raise TrackError(f"{index} line {k}: frame {frame} is negative")
        try:
            t = float(cells[1])
        except ValueError:
            raise TrackError(f"{index} line {k}: t {cells[1]!r} is not a number") from None
        if not math.isfinite(t):
            raise TrackError(f"{index} line {k}: t {cells[1]!r} is not finite")
        if frame in seen:
            raise TrackError(
                f"{index} line {k}: duplicate frame {frame} (first at line {seen[frame]})"
            )
        seen[frame] = k
        rows.append(FrameImage(frame, cells[1], folder / cells[2], k))
    return rows


def load_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image as grey uint8.

    Raises
    ------
    TrackError
        When the file is missing, empty or cannot be decoded.
    """
    path = Path(path)
    if not path.is_file():
        raise TrackError(f"{path}: image not found")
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
        raise TrackError(f"{path}: cannot decode image (corrupt or not an image file)")
    return image


# ----------------------------------------------------------------------------
# The loop
# ----------------------------------------------------------------------------


@dataclass
class FrameRecord:
    """What happened at one frame (times in seconds)."""

    frame: int
    t: float
    n_squares: int
    n_assigned: int
    n_outside: int
    n_ambiguous: int
    method: str
    n_solves: int
    status: str
    from_prior: bool
    bad_image: bool = False
    time_read: float = 0.0
    time_detect: float = 0.0
    time_associate: float = 0.0
    time_update: float = 0.0


@dataclass
class TrackResult:
    """Output of :func:`track_frames`.

    Attributes
    ----------
    dataset : Dataset
        The input dataset with the new detections (assigned ids, sorted per frame).
    records : list of FrameRecord
    epochs : list of Epoch
        The estimator's image epochs computed on the way.
    squares : list of ndarray
        Per frame, every detected square centre ``(k, 2)`` (assigned or not).
    """

    dataset: Dataset
    records: list[FrameRecord]
    epochs: list[Epoch]
    squares: list[np.ndarray] = field(default_factory=list)

    def summary(self) -> dict:
        """Counts and per-frame times (mean, seconds) of the run."""
        r = self.records
        n = max(len(r), 1)
        methods: dict[str, int] = {}
        for x in r:
            methods[x.method] = methods.get(x.method, 0) + 1
        det = sum(x.time_detect for x in r)
        asc = sum(x.time_associate for x in r)
        upd = sum(x.time_update for x in r)
        rd = sum(x.time_read for x in r)
        total = det + asc + upd + rd
        ds = self.dataset
        duration = float(ds.frame_t[-1] - ds.frame_t[0]) if ds.n_frames > 1 else 0.0
        return {
            "frames": len(r),
            "squares": sum(x.n_squares for x in r),
            "assigned": sum(x.n_assigned for x in r),
            "outside": sum(x.n_outside for x in r),
            "ambiguous": sum(x.n_ambiguous for x in r),
            "frames_with_ambiguous": sum(x.n_ambiguous > 0 for x in r),
            "methods": methods,
            "solver_calls": sum(x.n_solves for x in r),
            "faults": sum(x.status == "fault" for x in r),
            "bad_images": sum(x.bad_image for x in r),
            "time_read_per_frame": rd / n,
            "time_detect_per_frame": det / n,
            "time_associate_per_frame": asc / n,
            "time_update_per_frame": upd / n,
            "vision_share": (det + asc) / total if total > 0 else float("nan"),
            "real_time_factor_vision": duration / (det + asc) if det + asc > 0 else float("inf"),
            "real_time_factor_total": duration / total if total > 0 else float("inf"),
        }


def _match_index(ds: Dataset, index: list[FrameImage], source: str) -> list[FrameImage]:
    """The index row of every dataset frame, in ``frames.csv`` order."""
    by_frame = {row.frame: row for row in index}
    known = {int(f) for f in ds.frame_ids}
    for row in index:
        if row.frame not in known:
            raise TrackError(f"{source} line {row.line}: frame {row.frame} is not in frames.csv")
    out = []
    for i, fid in enumerate(ds.frame_ids.tolist()):
        row = by_frame.get(int(fid))
        if row is None:
            raise TrackError(f"{source}: no image for frame {fid} (t={ds.frame_text(i)})")
        if abs(float(row.t_text) - float(ds.frame_t[i])) > 1e-6:
            raise TrackError(
                f"{source} line {row.line}: frame {fid} has t={row.t_text}, "
                f"frames.csv has t={ds.frame_text(i)}"
            )
        out.append(row)
    return out


def _domain(est: Estimator, i: int) -> tuple[np.ndarray, np.ndarray, bool]:
    """Association domain at frame index ``i``; also advances the estimator's state.

    The estimator's domain is propagated to the frame time and stored back
    (so its ``update`` does not integrate again), then intersected with the
    sensor prior by the estimator's own methods. Returns ``(lo, hi,
    from_prior)``.
    """
    p_lo, p_hi = est.prior(i)
    if not (est.has_domain and est.config.use_prediction):
        return p_lo, p_hi, True
    est.propagate_to(float(est.ds.frame_t[i]))
    lo, hi = est.intersect_prior(p_lo, p_hi)
    if np.any(lo > hi):  # prediction and prior disagree: the update will be a fault
        return p_lo, p_hi, True
    return lo, hi, False


def track_frames(
    ds: Dataset,
    images: Callable[[int], np.ndarray | None],
    detector: DetectorConfig | None = None,
    association: AssociationConfig | None = None,
    estimator: EstimatorConfig | None = None,
    on_frame: Callable[[FrameRecord], None] | None = None,
    detect: Callable[[np.ndarray], np.ndarray] | None = None,
) -> TrackResult:
    """Detection, association and estimation, frame by frame.

    Parameters
    ----------
    ds : Dataset
        Camera, landmarks, bounds, frames and sensors (its detections are ignored).
    images : callable
        ``images(i)`` returns frame index ``i``'s grey image, or ``None`` for
        an unreadable frame (then no detection; counted as a bad image).
    detector, association, estimator : optional configs
    on_frame : callable, optional
        Called with each frame's record (progress).
    detect : callable, optional
        ``detect(image) -> (k, 2)`` detections, in place of
        :func:`~ivpose.vision.detect_squares` (e.g. to feed synthetic
        detections through the association).

    Returns
    -------
    TrackResult
    """
    if detect is None:

        def detect(image: np.ndarray) -> np.ndarray:
            return detect_squares(image, ds.camera, detector).centres

    empty = [(np.zeros(0, np.int64), np.zeros((0, 2))) for _ in range(ds.n_frames)]
    work = dataclasses.replace(ds, detections=empty)
    cfg = estimator or EstimatorConfig(predict_rate=0.0)
    est = Estimator(work, cfg)
    records, epochs, squares = [], [], []
    for i in range(ds.n_frames):
        t0 = time.perf_counter()
        image = images(i)
        t1 = time.perf_counter()
        uv = np.zeros((0, 2)) if image is None else np.asarray(detect(image), float).reshape(-1, 2)
        t2 = time.perf_counter()
        lo, hi, from_prior = _domain(est, i)
        assoc = associate(ds.camera, ds.landmarks, ds.bounds, uv, lo, hi, association)
        order = np.argsort(assoc.landmarks, kind="stable")
        ids = ds.landmark_ids[assoc.landmarks[order]].astype(np.int64)
        work.detections[i] = (ids, uv[assoc.index[order]].reshape(-1, 2))
        t3 = time.perf_counter()
        epoch = est.update(i)
        t4 = time.perf_counter()
        epochs.append(epoch)
        squares.append(uv)
        rec = FrameRecord(
            frame=int(ds.frame_ids[i]),
            t=float(ds.frame_t[i]),
            n_squares=len(uv),
            n_assigned=len(ids),
            n_outside=assoc.n_outside,
            n_ambiguous=assoc.n_ambiguous,
            method=assoc.method,
            n_solves=assoc.n_solves,
            status=epoch.status,
            from_prior=from_prior,
            bad_image=image is None,
            time_read=t1 - t0,
            time_detect=t2 - t1,
            time_associate=t3 - t2,
            time_update=t4 - t3,
        )
        records.append(rec)
        if on_frame is not None:
            on_frame(rec)
    return TrackResult(work, records, epochs, squares)


def write_detections(ds: Dataset, folder: str | os.PathLike) -> Path:
    """Write ``ds.detections`` as ``folder/detections.csv`` atomically (temp file + rename)."""
    folder = Path(folder)
    rows = []
    for fid, (lids, uv) in zip(ds.frame_ids, ds.detections, strict=True):
        for lid, (u, v) in zip(lids, np.asarray(uv, float).reshape(-1, 2), strict=True):
            rows.append([str(int(fid)), str(int(lid)), fmt_float(u), fmt_float(v)])
    dest = folder / "detections.csv"
    tmp = folder / f".detections.{uuid.uuid4().hex[:12]}.tmp"
    try:
        tmp.write_text(csv_text(DETECTIONS, rows), encoding="utf-8")
        os.replace(tmp, dest)
    finally:
        tmp.unlink(missing_ok=True)
    return dest


def track(
    frames: str | os.PathLike,
    dataset: str | os.PathLike,
    detector: DetectorConfig | None = None,
    association: AssociationConfig | None = None,
    estimator: EstimatorConfig | None = None,
    skip_bad_images: bool = False,
    write: bool = True,
    on_frame: Callable[[FrameRecord], None] | None = None,
) -> TrackResult:
    """``ivpose track``: images + dataset folder -> ``DIR/detections.csv``.

    Parameters
    ----------
    frames : path-like
        Frames folder with ``index.csv`` (or the index file itself).
    dataset : path-like
        Dataset folder; its ``detections.csv`` is replaced.
    skip_bad_images : bool
        Treat a missing or corrupt image as a frame without detections
        (counted) instead of failing.
    write : bool
        Write ``detections.csv`` (False: only return the result).

    Raises
    ------
    DatasetError
        Bad dataset folder; :class:`TrackError` for a bad frames folder or image.
        Nothing is written in that case.
    """
    ds = load_dataset(dataset)
    index = read_index(frames)
    source = str(Path(frames) / INDEX_NAME if Path(frames).is_dir() else Path(frames))
    rows = _match_index(ds, index, source)
    if not skip_bad_images:  # fail before the work for a missing file (corrupt ones on read)
        for row in rows:
            if not row.path.is_file():
                raise TrackError(f"{row.path}: image not found ({source} line {row.line})")

    cam = ds.camera

    def images(i: int) -> np.ndarray | None:
        try:
            image = load_image(rows[i].path)
            if image.shape != (cam.height, cam.width):
                raise TrackError(
                    f"{rows[i].path}: image is {image.shape[1]}x{image.shape[0]} px, "
                    f"the camera of dataset.yaml is {cam.width}x{cam.height}"
                )
            return image
        except TrackError:
            if skip_bad_images:
                return None
            raise

    result = track_frames(ds, images, detector, association, estimator, on_frame)
    if write:
        write_detections(result.dataset, dataset)
    return result


# ----------------------------------------------------------------------------
# Against the truth (simulated datasets)
# ----------------------------------------------------------------------------


def tracking_errors(result: TrackResult) -> dict[str, np.ndarray] | None:
    """Errors of the assigned detections against the true reprojection (paper's Fig. 6).

    Uses the dataset's ground truth and, for simulated flights, the true
    landmark positions (``simulation.true_landmarks``). A detection is
    counted ``wrong`` when the nearest true projection of any landmark is
    not its assigned landmark's.

    Returns
    -------
    dict or None
        Arrays ``t, frame, landmark_id, du, dv, wrong``; ``None`` without
        ground truth.
    """
    ds = result.dataset
    if ds.groundtruth is None:
        return None
    lm = true_landmarks(ds)
    index = {int(k): j for j, k in enumerate(ds.landmark_ids)}
    out: dict[str, list] = {k: [] for k in ("t", "frame", "landmark_id", "du", "dv", "wrong")}
    for i, (ids, uv) in enumerate(ds.detections):
        if len(ids) == 0:
            continue
        pose = ds.truth_at(float(ds.frame_t[i]))
        if pose is None:
            continue
        proj = ds.camera.project(pose, lm)
        for lid, p in zip(ids.tolist(), uv, strict=True):
            j = index[int(lid)]
            d = np.linalg.norm(proj - p, axis=1)
            d[~np.isfinite(d)] = np.inf
            out["t"].append(float(ds.frame_t[i]))
            out["frame"].append(int(ds.frame_ids[i]))
            out["landmark_id"].append(int(lid))
            out["du"].append(float(p[0] - proj[j, 0]))
            out["dv"].append(float(p[1] - proj[j, 1]))
            out["wrong"].append(bool(np.argmin(d) != j))
    return {k: np.asarray(v) for k, v in out.items()}


def error_quantiles(errors: dict[str, np.ndarray], bound: float) -> dict:
    """Quantiles of ``max(|du|, |dv|)`` and the fraction within ``bound``."""
    e = np.maximum(np.abs(errors["du"]), np.abs(errors["dv"]))
    if e.size == 0:
        return {"n": 0}
    q = np.quantile(e, [0.5, 0.9, 0.98, 1.0])
    return {
        "n": int(e.size),
        "median": float(q[0]),
        "q90": float(q[1]),
        "q98": float(q[2]),
        "max": float(q[3]),
        "within_bound": float(np.mean(e <= bound)),
        "wrong": int(np.sum(errors["wrong"])),
    }


def fig_detector_error(path: str | os.PathLike, result: TrackResult) -> Path | None:
    """The paper's Fig. 6 for the image pipeline: errors of the assigned detections vs time."""
    errors = tracking_errors(result)
    if errors is None:
        return None
    from .figures import fig_tracking_error

    return fig_tracking_error(path, errors, result.dataset.bounds.pixel)
