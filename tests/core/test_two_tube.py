"""The n-tube solver against the two-tube closed forms of Sec. V and the paper's numbers."""

import numpy as np
import pytest

from cannula_cli.core import two_tube
from cannula_cli.core.equilibrium import follow_paths
from cannula_cli.core.tubes import second_moment_of_area

from ..conftest import FULL_OVERLAP_RHO, PARTIAL_OVERLAP_RHO


def prototype_b(tubes, l2_curvatures=(0.0099, 0.0138)):
    c1, c2 = tubes.c
    K1, K2 = tubes.K
    c3 = two_tube.c3_from_stiffness(K1, K2, *l2_curvatures)
    return two_tube.b_parameters(c1, c2, c3)


def test_nominal_b1_b2_beta_sit_mid_range_sec_VI_B(prototype):
    b1, b2 = prototype_b(prototype)
    # the paper's ranges 3.36-7.06, 3.14-8.45 and -41.45..-29.41 have middles 5.21, 5.80, -35.43
    assert 1000 * b1 == pytest.approx(5.21, abs=0.02)
    assert b2 == pytest.approx(5.80, abs=0.05)
    assert 1000 * two_tube.beta_from_b(b1, b2) == pytest.approx(-35.43, abs=0.2)


def test_eq_12_equals_eq_7_from_stiffnesses(prototype):
    b1, b2 = prototype_b(prototype)
    I1, I2 = second_moment_of_area(2.39, 2.01), second_moment_of_area(1.6, 0.0)
    b1_12, b2_12 = two_tube.b_from_physical(58e3, 58e3, I1, I2, 93.5, 218.5, 0.0099, 0.0138, 0.425, 0.425)
    assert b1_12 == pytest.approx(b1, rel=1e-12)
    assert b2_12 == pytest.approx(b2, rel=1e-12)


@pytest.mark.parametrize("rho, l2", [(FULL_OVERLAP_RHO, 82.3), (PARTIAL_OVERLAP_RHO, 44.3)])
def test_n_tube_solver_satisfies_eq_6_along_a_sweep(prototype, rho, l2):
    b1, b2 = prototype_b(prototype)
    alpha = np.zeros((181, 2))
    alpha[:, 0] = np.radians(np.linspace(0, -20, 181))
    alpha[:, 1] = np.radians(np.linspace(0, 250, 181))
    sol = follow_paths(prototype, np.tile(rho, (181, 1)), alpha)
    residual = two_tube.psi1_residual(sol.psi[:, 0], alpha[:, 0], alpha[:, 1], l2, b1, b2)
    assert np.max(np.abs(residual)) < 1e-9
    psi2 = two_tube.psi2_from_psi1(sol.psi[:, 0], alpha[:, 0], alpha[:, 1], b2)
    np.testing.assert_allclose(sol.psi[:, 1], psi2, atol=1e-9)


def test_snap_of_the_solver_matches_corrected_eq_11_and_eqs_9_10(prototype):
    b1, b2 = prototype_b(prototype)
    beta = two_tube.beta_from_b(b1, b2)
    alpha = np.zeros((361, 2))
    alpha[:, 1] = np.radians(np.arange(361.0))
    sol = follow_paths(prototype, np.tile(FULL_OVERLAP_RHO, (361, 1)), alpha)
    assert len(sol.snaps) == 1
    snap = sol.snaps[0]
    expected = two_tube.snap_relative_angle(82.3, beta)
    assert snap.alpha[1] == pytest.approx(expected, abs=np.radians(0.01))
    psi1, psi2 = two_tube.snap_tube_angles(82.3, beta, b1)
    np.testing.assert_allclose(snap.psi_before, [psi1, psi2], atol=np.radians(0.5))


def test_critical_overlap_matches_sec_VI_C_and_VI_D():
    assert two_tube.critical_overlap(-44.91e-3) == pytest.approx(22.3, abs=0.05)
    assert two_tube.critical_overlap(-40.49e-3) == pytest.approx(24.7, abs=0.05)
    assert np.isnan(two_tube.snap_relative_angle(22.0, -44.91e-3))
    assert np.degrees(two_tube.snap_relative_angle(22.3, -44.91e-3)) == pytest.approx(180.0, abs=3.0)
