"""Writing a design back: the user's file with a [calibration] table added, comments kept."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import tomlkit

from .errors import Problem, SpecError
from .loading import load_design
from .output import plain_mode


def write_calibrated_design(design_path: str | Path, out_path: str | Path, calibration: dict,
                            model_updates: dict | None = None, command: str = "cannula calibrate --save") -> Path:
    """Copy ``design_path`` to ``out_path`` with ``[calibration]`` set to ``calibration``.

    ``model_updates`` set keys of ``[model]`` (the effects a diagnosis recommends).

    Everything else in the file (values, comments, layout) is kept as the user
    wrote it; an earlier [calibration] table is replaced. The result is
    written to a temporary file beside ``out_path``, read back and validated,
    and only then renamed over ``out_path``; writing over the design itself
    first keeps its old text as ``<name>.bak``.
    """
    design_path, out_path = Path(design_path), Path(out_path)
    document = tomlkit.parse(design_path.read_text(encoding="utf-8"))
    table = tomlkit.table()
    table.comment(f"written by `{command}`; every command applies these parameters")
    for key, value in calibration.items():
        if value is None:
            continue
        if isinstance(value, dict):
            inline = tomlkit.inline_table()
            inline.update(value)
            table[key] = inline
        else:
            table[key] = value
    if model_updates:
        if "model" not in document:
            document["model"] = tomlkit.table()
        for key, value in model_updates.items():
            document["model"][key] = value
    if "calibration" in document:
        del document["calibration"]
    if "measurements" in table:  # as given on the command line: from here, relative to the saved file where it can be
        moved = os.path.relpath(Path(str(table["measurements"])).resolve(), out_path.resolve().parent)
        table["measurements"] = moved if not moved.startswith("..") else str(Path(str(table["measurements"])).resolve())
    document["calibration"] = table
    _moved(document, design_path, out_path, command)
    return _write_validated(tomlkit.dumps(document), design_path, out_path, "--save")


def _moved(document, design_path: Path, out_path: Path, command: str) -> None:
    """A design written to another file: a name of its own (its reports then do not overwrite the original's)
    and every file it names relative to the new file's folder, so that it works from wherever it was written."""
    if out_path.resolve() == design_path.resolve():
        return
    old_name = str(document.get("name", ""))
    if old_name and old_name != out_path.stem:
        name = tomlkit.item(out_path.stem)
        name.comment(f"{command}: a design of its own, made from {old_name!r}")
        document["name"] = name
    source, target = design_path.resolve().parent, out_path.resolve().parent
    if source == target:
        return

    def relocated(text: str, field: str) -> str:
        if not text or Path(text).is_absolute():
            return text
        moved = os.path.relpath(source / text, target)
        if moved.startswith(".."):
            raise SpecError(str(out_path), [Problem(field, (
                f"{text!r} lies beside {design_path.name}, outside {target}; a design names files in its own folder "
                f"only: copy {Path(text).name} into {target} and name it there, or write the design beside the "
                f"original"))])
        return moved

    if "optimize" in document and "targets" in document["optimize"]:
        document["optimize"]["targets"] = relocated(str(document["optimize"]["targets"]), "optimize.targets")
    if "measurements" in document:
        document["measurements"] = [relocated(str(m), "measurements") for m in document["measurements"]]


def write_design_with_values(design_path: str | Path, out_path: str | Path, edits: list[tuple[tuple, float]],
                             command: str = "cannula optimize") -> Path:
    """Copy ``design_path`` to ``out_path`` with the values at ``edits`` ((location, value): location
    ("tubes", i, name) or ("tubes", i, "sections", j, name)) replaced, the rest of the file as written.
    A [low, high] tolerance of an edited value moves with it (a range is read about its middle). Each
    edited value gets a comment naming ``command`` and the value it replaced."""
    design_path, out_path = Path(design_path), Path(out_path)
    document = tomlkit.parse(design_path.read_text(encoding="utf-8"))
    for location, value in edits:
        owner = document
        for key in location[:-1]:
            owner = owner[key]
        name = location[-1]
        old = float(owner[name])
        item = tomlkit.item(float(value))
        item.comment(f"{command}: was {old:g}")
        owner[name] = item
        tolerance = owner.get("tolerance")
        if tolerance is not None and name in tolerance and isinstance(tolerance[name], list):
            shift = float(value) - old
            tolerance[name] = [float(tolerance[name][0]) + shift, float(tolerance[name][1]) + shift]
    _moved(document, design_path, out_path, command)
    return _write_validated(tomlkit.dumps(document), design_path, out_path, "--out")


def _write_validated(text: str, design_path: Path, out_path: Path, option: str) -> Path:
    """Write ``text`` beside ``out_path``, read it back as a design, then rename it over ``out_path`` (over the
    design itself, its old text is kept as ``<name>.bak``)."""
    handle, temporary = tempfile.mkstemp(dir=out_path.parent, prefix=f".{out_path.name}.", suffix=".toml")
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as out:
            out.write(text)
        load_design(temporary)
        os.chmod(temporary, plain_mode(out_path))
        if out_path.exists() and out_path.resolve() == design_path.resolve():
            shutil.copy2(design_path, design_path.with_name(design_path.name + ".bak"))
        os.replace(temporary, out_path)
    except OSError as exc:
        raise SpecError(str(out_path), [Problem(option, f"cannot write the file: {exc.strerror or exc}")]) from None
    finally:
        Path(temporary).unlink(missing_ok=True)
    return out_path
