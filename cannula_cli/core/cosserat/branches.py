"""The rod model on a path: continuation by the engine of ``core.continuation``, folds found by the sign of
the shooting Jacobian's determinant, and where the robot lands when its branch ends."""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field

import numpy as np

from ..continuation import (
    BRANCH_JUMP_LIMIT_RAD,
    DEFAULT_MAX_STEP_MM,
    DEFAULT_MAX_STEP_RAD,
    DEFAULT_SNAP_RESOLUTION_RAD,
    LEAD_IN_SEGMENT,
    Snap,
    follow_branches,
)
from ..loads import NO_LOADS, Loads
from ..tubes import STIFF_SCALE, TubeSet
from .equations import DEFAULT_STEP_MM
from .shooting import MAX_NEWTON_ITERATIONS, NEWTON_TOLERANCE, DistributedSolution, RodProblem, lumped_guess, rod_shape, solve_rod

CONTINUATION_ITERATIONS = 8
# a step between waypoints only carries the branch to the next: solved to 1e-6 of the scales (3 Newton iterations
# where the full tolerance takes 4), each waypoint then to the full tolerance (``settle``); waypoints agree with all-tight steps to 1e-11
CONTINUATION_TOLERANCE = 1e-6
# a fall leaves the fold along the direction the branch was moving: starts every LANDING_STEP_RAD along it, for a
# turn; a solution Newton finds farther than LANDING_RADIUS_RAD from its start was wandered to, not fallen to
LANDING_STEP_RAD = 0.25
LANDING_RADIUS_RAD = 0.5


@dataclass
class RodPath:
    """The rod model along a path of W waypoints: unknowns x (W, U), psi (W, n) at each pre-shaped start."""

    x: np.ndarray
    psi: np.ndarray
    converged: np.ndarray
    stable: np.ndarray
    snaps: list = field(default_factory=list)
    problems: list = field(default_factory=list)  # RodProblem per waypoint


def rod_problem_for(tubes: TubeSet, rho, mechanics: str, loads: Loads = NO_LOADS, step_mm: float = DEFAULT_STEP_MM) -> RodProblem:
    """The rod model standing in for a mechanics model: rigid and transmission are its stiff limits."""
    scale = STIFF_SCALE if mechanics in ("rigid", "transmission") else 1.0
    problem = RodProblem(tubes, rho, loads, scale, step_mm)
    if mechanics == "rigid":
        stiff = dataclasses.replace(problem.mesh, GJ=problem.mesh.GJ * STIFF_SCALE,
                                    GJ_transmission=problem.mesh.GJ_transmission * STIFF_SCALE)
        problem.mesh = stiff
    return problem


class RodBranches:
    """The rod model as a ``continuation.BranchModel``, one tube set for every path.

    State layout (``pack``/``unpack``): the shooting unknowns x (U), the tube
    angles psi at the pre-shaped starts (n), the sign of the shooting
    Jacobian's determinant, whether the last solve converged, where the
    state was reached from (the previous x, the segment fractions of both and
    the segment; NaN where unknown), and the solution's shooting Jacobian
    (U x U, row-major), with which the next step's Newton takes its first,
    quasi-Newton steps (``solve_rod``'s ``jacobian``). A step is accepted only if Newton
    converges nearby with the determinant's sign unchanged (its sign flips at
    a fold, where the branch ends). Newton starts from the secant predictor
    along the segment (x extrapolated from the last two solutions), and from
    the last solution where that fails: a predictor can only save iterations
    (a third of them), never fail a step the last solution would pass. The
    steps of a segment run in one compiled call (``advance``,
    ``compiled_shooting._advance_kernel``, bit for bit the same as ``step``,
    test), back in Python only where a step fails.
    """

    def __init__(self, tubes: TubeSet, mechanics: str, loads: Loads, step_mm: float):
        self.tubes, self.mechanics, self.loads, self.step_mm = tubes, mechanics, loads, step_mm
        self._problems: dict[bytes, RodProblem] = {}
        self.U = tubes.n + (2 if loads.any else 0)
        self.snap_energies = True  # the snaps' energies (``follow_rod_path``)

    def problem_at(self, rho) -> RodProblem:
        key = np.round(rho, 12).tobytes()
        if key not in self._problems:
            self._problems[key] = rod_problem_for(self.tubes, rho, self.mechanics, self.loads, self.step_mm)
        return self._problems[key]

    def solve(self, rho, alpha, x=None, iterations: int = MAX_NEWTON_ITERATIONS,
              tolerance: float = NEWTON_TOLERANCE, jacobian: np.ndarray | None = None) -> DistributedSolution:
        return solve_rod(self.problem_at(rho), alpha, guess=x, max_iter=iterations, max_step=0.5, tolerance=tolerance,
                         jacobian=jacobian)

    def pack(self, sol: DistributedSolution, at: tuple[float, int] | None = None,
             previous: tuple[np.ndarray, float] | None = None) -> np.ndarray:
        """A state; ``at`` = (segment fraction, segment) where it was solved, ``previous`` = (x, fraction) of the
        solution it was reached from on that segment."""
        x_before, t_before = previous if previous is not None else (np.full(self.U, np.nan), np.nan)
        t_here, segment = at if at is not None else (np.nan, np.nan)
        J = np.full(self.U * self.U, np.nan) if sol.jacobian is None else np.ravel(sol.jacobian)
        return np.concatenate([sol.x, sol.theta_preshaped, [np.sign(sol.jacobian_det), float(bool(sol.converged))],
                               x_before, [t_before, t_here, segment], J])

    def unpack(self, state: np.ndarray):
        """x, psi, determinant sign, converged of one state."""
        U, n = self.U, self.tubes.n
        return state[:U], state[U:U + n], state[U + n], bool(state[U + n + 1])

    def _history(self, state: np.ndarray):
        """Where one state was reached from: the previous x, its segment fraction, the state's own, the segment
        (the layout ``pack`` writes; ``compiled_shooting._advance_kernel`` reads the same offsets)."""
        U, n = self.U, self.tubes.n
        t_before, t_here, number = state[2 * U + n + 2:2 * U + n + 5]
        return state[U + n + 2:2 * U + n + 2], t_before, t_here, number

    def _jacobian(self, state: np.ndarray) -> np.ndarray:
        """The shooting Jacobian (U, U) of the state's solution (NaN where it was not built): the next
        continuation step's Newton starts with it."""
        U, n = self.U, self.tubes.n
        return state[2 * U + n + 5:].reshape(U, U)

    def _guesses(self, state: np.ndarray, segment, t: float) -> list[np.ndarray]:
        """Newton's starts for a step to fraction t: the secant predictor where the state knows its segment
        history, then the state's own x."""
        x = state[:self.U]
        x_before, t_before, t_here, number = self._history(state)
        if number == segment.number and np.isfinite(t_before) and np.all(np.isfinite(x_before)) and t_here != t_before:
            return [x + (x - x_before) * (t - t_here) / (t_here - t_before), x]
        return [x]

    def _fraction(self, state: np.ndarray, segment) -> float:
        """The segment fraction a state was solved at (NaN if not on this segment)."""
        _, _, t_here, number = self._history(state)
        return float(t_here) if number == segment.number else np.nan

    def prepare(self, segment) -> None:
        pass

    def step(self, segment, t, index, state):
        new, ok = state.copy(), np.zeros(len(index), dtype=bool)
        for q, i in enumerate(index):
            rho, alpha = segment.joints(t[q:q + 1], index[q:q + 1])
            x, psi, sign, _ = self.unpack(state[q])
            for guess in self._guesses(state[q], segment, float(t[q])):
                sol = self.solve(rho[0], alpha[0], guess, CONTINUATION_ITERATIONS, CONTINUATION_TOLERANCE,
                                 self._jacobian(state[q]))
                ok[q] = bool(sol.converged and np.sign(sol.jacobian_det) == sign
                             and np.max(np.abs(sol.theta_preshaped - psi)) <= BRANCH_JUMP_LIMIT_RAD)
                if ok[q]:
                    new[q] = self.pack(sol, (float(t[q]), segment.number), (x, self._fraction(state[q], segment)))
                    break
        return new, ok

    def advance(self, segment, index, state, substeps, done):
        """``step`` for every remaining step of each path in one compiled call (``compiled_shooting.advance``):
        the continuation engine's optional fast path. A translating segment's meshes are built as one batch."""
        from .compiled_shooting import advance

        new, reached, ok = state.copy(), np.array(done, dtype=np.int64), np.ones(len(index), dtype=bool)
        for q, i in enumerate(index):
            steps = np.arange(done[q] + 1, substeps[q] + 1)
            if steps.size == 0:
                continue
            t = steps / substeps[q]
            rho, alpha = segment.joints(t, np.full(steps.size, i))
            if segment.translating:
                problem, config = rod_problem_for(self.tubes, rho, self.mechanics, self.loads, self.step_mm), np.arange(steps.size)
            else:
                problem, config = self.problem_at(rho[0]), np.zeros(steps.size, dtype=np.int64)
            new[q], passed = advance(problem, state[q], alpha, t, config, segment.number, CONTINUATION_ITERATIONS, 0.5,
                                     CONTINUATION_TOLERANCE, BRANCH_JUMP_LIMIT_RAD)
            reached[q] = done[q] + passed
            ok[q] = passed == steps.size
        return new, reached, ok

    def fall(self, segment, t, index, state):
        """Where the robot lands past a fold: on its own branch if a full solve still finds it there; else the
        first stable solution along the direction its tube angles were moving as the branch ended (the fold's
        null direction, on the side the path was going: ``_fall_along``); where that direction is not known, or
        nothing is met along it, from eq. (3)'s downhill minimum (``_fall``)."""
        from ..compiled_transmission import fallen_and_polished, pack_tubes

        new, landed = state.copy(), np.zeros(len(index), dtype=bool)
        for q in range(len(index)):
            rho, alpha = segment.joints(t[q:q + 1], index[q:q + 1])
            x, psi, sign, _ = self.unpack(state[q])
            problem = self.problem_at(rho[0])
            # a step may fail for want of iterations where the branch goes on (its determinant small, not past
            # zero): the full solve a waypoint gets decides, so the fold found and the waypoints agree
            sol = self.solve(rho[0], alpha[0], x)
            if not (sol.converged and np.sign(sol.jacobian_det) == sign
                    and np.max(np.abs(sol.theta_preshaped - psi)) <= BRANCH_JUMP_LIMIT_RAD):
                direction = self._moving(state[q], segment, index[q])
                sol = None if direction is None else _fall_along(problem, alpha[0], psi, direction, self.stable_sign)
                if sol is None:
                    sol = _fall(problem, alpha[0], fallen_and_polished(pack_tubes(self.tubes), rho, alpha, psi[None])[0],
                                self.stable_sign)
            new[q], landed[q] = self.pack(sol, (float(t[q]), segment.number)), bool(sol.converged)
        return new, landed

    def _moving(self, state: np.ndarray, segment, path: int) -> np.ndarray | None:
        """The unit direction in which a state's tube angles moved from the solution it was reached from on this
        segment (None where that is not known or they did not move). psi = alpha + tau(0) / c along the straight
        transmission, tau(0) the first n shooting unknowns."""
        x = state[:self.U]
        x_before, t_before, t_here, number = self._history(state)
        if number != segment.number or not (np.isfinite(t_before) and np.isfinite(t_here)) or not np.all(np.isfinite(x_before)):
            return None
        n, c = self.tubes.n, self.tubes.c
        _, alpha = segment.joints(np.array([t_before, t_here]), np.array([path, path]))
        moved = (alpha[1] + x[:n] / c) - (alpha[0] + x_before[:n] / c)
        size = float(np.linalg.norm(moved))
        return moved / size if size > 1e-12 else None

    def psi(self, state):
        return state[..., self.U:self.U + self.tubes.n]

    def snaps(self, segment, index, t_before, t_after, before, after):
        out = []
        for q in range(len(index)):
            rho_l, alpha_l = segment.joints(t_before[q:q + 1], index[q:q + 1])
            rho_h, alpha_h = segment.joints(t_after[q:q + 1], index[q:q + 1])
            x_l, psi_l, _, _ = self.unpack(before[q])
            x_h, psi_h, _, _ = self.unpack(after[q])
            shape_l = rod_shape(self.problem_at(rho_l[0]), alpha_l[0], x_l, with_energy=self.snap_energies)
            shape_h = rod_shape(self.problem_at(rho_h[0]), alpha_h[0], x_h, with_energy=self.snap_energies)
            out.append(Snap(int(index[q]), segment.number, float(t_before[q]), rho_l[0], alpha_l[0], psi_l, psi_h,
                            shape_l.energy, shape_h.energy, shape_l.p[-1], shape_h.p[-1]))
        return out

    def settle(self, segment, state):
        # a full solve at each waypoint; the branch's sign is kept (only a fall changes it)
        out = state.copy()
        rho1, alpha1 = segment.rho0 + segment.d_rho, segment.alpha0 + segment.d_alpha
        for q in range(len(state)):
            x, _, sign, _ = self.unpack(state[q])
            sol = self.solve(rho1[q], alpha1[q], x)
            out[q] = self.pack(sol, (0.0, segment.number + 1))  # where the next segment starts
            out[q, self.U + self.tubes.n] = sign
        return out


def follow_rod_path(tubes: TubeSet, rho_path, alpha_path, mechanics: str = "distributed", loads: Loads = NO_LOADS,
                    max_step_rad: float = DEFAULT_MAX_STEP_RAD, max_step_mm: float = DEFAULT_MAX_STEP_MM,
                    snap_resolution_rad: float = DEFAULT_SNAP_RESOLUTION_RAD, step_mm: float = DEFAULT_STEP_MM,
                    start_x: np.ndarray | None = None, snap_energies: bool = True) -> RodPath:
    """Continuation of the rod model along one path (W, n) [mm, rad], by the engine of ``core.continuation``.

    Where the branch ends the robot falls: to the first stable solution along
    the direction its tube angles were moving (``RodBranches.fall``). The first waypoint is reached from the aligned state
    (every alpha = alpha_1), whose determinant sign marks the stable side of
    every fall; with ``start_x`` (shooting unknowns of a solution at the first
    waypoint, e.g. the end of an earlier path) the robot starts there, on that
    branch, and its falls land as the whole path's would.
    Without ``snap_energies`` the snaps' energies are NaN (a fold search
    wants only where the branch ends; the energies cost more than the fold).
    """
    rho_path = np.asarray(rho_path, dtype=float)
    alpha_path = np.asarray(alpha_path, dtype=float)
    W, n = rho_path.shape
    model = RodBranches(tubes, mechanics, loads, step_mm)
    model.snap_energies = snap_energies
    if mechanics == "rigid":
        # theta = alpha: no branch to follow, every waypoint is solved on its own
        out = [model.solve(rho_path[k], alpha_path[k]) for k in range(W)]
        converged = np.array([bool(s.converged) for s in out])
        return RodPath(np.array([s.x for s in out]), np.array([s.theta_preshaped for s in out]), converged, converged,
                       [], [model.problem_at(rho_path[k]) for k in range(W)])
    aligned = np.full(n, alpha_path[0, 0])
    aligned_start = _aligned_solution(tubes, mechanics, loads, step_mm, np.ascontiguousarray(rho_path[0]).tobytes(),
                                      float(alpha_path[0, 0]))
    # the aligned tubes rest at their global minimum: its determinant's sign marks the stable side, whatever
    # branch a path starts on, so a path continued from a state lands where the whole path does
    model.stable_sign = np.sign(aligned_start.jacobian_det)
    if start_x is not None:
        start = model.solve(rho_path[0], alpha_path[0], start_x)
        states, snaps = follow_branches(model, rho_path[:, None, :], alpha_path[:, None, :], model.pack(start, (0.0, 0))[None],
                                        max_step_rad=max_step_rad, max_step_mm=max_step_mm,
                                        snap_resolution_rad=snap_resolution_rad)
        states = np.concatenate([states[:1], states])  # the engine's waypoint 0 is the first waypoint itself
        return _rod_path(model, rho_path, states, snaps)
    states, snaps = follow_branches(
        model, np.concatenate([rho_path[:1], rho_path])[:, None, :], np.concatenate([aligned[None], alpha_path])[:, None, :],
        model.pack(aligned_start, (0.0, LEAD_IN_SEGMENT))[None], max_step_rad=max_step_rad, max_step_mm=max_step_mm,
        snap_resolution_rad=snap_resolution_rad, first_segment=LEAD_IN_SEGMENT)
    return _rod_path(model, rho_path, states, snaps)


@functools.lru_cache(maxsize=64)
def _aligned_solution(tubes: TubeSet, mechanics: str, loads: Loads, step_mm: float, rho_bytes: bytes,
                      alpha1: float) -> DistributedSolution:
    """The rod model with every tube at alpha1, at the translations ``rho_bytes`` (float64 bytes): kept, since the
    paths a fold search follows from one configuration (``differential.rod_fold_distances``) all start there."""
    return RodBranches(tubes, mechanics, loads, step_mm).solve(np.frombuffer(rho_bytes), np.full(tubes.n, alpha1))


def load_compiled_kernels(tubes: TubeSet) -> None:
    """Load the rod model's compiled kernels into this process (numba's cache, or a compile) by following a
    short path, free and under gravity. Worker processes forked afterwards share them instead of each loading
    its own (about a second of CPU per process)."""
    rho = np.zeros((2, tubes.n))
    alpha = np.zeros((2, tubes.n))
    alpha[1, -1] = DEFAULT_MAX_STEP_RAD
    for loads in (NO_LOADS, Loads(gravity=(0.0, 0.0, -9.81))):
        follow_rod_path(tubes, rho, alpha, "distributed", loads, snap_energies=False)


def _rod_path(model: RodBranches, rho_path, states, snaps) -> RodPath:
    """The path's solutions from the engine's states (waypoint 0 of ``states`` is the start before the path)."""
    W = len(rho_path)
    parts = [model.unpack(states[k + 1, 0]) for k in range(W)]
    x = np.array([p[0] for p in parts])
    psi = np.array([p[1] for p in parts])
    converged = np.array([p[3] for p in parts])
    stable = converged & np.array([p[2] == model.stable_sign for p in parts])
    return RodPath(x, psi, converged, stable, snaps, [model.problem_at(rho_path[k]) for k in range(W)])


def _fall_along(problem: RodProblem, alpha, psi, direction, stable_sign) -> DistributedSolution | None:
    """The first stable solution met leaving the fold at ``psi`` along ``direction`` (unit): Newton from the
    transmission model's unknowns at starts every LANDING_STEP_RAD along it, for a turn, keeping a solution only
    near its start (``LANDING_RADIUS_RAD``). States an ulp apart start alike, so they land alike; None if nothing
    is met. (Eq. (3)'s descent is no guide here: where the rod's branch ends eq. (3)'s may go on, and every start
    would relax back to it.)"""
    reach = np.arange(1, int(2 * np.pi / LANDING_STEP_RAD) + 2) * LANDING_STEP_RAD  # off the fold first: at it lies a ridge
    starts = psi[None] + reach[:, None] * direction[None]
    for start in starts:
        sol = solve_rod(problem, alpha, guess=lumped_guess(problem, alpha, start), max_step=0.5)
        if (sol.converged and np.sign(sol.jacobian_det) == stable_sign
                and np.max(np.abs(sol.theta_preshaped - start)) <= LANDING_RADIUS_RAD):
            return sol
    return None


def _fall(problem: RodProblem, alpha, psi_fallen, stable_sign) -> DistributedSolution:
    """Where the robot lands after its branch ends: a stable solution near eq. (3)'s downhill minimum.

    Newton from eq. (3)'s minimum below the fold, bounded then full; failing
    that, from eq. (3)'s minimum found afresh. A converged solution on the
    unstable side (its Jacobian sign differs) is not where a robot rests.
    """
    last = None
    for psi in (psi_fallen, None):
        guess = lumped_guess(problem, alpha, psi)
        for options in ({"max_step": 0.5}, {"max_iter": 2 * MAX_NEWTON_ITERATIONS}):
            last = solve_rod(problem, alpha, guess=guess, **options)
            if last.converged and np.sign(last.jacobian_det) == stable_sign:
                return last
    return last
