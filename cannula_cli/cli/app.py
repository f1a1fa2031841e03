"""The ``cannula`` command. Heavy modules (numpy, matplotlib) load inside commands."""

from __future__ import annotations

from typing import Annotated, Optional

import typer

from .. import __version__
from . import bifurcation as bifurcation_command
from . import calibrate as calibrate_command
from . import check as check_command
from . import diagnose as diagnose_command
from . import fk as fk_command
from . import plan as plan_command
from . import review as review_command
from . import simulate as simulate_command
from . import tolerance as tolerance_command

app = typer.Typer(
    name="cannula",
    help=(
        "Design and analysis of concentric-tube robots (active cannulas), after Webster, Romano and "
        "Cowan, 'Kinematics and Calibration of Active Cannulas'. Units: mm, degrees, GPa, 1/mm."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts carry units in brackets, [mm], which rich markup would eat
)


def _version(value: bool) -> None:
    if value:
        print(f"cannula {__version__}")
        raise typer.Exit()


@app.callback()
def root(
    version: Annotated[Optional[bool], typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")] = None,
) -> None:
    """Concentric-tube robot design tool."""


app.command("fk")(fk_command.fk)
app.command("check")(check_command.check)
app.command("bifurcation")(bifurcation_command.bifurcation)
app.command("tolerance")(tolerance_command.tolerance)
app.command("calibrate")(calibrate_command.calibrate)
app.command("diagnose")(diagnose_command.diagnose)
app.command("review")(review_command.review)
app.command("plan")(plan_command.plan)
app.command("simulate")(simulate_command.simulate)


def main() -> None:
    app()
