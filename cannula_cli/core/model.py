"""The robot as every analysis sees it: one object for tubes, mechanics, effects, loads and joint offsets.

``Cannula`` is built once from a design (``specs`` owns that conversion:
``Design.robot``) and handed to every analysis and report, so that no layer
above the core rebuilds tubes, and calibrated and uncalibrated tubes cannot
be mixed up: ``nominal`` is the tube set as designed, ``tubes`` is the same
set with the calibrated ``parameters`` applied, and ``joints`` turns
commanded joint values into the ones the robot has (zero offsets, backlash).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .loads import NO_LOADS, Loads
from .parameters import (checked_mechanics, joints_with_parameters, loads_with_parameters, observed_with_parameters, observes,
                         tubes_with_parameters)
from .tubes import TubeSet


@dataclass(frozen=True)
class Cannula:
    """One robot: its nominal tubes, mechanics model, effects and calibrated parameter values.

    ``known_loads`` are the loads the design states; ``parameters`` (named as
    in ``core.parameters``) may replace gravity or the tip force, shift the
    joint zeros, or change the tubes. ``effects`` are the physical effects the
    design switches on (``core.parameters.EFFECTS``).

    >>> from cannula_cli.core.tubes import Tube, TubeSet
    >>> wire = Tube(1.6, 0.0, 58e3, 20e3, 100.0, (50.0,), (0.01,), "wire")
    >>> robot = Cannula(TubeSet((wire,)), "rigid", {"curvature1_scale": 2.0})
    >>> robot.nominal.tubes[0].section_curvatures, robot.tubes.tubes[0].section_curvatures
    ((0.01,), (0.02,))
    """

    nominal: TubeSet
    mechanics: str = "transmission"
    parameters: dict[str, float] = field(default_factory=dict)
    known_loads: Loads = NO_LOADS
    effects: tuple[str, ...] = ()

    def __post_init__(self):
        checked_mechanics(self.mechanics)
        object.__setattr__(self, "parameters", dict(self.parameters))  # a copy: the caller's dict may change
        object.__setattr__(self, "effects", tuple(self.effects))

    @property
    def n(self) -> int:
        return self.nominal.n

    @property
    def names(self) -> list[str]:
        return [t.name for t in self.nominal.tubes]

    @cached_property
    def tubes(self) -> TubeSet:
        """The tubes with the calibrated parameters applied."""
        return tubes_with_parameters(self.nominal, dict(self.parameters))

    @cached_property
    def loads(self) -> Loads:
        """The stated loads, with any calibrated gravity or tip force in their place."""
        return loads_with_parameters(self.known_loads, dict(self.parameters))

    @property
    def needs_rod_model(self) -> bool:
        """Whether this robot is solved by the rod model: under the distributed mechanics, or under any load (the
        rigid and transmission models are the rod model's torsionally stiff limits, unloaded)."""
        from .forward import uses_rod_model

        return uses_rod_model(self.mechanics, self.loads)

    @property
    def observed(self) -> bool:
        """Whether a placement or observation effect (a stage's wobble, a tool on the tip, a user's) changes what
        the tracker sees."""
        return observes(self.parameters, self.nominal.n)

    @property
    def placed(self) -> bool:
        """Whether a placement effect (a stage's wobble, clearance, a user's) moves the robot: then it needs each
        marker's joints and the model's exits."""
        return observes(self.parameters, self.nominal.n, ("placement",))

    def observe(self, p_mm, R, markers, rho_mm=None, alpha_rad=None, exits=None) -> tuple[np.ndarray, np.ndarray]:
        """Marker positions (M, 3) [mm] and frames (M, 3, 3) as the tracker sees them (placement effects, given
        each marker's actual joints (M, n) [mm, rad] and the model's ``exits``, ``core.kinematics.Exits``, then
        observation effects)."""
        return observed_with_parameters(np.asarray(p_mm, dtype=float), np.asarray(R, dtype=float), markers,
                                        dict(self.parameters), rho_mm, alpha_rad, exits)

    def joints(self, rho_mm, alpha_rad) -> tuple[np.ndarray, np.ndarray]:
        """Commanded joint values (W, n) [mm, rad], rows in visiting order, as the robot really has them."""
        return joints_with_parameters(rho_mm, alpha_rad, dict(self.parameters))

    def with_parameters(self, values: dict[str, float]) -> "Cannula":
        """The same robot with ``values`` added to (or replacing) its parameter values."""
        return dataclasses.replace(self, parameters={**self.parameters, **values})

    def uncalibrated(self) -> "Cannula":
        return dataclasses.replace(self, parameters={})

    def with_mechanics(self, mechanics: str) -> "Cannula":
        return dataclasses.replace(self, mechanics=mechanics)

    def with_nominal(self, nominal: TubeSet) -> "Cannula":
        """Other nominal tubes (a manufactured sample), with the same calibration, loads and offsets."""
        return dataclasses.replace(self, nominal=nominal)

    def forward_kinematics(self, rho_mm, alpha_rad, mechanics: str | None = None, loads: Loads | None = None):
        """``core.forward.forward_kinematics`` along a commanded path (W, n) [mm, rad], every correction applied;
        ``loads`` in place of the robot's own, where given."""
        from .forward import forward_kinematics

        rho, alpha = self.joints(np.atleast_2d(rho_mm), np.atleast_2d(alpha_rad))
        return forward_kinematics(self.tubes, rho, alpha, mechanics or self.mechanics, self.loads if loads is None else loads)
