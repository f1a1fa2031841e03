"""The rod model (distributed torsion, loads) against its limits and closed forms (issue: Cosserat)."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cannula_cli.core.cosserat import DEFAULT_STEP_MM, Loads, RodProblem, follow_rod_path, positions_at, rod_shape, solve_rod
from cannula_cli.core.equilibrium import follow_paths, solve_equilibrium
from cannula_cli.core.forward import forward_kinematics
from cannula_cli.core.tubes import Tube, TubeSet
from tests.conftest import prototype_tubes

FULL_OVERLAP = np.array([30.0, 40.0])


def with_curved_torsion(tubes: TubeSet, scale: float) -> TubeSet:
    return TubeSet(tuple(dataclasses.replace(t, curved_torsion_scale=scale) for t in tubes.tubes))


def straight_wire(length=100.0) -> TubeSet:
    return TubeSet((Tube(1.6, 0.0, 58e3, 58e3 / 2.85, 200.0, (length,), (0.0,), "wire"),))


@pytest.mark.parametrize("alpha2_deg", [60.0, 120.0, 170.0])
def test_stiff_curved_sections_give_the_transmission_model(alpha2_deg):
    tubes = prototype_tubes()
    alpha = np.radians([0.0, alpha2_deg])
    lumped = solve_equilibrium(tubes, FULL_OVERLAP, alpha)
    rod = solve_rod(RodProblem(with_curved_torsion(tubes, 1e6), FULL_OVERLAP), alpha)
    assert rod.converged
    assert np.degrees(np.abs(rod.theta_preshaped - lumped.psi)).max() < 1e-3
    # and the shapes agree: the tip of eq. (4) with those angles
    fk = forward_kinematics(tubes, FULL_OVERLAP[None], alpha[None], "transmission").configurations[0]
    shape = rod_shape(RodProblem(with_curved_torsion(tubes, 1e6), FULL_OVERLAP), alpha, rod.x)
    assert np.abs(shape.p[-1] - fk.T_tip[:3, 3]).max() < 1e-4


def test_every_stiff_torsion_gives_the_rigid_model():
    tubes = TubeSet(tuple(dataclasses.replace(t, G=t.G * 1e6) for t in prototype_tubes().tubes))
    alpha = np.radians([10.0, 150.0])
    rod = solve_rod(RodProblem(tubes, FULL_OVERLAP), alpha)
    assert np.degrees(np.abs(rod.theta_preshaped - alpha)).max() < 1e-3
    rigid = forward_kinematics(prototype_tubes(), FULL_OVERLAP[None], alpha[None], "rigid").configurations[0]
    shape = rod_shape(RodProblem(tubes, FULL_OVERLAP), alpha, rod.x)
    assert np.abs(shape.p[-1] - rigid.T_tip[:3, 3]).max() < 1e-3


def test_a_single_tube_is_its_exact_arc_whatever_its_torsion():
    tube = Tube(1.0, 0.6, 58e3, 21e3, 100.0, (60.0,), (0.012,), curved_torsion_scale=0.3)
    problem = RodProblem(TubeSet((tube,)), [10.0])
    alpha = np.radians([30.0])
    shape = rod_shape(problem, alpha, solve_rod(problem, alpha).x)
    r, angle = 1 / 0.012, 60 * 0.012
    radial = r * (1 - np.cos(angle))
    exact = [radial * np.cos(np.radians(30)), radial * np.sin(np.radians(30)), 10 + r * np.sin(angle)]
    assert np.abs(shape.p[-1] - exact).max() < 1e-6
    # a free tube carries no torque anywhere
    assert np.abs(shape.tau).max() < 1e-9


def test_horizontal_cantilever_under_its_own_weight_matches_q_L4_over_8EI():
    tubes = straight_wire()
    wire = tubes.tubes[0]
    problem = RodProblem(tubes, [0.0], Loads(gravity=(-9.81, 0.0, 0.0)))
    shape = rod_shape(problem, [0.0], solve_rod(problem, np.zeros(1)).x)
    q = wire.mass_per_length * 9.81
    exact = q * 100.0**4 / (8 * wire.K)
    assert -shape.p[-1, 0] == pytest.approx(exact, rel=0.01)
    assert abs(shape.p[-1, 1]) < 1e-12


def test_horizontal_cantilever_under_a_tip_force_matches_F_L3_over_3EI():
    tubes = straight_wire()
    F = 0.01
    problem = RodProblem(tubes, [0.0], Loads(tip_force_N=(0.0, F, 0.0)))
    shape = rod_shape(problem, [0.0], solve_rod(problem, np.zeros(1)).x)
    assert shape.p[-1, 1] == pytest.approx(F * 100.0**3 / (3 * tubes.tubes[0].K), rel=0.01)


def test_a_vanishing_load_reproduces_the_unloaded_model():
    """The loaded state layout (position, frame, force and moment integrated, two more unknowns) at a load
    too small to matter gives the unloaded solve's shape: the two code paths agree."""
    tubes = prototype_tubes()
    alpha = np.radians([0.0, 140.0])
    free = RodProblem(tubes, FULL_OVERLAP)
    tiny = RodProblem(tubes, FULL_OVERLAP, Loads(tip_force_N=(1e-12, 0.0, 0.0)))
    assert tiny.loaded and not free.loaded
    a = rod_shape(free, alpha, solve_rod(free, alpha).x)
    b = rod_shape(tiny, alpha, solve_rod(tiny, alpha).x)
    assert np.abs(a.p - b.p).max() < 1e-6


def test_a_small_load_moves_the_prototype_a_little_and_linearly():
    tubes = prototype_tubes()
    alpha = np.radians([0.0, 90.0])
    tips = []
    for g in (0.0, 4.9, 9.81):
        problem = RodProblem(tubes, FULL_OVERLAP, Loads(gravity=(0.0, -g, 0.0)))
        tips.append(rod_shape(problem, alpha, solve_rod(problem, alpha).x).p[-1])
    first, second = tips[1] - tips[0], tips[2] - tips[0]
    assert 0 < -second[1] < 2.0  # it sags toward -y by under 2 mm
    assert second == pytest.approx(first * 9.81 / 4.9, rel=0.02)


@given(offset=st.floats(-np.pi, np.pi), alpha2=st.floats(0.0, 2.5))
@settings(max_examples=15, deadline=None)
def test_rotating_every_tube_rotates_the_shape_about_z(offset, alpha2):
    tubes = prototype_tubes()
    problem = RodProblem(tubes, FULL_OVERLAP)
    alpha = np.array([0.0, alpha2])
    a = rod_shape(problem, alpha, solve_rod(problem, alpha).x).p[-1]
    b = rod_shape(problem, alpha + offset, solve_rod(problem, alpha + offset).x).p[-1]
    c, s = np.cos(offset), np.sin(offset)
    assert np.allclose(b, [c * a[0] - s * a[1], s * a[0] + c * a[1], a[2]], atol=1e-6)


def test_distributed_torsion_snaps_later_and_its_stiff_limit_snaps_where_eq_3_does():
    """Snap angle at full overlap as the curved sections stiffen: it converges to the transmission model's."""
    tubes = prototype_tubes()
    relative = np.radians(np.arange(0.0, 361.0, 2.0))
    alpha = np.column_stack([np.zeros_like(relative), relative])
    rho = np.tile(FULL_OVERLAP, (len(relative), 1))
    lumped = np.degrees(follow_paths(tubes, rho, alpha).snaps[0].alpha[1])
    snaps = {}
    for scale in (1.0, 10.0, 1e4):
        path = follow_rod_path(with_curved_torsion(tubes, scale), rho, alpha, "distributed")
        snaps[scale] = np.degrees(path.snaps[0].alpha[1])
    assert snaps[1.0] > snaps[10.0] > snaps[1e4]
    assert abs(snaps[1e4] - lumped) < 0.1


def test_hermite_positions_match_the_nodes_and_the_arc_between():
    tube = Tube(1.0, 0.6, 58e3, 21e3, 100.0, (60.0,), (0.012,))
    problem = RodProblem(TubeSet((tube,)), [0.0])
    shape = rod_shape(problem, [0.0], solve_rod(problem, np.zeros(1)).x)
    s = np.array([0.0, 10.3, 33.3, 59.9])
    r = 1 / 0.012
    exact = np.column_stack([r * (1 - np.cos(s / r)), np.zeros_like(s), r * np.sin(s / r)])
    assert np.abs(positions_at(shape, s) - exact).max() < 1e-6


@pytest.mark.parametrize("loads", [Loads(), Loads(gravity=(0.0, -9.81, 0.0))], ids=["free", "gravity"])
def test_the_integrator_converges_at_fourth_order_and_the_default_step_is_accurate(loads):
    """RK4 on a mesh aligned with the links: halving the step divides the tip error by about 16."""
    tubes = prototype_tubes()
    alpha = np.radians([0.0, 140.0])

    def tip(step_mm):
        problem = RodProblem(tubes, FULL_OVERLAP, loads, 1.0, step_mm)
        return rod_shape(problem, alpha, solve_rod(problem, alpha).x, with_energy=False).p[-1]

    reference = tip(0.125)
    steps = np.array([8.0, 4.0, 2.0, 1.0])
    errors = np.array([np.linalg.norm(tip(h) - reference) for h in steps])
    order = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert 3.5 < order < 4.5
    assert errors[steps == DEFAULT_STEP_MM][0] < 1e-6  # mm, at the default step


@pytest.mark.parametrize("design_name", ["webster2008", "three_tube"])
def test_the_compiled_newton_is_the_numpy_reference(design_name):
    """``solve_rod`` runs its Newton compiled; the numpy loop it replaces is the reference: the same iterates
    (1e-12 of the unknowns' scales), iteration counts, convergence and Jacobian determinants, loaded or not,
    bounded steps, batches, and a polish without the determinant."""
    from cannula_cli.core.cosserat import Loads, rod_problem_for, solve_rod
    from cannula_cli.specs.loading import load_design
    from tests.conftest import DESIGNS

    design = load_design(DESIGNS / f"{design_name}.toml")
    tubes = design.robot.tubes
    rho = np.array(design.joints.home.rho_mm, dtype=float)
    rng = np.random.default_rng(5)
    for loads in (Loads(), Loads(gravity=(0.0, -9.81, 0.0)), Loads(tip_force_N=(0.05, 0.0, 0.02), tip_moment_Nmm=(1.0, 0.5, 2.0))):
        for mechanics in ("distributed", "transmission"):
            problem = rod_problem_for(tubes, rho, mechanics, loads)
            alpha = rng.uniform(-2.0, 2.0, (3, tubes.n))
            guess = np.tile(solve_rod(problem, alpha[0]).x, (3, 1))
            for options in ({}, {"max_step": 0.5}, {"min_steps": 1, "determinant": False}):
                a = solve_rod(problem, alpha, guess=guess, reference=True, **options)
                b = solve_rod(problem, alpha, guess=guess, **options)
                assert np.allclose(a.x, b.x, rtol=0, atol=1e-12 * np.max(problem.scales()))
                assert np.array_equal(a.converged, b.converged) and a.iterations == b.iterations
                assert np.allclose(a.jacobian_det, b.jacobian_det, rtol=1e-12, equal_nan=True)


@pytest.mark.parametrize("design_name", ["webster2008", "three_tube"])
def test_newton_started_with_a_neighbours_jacobian_is_the_reference_and_finds_the_same_solutions(design_name):
    """A continuation step hands Newton the last solution's Jacobian (quasi-Newton steps, Broyden-updated, while
    they cut the residual fourfold): compiled and numpy agree to 1e-12, and after a continuation step the
    solutions, determinants and Jacobians at the solutions are those of Newton without it (to the tolerance),
    loaded or not."""
    from cannula_cli.core.cosserat import Loads, rod_problem_for, solve_rod
    from cannula_cli.specs.loading import load_design
    from tests.conftest import DESIGNS

    design = load_design(DESIGNS / f"{design_name}.toml")
    tubes = design.robot.tubes
    rho = np.array(design.joints.home.rho_mm, dtype=float)
    rng = np.random.default_rng(8)
    for loads in (Loads(), Loads(gravity=(0.0, -9.81, 0.0))):
        problem = rod_problem_for(tubes, rho, "distributed", loads)
        start = rng.uniform(-1.0, 1.0, tubes.n)
        here = solve_rod(problem, start)
        # continuation-sized steps (5 deg) and one far away (where the quasi-Newton steps stall and Newton takes over)
        alpha = start + np.array([np.radians(5.0), np.radians(-5.0), 2.0])[:, None] * rng.uniform(-1.0, 1.0, tubes.n)
        guess = np.tile(here.x, (3, 1))
        for options in ({}, {"max_step": 0.5}):
            a = solve_rod(problem, alpha, guess=guess, jacobian=here.jacobian, reference=True, **options)
            b = solve_rod(problem, alpha, guess=guess, jacobian=here.jacobian, **options)
            assert np.allclose(a.x, b.x, rtol=0, atol=1e-12 * np.max(problem.scales()))
            assert np.array_equal(a.converged, b.converged) and a.iterations == b.iterations
            assert np.allclose(a.jacobian_det, b.jacobian_det, rtol=1e-12, equal_nan=True)
            assert np.allclose(a.jacobian, b.jacobian, rtol=0, atol=1e-9 * np.max(np.abs(b.jacobian)))
            # from 2 rad away Newton may end on either branch, with or without the Jacobian: the steps alone
            plain = solve_rod(problem, alpha[:2], guess=guess[:2], **options)
            assert np.all(b.converged[:2]) and np.all(plain.converged)
            assert np.allclose(b.x[:2], plain.x, rtol=0, atol=1e-9 * np.max(problem.scales()))
            assert np.array_equal(np.sign(b.jacobian_det[:2]), np.sign(plain.jacobian_det))
            assert np.allclose(b.jacobian[:2], plain.jacobian, rtol=1e-5, atol=1e-9 * np.max(np.abs(plain.jacobian)))


@pytest.mark.parametrize("design_name", ["webster2008", "three_tube"])
def test_a_batch_of_translations_is_solved_as_each_translation_alone(design_name):
    """One problem holding several translations (a fit's measured configurations) gives each configuration's
    numbers as its own problem does, to the last bit where the arithmetic is the same: Newton (compiled, and
    the numpy reference to 1e-12; each configuration with its own tolerance scales: the batch's largest moved
    the iterates by 1e-13), the shooting Jacobian, a chord step and the backbone frames, loaded or not."""
    from cannula_cli.core.cosserat import Loads, backbone_frames, chord_step, rod_problem_for, shooting_jacobian
    from cannula_cli.specs.loading import load_design
    from tests.conftest import DESIGNS

    design = load_design(DESIGNS / f"{design_name}.toml")
    tubes = design.robot.tubes
    rng = np.random.default_rng(11)
    home = np.array(design.joints.home.rho_mm, dtype=float)
    # the last tube pulled back by different amounts, one translation twice
    rho = np.tile(home, (4, 1))
    rho[:, -1] += np.array([0.0, -7.3, -13.1, -7.3])
    alpha = rng.uniform(-1.5, 1.5, (4, tubes.n))
    for loads in (Loads(), Loads(gravity=(0.0, -9.81, 0.0))):
        alone = [rod_problem_for(tubes, r, "distributed", loads) for r in rho]
        batch = rod_problem_for(tubes, rho, "distributed", loads)
        assert not np.allclose(batch.configuration_scales()[0], batch.configuration_scales()[2])
        solved = [solve_rod(p, a) for p, a in zip(alone, alpha)]
        x = np.array([s.x for s in solved])
        guess = x + 1e-3 * batch.configuration_scales() * rng.uniform(-1.0, 1.0, x.shape)
        together = solve_rod(batch, alpha, guess=guess)
        reference = solve_rod(batch, alpha, guess=guess, reference=True)
        for k, problem in enumerate(alone):
            one = solve_rod(problem, alpha[k], guess=guess[k])
            scale = np.max(problem.scales())
            assert one.converged and together.converged[k] and reference.converged[k]
            assert np.array_equal(together.x[k], one.x) and together.jacobian_det[k] == one.jacobian_det
            assert np.allclose(reference.x[k], one.x, rtol=0, atol=1e-12 * scale)
        J = shooting_jacobian(batch, alpha, x)
        stepped = chord_step(batch, alpha, guess, J)
        for k, problem in enumerate(alone):
            J_one = shooting_jacobian(problem, alpha[k], x[k])
            assert np.array_equal(J[k], J_one)
            assert np.array_equal(stepped[k], chord_step(problem, alpha[k], guess[k], J_one))
        s_query = np.concatenate([np.linspace(0.0, problem.rho[-1] + tubes.preshaped_lengths[-1], 7) for problem in alone])
        config = np.repeat(np.arange(4), 7)
        tube = np.arange(len(config)) % tubes.n
        p_batch, R_batch, _ = backbone_frames([(batch, alpha, x)], config, s_query, tube)
        p_alone, R_alone, _ = backbone_frames([(p, a[None], xk[None]) for p, a, xk in zip(alone, alpha, x)], config, s_query, tube)
        assert np.array_equal(p_batch, p_alone) and np.array_equal(R_batch, R_alone)
