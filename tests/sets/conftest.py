"""Fixtures of the set-layer tests."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from ivpose.estimation.frame import prior_box
from ivpose.model.camera import Camera
from ivpose.sets.contractors import CtcFrame, FrameData

#: The toy frame's true pose: x, y, z (m), roll, pitch, yaw (rad).
TOY_TRUTH = np.array([0.1, -0.2, 1.0, 0.01, -0.02, 0.05])


@pytest.fixture(scope="session")
def toy_frame() -> Callable[[int], tuple[CtcFrame, np.ndarray, np.ndarray, np.ndarray]]:
    """Factory ``seed -> (ctc, prior_lo, prior_hi, truth)``: five landmarks ahead of a
    forward camera, pixels off by up to ±4 px (bound ±4.5 px, landmarks ±1 mm), the
    paper's prior (z ± 1 mm, roll and pitch ± 2 mrad, x, y free)."""
    cam = Camera(640, 480, 600.0, 600.0, 319.5, 239.5, t_rc=np.array([0.1, 0.0, -0.05]))
    pts = np.array([[4, -1, 0.5], [4.5, 0.8, 1.2], [5, 0, 0.2], [3.5, 1.2, 1.4], [6, -1.5, 0.9]])

    def make(seed: int) -> tuple[CtcFrame, np.ndarray, np.ndarray, np.ndarray]:
        rng = np.random.default_rng(seed)
        uv = cam.project(TOY_TRUTH, pts) + rng.uniform(-4.0, 4.0, (5, 2))
        ctc = CtcFrame(FrameData.build(cam, pts, uv, 4.5, 0.001))
        lo, hi = prior_box(1.0, 0.01, -0.02, 0.001, 0.002)
        return ctc, lo, hi, TOY_TRUTH.copy()

    return make
