"""Effects that break the rules an effect must keep, one each (tests of cannula effects check)."""

import numpy as np

from cannula_cli.api import effect, parameter


def shifted_even_at_null(rho_mm, alpha_rad, values):
    return rho_mm + 0.5 + values["rho2_shift_mm"], alpha_rad  # moves every translation even at its null value


def ignores_its_parameter(rho_mm, alpha_rad, values):
    return rho_mm, alpha_rad


def nan_at_its_bound(rho_mm, alpha_rad, values):
    alpha = alpha_rad.copy()
    alpha[..., 1] *= values["alpha2_fragile_ratio"]
    if values["alpha2_fragile_ratio"] < 0.85:
        alpha[..., 1] = np.nan
    return rho_mm, alpha


def raises(tubes, values):
    if values["curvature2_boom_scale"] != 1.0:
        raise ZeroDivisionError("the effect divided by zero")
    return tubes


NOT_NULL = effect("not_null", "changes the robot at its null value", "joints", shifted_even_at_null,
                  [parameter("rho2_shift_mm", unit="mm", null=0.0, bounds=(-1.0, 1.0), scale=0.1)])
NO_EFFECT = effect("no_effect", "its parameter changes nothing", "joints", ignores_its_parameter,
                   [parameter("alpha2_ignored_deg", unit="deg", null=0.0, bounds=(-5.0, 5.0), scale=1.0)])
FRAGILE = effect("fragile", "NaN at its low bound", "joints", nan_at_its_bound,
                 [parameter("alpha2_fragile_ratio", unit="-", null=1.0, bounds=(0.8, 1.2), scale=0.01)])
BOOM = effect("boom", "raises when moved", "tubes", raises,
              [parameter("curvature2_boom_scale", unit="-", null=1.0, bounds=(0.9, 1.1), scale=0.01)])
