"""Compiled kernels: numba, with its on-disk cache wherever this machine lets us write.

Numba caches compiled functions beside the source or in the user's cache
folder. A read-only install with an unwritable HOME (a locked-down CI runner
or container) has neither, and numba would refuse to compile at all; there
the cache moves to the system's temporary folder, and where even that is not
writable the kernels compile without a cache (a few seconds at each start).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=folder, prefix=".probe-", delete=True)
        probe.close()
        return True
    except OSError:
        return False


def _choose_cache() -> bool:
    """Set NUMBA_CACHE_DIR where numba's own choices are not writable; False when no folder is."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return _writable(Path(os.environ["NUMBA_CACHE_DIR"]))
    beside_source = Path(__file__).resolve().parent / "__pycache__"
    if _writable(beside_source):
        return True
    fallback = Path(tempfile.gettempdir()) / f"cannula-numba-cache-{os.getuid() if hasattr(os, 'getuid') else 'user'}"
    if _writable(fallback):
        os.environ["NUMBA_CACHE_DIR"] = str(fallback)
        return True
    return False


CACHE_COMPILED = _choose_cache()

from numba import njit  # noqa: E402  (after NUMBA_CACHE_DIR is settled: numba reads it once)

__all__ = ["njit", "CACHE_COMPILED"]
