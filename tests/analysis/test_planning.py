"""Identifiability and measurement plans (issue: identifiability)."""

import dataclasses

import pytest

import numpy as np

from cannula_cli.analysis.diagnosis import diagnose, indistinguishable
from cannula_cli.analysis.planning import plan_for_effects, separating_configurations
from cannula_cli.specs.measurements import read_measurements
from tests.simulated import paper_protocol, simulate, write_measurements

PAPER_NOISE_MM = 0.5


def test_a_d_optimal_plan_beats_random_configurations(webster_design):
    plan = plan_for_effects(webster_design, ["transmission_torsion", "precurvature"], budget=6, candidates=60)
    assert plan.criterion > plan.random_criterion + 1.0  # e^1: the plan's confidence region is under 40 % of random's volume
    assert np.all(np.diff(plan.gains) > 0)
    assert set(plan.expected_std) == {"torsion1_scale", "torsion2_scale", "curvature1_scale", "curvature2_scale"}


@pytest.mark.slow  # five minutes: two full diagnoses with every candidate, rod-model ones included
def test_suggested_configurations_separate_what_the_paper_protocol_cannot(webster_design, tmp_path):
    """Hidden curved torsion, the paper's protocol: it ranks first, its nearest rival close behind; six suggested
    configurations separate the two leaders better than random ones, and with them curved torsion is found alone."""
    tubes = webster_design.robot.tubes
    visits = paper_protocol()
    rows = simulate(tubes, visits, noise_mm=PAPER_NOISE_MM, seed=3, mechanics="distributed")
    first = diagnose(webster_design, read_measurements(webster_design, write_measurements(tmp_path / "a.csv", rows)),
                     noise_mm=PAPER_NOISE_MM)
    assert first.ranking[0].effects[-1] == "curved_torsion", [(s.effects[-1], s.heldout_error_mm) for s in first.ranking]
    margin_before = first.ranking[1].heldout_error_mm / first.ranking[0].heldout_error_mm

    found = separating_configurations(webster_design, first.ranking[0], first.ranking[1], 6, PAPER_NOISE_MM)
    assert found.separation.mean() > 2 * found.random_separation
    home = (tuple(webster_design.joints.home.rho_mm), tuple(webster_design.joints.home.alpha_deg))
    extra = [(None, *home)]
    for k in range(len(found.rho_mm)):
        extra += [(f"suggested_{k + 1}", tuple(found.rho_mm[k]), tuple(found.alpha_deg[k])), (None, *home)]
    rows = simulate(tubes, visits + extra, noise_mm=PAPER_NOISE_MM, seed=3, mechanics="distributed")
    second = diagnose(webster_design, read_measurements(webster_design, write_measurements(tmp_path / "b.csv", rows)),
                      noise_mm=PAPER_NOISE_MM)
    assert second.ranking[0].effects[-1] == "curved_torsion"
    assert second.final.heldout_error_mm <= 1.3 * np.sqrt(3) * PAPER_NOISE_MM
    assert not indistinguishable(second.ranking)
    # the suggested points widen the gap between the leader and its nearest rival
    assert second.ranking[1].heldout_error_mm / second.ranking[0].heldout_error_mm > margin_before
    print(f"rival/leader before {margin_before:.3f}, after {second.ranking[1].heldout_error_mm / second.ranking[0].heldout_error_mm:.3f}; "
          f"separation {found.separation.mean():.1f} vs random {found.random_separation:.1f}; "
          f"final held-out {second.final.heldout_error_mm / (np.sqrt(3) * PAPER_NOISE_MM):.2f} x noise; "
          f"rivals {[(s.effects[-1], round(s.heldout_error_mm, 3)) for s in first.ranking[:3]]}")


def test_a_candidate_a_model_cannot_solve_is_left_out_of_the_suggestion_and_its_baseline(webster_design, monkeypatch):
    """A failed solve (NaN) at one candidate must not make the random baseline NaN (a reviewed slow-suite failure)."""
    from types import SimpleNamespace

    from cannula_cli.analysis import planning

    real = planning.predict_many

    def failing_first_candidate(instances, mechanics, data, **options):
        out = real(instances, mechanics, data, **options)
        p = out[0].p_base.copy()
        p[data.point_waypoint == data.point_waypoint[0]] = np.nan
        return [dataclasses.replace(out[0], p_base=p)] + out[1:]

    monkeypatch.setattr(planning, "predict_many", failing_first_candidate)
    first = SimpleNamespace(values={"b1_per_m": 5.2, "b2": 5.8}, mechanics="transmission", effects=["transmission_torsion"])
    second = SimpleNamespace(values={"b1_per_m": 4.0, "b2": 5.0}, mechanics="transmission", effects=["precurvature"])
    found = separating_configurations(webster_design, first, second, 4, 0.5, candidates=20)
    assert found.unsolved == 1
    assert np.isfinite(found.random_separation) and np.all(np.isfinite(found.separation))


def test_every_planned_configuration_is_reached_and_left_without_a_snap_and_away_from_a_fold(webster_design):
    """On the prototype, whose random configurations often snap on the way from home: the plan reaches those by a
    safe route or leaves them out, and forward kinematics (its own continuation) confirms that the way from home to
    each planned configuration and back, as planned (straight, or through its route's waypoints), does not snap,
    that each sits at least the margin from a fold (its stability), and that a routed one's straight path snaps."""
    from cannula_cli.core.differential import configuration_stability
    from cannula_cli.core.forward import forward_kinematics

    plan = plan_for_effects(webster_design, ["angle_offset"], budget=6, candidates=80, margin_deg=10.0)
    assert plan.candidates.snapping > 5  # the filter had work to do
    assert np.all(plan.margin_deg >= 10.0)
    robot = webster_design.robot
    n = robot.n
    home_rho, home_alpha = np.array(webster_design.joints.home.rho_mm), np.array(webster_design.joints.home.alpha_deg)
    for rho, alpha, route in zip(plan.rho_mm, plan.alpha_deg, plan.routes):
        there, back = route if route is not None else (np.zeros((0, 2 * n)), np.zeros((0, 2 * n)))
        rows = np.concatenate([[np.concatenate([home_rho, home_alpha])], there, [np.concatenate([rho, alpha])], back,
                               [np.concatenate([home_rho, home_alpha])]])
        rho_path, alpha_path = robot.joints(rows[:, :n], np.radians(rows[:, n:]))
        fk = forward_kinematics(robot.tubes, rho_path, alpha_path)
        assert not fk.snaps, (rho, alpha)
        at = 1 + len(there)
        assert np.degrees(configuration_stability(fk, at).margin_rad) >= 10.0 - 1e-3  # from fk's own equilibrium
        if route is not None:
            rho_path, alpha_path = robot.joints(np.stack([home_rho, rho, home_rho]), np.radians(np.stack([home_alpha, alpha, home_alpha])))
            assert forward_kinematics(robot.tubes, rho_path, alpha_path).snaps, "a route only where the straight way snaps"
    without = plan_for_effects(webster_design, ["angle_offset"], budget=6, candidates=80, margin_deg=10.0, routes=False)
    assert without.routed == [] and without.candidates.routed == 0


def test_revisits_from_both_sides_measure_the_rig_s_floor_and_its_hysteresis(tmp_path):
    """A plan with revisits, measured on a rig whose wire stage has 4 deg of backlash: the visits from one side
    agree to the tracker's jitter (the rig repeats itself), those from beyond differ by what the backlash moves,
    recomputed here from a noise-free simulation of the same file."""
    from typer.testing import CliRunner

    from cannula_cli import api
    from cannula_cli.analysis.observation import rig_repeatability
    from cannula_cli.analysis.planning import write_plan_csv
    from cannula_cli.cli.app import app
    from tests.conftest import DESIGNS

    design = api.load(DESIGNS / "webster2008.toml")
    plan = api.plan(design, ["backlash"], budget=6, candidates=60, revisits=3)
    # three revisited; the planned configurations passed over before the last of them counted
    assert len(plan.revisits.index) == 3 and plan.revisits.passed_over == plan.revisits.index[-1] + 1 - 3
    plan_file = tmp_path / "plan.csv"
    write_plan_csv(plan_file, design, plan.rho_mm, plan.alpha_deg, plan.markers, revisits=plan.revisits, routes=plan.routes)
    jitter_mm, out = 0.02, tmp_path / "measured.csv"
    result = CliRunner().invoke(app, ["simulate", str(DESIGNS / "webster2008.toml"), str(plan_file), "-o", str(out),
                                      "--effects", "backlash", "--set", "alpha2_backlash_deg=4", "--noise-mm",
                                      str(jitter_mm), "--repeats", "3", "--frame", "identity", "--seed", "2"])
    assert result.exit_code == 0, result.output
    rig = rig_repeatability(api.measurements(design, out))
    assert rig.groups == 3 and rig.visits == 9  # three configurations, each visited three times
    assert rig.floor_mm is not None and rig.floor_mm < 1.5 * jitter_mm
    # by hand: each revisited configuration's point from beyond against its first visit's, noise free
    exact = {(r.config, r.marker): r.position_mm for r in api.simulate(
        design, plan_file, ["backlash"], {"alpha2_backlash_deg": 4.0}, frame="identity").rows if r.marker}
    gaps = [np.linalg.norm(exact[(f"plan_{k + 1}_from_beyond", m.name)] - exact[(f"plan_{k + 1}", m.name)])
            for k in plan.revisits.index for m in plan.markers]
    assert min(gaps[::len(plan.markers)]) > 10 * jitter_mm  # at the tip; the outer tube's end hardly feels the wire
    assert rig.approach_gap_mm == pytest.approx(np.mean(gaps), rel=0.05)


def test_a_parameter_the_plan_cannot_fix_is_called_so_with_why_not_a_standard_error_of_zero(webster_design):
    """The prototype's tube 1 is held at rho1 = 30 mm (limits [30, 30]): its backlash moves nothing, its column of
    the plan's Jacobian is zero, and its "expected standard error" was printed as 0."""
    from cannula_cli.analysis.planning import plan_data, point_jacobian
    from cannula_cli.core.parameters import nominal_values

    plan = plan_for_effects(webster_design, ["backlash"], budget=6, candidates=60)
    assert plan.expected_std["rho1_backlash_mm"] is None
    assert "rho1 never moves" in plan.not_identifiable["rho1_backlash_mm"]
    assert all(plan.expected_std[k] > 0 for k in plan.names if k != "rho1_backlash_mm")
    # a second route: the Jacobian of the planned points has no column for it
    J = point_jacobian(webster_design, plan_data(webster_design, plan.rho_mm, plan.alpha_deg, plan.markers), "transmission",
                       plan.names, nominal_values(webster_design.robot.nominal, plan.names))
    assert np.allclose(J[..., plan.names.index("rho1_backlash_mm")], 0.0)
