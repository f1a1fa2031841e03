"""A rail that is not flat: the carriage pitches in proportion to how far tube 1 has travelled.

An effect that needs the joints (tube 1's insertion) and the geometry (every
marker turned about the base origin) at once: a ``placement`` effect. Load it
with ``--effects-from examples/rail_pitch.py`` (docs/extending.md).
"""

import numpy as np

from cannula_cli.api import effect, parameter


def pitch_with_travel(p_mm, R, markers, rho_mm, alpha_rad, exits, values):
    """Each marker (rows: markers, with the actual joints of its own configuration) turned about the base's
    x axis by the pitch the carriage has at tube 1's insertion (the tubes' exits are not needed here)."""
    angle = np.radians(values["rail_pitch_deg_per_m"]) * rho_mm[:, 0] / 1000.0  # tube 1 is column 0
    c, s = np.cos(angle), np.sin(angle)
    about_x = np.zeros((len(angle), 3, 3))
    about_x[:, 0, 0] = 1.0
    about_x[:, 1, 1], about_x[:, 1, 2] = c, -s
    about_x[:, 2, 1], about_x[:, 2, 2] = s, c
    return np.einsum("mij,mj->mi", about_x, p_mm), about_x @ R


RAIL_PITCH = effect(
    name="rail_pitch",
    summary="the carriage pitches about the base's x axis in proportion to tube 1's insertion",
    acts_on="placement",
    apply=pitch_with_travel,
    parameters=[parameter("rail_pitch_deg_per_m", unit="deg/m", null=0.0, bounds=(-20.0, 20.0), scale=0.5)],
)
