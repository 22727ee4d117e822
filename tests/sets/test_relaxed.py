"""q-relaxed set inversion, fault isolation and the relaxed estimator policies.

Frames are paper-like (section V camera, 6-10 landmarks 2.5-7 m in front,
errors strictly inside the bounds) with k detections moved 40-80 px away
from their true pixel (far outside the 4.5 px bound).

* soundness: with k <= q such faults the truth is in the q-relaxed domain
  (hundreds of seeded frames), and every sampled pose violating at most q
  detections is in it;
* isolation: on frames where the fault is *geometrically distinguishable*
  (defined at :func:`distinguishable`) the robust solver finds q = 1 and
  names exactly the faulty detection; it never names a good detection when
  the number of faults is at most q (a proved property);
* q = 0 is the strict solver, bit for bit; S_1 contains S_0;
* agreement with codac (``qinter``, ``CtcQInter``): same q convention, same
  q-relaxed intersection, and the same hull for a q-relaxed paving built
  from codac's own ``CtcInverse`` contractors;
* estimator: ``restart`` is unchanged; ``relax`` equals the strict solver on
  ``paper-clean`` (no fault, 100 % containment) and has fewer faults than
  ``restart`` on ``paper``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from ivpose.estimation.estimator import EstimatorConfig, run_flight
from ivpose.estimation.frame import prior_box, solve_frame
from ivpose.estimation.relaxed import solve_frame_relaxed, solve_frame_robust, solve_robust_data
from ivpose.evaluation.score import score, summarize
from ivpose.interval.fpu import ensure_round_to_nearest
from ivpose.io.results import read_results, write_results
from ivpose.model.camera import euler_zyx_to_matrix
from ivpose.sets.contractors import FrameData
from ivpose.sets.paving import DEFAULT_EPS, outer_sivia
from ivpose.sets.relaxed import (
    CtcQFrame,
    contract_detection,
    inconsistent_detections,
    qinter_box,
    qrelaxed_once,
    subset,
)
from ivpose.sets.subpaving import Subpaving
from ivpose.sim.simulate import PAPER_CAMERA, paper_bounds, simulate

#: Coarse precision for the many-frame tests (soundness does not depend on ε).
COARSE_EPS = np.array([0.08, 0.08, np.inf, np.inf, np.inf, np.deg2rad(2.0)])


@dataclass
class Frame:
    landmarks: np.ndarray  # nominal (measured) positions (n, 3)
    uv: np.ndarray  # measured pixels (n, 2)
    pose: np.ndarray
    faulty: np.ndarray  # indices of the out-of-bound detections
    prior_lo: np.ndarray
    prior_hi: np.ndarray

    def data(self, keep=None) -> FrameData:
        b = paper_bounds()
        lm, uv = self.landmarks, self.uv
        if keep is not None:
            lm, uv = lm[keep], uv[keep]
        return FrameData.build(PAPER_CAMERA, lm, uv, b.pixel, b.landmark)


def make_frame(rng: np.random.Generator, n: int, k: int, fault_px=(40.0, 80.0)) -> Frame:
    """Paper-like frame with ``n`` landmarks, ``k`` of them detected 40-80 px off."""
    cam, b = PAPER_CAMERA, paper_bounds()
    pose = np.array([
        rng.uniform(-0.5, 0.5), rng.uniform(-3.0, 0.5), rng.uniform(0.8, 1.4),
        *np.deg2rad(rng.uniform(-3.0, 3.0, 2)), np.deg2rad(rng.uniform(-50.0, 50.0)),
    ])  # fmt: skip
    # landmarks: random pixels 20 px inside the image, 2.5-7 m deep, back-projected
    u = rng.uniform(20.0, cam.width - 20.0, n)
    v = rng.uniform(20.0, cam.height - 20.0, n)
    depth = rng.uniform(2.5, 7.0, n)
    p_c = (
        np.column_stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones(n)]) * depth[:, None]
    )
    R_wr = euler_zyx_to_matrix(*pose[3:])
    p_r = p_c @ cam.R_rc.T + cam.t_rc
    lm_true = p_r @ R_wr.T + pose[:3]
    uv_true = cam.project(pose, lm_true)
    uv = uv_true + rng.uniform(-0.9, 0.9, uv_true.shape) * b.pixel
    faulty = rng.choice(n, size=k, replace=False)
    for j in faulty:
        ang = rng.uniform(0.0, 2.0 * np.pi)
        uv[j] += rng.uniform(*fault_px) * np.array([np.cos(ang), np.sin(ang)])
    lm = lm_true + rng.uniform(-0.8, 0.8, lm_true.shape) * b.landmark
    z, roll, pitch = pose[2:5] + rng.uniform(-0.8, 0.8, 3) * np.array(
        [b.altitude, b.attitude, b.attitude]
    )
    lo, hi = prior_box(z, roll, pitch, b.altitude, b.attitude)
    return Frame(lm, uv, pose, np.sort(faulty), lo, hi)


def n_violated(fr: Frame, q: np.ndarray) -> np.ndarray:
    """Detections each pose (m, 6) violates (point check, nominal landmarks, 1e-6 px margin)."""
    cam, b = PAPER_CAMERA, paper_bounds()
    out = np.zeros(q.shape[0], dtype=int)
    for i, pose in enumerate(q):
        p_c = cam.world_to_camera(pose, fr.landmarks)
        uv = cam.project_camera(p_c)
        ok = (np.abs(uv - fr.uv) <= b.pixel - 1e-6).all(axis=1) & (p_c[:, 2] > 0)
        out[i] = int((~ok).sum())
    return out


# ---------------------------------------------------------------------------
# The q-relaxed intersection
# ---------------------------------------------------------------------------


def _qinter_ref(lo: np.ndarray, hi: np.ndarray, alive: np.ndarray, q: int):
    """Brute force: per coordinate, the hull of the reals covered by >= n - q intervals."""
    n, dim = lo.shape
    p = n - q
    out_lo, out_hi = np.full(dim, -np.inf), np.full(dim, np.inf)
    if p <= 0:
        return out_lo, out_hi
    for k in range(dim):
        cand = np.concatenate([lo[alive, k], hi[alive, k]])
        cover = [((lo[alive, k] <= x) & (x <= hi[alive, k])).sum() >= p for x in cand]
        xs = cand[np.array(cover, dtype=bool)]
        if xs.size == 0:
            return None
        out_lo[k], out_hi[k] = xs.min(), xs.max()
    return out_lo, out_hi


def _random_boxes(rng: np.random.Generator, n: int, dim: int):
    lo = np.round(rng.uniform(-5.0, 5.0, (n, dim)), 1)
    hi = lo + np.round(rng.uniform(0.0, 4.0, (n, dim)), 1)
    lo[rng.random((n, dim)) < 0.05] = -np.inf
    hi[rng.random((n, dim)) < 0.05] = np.inf
    alive = rng.random(n) > 0.15
    return lo, hi, alive


def test_qinter_box_matches_brute_force() -> None:
    rng = np.random.default_rng(0)
    for _ in range(400):
        n, dim = int(rng.integers(1, 8)), int(rng.integers(1, 4))
        lo, hi, alive = _random_boxes(rng, n, dim)
        for q in range(n + 1):
            out_lo, out_hi = np.full(dim, -np.inf), np.full(dim, np.inf)
            ok = qinter_box(lo, hi, alive, q, out_lo, out_hi)
            ref = _qinter_ref(lo, hi, alive, q) if (~alive).sum() <= q else None
            assert ok == (ref is not None), (lo, hi, alive, q)
            if ok:
                np.testing.assert_array_equal(out_lo, ref[0])
                np.testing.assert_array_equal(out_hi, ref[1])


def test_qinter_box_agrees_with_codac_qinter() -> None:
    """codac's ``qinter(q, boxes)``: q = most boxes a point may be outside of (ours)."""
    codac = pytest.importorskip("codac")
    rng = np.random.default_rng(1)
    try:
        for _ in range(150):
            n, dim = int(rng.integers(1, 7)), int(rng.integers(1, 4))
            lo, hi, alive = _random_boxes(rng, n, dim)
            boxes = [
                codac.IntervalVector(
                    [[float(a), float(b)] for a, b in zip(lo[j], hi[j], strict=True)]
                )
                if alive[j]
                else codac.IntervalVector.empty(dim)
                for j in range(n)
            ]
            for q in range(n):  # q = n is the whole space in both (not compared)
                theirs = codac.qinter(q, boxes)
                out_lo, out_hi = np.full(dim, -np.inf), np.full(dim, np.inf)
                ok = qinter_box(lo, hi, alive, q, out_lo, out_hi)
                assert ok == (not theirs.is_empty()), (lo, hi, alive, q, theirs)
                if ok:
                    np.testing.assert_array_equal(out_lo, [theirs[i].lb() for i in range(dim)])
                    np.testing.assert_array_equal(out_hi, [theirs[i].ub() for i in range(dim)])
    finally:
        ensure_round_to_nearest()


def test_q_convention_on_a_small_case() -> None:
    """Three intervals [0, 1], [0.5, 2], [3, 4]: q = 1 keeps what two of them share."""
    lo = np.array([[0.0], [0.5], [3.0]])
    hi = np.array([[1.0], [2.0], [4.0]])
    alive = np.ones(3, dtype=bool)
    expect = {0: None, 1: (0.5, 1.0), 2: (0.0, 4.0)}
    for q, want in expect.items():
        out_lo, out_hi = np.array([-10.0]), np.array([10.0])
        ok = qinter_box(lo, hi, alive, q, out_lo, out_hi)
        assert ok == (want is not None)
        if want:
            assert (out_lo[0], out_hi[0]) == want


# ---------------------------------------------------------------------------
# Agreement with codac's CtcQInter
# ---------------------------------------------------------------------------


def _local_prior(fr: Frame, half_xy: float = 0.4, half_yaw: float = np.deg2rad(8.0)):
    lo, hi = fr.prior_lo.copy(), fr.prior_hi.copy()
    lo[:2], hi[:2] = fr.pose[:2] - half_xy, fr.pose[:2] + half_xy
    lo[5], hi[5] = fr.pose[5] - half_yaw, fr.pose[5] + half_yaw
    return lo, hi


def test_ctcqinter_with_the_same_detection_contractors() -> None:
    """codac.CtcQInter over ivpose's single-detection contractors = one q-relaxed step."""
    codac = pytest.importorskip("codac")
    from ivpose.sets.contractors import new_scratch

    class OneDetection(codac.Ctc_IntervalVector):
        def __init__(self, data: FrameData, j: int):
            codac.Ctc_IntervalVector.__init__(self, 6)
            self.data, self.j = data, j

        def contract(self, x):
            ensure_round_to_nearest()
            d, j = self.data, self.j
            bl = np.array([x[i].lb() for i in range(6)])
            bh = np.array([x[i].ub() for i in range(6)])
            if not contract_detection(
                bl, bh, d.P[j], d.AB[j], d.RAY[j], d.M, d.t_rc, 0.05, 4, True, False, new_scratch()
            ):
                return codac.IntervalVector.empty(6)
            return codac.IntervalVector([[a, b] for a, b in zip(bl, bh, strict=True)])

    rng = np.random.default_rng(7)
    try:
        for case in range(6):
            fr = make_frame(rng, n=6, k=case % 3)
            data = fr.data()
            lo, hi = _local_prior(fr)
            parts = [OneDetection(data, j) for j in range(6)]
            for q in range(3):
                x = codac.IntervalVector([[a, b] for a, b in zip(lo, hi, strict=True)])
                theirs = codac.CtcQInter(q, parts).contract(x)
                ensure_round_to_nearest()
                bl, bh = lo.copy(), hi.copy()
                ok = qrelaxed_once(
                    bl, bh, data.P, data.AB, data.RAY, data.M, data.t_rc, q, 0.05, 4, True,
                    False, new_scratch(),
                )  # fmt: skip
                assert ok == (not theirs.is_empty()), (case, q)
                if ok:
                    np.testing.assert_array_equal(bl, [theirs[i].lb() for i in range(6)])
                    np.testing.assert_array_equal(bh, [theirs[i].ub() for i in range(6)])
    finally:
        ensure_round_to_nearest()


def test_qrelaxed_paving_hull_agrees_with_codac() -> None:
    """Same hull as codac.pave(CtcQInter(1, [CtcInverse_j])) (codac's own HC4) at the same ε.

    codac's ``CtcQInter`` is one pass of the q-relaxed intersection; ours
    repeats it to a fixpoint. Compared like for like: codac's wrapped in
    ``CtcFixpoint`` against ours, and codac's single pass against ours with
    one pass of one sweep. Roll and pitch are contracted in both.
    Tolerance as in tests/test_reference.py: 3 % of the width + 1.5 ε per
    bisected coordinate (measured: within 0.6 ε).
    """
    codac = pytest.importorskip("codac")
    from ivpose.evaluation.reference import (
        CodacFrameContractor,
        _from_scaled,
        _to_scaled,
        coordinate_scales,
    )

    eps = np.array([0.04, 0.04, np.inf, np.inf, np.inf, np.deg2rad(1.0)])
    rng = np.random.default_rng(11)
    b = paper_bounds()
    cols = [0, 1, 5]
    try:
        for case in range(2):
            fr = make_frame(rng, n=6, k=1)
            lo, hi = _local_prior(fr, 0.25, np.deg2rad(5.0))
            scale = coordinate_scales(lo, hi, eps)
            frame = CodacFrameContractor.build(
                PAPER_CAMERA, fr.landmarks, fr.uv, b, scale, centered=False
            )
            inverses = frame.keep[3::3]  # one CtcInverse per detection (see reference.py)
            assert len(inverses) == 6
            for fixpoint in (True, False):
                ctc = codac.CtcQInter(1, [codac.CtcFixpoint(c, 0.01) for c in inverses])
                if fixpoint:
                    ctc = codac.CtcFixpoint(ctc, 0.01)
                s_lo, s_hi = _to_scaled(lo, hi, scale)
                x0 = codac.IntervalVector(
                    [[float(a), float(c)] for a, c in zip(s_lo, s_hi, strict=True)]
                )
                paving = codac.pave(x0, ctc, 1.0)
                leaves = [bx for bx in paving.boxes(codac.PavingOut.outer) if not bx.is_empty()]
                arr = np.array([[[bx[i].lb(), bx[i].ub()] for i in range(6)] for bx in leaves])
                c_lo, c_hi = _from_scaled(arr[:, :, 0], arr[:, :, 1], scale)
                ensure_round_to_nearest()
                theirs = Subpaving(c_lo, c_hi)
                sweeps = {} if fixpoint else {"max_sweeps": 1, "inner_sweeps": 1}
                ctc_ours = CtcQFrame(fr.data(), 1, contract_attitude=True, **sweeps)
                ours = outer_sivia(ctc_ours, lo, hi, eps)
                assert theirs.contains(fr.pose) and ours.contains(fr.pose)
                w_c = (theirs.hull()[1] - theirs.hull()[0])[cols]
                w_o = (ours.hull()[1] - ours.hull()[0])[cols]
                tol = 0.03 * w_c + 1.5 * eps[cols]
                assert np.all(np.abs(w_o - w_c) <= tol), (case, fixpoint, w_o, w_c, tol)
    finally:
        ensure_round_to_nearest()


# ---------------------------------------------------------------------------
# Soundness
# ---------------------------------------------------------------------------


def test_truth_in_relaxed_domain_with_at_most_q_faults() -> None:
    """Hundreds of frames: k <= q detections 40-80 px off, truth in the S_q paving."""
    rng = np.random.default_rng(2017)
    n_frames = 0
    for i in range(240):
        q = 1 + i % 2
        k = int(rng.integers(0, q + 1))
        fr = make_frame(rng, n=int(rng.integers(6, 11)), k=k)
        sp = solve_frame_relaxed(fr.data(), fr.prior_lo, fr.prior_hi, q, COARSE_EPS, 4000)
        assert sp.contains(fr.pose), f"frame {i}: q={q}, k={k}, faulty {fr.faulty}"
        n_frames += 1
    assert n_frames == 240


def test_contractor_keeps_every_pose_violating_at_most_q() -> None:
    """Sampled poses with <= q violated detections survive one q-relaxed contraction."""
    rng = np.random.default_rng(5)
    for i in range(20):
        q = 1 + i % 2
        fr = make_frame(rng, n=6, k=q)
        lo, hi = _local_prior(fr, 0.15, np.deg2rad(3.0))
        pts = rng.uniform(lo, hi, (1500, 6))
        pts = np.vstack([pts, fr.pose])
        keep_pts = pts[n_violated(fr, pts) <= q]
        assert keep_pts.shape[0] >= 1
        data = fr.data()
        blo, bhi = lo[None].copy(), hi[None].copy()
        ok = CtcQFrame(data, q)(blo, bhi)
        assert ok[0]
        inside = np.all((blo[0] <= keep_pts) & (keep_pts <= bhi[0]), axis=1)
        assert inside.all(), f"frame {i}: {int((~inside).sum())} poses lost"
        sp = solve_frame_relaxed(data, lo, hi, q, COARSE_EPS / 4.0, 4000)
        lost = [p for p in keep_pts if not sp.contains(p)]
        assert not lost, f"frame {i}: pose {lost[0]} violating <= {q} detections not paved"


def test_robust_solver_keeps_truth_and_never_isolates_good_detections() -> None:
    """k <= q_max faults: whenever the search finds q = k the truth is kept;
    isolated detections are always faulty (proved when k <= q)."""
    rng = np.random.default_rng(3)
    found_k = 0
    for i in range(60):
        k = i % 3
        fr = make_frame(rng, n=int(rng.integers(6, 11)), k=k)
        res = solve_robust_data(fr.data(), fr.prior_lo, fr.prior_hi, q_max=2, eps=COARSE_EPS)
        assert res.q is not None and res.q <= k
        named = set(np.flatnonzero(res.isolated).tolist())
        assert named <= set(fr.faulty.tolist()), (i, named, fr.faulty)
        if res.q == k:
            found_k += 1
            assert res.paving.contains(fr.pose), (i, k, fr.faulty)
    assert found_k >= 50  # 40-80 px faults are nearly always detected


# ---------------------------------------------------------------------------
# Isolation
# ---------------------------------------------------------------------------


def distinguishable(fr: Frame, j: int) -> bool:
    """The single fault ``j`` is geometrically distinguishable.

    Definition: the strict set of the other detections is non-empty and
    detection ``j`` alone contradicts it (inconsistent with every box of
    that strict subpaving), and no other single detection explains the
    frame (the strict set without detection ``i`` is empty for every
    ``i != j``). Then ``S_1`` is the strict set of the others, which
    contradicts ``j``.
    """
    n = fr.landmarks.shape[0]
    others = np.arange(n) != j
    rest = solve_frame_relaxed(fr.data(others), fr.prior_lo, fr.prior_hi, 0)
    if rest.is_empty:
        return False
    data = fr.data()
    if not inconsistent_detections(data, rest)[j]:
        return False
    for i in range(n):
        if i != j:
            keep = np.arange(n) != i
            if not solve_frame_relaxed(subset(data, keep), fr.prior_lo, fr.prior_hi, 0).is_empty:
                return False
    return True


def test_isolation_names_distinguishable_faults() -> None:
    rng = np.random.default_rng(8)
    n_checked = 0
    for _ in range(25):
        fr = make_frame(rng, n=int(rng.integers(6, 9)), k=1)
        j = int(fr.faulty[0])
        if not distinguishable(fr, j):
            continue
        n_checked += 1
        b = paper_bounds()
        res = solve_frame_robust(
            PAPER_CAMERA, fr.landmarks, fr.uv, fr.prior_lo, fr.prior_hi, b, q_max=2
        )
        assert res.q == 1 and np.flatnonzero(res.isolated).tolist() == [j]
        assert res.paving.contains(fr.pose)
    assert n_checked >= 20


def test_no_isolation_and_identical_result_on_clean_frames() -> None:
    """q = 0 is the strict solver: same boxes; S_1 ⊇ S_0 (sampled)."""
    rng = np.random.default_rng(4)
    b = paper_bounds()
    for _ in range(6):
        fr = make_frame(rng, n=int(rng.integers(6, 11)), k=0)
        # the robust solver pave()s at the estimator's settings (ε 2 cm, 0.5°, no LP)
        strict = solve_frame(
            PAPER_CAMERA, fr.landmarks, fr.uv, fr.prior_lo, fr.prior_hi, b, DEFAULT_EPS, lp=False
        )
        res = solve_frame_robust(
            PAPER_CAMERA, fr.landmarks, fr.uv, fr.prior_lo, fr.prior_hi, b, q_max=2
        )
        assert res.q == 0 and res.n_isolated == 0
        np.testing.assert_array_equal(res.paving.lo, strict.lo)
        np.testing.assert_array_equal(res.paving.hi, strict.hi)
        relaxed = solve_frame_relaxed(fr.data(), fr.prior_lo, fr.prior_hi, 1)
        s_lo, s_hi = strict.hull()
        r_lo, r_hi = relaxed.hull()
        # never narrower, up to the quantization of two different outer pavings
        slack = DEFAULT_EPS[[0, 1, 5]]
        assert np.all(r_lo[[0, 1, 5]] <= s_lo[[0, 1, 5]] + slack)
        assert np.all(r_hi[[0, 1, 5]] >= s_hi[[0, 1, 5]] - slack)
        pts = rng.uniform(strict.lo, strict.hi)  # one pose per strict box
        pts = pts[n_violated(fr, pts) == 0]
        assert all(relaxed.contains(p) for p in pts)


# ---------------------------------------------------------------------------
# Estimator policies
# ---------------------------------------------------------------------------


def test_invalid_policy_settings() -> None:
    with pytest.raises(ValueError):
        EstimatorConfig(fault_policy="ignore")
    with pytest.raises(ValueError):
        EstimatorConfig(fault_policy="relax", q_max=-1)


def test_relax_equals_strict_on_clean_flight() -> None:
    ds = simulate("paper-clean", seed=2, duration=4.0)
    strict, _ = run_flight(ds, EstimatorConfig())
    relaxed, _ = run_flight(ds, EstimatorConfig(fault_policy="relax"))
    assert len(strict) == len(relaxed)
    for a, b in zip(strict, relaxed, strict=True):
        assert (a.t, a.kind, a.status) == (b.t, b.kind, b.status)
        np.testing.assert_array_equal(a.lo, b.lo)
        np.testing.assert_array_equal(a.hi, b.hi)
        assert a.extra == {}
        assert b.extra["integrity"] == "nominal" and b.extra["q_assumed"] == 0
        if b.kind == "image":
            assert b.extra["q"] == 0 and b.extra["n_isolated"] == 0
    sc = score(ds, relaxed)
    assert sc.n_faults == 0 and sc.containment_rate == 1.0


@pytest.fixture(scope="module")
def burst_flight():
    """The paper flight around its first burst (16 s), no predict epochs."""
    return simulate("paper", seed=0, duration=18.0)


def test_relax_and_strict_prediction_on_paper(burst_flight, tmp_path) -> None:
    ds = burst_flight
    cfg = {"predict_rate": 0.0}
    restart, st_restart = run_flight(ds, EstimatorConfig(**cfg))
    relax, st_relax = run_flight(ds, EstimatorConfig(fault_policy="relax", **cfg))
    strict_pred, _ = run_flight(ds, EstimatorConfig(fault_policy="strict-prediction", **cfg))
    # restart: the paper's behaviour, no extension column
    assert st_restart.n_faults > 0
    assert all(e.extra == {} for e in restart)
    # relax: fewer faults; relaxed epochs carry q, isolation and the integrity flag
    assert st_relax.n_faults < st_restart.n_faults
    relaxed = [e for e in relax if e.kind == "image" and e.extra.get("q", 0) > 0]
    assert relaxed and all(e.extra["integrity"] == "conditional" for e in relaxed)
    injected = {(f["frame"], f["landmark_id"]) for f in ds.extras["injected_faults"]}
    named = {
        (e.frame, int(tok))
        for e in relax + strict_pred
        if e.extra.get("isolated")
        for tok in str(e.extra["isolated"]).split(";")
    }
    assert named and named <= injected
    # every epoch before the first relaxed one is nominal and identical to restart's
    first = min(e.t for e in relaxed)
    for a, b in zip(restart, relax, strict=True):
        if b.t >= first or a.status == "fault":
            break
        assert b.extra["integrity"] == "nominal"
        np.testing.assert_array_equal(a.lo, b.lo)
    # strict-prediction: its image epochs are ok or faults with a reason
    for e in strict_pred:
        if e.kind == "image" and e.status == "fault":
            assert e.extra["fault"] in ("inconsistent", "prediction")
    # the extension columns survive a write / read cycle
    write_results(tmp_path / "relax", ds, relax, summarize(ds, relax, {"fault_policy": "relax"}))
    back = read_results(tmp_path / "relax")
    assert [e.extra.get("q") for e in back] == [e.extra.get("q") for e in relax]
    assert [str(e.extra.get("isolated") or "") for e in back] == [
        str(e.extra.get("isolated") or "") for e in relax
    ]


def test_restart_isolate_only_adds_diagnostics(burst_flight) -> None:
    ds = simulate("paper", seed=0, duration=17.0)
    plain, _ = run_flight(ds, EstimatorConfig(predict_rate=0.0))
    diag, _ = run_flight(ds, EstimatorConfig(predict_rate=0.0, isolate=True))
    for a, b in zip(plain, diag, strict=True):
        assert (a.status, a.n_boxes) == (b.status, b.n_boxes)
        if a.status == "ok":
            np.testing.assert_array_equal(a.lo, b.lo)
            assert b.extra == {}
        else:
            assert b.extra["fault"] == "inconsistent"
