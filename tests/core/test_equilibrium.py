"""Path dependence and solver properties of the transmission model."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cannula_cli.core.energy import energy, energy_gradient, energy_hessian
from cannula_cli.core.equilibrium import coupling_at, descend_to_minimum, follow_paths, solve_equilibrium
from cannula_cli.core.joints import joint_space_violations
from cannula_cli.core.tubes import Tube, TubeSet

from ..conftest import FULL_OVERLAP_RHO


def global_minimum(tubes, rho, alpha, starts=24):
    coupling = coupling_at(tubes, rho)
    rng = np.random.default_rng(0)
    best = None
    for _ in range(starts):
        psi = descend_to_minimum(rng.uniform(-np.pi, 2 * np.pi, tubes.n), alpha, coupling)
        u = float(energy(psi, alpha, coupling))
        if best is None or u < best[1] - 1e-9:
            best = (psi, u)
    return best


def test_continuation_stays_wound_up_past_180_until_the_branch_ends(prototype):
    alpha = np.zeros((361, 2))
    alpha[:, 1] = np.radians(np.arange(361.0))
    sol = follow_paths(prototype, np.tile(FULL_OVERLAP_RHO, (361, 1)), alpha)
    snap_deg = np.degrees(sol.snaps[0].alpha[1])
    assert 250 < snap_deg < 290
    before = np.arange(361) < snap_deg
    relative = sol.psi[before, 1] - sol.psi[before, 0]
    steps = np.diff(relative)
    assert np.all(steps > 0), "psi2 - psi1 keeps growing on the wound-up branch"
    assert np.max(steps) < np.radians(5), "and without a jump"
    assert np.all(sol.stable[before])

    # just past 180 deg the robot sits in a local minimum that is not the global one
    k = 190
    psi_global, u_global = global_minimum(prototype, FULL_OVERLAP_RHO, alpha[k])
    assert sol.energy[k] > u_global + 1.0
    assert np.max(np.abs(np.angle(np.exp(1j * (sol.psi[k] - psi_global))))) > np.radians(30)


def test_turning_back_before_the_snap_retraces_the_branch(prototype):
    up = np.radians(np.arange(0, 241.0))
    alpha = np.zeros((2 * len(up) - 1, 2))
    alpha[:, 1] = np.concatenate([up, up[-2::-1]])
    sol = follow_paths(prototype, np.tile(FULL_OVERLAP_RHO, (len(alpha), 1)), alpha)
    assert not sol.snaps
    np.testing.assert_allclose(sol.psi[-1], [0.0, 0.0], atol=1e-9)


def random_tube_set(draw):
    n = draw(st.integers(2, 3))
    tubes, od = [], 2.4
    for i in range(n):
        id_ = od * draw(st.floats(0.5, 0.85)) if i < n - 1 else 0.0
        tubes.append(Tube(od, id_, draw(st.floats(30e3, 80e3)), draw(st.floats(1e4, 3e4)),
                          100.0 + 120.0 * i + draw(st.floats(0, 50)), (draw(st.floats(20, 90)),), (draw(st.floats(0.003, 0.03)),)))
        od = id_ - 0.1 if i < n - 1 else od
    return TubeSet(tuple(tubes))


@st.composite
def cases(draw):
    tubes = random_tube_set(draw)
    rho = [draw(st.floats(0, 30))]
    for i in range(1, tubes.n):
        low = max(rho[-1] + tubes.tubes[i - 1].preshaped_length - tubes.tubes[i].preshaped_length, 0.0)
        rho.append(low + draw(st.floats(0, 20)))
    alpha = np.radians([draw(st.floats(-360, 360)) for _ in range(tubes.n)])
    return tubes, np.array(rho), alpha


@settings(max_examples=40, deadline=None)
@given(cases())
def test_every_returned_stable_equilibrium_is_a_local_minimum(case):
    tubes, rho, alpha = case
    if joint_space_violations(tubes, rho):
        return
    sol = follow_paths(tubes, np.array([rho, rho]), np.array([np.zeros_like(alpha), alpha]))
    coupling = coupling_at(tubes, rho)
    psi = sol.psi[-1]
    assert sol.stable[-1]
    scale = tubes.c + np.sum(np.abs(coupling.A), axis=-1)
    assert np.all(np.abs(energy_gradient(psi, alpha, coupling)) < 1e-8 * scale)
    assert np.linalg.eigvalsh(energy_hessian(psi, coupling))[0] > 0
    for snap in sol.snaps:
        assert snap.energy_released > 0  # the robot only ever falls


@settings(max_examples=40, deadline=None)
@given(cases(), st.lists(st.floats(-4, 4), min_size=3, max_size=3))
def test_solve_from_any_guess_returns_a_local_minimum(case, guess):
    tubes, rho, alpha = case
    eq = solve_equilibrium(tubes, rho, alpha, np.array(guess[: tubes.n]))
    coupling = coupling_at(tubes, rho)
    assert eq.stable
    scale = tubes.c + np.sum(np.abs(coupling.A), axis=-1)
    assert np.all(np.abs(energy_gradient(eq.psi, alpha, coupling)) < 1e-8 * scale)


def test_newton_stops_within_its_tolerance_of_the_exact_equilibrium(prototype):
    """Newton stops on a step below 1e-10 rad: the result is within that of the equilibrium solved to rounding,
    for the compiled loop and the numpy reference alike, from continuation-sized steps and from far ones.
    (Stopping a step early where the quadratic rate predicted the next step below a tenth of the tolerance,
    tried for speed, failed this: 4 of 4,000 ended 1.0-2.6e-10 away, the first steps' rate not the asymptotic
    one.)"""
    from cannula_cli.core import compiled_transmission as compiled
    from cannula_cli.core.continuation import NEWTON_TOL_RAD
    from cannula_cli.core.equilibrium import newton_equilibria

    rng = np.random.default_rng(4)
    N = 4000
    rho = np.column_stack([np.full(N, 30.0), rng.uniform(40.0, 100.0, N)])
    alpha = rng.uniform(-np.pi, np.pi, (N, 2))
    coupling = coupling_at(prototype, rho)
    start, _ = newton_equilibria(alpha, alpha, coupling)
    moved = alpha + np.radians(rng.choice([2.0, 10.0, 40.0], (N, 1))) * rng.uniform(-1.0, 1.0, (N, 2))
    psi, converged = newton_equilibria(start, moved, coupling)
    fast, _ = compiled.warm_steps(compiled.pack_tubes(prototype), rho, moved, start, 30)
    exact = psi.copy()
    g_scale = np.abs(coupling.c).max()
    for _ in range(3):  # plain Newton steps from the result: quadratic convergence to rounding
        g = energy_gradient(exact, moved, coupling)
        exact = exact - np.linalg.solve(energy_hessian(exact, coupling), g[..., None])[..., 0]
    ok = converged & (np.abs(energy_gradient(exact, moved, coupling)).max(axis=-1) < 1e-9 * g_scale)
    assert ok.mean() > 0.8  # the rest did not converge in 30 iterations from 40 deg away (and are not checked)
    assert np.max(np.abs(psi - exact)[ok]) < NEWTON_TOL_RAD
    assert np.max(np.abs(fast - exact)[ok]) < NEWTON_TOL_RAD
