"""OuterSIVIA and Subpaving on hand-made boxes and toy contractors."""

from __future__ import annotations

import numpy as np
import pytest

from ivpose.sets.contractors import Contractor, CtcBox
from ivpose.sets.paving import DEFAULT_EPS, _choose_split, hull_paving, outer_sivia
from ivpose.sets.subpaving import Subpaving

INF = np.inf


class Identity(Contractor):
    """Keeps every box as it is (the paver alone)."""

    def __init__(self) -> None:
        self.calls = 0
        self.boxes = 0

    def __call__(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        self.calls += 1
        self.boxes += lo.shape[0]
        return np.ones(lo.shape[0], dtype=bool)


class Disk(Contractor):
    """Boxes of (x, y, ...) meeting the disk x² + y² <= r² (a crude, sound contractor)."""

    def __init__(self, r: float) -> None:
        self.r = r

    def __call__(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        # distance from the origin to the box in (x, y)
        dx = np.maximum(0.0, np.maximum(lo[:, 0], -hi[:, 0]))
        dy = np.maximum(0.0, np.maximum(lo[:, 1], -hi[:, 1]))
        np.clip(lo[:, :2], -self.r, self.r, out=lo[:, :2])
        np.clip(hi[:, :2], -self.r, self.r, out=hi[:, :2])
        return dx * dx + dy * dy <= self.r * self.r


def _boxes(*rows: tuple) -> Subpaving:
    arr = np.array(rows, float)
    return Subpaving(arr[:, 0], arr[:, 1])


# ---------------------------------------------------------------------------
# Subpaving
# ---------------------------------------------------------------------------


def test_components_hand_made() -> None:
    # 2-D boxes, rows (lo, hi): A touches B at an edge, B overlaps C,
    # D is separate, E touches D only at a corner, F is isolated.
    sp = _boxes(
        ((0, 0), (1, 1)),  # A
        ((1, 0), (2, 1)),  # B
        ((1.5, 0.5), (3, 2)),  # C
        ((5, 5), (6, 6)),  # D
        ((6, 6), (7, 7)),  # E
        ((10, 0), (11, 1)),  # F
    )
    comps = sorted(sorted(c.tolist()) for c in sp.components())
    assert comps == [[0, 1, 2], [3, 4], [5]]


def test_components_chain_is_one_component() -> None:
    # a chain whose ends do not touch: union-find must merge transitively
    lo = np.array([[i, 0.0] for i in range(10)])
    hi = lo + 1.0
    order = np.random.default_rng(0).permutation(10)
    sp = Subpaving(lo[order], hi[order])
    comps = sp.components()
    assert len(comps) == 1 and sorted(comps[0].tolist()) == list(range(10))


def test_components_gap_separates() -> None:
    sp = _boxes(((0, 0), (1, 1)), ((1.0 + 1e-12, 0), (2, 1)))
    assert len(sp.components()) == 2


def test_components_empty() -> None:
    sp = Subpaving(np.empty((0, 6)), np.empty((0, 6)))
    assert sp.components() == []
    assert sp.is_empty and sp.n_boxes == 0


def test_hull_contains_projection() -> None:
    sp = _boxes(((0, -1, 5), (1, 0, 6)), ((2, 3, -1), (4, 5, 0)))
    lo, hi = sp.hull()
    np.testing.assert_array_equal(lo, [0, -1, -1])
    np.testing.assert_array_equal(hi, [4, 5, 6])
    assert sp.contains([0.5, -0.5, 5.5])
    assert sp.contains([4, 5, 0])  # closed boxes
    assert not sp.contains([1.5, 0, 0])  # in the hull, in no box
    plo, phi = sp.projection((0, 2))
    np.testing.assert_array_equal(plo, [[0, 5], [2, -1]])
    np.testing.assert_array_equal(phi, [[1, 6], [4, 0]])


def test_hull_of_empty_is_nan() -> None:
    lo, hi = Subpaving(np.empty((0, 3)), np.empty((0, 3))).hull()
    assert lo.shape == (3,) and np.all(np.isnan(lo)) and np.all(np.isnan(hi))


# ---------------------------------------------------------------------------
# Bisection rule
# ---------------------------------------------------------------------------


def test_choose_split_largest_ratio() -> None:
    eps = np.array([0.02, 0.02, INF, INF, INF, np.deg2rad(0.5)])
    lo = np.zeros((3, 6))
    hi = np.array(
        [
            [0.1, 0.5, 9.0, 1.0, 1.0, 0.01],  # y: 25 cells
            [0.1, 0.1, 9.0, 1.0, 1.0, 0.5],  # yaw: 57 cells
            [0.01, 0.01, 9.0, 1.0, 1.0, 0.001],  # nothing left to split
        ]
    )
    assert _choose_split(lo, hi, eps).tolist() == [1, 5, -1]


def test_choose_split_unbounded_xy_splits_yaw() -> None:
    eps = DEFAULT_EPS
    lo = np.array([[-INF, 0, 0, 0, 0, -np.pi], [-INF, -INF, 0, 0, 0, 0.0]])
    hi = np.array([[INF, 1, 0.002, 0.004, 0.004, np.pi], [INF, INF, 0.002, 0.004, 0.004, 0.001]])
    dim = _choose_split(lo, hi, eps)
    assert dim[0] == 5  # yaw, although y is 50 eps wide
    assert dim[1] == -1  # unbounded, yaw at eps: kept as is


@pytest.mark.parametrize("seed", range(5))
def test_infinite_eps_never_bisected(seed: int) -> None:
    """Coordinates with eps = inf keep their prior extent in every output box."""
    rng = np.random.default_rng(seed)
    eps = np.array([0.1, 0.1, INF, INF, INF, 0.05])
    prior_lo = np.array([-1.0, -1.0, 0.9, -0.01, -0.02, -0.3])
    prior_hi = np.array([1.0, 1.0, 1.1, 0.01, 0.02, 0.3]) + rng.uniform(0, 0.5, 6)
    sp = outer_sivia(Identity(), prior_lo, prior_hi, eps, max_boxes=100_000)
    assert not sp.truncated
    np.testing.assert_array_equal(sp.lo[:, 2:5], np.broadcast_to(prior_lo[2:5], (sp.n_boxes, 3)))
    np.testing.assert_array_equal(sp.hi[:, 2:5], np.broadcast_to(prior_hi[2:5], (sp.n_boxes, 3)))
    w = sp.hi - sp.lo
    assert np.all(w[:, [0, 1, 5]] <= eps[[0, 1, 5]])
    # a regular paving of the prior: the boxes tile it exactly
    assert np.isclose(
        np.prod(w[:, [0, 1, 5]], axis=1).sum(), np.prod((prior_hi - prior_lo)[[0, 1, 5]])
    )
    lo, hi = sp.hull()
    np.testing.assert_array_equal(lo, prior_lo)
    np.testing.assert_array_equal(hi, prior_hi)


def test_eps_wider_than_prior_is_one_box() -> None:
    sp = outer_sivia(Identity(), np.zeros(6), np.full(6, 0.005), DEFAULT_EPS)
    assert sp.n_boxes == 1 and sp.n_contractions == 1


def test_unbounded_prior_without_information_stays_sound() -> None:
    """x, y unbounded, nothing contracts: yaw is split to quarter turns only, x, y stay infinite."""
    lo = np.array([-INF, -INF, 1.0, 0.0, 0.0, -np.pi])
    hi = np.array([INF, INF, 1.002, 0.004, 0.004, np.pi])
    sp = outer_sivia(Identity(), lo, hi, DEFAULT_EPS)
    assert sp.n_boxes == 4  # 2π -> four quarter turns, not 2^10 eps-wide slices
    assert np.all(np.isinf(sp.lo[:, :2])) and np.all(np.isinf(sp.hi[:, :2]))
    assert np.all(sp.hi[:, 5] - sp.lo[:, 5] <= np.pi / 2 + 1e-12)
    for yaw in np.linspace(-np.pi, np.pi, 50):
        assert sp.contains([1e6, -1e6, 1.001, 0.002, 0.002, yaw])


# ---------------------------------------------------------------------------
# The paver with a contractor
# ---------------------------------------------------------------------------


def test_disk_paving_is_outer_and_tight() -> None:
    eps = np.array([0.05, 0.05, INF, INF, INF, INF])
    prior_lo = np.array([-3.0, -3.0, 0, 0, 0, 0])
    prior_hi = np.array([3.0, 3.0, 1, 1, 1, 1])
    sp = outer_sivia(Disk(1.0), prior_lo, prior_hi, eps)
    rng = np.random.default_rng(1)
    pts = rng.uniform(-1, 1, (3000, 2))
    pts = pts[np.hypot(pts[:, 0], pts[:, 1]) <= 1.0]
    full = np.column_stack([pts, np.full((len(pts), 4), 0.5)])
    assert all(sp.contains(p) for p in full)
    # every box meets the disk's eps-neighbourhood, and their area is close to π
    centre = 0.5 * (sp.lo[:, :2] + sp.hi[:, :2])
    assert np.all(np.hypot(centre[:, 0], centre[:, 1]) <= 1.0 + 0.05)
    area = np.prod(sp.hi[:, :2] - sp.lo[:, :2], axis=1).sum()
    assert np.pi <= area < np.pi + 2 * np.pi * 0.05 * 1.5
    assert len(sp.components()) == 1


def test_empty_when_contractor_rejects_everything() -> None:
    sp = outer_sivia(CtcBox(np.full(6, 5.0), np.full(6, 6.0)), np.zeros(6), np.ones(6))
    assert sp.is_empty and not sp.truncated and sp.n_contractions == 1


def test_budget_truncates_soundly() -> None:
    eps = np.array([0.01, 0.01, INF, INF, INF, INF])
    prior_lo, prior_hi = np.array([-3.0, -3.0, 0, 0, 0, 0]), np.array([3.0, 3.0, 1, 1, 1, 1])
    ctc = Disk(1.0)
    sp = outer_sivia(ctc, prior_lo, prior_hi, eps, max_boxes=300)
    assert sp.truncated
    assert sp.n_contractions <= 300
    assert np.any(sp.hi[:, 0] - sp.lo[:, 0] > eps[0])  # unfinished boxes are kept
    for t in np.linspace(0, 2 * np.pi, 100):
        assert sp.contains([np.cos(t), np.sin(t), 0.5, 0.5, 0.5, 0.5])


def test_boxes_do_not_overlap() -> None:
    """The paving partitions the feasible part (interiors pairwise disjoint)."""
    eps = np.array([0.1, 0.1, INF, INF, INF, INF])
    sp = outer_sivia(
        Disk(1.0), np.array([-2.0, -2, 0, 0, 0, 0]), np.array([2.0, 2, 1, 1, 1, 1]), eps
    )
    lo, hi = sp.lo[:, :2], sp.hi[:, :2]
    ov = np.minimum(hi[:, None], hi[None]) - np.maximum(lo[:, None], lo[None])
    inter = np.prod(np.clip(ov, 0, None), axis=2)
    np.fill_diagonal(inter, 0.0)
    assert inter.max() == 0.0


def test_contains_uses_the_angle_rule() -> None:
    """A yaw interval past +π contains the wrapped angle (spec: a + 2kπ ∈ [lo, hi])."""
    sp = Subpaving(np.array([[0.0, 0, 0, 0, 0, 3.0]]), np.array([[1.0, 1, 1, 1, 1, 3.5]]))
    assert sp.contains([0.5, 0.5, 0.5, 0.5, 0.5, -3.0])  # -3.0 + 2π = 3.28
    assert not sp.contains([0.5, 0.5, 0.5, 0.5, 0.5, -2.0])
    assert not sp.contains([1.5, 0.5, 0.5, 0.5, 0.5, 3.2])  # x outside: no wrapping


def test_relaxed_hull_paving_is_sound_and_not_tighter(toy_frame) -> None:
    """relax > 1 settles directions earlier: fewer contractions, a hull no narrower.

    Which box decides a face depends on the order of the splits, so a face of the
    relaxed hull may sit inside the exact one, but by less than its ε.
    """
    ctc, lo, hi, truth = toy_frame(7)
    exact = hull_paving(ctc, lo, hi, DEFAULT_EPS)
    fast = hull_paving(ctc, lo, hi, DEFAULT_EPS, relax=2.0)
    assert fast.contains(truth) and exact.contains(truth)
    assert fast.n_contractions < exact.n_contractions
    (el, eh), (fl, fh) = exact.hull(), fast.hull()
    axes = [0, 1, 5]
    assert np.all((fh - fl)[axes] >= (eh - el)[axes])
    assert np.all(fl[axes] <= el[axes] + DEFAULT_EPS[axes])
    assert np.all(fh[axes] >= eh[axes] - DEFAULT_EPS[axes])
    with pytest.raises(ValueError):
        hull_paving(ctc, lo, hi, DEFAULT_EPS, relax=0.5)


def test_shaving_and_relative_eps_tighten_the_hull(toy_frame) -> None:
    """Shaving the extreme boxes and the relative ε narrow the hull; bad settings are refused."""
    ctc, lo, hi, truth = toy_frame(7)
    plain = hull_paving(ctc, lo, hi, DEFAULT_EPS)
    k = [0, 1, 5]
    width = (plain.hull()[1] - plain.hull()[0])[k] / DEFAULT_EPS[k]
    for kw in ({"shave": 4}, {"eps_rel": 0.05}):
        tight = hull_paving(ctc, lo, hi, DEFAULT_EPS, **kw)
        assert tight.contains(truth), kw
        w = (tight.hull()[1] - tight.hull()[0])[k] / DEFAULT_EPS[k]
        assert w.sum() < width.sum(), kw  # narrower in ε units over x, y, yaw
    for bad in ({"shave": -1}, {"shave": 1.5}, {"eps_rel": -0.1}, {"shave_frac": 1.0}):
        with pytest.raises(ValueError):
            hull_paving(ctc, lo, hi, DEFAULT_EPS, **bad)


@pytest.mark.parametrize("seed", [3, 11])
def test_lazy_hull_paver_matches_outer_sivia(toy_frame, seed: int) -> None:
    """The hull paver contracts a bisection's half only when it reaches a face of the hull.

    Its hull is OuterSIVIA's at the same ε (OuterSIVIA contracts every box) up to the
    order of the splits (a quarter of ε on each face here; on these frames they are
    equal), it contains the truth, and it costs a fraction of OuterSIVIA's contractions.
    """
    ctc, lo, hi, truth = toy_frame(seed)
    lazy = hull_paving(ctc, lo, hi, DEFAULT_EPS)
    full = outer_sivia(ctc, lo, hi, DEFAULT_EPS)
    assert lazy.contains(truth) and full.contains(truth)
    assert 3 * lazy.n_contractions < full.n_contractions
    (a_lo, a_hi), (b_lo, b_hi) = lazy.hull(), full.hull()
    axes = [0, 1, 5]
    assert np.all(np.abs(a_lo - b_lo)[axes] <= 0.25 * DEFAULT_EPS[axes])
    assert np.all(np.abs(a_hi - b_hi)[axes] <= 0.25 * DEFAULT_EPS[axes])
