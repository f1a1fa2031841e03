"""Where numba caches the compiled kernels, and whether this version's are compiled yet (no numba import here).

Numba notices a change in a kernel's own source file, but not in the kernels
it calls from other files: an upgrade or an edit of one file could leave a
caller's cached machine code stale. So the cache lives in a folder named by a
digest of every source file of ``core``: any change starts a fresh folder.
It sits beside the source where that is writable, else in the system's
temporary folder, or in a ``NUMBA_CACHE_DIR`` the user set; where none is
writable, the kernels compile without a cache (a few seconds at each start).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

CORE = Path(__file__).resolve().parent

# told (once per process, before the first kernel loads) when this version's kernels are not compiled yet; the
# command line sets it to print a note
on_first_compile = None


def source_digest() -> str:
    """A digest of every source file of ``core`` (the kernels and what they call)."""
    digest = hashlib.sha1()
    for path in sorted(CORE.rglob("*.py")):
        digest.update(path.relative_to(CORE).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=folder, prefix=".probe-", delete=True)
        probe.close()
        return True
    except OSError:
        return False


def choose_folder() -> Path | None:
    """The cache folder, set as NUMBA_CACHE_DIR (numba reads it once, at import); None when none is writable."""
    name = f"numba-{source_digest()}"
    user = os.getuid() if hasattr(os, "getuid") else "user"
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given and Path(given).name == name:  # chosen already, by the process that started this one
        return Path(given) if _writable(Path(given)) else None
    places = [Path(given)] if given else [CORE / "__pycache__", Path(tempfile.gettempdir()) / f"cannula-numba-cache-{user}"]
    for folder in (place / name for place in places):
        if _writable(folder):
            os.environ["NUMBA_CACHE_DIR"] = str(folder)
            return folder
    return None


def is_warm(folder: Path | None) -> bool:
    """Whether kernels were compiled into ``folder`` before (numba's index files are there)."""
    return folder is not None and any(folder.rglob("*.nbi"))


def announce_if_cold(folder: Path | None) -> None:
    if on_first_compile is not None and not is_warm(folder):
        on_first_compile()
