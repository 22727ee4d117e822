"""One image, one guaranteed pose domain: the public frame solver."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from .camera import Camera
from .contractors import CtcFrame, FrameData
from .interval.fpu import round_to_nearest
from .interval.rounding import decimal_box
from .paving import DEFAULT_EPS, Subpaving, hull_paving, outer_sivia


class ErrorBounds(Protocol):
    """Anything with ``pixel`` and ``landmark`` half-widths (e.g. ``dataset.Bounds``)."""

    pixel: float
    landmark: float


@round_to_nearest
def prior_box(
    z: float, roll: float, pitch: float, altitude_bound: float, attitude_bound: float
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's prior: x, y unbounded, z/roll/pitch measured ± bound, yaw in [-π, π].

    Each measured box contains the decimal value ± the decimal bound they
    were read from (:func:`~ivpose.interval.rounding.decimal_box`).
    """
    pi_hi = np.nextafter(np.pi, np.inf)
    boxes = [
        decimal_box(float(z), float(altitude_bound)),
        decimal_box(float(roll), float(attitude_bound)),
        decimal_box(float(pitch), float(attitude_bound)),
    ]
    lo = np.array([-np.inf, -np.inf, *(b[0] for b in boxes), -pi_hi])
    hi = np.array([np.inf, np.inf, *(b[1] for b in boxes), pi_hi])
    return lo, hi


@round_to_nearest
def solve_frame(
    camera: Camera,
    landmarks_w: np.ndarray,
    uv: np.ndarray,
    prior_lo: np.ndarray,
    prior_hi: np.ndarray,
    bounds: ErrorBounds,
    eps: np.ndarray | None = None,
    max_boxes: int = 20000,
    rel_tol: float = 0.05,
    mode: str = "hull",
    contract_attitude: bool = False,
    hull_relax: float = 1.0,
) -> Subpaving:
    """Outer subpaving of all poses consistent with one frame's detections.

    Parameters
    ----------
    camera : Camera
    landmarks_w : ndarray (k, 3)
        World positions of the detected landmarks (nominal; ± ``bounds.landmark``).
    uv : ndarray (k, 2)
        Detections in pixels (± ``bounds.pixel``), same order.
    prior_lo, prior_hi : ndarray (6,)
        Initial pose domain (see :func:`prior_box`).
    bounds : ErrorBounds
    eps : ndarray (6,), optional
        Paving precision per coordinate (m, m, m, rad, rad, rad).
    max_boxes : int
        Contraction budget of the paver (sound truncation beyond it).
    rel_tol : float
        Fixpoint threshold of the frame contractor.
    hull_relax : float
        With ``mode="hull"``: settle a hull direction once the extreme box is
        within ``hull_relax·ε`` across it (1 = exact OuterSIVIA hull; see
        :func:`~ivpose.paving.hull_paving`).
    contract_attitude : bool
        Also contract roll and pitch with the image constraints (see
        :class:`~ivpose.contractors.CtcFrame`).
    mode : str
        ``"hull"`` (default): refine only the boxes that decide the hull
        (:func:`~ivpose.paving.hull_paving`, same hull, several times fewer
        contractions); ``"full"``: OuterSIVIA to ε everywhere
        (:func:`~ivpose.paving.outer_sivia`), for plotting the paving.

    Returns
    -------
    Subpaving
        Empty when the detections are inconsistent with the bounds and prior.
    """
    data = FrameData.build(camera, landmarks_w, uv, bounds.pixel, bounds.landmark)
    ctc = CtcFrame(data, rel_tol=rel_tol, contract_attitude=contract_attitude)
    eps = DEFAULT_EPS if eps is None else eps
    if mode == "hull":
        return hull_paving(ctc, prior_lo, prior_hi, eps, max_boxes, relax=hull_relax)
    if mode == "full":
        return outer_sivia(ctc, prior_lo, prior_hi, eps, max_boxes)
    raise ValueError(f"mode must be 'hull' or 'full', got {mode!r}")
