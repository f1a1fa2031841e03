"""Simulated measurements: any model and effect the tool knows, seen by a tracker, with noise.

The robot follows the path in row order (snaps included) under the chosen
mechanics, with parameter values (``core.parameters``) that may differ from
the design's: a hidden effect. Each marker is seen through the session's
measurement frame (``analysis.observation``), a ``tool`` marker at its offset
from the tip, and Gaussian noise is added: ``noise_mm`` per coordinate and,
for orientations, a rotation of ``noise_deg`` per axis applied in the
measurement frame (R_obs = exp([n]) R). Several sessions traverse the whole
path again, each with its own frame; ``repeats`` frames are recorded per
marker and visit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..core.loads import Loads
from ..core.model import Cannula
from ..specs.design import Design
from ..specs.measurements import MeasurementSet, parse_marker
from .calibration import predict_many
from .observation import IDENTITY_FRAME, NO_TOOL, Frame, Nuisance, Tool, observation_of, quaternion_from_matrix


@dataclass(frozen=True)
class SimulatedRow:
    """One row of a measurement file; ``marker`` None for a waypoint."""

    config: str
    rho_mm: np.ndarray
    alpha_deg: np.ndarray
    marker: str | None = None
    session: str = ""
    position_mm: np.ndarray | None = None
    quaternion: np.ndarray | None = None  # scalar first


def random_frame(rng: np.random.Generator) -> Frame:
    """A tracker somewhere in front of the robot: about 20 deg off the base axes, 100-300 mm away."""
    axis = rng.normal(size=3)
    angle = np.radians(rng.uniform(5.0, 25.0))
    return Frame(axis / np.linalg.norm(axis) * angle, rng.normal(0.0, 60.0, size=3) + np.array([0.0, 0.0, 200.0]))


def simulate(design: Design, path: list[tuple[str, np.ndarray, np.ndarray, list[str] | None]], mechanics: str,
             values: dict[str, float], loads: Loads, noise_mm: float = 0.0, noise_deg: float | None = None,
             frames: list[Frame] | None = None, tool: Tool = NO_TOOL, repeats: int = 1, seed: int = 0) -> list[SimulatedRow]:
    """Rows of a measurement file along ``path`` ((label, rho (n,) [mm], alpha (n,) [deg], marker names
    or None for a waypoint) in visiting order), once per frame in ``frames`` (one session each).

    ``values`` are the hidden parameter values (the truth); ``noise_deg`` None writes no orientation.
    """
    frames = list(frames or [IDENTITY_FRAME])
    sessions = [""] if len(frames) == 1 else [f"session{k + 1}" for k in range(len(frames))]
    n = len(design.tubes)
    labels, rho, alpha, waypoint, markers, session_of = [], [], [], [], [], []
    for s in range(len(frames)):
        for label, r, a, names in path:
            labels.append(label)
            rho.append(r)
            alpha.append(a)
            for name in names or []:
                marker = parse_marker(name, n)
                for _ in range(repeats):
                    waypoint.append(len(labels) - 1)
                    markers.append(marker)
                    session_of.append(s)
    M = len(markers)
    data = MeasurementSet("simulated", labels, np.array(rho, float), np.array(alpha, float),
                          np.isin(np.arange(len(labels)), waypoint), np.array(waypoint, int), markers, np.zeros((M, 3)),
                          np.zeros(M, int), point_session=np.array(session_of, int), sessions=sessions)
    nominal = design.robot.nominal
    prediction = predict_many([Cannula(nominal, mechanics, values, loads)], mechanics, data)[0]
    p, R = observation_of(data).seen(prediction.p_base, prediction.R_base, Nuisance(tuple(frames), tool))
    rng = np.random.default_rng(seed)
    p = p + noise_mm * rng.standard_normal(p.shape)
    if noise_deg is not None:
        R = Rotation.from_rotvec(np.radians(noise_deg) * rng.standard_normal((M, 3))).as_matrix() @ R
    quaternions = quaternion_from_matrix(R) if noise_deg is not None else None
    rows: list[SimulatedRow] = []
    points_of = {}
    for j, w in enumerate(waypoint):
        points_of.setdefault(w, []).append(j)
    for w, label in enumerate(labels):
        s = w // len(path)
        if w not in points_of:
            rows.append(SimulatedRow(label, data.rho_mm[w], data.alpha_deg[w], session=sessions[s]))
            continue
        for j in points_of[w]:
            rows.append(SimulatedRow(label, data.rho_mm[w], data.alpha_deg[w], markers[j].name, sessions[s], p[j],
                                     None if quaternions is None else quaternions[j]))
    return rows


@dataclass(frozen=True)
class Simulation:
    """A simulated measurement file: its rows, and the truth that made them (``cannula simulate --truth``)."""

    rows: list[SimulatedRow]
    mechanics: str
    values: dict[str, float]
    frames: list[Frame]
    tool: Tool


def simulate_path_file(design: Design, path_file, mechanics: str, values: dict[str, float], marker_names=None,
                       noise_mm: float = 0.0, noise_deg: float | None = None, sessions: int = 1, frame: str = "random",
                       tool: Tool = NO_TOOL, repeats: int = 1, seed: int = 0, units_as_written: bool = False) -> Simulation:
    """``simulate`` along a configuration, plan or measurement file (``specs.paths.read_path_csv``), measured at
    ``marker_names`` (default: the file's, else the tip) in ``sessions`` sessions, each seen in a frame drawn from
    ``seed`` (``frame`` "random") or in the base frame ("identity")."""
    from ..specs.errors import Problem, SpecError
    from ..specs.paths import read_path_csv

    n = len(design.tubes)
    path = []
    for row in read_path_csv(design, path_file, units_as_written):
        names = None if row.markers is None else (marker_names or row.markers or ["tip"])
        for m in names or []:
            try:
                parse_marker(m, n)
            except ValueError as exc:
                raise SpecError(str(path_file), [Problem("marker", f"{row.label}: {exc}")]) from None
        path.append((row.label, np.array(row.values.rho_mm), np.array(row.values.alpha_deg), names))
    rng = np.random.default_rng(seed)
    frames = [random_frame(rng) if frame == "random" else IDENTITY_FRAME for _ in range(sessions)]
    rows = simulate(design, path, mechanics, values, design.robot.known_loads, noise_mm, noise_deg, frames, tool, repeats, seed + 1)
    return Simulation(rows, mechanics, values, frames, tool)


def measurement_table(rows: list[SimulatedRow], n: int) -> tuple[list[str], list[list[str]]]:
    """Header and cells of the measurement file (docs/formats.md) for ``rows``."""
    oriented = any(r.quaternion is not None for r in rows)
    sessions = any(r.session for r in rows)
    header = ["config"] + [c for i in range(1, n + 1) for c in (f"rho{i}_mm", f"alpha{i}_deg")] + ["marker", "x_mm", "y_mm", "z_mm"]
    header += ["qw", "qx", "qy", "qz"] if oriented else []
    header += ["session"] if sessions else []
    cells = []
    for r in rows:
        row = [r.config] + [repr(float(v)) for pair in zip(r.rho_mm, r.alpha_deg) for v in pair]  # as given: round trip
        if r.marker is None:
            row += ["", "", "", ""] + (["", "", "", ""] if oriented else [])
        else:
            row += [r.marker] + [f"{v:.4f}" for v in r.position_mm]
            row += [f"{v:.6f}" for v in r.quaternion] if oriented and r.quaternion is not None else ([""] * 4 if oriented else [])
        row += [r.session] if sessions else []
        cells.append(row)
    return header, cells
