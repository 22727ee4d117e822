"""Guard of the floating-point rounding mode.

The directed rounding of :mod:`ivpose.interval.rounding` computes exact
rounding errors with error-free transformations, which are exact only in
round-to-nearest, the IEEE 754 default. Some libraries change the mode of
the whole process: importing ``codac`` (IBEX) switches it to upward
rounding and leaves it there.

The rule: every public entry point of ivpose that builds or contracts a box
(frame data, contractors, pavers, solvers, the predictor, the association)
is decorated with :func:`round_to_nearest`: it runs in round-to-nearest
whatever the caller's mode and restores the caller's mode on return, so
results are the same bits in any mode and a caller that relies on its own
mode (codac's upward rounding) keeps it. The compiled kernels behind them
assume round-to-nearest: call them under :func:`nearest_rounding`. The
scalar and batched interval types switch to round-to-nearest before every
operation (:func:`ivpose.interval.rounding.guard_rounding_mode`) and leave
it set: a restore per operation would cost a quarter of an addition.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import platform
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import ParamSpec, TypeVar

_libm = ctypes.CDLL(ctypes.util.find_library("m") or "libm.so.6")
_libm.fegetround.restype = ctypes.c_int
_libm.fesetround.argtypes = [ctypes.c_int]
_libm.fesetround.restype = ctypes.c_int

#: ``FE_TONEAREST`` is 0 on every platform glibc and musl support.
FE_TONEAREST = 0

#: The four C99 rounding modes (``fesetround`` arguments) of this platform
#: (``<fenv.h>`` of glibc and musl), e.g. to test code in every mode.
ROUNDING_MODES: dict[str, int] = (
    {"nearest": 0, "upward": 0x400000, "downward": 0x800000, "toward_zero": 0xC00000}
    if platform.machine().lower() in ("aarch64", "arm64")
    else {"nearest": 0, "downward": 0x400, "upward": 0x800, "toward_zero": 0xC00}
)

_P = ParamSpec("_P")
_R = TypeVar("_R")
_ONE = 1.0
_TINY = 1e-300  # module globals: not constant-folded by CPython


def rounding_mode() -> int:
    """The current C99 rounding mode (``fegetround()``)."""
    return int(_libm.fegetround())


def ensure_round_to_nearest() -> bool:
    """Restore round-to-nearest if another library changed it; True if it had to."""
    if _libm.fegetround() != FE_TONEAREST:
        _libm.fesetround(FE_TONEAREST)
        return True
    return False


def _to_nearest() -> int | None:
    """Switch to round-to-nearest; the caller's mode if it had to, else None.

    A 50 ns probe first: in round-to-nearest ``1 + 1e-300`` and ``1 - 1e-300``
    both round to 1, the three directed modes each move one of them (the
    probe sees the SSE mode, the one Python, NumPy and Numba code uses).
    """
    if _ONE + _TINY == _ONE and _ONE - _TINY == _ONE:
        return None
    saved = int(_libm.fegetround())
    _libm.fesetround(FE_TONEAREST)
    return saved


def round_to_nearest(func: Callable[_P, _R]) -> Callable[_P, _R]:
    """Decorator: run ``func`` in round-to-nearest, then restore the caller's mode.

    Not for generator functions (only the creation of the generator would
    be guarded).
    """

    @functools.wraps(func)
    def guarded(*args: _P.args, **kwargs: _P.kwargs) -> _R:
        saved = _to_nearest()
        if saved is None:
            return func(*args, **kwargs)
        try:
            return func(*args, **kwargs)
        finally:
            _libm.fesetround(saved)

    return guarded


@contextmanager
def nearest_rounding() -> Iterator[None]:
    """Context of :func:`round_to_nearest` (for direct calls of compiled kernels)."""
    saved = _to_nearest()
    try:
        yield
    finally:
        if saved is not None:
            _libm.fesetround(saved)


@contextmanager
def foreign_rounding() -> Iterator[None]:
    """Run code that may change the rounding mode (codac), then restore it."""
    try:
        yield
    finally:
        ensure_round_to_nearest()
