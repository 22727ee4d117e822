"""The rounding-mode guard: ivpose stays sound after codac changed the mode."""

from __future__ import annotations

import numpy as np

from ivpose.interval.fpu import (
    FE_TONEAREST,
    _libm,
    ensure_round_to_nearest,
    foreign_rounding,
    rounding_mode,
)

FE_UPWARD_X86 = 0x800


def test_guard_restores_round_to_nearest():
    _libm.fesetround(FE_UPWARD_X86)
    try:
        assert rounding_mode() != FE_TONEAREST
        one_third_up = (np.float64(1.0) / np.float64(3.0)).hex()
        assert ensure_round_to_nearest() is True
        assert rounding_mode() == FE_TONEAREST
        assert (np.float64(1.0) / np.float64(3.0)).hex() != one_third_up
        assert ensure_round_to_nearest() is False
    finally:
        ensure_round_to_nearest()


def test_foreign_rounding_context_restores_mode():
    with foreign_rounding():
        _libm.fesetround(FE_UPWARD_X86)
    assert rounding_mode() == FE_TONEAREST


def test_solver_entry_point_restores_caller_mode():
    """The solver runs in round-to-nearest and hands the caller's (codac's) mode back."""
    from types import SimpleNamespace

    from ivpose.estimation.frame import prior_box, solve_frame
    from ivpose.model.camera import Camera

    cam = Camera(640, 480, 600.0, 600.0, 319.5, 239.5)
    pts = np.array([[4.0, -1.0, 0.5], [4.5, 0.8, 1.2], [5.0, 0.0, 0.2], [3.5, 1.2, 1.4]])
    truth = np.array([0.1, -0.2, 1.0, 0.01, -0.02, 0.05])
    uv = cam.project(truth, pts)
    lo, hi = prior_box(1.0, 0.01, -0.02, 0.001, 0.002)
    _libm.fesetround(FE_UPWARD_X86)
    try:
        paving = solve_frame(cam, pts, uv, lo, hi, SimpleNamespace(pixel=4.5, landmark=0.001))
        assert rounding_mode() == FE_UPWARD_X86
    finally:
        ensure_round_to_nearest()
    assert paving.contains(truth)
