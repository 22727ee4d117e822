"""Fixtures of the io tests: a simulated flight with its rendered frames."""

from __future__ import annotations

from pathlib import Path

import pytest

from ivpose.io.dataset import write_dataset
from ivpose.model.flight import Dataset
from ivpose.sim.render import write_flight_images
from ivpose.sim.simulate import simulate


@pytest.fixture(scope="session")
def rendered_flight(tmp_path_factory) -> tuple[Dataset, Path]:
    """3 s of the clean paper flight with its rendered frames (21 images)."""
    root = tmp_path_factory.mktemp("rendered")
    ds = simulate("paper-clean", seed=5, duration=3.0)
    write_dataset(ds, root / "sim")
    write_flight_images(ds, root / "sim" / "images", seed=5)
    return ds, root / "sim"
