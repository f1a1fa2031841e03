"""``cannula bifurcation``: where a tube set snaps, and beta fitted to observed snaps."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Optional

import typer

from .common import (HtmlFlag, EffectsFromOption, DesignArg, JsonFlag, ModelOption, QuietFlag, ReportFlag, ReportsDirOption, check_range, console, emit_json,
                     progress_reporter, resolve_model, set_quiet, styled, user_errors)


SWEEP_STEP_RANGE_DEG = (0.01, 10.0)
# swept waypoints (overlaps x steps up and back) a sweep may take: eq. (3)'s batch solves some 10^6 a second,
# the rod model some 2,000
MAX_SWEEP_WAYPOINTS = {"transmission": 20_000_000, "distributed": 100_000}


def bifurcation(
    design: DesignArg,
    sweep: Annotated[bool, typer.Option("--sweep", help="Sweep rotations over a range of curved overlaps and map the snaps.")] = False,
    fit: Annotated[Optional[Path], typer.Option("--fit", help="Fit beta to observed snaps (CSV: l2_mm, alpha2_snap_deg, optional rho1_mm, rho2_mm, alpha1_deg; docs/formats.md).")] = None,
    overlap: Annotated[Optional[str], typer.Option("--overlap", help="Curved overlaps START:STOP:STEP [mm], inclusive. Default: what the rotated tube's translation limits give, in 1 mm steps.")] = None,
    rotate: Annotated[Optional[int], typer.Option("--rotate", help="Tube rotated (1 = outermost). Default: the innermost.")] = None,
    against: Annotated[int, typer.Option("--against", help="Tube it is rotated against (held at its home rotation).")] = 1,
    step_deg: Annotated[float, typer.Option("--step", help="Rotation step of the sweep [deg].")] = 1.0,
    max_deg: Annotated[float, typer.Option("--max-angle", help="Largest relative rotation of the sweep [deg]; it goes up to it and back to 0.")] = 360.0,
    landscapes: Annotated[str, typer.Option("--landscapes", help="Relative rotations [deg] at which the report draws energy landscapes.")] = "120,160,180,240",
    model: ModelOption = None,
    json_out: JsonFlag = False,
    report: ReportFlag = False,
    html_page: HtmlFlag = False,
    reports_dir: ReportsDirOption = Path("reports"),
    effects_from: EffectsFromOption = None,
    quiet: QuietFlag = False,
) -> None:
    """Snapping (Sec. V-A): the input rotation at which the wound-up equilibrium disappears.

    --sweep rotates one tube relative to another from 0 up to --max-angle and
    back down, for each curved overlap, following the equilibrium the robot
    sits in by continuation (never re-solving from scratch), and records each
    snap: its angle going up and coming back (hysteresis), the energy released
    [mJ] and the tip jump [mm]. For two tubes the corrected closed form (eq.
    11) and the critical overlap -1/beta are shown beside it. --fit fits beta
    [1/m] to observed snap angles with a 95 % interval.
    """
    set_quiet(quiet)
    with user_errors(effects_from, load_effects=True):
        _run(design, sweep, fit, overlap, rotate, against, step_deg, max_deg, landscapes, model, json_out, report, reports_dir,
             html_page)


def parse_range(text: str, source: str) -> list[float]:
    from ..specs.errors import Problem, SpecError

    parts = text.split(":")
    try:
        start, stop, step = (float(p) for p in parts)
    except ValueError:
        raise SpecError(source, [Problem("--overlap", f"{text!r} is not START:STOP:STEP in mm, e.g. 20:90:1")]) from None
    if not all(math.isfinite(v) for v in (start, stop, step)):
        raise SpecError(source, [Problem("--overlap", f"{text!r}: START, STOP and STEP must be finite numbers of mm")])
    if step <= 0 or stop < start or start <= 0:
        raise SpecError(source, [Problem("--overlap", f"{text!r}: expected 0 < START <= STOP and STEP > 0")])
    count = int(round((stop - start) / step)) + 1
    if count > 2000:
        raise SpecError(source, [Problem("--overlap", f"{text!r} asks for {count} overlaps; at most 2000")])
    return [start + i * step for i in range(count)]


def _run(design_path, sweep, fit_path, overlap, rotate, against, step_deg, max_deg, landscapes, model, json_out, report, reports_dir,
         html_page=False):
    from .. import api
    from ..reports.bifurcation import comparison_payload, fit_payload, snap_map_payload, write_bifurcation_report
    from ..specs.errors import Problem, SpecError
    from ..specs.loading import load_design
    from ..specs.observations import read_snap_observations
    from ..specs.paths import parse_number_list

    source = str(design_path)
    design = load_design(design_path)
    if report or html_page:
        from ..specs.output import check_reports_dir

        check_reports_dir(reports_dir, str(design_path))
    n = len(design.tubes)
    mechanics = resolve_model(model, design, source)
    if mechanics == "rigid":
        raise SpecError(source, [Problem("--model", "the rigid (torsionless) model never snaps: tube angles equal the inputs (Sec. VI-E); use --model transmission")])
    if not sweep and fit_path is None:
        raise SpecError(source, [Problem("options", "give --sweep, --fit observed.csv, or both")])
    r = (rotate if rotate is not None else n) - 1
    a = against - 1
    for name, value in (("--rotate", r), ("--against", a)):
        if not 0 <= value < n:
            raise SpecError(source, [Problem(name, f"{value + 1} is not a tube of this design; expected 1..{n}")])
    if r == a:
        raise SpecError(source, [Problem("--rotate", f"tube {r + 1} cannot be rotated against itself")])
    check_range(source, "--step", step_deg, *SWEEP_STEP_RANGE_DEG, "deg")
    check_range(source, "--max-angle", max_deg, 1.0, 1080.0, "deg")
    landscape_degs = parse_number_list(landscapes, "--landscapes", len(landscapes.split(",")), source, "relative rotations")

    payload: dict = {"design": design.name, "mechanics": mechanics}
    snap_map = None
    if sweep:
        overlaps = parse_range(overlap, source) if overlap else None
        swept = overlaps if overlaps is not None else api.overlaps(design, r, a)
        if not swept:
            low, high = design.joints.limits.rho_mm[r] if design.joints.limits.rho_mm else (0.0, design.tubes[r].transmission_mm)
            raise SpecError(source, [Problem("--overlap", (
                f"translating tube {r + 1} ({design.tubes[r].name}) over its limits [{low:g}, {high:g}] mm gives no curved overlap "
                f"with tube {a + 1} ({design.tubes[a].name}); give --overlap START:STOP:STEP or another --rotate/--against"))])
        waypoints = len(swept) * 2 * math.ceil(max_deg / step_deg)
        if waypoints > MAX_SWEEP_WAYPOINTS[mechanics]:
            raise SpecError(source, [Problem("--step", (
                f"{len(swept)} overlaps swept to {max_deg:g} deg and back in {step_deg:g} deg steps are {waypoints:,} solves; "
                f"at most {MAX_SWEEP_WAYPOINTS[mechanics]:,} under the {mechanics} model: a coarser --step, a smaller "
                "--max-angle or fewer overlaps (--overlap START:STOP:STEP)"))])
        with progress_reporter("bifurcation") as tell:
            snap_map = api.snap_map(design, r, a, step_deg, max_deg, mechanics, overlaps,
                                    progress=lambda f: tell("sweeping the overlaps", f))
        payload.update(snap_map_payload(design, snap_map))
        if mechanics == "distributed":
            # the same sweep under eq. (3), side by side: what the curved sections' twist changes
            lumped = api.snap_map(design, r, a, step_deg, max_deg, "transmission", overlaps)
            payload["comparison"] = comparison_payload(snap_map, lumped)
    fit = None
    fit_info = None
    if fit_path is not None:
        if n != 2:
            raise SpecError(source, [Problem("--fit", f"the closed form (eq. 11) is for 2 tubes; this design has {n}")])
        observations = read_snap_observations(fit_path)
        fit = api.beta_fit(observations)
        fit_info = fit_payload(fit, expected_beta_range(design))
        payload["fit"] = fit_info
    report_path = None
    if report:
        report_path = write_bifurcation_report(design, snap_map, payload, fit, fit_info, reports_dir, landscape_degs, fit_path)
    if html_page:
        from ..reports.bifurcation import write_bifurcation_page

        payload["page"] = str(write_bifurcation_page(design, snap_map, payload, reports_dir, fit, fit_info, fit_path))
    if json_out:
        emit_json(payload)
        return
    _print_human(payload, report_path)


def expected_beta_range(design):
    """First-order beta range from the design's tolerances, if the tolerance analysis applies."""
    from .. import api

    result = api.tolerance(design)
    if result is None:
        return None
    beta = result.parameter("beta_per_m")
    return beta.low, beta.high


def _print_human(payload, report_path):
    from rich.table import Table

    out = console()
    if "map" in payload:
        out.print(styled(payload['design'], "bold"), f": {payload['rotate']} rotated against {payload['against']}, 0 -> {payload['max_relative_deg']:g} -> 0 deg", sep="")
        if payload["beta_per_m"] is not None:
            out.print(f"closed form: b1 = {payload['b1_per_m']:.3f} 1/m, b2 = {payload['b2']:.3f}, beta = {payload['beta_per_m']:.3f} 1/m; "
                      f"critical overlap {payload['critical_overlap_mm']:.2f} mm")
        out.print(f"critical overlap {payload['critical_overlap_words']}")
        t = Table(title="Snap map")
        for col in ("l2 [mm]", "snap up [deg]", "closed form [deg]", "return [deg]", "released [mJ]", "tip jump [mm]"):
            t.add_column(col, justify="right", overflow="fold")
        fmt = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
        for e in payload["map"]:
            t.add_row(f"{e['l2_mm']:.1f}", fmt(e["snap_alpha_deg"]), fmt(e["closed_form_snap_alpha_deg"]), fmt(e["return_alpha_deg"]),
                      f"{e['energy_released_mJ']:.3g}", f"{e['tip_jump_mm']:.2f}")
        out.print(t)
        for s in payload["skipped"]:
            out.print(f"skipped l2 = {s['l2_mm']:g} mm: {s['reason']}")
    if "fit" in payload:
        f = payload["fit"]
        out.print(f"fitted beta = {f['beta_per_m']:.2f} +- {f['ci95_per_m']:.2f} 1/m (95 %), critical overlap {f['critical_overlap_mm']:.2f} mm, "
                  f"RMS residual {f['rms_residual_deg']:.2f} deg")
        t = Table(title="Residuals")
        for col in ("l2 [mm]", "observed [deg]", "residual [deg]"):
            t.add_column(col, justify="right", overflow="fold")
        for p in f["points"]:
            t.add_row(f"{p['l2_mm']:.1f}", f"{p['observed_deg']:.1f}", f"{p['residual_deg']:+.2f}")
        out.print(t)
        if "expected_range_per_m" in f:
            low, high = f["expected_range_per_m"]
            out.print(f"tolerances predict beta in [{low:.2f}, {high:.2f}] 1/m: fit {'inside' if f['inside_expected_range'] else 'OUTSIDE'} it")
    if report_path is not None:
        out.print(f"report written to {report_path}")
    if payload.get("page"):
        out.print(f"interactive page written to {payload['page']}")
