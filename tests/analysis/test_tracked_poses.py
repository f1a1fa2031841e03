"""Tracked poses as a rig records them: a tool on the wire turned through full turns, and a model error larger
than the tracker's jitter, where orientations must help the fit and never hurt its positions."""

import dataclasses

import numpy as np
import pytest

from cannula_cli.analysis.calibration import CalibrationOptions, calibrate
from cannula_cli.analysis.observation import Tool, noise_from_repeats
from cannula_cli.analysis.simulation import simulate
from cannula_cli.specs.loading import load_design
from cannula_cli.specs.measurements import read_measurements
from tests.analysis.test_lab_data import FRAME_A, FRAME_B, WEBSTER, write_file


def _full_turns(markers):
    """The wire through a full turn and back at three translations, then both tubes turned together once round."""
    path = []
    for rho2 in (40.0, 60.0, 78.0):
        path += [(f"r{rho2:g}_a{a}", np.array([30.0, rho2]), np.array([0.0, float(a)]), list(markers)) for a in range(0, 360, 45)]
        path.append((f"r{rho2:g}_back", np.array([30.0, rho2]), np.array([0.0, 0.0]), None))
    path += [(f"both_{a}", np.array([30.0, 60.0]), np.array([float(a), float(a) + 90.0]), list(markers)) for a in range(-180, 180, 60)]
    return path


def test_a_tool_at_a_lateral_offset_turned_through_full_turns_is_fitted_from_poses(tmp_path):
    """The tool rolls with the wire: its offset and rotation, in the wire's material frame, come back within
    their intervals, and positions and orientations both end at the noise."""
    design = load_design(WEBSTER)
    tool = Tool(np.array([4.0, -1.5, 6.0]), np.radians([5.0, -8.0, 20.0]))
    rows = simulate(design, _full_turns(["tool"]), "transmission", {}, design.robot.known_loads, noise_mm=0.05,
                    noise_deg=0.1, frames=[FRAME_A, FRAME_B], tool=tool, repeats=3, seed=21)
    data = read_measurements(design, write_file(tmp_path, design, rows, "tool.csv"))
    fit = calibrate(design, data, CalibrationOptions("transmission", parameter_names=[], loss="least_squares"))
    truth = dict(zip(["tool_x_mm", "tool_y_mm", "tool_z_mm"], tool.offset_mm))
    truth.update(zip(["tool_wx_deg", "tool_wy_deg", "tool_wz_deg"], np.degrees(tool.rotation_vector)))
    for p in fit.tool:
        assert p.ci95_low <= truth[p.name] <= p.ci95_high and p.ci95_high - p.ci95_low < 0.5, p
    assert fit.after.mean_mm < 0.15 and fit.after.mean_deg < 0.3
    weighting = fit.orientation_weighting
    assert weighting is not None and abs(weighting.orientation_scatter_deg / 0.1 - 1.0) < 0.15


def _rig_with_model_error(tmp_path):
    """A 2-session rig, 4 frames per visit with small jitter, tip and end1 tracked with orientations, and a robot
    the fitted model cannot represent (its outer tube's precurvature 12 % off and the wire's zero 4 deg off,
    while only b1 and b2 are fitted)."""
    design = load_design(WEBSTER)
    hidden = {"curvature1_scale": 1.12, "alpha2_offset_deg": 4.0, "b1_per_m": 5.7}
    rows = simulate(design, _full_turns(["tip", "end1"]), "transmission", hidden, design.robot.known_loads,
                    noise_mm=0.03, noise_deg=0.05, frames=[FRAME_A, FRAME_B], repeats=4, seed=5)
    return design, read_measurements(design, write_file(tmp_path, design, rows, "rig.csv"))


@pytest.mark.slow
def test_orientations_never_make_the_positions_worse_on_a_rig_with_model_error(tmp_path):
    design, data = _rig_with_model_error(tmp_path)
    jitter = noise_from_repeats(data).sigma_deg
    assert jitter < 0.1  # the repeats see the tracker, not the model error
    positions = calibrate(design, dataclasses.replace(data, quaternion=np.full_like(data.quaternion, np.nan)), CalibrationOptions("transmission"))
    poses = calibrate(design, data, CalibrationOptions("transmission"))
    assert poses.after.mean_mm <= 1.15 * positions.after.mean_mm, (poses.after.mean_mm, positions.after.mean_mm)
    assert poses.after.mean_deg < poses.before.mean_deg
    assert poses.orientation_weighting.sigma_deg > 10 * jitter  # the model error, not the jitter, sets the weight
    assert poses.orientation_weighting.positions_only.after.mean_mm == pytest.approx(positions.after.mean_mm, rel=1e-6)


@pytest.mark.slow  # half a minute: two joint fits of the rig
def test_weighing_orientations_by_the_jitter_alone_is_what_hurts(tmp_path):
    """The same rig fitted with the repeats' spread as the orientation noise: the positions degrade beyond the
    1.15 x the estimated weighting keeps (the failure the estimate exists for)."""
    design, data = _rig_with_model_error(tmp_path)
    jitter = noise_from_repeats(data).sigma_deg
    estimated = calibrate(design, data, CalibrationOptions("transmission"))
    by_jitter = calibrate(design, data, CalibrationOptions("transmission", noise_deg=jitter))
    alone = estimated.orientation_weighting.positions_only.after.mean_mm
    assert by_jitter.after.mean_mm > 1.15 * alone


def test_each_session_held_out_is_predicted_by_the_model_fitted_on_the_other(tmp_path):
    """Trained on one session, right on the other: the held-out session's error is its noise once only its
    frame is registered; a model that misses the hidden b1 carries its error over."""
    from cannula_cli.analysis.session_folds import session_folds

    design = load_design(WEBSTER)
    rows = simulate(design, _full_turns(["tip", "end1"]), "transmission", {"b1_per_m": 6.2}, design.robot.known_loads,
                    noise_mm=0.05, frames=[FRAME_A, FRAME_B], seed=12)
    data = read_measurements(design, write_file(tmp_path, design, rows, "two_days.csv"))
    fit = calibrate(design, data, CalibrationOptions("transmission", loss="least_squares", noise_mm=0.05))
    folds = session_folds(design, data, fit, design.robot.known_loads, 0.05)
    assert [f.session for f in folds] == data.sessions and len(folds) == 2
    for f in folds:
        assert abs(f.trained_values["b1_per_m"] - 6.2) < 0.1 and f.mean_mm < 0.12, f
    frames_only = calibrate(design, data, CalibrationOptions("transmission", parameter_names=[], loss="least_squares", noise_mm=0.05))
    assert min(f.mean_mm for f in session_folds(design, data, frames_only, design.robot.known_loads, 0.05)) > 0.3
