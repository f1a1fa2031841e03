"""``cannula tolerance``: error propagation from tolerances to parameters and predictions."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import (check_range, EffectsFromOption, DesignArg, JsonFlag, ModelOption, QuietFlag, ReportFlag, ReportsDirOption, SchedulerOption, WorkersOption,
                     console, emit_json, executor_from_options, progress_reporter, resolve_model, set_quiet, user_errors, styled)


def tolerance(
    design: DesignArg,
    samples: Annotated[int, typer.Option("--samples", help="Monte Carlo samples of the parameters (0: first order only).")] = 100_000,
    tip_samples: Annotated[int, typer.Option("--tip-samples", help="Monte Carlo samples through the forward kinematics for the tip spread [mm] (0: skip).")] = 200,
    snap_yield_samples: Annotated[int, typer.Option("--snap-yield", help="Monte Carlo samples for the share of manufactured tube sets that do not snap within the joint limits (0: skip).")] = 0,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Random seed (results are reproducible).")] = 0,
    distribution: Annotated[str, typer.Option("--distribution", help="'paper': a range is +-1 sigma about its middle (Sec. VI-B); 'uniform': a range is a uniform distribution.")] = "paper",
    model: ModelOption = None,
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
    json_out: JsonFlag = False,
    report: ReportFlag = False,
    reports_dir: ReportsDirOption = Path("reports"),
    effects_from: EffectsFromOption = None,
    quiet: QuietFlag = False,
) -> None:
    """Propagate tolerances (eqs. 12-13) to b1 [1/m], b2, beta [1/m], B, the critical overlap [mm], the snap angle [deg] and the tip position [mm]."""
    set_quiet(quiet)
    with user_errors(effects_from, load_effects=True):
        _run(design, samples, tip_samples, seed, distribution, model, json_out, report, reports_dir, snap_yield_samples,
             workers, scheduler)


def _run(design_path, samples, tip_samples, seed, distribution, model, json_out, report, reports_dir, snap_yield_samples=0,
         workers=None, scheduler=None):
    from .. import api
    from ..reports.tolerance import tolerance_payload, write_tolerance_report
    from ..specs.errors import Problem, SpecError
    from ..specs.loading import load_design

    source = str(design_path)
    design = load_design(design_path)
    if report:
        from ..specs.output import check_reports_dir

        check_reports_dir(reports_dir, str(design_path))
    mechanics = resolve_model(model, design, source)
    if distribution not in ("paper", "uniform"):
        raise SpecError(source, [Problem("--distribution", f"{distribution!r}: expected 'paper' or 'uniform'")])
    # bounds by cost: a parameter sample is a few microseconds, a tip sample a forward solve, a snap sample a sweep
    check_range(source, "--samples", samples, 0, 10_000_000)
    check_range(source, "--tip-samples", tip_samples, 0, 100_000)
    check_range(source, "--snap-yield", snap_yield_samples, 0, 2_000)
    result = api.tolerance(design, 0, seed, distribution)
    if result is None:
        raise SpecError(source, [Problem("tolerance", "no quantity in the design carries a tolerance; add tolerance = {...} to tubes, materials or sections")])
    with executor_from_options(workers, scheduler, source) as executor, progress_reporter("tolerance") as tell:
        tell("first order (eq. 13)")
        if samples:
            tell(f"Monte Carlo, {samples} samples")
            result = api.tolerance(design, samples, seed, distribution)  # the first order again beside it: microseconds
        spread = None
        if tip_samples:
            spread = api.tip_spread(result, tip_samples, seed, mechanics, executor=executor,
                                    progress=lambda f: tell(f"tip spread, {tip_samples} samples through the forward kinematics", f))
        yield_result = None
        if snap_yield_samples and len(design.tubes) > 1:
            tell(f"snap yield, {snap_yield_samples} manufactured tube sets")
            yield_result = api.snap_yield(result, snap_yield_samples, seed, executor=executor)
    payload = tolerance_payload(design, result, spread)
    if yield_result is not None:
        payload["snap_yield"] = {
            "samples": yield_result.samples, "snap_free": yield_result.snap_free, "dropped": yield_result.dropped,
            "share": yield_result.share, "ci95": [yield_result.low, yield_result.high],
            "nominal_snap_free": yield_result.nominal_snap_free, "screened": yield_result.screened,
            "meaning": ("share of sampled tube sets that do not snap when each tube pair is rotated from the aligned state "
                        "as far as the alpha limits allow, at the largest curved overlap the rho limits reach (transmission "
                        "model); dropped: samples that cannot exist or cannot reach that configuration"),
        }
    report_path = write_tolerance_report(design, result, payload, reports_dir) if report else None
    if json_out:
        emit_json(payload)
        return
    from rich.table import Table

    out = console()
    out.print(styled(design.name, "bold"), f": {len(result.quantities.items)} toleranced quantities; {payload['convention']}", sep="")
    t = Table(title="Parameters (first order, eq. 13, and Monte Carlo)")
    for col in ("parameter", "nominal", "sigma", "range (first order)", "range (Monte Carlo)", "dominant tolerance"):
        t.add_column(col, justify="left" if col in ("parameter", "dominant tolerance") else "right", overflow="fold")
    for r in result.ranges:
        mc = "-" if r.mc_low != r.mc_low else f"{r.mc_low:.4g} to {r.mc_high:.4g}"
        t.add_row(r.name, f"{r.nominal:.4g}", f"{r.sigma:.3g}", f"{r.low:.4g} to {r.high:.4g}", mc, result.dominant_words(r.name))
    out.print(t)
    if spread is not None:
        for name, v in payload["tip_spread_mm"].items():
            if v["sigma_radial_mm"] is not None:
                out.print(f"tip spread at {name}: RMS {v['sigma_radial_mm']:.2f} mm (1-sigma x, y, z = {', '.join(f'{x:.2f}' for x in v['sigma_xyz_mm'])} mm; "
                          f"{v['samples']} samples, {v['unreachable_samples']} unreachable)")
    if "snap_yield" in payload:
        y = payload["snap_yield"]
        share = "-" if y["share"] != y["share"] else f"{100 * y['share']:.1f} %"
        out.print(f"snap-free within the joint limits: {share} of {y['samples'] - y['dropped']} manufactured tube sets "
                  f"(95 % interval {100 * y['ci95'][0]:.1f}-{100 * y['ci95'][1]:.1f} %; {y['dropped']} samples dropped); "
                  f"nominal design: {'snap-free' if y['nominal_snap_free'] else 'snaps'}")
    if report_path is not None:
        out.print(f"report written to {report_path}")
