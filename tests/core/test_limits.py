"""Limits and invariances of the forward kinematics."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cannula_cli.core.forward import forward_kinematics
from cannula_cli.core.kinematics import backbone_shape
from cannula_cli.core.tubes import Tube, TubeSet

from ..conftest import FULL_OVERLAP_RHO


def Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def path(rho, alpha_deg):
    return np.array([rho, rho], float), np.radians(np.array([np.zeros(len(rho)), alpha_deg], float))


def test_stiff_transmissions_give_the_rigid_model(prototype):
    rho, alpha = path(FULL_OVERLAP_RHO, [10.0, 150.0])
    stiff = prototype.with_shear_moduli_scaled(1e6)
    rigid = forward_kinematics(prototype, rho, alpha, "rigid").configurations[-1]
    wound = forward_kinematics(stiff, rho, alpha, "transmission").configurations[-1]
    np.testing.assert_allclose(wound.theta, rigid.theta, atol=1e-5)
    np.testing.assert_allclose(wound.T_tip, rigid.T_tip, atol=1e-3)
    soft = forward_kinematics(prototype, rho, alpha, "transmission").configurations[-1]
    assert np.linalg.norm(soft.T_tip[:3, 3] - rigid.T_tip[:3, 3]) > 5.0  # the effect is real at nominal G


@settings(max_examples=40, deadline=None)
@given(st.floats(0.001, 0.05), st.floats(5, 150), st.floats(0, 50), st.floats(-360, 360))
def test_single_tube_is_its_exact_circular_arc(k, d, rho, alpha_deg):
    tube = TubeSet((Tube(1.0, 0.6, 5e4, 2e4, 200.0, (d,), (k,)),))
    for mechanics in ("rigid", "transmission"):
        conf = forward_kinematics(tube, *path([rho], [alpha_deg]), mechanics).configurations[-1]
        a = np.radians(alpha_deg)
        local = np.array([(1 - np.cos(k * d)) / k, 0.0, np.sin(k * d) / k])
        expected = np.array([0, 0, rho]) + Rz(a) @ local
        np.testing.assert_allclose(conf.T_tip[:3, 3], expected, atol=1e-8)
        # tangent at the tip turned by k d in the bending plane
        tangent = Rz(a) @ np.array([np.sin(k * d), 0, np.cos(k * d)])
        np.testing.assert_allclose(conf.T_tip[:3, 2], tangent, atol=1e-10)
        np.testing.assert_allclose(conf.T_tip[:3, :3].T @ conf.T_tip[:3, :3], np.eye(3), atol=1e-12)


def test_straight_tubes_give_a_straight_line_of_the_right_length():
    tubes = TubeSet((Tube(2.0, 1.5, 5e4, 2e4, 100.0, (40.0,), (0.0,)), Tube(1.2, 0.8, 5e4, 2e4, 200.0, (30.0, 20.0), (0.0, 0.0))))
    conf = forward_kinematics(tubes, *path([20.0, 50.0], [30.0, 200.0]), "transmission").configurations[-1]
    np.testing.assert_allclose(conf.T_tip[:3, 3], [0, 0, 100.0], atol=1e-12)
    np.testing.assert_allclose(conf.ends, [[0, 0, 60.0], [0, 0, 100.0]], atol=1e-12)
    shape = backbone_shape(tubes, conf.links, conf.theta, conf.rho)
    assert np.allclose(shape.p[:, :2], 0) and np.isclose(shape.p[-1, 2], 100.0)


THREE = TubeSet((
    Tube(1.8, 1.5, 58e3, 2.1e4, 180.0, (40.0,), (0.010,)),
    Tube(1.3, 1.0, 58e3, 2.1e4, 260.0, (60.0,), (0.012,)),
    Tube(0.8, 0.5, 58e3, 2.1e4, 340.0, (20.0, 40.0), (0.0, 0.02)),
))


@pytest.mark.parametrize("mechanics", ["rigid", "transmission"])
@pytest.mark.parametrize("delta_deg", [37.0, -120.0, 181.0])
def test_rotating_every_tube_rotates_the_shape_about_z(mechanics, delta_deg):
    rho = np.array([[20.0, 40.0, 70.0]] * 2)
    alpha = np.radians([[0.0, 0.0, 0.0], [10.0, 80.0, -60.0]])
    base = forward_kinematics(THREE, rho, alpha, mechanics).configurations[-1]
    turned = forward_kinematics(THREE, rho, alpha + np.radians(delta_deg), mechanics).configurations[-1]
    R = Rz(np.radians(delta_deg))
    np.testing.assert_allclose(turned.T_tip[:3, 3], R @ base.T_tip[:3, 3], atol=1e-8)
    np.testing.assert_allclose(turned.ends, base.ends @ R.T, atol=1e-8)
    np.testing.assert_allclose(turned.T_tip[:3, :3], R @ base.T_tip[:3, :3], atol=1e-9)  # material frames turn with the tubes
    np.testing.assert_allclose(np.unwrap(turned.theta - base.theta), np.radians(delta_deg), atol=1e-8)


@settings(max_examples=60)
@given(st.lists(st.floats(-20.0, 260.0), min_size=3, max_size=3))
def test_the_batch_joint_space_rule_agrees_with_the_one_that_says_why(rho):
    """``in_joint_space`` (batches, for the solvers) and ``joint_space_violations`` (messages) are one rule set."""
    from cannula_cli.core.joints import in_joint_space, joint_space_violations
    from cannula_cli.specs.loading import load_design
    from tests.conftest import DESIGNS

    tubes = load_design(DESIGNS / "three_tube.toml").robot.tubes
    L = np.array([t.L for t in tubes.tubes])
    assert bool(in_joint_space(L, tubes.preshaped_lengths, np.array([rho]))[0]) == (not joint_space_violations(tubes, rho))
