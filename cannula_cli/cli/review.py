"""``cannula review``: the whole design review in one document."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .bifurcation import SWEEP_STEP_RANGE_DEG
from .common import (check_range, EffectsFromOption, EXIT_CHECK_FAILED, EXIT_INVALID, JsonFlag, ModelOption, QuietFlag, ReportsDirOption, SchedulerOption,
                     WorkersOption, console, emit_json, error, executor_from_options, progress_reporter, resolve_model,
                     set_quiet, user_errors, styled)


def review(
    designs: Annotated[list[Path], typer.Argument(help="Design files (TOML) to review.", show_default=False)],
    model: ModelOption = None,
    workspace_samples: Annotated[int, typer.Option("--workspace-samples", help="Joint values drawn for the workspace plot.")] = 2000,
    monte_carlo: Annotated[int, typer.Option("--monte-carlo", help="Monte Carlo samples for the tolerance ranges (0: first order only).")] = 20_000,
    snap_step: Annotated[float, typer.Option("--snap-step", help="Rotation step of the snap map [deg].")] = 1.0,
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
    json_out: JsonFlag = False,
    page: Annotated[bool, typer.Option("--html", help="Also an interactive page beside the report (review.html: turn the shapes in 3-D, scrub through a snap, hover the snap map); it opens from disk, with no network.")] = False,
    reports_dir: ReportsDirOption = Path("reports"),
    effects_from: EffectsFromOption = None,
    quiet: QuietFlag = False,
) -> None:
    """Write the design review: tube set, workspace, shapes, snapping, tolerances, strain margins and calibration.

    One markdown report with its plots under --reports-dir/<design name>/review.md,
    a summary at the top of what passes and what fails. Exit 0 when every design
    rule passes, 1 when one fails (as `cannula check`), 2 when a file is invalid.
    """
    from .. import api
    from ..api import STAGES, ReviewCounts
    from ..reports.review import write_review, write_review_page
    from ..specs.errors import SpecError
    from ..specs.loading import load_design

    set_quiet(quiet)
    with user_errors(effects_from, load_effects=True):
        pass  # the effects load before any design is read; each design's errors are its own below
    payloads, failed, invalid = [], False, False
    for path in designs:
        try:
            design = load_design(path)
            mechanics = resolve_model(model, design, str(path))
            check_range(str(path), "--workspace-samples", workspace_samples, 1, 100_000)
            check_range(str(path), "--monte-carlo", monte_carlo, 0, 1_000_000)
            from ..specs.output import check_reports_dir

            check_reports_dir(reports_dir, str(path))
            check_range(str(path), "--snap-step", snap_step, *SWEEP_STEP_RANGE_DEG, "deg")
            counts = ReviewCounts(workspace_samples, monte_carlo, snap_step)
            with executor_from_options(workers, scheduler, str(path)) as executor, progress_reporter("review") as tell:
                result = api.review(design, mechanics, counts, path, executor,
                                    lambda stage: tell(f"{design.name}: {stage}", STAGES.index(stage) / len(STAGES)))
            report_path, payload = write_review(result, reports_dir)
            if page:
                payload["page"] = str(write_review_page(result, reports_dir, payload))
        except SpecError as exc:
            for line in exc.lines():
                error(line)
            invalid = True
            continue
        payloads.append(payload)
        failed |= not result.passed
        if not json_out:
            _print(payload, report_path)
    if json_out:
        emit_json({"reviews": payloads, "passed": not failed and not invalid})
    if invalid:
        raise typer.Exit(EXIT_INVALID)
    if failed:
        raise typer.Exit(EXIT_CHECK_FAILED)


def _print(payload, report_path):

    out = console()
    verdict = styled("PASS", "green") if payload["passed"] else styled("FAIL", "red")
    out.print(styled(payload["design"], "bold"), f" ({payload['file']}): ", verdict,
              f", {payload['mechanics']} model, parameters {payload['parameters_source']}", sep="")
    for check in payload["checks"]:
        mark = "pass" if check["passed"] else styled("FAIL", "red")
        out.print("  ", mark, f" {check['rule']}: {check['message']}", sep="")
    if payload["critical_overlap_words"] is not None:
        out.print(f"  critical overlap {payload['critical_overlap_words']}; snap-free within the joint limits: "
                  f"{ {True: 'yes', False: 'no', None: '-'}[payload['snap_free_within_limits']] }")
    for c in payload["calibration"]:
        out.print(f"  calibration on {c['measurements']}: mean tip error {c['before_mean_tip_error_mm']:.2f} -> {c['after_mean_tip_error_mm']:.2f} mm")
    out.print(f"  review written to {report_path}")
    if payload.get("page"):
        out.print(f"  interactive page written to {payload['page']}")
