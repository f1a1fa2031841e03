"""Reading user CSV files: one place that opens them and checks their header."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from .errors import Problem, SpecError


def read_csv_rows(path: str | Path, required: list[str], optional: list[str]) -> tuple[list[tuple[int, dict]], list[str]]:
    """(rows as (line number, {column: text}), header); SpecError on an unreadable file or a wrong header."""
    path = Path(path)
    try:
        handle = path.open(newline="", encoding="utf-8")
    except OSError as exc:
        raise SpecError(str(path), [Problem("", f"cannot read the file: {exc.strerror or exc}")]) from None
    with handle:
        reader = csv.DictReader(handle)
        header = reader.fieldnames or []
        missing = [c for c in required if c not in header]
        extra = [c for c in header if c not in required and c not in optional]
        if missing or extra:
            what = ([f"missing columns {missing}"] if missing else []) + ([f"unknown columns {extra}"] if extra else [])
            raise SpecError(str(path), [Problem("header", "; ".join(what) + f"; expected {required} and optionally {optional}", 1)])
        return [(line, row) for line, row in enumerate(reader, start=2)], header


def finite_or_none(text: str) -> float | None:
    """A CSV cell as a finite float, or None if it is not one (empty, text, NaN, inf)."""
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def finite_number(text: str, column: str, path, line: int) -> float:
    """A CSV cell as a finite float; SpecError naming the file, line and column otherwise."""
    value = finite_or_none(text)
    if value is None:
        raise SpecError(str(path), [Problem(column, f"{text!r} is not a finite number", line)])
    return value
