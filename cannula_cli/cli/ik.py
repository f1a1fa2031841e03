"""``cannula ik``: joint values that put the tip at a target, and whether the robot gets there without snapping."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from .common import (check_range, EffectsFromOption, DesignArg, JsonFlag, ModelOption, QuietFlag, ReportFlag, ReportsDirOption, console, emit_json, progress_reporter,
                     resolve_model, set_quiet, user_errors, styled)


def ik(
    design: DesignArg,
    target: Annotated[Optional[str], typer.Option("--target", help="The tip's target in the base frame [mm], e.g. 40,20,130.")] = None,
    targets: Annotated[Optional[Path], typer.Option("--targets", help="CSV of targets: x_mm, y_mm, z_mm, optionally target (a label) and dx, dy, dz (an approach direction). Formats: docs/formats.md.")] = None,
    direction: Annotated[Optional[str], typer.Option("--direction", help="The direction the tip should point (its z axis), e.g. 0,0,1; with --target.")] = None,
    start: Annotated[str, typer.Option("--from", help="The configuration the robot is in: home or a named configuration of the design.")] = "home",
    model: ModelOption = None,
    starts: Annotated[int, typer.Option("--starts", help="Random starts inside the joint limits, besides --from.")] = 8,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the random starts.")] = 0,
    tolerance_mm: Annotated[float, typer.Option("--tolerance-mm", help="How close the tip must come to count as reached [mm].")] = 0.01,
    snap_margin_deg: Annotated[float, typer.Option("--snap-margin-deg", help="For a solution reached only through a snap: the margin to every fold the safe path to it keeps [deg] (as cannula path).")] = 5.0,
    out: Annotated[Optional[Path], typer.Option("--out", "-o", help="Write the best solution of each reached target as a configuration file (fk --configs reads it).")] = None,
    json_out: JsonFlag = False,
    report: ReportFlag = False,
    reports_dir: ReportsDirOption = Path("reports"),
    effects_from: EffectsFromOption = None,
    quiet: QuietFlag = False,
) -> None:
    """Inverse kinematics: joint values inside the limits that put the tip at a target (damped least squares
    from several starts).

    Lists the distinct solutions with their snap margins, and says for each
    whether the robot, moved from --from along a straight joint path, gets
    there without snapping (reachable), only through a snap, or ends on
    another equilibrium; for one reached only through a snap, the safe path
    to it (as cannula path plans it), or why there is none. A target no
    solution reaches gets the nearest point found and its distance, and the
    exit code is 1.
    """
    set_quiet(quiet)
    with user_errors(effects_from, load_effects=True):
        raise typer.Exit(_run(design, target, targets, direction, start, model, starts, seed, tolerance_mm, out, json_out,
                              report, reports_dir, snap_margin_deg))


def _run(design_path, target, targets_path, direction, start, model, starts, seed, tolerance_mm, out, json_out,
         report, reports_dir, snap_margin_deg=5.0) -> int:

    import numpy as np

    from .. import api
    from ..reports.ik import ik_payload, write_ik_report
    from ..specs.errors import Problem, SpecError
    from ..specs.loading import load_design
    from ..specs.output import check_output_path, check_reports_dir, write_text_atomic
    from ..specs.paths import Target, checked_target, configurations_csv_text, parse_number_list, read_targets_csv

    source = str(design_path)
    design = load_design(design_path)
    mechanics = resolve_model(model, design, source)
    if (target is None) == (targets_path is None):
        raise SpecError(source, [Problem("options", "give one of --target or --targets")])
    if direction is not None and target is None:
        raise SpecError(source, [Problem("--direction", "goes with --target; a --targets file gives directions in dx, dy, dz")])
    check_range(source, "--starts", starts, 0, 100)
    check_range(source, "--tolerance-mm", tolerance_mm, 1e-4, 100.0, "mm")
    names = ["home"] + list(design.joints.configurations)
    if start not in names:
        raise SpecError(source, [Problem("--from", f"{start!r} is not a configuration of the design; expected one of {names}")])
    if out is not None:
        check_output_path(out, "--out", [design_path] + ([targets_path] if targets_path else []), (".csv",), source)
    if report:
        check_reports_dir(reports_dir, source)
    if targets_path is not None:
        goals = read_targets_csv(targets_path)
    else:
        point = np.array(parse_number_list(target, "--target", 3, source, "x, y, z in the base frame"))
        unit = None
        if direction is not None:
            unit = np.array(parse_number_list(direction, "--direction", 3, source, "dx, dy, dz in the base frame"))
        point, unit = checked_target(point, unit, source, "--target", "--direction")
        goals = [Target("target", point, unit)]
    check_range(source, "--snap-margin-deg", snap_margin_deg, 0.0, 90.0, "deg")
    results = []
    with progress_reporter("ik") as tell:
        for k, goal in enumerate(goals):
            tell(f"target {k + 1} of {len(goals)} ({goal.label})", k / len(goals))
            results.append((goal, api.ik(design, goal.point_mm, goal.direction, start, mechanics, starts, seed, tolerance_mm,
                                         safe_paths=True, snap_margin_deg=snap_margin_deg)))
    payload = ik_payload(design, start, results)
    if out is not None:
        reached = [(goal, r.solutions[0]) for goal, r in results if r.reached]
        write_text_atomic(out, configurations_csv_text(len(design.tubes), [g.label for g, _ in reached],
                                                       [s.rho_mm for _, s in reached], [s.alpha_deg for _, s in reached]))
        payload["configurations_file"] = str(out)
    report_path = write_ik_report(design, payload, reports_dir) if report else None
    if json_out:
        emit_json(payload)
    else:
        _print_human(payload, report_path)
    return 0 if all(r.reached for _, r in results) else 1


def _print_human(payload, report_path) -> None:
    from rich.table import Table

    from ..reports.ik import safe_path_words

    out = console()
    out.print(styled(payload['design'], "bold"), f": inverse kinematics, {payload['mechanics']} model, "
              f"from {payload['from']}", sep="")
    for t in payload["targets"]:
        where = ", ".join(f"{v:.3f}" for v in t["target_mm"])
        out.print("\n", styled(t['label'], "bold"), f": tip to ({where}) mm"
                  + ("" if t["direction"] is None else f", pointing ({', '.join(f'{v:.3f}' for v in t['direction'])})"), sep="")
        if not t["reached"]:
            near = t["nearest"]
            out.print(styled("not reached", "red"), f": the nearest tip found is ({', '.join(f'{v:.2f}' for v in near['tip_mm'])}) mm, "
                      f"{near['error_mm']:.3f} mm away, at rho = {_fmt(near['rho_mm'])} mm, alpha = {_fmt(near['alpha_deg'])} deg", sep="")
            continue
        table = Table(title=f"{len(t['solutions'])} distinct solution(s), best first; margin: one tube's rotation to the next "
                            "fold (none: not within a turn)")
        for col in ("rho [mm]", "alpha [deg]", "error [mm]", "margin [deg]", "path from the start"):
            if col.startswith("path"):
                table.add_column(col, min_width=14, overflow="fold")
            else:
                table.add_column(col, justify="right", overflow="fold")
        for s in t["solutions"]:
            margin = "none" if s["margin_deg"] is None else f"{s['margin_deg']:.1f}"
            path = s["path"] + (f" ({s['path_snaps']})" if s["path_snaps"] > 1 else "") + safe_path_words(s["safe_path"])
            table.add_row(_fmt(s["rho_mm"]), _fmt(s["alpha_deg"]), f"{s['error_mm']:.2g}", margin, path)
        out.print(table)
    if payload.get("configurations_file"):
        out.print(f"configurations written to {payload['configurations_file']}")
    if report_path is not None:
        out.print(f"report written to {report_path}")


def _fmt(values) -> str:
    return "(" + ", ".join(f"{v:.2f}" for v in values) + ")"
