"""Result folders: epochs.csv, estimate.tum, summary.json; all-or-nothing writes."""

from __future__ import annotations

import csv
import dataclasses
import json
import random
from pathlib import Path

import numpy as np
import pytest

from ivpose.evaluation.score import summarize
from ivpose.io.results import ResultError, read_results, write_results
from ivpose.model.camera import euler_zyx_to_matrix
from ivpose.model.epoch import Epoch
from ivpose.model.flight import Dataset
from ivpose.sim.simulate import simulate

SPEC_HEADER = (
    "t,frame,kind,status,n_landmarks,n_boxes,x_lo,x_hi,y_lo,y_hi,z_lo,z_hi,roll_lo,roll_hi,"
    "pitch_lo,pitch_hi,yaw_lo,yaw_hi,x,y,z,roll,pitch,yaw"
)
HALF = np.array([0.2, 0.15, 0.001, 0.002, 0.002, 0.05])


@pytest.fixture(scope="module")
def ds() -> Dataset:
    return simulate("paper", duration=3.0)  # 22 frames


def make_epochs(ds: Dataset) -> list[Epoch]:
    """Image epochs (every 5th a fault, frame 1 unbounded in x) and two predicts per gap."""
    out = []
    for i, t in enumerate(ds.frame_t):
        truth = ds.truth_at(float(t))
        lo, hi = truth - HALF, truth + HALF
        if i == 1:
            lo[0], hi[0] = -np.inf, np.inf
        status = "fault" if i % 5 == 4 else "ok"
        est = (lo + hi) / 2 if i != 1 else truth.copy()
        out.append(Epoch(float(t), int(ds.frame_ids[i]), "image", status, 4, 17, lo, hi, est,
                         extra={"time_ms": 2.5 + i, "solver": "sivia"}))  # fmt: skip
        for dt in (0.04, 0.08):
            tp = float(t) + dt
            if tp < ds.frame_t[-1]:
                p = ds.truth_at(tp)
                out.append(Epoch(tp, None, "predict", "ok", 0, 1, p - 2 * HALF, p + 2 * HALF, p))
    return out


@pytest.fixture
def written(tmp_path: Path, ds: Dataset) -> tuple[Path, list[Epoch], dict]:
    epochs = make_epochs(ds)
    random.Random(0).shuffle(epochs)  # the writer sorts
    out = tmp_path / "run"
    summary = write_results(
        out, ds, epochs, summarize(ds, epochs, {"runtime_s": 1.25, "epsilon": np.float64(0.01)})
    )
    return out, epochs, summary


def rows(out: Path) -> list[dict[str, str]]:
    with (out / "epochs.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def test_header_exactly_the_spec(written) -> None:
    out, _, _ = written
    header = (out / "epochs.csv").read_text().splitlines()[0]
    assert header == SPEC_HEADER + ",time_ms,solver"  # extension columns after the spec ones


def test_header_without_extras(tmp_path: Path, ds: Dataset) -> None:
    epochs = make_epochs(ds)
    for e in epochs:
        e.extra = {}
    write_results(tmp_path / "r", ds, epochs, summarize(ds, epochs, {}))
    assert (tmp_path / "r" / "epochs.csv").read_text().splitlines()[0] == SPEC_HEADER


def test_rows_sorted_and_one_image_row_per_frame(written, ds: Dataset) -> None:
    out, _, _ = written
    r = rows(out)
    t = [float(x["t"]) for x in r]
    assert t == sorted(t)
    image = [x for x in r if x["kind"] == "image"]
    assert sorted(int(x["frame"]) for x in image) == sorted(ds.frame_ids.tolist())
    frames_text = dict(zip(ds.frame_ids.tolist(), ds.frame_t_text, strict=True))
    assert all(x["t"] == frames_text[int(x["frame"])] for x in image)  # exact frames.csv text
    assert all(x["frame"] == "" for x in r if x["kind"] == "predict")


def test_fault_rows_have_empty_bounds(written) -> None:
    out, _, _ = written
    cols = SPEC_HEADER.split(",")[6:]
    faults = [x for x in rows(out) if x["status"] == "fault"]
    assert len(faults) == 4
    assert all(x[c] == "" for x in faults for c in cols)
    assert all(x["n_landmarks"] == "4" for x in faults)


def test_inf_written_as_inf(written) -> None:
    out, _, _ = written
    row = next(x for x in rows(out) if x["frame"] == "1")
    assert (row["x_lo"], row["x_hi"]) == ("-inf", "inf")


def test_tum_file(written, ds: Dataset) -> None:
    out, epochs, _ = written
    lines = (out / "estimate.tum").read_text().splitlines()
    ok_image = sorted((e for e in epochs if e.kind == "image" and e.status == "ok"),
                      key=lambda e: e.t)  # fmt: skip
    assert len(lines) == len(ok_image)
    for line, e in zip(lines, ok_image, strict=True):
        vals = [float(v) for v in line.split(" ")]
        assert len(vals) == 8
        assert vals[0] == e.t and np.allclose(vals[1:4], e.estimate[:3], rtol=0, atol=0)
        qx, qy, qz, qw = vals[4:]
        assert abs(qx * qx + qy * qy + qz * qz + qw * qw - 1.0) < 1e-12
        R = np.array([  # rotation of a unit quaternion (Hamilton, as evo reads TUM)
            [1 - 2 * (qy**2 + qz**2), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
            [2 * (qx * qy + qz * qw), 1 - 2 * (qx**2 + qz**2), 2 * (qy * qz - qx * qw)],
            [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx**2 + qy**2)],
        ])  # fmt: skip
        assert np.allclose(R, euler_zyx_to_matrix(*e.estimate[3:]), atol=1e-12)


def test_tum_quaternion_of_a_known_pose(tmp_path: Path, ds: Dataset) -> None:
    epochs = make_epochs(ds)
    first = next(e for e in epochs if e.frame == 0)
    first.estimate = np.array([1.0, 2.0, 3.0, 0.0, 0.0, np.pi / 2])  # yaw 90 deg
    write_results(tmp_path / "r", ds, epochs, summarize(ds, epochs, {}))
    line = (tmp_path / "r" / "estimate.tum").read_text().splitlines()[0].split()
    assert line[0] == ds.frame_t_text[0]
    assert np.allclose([float(v) for v in line[4:]], [0, 0, np.sqrt(0.5), np.sqrt(0.5)])


def _tum_rows(path: Path) -> np.ndarray:
    """A TUM file parsed as evo does (space-separated, 8 columns)."""
    return np.loadtxt(path, delimiter=" ", ndmin=2)


def test_groundtruth_tum_beside_estimate(written, ds: Dataset) -> None:
    """Both sides of an evo comparison, in the same format, times and frames."""
    out, _, _ = written
    gt = _tum_rows(out / "groundtruth.tum")
    est = _tum_rows(out / "estimate.tum")
    assert gt.shape == (len(ds.groundtruth), 8)
    assert np.array_equal(gt[:, :4], ds.groundtruth[:, :4])  # t and position, bit for bit
    for row, truth in zip(gt, ds.groundtruth, strict=True):
        qx, qy, qz, qw = row[4:]
        R = np.array([
            [1 - 2 * (qy**2 + qz**2), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
            [2 * (qx * qy + qz * qw), 1 - 2 * (qx**2 + qz**2), 2 * (qy * qz - qx * qw)],
            [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx**2 + qy**2)],
        ])  # fmt: skip
        assert np.allclose(R, euler_zyx_to_matrix(*truth[4:]), atol=1e-12)
    # every estimate time is a ground-truth time (the simulator has a row at every frame)
    assert set(est[:, 0]) <= set(gt[:, 0])


def test_groundtruth_tum_only_with_ground_truth(tmp_path: Path, ds: Dataset) -> None:
    epochs = make_epochs(ds)
    write_results(tmp_path / "r", ds, epochs, summarize(ds, epochs, {}))
    assert (tmp_path / "r" / "groundtruth.tum").is_file()
    blind = dataclasses.replace(ds, groundtruth=None)
    write_results(tmp_path / "r", blind, epochs, summarize(blind, epochs, {}))  # stale: removed
    assert not (tmp_path / "r" / "groundtruth.tum").exists()
    assert (tmp_path / "r" / "estimate.tum").is_file()


def test_trajectory_named_after_the_method(tmp_path: Path, ds: Dataset) -> None:
    epochs = make_epochs(ds)
    summary = summarize(ds, epochs, {})
    write_results(tmp_path / "r", ds, epochs, summary, trajectory_name="ekf")
    text = (tmp_path / "r" / "estimate.tum").read_text()
    assert text and (tmp_path / "r" / "ekf.tum").read_text() == text
    for bad in ("estimate", "groundtruth", "../x", "a/b", ".hidden"):
        with pytest.raises(ResultError, match="trajectory name"):
            write_results(tmp_path / "bad", ds, epochs, summary, trajectory_name=bad)
        assert not (tmp_path / "bad").exists()


def test_read_back(written) -> None:
    out, epochs, _ = written
    back = read_results(out)
    ref = sorted(epochs, key=lambda e: (e.t, e.kind == "image"))
    assert len(back) == len(ref)
    for a, b in zip(back, ref, strict=True):
        assert (a.t, a.frame, a.kind, a.status, a.n_landmarks, a.n_boxes) == (
            b.t, b.frame, b.kind, b.status, b.n_landmarks, b.n_boxes,
        )  # fmt: skip
        if b.status == "fault":
            assert a.lo is None and a.hi is None and a.estimate is None
        else:
            assert np.array_equal(a.lo, b.lo) and np.array_equal(a.hi, b.hi)
            assert np.array_equal(a.estimate, b.estimate)
        assert a.extra == b.extra


def test_summary(written, ds: Dataset) -> None:
    out, epochs, summary = written
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk == summary
    assert summary["n_image"] == ds.n_frames == 22
    assert summary["n_faults"] == 4 and summary["fault_rate"] == pytest.approx(4 / 22)
    assert summary["n_predict"] == len(epochs) - 22
    assert summary["mean_width"]["y"] == pytest.approx(0.3)
    assert summary["n_unbounded"]["x"] == 1
    assert summary["containment_rate"] == 1.0
    assert summary["err2d_cm"]["max"] < 1e-6
    assert summary["meta"] == {"runtime_s": 1.25, "epsilon": 0.01}


def test_summary_without_truth(tmp_path: Path, ds: Dataset) -> None:
    no_truth = simulate("paper", duration=3.0)
    epochs = make_epochs(no_truth)
    no_truth.groundtruth = None
    s = write_results(tmp_path / "r", no_truth, epochs, summarize(no_truth, epochs, {}))
    assert "err2d_cm" not in s and "containment_rate" not in s
    assert s["n_faults"] == 4


def _fails(tmp_path: Path, ds: Dataset, epochs: list[Epoch], match: str) -> None:
    out = tmp_path / "run"
    with pytest.raises(ResultError, match=match):
        write_results(out, ds, epochs, {})
    assert list(tmp_path.iterdir()) == []  # nothing written, no temp folder left


def test_missing_frame_writes_nothing(tmp_path: Path, ds: Dataset) -> None:
    epochs = [e for e in make_epochs(ds) if e.frame != 7]
    _fails(tmp_path, ds, epochs, r"1 frame\(s\) without an image epoch, e.g. \[7\]")


def test_duplicate_image_epoch_writes_nothing(tmp_path: Path, ds: Dataset) -> None:
    epochs = make_epochs(ds)
    epochs.append(next(e for e in epochs if e.frame == 3))
    _fails(tmp_path, ds, epochs, "second image epoch for frame 3")


def test_image_epoch_off_frame_time(tmp_path: Path, ds: Dataset) -> None:
    epochs = make_epochs(ds)
    next(e for e in epochs if e.frame == 2).t += 0.001
    _fails(tmp_path, ds, epochs, "is not frame 2's t")


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda e: setattr(e, "lo", np.full(6, np.nan)), "NaN"),
        (lambda e: setattr(e, "hi", e.lo - 1.0), "lo > hi"),
        (lambda e: setattr(e, "estimate", np.full(6, np.nan)), "non-finite"),
        (lambda e: setattr(e, "hi", None), "lo and hi must be given together"),
        (lambda e: setattr(e, "kind", "guess"), "kind/status"),
        (lambda e: setattr(e, "n_boxes", -1), "negative"),
        (lambda e: setattr(e, "extra", {"x": 1.0}), "extra columns may not reuse"),
    ],
)
def test_bad_epoch_writes_nothing(tmp_path: Path, ds: Dataset, change, match: str) -> None:
    epochs = make_epochs(ds)
    change(next(e for e in epochs if e.frame == 2))
    _fails(tmp_path, ds, epochs, match)


def test_failed_write_keeps_previous_results(tmp_path: Path, ds: Dataset) -> None:
    out = tmp_path / "run"
    write_results(out, ds, make_epochs(ds), summarize(ds, make_epochs(ds), {}))
    (out / "plot.png").write_bytes(b"png")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(ResultError):
        write_results(out, ds, make_epochs(ds)[1:], {})
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def _edit(out: Path, lineno: int, col: str, value: str) -> None:
    lines = (out / "epochs.csv").read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[lineno - 1].split(",")
    cells[header.index(col)] = value
    lines[lineno - 1] = ",".join(cells)
    (out / "epochs.csv").write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize(
    "lineno, col, value, match",
    [
        (2, "x_lo", "", "epochs.csv line 2: lower bound columns are partly empty"),
        (2, "kind", "maybe", "epochs.csv line 2: kind 'maybe'"),
        (2, "frame", "", "epochs.csv line 2: frame must be given on image rows"),
        (3, "t", "-5", "epochs.csv line 3: rows are not sorted by t"),
        (2, "yaw_hi", "nan", "epochs.csv line 2: upper bound contains NaN"),
        (2, "n_boxes", "-2", "epochs.csv line 2: n_boxes -2 is negative"),
    ],
)
def test_read_refuses(written, lineno: int, col: str, value: str, match: str) -> None:
    out, _, _ = written
    _edit(out, lineno, col, value)
    with pytest.raises(ResultError, match=match):
        read_results(out)


def test_read_refuses_bad_header(written) -> None:
    out, _, _ = written
    text = (out / "epochs.csv").read_text().replace("x_lo,x_hi", "x_hi,x_lo", 1)
    (out / "epochs.csv").write_text(text)
    with pytest.raises(ResultError, match="epochs.csv line 1: misordered columns"):
        read_results(out)


def test_quaternion_closed_form_matches_scipy() -> None:
    from scipy.spatial.transform import Rotation

    from ivpose.io.results import quaternion_xyzw

    rng = np.random.default_rng(13)
    angles = rng.uniform(-np.pi, np.pi, (500, 3))
    angles[:4] = [[0, 0, 0], [np.pi, 0, 0], [0, np.pi / 2, 0], [0.1, -0.2, -np.pi]]
    for roll, pitch, yaw in angles:
        q = quaternion_xyzw(roll, pitch, yaw)
        ref = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat(canonical=True)
        assert q[3] >= 0.0
        # q and -q are the same rotation; canonical scipy picks qw >= 0 as well
        assert np.allclose(q, ref, rtol=0, atol=1e-15) or (
            abs(q[3]) < 1e-15 and np.allclose(q, -ref, rtol=0, atol=1e-15)
        ), (roll, pitch, yaw, q, ref)


def _read_both(out: Path):
    """``epochs.csv`` read column by column (None: refused) and row by row (or its error)."""
    from ivpose.io.dataset import DatasetError, read_csv_table
    from ivpose.io.results import EPOCH_COLUMNS, _epoch, _epochs_by_column

    try:
        table = read_csv_table(
            out / "epochs.csv", EPOCH_COLUMNS, keep_extra=True,
            required=("t", "kind", "status", "n_landmarks", "n_boxes"),
        )  # fmt: skip
    except DatasetError:  # refused before any row is read (an empty required cell)
        return None, None
    extra = [c for c in table.columns if c not in EPOCH_COLUMNS]
    try:
        by_row = [_epoch(table, k, extra) for k in range(len(table.lines))]
    except Exception as exc:  # noqa: BLE001 - compared below
        by_row = exc
    return _epochs_by_column(table, extra), by_row


def _same_epochs(a: list[Epoch], b: list[Epoch]) -> bool:
    def key(e: Epoch):
        vecs = [None if v is None else v.tolist() for v in (e.lo, e.hi, e.estimate)]
        return (e.t, e.frame, e.kind, e.status, e.n_landmarks, e.n_boxes, vecs, e.extra)

    return [key(e) for e in a] == [key(e) for e in b]


def test_column_reader_equals_the_row_reader(written) -> None:
    """Read column by column, the same epochs as row by row; refused whenever a row is bad.

    Single-cell edits of every kind of column, to values that are valid
    (another number, an int extra, inf) or not (text, NaN, empty, negative,
    a fault row with a domain): the fast reader never accepts a file the
    row reader refuses, and where both accept they agree to the bit.
    """
    out, _, _ = written
    fast, slow = _read_both(out)
    assert fast is not None and _same_epochs(fast, slow)
    original = (out / "epochs.csv").read_text()
    header = original.splitlines()[0].split(",")
    rng = random.Random(5)
    values = ["", "x", "nan", "inf", "-inf", "-1", "0", "7", "2.5", "1e3", "ok", "fault", "image",
              "predict", " 3", "1_0", "-0.0"]  # fmt: skip
    n_refused = n_accepted = 0
    for _ in range(300):
        lines = original.splitlines()
        k = rng.randrange(1, len(lines))
        cells = lines[k].split(",")
        cells[rng.randrange(len(header))] = rng.choice(values)
        lines[k] = ",".join(cells)
        (out / "epochs.csv").write_text("\n".join(lines) + "\n")
        fast, slow = _read_both(out)
        if slow is None:
            continue
        if isinstance(slow, Exception):
            assert fast is None, f"line {k + 1}: the column reader accepts what {slow} refuses"
            n_refused += 1
        elif fast is not None:
            assert _same_epochs(fast, slow), f"line {k + 1}: {cells}"
            n_accepted += 1
    assert n_refused > 50 and n_accepted > 50  # both sides were exercised
