"""``cannula diagnose``: which physical effect the model is missing; add it and watch the error fall."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Annotated, Optional

import typer

from ..api import EFFECTS
from .calibrate import MeasurementsArg, check_noise_options, report_rows
from .common import (HtmlFlag, UnitsAsWrittenFlag, MAX_WORKERS, check_range, EffectsFromOption, DesignArg, JsonFlag, QuietFlag, ReportFlag, ReportsDirOption, SchedulerOption, console,
                     emit_json, executor_from_options, progress_reporter, set_quiet, user_errors, styled)


def diagnose(
    design: DesignArg,
    measurements: MeasurementsArg,
    noise_mm: Annotated[Optional[float], typer.Option("--noise-mm", help="Measurement noise per coordinate [mm]. Default: the rig's repeatability where configurations are revisited from the same direction, else the spread of repeated frames (or repeated configurations), if any.")] = None,
    noise_deg: Annotated[Optional[float], typer.Option("--noise-deg", help="Orientation noise per axis [deg], for measured quaternions. Default: estimated from repeated frames, else 1 deg.")] = None,
    folds: Annotated[int, typer.Option("--folds", help="Cross-validation folds (whole configurations are left out).")] = 5,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the first of the three shuffles of the configurations into folds (seed, seed+1, seed+2, pooled).")] = 0,
    max_steps: Annotated[int, typer.Option("--max-steps", help="Most effects the ladder adds.")] = 4,
    effects: Annotated[Optional[str], typer.Option("--effects", help=f"Candidate effects, comma-separated. Default: every effect, the built-in ones ({', '.join(EFFECTS)}) and those loaded with --effects-from.")] = None,
    workers: Annotated[Optional[int], typer.Option("--workers", help="Processes fitting candidates side by side (default: the cores, up to 4).")] = None,
    scheduler: SchedulerOption = None,
    skip_bad_rows: Annotated[bool, typer.Option("--skip-bad-rows", help="Leave out bad rows (each one is listed) instead of stopping.")] = False,
    allow_outside_limits: Annotated[bool, typer.Option("--allow-outside-limits", help="Keep configurations outside the design's joint limits (a warning for each) instead of refusing the file.")] = False,
    units_as_written: UnitsAsWrittenFlag = False,
    save: Annotated[Optional[Path], typer.Option("--save", help="Write the design with the recommended effects and their calibrated values.")] = None,
    suggest: Annotated[int, typer.Option("--suggest", help="Propose this many configurations that would best separate the two leading candidates (0: none).")] = 0,
    plan_out: Annotated[Path, typer.Option("--plan-out", help="Where --suggest writes its measurement plan (CSV, the measurement format without positions).")] = Path("measurement_plan.csv"),
    json_out: JsonFlag = False,
    report: ReportFlag = False,
    html_page: HtmlFlag = False,
    reports_dir: ReportsDirOption = Path("reports"),
    where: Annotated[bool, typer.Option("--where", help="Test where the final model's held-out rest lives (which joint variables it follows) even when it is at the noise; done anyway when it is not.")] = False,
    effects_from: EffectsFromOption = None,
    quiet: QuietFlag = False,
) -> None:
    """Calibrate the design's model, try every missing effect (cross-validated), and add the ones the data support."""
    set_quiet(quiet)
    with user_errors(effects_from, load_effects=True):
        _run(design, measurements, noise_mm, folds, seed, max_steps, effects, workers, skip_bad_rows, save, suggest, plan_out,
             json_out, report, reports_dir, noise_deg, allow_outside_limits, where, scheduler, units_as_written, html_page)


def _run(design_path, measurements, noise_mm, folds, seed, max_steps, effects, workers, skip_bad_rows, save, suggest, plan_out,
         json_out, report, reports_dir, noise_deg=None, allow_outside_limits=False, where=False, scheduler=None, units_as_written=False,
         html_page=False):
    from .. import api
    from ..api import EFFECTS
    from ..specs.design import unknown_effect_message
    from ..reports.diagnosis import diagnosis_payload, write_diagnosis_report
    from ..specs.errors import Problem, SpecError
    from ..specs.loading import load_design
    from ..specs.measurements import read_measurements

    source = str(design_path)
    design = load_design(design_path)
    from ..specs.output import check_output_path, check_reports_dir

    if save is not None:
        check_output_path(save, "--save", [measurements], (".toml",), source)
    if suggest:
        check_output_path(plan_out, "--plan-out", [design_path, measurements] + ([save] if save else []), (".csv",), source)
    if report or html_page:
        check_reports_dir(reports_dir, source)
    check_noise_options(noise_mm, noise_deg, source)
    check_range(source, "--suggest", suggest, 0, 100)
    check_range(source, "--folds", folds, 2, 50)
    check_range(source, "--max-steps", max_steps, 1, 10)
    check_range(source, "--workers", workers, 1, MAX_WORKERS)
    pool = None
    if effects:
        pool = [e.strip() for e in effects.split(",") if e.strip()]
        unknown = [e for e in pool if e not in EFFECTS]
        if unknown:
            raise SpecError(source, [Problem("--effects", unknown_effect_message(e)) for e in unknown])
    data = read_measurements(design, measurements, skip_bad_rows=skip_bad_rows, allow_outside_limits=allow_outside_limits,
                             units_as_written=units_as_written)
    report_rows(data)
    if data.configuration_count < folds:
        raise SpecError(str(measurements), [Problem("", f"{data.configuration_count} configurations cannot fill {folds} folds; measure more or lower --folds")])
    # the candidates' fits run on a Dask cluster with --scheduler, else on the local process pool diagnose makes
    remote = executor_from_options(workers, scheduler, source) if scheduler is not None else contextlib.nullcontext(None)
    with remote as executor, progress_reporter("diagnose") as tell:
        result = api.diagnose(design, data, pool, noise_mm=noise_mm, folds=folds, seed=seed, max_steps=max_steps,
                              progress=tell, workers=workers, noise_deg=noise_deg, where=where, executor=executor)
    payload = diagnosis_payload(design, data, result)
    if suggest:
        payload["suggestion"] = _suggest(design, result, suggest, noise_mm, plan_out, source)
    report_path = write_diagnosis_report(design, data, result, payload, reports_dir) if report else None
    if html_page:
        from ..reports.diagnosis import write_diagnosis_page

        payload["page"] = str(write_diagnosis_page(design, data, result, payload, reports_dir))
    if save is not None:
        from ..specs.saving import write_calibrated_design

        final = result.final
        saved = write_calibrated_design(design_path, save, {
            "mechanics": final.mechanics, "parameters": final.values, "measurements": str(measurements),
            # the user's loss stays (the ladder's least squares is its own business): a later calibrate compares
            "loss": design.calibration.loss if design.calibration is not None else None, "frame": {"rotation_vector_rad": final.fit.frame.rotation_vector.tolist(),
                                               "translation_mm": final.fit.frame.translation_mm.tolist()},
            "mean_tip_error_mm": final.fit.after.mean_tip_mm if "tip" in final.fit.after.per_marker else None,
        }, {"mechanics": final.mechanics, "effects": [e for e in final.effects]}, command="cannula diagnose --save")
        payload["saved"] = str(saved)
    if json_out:
        emit_json(payload)
        return
    _print(payload, data, report_path)


def _suggest(design, result, count, noise_mm, plan_out, source):
    """Configurations separating the two leading candidates of the last ranking, written as a plan."""
    from ..api import separating_configurations, write_plan_csv
    from ..specs.errors import Problem, SpecError

    ranking = next((r for r in reversed(result.rankings) if len(r) >= 2), None)
    if ranking is None:
        raise SpecError(source, [Problem("--suggest", "the diagnosis compared fewer than two candidates: nothing to separate")])
    sigma = noise_mm if noise_mm is not None else (result.noise_rms_mm / 3**0.5 if result.noise_rms_mm else 1.0)
    found = separating_configurations(design, ranking[0], ranking[1], count, sigma)
    write_plan_csv(plan_out, design, found.rho_mm, found.alpha_deg, found.markers, prefix="suggested")
    return {"between": list(found.models), "plan": str(plan_out), "markers": [m.name for m in found.markers],
            "configurations": [{"rho_mm": r.tolist(), "alpha_deg": a.tolist(), "separation": float(s)}
                               for r, a, s in zip(found.rho_mm, found.alpha_deg, found.separation)],
            "random_separation": found.random_separation,
            "candidates_without_a_solution": found.unsolved,
            "separation_units": "sum over the markers of |difference of the two models' predictions|^2 / sigma^2"}


def _print(payload, data, report_path):
    from rich.table import Table

    out = console()
    noise = f"{payload['noise_rms_mm']:.3g} mm RMS" if payload["noise_rms_mm"] is not None else "unknown"
    out.print(styled(payload['design'], "bold"), f": {payload['configurations']} configurations, {payload['points']} points from "
              f"{payload['measurements']}; noise {noise} ({payload['noise_source']})", sep="")
    from ..reports.diagnosis import candidate_rows, ladder_rows

    for title, (header, rows) in (("ladder", ladder_rows(payload)),
                                  ("first step's candidates, best first", candidate_rows(payload) if payload["ranking"] else ([], []))):
        if not rows:
            continue
        t = Table(title=title)
        for col in header:
            t.add_column(col, overflow="fold")
        for row in rows:
            t.add_row(*[c for c in row])
        out.print(t)
    for f in payload["failed"]:
        out.print(styled("failed", "yellow"), f": {f['effect']}: {f['reason']}", sep="")
    out.print(styled("recommended:", "bold"), " " + (", ".join(payload["recommended"]) or "nothing"), sep="")
    for line in payload["explanations"]:
        out.print(f"  {line}")
    out.print(f"  stopped: {payload['stop_reason']}")
    if payload["unexplained"]:
        out.print(styled("unexplained", "red"), f": the final held-out error is {payload['unexplained_ratio']:.2f} times the noise", sep="")
    out.print(f"{payload['snippet_label']}:")
    out.print(payload["snippet"], highlight=False, soft_wrap=True)  # for copying: never wrapped
    if "saved" in payload:
        out.print(f"saved the design with these effects to {payload['saved']}")
    if "suggestion" in payload:
        s = payload["suggestion"]
        out.print(f"to separate {s['between'][0]} from {s['between'][1]}, measure ({', '.join(s['markers'])}) at:")
        for c in s["configurations"]:
            out.print(f"  rho = {c['rho_mm']} mm, alpha = {c['alpha_deg']} deg: separation {c['separation']:.1f} "
                      f"(a random configuration: {s['random_separation']:.1f})")
        out.print(f"plan written to {s['plan']} (return home between configurations)")
    if report_path is not None:
        out.print(f"report written to {report_path}")
    if payload.get("page"):
        out.print(f"interactive page written to {payload['page']}")
