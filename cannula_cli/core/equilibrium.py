"""Equilibria of eq. (3): the tube angles psi at which the robot actually sits.

Sec. IV-B: the robot stays in a local minimum of the energy as the actuators
move ("adiabatically"), so which minimum it is in depends on the path through
joint space. Everything here is therefore continuation: each equilibrium is
warm-started from the previous one, in steps small enough never to jump to
another branch by accident. A step that cannot be completed on the current
branch is bisected down to ``min_step_rad``; if it still fails, the branch has
ended (a local minimum merged with a saddle, eq. (8)) and the robot snaps: it
falls to the minimum that a descent from the last state reaches.

Glossary: ``psi`` tube angles at the first transition point [rad], shape
(..., n); ``alpha`` actuator rotations [rad]; ``rho`` translations [mm];
``hessian_min_eig`` the smallest eigenvalue of d^2U/dpsi^2 [N mm]: positive at
a stable equilibrium, zero at a snap.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .energy import Coupling, coupling_from_links, energy, energy_gradient_and_hessian
from .links import links_from_translations
from .tubes import TubeSet

DEFAULT_MAX_STEP_RAD = np.deg2rad(2.0)
DEFAULT_MAX_STEP_MM = 1.0
# a branch step that moves any psi by more than this has left its basin
BRANCH_JUMP_LIMIT_RAD = 0.25
MIN_STEP_RAD = 1e-6
NEWTON_TOL_RAD = 1e-10


def coupling_at(tubes: TubeSet, rho: np.ndarray) -> Coupling:
    """The psi-independent data of eq. (3) at translations ``rho`` (..., n) [mm]."""
    return coupling_from_links(tubes, links_from_translations(tubes, rho))


def _solve_small(H: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve H x = b for stacks of small systems; singular systems give x = 0."""
    n = b.shape[-1]
    if n == 1:
        return np.divide(b, H[..., 0], out=np.zeros_like(b), where=H[..., 0] != 0)
    if n == 2:
        a, bb, c, d = H[..., 0, 0], H[..., 0, 1], H[..., 1, 0], H[..., 1, 1]
        det = a * d - bb * c
        safe = np.where(det != 0, det, 1.0)
        x0 = (d * b[..., 0] - bb * b[..., 1]) / safe
        x1 = (a * b[..., 1] - c * b[..., 0]) / safe
        x = np.stack([x0, x1], axis=-1)
        return np.where((det != 0)[..., None], x, 0.0)
    try:
        return np.linalg.solve(H, b[..., None])[..., 0]
    except np.linalg.LinAlgError:
        return np.einsum("...ij,...j->...i", np.linalg.pinv(H), b)


def smallest_eigenvalue(H: np.ndarray) -> np.ndarray:
    """Smallest eigenvalue of stacks of symmetric matrices, shape (...)."""
    n = H.shape[-1]
    if n == 1:
        return H[..., 0, 0]
    if n == 2:
        mean = 0.5 * (H[..., 0, 0] + H[..., 1, 1])
        half_gap = 0.5 * (H[..., 0, 0] - H[..., 1, 1])
        return mean - np.hypot(half_gap, H[..., 0, 1])
    return np.linalg.eigvalsh(H)[..., 0]


def _stiffness_scale(coupling: Coupling) -> np.ndarray:
    return np.max(coupling.c) + np.max(np.abs(coupling.A), axis=(-2, -1))


def newton_equilibria(
    psi0: np.ndarray, alpha: np.ndarray, coupling: Coupling, max_iter: int = 30
) -> tuple[np.ndarray, np.ndarray]:
    """Newton's method on grad U = 0 (eq. (3)) from warm starts, vectorised.

    Returns ``(psi, converged)``. Converges to the critical point nearest the
    start, which may be a saddle: callers check stability.
    """
    psi = np.array(psi0, dtype=float, copy=True)
    step_size = np.full(psi.shape[:-1], np.inf)
    for _ in range(max_iter):
        g, H = energy_gradient_and_hessian(psi, alpha, coupling)
        delta = _solve_small(H, -g)
        size = np.max(np.abs(delta), axis=-1)
        # a bounded step keeps Newton from leaping across basins
        scale = np.minimum(1.0, 0.5 / np.maximum(size, 1e-300))
        psi += delta * scale[..., None]
        step_size = size
        if np.all(size < NEWTON_TOL_RAD):
            break
    converged = step_size < 1e3 * NEWTON_TOL_RAD
    return psi, converged & np.all(np.isfinite(psi), axis=-1)


def descend_to_minimum(
    psi0: np.ndarray, alpha: np.ndarray, coupling: Coupling, max_iter: int = 500
) -> np.ndarray:
    """Follow the energy downhill from ``psi0`` (n,) to a local minimum of eq. (3).

    Saddle-free Newton with a backtracking line search: where the Hessian is
    indefinite its negative curvatures are flipped, so every step goes down.
    This is what the robot does when its branch ends: it falls, it does not
    jump to the global minimum.
    """
    psi = np.array(psi0, dtype=float, copy=True)
    scale = float(_stiffness_scale(coupling))
    floor = 1e-3 * scale
    u = float(energy(psi, alpha, coupling))
    for _ in range(max_iter):
        g, H = energy_gradient_and_hessian(psi, alpha, coupling)
        w, V = np.linalg.eigh(H)
        if np.max(np.abs(g)) < 1e-9 * scale and w[0] > 1e-9 * scale:
            break
        if np.max(np.abs(g)) < 1e-9 * scale:
            # resting on a saddle or a flat fold: push along the softest mode
            direction = V[:, 0] * 0.05
            candidates = [psi + direction, psi - direction]
            energies = [float(energy(p, alpha, coupling)) for p in candidates]
            psi = candidates[int(np.argmin(energies))]
            u = min(energies)
            continue
        step = -V @ ((V.T @ g) / np.maximum(np.abs(w), floor))
        step *= min(1.0, 0.5 / np.max(np.abs(step)))
        t = 1.0
        while t > 1e-8:
            trial = psi + t * step
            u_trial = float(energy(trial, alpha, coupling))
            if u_trial <= u + 1e-4 * t * float(g @ step):
                break
            t *= 0.5
        psi, u = psi + t * step, float(energy(psi + t * step, alpha, coupling))
    psi, _ = newton_equilibria(psi, alpha, coupling)
    return psi


@dataclass(frozen=True)
class Equilibrium:
    """A solved configuration: tube angles, energy and stability."""

    psi: np.ndarray
    energy: np.ndarray
    hessian_min_eig: np.ndarray
    converged: np.ndarray

    @property
    def stable(self) -> np.ndarray:
        return self.converged & (self.hessian_min_eig > 0)

    @property
    def status(self) -> np.ndarray:
        return np.where(self.stable, "stable", np.where(self.converged, "unstable", "not converged"))


def assess(psi: np.ndarray, alpha: np.ndarray, coupling: Coupling, converged: np.ndarray) -> Equilibrium:
    """Energy and Hessian eigenvalue at solved angles."""
    _, H = energy_gradient_and_hessian(psi, alpha, coupling)
    return Equilibrium(
        psi=psi,
        energy=energy(psi, alpha, coupling),
        hessian_min_eig=smallest_eigenvalue(H),
        converged=np.asarray(converged),
    )


def solve_equilibrium(
    tubes: TubeSet, rho: np.ndarray, alpha: np.ndarray, psi_guess: np.ndarray | None = None
) -> Equilibrium:
    """One warm-started equilibrium of eq. (3) at joint values (rho [mm], alpha [rad]).

    Newton from ``psi_guess`` (default: psi = alpha); if that lands on a saddle,
    descends to the local minimum below it. For a whole path use
    ``follow_paths``, which keeps the robot on its branch.

    Examples
    --------
    Two identical tubes rotated together stay untwisted:

    >>> from cannula_cli.core.tubes import Tube, TubeSet
    >>> t = Tube(2.0, 1.0, 50e3, 2e4, 100.0, (50.0,), (0.01,))
    >>> eq = solve_equilibrium(TubeSet((t, t)), [0.0, 0.0], [0.3, 0.3])
    >>> [round(float(x), 6) for x in eq.psi]
    [0.3, 0.3]
    """
    rho = np.asarray(rho, dtype=float)
    alpha = np.asarray(alpha, dtype=float)
    coupling = coupling_at(tubes, rho)
    guess = alpha if psi_guess is None else np.asarray(psi_guess, dtype=float)
    psi, converged = newton_equilibria(guess, alpha, coupling)
    eq = assess(psi, alpha, coupling, converged)
    if psi.ndim == 1 and not bool(eq.stable):
        psi = descend_to_minimum(guess, alpha, coupling)
        _, converged = newton_equilibria(psi, alpha, coupling)
        eq = assess(psi, alpha, coupling, converged)
    return eq


@dataclass(frozen=True)
class Snap:
    """The robot's branch ended and it fell to another local minimum."""

    path_index: int
    segment: int  # index of the waypoint the snap happened after
    fraction: float  # position within that segment, 0..1
    rho: np.ndarray  # joint values at the snap [mm]
    alpha: np.ndarray  # [rad]
    psi_before: np.ndarray
    psi_after: np.ndarray
    energy_before: float  # [mJ]
    energy_after: float  # [mJ]

    @property
    def energy_released(self) -> float:
        return self.energy_before - self.energy_after


@dataclass
class PathSolution:
    """Equilibria at every waypoint of N paths, shape (K, N, ...), and the snaps seen."""

    rho: np.ndarray
    alpha: np.ndarray
    psi: np.ndarray
    energy: np.ndarray
    hessian_min_eig: np.ndarray
    converged: np.ndarray
    snaps: list[Snap] = field(default_factory=list)

    @property
    def stable(self) -> np.ndarray:
        return self.converged & (self.hessian_min_eig > 0)


def _try_steps(psi, rho, alpha, tubes, coupling=None):
    """Newton from the previous state; accept only a nearby stable minimum."""
    if coupling is None:
        coupling = coupling_at(tubes, rho)
    new, converged = newton_equilibria(psi, alpha, coupling)
    _, H = energy_gradient_and_hessian(new, alpha, coupling)
    stable = smallest_eigenvalue(H) > 1e-12 * _stiffness_scale(coupling)
    near = np.max(np.abs(new - psi), axis=-1) <= BRANCH_JUMP_LIMIT_RAD
    return new, converged & stable & near


def _advance_one(tubes, psi, rho0, alpha0, rho1, alpha1, path_index, segment, t_lo, t_hi, min_dt):
    """Carry one path from t_lo to t_hi on the segment, bisecting to each snap."""
    snaps = []

    def at(t):
        return rho0 + t * (rho1 - rho0), alpha0 + t * (alpha1 - alpha0)

    t = t_lo
    while True:
        rho_t, alpha_t = at(t_hi)
        trial, ok = _try_steps(psi, rho_t, alpha_t, tubes)
        if ok:
            return trial, snaps
        lo, hi, psi_lo = t, t_hi, psi
        while hi - lo > min_dt:
            mid = 0.5 * (lo + hi)
            trial, ok = _try_steps(psi_lo, *at(mid), tubes)
            if ok:
                lo, psi_lo = mid, trial
            else:
                hi = mid
        rho_h, alpha_h = at(hi)
        coupling = coupling_at(tubes, rho_h)
        psi_after = descend_to_minimum(psi_lo, alpha_h, coupling)
        rho_l, alpha_l = at(lo)
        energy_before = float(energy(psi_lo, alpha_l, coupling_at(tubes, rho_l)))
        energy_after = float(energy(psi_after, alpha_h, coupling))
        if np.max(np.abs(psi_after - psi_lo)) > BRANCH_JUMP_LIMIT_RAD:
            snaps.append(
                Snap(path_index, segment, lo, rho_l, alpha_l, psi_lo, psi_after, energy_before, energy_after)
            )
        t, psi = hi, psi_after
        if t >= t_hi:
            return psi, snaps


def follow_paths(
    tubes: TubeSet,
    rho_path: np.ndarray,
    alpha_path: np.ndarray,
    psi_start: np.ndarray | None = None,
    max_step_rad: float = DEFAULT_MAX_STEP_RAD,
    max_step_mm: float = DEFAULT_MAX_STEP_MM,
) -> PathSolution:
    """Follow N paths through joint space by continuation (Sec. IV-B), vectorised.

    Parameters
    ----------
    rho_path : array (K, N, n) or (K, n) [mm], waypoints in order.
    alpha_path : array of the same shape [rad].
    psi_start : array (N, n) [rad], the equilibrium at the first waypoint. By
        default the robot starts from the aligned state (every alpha equal to
        alpha_1 at the first waypoint's translation, where psi = alpha is an
        exact equilibrium) and is carried to the first waypoint.
    max_step_rad, max_step_mm : the largest continuation step; straight
        segments between waypoints are subdivided to respect both.

    Returns
    -------
    PathSolution with psi (K, N, n), energy, hessian_min_eig, converged at
    each waypoint, and every snap (branch end) passed on the way.
    """
    rho_path = np.asarray(rho_path, dtype=float)
    alpha_path = np.asarray(alpha_path, dtype=float)
    single = rho_path.ndim == 2
    if single:
        rho_path, alpha_path = rho_path[:, None, :], alpha_path[:, None, :]
    K, N, n = rho_path.shape
    snaps: list[Snap] = []

    if psi_start is None:
        aligned = np.repeat(alpha_path[0, :, :1], n, axis=1)
        lead_in = follow_paths(
            tubes,
            np.stack([rho_path[0], rho_path[0]]),
            np.stack([aligned, alpha_path[0]]),
            psi_start=aligned,
            max_step_rad=max_step_rad,
            max_step_mm=max_step_mm,
        )
        psi = lead_in.psi[-1]
    else:
        psi = np.array(np.broadcast_to(psi_start, (N, n)), dtype=float)

    psi_out = np.empty((K, N, n))
    psi_out[0] = psi
    min_dt_scale = MIN_STEP_RAD
    for k in range(K - 1):
        d_alpha = np.abs(alpha_path[k + 1] - alpha_path[k]).max()
        d_rho = np.abs(rho_path[k + 1] - rho_path[k]).max()
        substeps = max(1, int(np.ceil(max(d_alpha / max_step_rad, d_rho / max_step_mm) - 1e-9)))
        moves_rho = d_rho > 0
        fixed_coupling = None if moves_rho else coupling_at(tubes, rho_path[k])
        span = max(d_alpha, d_rho * max_step_rad / max_step_mm, 1e-300)
        min_dt = min_dt_scale / span
        for s in range(1, substeps + 1):
            t0, t1 = (s - 1) / substeps, s / substeps
            rho_t = rho_path[k] + t1 * (rho_path[k + 1] - rho_path[k])
            alpha_t = alpha_path[k] + t1 * (alpha_path[k + 1] - alpha_path[k])
            trial, ok = _try_steps(psi, rho_t, alpha_t, tubes, fixed_coupling)
            for p in np.flatnonzero(~ok):
                trial[p], found = _advance_one(
                    tubes, psi[p], rho_path[k, p], alpha_path[k, p], rho_path[k + 1, p],
                    alpha_path[k + 1, p], p, k, t0, t1, min_dt,
                )
                snaps.extend(found)
            psi = trial
        psi_out[k + 1] = psi

    coupling = coupling_at(tubes, rho_path)
    _, converged = newton_equilibria(psi_out, alpha_path, coupling, max_iter=3)
    eq = assess(psi_out, alpha_path, coupling, converged)
    snaps.sort(key=lambda sn: (sn.path_index, sn.segment, sn.fraction))
    result = PathSolution(rho_path, alpha_path, psi_out, eq.energy, eq.hessian_min_eig, eq.converged, snaps)
    if single:
        result = PathSolution(
            rho_path[:, 0], alpha_path[:, 0], psi_out[:, 0], eq.energy[:, 0],
            eq.hessian_min_eig[:, 0], eq.converged[:, 0], snaps,
        )
    return result
