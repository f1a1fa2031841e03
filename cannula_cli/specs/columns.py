"""The columns every file of joint values shares (paths, plans, measurements) and the one rule on their units:
joint values that look like radians or metres are refused unless the user says they are as written."""

from __future__ import annotations

import numpy as np

from .design import Design
from .errors import Problem, SpecError

POSITION_COLUMNS = ["x_mm", "y_mm", "z_mm"]
QUATERNION_COLUMNS = ["qw", "qx", "qy", "qz"]
OPTIONAL_COLUMNS = QUATERNION_COLUMNS + ["sigma_mm", "session", "valid"]
METRES_BELOW_MM = 1.0  # every translation under 1 mm on a robot whose limits reach 20 mm or more: metres
UNITS_FLAG = "--units-as-written"


def joint_columns(n: int) -> list[str]:
    """The joint columns of a file for n tubes, in order: rho1_mm, alpha1_deg, rho2_mm, ..."""
    cols = []
    for i in range(1, n + 1):
        cols += [f"rho{i}_mm", f"alpha{i}_deg"]
    return cols


def joint_unit_suspicions(design: Design, rho_mm: np.ndarray, alpha_deg: np.ndarray) -> list[Problem]:
    """Joint values that look like radians or metres although the file says degrees and millimetres, each with
    the conversion that fixes it (the one rule of every file of joint values: measurements, paths, plans)."""
    out = []
    span = float(np.ptp(alpha_deg)) if alpha_deg.size else 0.0
    if span > 0.5 and float(np.max(np.abs(alpha_deg))) <= 2 * np.pi + 1e-9:
        out.append(Problem("alpha<i>_deg", (
            f"every rotation lies within +-2 pi although the path turns (they span {span:.3g}): they look like "
            f"radians; the file must give degrees (multiply by 180/pi = 57.296)")))
    limits = design.joints.limits.rho_mm
    reach_mm = max(high for _, high in limits) if limits else max(t.transmission_mm for t in design.tubes)
    largest = float(np.max(np.abs(rho_mm))) if rho_mm.size else 0.0
    if 0 < largest < METRES_BELOW_MM and reach_mm >= 20 * METRES_BELOW_MM:
        out.append(Problem("rho<i>_mm", (
            f"every translation lies within {largest:.3g} although the design's translations reach {reach_mm:g} mm: "
            f"they look like metres; the file must give millimetres (multiply by 1000)")))
    return out


def refuse_suspicious_units(path, suspicions: list[Problem], units_as_written: bool) -> None:
    """SpecError with the conversion and the flag where ``suspicions`` are not waived by ``units_as_written``."""
    if suspicions and not units_as_written:
        raise SpecError(str(path), [refused(p) for p in suspicions])


def refused(suspicion: Problem) -> Problem:
    return Problem(suspicion.field, (f"{suspicion.message}; or give {UNITS_FLAG} to read the numbers as degrees and "
                                     "millimetres all the same"))
