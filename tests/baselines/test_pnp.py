"""Tests of the frame-by-frame PnP baseline."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ivpose.baselines.pnp import (
    MIN_POINTS,
    camera_from_robot_pose,
    robot_pose_from_camera,
    run_pnp,
    solve_frame,
)
from ivpose.io.results import check_epochs
from ivpose.model.angles import wrap_angle

POS_TOL = 1e-4  # 0.1 mm
ANG_TOL = np.radians(0.01)


def _pose_error(est: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    d = np.asarray(est) - np.asarray(truth)
    return float(np.max(np.abs(d[:3]))), float(np.max(np.abs(wrap_angle(d[3:]))))


@pytest.mark.parametrize("name", ["forward", "distorted"])
def test_robot_pose_conversion_inverts_camera_pose_world(cameras, name):
    cam = cameras[name]
    rng = np.random.default_rng(1)
    for _ in range(50):
        pose = np.concatenate(
            [rng.uniform(-5, 5, 3), rng.uniform(-1.2, 1.2, 2), rng.uniform(-np.pi, np.pi, 1)]
        )
        R_cw, t_cw = cam.camera_pose_world(pose)
        back = robot_pose_from_camera(cam, R_cw, t_cw)
        assert np.allclose(back[:3], pose[:3], atol=1e-12)
        assert np.allclose(wrap_angle(back[3:] - pose[3:]), 0.0, atol=1e-12)
        # and OpenCV's projection with (rvec, tvec) is the camera's own projection
        pts = np.array([[6.0, 0.5, 1.0], [4.0, -1.0, 0.2]]) + pose[:3]
        rvec, tvec = camera_from_robot_pose(cam, pose)
        ours = cam.world_to_camera(pose, pts)
        theirs = (cv2.Rodrigues(rvec)[0] @ pts.T).T + tvec
        assert np.allclose(ours, theirs, atol=1e-12)


@pytest.mark.parametrize("name", ["forward", "distorted"])
@pytest.mark.parametrize("ransac", [False, True])
def test_noise_free_frames_recover_truth(flight, cameras, name, ransac):
    ds, truth = flight(cameras[name])
    epochs, counts = run_pnp(ds, ransac=ransac)
    assert len(epochs) == ds.n_frames and counts["skipped"] == 0 and counts["failed"] == 0
    check_epochs(ds, epochs)
    for e, p in zip(epochs, truth, strict=True):
        assert e.status == "ok" and e.kind == "image" and e.lo is None and e.hi is None
        pos, ang = _pose_error(e.estimate, p)
        assert pos < POS_TOL and ang < ANG_TOL, (e.t, pos, np.degrees(ang))
        assert e.extra["rms_px"] < 1e-4


def test_frames_with_fewer_than_four_detections_are_skipped_and_counted(flight):
    keep = {0: 3, 1: 0, 2: 1, 5: 3}  # frame index -> detections kept

    def hook(i, ids, uv):
        n = keep.get(i, len(ids))
        return ids[:n], uv[:n]

    ds, truth = flight(detections_hook=hook)
    for ransac in (False, True):
        epochs, counts = run_pnp(ds, ransac=ransac)
        assert counts == {
            "frames": ds.n_frames,
            "solved": ds.n_frames - 4,
            "skipped": 4,
            "failed": 0,
        }
        check_epochs(ds, epochs)  # still one image epoch per frame
        for i, e in enumerate(epochs):
            if i in keep:
                assert e.status == "fault" and e.estimate is None
                assert e.extra == {"pnp_fault": "skipped"} and e.n_landmarks == 0
            else:
                assert e.status == "ok" and e.n_landmarks >= MIN_POINTS
                assert _pose_error(e.estimate, truth[i])[0] < POS_TOL


def test_ransac_rejects_an_outlier_plain_pnp_does_not(flight):
    ds, truth = flight()
    i = max(range(ds.n_frames), key=lambda k: len(ds.detections[k][0]))
    ids, uv = ds.detections[i]
    assert len(ids) >= 6
    bad = uv.copy()
    bad[2] += (40.0, -25.0)
    pts = ds.landmarks[ids - 1]
    plain = solve_frame(ds.camera, pts, bad)
    robust = solve_frame(ds.camera, pts, bad, ransac=True, threshold=9.0)
    assert _pose_error(plain.pose, truth[i])[0] > 0.01
    assert robust is not None and 2 not in robust.inliers and len(robust.inliers) == len(ids) - 1
    pos, ang = _pose_error(robust.pose, truth[i])
    assert pos < POS_TOL and ang < ANG_TOL
    assert robust.method.startswith("ransac+")


def test_solve_frame_refuses_three_points(flight):
    ds, _ = flight()
    ids, uv = ds.detections[0]
    assert solve_frame(ds.camera, ds.landmarks[ids[:3] - 1], uv[:3]) is None
    assert solve_frame(ds.camera, ds.landmarks[ids[:3] - 1], uv[:3], ransac=True) is None


def test_does_not_read_ground_truth(flight):
    ds, _ = flight()
    ds.groundtruth = None
    epochs, _ = run_pnp(ds)
    assert all(e.status == "ok" for e in epochs)


def test_simulated_paper_clean_flight():
    simulate = pytest.importorskip("ivpose.sim.simulate").simulate
    ds = simulate("paper-clean", seed=0)
    threshold = 2.0 * ds.bounds.pixel
    for ransac in (False, True):
        epochs, counts = run_pnp(ds, ransac=ransac)
        assert counts["solved"] + counts["skipped"] + counts["failed"] == ds.n_frames
        assert counts["solved"] >= 0.8 * ds.n_frames
        err = []
        for e in epochs:
            if e.status != "ok":
                continue
            # the SQPnP fallback: no far-off solution is kept on clean data
            assert e.extra["rms_px"] <= threshold
            truth = ds.truth_at(e.t)
            err.append(np.hypot(*(e.estimate[:2] - truth[:2])))
        assert np.mean(err) < 0.20 and np.max(err) < 0.5
