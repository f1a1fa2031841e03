"""The compiled transmission loop against its numpy reference (issue 18): 1e-9 on random configurations, snaps included."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cannula_cli.core.compiled_transmission import falls, pack_tubes, tip_poses, warm_steps
from cannula_cli.core.equilibrium import try_steps, coupling_at, descend_to_minimum, follow_paths
from cannula_cli.core.kinematics import tip_and_ends
from cannula_cli.core.links import links_from_translations
from cannula_cli.specs.loading import load_design
from tests.conftest import DESIGNS

DESIGN_NAMES = ["webster2008", "three_tube"]


def random_configurations(name, count, seed):
    design = load_design(DESIGNS / f"{name}.toml")
    tubes = design.robot.tubes
    rng = np.random.default_rng(seed)
    home = np.array(design.joints.home.rho_mm)
    rho = home + rng.uniform(0.0, 30.0, (count, tubes.n)) * (np.arange(tubes.n) > 0)
    alpha = rng.uniform(-4.0, 4.0, (count, tubes.n))
    return tubes, rho, alpha, rng


@pytest.mark.parametrize("name", DESIGN_NAMES)
def test_warm_steps_and_tip_poses_match_the_numpy_reference(name):
    tubes, rho, alpha, rng = random_configurations(name, 2000, 0)
    psi0 = alpha + rng.normal(0.0, 0.08, alpha.shape)
    psi, ok = warm_steps(pack_tubes(tubes), rho, alpha, psi0, 8)
    psi_ref, ok_ref = try_steps(psi0, alpha, coupling_at(tubes, rho))
    assert np.array_equal(ok, ok_ref) and 0.05 < ok.mean() < 0.95  # both outcomes are exercised
    assert np.abs(psi - psi_ref)[ok].max() <= 1e-9
    T = tip_poses(pack_tubes(tubes), rho, psi_ref)
    T_ref, _ = tip_and_ends(tubes, links_from_translations(tubes, rho), psi_ref, rho)
    assert np.abs(T - T_ref).max() <= 1e-9


@pytest.mark.parametrize("name", DESIGN_NAMES)
def test_falls_land_where_the_numpy_descent_lands(name):
    tubes, rho, alpha, rng = random_configurations(name, 300, 1)
    psi0 = alpha + rng.uniform(-2.0, 2.0, alpha.shape)
    packed = pack_tubes(tubes)
    fallen, _ = warm_steps(packed, rho, alpha, falls(packed, rho, alpha, psi0), 30)
    reference = descend_to_minimum(psi0, alpha, coupling_at(tubes, rho))
    assert np.abs(fallen - reference).max() <= 1e-9


@pytest.mark.parametrize("name", DESIGN_NAMES)
def test_paths_followed_by_the_compiled_loop_are_the_reference_paths_with_the_same_snaps(name):
    tubes, rho, alpha, _ = random_configurations(name, 60, 2)
    home = np.broadcast_to(rho[0] * 0 + rho.min(axis=0), rho.shape)
    paths_rho, paths_alpha = np.stack([home, rho]), np.stack([np.zeros_like(alpha), 1.5 * alpha])
    fast = follow_paths(tubes, paths_rho, paths_alpha, compiled=True)
    reference = follow_paths(tubes, paths_rho, paths_alpha, compiled=False)
    assert len(fast.snaps) == len(reference.snaps) > 5
    assert np.abs(fast.psi - reference.psi).max() <= 1e-9
    for a, b in zip(fast.snaps, reference.snaps):
        assert (a.path_index, a.segment) == (b.path_index, b.segment)
        assert abs(a.fraction - b.fraction) <= 1e-9
        assert np.abs(a.psi_after - b.psi_after).max() <= 1e-9


def test_tube_sets_of_a_batch_are_each_used_for_their_own_path():
    """Calibration follows many parameter sets at once: path j with tube set j."""
    tubes, rho, alpha, rng = random_configurations("webster2008", 40, 3)
    sets = [tubes.with_shear_moduli_scaled(s) for s in rng.uniform(0.5, 2.0, len(rho))]
    paths_rho, paths_alpha = np.stack([rho, rho]), np.stack([np.zeros_like(alpha), alpha])
    fast = follow_paths(sets, paths_rho, paths_alpha, compiled=True)
    reference = follow_paths(sets, paths_rho, paths_alpha, compiled=False)
    assert np.abs(fast.psi - reference.psi).max() <= 1e-9


@given(a=st.floats(-1e3, 1e3), b=st.floats(-1e3, 1e3), d=st.floats(-1e3, 1e3))
@settings(max_examples=200, deadline=None)
def test_the_closed_form_2x2_eigen_decomposition_is_lapacks(a, b, d):
    """The falls' descent takes eigenvalues and eigenvectors of 2 x 2 Hessians in closed form: eigh's ascending
    values, and vectors with H v = w v, orthonormal."""
    from cannula_cli.core.compiled_transmission import symmetric_eigen

    H = np.array([[a, b], [b, d]])
    w, V = np.empty(2), np.empty((2, 2))
    symmetric_eigen(H, 2, w, V)
    size = max(1.0, np.abs(H).max())
    assert np.allclose(w, np.linalg.eigh(H)[0], rtol=0, atol=1e-12 * size)
    assert np.allclose(H @ V, V * w, rtol=0, atol=1e-12 * size)
    assert np.allclose(V.T @ V, np.eye(2), rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", DESIGN_NAMES)
def test_where_a_path_lands_after_its_snaps_does_not_hang_on_the_last_bits_of_its_inputs(name):
    """Eq. (3)'s landings are physics, not rounding: a random path through many snaps, its joint values perturbed
    by a relative 1e-9 (far more than another CPU's rounding), lands on the same branch at every waypoint."""
    tubes, rho, alpha, rng = random_configurations(name, 300, 5)
    path = follow_paths(tubes, rho[:, None], alpha[:, None])
    assert len(path.snaps) >= 10  # the path does snap, often
    for trial in range(3):
        nudged = follow_paths(tubes, (rho * (1 + 1e-9 * rng.standard_normal(rho.shape)))[:, None],
                              (alpha * (1 + 1e-9 * rng.standard_normal(alpha.shape)))[:, None])
        assert len(nudged.snaps) == len(path.snaps)
        assert np.max(np.abs(nudged.psi - path.psi)) < 1e-6  # rad: the same branch everywhere
