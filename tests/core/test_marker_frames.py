"""Marker frames are the material frames of their tubes: checks no round trip through our own simulator can fool.

A sensor or tool fixed to a tube rolls when the tube turns. So turning every
tube by the same angle d turns the whole robot rigidly about the base axis:
every marker's pose, frame included, and every point of a tool at an offset,
by Rz(d). A single tube turned about its own axis turns its tip frame by the
same angle (built here from the arc's closed form, not from the code's eq. 4).
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cannula_cli.analysis.observation import Tool
from cannula_cli.analysis.simulation import simulate
from cannula_cli.core.forward import forward_kinematics
from cannula_cli.core.loads import NO_LOADS, Loads
from cannula_cli.core.tubes import Tube, TubeSet

from ..conftest import DESIGNS
from cannula_cli.specs.loading import load_design


def Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def Ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


GRAVITY_ALONG_Z = Loads(gravity=(0.0, 0.0, -9.81))
TOOL = Tool(np.array([5.0, -2.0, 3.0]), np.array([0.2, -0.1, 0.4]))
MARKERS = {"webster2008": ["tip", "end1", "s=15", "tool"], "three_tube": ["tip", "end1", "end2", "s=15", "s=50", "tool"]}
PATHS = {
    "webster2008": [([30.0, 40.0], [0.0, 0.0]), ([30.0, 60.0], [20.0, 140.0]), ([40.0, 78.0], [-30.0, 250.0])],
    "three_tube": [([20.0, 40.0, 70.0], [0.0, 0.0, 0.0]), ([20.0, 60.0, 110.0], [10.0, 90.0, -90.0]),
                   ([15.0, 50.0, 100.0], [-40.0, 150.0, 30.0])],
}


def _seen(design, mechanics, loads, delta_deg, shift_mm=0.0):
    """Every marker of the path as the tracker sees it in the base frame: positions (M, 3) and frames (M, 3, 3)."""
    path = [(str(k), np.array(r) + shift_mm, np.array(a) + delta_deg, MARKERS[design.name])
            for k, (r, a) in enumerate(PATHS[design.name])]
    rows = simulate(design, path, mechanics, {}, loads, noise_mm=0.0, noise_deg=0.0, tool=TOOL)
    p = np.array([r.position_mm for r in rows])
    q = np.array([r.quaternion for r in rows])
    return p, Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()


CASES = [(name, mechanics, loads) for name in ("webster2008", "three_tube")
         for mechanics, loads in (("rigid", NO_LOADS), ("transmission", NO_LOADS), ("distributed", NO_LOADS),
                                  ("transmission", GRAVITY_ALONG_Z), ("distributed", GRAVITY_ALONG_Z))]


@pytest.mark.parametrize("name, mechanics, loads", CASES,
                         ids=[f"{n}-{m}-{'gravity' if l.any else 'free'}" for n, m, l in CASES])
def test_turning_every_tube_turns_every_marker_pose_and_tool_point_about_z(name, mechanics, loads):
    design = load_design(DESIGNS / f"{name}.toml")
    p, R = _seen(design, mechanics, loads, 0.0)
    delta = 30.0
    p_turned, R_turned = _seen(design, mechanics, loads, delta)
    turn = Rz(np.radians(delta))
    np.testing.assert_allclose(p_turned, p @ turn.T, atol=1e-9 if mechanics != "distributed" else 1e-7)
    np.testing.assert_allclose(R_turned, turn @ R, atol=1e-9 if mechanics != "distributed" else 1e-7)


@pytest.mark.parametrize("mechanics", ["rigid", "transmission", "distributed"])
def test_translating_every_tube_moves_every_marker_along_the_entry_axis(mechanics):
    """The shape beyond the base is unchanged: every pose moves by the shift along +z, frames unchanged
    (the transmissions' torsional lengths do not change with a common translation)."""
    design = load_design(DESIGNS / "webster2008.toml")
    p, R = _seen(design, mechanics, NO_LOADS, 0.0)
    p_moved, R_moved = _seen(design, mechanics, NO_LOADS, 0.0, shift_mm=5.0)
    backbone = np.array([not r.startswith("s=") for r in MARKERS["webster2008"]] * len(PATHS["webster2008"]))
    np.testing.assert_allclose(p_moved[backbone], p[backbone] + [0.0, 0.0, 5.0], atol=1e-7)
    np.testing.assert_allclose(R_moved[backbone], R[backbone], atol=1e-7)


@pytest.mark.parametrize("mechanics", ["rigid", "transmission", "distributed"])
@pytest.mark.parametrize("alpha_deg", [0.0, 35.0, -120.0, 200.0])
def test_a_single_tube_turned_about_its_axis_rolls_its_tip_frame_by_that_angle(mechanics, alpha_deg):
    """One tube, one arc: the tip frame is Rz(alpha) Ry(k d), built from the circle, not from eq. (4)'s code."""
    k, d, rho = 0.015, 60.0, 25.0
    tubes = TubeSet((Tube(1.2, 0.8, 5e4, 2e4, 150.0, (d,), (k,)),))
    alpha = np.radians([[0.0], [alpha_deg]])
    conf = forward_kinematics(tubes, np.array([[rho], [rho]]), alpha, mechanics).configurations[-1]
    a = np.radians(alpha_deg)
    expected = Rz(a) @ Ry(k * d)
    np.testing.assert_allclose(conf.T_tip[:3, :3], expected, atol=1e-9 if mechanics != "distributed" else 1e-6)
    np.testing.assert_allclose(conf.T_tip[:3, 3], [0, 0, rho] + Rz(a) @ [(1 - np.cos(k * d)) / k, 0, np.sin(k * d) / k],
                               atol=1e-8 if mechanics != "distributed" else 1e-5)


def test_a_tool_off_axis_follows_a_rigid_turn_of_the_robot():
    """The issue's figure: a tool 5 mm off the tip axis. Turned with every tube, it lands where the rigidly
    turned robot puts it (the zero-twist tip frame put it 2.6 mm away)."""
    design = load_design(DESIGNS / "webster2008.toml")
    tool = Tool(np.array([5.0, 0.0, 0.0]), np.zeros(3))
    path = [("0", np.array([30.0, 40.0]), np.array([0.0, 0.0]), ["tool"]),
            ("1", np.array([30.0, 40.0]), np.array([10.0, 60.0]), ["tool"])]
    turned = [(label, r, a + 30.0, m) for label, r, a, m in path]
    p = simulate(design, path, "transmission", {}, NO_LOADS, tool=tool)[-1].position_mm
    p_turned = simulate(design, turned, "transmission", {}, NO_LOADS, tool=tool)[-1].position_mm
    np.testing.assert_allclose(p_turned, Rz(np.radians(30.0)) @ p, atol=1e-9)
