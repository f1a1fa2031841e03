"""Bifurcation (snap) observation files (docs/formats.md).

Columns ``rho1_mm, rho2_mm, l2_mm, alpha1_deg, alpha2_snap_deg``; ``l2_mm``
and ``alpha2_snap_deg`` are required, the others optional; one row per snap.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .csv_files import finite_number, read_csv_rows
from .errors import Problem, SpecError

REQUIRED = ("l2_mm", "alpha2_snap_deg")
OPTIONAL = ("rho1_mm", "rho2_mm", "alpha1_deg")


@dataclass(frozen=True)
class SnapObservations:
    l2_mm: np.ndarray
    alpha2_snap_deg: np.ndarray
    alpha1_deg: np.ndarray | None


def read_snap_observations(path: str | Path) -> SnapObservations:
    rows, header = read_csv_rows(path, list(REQUIRED), list(OPTIONAL))
    columns = {c: [] for c in header}
    for line, row in rows:
        for c in header:
            text = (row.get(c) or "").strip()
            if text == "" and c in OPTIONAL:
                raise SpecError(str(path), [Problem(c, "is empty; fill it on every row or drop the column", line)])
            value = finite_number(text, c, path, line)
            if c == "l2_mm" and value <= 0:
                raise SpecError(str(path), [Problem(c, f"{value:g} must be a positive overlap length [mm]", line)])
            columns[c].append(value)
    if not columns[REQUIRED[0]]:
        raise SpecError(str(path), [Problem("", "no observations in the file")])
    if len(columns["l2_mm"]) < 2:
        raise SpecError(str(path), [Problem("", "one observation cannot give a confidence interval; at least 2 are needed")])
    distinct = {tuple(columns[c][k] for c in header) for k in range(len(columns["l2_mm"]))}
    if len(distinct) < 2:
        raise SpecError(str(path), [Problem("", (
            f"the {len(columns['l2_mm'])} rows are identical: one observation repeated cannot give a confidence "
            f"interval (its scatter is unknown); at least 2 different observations are needed"))])
    return SnapObservations(
        np.array(columns["l2_mm"]), np.array(columns["alpha2_snap_deg"]),
        np.array(columns["alpha1_deg"]) if "alpha1_deg" in columns else None,
    )
