"""Inverse kinematics (issue 16): random reachable targets, unreachable ones, and a target behind a snap."""

import numpy as np
import pytest

from cannula_cli import api
from cannula_cli.analysis.inverse import solve_ik
from cannula_cli.specs.loading import load_design
from tests.conftest import DESIGNS

WEBSTER = load_design(DESIGNS / "webster2008.toml")
THREE = load_design(DESIGNS / "three_tube.toml")


def tip_of(design, rho, alpha_deg, mechanics=None):
    return api.fk(design, rho_mm=rho, alpha_deg=alpha_deg, mechanics=mechanics).configurations[-1].T_tip[:3, 3]


@pytest.mark.parametrize("seed", range(2))
def test_random_reachable_targets_are_reached_to_0_01_mm(seed):
    rng = np.random.default_rng(seed)
    rho = np.array([30.0, rng.uniform(42.0, 98.0)])
    alpha = np.array([rng.uniform(-60.0, 60.0), rng.uniform(-120.0, 120.0)])
    target = tip_of(WEBSTER, rho, alpha)
    result = solve_ik(WEBSTER, target, starts=4, seed=seed)
    assert result.reached
    for s in result.solutions:
        assert s.error_mm <= 0.01
        assert np.linalg.norm(tip_of(WEBSTER, s.rho_mm, s.alpha_deg) - target) <= 0.01 or s.path != "reachable"
    assert result.solutions[0].path == "reachable"  # the straight path from home gets there (it did for the truth)


@pytest.mark.parametrize("seed", range(2))
def test_random_reachable_targets_of_the_rod_model_are_reached_to_0_01_mm(seed):
    """Targets made by the distributed model's fk; its IK starts from eq. (3)'s solutions and must still land
    on the rod model's own tip, with the rod model's own margin."""
    rng = np.random.default_rng(10 + seed)
    rho = np.array([30.0, rng.uniform(42.0, 98.0)])
    alpha = np.array([rng.uniform(-60.0, 60.0), rng.uniform(-120.0, 120.0)])
    target = tip_of(WEBSTER, rho, alpha, "distributed")
    result = solve_ik(WEBSTER, target, starts=4, seed=seed, mechanics="distributed")
    assert result.reached
    for s in result.solutions:
        assert s.error_mm <= 0.01 and 0 < s.margin_deg
        if s.path == "reachable":
            assert np.linalg.norm(tip_of(WEBSTER, s.rho_mm, s.alpha_deg, "distributed") - target) <= 0.01
    assert any(s.path == "reachable" for s in result.solutions)


def test_a_three_tube_target_is_reached_inside_the_limits():
    rho, alpha = np.array(THREE.joints.home.rho_mm) + [0.0, 5.0, 10.0], np.array([10.0, -40.0, 70.0])
    target = tip_of(THREE, rho, alpha)
    result = solve_ik(THREE, target, starts=4)
    assert result.reached and result.solutions[0].error_mm <= 0.01
    rho_limits = np.array(THREE.joints.limits.rho_mm)
    for s in result.solutions:
        assert np.all(s.rho_mm >= rho_limits[:, 0] - 1e-9) and np.all(s.rho_mm <= rho_limits[:, 1] + 1e-9)


def test_an_approach_direction_is_met_with_the_point():
    rho, alpha = np.array([30.0, 70.0]), np.array([20.0, 80.0])
    fk = api.fk(WEBSTER, rho_mm=rho, alpha_deg=alpha)
    T = fk.configurations[-1].T_tip
    result = solve_ik(WEBSTER, T[:3, 3], T[:3, 2], starts=4)
    assert result.reached
    best = result.solutions[0]
    assert best.error_mm <= 0.01 and best.direction_error_deg < 0.01


def test_an_unreachable_target_gets_the_nearest_point_and_its_distance():
    result = solve_ik(WEBSTER, [0.0, 0.0, 400.0], starts=4)
    assert not result.reached and not result.solutions
    assert result.nearest.error_mm == pytest.approx(np.linalg.norm(result.nearest.tip_mm - [0.0, 0.0, 400.0]))
    assert result.nearest.error_mm > 150.0  # the prototype reaches about 190 mm from the base at most


def test_a_target_behind_a_snap_is_reported_as_reached_only_through_it(tmp_path):
    """One degree of freedom (the wire's rotation, 250-310 deg at full overlap): the robot at 250 deg snaps at
    267.6 deg (eq. 11), so the tip it has at 300 deg is reached only through that snap."""
    text = (DESIGNS / "webster2008.toml").read_text()
    text = text.replace('home = { rho_mm = [30.0, 40.0], alpha_deg = [0.0, 0.0] }', 'home = { rho_mm = [30.0, 40.0], alpha_deg = [0.0, 250.0] }')
    text = text.replace('rho_mm = [[30.0, 30.0], [40.0, 100.0]]', 'rho_mm = [[30.0, 30.0], [40.0, 40.0]]')
    text = text.replace('alpha_deg = [[-180.0, 180.0], [-360.0, 360.0]]', 'alpha_deg = [[0.0, 0.0], [250.0, 310.0]]')
    text = text.split("[joints.configurations]")[0]
    path = tmp_path / "one_dof.toml"
    path.write_text(text)
    design = load_design(path)
    fk = api.fk(design, alpha_deg=[0.0, 300.0])
    assert len(fk.snaps) == 1
    target = fk.configurations[-1].T_tip[:3, 3]
    result = solve_ik(design, target, starts=6)
    assert result.reached
    assert {s.path for s in result.solutions} == {"through a snap"}
    assert result.solutions[0].alpha_deg[1] == pytest.approx(300.0, abs=0.05)
