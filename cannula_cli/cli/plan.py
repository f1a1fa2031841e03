"""``cannula plan``: the configurations to measure before any measurement exists."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from .calibrate import NOISE_MM_RANGE
from .common import (check_range, EffectsFromOption, error, DesignArg, JsonFlag, QuietFlag, console, emit_json, markers_option, progress_reporter,
                     set_quiet, user_errors, styled)


def plan(
    design: DesignArg,
    effects: Annotated[str, typer.Option("--effects", help="Effects whose parameters the measurements must identify, comma-separated.")],
    budget: Annotated[int, typer.Option("--budget", help="Number of configurations to measure.")] = 10,
    noise_mm: Annotated[float, typer.Option("--noise-mm", help="Expected measurement noise per coordinate [mm].")] = 0.5,
    candidates: Annotated[int, typer.Option("--candidates", help="Configurations drawn inside the joint limits to choose from.")] = 200,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the candidate draw.")] = 0,
    out: Annotated[Path, typer.Option("--out", "-o", help="The measurement plan (CSV, the measurement format without positions).")] = Path("measurement_plan.csv"),
    markers: Annotated[Optional[str], typer.Option("--markers", help="Markers the rig measures at every configuration, comma-separated: tip, end<i>, s=<mm>. Default: the tip and every tube's end.")] = None,
    revisits: Annotated[int, typer.Option("--revisits", help="Planned configurations to measure again at the end, each from home and from beyond it (every joint that moved overshoots and turns back): the rig's repeatability and its hysteresis, the floor diagnose judges the model against.")] = 0,
    snap_margin_deg: Annotated[float, typer.Option("--snap-margin-deg", help="The least rotation of any one tube from a planned configuration to a fold [deg]; configurations nearer, or whose straight path from home or back snaps, are not planned.")] = 5.0,
    json_out: JsonFlag = False,
    effects_from: EffectsFromOption = None,
    quiet: QuietFlag = False,
) -> None:
    """Choose the configurations that best identify the listed effects' parameters (D-optimal, frame marginalised)."""
    set_quiet(quiet)
    with user_errors(effects_from, load_effects=True):
        _run(design, effects, budget, noise_mm, candidates, seed, out, json_out, markers, snap_margin_deg, revisits)


def _run(design_path, effects, budget, noise_mm, candidates, seed, out, json_out, markers=None, snap_margin_deg=5.0,
         revisits=0):
    import math

    from ..api import EFFECTS
    from .. import api
    from ..api import write_plan_csv
    from ..specs.errors import Problem, SpecError
    from ..specs.loading import load_design

    source = str(design_path)
    design = load_design(design_path)
    names = [e.strip() for e in effects.split(",") if e.strip()]
    unknown = [e for e in names if e not in EFFECTS]
    if unknown or not names:
        raise SpecError(source, [Problem("--effects", f"{effects!r}: expected some of {', '.join(EFFECTS)}")])
    check_range(source, "--budget", budget, 1, 200)
    check_range(source, "--candidates", candidates, 10, 5000)
    check_range(source, "--noise-mm", noise_mm, *NOISE_MM_RANGE, "mm")
    check_range(source, "--snap-margin-deg", snap_margin_deg, 0.0, 90.0, "deg")
    check_range(source, "--revisits", revisits, 0, budget)
    chosen_markers = None if markers is None else markers_option(markers, len(design.tubes), source, tool=False)
    from ..specs.output import check_output_path

    check_output_path(out, "--out", [design_path], (".csv",), source)
    try:
        with progress_reporter("plan") as tell:
            tell(f"linearising the model at {candidates} candidate configurations, choosing {budget}")
            result = api.plan(design, names, budget, noise_mm, candidates, seed,
                              None if chosen_markers is None else [m.name for m in chosen_markers], snap_margin_deg,
                              revisits)
    except ValueError as exc:
        where = "--candidates" if "drawn configurations" in str(exc) else "--effects"
        raise SpecError(source, [Problem(where, str(exc))]) from None
    write_plan_csv(out, design, result.rho_mm, result.alpha_deg, result.markers, revisits=result.revisits,
                   routes=result.routes)
    again = result.revisits
    payload = {
        "design": design.name, "effects": names, "parameters": result.names, "budget": budget,
        "configurations": [{"rho_mm": r.tolist(), "alpha_deg": a.tolist(), "snap_margin_deg": float(m),
                            "route": None if w is None else {"there": w[0].tolist(), "back": w[1].tolist()}}
                           for r, a, m, w in zip(result.rho_mm, result.alpha_deg, result.margin_deg,
                                                 result.routes or [None] * len(result.rho_mm))],
        "route_meaning": ("a configuration whose straight path from home or back snaps, reached and left by a safe "
                          "route instead (one joint group at a time, or retracting first; rows 'there' and 'back' "
                          "are [rho1, ..., alpha1, ...] in mm and deg, written as waypoint rows of the plan)"),
        "snap_margin_deg": snap_margin_deg,
        "planned": len(result.rho_mm),
        "left_out": {"outside_joint_space": result.candidates.outside_joint_space,
                     "snap_on_the_way": result.candidates.snapping - result.candidates.routed,
                     "near_a_fold": result.candidates.near_a_fold, "drawn": candidates},
        "routed_candidates": result.candidates.routed,
        "routed_planned": len(result.routed),
        "markers": [m.name for m in result.markers],
        "criterion": result.criterion, "random_criterion": result.random_criterion,
        "criterion_description": "log det of the effects' Fisher information with the measurement frame marginalised",
        "expected_std": result.expected_std, "not_identifiable": result.not_identifiable, "plan": str(out),
        "revisits": [] if again is None else [
            {"config": f"plan_{k + 1}", "again": f"plan_{k + 1}_again", "from_beyond": f"plan_{k + 1}_from_beyond",
             "beyond_rho_mm": r.tolist(), "beyond_alpha_deg": a.tolist()}
            for k, r, a in zip(again.index.tolist(), again.beyond_rho_mm, again.beyond_alpha_deg)],
        "revisits_passed_over": 0 if again is None else again.passed_over,
    }
    if payload["planned"] < budget:
        error(f"warning: {source}: only {payload['planned']} of the {candidates} drawn configurations could be planned, "
              f"fewer than --budget {budget}; draw more (--candidates) or widen the joint limits")
    if again is not None and len(again.index) < revisits:
        error(f"warning: {source}: only {len(again.index)} of the planned configurations can be revisited from beyond "
              f"(fewer than --revisits {revisits}): for {again.passed_over} the way there leaves the joint space or snaps")
    if json_out:
        emit_json(payload)
        return

    c = console()
    planned = payload["planned"]
    c.print(styled(design.name, "bold"), f": {planned} configurations for {', '.join(names)} (markers {', '.join(payload['markers'])}, noise {noise_mm:g} mm)", sep="")
    left = payload["left_out"]
    c.print(f"chosen among the drawn configurations reached from home and back without a snap and at least "
            f"{snap_margin_deg:g} deg from a fold ({payload['routed_candidates']} whose straight path snaps kept with a "
            f"safe route instead, {left['snap_on_the_way']} left out for a snap on the way with none found, "
            f"{left['near_a_fold']} for a fold nearer, {left['outside_joint_space']} outside the joint space)")
    for k, conf in enumerate(payload["configurations"]):
        margin = "no fold within a turn" if not math.isfinite(conf["snap_margin_deg"]) else f"{conf['snap_margin_deg']:.1f} deg to a fold"
        route = "" if conf["route"] is None else (f"; by a safe route of {len(conf['route']['there'])} waypoint(s) there "
                                                  f"and {len(conf['route']['back'])} back: the straight path snaps")
        c.print(f"  {k + 1}: rho = {conf['rho_mm']} mm, alpha = {conf['alpha_deg']} deg ({margin}{route})")
    c.print(f"criterion (log det, frame marginalised): {result.criterion:.2f}; the same number of random configurations: {result.random_criterion:.2f}")
    for name, std in result.expected_std.items():
        if std is None:
            c.print(f"  {name}: not identifiable ({result.not_identifiable[name]})")
        else:
            c.print(f"  expected standard error of {name}: {std:.3g}")
    if payload["revisits"]:
        c.print("revisited at the end, each from home and from beyond it (the rig's repeatability and hysteresis): "
                + ", ".join(r["config"] for r in payload["revisits"])
                + (f" ({again.passed_over} planned configurations passed over: the way from beyond leaves the joint "
                   "space or snaps)" if again.passed_over else ""))
    c.print(f"plan written to {out} (return home between configurations)")
