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
``K_i``         bending stiffness E_i I_i; ``W`` = sum of K_i over the tubes present
``n, m``        internal force [N] and moment [N mm] of the whole cross-section,
                in the base frame

Equations (per unit arc length):

    w       = (m_body + sum_i K_i w_i*) / W           bending, moments balanced
    tau_i'  = K_i (w x w_i*)_z                         each tube's torsional balance
    theta_i' = tau_i / GJ_i(s)
    p' = R e3,   R' = R [w]x,   n' = -f,   m' = -p' x n

Unloaded, w = sum_j K_j w_j* / W and the torque law becomes
tau_i' = sum_j a_ij sin(theta_i - theta_j) with a_ij = K_i K_j k_i k_j / W: the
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
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field

import numpy as np

from .compiled import CACHE_COMPILED, njit
from .continuation import (
    BRANCH_JUMP_LIMIT_RAD,
    DEFAULT_MAX_STEP_MM,
    DEFAULT_MAX_STEP_RAD,
    DEFAULT_SNAP_RESOLUTION_RAD,
    LEAD_IN_SEGMENT,
    Snap,
    follow_branches,
)
from .links import Links, links_from_translations
from .loads import NO_LOADS, Loads
from .tubes import STIFF_SCALE, TubeSet

DEFAULT_STEP_MM = 2.0
NEWTON_TOLERANCE = 1e-10  # relative to the torque and force scales
MAX_NEWTON_ITERATIONS = 30




@dataclass(frozen=True)
class Mesh:
    """The links of eq. (1) split into ``substeps`` equal RK4 steps each.

    Arrays have the configurations' leading dims (...): ``K``, ``GJ``, ``k``
    (..., n, m); ``mass`` (..., m) [kg/mm]; ``transmission`` (..., n) [mm].
    """

    links: Links
    substeps: np.ndarray  # (..., m) RK4 steps per link
    K: np.ndarray  # bending stiffness of each tube present [N mm^2]
    GJ: np.ndarray  # torsional stiffness, scaled in the pre-shaped part [N mm^2]
    k: np.ndarray  # precurvature [1/mm]
    mass: np.ndarray  # mass per unit length of the tubes present [kg/mm]
    transmission: np.ndarray  # straight length from each actuator to s = 0 [mm]
    GJ_transmission: np.ndarray  # (n,) [N mm^2]

    @property
    def end_s(self) -> np.ndarray:
        return self.links.end[..., -1]

    @functools.cached_property
    def kernel_arrays(self) -> tuple[np.ndarray, ...]:
        """(ell, K, GJ, k, mass, substeps) flattened over the configurations, contiguous, for the kernel."""
        configs = self.end_s.shape
        C = max(int(np.prod(configs)), 1)
        m = self.links.ell.shape[-1]
        n = self.K.shape[-2]

        def flat(a, tail):
            return np.ascontiguousarray(np.broadcast_to(a, configs + tail).reshape((C,) + tail))
        return (flat(self.links.ell, (m,)), flat(self.K, (n, m)), flat(self.GJ, (n, m)), flat(self.k, (n, m)),
                flat(self.mass, (m,)), flat(self.substeps, (m,)))


def build_mesh(tubes: TubeSet, rho, curved_torsion_scale: float = 1.0, step_mm: float = DEFAULT_STEP_MM) -> Mesh:
    """Integration mesh for translations ``rho`` (..., n) [mm]."""
    rho = np.asarray(rho, dtype=float)
    links = links_from_translations(tubes, rho)
    substeps = np.maximum(1, np.ceil(links.ell / step_mm - 1e-9)).astype(np.int64)
    present = links.present.astype(float)
    K = tubes.K[:, None] * present
    GJ0 = np.array([t.G * t.J for t in tubes.tubes])
    preshaped = links.start[..., None, :] >= rho[..., :, None] - 1e-9
    own = np.array([t.curved_torsion_scale for t in tubes.tubes])[:, None]
    GJ = GJ0[:, None] * np.where(preshaped, own * curved_torsion_scale, 1.0)
    mass = np.einsum("i,...ij->...j", np.array([t.mass_per_length for t in tubes.tubes]), present)
    transmission = np.array([t.L for t in tubes.tubes]) - rho
    return Mesh(links, substeps, K, GJ, links.k * present, mass, transmission, GJ0)


@dataclass
class State:
    """Rod state at one arc length for a batch (..., S) of trajectories per configuration."""

    theta: np.ndarray  # (..., S, n)
    tau: np.ndarray  # (..., S, n)
    p: np.ndarray | None = None  # (..., S, 3)
    R: np.ndarray | None = None  # (..., S, 3, 3)
    n: np.ndarray | None = None  # (..., S, 3)
    m: np.ndarray | None = None  # (..., S, 3)


@njit(cache=CACHE_COMPILED)
def _rates(y, dy, n, K, GJ, k, mass, gravity, loaded):
    """Right-hand side of the rod equations (module docstring) for one link's coefficients.

    y = [theta (n), tau (n), p (3), R (9, row-major), force (3), moment (3)].
    """
    W = 0.0
    wx = 0.0
    wy = 0.0
    for i in range(n):
        W += K[i]
        wx -= K[i] * k[i] * np.sin(y[i])
        wy += K[i] * k[i] * np.cos(y[i])
    r = 2 * n + 3
    if loaded:
        f = r + 9
        mm = f + 3
        wx += y[r + 0] * y[mm] + y[r + 3] * y[mm + 1] + y[r + 6] * y[mm + 2]
        wy += y[r + 1] * y[mm] + y[r + 4] * y[mm + 1] + y[r + 7] * y[mm + 2]
    if W > 0.0:
        wx /= W
        wy /= W
    for i in range(n):
        dy[i] = y[n + i] / GJ[i]
        # tau_i' = K_i (w x w_i*)_z with w_i* = k_i (-sin, cos)
        dy[n + i] = K[i] * k[i] * (wx * np.cos(y[i]) + wy * np.sin(y[i]))
    for row in range(3):
        col0, col1, col2 = y[r + 3 * row], y[r + 3 * row + 1], y[r + 3 * row + 2]
        dy[2 * n + row] = col2  # p' = R e3
        dy[r + 3 * row] = -col2 * wy  # R' = R [w]x, w = (wx, wy, 0)
        dy[r + 3 * row + 1] = col2 * wx
        dy[r + 3 * row + 2] = col0 * wy - col1 * wx
    f = r + 9
    mm = f + 3
    if loaded:
        tx, ty, tz = y[r + 2], y[r + 5], y[r + 8]
        nx, ny, nz = y[f], y[f + 1], y[f + 2]
        for a in range(3):
            dy[f + a] = -mass * gravity[a]
        dy[mm] = -(ty * nz - tz * ny)  # m' = -p' x n
        dy[mm + 1] = -(tz * nx - tx * nz)
        dy[mm + 2] = -(tx * ny - ty * nx)
    else:
        for a in range(6):
            dy[f + a] = 0.0


@njit(cache=CACHE_COMPILED)
def _integrate_kernel(config, y0, ell, K, GJ, k, mass, gravity, substeps, loaded, record, out, nodes, node_s):
    """Fixed-step RK4 of every trajectory t (its configuration ``config[t]``) from s = 0 to the end.

    Link j of configuration c takes ``substeps[c, j]`` equal steps.
    """
    T, size = y0.shape
    n = K.shape[1]
    links = ell.shape[1]
    k1 = np.empty(size)
    k2 = np.empty(size)
    k3 = np.empty(size)
    k4 = np.empty(size)
    tmp = np.empty(size)
    for t in range(T):
        c = config[t]
        y = y0[t].copy()
        node = 0
        s_now = 0.0
        if record:
            nodes[t, 0] = y
            node_s[t, 0] = 0.0
        for j in range(links):
            q = substeps[c, j]
            h = ell[c, j] / q
            if h == 0.0 and not record:
                continue
            Kj = K[c, :, j]
            GJj = GJ[c, :, j]
            kj = k[c, :, j]
            mj = mass[c, j]
            for _ in range(q):
                _rates(y, k1, n, Kj, GJj, kj, mj, gravity, loaded)
                for a in range(size):
                    tmp[a] = y[a] + 0.5 * h * k1[a]
                _rates(tmp, k2, n, Kj, GJj, kj, mj, gravity, loaded)
                for a in range(size):
                    tmp[a] = y[a] + 0.5 * h * k2[a]
                _rates(tmp, k3, n, Kj, GJj, kj, mj, gravity, loaded)
                for a in range(size):
                    tmp[a] = y[a] + h * k3[a]
                _rates(tmp, k4, n, Kj, GJj, kj, mj, gravity, loaded)
                for a in range(size):
                    y[a] += h * (k1[a] + 2.0 * k2[a] + 2.0 * k3[a] + k4[a]) / 6.0
                node += 1
                s_now += h
                if record:
                    nodes[t, node] = y
                    node_s[t, node] = s_now
        if record:
            for extra in range(node + 1, nodes.shape[1]):  # shorter meshes of a batch repeat their end
                nodes[t, extra] = y
                node_s[t, extra] = s_now
        out[t] = y


def integrate(mesh: Mesh, start: State, loads: Loads = NO_LOADS, record: bool = False) -> tuple[State, list[tuple[np.ndarray, State]]]:
    """RK4 from s = 0 to the distal end; the end state, and (s, state) at every node if ``record``.

    ``start`` has a trajectory axis after the configurations' dims: theta
    (..., S, n). Missing p, R, n, m start at 0, I, 0, 0. The pose is always
    integrated; force and moment only under load.
    """
    lead = start.theta.shape[:-1]
    n = start.theta.shape[-1]
    configs = mesh.end_s.shape
    T = int(np.prod(lead))
    S = T // max(int(np.prod(configs)), 1)
    y0 = np.zeros(lead + (2 * n + 18,))
    y0[..., :n], y0[..., n:2 * n] = start.theta, start.tau
    y0[..., 2 * n + 3:2 * n + 12] = np.eye(3).ravel() if start.R is None else start.R.reshape(lead + (9,))
    if start.p is not None:
        y0[..., 2 * n:2 * n + 3] = start.p
    if start.n is not None:
        y0[..., 2 * n + 12:2 * n + 15] = start.n
        y0[..., 2 * n + 15:] = start.m
    y0 = y0.reshape(T, -1)
    config = np.repeat(np.arange(max(int(np.prod(configs)), 1)), S)
    ell, K, GJ, k, mass, substeps = mesh.kernel_arrays
    out = np.empty_like(y0)
    P = 1 + int(np.max(np.sum(substeps, axis=-1)))
    nodes = np.empty((T, P, y0.shape[1]) if record else (1, 1, 1))
    node_s = np.empty((T, P) if record else (1, 1))
    _integrate_kernel(config, y0, ell, K, GJ, k, mass, np.asarray(loads.gravity, dtype=float), substeps,
                      loads.any, record, out, nodes, node_s)
    end = _unpack(out.reshape(lead + (-1,)), n, loads.any)
    if not record:
        return end, []
    stacked = nodes.reshape(lead + (P, -1))
    s_nodes = node_s.reshape(lead + (P,))
    return end, [(s_nodes[..., q], _unpack(stacked[..., q, :], n, loads.any)) for q in range(P)]


def _unpack(y: np.ndarray, n: int, loaded: bool) -> State:
    lead = y.shape[:-1]
    r = 2 * n + 3
    return State(y[..., :n], y[..., n:2 * n], y[..., 2 * n:r], y[..., r:r + 9].reshape(lead + (3, 3)),
                 y[..., r + 9:r + 12] if loaded else None, y[..., r + 12:r + 15] if loaded else None)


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


@dataclass
class RodProblem:
    """One tube set at translations rho (..., n), with loads and the curved-torsion scale."""

    tubes: TubeSet
    rho: np.ndarray
    loads: Loads = NO_LOADS
    curved_torsion_scale: float = 1.0
    step_mm: float = DEFAULT_STEP_MM
    mesh: Mesh = field(init=False)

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

    def scales(self) -> np.ndarray:
        """Typical sizes of the unknowns (for steps and tolerances), (U,)."""
        torque = np.max(self.mesh.GJ_transmission / np.maximum(np.max(self.mesh.transmission), 1.0))
        out = [torque] * self.tubes.n
        if self.loaded:
            out += [float(np.max(np.sum(self.mesh.K, axis=-2) * np.max(np.abs(self.mesh.k))) + 1.0)] * 2
        return np.array(out)


def lumped_guess(problem: RodProblem, alpha: np.ndarray, psi: np.ndarray | None = None) -> np.ndarray:
    """Shooting unknowns from the transmission model: tau_i(0) = c_i (psi_i - alpha_i), m(0) from a straight rod."""
    from .equilibrium import solve_equilibrium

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
              max_step: float | None = None) -> DistributedSolution:
    """Newton shooting for the configurations of ``problem`` at inputs alpha (..., n) [rad].

    ``guess``: shooting unknowns (..., U) to start from (a warm start along a
    path); by default the transmission model's equilibrium. ``max_step``
    bounds each Newton step relative to the unknowns' scales.
    """
    alpha = np.asarray(alpha, dtype=float)
    x = lumped_guess(problem, alpha) if guess is None else np.array(guess, dtype=float)
    U = problem.unknowns
    scale = problem.scales()
    steps = 1e-7 * scale
    columns = np.concatenate([np.zeros((1, U)), np.diag(steps)])
    converged = np.zeros(x.shape[:-1], dtype=bool)
    det = np.full(x.shape[:-1], np.nan)
    norm = np.full(x.shape[:-1], np.inf)
    iterations = 0
    for iterations in range(1, max_iter + 1):
        trial = x[..., None, :] + columns
        end, _ = integrate(problem.mesh, problem.start_state(alpha, trial), problem.loads)
        r = problem.residual(end)
        r0 = r[..., 0, :]
        J = np.swapaxes((r[..., 1:, :] - r0[..., None, :]) / steps[:, None], -1, -2)
        norm = np.max(np.abs(r0) / scale, axis=-1)
        with np.errstate(invalid="ignore", over="ignore"):  # a diverged trajectory gives NaN: not converged
            det = np.linalg.det(np.where(np.isfinite(J), J, 0.0))
        converged = norm < NEWTON_TOLERANCE
        if np.all(converged):
            break
        with np.errstate(invalid="ignore", divide="ignore"):
            delta = -np.linalg.solve(J, r0[..., None])[..., 0]
        delta = np.where(np.isfinite(delta), delta, 0.0)
        if max_step is not None:
            size = np.max(np.abs(delta) / scale, axis=-1)
            delta = delta * np.minimum(1.0, max_step / np.maximum(size, 1e-300))[..., None]
        x = np.where(converged[..., None], x, x + delta)
    n = problem.tubes.n
    theta0 = alpha + x[..., :n] * problem.mesh.transmission / problem.mesh.GJ_transmission
    theta_pre = _theta_at_preshaped(problem, alpha, x)
    return DistributedSolution(x, converged & np.all(np.isfinite(x), axis=-1), norm, det, theta0, theta_pre, iterations)


def _theta_at_preshaped(problem: RodProblem, alpha, x) -> np.ndarray:
    """theta_i at s = rho_i: the transmission is straight up to there, so theta is linear in s."""
    n = problem.tubes.n
    GJ = problem.mesh.GJ_transmission
    return alpha + x[..., :n] * (problem.mesh.transmission + problem.rho) / GJ


@dataclass(frozen=True)
class RodShape:
    """Backbone of one solved configuration: s (P,), p (P, 3), R (P, 3, 3), theta (P, n), tau (P, n)."""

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
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.R[-1], self.p[-1]
        return T


def rod_shape(problem: RodProblem, alpha, x, with_energy: bool = True) -> RodShape:
    """Integrate one solved configuration (rho (n,), alpha (n,), x (U,)) recording the backbone.

    Without ``with_energy`` the energy is NaN (it costs more than the shape).
    """
    alpha = np.asarray(alpha, dtype=float)
    start = problem.start_state(alpha, np.asarray(x, dtype=float)[None])
    _, nodes = integrate(problem.mesh, start, problem.loads, record=True)
    s = np.array([float(np.ravel(sv)[0]) for sv, _ in nodes])
    p = np.array([st.p[0] for _, st in nodes])
    R = np.array([st.R[0] for _, st in nodes])
    theta = np.array([st.theta[0] for _, st in nodes])
    tau = np.array([st.tau[0] for _, st in nodes])
    end_s = problem.rho + problem.tubes.preshaped_lengths
    ends = np.array([p[np.argmin(np.abs(s - e))] for e in end_s])
    energy = _elastic_energy(problem, nodes, alpha, x) if with_energy else float("nan")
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
        W = max(np.sum(K), 1e-300)
        values = []
        for _, st in segment:
            theta, tau = st.theta[0], st.tau[0]
            w_star = np.stack([-k * np.sin(theta), k * np.cos(theta)], axis=-1)
            w = np.sum(K[:, None] * w_star, axis=0)
            if st.m is not None:
                w = w + (st.R[0].T @ st.m[0])[:2]
            w = w / W
            bending = 0.5 * np.sum(K * np.sum((w - w_star) ** 2, axis=-1))
            values.append(bending + 0.5 * np.sum(tau**2 / GJ))
        total += float(np.trapz(values, dx=h)) if hasattr(np, "trapz") else float(np.trapezoid(values, dx=h))
    return total


CONTINUATION_ITERATIONS = 8


@dataclass
class RodPath:
    """The rod model along a path of K waypoints: unknowns x (K, U), psi (K, n) at each pre-shaped start."""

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
    Jacobian's determinant, and whether the last solve converged. A step is
    accepted only if Newton converges nearby with the determinant's sign
    unchanged (its sign flips at a fold, where the branch ends).
    """

    def __init__(self, tubes: TubeSet, mechanics: str, loads: Loads, step_mm: float):
        self.tubes, self.mechanics, self.loads, self.step_mm = tubes, mechanics, loads, step_mm
        self._problems: dict[bytes, RodProblem] = {}

    def problem_at(self, rho) -> RodProblem:
        key = np.round(rho, 12).tobytes()
        if key not in self._problems:
            self._problems[key] = rod_problem_for(self.tubes, rho, self.mechanics, self.loads, self.step_mm)
        return self._problems[key]

    def solve(self, rho, alpha, x=None, iterations: int = MAX_NEWTON_ITERATIONS) -> DistributedSolution:
        return solve_rod(self.problem_at(rho), alpha, guess=x, max_iter=iterations, max_step=0.5)

    def pack(self, sol: DistributedSolution) -> np.ndarray:
        return np.concatenate([sol.x, sol.theta_preshaped, [np.sign(sol.jacobian_det), float(bool(sol.converged))]])

    def unpack(self, state: np.ndarray):
        """x, psi, determinant sign, converged of one state."""
        U = self.tubes.n + (2 if self.loads.any else 0)
        return state[:U], state[U:-2], state[-2], bool(state[-1])

    def prepare(self, segment) -> None:
        pass

    def step(self, segment, t, index, state):
        new, ok = state.copy(), np.zeros(len(index), dtype=bool)
        for q, i in enumerate(index):
            rho, alpha = segment.joints(t[q:q + 1], index[q:q + 1])
            x, psi, sign, _ = self.unpack(state[q])
            sol = self.solve(rho[0], alpha[0], x, CONTINUATION_ITERATIONS)
            ok[q] = bool(sol.converged and np.sign(sol.jacobian_det) == sign
                         and np.max(np.abs(sol.theta_preshaped - psi)) <= BRANCH_JUMP_LIMIT_RAD)
            if ok[q]:
                new[q] = self.pack(sol)
        return new, ok

    def fall(self, segment, t, index, state):
        from .equilibrium import coupling_at, descend_to_minimum

        new, landed = state.copy(), np.zeros(len(index), dtype=bool)
        for q in range(len(index)):
            rho, alpha = segment.joints(t[q:q + 1], index[q:q + 1])
            _, psi, sign, _ = self.unpack(state[q])
            psi_fallen = descend_to_minimum(psi, alpha[0], coupling_at(self.tubes, rho[0]))
            sol = _fall(self.problem_at(rho[0]), alpha[0], psi_fallen, self.stable_sign)
            new[q], landed[q] = self.pack(sol), bool(sol.converged)
        return new, landed

    def psi(self, state):
        U = self.tubes.n + (2 if self.loads.any else 0)
        return state[..., U:-2]

    def snaps(self, segment, index, t_before, t_after, before, after):
        out = []
        for q in range(len(index)):
            rho_l, alpha_l = segment.joints(t_before[q:q + 1], index[q:q + 1])
            rho_h, alpha_h = segment.joints(t_after[q:q + 1], index[q:q + 1])
            x_l, psi_l, _, _ = self.unpack(before[q])
            x_h, psi_h, _, _ = self.unpack(after[q])
            shape_l = rod_shape(self.problem_at(rho_l[0]), alpha_l[0], x_l)
            shape_h = rod_shape(self.problem_at(rho_h[0]), alpha_h[0], x_h)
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
            out[q] = self.pack(sol)
            out[q, -2] = sign
        return out


def follow_rod_path(tubes: TubeSet, rho_path, alpha_path, mechanics: str = "distributed", loads: Loads = NO_LOADS,
                    max_step_rad: float = DEFAULT_MAX_STEP_RAD, max_step_mm: float = DEFAULT_MAX_STEP_MM,
                    snap_resolution_rad: float = DEFAULT_SNAP_RESOLUTION_RAD, step_mm: float = DEFAULT_STEP_MM) -> RodPath:
    """Continuation of the rod model along one path (K, n) [mm, rad], by the engine of ``core.continuation``.

    Where the branch ends the robot falls to the minimum below: the
    transmission model's downhill minimum from the last tube angles is the
    guess for Newton. The first waypoint is reached from the aligned state
    (every alpha = alpha_1), whose determinant sign marks the stable branch.
    """
    rho_path = np.asarray(rho_path, dtype=float)
    alpha_path = np.asarray(alpha_path, dtype=float)
    K, n = rho_path.shape
    model = RodBranches(tubes, mechanics, loads, step_mm)
    if mechanics == "rigid":
        # theta = alpha: no branch to follow, every waypoint is solved on its own
        out = [model.solve(rho_path[k], alpha_path[k]) for k in range(K)]
        converged = np.array([bool(s.converged) for s in out])
        return RodPath(np.array([s.x for s in out]), np.array([s.theta_preshaped for s in out]), converged, converged,
                       [], [model.problem_at(rho_path[k]) for k in range(K)])
    aligned = np.full(n, alpha_path[0, 0])
    start = model.solve(rho_path[0], aligned)
    model.stable_sign = np.sign(start.jacobian_det)
    states, snaps = follow_branches(
        model, np.concatenate([rho_path[:1], rho_path])[:, None, :], np.concatenate([aligned[None], alpha_path])[:, None, :],
        model.pack(start)[None], max_step_rad=max_step_rad, max_step_mm=max_step_mm,
        snap_resolution_rad=snap_resolution_rad, first_segment=LEAD_IN_SEGMENT)
    parts = [model.unpack(states[k + 1, 0]) for k in range(K)]
    x = np.array([p[0] for p in parts])
    psi = np.array([p[1] for p in parts])
    converged = np.array([p[3] for p in parts])
    stable = converged & np.array([p[2] == model.stable_sign for p in parts])
    return RodPath(x, psi, converged, stable, snaps, [model.problem_at(rho_path[k]) for k in range(K)])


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


def positions_at(shape: RodShape, s_query) -> np.ndarray:
    """Backbone positions (M, 3) [mm] at arc lengths ``s_query`` (M,), by cubic Hermite between nodes.

    The nodes carry positions and tangents (R e3), so the interpolation error
    is fourth order in the node spacing (about 1e-7 mm at 2 mm steps).
    """
    s_query = np.clip(np.asarray(s_query, dtype=float), shape.s[0], shape.s[-1])
    j = np.clip(np.searchsorted(shape.s, s_query, side="right") - 1, 0, len(shape.s) - 2)
    # zero-length links repeat a node: step past them
    h = shape.s[j + 1] - shape.s[j]
    safe_h = np.where(h > 0, h, 1.0)
    u = np.where(h > 0, (s_query - shape.s[j]) / safe_h, 0.0)[:, None]
    p0, p1 = shape.p[j], shape.p[j + 1]
    t0, t1 = shape.R[j, :, 2] * h[:, None], shape.R[j + 1, :, 2] * h[:, None]
    return ((2 * u**3 - 3 * u**2 + 1) * p0 + (u**3 - 2 * u**2 + u) * t0
            + (-2 * u**3 + 3 * u**2) * p1 + (u**3 - u**2) * t1)


def _proper_rotations(R: np.ndarray) -> np.ndarray:
    """(M,) which of the frames (M, 3, 3) are rotations (finite, orthonormal, right-handed)."""
    finite = np.all(np.isfinite(R), axis=(1, 2))
    safe = np.where(finite[:, None, None], R, np.eye(3))
    orthonormal = np.max(np.abs(np.swapaxes(safe, 1, 2) @ safe - np.eye(3)), axis=(1, 2)) < 1e-6
    return finite & orthonormal & (np.linalg.det(safe) > 0)


def rotations_at(shape: RodShape, s_query) -> np.ndarray:
    """Backbone rotations (M, 3, 3) at arc lengths ``s_query`` (M,): the nodes' frames, interpolated
    at constant angular rate between nodes (exact at the nodes, where distal ends lie)."""
    from scipy.spatial.transform import Rotation

    s_query = np.clip(np.asarray(s_query, dtype=float), shape.s[0], shape.s[-1])
    j = np.clip(np.searchsorted(shape.s, s_query, side="right") - 1, 0, len(shape.s) - 2)
    h = shape.s[j + 1] - shape.s[j]
    u = np.where(h > 0, (s_query - shape.s[j]) / np.where(h > 0, h, 1.0), 0.0)
    R0, R1 = shape.R[j], shape.R[j + 1]
    out = np.full(R0.shape, np.nan)
    # a failed solve leaves NaN frames: they stay NaN, as its positions do
    ok = _proper_rotations(R0) & _proper_rotations(R1)
    if ok.any():
        step = Rotation.from_matrix(np.einsum("mji,mjk->mik", R0[ok], R1[ok])).as_rotvec()
        out[ok] = R0[ok] @ Rotation.from_rotvec(step * u[ok, None]).as_matrix()
    return out
