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

from ..core.differential import fold_distances, rigid_jacobian, rod_jacobian, tip_poses
from ..core.equilibrium import follow_paths
from ..core.joints import joint_space_violations
from ..core.model import Cannula
from ..core.parameters import observes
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
    safe_path: object | None = None  # through a snap: ``analysis.safe_path.SafePath`` to this solution, where one was sought
    state: np.ndarray | None = None  # the equilibrium it was found on: tube angles [rad] (eq. 3), shooting unknowns (rods)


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


def _start_states(robot: Cannula, home, q: np.ndarray) -> np.ndarray:
    """Equilibria (S, U) to start from at commanded configurations q (S, 2n) [mm, rad]: the first, where the
    robot is, reached from ``home`` along its path; the others, random starts, the local minimum nearest
    psi = alpha (any stable branch will do to start on: the path check decides what the robot does)."""
    n = robot.n
    first = robot.forward_kinematics(np.array([home.rho_mm, q[0, :n]]),
                                     np.array([np.radians(home.alpha_deg), q[0, n:]]), robot.mechanics)
    c = first.configurations[-1]
    out = [c.shooting if c.shooting is not None else c.theta]
    if len(q) > 1:
        rho, alpha = robot.joints(q[1:, :n], q[1:, n:])
        if robot.needs_rod_model:
            from ..core.cosserat import rod_problem_for, solve_rod

            out += [solve_rod(rod_problem_for(robot.tubes, r, robot.mechanics, robot.loads), a).x for r, a in zip(rho, alpha)]
        elif robot.mechanics == "rigid":
            out += list(alpha)
        else:
            out += list(_downhill_minima(robot.tubes, rho, alpha))
    return np.array(out)


def _downhill_minima(tubes, rho: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Eq. (3)'s local minima (S, n) downhill of psi = alpha at joints (S, n): any stable branch will do to
    start a descent on. Compiled, as a snap's fall is, and polished by Newton."""
    from ..core.compiled_transmission import fallen_and_polished, pack_tubes

    return fallen_and_polished(pack_tubes(tubes), rho, alpha, alpha)


def _true_joints(robot: Cannula, q: np.ndarray):
    """The joints (S, n) [mm, rad] the robot has at commanded configurations q (S, 2n), each on its own (no
    path: no backlash)."""
    n = robot.n
    rho, alpha = robot.joints(q[None, :, :n], q[None, :, n:])
    return rho[0], alpha[0]


def _true_joint_map(robot: Cannula):
    """``_true_joints`` as the descents call it: commanded (rho, alpha) (S, n) each -> the robot's."""
    return lambda rho, alpha: _true_joints(robot, np.concatenate([rho, alpha], axis=1))


def _joint_limits(design: Design) -> tuple[np.ndarray, np.ndarray]:
    """The lower and upper bounds (2n,) of the joints q = (rho [mm], alpha [rad])."""
    rho_bounds, alpha_bounds = joint_bounds(design)
    return (np.concatenate([rho_bounds[:, 0], np.radians(alpha_bounds[:, 0])]),
            np.concatenate([rho_bounds[:, 1], np.radians(alpha_bounds[:, 1])]))


def _step_scale_and_limit(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Each joint's weight in a step (a radian of rotation weighs as 10 mm of travel) and its largest step."""
    return (np.concatenate([np.ones(n), np.full(n, 10.0)]),
            np.concatenate([np.full(n, MAX_STEP_MM), np.full(n, np.radians(MAX_STEP_DEG))]))


def _compiled_tracking_applies(robot: Cannula) -> bool:
    """Whether the compiled descent (``core.compiled_tracking``) takes the robot's steps: eq. (3) without loads
    that need the rod model and without corrections of the joints (the compiled loop cannot apply them)."""
    return (robot.mechanics == "transmission" and not robot.needs_rod_model
            and not observes(dict(robot.parameters), robot.n, ("joints",)))


def _residual_derivative(T: np.ndarray, J: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """d (-residual) / dq (K, 6, 2n), the residual (target - tip, weight (direction - tip axis z)), from tip poses
    T (K, 4, 4) and Jacobians J (K, 6, 2n) (``core.differential``: linear rows, then angular omega): dz/dq =
    omega x z = -[z]x omega; ``weight`` (K, 1)."""
    z = T[:, :3, 2]
    skew = np.zeros((len(z), 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -z[:, 2], z[:, 1], -z[:, 0]
    skew -= np.transpose(skew, (0, 2, 1))
    return np.concatenate([J[:, :3], weight[:, :, None] * -np.einsum("kij,kjq->kiq", skew, J[:, 3:])], axis=1)


class _RigidDescent:
    """The rigid model: the tube angles are the rotations (states: alpha)."""

    def __init__(self, robot: Cannula):
        self.robot = robot

    def start(self, which, q, states):
        return states, tip_poses(self.robot.tubes, _true_joints(self.robot, q)[0], states)

    def settle(self, which, q, states):
        rho, alpha = _true_joints(self.robot, q)
        valid = np.array([not joint_space_violations(self.robot.tubes, r) for r in rho], dtype=bool)
        return alpha, valid, tip_poses(self.robot.tubes, rho, alpha)

    def derivative(self, which, q, states, T, residuals, weight):
        rho, alpha = _true_joints(self.robot, q)
        return _residual_derivative(T, rigid_jacobian(self.robot.tubes, rho, alpha), weight)


class _RodDescent:
    """The rod model (states: its shooting unknowns), one configuration at a time."""

    def __init__(self, robot: Cannula):
        self.robot = robot

    def _problem(self, rho):
        from ..core.cosserat import rod_problem_for

        return rod_problem_for(self.robot.tubes, rho, self.robot.mechanics, self.robot.loads)

    def _poses(self, rho, alpha, states):
        from ..core.cosserat import rod_shape

        return np.array([rod_shape(self._problem(r), a, x, with_energy=False).T_tip for r, a, x in zip(rho, alpha, states)])

    def start(self, which, q, states):
        rho, alpha = _true_joints(self.robot, q)
        return states, self._poses(rho, alpha, states)

    def settle(self, which, q, states):
        """The equilibrium at each trial warm-started from its state; valid where Newton converges there."""
        from ..core.cosserat import solve_rod

        rho, alpha = _true_joints(self.robot, q)
        settled, valid = np.array(states, dtype=float), np.zeros(len(q), dtype=bool)
        T = np.full((len(q), 4, 4), np.nan)
        for k, (r, a) in enumerate(zip(rho, alpha)):
            if joint_space_violations(self.robot.tubes, r):
                continue
            solution = solve_rod(self._problem(r), a, guess=states[k], max_step=0.5)
            if solution.converged:
                settled[k], valid[k] = solution.x, True
                T[k] = self._poses(r[None], a[None], solution.x[None])[0]
        return settled, valid, T

    def derivative(self, which, q, states, T, residuals, weight):
        rho, alpha = _true_joints(self.robot, q)
        J = np.array([rod_jacobian(self.robot.tubes, r, a, x, self.robot.mechanics, self.robot.loads)
                      for r, a, x in zip(rho, alpha, states)])
        return _residual_derivative(T, J, weight)

    def state_near(self, q: np.ndarray, psi: np.ndarray):
        """The rod model's solution at commanded joints q (2n,) on the branch of eq. (3)'s tube angles psi (None
        if Newton does not converge there)."""
        from ..core.cosserat import lumped_guess, solve_rod

        rho, alpha = _true_joints(self.robot, q[None])
        problem = self._problem(rho[0])
        solution = solve_rod(problem, alpha[0], guess=lumped_guess(problem, alpha[0], psi))
        return solution.x if solution.converged else None


class _CompiledDescent:
    """Eq. (3), every problem in one compiled batch (``core.compiled_transmission``): problem k has tube set
    ``tube_sets[rows[k]]``; the tip's derivative by forward differences of warm solves."""

    NUDGE = 1e-6  # [mm, rad]

    def __init__(self, tube_sets, rows, bounds_high, true_joints=None):
        from ..core.compiled_transmission import pack_tubes

        self.packed = pack_tubes(list(tube_sets))
        self.rows = np.ascontiguousarray(rows, dtype=np.int64)
        self.n = tube_sets[0].n
        self.L = np.array([[t.L for t in ts.tubes] for ts in tube_sets])[self.rows]
        self.d = np.array([ts.preshaped_lengths for ts in tube_sets])[self.rows]
        self.bounds_high = bounds_high
        self.true_joints = true_joints or (lambda rho, alpha: (rho, alpha))

    def _solve(self, which, q, psi):
        from ..core.compiled_transmission import tip_poses as compiled_tip_poses, warm_steps
        from ..core.joints import in_joint_space

        n = self.n
        rho, alpha = self.true_joints(q[:, :n], q[:, n:])
        new_psi, ok = warm_steps(self.packed, rho, alpha, psi, 12, tube_set=self.rows[which])
        ok &= np.max(np.abs(new_psi - psi), axis=1) < 0.5
        ok &= in_joint_space(self.L[which], self.d[which], rho)
        return new_psi, ok, compiled_tip_poses(self.packed, rho, new_psi, tube_set=self.rows[which])

    def start(self, which, q, states):
        """Each start's equilibrium on the branch of its state (the state itself if it is one)."""
        from ..core.compiled_transmission import tip_poses as compiled_tip_poses

        settled, ok, T = self._solve(which, q, states)
        psi = np.where(ok[:, None], settled, states)
        if not ok.all():
            rho, alpha = self.true_joints(q[~ok, :self.n], q[~ok, self.n:])
            T[~ok] = compiled_tip_poses(self.packed, rho, psi[~ok], tube_set=self.rows[which][~ok])
        return psi, T

    def settle(self, which, q, states):
        return self._solve(which, q, states)

    def derivative(self, which, q, states, T, residuals, weight):
        """d (-residual) / dq by forward differences (backward at an upper bound), every joint's nudge of every
        problem in one batch; ``residuals(T, which)`` weighs the direction as the driver does."""
        n2, K = 2 * self.n, len(q)
        nudged = np.tile(q, (n2, 1))
        h = np.empty((n2, K))
        for j in range(n2):
            h[j] = np.where(q[:, j] + self.NUDGE <= self.bounds_high[j], self.NUDGE, -self.NUDGE)
            nudged[j * K:(j + 1) * K, j] += h[j]
        nudged_which = np.tile(which, n2)
        _, _, T_nudged = self._solve(nudged_which, nudged, np.tile(states, (n2, 1)))
        e = residuals(T, which)
        e_nudged = residuals(T_nudged, nudged_which).reshape(n2, K, -1)
        return -np.transpose((e_nudged - e[None]) / h[:, :, None], (1, 2, 0))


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


def _descend(descent, q0, states, targets, directions, bounds_low, bounds_high, tolerance_mm: float,
             max_iterations: int = MAX_ITERATIONS):
    """Levenberg-Marquardt for S problems at once (module docstring), whatever the mechanics (``descent``):
    commanded joints q0 (S, 2n) = (rho [mm], alpha [rad]) on the branch of equilibria ``states`` (S, U), target
    points targets (S, 3) [mm] and approach directions (S, 3) (NaN: none). A step is accepted when it lands on
    a nearby stable equilibrium inside the reachable joint space and lowers the error; the Jacobian is taken
    again only where a step was accepted. A problem stops when it is at its target, stalls (its error fell by
    under 1 % over ``STALL_ITERATIONS``) or its damping grows past 1e8. Returns joints, states, tip poses (S, 4, 4).
    """
    q = np.clip(np.array(q0, dtype=float), bounds_low, bounds_high)
    S, size = q.shape
    n = size // 2
    targets = np.asarray(targets, dtype=float)
    directions = np.asarray(directions, dtype=float)
    pointed = np.all(np.isfinite(directions), axis=1)
    unit = np.where(pointed[:, None], directions / np.linalg.norm(np.where(pointed[:, None], directions, 1.0), axis=1)[:, None], 0.0)
    scale, limit = _step_scale_and_limit(n)
    free = bounds_high > bounds_low + 1e-12
    weight = DIRECTION_WEIGHT_MM * pointed[:, None]

    def residuals(T, which):
        """(target - tip, weighted (direction - tip axis z)) (K, 6)."""
        return np.concatenate([targets[which] - T[:, :3, 3], weight[which] * (unit[which] - T[:, :3, 2])], axis=1)

    states, T = descent.start(np.arange(S), q, np.array(states, dtype=float))
    e = residuals(T, np.arange(S))
    A = np.zeros((S, 6, size))
    stale = np.ones(S, dtype=bool)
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
        fresh = np.flatnonzero(running & stale)
        if fresh.size:
            A[fresh] = descent.derivative(fresh, q[fresh], states[fresh], T[fresh], residuals, weight[fresh]) / scale
            stale[fresh] = False
        index = np.flatnonzero(running)
        trial = _damped_step(A[index], e[index], q[index], damping[index], bounds_low, bounds_high, free, scale, limit)
        settled, valid, T_t = descent.settle(index, trial, states[index])
        e_t = residuals(T_t, index)
        with np.errstate(invalid="ignore"):
            better = valid & (np.sum(e_t**2, axis=1) < np.sum(e[index] ** 2, axis=1))
        chosen = index[better]
        q[chosen], states[chosen], T[chosen], e[chosen] = trial[better], settled[better], T_t[better], e_t[better]
        stale[chosen] = True
        damping[index] = np.where(better, damping[index] * 0.2, damping[index] * 10.0)
        history.append(np.linalg.norm(e, axis=1))
    return q, states, T


def descend_compiled(tube_sets, rows, q0, psi0, targets, directions, bounds_low, bounds_high, tolerance_mm: float,
                     true_joints=None, max_iterations: int = MAX_ITERATIONS):
    """``_descend`` under eq. (3) for problems on several tube sets, in one compiled batch: problem k has tube set
    ``tube_sets[rows[k]]``, commanded joints q0[k], equilibrium psi0[k], target targets[k] and direction
    directions[k] (NaN: none). ``true_joints(rho, alpha)`` maps commanded joints (S, n) to the robot's
    (default: the same). Returns joints, tube angles and tip poses (S, 4, 4)."""
    descent = _CompiledDescent(tube_sets, rows, bounds_high, true_joints)
    return _descend(descent, q0, psi0, targets, directions, bounds_low, bounds_high, tolerance_mm, max_iterations)


def _tracked_descents(robot: Cannula, q0: np.ndarray, states: np.ndarray, target, low, high, tolerance_mm: float,
                      max_iterations: int = MAX_ITERATIONS):
    """``_descend`` of each start (S, 2n) under eq. (3), one compiled call each (``core.compiled_tracking``, where
    ``_compiled_tracking_applies``): joints, tube angles, tip poses (S, 4, 4) and the iterations each took. None
    where a start is no stable equilibrium inside the joint space."""
    from ..core.compiled_tracking import track
    from ..core.compiled_transmission import pack_tubes

    n = robot.n
    tubes = robot.tubes
    packed, lengths = pack_tubes(tubes), [t.L for t in tubes.tubes]
    scale, limit = _step_scale_and_limit(n)
    qs, psis, taken = np.empty_like(q0), np.empty_like(states), np.empty(len(q0), dtype=int)
    for k in range(len(q0)):
        qs[k], psis[k], _, taken[k] = track(packed, lengths, tubes.preshaped_lengths, q0[k], states[k], target, low,
                                            high, scale, limit, max_iterations, 0.1 * tolerance_mm)
        if taken[k] < 0:
            return None
    return qs, psis, tip_poses(tubes, qs[:, :n], psis), taken


def solve_ik(design: Design, target_mm, direction=None, start: tuple | None = None, mechanics: str | None = None,
             starts: int = 8, seed: int = 0, tolerance_mm: float = TOLERANCE_MM) -> IkResult:
    """Joint values that put the tip at ``target_mm`` (base frame), optionally pointing along ``direction``.

    ``start`` = (rho_mm, alpha_deg) of the configuration the robot is in
    (default: home); ``starts`` further random starts inside the joint limits.
    """
    robot = design.robot.with_mechanics(mechanics or design.robot.mechanics)
    n = robot.n
    target = np.asarray(target_mm, dtype=float)
    unit = None if direction is None else np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    start_rho, start_alpha = (np.array(v, dtype=float) for v in (start or (design.joints.home.rho_mm, design.joints.home.alpha_deg)))
    low, high = _joint_limits(design)
    rng = np.random.default_rng(seed)
    candidates = [np.concatenate([start_rho, np.radians(start_alpha)])]
    for _ in range(starts):
        for _ in range(20):
            q = rng.uniform(low, high)
            if not joint_space_violations(robot.tubes, _true_joints(robot, q[None])[0][0]):
                candidates.append(q)
                break
    aim = np.full(3, np.nan) if unit is None else unit
    if robot.needs_rod_model:
        # the rod model descends from eq. (3)'s distinct solutions (every start solved by the compiled eq. 3
        # first): one rod descent costs what the whole eq. (3) batch does. Which start a solution came from does
        # not matter: every one is checked along the path from the start
        descent = _RodDescent(robot)
        seeds = _eq3_seeds(robot, np.array(candidates), target, unit, low, high)
        if seeds:
            pairs = [(q, descent.state_near(q, psi)) for q, psi in seeds]
        else:  # eq. (3) comes nowhere near: the rod model from the start itself
            pairs = [(candidates[0], _start_states(robot, design.joints.home, np.array(candidates[:1]))[0])]
        pairs = [(q, state) for q, state in pairs if state is not None]
        qs, psis, Ts = _descend(descent, np.array([q for q, _ in pairs]), np.array([x for _, x in pairs]),
                                np.tile(target, (len(pairs), 1)), np.tile(aim, (len(pairs), 1)), low, high,
                                tolerance_mm) if pairs else ([], [], [])
    elif robot.mechanics == "rigid":
        S = len(candidates)
        qs, psis, Ts = _descend(_RigidDescent(robot), np.array(candidates),
                                _start_states(robot, design.joints.home, np.array(candidates)), np.tile(target, (S, 1)),
                                np.tile(aim, (S, 1)), low, high, tolerance_mm)
    else:
        S = len(candidates)
        states = _start_states(robot, design.joints.home, np.array(candidates))
        compiled = unit is None and _compiled_tracking_applies(robot)
        tracked = _tracked_descents(robot, np.array(candidates), states, target, low, high, tolerance_mm) if compiled else None
        qs, psis, Ts = tracked[:3] if tracked is not None else descend_compiled(
            [robot.tubes], np.zeros(S, dtype=np.int64), np.array(candidates), states, np.tile(target, (S, 1)),
            np.tile(aim, (S, 1)), low, high, tolerance_mm, _true_joint_map(robot))
    found = [(float(np.linalg.norm(T[:3, 3] - target)), q, state, T) for q, state, T in zip(qs, psis, Ts)]
    found.sort(key=lambda item: item[0])
    distinct = []
    for error, q, state, T in found:
        if any(np.all(np.abs(q[:n] - d[1][:n]) < DISTINCT_MM) and np.all(np.abs(np.degrees(q[n:] - d[1][n:])) < DISTINCT_DEG)
               for d in distinct):
            continue
        distinct.append((error, q, state, T))
    result = IkResult(target, unit, start_rho, start_alpha, robot.mechanics, tolerance_mm)
    reached = [item for item in distinct if item[0] <= tolerance_mm]
    checked = _checked(design, robot, start_rho, start_alpha, reached or distinct[:1], target, unit, tolerance_mm)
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


def _eq3_seeds(robot: Cannula, candidates: np.ndarray, target, unit, low, high) -> list[tuple[np.ndarray, np.ndarray]]:
    """(joints, eq. 3 tube angles) of the distinct solutions eq. (3) finds from every start, its loads left out:
    starts for the rod model's descent on the same branches."""
    n = robot.n
    rho, alpha = _true_joints(robot, candidates)
    psi0 = _downhill_minima(robot.tubes, rho, alpha)
    S = len(candidates)
    qs, psis, Ts = descend_compiled(
        [robot.tubes], np.zeros(S, dtype=np.int64), candidates, psi0, np.tile(target, (S, 1)),
        np.tile(np.full(3, np.nan) if unit is None else unit, (S, 1)), low, high, TOLERANCE_MM, _true_joint_map(robot))
    errors = np.linalg.norm(Ts[:, :3, 3] - target, axis=1)
    seeds: list[tuple[np.ndarray, np.ndarray]] = []
    for k in np.argsort(errors):
        if errors[k] > EQ3_SEED_MM:
            break
        if not any(np.all(np.abs(qs[k, :n] - q[:n]) < DISTINCT_MM) and np.all(np.abs(np.degrees(qs[k, n:] - q[n:])) < DISTINCT_DEG)
                   for q, _ in seeds):
            seeds.append((qs[k], psis[k]))
    return seeds


def _checked(design, robot: Cannula, start_rho, start_alpha, found, target, unit, tolerance_mm) -> list[IkSolution]:
    """Solutions (error, q, state, T) with their margins and what the straight joint path from the start does,
    all followed as one batch (eq. 3) or one by one (the rod model)."""
    n = robot.tubes.n
    S = len(found)
    q = np.array([item[1] for item in found])
    home = design.joints.home
    rho_cmd = np.stack([np.broadcast_to(home.rho_mm, (S, n)), np.broadcast_to(start_rho, (S, n)), q[:, :n]])
    alpha_cmd = np.stack([np.broadcast_to(np.radians(home.alpha_deg), (S, n)), np.broadcast_to(np.radians(start_alpha), (S, n)), q[:, n:]])
    rho_true, alpha_true = design.robot.joints(rho_cmd, alpha_cmd)
    if robot.needs_rod_model:
        from ..core.cosserat import follow_rod_path, rod_shape
        from ..core.differential import rod_fold_distances
        from .calibration.prediction import ROD_CONTINUATION_STEP_RAD, SNAP_RESOLUTION_RAD

        path_tips, path_snaps, margins = [], [], []

        known: dict[bytes, float] = {}
        for k, (_, _, state, _) in enumerate(found):
            # the path as calibration predicts fk's branch (5 deg steps, tested to follow it on random paths): only
            # whether it snaps and where the tip ends are wanted, not where exactly it snaps
            path = follow_rod_path(robot.tubes, rho_true[:, k], alpha_true[:, k], robot.mechanics, robot.loads,
                                   max_step_rad=ROD_CONTINUATION_STEP_RAD, snap_resolution_rad=SNAP_RESOLUTION_RAD,
                                   snap_energies=False)
            path_tips.append(rod_shape(path.problems[-1], alpha_true[-1, k], path.x[-1], with_energy=False).T_tip[:3, 3])
            path_snaps.append(sum(s.segment == 1 for s in path.snaps))
            key = _margin_key(rho_true[-1, k], alpha_true[-1, k], state, robot.loads.any)
            if key not in known:
                known[key] = float(np.degrees(np.min(rod_fold_distances(robot.tubes, rho_true[-1, k], alpha_true[-1, k],
                                                                        state, robot.mechanics, robot.loads))))
            margins.append(known[key])
    else:
        if robot.mechanics == "rigid":
            psi_path, snaps = alpha_true, []
            margins = [float("inf")] * S
        else:
            solution = follow_paths(robot.tubes, rho_true, alpha_true)
            psi_path, snaps = solution.psi, solution.snaps
            states = np.array([item[2] for item in found])
            margins = list(np.degrees(np.min(fold_distances(robot.tubes, rho_true[-1], alpha_true[-1], states), axis=(1, 2))))
        path_tips = list(tip_poses(robot.tubes, rho_true[-1], psi_path[-1])[:, :3, 3])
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
                              path, np.asarray(path_tips[k]), int(path_snaps[k]), state=np.array(state)))
    return out


@dataclass(frozen=True)
class TrackStep:
    """Where one step of ``track_target`` leaves the robot: commanded joints, the equilibrium it is on (as
    ``IkSolution.state``), the tip, its distance to the target and the iterations taken."""

    rho_mm: np.ndarray
    alpha_deg: np.ndarray
    state: np.ndarray
    tip_mm: np.ndarray
    error_mm: float
    reached: bool
    iterations: int


def track_target(design: Design, previous, target_mm, mechanics: str | None = None, tolerance_mm: float = TOLERANCE_MM,
                 max_iterations: int = MAX_ITERATIONS) -> TrackStep:
    """One step of a control loop following a moving target: damped least squares from ``previous`` (an
    ``IkSolution`` or the last ``TrackStep``: its joints and the equilibrium it is on) to ``target_mm`` [mm, base
    frame], staying on that branch. No random starts and no path check: the robot moves a little from where it
    is. Under eq. (3) with no joint corrections the whole descent is one compiled call
    (``core.compiled_tracking``); otherwise the descent of ``solve_ik``."""
    robot = design.robot.with_mechanics(mechanics or design.robot.mechanics)
    n = robot.n
    if previous.state is None:
        raise ValueError("the previous solution carries no equilibrium state; track from an IkSolution or a TrackStep")
    q0 = np.concatenate([np.asarray(previous.rho_mm, dtype=float), np.radians(previous.alpha_deg)])
    state = np.asarray(previous.state, dtype=float)
    target = np.asarray(target_mm, dtype=float)
    low, high = _joint_limits(design)
    if _compiled_tracking_applies(robot):
        tracked = _tracked_descents(robot, q0[None], state[None], target, low, high, tolerance_mm, max_iterations)
        if tracked is None:
            raise ValueError("the previous solution is no stable equilibrium inside the joint space of this design")
        q, state, tip, iterations = tracked[0][0], tracked[1][0], tracked[2][0, :3, 3], int(tracked[3][0])
    else:
        args = (q0[None], state[None], target[None], np.full((1, 3), np.nan), low, high, tolerance_mm)
        if robot.needs_rod_model:
            qs, states, Ts = _descend(_RodDescent(robot), *args, max_iterations)
        elif robot.mechanics == "rigid":
            qs, states, Ts = _descend(_RigidDescent(robot), *args, max_iterations)
        else:  # eq. (3) with the robot's joint corrections: the numpy driver of the same descent
            qs, states, Ts = descend_compiled([robot.tubes], np.zeros(1, dtype=np.int64), *args, _true_joint_map(robot),
                                              max_iterations)
        q, state, tip, iterations = qs[0], states[0], Ts[0, :3, 3], -1
    error = float(np.linalg.norm(tip - target))
    return TrackStep(q[:n], np.degrees(q[n:]), state, tip, error, error <= tolerance_mm, iterations)


__all__ = ["IkSolution", "IkResult", "TrackStep", "solve_ik", "track_target"]
