"""Calibration on simulated data (Sec. VI-D, VI-E): known truth, noise, an unknown camera frame."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial.transform import Rotation

from cannula_cli.analysis.calibration import CalibrationOptions, calibrate
from cannula_cli.analysis.observation import Frame, register_points
from cannula_cli.analysis.residuals import error_trends
from cannula_cli.core.parameters import nominal_values, tubes_with_parameters
from cannula_cli.core.tubes import Tube, TubeSet
from cannula_cli.specs.design import Design
from cannula_cli.specs.measurements import read_measurements
from tests.conftest import SIMULATED_NOISE_MM, hidden_prototype, prototype_tubes
from tests.simulated import CAMERA_ROTATION_VECTOR, CAMERA_TRANSLATION_MM, paper_protocol, simulate, write_measurements

# mean length of a 3-D Gaussian error with sigma s per coordinate: 2 s sqrt(2 / pi)
NOISE_MEAN_DISTANCE_MM = 2 * SIMULATED_NOISE_MM * np.sqrt(2 / np.pi)
TRUTH = nominal_values(hidden_prototype(), ["b1_per_m", "b2", "B"])


@pytest.fixture(scope="module")
def fits(paper_protocol_csv):
    from cannula_cli.specs.loading import load_design
    from tests.conftest import DESIGNS

    design = load_design(DESIGNS / "webster2008.toml")
    data = read_measurements(design, paper_protocol_csv)
    return {m: calibrate(design, data, CalibrationOptions(m)) for m in ("transmission", "rigid")}


def test_transmission_model_recovers_b1_b2_within_their_confidence_intervals(fits):
    fit = fits["transmission"]
    assert fit.converged
    for p in fit.parameters:
        assert p.ci95_low <= TRUTH[p.name] <= p.ci95_high, (p, TRUTH[p.name])
        assert abs(p.value - p.start) > 3 * p.std  # it moved: the data, not the start, decided


def test_transmission_model_brings_the_error_down_to_the_noise(fits):
    fit = fits["transmission"]
    assert fit.after.mean_tip_mm <= 1.3 * NOISE_MEAN_DISTANCE_MM
    assert fit.after.mean_mm <= 1.3 * NOISE_MEAN_DISTANCE_MM
    assert fit.before.mean_tip_mm > 3 * fit.after.mean_tip_mm


def test_rigid_model_keeps_a_large_tip_error_that_grows_with_relative_rotation(fits):
    """The paper's conclusion (Sec. VI-E): torsionless models stay wrong even when calibrated."""
    rigid, transmission = fits["rigid"], fits["transmission"]
    assert rigid.after.mean_tip_mm > 5 * transmission.after.mean_tip_mm
    assert rigid.after.mean_tip_mm > 10 * NOISE_MEAN_DISTANCE_MM
    trend = next(t for t in error_trends(rigid.data, rigid.after.distances_mm)
                 if t.marker == "tip" and t.variable.name == "alpha2_deg - alpha1_deg")
    assert trend.spearman > 0.6 and trend.high_mean_mm > 2 * trend.low_mean_mm


def test_the_fitted_frame_is_the_camera_frame(fits):
    frame = fits["transmission"].frame
    moved = Rotation.from_rotvec(frame.rotation_vector) * Rotation.from_rotvec(CAMERA_ROTATION_VECTOR).inv()
    assert np.degrees(moved.magnitude()) < 0.5
    assert np.linalg.norm(frame.translation_mm - CAMERA_TRANSLATION_MM) < 1.0


def test_least_squares_and_robust_losses_recover_the_truth_too(webster_design, paper_protocol_csv):
    data = read_measurements(webster_design, paper_protocol_csv)
    for loss in ("least_squares", "robust"):
        fit = calibrate(webster_design, data, CalibrationOptions("transmission", loss=loss, noise_mm=SIMULATED_NOISE_MM))
        for p in fit.parameters:
            assert p.ci95_low <= TRUTH[p.name] <= p.ci95_high, (loss, p)


# a robust fit from the start grid (11 s before the compiled loop, about 2 s now)
@pytest.mark.slow
def test_robust_loss_resists_an_outlier_that_biases_least_squares(webster_design, tmp_path):
    rows = simulate(hidden_prototype(), paper_protocol(), noise_mm=SIMULATED_NOISE_MM, seed=3)
    tip_rows = [r for r in rows if r[5] == "tip"]
    for r in tip_rows[10:13]:  # three gross mislabelled points
        r[6] += 25.0
    data = read_measurements(webster_design, write_measurements(tmp_path / "outliers.csv", rows))
    robust = calibrate(webster_design, data, CalibrationOptions("transmission", loss="robust", noise_mm=SIMULATED_NOISE_MM))
    squares = calibrate(webster_design, data, CalibrationOptions("transmission", loss="least_squares"))
    robust_miss = max(abs(p.value - TRUTH[p.name]) / TRUTH[p.name] for p in robust.parameters)
    squares_miss = max(abs(p.value - TRUTH[p.name]) / TRUTH[p.name] for p in squares.parameters)
    assert robust_miss < 0.5 * squares_miss


def test_hold_frame_fits_the_model_only(webster_design, paper_protocol_csv):
    data = read_measurements(webster_design, paper_protocol_csv)
    fit = calibrate(webster_design, data, CalibrationOptions("rigid", hold_frame=True))
    free = calibrate(webster_design, data, CalibrationOptions("rigid"))
    assert np.allclose(fit.frame.rotation_vector, fit.frame_start.rotation_vector)
    assert fit.rotation_moved_deg == 0.0 and fit.origin_moved_mm == 0.0
    # the model still fits (its error falls), but a frame free to move fits at least as well
    assert fit.after.mean_mm < fit.before.mean_mm
    assert free.after.mean_mm <= fit.after.mean_mm + 1e-9
    assert fit.values["B"] != pytest.approx(free.values["B"], rel=1e-6)


def test_single_tube_curvature_scale_is_recovered_exactly_without_noise(tmp_path):
    """One tube is an exact arc; its curvature is the only shape parameter."""
    tube = Tube(1.0, 0.6, 58e3, 21e3, 100.0, (60.0,), (0.012,), "only")
    truth = TubeSet((tube,))
    design = Design.model_validate({
        "name": "one", "tubes": [{"name": "only", "od_mm": 1.0, "id_mm": 0.6, "transmission_mm": 100.0,
                                   "sections": [{"length_mm": 60.0, "curvature_per_mm": 0.010}]}],
        "joints": {"home": {"rho_mm": [10.0], "alpha_deg": [0.0]}},
    })
    visits = [(f"r{rho:g}_a{a}", (rho,), (float(a),)) for rho in (10.0, 30.0) for a in (0, 90, 180)]
    rows = simulate(truth, visits, markers=("tip", "s=5", "s=40"), noise_mm=0.0, rigid=True)
    data = read_measurements(design, write_measurements(tmp_path / "one.csv", rows, n=1))
    fit = calibrate(design, data, CalibrationOptions("rigid", parameter_names=["curvature1_scale"], loss="least_squares"))
    assert fit.parameters[0].value == pytest.approx(1.2, rel=1e-6)
    assert fit.after.mean_mm < 1e-4


def test_parameters_round_trip_to_the_nominal_tubes():
    tubes = prototype_tubes()
    values = nominal_values(tubes, ["b1_per_m", "b2"])
    again = tubes_with_parameters(tubes, values)
    for a, b in zip(again.tubes, tubes.tubes):
        assert a.E == pytest.approx(b.E) and a.G == pytest.approx(b.G)


@given(b1=st.floats(2.0, 12.0), b2=st.floats(1.0, 10.0))
@settings(max_examples=30, deadline=None)
def test_b_parameters_give_tubes_with_those_b_values(b1, b2):
    tubes = tubes_with_parameters(prototype_tubes(), {"b1_per_m": b1, "b2": b2})
    got = nominal_values(tubes, ["b1_per_m", "b2"])
    assert got["b1_per_m"] == pytest.approx(b1, rel=1e-9) and got["b2"] == pytest.approx(b2, rel=1e-9)


def test_conflicting_parameters_are_refused():
    with pytest.raises(ValueError, match="stiffness ratio"):
        tubes_with_parameters(prototype_tubes(), {"bending2_scale": 1.2, "B": 2.0})
    with pytest.raises(ValueError, match="transmission stiffnesses"):
        tubes_with_parameters(prototype_tubes(), {"b2": 4.0, "torsion1_scale": 1.1})


@given(
    rotation=st.tuples(*[st.floats(-1.0, 1.0)] * 3),
    translation=st.tuples(*[st.floats(-100.0, 100.0)] * 3),
    seed=st.integers(0, 1000),
)
@settings(max_examples=30, deadline=None)
def test_registration_recovers_any_rigid_transform(rotation, translation, seed):
    points = np.random.default_rng(seed).normal(scale=30.0, size=(8, 3))
    true = Frame(np.array(rotation), np.array(translation))
    found = register_points(points, true.apply(points))
    assert np.allclose(found.apply(points), true.apply(points), atol=1e-8)


def test_a_parameter_the_model_ignores_is_reported_unidentifiable(webster_design, paper_protocol_csv):
    from cannula_cli.analysis.calibration import identifiability

    data = read_measurements(webster_design, paper_protocol_csv)
    fit = calibrate(webster_design, data, CalibrationOptions("rigid", parameter_names=["B", "torsion1_scale"], loss="least_squares"))
    words = " ".join(identifiability(fit))
    assert "torsion1_scale has no effect on the measured points" in words


@pytest.mark.slow
def test_the_distributed_model_calibrates_on_data_with_curved_torsion(webster_design, tmp_path):
    """The basin of the truth is a window of about 5 % of beta between two snap cliffs (the start grid's steps
    are 19 %): the fine scan of beta finds it (before it, the fit stopped at b1 5.23, b2 5.37, 2.3 mm)."""
    rows = simulate(hidden_prototype(), paper_protocol(), noise_mm=SIMULATED_NOISE_MM, seed=4, mechanics="distributed")
    data = read_measurements(webster_design, write_measurements(tmp_path / "distributed.csv", rows))
    fit = calibrate(webster_design, data, CalibrationOptions("distributed", loss="least_squares"))
    for p in fit.parameters:
        assert p.ci95_low <= TRUTH[p.name] <= p.ci95_high, p
    assert fit.after.mean_mm <= 1.3 * NOISE_MEAN_DISTANCE_MM



def test_a_loose_combination_of_parameters_is_named():
    """Two parameters that move the points almost the same way: only their difference is loose."""
    from types import SimpleNamespace

    from cannula_cli.analysis.calibration import FittedParameter, identifiability

    rng = np.random.default_rng(0)
    column = rng.normal(size=(20, 3))
    J = np.stack([column, column * 1.001 + 1e-4 * rng.normal(size=(20, 3))], axis=-1)
    fit = SimpleNamespace(
        parameters=[FittedParameter("torsion1_scale", 1, 1, 0.01, 0.98, 1.02), FittedParameter("torsion2_scale", 1, 1, 0.01, 0.98, 1.02)],
        correlations=np.array([[1.0, 0.5], [0.5, 1.0]]), block_jacobian=J, block_fit_mask=np.ones(20, dtype=bool))
    words = " ".join(identifiability(fit))
    assert "barely constrain the combination" in words and "torsion1_scale" in words and "torsion2_scale" in words


@pytest.mark.parametrize("names, mechanics", [(["torsion1_scale", "torsion2_scale", "curved_torsion_scale"], "distributed"),
                                              (["torsion1_scale", "gravity_x_m_per_s2", "gravity_y_m_per_s2"], "transmission")],
                         ids=["curved torsion", "gravity"])
def test_the_rod_models_chord_jacobian_is_newtons(monkeypatch, tmp_path, webster_design, names, mechanics):
    """The rod-model fit's Jacobian columns by one chord step per waypoint from the solution (its shooting
    Jacobian built once) agree with Newton solves at each waypoint to finite-difference accuracy."""
    import cannula_cli.analysis.calibration as calibration

    rows = simulate(webster_design.robot.tubes, paper_protocol()[:12], markers=("tip", "end1"), noise_mm=0.0)
    data = read_measurements(webster_design, write_measurements(tmp_path / "m.csv", rows))
    start = {"curved_torsion_scale": 2.0} if "curved_torsion_scale" in names else None
    problem = calibration.calibration_problem(webster_design, data, CalibrationOptions(mechanics, parameter_names=names, noise_mm=0.1, start_values=start))
    _, start_nuisance = problem.registered_start("fit")
    x = problem.x_from(np.full(problem.P, 1.01), start_nuisance)
    used = []
    chord_columns = calibration.problem.predict_rod_columns
    monkeypatch.setattr(calibration.problem, "predict_rod_columns", lambda *args: used.append(chord_columns(*args)) or used[-1])
    _, chord = problem.blocks_and_jacobian(x)
    assert used and used[0] is not None  # the chord steps were taken, not the Newton fallback
    monkeypatch.setattr(calibration.problem, "predict_rod_columns", lambda *args: None)
    _, newton = problem.blocks_and_jacobian(x)
    P = problem.P
    assert np.abs(chord[..., :P] - newton[..., :P]).max() <= 1e-5 * np.abs(newton[..., :P]).max()


def _random_tip_visits(W: int):
    """W configurations of the prototype at random joint values (seed 2), visited in order, the tip tracked
    (positions zero: the tests use the joints)."""
    from cannula_cli.specs.measurements import MeasurementSet, parse_marker

    rng = np.random.default_rng(2)
    rho = np.column_stack([np.full(W, 30.0), rng.uniform(40.0, 100.0, W)])
    alpha = np.column_stack([rng.uniform(-90, 90, W), rng.uniform(-180, 180, W)])
    return MeasurementSet("random", [f"c{k}" for k in range(W)], rho, alpha, np.ones(W, bool), np.arange(W),
                          [parse_marker("tip", 2)] * W, np.zeros((W, 3)), np.zeros(W, int))


def test_a_rod_model_fit_predicts_the_branch_fk_follows(webster_design):
    """The calibration's rod-model continuation (coarser steps, for speed) lands on the branch the forward
    kinematics follows on a random path through snaps; with 15 deg steps it does not (12 snaps against 10 on
    100 random configurations), and a fit from the truth then stops at 0.59 mm with 0.1 mm noise."""
    from cannula_cli.analysis.calibration import predict_many
    from cannula_cli.core.forward import forward_kinematics
    from cannula_cli.core.model import Cannula

    data = _random_tip_visits(40)
    rho, alpha = data.rho_mm, data.alpha_deg
    prediction = predict_many([Cannula(webster_design.robot.nominal, "distributed", {"curved_torsion_scale": 1.0})],
                              "distributed", data)[0]
    fk = forward_kinematics(webster_design.robot.tubes, rho, np.radians(alpha), "distributed")
    assert len(fk.snaps) >= 3  # the path does snap
    assert np.allclose(prediction.theta, [c.theta for c in fk.configurations], atol=1e-6)
    assert len(prediction.snaps) == len(fk.snaps)


def test_a_rod_model_trial_reaches_its_fragile_waypoints_along_the_path(webster_design):
    """A fit's trial solves at the measured waypoints by Newton from a nearby solution, except where such a
    solve was seen to leave the path's branch (``fragile``): those are followed along the path from the
    waypoint before (the first from the aligned start). With soft curved sections on a random path the robot
    snaps often, and Newton from the solution 0.05 decades away leaves the path's branch at many waypoints
    (20 of 30); with those fragile the trial is the whole path's prediction at every waypoint. The state
    continued from the waypoint before and the whole path's agree to 1e-14, and a fall lands alike from
    both (``RodBranches.fall`` leaves the fold along the direction the tube angles were moving; a fall
    from eq. (3)'s minimum at the fold's tube angles lands elsewhere in one or two of 30, by rounding)."""
    from cannula_cli.analysis import calibration

    W = 30
    data = _random_tip_visits(W)
    problem = calibration.calibration_problem(webster_design, data, CalibrationOptions("distributed", parameter_names=["curved_torsion_scale"], noise_mm=0.1, frame_mode="as-measured", start_values={"curved_torsion_scale": 1.0}))
    near = problem.predictions([np.array([-1.0])])[0]  # a scale of 0.01
    assert len(near.snaps) >= 5
    step = np.array([-0.95])
    path = problem.predictions([step])[0]
    newton = problem.near_prediction(near, step)
    missed = np.flatnonzero(np.linalg.norm(newton.p_base - path.p_base, axis=1) > 1e-6)
    assert missed.size >= 5
    problem.trials.fragile = missed
    trial = problem.near_prediction(near, step)
    assert trial is not path  # not the path's own prediction (the fallback)
    still = np.flatnonzero(np.linalg.norm(trial.p_base - path.p_base, axis=1) > 1e-6)
    assert still.size == 0, still


@pytest.mark.parametrize("mechanics", ["transmission", "rigid"])
def test_a_path_prefix_predicts_what_the_whole_path_does(webster_design, mechanics):
    """What the robot does at a waypoint depends on the path up to it, not after it: on a random path through
    snaps, the prediction on the path's first 25 waypoints is the whole path's there, bit for bit."""
    from cannula_cli.analysis import calibration

    data = _random_tip_visits(60)
    data = dataclasses.replace(data, alpha_deg=data.alpha_deg * [1.0, 2.0])  # tube 2 over +-360 deg
    snapping = {"b1_per_m": 7.0} if mechanics == "transmission" else None  # beta past 1: it snaps
    problem, prefix = (calibration.calibration_problem(webster_design, d, CalibrationOptions(mechanics, frame_mode="as-measured", start_values=snapping)) for d in (data, data.path_prefix(25)))
    assert prefix.data.configuration_count == 25
    whole, part = problem.predictions([np.ones(problem.P)])[0], prefix.predictions([np.ones(problem.P)])[0]
    assert mechanics == "rigid" or len(whole.snaps) > len(part.snaps) > 0  # snaps before and after the cut
    assert np.array_equal(part.p_base, whole.p_base[:25]) and np.array_equal(part.R_base, whole.R_base[:25])


def test_a_long_path_is_fitted_first_on_its_prefix_then_on_every_point(monkeypatch, fits):
    """Above ``PREFIX_CONFIGURATIONS`` a path is first fitted on its prefix, starts and all, then on every
    point from there: on the paper's protocol fitted first on its first 13 of 26 configurations, the fit of all
    26 is the one started from the grid on all of them (within a twentieth of its standard deviations), and
    it says so."""
    from cannula_cli.analysis import calibration
    from cannula_cli.reports.calibration import model_payload

    everything = fits["transmission"]
    monkeypatch.setattr(calibration.strategy, "PREFIX_CONFIGURATIONS", 13)
    seen = []
    ranked = calibrate(everything_design(), everything.data, CalibrationOptions("transmission"), progress=seen.append)
    assert everything.prefix_stages == () and ranked.prefix_stages == (13,)
    assert "on the path's prefix: judging 81 starts on 13 configurations" in seen
    for p, q in zip(ranked.parameters, everything.parameters):
        assert abs(p.value - q.value) < 0.05 * q.std and np.isclose(p.std, q.std, rtol=1e-3)
    words = model_payload(ranked, None)["starts_words"]
    assert len(words) == 1 and "first 13 of 26 configurations" in words[0]
    assert any(text.startswith("on the path's prefix: iteration") for text in seen)


def test_a_long_path_is_fitted_in_stages_of_at_most_tenfold_the_data(monkeypatch, fits):
    """Each stage's prefix is at least ``PREFIX_CONFIGURATIONS`` and at least 1 / ``PREFIX_SHARE`` of the
    path: with 6 and 2 on the paper's protocol, 6 then 13 configurations, then all 26, ending at the fit of all
    26 from the grid (within a twentieth of its standard deviations); the words name the stages."""
    from cannula_cli.analysis import calibration
    from cannula_cli.reports.calibration import model_payload

    everything = fits["transmission"]
    monkeypatch.setattr(calibration.strategy, "PREFIX_CONFIGURATIONS", 6)
    monkeypatch.setattr(calibration.strategy, "PREFIX_SHARE", 2)
    staged = calibrate(everything_design(), everything.data, CalibrationOptions("transmission"))
    assert staged.prefix_stages == (6, 13)
    for p, q in zip(staged.parameters, everything.parameters):
        assert abs(p.value - q.value) < 0.05 * q.std
    assert "first 6 and 13 of 26 configurations" in model_payload(staged, None)["starts_words"][0]


def everything_design():
    from cannula_cli.specs.loading import load_design
    from tests.conftest import DESIGNS

    return load_design(DESIGNS / "webster2008.toml")


def test_a_fit_of_the_torsion_scales_says_the_b1_b2_the_fit_of_b1_b2_finds(fits):
    """diagnose fits the transmission stiffnesses as torsion scales, calibrate as b1 and b2 (eq. 7): the same
    model in two coordinates. The scales' fit, put in b terms (first-order intervals), is the b1, b2 fit: values
    to a thousandth of their standard deviation, interval ends to a hundredth of the interval."""
    from cannula_cli.analysis.calibration import b_values_of_torsion_scales

    data = fits["transmission"].data
    as_b = calibrate(everything_design(), data, CalibrationOptions("transmission", parameter_names=["b1_per_m", "b2"], loss="least_squares"))
    as_scales = calibrate(everything_design(), data, CalibrationOptions("transmission", parameter_names=["torsion1_scale", "torsion2_scale"], loss="least_squares"))
    assert b_values_of_torsion_scales(as_b) == []
    for p, q in zip(b_values_of_torsion_scales(as_scales), as_b.parameters):
        assert p.name == q.name and abs(p.value - q.value) < 1e-3 * q.std
        width = q.ci95_high - q.ci95_low
        assert abs(p.ci95_low - q.ci95_low) < 1e-2 * width and abs(p.ci95_high - q.ci95_high) < 1e-2 * width


@pytest.mark.slow
@pytest.mark.parametrize("scale", [1.0, 0.3])
def test_rod_model_landings_do_not_hang_on_the_last_bits_of_the_path(webster_design, scale):
    """Where the robot lands after each snap is physics, not rounding: the path's joint values perturbed by a
    relative 1e-9 (more than any CPU's rounding moves them) give the same branch at every waypoint, through the
    snaps of 60 random configurations, for nominal and soft (0.3) torsion in the curved sections."""
    from cannula_cli.analysis.calibration.prediction import (CONTINUATION_STEP_MM, ROD_CONTINUATION_STEP_RAD,
                                                             SNAP_RESOLUTION_RAD, path_joints)
    from cannula_cli.core.cosserat import follow_rod_path
    from cannula_cli.core.model import Cannula

    data = _random_tip_visits(60)
    robot = Cannula(webster_design.robot.nominal, "distributed", {"curved_torsion_scale": scale})
    rho, alpha = path_joints(robot, data)
    options = dict(max_step_rad=ROD_CONTINUATION_STEP_RAD, max_step_mm=CONTINUATION_STEP_MM,
                   snap_resolution_rad=SNAP_RESOLUTION_RAD, snap_energies=False)
    path = follow_rod_path(robot.tubes, rho, alpha, "distributed", robot.loads, **options)
    assert path.snaps  # the path does snap
    rng = np.random.default_rng(0)
    nudged = follow_rod_path(robot.tubes, rho * (1 + 1e-9 * rng.standard_normal(rho.shape)),
                             alpha * (1 + 1e-9 * rng.standard_normal(alpha.shape)), "distributed", robot.loads, **options)
    assert len(nudged.snaps) == len(path.snaps)
    assert np.max(np.abs(nudged.psi - path.psi)) < 1e-4  # rad: the same branch everywhere
