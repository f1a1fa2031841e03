"""Forward-kinematics results as JSON records, a rich-free table model and a markdown report."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.forward import snap_tip_jump
from ..core.forward import ForwardKinematics
from .markdown import finite_or_null, report_dir, table, verdict_section, write_report


def link_records(configuration, tube_names) -> list[dict]:
    """The non-empty links of one configuration, in file units."""
    out = []
    links = configuration.links
    for j in range(links.ell.shape[-1]):
        if links.ell[j] <= 1e-12:
            continue
        present = [tube_names[i] for i in range(len(tube_names)) if links.present[i, j]]
        curved = [tube_names[i] for i in range(len(tube_names)) if links.present[i, j] and links.k[i, j] != 0]
        out.append({
            "start_mm": float(links.start[j]),
            "length_mm": float(links.ell[j]),
            # the rod model's curvature varies along a link: no single arc to report
            "curvature_per_mm": None if np.isnan(configuration.kappa[j]) else float(configuration.kappa[j]),
            "plane_deg": None if np.isnan(configuration.kappa[j]) else
            float(np.degrees(configuration.phi[j])) if configuration.kappa[j] > 0 else 0.0,
            "tubes": present,
            "curved_tubes": curved,
        })
    return out


def configuration_record(label, configuration, tube_names, alpha_deg) -> dict:
    """``alpha_deg`` is the user's own value, echoed unchanged (not a round trip through radians)."""
    return {
        "label": label,
        "rho_mm": configuration.rho.tolist(),
        "alpha_deg": list(alpha_deg),
        "psi_deg": np.degrees(configuration.theta).tolist(),
        "tip_mm": configuration.T_tip[:3, 3].tolist(),
        "tip_rotation": configuration.T_tip[:3, :3].tolist(),
        "ends_mm": configuration.ends.tolist(),
        "links": link_records(configuration, tube_names),
        "energy_mJ": configuration.energy,
        "torsion_energy_mJ": None if np.isnan(configuration.torsion_energy) else configuration.torsion_energy,
        "hessian_min_eig_Nmm": None if np.isnan(configuration.hessian_min_eig) else configuration.hessian_min_eig,
        "stable": configuration.stable,
    }


def snap_records(result: ForwardKinematics, labels) -> list[dict]:
    return [
        {
            "after_waypoint": "aligned start" if s.on_lead_in else labels[s.segment],
            "toward_waypoint": labels[s.segment + 1],
            "rho_mm": s.rho.tolist(),
            "alpha_deg": np.degrees(s.alpha).tolist(),
            "psi_before_deg": np.degrees(s.psi_before).tolist(),
            "psi_after_deg": np.degrees(s.psi_after).tolist(),
            "energy_released_mJ": s.energy_released,
            "tip_jump_mm": snap_tip_jump(result.tubes, s),
        }
        for s in result.snaps
    ]


def stability_record(stability, names) -> dict:
    """How far from a snap: the Hessian's smallest eigenvalue and each tube's rotation to the next fold [deg]."""
    fold = np.degrees(stability.fold_rad)
    return {
        "hessian_min_eig_Nmm": stability.hessian_min_eig_Nmm,
        "rod_min_eig_Nmm": stability.rod_min_eig_Nmm,
        "margin_deg": finite_or_null(np.degrees(stability.margin_rad)),
        "fold_deg": [{"tube": name, "up": finite_or_null(fold[i, 0]), "down": finite_or_null(fold[i, 1])} for i, name in enumerate(names)],
        "note": "rotation of one tube, the others held, before the branch ends (null: no fold within a turn)",
        "translation_fold_mm": None if stability.fold_mm is None else [
            {"tube": name, "out": finite_or_null(stability.fold_mm[i, 0]), "in": finite_or_null(stability.fold_mm[i, 1])}
            for i, name in enumerate(names)],
        "translation_note": "translation of one tube, the others held, before the branch ends (null: none within the "
                            "joint limits and the reachable joint space)",
    }


def jacobian_record(J: np.ndarray, names) -> dict:
    """The tip Jacobian in file units: columns rho_i [mm] then alpha_i [deg]; rows position [mm] and rotation [deg]."""
    from ..core.differential import position_manipulability

    n = len(names)
    scaled = J.copy()
    scaled[:, n:] *= np.pi / 180.0  # per degree of rotation
    scaled[3:] *= 180.0 / np.pi  # rotation rows in degrees
    quality = position_manipulability(J)
    return {
        "columns": [f"rho{i + 1}_mm" for i in range(n)] + [f"alpha{i + 1}_deg" for i in range(n)],
        "position_rows": ["x_mm", "y_mm", "z_mm"],
        "position": scaled[:3].tolist(),
        "rotation_rows": ["rx_deg", "ry_deg", "rz_deg"],
        "rotation": scaled[3:].tolist(),
        "manipulability": quality.manipulability,
        "condition_number": finite_or_null(quality.condition_number),
        "note": "d tip / d joint: position in mm per mm and mm per deg; rotation (spatial angular velocity) in deg per mm and deg per deg; manipulability and condition number of the position rows in those units",
    }


def seen_by_the_tracker(design) -> list[str]:
    """The calibrated placement and observation effects that move the tip the tracker sees (a tool, a stage's
    wobble, clearance)."""
    from ..core.effects import EFFECTS

    values, n = set(design.robot.parameters), len(design.tubes)
    return [e.name for e in EFFECTS.values() if e.acts_on in ("placement", "observation") and set(e.parameters(n)) & values]


def tool_point_words(record: dict) -> str:
    return "moved by the calibrated " + ", ".join(record["tool_point_effects"])


def fk_payload(design, path, result: ForwardKinematics, show, loads=None, stability=None, jacobians=None) -> dict:
    names = [t.name for t in design.tubes]
    records = [configuration_record(path.labels[k], result.configurations[k], names, path.alpha_deg[k].tolist()) for k in show]
    for q, record in enumerate(records):
        if stability is not None:
            record["stability"] = stability_record(stability[q], names)
        if jacobians is not None:
            record["jacobian"] = jacobian_record(jacobians[q], names)
        if design.robot.observed:  # a calibrated tool on the tip, a stage's wobble: where the tracker sees the tip
            T = result.configurations[show[q]].T_tip
            rho, alpha = design.robot.joints(path.rho_mm[:show[q] + 1], path.alpha_rad[:show[q] + 1])
            exits = result.exits(show[q], np.array([len(design.tubes) - 1]), np.array([np.nan]))
            record["tool_point_mm"] = design.robot.observe(T[None, :3, 3], T[None, :3, :3], ["tip"], rho[-1:],
                                                           alpha[-1:], exits)[0][0].tolist()
            record["tool_point_effects"] = seen_by_the_tracker(design)
    return {
        "design": design.name,
        "mechanics": result.mechanics,
        "loads": None if loads is None or not loads.any else {
            "gravity_m_per_s2": list(loads.gravity), "tip_force_N": list(loads.tip_force_N), "tip_moment_Nmm": list(loads.tip_moment_Nmm)},
        "calibrated_parameters": design.calibration.parameters if design.calibration is not None else None,
        "path": "straight lines in joint space from home through each configuration in order",
        "tip_frame": ("tip_rotation is the innermost tube's material frame at the tip: z along the tangent, turned "
                      "with the tube (docs/conventions.md)"),
        "configurations": records,
        "snaps": snap_records(result, path.labels),
    }


def shapes_for(result: ForwardKinematics, labels, show):
    """Each configuration shown as ``figures.ShownShape``: its name, shape and joint values."""
    from .drawing import ShownShape

    return [ShownShape(labels[k], result.shape(k), tuple(result.configurations[k].rho),
                       tuple(np.degrees(result.configurations[k].alpha))) for k in show]


def write_fk_plot(design, result, labels, show, path) -> Path:
    names = [t.name for t in design.tubes]
    shown = shapes_for(result, labels, show)
    title = f"{design.name}: shape under the {result.mechanics} model" + (f" at {shown[0].described}" if len(shown) == 1 else "")
    from .figures import plot_shapes  # matplotlib loads only when a plot is drawn

    return plot_shapes(shown, names, title, path)


def _margin_text(rec) -> str:
    """The snap margin of a configuration record, as a sentence (empty without one)."""
    if "stability" not in rec:
        return ""
    margin = rec["stability"]["margin_deg"]

    def shown(value):
        return "-" if value is None else f"{value:.1f}"

    moves = rec["stability"].get("translation_fold_mm")
    translation = "" if not moves else (
        " Each tube's translation to the next fold, the others held [mm]: "
        + "; ".join(f"tube {i + 1}: {shown(f['out'])} out, {shown(f['in'])} in" for i, f in enumerate(moves))
        + " (- none within the joint limits).")
    rod = rec["stability"].get("rod_min_eig_Nmm")
    if rod is not None:
        translation += (f" Smallest eigenvalue of the rod model's stability operator {rod:.4g} N mm (eq. 3's Hessian "
                        "in the stiff limit; zero at a fold).")
    if margin is None:
        return " No tube meets a fold within a turn either way." + translation
    folds = "; ".join(f"tube {i + 1}: {shown(f['up'])} up, {shown(f['down'])} down"
                      for i, f in enumerate(rec["stability"]["fold_deg"]))
    return (f" Snap margin {margin:.1f} deg: each tube's rotation to the next fold, the others held [deg] ({folds}; "
            "- none within a turn)." + translation)


def fk_headline(payload: dict) -> tuple[str, list[str], list[list[str]]]:
    """The verdict of an fk run in words, with its table of configurations (the report and the page open with it)."""
    records = payload["configurations"]
    stable = sum(rec["stable"] for rec in records)
    snaps = payload["snaps"]
    n = len(records)
    sentence = (f"{n} configuration{'s' if n != 1 else ''} under the {payload['mechanics']} model, each reached from "
                f"home: {stable} stable" + ("" if stable == n else f", {n - stable} NOT stable")
                + (f"; {len(snaps)} snap{'s' if len(snaps) != 1 else ''} on the way (up to "
                   f"{max(s['energy_released_mJ'] for s in snaps):.3g} mJ released, the tip jumping up to "
                   f"{max(s['tip_jump_mm'] for s in snaps):.1f} mm)" if snaps else "; no snap on the way"))
    margins = [(rec["stability"]["margin_deg"], rec["label"]) for rec in records if "stability" in rec]
    finite = [m for m in margins if m[0] is not None]
    if finite:
        margin, label = min(finite)
        sentence += f"; the smallest snap margin {margin:.1f} deg, at {label}"
    elif margins:
        sentence += "; no tube meets a fold within a turn of any configuration"
    return sentence + ".", CONFIGURATION_HEADER, configuration_rows([(rec["label"], rec) for rec in records])


def write_fk_report(design, path, result, show, root, stability=None) -> Path:
    folder = report_dir(root, design.name)
    plot = write_fk_plot(design, result, path.labels, show, folder / "fk_shape.png")
    payload = fk_payload(design, path, result, show, stability=stability)
    sections = [verdict_section(*fk_headline(payload)), ("Model", (
        f"Mechanics model: **{result.mechanics}**. Each configuration is reached from home along a straight "
        "line in joint space, by continuation (the robot stays in the local energy minimum it came from)."
    ))]
    for rec in payload["configurations"]:
        rows = [[f"{lk['start_mm']:.1f}", f"{lk['length_mm']:.1f}",
                 "-" if lk["curvature_per_mm"] is None else f"{lk['curvature_per_mm']:.5f}",
                 "-" if lk["plane_deg"] is None else f"{lk['plane_deg']:.1f}", ", ".join(lk["tubes"])] for lk in rec["links"]]
        text = (
            f"rho = {rec['rho_mm']} mm, alpha = {[round(a, 2) for a in rec['alpha_deg']]} deg, "
            f"psi = {[round(a, 2) for a in rec['psi_deg']]} deg\n\n"
            + table(["start [mm]", "length [mm]", "curvature [1/mm]", "plane [deg]", "tubes"], rows)
            + f"\n\nTip at ({', '.join(f'{x:.2f}' for x in rec['tip_mm'])}) mm; stored energy "
            f"{rec['energy_mJ']:.4g} mJ; {'stable' if rec['stable'] else 'NOT stable'}."
            + (f" The tip as the tracker sees it ({tool_point_words(rec)}) at "
               f"({', '.join(f'{x:.2f}' for x in rec['tool_point_mm'])}) mm."
               if "tool_point_mm" in rec else "")
            + _margin_text(rec)
        )
        sections.append((f"Configuration: {rec['label']}", text))
    if payload["snaps"]:
        rows = [[s["after_waypoint"], s["toward_waypoint"], [round(a, 2) for a in s["alpha_deg"]], f"{s['energy_released_mJ']:.3g}"]
                for s in payload["snaps"]]
        sections.append(("Snaps on the path", table(["after", "toward", "alpha at snap [deg]", "energy released [mJ]"], rows)))
    sections.append(("Shape", f"![shape]({plot.name})"))
    return write_report(folder / "fk.md", f"Forward kinematics: {design.name}", sections)


CONFIGURATION_HEADER = ["configuration", "rho [mm]", "alpha [deg]", "psi [deg]", "tip [mm]", "stable"]


def configuration_rows(records: list[tuple[str, dict]]) -> list[list[str]]:
    """(name, ``configuration_record``) as the reports and pages write them (stable "yes" or "no")."""
    return [[name, ", ".join(f"{x:g}" for x in rec["rho_mm"]), ", ".join(f"{x:g}" for x in rec["alpha_deg"]),
             ", ".join(f"{x:.1f}" for x in rec["psi_deg"]), ", ".join(f"{x:.2f}" for x in rec["tip_mm"]),
             "yes" if rec["stable"] else "no"] for name, rec in records]


def write_fk_page(design, path, result: ForwardKinematics, show, root, payload: dict) -> Path:
    """The interactive page of an fk run (``reports.html``): the shown configurations to scale, and the path
    frame by frame with its snaps and the snap margin at every waypoint."""
    from ..core.differential import margins_and_snaps
    from .html import figure_html, path_figure, shapes_figure, verdict_html, write_page

    folder = report_dir(root, design.name)
    names = [t.name for t in design.tubes]
    shapes = shapes_for(result, path.labels, show)
    sections = [verdict_html(*fk_headline(payload)),
                ("Shapes", figure_html(shapes_figure(design, shapes, f"{design.name}: the shape under the {result.mechanics} "
                                                                     "model, to scale (each tube its outer diameter)"), "shapes"))]
    if len(result.configurations) > 1:
        margin, snaps = margins_and_snaps(result)
        sections.append(("Along the path", figure_html(path_figure(
            design, list(path.labels), result, margin, snaps, f"{design.name}: the path from home, waypoint by waypoint "
                                                              f"({result.mechanics} model)"), "path")))
    return write_page(folder / "fk.html", f"Forward kinematics: {design.name}", sections,
                      {**payload, "tubes": names})
