"""Closed forms of the two-tube cannula, Sec. V, V-A and VI-B.

Glossary (core units; the paper quotes b1 and beta per metre, so multiply by
1000 to compare):

``c1, c2``  transmission stiffnesses G_i J_i / L_i [N mm/rad]
``c3``      E1 I1 E2 I2 / (E1 I1 + E2 I2) k1 k2 [N]   (Sec. V)
``l2``      length of the link where both tubes are curved [mm]
``b1``      c3 / c1 [1/mm]; ``b2`` = c1 / c2 [-]   eq. (7)
``beta``    -c3/c2 - c3/c1 = -b1 (1 + b2) [1/mm]    the bifurcation parameter

Derivation of the bifurcation angle (eq. (11) as printed is garbled). With
Delta = psi2 - psi1, eq. (5) gives psi1 - alpha1 = l2 b1 sin(Delta) and
psi2 - alpha2 = -l2 b1 b2 sin(Delta), so

    alpha2 - alpha1 = Delta - l2 beta sin(Delta).                    (*)

The Hessian is singular, eq. (8), where cos(Delta) = -c1 c2 / ((c1 + c2) l2 c3)
= 1 / (l2 beta). The wound-up branch is stable while cos(Delta) > 1/(l2 beta)
and ends at Delta* = arccos(1/(l2 beta)) in (90, 180) deg, where sin(Delta*) =
sqrt(1 - 1/(l2 beta)^2). Substituting in (*):

    alpha2* - alpha1 = sqrt((l2 beta)^2 - 1) + arccos(1 / (l2 beta)),

real only for l2 |beta| >= 1: below l2 = -1/beta no snap can occur. Eq. (9)
is psi1* - alpha1 = l2 b1 sin(Delta*) and eq. (10) is psi2* = psi1* + Delta*.
"""

from __future__ import annotations

import numpy as np


def c3_from_stiffness(K1: float, K2: float, k1: float, k2: float) -> float:
    """c3 = E1 I1 E2 I2 / (E1 I1 + E2 I2) k1 k2 of Sec. V [N]."""
    return K1 * K2 / (K1 + K2) * k1 * k2


def bending_stiffness_ratio(K1, K2):
    """B = E1 I1 / (E2 I2), the torsionless model's one parameter (Sec. VI-E)."""
    return K1 / K2


def b_parameters(c1: float, c2: float, c3: float) -> tuple[float, float]:
    """Model parameters b1 = c3/c1 [1/mm] and b2 = c1/c2, eq. (7)."""
    return c3 / c1, c1 / c2


def b_from_physical(E1, E2, I1, I2, L1, L2, k1, k2, nu1, nu2):
    """b1 [1/mm] and b2 from material and geometry, eq. (12) (with J = 2I, E = 2G(1 + nu)).

    Works elementwise on arrays (for Monte Carlo).

    Examples
    --------
    The paper's prototype at nominal values (E cancels when equal):

    >>> from cannula_cli.core.tubes import second_moment_of_area as I
    >>> b1, b2 = b_from_physical(58e3, 58e3, I(2.39, 2.01), I(1.6, 0), 93.5, 218.5,
    ...                          0.0099, 0.0138, 0.425, 0.425)
    >>> round(1000 * b1, 2), round(b2, 2)
    (5.22, 5.81)
    """
    K1, K2 = E1 * I1, E2 * I2
    b1 = K2 * L1 * k1 * k2 * (1 + nu1) / (K1 + K2)
    b2 = K1 * L2 * (1 + nu2) / (K2 * L1 * (1 + nu1))
    return b1, b2


def beta_from_b(b1, b2):
    """Bifurcation parameter beta = -b1 (b2 + 1) [1/mm] (Sec. V-A)."""
    return -b1 * (b2 + 1.0)


def psi1_residual(psi1, alpha1, alpha2, l2, b1, b2):
    """Left minus right side of eq. (6); zero at an equilibrium [rad]."""
    return psi1 - alpha1 - l2 * b1 * np.sin(alpha2 + b2 * alpha1 - (1 + b2) * psi1)


def psi2_from_psi1(psi1, alpha1, alpha2, b2):
    """psi2 = b2 (alpha1 - psi1) + alpha2, the sum of the two rows of eq. (5)."""
    return b2 * (alpha1 - psi1) + alpha2


def critical_overlap(beta):
    """Curved overlap below which no snap occurs, l2 = -1/beta [mm] (Sec. VI-C).

    >>> round(float(critical_overlap(-44.91e-3)), 1)   # the paper: 22.3 mm
    22.3
    """
    return -1.0 / np.asarray(beta)


def snap_relative_angle(l2, beta):
    """Relative input rotation alpha2 - alpha1 at which the wound-up branch ends [rad].

    The corrected eq. (11): sqrt((l2 beta)^2 - 1) + arccos(1/(l2 beta)); NaN
    where l2 |beta| < 1 (no snap). Rotating the other way, the branch ends at
    2 pi minus this (the return snap).

    >>> round(float(np.degrees(snap_relative_angle(82.3, -44.91e-3))), 1)
    309.6
    """
    x = np.asarray(l2) * np.asarray(beta)  # complex values pass through (complex-step derivatives)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.sqrt(x**2 - 1.0) + np.arccos(1.0 / x)
    return np.where(np.abs(np.real(x)) >= 1.0, out, np.nan)


def snap_tube_angles(l2, beta, b1, alpha1=0.0):
    """psi1 and psi2 just before the snap, eqs. (9) and (10) [rad]."""
    x = np.asarray(l2, dtype=float) * beta
    delta = np.arccos(1.0 / x)
    psi1 = alpha1 + l2 * b1 * np.sqrt(1.0 - 1.0 / x**2)
    return psi1, psi1 + delta
