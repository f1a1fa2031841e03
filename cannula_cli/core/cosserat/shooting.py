"""Shooting for the rod model: the boundary-value problem of one configuration, Newton on the base unknowns,
and the solved backbone (shape, energy, positions and rotations along s)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..loads import NO_LOADS, Loads
from ..kinematics import material_rotations
from ..tubes import TubeSet
from .compiled_shooting import CHORD_CONTRACTION
from .equations import DEFAULT_STEP_MM, Mesh, State, build_mesh, integrate, integrate_nodes

NEWTON_TOLERANCE = 1e-10  # relative to the torque and force scales
MAX_NEWTON_ITERATIONS = 30


@dataclass
class DistributedSolution:
    """A solved configuration (or a batch, leading dims ...) of the rod model.

    ``x``: the shooting unknowns (tau_i(0) [N mm], then m_x(0), m_y(0) [N mm]
    under load); ``residual_norm`` of the distal conditions; ``jacobian_det``
    of the shooting Jacobian (its sign changes at a fold, where the branch ends).
    """

    x: np.ndarray
    converged: np.ndarray
    residual_norm: np.ndarray
    jacobian_det: np.ndarray
    theta0: np.ndarray  # (..., n) tube angles at s = 0 [rad]
    theta_preshaped: np.ndarray  # (..., n) at the start of each tube's pre-shaped part (psi of eq. 3) [rad]
    iterations: int = 0
    jacobian: np.ndarray | None = None  # (..., U, U) the last shooting Jacobian built (the solution's with its determinant)


@dataclass
class RodProblem:
    """One tube set at translations rho (..., n), with loads and the curved-torsion scale."""

    tubes: TubeSet
    rho: np.ndarray
    loads: Loads = NO_LOADS
    curved_torsion_scale: float = 1.0
    step_mm: float = DEFAULT_STEP_MM
    mesh: Mesh = field(init=False)
    # the compiled kernel's arrays for ``mesh``, made once per mesh by the compiled shooting
    kernel_inputs: tuple | None = field(default=None, init=False, repr=False)

    def __post_init__(self):
        self.rho = np.asarray(self.rho, dtype=float)
        self.mesh = build_mesh(self.tubes, self.rho, self.curved_torsion_scale, self.step_mm)

    @property
    def loaded(self) -> bool:
        return self.loads.any

    @property
    def unknowns(self) -> int:
        return self.tubes.n + (2 if self.loaded else 0)

    def base_force(self) -> np.ndarray:
        """n(0) = F_tip + the weight of everything beyond the base [N], (..., 3): n' = -f is explicit."""
        total_mass = np.sum(self.mesh.mass * self.mesh.links.ell, axis=-1)
        return np.asarray(self.loads.tip_force_N) + total_mass[..., None] * np.asarray(self.loads.gravity)

    def start_state(self, alpha: np.ndarray, x: np.ndarray) -> State:
        """The state at s = 0 of trajectories x (..., S, U) for inputs alpha (..., n)."""
        n = self.tubes.n
        tau0 = x[..., :n]
        theta0 = alpha[..., None, :] + tau0 * self.mesh.transmission[..., None, :] / self.mesh.GJ_transmission
        state = State(theta0, tau0)
        if self.loaded:
            shape = x.shape[:-1]
            state.p = np.zeros(shape + (3,))
            state.R = np.broadcast_to(np.eye(3), shape + (3, 3)).copy()
            state.n = np.broadcast_to(self.base_force()[..., None, :], shape + (3,)).copy()
            state.m = np.stack([x[..., n], x[..., n + 1], np.sum(tau0, axis=-1)], axis=-1)
        return state

    def residual(self, end: State) -> np.ndarray:
        """Distal conditions, zero at a solution: torque-free ends (tip moment on the innermost), tip moment."""
        r = end.tau.copy()
        if not self.loaded:
            return r
        M = np.asarray(self.loads.tip_moment_Nmm, dtype=float)
        r[..., -1] -= np.einsum("...i,i->...", end.R[..., :, 2], M)
        m_body = np.einsum("...ji,...j->...i", end.R, end.m - M)
        return np.concatenate([r, m_body[..., :2]], axis=-1)

    def scales(self, per_configuration: bool = False) -> np.ndarray:
        """Typical sizes of the unknowns (for steps and tolerances), (U,): one set for all the problem's
        configurations, or with ``per_configuration`` each its own, (C, U) over the flattened configurations
        (each as a problem of that configuration alone would have)."""
        if per_configuration:
            C = max(int(np.prod(self.mesh.end_s.shape)), 1)
            n = self.tubes.n
            transmission = np.broadcast_to(self.mesh.transmission, self.mesh.end_s.shape + (n,)).reshape(C, n)
            torque = np.max(self.mesh.GJ_transmission / np.maximum(np.max(transmission, axis=1), 1.0)[:, None], axis=1)
            out = [torque] * n
            if self.loaded:
                ell, K, GJ, k, mass, substeps = self.mesh.kernel_arrays
                bending = np.max(np.sum(K, axis=1) * np.max(np.abs(k), axis=(1, 2))[:, None], axis=1) + 1.0
                out += [bending] * 2
            return np.stack(out, axis=1)
        torque = np.max(self.mesh.GJ_transmission / np.maximum(np.max(self.mesh.transmission), 1.0))
        out = [torque] * self.tubes.n
        if self.loaded:
            out += [float(np.max(np.sum(self.mesh.K, axis=-2) * np.max(np.abs(self.mesh.k))) + 1.0)] * 2
        return np.array(out)

    def configuration_scales(self) -> np.ndarray:
        """Each configuration's own scales, shaped (..., U) as the configurations: a batch of translations is
        solved and differenced as each translation alone would be."""
        return self.scales(per_configuration=True).reshape(self.mesh.end_s.shape + (self.unknowns,))


def lumped_guess(problem: RodProblem, alpha: np.ndarray, psi: np.ndarray | None = None) -> np.ndarray:
    """Shooting unknowns from the transmission model: tau_i(0) = c_i (psi_i - alpha_i), m(0) from a straight rod."""
    from ..equilibrium import solve_equilibrium

    alpha = np.asarray(alpha, dtype=float)
    if psi is None:
        psi = solve_equilibrium(problem.tubes, problem.rho, alpha).psi
    x = problem.tubes.c * (psi - alpha)
    if problem.loaded:
        # moment at the base of a straight cantilever along z: M + e3 L x F + the weight's arm
        L = problem.mesh.end_s
        arm = np.sum(problem.mesh.mass * problem.mesh.links.ell * (problem.mesh.links.start + 0.5 * problem.mesh.links.ell), axis=-1)
        g = np.asarray(problem.loads.gravity)
        F = np.asarray(problem.loads.tip_force_N)
        e3 = np.array([0.0, 0.0, 1.0])
        m0 = (np.asarray(problem.loads.tip_moment_Nmm) + np.cross(L[..., None] * e3, F) + np.cross(e3, g) * arm[..., None])
        x = np.concatenate([x, m0[..., :2]], axis=-1)
    return x


def solve_rod(problem: RodProblem, alpha, guess: np.ndarray | None = None, max_iter: int = MAX_NEWTON_ITERATIONS,
              max_step: float | None = None, min_steps: int = 0, determinant: bool = True,
              reference: bool = False, tolerance: float = NEWTON_TOLERANCE,
              jacobian: np.ndarray | None = None) -> DistributedSolution:
    """Newton shooting for the configurations of ``problem`` at inputs alpha (..., n) [rad].

    ``guess``: shooting unknowns (..., U) to start from (a warm start along a
    path); by default the transmission model's equilibrium. ``max_step``
    bounds each Newton step relative to the unknowns' scales. ``min_steps``
    Newton steps are taken even from a guess already within the tolerance
    (a finite-difference neighbour of a solution moves less than the
    tolerance, but its derivative needs the move). Without ``determinant``
    the residual is checked before the Jacobian is built, so a converged
    iterate costs one integration instead of U + 1, and the solution's
    ``jacobian_det`` is NaN (continuation needs it to see folds; a polish
    does not). ``tolerance``: the residual, relative to the unknowns' scales,
    at which an iterate counts as converged. The iteration runs compiled (``compiled_shooting``) unless
    ``reference``: this function's own numpy loop, the readable version the
    tests hold the compiled one to. ``jacobian`` (..., U, U): where given and
    finite (a neighbouring solution's, one continuation step away), Newton's
    first steps are quasi-Newton steps with it, Broyden-updated, while each
    cuts the residual by ``CHORD_CONTRACTION`` (one integration a step where
    Newton takes U + 1); then the exact Jacobian again. The determinant is
    built from the exact Jacobian at the iterate that converges, as always.
    """
    alpha = np.asarray(alpha, dtype=float)
    x = lumped_guess(problem, alpha) if guess is None else np.array(guess, dtype=float)
    if not reference:
        from .compiled_shooting import newton

        fast = newton(problem, alpha, x, max_iter, max_step, min_steps, determinant, tolerance, jacobian)
        if fast is not None:
            x, converged, norm, det, J, iterations = fast
            return _solution(problem, alpha, x, converged, norm, det, iterations, J)
    U = problem.unknowns
    scale = problem.configuration_scales()
    steps = 1e-7 * scale
    columns = _difference_columns(steps)
    converged = np.zeros(x.shape[:-1], dtype=bool)
    det = np.full(x.shape[:-1], np.nan)
    norm = np.full(x.shape[:-1], np.inf)
    iterations = 0

    def residuals(trial_columns):
        trial = x[..., None, :] + trial_columns
        # unloaded, the distal conditions are torques alone: the pose need not be integrated
        end, _ = integrate(problem.mesh, problem.start_state(alpha, trial), problem.loads, pose=problem.loaded)
        return problem.residual(end)

    batch = x.shape[:-1]
    J = np.full(batch + (U, U), np.nan) if jacobian is None else np.array(np.broadcast_to(jacobian, batch + (U, U)), dtype=float)
    quasi = np.all(np.isfinite(J), axis=(-2, -1))  # a Jacobian given: the first steps with it, Broyden-updated
    J_last = np.full(batch + (U, U), np.nan)
    last_norm = np.full(batch, np.inf)
    r_last, delta = np.zeros(batch + (U,)), np.zeros(batch + (U,))
    for iterations in range(1, max_iter + 1):
        # the residual first, then where a step or the determinant needs it the U nudged trajectories
        r0 = residuals(columns[..., :1, :])[..., 0, :]
        norm = np.max(np.abs(r0) / scale, axis=-1)
        converged = norm < tolerance
        item_done = converged & (iterations > min_steps)
        done = bool(np.all(item_done))
        if not determinant and done:
            break
        # a quasi-Newton step while the residual falls fast (CHORD_CONTRACTION a step), else the exact Jacobian
        with np.errstate(invalid="ignore"):
            quasi = quasi & ~item_done & ((iterations == 1) | (norm <= CHORD_CONTRACTION * last_norm))
        last_norm = norm
        if iterations > 1:  # Broyden's update along the last step: J delta = the residual's change
            dd = np.sum(delta**2, axis=-1)
            miss = r0 - r_last - np.einsum("...ij,...j->...i", J, delta)
            update = miss[..., :, None] * delta[..., None, :] / np.where(dd > 0, dd, 1.0)[..., None, None]
            J = np.where((quasi & (dd > 0))[..., None, None], J + update, J)
        r_last = np.where(quasi[..., None], r0, r_last)
        if not np.all(quasi):
            r = np.concatenate([r0[..., None, :], residuals(columns[..., 1:, :])], axis=-2)
            exact = np.swapaxes((r[..., 1:, :] - r0[..., None, :]) / steps[..., :, None], -1, -2)
            J = np.where(quasi[..., None, None], J, exact)
            J_last = np.where(quasi[..., None, None], J_last, exact)
            if determinant:
                with np.errstate(invalid="ignore", over="ignore"):  # a diverged trajectory gives NaN: not converged
                    det = np.where(quasi, det, np.linalg.det(np.where(np.isfinite(exact), exact, 0.0)))
        if done:
            break
        with np.errstate(invalid="ignore", divide="ignore"):
            delta = -np.linalg.solve(J, r0[..., None])[..., 0]
        delta = np.where(np.isfinite(delta), delta, 0.0)
        if max_step is not None:
            size = np.max(np.abs(delta) / scale, axis=-1)
            delta = delta * np.minimum(1.0, max_step / np.maximum(size, 1e-300))[..., None]
        delta = np.where(item_done[..., None], 0.0, delta)
        x = x + delta
    return _solution(problem, alpha, x, converged & np.all(np.isfinite(x), axis=-1), norm, det, iterations, J_last)


def stability_matrix(problem: RodProblem, alpha, x) -> np.ndarray:
    """The rod model's stability operator at a solution (alpha (n,), x (U,)): S (n, n) [N mm/rad].

    S_ij is how tube i's distal torque condition answers a turn of tube j at
    the start of its pre-shaped part (psi_j of eq. 3; the base torque
    tau_j(0) = c_j (psi_j - alpha_j), c_j = G J_j / L_j of the straight length
    up to there): the shooting Jacobian d r / d tau(0) times diag(c),
    with the tip's bending-moment conditions kept satisfied under load (their
    unknowns eliminated, a Schur complement). In the stiff limit of the
    curved sections the distal torque of tube i is dU/dpsi_i of eq. (3), so S
    is eq. (3)'s Hessian H (tests). det S has the sign of the shooting
    Jacobian's determinant, which the continuation watches: an eigenvalue of
    S crosses zero at a fold, where the branch ends. Central differences of
    the residual (2U trajectories).
    """
    n, U = problem.tubes.n, problem.unknowns
    J = shooting_jacobian(problem, alpha, x, central=True)
    reduced = J[:n, :n]
    if U > n:
        reduced = reduced - J[:n, n:] @ np.linalg.solve(J[n:, n:], J[n:, :n])
    # psi_i = alpha_i + tau_i(0) / c_i (``_theta_at_preshaped``): the straight length up to the pre-shaped start
    c = problem.mesh.GJ_transmission / np.reshape(problem.mesh.transmission + problem.rho, -1)[:n]
    return reduced * c[None, :]


def shooting_jacobian(problem: RodProblem, alpha, x, central: bool = False) -> np.ndarray:
    """d r / d x (..., U, U) of the distal conditions at unknowns x (..., U), inputs alpha (..., n): forward
    differences as Newton takes them (U + 1 trajectories, steps 1e-7 of the scales), or central ones (2U,
    1e-6)."""
    alpha, x = np.asarray(alpha, dtype=float), np.asarray(x, dtype=float)
    U = problem.unknowns
    h = (1e-6 if central else 1e-7) * problem.configuration_scales()
    nudges = h[..., None, :] * np.eye(U)
    columns = np.concatenate([nudges, -nudges], axis=-2) if central else _difference_columns(h)
    end, _ = integrate(problem.mesh, problem.start_state(alpha, x[..., None, :] + columns), problem.loads, pose=problem.loaded)
    r = problem.residual(end)
    if central:
        J = (r[..., :U, :] - r[..., U:, :]) / (2.0 * h[..., :, None])
    else:
        J = (r[..., 1:, :] - r[..., :1, :]) / h[..., :, None]
    return np.swapaxes(J, -1, -2)  # J[..., i, j] = d r_i / d x_j


def _difference_columns(steps: np.ndarray) -> np.ndarray:
    """The unknowns' offsets (..., U + 1, U) of a forward difference: none, then each unknown by its step."""
    U = steps.shape[-1]
    return np.concatenate([np.zeros(steps.shape[:-1] + (1, U)), steps[..., None, :] * np.eye(U)], axis=-2)


def chord_step(problem: RodProblem, alpha, x, J: np.ndarray) -> np.ndarray:
    """One Newton step x - J^-1 r(x) with a given Jacobian (..., U, U), a nearby solution's: from the solution
    of a problem a finite-difference step away it is that problem's solution to the square of the step."""
    alpha, x = np.asarray(alpha, dtype=float), np.asarray(x, dtype=float)
    end, _ = integrate(problem.mesh, problem.start_state(alpha, x[..., None, :]), problem.loads, pose=problem.loaded)
    r = problem.residual(end)[..., 0, :]
    return x - np.linalg.solve(J, r[..., None])[..., 0]


def smallest_stability_eigenvalue(S: np.ndarray) -> float:
    """The eigenvalue of a stability matrix (n, n) with the smallest real part (its real part) [N mm/rad]:
    positive on a stable branch, zero at a fold. S need not be symmetric; an eigenvalue that crosses zero is real."""
    return float(np.min(np.linalg.eigvals(S).real))


def _solution(problem: RodProblem, alpha, x, converged, norm, det, iterations, jacobian=None) -> DistributedSolution:
    n = problem.tubes.n
    theta0 = alpha + x[..., :n] * problem.mesh.transmission / problem.mesh.GJ_transmission
    theta_pre = _theta_at_preshaped(problem, alpha, x)
    return DistributedSolution(x, converged, norm, det, theta0, theta_pre, iterations, jacobian)


def _theta_at_preshaped(problem: RodProblem, alpha, x) -> np.ndarray:
    """theta_i at s = rho_i: the transmission is straight up to there, so theta is linear in s."""
    n = problem.tubes.n
    GJ = problem.mesh.GJ_transmission
    return alpha + x[..., :n] * (problem.mesh.transmission + problem.rho) / GJ


@dataclass(frozen=True)
class RodShape:
    """Backbone of one solved configuration: s (P,), p (P, 3), R (P, 3, 3) the backbone (Bishop) frames,
    theta (P, n), tau (P, n)."""

    s: np.ndarray
    p: np.ndarray
    R: np.ndarray
    theta: np.ndarray
    tau: np.ndarray
    end_s: np.ndarray  # (n,) each tube's distal end
    ends: np.ndarray  # (n, 3)
    energy: float  # [mJ]

    @property
    def T_tip(self) -> np.ndarray:
        """The tip pose (4, 4): the innermost tube's material frame at its distal end (``core.kinematics``)."""
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = material_rotations(self.R[-1], self.theta[-1, -1]), self.p[-1]
        return T


def rod_shape(problem: RodProblem, alpha, x, with_energy: bool = True) -> RodShape:
    """Integrate one solved configuration (rho (n,), alpha (n,), x (U,)) recording the backbone.

    Without ``with_energy`` the energy is NaN (it costs more than the shape).
    """
    alpha = np.asarray(alpha, dtype=float)
    start = problem.start_state(alpha, np.asarray(x, dtype=float)[None])
    s_nodes, stacked, layout = integrate_nodes(problem.mesh, start, problem.loads)
    y = stacked.reshape(-1, stacked.shape[-1])
    n = layout.n
    s = np.ravel(s_nodes)
    p = y[:, layout.p:layout.p + 3].copy()
    R = y[:, layout.R:layout.R + 9].reshape(-1, 3, 3).copy()
    theta = y[:, layout.theta:layout.theta + n].copy()
    tau = y[:, layout.tau:layout.tau + n].copy()
    end_s = problem.rho + problem.tubes.preshaped_lengths
    ends = np.array([p[np.argmin(np.abs(s - e))] for e in end_s])
    energy = float("nan")
    if with_energy:
        nodes = [(s_nodes[..., q], layout.unpack(stacked[..., q, :], problem.loads.any)) for q in range(stacked.shape[-2])]
        energy = _elastic_energy(problem, nodes, alpha, x)
    return RodShape(s, p, R, theta, tau, end_s, ends, energy)


def _elastic_energy(problem: RodProblem, nodes, alpha, x) -> float:
    """Bending plus torsion energy [mJ]: transmissions in closed form, the rest by the trapezoid rule."""
    mesh = problem.mesh
    n = problem.tubes.n
    tau0 = np.asarray(x)[:n]
    total = float(np.sum(0.5 * tau0**2 * mesh.transmission / mesh.GJ_transmission))
    offset = 0
    for j in range(mesh.links.ell.shape[-1]):
        count = int(mesh.substeps[j])
        h = mesh.links.ell[j] / count
        segment = nodes[offset: offset + count + 1]
        offset += count
        if h == 0:
            continue
        K, GJ, k = mesh.K[:, j], mesh.GJ[:, j], mesh.k[:, j]
        K_total = max(np.sum(K), 1e-300)
        values = []
        for _, st in segment:
            theta, tau = st.theta[0], st.tau[0]
            w_star = np.stack([-k * np.sin(theta), k * np.cos(theta)], axis=-1)
            w = np.sum(K[:, None] * w_star, axis=0)
            if st.m is not None:
                w = w + (st.R[0].T @ st.m[0])[:2]
            w = w / K_total
            bending = 0.5 * np.sum(K * np.sum((w - w_star) ** 2, axis=-1))
            values.append(bending + 0.5 * np.sum(tau**2 / GJ))
        total += float(np.trapz(values, dx=h)) if hasattr(np, "trapz") else float(np.trapezoid(values, dx=h))
    return total


def positions_at(shape: RodShape, s_query) -> np.ndarray:
    """Backbone positions (M, 3) [mm] at arc lengths ``s_query`` (M,), by cubic Hermite between nodes.

    The nodes carry positions and tangents (R e3), so the interpolation error
    is fourth order in the node spacing (about 1e-7 mm at 2 mm steps).
    """
    s_query = np.asarray(s_query, dtype=float)
    return _positions_between_nodes(shape.s[None], shape.p[None], shape.R[None], np.zeros(len(s_query), dtype=int), s_query)


def rotations_at(shape: RodShape, s_query, tube) -> np.ndarray:
    """Material frames (M, 3, 3) of tubes ``tube`` (M,) (0-based) at arc lengths ``s_query`` (M,): the backbone
    frames interpolated at constant angular rate between nodes, turned by the tube's angle there (linear
    between nodes; both exact at the nodes, where distal ends lie)."""
    s_query = np.asarray(s_query, dtype=float)
    config = np.zeros(len(s_query), dtype=int)
    R = _rotations_between_nodes(shape.s[None], shape.R[None], config, s_query)
    return material_rotations(R, _angles_between_nodes(shape.s[None], shape.theta[None], config, s_query, tube))


def backbone_frames(batches, config: np.ndarray, s_query: np.ndarray, tube: np.ndarray):
    """Positions (Q, 3) and the material frames (Q, 3, 3) of tubes ``tube`` (Q,) at arc lengths ``s_query`` (Q,)
    on the backbones of configurations ``config`` (Q,), and every backbone's node positions (a list, (P, 3)
    each): ``positions_at`` and ``rotations_at`` for many at once. ``batches`` are (problem, alpha (K, n),
    x (K, U)): solutions at one translation, or at the K translations of a problem's K configurations;
    configurations are numbered through the batches in order.

    Each batch is integrated in one call; the interpolation runs once for every query (the backbones' nodes
    padded to one count by repeating their last node: a zero-length interval, stepped past)."""
    s_rows, p_rows, R_rows, theta_rows = [], [], [], []
    for problem, alpha, x in batches:
        start = problem.start_state(np.asarray(alpha, dtype=float), np.asarray(x, dtype=float)[:, None, :])
        s_nodes, stacked, layout = integrate_nodes(problem.mesh, start, problem.loads)
        s = s_nodes.reshape(len(alpha), -1)
        nodes = stacked.reshape(s.shape + (-1,))
        s_rows.append(s)
        p_rows.append(nodes[:, :, layout.p:layout.p + 3])
        R_rows.append(nodes[:, :, layout.R:layout.R + 9].reshape(s.shape + (3, 3)))
        theta_rows.append(nodes[:, :, layout.theta:layout.theta + layout.n])
    width = max(len(s[0]) for s in s_rows)

    def padded(rows):
        return np.concatenate([np.concatenate([a, np.repeat(a[:, -1:], width - a.shape[1], axis=1)], axis=1)
                               for a in rows])

    s, p, R, theta = padded(s_rows), padded(p_rows), padded(R_rows), padded(theta_rows)
    config, s_query = np.asarray(config, dtype=int), np.asarray(s_query, dtype=float)
    backbones = [nodes[i] for nodes in p_rows for i in range(len(nodes))]
    frames = material_rotations(_rotations_between_nodes(s, R, config, s_query),
                                _angles_between_nodes(s, theta, config, s_query, tube))
    return _positions_between_nodes(s, p, R, config, s_query), frames, backbones


def _angles_between_nodes(s, theta, config, s_query, tube) -> np.ndarray:
    """Angles (Q,) [rad] of tubes ``tube`` (Q,), linear between the nodes s (K, P) of theta (K, P, n)."""
    j, _, u = _node_interval(s, config, s_query)
    tube = np.broadcast_to(np.asarray(tube, dtype=int), config.shape)
    return (1.0 - u) * theta[config, j, tube] + u * theta[config, j + 1, tube]


def _node_interval(s: np.ndarray, config: np.ndarray, s_query: np.ndarray):
    """For queries on the nodes s (K, P) of configurations ``config`` (Q,): the node before each (Q,), the
    interval's length and the fraction into it."""
    rows = s[config]
    s_query = np.clip(s_query, rows[:, 0], rows[:, -1])
    j = np.clip(np.sum(rows <= s_query[:, None], axis=1) - 1, 0, rows.shape[1] - 2)
    # zero-length links repeat a node: step past them
    at = np.arange(len(rows))
    h = rows[at, j + 1] - rows[at, j]
    u = np.where(h > 0, (s_query - rows[at, j]) / np.where(h > 0, h, 1.0), 0.0)
    return j, h, u


def _positions_between_nodes(s, p, R, config, s_query) -> np.ndarray:
    """Cubic Hermite positions (Q, 3) on backbones p (K, P, 3), R (K, P, 3, 3) with nodes at s (K, P)."""
    j, h, u = _node_interval(s, config, s_query)
    u = u[:, None]
    p0, p1 = p[config, j], p[config, j + 1]
    t0, t1 = R[config, j, :, 2] * h[:, None], R[config, j + 1, :, 2] * h[:, None]
    return ((2 * u**3 - 3 * u**2 + 1) * p0 + (u**3 - 2 * u**2 + u) * t0
            + (-2 * u**3 + 3 * u**2) * p1 + (u**3 - u**2) * t1)


def _proper_rotations(R: np.ndarray) -> np.ndarray:
    """(M,) which of the frames (M, 3, 3) are rotations (finite, orthonormal, right-handed)."""
    finite = np.all(np.isfinite(R), axis=(1, 2))
    safe = np.where(finite[:, None, None], R, np.eye(3))
    with np.errstate(over="ignore", invalid="ignore"):  # entries so large that R^T R overflows: not a rotation
        orthonormal = np.max(np.abs(np.swapaxes(safe, 1, 2) @ safe - np.eye(3)), axis=(1, 2)) < 1e-6
        proper = np.linalg.det(safe) > 0
    return finite & orthonormal & proper


def _rotations_between_nodes(s, R, config, s_query) -> np.ndarray:
    """Rotations (Q, 3, 3) on backbones R (K, P, 3, 3) with nodes at s (K, P), at constant rate between nodes."""
    j, _, u = _node_interval(s, config, s_query)
    R0, R1 = R[config, j], R[config, j + 1]
    out = np.full(R0.shape, np.nan)
    # a failed solve leaves NaN frames: they stay NaN, as its positions do
    ok = _proper_rotations(R0) & _proper_rotations(R1)
    # a query on a node (every distal end; the arc lengths summed along the mesh may miss it by rounding)
    # is that node's frame
    first, last = ok & (u < 1e-9), ok & (u > 1.0 - 1e-9)
    out[first] = R0[first]
    out[last] = R1[last]
    between = ok & ~first & ~last
    if between.any():
        step = _rotation_vector(np.einsum("mji,mjk->mik", R0[between], R1[between]))
        out[between] = R0[between] @ _rotation_matrix(step * u[between, None])
    return out


def _rotation_vector(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (M, 3) of rotations (M, 3, 3) by less than pi (the log map; adjacent nodes turn little).

    >>> v = np.array([[0.1, -0.2, 0.05]])
    >>> bool(np.allclose(_rotation_vector(_rotation_matrix(v)), v))
    True
    """
    angle = np.arccos(np.clip(0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0), -1.0, 1.0))
    axis_sin = 0.5 * np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    small = angle < 1e-6
    factor = np.where(small, 1.0 + angle**2 / 6.0, angle / np.where(small, 1.0, np.sin(angle)))
    return axis_sin * factor[:, None]


def _rotation_matrix(v: np.ndarray) -> np.ndarray:
    """Rotations (M, 3, 3) of rotation vectors (M, 3) (Rodrigues' formula)."""
    angle = np.linalg.norm(v, axis=1)
    small = angle < 1e-6
    a = np.where(small, 1.0 - angle**2 / 6.0, np.sin(angle) / np.where(small, 1.0, angle))
    b = np.where(small, 0.5 - angle**2 / 24.0, (1.0 - np.cos(angle)) / np.where(small, 1.0, angle**2))
    K = np.zeros((len(v), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)
