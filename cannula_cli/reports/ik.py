"""Inverse kinematics: JSON and markdown."""

from __future__ import annotations

from pathlib import Path

from .markdown import finite_or_null, report_dir, table, write_report


def safe_path_record(answer) -> dict | None:
    """A solution's safe path (``analysis.safe_path.SafePath``): status, waypoints, length, least margin, or why none."""
    if answer is None:
        return None
    record = {"status": answer.status, "why": None if answer.safe else answer.searched.get("stopped"),
              "mm_per_deg": answer.mm_per_deg}
    if answer.safe:
        least, _ = answer.path.least_margin
        record.update(rho_mm=answer.path.rho_mm.tolist(), alpha_deg=answer.path.alpha_deg.tolist(),
                      length=answer.length, least_margin_deg=finite_or_null(least))
    return record


def safe_path_words(record: dict | None) -> str:
    """"; safe path: 4 waypoints ..." for a solution's table cell (empty without one)."""
    if record is None:
        return ""
    if record["status"] in ("straight", "found"):
        margin = "no fold within a turn" if record["least_margin_deg"] is None else f"least margin {record['least_margin_deg']:.1f} deg"
        return f"; safe path: {len(record['rho_mm'])} waypoints, length {record['length']:.1f}, {margin} (cannula path)"
    return "; no safe path exists (cannula path says why)" if record["status"] == "impossible" else \
        "; no safe path found (cannula path says what was searched)"


def solution_record(s) -> dict:
    return {
        "rho_mm": s.rho_mm.tolist(), "alpha_deg": s.alpha_deg.tolist(), "tip_mm": s.tip_mm.tolist(),
        "error_mm": s.error_mm, "direction_error_deg": s.direction_error_deg, "margin_deg": finite_or_null(s.margin_deg),
        "path": s.path, "path_snaps": s.path_snaps, "path_tip_mm": s.path_tip_mm.tolist(),
        "safe_path": safe_path_record(s.safe_path),
    }


def ik_payload(design, start: str, results) -> dict:
    mechanics = results[0][1].mechanics if results else design.robot.mechanics
    return {
        "design": design.name,
        "mechanics": mechanics,
        "from": start,
        "path_meaning": ("reachable: the straight joint path from the start ends at the target without snapping; "
                         "through a snap: that path snaps (safe_path: a path that does not, as cannula path plans it); "
                         "another branch: it ends on another equilibrium, away from the target"),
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
                 "none within a turn" if s["margin_deg"] is None else f"{s['margin_deg']:.1f}",
                 s["path"] + safe_path_words(s["safe_path"])]
                for s in t["solutions"]]
        sections.append((t["label"], head + "\n\n" + table(
            ["rho [mm]", "alpha [deg]", "error [mm]", "snap margin [deg]", "from the start"], rows)))
    return write_report(folder / "ik.md", f"Inverse kinematics: {design.name}", sections)
