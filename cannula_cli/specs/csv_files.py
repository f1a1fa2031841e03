"""Reading user CSV files: one place that opens them, decodes them and checks their header.

Files are read as UTF-8; a byte-order mark (Excel writes one) is accepted.
Undecodable bytes, a column named twice and oversized cells are errors that
name the file and line, never a traceback.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path


from .errors import Problem, SpecError


def read_csv_text(path: str | Path) -> str:
    """A CSV file's text; SpecError on an unreadable or undecodable file."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise SpecError(str(path), [Problem("", f"cannot read the file: {exc.strerror or exc}")]) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise SpecError(str(path), [Problem("", (
            f"byte {exc.start} is not UTF-8 ({raw[exc.start:exc.start + 1]!r}); save the file as UTF-8 "
            f"(plain text or CSV UTF-8)"), line)]) from None
    if "\x00" in text:
        line = text[: text.index("\x00")].count("\n") + 1
        raise SpecError(str(path), [Problem("", "holds a NUL byte: this is not a text CSV file", line)])
    return text


def read_csv_table(path: str | Path, text: str | None = None) -> tuple[list[str], list[tuple[int, list[str]]]]:
    """(header, rows as (line number, cells)); SpecError on an unreadable or undecodable file. ``text``: the
    file's, when already read (``read_csv_text``)."""
    path = Path(path)
    text = read_csv_text(path) if text is None else text
    try:
        table = list(csv.reader(text.splitlines()))
    except csv.Error as exc:
        raise SpecError(str(path), [Problem("", f"is not readable as CSV: {exc}")]) from None
    numbered = [(line, cells) for line, cells in enumerate(table, start=1) if not is_comment(cells)]
    if not numbered:
        raise SpecError(str(path), [Problem("header", "the file is empty; expected a header row", 1)])
    header = _checked_header(path, numbered[0][1])
    rows = [(line, cells) for line, cells in numbered[1:] if any(c.strip() for c in cells)]
    return header, rows


def is_comment(cells: list[str]) -> bool:
    """A line whose first cell begins with # (after spaces): a comment, skipped wherever it stands."""
    return bool(cells) and cells[0].lstrip().startswith("#")


def _checked_header(path: Path, cells: list[str]) -> list[str]:
    header = [c.strip() for c in cells]
    twice = sorted({c for c in header if header.count(c) > 1})
    if twice:
        raise SpecError(str(path), [Problem("header", (
            f"column {twice[0]!r} appears {header.count(twice[0])} times; each column may appear once"), 1)])
    return header


PLAIN_LINE_LIMIT = 4096  # characters: a longer line goes through the csv module, which limits its cells


def plain_csv_columns(path: str | Path, text: str) -> tuple[list[str], dict[str, list[str]]] | None:
    """(header, each column's cells below it (R,), as written) of a plain CSV file: no quote character,
    every row as many cells as the header, no blank row, so that each line splits at its commas exactly as
    the csv module reads it; row r is on line r + 2. None for any other file (read it with
    ``read_csv_table``). For files of many rows: a few calls per column, not a Python loop over the cells."""
    if '"' in text or "#" in text:  # quotes, or a comment line: the csv module's reader
        return None
    lines = text.splitlines()
    if len(lines) < 2 or max(map(len, lines)) > PLAIN_LINE_LIMIT:
        return None
    width = lines[0].count(",") + 1
    if any(line.count(",") != width - 1 or not line.replace(",", "").strip() for line in lines):
        return None  # a row of another width, or a blank row (read_csv_table leaves it out)
    header = _checked_header(Path(path), lines[0].split(","))
    cells = ",".join(lines[1:]).split(",")
    return header, {name: cells[j::width] for j, name in enumerate(header)}


def read_csv_rows(path: str | Path, required: list[str], optional) -> tuple[list[tuple[int, dict]], list[str]]:
    """(rows as (line number, {column: text}), header); SpecError on an unreadable file or a wrong header.

    ``optional`` is a list of columns, or a function of the header giving it (a file's kind may show in
    its header). A row with more cells than the header keeps the surplus under the key None.
    """
    header, table = read_csv_table(path)
    if callable(optional):
        optional = optional(header)
    missing = [c for c in required if c not in header]
    extra = [c for c in header if c not in required and c not in optional]
    if missing or extra:
        what = ([f"missing columns {missing}"] if missing else []) + ([f"unknown columns {extra}"] if extra else [])
        raise SpecError(str(path), [Problem("header", "; ".join(what) + f"; expected {required} and optionally {optional}", 1)])
    rows = []
    for line, cells in table:
        row = dict(zip(header, cells))
        if len(cells) > len(header):
            row[None] = cells[len(header):]
        rows.append((line, row))
    return rows, header


def finite_or_none(text: str) -> float | None:
    """A CSV cell as a finite float, or None if it is not one (empty, text, NaN, inf)."""
    try:
        value = float(text)
    except (ValueError, OverflowError):
        return None
    return value if math.isfinite(value) else None


def finite_number(text: str, column: str, path, line: int) -> float:
    """A CSV cell as a finite float; SpecError naming the file, line and column otherwise."""
    value = finite_or_none(text)
    if value is None:
        raise SpecError(str(path), [Problem(column, f"{text!r} is not a finite number", line)])
    return value
