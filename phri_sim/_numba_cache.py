"""Numba's on-disk cache of the package's kernels, invalidated by any change to the sources they are compiled from.

Numba stamps a cached kernel with the source of the file that defines it, not of the files it calls into: the
testbed's kernel compiles in the sensor model (``sensing.py``) and the differential IK (``ik.py``), so after an edit
of those alone (or a ``git pull`` that changes only them) the machine code of the old ones would go on running. So
the package's kernels get a cache locator of their own (numba's in-tree one, or its ``NUMBA_CACHE_DIR`` one, in the
same places) whose stamp also holds a hash of every source in :data:`KERNEL_SOURCES`: any change to one of them makes
every kernel compile afresh. Other libraries' cached functions are left to numba's own locators. This uses numba's
internal locator classes (numba 0.61 to 0.68); where they are missing, or the sources cannot be read, numba's default
caching is left as it is.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

KERNEL_SOURCES = ("human.py", "ik.py", "sensing.py", "testbed.py", "learning/fast_inference.py")
"""The package's modules that define numba kernels or functions those kernels call, relative to the package."""

_PACKAGE = Path(__file__).resolve().parent


def kernel_sources_digest(root: Path = _PACKAGE) -> str:
    """A short SHA-256 of :data:`KERNEL_SOURCES` (names and contents) under ``root``."""
    digest = hashlib.sha256()
    for name in KERNEL_SOURCES:
        digest.update(name.encode())
        digest.update((root / name).read_bytes())
    return digest.hexdigest()[:16]


def _stamped(base: type, digest: str) -> type:
    """``base`` (a numba locator class), for the package's files only, with ``digest`` in its source stamp."""
    package = str(_PACKAGE) + os.sep

    class Locator(base):
        phri_sim_digest = digest

        def get_source_stamp(self):
            return (super().get_source_stamp(), digest)

        @classmethod
        def from_function(cls, py_func, py_file):
            if not os.path.abspath(py_file).startswith(package):
                return None
            return super().from_function(py_func, py_file)

    Locator.__name__ = Locator.__qualname__ = f"PhriSim{base.__name__}"
    return Locator


def configure() -> bool:
    """Put the package's locators first in numba's list (once); False where numba's internals or the sources do not
    allow it (numba's default caching then applies)."""
    try:
        from numba.core import caching

        classes = caching.CacheImpl._locator_classes
        bases = (caching.UserProvidedCacheLocator, caching.InTreeCacheLocator)
        digest = kernel_sources_digest()
    except (ImportError, AttributeError, OSError):
        return False
    if any(getattr(c, "phri_sim_digest", None) is not None for c in classes):
        return True
    # The user's NUMBA_CACHE_DIR first, as numba's own order has it (its locator declines when none is set).
    classes[0:0] = [_stamped(base, digest) for base in bases]
    return True
