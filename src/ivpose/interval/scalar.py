"""Readable, immutable interval and box types on top of :mod:`ivpose.interval.core`.

Every method calls the compiled core functions, so the scalar types, the
batched form (:mod:`ivpose.interval.batch`) and the contractors share one
semantics (IEEE 1788 set-based, tightest outward rounding; see
``docs/interval.md``).

Examples
--------
>>> from ivpose.interval import Interval, sin
>>> x = Interval(1, 2)
>>> x + 1
[2, 3]
>>> (x * x - x) in Interval(-1, 3)
True
>>> Interval(-1, 1) & Interval(0, 5)
[0, 1]
>>> 1 / Interval(-1, 1)
[-inf, inf]
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Sequence

import numpy as np

from ivpose.interval import core
from ivpose.interval.rounding import guard_rounding_mode, sub_up

Number = int | float

_INF = math.inf


def _fmt(x: float) -> str:
    """Shortest repr of a bound, without a useless ``.0``."""
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if x == int(x) and abs(x) < 1e16:
        return str(int(x))
    return repr(x)


class Interval:
    """A closed real interval ``[lo, hi]`` (bounds may be infinite), or empty.

    Parameters
    ----------
    lo : float
        Lower bound (``-inf`` allowed).
    hi : float, optional
        Upper bound (``+inf`` allowed); ``Interval(a)`` is the point ``[a, a]``.

    Raises
    ------
    ValueError
        If a bound is NaN, ``lo > hi``, or the interval would be ``[inf, inf]``
        or ``[-inf, -inf]`` (not sets of reals). Use :meth:`empty` for the
        empty set.

    Notes
    -----
    Every operation first checks that the process is in round-to-nearest
    (which the error-free rounding needs; importing codac switches it to
    upward) and restores it if not.

    Bounds are taken as the given binary64 numbers, exactly: ``Interval(0.1)``
    is the double nearest to 0.1, not an enclosure of the real 0.1. Floats
    combined with intervals in arithmetic are treated the same way (as
    point intervals). Results are outward rounded (tightest for ``+ - * /``,
    ``**``, sqr, sqrt; within the libm margin for trigonometric functions).
    """

    __slots__ = ("_lo", "_hi")

    def __init__(self, lo: Number, hi: Number | None = None) -> None:
        lo = float(lo)
        hi = lo if hi is None else float(hi)
        if math.isnan(lo) or math.isnan(hi):
            raise ValueError("interval bounds must not be NaN")
        if lo > hi:
            raise ValueError(f"lower bound {lo!r} > upper bound {hi!r}; use Interval.empty()")
        if lo == _INF or hi == -_INF:
            raise ValueError("[inf, inf] and [-inf, -inf] are not intervals of reals")
        self._lo = lo + 0.0  # normalize -0.0
        self._hi = hi + 0.0

    @classmethod
    def _raw(cls, lo: float, hi: float) -> Interval:
        """Wrap a core result ``(lo, hi)`` without validation."""
        obj = object.__new__(cls)
        if not (lo <= hi):
            lo, hi = _INF, -_INF
        obj._lo = float(lo)
        obj._hi = float(hi)
        return obj

    @classmethod
    def empty(cls) -> Interval:
        """The empty interval (represented as ``(inf, -inf)``)."""
        return cls._raw(_INF, -_INF)

    @classmethod
    def entire(cls) -> Interval:
        """The whole real line ``[-inf, inf]``."""
        return cls._raw(-_INF, _INF)

    # --- properties --------------------------------------------------------

    @property
    def lo(self) -> float:
        """Lower bound (``inf`` for the empty interval)."""
        return self._lo

    @property
    def hi(self) -> float:
        """Upper bound (``-inf`` for the empty interval)."""
        return self._hi

    @property
    def bounds(self) -> tuple[float, float]:
        """``(lo, hi)``, the core representation."""
        return self._lo, self._hi

    @property
    def is_empty(self) -> bool:
        """Whether the interval is the empty set."""
        return bool(core.is_empty(self._lo, self._hi))

    @property
    def width(self) -> float:
        """``hi - lo`` rounded up (NaN for the empty interval)."""
        guard_rounding_mode()
        return float(core.width(self._lo, self._hi))

    @property
    def mid(self) -> float:
        """IEEE 1788 midpoint: 0 for entire, ``+-MAX`` for half-lines, NaN if empty."""
        return float(core.midpoint(self._lo, self._hi))

    @property
    def rad(self) -> float:
        """Radius: the smallest ``r`` (rounded up) with ``self ⊆ [mid - r, mid + r]``."""
        if self.is_empty:
            return math.nan
        m = self.mid
        guard_rounding_mode()
        return max(sub_up(m, self._lo), sub_up(self._hi, m))

    # --- arithmetic --------------------------------------------------------

    def __add__(self, other: IntervalLike) -> Interval:
        o = _coerce(other)
        if o is None:
            return NotImplemented
        return Interval._raw(*core.add(self._lo, self._hi, o._lo, o._hi))

    def __radd__(self, other: IntervalLike) -> Interval:
        return self.__add__(other)

    def __sub__(self, other: IntervalLike) -> Interval:
        o = _coerce(other)
        if o is None:
            return NotImplemented
        return Interval._raw(*core.sub(self._lo, self._hi, o._lo, o._hi))

    def __rsub__(self, other: IntervalLike) -> Interval:
        o = _coerce(other)
        if o is None:
            return NotImplemented
        return o.__sub__(self)

    def __mul__(self, other: IntervalLike) -> Interval:
        o = _coerce(other)
        if o is None:
            return NotImplemented
        return Interval._raw(*core.mul(self._lo, self._hi, o._lo, o._hi))

    def __rmul__(self, other: IntervalLike) -> Interval:
        return self.__mul__(other)

    def __truediv__(self, other: IntervalLike) -> Interval:
        o = _coerce(other)
        if o is None:
            return NotImplemented
        return Interval._raw(*core.div(self._lo, self._hi, o._lo, o._hi))

    def __rtruediv__(self, other: IntervalLike) -> Interval:
        o = _coerce(other)
        if o is None:
            return NotImplemented
        return o.__truediv__(self)

    def __neg__(self) -> Interval:
        guard_rounding_mode()
        return Interval._raw(*core.neg(self._lo, self._hi))

    def __pos__(self) -> Interval:
        return self

    def __abs__(self) -> Interval:
        guard_rounding_mode()
        return Interval._raw(*core.iabs(self._lo, self._hi))

    def __pow__(self, n: int) -> Interval:
        """Integer power (``pown``); ``x**2`` is :func:`sqr`, exponents < 0 allowed."""
        if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)):
            return NotImplemented
        guard_rounding_mode()
        return Interval._raw(*core.pown(self._lo, self._hi, int(n)))

    # --- set operations ----------------------------------------------------

    def __and__(self, other: IntervalLike) -> Interval:
        """Intersection."""
        o = _coerce(other)
        if o is None:
            return NotImplemented
        return Interval._raw(*core.intersect(self._lo, self._hi, o._lo, o._hi))

    __rand__ = __and__

    def __or__(self, other: IntervalLike) -> Interval:
        """Interval hull of the union."""
        o = _coerce(other)
        if o is None:
            return NotImplemented
        return Interval._raw(*core.hull(self._lo, self._hi, o._lo, o._hi))

    __ror__ = __or__

    def __contains__(self, item: IntervalLike) -> bool:
        """``x in X`` for a number (membership) or an interval (subset)."""
        if isinstance(item, Interval):
            if item.is_empty:
                return True
            return self._lo <= item._lo and item._hi <= self._hi
        x = float(item)
        return self._lo <= x <= self._hi

    def subset(self, other: Interval) -> bool:
        """Whether ``self ⊆ other``."""
        return self in other

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Interval):
            return NotImplemented
        if self.is_empty or other.is_empty:
            return self.is_empty and other.is_empty
        return self._lo == other._lo and self._hi == other._hi

    def __hash__(self) -> int:
        return hash((self._lo, self._hi))

    def __iter__(self) -> Iterator[float]:
        """``lo, hi = x`` unpacking."""
        yield self._lo
        yield self._hi

    def bisect(self, ratio: float = 0.5) -> tuple[Interval, Interval]:
        """Split at ``lo + ratio * (hi - lo)``.

        Parameters
        ----------
        ratio : float
            Position of the cut in ``(0, 1)``; 0.5 cuts at :attr:`mid`, which
            is also used for unbounded intervals whatever the ratio.

        Returns
        -------
        (Interval, Interval)
            ``[lo, m]`` and ``[m, hi]``; a point interval returns itself twice.
        """
        if self.is_empty:
            raise ValueError("cannot bisect the empty interval")
        if not 0.0 < ratio < 1.0:
            raise ValueError("ratio must be in (0, 1)")
        lo, hi = self._lo, self._hi
        if ratio == 0.5 or math.isinf(lo) or math.isinf(hi):
            m = self.mid
        else:
            m = lo * (1.0 - ratio) + hi * ratio
            m = min(max(m, lo), hi)
        return Interval._raw(lo, m), Interval._raw(m, hi)

    def __repr__(self) -> str:
        if self.is_empty:
            return "[empty]"
        return f"[{_fmt(self._lo)}, {_fmt(self._hi)}]"

    def __reduce__(self):
        return (Interval._raw, (self._lo, self._hi))


IntervalLike = Interval | int | float


def _coerce(x: object) -> Interval | None:
    guard_rounding_mode()  # every operation coerces its operands first
    if isinstance(x, Interval):
        return x
    if isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool):
        return Interval(float(x))
    return None


def _as(x: IntervalLike) -> Interval:
    o = _coerce(x)
    if o is None:
        raise TypeError(f"expected an Interval or a number, got {type(x).__name__}")
    return o


def _entire_or(x: IntervalLike | None) -> Interval:
    return Interval.entire() if x is None else _as(x)


# --- functions ----------------------------------------------------------------


def sqr(x: IntervalLike) -> Interval:
    """Square ``{x**2 : x in X}`` (tight; tighter than ``x * x``)."""
    x = _as(x)
    return Interval._raw(*core.sqr(x.lo, x.hi))


def sqrt(x: IntervalLike) -> Interval:
    """Square root over ``X ∩ [0, inf]`` (tight)."""
    x = _as(x)
    return Interval._raw(*core.sqrt(x.lo, x.hi))


def pown(x: IntervalLike, n: int) -> Interval:
    """Integer power ``x**n`` (tight)."""
    return _as(x) ** n


def sin(x: IntervalLike) -> Interval:
    """Sine (within the libm margin, for any argument)."""
    x = _as(x)
    return Interval._raw(*core.sin(x.lo, x.hi))


def cos(x: IntervalLike) -> Interval:
    """Cosine (within the libm margin, for any argument)."""
    x = _as(x)
    return Interval._raw(*core.cos(x.lo, x.hi))


def tan(x: IntervalLike) -> Interval:
    """Tangent; entire when ``X`` contains a pole."""
    x = _as(x)
    return Interval._raw(*core.tan(x.lo, x.hi))


def asin(x: IntervalLike) -> Interval:
    """Inverse sine over ``X ∩ [-1, 1]``."""
    x = _as(x)
    return Interval._raw(*core.asin(x.lo, x.hi))


def acos(x: IntervalLike) -> Interval:
    """Inverse cosine over ``X ∩ [-1, 1]``."""
    x = _as(x)
    return Interval._raw(*core.acos(x.lo, x.hi))


def atan(x: IntervalLike) -> Interval:
    """Inverse tangent."""
    x = _as(x)
    return Interval._raw(*core.atan(x.lo, x.hi))


def atan2(y: IntervalLike, x: IntervalLike) -> Interval:
    """Two-argument arctangent ``atan2(y, x)`` in ``[-pi, pi]`` (IEEE 1788)."""
    y = _as(y)
    x = _as(x)
    return Interval._raw(*core.atan2(y.lo, y.hi, x.lo, x.hi))


def add_rev(c: IntervalLike, b: IntervalLike, x: IntervalLike | None = None) -> Interval:
    """``{x in X : exists b in B, x + b in C}`` (X defaults to entire)."""
    c, b, x = _as(c), _as(b), _entire_or(x)
    return Interval._raw(*core.add_rev(c.lo, c.hi, b.lo, b.hi, x.lo, x.hi))


def sub_rev(c: IntervalLike, b: IntervalLike, x: IntervalLike | None = None) -> Interval:
    """``{x in X : exists b in B, x - b in C}`` (first-operand reverse of ``-``)."""
    c, b, x = _as(c), _as(b), _entire_or(x)
    return Interval._raw(*core.sub_rev1(c.lo, c.hi, b.lo, b.hi, x.lo, x.hi))


def sub_rev2(c: IntervalLike, a: IntervalLike, x: IntervalLike | None = None) -> Interval:
    """``{x in X : exists a in A, a - x in C}`` (second-operand reverse of ``-``)."""
    c, a, x = _as(c), _as(a), _entire_or(x)
    return Interval._raw(*core.sub_rev2(c.lo, c.hi, a.lo, a.hi, x.lo, x.hi))


def mul_rev(b: IntervalLike, c: IntervalLike, x: IntervalLike | None = None) -> Interval:
    """``{x in X : exists b in B, b * x in C}`` (ITF1788 ``mulRevTen b c x``)."""
    b, c, x = _as(b), _as(c), _entire_or(x)
    return Interval._raw(*core.mul_rev(b.lo, b.hi, c.lo, c.hi, x.lo, x.hi))


def div_rev(b: IntervalLike, c: IntervalLike, x: IntervalLike | None = None) -> Interval:
    """``{x in X : exists b in B, x / b in C}`` (first-operand reverse of ``/``)."""
    b, c, x = _as(b), _as(c), _entire_or(x)
    return Interval._raw(*core.div_rev1(b.lo, b.hi, c.lo, c.hi, x.lo, x.hi))


def div_rev2(a: IntervalLike, c: IntervalLike, x: IntervalLike | None = None) -> Interval:
    """``{x in X : exists a in A, a / x in C}`` (second-operand reverse of ``/``)."""
    a, c, x = _as(a), _as(c), _entire_or(x)
    return Interval._raw(*core.div_rev2(a.lo, a.hi, c.lo, c.hi, x.lo, x.hi))


def sqr_rev(c: IntervalLike, x: IntervalLike | None = None) -> Interval:
    """``{x in X : x**2 in C}`` (ITF1788 ``sqrRevBin``)."""
    c, x = _as(c), _entire_or(x)
    return Interval._raw(*core.sqr_rev(c.lo, c.hi, x.lo, x.hi))


def abs_rev(c: IntervalLike, x: IntervalLike | None = None) -> Interval:
    """``{x in X : |x| in C}``."""
    c, x = _as(c), _entire_or(x)
    return Interval._raw(*core.abs_rev(c.lo, c.hi, x.lo, x.hi))


def sin_rev(c: IntervalLike, x: IntervalLike | None = None) -> Interval:
    """``{x in X : sin(x) in C}``, outer enclosure of its hull (``sinRevBin``)."""
    c, x = _as(c), _entire_or(x)
    return Interval._raw(*core.sin_rev(c.lo, c.hi, x.lo, x.hi))


def cos_rev(c: IntervalLike, x: IntervalLike | None = None) -> Interval:
    """``{x in X : cos(x) in C}``, outer enclosure of its hull (``cosRevBin``)."""
    c, x = _as(c), _entire_or(x)
    return Interval._raw(*core.cos_rev(c.lo, c.hi, x.lo, x.hi))


def tan_rev(c: IntervalLike, x: IntervalLike | None = None) -> Interval:
    """``{x in X : tan(x) in C}``, outer enclosure of its hull (``tanRevBin``)."""
    c, x = _as(c), _entire_or(x)
    return Interval._raw(*core.tan_rev(c.lo, c.hi, x.lo, x.hi))


# --- boxes ----------------------------------------------------------------------


class IntervalVector:
    """An immutable box: a vector of intervals.

    Parameters
    ----------
    items : sequence of Interval, or array_like
        The components; or, with ``hi`` given, the lower bounds.
    hi : array_like, optional
        Upper bounds (``IntervalVector(lo, hi)``).

    Notes
    -----
    A box is empty as soon as one component is empty; :attr:`is_empty`
    tells. Components are stored as two read-only float arrays
    :attr:`lo` and :attr:`hi`, the layout of the batched form.

    Examples
    --------
    >>> b = IntervalVector([Interval(0, 1), Interval(2, 4)])
    >>> b.width
    2.0
    >>> left, right = b.bisect(1)
    >>> right
    IntervalVector([[0, 1], [3, 4]])
    """

    __slots__ = ("_lo", "_hi")

    def __init__(
        self, items: Sequence[Interval] | np.ndarray | Iterable, hi: np.ndarray | None = None
    ) -> None:
        if hi is not None:
            lo_a = np.array(items, dtype=np.float64).ravel()
            hi_a = np.array(hi, dtype=np.float64).ravel()
            if lo_a.shape != hi_a.shape:
                raise ValueError("lo and hi must have the same length")
            if np.isnan(lo_a).any() or np.isnan(hi_a).any():
                raise ValueError("bounds must not be NaN")
        else:
            ivs = [_as(it) for it in items]
            lo_a = np.array([iv.lo for iv in ivs], dtype=np.float64)
            hi_a = np.array([iv.hi for iv in ivs], dtype=np.float64)
        # normalize: any lo > hi becomes the canonical empty (inf, -inf)
        bad = ~(lo_a <= hi_a)
        lo_a[bad] = _INF
        hi_a[bad] = -_INF
        lo_a += 0.0
        hi_a += 0.0
        lo_a.flags.writeable = False
        hi_a.flags.writeable = False
        self._lo = lo_a
        self._hi = hi_a

    @classmethod
    def from_bounds(cls, lo: np.ndarray, hi: np.ndarray) -> IntervalVector:
        """Box from lower and upper bound arrays."""
        return cls(lo, hi)

    @property
    def lo(self) -> np.ndarray:
        """Lower bounds (read-only)."""
        return self._lo

    @property
    def hi(self) -> np.ndarray:
        """Upper bounds (read-only)."""
        return self._hi

    def __len__(self) -> int:
        return int(self._lo.shape[0])

    def __getitem__(self, i: int | slice) -> Interval | IntervalVector:
        if isinstance(i, slice):
            return IntervalVector(self._lo[i], self._hi[i])
        return Interval._raw(float(self._lo[i]), float(self._hi[i]))

    def __iter__(self) -> Iterator[Interval]:
        for i in range(len(self)):
            yield self[i]

    @property
    def is_empty(self) -> bool:
        """Whether some component is empty (then the box is the empty set)."""
        return any(
            core.is_empty(float(a), float(b)) for a, b in zip(self._lo, self._hi, strict=True)
        )

    @property
    def widths(self) -> np.ndarray:
        """Width of each component (NaN for empty components)."""
        guard_rounding_mode()
        return np.array(
            [core.width(float(a), float(b)) for a, b in zip(self._lo, self._hi, strict=True)]
        )

    @property
    def width(self) -> float:
        """Largest component width (NaN if the box is empty)."""
        if self.is_empty or len(self) == 0:
            return math.nan
        return float(np.max(self.widths))

    @property
    def mid(self) -> np.ndarray:
        """Midpoint of each component (IEEE 1788 ``mid``)."""
        return np.array(
            [core.midpoint(float(a), float(b)) for a, b in zip(self._lo, self._hi, strict=True)]
        )

    def widest(self) -> int:
        """Index of the widest component (first one on ties)."""
        return int(np.argmax(self.widths))

    def _zip(self, other: IntervalVector, op) -> IntervalVector:
        guard_rounding_mode()
        if len(other) != len(self):
            raise ValueError("boxes must have the same dimension")
        lo = np.empty(len(self))
        hi = np.empty(len(self))
        for i in range(len(self)):
            lo[i], hi[i] = op(
                float(self._lo[i]), float(self._hi[i]), float(other._lo[i]), float(other._hi[i])
            )
        return IntervalVector(lo, hi)

    def hull(self, other: IntervalVector) -> IntervalVector:
        """Componentwise interval hull (the smallest box containing both)."""
        if self.is_empty:
            return other
        if other.is_empty:
            return self
        return self._zip(other, core.hull)

    def intersection(self, other: IntervalVector) -> IntervalVector:
        """Componentwise intersection."""
        return self._zip(other, core.intersect)

    __and__ = intersection
    __or__ = hull

    def bisect(self, i: int | None = None, ratio: float = 0.5) -> tuple[IntervalVector, ...]:
        """Split component ``i`` (default: the widest) with :meth:`Interval.bisect`."""
        if i is None:
            i = self.widest()
        left, right = self[i].bisect(ratio)
        lo1, hi1 = self._lo.copy(), self._hi.copy()
        lo2, hi2 = self._lo.copy(), self._hi.copy()
        hi1[i] = left.hi
        lo2[i] = right.lo
        return IntervalVector(lo1, hi1), IntervalVector(lo2, hi2)

    def contains(self, point: Sequence[float] | np.ndarray | IntervalVector) -> bool:
        """Whether a point (or a box, as a subset) lies in the box."""
        if isinstance(point, IntervalVector):
            return point.is_empty or all(b in a for a, b in zip(self, point, strict=True))
        p = np.asarray(point, dtype=np.float64).ravel()
        if p.shape != self._lo.shape:
            raise ValueError("point dimension differs from the box dimension")
        return bool(np.all((self._lo <= p) & (p <= self._hi)))

    __contains__ = contains

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, IntervalVector):
            return NotImplemented
        if len(self) != len(other):
            return False
        if self.is_empty or other.is_empty:
            return self.is_empty and other.is_empty
        return bool(np.array_equal(self._lo, other._lo) and np.array_equal(self._hi, other._hi))

    def __hash__(self) -> int:
        return hash((self._lo.tobytes(), self._hi.tobytes()))

    def __repr__(self) -> str:
        return "IntervalVector([" + ", ".join(repr(iv) for iv in self) + "])"


__all__ = [
    "Interval",
    "IntervalVector",
    "abs_rev",
    "acos",
    "add_rev",
    "asin",
    "atan",
    "atan2",
    "cos",
    "cos_rev",
    "div_rev",
    "div_rev2",
    "mul_rev",
    "pown",
    "sin",
    "sin_rev",
    "sqr",
    "sqr_rev",
    "sqrt",
    "sub_rev",
    "sub_rev2",
    "tan",
    "tan_rev",
]
