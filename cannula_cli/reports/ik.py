"""Inverse kinematics: JSON and markdown."""

from __future__ import annotations

from pathlib import Path

from .markdown import finite_or_null, report_dir, table, write_report


def solution_record(s) -> dict:
    return {
        "rho_mm": s.rho_mm.tolist(), "alpha_deg": s.alpha_deg.tolist(), "tip_mm": s.tip_mm.tolist(),
        "error_mm": s.error_mm, "direction_error_deg": s.direction_error_deg, "margin_deg": finite_or_null(s.margin_deg),
        "path": s.path, "path_snaps": s.path_snaps, "path_tip_mm": s.path_tip_mm.tolist(),
    }


def ik_payload(design, start: str, results) -> dict:
    mechanics = results[0][1].mechanics if results else design.robot.mechanics
    return {
        "design": design.name,
        "mechanics": mechanics,
        "from": start,
        "path_meaning": ("reachable: the straight joint path from the start ends at the target without snapping; "
                         "through a snap: that path snaps; another branch: it ends on another equilibrium, away from the target"),
        "margin_meaning": "the smallest rotation of one tube, the others held, before the branch ends (null: none within a turn)",
        "targets": [
            {"label": goal.label, "target_mm": goal.point_mm.tolist(),
             "direction": None if result.direction is None else result.direction.tolist(),
             "reached": result.reached, "tolerance_mm": result.tolerance_mm,
             "solutions": [solution_record(s) for s in result.solutions],
             "nearest": solution_record(result.nearest) if result.nearest is not None else None}
            for goal, result in results
        ],
    }


def write_ik_report(design, payload: dict, root) -> Path:
    folder = report_dir(root, design.name)
    sections = [("Method", (
        f"Damped least squares on the tip Jacobian, {payload['mechanics']} model, from the configuration "
        f"`{payload['from']}` and random starts inside the joint limits. {payload['path_meaning'].capitalize()}. "
        f"Snap margin: {payload['margin_meaning']}."))]
    for t in payload["targets"]:
        head = f"Target ({', '.join(f'{v:.3f}' for v in t['target_mm'])}) mm"
        if not t["reached"]:
            near = t["nearest"]
            sections.append((f"{t['label']}: not reached", (
                f"{head}. The nearest tip found is {near['error_mm']:.3f} mm away, at rho = "
                f"{[round(v, 3) for v in near['rho_mm']]} mm, alpha = {[round(v, 2) for v in near['alpha_deg']]} deg.")))
            continue
        rows = [[[round(v, 3) for v in s["rho_mm"]], [round(v, 2) for v in s["alpha_deg"]], f"{s['error_mm']:.2g}",
                 "none within a turn" if s["margin_deg"] is None else f"{s['margin_deg']:.1f}", s["path"]]
                for s in t["solutions"]]
        sections.append((t["label"], head + "\n\n" + table(
            ["rho [mm]", "alpha [deg]", "error [mm]", "snap margin [deg]", "from the start"], rows)))
    return write_report(folder / "ik.md", f"Inverse kinematics: {design.name}", sections)
