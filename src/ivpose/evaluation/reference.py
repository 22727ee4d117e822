"""Reference solver of the frame CSP built on codac 2 (the test oracle).

This module solves the same constraint satisfaction problem as
:func:`ivpose.estimation.frame.solve_frame`, one frame at a time, with codac's own
building blocks only: an :class:`codac.AnalyticFunction` per detection, a
:class:`codac.CtcInverse` (forward-backward, HC4-like) per detection,
:class:`codac.CtcInter` and :class:`codac.CtcFixpoint` to combine them, and
codac's breadth-first paver :func:`codac.pave`. Nothing of ivpose's interval
code (rounding, contractors, undistortion, paver) is used, so the two
solvers fail independently.

The CSP, for each detection ``(u, v)`` of landmark ``p_w``::

    p_c = R_rc^T (R_wr(q)^T (P - t) - t_rc),   P ∈ [p_w ± landmark],
    X_c / Z_c ∈ [a],   Y_c / Z_c ∈ [b],   Z_c ∈ [0, +oo]

with ``[a] = ([u ± pixel] - cx) / fx`` and ``[b] = ([v ± pixel] - cy) / fy``
computed in codac interval arithmetic (outward rounded). The landmark box
enters the function as *interval constants* (``Interval(lo, hi) - x``), so
the landmark uncertainty is propagated exactly as in ivpose's HC4, not by
widening the image box. ``Z_c >= 0`` rather than ``> 0``: the closure only
adds a measure-zero set and keeps the contractor simple (X/Z is unbounded
there anyway).

Limitations (by design):

* **Undistorted cameras only.** Contracting through the distortion
  polynomial inside ``CtcInverse`` did not finish in reasonable time in our
  measurements; a distorted camera raises :class:`ValueError`.
* **Bounded priors only.** codac's HC4 cannot bound x, y from an unbounded
  prior (it needs yaw first) and the paver cannot bisect infinite
  intervals; an infinite prior bound raises :class:`ValueError`.

Per-coordinate precision: :func:`codac.pave` takes one scalar ε and bisects
the largest coordinate of a box while ``max_diam > ε`` (ratio 0.49). ivpose's
rule is per coordinate: bisect the coordinate with the largest
``width / eps_i`` while it exceeds 1. The two rules coincide in scaled
coordinates ``s_i = q_i / eps_i`` with ``ε = 1``, which is how the paver is
called here (``q = eps ⊙ s`` inside the function, so the scaling is part of
the interval evaluation and costs no soundness). Coordinates with
``eps_i = inf`` (never bisected) get a scale of twice their prior width, so
their scaled width stays below 1. The boxes are mapped back to pose units
with one-ulp outward rounding.

Two codac pitfalls met while writing this module (codac 2.1.2):

* an ``AnalyticFunction`` built from a Python list of more than 10 scalar
  expressions segfaults, hence one function (three outputs) per detection;
* contractors keep raw references to the functions and contractors they
  are built from; :class:`CodacFrameContractor` keeps all of them alive.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ivpose.model.bounds import ErrorBounds
from ivpose.model.camera import Camera
from ivpose.sets.paving import DEFAULT_EPS
from ivpose.sets.subpaving import Subpaving

try:  # codac is a test dependency, not a runtime one
    import codac
except ImportError:  # pragma: no cover - exercised only without codac
    codac = None


def _require_codac() -> Any:
    if codac is None:  # pragma: no cover
        raise ImportError("ivpose.evaluation.reference needs codac (pip install 'codac>=2.1,<2.2')")
    return codac


def normalized_image_boxes(camera: Camera, uv: np.ndarray, pixel_bound: float) -> np.ndarray:
    """Normalized pinhole boxes ``[a_lo, a_hi, b_lo, b_hi]`` (k, 4), in codac arithmetic.

    Parameters
    ----------
    camera : Camera
        Must be undistorted.
    uv : ndarray (k, 2)
        Detections, pixels.
    pixel_bound : float
        Half-width of the pixel box.

    Returns
    -------
    ndarray (k, 4)
        Outward-rounded ``([u ± pixel] - cx) / fx`` and the same for ``v``.
    """
    cd = _require_codac()
    uv = np.asarray(uv, float).reshape(-1, 2)
    out = np.empty((uv.shape[0], 4))
    err = cd.Interval(-float(pixel_bound), float(pixel_bound))
    for i, (u, v) in enumerate(uv):
        a = (cd.Interval(float(u)) + err - cd.Interval(camera.cx)) / cd.Interval(camera.fx)
        b = (cd.Interval(float(v)) + err - cd.Interval(camera.cy)) / cd.Interval(camera.fy)
        out[i] = (a.lb(), a.ub(), b.lb(), b.ub())
    return out


def coordinate_scales(prior_lo: np.ndarray, prior_hi: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """Scales ``eps_i`` (finite ε) or ``2 × prior width`` (infinite ε), see the module docs."""
    width = np.asarray(prior_hi, float) - np.asarray(prior_lo, float)
    eps = np.asarray(eps, float)
    never = np.maximum(2.0 * width, 1.0)
    return np.where(np.isfinite(eps), eps, never)


@dataclass
class CodacFrameContractor:
    """codac contractor of one frame, in scaled coordinates ``s = q / scale``.

    Attributes
    ----------
    ctc : codac contractor
        ``CtcFixpoint(CtcInter(CtcInverse_1, ..., CtcInverse_k))``.
    scale : ndarray (6,)
        ``q = scale ⊙ s``.
    keep : list
        Every codac object the contractor refers to (kept alive).
    """

    ctc: Any
    scale: np.ndarray
    keep: list = field(default_factory=list)

    @classmethod
    def build(
        cls,
        camera: Camera,
        landmarks_w: np.ndarray,
        uv: np.ndarray,
        bounds: ErrorBounds,
        scale: np.ndarray,
        centered: bool = False,
        fixpoint_ratio: float = 0.01,
    ) -> CodacFrameContractor:
        """Build the contractor (see :func:`solve_frame_codac` for the parameters)."""
        cd = _require_codac()
        if camera.has_distortion:
            raise ValueError("the codac reference handles undistorted cameras only")
        landmarks_w = np.asarray(landmarks_w, float).reshape(-1, 3)
        ab = normalized_image_boxes(camera, uv, bounds.pixel)
        scale = np.asarray(scale, float)
        s = cd.VectorVar(6)
        q = [s[i] * float(scale[i]) for i in range(6)]
        cr, sr = cd.cos(q[3]), cd.sin(q[3])
        cp, sp = cd.cos(q[4]), cd.sin(q[4])
        cy, sy = cd.cos(q[5]), cd.sin(q[5])
        M = camera.R_rc.T  # robot -> camera
        t_rc = camera.t_rc
        lb = float(bounds.landmark)
        keep: list = [s]
        parts = []
        for j, p_w in enumerate(landmarks_w):
            P = [cd.Interval(float(c) - lb, float(c) + lb) for c in p_w]
            # widen the decimal landmark box by one ulp (the ± above is rounded)
            P = [cd.Interval(cd.prev_float(I.lb()), cd.next_float(I.ub())) for I in P]
            d1, d2, d3 = P[0] - q[0], P[1] - q[1], P[2] - q[2]
            # R_wr^T d = Rx(roll)^T Ry(pitch)^T Rz(yaw)^T d
            e1 = cy * d1 + sy * d2
            e2 = cy * d2 - sy * d1
            f1 = cp * e1 - sp * d3
            f3 = sp * e1 + cp * d3
            g2 = cr * e2 + sr * f3
            g3 = cr * f3 - sr * e2
            h = [f1 - float(t_rc[0]), g2 - float(t_rc[1]), g3 - float(t_rc[2])]
            p_c = []
            for row in range(3):
                terms = [float(M[row, k]) * h[k] for k in range(3) if M[row, k] != 0.0]
                expr = terms[0]
                for term in terms[1:]:
                    expr = expr + term
                p_c.append(expr)
            f = cd.AnalyticFunction([s], [p_c[0] / p_c[2], p_c[1] / p_c[2], p_c[2]])
            y = cd.IntervalVector([[ab[j, 0], ab[j, 1]], [ab[j, 2], ab[j, 3]], [0.0, cd.oo]])
            c = cd.CtcInverse(f, y, centered)
            keep += [f, y, c]
            parts.append(c)
        if not parts:
            return cls(None, scale, keep)
        inter = cd.CtcInter(parts) if len(parts) > 1 else parts[0]
        ctc = cd.CtcFixpoint(inter, fixpoint_ratio)
        keep += [inter, ctc]
        return cls(ctc, scale, keep)


def _to_scaled(lo: np.ndarray, hi: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward-rounded ``[lo, hi] / scale``."""
    return np.nextafter(lo / scale, -np.inf), np.nextafter(hi / scale, np.inf)


def _from_scaled(
    lo: np.ndarray, hi: np.ndarray, scale: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Outward-rounded ``scale ⊙ [lo, hi]`` (scale > 0)."""
    return np.nextafter(lo * scale, -np.inf), np.nextafter(hi * scale, np.inf)


def solve_frame_codac(
    camera: Camera,
    landmarks_w: np.ndarray,
    uv: np.ndarray,
    prior_lo: np.ndarray,
    prior_hi: np.ndarray,
    bounds: ErrorBounds,
    eps: np.ndarray | None = None,
    centered: bool = False,
    fixpoint_ratio: float = 0.01,
) -> tuple[np.ndarray, np.ndarray, int, Subpaving]:
    """Outer subpaving of the frame's feasible poses, computed by codac.

    Parameters
    ----------
    camera : Camera
        Undistorted camera (``ValueError`` otherwise).
    landmarks_w : ndarray (k, 3)
        Nominal landmark positions (± ``bounds.landmark``).
    uv : ndarray (k, 2)
        Detections (± ``bounds.pixel``).
    prior_lo, prior_hi : ndarray (6,)
        Bounded prior box (``ValueError`` on an infinite bound).
    bounds : ErrorBounds
    eps : ndarray (6,), optional
        Per-coordinate precision, as for :func:`ivpose.sets.paving.outer_sivia`
        (default :data:`ivpose.sets.paving.DEFAULT_EPS`).
    centered : bool
        Use codac's centered-form contraction on top of forward-backward
        (codac's default is True; False gives the plain HC4 that ivpose's
        contractor implements, the like-for-like comparison).
    fixpoint_ratio : float
        ``CtcFixpoint`` repeats while the box volume shrinks by more than
        this fraction.

    Returns
    -------
    hull_lo, hull_hi : ndarray (6,)
        Interval hull of the boxes (NaN when the set is empty).
    n_boxes : int
    boxes : Subpaving
        The boxes, in pose units.
    """
    cd = _require_codac()
    prior_lo = np.asarray(prior_lo, float)
    prior_hi = np.asarray(prior_hi, float)
    if not (np.all(np.isfinite(prior_lo)) and np.all(np.isfinite(prior_hi))):
        raise ValueError("codac's paver needs a bounded prior box")
    eps = DEFAULT_EPS if eps is None else np.asarray(eps, float)
    scale = coordinate_scales(prior_lo, prior_hi, eps)
    frame = CodacFrameContractor.build(
        camera, landmarks_w, uv, bounds, scale, centered=centered, fixpoint_ratio=fixpoint_ratio
    )
    s_lo, s_hi = _to_scaled(prior_lo, prior_hi, scale)
    x0 = cd.IntervalVector([[float(a), float(b)] for a, b in zip(s_lo, s_hi, strict=True)])
    if frame.ctc is None:
        ctc = cd.CtcIdentity(6)
        frame.keep.append(ctc)
    else:
        ctc = frame.ctc
    paving = cd.pave(x0, ctc, 1.0)
    # an emptied root leaves one empty box behind: drop empty leaves
    leaves = [b for b in paving.boxes(cd.PavingOut.outer) if not b.is_empty()]
    arr = np.array([[[b[i].lb(), b[i].ub()] for i in range(6)] for b in leaves]).reshape(-1, 6, 2)
    lo, hi = _from_scaled(arr[:, :, 0], arr[:, :, 1], scale)
    sub = Subpaving(lo, hi, meta={"scale": scale, "solver": "codac"})
    hull_lo, hull_hi = sub.hull()
    return hull_lo, hull_hi, sub.n_boxes, sub
