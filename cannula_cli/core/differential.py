"""Differential kinematics: the tip pose's Jacobian with respect to the joints, and how far a configuration is from a snap.

Joint order everywhere: rho_1..rho_n [mm] then alpha_1..alpha_n [rad]. A
Jacobian (6, 2n) has the tip position's derivatives in rows 0-2 [mm per mm,
mm per rad] and the spatial angular velocity of the tip frame (the innermost tube's material frame, so a
turn of that tube shows as a roll about the tangent) in rows 3-5
(dR R^T = [omega]x) [rad per mm, rad per rad].

Transmission model (eq. 3), by implicit differentiation of the equilibrium:
the gradient g(psi; rho, alpha) of eq. (3) stays zero, so

    H dpsi = -(dg/dalpha) dalpha - (dg/drho) drho,    dg/dalpha = -diag(c),

with H the Hessian of eq. (3); dg/drho (the couplings move with the link
lengths) and the partial derivatives of eq. (4)'s tip pose in rho and psi
are central differences of closed forms, no equilibrium solved. Rigid model:
psi = alpha. Rod model: central differences of the shooting solution,
each warm-started from the solved one (Newton converges in two or three
iterations).

Stability margin: the smallest eigenvalue of H [N mm] (zero at a fold,
eq. 8), and the rotation [rad] each tube can turn, either way, with the
others held, before its branch ends (``fold_distances``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .energy import energy_gradient_and_hessian
from .equilibrium import branch_states, coupling_at, follow_paths, smallest_eigenvalue, solve_small
from .kinematics import marker_frames, marker_tubes, tip_and_ends
from .links import links_from_translations
from .loads import NO_LOADS, Loads
from .tubes import TubeSet

KINEMATIC_STEP = 1e-6  # mm and rad: central differences of closed forms, error ~1e-12 relative
ROD_STEP = 1e-5  # the rod model's shooting tolerance is 1e-10: a step this size keeps its noise below 1e-5 relative
FOLD_SEARCH_RAD = 2.0 * np.pi  # a branch that survives a whole turn either way has no fold near
FOLD_SEARCH_STEP_RAD = np.radians(5.0)  # continuation step of the search; bisection locates the fold to 0.003 deg


SNAP_MARGIN_DEG = 5.0  # the least rotation of any one tube from a planned configuration to a fold


def tip_poses(tubes: TubeSet, rho: np.ndarray, psi: np.ndarray, marker: tuple | None = None) -> np.ndarray:
    """Tip poses (..., 4, 4) of eq. (4) at translations and tube angles (..., n); with ``marker`` = (tube, s_mm),
    the frame of that marker instead (a tube's distal end, tube 0-based, or arc length s_mm with tube None)."""
    rho = np.asarray(rho, dtype=float)
    psi = np.asarray(psi, dtype=float)
    if marker is not None:
        lead, n = rho.shape[:-1], tubes.n
        flat_rho, flat_psi = rho.reshape(-1, n), psi.reshape(-1, n)
        count = len(flat_rho)
        tube = np.full(count, -1 if marker[0] is None else marker[0])
        arc = np.full(count, np.nan if marker[1] is None else marker[1])
        return marker_frames(tubes, flat_rho, flat_psi, tube, arc).reshape(lead + (4, 4))
    T, _ = tip_and_ends(tubes, links_from_translations(tubes, rho), psi, rho)
    return T


def pose_derivative(T_plus: np.ndarray, T_minus: np.ndarray, T: np.ndarray, h: float) -> np.ndarray:
    """(6, ...) position and spatial angular velocity rows from poses at +-h (..., 4, 4)."""
    dp = (T_plus[..., :3, 3] - T_minus[..., :3, 3]) / (2 * h)
    dR = (T_plus[..., :3, :3] - T_minus[..., :3, :3]) / (2 * h)
    W = dR @ np.swapaxes(T[..., :3, :3], -1, -2)
    omega = 0.5 * np.stack([W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]], -1)
    return np.moveaxis(np.concatenate([dp, omega], axis=-1), -1, 0)


def equilibrium_sensitivity(tubes: TubeSet, rho, alpha, psi) -> tuple[np.ndarray, np.ndarray]:
    """d psi / d (rho, alpha), shape (..., n, 2n), at solved equilibria of eq. (3) (..., n), and H's smallest
    eigenvalue (...) [N mm]."""
    rho, alpha, psi = (np.asarray(v, dtype=float) for v in (rho, alpha, psi))
    lead, n = rho.shape[:-1], tubes.n
    rho, alpha, psi = (v.reshape(-1, n) for v in (rho, alpha, psi))
    S, h = len(rho), KINEMATIC_STEP
    _, H = energy_gradient_and_hessian(psi, alpha, coupling_at(tubes, rho))
    steps = np.concatenate([np.eye(n), -np.eye(n)]) * h
    g, _ = energy_gradient_and_hessian(np.repeat(psi, 2 * n, axis=0), np.repeat(alpha, 2 * n, axis=0),
                                       coupling_at(tubes, (rho[:, None, :] + steps).reshape(-1, n)))
    g = g.reshape(S, 2 * n, n)
    dg_drho = np.swapaxes(g[:, :n] - g[:, n:], -1, -2) / (2 * h)  # (S, n, n): column j is d g / d rho_j
    dg_dalpha = -np.broadcast_to(np.diag(np.broadcast_to(tubes.c, (n,))), (S, n, n))
    rhs = -np.concatenate([dg_drho, dg_dalpha], axis=-1)  # (S, n, 2n)
    dpsi = solve_small(np.repeat(H, 2 * n, axis=0), np.swapaxes(rhs, -1, -2).reshape(-1, n))
    dpsi = np.swapaxes(dpsi.reshape(S, 2 * n, n), -1, -2)
    return dpsi.reshape(lead + (n, 2 * n)), smallest_eigenvalue(H).reshape(lead)


def transmission_jacobian(tubes: TubeSet, rho, alpha, psi, marker: tuple | None = None) -> np.ndarray:
    """The tip pose's (or a marker's, ``tip_poses``) Jacobian (..., 6, 2n) under eq. (3) at solved equilibria (..., n)."""
    dpsi, _ = equilibrium_sensitivity(tubes, rho, alpha, psi)
    return _kinematic_jacobian(tubes, rho, psi, dpsi, marker)


def rigid_jacobian(tubes: TubeSet, rho, alpha, marker: tuple | None = None) -> np.ndarray:
    """The tip pose's (or a marker's) Jacobian (..., 6, 2n) of the torsionless model, psi = alpha."""
    n = tubes.n
    alpha = np.asarray(alpha, dtype=float)
    dpsi = np.broadcast_to(np.concatenate([np.zeros((n, n)), np.eye(n)], axis=1), alpha.shape[:-1] + (n, 2 * n))
    return _kinematic_jacobian(tubes, rho, alpha, dpsi, marker)


def _kinematic_jacobian(tubes: TubeSet, rho, psi, dpsi, marker: tuple | None = None) -> np.ndarray:
    """Chain rule: d T = dT/drho|psi drho + dT/dpsi dpsi, each partial by central differences in one batch."""
    rho, psi = np.asarray(rho, dtype=float), np.asarray(psi, dtype=float)
    lead, n = rho.shape[:-1], tubes.n
    rho, psi, dpsi = rho.reshape(-1, n), psi.reshape(-1, n), np.asarray(dpsi).reshape(-1, n, 2 * n)
    h = KINEMATIC_STEP
    eye = np.eye(n) * h
    still = np.zeros((2 * n, n))
    rho_steps = np.concatenate([eye, -eye, still, np.zeros((1, n))])  # (4n + 1, n)
    psi_steps = np.concatenate([still, eye, -eye, np.zeros((1, n))])
    S = len(rho)
    T = tip_poses(tubes, (rho[:, None, :] + rho_steps).reshape(-1, n),
                  (psi[:, None, :] + psi_steps).reshape(-1, n), marker).reshape(S, 4 * n + 1, 4, 4)
    here = T[:, -1:]
    d_rho = pose_derivative(T[:, :n], T[:, n:2 * n], here, h)  # (6, S, n)
    d_psi = pose_derivative(T[:, 2 * n:3 * n], T[:, 3 * n:4 * n], here, h)
    J = np.einsum("asi,sij->saj", d_psi, dpsi)
    J[:, :, :n] += np.moveaxis(d_rho, 0, 1)
    return J.reshape(lead + (6, 2 * n))


def _rod_pose(problem, alpha, x, marker: tuple | None) -> np.ndarray:
    from .cosserat import positions_at, rod_shape, rotations_at

    shape = rod_shape(problem, alpha, x, with_energy=False)
    if marker is None:
        return shape.T_tip
    s = shape.end_s[marker[0]] if marker[0] is not None else marker[1]
    carrier = marker_tubes(problem.tubes, np.asarray(problem.rho, dtype=float).reshape(1, -1),
                           [-1 if marker[0] is None else marker[0]], [s])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rotations_at(shape, [s], carrier)[0], positions_at(shape, [s])[0]
    return T


def rod_jacobian(tubes: TubeSet, rho, alpha, x, mechanics: str = "distributed", loads: Loads = NO_LOADS,
                 marker: tuple | None = None) -> np.ndarray:
    """The tip pose's (or a marker's) Jacobian (6, 2n) of the rod model at a solved configuration (shooting unknowns x)."""
    from .cosserat import rod_problem_for, solve_rod

    rho, alpha = np.asarray(rho, dtype=float), np.asarray(alpha, dtype=float)
    n = tubes.n
    h = ROD_STEP
    poses = []
    for j in range(2 * n):
        for sign in (1.0, -1.0):
            r, a = rho.copy(), alpha.copy()
            (r if j < n else a)[j % n] += sign * h
            problem = rod_problem_for(tubes, r, mechanics, loads)
            solution = solve_rod(problem, a, guess=x)
            poses.append(_rod_pose(problem, a, solution.x, marker))
    poses = np.array(poses).reshape(2 * n, 2, 4, 4)
    here = _rod_pose(rod_problem_for(tubes, rho, mechanics, loads), alpha, x, marker)
    return pose_derivative(poses[:, 0], poses[:, 1], here, h).reshape(6, 2 * n)


@dataclass(frozen=True)
class Manipulability:
    """Yoshikawa's measure sqrt(det(J J^T)) and the condition number of the position rows, joints in mm and deg."""

    manipulability: float
    condition_number: float


def position_manipulability(J: np.ndarray) -> Manipulability:
    """Of the position rows of a Jacobian (6, 2n) in internal units, with the rotation columns taken per degree."""
    n = J.shape[1] // 2
    Jp = J[:3].copy()
    Jp[:, n:] *= np.pi / 180.0
    s = np.linalg.svd(Jp, compute_uv=False)
    return Manipulability(float(np.prod(s)), float(s[0] / s[-1]) if s[-1] > 0 else float("inf"))


def fold_distances(tubes: TubeSet, rho, alpha, psi, step_rad: float = FOLD_SEARCH_STEP_RAD,
                   search_rad: float = FOLD_SEARCH_RAD) -> np.ndarray:
    """How far each tube can turn, the others held, before the branch the robot is on ends, (N, n, 2) [rad].

    For configurations (N, n) [mm, rad] at equilibria psi (N, n): [..., i, 0] turning tube i up, [..., i, 1]
    down; ``inf`` where no fold comes within ``search_rad``. Continuation from the robot's own equilibrium
    (eq. 3), all directions of all configurations in one batch.
    """
    rho, alpha, psi = (np.atleast_2d(np.asarray(v, dtype=float)) for v in (rho, alpha, psi))
    N, n = rho.shape
    directions = np.concatenate([np.eye(n), -np.eye(n)])  # (2n, n): up then down for each tube
    start_alpha = np.repeat(alpha, 2 * n, axis=0)
    end_alpha = start_alpha + np.tile(directions, (N, 1)) * search_rad
    rho_paths = np.repeat(rho, 2 * n, axis=0)
    _, snaps = branch_states(tubes, np.stack([rho_paths, rho_paths]), np.stack([start_alpha, end_alpha]),
                             np.repeat(psi, 2 * n, axis=0), max_step_rad=step_rad)
    distance = np.full(N * 2 * n, np.inf)
    for snap in snaps:
        distance[snap.path_index] = min(distance[snap.path_index], snap.fraction * search_rad)
    # path p = configuration * 2n + direction index (up for tube i at i, down at n + i)
    return distance.reshape(N, 2, n).transpose(0, 2, 1)


def translation_fold_distances(tubes: TubeSet, rho, alpha, psi, rho_bounds: np.ndarray) -> np.ndarray:
    """How far each tube can translate, the others held, before the branch the robot is on ends, (n, 2) [mm].

    For one configuration rho, alpha (n,) [mm, rad] at equilibrium psi (n,): [i, 0] moving tube i out (rho
    up), [i, 1] in; ``inf`` where no fold comes before the translation limit ``rho_bounds`` (n, 2) [mm] or
    the edge of the reachable joint space (``core.joints``). Continuation from the robot's own equilibrium
    (eq. 3), every direction in one batch. A snap on translation: a wound-up pair loses overlap until its
    snap angle (eq. 11) falls to the relative rotation it has.
    """
    from .joints import in_joint_space

    rho, alpha, psi = (np.asarray(v, dtype=float) for v in (rho, alpha, psi))
    n = tubes.n
    L = np.array([t.L for t in tubes.tubes])
    d = tubes.preshaped_lengths
    ends, lengths = [], []
    for i in range(n):
        for bound in (rho_bounds[i, 1], rho_bounds[i, 0]):
            end = rho.copy()
            end[i] = bound
            if not in_joint_space(L, d, end[None])[0]:
                # the joint space is convex: the farthest reachable point on the way, by bisection
                low, high = 0.0, 1.0
                for _ in range(40):
                    mid = 0.5 * (low + high)
                    low, high = (mid, high) if in_joint_space(L, d, (rho + mid * (end - rho))[None])[0] else (low, mid)
                end = rho + low * (end - rho)
            ends.append(end)
            lengths.append(abs(end[i] - rho[i]))
    ends = np.array(ends)
    starts = np.broadcast_to(rho, ends.shape)
    solution = follow_paths(tubes, np.stack([starts, ends]), np.broadcast_to(alpha, (2, 2 * n, n)),
                            psi_start=np.broadcast_to(psi, (2 * n, n)))
    distance = np.full(2 * n, np.inf)
    for snap in solution.snaps:
        if lengths[snap.path_index] > 0:
            distance[snap.path_index] = min(distance[snap.path_index], snap.fraction * lengths[snap.path_index])
    return distance.reshape(n, 2)


def rod_fold_distances(tubes: TubeSet, rho, alpha, x, mechanics: str = "distributed", loads: Loads = NO_LOADS,
                       step_rad: float = FOLD_SEARCH_STEP_RAD, search_rad: float = FOLD_SEARCH_RAD) -> np.ndarray:
    """``fold_distances`` for one configuration of the rod model (solved, shooting unknowns x): (n, 2) [rad].

    Each direction is followed a quarter of the search at a time and stops at its first fold. Without loads
    only relative angles matter (turning every tube alike turns the shape about z), so for two tubes turning
    tube 1 up is turning tube 2 down: half the directions are searched. The search steps are eq. (3)'s: on
    24 random configurations (2 and 3 tubes, with and without gravity) 5 deg steps gave 2 deg steps' fold
    distances to 0.01 deg but one, a fold 210 deg away found 0.57 deg nearer.
    """
    from .cosserat import follow_rod_path

    rho, alpha = np.asarray(rho, dtype=float), np.asarray(alpha, dtype=float)
    n = tubes.n
    out = np.full((n, 2), np.inf)
    pieces = 4
    symmetric = n == 2 and not loads.any
    for i in range(1 if symmetric else n):
        for d, sign in enumerate((1.0, -1.0)):
            here, state = alpha.copy(), np.asarray(x, dtype=float)
            for piece in range(pieces):
                end = here.copy()
                end[i] += sign * search_rad / pieces
                path = follow_rod_path(tubes, np.stack([rho, rho]), np.stack([here, end]), mechanics, loads,
                                       max_step_rad=step_rad, start_x=state, snap_energies=False)
                if path.snaps:
                    out[i, d] = (piece + path.snaps[0].fraction) * search_rad / pieces
                    break
                here, state = end, path.x[-1]
    if symmetric:
        out[1] = out[0, ::-1]
    return out


@dataclass(frozen=True)
class Stability:
    """How far a configuration is from a snap: the smallest eigenvalue of eq. (3)'s Hessian H [N mm] (transmission
    model) or of the rod model's stability operator (``cosserat.stability_matrix``, H in its stiff limit), and
    the fold distances (n, 2) [rad] of each tube turning up and down (``fold_distances``)."""

    hessian_min_eig_Nmm: float | None
    fold_rad: np.ndarray
    fold_mm: np.ndarray | None = None  # (n, 2) each tube's translation out and in to the next fold (eq. 3 only)
    rod_min_eig_Nmm: float | None = None  # the rod model's: positive on a stable branch, zero at a fold

    @property
    def margin_rad(self) -> float:
        """The smallest rotation of any one tube that ends the branch (inf: none within a turn)."""
        return float(np.min(self.fold_rad)) if self.fold_rad.size else float("inf")


def configuration_jacobian(fk, k: int, marker: tuple | None = None) -> np.ndarray:
    """The tip pose's (or a marker's, ``tip_poses``) Jacobian (6, 2n) at configuration k of a forward-kinematics
    result, under its own model."""
    c = fk.configurations[k]
    if c.shooting is not None:
        return rod_jacobian(fk.tubes, c.rho, c.alpha, c.shooting, fk.mechanics, fk.loads, marker)
    if fk.mechanics == "rigid":
        return rigid_jacobian(fk.tubes, c.rho, c.alpha, marker)
    return transmission_jacobian(fk.tubes, c.rho, c.alpha, c.theta, marker)


def configuration_stability(fk, k: int, rho_bounds: np.ndarray | None = None) -> Stability:
    """The stability margin at configuration k of a forward-kinematics result, under its own model; with
    ``rho_bounds`` (n, 2) [mm] also each tube's translation to the next fold (eq. 3)."""
    c = fk.configurations[k]
    n = len(c.rho)
    if c.shooting is not None:
        if fk.mechanics == "rigid":
            return Stability(None, np.full((n, 2), np.inf))
        from .cosserat import rod_problem_for, smallest_stability_eigenvalue, stability_matrix

        S = stability_matrix(rod_problem_for(fk.tubes, c.rho, fk.mechanics, fk.loads), c.alpha, c.shooting)
        return Stability(None, rod_fold_distances(fk.tubes, c.rho, c.alpha, c.shooting, fk.mechanics, fk.loads),
                         rod_min_eig_Nmm=smallest_stability_eigenvalue(S))
    if fk.mechanics == "rigid":  # no torsion: no branch ends (Sec. VI-E)
        return Stability(None, np.full((n, 2), np.inf))
    fold_mm = None if rho_bounds is None else translation_fold_distances(fk.tubes, c.rho, c.alpha, c.theta, rho_bounds)
    return Stability(float(c.hessian_min_eig), fold_distances(fk.tubes, c.rho, c.alpha, c.theta)[0], fold_mm)


def margins_and_snaps(fk) -> tuple[np.ndarray, list[dict]]:
    """Along a forward-kinematics path: each waypoint's snap margin [deg] (the smallest rotation of one tube, the
    others held, before its branch ends; inf: none within a turn), and each snap past the lead-in (the waypoint
    it happened after and how far along the segment from it, its joint values, the energy it released and the
    tip's jump)."""
    from .forward import snap_tip_jump

    margin = np.degrees([configuration_stability(fk, k).margin_rad for k in range(len(fk.configurations))])
    snaps = [{"after_waypoint": int(s.segment), "fraction": float(s.fraction), "alpha_deg": np.degrees(s.alpha).tolist(),
              "energy_released_mJ": float(s.energy_released), "tip_jump_mm": snap_tip_jump(fk.tubes, s)}
             for s in fk.snaps if not s.on_lead_in]
    return margin, snaps
