"""The ``cannula`` command. Heavy modules (numpy, matplotlib) load inside commands."""

from __future__ import annotations

import sys
from typing import Annotated, Optional

import typer
from typer.core import TyperGroup

from .. import __version__

# name: short help; each command is the function of that name in the module of that name (cannula_cli.cli.<name>)
COMMANDS: dict[str, str] = {
    "fk": "Links, arcs, tube angles, shape and tip pose along a joint path (eqs. 1-4).",
    "ik": "Inverse kinematics: joint values that put the tip at a target, and whether the robot gets there without snapping.",
    "path": "A joint path between two configurations that never snaps, or the proof that none does.",
    "optimize": "Robust design optimisation: a tube set that reaches its targets without snapping for the tubes you will get.",
    "check": "Validate design files and apply the design rules (a CI gate).",
    "bifurcation": "Where the tube set snaps: rotation sweeps by continuation, the closed form, fits to observed snaps.",
    "tolerance": "Propagate manufacturing tolerances to b1, b2, beta, B and the predictions (eqs. 12-13).",
    "calibrate": "Fit model parameters and measurement frames to measured points and poses.",
    "compare": "One measurement file under several designs: the error falling through the loop.",
    "diagnose": "Find the physical effect the model misses, cross-validated, and add it.",
    "review": "The whole design review as one markdown document with its plots.",
    "plan": "The configurations to measure so that listed effects can be identified.",
    "simulate": "Write a measurement file from any model and hidden effect (rehearse a protocol).",
    "effects": "List the effects cannula knows; check one of your own before trusting it.",
}
GROUPS = frozenset({"effects"})  # commands with sub-commands: the module's Typer ``app``


_announce_compiles = False  # the command line (``main``) says so on stderr; the API and tests stay silent


def load_command(name: str):
    """The click command ``name``, its module imported now: a command's options name registries (effects,
    parameters) whose modules load numpy, so each loads only when that command runs or shows its help."""
    import importlib

    short_help = COMMANDS[name]
    if _announce_compiles:
        from .. import api

        api.announce_first_compile(lambda: print(
            "cannula: compiling the numerical kernels of this version (once; later runs load them from the cache)",
            file=sys.stderr, flush=True))
    module = importlib.import_module(f"{__package__}.{name}")
    if name in GROUPS:
        command = typer.main.get_command(module.app)
    else:
        single = typer.Typer(add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None)
        single.command(name, short_help=short_help)(getattr(module, name))
        command = typer.main.get_command(single)
    command.name = name
    command.short_help = short_help
    return command


class CommandsOnDemand(TyperGroup):
    """The ``cannula`` group: lists its commands from ``COMMANDS`` and imports one only when it is used."""

    def list_commands(self, ctx) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx, cmd_name: str):
        if cmd_name not in self.commands and cmd_name in COMMANDS:
            self.commands[cmd_name] = load_command(cmd_name)
        return self.commands.get(cmd_name)

    def format_commands(self, ctx, formatter) -> None:
        with formatter.section("Commands"):
            formatter.write_dl(list(COMMANDS.items()))


app = typer.Typer(
    name="cannula",
    cls=CommandsOnDemand,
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


def main() -> None:
    global _announce_compiles
    _announce_compiles = True
    try:
        app()
    except BrokenPipeError:
        # stdout's reader stopped reading: no message, and no second error when Python flushes stdout at exit
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        sys.exit(128 + 13)  # as a process ended by SIGPIPE
