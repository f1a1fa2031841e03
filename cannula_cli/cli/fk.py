"""``cannula fk``: links, arc parameters, tube angles, shape and tip pose."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from .common import (HtmlFlag, UnitsAsWrittenFlag, EffectsFromOption, DesignArg, GravityOption, JsonFlag, ModelOption, QuietFlag, ReportFlag, ReportsDirOption, TipForceOption,
                     TipMomentOption, console, emit_json, loads_from, resolve_model, set_quiet, user_errors, styled)


def fk(
    design: DesignArg,
    rho: Annotated[Optional[str], typer.Option("--rho", help="Target translations, one per tube, outermost first [mm], e.g. 30,40.")] = None,
    alpha: Annotated[Optional[str], typer.Option("--alpha", help="Target rotations, one per tube [deg], e.g. 0,120.")] = None,
    config: Annotated[Optional[str], typer.Option("--config", help="A named configuration of the design ([joints.configurations]).")] = None,
    configs: Annotated[Optional[Path], typer.Option("--configs", help="CSV of configurations (columns config, rho1_mm, alpha1_deg, ...), followed in row order; a measurement or plan file works too (its joint columns are read, one visit per configuration). Formats: docs/formats.md.")] = None,
    model: ModelOption = None,
    gravity: GravityOption = None,
    tip_force: TipForceOption = None,
    tip_moment: TipMomentOption = None,
    json_out: JsonFlag = False,
    plot: Annotated[Optional[Path], typer.Option("--plot", help="Write the 3-D shape to this PNG.")] = None,
    csv_out: Annotated[Optional[Path], typer.Option("--csv", help="Write the predictions at every configuration of the path in the measurement format (base frame, with orientations), to set beside measured data.")] = None,
    markers: Annotated[str, typer.Option("--markers", help="Markers --csv writes, comma-separated: tip, end<i>, s=<mm>.")] = "tip",
    jacobian: Annotated[bool, typer.Option("--jacobian", help="Also the tip's Jacobian (mm and deg per mm and deg of each joint), its manipulability and condition number.")] = False,
    jacobian_marker: Annotated[str, typer.Option("--jacobian-marker", help="The point --jacobian differentiates: tip, end<i> or s=<mm>.")] = "tip",
    stability: Annotated[bool, typer.Option("--stability/--no-stability", help="How far each shown configuration is from a snap: each tube's rotation to the next fold.")] = True,
    report: ReportFlag = False,
    html_page: HtmlFlag = False,
    reports_dir: ReportsDirOption = Path("reports"),
    units_as_written: UnitsAsWrittenFlag = False,
    effects_from: EffectsFromOption = None,
    quiet: QuietFlag = False,
) -> None:
    """Forward kinematics of a tube set: links (eq. 1), arcs (eq. 2), tube angles (eq. 3), pose (eq. 4).

    Without a target, solves the design's home configuration. A target
    (--rho/--alpha, --config) is reached from home along a straight line in
    joint space; --configs visits each row in order. The transmission model
    follows the path by continuation, so the robot stays in the local energy
    minimum it came from (and the snaps on the way are reported). With
    --model distributed every tube twists along its length (Cosserat rods);
    loads (--gravity, --tip-force, --tip-moment) are solved with the rod model
    under any mechanics model. Each shown configuration says how far it is
    from a snap (the rotation each tube can make, the others held, before its
    branch ends); --jacobian adds the differential kinematics.
    """
    set_quiet(quiet)
    with user_errors(effects_from, load_effects=True):
        _run(design, rho, alpha, config, configs, model, gravity, tip_force, tip_moment, json_out, plot, report, reports_dir,
             csv_out, markers, jacobian, stability, jacobian_marker, html_page, units_as_written)


def _run(design_path, rho, alpha, config, configs, model, gravity, tip_force, tip_moment, json_out, plot, report, reports_dir,
         csv_out=None, markers="tip", jacobian=False, stability=True, jacobian_marker="tip", html_page=False,
         units_as_written=False):
    import numpy as np

    from .. import api
    from ..reports.fk import fk_payload, write_fk_plot, write_fk_report
    from ..specs.errors import Problem, SpecError
    from ..specs.loading import load_design
    from ..specs.paths import path_from_home, read_configurations_csv, target_from_flags

    source = str(design_path)
    design = load_design(design_path)
    mechanics = resolve_model(model, design, source)
    loads = loads_from(design, gravity, tip_force, tip_moment, source)
    marker_names = _check_csv_output(design, design_path, configs, csv_out, markers, source)
    _check_jacobian_marker(design, jacobian_marker, source)
    from ..specs.output import check_output_path, check_reports_dir

    if plot is not None:
        check_output_path(plot, "--plot", [design_path] + ([configs] if configs else []), (".png",), source)
    if report or html_page:
        check_reports_dir(reports_dir, source)
    chosen = sum(x is not None for x in (config, configs)) + (rho is not None or alpha is not None)
    if chosen > 1:
        raise SpecError(source, [Problem("options", "give one of --rho/--alpha, --config or --configs")])
    if configs is not None:
        targets = read_configurations_csv(design, configs, units_as_written)
    elif config is not None:
        names = ["home"] + list(design.joints.configurations)
        if config not in names:
            raise SpecError(source, [Problem("--config", f"{config!r} is not a configuration of the design; expected one of {names}")])
        targets = [(config, design.named_configuration(config))]
    elif rho is not None or alpha is not None:
        targets = [("target", target_from_flags(design, rho, alpha, source, units_as_written))]
    else:
        targets = []
    path = path_from_home(design, targets)
    result = api.fk(design, path.rho_mm[1:], path.alpha_deg[1:], mechanics, loads)
    rho_true = np.array([c.rho for c in result.configurations])  # commanded plus any calibrated zero offsets
    show = list(range(1, len(path.labels))) if targets else [0]

    if csv_out is not None:
        _write_predictions(design, path, mechanics, loads, marker_names, csv_out)
    if plot is not None:
        write_fk_plot(design, result, path.labels, show, plot)
    rho_bounds = api.joint_bounds(design)[0] + (rho_true[show] - path.rho_mm[show])[:, None, :].transpose(0, 2, 1) \
        if stability else None  # the limits as the robot has them (calibrated offsets applied)
    margins = [api.stability(result, k, rho_bounds[q]) for q, k in enumerate(show)] if stability else None
    report_path = write_fk_report(design, path, result, show, reports_dir, margins) if report else None
    jacobians = [api.jacobian(result, k, jacobian_marker.strip()) for k in show] if jacobian else None
    payload = fk_payload(design, path, result, show, loads, margins, jacobians)
    if jacobian:
        for record in payload["configurations"]:
            record["jacobian"]["marker"] = jacobian_marker
    payload["csv"] = str(csv_out) if csv_out is not None else None
    if html_page:
        from ..reports.fk import write_fk_page

        payload["page"] = str(write_fk_page(design, path, result, show, reports_dir, payload))
    if json_out:
        emit_json(payload)
        return
    _print_human(payload, design, plot, report_path)


def _print_human(payload, design, plot, report_path):
    from rich.table import Table

    from ..reports.fk import tool_point_words

    out = console()
    out.print(styled(payload['design'], "bold"), f": {payload['mechanics']} model, {len(design.tubes)} tubes", sep="")
    if payload["calibrated_parameters"]:
        values = ", ".join(f"{k} = {v:.4g}" for k, v in payload["calibrated_parameters"].items())
        out.print(f"calibrated parameters from the design's [calibration] table: {values}")
    names = [t.name for t in design.tubes]
    for rec in payload["configurations"]:
        out.print("\n", styled(rec['label'], "bold"), f": rho = {_fmt(rec['rho_mm'])} mm, alpha = {_fmt(rec['alpha_deg'])} deg", sep="")
        links = Table(title="Links (eq. 1) and arc parameters (eq. 2)")
        for col in ("start [mm]", "length [mm]", "curvature [1/mm]", "plane [deg]", "tubes (curved*)"):
            links.add_column(col, justify="right" if "[" in col else "left", overflow="fold")
        for lk in rec["links"]:
            tubes = ", ".join(t + ("*" if t in lk["curved_tubes"] else "") for t in lk["tubes"])
            links.add_row(f"{lk['start_mm']:.2f}", f"{lk['length_mm']:.2f}", _number(lk['curvature_per_mm'], ".5f"), _number(lk['plane_deg'], ".2f"), tubes)
        out.print(links)
        angles = Table(title="Tube angles")
        for col in ("tube", "alpha [deg]", "psi [deg]", "wind-up [deg]", "distal end [mm]"):
            angles.add_column(col, justify="left" if col == "tube" else "right", overflow="fold")
        for i, name in enumerate(names):
            a, p = rec["alpha_deg"][i], rec["psi_deg"][i]
            angles.add_row(f"{i + 1} ({name})", f"{a:.2f}", f"{p:.2f}", f"{a - p:.2f}", _fmt(rec["ends_mm"][i]))
        out.print(angles)
        R = rec["tip_rotation"]
        out.print(f"tip position {_fmt(rec['tip_mm'])} mm; tip direction (z axis) {_fmt([R[0][2], R[1][2], R[2][2]], 4)}")
        if "tool_point_mm" in rec:
            out.print(f"the tip as the tracker sees it ({tool_point_words(rec)}) {_fmt(rec['tool_point_mm'])} mm")
        eig = rec["hessian_min_eig_Nmm"]
        stability = "stable" if rec["stable"] else styled("NOT stable", "red")
        if eig is not None:
            eig_text = f", smallest Hessian eigenvalue {eig:.4g} N mm"
        elif payload["mechanics"] == "rigid" and payload["loads"] is None:
            eig_text = " (rigid model: no torsional freedom)"
        else:
            eig_text = " (rod model: on the branch of the aligned state, by the sign of the shooting Jacobian)"
        transmissions = f" (transmissions {rec['torsion_energy_mJ']:.4g} mJ)" if rec["torsion_energy_mJ"] is not None else ""
        out.print(f"stored energy {rec['energy_mJ']:.4g} mJ{transmissions}; ", stability, eig_text, sep="")
        if "stability" in rec:
            margin = rec["stability"]["margin_deg"]
            if rec["stability"].get("rod_min_eig_Nmm") is not None:
                out.print(f"smallest eigenvalue of the rod model's stability operator {rec['stability']['rod_min_eig_Nmm']:.4g} N mm "
                          "(eq. 3's Hessian in the stiff limit; zero at a fold)")
            if margin is None:
                out.print("snap margin: no fold within a turn of any tube, either way")
            else:
                folds = "; ".join(f"tube {i + 1}: {_fold(f['up'])} up, {_fold(f['down'])} down"
                                  for i, f in enumerate(rec["stability"]["fold_deg"]))
                out.print(f"snap margin: {margin:.1f} deg (each tube's rotation to the next fold, the others held: {folds})")
            moves = rec["stability"].get("translation_fold_mm")
            if moves:
                def mm(value):
                    return "none" if value is None else f"{value:.1f} mm"

                text = "; ".join(f"tube {i + 1}: {mm(f['out'])} out, {mm(f['in'])} in" for i, f in enumerate(moves))
                out.print(f"translation to the next fold, the others held: {text} "
                                 "(none: not within the joint limits)")
        if "jacobian" in rec:
            _print_jacobian(out, rec["jacobian"])
    for s in payload["snaps"]:
        out.print(styled("snap", "yellow"), f" between {s['after_waypoint']} and {s['toward_waypoint']} at alpha = {_fmt(s['alpha_deg'])} deg, releasing {s['energy_released_mJ']:.3g} mJ", sep="")
    if plot is not None:
        out.print(f"plot written to {plot}")
    if payload.get("csv") is not None:
        out.print(f"predictions written to {payload['csv']}")
    if report_path is not None:
        out.print(f"report written to {report_path}")
    if payload.get("page"):
        out.print(f"interactive page written to {payload['page']}")


def _check_jacobian_marker(design, text: str, source: str) -> None:
    """The point --jacobian differentiates, checked: tip, end<i> or s=<mm> (not the tool, unknown to the design)."""
    from ..specs.errors import Problem, SpecError
    from ..specs.measurements import parse_marker

    try:
        marker = parse_marker(text.strip(), len(design.tubes))
        if marker.tool:
            raise ValueError("the tool marker's offset is not known to the design; use tip")
    except ValueError as exc:
        raise SpecError(source, [Problem("--jacobian-marker", str(exc))]) from None


def _fold(deg) -> str:
    return "none within a turn" if deg is None else f"{deg:.1f} deg"


def _print_jacobian(out, jac) -> None:
    from rich.table import Table

    table = Table(title="Tip Jacobian: d tip / d joint (mm per mm or per deg; deg per mm or per deg)")
    table.add_column("row", overflow="fold")
    for name in jac["columns"]:
        table.add_column(name.replace("_mm", " [mm]").replace("_deg", " [deg]"), justify="right", overflow="fold")
    for label, row in zip(jac["position_rows"] + jac["rotation_rows"], jac["position"] + jac["rotation"]):
        table.add_row(label.replace("_mm", " [mm]").replace("_deg", " [deg]"), *[f"{v:.4g}" for v in row])
    out.print(table)
    condition = "inf" if jac["condition_number"] is None else f"{jac['condition_number']:.3g}"
    out.print(f"position manipulability {jac['manipulability']:.4g}, condition number {condition} (joints in mm and deg)")


def _check_csv_output(design, design_path, configs, csv_out, markers: str, source: str) -> list[str]:
    """The --markers of --csv, checked (and the output path) before any work."""
    from ..specs.output import check_output_path
    from .common import markers_option

    names = [m.strip() for m in markers.split(",") if m.strip()]
    markers_option(markers, len(design.tubes), source, tool=False)
    if csv_out is not None:
        check_output_path(csv_out, "--csv", [design_path] + ([configs] if configs else []), (".csv",), source)
    return names


def _write_predictions(design, path, mechanics, loads, marker_names, csv_out) -> None:
    """The path's predictions in the measurement format, in the base frame and without noise."""
    import csv
    import io

    from .. import api
    from ..specs.output import write_text_atomic

    header, cells = api.predictions(design, path.labels, path.rho_mm, path.alpha_deg, marker_names, mechanics, loads)
    text = io.StringIO()
    csv.writer(text, lineterminator="\n").writerows([header] + cells)
    write_text_atomic(csv_out, text.getvalue())


def _fmt(values, digits: int = 2) -> str:
    return "(" + ", ".join(f"{v:.{digits}f}" for v in values) + ")"


def _number(value, spec: str) -> str:
    """A table cell: '-' where the model defines no value (the rod model's link arcs)."""
    return "-" if value is None else format(value, spec)
