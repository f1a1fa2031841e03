"""Distributed torsion and external loads: the concentric-tube Cosserat rod model.

After Rucker and Webster 2010 ("Equilibrium conformations of concentric-tube
continuum robots"), Dupont et al. 2010 and Rucker, Jones and Webster 2010
("A geometrically exact model for externally loaded concentric-tube
continuum robots"), written in the paper's own quantities and checked against
them (``tests/core/test_cosserat.py``).

Glossary (core units, mm, N, rad; arc length s from the base-frame origin):

``theta_i(s)``  angle of tube i about the backbone, measured in a torsion-free
                (Bishop) backbone frame, so tube i's twist rate is theta_i'
``tau_i(s)``    torque carried by tube i about the backbone, GJ_i theta_i' [N mm]
``w``           backbone bending curvature (angular velocity about x, y) [1/mm]
``w_i*``        tube i's precurvature in the backbone frame,
                k_i (-sin theta_i, cos theta_i) (docs/conventions.md: (0, k, 0) at 0)
``K_i``         bending stiffness E_i I_i; ``K_total`` = sum of K_i over the tubes present
``n, m``        internal force [N] and moment [N mm] of the whole cross-section,
                in the base frame

Equations (per unit arc length):

    w       = (m_body + sum_i K_i w_i*) / K_total     bending, moments balanced
    tau_i'  = K_i (w x w_i*)_z                         each tube's torsional balance
    theta_i' = tau_i / GJ_i(s)
    p' = R e3,   R' = R [w]x,   n' = -f,   m' = -p' x n

Unloaded, w = sum_j K_j w_j* / K_total and the torque law becomes
tau_i' = sum_j a_ij sin(theta_i - theta_j) with a_ij = K_i K_j k_i k_j / K_total: the
gradient of eq. (3)'s bending energy per unit length, so the model is eq. (3)
with the twist spread along every tube instead of lumped in its transmission.

Boundary conditions: tube i's actuator, at s = rho_i - L_i, turns it to
alpha_i; its transmission up to s = 0 is straight and unloaded, so
theta_i(0) = alpha_i + tau_i(0) (L_i - rho_i) / GJ_i (the torsional spring of
eq. (3)). Every distal end is free of torque, tau_i(end_i) = 0 (the innermost
tube's carries the tip moment's axial part); the tip carries the tip force and
moment; the base is clamped (p = 0, R = I). The boundary-value problem is
solved by shooting on tau_i(0) (and n(0), m(0) under load), Newton with a
finite-difference Jacobian whose columns are integrated as one batch (fixed-step
RK4, links split into equal sub-steps).

Each tube's ``curved_torsion_scale`` (a ``Tube`` field) multiplies GJ_i beyond
rho_i (the pre-shaped part): very large, the tubes are rigid in torsion there
and the transmission model returns, the transmissions keeping their springs
c_i = G_i J_i / L_i of eq. (3); the rigid and transmission models are solved as
those limits when loads call for the rod model (``rod_problem_for``).

The package: ``equations`` (state layout, mesh, integrator), ``shooting``
(one configuration's boundary-value problem and its backbone), ``branches``
(the rod model on a path, by the one continuation engine).
"""

from ..loads import NO_LOADS, Loads
from .branches import RodBranches, RodPath, follow_rod_path, load_compiled_kernels, rod_problem_for
from .equations import DEFAULT_STEP_MM, Mesh, State, StateLayout, build_mesh, integrate
from .shooting import (DistributedSolution, RodProblem, RodShape, backbone_frames, lumped_guess, positions_at, rod_shape, rotations_at,
                       chord_step, shooting_jacobian, smallest_stability_eigenvalue, solve_rod, stability_matrix)

__all__ = [
    "NO_LOADS", "Loads", "RodBranches", "RodPath", "follow_rod_path", "rod_problem_for", "DEFAULT_STEP_MM", "Mesh",
    "State", "StateLayout", "build_mesh", "integrate", "DistributedSolution", "RodProblem", "RodShape", "lumped_guess",
    "backbone_frames", "load_compiled_kernels", "positions_at", "rod_shape", "rotations_at", "smallest_stability_eigenvalue", "solve_rod",
    "stability_matrix", "chord_step", "shooting_jacobian",
]
