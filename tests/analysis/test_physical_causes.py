"""From "unexplained" to a physical cause (issue 43): the effects real rigs have, the rig's own floor, and the
signature of what is left.

The data are made by physics written here, independently of cannula's effects (scipy's rotations for a
stage's wobble, a play operator for friction, a tube of twenty arcs for a graded precurvature, a camera that
reads long), and diagnose is not told what made them.
"""

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cannula_cli.analysis.diagnosis import diagnose
from cannula_cli.analysis.observation import rig_repeatability
from cannula_cli.analysis.rest_signature import rest_signatures, score_test
from cannula_cli.core.effects import EFFECTS
from cannula_cli.core.kinematics import arc_parameters, frames_at_arc_length, tube_end_arc_lengths
from cannula_cli.core.forward import forward_kinematics
from cannula_cli.core.model import Cannula
from cannula_cli.core.parameters import data_can_tell, tubes_with_parameters
from cannula_cli.core.tubes import TubeSet
from cannula_cli.specs.loading import load_design
from cannula_cli.specs.measurements import read_measurements
from tests.conftest import DESIGNS
from tests.simulated import simulate, write_measurements

NOISE_MM = 0.1
# the fast candidates of tests/analysis/test_diagnosis.py and the effects of this issue
CANDIDATES = ["precurvature", "lengths", "angle_offset", "stiffness", "backlash", "tool_offset", "friction",
              "precurvature_grade", "stage_wobble", "tracker_scale", "clearance"]
PLAY_MM = (2.01 - 1.60) / 2  # the wire's radial play in the prototype's tube
FINE_NOISE_MM = 0.02


def turning_protocol(configurations=60, seed=3):
    """Random configurations of the prototype in visiting order: both tubes turned all round, the wire at three
    translations, the relative rotation within +-150 deg."""
    rng = np.random.default_rng(seed)
    visits = []
    for k in range(configurations):
        rho = (30.0, (40.0, 60.0, 78.0)[k % 3])
        a1 = rng.uniform(-180.0, 180.0)
        visits.append((f"c{k}", rho, (round(a1, 1), round(a1 + rng.uniform(-150.0, 150.0), 1))))
    return visits


def play(x, band):
    """A play operator (Coulomb friction of a stiff contact): the output stays until the input is half the band
    away, then follows it at that distance."""
    y = np.empty_like(x)
    y[0] = x[0]
    for k in range(1, len(x)):
        y[k] = np.clip(y[k - 1], x[k] - band / 2.0, x[k] + band / 2.0)
    return y


def wobbling_stage(tilt_deg=0.5):
    def placement(p, rho, alpha_deg):
        turn = Rotation.from_euler("z", alpha_deg[0], degrees=True)
        return (turn * Rotation.from_euler("x", tilt_deg, degrees=True) * turn.inv()).apply(p)

    return {"placement": placement}


def rubbing_tubes(band_deg=6.0):
    def true_joints(rho, alpha_deg):
        alpha_deg = alpha_deg.copy()
        alpha_deg[:, 1] = alpha_deg[:, 0] + play(alpha_deg[:, 1] - alpha_deg[:, 0], band_deg)
        return rho, alpha_deg

    return {"true_joints": true_joints}


def graded_tubes(tubes: TubeSet, tube: int, grade: float, arcs: int = 20) -> TubeSet:
    out = list(tubes.tubes)
    t = out[tube]
    lengths, curvatures = [], []
    for length, k in zip(t.section_lengths, t.section_curvatures):
        if k == 0:
            lengths.append(length)
            curvatures.append(k)
            continue
        s = (np.arange(arcs) + 0.5) / arcs
        lengths += [length / arcs] * arcs
        curvatures += list(k * (1.0 + grade * (s - 0.5)))
    out[tube] = dataclasses.replace(t, section_lengths=tuple(lengths), section_curvatures=tuple(curvatures))
    return TubeSet(tuple(out))


def made_with(tmp_path, physics: dict, tubes: TubeSet | None = None, visits=None, name="measured.csv",
              noise_mm=NOISE_MM):
    design = load_design(DESIGNS / "webster2008.toml")
    rows = simulate(tubes or design.robot.tubes, visits or turning_protocol(), markers=("tip", "end1"), noise_mm=noise_mm,
                    seed=5, **physics)
    return design, read_measurements(design, write_measurements(tmp_path / name, rows, n=2))


# --- the effects, against their physics written independently ----------------------------------------------------

def test_a_stage_wobble_turns_every_point_as_a_tilted_stage_does():
    rng = np.random.default_rng(0)
    p, R = rng.normal(size=(20, 3)) * 50, Rotation.random(20, random_state=1).as_matrix()
    alpha = rng.uniform(-np.pi, np.pi, size=(20, 2))
    values = {"stage_tilt_x_deg": 0.7, "stage_tilt_y_deg": -0.3, "stage_eccentricity_x_mm": 0.2,
              "stage_eccentricity_y_mm": 0.1}
    robot = Cannula(load_design(DESIGNS / "webster2008.toml").robot.nominal, parameters=values)
    moved, turned = robot.observe(p, R, ["tip"] * 20, np.zeros((20, 2)), alpha)
    for k in range(20):
        turn = Rotation.from_euler("z", alpha[k, 0])
        tilt = Rotation.from_rotvec(np.radians([0.7, -0.3, 0.0]))
        wobble = turn * tilt * turn.inv()
        np.testing.assert_allclose(moved[k], wobble.apply(p[k]) + turn.apply([0.2, 0.1, 0.0]), atol=1e-12)
        np.testing.assert_allclose(turned[k], wobble.as_matrix() @ R[k], atol=1e-12)


def test_a_placement_effect_without_the_joints_is_refused():
    robot = Cannula(load_design(DESIGNS / "webster2008.toml").robot.nominal, parameters={"stage_tilt_x_deg": 0.5})
    with pytest.raises(ValueError, match="joint values"):
        robot.observe(np.zeros((1, 3)), np.eye(3)[None], ["tip"])


def test_friction_lags_the_relative_rotation_as_a_play_operator_does_once_the_moves_exceed_the_band():
    alpha_deg = np.array([[0, 0], [0, 40], [0, 80], [10, 60], [30, 20], [30, 90], [-40, 90]], dtype=float)
    rho = np.tile([30.0, 60.0], (len(alpha_deg), 1))
    values = {"alpha2_friction_deg": 6.0}
    _, alpha = EFFECTS.applied("joints", (rho, np.radians(alpha_deg)), values, 2)
    relative = alpha_deg[:, 1] - alpha_deg[:, 0]
    expected = alpha_deg[:, 0] + play(relative, 6.0)
    np.testing.assert_allclose(np.degrees(alpha[1:, 1]), expected[1:], atol=1e-12)
    np.testing.assert_allclose(alpha[:, 0], np.radians(alpha_deg[:, 0]))


def test_friction_and_a_wobble_are_left_out_where_the_path_cannot_tell_them():
    rho = np.tile([30.0, 60.0], (4, 1))
    one_way = np.array([[0, 0], [0, 30], [0, 60], [0, 90]], dtype=float)
    assert not data_can_tell("alpha2_friction_deg", rho, one_way)
    assert data_can_tell("alpha2_backlash_deg", rho, one_way) is False
    assert not data_can_tell("stage_tilt_x_deg", rho, one_way)
    turning = np.array([[0, 0], [90, 30], [180, 60], [90, 90]], dtype=float)
    assert data_can_tell("stage_tilt_x_deg", rho, turning)
    assert data_can_tell("alpha2_friction_deg", rho, turning)  # relative: 0, -60, -120, 0


def test_a_graded_precurvature_keeps_the_mean_curvature_and_its_arcs_reach_the_smooth_tubes_tip():
    design = load_design(DESIGNS / "webster2008.toml")
    nominal = design.robot.nominal
    graded = tubes_with_parameters(nominal, {"curvature2_grade": 0.5})
    wire, graded_wire = nominal.tubes[1], graded.tubes[1]
    assert sum(graded_wire.section_lengths) == pytest.approx(sum(wire.section_lengths))
    curved = [(l, k) for l, k in zip(graded_wire.section_lengths, graded_wire.section_curvatures) if k]
    mean = sum(l * k for l, k in curved) / sum(l for l, _ in curved)
    assert mean == pytest.approx(wire.section_curvatures[-1], rel=1e-12)
    smooth = graded_tubes(nominal, 1, 0.5, arcs=200)
    rho, alpha = np.array([[30.0, 78.0]]), np.radians([[0.0, 60.0]])

    def tip(tubes):
        c = forward_kinematics(tubes, rho, alpha, "transmission").configurations[0]
        chi, gamma, _, _ = arc_parameters(tubes, c.links, c.theta)
        return frames_at_arc_length(c.links, chi, gamma, np.array([tube_end_arc_lengths(tubes, rho[0])[1]]))[0, :3, 3]

    moved = np.linalg.norm(tip(smooth) - tip(nominal))
    assert moved > 0.5  # the grade matters: 0.79 mm here
    assert np.linalg.norm(tip(graded) - tip(smooth)) < 0.01 * moved
    np.testing.assert_allclose(tip(tubes_with_parameters(nominal, {"curvature2_grade": 0.0})), tip(nominal), atol=1e-9)


def test_the_tracker_scale_stretches_every_distance():
    robot = Cannula(load_design(DESIGNS / "webster2008.toml").robot.nominal, parameters={"tracker_scale_percent": 1.2})
    p = np.array([[10.0, -20.0, 100.0], [0.0, 0.0, 0.0]])
    seen, _ = robot.observe(p, np.broadcast_to(np.eye(3), (2, 3, 3)), ["tip", "end1"], np.zeros((2, 2)), np.zeros((2, 2)))
    np.testing.assert_allclose(seen, 1.012 * p, atol=1e-12)


# --- diagnose finds each, and adds none where it is absent -----------------------------------------------------

@pytest.mark.parametrize("mechanics", ["rigid", "transmission", "distributed"])
def test_clearance_moves_what_lies_beyond_the_bore_by_its_share_of_the_play_along_the_wire_s_bend(mechanics):
    """The wire leaves the tube's bore 0.6 of the play off its axis: the tip moves by that much, perpendicular to
    the tube's end tangent, at the angle theta2 - theta1 in the tube's end frame (rigid model: alpha2 - alpha1;
    eq. (3): the tube angles its solver gives; the rod model twists along the tubes, so only the size and the
    perpendicular are checked there); the tube's own end stays."""
    from cannula_cli.analysis.calibration.prediction import predict_many
    from cannula_cli.specs.measurements import MeasurementSet, Marker

    design = load_design(DESIGNS / "webster2008.toml")
    rho, alpha_deg = np.array([[30.0, 70.0], [30.0, 78.0]]), np.array([[20.0, 130.0], [-60.0, -10.0]])
    markers = [Marker("tip", tube=1), Marker("end1", tube=0)]
    data = MeasurementSet("made here", ["a", "b"], rho, alpha_deg, np.array([True, True]), np.repeat([0, 1], 2),
                          markers * 2, np.zeros((4, 3)), np.zeros(4, dtype=int))
    robot = Cannula(design.robot.nominal, mechanics)
    plain, moved = predict_many([robot, robot.with_parameters({"clearance2_fraction": 0.6})], mechanics, data)
    shift = moved.p_base - plain.p_base
    assert np.allclose(shift[1::2], 0.0, atol=1e-12)  # end1: the tube's own end
    tip_shift, end_frames = shift[0::2], plain.R_base[1::2]
    assert np.allclose(np.linalg.norm(tip_shift, axis=1), 0.6 * PLAY_MM, rtol=1e-9)
    assert np.allclose(np.einsum("mi,mi->m", tip_shift, end_frames[:, :, 2]), 0.0, atol=1e-9)
    in_end_frame = np.einsum("mji,mj->mi", end_frames, tip_shift)
    angle = np.degrees(np.arctan2(in_end_frame[:, 1], in_end_frame[:, 0]))
    if mechanics != "distributed":
        relative = np.degrees(plain.theta[:, 1] - plain.theta[:, 0])
        if mechanics == "rigid":
            assert np.allclose(relative, alpha_deg[:, 1] - alpha_deg[:, 0])
        assert np.allclose((angle - relative + 180) % 360 - 180, 0.0, atol=1e-6)


@pytest.mark.parametrize("effect, physics", [
    ("stage_wobble", wobbling_stage()),
    pytest.param("friction", rubbing_tubes(), marks=pytest.mark.slow),
    pytest.param("tracker_scale", {"tracker_scale": 1.012}, marks=pytest.mark.slow),
    # 0.16 mm: seen by a tracker of 0.02 mm (below); the bore's own test finds it in the default suite
    pytest.param("clearance", {"bore_offset_mm": 0.8 * PLAY_MM}, marks=pytest.mark.slow),
    ("precurvature_grade", "graded"),
])
def test_each_rig_effect_is_found_as_itself_and_the_error_falls_to_the_noise(tmp_path, effect, physics):
    tubes = None
    if physics == "graded":
        tubes, physics = graded_tubes(load_design(DESIGNS / "webster2008.toml").robot.tubes, 1, 0.5), {}
    noise_mm = FINE_NOISE_MM if effect == "clearance" else NOISE_MM  # the play is 0.2 mm: under 0.1 mm noise it hides
    design, data = made_with(tmp_path, physics, tubes, noise_mm=noise_mm)
    result = diagnose(design, data, noise_mm=noise_mm, candidates=CANDIDATES)
    assert result.recommended == [effect], [(s.effects[-1], s.heldout_error_mm) for s in result.ranking]
    assert result.unexplained is False
    assert result.final.heldout_error_mm <= 1.3 * np.sqrt(3) * noise_mm


def test_the_tilt_the_diagnosis_finds_is_the_stage_s(tmp_path):
    design, data = made_with(tmp_path, wobbling_stage(0.5))
    values = diagnose(design, data, noise_mm=NOISE_MM, candidates=CANDIDATES).final.values
    tilt = np.hypot(values["stage_tilt_x_deg"], values["stage_tilt_y_deg"])
    assert tilt == pytest.approx(0.5, abs=0.05)


def test_the_clearance_the_diagnosis_finds_is_the_bore_s(tmp_path):
    design, data = made_with(tmp_path, {"bore_offset_mm": 0.8 * PLAY_MM}, noise_mm=FINE_NOISE_MM)
    values = diagnose(design, data, noise_mm=FINE_NOISE_MM, candidates=CANDIDATES).final.values
    assert values["clearance2_fraction"] == pytest.approx(0.8, abs=0.05)


def test_data_without_a_rig_effect_get_none_of_them(tmp_path):
    design, data = made_with(tmp_path, {})
    result = diagnose(design, data, noise_mm=NOISE_MM, candidates=CANDIDATES)
    assert result.recommended == []
    assert result.unexplained is False


# --- the rig's floor -----------------------------------------------------------------------------------------

def revisited(tmp_path, stage_sigma_deg, jitter_mm=0.05, frames=3, seed=99):
    """Fourteen configurations visited three times from the same direction, three frames each; the wire's stage
    repeats to ``stage_sigma_deg`` (a new error at every visit)."""
    design = load_design(DESIGNS / "webster2008.toml")
    base = [(f"c{k}", (30.0, (40.0, 60.0, 78.0)[k % 3]), (0.0, float(a))) for k, a in enumerate(range(0, 280, 20))]
    visits = []
    for _ in range(3):
        visits += [(None, (30.0, 40.0), (0.0, -30.0))] + base
    stage = np.random.default_rng(seed)

    def true_joints(rho, alpha_deg):
        return rho, alpha_deg + np.column_stack([np.zeros(len(alpha_deg)), stage.normal(0.0, stage_sigma_deg, len(alpha_deg))])

    rows = simulate(design.robot.tubes, visits, markers=("tip", "end1"), noise_mm=0.0, seed=1, true_joints=true_joints)
    rng = np.random.default_rng(7)
    out = []
    for row in rows:
        if row[0] == "":
            out.append(row)
            continue
        out += [row[:-3] + list(np.array(row[-3:], dtype=float) + jitter_mm * rng.standard_normal(3)) for _ in range(frames)]
    return design, read_measurements(design, write_measurements(tmp_path / "revisited.csv", out, n=2))


def test_the_rig_s_repeatability_is_measured_from_revisits_beside_the_tracker_s_jitter(tmp_path):
    design, data = revisited(tmp_path, 3.0)
    rig = rig_repeatability(data)
    assert rig.groups == 14 and rig.visits == 14 * 3
    assert rig.jitter_mm == pytest.approx(0.05, rel=0.15)
    assert rig.floor_mm > 3 * rig.jitter_mm
    # a second estimate: the spread of the visits' means about their configuration's, by hand
    names = np.array([m.name for m in data.markers])
    squares, dof = 0.0, 0
    for label in {lab for lab in data.labels if lab}:
        for marker in ("tip", "end1"):
            visits = [np.flatnonzero((data.point_waypoint == w) & (names == marker))
                      for w in range(len(data.labels)) if data.labels[w] == label]
            means = np.array([data.position_mm[v].mean(axis=0) for v in visits if v.size])
            if len(means) > 1:
                squares += np.sum((means - means.mean(axis=0)) ** 2)
                dof += 3 * (len(means) - 1)
    by_hand = np.sqrt(squares / dof - rig.jitter_mm**2 / 3 + rig.jitter_mm**2)  # the means keep a third of the jitter
    assert rig.revisit_mm == pytest.approx(by_hand, rel=1e-9)
    # the floor takes the visits from one direction only; the stage's error does not depend on it
    assert rig.floor_mm == pytest.approx(rig.revisit_mm, rel=0.2)


def test_a_verdict_on_data_with_revisits_is_judged_against_the_rig_and_names_both_floors(tmp_path):
    design, data = revisited(tmp_path, 3.0)
    result = diagnose(design, data, candidates=["precurvature", "lengths", "angle_offset", "backlash", "friction"])
    rig = result.repeatability
    assert result.noise_rms_mm == pytest.approx(np.sqrt(3) * rig.floor_mm)
    assert "the rig's repeatability" in result.noise_source and f"{rig.jitter_mm:.3g} mm" in result.noise_source
    assert result.unexplained is False and result.recommended == []
    # against the tracker's jitter alone the same fit would be many times the noise
    assert result.final.heldout_error_mm > 3 * np.sqrt(3) * rig.jitter_mm


# --- the signature of the rest ------------------------------------------------------------------------------------

def test_a_once_per_turn_rest_is_found_with_its_size_and_noise_alone_shows_no_shape(tmp_path):
    design, data = made_with(tmp_path, {})
    rng = np.random.default_rng(2)
    alpha1 = np.radians(data.alpha_deg[data.point_waypoint, 0])
    wobble = 0.3 * np.column_stack([np.cos(alpha1), np.sin(alpha1), np.zeros_like(alpha1)])
    noise = 0.1 * rng.standard_normal(wobble.shape)
    points = np.tile([30.0, 0.0, 120.0], (len(wobble), 1))
    found = rest_signatures(data, wobble + noise, points)
    best = found[0]
    assert best.significant and best.kind == "harmonic" and best.order == 1 and best.variable == "alpha1"
    assert best.rms_mm == pytest.approx(0.3, rel=0.1)
    assert not [s for s in rest_signatures(data, noise, points) if s.significant]


def test_the_score_test_sees_a_rest_in_the_span_and_not_one_outside():
    rng = np.random.default_rng(0)
    J = rng.normal(size=(300, 5))
    inside = J[:, 4] * 2.0 + 0.1 * rng.normal(size=300)
    share, p = score_test(J, inside, 4)
    assert share > 0.9 and p < 1e-6
    share, p = score_test(J, rng.normal(size=300), 4)
    assert share < 0.05 and p > 1e-3


def test_an_effect_cannula_cannot_model_is_named_by_its_signature_and_its_candidate_causes(tmp_path):
    """A tube that bends stiffer one way moves the tip twice per turn of the relative rotation: no candidate
    has that, and the verdict says so, with the shape, its size and the causes that leave it."""

    def oval(p, rho, alpha_deg):  # the tip bends 0.4 mm further out of the axis, or less, twice per relative turn
        radial = np.array([p[0], p[1], 0.0]) / max(np.hypot(p[0], p[1]), 1e-9)
        return p + 0.4 * np.cos(2 * np.radians(alpha_deg[1] - alpha_deg[0])) * radial

    design, data = made_with(tmp_path, {"placement": oval})
    result = diagnose(design, data, noise_mm=NOISE_MM, candidates=CANDIDATES)
    assert result.unexplained
    strong = result.strong_signatures
    assert strong and strong[0].kind == "harmonic" and strong[0].order == 2 and strong[0].variable == "alpha2 - alpha1"
    assert result.matching_causes and result.matching_causes[0][0].startswith("tube ovality")
    text = " ".join(result.explanations)
    assert "twice per turn of alpha2 - alpha1" in text and "tube ovality" in text
    assert "hysteresis of the superelastic material" not in text  # only what matches is named
