"""pytest-benchmark version of the interval micro-benchmark (optional).

Run with ``pytest benchmarks/bench_interval.py --benchmark-only``; the
side-by-side table with codac and NumPy is ``ivpose bench`` (or
``python -m ivpose.bench.interval``).
"""

from __future__ import annotations

import pytest

from ivpose.bench.interval import ARGS, IVPOSE, NUMPY, OPS, make_inputs

N = 10_000


@pytest.fixture(scope="module")
def data():
    d = make_inputs(N)
    for op in OPS:  # compile / load the loops outside the timings
        IVPOSE[op](*[d[k] for k in ARGS[op]])
    return d


@pytest.mark.parametrize("op", OPS)
def test_ivpose_batch(benchmark, data, op):
    args = [data[k] for k in ARGS[op]]
    benchmark(IVPOSE[op], *args)


@pytest.mark.parametrize("op", sorted(NUMPY))
def test_numpy_vectorized(benchmark, data, op):
    args = [data[k] for k in ARGS[op]]
    benchmark(NUMPY[op], *args)
