"""Markdown writers shared by every report."""

from __future__ import annotations

import math
import re
from pathlib import Path


def finite_or_null(x) -> float | None:
    """A number for JSON: the value, or None (null) where it is not finite."""
    return float(x) if math.isfinite(float(x)) else None


def table(header: list[str], rows: list[list]) -> str:
    """A markdown table; a '|' or a line break inside a cell (a name may hold one) stays inside its cell."""
    def cell(x) -> str:
        return str(x).replace("|", "\\|").replace("\n", " ")

    lines = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(cell(x) for x in row) + " |")
    return "\n".join(lines)


def verdict_section(sentence: str, header: list[str], rows: list[list]) -> tuple[str, str]:
    """The section a report opens with: its verdict in words and its headline table (its page opens with the same,
    ``html.verdict_html``, from the same sentence and rows)."""
    return "Verdict", sentence + "\n\n" + table(header, rows)


def report_dir(root: str | Path, design_name: str) -> Path:
    """``root/<design name>``: the name made a safe folder name (``folder_name``), always inside ``root``."""
    path = Path(root) / folder_name(design_name)
    path.mkdir(parents=True, exist_ok=True)
    return path


def run_name(kind: str, *of: str | Path | None) -> str:
    """What a report's files are named by: its kind and what it is of (a data file's stem), so that a run on other
    data or in another mode never replaces one's report or plots ("diagnosis_webster2008_measured").

    >>> run_name("diagnosis", "examples/gear_ratio_measured.csv"), run_name("bifurcation", "sweep")
    ('diagnosis_gear_ratio_measured', 'bifurcation_sweep')
    """
    parts = [kind] + [Path(str(x)).stem for x in of if x is not None and str(x)]
    return folder_name("_".join(parts))


def folder_name(design_name: str) -> str:
    """A design name as one path component: letters, digits, '-', '_' and '.' kept, anything else '_',
    no leading dot, at most 80 characters ("../x" becomes "_.._x"... never a way out of the folder)."""
    import re

    safe = re.sub(r"[^A-Za-z0-9._-]", "_", design_name)[:80]
    if safe.startswith("."):
        safe = "_" + safe[1:]
    return safe or "design"


def inert(markdown: str) -> str:
    """Markdown in which no text becomes HTML: outside code blocks and code spans (which show text as written)
    every < that could open a tag or a comment is an entity, so a name from a user's file ("tube<script>...")
    reads as text in any viewer; "p < 0.001" and "<=" stay as written.

    >>> inert("tube <script>x</script> p < 0.01, `a<b>`")
    'tube &lt;script>x&lt;/script> p < 0.01, `a<b>`'
    """
    out, fenced = [], False
    for line in markdown.split("\n"):
        if line.lstrip().startswith("```"):
            fenced = not fenced
            out.append(line)
            continue
        if fenced:
            out.append(line)
            continue
        parts = line.split("`")
        for k in range(0, len(parts), 2):  # the even parts lie outside code spans
            parts[k] = re.sub(r"<(?=[A-Za-z/!?])", "&lt;", parts[k])
        out.append("`".join(parts))
    return "\n".join(out)


def write_report(path: Path, title: str, sections: list[tuple[str, str]]) -> Path:
    """A markdown report of titled sections, made inert (``inert``: no text of a user's file becomes HTML)."""
    body = [f"# {title}", ""]
    for heading, text in sections:
        body += [f"## {heading}", "", text.rstrip(), ""]
    from ..specs.output import write_text_atomic

    return write_text_atomic(path, inert("\n".join(body)))
