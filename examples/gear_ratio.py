"""A gear-ratio error of the wire's rotation stage: it turns by a constant factor of its command.

cannula has no such effect built in. This file adds it; load it with
``--effects-from examples/gear_ratio.py`` on any command that predicts or fits
(docs/extending.md walks through it).
"""

from cannula_cli.api import effect, parameter


def turn_by_the_ratio(rho_mm, alpha_rad, values):
    """The map from commanded to actual joints (rows in visiting order, core units: mm, rad)."""
    alpha = alpha_rad.copy()
    alpha[..., 1] *= values["alpha2_gear_ratio"]  # tube 2, the wire (tubes are numbered from the outermost, 0-based here)
    return rho_mm, alpha


GEAR_RATIO = effect(
    name="gear_ratio",
    summary="the wire's rotation stage turns by a constant factor of its command",
    acts_on="joints",
    apply=turn_by_the_ratio,
    parameters=[parameter("alpha2_gear_ratio", unit="-", null=1.0, bounds=(0.8, 1.2), scale=0.01)],
)
