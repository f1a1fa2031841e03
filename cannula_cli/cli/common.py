"""What every command shares: option types, the one place errors become exit codes, output."""

from __future__ import annotations

import contextlib
import json
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

DesignArg = Annotated[Path, typer.Argument(help="Design file (TOML; every field in docs/formats.md).", show_default=False)]
JsonFlag = Annotated[bool, typer.Option("--json", help="Print only JSON on stdout.")]
ReportFlag = Annotated[bool, typer.Option("--report", help="Write a markdown report (with its plots) under --reports-dir/<design name>/.")]
HtmlFlag = Annotated[bool, typer.Option("--html", help="Write an interactive page under --reports-dir/<design name>/ (turn the 3-D views, scrub along the path, hover the points); it opens from disk, with no network.")]
ReportsDirOption = Annotated[Path, typer.Option("--reports-dir", help="Root folder for reports.")]
ModelOption = Annotated[
    Optional[str],
    typer.Option("--model", help="Mechanics model: 'rigid' (torsionless, Sec. IV-B), 'transmission' (transmission torsion, eq. 3) or 'distributed' (torsion along every tube, Cosserat rods). Default: the design's [model] mechanics."),
]
GravityOption = Annotated[Optional[str], typer.Option("--gravity", help="Gravity in the base frame [m/s^2], e.g. 0,-9.81,0 (the tubes' own weight). Default: the design's [model] gravity_m_per_s2.")]
TipForceOption = Annotated[Optional[str], typer.Option("--tip-force", help="Force on the tip in the base frame [N], e.g. 0.05,0,0. Default: the design's.")]
TipMomentOption = Annotated[Optional[str], typer.Option("--tip-moment", help="Moment on the tip in the base frame [N mm]. Default: the design's.")]

EffectsFromOption = Annotated[Optional[list[Path]], typer.Option("--effects-from", help="A Python file defining effects of your own (docs/extending.md), loaded before the design; repeatable.")]

EXIT_INVALID = 2
MAX_WORKERS = 64
EXIT_CHECK_FAILED = 1


def error(message: str) -> None:
    print(message, file=sys.stderr)


@contextlib.contextmanager
def user_errors(effects_from: list[Path] | None = None, load_effects: bool = False):
    """Turn invalid input into a message on stderr and exit code 2 (never a traceback). With ``load_effects``, first
    the user effects every predicting command takes: installed ones and the ``--effects-from`` files."""
    from ..api import EffectError
    from ..specs.errors import SpecError

    try:
        if load_effects:
            from ..specs.plugins import load_user_effects

            load_user_effects(effects_from)
        yield
    except SpecError as exc:
        for line in exc.lines():
            error(line)
        raise typer.Exit(EXIT_INVALID) from None
    except EffectError as exc:
        # a user's effect raised: say which, where and what; the traceback only on request
        import os

        if os.environ.get("CANNULA_TRACEBACK"):
            import traceback

            traceback.print_exception(exc.original)
        error(f"{exc} (set CANNULA_TRACEBACK=1 for the full traceback)")
        raise typer.Exit(EXIT_INVALID) from None
    except BrokenPipeError:
        raise  # the reader of stdout went away (`| head`): ``app.main`` ends quietly, as other Unix tools do
    except OSError as exc:
        # a file or folder that cannot be read or written (missing, a folder, read-only, a name too long)
        where = exc.filename if exc.filename is not None else "a file"
        error(f"{where}: cannot be read or written: {exc.strerror or exc}")
        raise typer.Exit(EXIT_INVALID) from None


def emit_json(payload) -> None:
    """Strict JSON on stdout: a value that is not a finite number is written as null."""
    from ..specs.output import strict_json

    print(json.dumps(strict_json(payload), indent=2, allow_nan=False))


def resolve_model(option: str | None, design, source: str) -> str:
    from ..api import checked_mechanics
    from ..specs.errors import Problem, SpecError

    if option is None:
        return design.model.effective_mechanics
    try:
        return checked_mechanics(option)
    except ValueError as exc:
        raise SpecError(source, [Problem("--model", str(exc))]) from None


def check_range(source: str, option: str, value, low, high, unit: str = "") -> None:
    """Every command's numeric option: None (not given), or finite and within [low, high] in its unit; else exit 2
    naming the option, the value and the range. The ranges keep every command's work bounded."""
    import math

    from ..specs.errors import Problem, SpecError

    if value is None or (math.isfinite(value) and low <= value <= high):
        return

    def shown(x):
        return f"{x:,}" if isinstance(x, int) else f"{x:g}"

    suffix = f" {unit}" if unit else ""
    raise SpecError(source, [Problem(option, f"{shown(value)}{suffix}: expected {shown(low)} to {shown(high)}{suffix}")])


def console():
    """The terminal's console. It reads no markup, so a name such as "out[/]er" prints as written; style
    comes from ``styled``; a table's first column keeps its names whole (``names_whole``)."""
    from rich.console import Console
    from rich.table import Table

    class NamesWhole(Console):
        def print(self, *objects, **options):
            for item in objects:
                if isinstance(item, Table):
                    names_whole(item, self)
            super().print(*objects, **options)

    return NamesWhole(markup=False)


def names_whole(table, console) -> None:
    """A rich table's first column (the rows' names: parameters, markers, tubes) as wide as its longest word, the
    other columns narrowed to what is left (numbers to their longest, text sharing the rest), where the table fits
    the console (rich's own column widths, measured): a narrow terminal wraps the names between words, never
    inside one ("alpha2_offset_d/eg"), and nothing is cut off."""
    columns = list(table.columns)
    if not columns:
        return

    def longest(column) -> int:
        cells = [str(column.header)] + [str(c) for c in column.cells]
        return max((len(word) for text in cells for word in text.split()), default=1)

    def fits() -> bool:
        try:  # rich's layout of the columns (a private method: where it is missing, the names may fold)
            widths = table._calculate_column_widths(console, console.options)
        except Exception:  # noqa: BLE001 - a change in rich's internals only costs the names' wholeness
            return False
        return sum(widths) + len(widths) + 1 <= console.width  # each width has its padding; the borders beside

    saved = [(c.min_width, c.max_width) for c in columns]
    columns[0].min_width = max(columns[0].min_width or 0, longest(columns[0]))
    if fits():
        return
    others = columns[1:]
    room = console.width - (len(columns) + 1) - (columns[0].min_width + 2) - 2 * len(others)
    if others and room > 0:
        numbers = [c for c in others if c.justify == "right"]  # numbers stay whole; text columns wrap into the rest
        texts = [c for c in others if c.justify != "right"]
        for c in numbers:
            c.max_width = longest(c)
        left = room - sum(c.max_width for c in numbers)
        for c in texts:
            c.max_width = max(left // len(texts), 6)
        if fits():
            return
    for c, (low, high) in zip(columns, saved):
        c.min_width, c.max_width = low, high


def console_stderr():
    """Where progress displays go, so that stdout stays clean for --json."""
    from rich.console import Console

    return Console(stderr=True, markup=False)


def styled(text: str, style: str):
    """``text`` printed in a rich style ("bold", "red", ...) by ``console``."""
    from rich.text import Text

    return Text(text, style=style)


def loads_from(design, gravity: str | None, tip_force: str | None, tip_moment: str | None, source: str):
    """The loads of a run: the design's [model] loads, each overridden by its flag."""
    from ..api import Loads
    from ..specs.paths import parse_number_list

    from ..specs.design import load_problem
    from ..specs.errors import Problem, SpecError

    spec = design.robot.loads
    given = {}
    for option, text, field in (("--gravity", gravity, "gravity_m_per_s2"), ("--tip-force", tip_force, "tip_force_N"),
                                ("--tip-moment", tip_moment, "tip_moment_Nmm")):
        if text is not None:
            given[field] = tuple(parse_number_list(text, option, 3, source, "x, y, z in the base frame"))
            problem = load_problem(field, given[field])
            if problem:
                raise SpecError(source, [Problem(option, problem)])
    return Loads(given.get("gravity_m_per_s2", spec.gravity), given.get("tip_force_N", spec.tip_force_N),
                 given.get("tip_moment_Nmm", spec.tip_moment_Nmm))


UnitsAsWrittenFlag = Annotated[bool, typer.Option("--units-as-written", help=(
    "Read a file's joint values, or those given on the command line (--alpha, --from, --to), that look like radians "
    "or metres as degrees and millimetres all the same (refused otherwise); every result repeats the warning."))]
QuietFlag = Annotated[bool, typer.Option("--quiet", "-q", help="No progress on stderr (errors and warnings still go there).")]
_QUIET = {"on": False}


def set_quiet(quiet: bool) -> None:
    """What --quiet said, for every progress display of this command."""
    _QUIET["on"] = bool(quiet)


@contextlib.contextmanager
def progress_reporter(command: str, quiet: bool | None = None):
    """Progress of long work: a bar on a terminal, one line per stage on stderr otherwise (also with --json),
    nothing with --quiet. Yields ``tell(text, fraction=None)``; off a terminal a stage's fraction is printed
    at most every 10 %."""
    if _QUIET["on"] if quiet is None else quiet:
        yield lambda text, fraction=None: None
        return
    err = console_stderr()
    if err.is_terminal:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        with Progress(TextColumn("{task.description}", markup=False), BarColumn(), TimeElapsedColumn(), console=err, transient=True) as bar:
            task = bar.add_task(command, total=1.0)

            def tell(text, fraction=None):
                bar.update(task, description=f"{command}: {text}", **({} if fraction is None else {"completed": fraction}))

            yield tell
        return
    last = {"text": None, "decile": -1}

    def tell(text, fraction=None):
        decile = -1 if fraction is None else int(10 * fraction)
        if text != last["text"] or decile > last["decile"]:
            done = "" if fraction is None else f" ({100 * fraction:.0f} %)"
            print(f"cannula {command}: {text}{done}", file=sys.stderr, flush=True)
            last.update(text=text, decile=decile)

    yield tell


def markers_option(text: str, n: int, source: str, tool: bool = True) -> list:
    """The markers of a --markers option (``specs.measurements.parse_marker``), each named once; SpecError (exit 2)
    naming the option and the marker otherwise. Without ``tool`` the tool marker is refused: its offset from
    the tip is not known before a calibration."""
    from ..specs.errors import Problem, SpecError
    from ..specs.measurements import parse_marker

    names = [m.strip() for m in text.split(",") if m.strip()]
    markers = []
    for name in names:
        try:
            marker = parse_marker(name, n)
            if marker.tool and not tool:
                raise ValueError("the tool marker's offset from the tip is not known before a calibration; use tip")
        except ValueError as exc:
            raise SpecError(source, [Problem("--markers", str(exc))]) from None
        markers.append(marker)
    if not markers:
        raise SpecError(source, [Problem("--markers", f"{text!r}: expected markers, comma-separated: tip, end<i>, s=<mm>")])
    if len({m.name for m in markers}) != len(markers):
        raise SpecError(source, [Problem("--markers", f"{text!r} names a marker twice")])
    return markers


WorkersOption = Annotated[Optional[int], typer.Option("--workers", help="Local processes that share the work (1: in this process). Default: the cores, up to 4.")]
SchedulerOption = Annotated[Optional[str], typer.Option("--scheduler", help="Run the work on a Dask distributed cluster at this address, e.g. tcp://host:8786 (needs the distributed extra: pip install '.[distributed]' in the repository).")]


def executor_from_options(workers: int | None, scheduler: str | None, source: str):
    """A context manager yielding where independent work runs (``analysis.distribute``): this process (None),
    a local process pool of ``workers`` (default: the cores, up to 4), or a Dask cluster at ``scheduler``."""
    import os

    from ..specs.errors import Problem, SpecError

    if scheduler is not None:
        if workers is not None:
            raise SpecError(source, [Problem("--workers", f"{workers} with --scheduler {scheduler}: the cluster's workers do "
                                                          "the work; give one of the two")])
        try:
            from distributed import Client
        except ImportError:
            raise SpecError(source, [Problem("--scheduler", "needs dask.distributed: pip install '.[distributed]' in the cannula "
                                                            "repository (or pip install 'dask[distributed]')")]) from None
        from ..api import DaskExecutor

        @contextlib.contextmanager
        def dask():
            try:
                client = Client(scheduler, timeout=10)
            except (OSError, TimeoutError) as exc:
                raise SpecError(source, [Problem("--scheduler", f"cannot reach {scheduler!r}: {exc}")]) from None
            try:
                yield DaskExecutor(client)
            finally:
                client.close()

        return dask()
    workers = max(1, min(4, os.cpu_count() or 1)) if workers is None else workers
    check_range(source, "--workers", workers, 1, MAX_WORKERS)
    if workers > 1:
        from concurrent.futures import ProcessPoolExecutor

        return ProcessPoolExecutor(max_workers=workers)
    return contextlib.nullcontext(None)
