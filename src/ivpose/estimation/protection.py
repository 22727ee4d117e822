"""Protection levels: guaranteed bounds on the error of a point estimate.

For an ``ok`` epoch with hull ``[lo, hi]`` and reported estimate ``e``:

* ``hpl``: the largest horizontal distance from ``e`` to a pose of the hull,
  ``max over the four (x, y) corners of |corner - e|``, which is
  ``hypot(max(|lo_x - e_x|, |hi_x - e_x|), max(|lo_y - e_y|, |hi_y - e_y|))``;
* ``vpl``: the largest vertical distance ``max(|lo_z - e_z|, |hi_z - e_z|)``;
* ``ypl``: the largest yaw difference, modulo 2π, between ``e_yaw`` and an
  angle of ``[lo_yaw, hi_yaw]``, i.e. ``max |wrap(a - e_yaw)|`` (at most π).

When the hull holds the true pose (the guarantee, if every measurement
respects its bound), the true horizontal, vertical and yaw errors of ``e``
are at most these levels. ``hpl`` and ``vpl`` are computed with upward
rounding (:mod:`ivpose.interval.rounding`), so they are never below the exact
maximum. ``ypl`` involves reduction modulo 2π in plain floating point; it is
raised by ``8 ulp(π + |a|)`` of its operands (a documented inflation, far
above the few ulps that reduction can lose) and capped at the upper bound of
π.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ivpose.interval.fpu import ensure_round_to_nearest
from ivpose.interval.rounding import add_up, div_up, mul_up, sqrt_up, sub_up
from ivpose.model.angles import TWO_PI, YAW, X, Y, Z
from ivpose.model.epoch import Epoch

#: Extension columns written by :func:`add_protection_levels`.
PL_COLUMNS = ("hpl", "vpl", "ypl")
#: The smallest double above π (every yaw difference is at most π).
PI_UP = math.nextafter(math.pi, math.inf)


def _reach(lo: float, hi: float, e: float) -> float:
    """``max(|lo - e|, |hi - e|)`` rounded upward (``inf`` if a bound is)."""
    return max(sub_up(e, lo), sub_up(hi, e), 0.0)


def _hypot_up(a: float, b: float) -> float:
    """``hypot(a, b)`` (``a, b >= 0``) rounded upward; scaled: no overflow, tight when tiny."""
    m, n = max(a, b), min(a, b)
    if m == 0.0 or math.isinf(m):
        return m
    r = div_up(n, m)
    return mul_up(m, sqrt_up(add_up(1.0, mul_up(r, r))))


def yaw_reach(lo: float, hi: float, e: float) -> float:
    """Largest ``|wrap(a - e)|`` over the angles ``a`` of ``[lo, hi]`` (modulo 2π), inflated.

    Never below the exact value; ``PI_UP`` when the interval covers, or
    nearly covers, an angle opposite to ``e``.
    """
    a, b = lo - e, hi - e
    if not (math.isfinite(a) and math.isfinite(b)):
        return PI_UP
    tol = 8.0 * math.ulp(math.pi + max(abs(a), abs(b)))
    if b - a >= TWO_PI - tol:
        return PI_UP
    k = math.floor((a + math.pi) / TWO_PI)  # shift a into [-pi, pi) (up to rounding)
    a, b = a - k * TWO_PI, b - k * TWO_PI
    if b >= math.pi - tol or a <= -math.pi + tol:
        return PI_UP  # the interval holds (or nearly holds) the opposite angle
    return min(PI_UP, max(abs(a), abs(b)) + tol)


def protection_levels(lo: np.ndarray, hi: np.ndarray, estimate: np.ndarray) -> dict[str, float]:
    """``{"hpl", "vpl", "ypl"}`` of ``estimate`` in the hull ``[lo, hi]`` (metres, radians).

    Parameters
    ----------
    lo, hi : ndarray, shape (6,)
        Hull of the domain (may be infinite: the level is then ``inf``, or π for yaw).
    estimate : ndarray, shape (6,)
        The reported point estimate (finite; it need not lie in the hull).
    """
    ensure_round_to_nearest()
    lo, hi, e = (np.asarray(v, float) for v in (lo, hi, estimate))
    dx = _reach(float(lo[X]), float(hi[X]), float(e[X]))
    dy = _reach(float(lo[Y]), float(hi[Y]), float(e[Y]))
    hpl = _hypot_up(dx, dy)
    return {
        "hpl": float(hpl),
        "vpl": float(_reach(float(lo[Z]), float(hi[Z]), float(e[Z]))),
        "ypl": yaw_reach(float(lo[YAW]), float(hi[YAW]), float(e[YAW])),
    }


def add_protection_levels(epochs: Sequence[Epoch]) -> list[Epoch]:
    """Set ``extra["hpl"|"vpl"|"ypl"]`` on every ``ok`` epoch with a hull and an estimate.

    Call it after the point estimate is final (the levels bound the error of
    the estimate the epoch reports). Epochs are changed in place and returned.
    """
    for e in epochs:
        if e.ok and e.lo is not None and e.hi is not None and e.estimate is not None:
            e.extra.update(protection_levels(e.lo, e.hi, e.estimate))
    return list(epochs)


__all__ = ["PI_UP", "PL_COLUMNS", "add_protection_levels", "protection_levels", "yaw_reach"]
