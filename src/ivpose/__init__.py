"""ivpose: guaranteed image-based UAV localization with interval methods."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable
from pathlib import Path

__version__ = "0.1.0"


def _numba_cache_dir() -> str:
    """A Numba cache folder keyed by the hash of ivpose's own sources.

    Numba's on-disk cache is invalidated per file only: a function compiled
    against an older version of a helper in another module would be loaded
    stale. Keying the cache folder by the hash of every module of the
    package makes any source change start a clean cache.
    """
    here = Path(__file__).resolve().parent
    digest = hashlib.sha1()
    for path in sorted(here.rglob("*.py")):
        digest.update(path.relative_to(here).as_posix().encode())
        digest.update(path.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return str(base / "ivpose-numba" / digest.hexdigest()[:16])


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
