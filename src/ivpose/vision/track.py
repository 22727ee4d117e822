"""From camera frames to ``detections.csv``: detection + guaranteed association in the loop.

``ivpose track FRAMES --dataset DIR`` reads the frames listed in
``FRAMES/index.csv`` (``frame,t,file``, as written by ``ivpose simulate
--images``) and the dataset folder ``DIR`` (camera, landmarks, bounds,
sensor streams, ``frames.csv``), and writes the spec's ``detections.csv``
into ``DIR`` (atomically: a temporary file renamed over the old one). ``DIR``
may have no ``detections.csv`` yet (a dataset from ``ivpose import rosbag``).

Association needs the predicted pose domain, so the estimator runs inside
the tracker, frame by frame (:func:`track_frames`):

1. detect the squares of the frame (:func:`ivpose.vision.squares.detect_squares`);
2. the association domain: the estimator's last domain propagated to the
   frame time by guaranteed integration, intersected with the frame's
   sensor prior (z, roll, pitch); the prior alone at the start and after a
   fault (x, y unbounded, any yaw);
3. associate (:func:`ivpose.vision.squares.associate`): box rule on the interval
   projection boxes, consistency search when it is not enough;
4. hand the assigned detections to the estimator's image update (which
   reuses the propagated domain, so nothing is integrated twice).

``ivpose run DIR`` afterwards recomputes the domains from the written
detections (its own predict epochs and all).
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ivpose.estimation.estimator import Estimator, EstimatorConfig, FlightFeed
from ivpose.io.dataset import load_dataset, write_detections
from ivpose.io.images import INDEX_NAME, FrameImage, ImageError, load_image, read_index
from ivpose.model.epoch import Epoch
from ivpose.model.flight import Dataset
from ivpose.model.measurements import Detections
from ivpose.vision.squares import AssociationConfig, DetectorConfig, associate, detect_squares

# ----------------------------------------------------------------------------
# Frames folder
# ----------------------------------------------------------------------------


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
            raise ImageError(f"{source} line {row.line}: frame {row.frame} is not in frames.csv")
    out = []
    for i, fid in enumerate(ds.frame_ids.tolist()):
        row = by_frame.get(int(fid))
        if row is None:
            raise ImageError(f"{source}: no image for frame {fid} (t={ds.frame_text(i)})")
        if abs(float(row.t_text) - float(ds.frame_t[i])) > 1e-6:
            raise ImageError(
                f"{source} line {row.line}: frame {fid} has t={row.t_text}, "
                f"frames.csv has t={ds.frame_text(i)}"
            )
        out.append(row)
    return out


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
        :func:`~ivpose.vision.squares.detect_squares` (e.g. to feed synthetic
        detections through the association).

    Returns
    -------
    TrackResult
    """
    if detect is None:

        def detect(image: np.ndarray) -> np.ndarray:
            return detect_squares(image, ds.camera, detector).centres

    work = dataclasses.replace(ds, detections=[])
    est = Estimator.for_flight(ds, estimator or EstimatorConfig(predict_rate=0.0))
    feed = FlightFeed(ds, est)
    records, epochs, squares = [], [], []
    for i in range(ds.n_frames):
        t = float(ds.frame_t[i])
        feed.until(t)
        t0 = time.perf_counter()
        image = images(i)
        t1 = time.perf_counter()
        uv = np.zeros((0, 2)) if image is None else np.asarray(detect(image), float).reshape(-1, 2)
        t2 = time.perf_counter()
        lo, hi, from_prior = est.domain(t)
        if np.any(lo > hi):  # prediction and prior disagree: the update will be a fault
            lo, hi = est.prior(t)
            from_prior = True
        assoc = associate(ds.camera, ds.landmarks, ds.bounds, uv, lo, hi, association)
        order = np.argsort(assoc.landmarks, kind="stable")
        ids = ds.landmark_ids[assoc.landmarks[order]].astype(np.int64)
        dets = Detections(ids, uv[assoc.index[order]].reshape(-1, 2))
        work.detections.append((ids, dets.uv.copy()))
        t3 = time.perf_counter()
        epoch = est.update(t, dets, int(ds.frame_ids[i]))
        t4 = time.perf_counter()
        epochs.append(epoch)
        squares.append(uv)
        rec = FrameRecord(
            frame=int(ds.frame_ids[i]),
            t=t,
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
        Dataset folder; its ``detections.csv`` is written (replaced if there).
    skip_bad_images : bool
        Treat a missing or corrupt image as a frame without detections
        (counted) instead of failing.
    write : bool
        Write ``detections.csv`` (False: only return the result).

    Raises
    ------
    DatasetError
        Bad dataset folder; :class:`ImageError` for a bad frames folder or image.
        Nothing is written in that case.
    """
    ds = load_dataset(dataset, require_detections=False)
    index = read_index(frames)
    source = str(Path(frames) / INDEX_NAME if Path(frames).is_dir() else Path(frames))
    rows = _match_index(ds, index, source)
    if not skip_bad_images:  # fail before the work for a missing file (corrupt ones on read)
        for row in rows:
            if not row.path.is_file():
                raise ImageError(f"{row.path}: image not found ({source} line {row.line})")

    cam = ds.camera

    def images(i: int) -> np.ndarray | None:
        try:
            image = load_image(rows[i].path)
            if image.shape != (cam.height, cam.width):
                raise ImageError(
                    f"{rows[i].path}: image is {image.shape[1]}x{image.shape[0]} px, "
                    f"the camera of dataset.yaml is {cam.width}x{cam.height}"
                )
            return image
        except ImageError:
            if skip_bad_images:
                return None
            raise

    result = track_frames(ds, images, detector, association, estimator, on_frame)
    if write:
        write_detections(result.dataset, dataset)
    return result
