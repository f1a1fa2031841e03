"""``cannula calibrate``: fit a model to measured shapes and show where it fails (Sec. VI-D, VI-E)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from ..api import parameter_forms

from .common import (HtmlFlag, UnitsAsWrittenFlag, check_range, EffectsFromOption, DesignArg, JsonFlag, QuietFlag, ReportFlag, ReportsDirOption, console, emit_json, progress_reporter,
                     resolve_model, set_quiet, user_errors, styled)

MeasurementsArg = Annotated[Path, typer.Argument(help="Measurement file (CSV, long format; columns and units in docs/formats.md).", show_default=False)]
FRAME_MODES_HELP = ("fit (default: the measurement frames and the model parameters), registered (frames only, the "
                    "model as it is), as-measured (no registration: the data are in the base frame already).")


def calibrate(
    design: DesignArg,
    measurements: MeasurementsArg,
    model: Annotated[Optional[str], typer.Option("--model", help="Mechanics model(s) to calibrate, comma-separated for a side-by-side comparison: rigid, transmission. Default: the design's.")] = None,
    fit: Annotated[Optional[str], typer.Option("--fit", help=f"Parameters to fit, comma-separated ({', '.join(parameter_forms())}, and a loaded effect's own), or none. Default: the model's own (b1_per_m,b2 for two tubes with transmission torsion; B for the rigid model).")] = None,
    loss: Annotated[Optional[str], typer.Option("--loss", help="distance (the paper's sum of Euclidean distances), least_squares, or robust (soft-L1 at the --noise-mm scale). Default: the loss of the design's [calibration], else distance.")] = None,
    noise_mm: Annotated[Optional[float], typer.Option("--noise-mm", help="Measurement noise per coordinate [mm] of rows without sigma_mm: their weight, the robust loss's scale (default 1 mm) and the level the summary compares the error with.")] = None,
    noise_deg: Annotated[Optional[float], typer.Option("--noise-deg", help="Orientation noise per axis [deg]: the weight of measured quaternions against positions. Default: estimated from the fit's residuals (variance components), never below the spread of repeated frames.")] = None,
    frame: Annotated[str, typer.Option("--frame", help="Measurement frame: " + FRAME_MODES_HELP)] = "fit",
    rotation_bound: Annotated[float, typer.Option("--rotation-bound", help="Bound on each rotation-vector component of the frame about its registered start [rad] (the paper's 0.349).")] = 0.349,
    hold_frame: Annotated[bool, typer.Option("--hold-frame", help="Keep the measurement frame at its registered start; fit the model parameters only (Sec. VI-E).")] = False,
    skip_bad_rows: Annotated[bool, typer.Option("--skip-bad-rows", help="Leave out rows with bad values or markers (each one is listed) instead of stopping.")] = False,
    allow_outside_limits: Annotated[bool, typer.Option("--allow-outside-limits", help="Keep configurations outside the design's joint limits (a warning for each) instead of refusing the file.")] = False,
    units_as_written: UnitsAsWrittenFlag = False,
    session_folds: Annotated[bool, typer.Option("--session-folds/--no-session-folds", help="With two or more sessions, also hold out each session in turn: fit on the others, register only its frame, and report its error (trained on one day, right on the next?).")] = True,
    save: Annotated[Optional[Path], typer.Option("--save", help="Write the design with a [calibration] table holding the fitted parameters (comments kept); later commands use them.")] = None,
    json_out: JsonFlag = False,
    report: ReportFlag = False,
    html_page: HtmlFlag = False,
    reports_dir: ReportsDirOption = Path("reports"),
    effects_from: EffectsFromOption = None,
    quiet: QuietFlag = False,
) -> None:
    """Fit model parameters and the measurement frame to measured points; errors before and after, and where the model fails."""
    set_quiet(quiet)
    with user_errors(effects_from, load_effects=True):
        _run(design, measurements, model, fit, loss, noise_mm, rotation_bound, hold_frame, skip_bad_rows, save, json_out, report,
             reports_dir, noise_deg, frame, allow_outside_limits, session_folds, units_as_written, html_page)


NOISE_MM_RANGE = (1e-4, 100.0)  # a tenth of a micrometre to 10 cm, 1 sigma per coordinate
NOISE_DEG_RANGE = (1e-4, 90.0)


def check_noise_options(noise_mm, noise_deg, source: str) -> None:
    """--noise-mm and --noise-deg: a measurement noise level, 1 sigma, else exit 2 naming the option."""
    check_range(source, "--noise-mm", noise_mm, *NOISE_MM_RANGE, "mm")
    check_range(source, "--noise-deg", noise_deg, *NOISE_DEG_RANGE, "deg")


def report_rows(data) -> None:
    """Rows left out and rows kept with a warning, once each, on stderr (grouped by the reader)."""
    from .common import error

    for kind, problems in (("left out", data.skipped), ("warning", data.warnings)):
        for p in problems:
            where = f"{data.source}:{p.line}" if p.line else data.source
            error(f"{kind}: {where}: {p.field}: {p.message}")


def _run(design_path, measurements, model, fit, loss, noise_mm, rotation_bound, hold_frame, skip_bad_rows, save, json_out, report,
         reports_dir, noise_deg=None, frame="fit", allow_outside_limits=False, session_folds=True, units_as_written=False,
         html_page=False):
    from .. import api
    from ..api import LOSSES, check_parameter_names, fit_defaults
    from ..reports.calibration import calibration_payload, write_calibration_report
    from ..specs.errors import Problem, SpecError
    from ..specs.loading import load_design
    from ..specs.measurements import read_measurements

    source = str(design_path)
    design = load_design(design_path)
    from ..specs.output import check_output_path, check_reports_dir

    if save is not None:
        check_output_path(save, "--save", [measurements], (".toml",), source)
    if report or html_page:
        check_reports_dir(reports_dir, source)
    models = [resolve_model(m.strip(), design, source) for m in model.split(",")] if model else [design.model.effective_mechanics]
    if len(set(models)) != len(models):
        raise SpecError(source, [Problem("--model", f"{model!r} lists a model twice")])
    if loss is None:
        saved = design.calibration.loss if design.calibration is not None else ""
        loss = saved if saved in LOSSES else "distance"
    if loss not in LOSSES:
        raise SpecError(source, [Problem("--loss", f"{loss!r}: expected one of {', '.join(LOSSES)}")])
    check_noise_options(noise_mm, noise_deg, source)
    from ..api import FRAME_MODES

    if frame not in FRAME_MODES:
        raise SpecError(source, [Problem("--frame", f"{frame!r}: expected one of {', '.join(FRAME_MODES)}: {FRAME_MODES_HELP}")])
    if frame == "registered" and fit and fit.strip() != "none":
        raise SpecError(source, [Problem("--frame", "registered fits the measurement frames only; drop --fit, or use --frame fit")])
    check_range(source, "--rotation-bound", rotation_bound, 1e-3, 3.15, "rad")

    names = [] if fit is not None and fit.strip() == "none" else [p.strip() for p in fit.split(",") if p.strip()] if fit else None
    defaults = fit_defaults(design, names)
    names = defaults.parameter_names
    if names is not None:
        try:
            check_parameter_names(names, len(design.tubes))
        except ValueError as exc:
            raise SpecError(source, [Problem("--fit", str(exc))]) from None
    if names is not None and "curved_torsion_scale" in names and any(m != "distributed" for m in models):
        raise SpecError(source, [Problem("--fit", "curved_torsion_scale is a parameter of the distributed model; add --model distributed")])
    data = read_measurements(design, measurements, skip_bad_rows=skip_bad_rows, allow_outside_limits=allow_outside_limits,
                             units_as_written=units_as_written)
    report_rows(data)

    out = console()
    results = []
    for k, mechanics in enumerate(models):
        with progress_reporter("calibrate") as tell:
            tell(f"calibrating the {mechanics} model", k / len(models))
            try:
                results.append(api.calibrate(design, data, mechanics, names, loss=loss, noise_mm=noise_mm,
                                             rotation_bound_rad=rotation_bound, hold_frame=hold_frame, noise_deg=noise_deg,
                                             frame_mode=frame, progress=lambda text, m=mechanics: tell(f"{m} model: {text}")))
            except ValueError as exc:
                raise SpecError(str(measurements), [Problem("", str(exc))]) from None
    folds = []
    if session_folds and len(data.sessions) > 1 and frame == "fit":
        from ..api import session_folds as leave_sessions_out

        with progress_reporter("calibrate") as tell:
            for k, result in enumerate(results):
                tell(f"{result.mechanics} model: holding out each of {len(data.sessions)} sessions", k / len(results))
                folds.append(leave_sessions_out(design, data, result, defaults.loads, noise_mm, defaults.fixed_values))
    payload = calibration_payload(design, results, noise_mm, folds)
    payload["rotation_bound_rad"] = rotation_bound
    report_path = write_calibration_report(design, results, payload, reports_dir) if report else None
    if html_page:
        from ..reports.calibration import write_calibration_page

        payload["page"] = str(write_calibration_page(design, results, payload, reports_dir))
    saved = None
    if save is not None:
        best = min(results, key=lambda r: r.after.mean_mm)
        saved = _save(design_path, save, best, measurements, fit_defaults(design, [p.name for p in best.parameters]).fixed_values)
        payload["saved"] = {"path": str(saved), "model": best.mechanics}
    if json_out:
        emit_json(payload)
        return
    _print(out, design, data, results, payload)
    if saved is not None:
        note = " (the lowest error of the models compared)" if len(results) > 1 else ""
        out.print(f"saved the {payload['saved']['model']} model's calibration{note} to {saved}")
        if payload["saved"]["model"] != design.model.effective_mechanics:
            out.print(f"note: the design's [model] mechanics is {design.model.effective_mechanics}; pass --model {payload['saved']['model']} to later commands, or change it in the file")
    if report_path is not None:
        out.print(f"report written to {report_path}")
    if payload.get("page"):
        out.print(f"interactive page written to {payload['page']}")


def _save(design_path, out_path, result, measurements, held=None):
    from ..specs.saving import write_calibrated_design

    calibration = {
        "mechanics": result.mechanics,
        "parameters": {**(held or {}), **result.values},
        "measurements": str(measurements),
        "loss": result.loss,
        "frame": {"rotation_vector_rad": result.frame.rotation_vector.tolist(), "translation_mm": result.frame.translation_mm.tolist()},
        "mean_tip_error_mm": result.after.mean_tip_mm if "tip" in result.after.per_marker else None,
    }
    return write_calibrated_design(design_path, out_path, calibration)


def _print(out, design, data, results, payload):
    from rich.table import Table

    from ..api import b_values_of_torsion_scales
    from ..reports.calibration import (COMPARISON_HEADER, FRAME_MODE_WORDS, SAME_FIT, comparison_rows, error_rows,
                                       frame_words, weighting_words)

    from ..api import parameter_label

    out.print(styled(design.name, "bold"), f": {data.configuration_count} configurations, {len(data.markers)} points "
              f"({', '.join(data.marker_names)}) from {data.source}; loss: {payload['loss_description']}", sep="")
    if len(data.sessions) > 1:
        out.print(f"sessions (one measurement frame each): {', '.join(data.sessions)}")
    if data.has_orientation.any():
        out.print(f"{int(data.has_orientation.sum())} points carry a measured orientation")
    out.print(payload["noise_estimate"]["words"])
    if payload["started_from"]:
        out.print(payload["started_from"])
    for result, model in zip(results, payload["models"]):
        t = Table(title=f"{result.mechanics} model: fitted parameters")
        for col in ("parameter", "start", "fitted", "95 % interval", "range from tolerances", "inside?"):
            t.add_column(col, justify="left" if col == "parameter" else "right", overflow="fold")
        for p in result.parameters:
            expected = "-" if p.expected_low is None else f"{p.expected_low:.3g} to {p.expected_high:.3g}"
            t.add_row(parameter_label(p.name), f"{p.start:.4g}", f"{p.value:.4g}", p.interval_text,
                      expected, {None: "-", True: "yes", False: styled("no", "red")}[p.inside_expected])
        for p in b_values_of_torsion_scales(result):
            t.add_row(f"{parameter_label(p.name)}, {SAME_FIT}", f"{p.start:.4g}", f"{p.value:.4g}", p.interval_text,
                      "-", "-")
        out.print(t)
        if result.tool:
            tt = Table(title=f"{result.mechanics} model: the tool's offset from the tip (tip frame)")
            for col in ("tool", "fitted", "95 % interval"):
                tt.add_column(col, justify="left" if col == "tool" else "right", overflow="fold")
            for p in result.tool:
                tt.add_row(p.name, f"{p.value:.4g}", p.interval_text)
            out.print(tt)
        header, rows = error_rows(result)
        e = Table(title=f"{result.mechanics} model: error per marker ({FRAME_MODE_WORDS[result.frame_mode]})")
        for col in header:
            e.add_column(col, justify="left" if col == "marker" else "right", overflow="fold")
        for row in rows:
            e.add_row(*[x for x in row])
        out.print(e)
        out.print(frame_words(result))
        for line in model["starts_words"] + weighting_words(result):
            out.print(line)
        for line in model["session_folds_words"]:
            out.print(line)
        for line in model["summary"]:
            out.print(f"  {line}")
        for line in model["identifiability"]:
            out.print("  ", styled("identifiability", "yellow"), f": {line}", sep="")
        for w in result.warnings:
            out.print(styled("warning", "yellow"), f": {w}", sep="")
        if not result.converged:
            out.print(styled("the optimiser stopped without converging", "yellow"), f": {result.message}", sep="")
    if len(results) > 1:
        c = Table(title="models side by side")
        for col in COMPARISON_HEADER:
            c.add_column(col, overflow="fold")
        for row in comparison_rows(results):
            c.add_row(*[str(x) for x in row])
        out.print(c)
