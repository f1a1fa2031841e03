"""The ``cannula`` command. Heavy modules (numpy, matplotlib) load inside commands."""

from __future__ import annotations

import sys
from typing import Annotated, Optional

import typer

from .. import __version__
from . import bifurcation as bifurcation_command
from . import calibrate as calibrate_command
from . import check as check_command
from . import compare as compare_command
from . import diagnose as diagnose_command
from . import effects as effects_command
from . import fk as fk_command
from . import ik as ik_command
from . import optimize as optimize_command
from . import path as path_command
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


app.command("fk", short_help="Links, arcs, tube angles, shape and tip pose along a joint path (eqs. 1-4).")(fk_command.fk)
app.command("ik", short_help="Inverse kinematics: joint values that put the tip at a target, and whether the robot gets there without snapping.")(ik_command.ik)
app.command("path", short_help="A joint path between two configurations that never snaps, or the proof that none does.")(path_command.path)
app.command("optimize", short_help="Robust design optimisation: a tube set that reaches its targets without snapping for the tubes you will get.")(optimize_command.optimize)
app.command("check", short_help="Validate design files and apply the design rules (a CI gate).")(check_command.check)
app.command("bifurcation", short_help="Where the tube set snaps: rotation sweeps by continuation, the closed form, fits to observed snaps.")(bifurcation_command.bifurcation)
app.command("tolerance", short_help="Propagate manufacturing tolerances to b1, b2, beta, B and the predictions (eqs. 12-13).")(tolerance_command.tolerance)
app.command("calibrate", short_help="Fit model parameters and measurement frames to measured points and poses.")(calibrate_command.calibrate)
app.command("compare", short_help="One measurement file under several designs: the error falling through the loop.")(compare_command.compare)
app.command("diagnose", short_help="Find the physical effect the model misses, cross-validated, and add it.")(diagnose_command.diagnose)
app.command("review", short_help="The whole design review as one markdown document with its plots.")(review_command.review)
app.command("plan", short_help="The configurations to measure so that listed effects can be identified.")(plan_command.plan)
app.add_typer(effects_command.app, name="effects", short_help="List the effects cannula knows; check one of your own before trusting it.")
app.command("simulate", short_help="Write a measurement file from any model and hidden effect (rehearse a protocol).")(simulate_command.simulate)


def main() -> None:
    from ..core import compile_cache

    compile_cache.on_first_compile = lambda: print(
        "cannula: compiling the numerical kernels of this version (once; later runs load them from the cache)",
        file=sys.stderr, flush=True)
    try:
        app()
    except BrokenPipeError:
        # stdout's reader stopped reading: no message, and no second error when Python flushes stdout at exit
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        sys.exit(128 + 13)  # as a process ended by SIGPIPE
