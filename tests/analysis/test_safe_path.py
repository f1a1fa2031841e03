"""Safe joint paths, checked by a second continuation: the numpy reference of eq. (3)'s continuation along the
written path at a finer step than the planner's, every fine sample's margin measured by a full fold search."""

import numpy as np
import pytest

from cannula_cli.analysis.bifurcation import closed_form_for
from cannula_cli.analysis.safe_path import plan_safe_path, two_tube_equilibria
from cannula_cli.core.differential import fold_distances
from cannula_cli.core.equilibrium import follow_paths
from cannula_cli.specs.loading import load_design
from tests.conftest import DESIGNS, ROOT

PROTOTYPE = ROOT / "examples" / "snapping_prototype.toml"
MARGIN_DEG = 5.0


def prototype_with(tmp_path, old: str, new: str, name: str = "variant.toml"):
    text = PROTOTYPE.read_text()
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new))
    return load_design(path)


def narrowed(tmp_path):
    """The prototype with the wire's travel cut to 40-70 mm: the curved overlap never falls below 52 mm."""
    text = PROTOTYPE.read_text().replace("[40.0, 100.0]]", "[40.0, 70.0]]").replace("rho_mm = [30.0, 78.0]", "rho_mm = [30.0, 68.0]")
    path = tmp_path / "narrowed.toml"
    path.write_text(text)
    return load_design(path)


def independently_followed(design, rho_mm, alpha_deg, step_deg=0.25, step_mm=0.1):
    """The path from home through the waypoints (W, n) [mm, deg], each segment cut into pieces no longer than
    ``step_deg`` / ``step_mm``, followed by the numpy continuation at 0.25 deg steps: snaps past the start and the
    smallest margin [deg] of any piece's end (a full fold search each)."""
    rows_rho, rows_alpha = [np.asarray(design.joints.home.rho_mm, float)], [np.asarray(design.joints.home.alpha_deg, float)]
    for k in range(len(rho_mm) - 1):
        pieces = int(np.ceil(max(np.max(np.abs(np.diff(alpha_deg[k:k + 2], axis=0))) / step_deg,
                                 np.max(np.abs(np.diff(rho_mm[k:k + 2], axis=0))) / step_mm, 1)))
        for t in np.linspace(0, 1, pieces + 1)[(0 if k == 0 else 1):]:
            rows_rho.append(rho_mm[k] + t * (rho_mm[k + 1] - rho_mm[k]))
            rows_alpha.append(alpha_deg[k] + t * (alpha_deg[k + 1] - alpha_deg[k]))
    rho, alpha = design.robot.joints(np.array(rows_rho), np.radians(rows_alpha))
    solution = follow_paths(design.robot.tubes, rho, alpha, max_step_rad=np.radians(0.25), compiled=False)
    snaps = [s for s in solution.snaps if s.segment >= 1]  # home -> start is where the robot comes from
    margin = np.degrees(np.min(fold_distances(design.robot.tubes, rho[1:], alpha[1:], solution.psi[1:]), axis=(1, 2)))
    return snaps, float(margin.min())


@pytest.mark.slow  # the CLI's path test follows the same path in the default suite
def test_a_safe_path_round_the_prototype_s_snap_never_snaps_and_keeps_its_margin():
    design = load_design(PROTOTYPE)
    answer = plan_safe_path(design, [30, 40], [0, 0], [30, 40], [0, 270], "transmission", MARGIN_DEG)
    assert answer.straight.snaps, "the straight path snaps (eq. 11: 267.6 deg at full overlap)"
    assert answer.status == "found"
    snaps, margin = independently_followed(design, answer.path.rho_mm, answer.path.alpha_deg)
    assert not snaps and margin >= MARGIN_DEG
    assert answer.path.least_margin[0] == pytest.approx(margin, abs=0.5)
    # where it goes, it must: the tubes turn past 180 deg of each other only where the curved overlap is below
    # the critical overlap of eq. (11) (the tube's curve ends at 122.3 mm, the wire's starts at rho2)
    critical = closed_form_for(design.robot.tubes).critical_overlap_mm
    relative = answer.path.sample_alpha_deg[:, 1] - answer.path.sample_alpha_deg[:, 0]
    crossing = np.flatnonzero((relative[:-1] - 180) * (relative[1:] - 180) <= 0)
    assert len(crossing)
    assert np.all(122.3 - answer.path.sample_rho_mm[crossing, 1] < critical)
    # every waypoint counts: without any one of the inner waypoints the independent check finds a snap or a fold near
    for k in range(1, len(answer.path.rho_mm) - 1):
        keep = np.arange(len(answer.path.rho_mm)) != k
        snaps, margin = independently_followed(design, answer.path.rho_mm[keep], answer.path.alpha_deg[keep])
        assert snaps or margin < MARGIN_DEG, k


def test_limits_that_keep_the_overlap_above_critical_prove_that_no_safe_path_exists(tmp_path):
    design = narrowed(tmp_path)
    answer = plan_safe_path(design, [30, 40], [0, 0], [30, 40], [0, 300], "transmission", MARGIN_DEG)
    assert answer.status == "impossible" and not answer.safe
    barrier = answer.barrier
    assert barrier.barrier_deg == 180.0 and barrier.least_ratio > 1
    # the proof's numbers by a second route: the least coupling is at the least overlap (rho2 = 70 mm), and the
    # opening it names is where the overlap reaches eq. (11)'s critical overlap (lambda = 1), to the grid
    assert barrier.least_ratio_rho_mm[1] == pytest.approx(70.0)
    critical = closed_form_for(design.robot.tubes).critical_overlap_mm
    opening = [o for o in barrier.openings if o["tube"] == 1 and o["limit"] == "upper"]
    assert opening and not opening[0]["fixed_by_the_design"]
    assert 122.3 - opening[0]["moved_to_mm"] == pytest.approx(critical, abs=barrier.grid_mm)
    # the end's only stable equilibrium is a turn away: found also by Newton from a dense set of starts
    assert barrier.start_turn == 0 and barrier.end_turns == [1]
    assert answer.searched["complete"], "the lattice search ran to its end without finding a path"
    assert answer.nearest is not None and answer.nearest["margin_deg"] >= MARGIN_DEG
    # refined toward the end beyond the lattice's nearest node (30 deg apart: 8.5 mm away in the metric)
    assert answer.nearest["distance"] < 7.0


def test_the_end_s_equilibria_are_every_stable_one_newton_finds(tmp_path):
    """``two_tube_equilibria`` (roots of the reduced gradient) against eq. (3)'s Newton from starts a degree apart."""
    from cannula_cli.core.equilibrium import solve_equilibrium

    design = load_design(PROTOTYPE)
    for alpha2 in (200.0, 250.0, 300.0):
        found = two_tube_equilibria(design.robot, np.array([30.0, 40.0]), np.array([0.0, alpha2]))
        rho, alpha = design.robot.joints(np.array([[30.0, 40.0]]), np.radians([[0.0, alpha2]]))
        starts = np.radians(np.arange(-180.0, 540.0, 1.0))
        eq = solve_equilibrium(design.robot.tubes, np.tile(rho[0], (len(starts), 1)), np.tile(alpha[0], (len(starts), 1)),
                               np.column_stack([np.zeros_like(starts), starts]))
        newton = []
        for psi in eq.psi[eq.stable]:
            if not any(np.allclose(psi, p, atol=1e-6) for p in newton):
                newton.append(psi)
        assert len(found) == len(newton), alpha2
        for p in found:
            assert any(np.allclose(p, q, atol=1e-7) for q in newton)


def test_the_rigid_model_takes_the_straight_path():
    design = load_design(PROTOTYPE)
    answer = plan_safe_path(design, [30, 40], [0, 0], [30, 40], [0, 300], "rigid", MARGIN_DEG)
    assert answer.status == "straight" and len(answer.path.rho_mm) == 2
    assert np.all(np.isinf(answer.path.margin_deg))


def test_a_straight_path_that_is_safe_is_kept():
    design = load_design(PROTOTYPE)
    answer = plan_safe_path(design, [30, 40], [0, 0], [30, 60], [0, 120], "transmission", MARGIN_DEG)
    assert answer.status == "straight"
    assert answer.length == pytest.approx(np.hypot(20.0, 0.2 * 120.0))


def test_three_tubes_a_path_round_a_snap():
    design = load_design(DESIGNS / "three_tube.toml")
    home = design.joints.home
    end_rho, end_alpha = [6.4, 70.7, 78.0], [157.0, -173.0, 132.0]
    answer = plan_safe_path(design, home.rho_mm, home.alpha_deg, end_rho, end_alpha, "transmission", MARGIN_DEG)
    assert answer.straight.snaps
    assert answer.status == "found"
    snaps, margin = independently_followed(design, answer.path.rho_mm, answer.path.alpha_deg, step_deg=0.5, step_mm=0.25)
    assert not snaps and margin >= MARGIN_DEG
    np.testing.assert_allclose(answer.path.rho_mm[-1], end_rho)
    np.testing.assert_allclose(answer.path.alpha_deg[-1], end_alpha)


@pytest.mark.slow
def test_a_wire_with_two_curved_sections(tmp_path):
    """Two curved sections of the wire: the planner and the proof see the coupling link by link."""
    design = prototype_with(tmp_path, """[[tubes.sections]]
length_mm = 85.0
curvature_per_mm = 0.0138
tolerance = { length_mm = 1.0, curvature_per_mm = "10%" }""", """[[tubes.sections]]
length_mm = 45.0
curvature_per_mm = 0.0138
[[tubes.sections]]
length_mm = 40.0
curvature_per_mm = 0.0100""")
    answer = plan_safe_path(design, [30, 40], [0, 0], [30, 40], [0, 250], "transmission", MARGIN_DEG)
    assert answer.straight.snaps and answer.status == "found"
    snaps, margin = independently_followed(design, answer.path.rho_mm, answer.path.alpha_deg)
    assert not snaps and margin >= MARGIN_DEG


@pytest.mark.slow
def test_turning_every_tube_alike_turns_the_path():
    """No loads: only relative rotations matter, so the same moves shifted by a common rotation are as safe."""
    design = load_design(PROTOTYPE)
    answer = plan_safe_path(design, [30, 40], [0, 0], [30, 40], [0, 270], "transmission", MARGIN_DEG)
    shifted = answer.path.alpha_deg + np.array([40.0, 40.0])
    # the start (40, 40) is reached from home by turning both tubes alike: on the same branch
    snaps, margin = independently_followed(design, np.concatenate([[[30.0, 40.0]], answer.path.rho_mm]),
                                           np.concatenate([[[0.0, 0.0]], shifted]))
    assert not snaps and margin >= MARGIN_DEG


@pytest.mark.slow
def test_under_the_rod_model_the_path_holds_where_eq3_s_shortest_snaps():
    """The prototype to alpha2 = 300 deg under the rod model: the straight path snaps (at 291 deg); the path found
    is followed again by the rod model's continuation at 1 deg steps through samples 2.5 deg / 1.25 mm apart, and
    every sample's rod-model margin measured."""
    from cannula_cli.core.cosserat import follow_rod_path
    from cannula_cli.core.differential import rod_fold_distances

    design = load_design(PROTOTYPE)
    answer = plan_safe_path(design, [30, 40], [0, 0], [30, 40], [0, 300], "distributed", MARGIN_DEG)
    assert answer.straight.snaps and answer.status == "found", answer.searched
    rows_rho, rows_alpha = [np.array(design.joints.home.rho_mm, float)], [np.array(design.joints.home.alpha_deg, float)]
    p_rho, p_alpha = answer.path.rho_mm, answer.path.alpha_deg
    for k in range(len(p_rho) - 1):
        pieces = int(np.ceil(max(np.max(np.abs(p_alpha[k + 1] - p_alpha[k])) / 2.5, np.max(np.abs(p_rho[k + 1] - p_rho[k])) / 1.25, 1)))
        for t in np.linspace(0, 1, pieces + 1)[(0 if k == 0 else 1):]:
            rows_rho.append(p_rho[k] + t * (p_rho[k + 1] - p_rho[k]))
            rows_alpha.append(p_alpha[k] + t * (p_alpha[k + 1] - p_alpha[k]))
    rho, alpha = design.robot.joints(np.array(rows_rho), np.radians(rows_alpha))
    path = follow_rod_path(design.robot.tubes, rho, alpha, "distributed", max_step_rad=np.radians(1.0))
    assert not [s for s in path.snaps if s.segment >= 1]
    margins = [np.degrees(np.min(rod_fold_distances(design.robot.tubes, rho[k], alpha[k], path.x[k])))
               for k in range(1, len(rho))]
    assert min(margins) >= MARGIN_DEG
