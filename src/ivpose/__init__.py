"""ivpose: guaranteed image-based UAV localization with interval methods.

The public API, importable from the package root (loaded on first use, so
``import ivpose`` stays cheap):

- one frame: :func:`solve_frame`, :func:`prior_box`, :class:`Camera`, :class:`Bounds`;
- a flight, live or recorded: :class:`Estimator`, :class:`EstimatorConfig`,
  :func:`run_flight` and the measurement types (:class:`Detections`,
  :class:`AttitudeRow`, :class:`AltitudeRow`, :class:`VelocityRow`,
  :class:`PositionFix`); every output epoch is an :class:`Epoch`;
- data: :func:`load_dataset`, :func:`write_dataset`, :func:`write_results`,
  :func:`read_results`, :func:`simulate`;
- scoring: :func:`score`.

The layers and what each may import: ``docs/architecture.md``.
"""

from __future__ import annotations

import hashlib
import importlib
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

__version__ = "0.2.0"

#: Public name -> module that defines it.
_API = {
    "solve_frame": "ivpose.estimation.frame",
    "prior_box": "ivpose.estimation.frame",
    "Estimator": "ivpose.estimation.estimator",
    "EstimatorConfig": "ivpose.estimation.estimator",
    "run_flight": "ivpose.estimation.estimator",
    "Camera": "ivpose.model.camera",
    "Bounds": "ivpose.model.bounds",
    "Dataset": "ivpose.model.flight",
    "Epoch": "ivpose.model.epoch",
    "Detections": "ivpose.model.measurements",
    "AttitudeRow": "ivpose.model.measurements",
    "AltitudeRow": "ivpose.model.measurements",
    "VelocityRow": "ivpose.model.measurements",
    "PositionFix": "ivpose.model.measurements",
    "load_dataset": "ivpose.io.dataset",
    "write_dataset": "ivpose.io.dataset",
    "write_results": "ivpose.io.results",
    "read_results": "ivpose.io.results",
    "simulate": "ivpose.sim.simulate",
    "score": "ivpose.evaluation.score",
}

__all__ = ["__version__", *sorted(_API)]


def __getattr__(name: str) -> Any:
    """Load a public name from its module on first use (PEP 562)."""
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'ivpose' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))


def _numba_cache_dir() -> str:
    """A Numba cache folder keyed by the hash of the package's sources, computed once.

    Numba invalidates its on-disk cache per file only: a function compiled
    against an older version of a helper in another module would be loaded
    stale, so the folder is keyed by a hash of every module's contents. That
    hash is computed once per state of the source tree and remembered under
    the tree's ``stat`` signature (name, size, modification time of each
    module): an import reads one small file, not the sources.
    """
    here = Path(__file__).resolve().parent
    files = sorted(here.rglob("*.py"))
    signature = hashlib.sha1(__version__.encode())
    for path in files:
        st = path.stat()
        signature.update(
            f"{path.relative_to(here).as_posix()}:{st.st_size}:{st.st_mtime_ns};".encode()
        )
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "ivpose-numba"
    memo = base / "keys" / signature.hexdigest()[:16]
    try:
        return str(base / memo.read_text(encoding="ascii").strip())
    except OSError:
        pass
    digest = hashlib.sha1(__version__.encode())
    for path in files:
        digest.update(path.relative_to(here).as_posix().encode())
        digest.update(path.read_bytes())
    key = digest.hexdigest()[:16]
    try:
        memo.parent.mkdir(parents=True, exist_ok=True)
        tmp = memo.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(key, encoding="ascii")
        tmp.replace(memo)
    except OSError:  # a read-only cache folder: the key is recomputed next time
        pass
    return str(base / key)


# must happen before numba is imported anywhere in the package
os.environ.setdefault("NUMBA_CACHE_DIR", _numba_cache_dir())


def uncached_kernels(dispatchers: Iterable) -> list[str]:
    """Names of the Numba ``cache=True`` functions that have no on-disk cache index yet.

    Those are compiled (about a minute for the estimator) on their first
    call. Numba has no public query for this, so the index path is read from
    the dispatcher's cache object; a dispatcher without one is skipped.
    """
    missing = []
    for d in dispatchers:
        cache_file = getattr(getattr(d, "_cache", None), "_cache_file", None)
        index = getattr(cache_file, "_index_path", None)
        if index is not None and not os.path.exists(index):
            missing.append(getattr(d, "__name__", repr(d)))
    return missing
