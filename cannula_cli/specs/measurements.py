"""Measured shapes and poses: the long-format measurement CSV, validated (docs/formats.md).

One row per measured point, in the order the robot visited the
configurations. Consecutive rows with the same ``session``, ``config`` and
joint values are one visit of a configuration; several rows of one marker in
a visit are repeated frames (all of them are fitted, and their spread is a
noise estimate). A row with an empty ``marker`` and empty positions is a
waypoint the robot passed unmeasured. The robot starts at the first row,
reached from the aligned state (every tube at alpha_1), and follows the rows
in order across sessions.

Optional columns: ``qw,qx,qy,qz`` (a unit quaternion, scalar first: the
marker frame in the measurement frame), ``sigma_mm`` (the row's position
uncertainty, 1 sigma per coordinate), ``session`` (a label; each session has
its own measurement frame) and ``valid`` (the tracker's flag; invalid rows
are left out and listed, their configuration stays on the path).

Every problem is reported with its line, grouped: one line per
configuration, column and cause, with the count of rows. With
``skip_bad_rows`` a row whose own content is bad is left out and listed in
``skipped``; problems with the header or the design never are. With
``allow_outside_limits`` a configuration outside the design's joint limits is
kept with a warning (one per configuration); outside the reachable joint
space it is always an error.

Numbers that look like radians or metres (``_unit_suspicions``) are refused
with the conversion that fixes them; with ``units_as_written`` they are read
as degrees and millimetres all the same, and every result repeats the warning.
"""

from __future__ import annotations

import re
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from .csv_files import finite_or_none, plain_csv_columns, read_csv_table, read_csv_text
from .design import JOINT_BOUND, Design, JointValues
from .errors import FieldError, Problem, SpecError
from ..core.joints import in_joint_space
from .columns import (OPTIONAL_COLUMNS, POSITION_COLUMNS, QUATERNION_COLUMNS, UNITS_FLAG, joint_columns,
                      joint_unit_suspicions, refuse_suspicious_units, refused)

QUATERNION_NORM_TOLERANCE = 1e-2  # trackers write unit quaternions to a few digits
_JOINT_COLUMN = re.compile(r"^(rho|alpha)(\d+)_(mm|deg)$")
_END = re.compile(r"^end(\d+)$")
_ARC = re.compile(r"^s=(.*)$")
_TRUE, _FALSE = ("true", "1"), ("false", "0")
MAX_LISTED_PROBLEMS = 20


@dataclass(frozen=True)
class Marker:
    """A measured point's identity: tube ``tube`` (0-based) distal end, arc length ``s_mm``, or the tool.

    The ``tool`` marker sits at an unknown fixed offset from the tip, in the tip frame (the innermost tube's
    material frame: it turns with that tube).
    """

    name: str
    tube: int | None = None
    s_mm: float | None = None
    tool: bool = False


@dataclass(frozen=True)
class MeasurementSet:
    """A validated measurement file.

    Waypoints (W): ``labels``, ``rho_mm``, ``alpha_deg`` (W, n) in visiting
    order, ``measured`` (W,). Points (M): ``point_waypoint`` indexes the
    waypoints, ``markers``, ``position_mm`` (M, 3) in the measurement frame,
    ``quaternion`` (M, 4) scalar first (NaN rows: no orientation measured),
    ``sigma_mm`` (M,) (NaN: not given), ``point_session`` indexes
    ``sessions``, ``point_line`` the CSV line of each point.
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
    quaternion: np.ndarray | None = None
    sigma_mm: np.ndarray | None = None
    point_session: np.ndarray | None = None
    sessions: list[str] = field(default_factory=lambda: [""])
    skipped: list[Problem] = field(default_factory=list)  # rows left out: bad (with skip_bad_rows) or flagged invalid
    warnings: list[Problem] = field(default_factory=list)  # kept, but worth a look

    def __post_init__(self):
        M = len(self.markers)
        if self.quaternion is None:
            object.__setattr__(self, "quaternion", np.full((M, 4), np.nan))
        if self.sigma_mm is None:
            object.__setattr__(self, "sigma_mm", np.full(M, np.nan))
        if self.point_session is None:
            object.__setattr__(self, "point_session", np.zeros(M, dtype=int))

    @property
    def marker_names(self) -> list[str]:
        return sorted({m.name for m in self.markers}, key=_marker_order)

    @property
    def configuration_count(self) -> int:
        return int(np.sum(self.measured))

    @property
    def has_orientation(self) -> np.ndarray:
        """(M,) whether each point carries a measured orientation."""
        return np.all(np.isfinite(self.quaternion), axis=1)

    @property
    def has_tool(self) -> bool:
        return any(m.tool for m in self.markers)

    def sessions_subset(self, keep: list[int]) -> "MeasurementSet":
        """The same path with only the points of sessions ``keep`` (indices into ``sessions``), renumbered."""
        mine = np.isin(self.point_session, keep)
        renumber = np.full(len(self.sessions), -1)
        renumber[list(keep)] = np.arange(len(keep))
        part = self.subset(mine)
        return dataclasses.replace(part, point_session=renumber[part.point_session], sessions=[self.sessions[k] for k in keep])

    def subset(self, keep: np.ndarray) -> "MeasurementSet":
        """The same path with only the points ``keep`` (M,) bool."""
        keep = np.asarray(keep, dtype=bool)
        return MeasurementSet(
            self.source, self.labels, self.rho_mm, self.alpha_deg,
            np.isin(np.arange(len(self.labels)), self.point_waypoint[keep]),
            self.point_waypoint[keep], [m for m, k in zip(self.markers, keep) if k], self.position_mm[keep],
            self.point_line[keep], self.quaternion[keep], self.sigma_mm[keep], self.point_session[keep],
            self.sessions, self.skipped, self.warnings)


    def path_prefix(self, waypoints: int) -> "MeasurementSet":
        """The path's first ``waypoints`` waypoints and their points: what the robot does there does not depend
        on what follows, so a model predicts them as it does on the whole path."""
        keep = self.point_waypoint < waypoints
        return MeasurementSet(
            self.source, self.labels[:waypoints], self.rho_mm[:waypoints], self.alpha_deg[:waypoints],
            self.measured[:waypoints], self.point_waypoint[keep], [m for m, k in zip(self.markers, keep) if k],
            self.position_mm[keep], self.point_line[keep], self.quaternion[keep], self.sigma_mm[keep],
            self.point_session[keep], self.sessions, self.skipped, self.warnings)


def _marker_order(name: str):
    if name == "tip":
        return (0, 0.0)
    if name == "tool":
        return (1, 0.0)
    if name.startswith("end"):
        return (2, float(name[3:]))
    return (3, float(name[2:]))


def parse_marker(text: str, n: int) -> Marker:
    """``tip``, ``tool``, ``end<i>`` (1..n) or ``s=<mm>``; ValueError with what was expected."""
    if text == "tip":
        return Marker("tip", tube=n - 1)
    if text == "tool":
        return Marker("tool", tube=n - 1, tool=True)
    end = _END.match(text)
    if end:
        i = int(end.group(1))
        if not 1 <= i <= n:
            raise ValueError(f"marker {text!r} names tube {i}, but the design has tubes 1..{n}")
        return Marker(text, tube=i - 1)
    arc = _ARC.match(text)
    if arc:
        s = finite_or_none(arc.group(1))
        if s is None:
            raise ValueError(f"marker {text!r}: {arc.group(1)!r} is not a finite arc length in mm")
        if s < 0:
            raise ValueError(f"marker {text!r}: the arc length must be >= 0 mm")
        return Marker(f"s={s:g}", s_mm=s)
    raise ValueError(f"unknown marker {text!r}; expected tip, tool, end1..end{n} or s=<arc length in mm>")


def _check_header(path: Path, header: list[str], n: int) -> list[str]:
    """The columns of the file; a tube-count mismatch, a missing or an unknown column is refused."""
    tubes_in_file = {int(m.group(2)) for c in header if (m := _JOINT_COLUMN.match(c))}
    if tubes_in_file and max(tubes_in_file) != n:
        raise SpecError(str(path), [Problem("header", (
            f"the file has joint columns for {max(tubes_in_file)} tube(s) but the design has {n}; "
            f"expected {', '.join(joint_columns(n))}"
        ), 1)])
    required = ["config"] + joint_columns(n) + ["marker"] + POSITION_COLUMNS
    missing = [c for c in required if c not in header]
    extra = [c for c in header if c not in required and c not in OPTIONAL_COLUMNS]
    if missing or extra:
        what = ([f"missing columns {missing}"] if missing else []) + ([f"unknown columns {extra}"] if extra else [])
        raise SpecError(str(path), [Problem("header", "; ".join(what) + (
            f"; expected {required} and optionally {OPTIONAL_COLUMNS}"), 1)])
    quaternion = [c for c in QUATERNION_COLUMNS if c in header]
    if quaternion and len(quaternion) != 4:
        raise SpecError(str(path), [Problem("header", (
            f"has {quaternion} but not {[c for c in QUATERNION_COLUMNS if c not in header]}; an orientation "
            f"needs all four quaternion columns qw, qx, qy, qz (scalar first)"), 1)])
    return required


def read_measurements(design: Design, path: str | Path, skip_bad_rows: bool = False,
                      allow_outside_limits: bool = False, units_as_written: bool = False) -> MeasurementSet:
    """Read and validate a measurement CSV against ``design``; SpecError lists every problem (grouped)."""
    path = Path(path)
    n = len(design.tubes)
    if not path.is_file():
        raise SpecError(str(path), [Problem("", "no such file" if not path.exists() else "is not a file")])
    text = read_csv_text(path)
    plain = plain_csv_columns(path, text)
    if plain is not None:
        _check_header(path, plain[0], n)
        clean = read_clean(design, path, *plain, units_as_written=units_as_written)
        if clean is not None:
            return clean
    header, table = read_csv_table(path, text)
    _check_header(path, header, n)
    tubes = design.robot.nominal
    has = set(header)

    fatal: list[tuple[str, Problem]] = []  # (configuration, problem), grouped at the end
    skipped: list[tuple[str, Problem]] = []
    warnings: list[tuple[str, Problem]] = []
    labels, rho_rows, alpha_rows = [], [], []
    points: list[dict] = []
    session_names: list[str] = []
    visit_of: dict[tuple[str, str], tuple] = {}  # (session, config) -> joint values of its visits
    first_row: dict[tuple, tuple[int, tuple]] = {}  # (waypoint, marker) -> (line, values) of its first row
    outside_reported: set[tuple] = set()
    current: tuple | None = None  # (session, config, joints) of the open waypoint
    seen_rho, seen_alpha = [], []  # every row's joint values, bad rows' too: a units slip shows there
    measured_lines: set[int] = set()

    def reject(config, problem):
        (skipped if skip_bad_rows else fatal).append((config, problem))

    for line, cells in table:
        if len(cells) > len(header):
            reject(f"line {line}", Problem("row", f"has {len(cells)} cells; the header has {len(header)}", line))
            continue
        row = {c: (v or "").strip() for c, v in zip(header, cells)}
        config = row.get("config", "")
        group = config or f"line {line}"
        problems = []
        joints = {}
        for c in joint_columns(n):
            value = finite_or_none(row.get(c, ""))
            if value is None:
                problems.append(Problem(c, f"{row.get(c, '')!r} is not a finite number", line))
            joints[c] = value
        marker_text = row.get("marker", "")
        position_texts = [row.get(c, "") for c in POSITION_COLUMNS]
        quaternion_texts = [row.get(c, "") for c in QUATERNION_COLUMNS] if "qw" in has else ["", "", "", ""]
        waypoint_only = marker_text == "" and all(t == "" for t in position_texts)
        marker = position = quaternion = None
        sigma = float("nan")
        session = row.get("session", "")
        valid = True
        if waypoint_only:
            if any(quaternion_texts) or row.get("sigma_mm", ""):
                problems.append(Problem("marker", "is empty (a waypoint) but the row has an orientation or sigma_mm; "
                                        "name the marker or clear them", line))
        else:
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
            quaternion, problem = _parse_quaternion(quaternion_texts, line)
            if problem is not None:
                problems.append(problem)
            if "sigma_mm" in has and row["sigma_mm"] != "":
                sigma = finite_or_none(row["sigma_mm"])
                if sigma is None or sigma <= 0:
                    problems.append(Problem("sigma_mm", f"{row['sigma_mm']!r}: expected a position uncertainty > 0 mm (or leave it empty)", line))
                    sigma = float("nan")
            if "session" in has and session == "":
                problems.append(Problem("session", "is empty; the file has a session column, so give every measured row its session", line))
            if "valid" in has:
                flag = row["valid"].lower()
                if flag not in _TRUE + _FALSE:
                    problems.append(Problem("valid", f"{row['valid']!r}: expected true or false (1 or 0)", line))
                valid = flag in _TRUE
        if not waypoint_only:
            measured_lines.add(line)
        if all(v is not None for v in joints.values()):
            seen_rho.append([joints[f"rho{i}_mm"] for i in range(1, n + 1)])
            seen_alpha.append([joints[f"alpha{i}_deg"] for i in range(1, n + 1)])
        if problems:
            for p in problems:
                reject(group, p)
            continue
        rho = [joints[f"rho{i}_mm"] for i in range(1, n + 1)]
        alpha = [joints[f"alpha{i}_deg"] for i in range(1, n + 1)]
        try:
            values = JointValues(rho_mm=rho, alpha_deg=alpha)
            design.check_joint_values(values, (), limits=not allow_outside_limits)
        except ValidationError as exc:
            for e in exc.errors():
                reject(group, Problem(_column_of(tuple(e["loc"])), e["msg"].removeprefix("Value error, "), line))
            continue
        except FieldError as exc:
            reject(group, Problem(_column_of(exc.path), exc.message, line))
            continue
        if allow_outside_limits:
            try:
                design.check_joint_values(values, ())
            except FieldError as exc:
                key = (session, config, tuple(rho + alpha))
                if key not in outside_reported:
                    outside_reported.add(key)
                    warnings.append((group, Problem(_column_of(exc.path), exc.message + "; kept (--allow-outside-limits)", line)))
        end_mm = float(np.max(np.asarray(rho) + tubes.preshaped_lengths))
        if marker is not None and marker.s_mm is not None and marker.s_mm > end_mm + 1e-9:
            reject(group, Problem("marker", (
                f"{marker_text!r} lies beyond the robot, whose distal end is at s = {end_mm:g} mm "
                f"in this configuration"), line))
            continue
        key = (session, config, tuple(rho + alpha))
        if waypoint_only:
            current = None
            labels.append(config or f"waypoint (line {line})")
            rho_rows.append(rho)
            alpha_rows.append(alpha)
            continue
        if current != key:
            if config == "":
                reject(group, Problem("config", "is empty; a measured row needs a configuration label", line))
                continue
            earlier = visit_of.get((session, config))
            if earlier is not None and earlier != key[2]:
                where = f" in session {session!r}" if session else ""
                reject(group, Problem("config", (
                    f"{config!r} was used earlier{where} with other joint values; give each configuration its own label "
                    f"(a label may be visited again only with the same joint values)"), line))
                continue
            visit_of[(session, config)] = key[2]
            current = key
            labels.append(config)
            rho_rows.append(rho)
            alpha_rows.append(alpha)
        if not valid:
            skipped.append((group, Problem("valid", f"the tracker flagged this {marker.name} row invalid; left out", line)))
            continue
        if session not in session_names:
            session_names.append(session)
        waypoint = len(labels) - 1
        numbers = tuple(position) + tuple(np.nan_to_num(quaternion, nan=np.inf))
        first = first_row.get((waypoint, marker.name))
        if first is None:
            first_row[(waypoint, marker.name)] = (line, numbers)
        elif first[1] == numbers:
            warnings.append((group, Problem("marker", (
                f"repeats line {first[0]} exactly (every value identical): a copy of a row rather than a new "
                f"frame? kept as a repeated measurement"), line)))
        points.append(dict(waypoint=waypoint, marker=marker, position=position, quaternion=quaternion,
                           sigma=sigma, session=session_names.index(session), line=line))

    if fatal:
        suspicions = [] if units_as_written else _unit_suspicions(
            design, np.array(seen_rho, dtype=float).reshape(-1, n), np.array(seen_alpha, dtype=float).reshape(-1, n),
            np.zeros((0, 3)))  # the rows' configurations may be outside the joint space: no tip to compare with
        shown = _grouped(fatal)
        every_row = measured_lines <= {p.line for _, p in fatal}
        listed = 3 if suspicions else MAX_LISTED_PROBLEMS  # a unit slip is the news; a few of the rows it breaks show how
        if len(shown) > listed:
            rest = len(shown) - listed
            hint = ("every measured row has a problem, so --skip-bad-rows would leave nothing" if every_row else
                    "calibrate and diagnose --skip-bad-rows leave such rows out, each listed")
            shown = shown[:listed] + [Problem("", f"... and {rest} more problems ({hint})")]
        raise SpecError(str(path), [refused(p) for p in suspicions] + shown)
    if not points:
        raise SpecError(str(path), [Problem("", "no measured points in the file" + (" after leaving rows out" if skipped else ""))])
    measured = np.zeros(len(labels), dtype=bool)
    measured[[p["waypoint"] for p in points]] = True
    warnings += _units_read_as_written(path, _unit_suspicions(
        design, np.array(rho_rows, dtype=float), np.array(alpha_rows, dtype=float),
        np.array([p["position"] for p in points], dtype=float)), units_as_written)
    return MeasurementSet(
        source=str(path),
        labels=labels,
        rho_mm=np.array(rho_rows, dtype=float),
        alpha_deg=np.array(alpha_rows, dtype=float),
        measured=measured,
        point_waypoint=np.array([p["waypoint"] for p in points], dtype=int),
        markers=[p["marker"] for p in points],
        position_mm=np.array([p["position"] for p in points], dtype=float),
        point_line=np.array([p["line"] for p in points], dtype=int),
        quaternion=np.array([p["quaternion"] for p in points], dtype=float),
        sigma_mm=np.array([p["sigma"] for p in points], dtype=float),
        point_session=np.array([p["session"] for p in points], dtype=int),
        sessions=session_names or [""],
        skipped=_grouped(skipped),
        warnings=_grouped(warnings),
    )


def _unit_suspicions(design: Design, rho_mm: np.ndarray, alpha_deg: np.ndarray, position_mm: np.ndarray) -> list[Problem]:
    """Numbers that look like radians or metres although the file says degrees and millimetres, each with
    the conversion that fixes it: the joints' (``joint_unit_suspicions``) and the measured points'."""
    from ..core.forward import tip_positions

    out = joint_unit_suspicions(design, rho_mm, alpha_deg)
    if any(p.field == "rho<i>_mm" for p in out) or len(position_mm) < 2:
        return out
    # points a thousandth as far apart as the nominal robot's tip moves between the same configurations: metres
    sample = np.unique(np.linspace(0, len(rho_mm) - 1, min(len(rho_mm), 200)).astype(int))
    tips = tip_positions(design.robot.nominal, rho_mm[sample], np.radians(alpha_deg[sample]))  # rigid: theta = alpha
    predicted_mm = float(np.max(np.ptp(tips, axis=0)))
    measured = float(np.max(np.ptp(position_mm, axis=0)))
    if predicted_mm > 2.0 and 0 < measured < 0.02 * predicted_mm:
        out.append(Problem("x_mm,y_mm,z_mm", (
            f"the measured points spread over {measured:.3g} only, where the robot's tip moves {predicted_mm:.0f} mm "
            f"between these configurations: they look like metres; the file must give millimetres (multiply by 1000)")))
    return out


def _units_read_as_written(path: Path, suspicions: list[Problem], units_as_written: bool) -> list[tuple[str, Problem]]:
    """``suspicions`` refused (SpecError), or with ``units_as_written`` kept as warnings every result repeats."""
    refuse_suspicious_units(path, suspicions, units_as_written)
    return [("", Problem(p.field, f"{p.message}; read as written ({UNITS_FLAG})")) for p in suspicions]


def _parse_quaternion(texts: list[str], line: int) -> tuple[np.ndarray, Problem | None]:
    """(qw, qx, qy, qz) normalised, NaN if the row has none; a Problem for a partial or non-unit one."""
    nothing = np.full(4, np.nan)
    if all(t == "" for t in texts):
        return nothing, None
    values = [finite_or_none(t) for t in texts]
    if any(v is None for v in values):
        bad = [f"{c}={t!r}" for c, t, v in zip(QUATERNION_COLUMNS, texts, values) if v is None]
        return nothing, Problem("qw,qx,qy,qz", (
            f"{', '.join(bad)}: an orientation needs four finite numbers (or leave all four empty)"), line)
    q, norm = _normalised(np.array([values]))
    if abs(norm[0] - 1.0) > QUATERNION_NORM_TOLERANCE:
        return nothing, Problem("qw,qx,qy,qz", (
            f"has norm {norm[0]:.4g}; expected a unit quaternion (within {QUATERNION_NORM_TOLERANCE:g}), scalar first"), line)
    return q[0], None


def _normalised(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quaternions (N, 4) divided by their norms, and the norms (N,) (one formula for every reader)."""
    norm = np.sqrt(np.sum(q * q, axis=1))
    return q / norm[:, None], norm


def read_clean(design: Design, path: Path, header: list[str], cells: dict[str, list[str]],
                units_as_written: bool = False) -> MeasurementSet | None:
    """``read_measurements`` of a plain file (``plain_csv_columns``) in which nothing needs a word: every row a
    measured point whose cells are valid, every configuration inside the limits and the joint space, no
    label reused with other joint values, no row flagged invalid. Column by column, for files of many rows;
    None at the first thing that needs a word, and the row-by-row reader then says it (or if the file is
    fine after all, reads it as this would: a test holds the two to the same result on every file)."""
    n = len(design.tubes)
    tubes = design.robot.nominal
    R = len(cells["config"])

    def numbers(name):
        try:
            values = np.array(cells[name], dtype=float)  # float() of each cell, as the row-by-row reader's
        except ValueError:
            return None
        return values if np.all(np.isfinite(values)) else None

    columns = {name: np.char.strip(np.array(cells[name], dtype=str)) for name in header
               if name in ("config", "marker", "session", "valid", "sigma_mm") or name in QUATERNION_COLUMNS}

    rho = [numbers(f"rho{i}_mm") for i in range(1, n + 1)]
    alpha = [numbers(f"alpha{i}_deg") for i in range(1, n + 1)]
    position = [numbers(c) for c in POSITION_COLUMNS]
    if any(v is None for v in rho + alpha + position):
        return None
    rho, alpha, position = np.column_stack(rho), np.column_stack(alpha), np.column_stack(position)
    if np.any(np.abs(rho) > JOINT_BOUND["rho_mm"]) or np.any(np.abs(alpha) > JOINT_BOUND["alpha_deg"]):
        return None
    config = columns["config"]
    marker_text = columns["marker"]
    if np.any(config == "") or np.any(marker_text == ""):
        return None  # a waypoint, or a row without its label or marker
    names, marker_code = np.unique(marker_text, return_inverse=True)
    try:
        kinds = [parse_marker(str(name), n) for name in names]
    except ValueError:
        return None
    quaternion = np.full((R, 4), np.nan)
    if "qw" in columns:
        texts = np.column_stack([columns[c] for c in QUATERNION_COLUMNS])
        given = texts != ""
        oriented = np.all(given, axis=1)
        if np.any(given.any(axis=1) & ~oriented):
            return None
        try:
            q = np.array([[float(v) for v in row] for row in texts[oriented]], dtype=float).reshape(-1, 4) \
                if not oriented.all() else np.column_stack([np.array(cells[c], dtype=float) for c in QUATERNION_COLUMNS])
        except ValueError:
            return None
        q, norm = _normalised(q)
        if not np.all(np.isfinite(q)) or np.any(np.abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE):
            return None
        quaternion[oriented] = q
    sigma = np.full(R, np.nan)
    if "sigma_mm" in columns:
        stated = columns["sigma_mm"] != ""
        try:
            sigma[stated] = [float(v) for v in columns["sigma_mm"][stated]]
        except ValueError:
            return None
        if not np.all(np.isfinite(sigma[stated]) & (sigma[stated] > 0)):
            return None
    session = columns.get("session", np.full(R, "", dtype=str))
    if "session" in columns and np.any(session == ""):
        return None
    if "valid" in columns and not np.all(np.isin(np.char.lower(columns["valid"]), _TRUE)):
        return None  # a flagged or unreadable row: the row-by-row reader lists it
    # a visit: consecutive rows of one session, label and joint values
    joints = np.hstack([rho, alpha])
    new_visit = np.ones(R, dtype=bool)
    new_visit[1:] = (session[1:] != session[:-1]) | (config[1:] != config[:-1]) | np.any(joints[1:] != joints[:-1], axis=1)
    first = np.flatnonzero(new_visit)
    # a label visited again must come with the same joint values
    labelled = np.char.add(np.char.add(session[first], "\x1f"), config[first])
    _, first_of_label, label_index = np.unique(labelled, return_index=True, return_inverse=True)
    if np.any(joints[first] != joints[first][first_of_label[label_index]]):
        return None
    visit_rho, visit_alpha = rho[first], alpha[first]
    limits = design.joints.limits
    for values, bounds in ((visit_rho, limits.rho_mm), (visit_alpha, limits.alpha_deg)):
        if bounds is not None:
            low, high = np.array(bounds, dtype=float).T
            if np.any((values < low - 1e-9) | (values > high + 1e-9)):
                return None
    L = np.array([t.L for t in tubes.tubes])
    if not np.all(in_joint_space(L, tubes.preshaped_lengths, visit_rho)):
        return None
    s_mm = np.array([np.nan if k.s_mm is None else k.s_mm for k in kinds])[marker_code]
    end_mm = np.max(rho + tubes.preshaped_lengths, axis=1)
    if np.any(s_mm > end_mm + 1e-9):
        return None
    waypoint = np.cumsum(new_visit) - 1
    line = np.arange(2, R + 2)
    session_names, session_index = _first_seen(session)
    # a row identical to the first of its waypoint and marker: a copy of a row rather than a new frame?
    _, name_code = np.unique([k.name for k in kinds], return_inverse=True)  # s=15 and s=15.0 are one marker
    group = waypoint * len(names) + name_code[marker_code]
    _, first_of_group, group_index = np.unique(group, return_index=True, return_inverse=True)
    head = first_of_group[group_index]
    compared = np.hstack([position, np.nan_to_num(quaternion, nan=np.inf)])
    copies = np.flatnonzero((head != np.arange(R)) & np.all(compared == compared[head], axis=1))
    warnings = [(str(config[r]), Problem("marker", (
        f"repeats line {line[head[r]]} exactly (every value identical): a copy of a row rather than a new "
        f"frame? kept as a repeated measurement"), int(line[r]))) for r in copies]
    warnings += _units_read_as_written(path, _unit_suspicions(design, visit_rho, visit_alpha, position), units_as_written)
    return MeasurementSet(
        source=str(path), labels=[str(c) for c in config[first]], rho_mm=visit_rho, alpha_deg=visit_alpha,
        measured=np.ones(len(first), dtype=bool), point_waypoint=waypoint, markers=[kinds[k] for k in marker_code],
        position_mm=position, point_line=line, quaternion=quaternion, sigma_mm=sigma, point_session=session_index,
        sessions=session_names, skipped=[], warnings=_grouped(warnings),
    )


def _first_seen(labels: np.ndarray) -> tuple[list[str], np.ndarray]:
    """The distinct labels in the order they first appear, and each row's index into them."""
    distinct, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty(len(order), dtype=int)
    rank[order] = np.arange(len(order))
    return [str(distinct[k]) for k in order], rank[inverse]


def _grouped(items: list[tuple[str, Problem]]) -> list[Problem]:
    """One problem per configuration, column and cause, with its rows counted (first line shown)."""
    groups: dict[tuple[str, str, str], list[int]] = {}
    for config, p in items:
        groups.setdefault((config, p.field, p.message), []).append(p.line)
    out = []
    for (config, column, message), lines in groups.items():
        if len(lines) > 1:
            listed = ", ".join(str(x) for x in lines[:6]) + (", ..." if len(lines) > 6 else "")
            message = f"{message} ({len(lines)} rows of configuration {config!r}: lines {listed})"
        out.append(Problem(column, message, lines[0]))
    return out


def _column_of(field_path: tuple) -> str:
    """The CSV column of a joint-value field path such as ("rho_mm", 1) -> "rho2_mm"."""
    if len(field_path) >= 2 and field_path[0] in ("rho_mm", "alpha_deg") and isinstance(field_path[1], int):
        return f"rho{field_path[1] + 1}_mm" if field_path[0] == "rho_mm" else f"alpha{field_path[1] + 1}_deg"
    if field_path and field_path[0] in ("rho_mm", "alpha_deg"):
        return "rho<i>_mm" if field_path[0] == "rho_mm" else "alpha<i>_deg"
    return "joint values"
