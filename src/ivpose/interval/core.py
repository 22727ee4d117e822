"""Interval operations on bound pairs, compiled with Numba.

This is the arithmetic core: every function takes intervals as ``(lo, hi)``
float pairs and returns a ``(lo, hi)`` tuple, so that contractors compiled
with Numba can call them with no allocation. The scalar
:class:`ivpose.interval.Interval` type and the batched array form both call
these same functions: one semantics, three front-ends.

Semantics are IEEE 1788 set-based:

* intervals are closed, connected subsets of the reals with bounds in the
  extended reals; ``[entire] = (-inf, +inf)``;
* the empty set is represented by ``(+inf, -inf)`` (``lo > hi``); every
  operation returns empty for an empty operand;
* results are outward rounded: tightest binary64 bounds for ``+ - * /``,
  ``sqr``, ``sqrt`` and their reverse operations (see
  :mod:`ivpose.interval.rounding`), and widened by a documented ulp margin
  for functions computed with libm (trigonometric ones);
* division by an interval containing zero returns the interval hull of the
  set-based result (e.g. ``[1,2]/[-1,1] = entire``), as IEEE 1788 ``div``
  does. :func:`div_parts` gives the two pieces when a contractor wants them.
* ``-0.0`` bounds are normalized to ``+0.0`` on output where IEEE 1788 asks.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ivpose.interval.rounding import (
    INF,
    add_down,
    add_up,
    div_down,
    div_up,
    libm_down,
    libm_up,
    mul_down,
    mul_up,
    pow_int_bound,
    sqrt_down,
    sqrt_up,
    sub_down,
    sub_up,
)

EMPTY = (INF, -INF)
ENTIRE = (-INF, INF)
PI_LO = 3.141592653589793  # largest double below pi
PI_HI = 3.1415926535897936  # smallest double above pi
TWO_PI_LO = 6.283185307179586
TWO_PI_HI = 6.283185307179587
HALF_PI_LO = 1.5707963267948966
HALF_PI_HI = 1.5707963267948968


@njit(cache=True, error_model="numpy")
def is_empty(lo: float, hi: float) -> bool:
    return not (lo <= hi)


@njit(cache=True, error_model="numpy")
def _z(x: float) -> float:
    """Turn -0.0 into +0.0 (IEEE 1788 bound normalization)."""
    return x + 0.0


@njit(cache=True, error_model="numpy")
def intersect(al, ah, bl, bh):
    lo = max(al, bl)
    hi = min(ah, bh)
    if not (lo <= hi):
        return EMPTY
    return lo, hi


@njit(cache=True, error_model="numpy")
def hull(al, ah, bl, bh):
    if is_empty(al, ah):
        return bl, bh
    if is_empty(bl, bh):
        return al, ah
    return min(al, bl), max(ah, bh)


@njit(cache=True, error_model="numpy")
def neg(al, ah):
    if is_empty(al, ah):
        return EMPTY
    return _z(-ah), _z(-al)


@njit(cache=True, error_model="numpy")
def add(al, ah, bl, bh):
    if is_empty(al, ah) or is_empty(bl, bh):
        return EMPTY
    return _z(add_down(al, bl)), _z(add_up(ah, bh))


@njit(cache=True, error_model="numpy")
def sub(al, ah, bl, bh):
    if is_empty(al, ah) or is_empty(bl, bh):
        return EMPTY
    return _z(add_down(al, -bh)), _z(add_up(ah, -bl))


@njit(cache=True, error_model="numpy")
def mul(al, ah, bl, bh):
    """Product; endpoint products use the convention ``0 * inf = 0``."""
    if is_empty(al, ah) or is_empty(bl, bh):
        return EMPTY
    # sign-case table (two rounded products except when both straddle 0):
    # this is the hot path of every contractor
    if al >= 0.0:
        if bl >= 0.0:
            return _z(mul_down(al, bl)), _z(mul_up(ah, bh))
        if bh <= 0.0:
            return _z(mul_down(ah, bl)), _z(mul_up(al, bh))
        return _z(mul_down(ah, bl)), _z(mul_up(ah, bh))
    if ah <= 0.0:
        if bl >= 0.0:
            return _z(mul_down(al, bh)), _z(mul_up(ah, bl))
        if bh <= 0.0:
            return _z(mul_down(ah, bh)), _z(mul_up(al, bl))
        return _z(mul_down(al, bh)), _z(mul_up(al, bl))
    if bl >= 0.0:
        return _z(mul_down(al, bh)), _z(mul_up(ah, bh))
    if bh <= 0.0:
        return _z(mul_down(ah, bl)), _z(mul_up(al, bl))
    lo = min(mul_down(al, bh), mul_down(ah, bl))
    hi = max(mul_up(al, bl), mul_up(ah, bh))
    return _z(lo), _z(hi)


@njit(cache=True, error_model="numpy")
def scale(c: float, al, ah):
    """Product of the exact constant ``c`` by an interval."""
    if is_empty(al, ah):
        return EMPTY
    if c == 0.0:
        return 0.0, 0.0
    if c > 0.0:
        return _z(mul_down(c, al)), _z(mul_up(c, ah))
    return _z(mul_down(c, ah)), _z(mul_up(c, al))


@njit(cache=True, error_model="numpy")
def div_nonzero(al, ah, bl, bh):
    """``[a] / [b]`` when ``[b]`` excludes zero (``bl > 0`` or ``bh < 0``; the caller checks).

    Sign-case table, so that no endpoint quotient is ``inf / inf``: the
    finite bound of ``b`` next to zero is the one dividing an unbounded
    bound of ``a``.
    """
    if bl > 0.0:
        if al >= 0.0:
            return _z(div_down(al, bh)), _z(div_up(ah, bl))
        if ah <= 0.0:
            return _z(div_down(al, bl)), _z(div_up(ah, bh))
        return _z(div_down(al, bl)), _z(div_up(ah, bl))
    # bh < 0
    if al >= 0.0:
        return _z(div_down(ah, bh)), _z(div_up(al, bl))
    if ah <= 0.0:
        return _z(div_down(ah, bl)), _z(div_up(al, bh))
    return _z(div_down(ah, bh)), _z(div_up(al, bh))


@njit(cache=True, error_model="numpy")
def div_parts(al, ah, bl, bh):
    """Set-based ``a / b`` as up to two intervals ``(p1, p2)``.

    Returns ``(lo1, hi1, lo2, hi2)``; an unused part is empty. When ``b``
    contains zero in its interior and ``a`` excludes zero, the result is the
    union of two half-lines, which contractors (``mul_rev``) exploit.
    """
    e = INF
    if is_empty(al, ah) or is_empty(bl, bh) or (bl == 0.0 and bh == 0.0):
        return e, -e, e, -e
    if bl > 0.0 or bh < 0.0:
        lo, hi = div_nonzero(al, ah, bl, bh)
        return lo, hi, e, -e
    # 0 in b, b != [0, 0]: only the non-zero b count
    if al == 0.0 and ah == 0.0:
        return 0.0, 0.0, e, -e
    if al < 0.0 < ah:
        return -INF, INF, e, -e
    if ah <= 0.0:
        # a <= 0, a != [0, 0]
        if ah == 0.0:
            if bl == 0.0:
                return -INF, 0.0, e, -e
            if bh == 0.0:
                return 0.0, INF, e, -e
            return -INF, INF, e, -e
        # a < 0: for b in [bl, 0) a/b is [ah/bl, +inf), for (0, bh] (-inf, ah/bh]
        if bl == 0.0:
            return -INF, _z(div_up(ah, bh)), e, -e
        if bh == 0.0:
            return _z(div_down(ah, bl)), INF, e, -e
        return -INF, _z(div_up(ah, bh)), _z(div_down(ah, bl)), INF
    # a >= 0, a != [0, 0]
    if al == 0.0:
        if bl == 0.0:
            return 0.0, INF, e, -e
        if bh == 0.0:
            return -INF, 0.0, e, -e
        return -INF, INF, e, -e
    if bl == 0.0:
        return _z(div_down(al, bh)), INF, e, -e
    if bh == 0.0:
        return -INF, _z(div_up(al, bl)), e, -e
    return -INF, _z(div_up(al, bl)), _z(div_down(al, bh)), INF


@njit(cache=True, error_model="numpy")
def div(al, ah, bl, bh):
    """Quotient; the interval hull of the set-based result when 0 is in ``b``."""
    l1, h1, l2, h2 = div_parts(al, ah, bl, bh)
    return hull(l1, h1, l2, h2)


@njit(cache=True, error_model="numpy")
def recip(al, ah):
    return div(1.0, 1.0, al, ah)


@njit(cache=True, error_model="numpy")
def sqr(al, ah):
    if is_empty(al, ah):
        return EMPTY
    if al >= 0.0:
        return _z(mul_down(al, al)), mul_up(ah, ah)
    if ah <= 0.0:
        return _z(mul_down(ah, ah)), mul_up(al, al)
    return 0.0, max(mul_up(al, al), mul_up(ah, ah))


@njit(cache=True, error_model="numpy")
def sqrt(al, ah):
    al = max(al, 0.0)
    if is_empty(al, ah):
        return EMPTY
    return _z(sqrt_down(al)), sqrt_up(ah)


@njit(cache=True, error_model="numpy")
def _pow_b(x: float, n: int, up: bool) -> float:
    """Directed bound of ``x**n`` for a bound ``x`` (any sign, 0, +-inf), n != 0.

    ``x = 0`` with ``n < 0`` is excluded by the callers.
    """
    if x == 0.0:
        return 0.0
    neg = x < 0.0 and (n & 1) == 1
    ax = abs(x)
    if math.isinf(ax):
        r = INF if n > 0 else 0.0
        return _z(-r) if neg else r
    if neg:
        return -pow_int_bound(ax, n, not up)
    return pow_int_bound(ax, n, up)


@njit(cache=True, error_model="numpy")
def pown(al, ah, n: int):
    """Integer power ``x**n`` (n may be negative or zero), tightest bounds.

    ``x**0 = 1`` for every x (also 0), ``x**n`` for ``n < 0`` is ``1 / x**-n``
    over the non-zero elements of ``x``.
    """
    if is_empty(al, ah):
        return EMPTY
    if n == 0:
        return 1.0, 1.0
    if n == 1:
        return _z(al), _z(ah)
    even = (n & 1) == 0
    if n > 0:
        if even:
            if al <= 0.0 <= ah:
                return 0.0, _pow_b(max(-al, ah), n, True)
            mig = min(abs(al), abs(ah))
            mag = max(abs(al), abs(ah))
            return _z(_pow_b(mig, n, False)), _pow_b(mag, n, True)
        return _z(_pow_b(al, n, False)), _z(_pow_b(ah, n, True))
    # n < 0: 1 / x**-n over x != 0
    if al == 0.0 and ah == 0.0:
        return EMPTY
    if even:
        mag = max(abs(al), abs(ah))
        if al <= 0.0 <= ah:
            return _z(_pow_b(mag, n, False)), INF
        mig = min(abs(al), abs(ah))
        return _z(_pow_b(mag, n, False)), _pow_b(mig, n, True)
    # odd negative: decreasing on each side of 0
    if al < 0.0 < ah:
        return -INF, INF
    if al == 0.0:
        return _z(_pow_b(ah, n, False)), INF
    if ah == 0.0:
        return -INF, _z(_pow_b(al, n, True))
    return _z(_pow_b(ah, n, False)), _z(_pow_b(al, n, True))


@njit(cache=True, error_model="numpy")
def iabs(al, ah):
    """Absolute value ``{|x| : x in A}``."""
    if is_empty(al, ah):
        return EMPTY
    if al >= 0.0:
        return _z(al), ah
    if ah <= 0.0:
        return _z(-ah), -al
    return 0.0, max(-al, ah)


@njit(cache=True, error_model="numpy")
def imin(al, ah, bl, bh):
    """Elementwise minimum ``{min(a, b) : a in A, b in B}``."""
    if is_empty(al, ah) or is_empty(bl, bh):
        return EMPTY
    return _z(min(al, bl)), _z(min(ah, bh))


@njit(cache=True, error_model="numpy")
def imax(al, ah, bl, bh):
    """Elementwise maximum ``{max(a, b) : a in A, b in B}``."""
    if is_empty(al, ah) or is_empty(bl, bh):
        return EMPTY
    return _z(max(al, bl)), _z(max(ah, bh))


@njit(cache=True, error_model="numpy")
def _sign(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@njit(cache=True, error_model="numpy")
def _round_away(x: float) -> float:
    """Round to nearest, ties away from zero (exact: ``x - trunc(x)`` is exact)."""
    t = np.trunc(x)
    if abs(x - t) >= 0.5:
        return t + (1.0 if x > 0.0 else -1.0)
    return t


@njit(cache=True, error_model="numpy")
def sign(al, ah):
    """``{sign(x) : x in A}`` hull (values in {-1, 0, 1})."""
    if is_empty(al, ah):
        return EMPTY
    return _sign(al), _sign(ah)


@njit(cache=True, error_model="numpy")
def floor(al, ah):
    """Hull of ``{floor(x) : x in A}``."""
    if is_empty(al, ah):
        return EMPTY
    return _z(np.floor(al)), _z(np.floor(ah))


@njit(cache=True, error_model="numpy")
def ceil(al, ah):
    """Hull of ``{ceil(x) : x in A}``."""
    if is_empty(al, ah):
        return EMPTY
    return _z(np.ceil(al)), _z(np.ceil(ah))


@njit(cache=True, error_model="numpy")
def trunc(al, ah):
    """Hull of ``{trunc(x) : x in A}`` (rounding toward zero)."""
    if is_empty(al, ah):
        return EMPTY
    return _z(np.trunc(al)), _z(np.trunc(ah))


@njit(cache=True, error_model="numpy")
def round_ties_even(al, ah):
    """Hull of ``{x rounded to the nearest integer, ties to even}``."""
    if is_empty(al, ah):
        return EMPTY
    return _z(np.rint(al)), _z(np.rint(ah))


@njit(cache=True, error_model="numpy")
def round_ties_away(al, ah):
    """Hull of ``{x rounded to the nearest integer, ties away from 0}``."""
    if is_empty(al, ah):
        return EMPTY
    return _z(_round_away(al)), _z(_round_away(ah))


# --- trigonometric functions -------------------------------------------------

_TRIG_MAX_ARG = 2.0**50  # reverse ops: beyond this, 2k*pi cannot be placed to 1 ulp


@njit(cache=True, error_model="numpy")
def _tol(al: float, ah: float) -> float:
    """Absolute tolerance on the position of shifted branches ``p + 2k*pi``.

    Used by the reverse trigonometric operations. ``k * (2*pi as double)``
    differs from the real ``2k*pi`` by at most ``|k| * 2.5e-16``, and the
    product and sum roundings add at most ``2.3e-16 * |x|``; ``1e-15 *
    (1 + |x|)`` is about four times that.
    """
    return 1e-15 * (1.0 + max(abs(al), abs(ah)))


@njit(cache=True, error_model="numpy")
def _libm_lo(v: float, x: float) -> float:
    """Lower bound of ``f(x)`` from the libm value ``v``; exact when ``x == 0``
    for the odd functions with ``f(0) = 0`` (sin, tan, asin, atan)."""
    if x == 0.0:
        return 0.0
    return libm_down(v)


@njit(cache=True, error_model="numpy")
def _libm_hi(v: float, x: float) -> float:
    if x == 0.0:
        return 0.0
    return libm_up(v)


@njit(cache=True, error_model="numpy")
def _trig_piece(al, ah, use_sin: bool):
    """sin or cos over ``[al, ah]`` of width < pi (finite bounds).

    The interval holds at most one zero of the derivative; an extremum lies
    inside exactly when the derivative changes sign between the two ends,
    which the libm values at the ends decide (a double is never a zero of
    cos, nor of sin except 0, and libm is accurate to a few ulp, so the
    signs are right).
    """
    if use_sin:
        fa = math.sin(al)
        fb = math.sin(ah)
        da = math.cos(al)
        db = math.cos(ah)
        lo = _libm_lo(min(fa, fb), al if fa <= fb else ah)
        hi = _libm_hi(max(fa, fb), ah if fa <= fb else al)
    else:
        if al == 0.0 and ah == 0.0:
            return 1.0, 1.0  # cos(0) = 1 exactly
        fa = math.cos(al)
        fb = math.cos(ah)
        da = -math.sin(al)
        db = -math.sin(ah)
        lo = libm_down(min(fa, fb))
        hi = libm_up(max(fa, fb))
        if al == 0.0 or ah == 0.0:
            hi = 1.0  # cos(0) = 1 exactly
    if da > 0.0 and db < 0.0:
        hi = 1.0
    if da < 0.0 and db > 0.0:
        lo = -1.0
    return max(lo, -1.0), min(hi, 1.0)


@njit(cache=True, error_model="numpy")
def _trig(al, ah, use_sin: bool):
    if is_empty(al, ah):
        return EMPTY
    if math.isinf(al) or math.isinf(ah):
        return -1.0, 1.0
    w = sub_up(ah, al)
    if w <= PI_LO:
        lo, hi = _trig_piece(al, ah, use_sin)
        return _z(lo), _z(hi)
    if w <= TWO_PI_LO:
        # two halves of width < pi each (when the midpoint splits it finely)
        m = midpoint(al, ah)
        if sub_up(m, al) <= PI_LO and sub_up(ah, m) <= PI_LO:
            l1, h1 = _trig_piece(al, m, use_sin)
            l2, h2 = _trig_piece(m, ah, use_sin)
            return _z(min(l1, l2)), _z(max(h1, h2))
    return -1.0, 1.0


@njit(cache=True, error_model="numpy")
def sin(al, ah):
    """Sine; tight to the libm margin, for any finite argument."""
    return _trig(al, ah, True)


@njit(cache=True, error_model="numpy")
def cos(al, ah):
    """Cosine; tight to the libm margin, for any finite argument."""
    return _trig(al, ah, False)


@njit(cache=True, error_model="numpy")
def _tan_piece(al, ah):
    """tan over ``[al, ah]`` of width < pi/2: entire if a pole lies inside.

    Such an interval holds a pole iff tan changes sign from + to - across it
    (tan increases between poles, and a pole is at most pi/2 away from
    either end).
    """
    ta = math.tan(al)
    tb = math.tan(ah)
    if ta > 0.0 and tb < 0.0:
        return -INF, INF
    return _libm_lo(ta, al), _libm_hi(tb, ah)


@njit(cache=True, error_model="numpy")
def tan(al, ah):
    """Tangent; entire when the interval contains a pole pi/2 + k*pi."""
    if is_empty(al, ah):
        return EMPTY
    if math.isinf(al) or math.isinf(ah):
        return -INF, INF
    w = sub_up(ah, al)
    if w <= HALF_PI_LO:
        lo, hi = _tan_piece(al, ah)
        return _z(lo), _z(hi)
    if w <= PI_LO:
        m = midpoint(al, ah)
        if sub_up(m, al) <= HALF_PI_LO and sub_up(ah, m) <= HALF_PI_LO:
            l1, h1 = _tan_piece(al, m)
            l2, h2 = _tan_piece(m, ah)
            if math.isinf(l1) or math.isinf(l2):
                return -INF, INF
            return _z(l1), _z(h2)
    return -INF, INF


@njit(cache=True, error_model="numpy")
def asin_bounds(cl, ch):
    """Enclosure of asin over [cl, ch] ∩ [-1, 1] (monotone)."""
    cl = max(cl, -1.0)
    ch = min(ch, 1.0)
    if cl > ch:
        return EMPTY
    lo = max(_libm_lo(math.asin(cl), cl), -HALF_PI_HI)
    hi = min(_libm_hi(math.asin(ch), ch), HALF_PI_HI)
    return _z(lo), _z(hi)


@njit(cache=True, error_model="numpy")
def acos_bounds(cl, ch):
    """Enclosure of acos over [cl, ch] ∩ [-1, 1] (decreasing)."""
    cl = max(cl, -1.0)
    ch = min(ch, 1.0)
    if cl > ch:
        return EMPTY
    lo = 0.0 if ch == 1.0 else max(libm_down(math.acos(ch)), 0.0)
    return lo, min(libm_up(math.acos(cl)), PI_HI)


@njit(cache=True, error_model="numpy")
def asin(al, ah):
    """Inverse sine over ``[al, ah] ∩ [-1, 1]``."""
    if is_empty(al, ah):
        return EMPTY
    return asin_bounds(al, ah)


@njit(cache=True, error_model="numpy")
def acos(al, ah):
    """Inverse cosine over ``[al, ah] ∩ [-1, 1]``."""
    if is_empty(al, ah):
        return EMPTY
    return acos_bounds(al, ah)


@njit(cache=True, error_model="numpy")
def atan(al, ah):
    """Inverse tangent (increasing, values in ``(-pi/2, pi/2)``)."""
    if is_empty(al, ah):
        return EMPTY
    lo = max(_libm_lo(math.atan(al), al), -HALF_PI_HI)
    hi = min(_libm_hi(math.atan(ah), ah), HALF_PI_HI)
    return _z(lo), _z(hi)


@njit(cache=True, error_model="numpy")
def _atan2_lo(y: float, x: float) -> float:
    """Lower bound of atan2(y, x) at a corner (no -0: callers normalize)."""
    if y == 0.0:
        if x > 0.0:
            return 0.0
        return PI_LO  # x < 0 (the origin is excluded by the callers)
    if x == 0.0:
        return HALF_PI_LO if y > 0.0 else -HALF_PI_HI
    return max(libm_down(math.atan2(y, x)), -PI_HI)


@njit(cache=True, error_model="numpy")
def _atan2_hi(y: float, x: float) -> float:
    """Upper bound of atan2(y, x) at a corner."""
    if y == 0.0:
        if x > 0.0:
            return 0.0
        return PI_HI
    if x == 0.0:
        return HALF_PI_HI if y > 0.0 else -HALF_PI_LO
    return min(libm_up(math.atan2(y, x)), PI_HI)


@njit(cache=True, error_model="numpy")
def atan2(yl, yh, xl, xh):
    """Interval ``atan2(y, x)``, values in ``(-pi, pi]`` (IEEE 1788 ``atan2``).

    Set-based: the hull of ``{atan2(y, x) : y in Y, x in X, (x, y) != 0}``.
    A box meeting the negative x axis with points below it gives
    ``[-pi, pi]``; otherwise the extremes are at corners (or at the axes
    when the box touches the origin).
    """
    if is_empty(yl, yh) or is_empty(xl, xh):
        return EMPTY
    yl = _z(yl)
    yh = _z(yh)
    xl = _z(xl)
    xh = _z(xh)
    if yl == 0.0 and yh == 0.0 and xl == 0.0 and xh == 0.0:
        return EMPTY  # atan2(0, 0) is undefined in IEEE 1788
    if xl < 0.0 and yl <= 0.0 <= yh:
        # the box meets the negative x axis, where atan2 = pi
        if yl < 0.0:
            return -PI_HI, PI_HI  # and values near -pi just below it
        # y >= 0: the minimum is at (xh, 0) if xh > 0, else at (xh, yh)
        if xh > 0.0:
            return 0.0, PI_HI
        if yh == 0.0:
            return PI_LO, PI_HI
        return _atan2_lo(yh, xh), PI_HI
    if xl == 0.0 and yl <= 0.0 <= yh:
        # the box touches the origin from the right half-plane x >= 0
        if yl < 0.0:
            lo = -HALF_PI_HI
        elif xh > 0.0:
            lo = 0.0
        else:
            lo = HALF_PI_LO
        if yh > 0.0:
            hi = HALF_PI_HI
        elif xh > 0.0:
            hi = 0.0
        else:
            hi = -HALF_PI_LO
        return lo, hi
    # atan2 is continuous on the box: extremes at the corners
    lo = min(
        min(_atan2_lo(yl, xl), _atan2_lo(yl, xh)),
        min(_atan2_lo(yh, xl), _atan2_lo(yh, xh)),
    )
    hi = max(
        max(_atan2_hi(yl, xl), _atan2_hi(yl, xh)),
        max(_atan2_hi(yh, xl), _atan2_hi(yh, xh)),
    )
    return _z(lo), _z(hi)


# --- reverse (projection) operations -----------------------------------------


@njit(cache=True, error_model="numpy")
def add_rev(cl, ch, bl, bh, xl, xh):
    """{x in X : exists b in B, x + b in C} = X ∩ (C - B)."""
    rl, rh = sub(cl, ch, bl, bh)
    return intersect(xl, xh, rl, rh)


@njit(cache=True, error_model="numpy")
def sub_rev1(cl, ch, bl, bh, xl, xh):
    """{x in X : exists b in B, x - b in C} = X ∩ (C + B)."""
    rl, rh = add(cl, ch, bl, bh)
    return intersect(xl, xh, rl, rh)


@njit(cache=True, error_model="numpy")
def sub_rev2(cl, ch, al, ah, xl, xh):
    """{x in X : exists a in A, a - x in C} = X ∩ (A - C)."""
    rl, rh = sub(al, ah, cl, ch)
    return intersect(xl, xh, rl, rh)


@njit(cache=True, error_model="numpy")
def mul_rev(bl, bh, cl, ch, xl, xh):
    """{x in X : exists b in B, b * x in C} (ITF1788 ``mulRevTen b c x``)."""
    if is_empty(bl, bh) or is_empty(cl, ch) or is_empty(xl, xh):
        return EMPTY
    if bl <= 0.0 <= bh and cl <= 0.0 <= ch:
        return xl, xh  # b = 0 makes every x consistent
    l1, h1, l2, h2 = div_parts(cl, ch, bl, bh)
    a1, b1 = intersect(xl, xh, l1, h1)
    a2, b2 = intersect(xl, xh, l2, h2)
    return hull(a1, b1, a2, b2)


@njit(cache=True, error_model="numpy")
def div_rev1(bl, bh, cl, ch, xl, xh):
    """{x in X : exists b in B, x / b in C} = X ∩ (C * B) (b != 0 ignored)."""
    rl, rh = mul(cl, ch, bl, bh)
    return intersect(xl, xh, rl, rh)


@njit(cache=True, error_model="numpy")
def div_rev2(al, ah, cl, ch, xl, xh):
    """{x in X : exists a in A, a / x in C} = mul_rev(C, A, X)."""
    return mul_rev(cl, ch, al, ah, xl, xh)


@njit(cache=True, error_model="numpy")
def sqr_rev(cl, ch, xl, xh):
    """{x in X : x*x in C} (ITF1788 ``sqrRevBin c x``)."""
    cl = max(cl, 0.0)
    if is_empty(cl, ch) or is_empty(xl, xh):
        return EMPTY
    rl = sqrt_down(cl)
    rh = sqrt_up(ch)
    p1l, p1h = intersect(xl, xh, rl, rh)
    p2l, p2h = intersect(xl, xh, -rh, -rl)
    lo, hi = hull(p1l, p1h, p2l, p2h)
    if is_empty(lo, hi):
        return EMPTY
    return _z(lo), _z(hi)


@njit(cache=True, error_model="numpy")
def abs_rev(cl, ch, xl, xh):
    """{x in X : |x| in C} (ITF1788 ``absRevBin c x``)."""
    cl = max(cl, 0.0)
    if is_empty(cl, ch) or is_empty(xl, xh):
        return EMPTY
    p1l, p1h = intersect(xl, xh, cl, ch)
    p2l, p2h = intersect(xl, xh, -ch, -cl)
    lo, hi = hull(p1l, p1h, p2l, p2h)
    if is_empty(lo, hi):
        return EMPTY
    return _z(lo), _z(hi)


@njit(cache=True, error_model="numpy")
def _shift(k: float):
    """Outward enclosure ``[s_lo, s_hi]`` of ``2k*pi`` (``2*pi`` in [TWO_PI_LO, TWO_PI_HI])."""
    if k == 0.0:
        return 0.0, 0.0
    if k > 0.0:
        return mul_down(k, TWO_PI_LO), mul_up(k, TWO_PI_HI)
    return mul_down(k, TWO_PI_HI), mul_up(k, TWO_PI_LO)


@njit(cache=True, error_model="numpy")
def _periodic_lo(xl, xh, p0l, p0h, p1l, p1h, tol) -> float:
    """Smallest point >= xl of X ∩ (pieces + 2k*pi), or +inf if none.

    No piece with ``k < ceil((xl - max ph) / 2pi)`` reaches xl; for
    ``|xl| <= 2**50`` the computed quotient is within 0.1 of that real, so
    its floor is never above the first useful ``k``.
    """
    k = math.floor((xl - max(p0h, p1h)) / TWO_PI_LO) * 1.0
    pmin = min(p0l, p1l)
    lo = INF
    for _ in range(6):
        s_lo, s_hi = _shift(k)
        found = False
        for j in range(2):
            pl = p0l if j == 0 else p1l
            ph = p0h if j == 0 else p1h
            if pl > ph:
                continue
            sl = add_down(pl, s_lo) - tol
            sh = add_up(ph, s_hi) + tol
            if sh >= xl and sl <= xh:
                lo = min(lo, max(sl, xl))
                found = True
        if found or add_down(pmin, s_lo) - tol > xh:
            break
        k += 1.0
    return lo


@njit(cache=True, error_model="numpy")
def _periodic_hi(xl, xh, p0l, p0h, p1l, p1h, tol) -> float:
    """Largest point <= xh of X ∩ (pieces + 2k*pi), or -inf if none (as above)."""
    k = math.ceil((xh - min(p0l, p1l)) / TWO_PI_LO) * 1.0
    pmax = max(p0h, p1h)
    hi = -INF
    for _ in range(6):
        s_lo, s_hi = _shift(k)
        found = False
        for j in range(2):
            pl = p0l if j == 0 else p1l
            ph = p0h if j == 0 else p1h
            if pl > ph:
                continue
            sl = add_down(pl, s_lo) - tol
            sh = add_up(ph, s_hi) + tol
            if sh >= xl and sl <= xh:
                hi = max(hi, min(sh, xh))
                found = True
        if found or add_up(pmax, s_hi) + tol < xl:
            break
        k -= 1.0
    return hi


@njit(cache=True, error_model="numpy")
def _periodic_rev(xl, xh, p0l, p0h, p1l, p1h, tol):
    """Hull of X ∩ ∪_k ([p0] + 2kπ ∪ [p1] + 2kπ), with [p0], [p1] in one period.

    The shifts ``2kπ`` are enclosed with directed rounding (``2π`` lies in
    ``[TWO_PI_LO, TWO_PI_HI]``), so no point is lost; ``tol`` is an extra
    absolute inflation of each shifted piece (callers pass 0). Each end of
    X is handled on its own: an infinite end, or one beyond ``2**50`` (where
    ``k`` cannot be found reliably), is kept.
    """
    if is_empty(xl, xh):
        return EMPTY
    if abs(xl) <= _TRIG_MAX_ARG:
        lo = _periodic_lo(xl, xh, p0l, p0h, p1l, p1h, tol)
        if lo == INF:
            return EMPTY
    else:
        lo = xl
    if abs(xh) <= _TRIG_MAX_ARG:
        hi = _periodic_hi(xl, xh, p0l, p0h, p1l, p1h, tol)
        if hi == -INF:
            return EMPTY
    else:
        hi = xh
    if lo > hi:
        return EMPTY
    return _z(lo), _z(hi)


#: ``sin_rev`` and ``cos_rev`` of an X inside [-_NEAR, _NEAR] (the attitude angles of a
#: pose box) take the shortcuts below: there, of the shifted pieces that
#: :func:`_periodic_rev` scans, only those of ``k = 0`` (and ``k = -1`` for the second
#: piece of sin) can meet X, since ``_NEAR < pi`` leaves a margin of 0.14 rad.
_NEAR = 3.0


@njit(cache=True, error_model="numpy")
def _cos_rev_near(xl, xh, al, ah):
    """:func:`_periodic_rev` of ``[al, ah] ∪ [-ah, -al]`` (acos pieces) for X in [-_NEAR, _NEAR].

    The same bounds: the pieces of ``k != 0`` lie beyond ``±(2pi - PI_HI) > ±_NEAR``
    and the pieces of ``k = 0`` are not shifted (the scan adds exactly 0).
    """
    i0 = al <= ah and ah >= xl and al <= xh
    i1 = al <= ah and -al >= xl and -ah <= xh
    if not (i0 or i1):
        return EMPTY
    lo = INF
    hi = -INF
    if i0:
        lo = max(al, xl)
        hi = min(ah, xh)
    if i1:
        lo = min(lo, max(-ah, xl))
        hi = max(hi, min(-al, xh))
    if lo > hi:
        return EMPTY
    return _z(lo), _z(hi)


@njit(cache=True, error_model="numpy")
def _sin_rev_near(xl, xh, al, ah, b0, b1):
    """:func:`_periodic_rev` of ``[al, ah] ∪ [b0, b1]`` (asin pieces) for X in [-_NEAR, _NEAR].

    The same bounds: besides the unshifted pieces, only ``[b0, b1] - 2pi`` (within
    ``[-3pi/2, -pi/2]``, its shift rounded outward as the scan does) can meet X, and it
    is scanned before them for the lower bound, after them for the upper one.
    """
    cl_ = add_down(b0, -TWO_PI_HI)
    ch_ = add_up(b1, -TWO_PI_LO)
    im = b0 <= b1 and ch_ >= xl and cl_ <= xh
    i0 = al <= ah and ah >= xl and al <= xh
    i1 = b0 <= b1 and b1 >= xl and b0 <= xh
    if not (im or i0 or i1):
        return EMPTY
    if im:
        lo = max(cl_, xl)
    else:
        lo = INF
        if i0:
            lo = max(al, xl)
        if i1:
            lo = min(lo, max(b0, xl))
    if i0 or i1:
        hi = -INF
        if i0:
            hi = min(ah, xh)
        if i1:
            hi = max(hi, min(b1, xh))
    else:
        hi = min(ch_, xh)
    if lo > hi:
        return EMPTY
    return _z(lo), _z(hi)


@njit(cache=True, error_model="numpy")
def sin_rev(cl, ch, xl, xh):
    """{x in X : sin(x) in C} (ITF1788 ``sinRevBin c x``), an outer enclosure.

    Excess over the exact hull: the libm margin of asin plus at most
    ``_tol(x)`` for the rounding of ``2k*pi``.
    """
    cl = max(cl, -1.0)
    ch = min(ch, 1.0)
    if is_empty(cl, ch) or is_empty(xl, xh):
        return EMPTY
    if cl == -1.0 and ch == 1.0:
        return xl, xh
    al, ah = asin_bounds(cl, ch)
    # pieces in one period: [asin cl, asin ch] and [pi - asin ch, pi - asin cl]
    b0 = sub_down(PI_LO, ah)
    b1 = sub_up(PI_HI, al)
    if -_NEAR <= xl and xh <= _NEAR:
        return _sin_rev_near(xl, xh, al, ah, b0, b1)
    return _periodic_rev(xl, xh, al, ah, b0, b1, 0.0)


@njit(cache=True, error_model="numpy")
def cos_rev(cl, ch, xl, xh):
    """{x in X : cos(x) in C} (ITF1788 ``cosRevBin c x``), an outer enclosure.

    Excess over the exact hull: as for :func:`sin_rev`, with acos.
    """
    cl = max(cl, -1.0)
    ch = min(ch, 1.0)
    if is_empty(cl, ch) or is_empty(xl, xh):
        return EMPTY
    if cl == -1.0 and ch == 1.0:
        return xl, xh
    al, ah = acos_bounds(cl, ch)
    # pieces: [acos ch, acos cl] and [-acos cl, -acos ch]
    if -_NEAR <= xl and xh <= _NEAR:
        return _cos_rev_near(xl, xh, al, ah)
    return _periodic_rev(xl, xh, al, ah, -ah, -al, 0.0)


@njit(cache=True, error_model="numpy")
def tan_rev(cl, ch, xl, xh):
    """{x in X : tan(x) in C} (ITF1788 ``tanRevBin c x``), an outer enclosure."""
    if is_empty(cl, ch) or is_empty(xl, xh):
        return EMPTY
    if math.isinf(cl) and math.isinf(ch):
        return xl, xh
    al, ah = atan(cl, ch)
    # pieces in one period of 2*pi: [atan cl, atan ch] and the same + pi
    b0 = add_down(al, PI_LO)
    b1 = add_up(ah, PI_HI)
    return _periodic_rev(xl, xh, al, ah, b0, b1, 0.0)


@njit(cache=True, error_model="numpy")
def width(al, ah) -> float:
    if is_empty(al, ah):
        return math.nan
    return add_up(ah, -al)


@njit(cache=True, error_model="numpy")
def midpoint(al, ah) -> float:
    """IEEE 1788 ``mid``: 0 for entire, +-MAX for half-unbounded intervals."""
    if is_empty(al, ah):
        return math.nan
    if math.isinf(al) and math.isinf(ah):
        return 0.0
    if math.isinf(al):
        return -1.7976931348623157e308
    if math.isinf(ah):
        return 1.7976931348623157e308
    m = 0.5 * al + 0.5 * ah  # no overflow; exact unless subnormal halves
    return min(max(m, al), ah)


__all__ = [
    "round_ties_away",
    "round_ties_even",
    "trunc",
    "ceil",
    "floor",
    "sign",
    "EMPTY",
    "ENTIRE",
    "abs_rev",
    "acos",
    "acos_bounds",
    "add",
    "add_rev",
    "asin",
    "asin_bounds",
    "atan",
    "atan2",
    "cos",
    "cos_rev",
    "div",
    "div_parts",
    "div_rev1",
    "div_rev2",
    "hull",
    "iabs",
    "imax",
    "imin",
    "intersect",
    "is_empty",
    "midpoint",
    "mul",
    "mul_rev",
    "neg",
    "pown",
    "recip",
    "scale",
    "sin",
    "sin_rev",
    "sqr",
    "sqr_rev",
    "sqrt",
    "sub",
    "sub_rev1",
    "sub_rev2",
    "tan",
    "tan_rev",
    "width",
]
