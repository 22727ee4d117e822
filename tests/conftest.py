"""Suite-wide fixtures."""

from __future__ import annotations

import pytest

from ivpose.interval.fpu import ensure_round_to_nearest


@pytest.fixture(autouse=True)
def _round_to_nearest():
    """Every test starts in round-to-nearest.

    Importing codac (collected with the oracle tests) switches the whole
    process to upward rounding; tests of code that is not guarded by
    itself (e.g. raw Numba kernels called directly) must not depend on the
    order in which pytest imported the test modules.
    """
    ensure_round_to_nearest()
    yield


def pytest_collectstart(collector):
    """Collect (compile) every test module in round-to-nearest.

    CPython folds constant expressions such as ``1 / 3`` when it compiles a
    module; a module collected after another one imported codac would fold
    them rounded upwards and compare ivpose's results with wrong constants.
    """
    ensure_round_to_nearest()
