"""Inverse kinematics: joint values that put the tip at a target, and whether the robot gets there without snapping.

Damped least squares on the tip Jacobian (``core.differential``) from several
starts inside the joint limits: the configuration the robot is in (``start``)
and seeded random ones. Each iterate's equilibrium is warm-started from the
previous one, so a start follows one branch of eq. (3). The step is bounded
(``MAX_STEP_MM``, ``MAX_STEP_DEG``) and shortened until the new equilibrium is
a nearby stable one inside the reachable joint space.

Path dependence is the point: a solution is a joint vector and the branch
the iteration found it on, but the robot moved from ``start`` along a straight
joint path sits on the branch that path leads to. Each distinct solution is
therefore checked by following that path (``core.model.Cannula.forward_kinematics``):
``reachable`` (no snap, the tip at the target), ``through a snap`` (the path
snaps) or ``another branch`` (no snap, but the path ends on another
equilibrium, away from the target).

Joint units at this surface: mm and deg (commanded values; the robot's
calibrated offsets are applied inside).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.differential import fold_distances, rigid_jacobian, rod_jacobian, tip_poses, transmission_jacobian
from ..core.equilibrium import assess, coupling_at, follow_paths, newton_equilibria
from ..core.joints import joint_space_violations
from ..specs.design import Design
from .workspace import joint_bounds

TOLERANCE_MM = 0.01
DIRECTION_WEIGHT_MM = 20.0  # mm of position error that count as much as one radian of approach direction
MAX_STEP_MM = 5.0
MAX_STEP_DEG = 15.0
MAX_ITERATIONS = 60
STALL_ITERATIONS = 8
DISTINCT_MM = 0.05  # joint values closer than this (and DISTINCT_DEG) are one solution
DISTINCT_DEG = 0.5


@dataclass(frozen=True)
class IkSolution:
    rho_mm: np.ndarray  # (n,) commanded
    alpha_deg: np.ndarray
    tip_mm: np.ndarray  # where the tip is on the branch the solver found
    error_mm: float
    direction_error_deg: float | None
    margin_deg: float  # the smallest rotation of one tube to the next fold (inf: none within a turn)
    path: str  # reachable, through a snap, another branch (module docstring)
    path_tip_mm: np.ndarray  # where the straight path from the start leaves the tip
    path_snaps: int


@dataclass
class IkResult:
    target_mm: np.ndarray
    direction: np.ndarray | None
    start_rho_mm: np.ndarray
    start_alpha_deg: np.ndarray
    mechanics: str
    tolerance_mm: float
    solutions: list[IkSolution] = field(default_factory=list)  # distinct, reachable first, then by error
    nearest: IkSolution | None = None  # the best found when none reaches the target

    @property
    def reached(self) -> bool:
        return bool(self.solutions)

    @property
    def best(self) -> IkSolution | None:
        return self.solutions[0] if self.solutions else self.nearest


class _Branch:
    """One mechanics model seen by the solver: tip pose, Jacobian and the warm-started equilibrium at true joints."""

    def __init__(self, design: Design, mechanics: str):
        self.robot = design.robot
        self.home = design.joints.home  # where every start's path begins
        self.tubes = self.robot.tubes
        self.mechanics = mechanics
        self.rod = self.robot.with_mechanics(mechanics).needs_rod_model

    def true_joints(self, rho_mm, alpha_rad):
        rho, alpha = self.robot.joints(np.atleast_2d(rho_mm), np.atleast_2d(alpha_rad))
        return rho[0], alpha[0]

    def true_joints_many(self, q: np.ndarray):
        """True joints of many commanded configurations q (S, 2n), each on its own (no path: no backlash)."""
        n = self.tubes.n
        rho, alpha = self.robot.joints(q[None, :, :n], q[None, :, n:])
        return rho[0], alpha[0]

    def settle(self, rho, alpha, state):
        """The equilibrium at true joints (rho, alpha) warm-started from ``state``; None if it is not a nearby stable one."""
        if self.rod:
            from ..core.cosserat import rod_problem_for, solve_rod

            problem = rod_problem_for(self.tubes, rho, self.mechanics, self.robot.loads)
            solution = solve_rod(problem, alpha, guess=state, max_step=0.5)
            return solution.x if solution.converged else None
        if self.mechanics == "rigid":
            return alpha
        coupling = coupling_at(self.tubes, rho)
        psi, ok = newton_equilibria(state, alpha, coupling, max_iter=12)
        eq = assess(psi, alpha, coupling, ok)
        return psi if bool(eq.stable) and np.max(np.abs(psi - state)) < 0.5 else None

    def state_near(self, q: np.ndarray, psi: np.ndarray):
        """The rod model's solution at commanded joints q on the branch of eq. (3)'s tube angles psi (None if
        Newton does not converge there)."""
        from ..core.cosserat import lumped_guess, rod_problem_for, solve_rod

        n = self.tubes.n
        rho, alpha = self.true_joints(q[:n], q[n:])
        problem = rod_problem_for(self.tubes, rho, self.mechanics, self.robot.loads)
        solution = solve_rod(problem, alpha, guess=lumped_guess(problem, alpha, psi))
        return solution.x if solution.converged else None

    def pose(self, rho, alpha, state):
        """The tip pose (4, 4) at an equilibrium."""
        if self.rod:
            from ..core.cosserat import rod_problem_for, rod_shape

            return rod_shape(rod_problem_for(self.tubes, rho, self.mechanics, self.robot.loads), alpha, state,
                             with_energy=False).T_tip
        return tip_poses(self.tubes, rho, alpha if self.mechanics == "rigid" else state)

    def jacobian(self, rho, alpha, state):
        if self.rod:
            return rod_jacobian(self.tubes, rho, alpha, state, self.mechanics, self.robot.loads)
        if self.mechanics == "rigid":
            return rigid_jacobian(self.tubes, rho, alpha)
        return transmission_jacobian(self.tubes, rho, alpha, state)

    def start_states(self, q: np.ndarray) -> list:
        """Equilibria to start from at configurations q (S, 2n) [mm, rad] (commanded): the first, where the robot
        is, reached from home along its path; the others, random starts, the local minimum nearest psi = alpha
        (any stable branch will do to start on: the path check decides what the robot does)."""
        n = self.tubes.n
        home = np.concatenate([self.home.rho_mm, np.radians(self.home.alpha_deg)])
        first = self.robot.forward_kinematics(np.array([home[:n], q[0, :n]]), np.array([home[n:], q[0, n:]]), self.mechanics)
        c = first.configurations[-1]
        out = [c.shooting if c.shooting is not None else c.theta]
        if len(q) == 1:
            return out
        rho, alpha = self.robot.joints(q[1:, :n], q[1:, n:])
        if self.rod:
            from ..core.cosserat import rod_problem_for, solve_rod

            for r, a in zip(rho, alpha):
                out.append(solve_rod(rod_problem_for(self.tubes, r, self.mechanics, self.robot.loads), a).x)
            return out
        if self.mechanics == "rigid":
            return out + list(alpha)
        return out + list(_downhill_minima(self.tubes, rho, alpha))


def _downhill_minima(tubes, rho: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Eq. (3)'s local minima (S, n) downhill of psi = alpha at joints (S, n): any stable branch will do to
    start a descent on. Compiled, as a snap's fall is, and polished by Newton."""
    from ..core.compiled_transmission import fallen_and_polished, pack_tubes

    return fallen_and_polished(pack_tubes(tubes), rho, alpha, alpha)


def _residual(T, target, direction):
    e = target - T[:3, 3]
    if direction is None:
        return e
    return np.concatenate([e, DIRECTION_WEIGHT_MM * (direction - T[:3, 2])])


def _residual_jacobian(T, J, direction):
    if direction is None:
        return J[:3]
    z = T[:3, 2]
    skew = np.array([[0.0, -z[2], z[1]], [z[2], 0.0, -z[0]], [-z[1], z[0], 0.0]])
    return np.vstack([J[:3], DIRECTION_WEIGHT_MM * (-skew @ J[3:])])  # dz/dq = omega x z


def _descend(branch: _Branch, q0, state, target, direction, bounds_low, bounds_high, tolerance_mm):
    """Levenberg-Marquardt from commanded joints q0 = (rho [mm], alpha [rad]) with equilibrium ``state``.

    Joints at a bound that the step pushes outward, and joints whose limits are equal (fixed), are held.
    """
    n = branch.tubes.n
    q = np.clip(q0.copy(), bounds_low, bounds_high)
    limit = np.concatenate([np.full(n, MAX_STEP_MM), np.full(n, np.radians(MAX_STEP_DEG))])
    scale = np.concatenate([np.ones(n), np.full(n, 10.0)])  # a radian of rotation weighs as 10 mm of travel
    free = bounds_high > bounds_low + 1e-12
    damping = 1e-3
    rho, alpha = branch.true_joints(q[:n], q[n:])
    T, J = branch.pose(rho, alpha, state), branch.jacobian(rho, alpha, state)
    e = _residual(T, target, direction)
    history = [float(np.linalg.norm(e))]
    for iteration in range(MAX_ITERATIONS):
        position_done = np.linalg.norm(e[:3]) < 0.1 * tolerance_mm
        if position_done and (direction is None or np.linalg.norm(e[3:]) < 1e-4 * DIRECTION_WEIGHT_MM):
            break
        if iteration >= STALL_ITERATIONS and history[-1] > 0.99 * history[-1 - STALL_ITERATIONS]:
            break  # as descend_compiled: no progress worth the solves
        A = _residual_jacobian(T, J, direction) / scale
        gradient = A.T @ e
        active = free & ~((q <= bounds_low + 1e-12) & (gradient < 0)) & ~((q >= bounds_high - 1e-12) & (gradient > 0))
        if not active.any():
            break
        Aa = A[:, active]
        N = Aa.T @ Aa
        step = np.zeros_like(q)
        step[active] = np.linalg.solve(N + damping * (np.diag(np.diag(N)) + 1e-9 * np.trace(N) * np.eye(len(N))),
                                       gradient[active]) / scale[active]
        step *= min(1.0, np.min(limit / np.maximum(np.abs(step), 1e-300)))
        trial = np.clip(q + step, bounds_low, bounds_high)
        rho_t, alpha_t = branch.true_joints(trial[:n], trial[n:])
        accepted = False
        if not joint_space_violations(branch.tubes, rho_t):
            settled = branch.settle(rho_t, alpha_t, state)
            if settled is not None:
                T_t = branch.pose(rho_t, alpha_t, settled)
                e_t = _residual(T_t, target, direction)
                if e_t @ e_t < e @ e:  # the Jacobian only where the step is taken
                    J_t = branch.jacobian(rho_t, alpha_t, settled)
                    q, state, T, J, e, accepted = trial, settled, T_t, J_t, e_t, True
        damping = damping * 0.2 if accepted else damping * 10.0
        history.append(float(np.linalg.norm(e)))
        if damping > 1e8:
            break
    return q, state, T


def _damped_step(A, e, q, damping, bounds_low, bounds_high, free, scale, limit) -> np.ndarray:
    """One Levenberg-Marquardt trial for K problems at once: the residuals' Jacobian A (K, m, 2n) in scaled joint
    units, residuals e (K, m), joints q (K, 2n), damping (K,). Joints at a bound the step pushes outward, and fixed
    joints, are held; the step is bounded by ``limit`` per joint and clipped to the bounds."""
    size = q.shape[1]
    gradient = np.einsum("kmi,km->ki", A, e)
    active = free & ~((q <= bounds_low + 1e-12) & (gradient < 0)) & ~((q >= bounds_high - 1e-12) & (gradient > 0))
    N = np.einsum("kmi,kmj->kij", A, A)
    diag = np.einsum("kii->ki", N)
    M = N + (damping[:, None, None] * (np.einsum("ki,ij->kij", diag, np.eye(size))
                                       + 1e-9 * np.trace(N, axis1=1, axis2=2)[:, None, None] * np.eye(size)))
    mask = active[:, :, None] & active[:, None, :]
    M = np.where(mask, M, 0.0) + np.einsum("ki,ij->kij", (~active).astype(float), np.eye(size))
    step = np.linalg.solve(M, np.where(active, gradient, 0.0)[..., None])[..., 0] / scale
    step *= np.minimum(1.0, np.min(limit / np.maximum(np.abs(step), 1e-300), axis=1))[:, None]
    return np.clip(q + step, bounds_low, bounds_high)


def descend_compiled(tube_sets, rows, q0, psi0, targets, directions, bounds_low, bounds_high, tolerance_mm: float,
                     true_joints=None, max_iterations: int = MAX_ITERATIONS):
    """``_descend_together``'s Levenberg-Marquardt for eq. (3), every problem in one compiled batch
    (``core.compiled_transmission``): problem k has tube set ``tube_sets[rows[k]]``, commanded joints q0[k]
    (rho [mm], alpha [rad]) on the branch of equilibrium psi0[k], target point targets[k] [mm] and approach
    direction directions[k] (NaN: none). ``true_joints(rho, alpha)`` maps commanded joints (S, n) to the
    robot's (default: the same). The residual's Jacobian is taken by forward differences of warm solves;
    a step is accepted when it lands on a nearby stable minimum inside the reachable joint space and lowers
    the error. Returns joints, tube angles and tip poses (S, 4, 4).
    """
    from ..core.compiled_transmission import pack_tubes, tip_poses as compiled_tip_poses, warm_steps
    from ..core.joints import in_joint_space

    packed = pack_tubes(list(tube_sets))
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    n = tube_sets[0].n
    L = np.array([[t.L for t in ts.tubes] for ts in tube_sets])[rows]
    d = np.array([ts.preshaped_lengths for ts in tube_sets])[rows]
    q = np.clip(np.array(q0, dtype=float), bounds_low, bounds_high)
    psi = np.array(psi0, dtype=float)
    S = len(q)
    targets = np.asarray(targets, dtype=float)
    directions = np.asarray(directions, dtype=float)
    pointed = np.all(np.isfinite(directions), axis=1)
    unit = np.where(pointed[:, None], directions / np.linalg.norm(np.where(pointed[:, None], directions, 1.0), axis=1)[:, None], 0.0)
    true_joints = true_joints or (lambda rho, alpha: (rho, alpha))
    limit = np.concatenate([np.full(n, MAX_STEP_MM), np.full(n, np.radians(MAX_STEP_DEG))])
    scale = np.concatenate([np.ones(n), np.full(n, 10.0)])
    free = bounds_high > bounds_low + 1e-12
    step_size = 1e-6

    def residuals_of(T, which):
        e = targets[which] - T[:, :3, 3]
        d_part = DIRECTION_WEIGHT_MM * (unit[which] - T[:, :3, 2]) * pointed[which, None]
        return np.concatenate([e, d_part], axis=1)

    def residuals(T):
        return residuals_of(T, index)

    def solve(qs, psis, copies=1):
        """Warm solves at commanded joints qs (``copies`` stacked batches of the running problems)."""
        which = np.tile(index, copies)
        rho, alpha = true_joints(qs[:, :n], qs[:, n:])
        new_psi, ok = warm_steps(packed, rho, alpha, psis, 12, tube_set=rows[which])
        ok &= np.max(np.abs(new_psi - psis), axis=1) < 0.5
        ok &= in_joint_space(L[which], d[which], rho)
        return new_psi, ok, compiled_tip_poses(packed, rho, new_psi, tube_set=rows[which])

    index = np.arange(S)
    settled, ok, T = solve(q, psi)  # each start's equilibrium on the branch of psi0 (psi0 itself if it is one)
    psi = np.where(ok[:, None], settled, psi)
    if not ok.all():
        rho, alpha = true_joints(q[~ok, :n], q[~ok, n:])
        T[~ok] = compiled_tip_poses(packed, rho, psi[~ok], tube_set=rows[~ok])
    e = residuals(T)
    damping = np.full(S, 1e-3)
    running = np.ones(S, dtype=bool)
    history = [np.linalg.norm(e, axis=1)]
    for iteration in range(max_iterations):
        position_done = np.linalg.norm(e[:, :3], axis=1) < 0.1 * tolerance_mm
        direction_done = ~pointed | (np.linalg.norm(e[:, 3:], axis=1) < 1e-4 * DIRECTION_WEIGHT_MM)
        running &= ~(position_done & direction_done) & (damping <= 1e8)
        if iteration >= STALL_ITERATIONS:
            running &= ~(history[-1] > 0.99 * history[-1 - STALL_ITERATIONS])
        if not running.any():
            break
        index = np.flatnonzero(running)
        qk, ek = q[index], e[index]
        K = len(index)
        nudged = np.tile(qk, (2 * n, 1))
        h = np.empty((2 * n, K))
        for j in range(2 * n):  # every joint's nudge of every running problem in one batch
            h[j] = np.where(qk[:, j] + step_size <= bounds_high[j], step_size, -step_size)
            nudged[j * K:(j + 1) * K, j] += h[j]
        _, _, T_nudged = solve(nudged, np.tile(psi[index], (2 * n, 1)), copies=2 * n)
        e_nudged = residuals_of(T_nudged, np.tile(index, 2 * n)).reshape(2 * n, K, 6)
        # d(tip)/dq, the sign of _residual_jacobian: the residual is target - tip
        A = -np.transpose((e_nudged - ek[None]) / h[:, :, None], (1, 2, 0)) / scale
        trial = _damped_step(A, ek, qk, damping[index], bounds_low, bounds_high, free, scale, limit)
        settled, valid, T_t = solve(trial, psi[index])
        e_t = residuals(T_t)
        better = valid & (np.sum(e_t**2, axis=1) < np.sum(ek**2, axis=1))
        chosen = index[better]
        q[chosen], psi[chosen], T[chosen], e[chosen] = trial[better], settled[better], T_t[better], e_t[better]
        damping[index] = np.where(better, damping[index] * 0.2, damping[index] * 10.0)
        history.append(np.linalg.norm(e, axis=1))
    return q, psi, T


def _descend_together(branch: _Branch, q0, states, target, direction, bounds_low, bounds_high, tolerance_mm):
    """``_descend`` for every start at once (eq. 3 and the rigid model): one batched solve per iteration.

    q0 (S, 2n) commanded joints [mm, rad], states (S, n) their equilibria. Returns q, states, tip poses (S, 4, 4).
    """
    n = branch.tubes.n
    q = np.clip(np.array(q0, dtype=float), bounds_low, bounds_high)
    psi = np.array(states, dtype=float)
    S = len(q)
    limit = np.concatenate([np.full(n, MAX_STEP_MM), np.full(n, np.radians(MAX_STEP_DEG))])
    scale = np.concatenate([np.ones(n), np.full(n, 10.0)])
    free = bounds_high > bounds_low + 1e-12
    damping = np.full(S, 1e-3)
    running = np.ones(S, dtype=bool)

    def evaluate(qs, psis):
        rho, alpha = branch.true_joints_many(qs)
        if branch.mechanics == "rigid":
            return tip_poses(branch.tubes, rho, alpha), rigid_jacobian(branch.tubes, rho, alpha)
        return tip_poses(branch.tubes, rho, psis), transmission_jacobian(branch.tubes, rho, alpha, psis)

    def residuals(T):
        return np.array([_residual(T[k], target, direction) for k in range(len(T))])

    T, J = evaluate(q, psi)
    e = residuals(T)
    history = [np.linalg.norm(e, axis=1)]
    for iteration in range(MAX_ITERATIONS):
        position_done = np.linalg.norm(e[:, :3], axis=1) < 0.1 * tolerance_mm
        direction_done = np.ones(S, dtype=bool) if direction is None else np.linalg.norm(e[:, 3:], axis=1) < 1e-4 * DIRECTION_WEIGHT_MM
        running &= ~(position_done & direction_done) & (damping <= 1e8)
        if iteration >= STALL_ITERATIONS:
            # a start whose error fell by under 1 % over the last iterations has stalled (at a limit, far away)
            stalled = history[-1] > 0.99 * history[-1 - STALL_ITERATIONS]
            running &= ~stalled
        if not running.any():
            break
        idx = np.flatnonzero(running)
        A = np.array([_residual_jacobian(T[k], J[k], direction) for k in idx]) / scale
        qk = q[idx]
        trial = _damped_step(A, e[idx], qk, damping[idx], bounds_low, bounds_high, free, scale, limit)
        rho_t, alpha_t = branch.true_joints_many(trial)
        valid = np.array([not joint_space_violations(branch.tubes, r) for r in rho_t])
        if branch.mechanics == "rigid":
            settled = alpha_t
        else:
            coupling = coupling_at(branch.tubes, rho_t)
            settled, converged = newton_equilibria(psi[idx], alpha_t, coupling, max_iter=12)
            eq = assess(settled, alpha_t, coupling, converged)
            valid &= np.asarray(eq.stable) & (np.max(np.abs(settled - psi[idx]), axis=1) < 0.5)
        T_t, J_t = evaluate(trial, settled)
        e_t = residuals(T_t)
        better = valid & (np.sum(e_t**2, axis=1) < np.sum(e[idx] ** 2, axis=1))
        chosen = idx[better]
        q[chosen], psi[chosen], T[chosen], J[chosen], e[chosen] = trial[better], settled[better], T_t[better], J_t[better], e_t[better]
        damping[idx] = np.where(better, damping[idx] * 0.2, damping[idx] * 10.0)
        history.append(np.linalg.norm(e, axis=1))
    return q, psi, T


def solve_ik(design: Design, target_mm, direction=None, start: tuple | None = None, mechanics: str | None = None,
             starts: int = 8, seed: int = 0, tolerance_mm: float = TOLERANCE_MM) -> IkResult:
    """Joint values that put the tip at ``target_mm`` (base frame), optionally pointing along ``direction``.

    ``start`` = (rho_mm, alpha_deg) of the configuration the robot is in
    (default: home); ``starts`` further random starts inside the joint limits.
    """
    mechanics = mechanics or design.robot.mechanics
    branch = _Branch(design, mechanics)
    n = branch.tubes.n
    target = np.asarray(target_mm, dtype=float)
    unit = None if direction is None else np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    start_rho, start_alpha = (np.array(v, dtype=float) for v in (start or (design.joints.home.rho_mm, design.joints.home.alpha_deg)))
    rho_bounds, alpha_bounds = joint_bounds(design)
    low = np.concatenate([rho_bounds[:, 0], np.radians(alpha_bounds[:, 0])])
    high = np.concatenate([rho_bounds[:, 1], np.radians(alpha_bounds[:, 1])])
    rng = np.random.default_rng(seed)
    candidates = [np.concatenate([start_rho, np.radians(start_alpha)])]
    for _ in range(starts):
        for _ in range(20):
            q = rng.uniform(low, high)
            if not joint_space_violations(branch.tubes, branch.true_joints(q[:n], q[n:])[0]):
                candidates.append(q)
                break
    found = []
    if branch.rod:
        # the rod model descends from eq. (3)'s distinct solutions (every start solved by the compiled eq. 3
        # first): one rod descent costs what the whole eq. (3) batch does. Which start a solution came from does
        # not matter: every one is checked along the path from the start
        seeds = _eq3_seeds(branch, np.array(candidates), target, unit, low, high)
        if seeds:
            starts_q, states = [q for q, _ in seeds], [branch.state_near(q, psi) for q, psi in seeds]
        else:  # eq. (3) comes nowhere near: the rod model from the start itself
            starts_q, states = candidates[:1], branch.start_states(np.array(candidates[:1]))
        for q0, state in zip(starts_q, states):
            if state is None:
                continue
            q, state, T = _descend(branch, q0, state, target, unit, low, high, tolerance_mm)
            found.append((float(np.linalg.norm(T[:3, 3] - target)), q, state, T))
    else:
        states = branch.start_states(np.array(candidates))
        if branch.mechanics == "rigid":
            qs, psis, Ts = _descend_together(branch, np.array(candidates), np.array(states), target, unit, low, high,
                                             tolerance_mm)
        else:
            S = len(candidates)
            qs, psis, Ts = descend_compiled(
                [branch.tubes], np.zeros(S, dtype=np.int64), np.array(candidates), np.array(states), np.tile(target, (S, 1)),
                np.tile(np.full(3, np.nan) if unit is None else unit, (S, 1)), low, high, tolerance_mm,
                lambda rho, alpha: branch.true_joints_many(np.concatenate([rho, alpha], axis=1)))
        found = [(float(np.linalg.norm(T[:3, 3] - target)), q, state, T) for q, state, T in zip(qs, psis, Ts)]
    found.sort(key=lambda item: item[0])
    distinct = []
    for error, q, state, T in found:
        if any(np.all(np.abs(q[:n] - d[1][:n]) < DISTINCT_MM) and np.all(np.abs(np.degrees(q[n:] - d[1][n:])) < DISTINCT_DEG)
               for d in distinct):
            continue
        distinct.append((error, q, state, T))
    result = IkResult(target, unit, start_rho, start_alpha, mechanics, tolerance_mm)
    reached = [item for item in distinct if item[0] <= tolerance_mm]
    checked = _checked(design, branch, start_rho, start_alpha, reached or distinct[:1], target, unit, tolerance_mm)
    order = {"reachable": 0, "through a snap": 1, "another branch": 2}
    if reached:
        result.solutions = sorted(checked, key=lambda s: (order[s.path], s.error_mm))
    else:
        result.nearest = checked[0]
    return result


def _margin_key(rho, alpha, x, loaded: bool) -> bytes:
    """Rod-model configurations with one snap margin share a key: a whole turn of a tube apart, and unloaded
    also turned alike (only relative angles matter) or, for two tubes, mirrored (relative angle and torques
    negated: each tube curves in one plane, so the mirror image is a solution with up and down swapped, and
    the smallest fold distance is the same; test in tests/core/test_differential.py)."""
    angles = np.mod(alpha - (0.0 if loaded else alpha[0]), 2 * np.pi)
    x = np.asarray(x, dtype=float)
    if not loaded and len(alpha) == 2 and angles[1] > np.pi:
        angles, x = np.array([0.0, 2 * np.pi - angles[1]]), -x
    return np.round(np.concatenate([rho, angles, x]), 6).tobytes()


EQ3_SEED_MM = 2.0  # eq. (3) solutions within this of the target seed the rod model (its tip differs by a few mm)


def _eq3_seeds(branch: _Branch, candidates: np.ndarray, target, unit, low, high) -> list[tuple[np.ndarray, np.ndarray]]:
    """(joints, eq. 3 tube angles) of the distinct solutions eq. (3) finds from every start, its loads left out:
    starts for the rod model's descent on the same branches."""
    n = branch.tubes.n
    rho, alpha = branch.true_joints_many(candidates)
    psi0 = _downhill_minima(branch.tubes, rho, alpha)
    S = len(candidates)
    qs, psis, Ts = descend_compiled(
        [branch.tubes], np.zeros(S, dtype=np.int64), candidates, psi0, np.tile(target, (S, 1)),
        np.tile(np.full(3, np.nan) if unit is None else unit, (S, 1)), low, high, TOLERANCE_MM,
        lambda r, a: branch.true_joints_many(np.concatenate([r, a], axis=1)))
    errors = np.linalg.norm(Ts[:, :3, 3] - target, axis=1)
    seeds: list[tuple[np.ndarray, np.ndarray]] = []
    for k in np.argsort(errors):
        if errors[k] > EQ3_SEED_MM:
            break
        if not any(np.all(np.abs(qs[k, :n] - q[:n]) < DISTINCT_MM) and np.all(np.abs(np.degrees(qs[k, n:] - q[n:])) < DISTINCT_DEG)
                   for q, _ in seeds):
            seeds.append((qs[k], psis[k]))
    return seeds


def _checked(design, branch, start_rho, start_alpha, found, target, unit, tolerance_mm) -> list[IkSolution]:
    """Solutions (error, q, state, T) with their margins and what the straight joint path from the start does,
    all followed as one batch (eq. 3) or one by one (the rod model)."""
    n = branch.tubes.n
    S = len(found)
    q = np.array([item[1] for item in found])
    home = design.joints.home
    rho_cmd = np.stack([np.broadcast_to(home.rho_mm, (S, n)), np.broadcast_to(start_rho, (S, n)), q[:, :n]])
    alpha_cmd = np.stack([np.broadcast_to(np.radians(home.alpha_deg), (S, n)), np.broadcast_to(np.radians(start_alpha), (S, n)), q[:, n:]])
    rho_true, alpha_true = design.robot.joints(rho_cmd, alpha_cmd)
    if branch.rod:
        from ..core.cosserat import follow_rod_path, rod_shape
        from ..core.differential import rod_fold_distances
        from .calibration.prediction import ROD_CONTINUATION_STEP_RAD, SNAP_RESOLUTION_RAD

        path_tips, path_snaps, margins = [], [], []

        known: dict[bytes, float] = {}
        for k, (_, _, state, _) in enumerate(found):
            # the path as calibration predicts fk's branch (5 deg steps, tested to follow it on random paths): only
            # whether it snaps and where the tip ends are wanted, not where exactly it snaps
            path = follow_rod_path(branch.tubes, rho_true[:, k], alpha_true[:, k], branch.mechanics, branch.robot.loads,
                                   max_step_rad=ROD_CONTINUATION_STEP_RAD, snap_resolution_rad=SNAP_RESOLUTION_RAD,
                                   snap_energies=False)
            path_tips.append(rod_shape(path.problems[-1], alpha_true[-1, k], path.x[-1], with_energy=False).T_tip[:3, 3])
            path_snaps.append(sum(s.segment == 1 for s in path.snaps))
            key = _margin_key(rho_true[-1, k], alpha_true[-1, k], state, branch.robot.loads.any)
            if key not in known:
                known[key] = float(np.degrees(np.min(rod_fold_distances(branch.tubes, rho_true[-1, k], alpha_true[-1, k],
                                                                        state, branch.mechanics, branch.robot.loads))))
            margins.append(known[key])
    else:
        if branch.mechanics == "rigid":
            psi_path, snaps = alpha_true, []
            margins = [float("inf")] * S
        else:
            solution = follow_paths(branch.tubes, rho_true, alpha_true)
            psi_path, snaps = solution.psi, solution.snaps
            states = np.array([item[2] for item in found])
            margins = list(np.degrees(np.min(fold_distances(branch.tubes, rho_true[-1], alpha_true[-1], states), axis=(1, 2))))
        path_tips = list(tip_poses(branch.tubes, rho_true[-1], psi_path[-1])[:, :3, 3])
        path_snaps = [sum(s.segment == 1 and s.path_index == k for s in snaps) for k in range(S)]
    out = []
    for k, (error, qk, state, T) in enumerate(found):
        if path_snaps[k]:
            path = "through a snap"
        elif np.linalg.norm(path_tips[k] - target) <= max(10 * tolerance_mm, 1e-3):
            path = "reachable"
        else:
            path = "another branch"
        direction_error = None if unit is None else float(np.degrees(np.arccos(np.clip(T[:3, 2] @ unit, -1.0, 1.0))))
        out.append(IkSolution(qk[:n], np.degrees(qk[n:]), T[:3, 3], float(error), direction_error, float(margins[k]),
                              path, np.asarray(path_tips[k]), int(path_snaps[k])))
    return out


__all__ = ["IkSolution", "IkResult", "solve_ik"]
