"""``cannula compare``: one measurement file under several designs, to watch the error fall."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from .common import (UnitsAsWrittenFlag, EffectsFromOption, JsonFlag, QuietFlag, ReportsDirOption, console, emit_json,
                     progress_reporter, set_quiet, user_errors)


def compare(
    measurements: Annotated[Path, typer.Argument(help="Measurement file (CSV, long format; docs/formats.md).", show_default=False)],
    designs: Annotated[list[Path], typer.Argument(help="Design files, in the order the loop made them (the design, then each with more effects or a saved calibration).", show_default=False)],
    noise_mm: Annotated[Optional[float], typer.Option("--noise-mm", help="Measurement noise per coordinate [mm]. Default: estimated from repeated frames.")] = None,
    folds: Annotated[int, typer.Option("--folds", min=2, max=50, help="Folds of whole configurations for the held-out errors.")] = 5,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the fold assignment.")] = 0,
    json_out: JsonFlag = False,
    report: Annotated[bool, typer.Option("--report", help="Write a markdown report (with its plots) under --reports-dir/compare_<measurement file name>/.")] = False,
    reports_dir: ReportsDirOption = Path("reports"),
    units_as_written: UnitsAsWrittenFlag = False,
    effects_from: EffectsFromOption = None,
    quiet: QuietFlag = False,
) -> None:
    """Fit each design to the same measurements as calibrate would and cross-validate it as diagnose does: training
    and held-out errors per model, per configuration and per marker, beside the noise."""
    set_quiet(quiet)
    with user_errors(effects_from, load_effects=True):
        _run(measurements, designs, noise_mm, folds, seed, json_out, report, reports_dir, units_as_written)


def _run(measurements, designs, noise_mm, folds, seed, json_out, report, reports_dir, units_as_written):
    from rich.table import Table

    from .. import api
    from ..reports.compare import compare_payload, write_compare_report
    from ..specs.output import check_reports_dir
    from .calibrate import check_noise_options, report_rows

    source = str(measurements)
    check_noise_options(noise_mm, None, source)
    if report:
        check_reports_dir(reports_dir, source)
    with progress_reporter("compare") as tell:
        result = api.compare(measurements, designs, noise_mm, folds, seed, units_as_written, progress=tell)
    report_rows(result.data)
    payload = compare_payload(result)
    report_path = write_compare_report(result, payload, reports_dir) if report else None
    if json_out:
        emit_json(payload)
        return
    out = console()
    noise = f"{payload['noise_rms_mm']:.3g} mm RMS" if payload["noise_rms_mm"] is not None else "unknown"
    out.print(f"{source}: {payload['configurations']} configurations, {payload['points']} points; noise {noise} "
              f"({payload['noise_source']})")
    t = Table(title="the same measurements under each design (RMS point errors)")
    for col in ("design", "effects", "train RMS [mm]", "held-out RMS [mm]", "held-out / noise"):
        t.add_column(col, overflow="fold")
    for m in payload["models"]:
        ratio = f"{m['heldout_over_noise']:.2f}" if m["heldout_over_noise"] is not None else "-"
        t.add_row(m["label"], ", ".join(m["effects"]) or "-", f"{m['train_error_mm']:.3f}",
                  f"{m['heldout_error_mm']:.3f}", ratio)
    out.print(t)
    if report_path is not None:
        out.print(f"report written to {report_path}")
