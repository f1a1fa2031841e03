"""The reachable joint space of a tube set (translations only; rotations are free).

Rules, for tubes numbered from the outermost (docs/conventions.md):

1. ``rho_i >= 0``: a pre-shaped section cannot start inside the actuation
   unit (behind the base-frame origin, where the tube is held straight);
2. ``rho_i <= L_i``: the actuator, a distance L_i behind the first
   transition point, stays behind the base-frame origin;
3. ``rho_{i+1} - L_{i+1} <= rho_i - L_i``: an inner tube's actuator sits
   behind the actuator of the tube around it;
4. ``rho_{i+1} + d_{i+1} >= rho_i + d_i``: an inner tube reaches at least to
   the distal end of the tube around it (d = pre-shaped length).

Every rule is a linear inequality in rho, so the reachable set is convex and a
straight line between two reachable configurations stays reachable.
"""

from __future__ import annotations

import numpy as np

from .tubes import TubeSet


def in_joint_space(L: np.ndarray, d: np.ndarray, rho: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Whether each of many configurations rho (S, n) [mm] keeps every rule, for transmission lengths L and
    pre-shaped lengths d (n,) or (S, n) [mm]: ``joint_space_violations`` (which says why) for a batch.

    >>> bool(in_joint_space(np.array([100.0]), np.array([50.0]), np.array([[-1.0]]))[0])
    False
    """
    rho = np.atleast_2d(np.asarray(rho, dtype=float))
    ok = np.all((rho >= -tol) & (rho <= L + tol), axis=-1)
    back = rho - L
    end = rho + d
    ok &= np.all(back[..., 1:] <= back[..., :-1] + tol, axis=-1)
    ok &= np.all(end[..., 1:] >= end[..., :-1] - tol, axis=-1)
    return ok


def joint_space_violations(tubes: TubeSet, rho: np.ndarray, tol: float = 1e-9) -> list[tuple[int, str]]:
    """Rules of the module docstring broken at ``rho`` (n,) [mm]: (0-based tube index, reason).

    >>> from cannula_cli.core.tubes import Tube, TubeSet
    >>> t = Tube(2.0, 1.0, 5e4, 2e4, 100.0, (50.0,), (0.01,))
    >>> joint_space_violations(TubeSet((t,)), [-1.0])
    [(0, 'rho -1 mm is below 0: its pre-shaped section would start inside the actuation unit')]
    """
    rho = np.asarray(rho, dtype=float)
    problems = []
    L = np.array([t.L for t in tubes.tubes])
    d = tubes.preshaped_lengths
    for i in range(tubes.n):
        if rho[i] < -tol:
            problems.append((i, f"rho {rho[i]:g} mm is below 0: its pre-shaped section would start inside the actuation unit"))
        if rho[i] > L[i] + tol:
            problems.append((i, f"rho {rho[i]:g} mm exceeds its transmission length {L[i]:g} mm: the actuator would pass the base"))
    for i in range(tubes.n - 1):
        if rho[i + 1] - L[i + 1] > rho[i] - L[i] + tol:
            problems.append((i + 1, (
                f"its actuator at {rho[i + 1] - L[i + 1]:g} mm would be ahead of tube {i + 1}'s actuator at "
                f"{rho[i] - L[i]:g} mm (rho_{i + 2} - L_{i + 2} must be <= rho_{i + 1} - L_{i + 1})"
            )))
        if rho[i + 1] + d[i + 1] < rho[i] + d[i] - tol:
            problems.append((i + 1, (
                f"its distal end at {rho[i + 1] + d[i + 1]:g} mm would be inside tube {i + 1}, which ends at "
                f"{rho[i] + d[i]:g} mm"
            )))
    return problems
