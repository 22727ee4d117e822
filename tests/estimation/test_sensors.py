"""The prior box of an image epoch from sensor rows older than the frame (issue 11, item 1).

The spec lets a reader use the latest attitude/altitude row up to 0.05 s
before the frame; such a row only promises the value at its own time. The
prior at the frame time must therefore hold every (z, roll, pitch)
reachable from the row boxes under any admissible velocity and rate.
"""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import numpy as np
import pytest

from ivpose.estimation.estimator import Estimator, EstimatorConfig, FlightFeed, run_flight
from ivpose.estimation.frame import prior_box
from ivpose.evaluation.score import contains
from ivpose.model.angles import angle_contained, wrap_angle
from ivpose.model.flight import Dataset
from ivpose.model.measurements import Detections
from ivpose.sim.simulate import simulate


def _prior(ds: Dataset, i: int) -> tuple[np.ndarray, np.ndarray]:
    """The estimator's prior at frame index ``i``, given the flight's rows up to that time."""
    est = Estimator.for_flight(ds)
    t = float(ds.frame_t[i])
    FlightFeed(ds, est).until(t)
    return est.prior(t)


#: The prior's "any angle" interval (yaw), also used for an unknown roll or pitch.
ANY_LO, ANY_HI = (float(b[5]) for b in prior_box(0.0, 0.0, 0.0, 0.0, 0.0))


@pytest.fixture(scope="module")
def template() -> Dataset:
    return simulate("paper-clean", seed=0, duration=0.5)


def _without_frame_rows(ds: Dataset) -> Dataset:
    """The flight with the attitude/altitude rows at frame times off the 100 Hz grid deleted.

    Every frame then uses a grid row up to 9 ms older than itself, each row
    still within its bound at its own time (the issue's reproduction).
    """
    ms = np.round(ds.frame_t * 1000.0).astype(np.int64)
    off_grid = ms[ms % 10 != 0]
    rows = {}
    for name in ("attitude", "altitude"):
        a = getattr(ds, name)
        rows[name] = a[~np.isin(np.round(a[:, 0] * 1000.0).astype(np.int64), off_grid)]
    return dataclasses.replace(ds, **rows)


def _miss(ds: Dataset, epochs) -> list[tuple[float, str]]:
    return [
        (e.t, e.kind)
        for e in epochs
        if e.status == "ok" and not contains(e.lo, e.hi, ds.truth_at(e.t))
    ]


# --- the reproduction ------------------------------------------------------


@pytest.fixture(scope="module")
def stale_flight() -> Dataset:
    ds = _without_frame_rows(simulate("paper-clean", seed=0, duration=8.0))
    ages = [ds.frame_t[i] - ds.attitude[ds.sensor_rows(i)[1], 0] for i in range(ds.n_frames)]
    assert 0.005 < max(ages) < 0.01 and sum(a > 0 for a in ages) > ds.n_frames / 2
    return ds


@pytest.mark.parametrize("prediction", [True, False])
def test_stale_rows_flight_contains_the_truth(stale_flight: Dataset, prediction: bool) -> None:
    cfg = EstimatorConfig() if prediction else EstimatorConfig(use_prediction=False, predict_rate=0)
    epochs, stats = run_flight(stale_flight, cfg)
    assert stats.n_faults == 0
    assert sum(e.kind == "image" and e.status == "ok" for e in epochs) == stale_flight.n_frames
    assert _miss(stale_flight, epochs) == []


def test_track_association_domain_uses_the_propagated_prior(stale_flight: Dataset) -> None:
    """``ivpose track`` starts each frame from the same propagated prior as the estimator."""
    ds = stale_flight
    est = Estimator.for_flight(ds, EstimatorConfig(predict_rate=0))
    feed = FlightFeed(ds, est)
    for i in range(ds.n_frames):
        t = float(ds.frame_t[i])
        feed.until(t)
        lo, hi, _ = est.domain(t)
        assert contains(lo, hi, ds.truth_at(t)), i
        assert np.array_equal(est.prior(t)[0], _prior(ds, i)[0])
        ids, uv = ds.detections[i]
        assert est.update(t, Detections(ids, uv), int(ds.frame_ids[i])).status == "ok"


def test_rows_at_the_frame_time_give_exactly_the_old_prior(template: Dataset) -> None:
    b = template.bounds
    for i in range(template.n_frames):
        old = prior_box(*template.sensor_prior(i), b.altitude, b.attitude)
        new = _prior(template, i)
        assert np.array_equal(old[0], new[0]) and np.array_equal(old[1], new[1])


# --- exact and bang-bang reasoning ---------------------------------------------------

T_FRAME_MS = 100
#: Velocity rows every 10 ms: measured (v, ω) and the bounds used below.
VEL_BOUND, RATE_BOUND = 0.3, 0.05
ALT_BOUND, ATT_BOUND = 0.002, 0.003


def _velocity_rows() -> np.ndarray:
    t = np.arange(0, T_FRAME_MS + 1, 10) / 1000.0
    k = np.arange(len(t))
    v = np.column_stack([1.0 + 0.1 * np.sin(k), -0.5 + 0.1 * np.cos(k), 0.4 + 0 * k])
    w = np.column_stack([0.3 + 0.02 * np.sin(k), -0.2 + 0 * k, 0.4 - 0.02 * np.cos(k)])
    return np.column_stack([t, v, w])


def _tilt_rates(roll, pitch, w):
    """(z', roll', pitch') factors: the spec's Euler rates and the z row of R_wr."""
    sr, cr = np.sin(roll), np.cos(roll)
    q = w[..., 1] * sr + w[..., 2] * cr
    return w[..., 0] + np.tan(pitch) * q, w[..., 1] * cr - w[..., 2] * sr


def _z_rate(roll, pitch, v):
    sp, cp = np.sin(pitch), np.cos(pitch)
    return -sp * v[..., 0] + cp * np.sin(roll) * v[..., 1] + cp * np.cos(roll) * v[..., 2]


def _trajectories(rng, vel, start_ms, roll0, pitch0, inputs_lo, inputs_hi):
    """(z - z(start), roll, pitch) every ms from ``start_ms`` to the frame, RK4 with 1 ms steps.

    The inputs are measurable functions with values in the row boxes: one
    trajectory in two is bang-bang (each component held for 5 ms at an end
    of its box, or one time in five anywhere inside, then switched); the
    others steer greedily to the extremes: the velocity maximizing or
    minimizing z' (z' is linear in v, which moves nothing else), or the
    rates maximizing or minimizing pitch' or roll', re-chosen every step.
    """
    m = roll0.shape[0]
    mode = rng.integers(-3, 4, m) * (rng.random(m) < 0.5)  # 0 = bang-bang, ±1 z, ±2 pitch, ±3 roll
    out = {start_ms: (np.zeros(m), roll0.copy(), pitch0.copy())}
    dz, r, p = np.zeros(m), roll0.copy(), pitch0.copy()
    u = None
    for t in range(start_ms, T_FRAME_MS):
        row = int(np.searchsorted(vel[:, 0], t / 1000.0 + 1e-9, side="right")) - 1
        lo, hi = inputs_lo[row], inputs_hi[row]
        if (t - start_ms) % 5 == 0:
            pick = rng.random((m, 6))
            inside = lo + (hi - lo) * rng.random((m, 6))
            u = np.where(pick < 0.4, lo, np.where(pick < 0.8, hi, inside))
        greedy = u.copy()
        sign = np.sign(mode)[:, None]
        z_row = np.column_stack([-np.sin(p), np.cos(p) * np.sin(r), np.cos(p) * np.cos(r)])
        pitch_row = np.column_stack([0 * r, np.cos(r), -np.sin(r)])
        roll_row = np.column_stack([1 + 0 * r, np.tan(p) * np.sin(r), np.tan(p) * np.cos(r)])
        for level, cols, gain in ((1, slice(0, 3), z_row), (2, slice(3, 6), pitch_row)):
            up = sign * gain > 0
            greedy[:, cols] = np.where(
                np.abs(mode)[:, None] == level, np.where(up, hi[cols], lo[cols]), greedy[:, cols]
            )
        up = sign * roll_row > 0
        greedy[:, 3:] = np.where(
            np.abs(mode)[:, None] == 3, np.where(up, hi[3:], lo[3:]), greedy[:, 3:]
        )
        w = greedy

        def f(r_, p_, w=w):
            dr, dp = _tilt_rates(r_, p_, w[:, 3:])
            return _z_rate(r_, p_, w[:, :3]), dr, dp

        h = 1e-3
        k1 = f(r, p)
        k2 = f(r + 0.5 * h * k1[1], p + 0.5 * h * k1[2])
        k3 = f(r + 0.5 * h * k2[1], p + 0.5 * h * k2[2])
        k4 = f(r + h * k3[1], p + h * k3[2])
        dz = dz + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        r = r + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        p = p + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        out[t + 1] = (dz.copy(), r.copy(), p.copy())
    return out


def _box_points(rng, value, bound, m):
    """``m`` points of ``value ± bound``: its two ends half of the time, else uniform."""
    pick = rng.random(m)
    inner = value + bound * rng.uniform(-1.0, 1.0, m)
    return np.where(pick < 0.25, value - bound, np.where(pick < 0.5, value + bound, inner))


LAYOUTS = {
    # name: altitude row time, attitude row times (ms), initial roll
    "same time": (60, [60], 0.3),
    "attitude older": (80, [60], 0.3),
    "altitude older": (60, [55, 90], 0.3),
    "altitude older, roll wraps past pi": (60, [55, 90], math.pi - 0.002),
    "altitude at the frame time": (100, [60], -0.4),
}


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_propagated_prior_holds_every_reachable_state(template: Dataset, layout: str) -> None:
    alt_ms, att_ms, roll_start = LAYOUTS[layout]
    rng = np.random.default_rng(len(layout))
    vel = _velocity_rows()
    u_lo = vel[:, 1:] - np.array([VEL_BOUND] * 3 + [RATE_BOUND] * 3)
    u_hi = vel[:, 1:] + np.array([VEL_BOUND] * 3 + [RATE_BOUND] * 3)
    start = min([alt_ms, *att_ms])
    # nominal trajectory (measured inputs) gives the row values
    nominal = _trajectories(
        rng, vel, start, np.array([roll_start]), np.array([0.2]), vel[:, 1:], vel[:, 1:]
    )
    z_alt = 1.0
    att_rows = [[t / 1000.0, nominal[t][1][0], nominal[t][2][0]] for t in att_ms]
    att = np.array(att_rows)
    att[:, 1:] = wrap_angle(att[:, 1:])  # as a writer would store them
    bounds = dataclasses.replace(
        template.bounds,
        altitude=ALT_BOUND,
        attitude=ATT_BOUND,
        velocity=VEL_BOUND,
        angular_rate=RATE_BOUND,
    )
    ds = dataclasses.replace(
        template,
        bounds=bounds,
        frame_t=np.array([T_FRAME_MS / 1000.0]),
        frame_ids=np.array([0]),
        detections=[(np.zeros(0, np.int64), np.zeros((0, 2)))],
        attitude=att,
        altitude=np.array([[alt_ms / 1000.0, z_alt]]),
        velocity=vel,
        frame_t_text=None,
    )
    lo, hi = _prior(ds, 0)
    assert np.isfinite(lo[2:]).all() and np.isfinite(hi[2:]).all()
    assert (lo[5], hi[5]) == (ANY_LO, ANY_HI) and np.isinf(lo[:2]).all() and np.isinf(hi[:2]).all()

    # admissible trajectories: start in the first row's box, satisfy every row
    m = 4000
    first = att_rows[0] if att_ms[0] == start else None
    r0 = _box_points(rng, nominal[start][1][0], ATT_BOUND, m)
    p0 = _box_points(rng, nominal[start][2][0], ATT_BOUND, m)
    if first is None:  # the altitude row comes first: any tilt near the nominal one
        r0 = nominal[start][1][0] + rng.uniform(-0.01, 0.01, m)
        p0 = nominal[start][2][0] + rng.uniform(-0.01, 0.01, m)
    traj = _trajectories(rng, vel, start, r0, p0, u_lo, u_hi)
    ok = np.ones(m, bool)
    for t_ms, (_, r_row, p_row) in zip(att_ms, att_rows, strict=True):
        _, r, p = traj[t_ms]
        ok &= angle_contained(r_row - ATT_BOUND, r_row + ATT_BOUND, r)
        ok &= np.abs(p - p_row) <= ATT_BOUND
    assert ok.sum() > m / 10
    # z is free to start anywhere: place z(t_alt) anywhere in the altitude box
    z_at_alt = _box_points(rng, z_alt, ALT_BOUND, m)
    dz, r, p = traj[T_FRAME_MS]
    z = z_at_alt + dz - traj[alt_ms][0]
    z, r, p = z[ok], r[ok], p[ok]
    slack = 1e-9  # RK4 truncation of the sampled trajectories
    assert np.all((lo[2] - slack <= z) & (z <= hi[2] + slack)), layout
    assert np.all(angle_contained(lo[3] - slack, hi[3] + slack, r)), layout
    assert np.all((lo[4] - slack <= p) & (p <= hi[4] + slack)), layout
    # and close to the sampled hull (first-order method over <= 45 ms; measured <= 3.2 % wider)
    for name, k, values in (("z", 2, z), ("roll", 3, r), ("pitch", 4, p)):
        sampled = values.max() - values.min()
        assert hi[k] - lo[k] <= 1.05 * sampled + 1e-9, (layout, name, hi[k] - lo[k], sampled)
    if alt_ms == T_FRAME_MS:  # measured at the frame time: exactly the row's box
        assert (lo[2], hi[2]) == tuple(prior_box(z_alt, 0, 0, ALT_BOUND, 0)[k][2] for k in (0, 1))


def test_level_flight_z_is_the_exact_reachable_interval(template: Dataset) -> None:
    """Roll = pitch = 0 exactly, no rotation: z' = vz, so z(t) is known in closed form."""
    vel = _velocity_rows()
    vel[:, 4:] = 0.0
    bounds = dataclasses.replace(template.bounds, altitude=0.002, attitude=0.0, velocity=0.1)
    bounds = dataclasses.replace(bounds, angular_rate=0.0)
    t_row, t_frame, z_row = 0.063, 0.1, 1.25
    ds = dataclasses.replace(
        template,
        bounds=bounds,
        frame_t=np.array([t_frame]),
        frame_ids=np.array([0]),
        detections=[(np.zeros(0, np.int64), np.zeros((0, 2)))],
        attitude=np.array([[t_row, 0.0, 0.0]]),
        altitude=np.array([[t_row, z_row]]),
        velocity=vel,
        frame_t_text=None,
    )
    lo, hi = _prior(ds, 0)
    # exact: z(t) = z(t_row) + ∫ vz, vz within each row's value ± bound
    f = Fraction
    z_lo, z_hi = f(z_row) - f(bounds.altitude), f(z_row) + f(bounds.altitude)
    edges = [f(t_row)] + [f(t) for t in vel[:, 0] if t_row < t < t_frame] + [f(t_frame)]
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        row = int(np.searchsorted(vel[:, 0], float(a), side="right")) - 1
        vz = f(vel[row, 3])
        z_lo += (vz - f(bounds.velocity)) * (b - a)
        z_hi += (vz + f(bounds.velocity)) * (b - a)
    assert f(lo[2]) <= z_lo and z_hi <= f(hi[2])
    assert float(z_lo - f(lo[2])) < 1e-12 and float(f(hi[2]) - z_hi) < 1e-12
    assert abs(lo[3]) < 1e-300 and abs(hi[3]) < 1e-300  # no rotation: the row's box


def test_rows_before_the_first_velocity_row_are_unknown(template: Dataset) -> None:
    """Nothing bounds the motion before the velocity data: z unbounded, tilt any angle."""
    vel = _velocity_rows()
    vel[:, 0] += 0.02  # velocity known from 20 ms on
    ds = dataclasses.replace(
        template,
        frame_t=np.array([0.04]),
        frame_ids=np.array([0]),
        detections=[(np.zeros(0, np.int64), np.zeros((0, 2)))],
        attitude=np.array([[0.01, 0.1, 0.2]]),
        altitude=np.array([[0.03, 1.0]]),
        velocity=vel,
        frame_t_text=None,
    )
    lo, hi = _prior(ds, 0)
    assert (lo[3], hi[3]) == (ANY_LO, ANY_HI) and (lo[4], hi[4]) == (ANY_LO, ANY_HI)
    # the altitude row is propagated 10 ms with |z'| <= |v_b| (tilt unknown): about ±1.5 cm
    assert 0.98 < lo[2] < 0.99 and 1.01 < hi[2] < 1.02
    ds.altitude[0, 0] = 0.015
    lo, hi = _prior(ds, 0)
    assert lo[2] == -np.inf and hi[2] == np.inf


def test_row_store_keeps_the_live_rows_in_order_with_bounded_memory():
    """Appends at the end and drops at the front give the rows a list would, in little memory."""
    from ivpose.estimation.rowstore import MIN_CAPACITY, RowStore

    rng = np.random.default_rng(0)
    store, ref, t, most = RowStore((), (2,)), [], 0.0, 0
    for _ in range(2000):
        m = int(rng.integers(0, 5))
        times = t + np.arange(1, m + 1, dtype=float)
        vals = rng.normal(size=(m, 2))
        t += m
        store.append(times, vals)
        ref.extend(zip(times.tolist(), vals.tolist(), strict=True))
        most = max(most, len(ref))
        k = int(rng.integers(0, 4))
        store.drop_front(k)
        del ref[:k]
        assert len(store) == len(ref)
        assert store.view(0).tolist() == [r[0] for r in ref]
        assert store.view(1).tolist() == [r[1] for r in ref]
        assert store.view(0).flags.c_contiguous and store.view(1).flags.c_contiguous
        assert store._data[0].shape[0] <= max(MIN_CAPACITY, 2 * most)


def test_flight_feed_gives_the_rows_up_to_each_time_in_any_order_of_calls():
    """``until(t)`` hands over exactly the rows with time <= t not given yet (searchsorted rule)."""
    ds = simulate("paper", seed=1, duration=3.0)
    est = Estimator.for_flight(ds, EstimatorConfig())
    feed = FlightFeed(ds, est)
    given = {"velocity": 0, "attitude": 0, "altitude": 0}
    ts = [0.2, 0.2, 0.5, float(ds.attitude[10, 0]), 0.3, 1.0, float(ds.velocity[150, 0]), 2.0]
    for t in [*ts, float("nan")]:
        feed.until(t)
        for name in given:
            table = getattr(ds, name)
            given[name] = max(given[name], int(np.searchsorted(table[:, 0], t, side="right")))
        assert len(est.predictor.times) == given["velocity"]
        assert len(est.sensors.attitude.rows) == given["attitude"]
        assert len(est.sensors.altitude.rows) == given["altitude"]
    assert given["velocity"] == len(ds.velocity)  # NaN: every row, as searchsorted puts NaN last
    # the rows' input boxes, computed once for the table, are those of the checked path
    ref = Estimator.for_flight(ds, EstimatorConfig())
    ref.add_velocity(ds.velocity)
    assert est.predictor.rows_lo.tobytes() == ref.predictor.rows_lo.tobytes()
    assert est.predictor.rows_hi.tobytes() == ref.predictor.rows_hi.tobytes()
    assert est.sensors.attitude.rows.tobytes() == np.asarray(ds.attitude, float).tobytes()


def test_flight_feed_refuses_unordered_rows_as_a_live_estimator_does():
    """A table whose times do not increase is handed over row by row with the checks."""
    ds = simulate("paper", seed=1, duration=2.0)
    ds.attitude[20, 0] = ds.attitude[19, 0]
    est = Estimator.for_flight(ds, EstimatorConfig())
    with pytest.raises(ValueError, match="attitude times must increase strictly"):
        FlightFeed(ds, est).until(2.0)
