"""Line numbers for TOML field paths, so errors can say ``file:line``.

tomllib gives values but not positions; this scans the text for table headers
and ``key =`` lines and maps each field path, e.g. ``("tubes", 1, "od_mm")``,
to the line that sets it. Good enough for error messages; not a TOML parser.
"""

from __future__ import annotations

import re

_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\]]+?)\s*\]\]?\s*(#.*)?$")
_KEY = re.compile(r"^\s*([A-Za-z0-9_\-\.\"' ]+?)\s*=")


def _split_dotted(text: str) -> list[str]:
    return [part.strip().strip("\"'") for part in text.split(".")]


def index_lines(text: str) -> dict[tuple, int]:
    """Map each field path found in ``text`` to its 1-based line number."""
    index: dict[tuple, int] = {}
    array_counts: dict[tuple, int] = {}
    table: tuple = ()
    for number, line in enumerate(text.splitlines(), start=1):
        header = _HEADER.match(line)
        if header:
            is_array = header.group(1) == "[["
            resolved: tuple = ()
            names = _split_dotted(header.group(2))
            for position, name in enumerate(names):
                resolved = resolved + (name,)
                last = position == len(names) - 1
                if last and is_array:
                    array_counts[resolved] = array_counts.get(resolved, 0) + 1
                    resolved = resolved + (array_counts[resolved] - 1,)
                elif resolved in array_counts:
                    resolved = resolved + (array_counts[resolved] - 1,)
            table = resolved
            index.setdefault(table, number)
            continue
        key = _KEY.match(line)
        if key and not line.lstrip().startswith("#"):
            index.setdefault(table + tuple(_split_dotted(key.group(1))), number)
    return index


def line_of(index: dict[tuple, int], path: tuple) -> int | None:
    """The line of the longest prefix of ``path`` that the file sets."""
    for end in range(len(path), -1, -1):
        line = index.get(tuple(path[:end]))
        if line is not None:
            return line
    return None
