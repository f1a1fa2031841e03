"""The rod model's equations: the state layout, the integration mesh and the RK4 integrator (a compiled kernel).

The equations themselves, with their glossary, are in the package docstring
(``cannula_cli.core.cosserat``); ``_rates`` is their right-hand side.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ..compiled import CACHE_COMPILED, njit
from ..links import Links, links_from_translations
from ..loads import NO_LOADS, Loads
from ..tubes import TubeSet

DEFAULT_STEP_MM = 2.0  # RK4 step; the tip is within 2e-7 mm of a 16 times finer step (test_cosserat)


@dataclass(frozen=True)
class StateLayout:
    """Where each quantity sits in the integrator's state vector y of n tubes (the kernel reads these offsets).

    y = [theta (n), tau (n), p (3), R (9, row-major), force n (3), moment m (3)].
    """

    n: int

    @property
    def theta(self) -> int:
        return 0

    @property
    def tau(self) -> int:
        return self.n

    @property
    def p(self) -> int:
        return 2 * self.n

    @property
    def R(self) -> int:
        return 2 * self.n + 3

    @property
    def force(self) -> int:
        return 2 * self.n + 12

    @property
    def moment(self) -> int:
        return 2 * self.n + 15

    @property
    def size(self) -> int:
        return 2 * self.n + 18

    def pack(self, state: "State", lead: tuple) -> np.ndarray:
        """The vectors (lead..., size) of a state; a missing p, R, n, m is 0, I, 0, 0."""
        n = self.n
        y = np.zeros(lead + (self.size,))
        y[..., self.theta:self.theta + n], y[..., self.tau:self.tau + n] = state.theta, state.tau
        y[..., self.R:self.R + 9] = np.eye(3).ravel() if state.R is None else state.R.reshape(lead + (9,))
        if state.p is not None:
            y[..., self.p:self.p + 3] = state.p
        if state.n is not None:
            y[..., self.force:self.force + 3] = state.n
            y[..., self.moment:self.moment + 3] = state.m
        return y

    def unpack(self, y: np.ndarray, loaded: bool) -> "State":
        lead, n = y.shape[:-1], self.n
        return State(y[..., self.theta:self.theta + n], y[..., self.tau:self.tau + n], y[..., self.p:self.p + 3],
                     y[..., self.R:self.R + 9].reshape(lead + (3, 3)),
                     y[..., self.force:self.force + 3] if loaded else None,
                     y[..., self.moment:self.moment + 3] if loaded else None)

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
            a = np.asarray(a)
            if a.shape != configs + tail:  # only a shared array needs broadcasting (it costs more than the rest)
                a = np.broadcast_to(a, configs + tail)
            return np.ascontiguousarray(a.reshape((C,) + tail))
        return (flat(self.links.ell, (m,)), flat(self.K, (n, m)), flat(self.GJ, (n, m)), flat(self.k, (n, m)),
                flat(self.mass, (m,)), flat(self.substeps, (m,)))


def one_configuration_links(tubes: TubeSet, rho: np.ndarray) -> Links:
    """Eq. (1) at one translation by the compiled loop of ``core.compiled_transmission`` (the numbers of
    ``links_from_translations``, tests): a rod-model path builds a mesh at every step of a translation, where
    the numpy version cost more than the step's Newton."""
    from ..compiled_transmission import link_buffers, links_kernel

    packed = _packed(tubes)
    n = tubes.n
    start, ell, present, k, points = link_buffers(n, packed.section_start)
    # a writable copy: a read-only rho would compile ``links_kernel`` a second time
    m = links_kernel(np.array(rho, dtype=float), packed.offsets[0], packed.curvatures[0], packed.section_start, n, start, ell,
               present, k, points)
    return Links(start=start[:m].copy(), ell=ell[:m].copy(), present=present[:, :m].copy(), k=k[:, :m].copy())


@functools.lru_cache(maxsize=64)
def _packed(tubes: TubeSet):
    from ..compiled_transmission import pack_tubes

    return pack_tubes(tubes)


def build_mesh(tubes: TubeSet, rho, curved_torsion_scale: float = 1.0, step_mm: float = DEFAULT_STEP_MM) -> Mesh:
    """Integration mesh for translations ``rho`` (..., n) [mm]."""
    rho = np.asarray(rho, dtype=float)
    links = one_configuration_links(tubes, rho) if rho.ndim == 1 else links_from_translations(tubes, rho)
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


@njit(cache=CACHE_COMPILED, inline='always')
def _rates(y, dy, n, P, r, f, mm, K, GJ, k, mass, gravity, loaded, with_pose, Kk, sin_theta, cos_theta):
    """Right-hand side of the rod equations (``cannula_cli.core.cosserat``) for one link's coefficients.

    ``y`` as ``StateLayout``: theta at 0, tau at n, p at P, R at r, force at f, moment at mm. Without
    ``with_pose`` (unloaded shooting needs only the torques) the pose rows are left alone. ``Kk``,
    ``sin_theta``, ``cos_theta`` (n,) are scratch space: each tube's sine and cosine are taken once, and
    only where it is curved here (the trigonometry was most of the cost).
    """
    K_total = 0.0
    wx = 0.0
    wy = 0.0
    for i in range(n):
        K_total += K[i]
        Kk[i] = K[i] * k[i]
        if Kk[i] != 0.0:
            sin_theta[i] = np.sin(y[i])
            cos_theta[i] = np.cos(y[i])
            wx -= Kk[i] * sin_theta[i]
            wy += Kk[i] * cos_theta[i]
    if loaded:
        wx += y[r + 0] * y[mm] + y[r + 3] * y[mm + 1] + y[r + 6] * y[mm + 2]
        wy += y[r + 1] * y[mm] + y[r + 4] * y[mm + 1] + y[r + 7] * y[mm + 2]
    if K_total > 0.0:
        wx /= K_total
        wy /= K_total
    for i in range(n):
        dy[i] = y[n + i] / GJ[i]
        # tau_i' = K_i (w x w_i*)_z with w_i* = k_i (-sin, cos)
        dy[n + i] = Kk[i] * (wx * cos_theta[i] + wy * sin_theta[i]) if Kk[i] != 0.0 else 0.0
    if not with_pose:
        return
    for row in range(3):
        col0, col1, col2 = y[r + 3 * row], y[r + 3 * row + 1], y[r + 3 * row + 2]
        dy[P + row] = col2  # p' = R e3
        dy[r + 3 * row] = -col2 * wy  # R' = R [w]x, w = (wx, wy, 0)
        dy[r + 3 * row + 1] = col2 * wx
        dy[r + 3 * row + 2] = col0 * wy - col1 * wx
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
def integrate_kernel(config, y0, offsets, ell, K, GJ, k, mass, gravity, substeps, loaded, record, out, nodes, node_s,
                      with_pose):
    """Fixed-step RK4 of every trajectory t (its configuration ``config[t]``) from s = 0 to the end.

    Link j of configuration c takes ``substeps[c, j]`` equal steps.
    """
    T, size = y0.shape
    n = K.shape[1]
    P, r, f, mm = offsets[0], offsets[1], offsets[2], offsets[3]
    links = ell.shape[1]
    active = size if with_pose else 2 * n  # the entries integrated: without the pose, theta and tau only
    k1 = np.empty(size)
    k2 = np.empty(size)
    k3 = np.empty(size)
    k4 = np.empty(size)
    tmp = np.empty(size)
    Kk, sin_theta, cos_theta = np.empty(n), np.empty(n), np.empty(n)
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
                _rates(y, k1, n, P, r, f, mm, Kj, GJj, kj, mj, gravity, loaded, with_pose, Kk, sin_theta, cos_theta)
                for a in range(active):
                    tmp[a] = y[a] + 0.5 * h * k1[a]
                _rates(tmp, k2, n, P, r, f, mm, Kj, GJj, kj, mj, gravity, loaded, with_pose, Kk, sin_theta, cos_theta)
                for a in range(active):
                    tmp[a] = y[a] + 0.5 * h * k2[a]
                _rates(tmp, k3, n, P, r, f, mm, Kj, GJj, kj, mj, gravity, loaded, with_pose, Kk, sin_theta, cos_theta)
                for a in range(active):
                    tmp[a] = y[a] + h * k3[a]
                _rates(tmp, k4, n, P, r, f, mm, Kj, GJj, kj, mj, gravity, loaded, with_pose, Kk, sin_theta, cos_theta)
                for a in range(active):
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


def integrate(mesh: Mesh, start: State, loads: Loads = NO_LOADS, record: bool = False,
              pose: bool = True) -> tuple[State, list[tuple[np.ndarray, State]]]:
    """RK4 from s = 0 to the distal end; the end state, and (s, state) at every node if ``record``.

    ``start`` has a trajectory axis after the configurations' dims: theta
    (..., S, n). Missing p, R, n, m start at 0, I, 0, 0. The pose is
    integrated unless ``pose`` is False (then the end pose is not computed;
    loads and ``record`` always need it); force and moment only under load.
    """
    layout = StateLayout(start.theta.shape[-1])
    end, s_nodes, stacked = _integrate(mesh, start, loads, record, pose)
    if not record:
        return end, []
    return end, [(s_nodes[..., q], layout.unpack(stacked[..., q, :], loads.any)) for q in range(stacked.shape[-2])]


def integrate_nodes(mesh: Mesh, start: State, loads: Loads = NO_LOADS) -> tuple[np.ndarray, np.ndarray, StateLayout]:
    """``integrate`` recording every node as arrays: arc lengths (..., P) and state vectors (..., P, size) in the
    ``StateLayout`` returned (a backbone without a State per node)."""
    _, s_nodes, stacked = _integrate(mesh, start, loads, True, True)
    return s_nodes, stacked, StateLayout(start.theta.shape[-1])


def _integrate(mesh: Mesh, start: State, loads: Loads, record: bool, pose: bool):
    lead = start.theta.shape[:-1]
    layout = StateLayout(start.theta.shape[-1])
    configs = mesh.end_s.shape
    T = int(np.prod(lead))
    S = T // max(int(np.prod(configs)), 1)
    y0 = layout.pack(start, lead)
    y0 = y0.reshape(T, -1)
    config = np.repeat(np.arange(max(int(np.prod(configs)), 1)), S)
    ell, K, GJ, k, mass, substeps = mesh.kernel_arrays
    out = np.empty_like(y0)
    P = 1 + int(np.max(np.sum(substeps, axis=-1)))
    nodes = np.empty((T, P, y0.shape[1]) if record else (1, 1, 1))
    node_s = np.empty((T, P) if record else (1, 1))
    offsets = np.array([layout.p, layout.R, layout.force, layout.moment], dtype=np.int64)
    integrate_kernel(config, y0, offsets, ell, K, GJ, k, mass, np.asarray(loads.gravity, dtype=float), substeps,
                      loads.any, record, out, nodes, node_s, bool(pose or record or loads.any))
    end = layout.unpack(out.reshape(lead + (-1,)), loads.any)
    if not record:
        return end, None, None
    return end, node_s.reshape(lead + (P,)), nodes.reshape(lead + (P, -1))
