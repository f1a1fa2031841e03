"""Joint-space paths from user input: home, named configurations, flags, CSV files.

A path starts at the design's home configuration and visits each target in
order along straight lines in joint space (the reachable set is convex, so a
straight line between reachable configurations stays reachable).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .design import Design, JointValues
from .errors import Problem, SpecError
from .columns import OPTIONAL_COLUMNS, POSITION_COLUMNS, joint_columns, joint_unit_suspicions, refuse_suspicious_units
from .csv_files import finite_number, read_csv_rows
from .loading import joint_values_from_lists


@dataclass(frozen=True)
class JointPath:
    """Waypoints in file units, the first being home: labels, rho (W, n) [mm], alpha (W, n) [deg]."""

    labels: list[str]
    rho_mm: np.ndarray
    alpha_deg: np.ndarray

    @property
    def alpha_rad(self) -> np.ndarray:
        return np.radians(self.alpha_deg)


def path_from_home(design: Design, targets: list[tuple[str, JointValues]]) -> JointPath:
    home = design.joints.home
    labels = ["home"] + [label for label, _ in targets]
    rho = [home.rho_mm] + [t.rho_mm for _, t in targets]
    alpha = [home.alpha_deg] + [t.alpha_deg for _, t in targets]
    return JointPath(labels, np.array(rho, dtype=float), np.array(alpha, dtype=float))


def parse_number_list(text: str, option: str, count: int, source: str, each: str = "one per tube (outermost first)") -> list[float]:
    """``"30,40"`` -> [30.0, 40.0]; a clear SpecError otherwise, saying what the ``count`` values are (``each``)."""
    parts = [p.strip() for p in text.split(",")]
    values = []
    for p in parts:
        try:
            v = float(p)
        except ValueError:
            raise SpecError(source, [Problem(option, f"{p!r} is not a number; expected {count} comma-separated numbers")]) from None
        if not math.isfinite(v):
            raise SpecError(source, [Problem(option, f"{p!r} is not a finite number")])
        values.append(v)
    if len(values) != count:
        raise SpecError(source, [Problem(option, f"{text!r} has {len(values)} values; expected {count}, {each}")])
    return values


def target_from_flags(design: Design, rho: str | None, alpha: str | None, design_path: str,
                      units_as_written: bool = False) -> JointValues:
    """A single target from ``--rho``/``--alpha``; an omitted one keeps the home value. The path home -> target
    is held to the joint-unit rule of files (``measurements.joint_unit_suspicions``) where a given rotation is not a
    whole number of degrees ("--alpha 0,3.49" looks like radians; "--alpha 0,5" is five degrees), unless
    ``units_as_written``."""
    n = len(design.tubes)
    home = design.joints.home
    rho_mm = parse_number_list(rho, "--rho", n, design_path) if rho is not None else home.rho_mm
    alpha_deg = parse_number_list(alpha, "--alpha", n, design_path) if alpha is not None else home.alpha_deg
    if alpha is not None:
        refuse_radian_looking(design, rho_mm, alpha_deg, "--alpha", design_path, units_as_written)
    return joint_values_from_lists(design, rho_mm, alpha_deg, design_path, "--rho/--alpha")


def refuse_radian_looking(design: Design, rho_mm, alpha_deg, option: str, source: str, units_as_written: bool) -> None:
    """The joint-unit rule of files (``measurements.joint_unit_suspicions``) for joints given on the command line,
    on the path from home to them, where a rotation is not a whole number of degrees ("0,3.49" looks like radians;
    "0,5" is five degrees): a SpecError naming ``option`` unless ``units_as_written``."""

    if all(a == round(a) for a in alpha_deg):
        return
    home = design.joints.home
    suspicions = [p for p in joint_unit_suspicions(design, np.array([home.rho_mm, rho_mm], dtype=float),
                                                   np.array([home.alpha_deg, alpha_deg], dtype=float))
                  if p.field == "alpha<i>_deg"]
    refuse_suspicious_units(source, [Problem(option, p.message.replace("the file must give", f"{option} takes"))
                                     for p in suspicions], units_as_written)


def configuration_from_text(design: Design, text: str, option: str, source: str,
                            units_as_written: bool = False) -> tuple[str, JointValues]:
    """``home``, a named configuration of the design, or joint values ``rho1,alpha1,rho2,alpha2,...`` [mm, deg]
    (a configuration file's column order), checked against the joint limits and, beside home, the joint-unit
    rule of files (``refuse_radian_looking``); (label, values)."""
    names = ["home"] + list(design.joints.configurations)
    text = text.strip()
    if text in names:
        return text, design.named_configuration(text)
    n = len(design.tubes)
    if "," not in text:
        raise SpecError(source, [Problem(option, f"{text!r} is not a configuration of the design; expected one of {names}, "
                                                 f"or {2 * n} joint values {','.join(joint_columns(n))}")])
    values = parse_number_list(text, option, 2 * n, source, f"the joint values {','.join(joint_columns(n))}")
    rho_mm, alpha_deg = values[0::2], values[1::2]
    refuse_radian_looking(design, rho_mm, alpha_deg, option, source, units_as_written)
    return text, joint_values_from_lists(design, rho_mm, alpha_deg, source, option)


@dataclass(frozen=True)
class PathRow:
    """One row of a path: its label and joint values, and the markers measured there.

    ``markers`` is None for a waypoint passed unmeasured (a measurement or plan
    file's row with an empty marker), an empty list where the file does not
    say (a configuration file), else the marker names in file order.
    """

    label: str
    values: JointValues
    markers: list[str] | None


def read_path_csv(design: Design, path: str | Path, units_as_written: bool = False) -> list[PathRow]:
    """A configuration file (``config`` optional, then rho<i>_mm, alpha<i>_deg, one row each), or a
    measurement or plan file, whose consecutive rows of one configuration are one visit with their
    markers (its positions and other columns are not read). Joint values that look like radians or metres are
    refused as a measurement file's are (``measurements.joint_unit_suspicions``), unless ``units_as_written``."""

    path = Path(path)
    n = len(design.tubes)
    expected = joint_columns(n)
    rows, header = read_csv_rows(path, expected, lambda header: ["config"] + (
        ["marker"] + POSITION_COLUMNS + OPTIONAL_COLUMNS if "marker" in header else []))
    measurement_like = "marker" in header
    out: list[PathRow] = []
    for line, row in rows:
        if None in row:
            raise SpecError(str(path), [Problem("row", f"has {len(expected) + len(row[None])} or more cells; the header has fewer", line)])
        values = {}
        for col in expected:
            text = (row.get(col) or "").strip()
            values[col] = finite_number(text, col, path, line)
        rho = [values[f"rho{i}_mm"] for i in range(1, n + 1)]
        alpha = [values[f"alpha{i}_deg"] for i in range(1, n + 1)]
        label = (row.get("config") or "").strip() or f"row {line}"
        try:
            jv = joint_values_from_lists(design, rho, alpha, str(path), "row")
        except SpecError as exc:
            raise SpecError(str(path), [Problem(p.field, p.message, line) for p in exc.problems]) from None
        marker = (row.get("marker") or "").strip()
        if not measurement_like:
            out.append(PathRow(label, jv, []))
        elif marker == "":
            out.append(PathRow(label if row.get("config", "").strip() else f"waypoint (line {line})", jv, None))
        elif out and out[-1].markers is not None and out[-1].label == label and out[-1].values == jv:
            if marker not in out[-1].markers:
                out[-1].markers.append(marker)
        else:
            out.append(PathRow(label, jv, [marker]))
    if not out:
        raise SpecError(str(path), [Problem("", "no configurations in the file")])
    rho = np.array([row.values.rho_mm for row in out], dtype=float)
    alpha = np.array([row.values.alpha_deg for row in out], dtype=float)
    refuse_suspicious_units(path, joint_unit_suspicions(design, rho, alpha), units_as_written)
    return out


def read_configurations_csv(design: Design, path: str | Path, units_as_written: bool = False) -> list[tuple[str, JointValues]]:
    """Configurations in file order (``read_path_csv``), each visit once, waypoints included."""
    return [(row.label, row.values) for row in read_path_csv(design, path, units_as_written)]


def configurations_csv_text(n: int, labels: list[str], rho_mm: np.ndarray, alpha_deg: np.ndarray) -> str:
    """A configuration file (``read_configurations_csv`` reads it back): config, rho<i>_mm, alpha<i>_deg."""
    import csv
    import io

    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(["config"] + joint_columns(n))
    for label, rho, alpha in zip(labels, rho_mm, alpha_deg):
        writer.writerow([label] + [f"{v:.6g}" for pair in zip(rho, alpha) for v in pair])
    return text.getvalue()


@dataclass(frozen=True)
class Target:
    """A point the tip should reach [mm, base frame], optionally with the direction the tip should point."""

    label: str
    point_mm: np.ndarray
    direction: np.ndarray | None


TARGET_COLUMNS = ["x_mm", "y_mm", "z_mm"]
TARGET_OPTIONAL = ["target", "dx", "dy", "dz"]


TARGET_BOUND_MM = 10_000.0  # a target 10 m from the base is a units slip


def checked_target(point, direction, source: str, point_field: str, direction_field: str, line: int | None = None):
    """A target point (3,) [mm] within +-TARGET_BOUND_MM and its approach direction (3,) as a unit vector (or None);
    SpecError naming the field otherwise. The direction is scaled before its norm, so 1e308 or 1e-300 is a direction."""
    point = np.asarray(point, dtype=float)
    if np.any(np.abs(point) > TARGET_BOUND_MM):
        raise SpecError(source, [Problem(point_field, (
            f"({', '.join(f'{v:g}' for v in point)}) mm: expected coordinates within +-{TARGET_BOUND_MM:,.0f} mm of the base"), line)])
    if direction is None:
        return point, None
    direction = np.asarray(direction, dtype=float)
    largest = float(np.max(np.abs(direction)))
    if largest == 0:
        raise SpecError(source, [Problem(direction_field, "(0, 0, 0) is not a direction", line)])
    scaled = direction / largest
    return point, scaled / np.linalg.norm(scaled)


def read_targets_csv(path: str | Path) -> list[Target]:
    """A target file: x_mm, y_mm, z_mm, optionally a ``target`` label and an approach direction dx, dy, dz."""
    path = Path(path)
    rows, header = read_csv_rows(path, TARGET_COLUMNS, TARGET_OPTIONAL)
    direction_columns = [c for c in ("dx", "dy", "dz") if c in header]
    if direction_columns and len(direction_columns) != 3:
        raise SpecError(str(path), [Problem("header", f"has {direction_columns}: an approach direction needs all of dx, dy, dz", 1)])
    targets = []
    for line, row in rows:
        if None in row:
            raise SpecError(str(path), [Problem("row", "has more cells than the header", line)])
        point = np.array([finite_number((row.get(c) or "").strip(), c, path, line) for c in TARGET_COLUMNS])
        direction = None
        if direction_columns and any((row.get(c) or "").strip() for c in ("dx", "dy", "dz")):
            direction = np.array([finite_number((row.get(c) or "").strip(), c, path, line) for c in ("dx", "dy", "dz")])
        point, direction = checked_target(point, direction, str(path), "x_mm,y_mm,z_mm", "dx,dy,dz", line)
        label = (row.get("target") or "").strip() or f"target_{len(targets) + 1}"
        targets.append(Target(label, point, direction))
    if not targets:
        raise SpecError(str(path), [Problem("rows", "no target; expected one row per target", 2)])
    return targets
