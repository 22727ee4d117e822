"""Images -> detections.csv -> ivpose run, on short rendered clean flights; bad inputs."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from ivpose.cli import app
from ivpose.estimation.estimator import EstimatorConfig, run_flight
from ivpose.evaluation.score import contains
from ivpose.evaluation.tracking import detection_errors, error_quantiles, fig_detector_error
from ivpose.io.dataset import DatasetError, load_dataset, write_dataset
from ivpose.io.images import ImageError, image_name, load_image, read_index
from ivpose.io.results import read_results
from ivpose.sim.render import write_flight_images
from ivpose.sim.simulate import simulate
from ivpose.vision.track import track

DURATION = 6.0


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """A short clean flight with its images, tracked once (detections.csv rewritten)."""
    root = tmp_path_factory.mktemp("flight")
    ds = simulate("paper-clean", seed=11, duration=DURATION)
    write_dataset(ds, root / "ds")
    write_flight_images(ds, root / "ds" / "images", seed=11)
    result = track(root / "ds" / "images", root / "ds")
    return root, result


def _copy(flight, tmp_path):
    root, _ = flight
    shutil.copytree(root / "ds", tmp_path / "ds")
    return tmp_path / "ds"


def test_association_is_never_wrong(flight) -> None:
    _, result = flight
    errors = detection_errors(result.dataset)
    q = error_quantiles(errors, 4.5)
    s = result.summary()
    assert q["wrong"] == 0
    assert q["within_bound"] == 1.0
    assert s["assigned"] >= 0.9 * s["squares"] and s["assigned"] >= 4 * s["frames"]
    assert s["faults"] == 0
    assert result.records[0].from_prior and result.records[0].method == "search"
    assert not any(r.from_prior for r in result.records[1:])


def test_detections_file_is_the_spec_and_run_contains_the_truth(flight, tmp_path) -> None:
    root, result = flight
    ds = load_dataset(root / "ds")  # what track wrote reads back under the spec
    for (ids, uv), (ids2, uv2) in zip(ds.detections, result.dataset.detections, strict=True):
        assert np.array_equal(ids, ids2) and np.array_equal(uv, uv2)
        assert np.all(np.diff(ids) > 0)
    res = CliRunner().invoke(
        app, ["run", str(root / "ds"), "--out", str(tmp_path / "r"), "--quiet"]
    )
    assert res.exit_code == 0, res.output
    epochs = read_results(tmp_path / "r")
    ok = [e for e in epochs if e.status == "ok"]
    assert len([e for e in ok if e.kind == "image"]) == ds.n_frames
    for e in ok:
        assert contains(e.lo, e.hi, ds.truth_at(e.t)), (e.t, e.kind)
    # the domains computed inside track contain the truth too
    for e in result.epochs:
        assert e.status == "ok" and contains(e.lo, e.hi, ds.truth_at(e.t))


def test_prior_only_association_on_rendered_frames(flight, tmp_path) -> None:
    """Every frame from the prior (x, y unbounded): the fallback search alone."""
    ds_dir = _copy(flight, tmp_path)
    ds = load_dataset(ds_dir)
    keep = ds.frame_t <= 1.5
    rows = [r for r in read_index(ds_dir / "images") if r.frame in set(ds.frame_ids[keep])]
    with open(ds_dir / "images" / "index.csv", "w") as fh:
        fh.write("frame,t,file\n")
        for r in rows:
            fh.write(f"{r.frame},{r.t_text},{r.path.name}\n")
    ds.frame_t, ds.frame_ids = ds.frame_t[keep], ds.frame_ids[keep]
    ds.frame_t_text = [t for t, k in zip(ds.frame_t_text, keep, strict=True) if k]
    ds.detections = [d for d, k in zip(ds.detections, keep, strict=True) if k]
    write_dataset(ds, ds_dir)
    result = track(
        ds_dir / "images",
        ds_dir,
        estimator=EstimatorConfig(use_prediction=False, predict_rate=0.0),
        write=False,
    )
    q = error_quantiles(detection_errors(result.dataset), 4.5)
    assert q["wrong"] == 0
    assert all(r.from_prior and r.method in ("search", "none") for r in result.records)
    assert result.summary()["assigned"] >= 4 * result.summary()["frames"]


def test_cli_track_and_figure(flight, tmp_path) -> None:
    ds_dir = _copy(flight, tmp_path)
    (ds_dir / "detections.csv").write_text("frame,landmark_id,u,v\n")
    fig = tmp_path / "fig6.png"
    res = CliRunner().invoke(
        app, ["track", str(ds_dir / "images"), "--dataset", str(ds_dir), "--fig", str(fig)]
    )
    assert res.exit_code == 0, res.output
    assert "0 wrong associations" in res.output and fig.stat().st_size > 10000
    assert (ds_dir / "detections.csv").read_text() == (
        flight[0] / "ds" / "detections.csv"
    ).read_text()
    assert fig_detector_error(tmp_path / "again.png", flight[1].dataset) is not None


@pytest.mark.parametrize("cold", [True, False])
def test_cli_track_says_compiling_on_a_cold_cache(flight, tmp_path, monkeypatch, cold) -> None:
    monkeypatch.setattr("ivpose.estimation.estimator.needs_compiling", lambda: cold)
    ds_dir = _copy(flight, tmp_path)
    res = CliRunner().invoke(
        app, ["track", str(ds_dir / "images"), "--dataset", str(ds_dir), "--quiet"]
    )
    assert res.exit_code == 0, res.output
    assert ("compiling the interval code (first run only" in res.output) == cold


def test_track_writes_detections_of_a_dataset_that_has_none(flight, tmp_path) -> None:
    """A dataset with images and sensors but no detections.csv yet (e.g. imported)."""
    ds_dir = _copy(flight, tmp_path)
    (ds_dir / "detections.csv").unlink()
    with pytest.raises(DatasetError, match="detections.csv: file is missing.*ivpose track"):
        load_dataset(ds_dir)
    res = CliRunner().invoke(
        app, ["track", str(ds_dir / "images"), "--dataset", str(ds_dir), "--quiet"]
    )
    assert res.exit_code == 0, res.output
    assert (ds_dir / "detections.csv").read_text() == (
        flight[0] / "ds" / "detections.csv"
    ).read_text()


def test_black_frame_and_frame_without_squares(flight, tmp_path) -> None:
    ds_dir = _copy(flight, tmp_path)
    cv2.imwrite(str(ds_dir / "images" / image_name(3)), np.zeros((480, 640), np.uint8))
    cv2.imwrite(str(ds_dir / "images" / image_name(4)), np.full((480, 640), 90, np.uint8))
    result = track(ds_dir / "images", ds_dir)
    assert result.records[3].n_squares == 0 and result.records[4].n_squares == 0
    assert result.records[3].method == "none"
    ds = load_dataset(ds_dir)
    assert len(ds.detections[3][0]) == 0 and len(ds.detections[4][0]) == 0
    assert result.summary()["faults"] == 0
    assert error_quantiles(detection_errors(result.dataset), 4.5)["wrong"] == 0


@pytest.mark.parametrize("damage", ["corrupt", "missing", "empty", "size"])
def test_bad_image_is_a_clear_error_and_writes_nothing(flight, tmp_path, damage) -> None:
    ds_dir = _copy(flight, tmp_path)
    before = (ds_dir / "detections.csv").read_text()
    path = ds_dir / "images" / image_name(2)
    if damage == "corrupt":
        path.write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 20)
    elif damage == "missing":
        path.unlink()
    elif damage == "size":
        cv2.imwrite(str(path), np.zeros((240, 320), np.uint8))
    else:
        path.write_bytes(b"")
    with pytest.raises(ImageError, match="000002.png"):
        track(ds_dir / "images", ds_dir)
    assert (ds_dir / "detections.csv").read_text() == before
    res = CliRunner().invoke(app, ["track", str(ds_dir / "images"), "--dataset", str(ds_dir)])
    assert res.exit_code == 2 and "000002.png" in res.output.replace("\n", "")
    assert (ds_dir / "detections.csv").read_text() == before
    # or, on request, a frame without detections
    result = track(ds_dir / "images", ds_dir, skip_bad_images=True)
    assert result.records[2].bad_image and result.records[2].n_squares == 0
    assert result.summary()["bad_images"] == 1
    if damage != "size":
        with pytest.raises(ImageError, match="cannot decode|not found"):
            load_image(path)


def test_index_errors(flight, tmp_path) -> None:
    ds_dir = _copy(flight, tmp_path)
    index = ds_dir / "images" / "index.csv"
    text = index.read_text()
    with pytest.raises(ImageError, match="index not found"):
        read_index(tmp_path)
    index.write_text("frame,time,file\n0,0.000,000000.png\n")
    with pytest.raises(ImageError, match="header"):
        read_index(index)
    index.write_text(text + "999,99.0,000999.png\n")
    with pytest.raises(ImageError, match="frame 999 is not in frames.csv"):
        track(ds_dir / "images", ds_dir)
    lines = text.splitlines()
    index.write_text("\n".join(lines[:1] + lines[2:]) + "\n")
    with pytest.raises(ImageError, match="no image for frame 0"):
        track(ds_dir / "images", ds_dir)
    index.write_text(text.replace("1,0.141,", "1,0.2,"))
    with pytest.raises(ImageError, match="frames.csv has t=0.141"):
        track(ds_dir / "images", ds_dir)
    index.write_text(text + lines[1] + "\n")
    with pytest.raises(ImageError, match="duplicate frame 0"):
        read_index(index)


def test_distorted_flight_end_to_end(tmp_path) -> None:
    """Lens distortion all along: renderer remap, undistorted diagonals, interval boxes."""
    ds = simulate("distorted", seed=12, duration=2.5)
    write_dataset(ds, tmp_path / "ds")
    write_flight_images(ds, tmp_path / "ds" / "images", seed=12)
    result = track(tmp_path / "ds" / "images", tmp_path / "ds")
    q = error_quantiles(detection_errors(result.dataset), 4.5)
    assert q["wrong"] == 0 and q["within_bound"] == 1.0 and q["q90"] < 1.5
    s = result.summary()
    assert s["faults"] == 0 and s["assigned"] >= 8 * s["frames"]
    epochs, _ = run_flight(load_dataset(tmp_path / "ds"), EstimatorConfig(predict_rate=10.0))
    for e in epochs:
        assert e.status == "ok" and contains(e.lo, e.hi, ds.truth_at(e.t)), (e.t, e.kind)
