"""``cannula effects``: list the effects cannula knows, and check a user's before it is trusted."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from .common import (EXIT_CHECK_FAILED, DesignArg, JsonFlag, console, emit_json, user_errors)

app = typer.Typer(help="The effects cannula knows: built in, installed, or in a file of your own (docs/extending.md).",
                  no_args_is_help=True, add_completion=False, rich_markup_mode=None)


@app.command("check")
def check(
    effects_file: Annotated[Path, typer.Argument(help="A Python file defining effects (docs/extending.md).", show_default=False)],
    design: DesignArg,
    effect: Annotated[Optional[str], typer.Option("--effect", help="Check only this effect of the file.")] = None,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the random configurations checked.")] = 0,
    json_out: JsonFlag = False,
) -> None:
    """Check each effect a file defines on a design: null values change nothing, every parameter moves something,
    bounds contain the null values, nothing raises or gives NaN at the bounds and joint limits. Exit 1 if any fails."""
    with user_errors():
        from ..api import check_effect, effects_of
        from ..specs.errors import Problem, SpecError
        from ..specs.loading import load_design
        from ..specs.plugins import load_effects_file

        names = load_effects_file(effects_file, "effects file")
        if effect is not None:
            if effect not in names:
                raise SpecError(str(effects_file), [Problem("--effect", f"{effect!r}: the file defines {', '.join(names)}")])
            names = [effect]
        loaded = load_design(design)
        outcomes = [o for e in effects_of(names) for o in check_effect(loaded, e, seed)]
    failed = [o for o in outcomes if not o.passed]
    if json_out:
        emit_json({"effects_file": str(effects_file), "design": loaded.name, "passed": not failed,
                   "checks": [o.__dict__ for o in outcomes]})
    else:
        out = console()
        for o in outcomes:
            mark = "pass" if o.passed else "FAIL"
            out.print(f"{mark}  {o.effect}: {o.rule}: {o.detail}", highlight=False, markup=False)
        out.print(f"{len(outcomes) - len(failed)} of {len(outcomes)} checks passed", highlight=False)
    if failed:
        raise typer.Exit(EXIT_CHECK_FAILED)


@app.command("list")
def list_effects(effects_from: Annotated[Optional[list[Path]], typer.Option(
        "--effects-from", help="A Python file defining effects of your own (docs/extending.md), listed beside the "
        "built-in ones; repeatable.")] = None, json_out: JsonFlag = False) -> None:
    """Every effect cannula knows here, with its layer, parameters and where it is defined."""
    with user_errors():
        from ..api import EFFECTS
        from ..specs.plugins import load_user_effects

        load_user_effects(effects_from)
    rows = [{"effect": name, "summary": e.summary, "acts_on": e.acts_on, "mechanics": e.mechanics, "origin": e.origin,
             "parameters_for_2_tubes": e.parameters(2), "parameters_for_3_tubes": e.parameters(3)} for name, e in EFFECTS.items()]
    if json_out:
        emit_json({"effects": rows})
        return
    out = console()
    for r in rows:
        out.print(f"{r['effect']} ({r['acts_on']}; {r['origin']}): {r['summary']}; parameters (3 tubes): "
                  f"{', '.join(r['parameters_for_3_tubes'])}", highlight=False, markup=False)
