"""Simulated measurements for calibration tests: a hidden tube set, a camera frame, noise.

The generator knows the truth; the code under test gets only a CSV file in
the measurement format (docs/formats.md), as a lab would hand it over.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from cannula_cli.core.cosserat import Loads, positions_at
from cannula_cli.core.forward import forward_kinematics
from cannula_cli.core.kinematics import arc_parameters, frames_at_arc_length, tube_end_arc_lengths
from cannula_cli.core.tubes import TubeSet

CAMERA_ROTATION_VECTOR = np.array([0.03, -0.05, 0.04])  # about 3.9 deg
CAMERA_TRANSLATION_MM = np.array([12.0, -7.0, 150.0])


def paper_protocol(rho_full=(30.0, 40.0), rho_partial=(30.0, 78.0)):
    """Sec. VI-D: full overlap alpha2 0..280 by 20, back to 0 unmeasured, partial overlap 0..200 by 20.

    Returns a list of (config label or None for a waypoint, rho (2,), alpha_deg (2,)).
    """
    visits = [(f"full_{a}", rho_full, (0.0, float(a))) for a in range(0, 281, 20)]
    visits.append((None, rho_full, (0.0, 0.0)))
    visits += [(f"partial_{a}", rho_partial, (0.0, float(a))) for a in range(0, 201, 20)]
    return visits


def simulate(
    tubes: TubeSet,
    visits,
    markers=("tip", "end1", "s=15"),
    noise_mm: float = 0.5,
    seed: int = 0,
    rotation_vector=CAMERA_ROTATION_VECTOR,
    translation_mm=CAMERA_TRANSLATION_MM,
    rigid: bool = False,
    mechanics: str | None = None,
    loads: Loads = Loads(),
    alpha_offset_deg=None,
    tool_offset_mm=None,
    true_joints=None,
    placement=None,
    tracker_scale: float = 1.0,
    bore_offset_mm: float = 0.0,
):
    """Rows of a measurement CSV: the hidden model's points seen by a camera, plus Gaussian noise.

    The robot follows the visits in order under ``mechanics`` (default: the
    transmission model; ``rigid=True`` for the rigid one) and ``loads``; its
    rotation actuators sit ``alpha_offset_deg`` (n,) away from what the file records.
    With ``tool_offset_mm`` (3,) the point recorded as ``tip`` is a tool's, fixed
    to the tip at that offset in the tip frame T_tip of eq. (4). ``true_joints(rho (W, n), alpha_deg (W, n))``
    gives the joints the robot really has along the visits (friction, say); ``placement(p (3,), rho (n,),
    alpha_deg (n,))`` moves each point where the rig really holds it; the camera reads every distance
    ``tracker_scale`` long (about its own origin). ``bore_offset_mm``: the innermost tube leaves the bore of the
    one around it that far off its axis, toward its own bending direction there (the backbone frame turned by
    its angle theta: the arc models, with the tube's curve begun before the bore ends), and every point beyond
    moves with it.
    """
    mechanics = mechanics or ("rigid" if rigid else "transmission")
    rho = np.array([v[1] for v in visits], dtype=float)
    alpha_recorded = np.array([v[2] for v in visits], dtype=float)
    alpha_true = alpha_recorded + (0.0 if alpha_offset_deg is None else np.asarray(alpha_offset_deg, dtype=float))
    if true_joints is not None:
        rho, alpha_true = true_joints(rho, alpha_true)
    fk = forward_kinematics(tubes, rho, np.radians(alpha_true), mechanics, loads)
    R = Rotation.from_rotvec(rotation_vector).as_matrix()
    rng = np.random.default_rng(seed)
    n = tubes.n
    rows = []
    for (label, r, a), r_true, a_true, configuration in zip(visits, rho, alpha_true, fk.configurations):
        joints = [x for pair in zip(r, a) for x in pair]
        if label is None:
            rows.append(["", *joints, "", "", "", ""])
            continue
        ends = tube_end_arc_lengths(tubes, np.asarray(r_true))
        for m in markers:
            s = ends[n - 1] if m == "tip" else ends[int(m[3:]) - 1] if m.startswith("end") else float(m[2:])
            if configuration.shape is not None:  # the rod model's backbone
                p = positions_at(configuration.shape, [s])[0]
            else:
                chi, gamma, _, _ = arc_parameters(tubes, configuration.links, configuration.theta)
                p = frames_at_arc_length(configuration.links, chi, gamma, np.array([s]))[0, :3, 3]
            if bore_offset_mm and s > ends[n - 2] + 1e-9:
                chi, gamma, _, _ = arc_parameters(tubes, configuration.links, configuration.theta)
                backbone = frames_at_arc_length(configuration.links, chi, gamma, np.array([ends[n - 2]]))[0, :3, :3]
                theta = configuration.theta[n - 1]
                p = p + bore_offset_mm * backbone @ np.array([np.cos(theta), np.sin(theta), 0.0])
            if m == "tip" and tool_offset_mm is not None:
                p = p + configuration.T_tip[:3, :3] @ np.asarray(tool_offset_mm, dtype=float)
            if placement is not None:
                p = placement(p, r_true, a_true)
            p = tracker_scale * (R @ p + translation_mm) + noise_mm * rng.standard_normal(3)
            rows.append([label, *joints, m, *p])
    return rows


def write_measurements(path: Path, rows, n: int = 2) -> Path:
    header = ["config"] + [c for i in range(1, n + 1) for c in (f"rho{i}_mm", f"alpha{i}_deg")] + ["marker", "x_mm", "y_mm", "z_mm"]
    with Path(path).open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for row in rows:
            writer.writerow([f"{v:.4f}" if isinstance(v, float) else v for v in row])
    return Path(path)


def rich_protocol(rho_full=(30.0, 40.0), translations=(40.0, 60.0, 78.0), angles=range(0, 281, 40)):
    """A protocol that separates effects: the wire at three translations and eight rotations, then the
    tube rotated too (rows in visiting order; waypoints back to zero rotation between translations)."""
    visits = []
    for rho2 in translations:
        rho = (rho_full[0], rho2)
        visits += [(f"r{rho2:g}_a{a}", rho, (0.0, float(a))) for a in angles]
        visits.append((None, rho, (0.0, 0.0)))
    rho = (rho_full[0], translations[0])
    visits += [("both_60_150", rho, (60.0, 150.0)), ("both_-90_60", rho, (-90.0, 60.0)), ("both_120_300", rho, (120.0, 300.0))]
    return visits
