"""Writing user files safely: checked before the work starts, never over an input, atomically."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .errors import Problem, SpecError


def check_output_path(path: Path, option: str, inputs: list[Path], suffixes: tuple[str, ...], source: str) -> Path:
    """SpecError (exit 2) unless ``path`` can be written: a file name with one of ``suffixes``, in a writable
    folder (made, as --reports-dir is, where it does not exist yet and can be), not a folder itself and not one
    of the files this run reads."""
    path = Path(path)
    if path.is_dir():
        raise SpecError(source, [Problem(option, f"{str(path)!r} is a folder; expected a file name")])
    if path.suffix.lower() not in suffixes:
        raise SpecError(source, [Problem(option, f"{str(path)!r}: expected a file name ending in {' or '.join(suffixes)}")])
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        existing = folder
        while not existing.exists() and existing != existing.parent:
            existing = existing.parent
        if not existing.is_dir() or not os.access(existing, os.W_OK):
            raise SpecError(source, [Problem(option, f"{str(path)!r}: the folder {str(folder)!r} cannot be made "
                                                     f"({str(existing)!r} is not a writable folder)")])
        folder.mkdir(parents=True, exist_ok=True)
    if not os.access(folder, os.W_OK):
        raise SpecError(source, [Problem(option, f"{str(path)!r}: the folder {str(folder)!r} is not writable")])
    for given in inputs:
        if Path(given).exists() and path.exists() and path.resolve() == Path(given).resolve():
            raise SpecError(source, [Problem(option, f"{str(path)!r} is a file this command reads; choose another output file")])
    return path


def plain_mode(path: Path) -> int:
    """The permissions a plain write of ``path`` gives: an existing file's own, else what the umask leaves of
    rw-rw-rw- (a temporary file is made rw------- whatever the umask)."""
    try:
        return os.stat(path).st_mode & 0o7777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def write_text_atomic(path: Path, text: str) -> Path:
    """Write ``text`` to a temporary file beside ``path``, then rename it over ``path``, with the permissions a plain
    write would give (``plain_mode``)."""
    path = Path(path)
    handle, temporary = tempfile.mkstemp(dir=path.parent if str(path.parent) else ".", prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "w", encoding="utf-8", newline="") as out:
            out.write(text)
        os.chmod(temporary, plain_mode(path))
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return path


def check_reports_dir(path: Path, source: str) -> Path:
    """SpecError unless ``path`` is a folder, or a place where one can be made."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise SpecError(source, [Problem("--reports-dir", f"{str(path)!r} is a file; expected a folder for the reports")])
    parent = path
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise SpecError(source, [Problem("--reports-dir", f"{str(path)!r}: {str(parent)!r} is not a writable folder")])
    return path


def strict_json(value):
    """``value`` with numpy types made plain and NaN or infinite numbers made None."""
    import math

    import numpy as np

    if isinstance(value, dict):
        return {str(k): strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return strict_json(value.tolist())
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    raise TypeError(f"cannot serialise {type(value).__name__}")
