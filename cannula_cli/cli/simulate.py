"""``cannula simulate``: a measurement file from any model and effect, to rehearse a protocol."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from .calibrate import NOISE_DEG_RANGE, NOISE_MM_RANGE
from .common import UnitsAsWrittenFlag, EffectsFromOption, DesignArg, QuietFlag, check_range, error, markers_option, resolve_model, set_quiet, user_errors

PathArg = Annotated[Path, typer.Argument(help=(
    "Path to follow, in row order: a configuration file (config, rho1_mm, alpha1_deg, ...), or a plan or "
    "measurement file, whose markers are used unless --markers is given (docs/formats.md)."), show_default=False)]


def simulate(
    design: DesignArg,
    path: PathArg,
    out: Annotated[Path, typer.Option("-o", "--out", help="Measurement file to write (CSV).", show_default=False)],
    markers: Annotated[Optional[str], typer.Option("--markers", help="Markers measured at every configuration, comma-separated: tip, tool, end<i>, s=<mm>. Default: the path file's, else tip.")] = None,
    noise_mm: Annotated[float, typer.Option("--noise-mm", help="Position noise per coordinate [mm] (Gaussian, 1 sigma).")] = 0.0,
    noise_deg: Annotated[Optional[float], typer.Option("--noise-deg", help="Orientation noise per axis [deg]; given, the file carries the markers' quaternions (qw,qx,qy,qz).")] = None,
    model: Annotated[Optional[str], typer.Option("--model", help="Mechanics model of the simulated robot: rigid, transmission or distributed. Default: the simplest that has the design's model and --effects.")] = None,
    effects: Annotated[Optional[str], typer.Option("--effects", help="Effects the simulated robot has, comma-separated (their parameters set by --set); see cannula diagnose --help.")] = None,
    set_values: Annotated[Optional[list[str]], typer.Option("--set", help="A hidden parameter value, name=value (e.g. alpha2_offset_deg=6, curvature1_scale=1.09); repeatable.")] = None,
    frame: Annotated[str, typer.Option("--frame", help="The tracker's frame: random (a secret rigid transform per session, from --seed) or identity (the base frame).")] = "random",
    sessions: Annotated[int, typer.Option("--sessions", help="Times the whole path is measured, each session with its own frame.")] = 1,
    repeats: Annotated[int, typer.Option("--repeats", help="Frames recorded per marker and configuration.")] = 1,
    tool_offset: Annotated[Optional[str], typer.Option("--tool-offset", help="The tool marker's offset from the tip in the tip frame (the innermost tube's, turning with it) [mm], x,y,z.")] = None,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the noise and the random frames.")] = 0,
    truth: Annotated[Optional[Path], typer.Option("--truth", help="Also write what made the data (parameters, frames, tool) as JSON.")] = None,
    units_as_written: UnitsAsWrittenFlag = False,
    effects_from: EffectsFromOption = None,
    quiet: QuietFlag = False,
) -> None:
    """Write a measurement file that a robot with the given model, effects and parameter values would give."""
    set_quiet(quiet)
    with user_errors(effects_from, load_effects=True):
        _run(design, path, out, markers, noise_mm, noise_deg, model, effects, set_values or [], frame, sessions, repeats,
             tool_offset, seed, truth, units_as_written)


def _run(design_path, path_file, out, markers, noise_mm, noise_deg, model, effects, set_values, frame, sessions, repeats,
         tool_offset, seed, truth, units_as_written=False):
    import json

    from .. import api
    from ..api import measurement_table
    from ..api import EFFECTS
    from ..specs.design import unknown_effect_message
    from ..api import available_parameters, parameter_conflicts
    from ..specs.errors import Problem, SpecError
    from ..specs.loading import load_design
    from ..specs.output import check_output_path, write_text_atomic
    from ..specs.paths import parse_number_list

    source = str(design_path)
    design = load_design(design_path)
    n = len(design.tubes)
    check_output_path(out, "--out", [design_path, path_file], (".csv",), source)
    if truth is not None:
        check_output_path(truth, "--truth", [design_path, path_file, out], (".json",), source)
    check_range(source, "--noise-mm", noise_mm, 0.0, NOISE_MM_RANGE[1], "mm")  # 0: noiseless
    check_range(source, "--noise-deg", noise_deg, 0.0, NOISE_DEG_RANGE[1], "deg")
    if frame not in ("random", "identity"):
        raise SpecError(source, [Problem("--frame", f"{frame!r}: expected random or identity")])
    check_range(source, "--sessions", sessions, 1, 20)
    check_range(source, "--repeats", repeats, 1, 1000)
    effect_list = [e.strip() for e in (effects or "").split(",") if e.strip()]
    unknown = [e for e in effect_list if e not in EFFECTS]
    if unknown:
        raise SpecError(source, [Problem("--effects", unknown_effect_message(e)) for e in unknown])
    values = dict(design.calibration.parameters) if design.calibration is not None else {}
    valid = available_parameters(n)
    for item in set_values:
        name, _, text = item.partition("=")
        name = name.strip()
        if name not in valid:
            raise SpecError(source, [Problem("--set", f"{item!r}: unknown parameter {name!r}; expected name=value with a name among {', '.join(valid)}")])
        value = parse_number_list(text, "--set", 1, source, "the value after name=")[0]
        values[name] = value
    for name in effect_list:
        if not set(EFFECTS[name].parameters(n)) & set(values):
            error(f"warning: {source}: --effects {name}: none of its parameters is set (--set, e.g. "
                  f"{EFFECTS[name].parameters(n)[0]}=...), so it is simulated at its null values: as if absent")
    conflict = parameter_conflicts(list(values))
    if conflict:
        raise SpecError(source, [Problem("--set", conflict)])
    mechanics = resolve_model(model, design, source) if model is not None else None
    tool_offset_mm = None if tool_offset is None else parse_number_list(tool_offset, "--tool-offset", 3, source, "x, y, z in the tip frame")
    marker_names = None
    if markers is not None:
        marker_names = [m.name for m in markers_option(markers, n, source)]
    try:
        result = api.simulate(design, path_file, effect_list, values, mechanics, marker_names, noise_mm, noise_deg, sessions,
                              frame, repeats, tool_offset_mm, seed, units_as_written)
    except ValueError as exc:
        raise SpecError(source, [Problem("--set", str(exc))]) from None
    simulated, mechanics, frames, tool = result.rows, result.mechanics, result.frames, result.tool
    header, cells = measurement_table(simulated, n)
    import csv
    import io

    text = io.StringIO()
    csv.writer(text, lineterminator="\n").writerows([header] + cells)
    write_text_atomic(out, text.getvalue())
    if truth is not None:
        write_text_atomic(truth, json.dumps({
            "mechanics": mechanics, "parameters": values, "effects": effect_list, "noise_mm": noise_mm, "noise_deg": noise_deg,
            "frames": [{"rotation_vector_rad": f.rotation_vector.tolist(), "translation_mm": f.translation_mm.tolist()} for f in frames],
            "tool_offset_mm": tool.offset_mm.tolist(), "seed": seed}, indent=2, allow_nan=False) + "\n")
    measured = sum(1 for r in simulated if r.marker is not None)
    visits = len({(r.session, k) for k, r in enumerate(simulated) if r.marker is not None
                  and (k == 0 or simulated[k - 1].marker is None or simulated[k - 1].config != r.config)})
    error(f"wrote {out}: {measured} measured rows at {visits} visited configurations, "
          f"{len(simulated) - measured} unmeasured waypoints between them, {sessions} session(s), "
          f"{mechanics} model" + (f", hidden {', '.join(f'{k}={v:g}' for k, v in values.items())}" if values else ""))
