"""One robot object for every analysis (issue 15): calibrated values reach every command, nothing rebuilds tubes."""

import numpy as np
import pytest

from cannula_cli.analysis.calibration import CalibrationOptions, calibrate, fitted_backbone
from cannula_cli.analysis.tolerance import quantities_from_design, tip_spread
from cannula_cli.specs.loading import load_design
from cannula_cli.specs.measurements import read_measurements
from tests.conftest import DESIGNS

CALIBRATED = """
[calibration]
mechanics = "transmission"
parameters = { curvature2_scale = 1.3, rho2_offset_mm = 4.0 }
"""


def calibrated_design(tmp_path, tolerances_scale: float = 1.0):
    text = (DESIGNS / "webster2008.toml").read_text() + CALIBRATED
    path = tmp_path / "calibrated.toml"
    path.write_text(text)
    return load_design(path)


def test_the_robot_is_built_once_and_carries_the_calibration(tmp_path):
    design = calibrated_design(tmp_path)
    assert design.robot is design.robot
    assert design.robot.tubes.tubes[1].section_curvatures[0] == pytest.approx(1.3 * 0.0138)
    assert design.robot.nominal.tubes[1].section_curvatures[0] == pytest.approx(0.0138)
    rho, _ = design.robot.joints([[30.0, 40.0]], [[0.0, 0.0]])
    assert rho[0].tolist() == [30.0, 44.0]


def test_the_tip_spread_of_a_calibrated_design_is_about_its_calibrated_tip(tmp_path):
    """The samples are the calibrated robot with manufactured tubes, not the uncalibrated one (a reviewed bug)."""
    design = calibrated_design(tmp_path)
    spread = tip_spread(quantities_from_design(design), 40, seed=1)
    nominal, samples, _ = spread["partial_overlap"]
    uncalibrated = design.robot.uncalibrated().forward_kinematics(
        [[30.0, 40.0], design.joints.configurations["partial_overlap"].rho_mm],
        np.radians([[0.0, 0.0], design.joints.configurations["partial_overlap"].alpha_deg])).configurations[-1].T_tip[:3, 3]
    assert np.linalg.norm(nominal - uncalibrated) > 3.0  # the calibration moves the tip
    centre = np.median(samples, axis=0)
    assert np.linalg.norm(centre - nominal) < 0.3 * np.linalg.norm(nominal - uncalibrated)


def test_the_drawn_shape_of_a_lengths_fit_ends_at_its_predicted_tip(webster_design, paper_protocol_csv):
    """plot_worst_shapes draws what the fit predicted: with translation offsets, the arcs at the corrected rho."""
    data = read_measurements(webster_design, paper_protocol_csv)
    fit = calibrate(webster_design, data, CalibrationOptions("transmission", parameter_names=["b1_per_m", "b2", "rho2_offset_mm"]))
    assert abs(fit.values["rho2_offset_mm"]) > 0.05
    tip = [j for j, m in enumerate(data.markers) if m.name == "tip"]
    for j in tip[:5]:
        k = data.point_waypoint[j]
        assert np.linalg.norm(fitted_backbone(fit, k)[-1] - fit.prediction.p_base[j]) < 1e-6
