"""Following a moving target with the tip, compiled (eq. 3): damped least squares from the previous solution.

A control loop asks for the joints that put the tip at a target a little way from the last one, every few
milliseconds. Each iterate is warm-started from the last equilibrium, so the robot stays on its branch (as
``analysis.inverse`` does); the tip's Jacobian is taken by forward differences of warm solves (one per
joint), and a step is kept only where it lands on a nearby stable equilibrium inside the reachable joint
space (``core.joints``) and lowers the error. The whole loop runs in one compiled call (the numpy driver of
``analysis.inverse`` spends about a millisecond of interpreter time per iteration).
``tests/core/test_compiled_tracking.py`` holds it to the forward kinematics and the joint rules.
"""

from __future__ import annotations

import numpy as np

from .compiled import CACHE_COMPILED, njit
from .compiled_transmission import PackedTubes, _solve, _step_buffers, _tip_pose, _warm_step, link_buffers

NUDGE = 1e-6  # [mm, rad] forward-difference step of the Jacobian
SETTLE_ITERATIONS = 12  # warm Newton iterations per solve
JOINT_TOLERANCE_MM = 1e-9
STALL_ITERATIONS = 8  # stop when the error fell by under 1 % over this many iterations
MAX_DAMPING = 1e8


@njit(cache=CACHE_COMPILED)
def _settle(q, psi_from, psi_to, tip, check_joints, L, d, K, c, offsets, curvatures, section_start, n, start, ell,
            present, k, A, g, H, delta, work, points, trig, pose):
    """The equilibrium warm-started from psi_from at commanded joints q (2n,) = (rho [mm], alpha [rad]) into
    psi_to, and the tip (3,) there; whether it is a nearby stable minimum (and, with ``check_joints``, inside
    the reachable joint space)."""
    rho = q[:n]
    if check_joints:
        for i in range(n):
            if rho[i] < -JOINT_TOLERANCE_MM or rho[i] > L[i] + JOINT_TOLERANCE_MM:
                return False
        for i in range(1, n):
            if rho[i] - L[i] > rho[i - 1] - L[i - 1] + JOINT_TOLERANCE_MM:
                return False
            if rho[i] + d[i] < rho[i - 1] + d[i - 1] - JOINT_TOLERANCE_MM:
                return False
    ok, m = _warm_step(rho, q[n:], psi_from, K, c, offsets, curvatures, section_start, n, SETTLE_ITERATIONS, psi_to,
                       start, ell, present, k, A, g, H, delta, work, points)
    _tip_pose(psi_to, K, n, m, ell, present, k, pose, trig)
    for i in range(3):
        tip[i] = pose[i, 3]
    return ok


@njit(cache=CACHE_COMPILED)
def _track(q0, psi0, target, low, high, scale, limit, L, d, K, c, offsets, curvatures, section_start, max_iter,
           stop_mm, q, psi, tip):
    """Damped least squares (Levenberg-Marquardt, Marquardt's diagonal scaling) from q0 on the branch of psi0
    toward the target (3,) [mm]; writes q, psi and the tip. Returns the iterations taken, or -1 where q0 itself
    is no stable equilibrium inside the joint space."""
    n = psi0.shape[0]
    size = 2 * n
    start, ell, present, k, points = link_buffers(n, section_start)
    A, g, H, delta, work = _step_buffers(n)
    trig = np.empty((2, n))
    pose = np.empty((4, 4))
    for i in range(size):
        q[i] = min(max(q0[i], low[i]), high[i])
    if not _settle(q, psi0, psi, tip, True, L, d, K, c, offsets, curvatures, section_start, n, start, ell, present, k,
                   A, g, H, delta, work, points, trig, pose):
        return -1
    J = np.zeros((3, size))
    e, e_trial = np.empty(3), np.empty(3)
    nudged, trial = np.empty(size), np.empty(size)
    psi_nudged, psi_trial = np.empty(n), np.empty(n)
    tip_nudged, tip_trial = np.empty(3), np.empty(3)
    gradient, step = np.empty(size), np.empty(size)
    M, M_work = np.empty((size, size)), np.empty((size, size + 1))
    active = np.empty(size, dtype=np.bool_)
    history = np.empty(max_iter + 1)
    err2 = 0.0
    for i in range(3):
        e[i] = target[i] - tip[i]
        err2 += e[i] * e[i]
    history[0] = np.sqrt(err2)
    damping = 1e-3
    stale = True
    iterations = 0
    while iterations < max_iter and np.sqrt(err2) >= stop_mm and damping <= MAX_DAMPING:
        if iterations >= STALL_ITERATIONS and history[iterations] > 0.99 * history[iterations - STALL_ITERATIONS]:
            break
        if stale:
            for j in range(size):
                for i in range(size):
                    nudged[i] = q[i]
                h = NUDGE if q[j] + NUDGE <= high[j] else -NUDGE
                nudged[j] += h
                _settle(nudged, psi, psi_nudged, tip_nudged, False, L, d, K, c, offsets, curvatures, section_start, n,
                        start, ell, present, k, A, g, H, delta, work, points, trig, pose)
                for i in range(3):
                    J[i, j] = (tip_nudged[i] - tip[i]) / h / scale[j]
            stale = False
        trace = 0.0
        for a in range(size):
            gradient[a] = 0.0
            for i in range(3):
                gradient[a] += J[i, a] * e[i]
            for b in range(size):
                v = 0.0
                for i in range(3):
                    v += J[i, a] * J[i, b]
                M[a, b] = v
            trace += M[a, a]
        for a in range(size):
            pushed_out = (q[a] <= low[a] + 1e-12 and gradient[a] < 0) or (q[a] >= high[a] - 1e-12 and gradient[a] > 0)
            active[a] = high[a] > low[a] + 1e-12 and not pushed_out
        for a in range(size):
            M[a, a] += damping * (M[a, a] + 1e-9 * trace)
        for a in range(size):
            for b in range(size):
                if not (active[a] and active[b]):
                    M[a, b] = 1.0 if a == b else 0.0
            if not active[a]:
                gradient[a] = 0.0
        _solve(M, gradient, size, step, M_work)
        shrink = 1.0
        for a in range(size):
            step[a] /= scale[a]
            if abs(step[a]) > 0.0 and limit[a] / abs(step[a]) < shrink:
                shrink = limit[a] / abs(step[a])
        for a in range(size):
            trial[a] = min(max(q[a] + step[a] * shrink, low[a]), high[a])
        ok = _settle(trial, psi, psi_trial, tip_trial, True, L, d, K, c, offsets, curvatures, section_start, n, start,
                     ell, present, k, A, g, H, delta, work, points, trig, pose)
        err2_trial = 0.0
        for i in range(3):
            e_trial[i] = target[i] - tip_trial[i]
            err2_trial += e_trial[i] * e_trial[i]
        if ok and err2_trial < err2:
            for a in range(size):
                q[a] = trial[a]
            for i in range(n):
                psi[i] = psi_trial[i]
            for i in range(3):
                tip[i] = tip_trial[i]
                e[i] = e_trial[i]
            err2 = err2_trial
            damping *= 0.2
            stale = True
        else:
            damping *= 10.0
        iterations += 1
        history[iterations] = np.sqrt(err2)
    return iterations


def track(packed: PackedTubes, L, d, q0, psi0, target_mm, low, high, scale, limit, max_iter: int, stop_mm: float):
    """``_track`` for one problem of the packed tube set (one row): joints q (2n,) [mm, rad], tube angles psi
    (n,) [rad], tip (3,) [mm] and the iterations taken (-1: the start is no stable equilibrium inside the joint
    space; then q, psi and the tip are the start's)."""
    q, psi, tip = np.empty(len(q0)), np.empty(len(psi0)), np.empty(3)
    as_floats = [np.ascontiguousarray(v, dtype=float) for v in (q0, psi0, target_mm, low, high, scale, limit, L, d)]
    iterations = _track(*as_floats, packed.K[0], packed.c[0], packed.offsets[0], packed.curvatures[0],
                        packed.section_start, int(max_iter), float(stop_mm), q, psi, tip)
    return q, psi, tip, int(iterations)
