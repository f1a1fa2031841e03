"""``cannula check``: a CI gate on design files."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import EXIT_CHECK_FAILED, EXIT_INVALID, JsonFlag, emit_json, error


def check(
    designs: Annotated[list[Path], typer.Argument(help="Design files (TOML) to validate and check.", show_default=False)],
    json_out: JsonFlag = False,
) -> None:
    """Validate design files and apply the design rules.

    Rules: tubes nest with at least [requirements] min_clearance_mm of diametral
    clearance; straightening each pre-curved section strains it by |k| od / 2,
    below the material's max_strain (nitinol default 8 %); translation limits
    stay within 0 <= rho <= L; with [requirements] snap_free = true, no snap
    within the joint limits (transmission model). Exit 0 when all pass, 1 when a valid design
    breaks a rule, 2 when a file is invalid. One line per problem,
    'file:line: message'. A valid design's likely mistakes (a section bending past 180 deg) are
    warned on stderr, 'file:line: warning: ...', and fail nothing.
    """
    from .. import api

    results = [api.check(path) for path in designs]
    if json_out:
        emit_json({"files": [r.as_dict() for r in results], "passed": all(r.status == "pass" for r in results)})
    else:
        for r in results:
            if r.status == "pass":
                print(f"{r.path}: pass ({len(r.rules)} rules)")
            for line in r.problem_lines():
                (error if r.status == "invalid" else print)(line)
            for line in r.warning_lines():
                error(line)
    if any(r.status == "invalid" for r in results):
        raise typer.Exit(EXIT_INVALID)
    if any(r.status == "fail" for r in results):
        raise typer.Exit(EXIT_CHECK_FAILED)
