"""The shortcuts of ``sin_rev`` and ``cos_rev`` for X inside [-3, 3] (Hypothesis).

They must give exactly the bounds of the general periodic scan
(:func:`ivpose.interval.core._periodic_rev`) on the same pieces.
"""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from ivpose.interval import core

from .strategies import SETTINGS

NEAR = core._NEAR
# angles near the edges of the shortcut's domain and near the pieces' ends
SPECIAL = [0.0, -0.0, NEAR, -NEAR, math.pi / 2, -math.pi / 2, 1e-300, -1e-300, 1.0, -1.0]
angles = st.one_of(st.floats(min_value=-NEAR, max_value=NEAR), st.sampled_from(SPECIAL))
cosines = st.one_of(
    st.floats(min_value=-1.5, max_value=1.5),
    st.sampled_from([-1.0, 1.0, 0.0, -0.0, math.nextafter(1.0, 0.0), math.nextafter(-1.0, 0.0)]),
)


def _ordered(a: float, b: float) -> tuple[float, float]:
    return (a, b) if a <= b else (b, a)


def _same(r: tuple[float, float], s: tuple[float, float]) -> bool:
    if core.is_empty(*r) or core.is_empty(*s):
        return core.is_empty(*r) and core.is_empty(*s)
    return r == s


@SETTINGS
@given(x=st.tuples(angles, angles), c=st.tuples(cosines, cosines))
def test_cos_rev_near_is_the_periodic_scan(x, c):
    xl, xh = _ordered(*x)
    cl, ch = _ordered(*c)
    cl_, ch_ = max(cl, -1.0), min(ch, 1.0)
    if not cl_ <= ch_ or (cl_ == -1.0 and ch_ == 1.0):
        return  # handled before the pieces are formed
    al, ah = core.acos_bounds(cl_, ch_)
    expected = core._periodic_rev(xl, xh, al, ah, -ah, -al, 0.0)
    assert _same(core.cos_rev(cl, ch, xl, xh), expected)


@SETTINGS
@given(x=st.tuples(angles, angles), c=st.tuples(cosines, cosines))
def test_sin_rev_near_is_the_periodic_scan(x, c):
    xl, xh = _ordered(*x)
    cl, ch = _ordered(*c)
    cl_, ch_ = max(cl, -1.0), min(ch, 1.0)
    if not cl_ <= ch_ or (cl_ == -1.0 and ch_ == 1.0):
        return
    al, ah = core.asin_bounds(cl_, ch_)
    b0 = core.sub_down(core.PI_LO, ah)
    b1 = core.sub_up(core.PI_HI, al)
    expected = core._periodic_rev(xl, xh, al, ah, b0, b1, 0.0)
    assert _same(core.sin_rev(cl, ch, xl, xh), expected)
