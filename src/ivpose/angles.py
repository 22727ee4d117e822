"""Angle intervals as sets of angles modulo 2π (the spec's containment rule).

The spec (``shared/spec/dataset.md``, "Angles as intervals") reads an angle
interval ``[lo, hi]`` as a set of reals that may extend past ±π: a true angle
``a`` is contained when ``a + 2kπ ∈ [lo, hi]`` for some integer ``k``. Two
intervals describing the same angles may therefore differ by a multiple of
2π (a roll measured as ``π - 0.001`` and one wrapped to ``-π + 0.001``), and
a plain interval intersection of them can be empty although they share
angles. The functions here never lose an angle under that rule:

* :func:`two_k_pi` -- outward enclosure of ``2kπ``;
* :func:`shift` -- enclosure of ``[lo, hi] + 2kπ``;
* :func:`recentre` -- the same set shifted to a centre in ``[-π, π)``;
* :func:`covers_circle` -- whether an interval holds every angle;
* :func:`intersect` -- an interval holding every angle of both sets.

``2π`` is not a double: it lies strictly between the consecutive doubles
``TWO_PI_LO = fl(2π)`` (``2.45e-16`` short) and ``TWO_PI_HI``, so
``2kπ`` is enclosed by ``k·[TWO_PI_LO, TWO_PI_HI]`` multiplied with
directed rounding (:mod:`ivpose.interval.rounding`), in round-to-nearest
whatever the caller's mode (:func:`~ivpose.interval.fpu.round_to_nearest`).
Scalar Python on purpose: these run a few times per image epoch, on the
estimator's state.
"""

from __future__ import annotations

import math

from .interval.core import TWO_PI_HI, TWO_PI_LO
from .interval.fpu import round_to_nearest
from .interval.rounding import add_down, add_up, mul_down, mul_up

__all__ = ["covers_circle", "intersect", "recentre", "shift", "two_k_pi"]

EMPTY = (math.inf, -math.inf)
#: Beyond this magnitude the number of turns ``x / 2π`` is not computed reliably.
_MAX_TURN_ARG = 2.0**50


@round_to_nearest
def two_k_pi(k: int) -> tuple[float, float]:
    """Outward enclosure ``[lo, hi]`` of ``2kπ`` (``(0, 0)`` for ``k = 0``)."""
    kf = float(k)
    if not math.isfinite(kf) or kf != k or kf != math.floor(kf):
        raise ValueError(f"k must be an integer exactly representable as a float, got {k!r}")
    k = kf
    if k >= 0.0:
        return mul_down(k, TWO_PI_LO), mul_up(k, TWO_PI_HI)
    return mul_down(k, TWO_PI_HI), mul_up(k, TWO_PI_LO)


@round_to_nearest
def shift(lo: float, hi: float, k: int) -> tuple[float, float]:
    """Enclosure of ``[lo, hi] + 2kπ`` (outward rounded; unchanged for ``k = 0``)."""
    if k == 0:
        return lo, hi
    s_lo, s_hi = two_k_pi(k)
    return add_down(lo, s_lo), add_up(hi, s_hi)


@round_to_nearest
def recentre(lo: float, hi: float) -> tuple[float, float]:
    """The set ``[lo, hi]`` shifted by ``2kπ`` so that its centre lies in ``[-π, π)``.

    The shift is outward rounded, so the result holds every angle of the
    input (modulo 2π). Intervals with an infinite bound are returned as is.
    """
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return lo, hi
    k = math.floor((0.5 * lo + 0.5 * hi + math.pi) / TWO_PI_LO)
    return shift(lo, hi, -k)


@round_to_nearest
def covers_circle(lo: float, hi: float) -> bool:
    """Whether ``[lo, hi]`` certainly holds every angle (its width is at least 2π)."""
    return lo <= hi and add_down(hi, -lo) >= TWO_PI_HI


@round_to_nearest
def intersect(a_lo: float, a_hi: float, b_lo: float, b_hi: float) -> tuple[float, float]:
    """An interval holding every angle that lies in both ``[a]`` and ``[b]`` modulo 2π.

    The result is the hull of the pieces ``[a] ∩ ([b] + 2kπ)`` over every
    integer ``k`` (each shift outward rounded), so it lies in ``[a]``'s
    representative. When ``[a]`` holds every angle the result is ``[b]``;
    when only ``[b]`` does, ``[a]``. Either operand alone is always a sound
    answer, and is returned where the number of turns cannot be computed
    reliably (bounds beyond ``2**50``).

    Parameters
    ----------
    a_lo, a_hi, b_lo, b_hi : float
        Bounds (possibly infinite, not NaN); ``lo > hi`` is the empty set.

    Returns
    -------
    lo, hi : float
        ``(inf, -inf)`` when the two sets share no angle.
    """
    if a_lo > a_hi or b_lo > b_hi:
        return EMPTY
    if covers_circle(a_lo, a_hi):
        return b_lo, b_hi
    if covers_circle(b_lo, b_hi):
        return a_lo, a_hi
    # both are now finite and narrower than 2π plus a few ulps
    if max(abs(a_lo), abs(a_hi), abs(b_lo), abs(b_hi)) > _MAX_TURN_ARG:
        return a_lo, a_hi
    # [b] + 2kπ meets [a] only for (a_lo - b_hi)/2π <= k <= (a_hi - b_lo)/2π; the
    # quotients are within 0.1 of those reals here, so one more k each side suffices
    k_first = math.ceil((a_lo - b_hi) / TWO_PI_LO) - 1
    k_last = math.floor((a_hi - b_lo) / TWO_PI_LO) + 1
    lo, hi = EMPTY
    for k in range(k_first, k_last + 1):
        s_lo, s_hi = shift(b_lo, b_hi, k)
        p_lo, p_hi = max(a_lo, s_lo), min(a_hi, s_hi)
        if p_lo <= p_hi:
            lo, hi = min(lo, p_lo), max(hi, p_hi)
    return lo, hi
