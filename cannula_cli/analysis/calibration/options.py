"""What a fit fits and how: one options object for ``calibrate``, and the defaults a design gives it.

A design's ``[model] effects`` are what a diagnosis recommended: their
parameters are fitted unless others are named. Its ``[calibration]`` values
are the fit's start, and the saved zero offsets and gravity it does not refit
stay on the robot. Its known loads are applied. The command line and the API
both start from ``fit_defaults``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ...core.loads import NO_LOADS, Loads
from ...core.parameters import checked_mechanics, effect_parameters, effects_of_mechanics, is_additive
from ...specs.design import Design
from ..observation import FRAME_MODES, Nuisance
from .coordinates import PAPER_ROTATION_BOUND_RAD
from .losses import LOSSES


@dataclass(frozen=True)
class CalibrationOptions:
    """One fit's settings (``calibrate``).

    ``parameter_names`` default to the model's own (b1, b2 for the two-tube
    transmission model; B for the rigid one). ``noise_mm`` is the position
    noise of rows without ``sigma_mm`` (``analysis.observation``) and the
    robust loss's scale; ``noise_deg`` the orientation noise (None: estimated
    from the residuals). ``frame_mode``: ``fit``, ``registered`` or
    ``as-measured`` (``analysis.calibration``); ``hold_frame`` keeps the
    registered frames while the parameters are fitted. ``loads`` are the
    robot's known loads (gravity parameters replace their gravity);
    ``start_values`` override the nominal starting values; ``fixed_values``
    are parameters held at those values (not fitted). ``fit_mask`` (M,)
    selects the points the fit sees (cross-validation); errors are reported
    on every point.

    The search: the best ``local_fits`` points of a start grid
    (``strategy.start_grid``; without ``grid`` the start values alone) are
    refined by bounded least squares of at most ``max_nfev`` evaluations each.
    ``extra_starts`` are further parameter values to start from, e.g. the
    nominal value of a parameter whose null value sits on a plateau of the
    objective. ``start_nuisance`` (frames per session and tool) replaces the
    registration as the start, e.g. a previous fit's.
    """

    mechanics: str = "transmission"
    parameter_names: list[str] | None = None
    loss: str = "distance"
    noise_mm: float | None = None
    noise_deg: float | None = None
    frame_mode: str = "fit"
    hold_frame: bool = False
    rotation_bound_rad: float = PAPER_ROTATION_BOUND_RAD
    loads: Loads = NO_LOADS
    start_values: dict[str, float] | None = None
    fixed_values: dict[str, float] | None = None
    fit_mask: np.ndarray | None = None
    grid: bool = True
    local_fits: int = 2
    max_nfev: int = 60
    extra_starts: list[dict[str, float]] | None = None
    start_nuisance: Nuisance | None = None

    def __post_init__(self):
        checked_mechanics(self.mechanics)
        if self.loss not in LOSSES:
            raise ValueError(f"unknown loss {self.loss!r}; expected one of {LOSSES}")
        if self.frame_mode not in FRAME_MODES:
            raise ValueError(f"unknown frame mode {self.frame_mode!r}; expected one of {FRAME_MODES}")

    def replace(self, **changes) -> "CalibrationOptions":
        """These options with ``changes`` (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)


def fit_defaults(design: Design, names: list[str] | None = None, **changes) -> CalibrationOptions:
    """The module docstring's defaults, for a fit of ``names`` (None: the design's effects' parameters, else the
    model's own), under the design's mechanics; ``changes`` as ``CalibrationOptions``' fields."""
    if names is None and design.model.effects:
        effects = list(dict.fromkeys(effects_of_mechanics(design.model.mechanics) + design.model.effects))
        names = effect_parameters(effects, len(design.tubes))
    saved = design.calibration.parameters if design.calibration is not None else {}
    held = {k: v for k, v in saved.items() if is_additive(k) and k not in (names or [])}
    options = CalibrationOptions(mechanics=design.model.effective_mechanics, parameter_names=names,
                                 loads=design.robot.known_loads, start_values=dict(saved) or None, fixed_values=held)
    return options.replace(**changes)
