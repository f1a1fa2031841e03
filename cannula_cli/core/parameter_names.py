"""cannula's own parameter names and what each means (kind, unit, tube, component, bounds), below both the
parameter registry (``core.parameters``, which adds the parameters users' effects declare) and the effects
(``core.effects``, which are written in these names)."""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass

import numpy as np

from .tubes import STIFF_SCALE

TWO_TUBE_PARAMETERS = ("b1_per_m", "b2", "B")
GRAVITY_PARAMETERS = ("gravity_x_m_per_s2", "gravity_y_m_per_s2", "gravity_z_m_per_s2")
TIP_FORCE_PARAMETERS = ("tip_force_x_N", "tip_force_y_N", "tip_force_z_N")
TOOL_OFFSET_PARAMETERS = ("tool_offset_x_mm", "tool_offset_y_mm", "tool_offset_z_mm")
STAGE_TILT_PARAMETERS = ("stage_tilt_x_deg", "stage_tilt_y_deg")
STAGE_ECCENTRICITY_PARAMETERS = ("stage_eccentricity_x_mm", "stage_eccentricity_y_mm")
TRACKER_SCALE_PARAMETER = "tracker_scale_percent"
STAGE_TILT_MIN_SPAN_DEG = 45.0  # tube 1 turned less than this: its stage's wobble is nearly a fixed frame rotation
LOAD_PARAMETERS = GRAVITY_PARAMETERS + TIP_FORCE_PARAMETERS  # parameters that need the rod model at any value
LOG_PARAMETERS = {"curved_torsion_scale": (0.02, STIFF_SCALE)}  # fitted in decades, within these values


@dataclass(frozen=True)
class Parameter:
    """What the registry knows of one parameter (``parameter_info``): every layer reads it from here.

    ``kind``: b1, b2, B, bending, torsion, curvature, curved_torsion, gravity,
    tip_force, tool_offset, rho_offset, alpha_offset, base_offset,
    rho_backlash, alpha_backlash, rho_friction, alpha_friction, curvature_grade,
    stage_tilt, stage_eccentricity, tracker_scale or clearance;
    ``tube``: 0-based tube index (None for the whole robot); ``component``:
    0, 1, 2 for x, y, z of a vector; ``typical_size``: an additive
    parameter's step in a fit's coordinates; ``bound``: how far an additive
    parameter may move from its start, in typical sizes (gravity up to 1.5 g:
    a fit that wants more is standing in for something else).
    """

    name: str
    kind: str
    unit: str
    additive: bool
    tube: int | None = None
    component: int | None = None
    typical_size: float = 1.0
    bound: float = 50.0
    null: float | None = None  # a user effect's parameter: its null value and bounds, in its unit
    low: float | None = None
    high: float | None = None
    effect: str | None = None  # the user effect it belongs to

    @property
    def logarithmic(self) -> bool:
        return self.name in LOG_PARAMETERS

    def null_value(self, nominal: float) -> float:
        """The value at which this parameter leaves the model unchanged (module docstring)."""
        if self.null is not None:
            return self.null
        if self.kind == "curved_torsion":
            return STIFF_SCALE
        return 0.0 if self.additive else nominal


# one pattern per family of names; the groups are (kind, tube or component)
_FAMILIES = (
    (re.compile(r"^(bending|torsion|curvature)(\d+)_scale$"), "-", False),
    (re.compile(r"^(rho|alpha)(\d+)_offset_(?:mm|deg)$"), None, True),
    (re.compile(r"^(rho|alpha)(\d+)_backlash_(?:mm|deg)$"), None, True),
    (re.compile(r"^(rho|alpha)(\d+)_friction_(?:mm|deg)$"), None, True),
)
DEAD_BAND_LIMIT = {"mm": 50.0, "deg": 50.0}  # the widest dead band a fit may give a backlash or friction
_UNITS = {"b1_per_m": "1/m", "b2": "-", "B": "-", "curved_torsion_scale": "-"}


@functools.lru_cache(maxsize=None)
def built_in_parameter(name: str) -> Parameter:
    """The entry of one of cannula's own parameter names (ValueError for any other name)."""
    if name in TWO_TUBE_PARAMETERS:
        return Parameter(name, name.replace("_per_m", ""), _UNITS[name], False)
    if name == "curved_torsion_scale":
        return Parameter(name, "curved_torsion", "-", False)
    if name == "base_offset_mm":
        return Parameter(name, "base_offset", "mm", True)
    if name in GRAVITY_PARAMETERS:
        return Parameter(name, "gravity", "m/s^2", True, component=GRAVITY_PARAMETERS.index(name), bound=15.0)
    if name in TIP_FORCE_PARAMETERS:
        return Parameter(name, "tip_force", "N", True, component=TIP_FORCE_PARAMETERS.index(name), typical_size=0.01)
    if name in TOOL_OFFSET_PARAMETERS:
        return Parameter(name, "tool_offset", "mm", True, component=TOOL_OFFSET_PARAMETERS.index(name))
    if name in STAGE_TILT_PARAMETERS:  # up to 5 deg
        return Parameter(name, "stage_tilt", "deg", True, component=STAGE_TILT_PARAMETERS.index(name), typical_size=0.1)
    if name in STAGE_ECCENTRICITY_PARAMETERS:  # up to 2 mm
        return Parameter(name, "stage_eccentricity", "mm", True, component=STAGE_ECCENTRICITY_PARAMETERS.index(name),
                         typical_size=0.05, bound=40.0)
    if name == TRACKER_SCALE_PARAMETER:  # up to 5 %
        return Parameter(name, "tracker_scale", "%", True, typical_size=0.1)
    clearance = re.match(r"^clearance(\d+)_fraction$", name)
    if clearance and int(clearance.group(1)) >= 2:  # within the play: the tube touches the bore's wall at +-1
        return Parameter(name, "clearance", "-", True, tube=int(clearance.group(1)) - 1, typical_size=0.1, low=-1.0,
                         high=1.0)
    grade = re.match(r"^curvature(\d+)_grade$", name)
    if grade and int(grade.group(1)) >= 1:  # up to +-1: the curvature stays positive along the section
        return Parameter(name, "curvature_grade", "-", True, tube=int(grade.group(1)) - 1, typical_size=0.1, bound=10.0)
    for pattern, unit, additive in _FAMILIES:
        match = pattern.match(name)
        if match:
            kind, tube = match.group(1), int(match.group(2)) - 1
            if additive:
                kind += next(f"_{k}" for k in ("offset", "backlash", "friction") if f"_{k}_" in name)
                unit = "mm" if name.endswith("_mm") else "deg"
            if tube < 0 or (kind.endswith("_friction") and tube < 1):  # friction is between a tube and the next outer one
                break
            if kind.endswith(("_backlash", "_friction")):  # a dead band is a width: a negative one is no physics
                return Parameter(name, kind, unit, additive, tube=tube, low=0.0, high=DEAD_BAND_LIMIT[unit])
            return Parameter(name, kind, unit, additive, tube=tube)
    raise ValueError(f"unknown parameter {name!r}")


def move_directions(q: np.ndarray) -> np.ndarray:
    """(W,) sign of each joint's last move along the path (0 before its first move), axis 0 in visiting order."""
    q = np.asarray(q, dtype=float)
    if q.ndim == 0 or q.shape[0] < 2:
        return np.zeros_like(q)
    step = np.sign(np.diff(q, axis=0))
    direction = np.zeros_like(q)
    last = np.zeros_like(q[0])
    for k in range(1, q.shape[0]):
        last = np.where(step[k - 1] != 0, step[k - 1], last)
        direction[k] = last
    return direction
