"""A fit's coordinates: the model parameters relative to their start, the beta reparameterisation, bounds.

x = (u, v): u (P,) the model parameters relative to their start (u = 1 at
the start, ``fit_coordinates``), v the nuisance (frames and tool,
``analysis.observation.NuisanceLayout``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...core.parameter_names import LOG_PARAMETERS
from ...core.parameters import additive_bound, additive_scale, available_parameters, is_additive, parameter_conflicts, parameter_info, why_not_a_parameter
from ..observation import Frame, Nuisance

PAPER_ROTATION_BOUND_RAD = 0.349  # +-20 deg as a rotation vector, Sec. VI-D footnote 2
_SCALE_BOUNDS = (0.02, 50.0)  # a fitted value stays within these factors of its start


def check_parameter_names(names: list[str], n: int) -> None:
    """ValueError naming the bad parameter and the valid ones."""
    valid = available_parameters(n)
    for name in names:
        if name not in valid:
            why = why_not_a_parameter(name, n)
            if why is not None:
                raise ValueError(f"{name!r} is not a parameter here: {why}")
            raise ValueError(f"unknown parameter {name!r} for {n} tubes; expected some of {', '.join(valid)}")
    if len(set(names)) != len(names):
        raise ValueError(f"a parameter is listed twice in {names}")
    conflict = parameter_conflicts(names)
    if conflict:
        raise ValueError(conflict)


@dataclass(frozen=True)
class Bounds:
    lower: np.ndarray
    upper: np.ndarray
    scale: np.ndarray  # typical step of each coordinate


def fit_bounds(problem, start_nuisance: Nuisance, rotation_bound_rad: float) -> Bounds:
    relative_lower, relative_upper = parameter_bounds(problem.names, problem.start)
    nuisance_lower, nuisance_upper = problem.layout.bounds(start_nuisance, rotation_bound_rad)
    return Bounds(np.concatenate([relative_lower, nuisance_lower]), np.concatenate([relative_upper, nuisance_upper]),
                   np.concatenate([np.ones(problem.P), problem.layout.x_scale()]))

def fit_coordinates(names: list[str], start: np.ndarray):
    """values(u): the parameters at the fit's relative coordinates u (u = 1 at the start).

    Mostly value = u * start; an additive parameter (offsets, gravity) moves
    by one typical size per unit of u instead, and a parameter of
    ``LOG_PARAMETERS`` by a decade per unit (value = start 10^(u - 1)). When b1 and b2 are fitted together the fit moves
    beta = -b1 (1 + b2) and b2 instead: where the robot snaps depends on beta
    alone (eq. 11), so the jumps of the objective lie along constant beta and
    the fit can slide along b2 without meeting them.
    """
    additive = np.array([is_additive(k) for k in names], dtype=bool)
    logarithmic = np.array([k in LOG_PARAMETERS for k in names], dtype=bool)
    steps = np.array([additive_scale(k) if is_additive(k) else 0.0 for k in names])

    def plain(u):
        u = np.asarray(u, dtype=float)
        return np.where(additive, start + (u - 1.0) * steps,
                        np.where(logarithmic, start * 10.0 ** (np.where(logarithmic, u, 1.0) - 1.0), u * start))

    if not {"b1_per_m", "b2"} <= set(names):
        return plain
    i1, i2 = names.index("b1_per_m"), names.index("b2")
    beta0 = -start[i1] * (1.0 + start[i2])

    def values(u):
        v = plain(u)
        v[i1] = -(u[i1] * beta0) / (1.0 + v[i2])
        return v

    return values


def parameter_bounds(names: list[str], start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on the fit's relative coordinates u: scales within factors ``_SCALE_BOUNDS`` of their start,
    additive parameters within 50 typical sizes, logarithmic ones within their stated values."""
    lower, upper = [], []
    for name, value in zip(names, start):
        info = parameter_info(name)
        if name in LOG_PARAMETERS:
            low, high = LOG_PARAMETERS[name]
            lower.append(1.0 + np.log10(low / value))
            upper.append(1.0 + np.log10(high / value))
        elif info.low is not None:  # a user effect's parameter: its own bounds, in typical sizes from the start
            lower.append(1.0 + (info.low - value) / info.typical_size)
            upper.append(1.0 + (info.high - value) / info.typical_size)
        elif is_additive(name):
            lower.append(1.0 - additive_bound(name))
            upper.append(1.0 + additive_bound(name))
        else:
            lower.append(_SCALE_BOUNDS[0])
            upper.append(_SCALE_BOUNDS[1])
    return np.array(lower), np.array(upper)


def u_from_values(names: list[str], start: np.ndarray, values: dict[str, float]) -> np.ndarray:
    """The relative coordinates of parameter values (the inverse of ``fit_coordinates``, names not coupled)."""
    u = np.ones(len(names))
    for k, name in enumerate(names):
        if name not in values:
            continue
        v = values[name]
        if is_additive(name):
            u[k] = 1.0 + (v - start[k]) / additive_scale(name)
        elif name in LOG_PARAMETERS:
            u[k] = 1.0 + np.log10(v / start[k])
        else:
            u[k] = v / start[k]
    return u


def bounded_frame(frame: Frame, start: Frame, bound_rad: float) -> Frame:
    """A registered frame pulled inside the rotation bounds about the start."""
    w = np.clip(frame.rotation_vector, start.rotation_vector - bound_rad, start.rotation_vector + bound_rad)
    return Frame(w, frame.translation_mm)

