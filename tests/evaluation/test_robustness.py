"""Measures of `ivpose experiment robustness`: in-bound containment, loss starts, limits."""

from __future__ import annotations

import dataclasses

import pytest

from ivpose.evaluation.robustness import fault_limits, loss_starts, robustness_metrics
from ivpose.model.epoch import Epoch
from ivpose.sim.simulate import simulate_with_truth


@pytest.fixture(scope="module")
def flight():
    return simulate_with_truth("paper-clean", seed=2, duration=2.0)


def _with_errors(ds, truth, errors: dict[int, float]):
    """The flight with detection 0 of frame i off by ``errors[i]`` px in u."""
    dets = list(ds.detections)
    injected = []
    for i, size in errors.items():
        ids, uv = dets[i]
        uv = truth.uv_true[i].copy()
        uv[0, 0] += size if uv[0, 0] < ds.camera.cx else -size
        dets[i] = (ids, uv)
        injected.append({"frame": int(ds.frame_ids[i]), "landmark_id": int(ids[0]),
                         "kind": "outlier"})  # fmt: skip
    return dataclasses.replace(ds, detections=dets, extras={"injected_faults": injected})


def test_fault_limits_separate_invisible_from_gross_faults(flight):
    ds, truth = flight
    # 4.6 px (just beyond the 4.5 px bound) is consistent with the truth's
    # neighbourhood; 60 px is not
    faulty = _with_errors(ds, truth, {3: 4.6, 6: 60.0})
    limits = fault_limits(faulty)
    assert limits == {"n_faulty_frames": 2, "n_multi": 0, "n_invisible": 1,
                      "n_invisible_multi": 0}  # fmt: skip


def _epoch(ds, i: int, inside: bool) -> Epoch:
    t = float(ds.frame_t[i])
    p = ds.truth_at(t) + (0.0 if inside else 1.0)
    return Epoch(t, int(ds.frame_ids[i]), "image", "ok", 4, 1, p - 0.01, p + 0.01, p.copy())


def test_inbound_containment_and_loss_starts(flight):
    ds, truth = flight
    faulty = _with_errors(ds, truth, {1: 8.0, 4: 8.0})
    inside = [True, False, False, True, False, True, True]
    epochs = [_epoch(faulty, i, ok) for i, ok in enumerate(inside)]
    # runs start at frames 1 (one fault) and 4 (one fault); frame 2 is in-bound and missed
    assert loss_starts(faulty, epochs) == [1, 4]
    m = robustness_metrics(faulty, epochs)
    assert m["n_inbound"] == 5
    assert m["containment_inbound"] == pytest.approx(4 / 5)
    assert m["loss_starts_by_faults"] == {"0": 0, "1": 2, "2+": 0}
    assert m["n_loss_episodes"] == 2
    assert m["predict_width_x_cm"] is None  # no predict epoch
