"""Reading design files: TOML -> validated ``Design``, every error as a ``Problem``."""

from __future__ import annotations

import re
import sys
from pathlib import Path

from pydantic import ValidationError

from .design import Design, JointValues
from .errors import FieldError, Problem, SpecError
from .toml_lines import index_lines, line_of

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def format_path(loc: tuple, data: dict | None = None) -> str:
    """``("tubes", 1, "od_mm")`` -> ``tubes[1] (wire).od_mm``, naming tubes where known."""
    out = ""
    for position, part in enumerate(loc):
        if isinstance(part, int):
            out += f"[{part}]"
            if position == 1 and loc[0] == "tubes" and data is not None:
                try:
                    out += f" ({data['tubes'][part]['name']})"
                except (KeyError, IndexError, TypeError):
                    pass
        else:
            out += ("." if out else "") + str(part)
    return out


def _value_at(data, loc):
    for part in loc:
        try:
            data = data[part]
        except (KeyError, IndexError, TypeError):
            return None
    return data


def problems_from_validation(error: ValidationError, data: dict, text: str) -> list[Problem]:
    index = index_lines(text)
    problems = []
    for item in error.errors():
        loc = tuple(item["loc"])
        cause = (item.get("ctx") or {}).get("error")
        if isinstance(cause, FieldError):
            loc = loc + cause.path
            message = cause.message
        else:
            message = item["msg"].removeprefix("Value error, ")
            if item["type"] == "extra_forbidden":
                message = "unknown field (check the spelling; see docs/formats.md for the design-file fields)"
            elif item["type"] == "missing":
                message = "required field is missing"
            elif item["type"] == "too_long":
                message = f"{len(item['input'])} given; {message.removeprefix('List should have ').split(' after')[0]}"
            else:
                message = f"{item['input']!r}: {message}" if not isinstance(item["input"], dict) else message
        if loc and loc[-1] in ("tuple[float, float]", "float", "str", "function-after[check_tolerance(), union[float,tuple[float, float],str]]"):
            loc = loc[:-1]
        loc = tuple(p for p in loc if not (isinstance(p, str) and ("[" in p and "]" in p or p.startswith("function-"))))
        problems.append(Problem(field=format_path(loc, data), message=message, line=line_of(index, loc)))
    # one message per field is enough (unions report each alternative)
    unique, seen = [], set()
    for p in problems:
        if p.field not in seen:
            unique.append(p)
            seen.add(p.field)
    return unique


def read_toml(path: str | Path) -> tuple[dict, str]:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark (Windows editors write one) is not TOML
    except FileNotFoundError:
        raise SpecError(str(path), [Problem("", "file not found")]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(str(path), [Problem("", f"cannot read the file: {exc}")]) from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        # Python < 3.14 puts the position only in the text: "... (at line 2, column 8)"
        found = re.search(r"\(at line (\d+), column (\d+)\)", str(exc))
        line = int(found.group(1)) if found else getattr(exc, "lineno", None)
        message = re.sub(r"\s*\(at line \d+, column \d+\)", "", getattr(exc, "msg", None) or str(exc))
        if found:
            message += f" (column {found.group(2)})"
        raise SpecError(str(path), [Problem("", f"not valid TOML: {message}", line)]) from None


def load_design(path: str | Path) -> Design:
    """Read and validate a design file; raises ``SpecError`` naming file, line and field."""
    data, text = read_toml(path)
    try:
        return Design.model_validate(data)
    except ValidationError as exc:
        raise SpecError(str(path), problems_from_validation(exc, data, text)) from None


def joint_values_from_lists(design: Design, rho_mm, alpha_deg, source: str, what: str) -> JointValues:
    """Validate user-given joint values (``what`` names them in messages)."""
    try:
        values = JointValues(rho_mm=list(rho_mm), alpha_deg=list(alpha_deg))
        design.check_joint_values(values, (what,))
    except ValidationError as exc:
        raise SpecError(source, [Problem(what, e["msg"]) for e in exc.errors()]) from None
    except FieldError as exc:
        raise SpecError(source, [Problem(format_path(exc.path), exc.message)]) from None
    return values


def measurement_files(design: Design, design_path: str | Path) -> list[Path]:
    """The design's [measurements] files, relative to the design file."""
    folder = Path(design_path).resolve().parent
    return [(folder / p) if not Path(p).is_absolute() else Path(p) for p in design.measurements]
