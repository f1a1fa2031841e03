"""The rod model's Newton shooting in one compiled loop (numba): ``shooting.solve_rod``'s fast path.

``shooting.solve_rod`` with ``reference=True`` is the readable numpy version
of the same iteration; tests hold the two to 1e-12. Per configuration:
integrate the unknowns' start state with ``equations.integrate_kernel`` and
form the distal residual, stop when it is within the tolerance (after
``min_steps`` steps; with the determinant, the U nudged states integrated
first for the Jacobian there), else take the (bounded) step: quasi-Newton
with a given Jacobian while that converges fast, else Newton with the
finite-difference Jacobian of the U nudged states.
"""

from __future__ import annotations

import numpy as np

from ..compiled import CACHE_COMPILED, njit
from .equations import StateLayout, integrate_kernel

# a quasi-Newton step must cut the residual at least this much, or the Jacobian is rebuilt (here, where the
# kernel is: numba's cache sees this file change)
CHORD_CONTRACTION = 0.25


@njit(cache=CACHE_COMPILED)
def _newton_kernel(alpha, x0, config, transmission, GJ_transmission, base_force, tip_moment, scale, steps, ell, K, GJ, k,
                   mass, gravity, substeps, loaded, max_iter, max_step, min_steps, determinant, tolerance, layout,
                   jacobian_in, x_out, converged_out, norm_out, det_out, iterations_out, jacobian_out):
    """``layout``: the ``StateLayout`` offsets (tau, p, R, force, moment) and the state size. ``jacobian_in``
    (B, U, U): where finite (a solution's Jacobian a continuation step away), the first steps are
    quasi-Newton steps with it, Broyden-updated, while each cuts the residual by ``CHORD_CONTRACTION``;
    ``jacobian_out`` is the last exact one built (the solution's when ``determinant``), NaN if none was.
    ``scale`` and ``steps`` (C, U): each configuration's own unknown scales and difference steps (a batch of
    translations is solved as each alone would be)."""
    B, n = alpha.shape
    U = x0.shape[1]
    T0, P, R0, F0, M0, size = layout[0], layout[1], layout[2], layout[3], layout[4], layout[5]
    offsets = np.array([P, R0, F0, M0], dtype=np.int64)
    y0 = np.zeros((U + 1, size))
    out = np.empty((U + 1, size))
    nodes = np.empty((1, 1, 1))
    node_s = np.empty((1, 1))
    # False at run time: a literal False would type ``integrate_kernel``'s record as a literal, a second compile
    # of it beside the one for its Python caller
    record = min_steps < 0
    configs = np.empty(U + 1, dtype=np.int64)
    r = np.empty((U + 1, U))
    J = np.empty((U, U))
    r_last = np.empty(U)
    delta = np.zeros(U)
    for b in range(B):
        c = config[b]
        configs[:] = c
        x = x0[b].copy()
        converged = False
        norm = np.inf
        det = np.nan
        iterations = 0
        quasi = True  # a finite Jacobian given: the first steps are taken with it, Broyden-updated
        for i in range(U):
            for j in range(U):
                quasi = quasi and np.isfinite(jacobian_in[b, i, j])
                J[i, j] = jacobian_in[b, i, j]
                jacobian_out[b, i, j] = np.nan
        last_norm = np.inf
        for iterations in range(1, max_iter + 1):
            for t in range(U + 1):
                y0[t, :] = 0.0
                for i in range(U):
                    value = x[i] + (steps[c, i] if t == i + 1 else 0.0)
                    if i < n:
                        y0[t, T0 + i] = value  # tau_i(0)
                    else:
                        y0[t, M0 + i - n] = value  # m_x(0), m_y(0)
                total = 0.0
                for i in range(n):
                    y0[t, i] = alpha[b, i] + y0[t, T0 + i] * transmission[c, i] / GJ_transmission[i]  # theta at 0
                    total += y0[t, T0 + i]
                y0[t, R0] = 1.0
                y0[t, R0 + 4] = 1.0
                y0[t, R0 + 8] = 1.0
                if loaded:
                    for a in range(3):
                        y0[t, F0 + a] = base_force[c, a]
                    y0[t, M0 + 2] = total
            # the residual first, then (where a step or the determinant needs it) the U nudged trajectories:
            # each trajectory is integrated on its own, so the split changes no number
            integrate_kernel(configs[:1], y0[:1], offsets, ell, K, GJ, k, mass, gravity, substeps, loaded, record,
                              out[:1], nodes, node_s, loaded)
            _distal_residual(out[0], n, T0, R0, M0, tip_moment, loaded, r[0])
            norm = 0.0
            for i in range(U):
                if not np.isfinite(r[0, i]):
                    norm = np.nan  # a diverged trajectory: not converged
                    break
                norm = max(norm, abs(r[0, i]) / scale[c, i])
            converged = norm < tolerance
            done = converged and iterations > min_steps
            if done and not determinant:
                break
            finite = True
            # a quasi-Newton step while the residual falls fast (CHORD_CONTRACTION a step), else the exact Jacobian
            quasi = quasi and not done and (iterations == 1 or norm <= CHORD_CONTRACTION * last_norm)
            last_norm = norm
            if quasi and iterations > 1:
                # Broyden's update along the last step: J delta = the residual's change
                dd = 0.0
                for i in range(U):
                    dd += delta[i] * delta[i]
                if dd > 0.0:
                    for i in range(U):
                        miss = r[0, i] - r_last[i]
                        for j in range(U):
                            miss -= J[i, j] * delta[j]
                        for j in range(U):
                            J[i, j] += miss * delta[j] / dd
            if quasi:
                for i in range(U):
                    r_last[i] = r[0, i]
            else:
                integrate_kernel(configs[1:], y0[1:], offsets, ell, K, GJ, k, mass, gravity, substeps, loaded, record,
                                  out[1:], nodes, node_s, loaded)
                for t in range(1, U + 1):
                    _distal_residual(out[t], n, T0, R0, M0, tip_moment, loaded, r[t])
                for i in range(U):
                    for j in range(U):
                        J[i, j] = (r[j + 1, i] - r[0, i]) / steps[c, j]
                        jacobian_out[b, i, j] = J[i, j]
                        if not np.isfinite(J[i, j]):
                            finite = False
                if determinant:
                    if finite:
                        det = np.linalg.det(J)
                    else:
                        cleaned = np.where(np.isfinite(J), J, 0.0)
                        det = np.linalg.det(cleaned)
            if done:
                break
            delta[:] = 0.0
            if finite and np.all(np.isfinite(r[0])):
                try:
                    delta[:] = -np.linalg.solve(J, r[0])
                except Exception:  # noqa: BLE001  a singular Jacobian: no step (numpy gives inf or nan, zeroed)
                    delta[:] = 0.0
                for i in range(U):
                    if not np.isfinite(delta[i]):
                        delta[i] = 0.0
            if max_step > 0.0:
                largest = 0.0
                for i in range(U):
                    largest = max(largest, abs(delta[i]) / scale[c, i])
                if largest > max_step:
                    for i in range(U):
                        delta[i] *= max_step / largest
            for i in range(U):
                x[i] += delta[i]
        ok = converged
        for i in range(U):
            if not np.isfinite(x[i]):
                ok = False
        x_out[b] = x
        converged_out[b] = ok
        norm_out[b] = norm
        det_out[b] = det
        iterations_out[b] = iterations


@njit(cache=CACHE_COMPILED, inline='always')
def _distal_residual(y, n, T0, R0, M0, tip_moment, loaded, r):
    """``RodProblem.residual`` of one end state (``StateLayout`` vector)."""
    for i in range(n):
        r[i] = y[T0 + i]
    if not loaded:
        return
    # R row-major at R0: column 2 is (R[0,2], R[1,2], R[2,2])
    r[n - 1] -= y[R0 + 2] * tip_moment[0] + y[R0 + 5] * tip_moment[1] + y[R0 + 8] * tip_moment[2]
    for i in range(2):
        total = 0.0
        for j in range(3):
            total += y[R0 + 3 * j + i] * (y[M0 + j] - tip_moment[j])
        r[n + i] = total


@njit(cache=CACHE_COMPILED)
def _advance_kernel(state, alpha, t, lever, config, segment, transmission, GJ_transmission, base_force, tip_moment,
                    scale, ell, K, GJ, k, mass, gravity, substeps, loaded, max_iter, max_step, tolerance, layout,
                    jump_limit, n, U, min_steps, determinant):
    """``branches.RodBranches.step`` for the steps of one path along a segment, in order (fractions t (S,), inputs
    alpha (S, n), mesh ``config[s]`` of the arrays, psi = alpha + tau(0) lever / GJ), without returning to
    Python: Newton from the secant predictor, then from the last solution, each starting with quasi-Newton steps
    on the last solution's Jacobian (carried in the state); a step passes when Newton converges
    with the determinant's sign kept and psi within ``jump_limit``. ``state`` (the ``RodBranches`` layout) is
    carried in place; returns the steps passed (a failed step stops the path). ``min_steps`` (0) and
    ``determinant`` (True) come from Python so that ``_newton_kernel`` is compiled once, for both callers
    (constants here would be typed as literals: a second compile of the whole kernel)."""
    zero = np.zeros(1, dtype=np.int64)
    steps = 1e-7 * scale
    x_out = np.empty((1, U))
    converged = np.empty(1, dtype=np.bool_)
    norm = np.empty(1)
    det = np.empty(1)
    iterations = np.empty(1, dtype=np.int64)
    jacobian = np.empty((1, U, U))
    jacobian_out = np.empty((1, U, U))
    J_at = 2 * U + n + 5  # the state's solution Jacobian, row-major
    guess = np.empty((2, U))
    theta = np.empty(n)
    a = np.empty((1, n))
    for s in range(len(t)):
        c = config[s]
        sign = state[U + n]
        t_before, t_here, number = state[2 * U + n + 2], state[2 * U + n + 3], state[2 * U + n + 4]
        history = number == segment and np.isfinite(t_before) and t_here != t_before
        for i in range(U):
            history = history and np.isfinite(state[U + n + 2 + i])
        tries = 0
        if history:
            for i in range(U):
                guess[0, i] = state[i] + (state[i] - state[U + n + 2 + i]) * (t[s] - t_here) / (t_here - t_before)
            tries = 1
        for i in range(U):
            guess[tries, i] = state[i]
        tries += 1
        for i in range(n):
            a[0, i] = alpha[s, i]
        for i in range(U):
            for j in range(U):
                jacobian[0, i, j] = state[J_at + i * U + j]
        passed = False
        for g in range(tries):
            _newton_kernel(a, guess[g:g + 1], zero, transmission[c:c + 1], GJ_transmission, base_force[c:c + 1],
                           tip_moment, scale[c:c + 1], steps[c:c + 1], ell[c:c + 1], K[c:c + 1], GJ[c:c + 1], k[c:c + 1],
                           mass[c:c + 1], gravity, substeps[c:c + 1], loaded, max_iter, max_step, min_steps, determinant,
                           tolerance, layout, jacobian, x_out, converged, norm, det, iterations, jacobian_out)
            jump = 0.0
            for i in range(n):
                theta[i] = alpha[s, i] + x_out[0, i] * lever[s, i] / GJ_transmission[i]
                jump = max(jump, abs(theta[i] - state[U + i]))
            if converged[0] and np.sign(det[0]) == sign and jump <= jump_limit:
                passed = True
                break
        if not passed:
            return s
        own_t = t_here if number == segment else np.nan
        for i in range(U):
            state[U + n + 2 + i] = state[i]  # the solution this step came from
            state[i] = x_out[0, i]
        for i in range(n):
            state[U + i] = theta[i]
        state[U + n] = np.sign(det[0])
        state[U + n + 1] = 1.0
        state[2 * U + n + 2] = own_t
        state[2 * U + n + 3] = t[s]
        state[2 * U + n + 4] = segment
        for i in range(U):
            for j in range(U):
                state[J_at + i * U + j] = jacobian_out[0, i, j]
    return len(t)


def advance(problem, state: np.ndarray, alpha: np.ndarray, t: np.ndarray, config: np.ndarray, segment: int,
            max_iter: int, max_step: float, tolerance: float, jump_limit: float) -> tuple[np.ndarray, int]:
    """``_advance_kernel`` on a problem whose configurations (one, or one per step) hold the steps' translations:
    the state after the steps passed and how many passed."""
    transmission, GJ_transmission, force, tip_moment, scale, kernel_arrays, gravity, offsets = _kernel_inputs(problem)
    ell, K, GJ, k, mass, substeps = kernel_arrays
    n = problem.tubes.n
    rho = np.broadcast_to(problem.rho, problem.mesh.end_s.shape + (n,)).reshape(-1, n)
    lever = np.ascontiguousarray((transmission + rho)[config])
    state = np.array(state, dtype=float)
    passed = _advance_kernel(state, np.ascontiguousarray(alpha, dtype=float), np.ascontiguousarray(t, dtype=float), lever,
                             np.ascontiguousarray(config, dtype=np.int64), float(segment), transmission, GJ_transmission,
                             force, tip_moment, scale, ell, K, GJ, k, mass, gravity, substeps, problem.loaded, max_iter,
                             float(max_step), tolerance, offsets,
                             jump_limit, n, problem.unknowns, 0, True)
    return state, int(passed)


def _kernel_inputs(problem):
    """The kernel's arrays for a problem, made once per mesh (a path solves one problem many times; the numpy
    preparation cost a quarter of a warm solve)."""
    cached = problem.kernel_inputs
    if cached is not None and cached[0] is problem.mesh:
        return cached[1]
    mesh = problem.mesh
    n = problem.tubes.n
    configs = mesh.end_s.shape
    C = max(int(np.prod(configs)), 1)
    transmission = np.asarray(mesh.transmission, dtype=float)
    transmission = np.ascontiguousarray((transmission if transmission.shape == configs + (n,) else
                                         np.broadcast_to(transmission, configs + (n,))).reshape(C, n))
    # a writable copy: a read-only array (broadcast_to gives one) would compile every kernel a second time
    force = np.array(np.broadcast_to(problem.base_force(), configs + (3,)).reshape(C, 3), dtype=float) \
        if problem.loaded else np.zeros((C, 3))
    layout = StateLayout(n)
    inputs = (transmission, np.asarray(mesh.GJ_transmission, dtype=float), force,
              np.asarray(problem.loads.tip_moment_Nmm, dtype=float),
              np.ascontiguousarray(problem.scales(per_configuration=True), dtype=float),
              mesh.kernel_arrays, np.asarray(problem.loads.gravity, dtype=float),
              np.array([layout.tau, layout.p, layout.R, layout.force, layout.moment, layout.size], dtype=np.int64))
    problem.kernel_inputs = (mesh, inputs)
    return inputs


def newton(problem, alpha: np.ndarray, x: np.ndarray, max_iter: int, max_step: float | None, min_steps: int,
           determinant: bool, tolerance: float, jacobian: np.ndarray | None = None):
    """The compiled Newton for ``problem`` at alpha (..., n) from unknowns x (..., U), starting with quasi-Newton
    steps on ``jacobian`` (..., U, U) where given and finite (``_newton_kernel``): x, converged, norm, det, the
    last exact Jacobian built (each with the batch's shape) and the largest iteration count; None if the batch
    does not map onto the mesh's configurations (one, or one per item)."""
    mesh = problem.mesh
    n = problem.tubes.n
    configs = mesh.end_s.shape
    lead = np.broadcast_shapes(alpha.shape[:-1], x.shape[:-1])
    C = max(int(np.prod(configs)), 1)
    Bn = max(int(np.prod(lead)), 1)
    if C == 1:
        config = np.zeros(Bn, dtype=np.int64)
    elif tuple(configs) == tuple(lead):
        config = np.arange(Bn, dtype=np.int64)
    else:
        return None
    # writable copies: the kernel's types then match ``_advance_kernel``'s call of it (one compile, not two)
    alpha_b = np.array(np.broadcast_to(alpha, lead + (n,)).reshape(Bn, n), dtype=float)
    U = x.shape[-1]
    x_b = np.array(np.broadcast_to(x, lead + (U,)).reshape(Bn, U), dtype=float)
    transmission, GJ_transmission, force, tip_moment, scale, kernel_arrays, gravity, offsets = _kernel_inputs(problem)
    x_out = np.empty((Bn, U))
    converged = np.empty(Bn, dtype=np.bool_)
    norm = np.empty(Bn)
    det = np.empty(Bn)
    iterations = np.empty(Bn, dtype=np.int64)
    jacobian_in = np.full((Bn, U, U), np.nan) if jacobian is None else \
        np.array(np.broadcast_to(jacobian, lead + (U, U)).reshape(Bn, U, U), dtype=float, order="C")  # one layout: one compile
    jacobian_out = np.empty((Bn, U, U))
    ell, K, GJ, k, mass, substeps = kernel_arrays
    _newton_kernel(alpha_b, x_b, config, transmission, GJ_transmission, force, tip_moment, scale, 1e-7 * scale, ell, K,
                   GJ, k, mass, gravity, substeps, problem.loaded, max_iter, -1.0 if max_step is None else float(max_step),
                   min_steps, determinant, tolerance, offsets, jacobian_in, x_out, converged, norm, det, iterations,
                   jacobian_out)
    if not determinant:
        det[:] = np.nan
    return (x_out.reshape(lead + (U,)), converged.reshape(lead), norm.reshape(lead), det.reshape(lead),
            jacobian_out.reshape(lead + (U, U)), int(iterations.max()) if Bn else 0)


__all__ = ["advance", "newton"]
