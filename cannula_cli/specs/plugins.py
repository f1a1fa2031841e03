"""User effects from outside cannula: a Python file named on the command line, or an installed package.

A file given with ``--effects-from FILE.py`` is imported and every effect
defined at its top level (``core.effects.effect(...)``) is registered; an
installed package registers its effects through the entry-point group
``cannula.effects`` (each entry point names an effect, or a list of them).
Only these two run a user's code: a design file names effects, it never
loads one, so ``cannula check`` on someone else's design runs nothing of
theirs.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path

from ..core.effects import EFFECTS, Effect
from .errors import Problem, SpecError

ENTRY_POINT_GROUP = "cannula.effects"
_loaded: dict[str, list[str]] = {}  # what each source (a file's content, an entry point) registered: loaded once
_files: dict[str, tuple[str, bytes]] = {}  # each loaded file's name and content, by content: what a remote worker loads


def load_effects_file(path: Path, option: str = "--effects-from") -> list[str]:
    """Import ``path`` and register the effects it defines; their names. SpecError (exit 2) naming the file and
    line for a file that is missing, does not import, defines no effect, or clashes with a registered one."""
    path = Path(path)
    if not path.is_file() or path.suffix != ".py":
        raise SpecError(str(path), [Problem(option, "expected a Python file (.py) that defines effects")])
    import hashlib

    key = hashlib.sha256(path.read_bytes()).hexdigest()  # the same file, or a copy of it, loads once
    if key in _loaded:
        return _loaded[key]
    spec = importlib.util.spec_from_file_location(f"cannula_user_effects_{len(_loaded)}_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as exc:  # noqa: BLE001 - the user's file: report where it failed, not a traceback
        raise SpecError(str(path), [Problem(option, _failure(path, exc))]) from None
    effects = [value for value in vars(module).values() if isinstance(value, Effect)]
    if not effects:
        raise SpecError(str(path), [Problem(option, "defines no effect (make one with cannula_cli.api.effect(...) at the "
                                                    "file's top level)")])
    names = _register(effects, str(path), option)
    _loaded[key] = names
    _files[key] = (path.name, path.read_bytes())
    sys.modules[spec.name] = module  # worker processes forked later find the functions the effects call
    return names


def load_installed_effects() -> list[str]:
    """Register the effects installed packages provide (entry-point group ``cannula.effects``); their names."""
    from importlib.metadata import entry_points

    names = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        key = f"entry point {ep.name} = {ep.value}"
        if key in _loaded:
            names += _loaded[key]
            continue
        try:
            provided = ep.load()
        except Exception as exc:  # noqa: BLE001
            raise SpecError(key, [Problem(ENTRY_POINT_GROUP, f"cannot be loaded: {type(exc).__name__}: {exc}")]) from None
        effects = provided if isinstance(provided, (list, tuple)) else [provided]
        if not all(isinstance(e, Effect) for e in effects):
            raise SpecError(key, [Problem(ENTRY_POINT_GROUP, "must name an effect or a list of effects")])
        _loaded[key] = _register(effects, key, ENTRY_POINT_GROUP)
        names += _loaded[key]
    return names


def loaded_effect_files() -> list[tuple[str, bytes]]:
    """The ``--effects-from`` files loaded in this process, (file name, content) each: a worker on another machine
    (``analysis.distribute.DaskExecutor``) loads them from these, the file system there being its own."""
    return list(_files.values())


def load_effect_files(files: list[tuple[str, bytes]]) -> None:
    """Load effect files given as (file name, content), as ``loaded_effect_files`` returns them, and the
    installed effects: what a remote worker does before it runs a task (each file once per process)."""
    import hashlib
    import tempfile

    load_installed_effects()
    for name, content in files:
        if hashlib.sha256(content).hexdigest() in _loaded:
            continue
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / name
            path.write_bytes(content)
            load_effects_file(path)


def load_user_effects(files: list[Path] | None) -> list[str]:
    """What every command that predicts or fits loads first: installed effects, then each ``--effects-from`` file."""
    names = load_installed_effects()
    for path in files or []:
        names += load_effects_file(path)
    return names


def _register(effects: list[Effect], origin: str, option: str) -> list[str]:
    names = []
    for e in effects:
        try:
            EFFECTS.register(dataclasses.replace(e, origin=origin))
        except ValueError as exc:
            raise SpecError(origin, [Problem(option, str(exc))]) from None
        names.append(e.name)
    return names


def _failure(path: Path, exc: BaseException) -> str:
    """The exception and the line of the user's file it came from."""
    import traceback

    frames = [f for f in traceback.extract_tb(exc.__traceback__) if Path(f.filename).resolve() == path.resolve()]
    line = getattr(exc, "lineno", None) if isinstance(exc, SyntaxError) else (frames[-1].lineno if frames else None)
    where = f"line {line}: " if line else ""
    return f"{where}{type(exc).__name__}: {exc} (while loading the file)"


def unload_user_effects() -> None:
    """Forget every user effect loaded in this process (the registry back to the built-ins): what a fresh process
    has, for tests that run commands in one process."""
    for name in [n for n, e in EFFECTS.items() if not e.built_in]:
        EFFECTS.unregister(name)
    _loaded.clear()
    _files.clear()
