"""``cannula optimize``: a tube set that meets its requirements for the tubes you will actually get."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from ..specs.design import MAX_OPTIMIZE_SAMPLES
from .common import (check_range, EffectsFromOption, error, DesignArg, JsonFlag, QuietFlag, ReportFlag, ReportsDirOption, SchedulerOption, WorkersOption, console,
                     emit_json, executor_from_options, progress_reporter, set_quiet, user_errors, styled)


def optimize(
    design: DesignArg,
    targets: Annotated[Optional[Path], typer.Option("--targets", help="CSV of targets every tube set must reach: x_mm, y_mm, z_mm, optionally target (a label) and dx, dy, dz. Default: [optimize] targets. Formats: docs/formats.md.")] = None,
    vary: Annotated[Optional[list[str]], typer.Option("--vary", help="A decision variable, path=low:high, e.g. 'tubes[1].sections[0].curvature_per_mm=0.008:0.02' (0-based indices); repeatable. Replaces [optimize] vary.")] = None,
    objective: Annotated[Optional[str], typer.Option("--objective", help="yield (maximise it), strain or length (minimise it with the yield at least --min-yield). Default: [optimize] objective, else yield.")] = None,
    min_yield: Annotated[Optional[float], typer.Option("--min-yield", help="The least yield accepted, 0-1: a strain or length objective keeps the yield above it, and a result below it exits 1. Default: [optimize] min_yield, else 0.9.")] = None,
    samples: Annotated[Optional[int], typer.Option("--samples", help="Tolerance samples of the final yields. Default: [optimize] samples, else 1000.")] = None,
    screen_samples: Annotated[int, typer.Option("--screen-samples", help="Tolerance samples per candidate during the search.")] = 200,
    snap_free: Annotated[Optional[bool], typer.Option("--snap-free/--allow-snaps", help="Require no snap within the joint limits, of the design's own tubes and of every sample. Default: [requirements] snap_free.")] = None,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the tolerance samples and the search.")] = 0,
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
    out: Annotated[Optional[Path], typer.Option("--out", "-o", help="Write the optimised design here (your file with the varied values replaced, comments kept).")] = None,
    json_out: JsonFlag = False,
    report: ReportFlag = False,
    reports_dir: ReportsDirOption = Path("reports"),
    effects_from: EffectsFromOption = None,
    quiet: QuietFlag = False,
) -> None:
    """Robust design optimisation: vary the chosen design values within their bounds so that the share of
    manufactured tube sets (tolerance samples) meeting every requirement, the yield, is as high as possible, or a
    cost is as low as possible with the yield above a floor.

    Requirements for each sample: every target reached within the joint
    limits, no snap within them (when required, with the design's
    min_stability_margin_deg), clearance and strain limits; the design's own
    values must pass every rule of cannula check. Transmission model (eq. 3).
    Exit 1 when the result does not meet the objective (a yield objective
    below --min-yield, a cost objective short of its floor, or a result that
    fails a check rule).
    """
    set_quiet(quiet)
    with user_errors(effects_from, load_effects=True):
        raise typer.Exit(_run(design, targets, vary, objective, min_yield, samples, screen_samples, snap_free, seed, workers,
                              scheduler, out, json_out, report, reports_dir))


def _run(design_path, targets_path, vary, objective, min_yield, samples, screen_samples, snap_free, seed, workers, scheduler,
         out, json_out, report, reports_dir) -> int:
    from .. import api
    from ..reports.optimize import optimize_payload, write_optimize_report
    from ..specs.design import OPTIMIZE_OBJECTIVES
    from ..specs.errors import Problem, SpecError
    from ..specs.loading import load_design
    from ..specs.output import check_output_path, check_reports_dir
    from ..specs.paths import parse_number_list, read_targets_csv
    from ..specs.saving import write_design_with_values

    source = str(design_path)
    design = load_design(design_path)
    spec = design.optimize
    objective = objective or (spec.objective if spec else "yield")
    if objective not in OPTIMIZE_OBJECTIVES:
        raise SpecError(source, [Problem("--objective", f"{objective!r}: expected one of {', '.join(OPTIMIZE_OBJECTIVES)}")])
    min_yield = min_yield if min_yield is not None else (spec.min_yield if spec else 0.9)
    check_range(source, "--min-yield", min_yield, 1e-3, 1.0)
    samples = samples if samples is not None else (spec.samples if spec else 1000)
    check_range(source, "--samples", samples, 20, MAX_OPTIMIZE_SAMPLES)
    check_range(source, "--screen-samples", screen_samples, 20, MAX_OPTIMIZE_SAMPLES)
    names, bounds = None, {}
    if vary:
        names = []
        for text in vary:
            path, sep, rng = text.partition("=")
            if not sep:
                raise SpecError(source, [Problem("--vary", f"{text!r}: expected path=low:high, e.g. tubes[1].transmission_mm=150:260")])
            low_high = parse_number_list(rng.replace(":", ","), "--vary", 2, source, "low:high")
            names.append(path.strip())
            bounds[path.strip()] = tuple(low_high)
    try:
        variables = api.design_variables(design, names, bounds)
    except ValueError as exc:
        raise SpecError(source, [Problem("--vary" if vary else "optimize.vary", str(exc))]) from None
    if not variables:
        raise SpecError(source, [Problem("optimize.vary", "nothing to vary: give [optimize] vary = [...] in the design or --vary path=low:high")])
    if targets_path is None and spec is not None and spec.targets:
        targets_path = Path(design_path).parent / spec.targets
    goals = tuple(read_targets_csv(targets_path)) if targets_path is not None else ()
    if out is not None:
        check_output_path(out, "--out", [design_path] + ([targets_path] if targets_path else []), (".toml",), source)
    if report:
        check_reports_dir(reports_dir, source)
    with executor_from_options(workers, scheduler, source) as executor, progress_reporter("optimize") as tell:
        tell(f"{len(variables)} variables, {len(goals)} targets, {samples} samples")
        result = api.optimize(design, bounds if names is not None else None, targets_path, objective,
                              min_yield, samples, seed, snap_free, screen_samples=screen_samples, executor=executor,
                              progress=tell)
    optimised = api.design_with_values(design, variables, result.best.values) if result.best.feasible else design
    if out is not None and result.best.feasible:
        edits = []
        for v, value in zip(variables, result.best.values):
            location = ("tubes", v.tube, v.name) if v.section is None else ("tubes", v.tube, "sections", v.section, v.name)
            edits.append((location, value))
        write_design_with_values(design_path, out, edits)
    payload = optimize_payload(design, result, out if result.best.feasible else None)
    report_path = write_optimize_report(design, optimised, result, payload, reports_dir) if report else None
    payload["report"] = str(report_path) if report_path else None
    if json_out:
        emit_json(payload)
    else:
        _print_human(payload, report_path)
    best = result.best
    if not best.feasible:
        error("exit 1: the best design found breaks a design rule (see the result)")
        return 1
    if best.yield_share < min_yield:
        error(f"exit 1: the result's yield {best.yield_share:.3f} is below the least accepted, {min_yield:g} "
              f"(--min-yield, [optimize] min_yield, else 0.9)")
        return 1
    return 0


def _print_human(payload, report_path) -> None:
    from rich.table import Table

    out = console()
    out.print(styled(payload['design'], "bold"), f": robust optimisation ({payload['objective_meaning']}), "
              f"transmission model; requirements: {', '.join(payload['requirements'])}", sep="")
    table = Table(title=f"start and optimised design ({payload['samples']} tolerance samples each, seed {payload['seed']})")
    for col in ("", "start", "optimised", "bounds"):
        table.add_column(col, justify="left" if col == "" else "right", overflow="fold")

    def shown(record):
        if not record["feasible"]:
            return "0 (fails a rule)"
        low, high = record["yield_ci95"]
        return f"{record['yield']:.3f} ({low:.3f}-{high:.3f})"

    start, best = payload["start"], payload["optimised"]
    table.add_row("yield (95 % interval)", shown(start), shown(best), "")
    for v in payload["variables"]:
        table.add_row(v["path"], f"{v['start']:.6g}", f"{v['optimised']:.6g}", f"{v['low']:.6g} to {v['high']:.6g}")
    for name, share in best["requirement_pass_share"].items():
        before = start["requirement_pass_share"].get(name)
        table.add_row(f"passes {name}", "-" if before is None else f"{before:.3f}", f"{share:.3f}", "")
    table.add_row("largest share of recoverable strain", f"{start['cost'].get('strain', float('nan')):.3f}",
                  f"{best['cost'].get('strain', float('nan')):.3f}", "")
    table.add_row("sum of tube lengths [mm]", f"{start['cost'].get('length_mm', float('nan')):.1f}",
                  f"{best['cost'].get('length_mm', float('nan')):.1f}", "")
    out.print(table)
    if not start["feasible"]:
        out.print(f"the start fails: {start['reason']}")
    if not best["feasible"]:
        out.print(styled("no candidate passes every check rule", "red"), f": {best['reason'] or ''}", sep="")
    elif not payload["improved"]:
        out.print("no candidate beat the start on the full sample: the start is kept")
    if payload["tolerance_sensitivity"]:
        top = [r for r in payload["tolerance_sensitivity"] if r["gain"] > 0 and r["significant"]][:3]
        if top:
            out.print("to raise the yield, tighten: " + "; ".join(
                f"{r['quantity']} (+{100 * r['gain']:.1f} points if halved, 95 % {100 * r['gain_ci95'][0]:+.1f} to "
                f"{100 * r['gain_ci95'][1]:+.1f})" for r in top))
        else:
            out.print("halving any one tolerance raises the yield by no more than these samples can tell (every "
                      "gain's 95 % interval holds zero); draw more samples (--samples) to tell smaller gains")
    if payload["out"]:
        out.print(f"wrote {payload['out']}")
    if report_path:
        out.print(f"report: {str(report_path)}")
