"""Writing a design back: the user's file with a [calibration] table added, comments kept."""

from __future__ import annotations

from pathlib import Path

import tomlkit

from .errors import Problem, SpecError
from .loading import load_design


def write_calibrated_design(design_path: str | Path, out_path: str | Path, calibration: dict,
                            model_updates: dict | None = None) -> Path:
    """Copy ``design_path`` to ``out_path`` with ``[calibration]`` set to ``calibration``.

    ``model_updates`` set keys of ``[model]`` (the effects a diagnosis recommends).

    Everything else in the file (values, comments, layout) is kept as the user
    wrote it; an earlier [calibration] table is replaced. The result is read
    back and validated before this returns.
    """
    design_path, out_path = Path(design_path), Path(out_path)
    document = tomlkit.parse(design_path.read_text(encoding="utf-8"))
    table = tomlkit.table()
    table.comment("written by `cannula calibrate --save`; every command applies these parameters")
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
    document["calibration"] = table
    try:
        out_path.parent.mkdir(parents=True, exist_ok=True)
        out_path.write_text(tomlkit.dumps(document), encoding="utf-8")
    except OSError as exc:
        raise SpecError(str(out_path), [Problem("--save", f"cannot write the file: {exc.strerror or exc}")]) from None
    load_design(out_path)
    return out_path
