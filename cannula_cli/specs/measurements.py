"""Measured shapes (CONVENTIONS.md, "Measurement files"): long-format CSV, validated.

One row per measured point, in the order the robot visited the
configurations. Consecutive rows with the same ``config`` and joint values
are one configuration; a row with an empty ``marker`` and empty positions is
a waypoint the robot passed unmeasured. The robot starts at the first row,
reached from the aligned state (every tube at alpha_1).

Every problem is reported with its line. With ``skip_bad_rows`` a row whose
own content is bad (a value, a marker, a duplicate) is left out and listed in
``skipped``; problems with the header or the design never are.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .csv_files import finite_or_none, read_csv_rows
from .design import Design, JointValues
from .errors import FieldError, Problem, SpecError
from .paths import joint_columns

POSITION_COLUMNS = ["x_mm", "y_mm", "z_mm"]
_JOINT_COLUMN = re.compile(r"^(rho|alpha)(\d+)_(mm|deg)$")
_END = re.compile(r"^end(\d+)$")
_ARC = re.compile(r"^s=(.*)$")
MAX_LISTED_PROBLEMS = 20


@dataclass(frozen=True)
class Marker:
    """A measured point's identity: tube ``tube`` (0-based) distal end, or arc length ``s_mm``."""

    name: str
    tube: int | None = None
    s_mm: float | None = None


@dataclass(frozen=True)
class MeasurementSet:
    """A validated measurement file.

    ``rho_mm``, ``alpha_deg`` (K, n): the waypoints in visiting order, with
    ``labels`` (K,) and ``measured`` (K,). Points: ``point_waypoint`` (M,)
    indexes the waypoints, ``markers`` (M,), ``position_mm`` (M, 3) in the
    measurement frame, ``point_line`` (M,) the CSV line of each.
    """

    source: str
    labels: list[str]
    rho_mm: np.ndarray
    alpha_deg: np.ndarray
    measured: np.ndarray
    point_waypoint: np.ndarray
    markers: list[Marker]
    position_mm: np.ndarray
    point_line: np.ndarray
    skipped: list[Problem] = field(default_factory=list)

    @property
    def marker_names(self) -> list[str]:
        return sorted({m.name for m in self.markers}, key=_marker_order)

    @property
    def configuration_count(self) -> int:
        return int(np.sum(self.measured))


def _marker_order(name: str):
    if name == "tip":
        return (0, 0.0)
    if name.startswith("end"):
        return (1, float(name[3:]))
    return (2, float(name[2:]))


def parse_marker(text: str, n: int) -> Marker:
    """``tip``, ``end<i>`` (1..n) or ``s=<mm>``; ValueError with what was expected."""
    if text == "tip":
        return Marker("tip", tube=n - 1)
    end = _END.match(text)
    if end:
        i = int(end.group(1))
        if not 1 <= i <= n:
            raise ValueError(f"marker {text!r} names tube {i}, but the design has tubes 1..{n}")
        return Marker(text, tube=i - 1)
    arc = _ARC.match(text)
    if arc:
        try:
            s = float(arc.group(1))
        except ValueError:
            raise ValueError(f"marker {text!r}: {arc.group(1)!r} is not an arc length in mm") from None
        if not math.isfinite(s) or s < 0:
            raise ValueError(f"marker {text!r}: the arc length must be a finite number >= 0 mm")
        return Marker(f"s={s:g}", s_mm=s)
    raise ValueError(f"unknown marker {text!r}; expected tip, end1..end{n} or s=<arc length in mm>")


def _check_header(path: Path, n: int) -> list[str]:
    """The expected columns; a tube-count mismatch gets its own message."""
    with path.open(newline="", encoding="utf-8") as handle:
        first = handle.readline()
    header = [c.strip() for c in first.strip().split(",")]
    tubes_in_file = {int(m.group(2)) for c in header if (m := _JOINT_COLUMN.match(c))}
    if tubes_in_file and max(tubes_in_file) != n:
        raise SpecError(str(path), [Problem("header", (
            f"the file has joint columns for {max(tubes_in_file)} tube(s) but the design has {n}; "
            f"expected {', '.join(joint_columns(n))}"
        ), 1)])
    return ["config"] + joint_columns(n) + ["marker"] + POSITION_COLUMNS


def read_measurements(design: Design, path: str | Path, skip_bad_rows: bool = False) -> MeasurementSet:
    """Read and validate a measurement CSV against ``design``; SpecError lists every problem."""
    path = Path(path)
    n = len(design.tubes)
    if not path.is_file():
        raise SpecError(str(path), [Problem("", "no such file")])
    expected = _check_header(path, n)
    rows, _ = read_csv_rows(path, expected, [])
    tubes = design.to_core()
    robot_end_mm = lambda rho: float(np.max(np.asarray(rho) + tubes.preshaped_lengths))  # noqa: E731

    fatal: list[Problem] = []
    skipped: list[Problem] = []
    labels, rho_rows, alpha_rows, measured = [], [], [], []
    points: list[tuple[int, Marker, list[float], int]] = []
    seen: dict[tuple[str, str], int] = {}
    finished_configs: set[str] = set()
    current: tuple | None = None  # (config, joints) of the open waypoint

    for line, row in rows:
        if None in row:  # csv puts surplus cells under the key None
            _reject(fatal, skipped, skip_bad_rows, Problem("row", f"has {len(expected) + len(row[None])} cells; the header has {len(expected)}", line))
            continue
        cells = {c: (row.get(c) or "").strip() for c in expected}
        problems = []
        joints = {}
        for c in joint_columns(n):
            value = finite_or_none(cells[c])
            if value is None:
                problems.append(Problem(c, f"{cells[c]!r} is not a finite number", line))
            joints[c] = value
        marker_text = cells["marker"]
        position_texts = [cells[c] for c in POSITION_COLUMNS]
        waypoint_only = marker_text == "" and all(t == "" for t in position_texts)
        marker = position = None
        if not waypoint_only:
            if marker_text == "":
                problems.append(Problem("marker", "is empty but the row has positions; name the marker, or leave the positions empty for a waypoint", line))
            else:
                try:
                    marker = parse_marker(marker_text, n)
                except ValueError as exc:
                    problems.append(Problem("marker", str(exc), line))
            position = []
            for c, text in zip(POSITION_COLUMNS, position_texts):
                value = finite_or_none(text)
                if value is None:
                    problems.append(Problem(c, f"{text!r} is not a finite number" if text else "is empty; a measured point needs x_mm, y_mm and z_mm", line))
                position.append(value)
        if problems:
            for p in problems:
                _reject(fatal, skipped, skip_bad_rows, p)
            continue
        rho = [joints[f"rho{i}_mm"] for i in range(1, n + 1)]
        alpha = [joints[f"alpha{i}_deg"] for i in range(1, n + 1)]
        try:
            design.check_joint_values(JointValues(rho_mm=rho, alpha_deg=alpha), ())
        except FieldError as exc:
            _reject(fatal, skipped, skip_bad_rows, Problem(_column_of(exc.path), exc.message, line))
            continue
        config = cells["config"]
        if marker is not None and marker.s_mm is not None and marker.s_mm > robot_end_mm(rho) + 1e-9:
            _reject(fatal, skipped, skip_bad_rows, Problem("marker", (
                f"{marker_text!r} lies beyond the robot, whose distal end is at s = {robot_end_mm(rho):g} mm "
                f"in this configuration"), line))
            continue
        key = (config, tuple(rho + alpha))
        if waypoint_only:
            if current is not None:
                finished_configs.add(current[0])
            current = None
            labels.append(config or f"waypoint (line {line})")
            rho_rows.append(rho)
            alpha_rows.append(alpha)
            measured.append(False)
            continue
        if current is None or current != key:
            if config == "":
                _reject(fatal, skipped, skip_bad_rows, Problem("config", "is empty; a measured row needs a configuration label", line))
                continue
            if config in finished_configs or (current is not None and current[0] == config):
                _reject(fatal, skipped, skip_bad_rows, Problem("config", (
                    f"{config!r} was used earlier with other joint values or before other rows; "
                    f"give each visit of a configuration its own label"), line))
                continue
            if current is not None:
                finished_configs.add(current[0])
            current = key
            labels.append(config)
            rho_rows.append(rho)
            alpha_rows.append(alpha)
            measured.append(True)
        duplicate_of = seen.get((config, marker.name))
        if duplicate_of is not None:
            _reject(fatal, skipped, skip_bad_rows, Problem("marker", (
                f"duplicate row: configuration {config!r} already has marker {marker.name!r} (line {duplicate_of})"), line))
            continue
        seen[(config, marker.name)] = line
        points.append((len(labels) - 1, marker, position, line))

    if fatal:
        shown = fatal[:MAX_LISTED_PROBLEMS]
        if len(fatal) > len(shown):
            shown.append(Problem("", f"... and {len(fatal) - len(shown)} more problems; rerun with --skip-bad-rows to leave such rows out (each is listed)"))
        raise SpecError(str(path), shown)
    if not points:
        raise SpecError(str(path), [Problem("", "no measured points in the file" + (" after skipping bad rows" if skipped else ""))])
    return MeasurementSet(
        source=str(path),
        labels=labels,
        rho_mm=np.array(rho_rows, dtype=float),
        alpha_deg=np.array(alpha_rows, dtype=float),
        measured=np.array(measured, dtype=bool),
        point_waypoint=np.array([p[0] for p in points], dtype=int),
        markers=[p[1] for p in points],
        position_mm=np.array([p[2] for p in points], dtype=float),
        point_line=np.array([p[3] for p in points], dtype=int),
        skipped=skipped,
    )


def _column_of(field_path: tuple) -> str:
    """The CSV column of a joint-value field path such as ("rho_mm", 1) -> "rho2_mm"."""
    if len(field_path) >= 2 and field_path[0] in ("rho_mm", "alpha_deg"):
        return f"rho{field_path[1] + 1}_mm" if field_path[0] == "rho_mm" else f"alpha{field_path[1] + 1}_deg"
    return "joint values"


def _reject(fatal: list, skipped: list, skip: bool, problem: Problem) -> None:
    (skipped if skip else fatal).append(problem)

