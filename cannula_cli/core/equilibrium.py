"""Equilibria of eq. (3): the tube angles psi at which the robot actually sits.

Sec. IV-B: the robot stays in a local minimum of the energy as the actuators
move ("adiabatically"), so which minimum it is in depends on the path through
joint space. Newton's method finds the equilibrium near a warm start, a
saddle-free descent finds where the robot falls when its branch ends, and
``EnergyBranches`` hands both to the one continuation engine
(``core.continuation``), which ``follow_paths`` drives.

Glossary: ``psi`` tube angles at the first transition point [rad], shape
(..., n); ``alpha`` actuator rotations [rad]; ``rho`` translations [mm];
``hessian_min_eig`` the smallest eigenvalue of d^2U/dpsi^2 [N mm]: positive at
a stable equilibrium, zero at a snap.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .continuation import (
    BRANCH_JUMP_LIMIT_RAD,
    CONTINUATION_NEWTON_ITERATIONS,
    DEFAULT_MAX_STEP_MM,
    DEFAULT_MAX_STEP_RAD,
    DEFAULT_SNAP_RESOLUTION_RAD,
    FALL_ITERATIONS,
    LEAD_IN_SEGMENT,
    NEWTON_ITERATIONS,
    NEWTON_STEP_BOUND_RAD,
    NEWTON_TOL_RAD,
    STABILITY_FACTOR,
    Segment,
    Snap,
    follow_branches,
)
from .energy import Coupling, coupling_from_links, energy, energy_gradient_and_hessian, stack_couplings
from .links import links_from_translations
from .tubes import TubeSet

COMPILED_BATCH = 16
COMPILED_WAYPOINTS = 16


def coupling_at(tubes: TubeSet | Sequence[TubeSet], rho: np.ndarray) -> Coupling:
    """The psi-independent data of eq. (3) at translations ``rho`` (..., n) [mm].

    ``tubes`` is one tube set, or N of them for translations (..., N, n): one
    tube set per path (calibration evaluates many parameter sets at once).
    """
    if isinstance(tubes, TubeSet):
        return coupling_from_links(tubes, links_from_translations(tubes, rho))
    rho = np.asarray(rho, dtype=float)
    return stack_couplings([
        coupling_from_links(t, links_from_translations(t, rho[..., j, :])) for j, t in enumerate(tubes)
    ])


def _tubes_of(tubes: TubeSet | Sequence[TubeSet], index) -> TubeSet | list[TubeSet]:
    """The tube sets of some paths of a batch."""
    if isinstance(tubes, TubeSet):
        return tubes
    return [tubes[j] for j in np.arange(len(tubes))[index]]


def solve_small(H: np.ndarray, b: np.ndarray) -> np.ndarray:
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
    if n == 3:
        # adjugate (Cramer): far faster than LAPACK for stacks of 3x3 systems
        c0 = np.cross(H[..., 1, :], H[..., 2, :])
        c1 = np.cross(H[..., 2, :], H[..., 0, :])
        c2 = np.cross(H[..., 0, :], H[..., 1, :])
        det = np.sum(H[..., 0, :] * c0, axis=-1)
        safe = np.where(det != 0, det, 1.0)
        x = (c0 * b[..., 0:1] + c1 * b[..., 1:2] + c2 * b[..., 2:3]) / safe[..., None]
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


def _tube_scales(coupling: Coupling) -> np.ndarray:
    """Each tube's own stiffness scale c_i + sum_b |A_ib| [N mm], shape (..., n).

    Tolerances are relative to these, tube by tube: one very stiff tube must
    not make the others' gradients look converged.
    """
    return coupling.c + np.sum(np.abs(coupling.A), axis=-1)


def _stiffness_scale(coupling: Coupling) -> np.ndarray:
    """The softest tube's scale, shape (...): thresholds on Hessian eigenvalues use it."""
    return np.min(_tube_scales(coupling), axis=-1)


def newton_equilibria(
    psi0: np.ndarray, alpha: np.ndarray, coupling: Coupling, max_iter: int = NEWTON_ITERATIONS
) -> tuple[np.ndarray, np.ndarray]:
    """Newton's method on grad U = 0 (eq. (3)) from warm starts, vectorised.

    Returns ``(psi, converged)``. Converges to the critical point nearest the
    start, which may be a saddle: callers check stability. Configurations
    leave the iteration as they converge, so a few slow ones cost little.
    """
    psi = np.array(psi0, dtype=float, copy=True)
    if psi.ndim == 1:
        out, ok = newton_equilibria(psi[None], np.asarray(alpha)[None], _batched(coupling), max_iter)
        return out[0], ok[0]
    if psi.ndim > 2:
        lead, n = psi.shape[:-1], psi.shape[-1]
        count, pairs = int(np.prod(lead)), coupling.A_pairs.shape[-1]
        c = np.broadcast_to(coupling.c, lead + (n,)).reshape(count, n) if coupling.c.ndim > 1 else coupling.c
        flat = Coupling(
            c, np.broadcast_to(coupling.A, lead + (n, n)).reshape(count, n, n),
            np.broadcast_to(coupling.U0, lead).reshape(count),
            np.broadcast_to(coupling.A_pairs, lead + (pairs,)).reshape(count, pairs),
            coupling.pairs,
        )
        out, ok = newton_equilibria(psi.reshape(count, n), np.broadcast_to(alpha, psi.shape).reshape(count, n), flat, max_iter)
        return out.reshape(psi.shape), ok.reshape(lead)
    alpha = np.broadcast_to(alpha, psi.shape)
    coupling = _broadcast(coupling, psi.shape[0])
    active = np.arange(psi.shape[0])
    converged = np.zeros(psi.shape[0], dtype=bool)
    sub_psi, sub_alpha, sub_coupling = psi, alpha, coupling
    for _ in range(max_iter):
        g, H = energy_gradient_and_hessian(sub_psi, sub_alpha, sub_coupling)
        delta = solve_small(H, -g)
        size = np.max(np.abs(delta), axis=-1)
        # a bounded step keeps Newton from leaping across basins
        sub_psi = sub_psi + delta * np.minimum(1.0, NEWTON_STEP_BOUND_RAD / np.maximum(size, 1e-300))[:, None]
        psi[active] = sub_psi
        finished = size < NEWTON_TOL_RAD
        converged[active[finished]] = True
        if finished.all():
            break
        if finished.any():
            keep = ~finished
            active, sub_psi, sub_alpha = active[keep], sub_psi[keep], sub_alpha[keep]
            sub_coupling = sub_coupling.subset(keep)
    return psi, converged & np.all(np.isfinite(psi), axis=-1)


def _batched(coupling: Coupling) -> Coupling:
    """A coupling of one configuration as a batch of one."""
    if coupling.A_pairs.ndim > 1:
        return coupling
    return Coupling(coupling.c, coupling.A[None], np.atleast_1d(coupling.U0), coupling.A_pairs[None], coupling.pairs)


def _broadcast(coupling: Coupling, N: int) -> Coupling:
    """One coupling shared by N configurations, as a batch of N."""
    if coupling.A_pairs.ndim > 1:
        return coupling
    b = _batched(coupling)
    return Coupling(b.c, np.repeat(b.A, N, 0), np.repeat(b.U0, N, 0), np.repeat(b.A_pairs, N, 0), b.pairs)


def descend_to_minimum(
    psi0: np.ndarray, alpha: np.ndarray, coupling: Coupling, max_iter: int = FALL_ITERATIONS
) -> np.ndarray:
    """Follow the energy downhill from ``psi0`` (..., n) to a local minimum of eq. (3).

    Saddle-free Newton with a backtracking line search: where the Hessian is
    indefinite its negative curvatures are flipped, so every step goes down.
    This is what the robot does when its branch ends: it falls to the minimum
    below it, not to the global one. Vectorised over a batch.
    """
    alpha0, coupling0 = alpha, coupling
    if np.ndim(psi0) == 1:
        return descend_to_minimum(np.asarray(psi0)[None], np.asarray(alpha)[None], _batched(coupling), max_iter)[0]
    psi = np.array(psi0, dtype=float, copy=True)
    alpha = np.array(np.broadcast_to(alpha, psi.shape))
    coupling = _broadcast(coupling, psi.shape[0])
    result = psi.copy()
    active = np.arange(psi.shape[0])
    for _ in range(max_iter):
        if active.size == 0:
            break
        scale = _stiffness_scale(coupling)[:, None]
        u = energy(psi, alpha, coupling)
        g, H = energy_gradient_and_hessian(psi, alpha, coupling)
        w, V = np.linalg.eigh(H)
        # close enough for Newton to finish the job
        flat = np.all(np.abs(g) < 1e-7 * _tube_scales(coupling), axis=-1)
        done = flat & (w[:, 0] > 1e-7 * scale[:, 0])
        result[active[done]] = psi[done]
        if done.any():
            keep = ~done
            active, psi, alpha, coupling = active[keep], psi[keep], alpha[keep], coupling.subset(keep)
            g, V, w, u, flat, scale = g[keep], V[keep], w[keep], u[keep], flat[keep], scale[keep]
            if active.size == 0:
                break
        step = -np.einsum("fij,fj->fi", V, np.einsum("fji,fj->fi", V, g) / np.maximum(np.abs(w), 1e-3 * scale))
        # resting on a saddle or a flat fold: push along the softest mode, downhill side
        push = V[:, :, 0] * 0.05
        down = energy(psi + push, alpha, coupling) <= energy(psi - push, alpha, coupling)
        step = np.where(flat[:, None], np.where(down[:, None], push, -push), step)
        step *= np.minimum(1.0, 0.5 / np.maximum(np.max(np.abs(step), axis=-1), 1e-300))[:, None]
        slope = np.minimum(np.sum(g * step, axis=-1), 0.0)
        t = np.ones(len(psi))
        accepted = np.zeros(len(psi), dtype=bool)
        for _ in range(30):
            trial = psi + t[:, None] * step
            ok = ~accepted & (energy(trial, alpha, coupling) <= u + 1e-4 * t * slope)
            psi = np.where(ok[:, None], trial, psi)
            accepted |= ok
            if accepted.all():
                break
            t = np.where(accepted, t, 0.5 * t)
    result[active] = psi
    result, _ = newton_equilibria(result, np.broadcast_to(alpha0, result.shape), _broadcast(coupling0, result.shape[0]))
    return result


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
    if not np.all(eq.stable):
        unstable = ~np.asarray(eq.stable)
        fallen = descend_to_minimum(np.broadcast_to(guess, psi.shape), alpha, coupling)
        psi = np.where(unstable[..., None], fallen, psi)
        _, converged = newton_equilibria(psi, alpha, coupling)
        eq = assess(psi, alpha, coupling, converged)
    return eq


@dataclass
class PathSolution:
    """Equilibria at every waypoint of N paths, shape (W, N, ...), and the snaps seen."""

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


def try_steps(psi, alpha, coupling):
    """Newton from the previous state; accept only a nearby stable minimum.

    A warm-started step that stays on its branch converges quadratically in a
    few iterations; one that needs more has left the basin, so the cap is low.
    """
    new, converged = newton_equilibria(psi, alpha, coupling, max_iter=CONTINUATION_NEWTON_ITERATIONS)
    _, H = energy_gradient_and_hessian(new, alpha, coupling)
    stable = smallest_eigenvalue(H) > STABILITY_FACTOR * _stiffness_scale(coupling)
    near = np.max(np.abs(new - psi), axis=-1) <= BRANCH_JUMP_LIMIT_RAD
    return new, converged & stable & near


class EnergyBranches:
    """Eq. (3) as a ``continuation.BranchModel``: the state is psi (n,), a stable minimum of the energy."""

    def __init__(self, tubes: TubeSet | Sequence[TubeSet], compiled: bool = True, snap_energies: bool = True):
        self.tubes = tubes
        self.snap_energies = snap_energies  # the snaps' energies (a fit counts snaps; its couplings would cost more)
        self._fixed: Coupling | None = None
        # the compiled loop (core.compiled_transmission) does the steps; the numpy path is its reference
        self.packed = None
        if compiled:
            from . import compiled_transmission

            self.packed = compiled_transmission.pack_tubes(tubes)
            self._compiled = compiled_transmission
        self.per_path = not isinstance(tubes, TubeSet)
        self.advance_segments = self._advance_segments if self.packed is not None else None

    def prepare(self, segment: Segment) -> None:
        # translations fixed over the segment: one coupling serves every step
        self._fixed = None if segment.translating or self.packed is not None else coupling_at(self.tubes, segment.rho0)

    def _at(self, segment: Segment, t, index):
        rho, alpha = segment.joints(t, index)
        coupling = self._fixed.subset(index) if self._fixed is not None else coupling_at(_tubes_of(self.tubes, index), rho)
        return rho, alpha, coupling

    def step(self, segment, t, index, state):
        if self.packed is not None:
            rho, alpha = segment.joints(t, index)
            return self._compiled.warm_steps(self.packed, rho, alpha, state, CONTINUATION_NEWTON_ITERATIONS,
                                             tube_set=index if self.per_path else None)
        _, alpha, coupling = self._at(segment, t, index)
        return try_steps(state, alpha, coupling)

    def _advance_segments(self, rho_path, alpha_path, state, substeps, min_dt, first_segment, start, stop, states):
        """Every path carried from waypoint ``start`` to ``stop``, folds included, in compiled calls
        (``continuation``'s optional ``advance_segments``; ``settle`` changes nothing here)."""
        N = rho_path.shape[1]
        psi, found = self._compiled.advance_segments(
            self.packed, rho_path, alpha_path, np.arange(N), state, substeps, min_dt, np.full(N, start), np.zeros(N, int),
            stop, states, CONTINUATION_NEWTON_ITERATIONS)
        q, w = found.path, found.segment
        rho0, alpha0 = rho_path[w, q], alpha_path[w, q]
        d_rho, d_alpha = rho_path[w + 1, q] - rho0, alpha_path[w + 1, q] - alpha0
        return psi, self._snap_list(q, first_segment + w, found.lo, rho0 + found.lo[:, None] * d_rho,
                                    alpha0 + found.lo[:, None] * d_alpha, rho0 + found.hi[:, None] * d_rho,
                                    alpha0 + found.hi[:, None] * d_alpha, found.before, found.after)

    def fall(self, segment, t, index, state):
        if self.packed is not None:
            rho, alpha = segment.joints(t, index)
            rows = index if self.per_path else None
            polished = self._compiled.fallen_and_polished(self.packed, rho, alpha, state, tube_set=rows)
            return polished, np.ones(len(index), dtype=bool)
        _, alpha, coupling = self._at(segment, t, index)
        return descend_to_minimum(state, alpha, coupling), np.ones(len(index), dtype=bool)

    def psi(self, state):
        return state

    def snaps(self, segment, index, t_before, t_after, before, after):
        rho_l, alpha_l = segment.joints(t_before, index)
        rho_h, alpha_h = segment.joints(t_after, index)
        return self._snap_list(index, [segment.number_of(q) for q in index], t_before, rho_l, alpha_l, rho_h, alpha_h,
                               before, after)

    def _snap_list(self, index, numbers, t_before, rho_l, alpha_l, rho_h, alpha_h, before, after) -> list[Snap]:
        """Snaps of paths ``index`` on segments ``numbers``: the branch ended at (rho_l, alpha_l), fraction
        t_before, and the robot fell from ``before`` to ``after`` at (rho_h, alpha_h)."""
        if self.snap_energies and len(index):
            coupling_h = coupling_at(_tubes_of(self.tubes, index), rho_h)
            # both energies at the input just past the fold: the fall is a descent there, so it releases energy
            energy_before = energy(before, alpha_h, coupling_h)
            energy_after = energy(after, alpha_h, coupling_h)
        else:
            energy_before = energy_after = np.full(len(index), np.nan)
        return [Snap(int(index[q]), int(numbers[q]), float(t_before[q]), rho_l[q], alpha_l[q], before[q], after[q],
                     float(energy_before[q]), float(energy_after[q])) for q in range(len(index))]

    def settle(self, segment, state):
        return state


def _compiled_pays(W: int, N: int) -> bool:
    """Whether N paths of W waypoints go to the compiled loop (``follow_paths``'s ``compiled``)."""
    return N >= COMPILED_BATCH or W * N >= COMPILED_WAYPOINTS or "cannula_cli.core.compiled_transmission" in sys.modules


def branch_states(tubes: TubeSet | Sequence[TubeSet], rho_path: np.ndarray, alpha_path: np.ndarray, psi_start: np.ndarray,
                  max_step_rad: float = DEFAULT_MAX_STEP_RAD, max_step_mm: float = DEFAULT_MAX_STEP_MM,
                  snap_resolution_rad: float = DEFAULT_SNAP_RESOLUTION_RAD) -> tuple[np.ndarray, list[Snap]]:
    """``follow_paths`` from equilibria ``psi_start`` (N, n) along waypoints (W, N, n) [mm, rad], giving only the
    states (W, N, n) and the snaps (their energies NaN): no energies or Hessians at the waypoints, whose
    couplings cost more than the continuation when only where the branch ends is wanted.
    The loop is the one ``follow_paths`` would choose."""
    W, N = np.shape(rho_path)[:2]
    model = EnergyBranches(tubes, compiled=_compiled_pays(W, N), snap_energies=False)
    start = np.array(np.broadcast_to(psi_start, np.shape(rho_path)[1:]), dtype=float)
    return follow_branches(model, np.asarray(rho_path, dtype=float), np.asarray(alpha_path, dtype=float), start,
                           max_step_rad=max_step_rad, max_step_mm=max_step_mm, snap_resolution_rad=snap_resolution_rad)


def follow_paths(
    tubes: TubeSet | Sequence[TubeSet],
    rho_path: np.ndarray,
    alpha_path: np.ndarray,
    psi_start: np.ndarray | None = None,
    max_step_rad: float = DEFAULT_MAX_STEP_RAD,
    max_step_mm: float = DEFAULT_MAX_STEP_MM,
    progress=None,
    snap_resolution_rad: float = DEFAULT_SNAP_RESOLUTION_RAD,
    compiled: bool | None = None,
    snap_energies: bool = True,
) -> PathSolution:
    """Follow N paths through joint space by continuation (Sec. IV-B), vectorised.

    Parameters
    ----------
    tubes : one tube set for every path, or a sequence of N (one per path).
    rho_path : array (W, N, n) or (W, n) [mm], waypoints in order.
    alpha_path : array of the same shape [rad].
    psi_start : array (N, n) [rad], the equilibrium at the first waypoint. By
        default the robot starts from the aligned state (every alpha equal to
        alpha_1 at the first waypoint's translation, where psi = alpha is an
        exact equilibrium) and is carried to the first waypoint.
    max_step_rad, max_step_mm : the largest continuation step; straight
        segments between waypoints are subdivided to respect both.
    progress : optional callable taking the fraction of waypoints done.
    snap_resolution_rad : how finely a snap is located (as an input angle);
        the states at the waypoints do not depend on it, only ``snaps`` do.
    compiled : continuation steps by the compiled loop (``core.compiled_transmission``);
        False runs the numpy reference, which it matches to rounding. By default
        the compiled loop runs batches of ``COMPILED_BATCH`` paths or more, paths
        of ``COMPILED_WAYPOINTS`` waypoints in all, or once it is loaded:
        loading it costs about half a second, more than a short path takes in
        numpy (a cold ``cannula fk`` stays fast), and a measured path (a fit's
        many solves of it) takes far longer in numpy (36 three-tube
        configurations: 50 s against 1 s).
    snap_energies : without them the snaps' energies are NaN (a fit counts the
        snaps; their couplings cost more than the fold).

    Returns
    -------
    PathSolution with psi (W, N, n), energy, hessian_min_eig, converged at
    each waypoint, and every snap (branch end) passed on the way.
    """
    rho_path = np.asarray(rho_path, dtype=float)
    alpha_path = np.asarray(alpha_path, dtype=float)
    single = rho_path.ndim == 2
    if single:
        rho_path, alpha_path = rho_path[:, None, :], alpha_path[:, None, :]
    W, N, n = rho_path.shape
    if not isinstance(tubes, TubeSet) and len(tubes) != N:
        raise ValueError(f"{len(tubes)} tube sets for {N} paths; give one per path")
    model = EnergyBranches(tubes, _compiled_pays(W, N) if compiled is None else compiled, snap_energies)
    options = dict(max_step_rad=max_step_rad, max_step_mm=max_step_mm, snap_resolution_rad=snap_resolution_rad)
    if psi_start is None:
        aligned = np.repeat(alpha_path[0, :, :1], n, axis=1)
        psi_out, snaps = follow_branches(model, np.concatenate([rho_path[:1], rho_path]),
                                         np.concatenate([aligned[None], alpha_path]), aligned,
                                         first_segment=LEAD_IN_SEGMENT, progress=progress, **options)
        psi_out = psi_out[1:]
    else:
        start = np.array(np.broadcast_to(psi_start, (N, n)), dtype=float)
        psi_out, snaps = follow_branches(model, rho_path, alpha_path, start, progress=progress, **options)

    coupling = coupling_at(tubes, rho_path)
    _, converged = newton_equilibria(psi_out, alpha_path, coupling, max_iter=3)
    eq = assess(psi_out, alpha_path, coupling, converged)
    result = PathSolution(rho_path, alpha_path, psi_out, eq.energy, eq.hessian_min_eig, eq.converged, snaps)
    if single:
        result = PathSolution(
            rho_path[:, 0], alpha_path[:, 0], psi_out[:, 0], eq.energy[:, 0],
            eq.hessian_min_eig[:, 0], eq.converged[:, 0], snaps,
        )
    return result
