import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cannula_cli.core.energy import energy, energy_gradient, energy_hessian
from cannula_cli.core.equilibrium import coupling_at
from cannula_cli.core.links import links_from_translations
from cannula_cli.core.tubes import Tube, TubeSet

from ..conftest import FULL_OVERLAP_RHO, prototype_tubes


def direct_energy_eq_3(tubes, rho, alpha, psi):
    """Eq. (3) summed literally: transmission torsion plus x and y bending per link and tube."""
    links = links_from_translations(tubes, rho)
    K = tubes.K
    U = np.sum(tubes.c / 2 * (alpha - psi) ** 2)
    for j in range(links.ell.size):
        present = links.present[:, j]
        if not present.any():
            continue
        W = K[present].sum()
        chi = np.sum(K[present] * links.k[present, j] * np.cos(psi[present])) / W
        gamma = np.sum(K[present] * links.k[present, j] * np.sin(psi[present])) / W
        for i in np.flatnonzero(present):
            U += K[i] * links.ell[j] / 2 * ((chi - links.k[i, j] * np.cos(psi[i])) ** 2 + (gamma - links.k[i, j] * np.sin(psi[i])) ** 2)
    return U


angles = st.floats(-2 * np.pi, 2 * np.pi)


@settings(max_examples=50, deadline=None)
@given(st.lists(angles, min_size=3, max_size=3), st.lists(angles, min_size=3, max_size=3), st.floats(0, 40), st.floats(0, 40))
def test_pairwise_energy_equals_eq_3_summed_directly(alpha, psi, r2, r3):
    tubes = TubeSet((
        Tube(1.8, 1.5, 58e3, 2.1e4, 180.0, (40.0,), (0.01,)),
        Tube(1.3, 1.0, 50e3, 1.9e4, 260.0, (60.0,), (0.012,)),
        Tube(0.8, 0.5, 65e3, 2.4e4, 340.0, (20.0, 40.0), (0.0, 0.02)),
    ))
    rho = np.array([10.0, 10.0 + r2, 30.0 + r2 + r3])
    alpha, psi = np.array(alpha), np.array(psi)
    coupling = coupling_at(tubes, rho)
    assert np.isclose(energy(psi, alpha, coupling), direct_energy_eq_3(tubes, rho, alpha, psi), rtol=1e-10, atol=1e-9)


def test_gradient_and_hessian_match_finite_differences():
    tubes = prototype_tubes()
    coupling = coupling_at(tubes, FULL_OVERLAP_RHO)
    rng = np.random.default_rng(3)
    for _ in range(10):
        psi, alpha = rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2)
        h = 1e-6
        numeric_g = [(energy(psi + h * e, alpha, coupling) - energy(psi - h * e, alpha, coupling)) / (2 * h) for e in np.eye(2)]
        np.testing.assert_allclose(energy_gradient(psi, alpha, coupling), numeric_g, rtol=1e-6, atol=1e-6)
        numeric_H = np.array([(energy_gradient(psi + h * e, alpha, coupling) - energy_gradient(psi - h * e, alpha, coupling)) / (2 * h) for e in np.eye(2)])
        np.testing.assert_allclose(energy_hessian(psi, coupling), numeric_H, rtol=1e-6, atol=1e-5)


def test_two_tube_gradient_is_eq_5(prototype):
    c1, c2 = prototype.c
    K1, K2 = prototype.K
    c3 = K1 * K2 / (K1 + K2) * 0.0099 * 0.0138
    l2 = 82.3
    coupling = coupling_at(prototype, FULL_OVERLAP_RHO)
    psi, alpha = np.array([0.3, 1.9]), np.array([0.0, 2.5])
    eq5 = [-c1 * (alpha[0] - psi[0]) + l2 * c3 * np.sin(psi[0] - psi[1]),
           -c2 * (alpha[1] - psi[1]) - l2 * c3 * np.sin(psi[0] - psi[1])]
    np.testing.assert_allclose(energy_gradient(psi, alpha, coupling), eq5, rtol=1e-12)
    det = np.linalg.det(energy_hessian(psi, coupling))
    eq8 = c1 * c2 + (c1 + c2) * l2 * c3 * np.cos(psi[0] - psi[1])
    assert np.isclose(det, eq8, rtol=1e-10)
