"""The ``ivpose`` command: one module per command, each a thin wrapper over the library.

Each command parses its options, calls one library function and prints;
everything it does is also scriptable from Python.
"""

from __future__ import annotations

from ivpose.cli import (  # noqa: F401 (registration)
    bench,
    campaign,
    experiment,
    import_,
    run,
    score,
    simulate,
    track,
)
from ivpose.cli.app import app

__all__ = ["app"]
