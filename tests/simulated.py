"""Simulated measurements for calibration tests: a hidden tube set, a camera frame, noise.

The generator knows the truth; the code under test gets only a CSV file in
the CONVENTIONS.md format, as a lab would hand it over.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from cannula_cli.core.equilibrium import follow_paths
from cannula_cli.core.kinematics import frames_at_arc_length, arc_parameters, tube_end_arc_lengths
from cannula_cli.core.links import links_from_translations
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
):
    """Rows of a measurement CSV: the hidden model's points seen by a camera, plus Gaussian noise."""
    rho = np.array([v[1] for v in visits], dtype=float)
    alpha = np.radians(np.array([v[2] for v in visits], dtype=float))
    theta = alpha if rigid else follow_paths(tubes, rho, alpha).psi
    R = Rotation.from_rotvec(rotation_vector).as_matrix()
    rng = np.random.default_rng(seed)
    n = tubes.n
    rows = []
    for (label, r, a), th in zip(visits, theta):
        joints = [x for pair in zip(r, a) for x in pair]
        if label is None:
            rows.append(["", *joints, "", "", "", ""])
            continue
        links = links_from_translations(tubes, np.asarray(r))
        chi, gamma, _, _ = arc_parameters(tubes, links, th)
        ends = tube_end_arc_lengths(tubes, np.asarray(r))
        for m in markers:
            s = ends[n - 1] if m == "tip" else ends[int(m[3:]) - 1] if m.startswith("end") else float(m[2:])
            p = frames_at_arc_length(links, chi, gamma, np.array([s]))[0, :3, 3]
            p = R @ p + translation_mm + noise_mm * rng.standard_normal(3)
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
