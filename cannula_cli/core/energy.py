"""Elastic energy of a tube set, eq. (3), with its gradient and Hessian.

Glossary:

``psi``    tube angles at the end of each transmission (the first transition
           point), shape (..., n) [rad]
``alpha``  actuator rotations, shape (..., n) [rad]
``c``      transmission stiffnesses G_i J_i / L_i, shape (n,) [N mm/rad]
``A``      bending coupling between tubes a and b, shape (..., n, n) [N mm]
``U0``     the part of the bending energy that does not depend on psi [mJ]

Eq. (3) sums, over links j, the bending energy of each tube about the link's
equilibrium curvature (chi_j, gamma_j) of eq. (2). With
W_j = sum_{i in Lambda_j} K_i, that sum equals

    sum_i K_i l_j / 2 |u_j - k_ij e(psi_i)|^2
        = l_j / 2 (sum_i K_i k_ij^2 - |sum_i K_i k_ij e(psi_i)|^2 / W_j),

so the whole energy is a set of pairwise couplings:

    U(psi) = sum_i c_i/2 (alpha_i - psi_i)^2 + U0 - sum_{a<b} A_ab cos(psi_a - psi_b),
    A_ab   = sum_j l_j K_a K_b k_aj k_bj / W_j.

For two tubes A_12 = l_2 c_3 of Sec. V, and the gradient below is eq. (5).
(The two-tube energy printed in Sec. V lacks the factor 1/2 that eq. (3) has;
its gradient, eq. (5), is consistent with eq. (3) and with this module.)
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .links import Links
from .tubes import TubeSet


@dataclass(frozen=True)
class Coupling:
    """The psi-independent data of eq. (3) at one or many translations.

    ``A`` (..., n, n) has a zero diagonal; ``A_pairs`` (..., P) holds its upper
    triangle in the order of ``pairs`` (the tube pairs a < b), which is what the
    solver loops over. ``c`` is (n,) for one tube set, or (N, n) for a batch
    of N configurations that each have their own tubes.
    """

    c: np.ndarray
    A: np.ndarray
    U0: np.ndarray
    A_pairs: np.ndarray
    pairs: tuple[np.ndarray, np.ndarray]

    def subset(self, index) -> "Coupling":
        """The couplings of some configurations of a batch."""
        c = self.c[index] if self.c.ndim > 1 else self.c
        return Coupling(c, self.A[index], self.U0[index], self.A_pairs[index], self.pairs)


@functools.lru_cache(maxsize=None)
def _pair_structure(n: int):
    a, b = np.triu_indices(n, 1)
    incidence = np.zeros((len(a), n))
    incidence[np.arange(len(a)), a] = 1.0
    incidence[np.arange(len(a)), b] = -1.0
    # Hessian contribution of pair p per unit A_p cos: (e_a - e_b)(e_a - e_b)^T
    outer = np.einsum("pi,pj->pij", incidence, incidence).reshape(len(a), n * n)
    return a, b, incidence, outer


def coupling_from_links(tubes: TubeSet, links: Links) -> Coupling:
    """Pairwise bending couplings A_ab and the constant U0 of eq. (3).

    Returns a ``Coupling`` with ``A`` of shape (..., n, n) [N mm] (zero
    diagonal) and ``U0`` of shape (...) [mJ].

    Examples
    --------
    >>> from cannula_cli.core.tubes import Tube, TubeSet
    >>> from cannula_cli.core.links import links_from_translations
    >>> a = Tube(2.0, 1.0, 50e3, 2e4, 100.0, (50.0,), (0.01,))
    >>> b = Tube(0.8, 0.0, 50e3, 2e4, 200.0, (50.0,), (0.01,))
    >>> tubes = TubeSet((a, b))
    >>> cp = coupling_from_links(tubes, links_from_translations(tubes, [10.0, 10.0]))
    >>> bool(np.isclose(cp.A[0, 1], 50 * a.K * b.K * 1e-4 / (a.K + b.K)))
    True
    """
    K = tubes.K
    present = links.present
    Kk = K[:, None] * links.k * present
    K_total = np.einsum("i,...ij->...j", K, present.astype(float))
    weight = np.divide(links.ell, K_total, out=np.zeros_like(links.ell), where=K_total > 0)
    A = np.einsum("...aj,...bj,...j->...ab", Kk, Kk, weight)
    diagonal = np.einsum("...aa->...a", A).copy()
    total_precurvature_energy = 0.5 * np.einsum("...j,i,...ij->...", links.ell, K, links.k**2 * present)
    U0 = total_precurvature_energy - 0.5 * diagonal.sum(axis=-1)
    A = A - diagonal[..., :, None] * np.eye(tubes.n)
    a, b, _, _ = _pair_structure(tubes.n)
    return Coupling(c=tubes.c, A=A, U0=U0, A_pairs=A[..., a, b], pairs=(a, b))


def _pair_differences(psi: np.ndarray, coupling: Coupling) -> np.ndarray:
    a, b = coupling.pairs
    return psi[..., a] - psi[..., b]


def energy(psi: np.ndarray, alpha: np.ndarray, coupling: Coupling) -> np.ndarray:
    """Total elastic energy, eq. (3) [mJ]; shape (...)."""
    torsion = 0.5 * np.sum(coupling.c * (alpha - psi) ** 2, axis=-1)
    bending = coupling.U0 - np.sum(coupling.A_pairs * np.cos(_pair_differences(psi, coupling)), axis=-1)
    return torsion + bending


def torsion_energy(psi: np.ndarray, alpha: np.ndarray, coupling: Coupling) -> np.ndarray:
    """Energy stored in the wound-up transmissions, the first term of eq. (3) [mJ]."""
    return 0.5 * np.sum(coupling.c * (alpha - psi) ** 2, axis=-1)


def energy_gradient(psi: np.ndarray, alpha: np.ndarray, coupling: Coupling) -> np.ndarray:
    """dU/dpsi of eq. (3), shape (..., n) [N mm]; for n = 2 this is eq. (5)."""
    return energy_gradient_and_hessian(psi, alpha, coupling)[0]


def energy_hessian(psi: np.ndarray, coupling: Coupling) -> np.ndarray:
    """d^2U/dpsi^2 of eq. (3), shape (..., n, n) [N mm]; its determinant for n = 2 is eq. (8)."""
    return energy_gradient_and_hessian(psi, psi, coupling)[1]


def energy_gradient_and_hessian(
    psi: np.ndarray, alpha: np.ndarray, coupling: Coupling
) -> tuple[np.ndarray, np.ndarray]:
    """Gradient (..., n) and Hessian (..., n, n) of eq. (3), sharing one sin/cos evaluation.

    Pair p = (a, b) adds A_p sin(psi_a - psi_b) to g_a and subtracts it from
    g_b, and adds A_p cos(psi_a - psi_b) (e_a - e_b)(e_a - e_b)^T to H.
    """
    n = psi.shape[-1]
    _, _, incidence, outer = _pair_structure(n)
    d = _pair_differences(psi, coupling)
    gradient = coupling.c * (psi - alpha) + (coupling.A_pairs * np.sin(d)) @ incidence
    hessian = ((coupling.A_pairs * np.cos(d)) @ outer).reshape(psi.shape[:-1] + (n, n))
    diagonal = np.arange(n)
    hessian[..., diagonal, diagonal] += coupling.c
    return gradient, hessian


def stack_couplings(couplings: list[Coupling]) -> Coupling:
    """Couplings of N tube sets, each (..., n) at its own translations, as one batch along axis -1 of the leading dims."""
    first = couplings[0]
    return Coupling(
        c=np.stack([np.broadcast_to(cp.c, first.c.shape) for cp in couplings]),
        A=np.stack([cp.A for cp in couplings], axis=-3),
        U0=np.stack([cp.U0 for cp in couplings], axis=-1),
        A_pairs=np.stack([cp.A_pairs for cp in couplings], axis=-2),
        pairs=first.pairs,
    )
