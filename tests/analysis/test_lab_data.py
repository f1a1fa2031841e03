"""Lab data round trips: simulate a rig (orientations, repeats, sessions, a tool), write the measurement
file, read it back, calibrate, and recover what made the data within the fit's own intervals."""

import csv
import io

import numpy as np
import pytest

from cannula_cli.analysis.calibration import CalibrationOptions, calibrate
from cannula_cli.analysis.observation import Frame, Tool, noise_from_repeats
from cannula_cli.analysis.simulation import measurement_table, simulate
from cannula_cli.specs.loading import load_design
from cannula_cli.specs.measurements import read_measurements
from tests.conftest import DESIGNS

WEBSTER = DESIGNS / "webster2008.toml"
FRAME_A = Frame(np.array([0.10, -0.05, 0.30]), np.array([40.0, -20.0, 210.0]))
FRAME_B = Frame(np.array([-0.20, 0.15, 0.05]), np.array([-35.0, 60.0, 180.0]))


def grid_path(markers, rho2_values=(40.0, 78.0), angles=range(0, 241, 40), rho1=30.0):
    path = []
    for rho2 in rho2_values:
        path += [(f"r{rho2:g}_a{a}", np.array([rho1, rho2]), np.array([0.0, float(a)]), list(markers)) for a in angles]
    path += [("both_a", np.array([rho1, 60.0]), np.array([60.0, 150.0]), list(markers)),
             ("both_b", np.array([rho1, 60.0]), np.array([-90.0, 60.0]), list(markers))]
    return path


def write_file(tmp_path, design, rows, name="measured.csv"):
    header, cells = measurement_table(rows, len(design.tubes))
    path = tmp_path / name
    text = io.StringIO()
    csv.writer(text, lineterminator="\n").writerows([header] + cells)
    path.write_text(text.getvalue())
    return path


def straight_outer_design(tmp_path):
    """The prototype with a straight outer tube: turning the wire then turns the whole shape about z."""
    text = WEBSTER.read_text().replace("curvature_per_mm = 0.0099", "curvature_per_mm = 0.0", 1)
    path = tmp_path / "straight_outer.toml"
    path.write_text(text)
    return load_design(path)


def test_two_sessions_get_two_frames_and_the_same_physics(tmp_path):
    design = load_design(WEBSTER)
    truth = {"b1_per_m": 5.65, "b2": 4.69}
    rows = simulate(design, grid_path(["tip", "end1", "s=15"]), "transmission", truth, design.robot.known_loads,
                    noise_mm=0.1, frames=[FRAME_A, FRAME_B], seed=3)
    data = read_measurements(design, write_file(tmp_path, design, rows))
    assert data.sessions == ["session1", "session2"]
    fit = calibrate(design, data, CalibrationOptions("transmission", loss="least_squares", noise_mm=0.1))
    for p in fit.parameters:
        assert p.ci95_low <= truth[p.name] <= p.ci95_high, p
    for fitted, true in zip(fit.frames, (FRAME_A, FRAME_B)):
        assert np.allclose(fitted.rotation_vector, true.rotation_vector, atol=2e-3)
        assert np.allclose(fitted.translation_mm, true.translation_mm, atol=0.3)
    # one frame for both sessions cannot explain the data
    merged = read_measurements(design, write_file(tmp_path, design, [r.__class__(**{**r.__dict__, "session": ""}) for r in rows], "merged.csv"))
    single = calibrate(design, merged, CalibrationOptions("transmission", loss="least_squares", noise_mm=0.1))
    assert single.after.mean_mm > 20 * fit.after.mean_mm


def test_repeated_frames_estimate_the_noise_within_20_percent(tmp_path):
    design = load_design(WEBSTER)
    rows = simulate(design, grid_path(["tip", "end1"]), "transmission", {}, design.robot.known_loads, noise_mm=0.25,
                    noise_deg=0.4, frames=[FRAME_A], repeats=5, seed=4)
    data = read_measurements(design, write_file(tmp_path, design, rows))
    noise = noise_from_repeats(data)
    assert noise.source == "repeated frames within a visit"
    assert abs(noise.sigma_mm / 0.25 - 1) < 0.2
    assert abs(noise.sigma_deg / 0.4 - 1) < 0.2


def test_a_tool_offset_is_recovered_within_its_interval(tmp_path):
    design = load_design(WEBSTER)
    offset = np.array([1.5, -2.0, 12.0])
    rows = simulate(design, grid_path(["tool", "end1"]), "transmission", {}, design.robot.known_loads, noise_mm=0.1,
                    frames=[FRAME_A], tool=Tool(offset, np.zeros(3)), seed=5)
    data = read_measurements(design, write_file(tmp_path, design, rows))
    fit = calibrate(design, data, CalibrationOptions("transmission", loss="least_squares", noise_mm=0.1))
    assert [p.name for p in fit.tool] == ["tool_x_mm", "tool_y_mm", "tool_z_mm"]
    for p, true in zip(fit.tool, offset):
        assert p.ci95_low <= true <= p.ci95_high, p
        assert p.ci95_high - p.ci95_low < 1.0
    assert fit.after.mean_mm < 0.3


def test_an_oriented_sensor_on_the_outer_tube_identifies_a_wire_offset_that_the_tip_alone_leaves_open(tmp_path):
    """With a straight outer tube, turning the wire by an offset turns the whole shape, and the wire's own
    frame at the tip, about the base z axis, exactly as a turned tracker frame would: neither the tip's
    position nor its tracked orientation can tell them apart. A sensor on the outer tube's end rolls with the
    outer tube, which the offset does not turn: its orientation separates the two."""
    design = straight_outer_design(tmp_path)
    truth = 8.0
    path = grid_path(["tip", "end1"], rho2_values=(40.0, 60.0, 78.0), angles=range(0, 301, 60))
    args = (design, path, "transmission", {"alpha2_offset_deg": truth}, design.model.loads())
    positions = read_measurements(design, write_file(tmp_path, design, simulate(*args, noise_mm=0.1, frames=[FRAME_A], seed=6), "p.csv"))
    poses = read_measurements(design, write_file(tmp_path, design, simulate(*args, noise_mm=0.1, noise_deg=0.2, frames=[FRAME_A], seed=6), "q.csv"))
    from cannula_cli.analysis.calibration import identifiability

    blind = calibrate(design, positions, CalibrationOptions("transmission", parameter_names=["alpha2_offset_deg"], loss="least_squares", noise_mm=0.1, grid=False))
    assert not np.isfinite(blind.parameters[0].std)
    assert blind.parameters[0].interval_text == "not identifiable"
    assert any("measurement frame" in line for line in identifiability(blind))
    tip_only = poses.subset(np.array([m.name == "tip" for m in poses.markers]))
    rolled = calibrate(design, tip_only, CalibrationOptions("transmission", parameter_names=["alpha2_offset_deg"], loss="least_squares", noise_mm=0.1, noise_deg=0.2, grid=False))
    assert not np.isfinite(rolled.parameters[0].std)
    seen = calibrate(design, poses, CalibrationOptions("transmission", parameter_names=["alpha2_offset_deg"], loss="least_squares", noise_mm=0.1, noise_deg=0.2, grid=False))
    p = seen.parameters[0]
    assert p.ci95_low <= truth <= p.ci95_high and p.ci95_high - p.ci95_low < 1.0, p
    assert seen.after.mean_deg < 0.5


def test_simulate_then_calibrate_covers_the_truth(tmp_path):
    """Coverage over seeds: of 8 intervals at 95 % (b1, b2 over four data sets) about 0.4 miss if the
    intervals are honest; three or more misses would happen by chance with probability below 1 %."""
    design = load_design(WEBSTER)
    truth = {"b1_per_m": 5.65, "b2": 4.69}
    misses = 0
    for seed in range(4):
        rows = simulate(design, grid_path(["tip", "end1"]), "transmission", truth, design.robot.known_loads, noise_mm=0.2,
                        frames=[FRAME_B], seed=10 + seed)
        data = read_measurements(design, write_file(tmp_path, design, rows))
        fit = calibrate(design, data, CalibrationOptions("transmission", loss="least_squares", noise_mm=0.2))
        misses += sum(not (p.ci95_low <= truth[p.name] <= p.ci95_high) for p in fit.parameters)
    assert misses <= 2


def test_a_base_offset_is_recovered_and_its_effect_is_a_candidate(tmp_path):
    """The cannula leaves the actuation unit 3 mm beyond the point its joint zeros were measured from."""
    from cannula_cli.core.effects import EFFECTS
    from cannula_cli.core.parameters import effect_parameters

    assert effect_parameters(["base_offset"], 2) == ["base_offset_mm"] and "base_offset" in EFFECTS
    design = load_design(DESIGNS / "webster2008.toml")
    rows = simulate(design, grid_path(["tip", "end1", "s=15"]), "transmission", {"base_offset_mm": 3.0},
                    design.robot.known_loads, noise_mm=0.1, seed=4)
    data = read_measurements(design, write_file(tmp_path, design, rows, "base.csv"))
    fit = calibrate(design, data, CalibrationOptions("transmission", parameter_names=["b1_per_m", "b2", "base_offset_mm"]))
    offset = next(p for p in fit.parameters if p.name == "base_offset_mm")
    assert offset.ci95_low <= 3.0 <= offset.ci95_high and abs(offset.value - 3.0) < 0.3


@pytest.mark.parametrize("design_file, offset", [
    ("webster2008.toml", (1.5, -1.0, 9.0)),
    ("three_tube.toml", (0.0, 2.0, 6.0)),
])
def test_a_tool_screwed_on_the_tip_is_recovered_as_the_tool_offset_effect(tmp_path, design_file, offset):
    """The tracker follows a point on a tool fixed to the tip, but the rows say ``tip``: the tool_offset
    effect puts that point at p_tip + R_tip o (the tip frame, the wire's material frame) and a fit recovers o."""
    from cannula_cli.core.effects import EFFECTS
    from cannula_cli.core.parameter_names import TOOL_OFFSET_PARAMETERS
    from cannula_cli.core.parameters import effect_parameters

    assert effect_parameters(["tool_offset"], 3) == list(TOOL_OFFSET_PARAMETERS) and "tool_offset" in EFFECTS
    design = load_design(DESIGNS / design_file)
    hidden = dict(zip(TOOL_OFFSET_PARAMETERS, offset))
    rows = simulate(design, _rotation_grid(design), design.model.mechanics, hidden, design.robot.known_loads,
                    noise_mm=0.1, seed=7)
    data = read_measurements(design, write_file(tmp_path, design, rows, "tool.csv"))
    plain = calibrate(design, data, CalibrationOptions(design.model.mechanics, parameter_names=[], noise_mm=0.1))
    fit = calibrate(design, data, CalibrationOptions(design.model.mechanics, parameter_names=list(TOOL_OFFSET_PARAMETERS), noise_mm=0.1))
    for p in fit.parameters:
        assert p.ci95_low <= hidden[p.name] <= p.ci95_high and abs(p.value - hidden[p.name]) < 0.5, p
    assert fit.after.mean_tip_mm < 0.25 < plain.after.mean_tip_mm


def _rotation_grid(design):
    """Tip and end1 at each tube's rotation in 60 deg steps, the others held, at home translations."""
    home = design.named_configuration("home")
    rho, alpha = np.array(home.rho_mm, float), np.array(home.alpha_deg, float)
    path = []
    for i in range(len(design.tubes)):
        for a in range(-120, 121, 60):
            turned = alpha.copy()
            turned[i] = a
            path.append((f"t{i + 1}_{a}", rho, turned, ["tip", "end1"]))
    return path
