"""One image, one guaranteed pose domain: the public frame solver."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ivpose.interval.fpu import round_to_nearest
from ivpose.interval.rounding import decimal_box
from ivpose.model.bounds import ErrorBounds
from ivpose.model.camera import Camera
from ivpose.sets.contractors import Contractor, CtcFrame, FrameData
from ivpose.sets.paving import (
    DEFAULT_CENTRED,
    DEFAULT_EPS,
    DEFAULT_EPS_REL,
    DEFAULT_LP,
    DEFAULT_SHAVE,
    pave,
)
from ivpose.sets.subpaving import Subpaving

#: Fixpoint threshold of the frame contractor (relative shrink per sweep).
FRAME_REL_TOL = 0.05
#: Image-only solver defaults (``solve_frame``, ``mode="hull"``): ε 10 cm in x, y, 0.75° in
#: yaw, with the LP contraction of the final extreme boxes; tighter than ε 2 cm, 0.5° without
#: it (the estimator's ``DEFAULT_EPS``) at less CPU time (docs/solver.md, "Hull tightness").
FRAME_EPS = np.array([0.10, 0.10, np.inf, np.inf, np.inf, np.deg2rad(0.75)])
FRAME_LP = True
#: The double just above π: the prior's yaw ``[-PI_HI, PI_HI]`` holds every angle.
PI_HI = math.nextafter(math.pi, math.inf)


@round_to_nearest
def prior_box(
    z: float, roll: float, pitch: float, altitude_bound: float, attitude_bound: float
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's prior: x, y unbounded, z/roll/pitch measured ± bound, yaw in [-π, π].

    Each measured box contains the decimal value ± the decimal bound they
    were read from (:func:`~ivpose.interval.rounding.decimal_box`).
    """
    return _prior_box_kernel(
        float(z), float(roll), float(pitch), float(altitude_bound), float(attitude_bound)
    )


@njit(cache=True, error_model="numpy")
def _prior_box_kernel(z, roll, pitch, altitude_bound, attitude_bound):
    """:func:`prior_box`'s arrays, compiled (one call per image epoch instead of three)."""
    lo = np.empty(6)
    hi = np.empty(6)
    lo[0], hi[0], lo[1], hi[1] = -np.inf, np.inf, -np.inf, np.inf
    lo[2], hi[2] = decimal_box(z, altitude_bound)
    lo[3], hi[3] = decimal_box(roll, attitude_bound)
    lo[4], hi[4] = decimal_box(pitch, attitude_bound)
    lo[5], hi[5] = -PI_HI, PI_HI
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
    rel_tol: float = FRAME_REL_TOL,
    mode: str = "hull",
    contract_attitude: bool = False,
    hull_relax: float = 1.0,
    eps_rel: float = DEFAULT_EPS_REL,
    shave: int = DEFAULT_SHAVE,
    centred: int = DEFAULT_CENTRED,
    lp: bool = FRAME_LP,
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
        Paving precision per coordinate (m, m, m, rad, rad, rad); default
        :data:`FRAME_EPS` (``mode="hull"``) or ``DEFAULT_EPS`` (``"full"``).
    max_boxes : int
        Contraction budget of the paver (sound truncation beyond it).
    rel_tol : float
        Fixpoint threshold of the frame contractor.
    hull_relax : float
        With ``mode="hull"``: settle a hull direction once the extreme box is
        within ``hull_relax·ε`` across it (1 = exact OuterSIVIA hull; see
        :func:`~ivpose.sets.paving.hull_paving`).
    eps_rel, shave, centred, lp : float, int, int, bool
        With ``mode="hull"``: relative precision, shaving of the extreme
        boxes, centred form in the contractor, LP contraction of the final
        extreme boxes (:func:`~ivpose.sets.paving.hull_paving`).
    contract_attitude : bool
        Also contract roll and pitch with the image constraints (see
        :class:`~ivpose.sets.contractors.CtcFrame`).
    mode : str
        ``"hull"`` (default): refine only the boxes that decide the hull
        (:func:`~ivpose.sets.paving.pave`, same hull, several times fewer
        contractions); ``"full"``: OuterSIVIA to ε everywhere
        (``pave(..., hull=False)``), for plotting the paving.

    Returns
    -------
    Subpaving
        Empty when the detections are inconsistent with the bounds and prior.
    """
    data = FrameData.build(camera, landmarks_w, uv, bounds.pixel, bounds.landmark)
    ctc = CtcFrame(data, rel_tol=rel_tol, contract_attitude=contract_attitude)
    if mode not in ("hull", "full"):
        raise ValueError(f"mode must be 'hull' or 'full', got {mode!r}")
    if eps is None:
        eps = FRAME_EPS if mode == "hull" else DEFAULT_EPS
    x = (prior_lo, prior_hi)
    return pave(
        x, ctc, eps, hull=mode == "hull", max_boxes=max_boxes, relax=hull_relax,
        eps_rel=eps_rel, shave=shave, centred=centred, lp=lp,
    )  # fmt: skip


@round_to_nearest
def solve_frame_data(
    ctc: Contractor,
    prior_lo: np.ndarray,
    prior_hi: np.ndarray,
    eps: np.ndarray | None = None,
    max_boxes: int = 20000,
    hull_relax: float = 1.0,
    eps_rel: float = DEFAULT_EPS_REL,
    shave: int = DEFAULT_SHAVE,
    centred: int = DEFAULT_CENTRED,
    lp: bool = DEFAULT_LP,
) -> Subpaving:
    """The hull-directed paving of one image's contractor (the estimator's call).

    ``ctc`` is the image's :class:`~ivpose.sets.contractors.CtcFrame`
    (rel_tol :data:`FRAME_REL_TOL`), possibly ``&`` box contractors such as
    a position fix.
    """
    eps = DEFAULT_EPS if eps is None else eps
    return pave(
        (prior_lo, prior_hi), ctc, eps, max_boxes=max_boxes, relax=hull_relax,
        eps_rel=eps_rel, shave=shave, centred=centred, lp=lp,
    )  # fmt: skip
