"""The shortcuts of the compiled HC4 and hull paver give the same bounds (Hypothesis).

* ``_mul_rev_in`` (the short case of ``mul_rev`` when ``[b]`` excludes zero) is
  ``mul_rev``;
* a reverse product step whose node was not narrowed returns its argument, which is
  why HC4 skips it (``_narrows``);
* the hull paver's pool grows past its first allocation and stays sound.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ivpose.interval import core
from ivpose.sets.contractors import _mul_rev_in, _narrows

SETTINGS = settings(max_examples=300, deadline=None, derandomize=True, database=None)
INF = float("inf")

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
special = st.sampled_from([0.0, -0.0, 1.0, -1.0, 1e-300, -1e-300, 1e300, -1e300, INF, -INF])
bound = st.one_of(finite, finite, special)


@st.composite
def intervals(draw):
    kind = draw(st.integers(0, 15))
    if kind == 0:
        return INF, -INF
    a, b = draw(bound), draw(bound)
    lo, hi = (a, b) if a <= b else (b, a)
    if lo == INF or hi == -INF:
        return -INF, INF
    return lo, hi


@st.composite
def sub_interval(draw, iv):
    """A non-empty sub-interval of the non-empty, finite-ended parts of ``iv``."""
    lo, hi = iv
    lo_ = lo if lo > -INF else -1e6
    hi_ = hi if hi < INF else 1e6
    if not lo_ <= hi_:
        return iv
    a = draw(st.floats(min_value=lo_, max_value=hi_))
    b = draw(st.floats(min_value=lo_, max_value=hi_))
    return (a, b) if a <= b else (b, a)


@SETTINGS
@given(b=intervals(), c=intervals(), x=intervals())
def test_mul_rev_short_case_is_mul_rev(b, c, x):
    r = _mul_rev_in(*b, *c, *x)
    s = core.mul_rev(*b, *c, *x)
    assert (core.is_empty(*r) and core.is_empty(*s)) or r == s


@SETTINGS
@given(data=st.data(), b=intervals(), x=intervals())
def test_reverse_step_of_an_unnarrowed_product_is_the_identity(data, b, x):
    """``m = b·x`` forward; for ``b' ⊆ b``, ``x' ⊆ x``: ``mul_rev(b', m, x') = x'``."""
    if core.is_empty(*b) or core.is_empty(*x):
        return
    m = core.mul(*b, *x)
    b2 = data.draw(sub_interval(b))
    x2 = data.draw(sub_interval(x))
    assert not _narrows(*m, *m)
    assert core.mul_rev(*b2, *m, *x2) == x2
    assert core.mul_rev(*x2, *m, *b2) == b2


@SETTINGS
@given(x=intervals(), y=intervals())
def test_narrows_is_whether_the_intersection_differs(x, y):
    if core.is_empty(*x):
        return
    r = core.intersect(*x, *y)
    if not _narrows(*x, *y):
        assert r == x
    else:
        assert core.is_empty(*r) or r != x


def test_hull_paver_pool_grows_and_stays_sound(toy_frame) -> None:
    """A fine ε needs more boxes than the pool's first allocation; truncation still holds."""
    from ivpose.sets.paving import POOL_ROWS, hull_paving

    ctc, lo, hi, truth = toy_frame(3)
    eps = np.array([0.002, 0.002, INF, INF, INF, np.deg2rad(0.05)])
    sp = hull_paving(ctc, lo, hi, eps)
    assert sp.n_boxes > POOL_ROWS and not sp.truncated
    assert sp.contains(truth)
    # a pool capped below the paving's size: sound truncation
    cap = (POOL_ROWS + sp.n_boxes) // 2
    cut = hull_paving(ctc, lo, hi, eps, max_boxes=cap)
    assert cut.truncated and cut.contains(truth)
    assert cut.n_boxes <= cap + 1
