"""Tracking a moving target (``api.ik_track``, ``core.compiled_tracking``): each step reaches its target on the
robot's branch, the tip it reports is the forward kinematics' at its joints, and the compiled descent takes the
steps the numpy driver of ``analysis.inverse`` takes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cannula_cli import api
from cannula_cli.analysis.inverse import _CompiledDescent, _descend, joint_bounds
from cannula_cli.core.differential import tip_poses
from cannula_cli.core.equilibrium import coupling_at, newton_equilibria
from tests.conftest import DESIGNS


@pytest.fixture(scope="module")
def prototype():
    return api.load(DESIGNS / "webster2008.toml")


@pytest.fixture(scope="module")
def solved(prototype):
    start = api.fk(prototype, rho_mm=[30.0, 60.0], alpha_deg=[10.0, 100.0]).configurations[-1].T_tip[:3, 3]
    result = api.ik(prototype, start, starts=0)
    assert result.reached
    return result.best


def test_a_target_moving_along_a_line_is_followed_step_by_step(prototype, solved):
    step, tubes = solved, prototype.robot.tubes
    direction = np.array([0.3, -0.2, 0.5]) / np.linalg.norm([0.3, -0.2, 0.5])
    for k in range(1, 21):
        target = solved.tip_mm + 0.25 * k * direction
        moved = api.ik_track(prototype, step, target)
        assert moved.reached and moved.error_mm <= 0.01, (k, moved.error_mm)
        # a second route to the tip: Newton's method on eq. (3) from the step's own equilibrium, then eq. (4)
        psi, ok = newton_equilibria(moved.state[None], np.radians(moved.alpha_deg)[None], coupling_at(tubes, moved.rho_mm))
        assert ok.all() and np.allclose(psi[0], moved.state, atol=1e-8)
        assert np.allclose(tip_poses(tubes, moved.rho_mm[None], psi)[0, :3, 3], moved.tip_mm, atol=1e-6)
        assert np.max(np.abs(moved.state - step.state)) < 0.2  # the branch the robot was on, not a jump
        step = moved


def test_the_compiled_descent_takes_the_numpy_drivers_steps(prototype, solved):
    target = solved.tip_mm + np.array([1.5, -1.0, 2.0])
    compiled = api.ik_track(prototype, solved, target, tolerance_mm=1e-5)  # both to 1e-6 mm: the same iterates
    robot = prototype.robot
    rho_bounds, alpha_bounds = joint_bounds(prototype)
    low = np.concatenate([rho_bounds[:, 0], np.radians(alpha_bounds[:, 0])])
    high = np.concatenate([rho_bounds[:, 1], np.radians(alpha_bounds[:, 1])])
    q0 = np.concatenate([solved.rho_mm, np.radians(solved.alpha_deg)])
    qs, states, _ = _descend(_CompiledDescent([robot.tubes], np.zeros(1, dtype=np.int64), high), q0[None],
                             solved.state[None], target[None], np.full((1, 3), np.nan), low, high, 1e-5)
    assert np.allclose(compiled.rho_mm, qs[0, :2], atol=1e-6)
    assert np.allclose(compiled.alpha_deg, np.degrees(qs[0, 2:]), atol=1e-5)
    assert np.allclose(compiled.state, states[0], atol=1e-6)


def test_a_target_out_of_reach_ends_at_the_nearest_point_inside_the_limits(prototype, solved):
    far = api.ik_track(prototype, solved, solved.tip_mm + np.array([0.0, 0.0, 500.0]))
    assert not far.reached and far.error_mm > 100
    rho_bounds, _ = joint_bounds(prototype)
    assert np.all(far.rho_mm >= rho_bounds[:, 0] - 1e-9) and np.all(far.rho_mm <= rho_bounds[:, 1] + 1e-9)


def test_a_start_that_is_no_equilibrium_is_refused(prototype, solved):
    nowhere = dataclasses.replace(solved, state=solved.state + np.array([0.0, 2.0]))
    with pytest.raises(ValueError, match="no stable equilibrium"):
        api.ik_track(prototype, nowhere, solved.tip_mm)


def test_a_robot_with_joint_corrections_is_tracked_through_them(prototype, tmp_path):
    """With a zero offset of the wire's rotation the compiled loop cannot apply the correction: the numpy driver
    takes the step, through the robot's joints, and fk of the commanded joints puts the tip at the target."""
    text = (DESIGNS / "webster2008.toml").read_text() + (
        '\n[calibration]\nmechanics = "transmission"\nparameters = { alpha2_offset_deg = 6.0 }\n')
    (tmp_path / "offset.toml").write_text(text)
    offset = api.load(tmp_path / "offset.toml")
    start = api.fk(offset, rho_mm=[30.0, 60.0], alpha_deg=[10.0, 100.0]).configurations[-1].T_tip[:3, 3]
    solved = api.ik(offset, start, starts=0).best
    moved = api.ik_track(offset, solved, start + np.array([0.5, 0.5, 0.5]))
    assert moved.reached and moved.iterations == -1  # -1: the numpy driver, which does not count them
    reached = api.fk(offset, rho_mm=[solved.rho_mm, moved.rho_mm], alpha_deg=[solved.alpha_deg, moved.alpha_deg])
    assert np.allclose(reached.configurations[-1].T_tip[:3, 3], moved.tip_mm, atol=0.02)
