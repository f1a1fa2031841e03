"""Differential kinematics and the snap margin (issue 16) against finite differences, limits and eq. (11)."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cannula_cli.core.differential import (pose_derivative, configuration_stability, fold_distances, rigid_jacobian,
                                           rod_fold_distances, rod_jacobian, tip_poses, transmission_jacobian)
from cannula_cli.core.cosserat import (RodProblem, rod_problem_for, rod_shape, smallest_stability_eigenvalue, solve_rod,
                                       stability_matrix)
from cannula_cli.core.energy import energy_hessian
from cannula_cli.core.equilibrium import coupling_at, newton_equilibria, solve_equilibrium
from cannula_cli.core.forward import forward_kinematics
from cannula_cli.core.parameters import nominal_values
from cannula_cli.core.two_tube import beta_from_b, snap_relative_angle
from cannula_cli.core.tubes import TubeSet
from cannula_cli.specs.loading import load_design
from tests.conftest import DESIGNS, prototype_tubes

THREE = load_design(DESIGNS / "three_tube.toml").robot.tubes


def resolved_jacobian(tubes, rho, alpha, psi, h=1e-5):
    """Central differences of the whole model: every perturbed configuration re-solved from the equilibrium."""
    n = tubes.n
    here = tip_poses(tubes, rho, psi)
    J = np.empty((6, 2 * n))
    for j in range(2 * n):
        poses = []
        for sign in (1.0, -1.0):
            r, a = rho.copy(), alpha.copy()
            (r if j < n else a)[j % n] += sign * h
            moved, ok = newton_equilibria(psi, a, coupling_at(tubes, r))
            assert ok
            poses.append(tip_poses(tubes, r, moved))
        J[:, j] = pose_derivative(poses[0], poses[1], here, h)
    return J


@given(seed=st.integers(0, 10_000), three=st.booleans())
@settings(max_examples=25, deadline=None)
def test_the_transmission_jacobian_matches_finite_differences_of_the_equilibrium(seed, three):
    tubes = THREE if three else prototype_tubes()
    rng = np.random.default_rng(seed)
    n = tubes.n
    base = np.array([30.0, 40.0, 55.0][:n])
    rho = base + rng.uniform(0.0, 20.0, n) * (np.arange(n) > 0)
    alpha = rng.uniform(-1.5, 1.5, n)
    eq = solve_equilibrium(tubes, rho, alpha)
    if not eq.stable or eq.hessian_min_eig < 1.0:
        return  # near a fold the map is not smooth
    J = transmission_jacobian(tubes, rho, alpha, eq.psi)
    reference = resolved_jacobian(tubes, rho, alpha, eq.psi)
    assert np.abs(J - reference).max() <= 1e-6 * np.abs(reference).max()


def test_the_rigid_jacobian_is_the_transmission_one_with_stiff_transmissions():
    tubes = prototype_tubes()
    stiff = tubes.with_shear_moduli_scaled(1e9)
    rho, alpha = np.array([30.0, 55.0]), np.radians([10.0, 100.0])
    eq = solve_equilibrium(stiff, rho, alpha)
    np.testing.assert_allclose(transmission_jacobian(stiff, rho, alpha, eq.psi), rigid_jacobian(tubes, rho, alpha),
                               atol=1e-5 * np.abs(rigid_jacobian(tubes, rho, alpha)).max())


def test_the_rod_jacobian_matches_its_finite_differences_and_its_stiff_limit_is_eq_3():
    tubes = TubeSet(tuple(dataclasses.replace(t, curved_torsion_scale=1e4) for t in prototype_tubes().tubes))
    rho, alpha = np.array([30.0, 55.0]), np.radians([10.0, 100.0])
    problem = RodProblem(tubes, rho)
    x = solve_rod(problem, alpha).x
    J = rod_jacobian(tubes, rho, alpha, x)
    # the whole rod model re-solved at a larger step
    h = 1e-4
    here = rod_shape(problem, alpha, x, with_energy=False).T_tip
    for j in range(4):
        poses = []
        for sign in (1.0, -1.0):
            r, a = rho.copy(), alpha.copy()
            (r if j < 2 else a)[j % 2] += sign * h
            p = RodProblem(tubes, r)
            poses.append(rod_shape(p, a, solve_rod(p, a, guess=x).x, with_energy=False).T_tip)
        column = pose_derivative(poses[0], poses[1], here, h)
        assert np.abs(J[:, j] - column).max() <= 1e-5 * np.abs(J).max()
    lumped = transmission_jacobian(tubes, rho, alpha, solve_equilibrium(tubes, rho, alpha).psi)
    assert np.abs(J - lumped).max() <= 1e-2 * np.abs(lumped).max()


def test_the_margin_falls_to_zero_at_the_closed_form_snap_angle():
    """Full overlap of the prototype: turning the wire toward eq. (11)'s angle, the room left is the angle left."""
    tubes = prototype_tubes()
    values = nominal_values(tubes, ["b1_per_m", "b2"])
    beta = beta_from_b(values["b1_per_m"] / 1000.0, values["b2"])
    l2 = 92.3 - 10.0  # the prototype's curved overlap at full overlap (links 10, 82.3, 2.7 mm)
    snap = float(np.degrees(snap_relative_angle(l2, beta)))
    rho = np.array([30.0, 40.0])
    margins, eigenvalues = [], []
    for left in (40.0, 10.0, 2.0, 0.5):
        path_alpha = np.radians([[0.0, 0.0], [0.0, snap - left]])
        fk = forward_kinematics(tubes, np.stack([rho, rho]), path_alpha, "transmission")
        stability = configuration_stability(fk, 1)
        margins.append(np.degrees(stability.fold_rad[1, 0]))  # the wire, turning on
        eigenvalues.append(stability.hessian_min_eig_Nmm)
        assert np.degrees(stability.fold_rad[1, 0]) == pytest.approx(left, abs=0.01)
    assert all(a > b > 0 for a, b in zip(eigenvalues, eigenvalues[1:]))


@pytest.mark.parametrize("three", [False, True], ids=["2 tubes", "3 tubes"])
def test_the_rod_stability_operator_is_eq_3s_hessian_in_the_stiff_limit(three):
    """Torsionally stiff curved sections: each tube's distal torque is dU/dpsi of eq. (3), so the operator is H."""
    tubes = THREE if three else prototype_tubes()
    rng = np.random.default_rng(5)
    for _ in range(3):
        rho = np.array([0.0, 20.0, 40.0]) + rng.uniform(0, 10) if three else np.array([30.0, rng.uniform(40.0, 100.0)])
        alpha = np.radians(rng.uniform(-90.0, 90.0, tubes.n))
        psi = solve_equilibrium(tubes, rho, alpha).psi
        H = energy_hessian(psi, coupling_at(tubes, rho))
        problem = rod_problem_for(tubes, rho, "transmission")
        S = stability_matrix(problem, alpha, solve_rod(problem, alpha).x)
        assert np.abs(S - H).max() <= 1e-5 * np.abs(H).max()
        assert smallest_stability_eigenvalue(S) == pytest.approx(np.linalg.eigvalsh(H)[0], rel=1e-5)


def test_the_rod_stability_eigenvalue_vanishes_at_the_rod_models_own_fold():
    """Distributed torsion, full overlap of the prototype: turning the wire toward the fold the rod model's
    continuation finds, the smallest eigenvalue falls as the square root of the angle left (a fold)."""
    tubes = prototype_tubes()
    rho = np.array([30.0, 40.0])
    home = forward_kinematics(tubes, rho[None], np.zeros((1, 2)), "distributed").configurations[0]
    fold_deg = float(np.degrees(rod_fold_distances(tubes, rho, home.alpha, home.shooting)[1, 0]))
    problem = rod_problem_for(tubes, rho, "distributed")
    eigenvalues = {}
    for left in (40.0, 0.5, 0.1):
        fk = forward_kinematics(tubes, np.stack([rho, rho]), np.radians([[0.0, 0.0], [0.0, fold_deg - left]]), "distributed")
        c = fk.configurations[1]
        S = stability_matrix(problem, c.alpha, c.shooting)
        assert np.sign(np.linalg.det(S)) == np.sign(solve_rod(problem, c.alpha, guess=c.shooting).jacobian_det)
        eigenvalues[left] = smallest_stability_eigenvalue(S)
    assert eigenvalues[40.0] > eigenvalues[0.5] > eigenvalues[0.1] > 0
    assert eigenvalues[0.5] / eigenvalues[0.1] == pytest.approx(np.sqrt(5.0), rel=0.05)
    assert eigenvalues[0.1] < 0.1 * eigenvalues[40.0]


def test_a_mirrored_two_tube_rod_configuration_has_the_mirrored_fold_distances():
    """Relative angle and torques negated: the mirror image of the robot (each tube curves in one plane), whose
    folds lie the same distances away with up and down swapped. IK shares one fold search between the two."""
    tubes = prototype_tubes()
    rho, alpha = np.array([30.0, 70.0]), np.radians([-5.0, 141.5])
    problem = rod_problem_for(tubes, rho, "distributed")
    x = solve_rod(problem, alpha).x
    mirrored = np.array([alpha[0], 2 * alpha[0] - alpha[1]])
    mirrored_x = solve_rod(problem, mirrored, guess=-x).x
    assert np.allclose(mirrored_x, -x, atol=1e-8 * np.abs(x).max())
    folds = rod_fold_distances(tubes, rho, alpha, x)
    assert np.all(np.isfinite(folds).any(axis=1))
    np.testing.assert_allclose(np.degrees(rod_fold_distances(tubes, rho, mirrored, mirrored_x)), np.degrees(folds[:, ::-1]),
                               atol=0.01)


def test_fold_distances_are_infinite_without_torsion_coupling():
    """Tubes whose precurvatures never interact (one straight) have no branch to end."""
    tubes = prototype_tubes()
    straight = TubeSet((tubes.tubes[0], dataclasses.replace(tubes.tubes[1], section_curvatures=(0.0,))))
    rho, alpha = np.array([30.0, 40.0]), np.radians([0.0, 90.0])
    psi = solve_equilibrium(straight, rho, alpha).psi
    assert np.all(np.isinf(fold_distances(straight, rho, alpha, psi)))


@pytest.mark.parametrize("marker", [(0, None), (None, 50.0), (None, 5.0)], ids=["end1", "s=50", "s=5"])
def test_a_marker_jacobian_matches_finite_differences(marker):
    tubes = prototype_tubes()
    rho, alpha = np.array([30.0, 60.0]), np.radians([10.0, 100.0])
    psi = solve_equilibrium(tubes, rho, alpha).psi
    J = transmission_jacobian(tubes, rho, alpha, psi, marker)
    here = tip_poses(tubes, rho, psi, marker)
    h = 1e-5
    for j in range(4):
        poses = []
        for sign in (1.0, -1.0):
            r, a = rho.copy(), alpha.copy()
            (r if j < 2 else a)[j % 2] += sign * h
            moved, _ = newton_equilibria(psi, a, coupling_at(tubes, r))
            poses.append(tip_poses(tubes, r, moved, marker))
        assert np.abs(J[:, j] - pose_derivative(poses[0], poses[1], here, h)).max() <= 1e-6 * np.abs(J).max()


@pytest.mark.parametrize("relative_deg", [200.0, 240.0])
def test_translation_to_a_snap_is_where_eq_11_puts_it(relative_deg):
    """Wound up at full overlap and pulled out, the wire's branch ends where the overlap's snap angle (the
    corrected eq. 11) falls to the relative rotation it has: l* with snap_relative_angle(l*) = alpha2 - alpha1."""
    from scipy.optimize import brentq

    from cannula_cli import api
    from cannula_cli.analysis.workspace import joint_bounds
    from cannula_cli.core.differential import configuration_stability
    from cannula_cli.core.parameters import two_tube_values
    from cannula_cli.core.two_tube import snap_relative_angle
    from tests.conftest import DESIGNS

    design = api.load(DESIGNS / "webster2008.toml")
    b1, b2, _ = two_tube_values(design.robot.tubes)
    beta = -b1 * (b2 + 1.0)
    l_star = brentq(lambda length: snap_relative_angle(length, beta) - np.radians(relative_deg), -1.0001 / beta, 300.0)
    tube_end = 30.0 + 92.3  # the outer tube's curve ends here; the wire's curve runs past it
    fk = api.fk(design, rho_mm=[30.0, 40.0], alpha_deg=[0.0, relative_deg])
    stability = configuration_stability(fk, len(fk.configurations) - 1, joint_bounds(design)[0])
    assert stability.fold_mm[1, 0] == pytest.approx((tube_end - l_star) - 40.0, abs=0.02)
    assert stability.fold_mm[0].tolist() == [np.inf, np.inf]  # the tube is fixed by its limits
    assert stability.fold_mm[1, 1] == np.inf  # pushing the wire in adds overlap: the branch only winds further
