"""Interval arithmetic: a Numba core on bound pairs, a scalar type and a batched form.

* :mod:`ivpose.interval.core` -- compiled IEEE 1788 set-based operations on
  ``(lo, hi)`` float pairs (what contractors call);
* :class:`Interval`, :class:`IntervalVector` -- readable immutable types;
* :class:`IntervalArray` and :mod:`ivpose.interval.batch` -- the same
  operations over arrays of intervals, in compiled loops;

See ``docs/interval.md``.
"""

from ivpose.interval import batch, core, rounding
from ivpose.interval.batch import IntervalArray, bisect_rows, box_is_empty, widths
from ivpose.interval.scalar import (
    Interval,
    IntervalVector,
    abs_rev,
    acos,
    add_rev,
    asin,
    atan,
    atan2,
    cos,
    cos_rev,
    div_rev,
    div_rev2,
    mul_rev,
    pown,
    sin,
    sin_rev,
    sqr,
    sqr_rev,
    sqrt,
    sub_rev,
    sub_rev2,
    tan,
    tan_rev,
)

__all__ = [
    "Interval",
    "IntervalArray",
    "IntervalVector",
    "abs_rev",
    "acos",
    "add_rev",
    "asin",
    "atan",
    "atan2",
    "batch",
    "bisect_rows",
    "box_is_empty",
    "core",
    "cos",
    "cos_rev",
    "div_rev",
    "div_rev2",
    "mul_rev",
    "pown",
    "rounding",
    "sin",
    "sin_rev",
    "sqr",
    "sqr_rev",
    "sqrt",
    "sub_rev",
    "sub_rev2",
    "tan",
    "tan_rev",
    "widths",
]
