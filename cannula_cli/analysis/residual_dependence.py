"""Where the unexplained rest lives: whether held-out residuals still depend on the joint variables.

After the ladder, what is left should be repeatability noise. If it is not,
the variables it follows point at the missing physics (a gear ratio grows
the error with alpha_i, backlash flips it with the direction of the last
move). For each marker, the held-out residual vectors [mm] are averaged per
configuration (so that repeated frames do not vouch for each other), and for
each variable (the commanded rho_i, alpha_i, the relative rotations, the
direction of each joint's last move) a k-nearest-neighbour regression on that
variable alone predicts each configuration's residual (the vector, and its
size) from the others (leave-one-out). Its share of the residual's sum of squares is what the
variable explains; a permutation test (the residuals shuffled across
configurations, the neighbours kept) gives its p-value. k-nearest neighbours
needs no model of the trend's shape and takes a few lines of numpy, so no
further library is needed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.parameter_names import move_directions
from ..specs.measurements import MeasurementSet
from .residuals import Variable, marker_words, point_variables

PERMUTATIONS = 199
CLOSE_CALL_PERMUTATIONS = 999  # a p-value within CLOSE_CALL_FACTOR of the threshold is resolved to 0.001
CLOSE_CALL_FACTOR = 5.0
SIGNIFICANT_P = 0.01
MEANINGFUL_SHARE = 0.1  # a variable explaining less of the rest than this is not where it lives
MAX_GROUPS = 2000  # configurations a test uses (a seeded sample beyond): the neighbour table is groups squared


@dataclass(frozen=True)
class Dependence:
    variable: str  # its label, with unit
    marker: str
    explained: float  # share of the residual's sum of squares the regression on this variable predicts
    p_value: float
    configurations: int
    response: str = "residual"  # what the regression predicts: the residual vector, or its size
    detectable: float = MEANINGFUL_SHARE  # the share it had to explain to be significant (the test's power here)

    @property
    def significant(self) -> bool:
        return self.p_value < SIGNIFICANT_P and self.explained >= MEANINGFUL_SHARE


def residual_dependence(data: MeasurementSet, residuals_mm: np.ndarray, seed: int = 0,
                        permutations: int = PERMUTATIONS) -> list[Dependence]:
    """Every (variable, marker) test of the module docstring, the most explaining first; residuals (M, 3) [mm]."""
    rng = np.random.default_rng(seed)
    variables = point_variables(data) + move_variables(data)
    names = np.array([m.name for m in data.markers])
    out = []
    for marker in data.marker_names:
        mine = np.flatnonzero((names == marker) & np.all(np.isfinite(residuals_mm), axis=1))
        groups, inverse = np.unique(data.point_waypoint[mine], return_inverse=True)
        if len(groups) < 8:
            continue
        y = np.zeros((len(groups), 3))
        np.add.at(y, inverse, residuals_mm[mine])
        y /= np.bincount(inverse)[:, None]
        keep = np.sort(rng.choice(len(groups), MAX_GROUPS, replace=False)) if len(groups) > MAX_GROUPS else np.arange(len(groups))
        y = y[keep]
        # the residual vector, and its size: a missing effect whose direction turns with the robot (a gear ratio
        # turns the error with the shape) still grows in size with the variable that drives it
        responses = (("residual", y), ("residual size", np.linalg.norm(y, axis=1, keepdims=True)))
        first_point = mine[np.unique(inverse, return_index=True)[1]][keep]
        for v in variables:
            x = v.values[first_point]
            if np.ptp(x) == 0:
                continue
            neighbours = _neighbours(x, k=int(np.clip(round(np.sqrt(len(x))), 3, 10)))
            best = None
            for what, response in responses:
                observed = _explained(response, neighbours)
                shuffled = _shuffled_shares(response, neighbours, permutations, rng)
                p = (1.0 + np.sum(shuffled >= observed)) / (len(shuffled) + 1.0)
                if p <= CLOSE_CALL_FACTOR * SIGNIFICANT_P and permutations < CLOSE_CALL_PERMUTATIONS:
                    # 199 shuffles resolve p to 0.005, too coarse against 0.01: a close call gets more
                    more = _shuffled_shares(response, neighbours, CLOSE_CALL_PERMUTATIONS - permutations, rng)
                    shuffled = np.concatenate([shuffled, more])
                    p = (1.0 + np.sum(shuffled >= observed)) / (len(shuffled) + 1.0)
                detectable = max(MEANINGFUL_SHARE, float(np.quantile(shuffled, 1.0 - SIGNIFICANT_P)))
                found = Dependence(v.label, marker, float(max(observed, 0.0)), float(p), len(y), what, detectable)
                if best is None or (found.significant, found.explained) > (best.significant, best.explained):
                    best = found
            out.append(best)
    out.sort(key=lambda d: (-d.significant, -d.explained))
    return out


def dependence_words(found: list[Dependence], at_noise: bool | None = None) -> str:
    """The verdict in a sentence: which variables the rest follows; without one, that the rest is noise only where
    its size is the noise (``at_noise``), else that the test, with the configurations it had, sees no structure."""
    strong = [d for d in found if d.significant]
    if not strong:
        best = max((d.explained for d in found), default=0.0)
        if at_noise:
            return (f"The rest looks like repeatability noise: its size is the noise's, and no joint variable explains more "
                    f"than {100 * best:.0f} % of it significantly (k-nearest neighbours, permutation test).")
        configurations = max((d.configurations for d in found), default=0)
        needed = min((d.detectable for d in found), default=MEANINGFUL_SHARE)
        return (f"No structure the test can see with {configurations} configurations: no joint variable explains more "
                f"than {100 * best:.0f} % of the rest significantly, and with this many a variable had to explain at least "
                f"{100 * needed:.0f} % to be seen (k-nearest neighbours, permutation test at p < {SIGNIFICANT_P:g}). "
                f"That is not evidence of noise: more configurations would see smaller dependences.")
    parts = [f"{d.variable} at {marker_words(d.marker)} (explains {100 * d.explained:.0f} % of the {d.response}, p {_p(d)})"
             for d in strong[:3]]
    return ("The rest follows " + "; ".join(parts) + ": the missing effect depends on "
            + ("it" if len(strong) == 1 else "these") + " (k-nearest neighbours on each variable alone, permutation test).")


def _shuffled_shares(response: np.ndarray, neighbours: np.ndarray, count: int, rng) -> np.ndarray:
    """The shares a regression on the neighbours explains of ``count`` shuffles of the response (the null)."""
    return np.array([_explained(response[rng.permutation(len(response))], neighbours) for _ in range(count)])


def _p(d: Dependence) -> str:
    floor = 1.0 / (CLOSE_CALL_PERMUTATIONS + 1.0)
    return f"< {floor:.3f}" if d.p_value <= floor + 1e-12 else f"= {d.p_value:.3f}"


def move_variables(data: MeasurementSet) -> list[Variable]:
    """The direction (+1, -1, 0 before any move) of each joint's last move along the measured path, per point."""
    w = data.point_waypoint
    out = []
    for i in range(data.rho_mm.shape[1]):
        for joint, values, unit in (("rho", data.rho_mm, "mm"), ("alpha", data.alpha_deg, "deg")):
            direction = move_directions(values[:, i])[w]
            out.append(Variable(f"{joint}{i + 1}_last_move", f"direction of the last move of {joint}{i + 1}", direction))
    return [v for v in out if np.ptp(v.values) > 0]


def _neighbours(x: np.ndarray, k: int) -> np.ndarray:
    """(G, k) the k configurations nearest each in x, itself left out (ties broken by order)."""
    d = np.abs(x[:, None] - x[None, :])
    np.fill_diagonal(d, np.inf)
    return np.argsort(d, axis=1, kind="stable")[:, :k]


def _explained(y: np.ndarray, neighbours: np.ndarray) -> float:
    prediction = y[neighbours].mean(axis=1)
    total = float(np.sum((y - y.mean(axis=0)) ** 2))
    return 1.0 - float(np.sum((y - prediction) ** 2)) / total if total > 0 else 0.0
