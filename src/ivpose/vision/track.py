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

With ``kind="aruco"`` (``ivpose track --detector aruco``) step 1 finds the
dataset's fiducial markers with ``cv2.aruco`` and step 3 is the guaranteed
check of each identified marker against the same box
(:func:`ivpose.vision.markers.check_markers`): no association is needed.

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
from ivpose.io.dataset import DatasetError, load_dataset, write_detections
from ivpose.io.images import INDEX_NAME, FrameImage, ImageError, load_image, read_index
from ivpose.model.epoch import Epoch
from ivpose.model.flight import Dataset
from ivpose.model.measurements import Detections
from ivpose.vision.markers import (
    MarkerCheck,
    MarkerConfig,
    MarkerDetections,
    check_markers,
    detect_markers,
    marker_detector,
)
from ivpose.vision.squares import AssociationConfig, DetectorConfig, associate, detect_squares

#: ``kind`` of :func:`track_frames`: the white squares, or the dataset's fiducial markers.
DETECTORS = ("squares", "aruco")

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
    n_markers: int = 0
    n_unknown: int = 0
    n_duplicate: int = 0
    n_faulty: int = 0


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
        Per frame, every detected square centre ``(k, 2)`` (assigned or not);
        with markers, every detected marker corner.
    rejections : list of dict
        Markers found but not used: ``frame``, ``t``, ``marker_id``,
        ``reason`` (``unknown``, ``duplicate``, ``domain``), ``detail``.
    """

    dataset: Dataset
    records: list[FrameRecord]
    epochs: list[Epoch]
    squares: list[np.ndarray] = field(default_factory=list)
    rejections: list[dict] = field(default_factory=list)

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
            "markers": sum(x.n_markers for x in r),
            "corners": sum(x.n_assigned for x in r if x.method == "markers"),
            "unknown_markers": sum(x.n_unknown for x in r),
            "duplicate_markers": sum(x.n_duplicate for x in r),
            "faulty_markers": sum(x.n_faulty for x in r),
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
    detect: Callable[[np.ndarray], np.ndarray | MarkerDetections] | None = None,
    kind: str = "squares",
    markers: MarkerConfig | None = None,
) -> TrackResult:
    """Detection, association (or marker check) and estimation, frame by frame.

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
        detections through the association); with ``kind="aruco"``,
        ``detect(image) -> MarkerDetections``.
    kind : str
        ``"squares"`` or ``"aruco"`` (:data:`DETECTORS`): the dataset's
        markers (its ``markers:`` section gives the dictionary), checked
        against the domain by :func:`~ivpose.vision.markers.check_markers`.
    markers : MarkerConfig, optional
        Marker detector and check settings.

    Returns
    -------
    TrackResult
    """
    if kind not in DETECTORS:
        raise ValueError(f"unknown detector {kind!r} (choose from {', '.join(DETECTORS)})")
    use_markers = kind == "aruco"
    if use_markers and ds.markers is None:
        raise DatasetError(
            "dataset.yaml: no 'markers' section: the aruco detector needs the dataset's markers "
            "(dictionary, ids, poses; docs/dataset-format.md)"
        )
    if detect is None and use_markers:
        aruco = marker_detector(ds.markers.dictionary, markers)

        def detect(image: np.ndarray) -> MarkerDetections:
            return detect_markers(image, aruco)

    elif detect is None:

        def detect(image: np.ndarray) -> np.ndarray:
            return detect_squares(image, ds.camera, detector).centres

    work = dataclasses.replace(ds, detections=[])
    est = Estimator.for_flight(ds, estimator or EstimatorConfig(predict_rate=0.0))
    feed = FlightFeed(ds, est)
    records, epochs, squares, rejections = [], [], [], []
    no_markers = MarkerDetections(np.zeros(0, np.int64), np.zeros((0, 4, 2)))
    for i in range(ds.n_frames):
        t = float(ds.frame_t[i])
        feed.until(t)
        t0 = time.perf_counter()
        image = images(i)
        t1 = time.perf_counter()
        if use_markers:
            found = no_markers if image is None else detect(image)
            uv = found.corners.reshape(-1, 2)
        else:
            uv = np.zeros((0, 2)) if image is None else np.asarray(detect(image), float)
            uv = uv.reshape(-1, 2)
        t2 = time.perf_counter()
        lo, hi, from_prior = est.domain(t)
        if np.any(lo > hi):  # prediction and prior disagree: the update will be a fault
            lo, hi = est.prior(t)
            from_prior = True
        check: MarkerCheck | None = None
        if use_markers:
            check = check_markers(
                ds.camera, est.landmarks, ds.markers, ds.bounds, found, lo, hi, markers
            )
            order = np.argsort(check.ids, kind="stable")
            ids, dets = check.ids[order], Detections(check.ids[order], check.uv[order])
            fid = int(ds.frame_ids[i])
            rejections.extend({"frame": fid, "t": t, **r} for r in check.rejections)
        else:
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
            n_squares=0 if use_markers else len(uv),
            n_assigned=len(ids),
            n_outside=0 if use_markers else assoc.n_outside,
            n_ambiguous=0 if use_markers else assoc.n_ambiguous,
            method="markers" if use_markers else assoc.method,
            n_solves=0 if use_markers else assoc.n_solves,
            status=epoch.status,
            from_prior=from_prior,
            bad_image=image is None,
            time_read=t1 - t0,
            time_detect=t2 - t1,
            time_associate=t3 - t2,
            time_update=t4 - t3,
        )
        if check is not None:
            rec.n_markers, rec.n_unknown = check.n_markers, check.n_unknown
            rec.n_duplicate, rec.n_faulty = check.n_duplicate, check.n_faulty
        records.append(rec)
        if on_frame is not None:
            on_frame(rec)
    return TrackResult(work, records, epochs, squares, rejections)


def track(
    frames: str | os.PathLike,
    dataset: str | os.PathLike,
    detector: DetectorConfig | None = None,
    association: AssociationConfig | None = None,
    estimator: EstimatorConfig | None = None,
    skip_bad_images: bool = False,
    write: bool = True,
    on_frame: Callable[[FrameRecord], None] | None = None,
    kind: str = "squares",
    markers: MarkerConfig | None = None,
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
    kind, markers
        See :func:`track_frames` (``"aruco"``: the dataset's fiducial markers).

    Raises
    ------
    DatasetError
        Bad dataset folder; :class:`ImageError` for a bad frames folder or image.
        Nothing is written in that case.
    """
    ds = load_dataset(dataset, require_detections=False)
    if kind == "aruco" and ds.markers is None:
        raise DatasetError(
            f"{Path(dataset) / 'dataset.yaml'}: no 'markers' section: --detector aruco needs "
            "the dataset's markers (docs/dataset-format.md); use --detector squares"
        )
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

    result = track_frames(
        ds, images, detector, association, estimator, on_frame, kind=kind, markers=markers
    )
    if write:
        write_detections(result.dataset, dataset)
    return result
