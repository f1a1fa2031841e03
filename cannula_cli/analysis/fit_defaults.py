"""What a fit of a design takes from the design itself, for the command line and the API alike.

A design's ``[model] effects`` are what a diagnosis recommended: their
parameters are fitted unless others are named. Its ``[calibration]`` values
are the fit's start, and the saved zero offsets and gravity it does not refit
stay on the robot. Its known loads are applied.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..core.loads import Loads
from ..core.parameters import effect_parameters, effects_of_mechanics, is_additive
from ..specs.design import Design


@dataclass(frozen=True)
class FitDefaults:
    parameter_names: list[str] | None  # None: the model's own (``core.parameters.default_parameters``)
    loads: Loads
    start_values: dict[str, float] | None
    fixed_values: dict[str, float] = field(default_factory=dict)


def fit_defaults(design: Design, names: list[str] | None = None) -> FitDefaults:
    """The module docstring's defaults, for a fit of ``names`` (None: the design's effects' parameters, else the
    model's own)."""
    if names is None and design.model.effects:
        effects = list(dict.fromkeys(effects_of_mechanics(design.model.mechanics) + design.model.effects))
        names = effect_parameters(effects, len(design.tubes))
    saved = design.calibration.parameters if design.calibration is not None else {}
    held = {k: v for k, v in saved.items() if is_additive(k) and k not in (names or [])}
    return FitDefaults(names, design.robot.known_loads, dict(saved) or None, held)
