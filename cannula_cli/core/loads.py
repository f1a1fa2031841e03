"""External loads on the robot, base frame (solved by the rod model, ``core.cosserat``)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Loads:
    """External loads in the base frame: gravity [m/s^2], tip force [N] and tip moment [N mm]."""

    gravity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tip_force_N: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tip_moment_Nmm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    any: bool = field(init=False, repr=False, compare=False)  # whether any load is nonzero (asked in hot loops)

    def __post_init__(self):
        object.__setattr__(self, "any", any(v != 0 for v in (*self.gravity, *self.tip_force_N, *self.tip_moment_Nmm)))


NO_LOADS = Loads()
