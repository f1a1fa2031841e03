"""``cannula path``: a joint path between two configurations that never snaps, or the proof that none does."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from .common import (DesignArg, EffectsFromOption, HtmlFlag, JsonFlag, ModelOption, QuietFlag, ReportFlag, ReportsDirOption,
                     UnitsAsWrittenFlag, check_range, console, emit_json, progress_reporter, resolve_model, set_quiet, styled,
                     user_errors)

EXIT_IMPOSSIBLE = 1  # no safe path exists (proved)
EXIT_NOT_FOUND = 3  # none found, not proved


def path(
    design: DesignArg,
    start: Annotated[str, typer.Option("--from", help="Where the robot is: home, a named configuration of the design, or joint values rho1,alpha1,rho2,alpha2,... [mm, deg] (a configuration file's column order).")] = "home",
    end: Annotated[Optional[str], typer.Option("--to", help="Where it should go: home, a named configuration, or joint values rho1,alpha1,... [mm, deg].")] = None,
    target: Annotated[Optional[str], typer.Option("--target", help="Instead of --to: the tip's target in the base frame [mm], e.g. 40,20,130 (the inverse kinematics' solutions are planned to, the shortest safe path kept).")] = None,
    model: ModelOption = None,
    snap_margin_deg: Annotated[float, typer.Option("--snap-margin-deg", help="The least rotation of any one tube, the others held, from every configuration of the path to a fold [deg].")] = 5.0,
    mm_per_deg: Annotated[float, typer.Option("--mm-per-deg", help="The path length's weight of rotation: one degree counts as this many millimetres of translation (length = sum of sqrt(drho^2 + (w dalpha)^2)).")] = 0.2,
    max_seconds: Annotated[float, typer.Option("--max-seconds", help="CPU time the lattice search may take before it gives up [s].")] = 60.0,
    out: Annotated[Optional[Path], typer.Option("--out", "-o", help="Write the path as a configuration file (fk --configs and simulate follow it; a rig's controller moves straight between its rows).")] = None,
    json_out: JsonFlag = False,
    report: ReportFlag = False,
    html_page: HtmlFlag = False,
    reports_dir: ReportsDirOption = Path("reports"),
    units_as_written: UnitsAsWrittenFlag = False,
    effects_from: EffectsFromOption = None,
    quiet: QuietFlag = False,
) -> None:
    """A joint path from --from to --to (or to a tip --target) inside the joint limits along which the robot
    never snaps and keeps --snap-margin-deg to every fold, followed from the state it is in at --from.

    The straight path when it is safe; else the shortest found, by moving one
    joint group at a time, retracting before turning, or a lattice search
    over joint values and branches. Exit code 0: a safe path (straight or
    planned); 1: none exists within the limits (proved: the proof is printed,
    with the limit that closes the way); 3: none found, which is not a proof,
    or a --target no inverse-kinematics solution reaches.
    """
    set_quiet(quiet)
    with user_errors(effects_from, load_effects=True):
        raise typer.Exit(_run(design, start, end, target, model, snap_margin_deg, mm_per_deg, max_seconds, out, json_out,
                              report, html_page, reports_dir, units_as_written))


def _run(design_path, start, end, target, model, snap_margin_deg, mm_per_deg, max_seconds, out, json_out, report, html_page,
         reports_dir, units_as_written) -> int:
    import numpy as np

    from .. import api
    from ..reports.safe_path import path_payload, waypoint_labels, write_path_page, write_path_report
    from ..specs.errors import Problem, SpecError
    from ..specs.loading import load_design
    from ..specs.output import check_output_path, check_reports_dir, write_text_atomic
    from ..specs.paths import checked_target, configuration_from_text, configurations_csv_text, parse_number_list

    source = str(design_path)
    design = load_design(design_path)
    mechanics = resolve_model(model, design, source)
    if (end is None) == (target is None):
        raise SpecError(source, [Problem("options", "give one of --to or --target")])
    check_range(source, "--snap-margin-deg", snap_margin_deg, 0.0, 90.0, "deg")
    check_range(source, "--mm-per-deg", mm_per_deg, 1e-4, 100.0, "mm per deg")
    check_range(source, "--max-seconds", max_seconds, 0.1, 86400.0, "s")
    start_label, start_values = configuration_from_text(design, start, "--from", source, units_as_written)
    if out is not None:
        check_output_path(out, "--out", [design_path], (".csv",), source)
    if report or html_page:
        check_reports_dir(reports_dir, source)
    point = None
    if target is not None:
        point, _ = checked_target(np.array(parse_number_list(target, "--target", 3, source, "x, y, z in the base frame")),
                                  None, source, "--target", "--direction")
        end_label = "target " + ",".join(f"{v:g}" for v in point)
    else:
        end_label, end_values = configuration_from_text(design, end, "--to", source, units_as_written)
    with progress_reporter("path") as tell:
        answer = api.path(design, (start_values.rho_mm, start_values.alpha_deg),
                          None if point is not None else (end_values.rho_mm, end_values.alpha_deg), point, mechanics,
                          snap_margin_deg, mm_per_deg, max_seconds, tell)
    if answer is None:
        verdict = (f"No inverse-kinematics solution from {start_label} puts the tip at the target "
                   f"({', '.join(f'{v:g}' for v in point)}) mm within the joint limits: there is nothing to plan a path to.")
        if json_out:
            emit_json({"design": design.name, "mechanics": mechanics, "status": "target not reached", "safe": False,
                       "from": {"label": start_label}, "target_mm": [float(v) for v in point], "verdict": verdict})
        else:
            console().print(styled(design.name, "bold"), ": path from ", start_label, " to the tip target: ",
                            styled("target not reached", "red"), sep="")
            console().print(verdict, markup=False, highlight=False)
        return EXIT_NOT_FOUND
    payload = path_payload(design, answer, start_label, end_label)
    if out is not None and answer.path is not None and answer.safe:
        labels = waypoint_labels(payload)
        write_text_atomic(out, configurations_csv_text(len(design.tubes), labels, answer.path.rho_mm, answer.path.alpha_deg))
        payload["path_file"] = str(out)
    if report:
        payload["report"] = str(write_path_report(design, answer, payload, reports_dir))
    if html_page:
        payload["page"] = str(write_path_page(design, answer, payload, reports_dir))
    if json_out:
        emit_json(payload)
    else:
        _print_human(payload, out is not None)
    return {"straight": 0, "found": 0, "impossible": EXIT_IMPOSSIBLE}.get(answer.status, EXIT_NOT_FOUND)


def _print_human(payload: dict, asked_for_file: bool) -> None:
    from rich.table import Table

    from ..reports.safe_path import HEADLINE_HEADER, STATUS_WORDS, headline_rows, waypoint_rows

    out = console()
    colour = "green" if payload["safe"] else "red"
    out.print(styled(payload["design"], "bold"), f": path from {payload['from']['label']} to {payload['to']['label']}, "
              f"{payload['mechanics']} model, margin {payload['snap_margin_deg']:g} deg: ", styled(STATUS_WORDS[payload["status"]], colour), sep="")
    out.print(payload["verdict"], markup=False, highlight=False)
    table = Table(title="the paths (" + payload["metric"]["meaning"] + ")")
    for col in HEADLINE_HEADER:
        table.add_column(col, justify="right" if col != "path" else "left", overflow="fold")
    for row in headline_rows(payload):
        table.add_row(*row)
    out.print(table)
    rows = waypoint_rows(payload)
    if rows and (payload["status"] == "found" or payload["target_mm"] is not None):
        waypoints = Table(title="waypoints (commanded; straight moves between them)")
        for col in ("waypoint", "rho [mm]", "alpha [deg]"):
            waypoints.add_column(col, justify="right")
        for row in rows:
            waypoints.add_row(*row)
        out.print(waypoints)
    if payload.get("path_file"):
        out.print(f"path written to {payload['path_file']}")
    elif asked_for_file:
        out.print("no path file written: there is no safe path to write")
    for key, what in (("report", "report"), ("page", "page")):
        if payload.get(key):
            out.print(f"{what} written to {payload[key]}")
