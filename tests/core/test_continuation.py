"""The one continuation engine, as both mechanics models use it (issue 15)."""

import numpy as np
import pytest

from cannula_cli.core.continuation import LEAD_IN_SEGMENT
from cannula_cli.core.cosserat import follow_rod_path
from cannula_cli.core.equilibrium import follow_paths
from tests.conftest import prototype_tubes

FULL_OVERLAP = np.array([30.0, 40.0])


def test_a_snap_on_the_way_to_the_first_waypoint_is_reported_as_the_lead_in_by_both_models():
    """The robot starts aligned; a first waypoint past the snap angle is reached through a snap."""
    tubes = prototype_tubes()
    rho = np.tile(FULL_OVERLAP, (2, 1))
    alpha = np.radians([[0.0, 290.0], [0.0, 300.0]])  # it snaps at about 268 deg
    lumped = follow_paths(tubes, rho, alpha)
    rod = follow_rod_path(tubes, rho, alpha, "transmission")
    for snaps in (lumped.snaps, rod.snaps):
        assert len(snaps) == 1
        assert snaps[0].segment == LEAD_IN_SEGMENT and snaps[0].on_lead_in
    # the rod model's stiff limit is eq. (3): both put the snap at the same input angle
    assert np.degrees(rod.snaps[0].alpha[1]) == pytest.approx(np.degrees(lumped.snaps[0].alpha[1]), abs=0.05)


def test_a_snap_is_located_to_the_resolution_asked():
    """A coarse and a fine resolution agree to the coarse one (bisection, not luck)."""
    tubes = prototype_tubes()
    rho = np.tile(FULL_OVERLAP, (2, 1))
    alpha = np.radians([[0.0, 0.0], [0.0, 300.0]])
    coarse, fine = (follow_paths(tubes, rho, alpha, snap_resolution_rad=r).snaps[0].alpha[1] for r in (1e-2, 1e-7))
    assert 0 < fine - coarse <= 1e-2  # the coarse one is the last accepted point below the fold
