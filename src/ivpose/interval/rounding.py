"""Directed rounding of elementary floating-point operations, in Numba.

Why by hand: NumPy offers no rounding-mode control, and changing the FPU mode
per operation is neither portable nor cheap. Instead each operation is done
in round-to-nearest and an *error-free transformation* (TwoSum, or an exact
FMA residual) tells on which side of the computed value the exact result
lies. The bound is then moved one ulp outward only when the exact result is
on the wrong side. This gives the *tightest* binary64 bounds (what IEEE 1788
calls tightest), not just valid ones, at the cost of a few extra flops.

Where an error-free residual could underflow (products and quotients near
the subnormal range) the operation is redone on the mantissas (``frexp``,
exact), where the residual is exact, and the result is rounded onto the
binary64 grid at the true exponent by :func:`round_scaled`, which handles the
subnormal grid and overflow. Square roots scale by an even power of two.
Results are tightest in every range, subnormals included.

Elementary functions (sin, cos, tan, asin, acos, atan, atan2) come from the
platform libm, which is not correctly rounded; glibc's double versions are
within 1 ulp (its libm-test-ulps tables; Zimmermann's 2021 survey finds at
most 0.5-0.9 ulp for these). We widen their results by ``LIBM_ULPS`` = 4
ulp on each side (``|v| * 4 * 2**-52 + 4 * 2**-1074``, i.e. 4 to 8 ulp),
at least four times the documented error, so the true value is enclosed.
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

MAX = np.finfo(np.float64).max
TINY = 5e-324  # smallest subnormal, 2**-1074
INF = math.inf
_SCALE_UP = 2.0**200
_TINY_PRODUCT = 2.0**-900

_PHI = 2.0**-53 * (1.0 + 2.0**-52)  # u (1 + 2u), u = 2**-53
_SUCC_SLOW = 2.0**-1019  # below this, fall back to nextafter

LIBM_ULPS = 4
_LIBM_REL = LIBM_ULPS * 2.0**-52
_LIBM_ABS = LIBM_ULPS * TINY  # the same number of ulps in the subnormal range


@intrinsic
def fma(typingctx, a, b, c):
    """Fused multiply-add ``a*b + c`` with a single rounding (LLVM ``llvm.fma``)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        dbl = ir.DoubleType()
        fnty = ir.FunctionType(dbl, [dbl, dbl, dbl])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.fma.f64")
        return builder.call(fn, args)

    return sig, codegen


@njit(cache=True, inline="always", error_model="numpy")
def next_up(x: float) -> float:
    """Smallest double greater than ``x`` (``inf`` stays ``inf``).

    Rump, Zimmermann, Boldo & Melquiond (BIT 2009): in round-to-nearest,
    ``x + (phi |x| + eta)`` is exactly the successor of ``x``, except just
    above the underflow threshold, where we call ``nextafter`` (the libm
    call is several times slower than this branch-free formula).
    """
    if abs(x) < _SUCC_SLOW:
        return np.nextafter(x, INF)
    if x == -INF:
        return -MAX
    return x + (_PHI * abs(x) + TINY)


@njit(cache=True, inline="always", error_model="numpy")
def next_down(x: float) -> float:
    """Largest double smaller than ``x`` (``-inf`` stays ``-inf``); see :func:`next_up`."""
    if abs(x) < _SUCC_SLOW:
        return np.nextafter(x, -INF)
    if x == INF:
        return MAX
    return x - (_PHI * abs(x) + TINY)


@njit(cache=True, inline="always", error_model="numpy")
def _overflow_down(s: float) -> float:
    # s is +-inf although the exact result is finite
    return MAX if s > 0 else -INF


@njit(cache=True, inline="always", error_model="numpy")
def _overflow_up(s: float) -> float:
    return INF if s > 0 else -MAX


@njit(cache=True, inline="always", error_model="numpy")
def _sum_err(a: float, b: float, s: float) -> float:
    """TwoSum: the exact rounding error ``(a + b) - s`` (Knuth)."""
    bb = s - a
    return (a - (s - bb)) + (b - bb)


@njit(cache=True, inline="always", error_model="numpy")
def add_down(a: float, b: float) -> float:
    """Largest double <= a + b (with ``-inf + inf`` undefined: callers avoid it)."""
    s = a + b
    if math.isinf(s):
        if math.isinf(a) or math.isinf(b):
            return s
        return _overflow_down(s)
    return next_down(s) if _sum_err(a, b, s) < 0.0 else s


@njit(cache=True, inline="always", error_model="numpy")
def add_up(a: float, b: float) -> float:
    """Smallest double >= a + b."""
    s = a + b
    if math.isinf(s):
        if math.isinf(a) or math.isinf(b):
            return s
        return _overflow_up(s)
    return next_up(s) if _sum_err(a, b, s) > 0.0 else s


@njit(cache=True, inline="always", error_model="numpy")
def sub_down(a: float, b: float) -> float:
    """Largest double <= a - b."""
    return add_down(a, -b)


@njit(cache=True, inline="always", error_model="numpy")
def sub_up(a: float, b: float) -> float:
    """Smallest double >= a - b."""
    return add_up(a, -b)


@njit(cache=True, error_model="numpy")
def two_prod(a: float, b: float):
    """Error-free product: ``(p, e)`` with ``p = fl(a*b)`` and ``a*b = p + e``
    exactly (valid when ``e`` does not underflow)."""
    p = a * b
    return p, fma(a, b, -p)


@njit(cache=True, error_model="numpy")
def round_scaled(h: float, t_sign: float, e: int, up: bool) -> float:
    """Directed rounding of ``(h + t) * 2**e`` onto the binary64 grid.

    Parameters
    ----------
    h : float
        Finite non-zero double.
    t_sign : float
        Any number with the sign of the unknown correction ``t`` (``0`` when
        ``t = 0``); ``|t| <= ulp(h) / 2``, and ``|t| <= ulp(h) / 4`` when
        ``h`` is a power of two and ``t < 0`` (what round-to-nearest gives).
    e : int
        Exponent, possibly far outside the double range.
    up : bool
        Round toward ``+inf`` (else toward ``-inf``).

    Returns
    -------
    float
        The tightest bound: overflow gives ``+-MAX`` or ``+-inf`` as the
        direction asks, and values in the subnormal range are rounded on the
        ``2**-1074`` grid.
    """
    eh = math.frexp(h)[1]  # |h| in [2**(eh-1), 2**eh)
    if eh - 1 + e > 1023:
        if h > 0.0:
            return INF if up else MAX
        return -MAX if up else -INF
    if eh - 1 + e >= -1022:
        r = math.ldexp(h, e)  # exact: normal range
        if up:
            return next_up(r) if t_sign > 0.0 else r
        return next_down(r) if t_sign < 0.0 else r
    # subnormal range: count in units of 2**-1074
    s = e + 1074
    if eh + s < -900:
        y = 0.5 if h > 0.0 else -0.5  # |value| far below 2**-1074
    else:
        y = math.ldexp(h, s)  # exact, |y| < 2**52
    k = np.floor(y)
    frac = y - k
    if up:
        kk = k + 1.0 if (frac > 0.0 or t_sign > 0.0) else k
    else:
        kk = k if (frac > 0.0 or t_sign >= 0.0) else k - 1.0
    return math.ldexp(kk, -1074) + 0.0


@njit(cache=True, error_model="numpy")
def _mul_tiny(a: float, b: float, up: bool) -> float:
    """Directed product of finite non-zero operands when ``a*b`` is near or
    below the subnormal range (where the FMA residual could underflow)."""
    ma, ea = math.frexp(a)
    mb, eb = math.frexp(b)
    p, err = two_prod(ma, mb)  # exact: |ma*mb| in [1/4, 1)
    return round_scaled(p, err, ea + eb, up)


@njit(cache=True, inline="always", error_model="numpy")
def mul_down(a: float, b: float) -> float:
    """Largest double <= a*b, with the interval convention ``0 * inf = 0``."""
    if a == 0.0 or b == 0.0:
        return 0.0
    p = a * b
    if math.isinf(p):
        if math.isinf(a) or math.isinf(b):
            return p
        return _overflow_down(p)
    if abs(p) < _TINY_PRODUCT:
        return _mul_tiny(a, b, False)
    return next_down(p) if fma(a, b, -p) < 0.0 else p


@njit(cache=True, inline="always", error_model="numpy")
def mul_up(a: float, b: float) -> float:
    """Smallest double >= a*b, with ``0 * inf = 0``."""
    if a == 0.0 or b == 0.0:
        return 0.0
    p = a * b
    if math.isinf(p):
        if math.isinf(a) or math.isinf(b):
            return p
        return _overflow_up(p)
    if abs(p) < _TINY_PRODUCT:
        return _mul_tiny(a, b, True)
    return next_up(p) if fma(a, b, -p) > 0.0 else p


_DIV_SAFE = 2.0**-960


@njit(cache=True, inline="always", error_model="numpy")
def _div_side(a: float, b: float, q: float) -> float:
    """Sign of (a/b exact) - q; 0 when exact. NaN when undecidable (tiny q or a)."""
    if abs(q) < _DIV_SAFE or abs(a) < _DIV_SAFE:
        return math.nan
    r = fma(-q, b, a)  # a - q*b, exact for a correctly rounded quotient
    return r if b > 0 else -r


@njit(cache=True, error_model="numpy")
def _div_tiny(a: float, b: float, up: bool) -> float:
    """Directed quotient of finite non-zero operands of any magnitude.

    Used when ``a`` or ``a/b`` is near the subnormal range, where the FMA
    residual ``a - q*b`` could be inexact (e.g. ``3*2**-1074 / (7*2**-1074)``).
    """
    ma, ea = math.frexp(a)
    mb, eb = math.frexp(b)
    q = ma / mb  # |q| in (1/2, 2), correctly rounded
    r = fma(-q, mb, ma)  # exact residual ma - q*mb
    side = r if mb > 0.0 else -r  # sign of ma/mb - q
    return round_scaled(q, side, ea - eb, up)


@njit(cache=True, inline="always", error_model="numpy")
def div_down(a: float, b: float) -> float:
    """Largest double <= a/b for b != 0 (``x/inf = 0``, ``inf/x = +-inf``)."""
    q = a / b
    if math.isinf(q):
        if math.isinf(a):
            return q
        return _overflow_down(q)
    if math.isinf(b) or a == 0.0:
        return q
    side = _div_side(a, b, q)
    if math.isnan(side):
        return _div_tiny(a, b, False)
    return next_down(q) if side < 0.0 else q


@njit(cache=True, inline="always", error_model="numpy")
def div_up(a: float, b: float) -> float:
    """Smallest double >= a/b for b != 0."""
    q = a / b
    if math.isinf(q):
        if math.isinf(a):
            return q
        return _overflow_up(q)
    if math.isinf(b) or a == 0.0:
        return q
    side = _div_side(a, b, q)
    if math.isnan(side):
        return _div_tiny(a, b, True)
    return next_up(q) if side > 0.0 else q


@njit(cache=True, inline="always", error_model="numpy")
def _sqrt_residual(x: float, r: float) -> float:
    """Sign of x - r*r (r = rounded sqrt(x)), scaled so it cannot underflow."""
    if x < 2.0**-900:
        rs = r * 2.0**100
        return fma(-rs, rs, x * _SCALE_UP)
    return fma(-r, r, x)


@njit(cache=True, inline="always", error_model="numpy")
def sqrt_down(x: float) -> float:
    """Largest double <= sqrt(x), x >= 0."""
    r = math.sqrt(x)
    if x == 0.0 or math.isinf(x):
        return r
    return next_down(r) if _sqrt_residual(x, r) < 0.0 else r


@njit(cache=True, inline="always", error_model="numpy")
def sqrt_up(x: float) -> float:
    """Smallest double >= sqrt(x), x >= 0."""
    r = math.sqrt(x)
    if x == 0.0 or math.isinf(x):
        return r
    return next_up(r) if _sqrt_residual(x, r) > 0.0 else r


@njit(cache=True, inline="always", error_model="numpy")
def libm_down(v: float) -> float:
    """Lower bound of a libm result ``v`` (widened by at least ``LIBM_ULPS`` ulp).

    ``|v| * LIBM_ULPS * 2**-52`` is between ``LIBM_ULPS`` and ``2 * LIBM_ULPS``
    ulp of ``v``; the absolute term keeps ``LIBM_ULPS`` ulp in the subnormal
    range, where the relative one vanishes.
    """
    if math.isinf(v):
        return v
    return v - (abs(v) * _LIBM_REL + _LIBM_ABS)


@njit(cache=True, inline="always", error_model="numpy")
def libm_up(v: float) -> float:
    """Upper bound of a libm result ``v`` (see :func:`libm_down`)."""
    if math.isinf(v):
        return v
    return v + (abs(v) * _LIBM_REL + _LIBM_ABS)


# --- integer powers ------------------------------------------------------------

_DD_EPS = 2.0**-100  # relative error bound of one double-double product/reciprocal


@njit(cache=True, error_model="numpy")
def _dd_mul(ah: float, al: float, bh: float, bl: float):
    """Double-double product ``(ah + al) * (bh + bl)`` for normalized operands.

    Relative error below ``7 * 2**-106`` (the dropped ``al*bl`` and three
    roundings of the cross terms); exact when ``al = bl = 0``.
    """
    p, e = two_prod(ah, bh)
    t = fma(ah, bl, al * bh)
    s = e + t
    rh = p + s
    rl = s - (rh - p)  # fast TwoSum, |p| >= |s|
    return rh, rl


@njit(cache=True, error_model="numpy")
def _pow_dd(x: float, n: int):
    """``|x|**n`` for finite non-zero ``x``, ``n >= 1`` as ``(h + l) * 2**E``.

    Returns ``(h, l, E, err)`` with ``h`` in ``[1/2, 1)``, ``|l| <= ulp(h)/2``
    and ``| |x|**n - (h + l) * 2**E | <= err * h * 2**E``. Binary powering on
    mantissas in double-double; the exponent is kept apart, so nothing
    overflows or underflows.
    """
    m, ex = math.frexp(abs(x))
    bh, bl, be, berr = m, 0.0, ex, 0.0
    rh, rl, re, rerr = 1.0, 0.0, 0, 0.0
    first = True
    while n > 0:
        if n & 1:
            if first:
                rh, rl, re, rerr = bh, bl, be, berr
                first = False
            else:
                exact = rl == 0.0 and bl == 0.0
                rh, rl = _dd_mul(rh, rl, bh, bl)
                rerr = rerr + berr + rerr * berr + (0.0 if exact else _DD_EPS)
                f, k = math.frexp(rh)
                rh = f
                rl = math.ldexp(rl, -k)
                re = re + be + k
        n >>= 1
        if n:
            exact = bl == 0.0
            bh, bl = _dd_mul(bh, bl, bh, bl)
            berr = 2.0 * berr + berr * berr + (0.0 if exact else _DD_EPS)
            f, k = math.frexp(bh)
            bh = f
            bl = math.ldexp(bl, -k)
            be = 2 * be + k
    return rh, rl, re, rerr


@njit(cache=True, error_model="numpy")
def _dd_round(h: float, l: float, e: int, err: float, up: bool) -> float:
    """Directed rounding of a value known as ``(h + l) * 2**e`` within
    ``err * |h| * 2**e``; one ulp outward when the error bound leaves the
    side of ``h`` undecided (never the case for exact results)."""
    a = err * abs(h) * 1.0000001
    if l - a > 0.0 or (l > 0.0 and a == 0.0):
        side = 1.0
    elif l + a < 0.0 or (l < 0.0 and a == 0.0):
        side = -1.0
    elif a == 0.0:
        side = 0.0
    else:
        side = 1.0 if up else -1.0
    return round_scaled(h, side, e, up)


@njit(cache=True, error_model="numpy")
def pow_int_bound(x: float, n: int, up: bool) -> float:
    """Tightest directed bound of ``x**n`` for finite ``x > 0`` and ``n != 0``.

    The power is computed as a double-double with a rigorous relative error
    bound (about ``|n| * 2**-100``) and a separate exponent, then rounded by
    :func:`round_scaled`; so it is the tightest binary64 bound unless
    ``x**n`` lies within that error of a double without being one (then it
    is one ulp looser, still valid).
    """
    if n > 0:
        h, lo, e, err = _pow_dd(x, n)
        return _dd_round(h, lo, e, err, up)
    yh, yl, ye, yerr = _pow_dd(x, -n)
    # reciprocal 1 / (yh + yl), yh in [1/2, 1): q = fl(1/yh), r = 1 - q*yh exact
    q = 1.0 / yh
    r = fma(-q, yh, 1.0)
    c = q * (r - q * yl)
    rh = q + c
    rl = c - (rh - q)
    exact = yerr == 0.0 and yl == 0.0 and r == 0.0
    err = 0.0 if exact else yerr * 1.01 + _DD_EPS
    f, k = math.frexp(rh)
    return _dd_round(f, math.ldexp(rl, -k), k - ye, err, up)


# --- rounding-mode guard (Python entry points) ---------------------------------------

_PROBE_ONE = 1.0
_PROBE_TINY = 1e-300  # module globals: not constant-folded by CPython


def guard_rounding_mode() -> None:
    """Restore round-to-nearest if another library (codac) changed the mode.

    The error-free transformations above are exact only in round-to-nearest.
    A cheap probe (about 50 ns): in round-to-nearest ``1 + 1e-300`` and
    ``1 - 1e-300`` both round to 1; upward, downward and toward-zero modes
    each move one of them. Only then is :func:`ivpose.interval.fpu.
    ensure_round_to_nearest` (a libm call) used. The scalar and batched
    front-ends call this before every operation.
    """
    if _PROBE_ONE + _PROBE_TINY != _PROBE_ONE or _PROBE_ONE - _PROBE_TINY != _PROBE_ONE:
        from ivpose.interval.fpu import ensure_round_to_nearest

        ensure_round_to_nearest()


# --- enclosures of decimal inputs --------------------------------------------------


@njit(cache=True, inline="always", error_model="numpy")
def decimal_down(x: float) -> float:
    """Lower bound of every real that reads as the double ``x``.

    Numbers read from text (Python's ``float``, hence PyYAML and the CSV
    reader) are correctly rounded to nearest: the decimal written in the
    file lies within half a gap of ``x``, so strictly between the
    neighbours of ``x``. Infinities are exact.
    """
    return next_down(x) if math.isfinite(x) else x


@njit(cache=True, inline="always", error_model="numpy")
def decimal_up(x: float) -> float:
    """Upper bound of every real that reads as the double ``x`` (see :func:`decimal_down`)."""
    return next_up(x) if math.isfinite(x) else x


@njit(cache=True, inline="always", error_model="numpy")
def decimal_box(value: float, bound: float):
    """``(lo, hi)`` containing ``D ± B`` for all decimals ``D``, ``B`` read as ``value``, ``bound``.

    The measured-value box of the bounded-error model, outward rounded:
    ``[decimal_down(value) - decimal_up(bound), decimal_up(value) +
    decimal_up(bound)]``, one ulp of each input wider than ``value ±
    bound``.
    """
    b = decimal_up(bound)
    return sub_down(decimal_down(value), b), add_up(decimal_up(value), b)
