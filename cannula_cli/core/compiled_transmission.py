"""The transmission model's pipeline as one compiled loop: links (eq. 1), couplings (eq. 3), Newton, tip pose (eq. 4).

The numpy modules (``core.links``, ``core.energy``, ``core.equilibrium``,
``core.kinematics``) are the readable reference, and each equation lives
there; this module does the same arithmetic configuration by configuration
in compiled code, where numpy's per-call overhead dominated (a 2-tube solve
is a few hundred floating-point operations). ``tests/core/test_compiled_transmission.py``
holds it to the reference to 1e-9 on random configurations, snaps included.

Tube sets are packed (``pack_tubes``) into arrays: bending stiffness K and
transmission stiffness c per tube, and each tube's section offsets and
curvatures, one row per tube set; configuration k uses row ``tube_set[k]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .compiled import CACHE_COMPILED, njit
from .continuation import (BRANCH_JUMP_LIMIT_RAD, FALL_ITERATIONS, MAX_FALLS_PER_STEP, NEWTON_STEP_BOUND_RAD, NEWTON_TOL_RAD,
                           STABILITY_FACTOR)
from .continuation import NEWTON_ITERATIONS as FALL_POLISH_ITERATIONS  # descend_to_minimum's final Newton polish
from .tubes import TubeSet

CHUNK = 65_536  # configurations per compiled call of a large batch


@dataclass(frozen=True)
class PackedTubes:
    """Tube sets as arrays: K, c (S, n); offsets (S, P) and curvatures (S, Q), tube i's sections at
    ``section_start[i]:section_start[i + 1]`` of the curvatures and ``section_start[i] + i`` of the offsets."""

    K: np.ndarray
    c: np.ndarray
    offsets: np.ndarray
    curvatures: np.ndarray
    section_start: np.ndarray


def pack_tubes(tubes: TubeSet | Sequence[TubeSet]) -> PackedTubes:
    """One row per tube set; the sets must have the same tubes and section counts (they differ in values)."""
    sets = [tubes] if isinstance(tubes, TubeSet) else list(tubes)
    counts = [len(t.section_lengths) for t in sets[0].tubes]
    for other in sets[1:]:
        if [len(t.section_lengths) for t in other.tubes] != counts:
            raise ValueError("tube sets of one batch must have the same sections")
    section_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    offsets = np.array([np.concatenate([np.concatenate([[0.0], np.cumsum(t.section_lengths)]) for t in s.tubes]) for s in sets])
    curvatures = np.array([np.concatenate([np.asarray(t.section_curvatures, dtype=float) for t in s.tubes]) for s in sets])
    return PackedTubes(np.array([s.K for s in sets]), np.array([s.c for s in sets]), offsets,
                       curvatures.reshape(len(sets), -1), section_start)


@njit(cache=CACHE_COMPILED, inline='always')
def links_kernel(rho, offsets, curvatures, section_start, n, start, ell, present, k, points):
    """Eq. (1) for one configuration: sorted transition points -> links; returns the link count m.

    ``points`` is scratch space of the total number of transition points (plus the base)."""
    total = len(points)
    _transition_points(rho, offsets, section_start, n, points)
    for a in range(1, total):  # insertion sort: a handful of points
        v = points[a]
        b = a - 1
        while b >= 0 and points[b] > v:
            points[b + 1] = points[b]
            b -= 1
        points[b + 1] = v
    m = total - 1
    for j in range(m):
        start[j] = points[j]
        ell[j] = points[j + 1] - points[j]
        mid = points[j] + 0.5 * ell[j]
        for i in range(n):
            base = section_start[i] + i
            sections = section_start[i + 1] - section_start[i]
            end = rho[i] + offsets[base + sections]
            present[i, j] = mid < end
            kij = 0.0
            for r in range(sections):
                if mid >= rho[i] + offsets[base + r] and mid < rho[i] + offsets[base + r + 1]:
                    kij = curvatures[section_start[i] + r]
            k[i, j] = kij
    return m


@njit(cache=CACHE_COMPILED)
def link_buffers(n, section_start):
    """Scratch space of ``links_kernel`` for one configuration of n tubes: start, ell, present, k and the points."""
    count = 1  # the base and every transition point
    for i in range(n):
        count += section_start[i + 1] - section_start[i] + 1
    return (np.empty(count), np.empty(count), np.zeros((n, count), dtype=np.bool_), np.zeros((n, count)),
            np.empty(count))


@njit(cache=CACHE_COMPILED)
def _step_buffers(n):
    """Scratch space of ``_warm_step`` for n tubes: couplings A, gradient, Hessian, Newton step, solver work."""
    return np.empty((n, n)), np.empty(n), np.empty((n, n)), np.empty(n), np.empty((n, n + 1))


@njit(cache=CACHE_COMPILED, inline='always')
def _couplings(K, n, m, ell, present, k, A):
    """A_ab of eq. (3): sum over links of ell K_a k_a K_b k_b / W (a != b)."""
    for a in range(n):
        for b in range(n):
            A[a, b] = 0.0
    for j in range(m):
        W = 0.0
        for i in range(n):
            if present[i, j]:
                W += K[i]
        if W <= 0.0:
            continue
        for a in range(n):
            if not present[a, j]:
                continue
            for b in range(a + 1, n):
                if present[b, j]:
                    v = ell[j] * K[a] * k[a, j] * K[b] * k[b, j] / W
                    A[a, b] += v
                    A[b, a] += v


@njit(cache=CACHE_COMPILED, inline='always')
def _gradient_hessian(psi, alpha, c, A, n, g, H):
    for i in range(n):
        g[i] = c[i] * (psi[i] - alpha[i])
        for b in range(n):
            H[i, b] = 0.0
        H[i, i] = c[i]
    for a in range(n):
        for b in range(a + 1, n):
            d = psi[a] - psi[b]
            s = A[a, b] * np.sin(d)
            co = A[a, b] * np.cos(d)
            g[a] += s
            g[b] -= s
            H[a, a] += co
            H[b, b] += co
            H[a, b] -= co
            H[b, a] -= co


@njit(cache=CACHE_COMPILED, inline='always')
def _hessian(psi, c, A, n, H):
    """The Hessian of ``_gradient_hessian`` alone (the cosines only): where only stability is asked."""
    for i in range(n):
        for b in range(n):
            H[i, b] = 0.0
        H[i, i] = c[i]
    for a in range(n):
        for b in range(a + 1, n):
            co = A[a, b] * np.cos(psi[a] - psi[b])
            H[a, a] += co
            H[b, b] += co
            H[a, b] -= co
            H[b, a] -= co


@njit(cache=CACHE_COMPILED, inline='always')
def _solve(H, rhs, n, out, work):
    """H out = rhs by Gaussian elimination with partial pivoting (Cramer for 2 x 2); a singular system gives out = 0."""
    if n == 2:
        det = H[0, 0] * H[1, 1] - H[0, 1] * H[1, 0]
        if det == 0.0:
            out[0] = 0.0
            out[1] = 0.0
        else:
            out[0] = (H[1, 1] * rhs[0] - H[0, 1] * rhs[1]) / det
            out[1] = (H[0, 0] * rhs[1] - H[1, 0] * rhs[0]) / det
        return
    for i in range(n):
        for j in range(n):
            work[i, j] = H[i, j]
        work[i, n] = rhs[i]
    for col in range(n):
        pivot = col
        for r in range(col + 1, n):
            if abs(work[r, col]) > abs(work[pivot, col]):
                pivot = r
        if work[pivot, col] == 0.0:
            for i in range(n):
                out[i] = 0.0
            return
        if pivot != col:
            for j in range(n + 1):
                t = work[col, j]
                work[col, j] = work[pivot, j]
                work[pivot, j] = t
        for r in range(col + 1, n):
            f = work[r, col] / work[col, col]
            for j in range(col, n + 1):
                work[r, j] -= f * work[col, j]
    for i in range(n - 1, -1, -1):
        v = work[i, n]
        for j in range(i + 1, n):
            v -= work[i, j] * out[j]
        out[i] = v / work[i, i]


@njit(cache=CACHE_COMPILED, inline='always')
def _smallest_eigenvalue(H, n):
    if n == 1:
        return H[0, 0]
    if n == 2:
        mean = 0.5 * (H[0, 0] + H[1, 1])
        half = 0.5 * (H[0, 0] - H[1, 1])
        return mean - np.sqrt(half * half + H[0, 1] * H[0, 1])
    if n == 3:
        # symmetric 3 x 3: the trigonometric closed form (Smith 1961), far cheaper than a LAPACK call
        off = H[0, 1] ** 2 + H[0, 2] ** 2 + H[1, 2] ** 2
        q = (H[0, 0] + H[1, 1] + H[2, 2]) / 3.0
        if off == 0.0:
            return min(H[0, 0], min(H[1, 1], H[2, 2]))
        a, b, c = H[0, 0] - q, H[1, 1] - q, H[2, 2] - q
        p = np.sqrt((a * a + b * b + c * c + 2.0 * off) / 6.0)
        det = (a * (b * c - H[1, 2] ** 2) - H[0, 1] * (H[0, 1] * c - H[1, 2] * H[0, 2])
               + H[0, 2] * (H[0, 1] * H[1, 2] - b * H[0, 2])) / p**3
        r = min(1.0, max(-1.0, 0.5 * det))
        return q + 2.0 * p * np.cos(np.arccos(r) / 3.0 + 2.0 * np.pi / 3.0)
    return np.linalg.eigvalsh(H)[0]


@njit(cache=CACHE_COMPILED, inline='always')
def _tip_pose(theta, K, n, m, ell, present, k, out, trig):
    """Eq. (2) per link and the product of eq. (4) to the tip, into out (4, 4), the rotation the innermost tube's
    material frame (``core.kinematics``). Each link's exp(l xi) is the constant-curvature arc of
    ``core.kinematics.transform_from_arc``, composed as a 3 x 3 rotation and a position held in scalars (the
    4 x 4 product's bottom row is constant; registers, not memory); trig: scratch space for the tubes' cosines
    and sines."""
    cos_theta = trig[0]
    sin_theta = trig[1]
    for i in range(n):
        cos_theta[i] = np.cos(theta[i])
        sin_theta[i] = np.sin(theta[i])
    r00, r01, r02 = 1.0, 0.0, 0.0
    r10, r11, r12 = 0.0, 1.0, 0.0
    r20, r21, r22 = 0.0, 0.0, 1.0
    x, y, z = 0.0, 0.0, 0.0
    for j in range(m):
        W = 0.0
        chi = 0.0
        gamma = 0.0
        for i in range(n):
            if present[i, j]:
                W += K[i]
                chi += K[i] * k[i, j] * cos_theta[i]
                gamma += K[i] * k[i, j] * sin_theta[i]
        if W > 0.0:
            chi /= W
            gamma /= W
        else:
            chi = 0.0
            gamma = 0.0
        length = ell[j]
        kappa = np.sqrt(chi * chi + gamma * gamma)
        angle = kappa * length
        if kappa > 0.0:
            dx, dy = chi / kappa, gamma / kappa
        else:
            dx, dy = 1.0, 0.0
        # the half angle's sine and cosine give the rest: two trigonometric calls, and 1 - cos without cancellation
        half = 0.5 * angle
        s_half, c_half = np.sin(half), np.cos(half)
        sn = 2.0 * s_half * c_half
        v = 2.0 * s_half * s_half
        cs = 1.0 - v
        if angle != 0.0:
            sinc = sn / angle
            sinc_half = s_half / half
        else:
            sinc = 1.0
            sinc_half = 1.0
        lateral = length * angle * 0.5 * sinc_half * sinc_half  # (1 - cos) / kappa
        lx, ly, lz = dx * lateral, dy * lateral, length * sinc
        a00, a01, a02 = cs + dy * dy * v, -dx * dy * v, dx * sn
        a10, a11, a12 = a01, cs + dx * dx * v, dy * sn
        a20, a21, a22 = -dx * sn, -dy * sn, cs
        x += r00 * lx + r01 * ly + r02 * lz
        y += r10 * lx + r11 * ly + r12 * lz
        z += r20 * lx + r21 * ly + r22 * lz
        r00, r01, r02 = (r00 * a00 + r01 * a10 + r02 * a20, r00 * a01 + r01 * a11 + r02 * a21,
                         r00 * a02 + r01 * a12 + r02 * a22)
        r10, r11, r12 = (r10 * a00 + r11 * a10 + r12 * a20, r10 * a01 + r11 * a11 + r12 * a21,
                         r10 * a02 + r11 * a12 + r12 * a22)
        r20, r21, r22 = (r20 * a00 + r21 * a10 + r22 * a20, r20 * a01 + r21 * a11 + r22 * a21,
                         r20 * a02 + r21 * a12 + r22 * a22)
    # the tip frame is the innermost tube's material frame: the backbone frame turned by its angle
    c_n = cos_theta[n - 1]
    s_n = sin_theta[n - 1]
    out[0, 0], out[0, 1], out[0, 2], out[0, 3] = c_n * r00 + s_n * r01, c_n * r01 - s_n * r00, r02, x
    out[1, 0], out[1, 1], out[1, 2], out[1, 3] = c_n * r10 + s_n * r11, c_n * r11 - s_n * r10, r12, y
    out[2, 0], out[2, 1], out[2, 2], out[2, 3] = c_n * r20 + s_n * r21, c_n * r21 - s_n * r20, r22, z
    out[3, 0], out[3, 1], out[3, 2], out[3, 3] = 0.0, 0.0, 0.0, 1.0


@njit(cache=CACHE_COMPILED)
def _warm_step(rho, alpha, psi0, K, c, offsets, curvatures, section_start, n, max_iter, psi, start, ell, present, k, A, g, H,
               delta, work, points):
    """One configuration: links, couplings, Newton from psi0 (bounded steps) into psi; whether it is a nearby stable
    minimum (``core.equilibrium.try_steps``). Returns (ok, m)."""
    m = links_kernel(rho, offsets, curvatures, section_start, n, start, ell, present, k, points)
    _couplings(K, n, m, ell, present, k, A)
    return _warm_newton(alpha, psi0, c, n, max_iter, psi, A, g, H, delta, work), m


@njit(cache=CACHE_COMPILED)
def _warm_newton(alpha, psi0, c, n, max_iter, psi, A, g, H, delta, work):
    """``_warm_step`` at given couplings A: Newton from psi0 into psi; whether it is a nearby stable minimum."""
    for i in range(n):
        psi[i] = psi0[i]
    converged = False
    for _ in range(max_iter):
        _gradient_hessian(psi, alpha, c, A, n, g, H)
        for i in range(n):
            g[i] = -g[i]
        _solve(H, g, n, delta, work)
        size = 0.0
        for i in range(n):
            if abs(delta[i]) > size:
                size = abs(delta[i])
        scale = 1.0 if size <= NEWTON_STEP_BOUND_RAD else NEWTON_STEP_BOUND_RAD / size
        for i in range(n):
            psi[i] += delta[i] * scale
        if size < NEWTON_TOL_RAD:
            converged = True
            break
    finite = True
    jump = 0.0
    for i in range(n):
        if not np.isfinite(psi[i]):
            finite = False
        d = abs(psi[i] - psi0[i])
        if d > jump:
            jump = d
    _hessian(psi, c, A, n, H)
    softest = np.inf
    for i in range(n):
        tube_scale = c[i]
        for b in range(n):
            tube_scale += abs(A[i, b])
        if tube_scale < softest:
            softest = tube_scale
    stable = _smallest_eigenvalue(H, n) > STABILITY_FACTOR * softest
    return converged and finite and stable and jump <= BRANCH_JUMP_LIMIT_RAD


@njit(cache=CACHE_COMPILED, inline='always')
def _transition_points(rho, offsets, section_start, n, points):
    """The base and every tube's section boundaries at translations rho, in tube order (``links_kernel`` sorts them)."""
    points[0] = 0.0
    q = 1
    for i in range(n):
        base = section_start[i] + i
        for r in range(section_start[i + 1] - section_start[i] + 1):
            points[q] = rho[i] + offsets[base + r]
            q += 1


@njit(cache=CACHE_COMPILED, inline='always')
def _order_kept(rho0, rho1, offsets, section_start, n, before, after):
    """Whether no two transition points pass each other between translations rho0 and rho1 (each moves linearly
    with a straight move): the links keep their order, their lengths move linearly, and so do the couplings."""
    _transition_points(rho0, offsets, section_start, n, before)
    _transition_points(rho1, offsets, section_start, n, after)
    for a in range(len(before)):
        for b in range(a + 1, len(before)):
            if (before[a] - before[b]) * (after[a] - after[b]) < 0.0:
                return False
    return True


@njit(cache=CACHE_COMPILED)
def _warm_steps(rho, alpha, psi0, tube_set, K, c, offsets, curvatures, section_start, max_iter, psi_out, ok_out,
                with_pose, pose_out):
    """Every configuration's ``_warm_step``; with ``with_pose`` its tip pose at the new psi too (links built once)."""
    N, n = rho.shape
    start, ell, present, k, points = link_buffers(n, section_start)
    A, g, H, delta, work = _step_buffers(n)
    trig = np.empty((2, n))
    s = tube_set[0] if N else 0
    K_s, c_s, offsets_s, curvatures_s = K[s], c[s], offsets[s], curvatures[s]
    for t in range(N):
        if tube_set[t] != s:  # a batch of one tube set (the usual case) takes its rows once
            s = tube_set[t]
            K_s, c_s, offsets_s, curvatures_s = K[s], c[s], offsets[s], curvatures[s]
        ok, m = _warm_step(rho[t], alpha[t], psi0[t], K_s, c_s, offsets_s, curvatures_s, section_start, n, max_iter,
                           psi_out[t], start, ell, present, k, A, g, H, delta, work, points)
        ok_out[t] = ok
        if with_pose:
            _tip_pose(psi_out[t], K_s, n, m, ell, present, k, pose_out[t], trig)


@njit(cache=CACHE_COMPILED, inline='always')
def _joints_at(rho_path, alpha_path, w, q, fraction, n, rho, alpha):
    """rho, alpha at ``fraction`` of path q's segment w (as ``continuation.Segment.joints``)."""
    for i in range(n):
        rho[i] = rho_path[w, q, i] + fraction * (rho_path[w + 1, q, i] - rho_path[w, q, i])
        alpha[i] = alpha_path[w, q, i] + fraction * (alpha_path[w + 1, q, i] - alpha_path[w, q, i])


@njit(cache=CACHE_COMPILED)
def _through_fold(rho_path, alpha_path, w, q, t0, t1, min_dt, psi, K, c, offsets, curvatures, section_start, max_iter,
                  start, ell, present, k, points, A, g, H, delta, work, rho, alpha, before, trial, snap_path,
                  snap_segment, snap_fraction, snap_before, snap_after, snap_count):
    """``continuation._through_folds`` for one path whose step from t0 to t1 of segment w failed: bisect to the
    fold (to ``min_dt``), fall, go on, at most MAX_FALLS_PER_STEP times; psi (at t0) is carried to t1 in place
    and each snap appended to the snap arrays (its fractions lo, hi in snap_fraction)."""
    n = len(psi)
    bisections = int(np.ceil(np.log2(max((t1 - t0) / min_dt, 2.0))))
    t = t0
    for attempt in range(MAX_FALLS_PER_STEP):
        lo, hi = t, t1
        for i in range(n):
            before[i] = psi[i]
        # after a fall, first the step to t1 from where it landed (b = -1), then the bisection; one call site of
        # _warm_step keeps the kernel's compile time down
        for b in range(-1 if attempt else 0, bisections):
            target = t1 if b < 0 else 0.5 * (lo + hi)
            _joints_at(rho_path, alpha_path, w, q, target, n, rho, alpha)
            ok, _ = _warm_step(rho, alpha, before, K, c, offsets, curvatures, section_start, n, max_iter, trial, start, ell,
                               present, k, A, g, H, delta, work, points)
            if b < 0 and ok:
                for i in range(n):
                    psi[i] = trial[i]
                return
            if b >= 0:
                if ok:
                    lo = target
                    for i in range(n):
                        before[i] = trial[i]
                else:
                    hi = target
        # the fall at hi: the descent, then its Newton polish
        _joints_at(rho_path, alpha_path, w, q, hi, n, rho, alpha)
        m = links_kernel(rho, offsets, curvatures, section_start, n, start, ell, present, k, points)
        _couplings(K, n, m, ell, present, k, A)
        for i in range(n):
            trial[i] = before[i]
        _descend_one(trial, alpha, c, A, n, FALL_ITERATIONS)
        _warm_newton(alpha, trial, c, n, FALL_POLISH_ITERATIONS, psi, A, g, H, delta, work)
        jump = 0.0
        for i in range(n):
            jump = max(jump, abs(psi[i] - before[i]))
        if jump > BRANCH_JUMP_LIMIT_RAD:
            e = snap_count[0]
            snap_path[e], snap_segment[e] = q, w
            snap_fraction[e, 0], snap_fraction[e, 1] = lo, hi
            for i in range(n):
                snap_before[e, i] = before[i]
                snap_after[e, i] = psi[i]
            snap_count[0] = e + 1
        t = hi


@njit(cache=CACHE_COMPILED)
def _advance_segments(rho_path, alpha_path, index, psi, substeps, min_dt, segment, done, stop, tube_set, K, c, offsets,
                      curvatures, section_start, max_iter, waypoints, ok_out, snap_path, snap_segment, snap_fraction,
                      snap_before, snap_after, snap_count):
    """Each path's continuation (``continuation.follow_branches``) across its segments in one call, folds
    included (``_through_fold``): path index[t] from step done[t] + 1 of segment segment[t] up to waypoint
    ``stop``, psi carried in place and written into ``waypoints`` (W, N, n) at each waypoint reached (segment k
    ends at waypoint k + 1), snaps appended to the snap arrays. A path stops early only where the snap arrays
    could overflow at a fold: segment[t], done[t] say where (the last step passed) and ok_out[t] is False; a
    path that reached ``stop`` has segment[t] = stop, done[t] = 0."""
    n = rho_path.shape[2]
    start, ell, present, k, points = link_buffers(n, section_start)
    A, g, H, delta, work = _step_buffers(n)
    A_fold = np.empty((n, n))  # the fold's own couplings: A holds the segment's between steps
    fold_rho, fold_alpha, fold_before, fold_trial = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    rho = np.empty(n)
    alpha = np.empty(n)
    d_rho = np.empty(n)
    d_alpha = np.empty(n)
    new = np.empty(n)
    A0, A1 = np.empty((n, n)), np.empty((n, n))
    before, after = np.empty(len(points)), np.empty(len(points))
    for t in range(len(index)):
        q = index[t]
        s = tube_set[t]
        ok_out[t] = True
        while segment[t] < stop:
            w = segment[t]
            moved = False
            for i in range(n):  # as ``continuation.Segment``: the move, then each step's fraction of it
                d_rho[i] = rho_path[w + 1, q, i] - rho_path[w, q, i]
                d_alpha[i] = alpha_path[w + 1, q, i] - alpha_path[w, q, i]
                moved = moved or d_rho[i] != 0.0
            # couplings once for the segment: constant while the robot only turns, linear in the step's fraction
            # while the links keep their order (each link's length is); else eq. (1) at every step
            linear = not moved or _order_kept(rho_path[w, q], rho_path[w + 1, q], offsets[s], section_start, n, before,
                                               after)
            if linear:
                m = links_kernel(rho_path[w, q], offsets[s], curvatures[s], section_start, n, start, ell, present, k, points)
                _couplings(K[s], n, m, ell, present, k, A)
                if moved:
                    for a in range(n):
                        for b in range(n):
                            A0[a, b] = A[a, b]
                    m = links_kernel(rho_path[w + 1, q], offsets[s], curvatures[s], section_start, n, start, ell, present, k,
                               points)
                    _couplings(K[s], n, m, ell, present, k, A1)
            steps = substeps[w, q]
            for step in range(done[t] + 1, steps + 1):
                fraction = step / steps
                for i in range(n):
                    rho[i] = rho_path[w, q, i] + fraction * d_rho[i]
                    alpha[i] = alpha_path[w, q, i] + fraction * d_alpha[i]
                if linear:
                    if moved:
                        for a in range(n):
                            for b in range(n):
                                A[a, b] = A0[a, b] + fraction * (A1[a, b] - A0[a, b])
                    ok = _warm_newton(alpha, psi[t], c[s], n, max_iter, new, A, g, H, delta, work)
                else:
                    ok, _ = _warm_step(rho, alpha, psi[t], K[s], c[s], offsets[s], curvatures[s], section_start, n,
                                       max_iter, new, start, ell, present, k, A, g, H, delta, work, points)
                if ok:
                    for i in range(n):
                        psi[t, i] = new[i]
                else:
                    if snap_count[0] + MAX_FALLS_PER_STEP > len(snap_path):
                        ok_out[t] = False  # the caller makes room and calls again from here
                        break
                    _through_fold(rho_path, alpha_path, w, q, (step - 1) / steps, fraction, min_dt[w, q], psi[t], K[s],
                                  c[s], offsets[s], curvatures[s], section_start, max_iter, start, ell, present, k, points,
                                  A_fold, g, H, delta, work, fold_rho, fold_alpha, fold_before, fold_trial, snap_path,
                                  snap_segment, snap_fraction, snap_before, snap_after, snap_count)
                done[t] = step
            if not ok_out[t]:
                break
            for i in range(n):
                waypoints[w + 1, q, i] = psi[t, i]
            segment[t] = w + 1
            done[t] = 0


@njit(cache=CACHE_COMPILED)
def _tip_poses(rho, theta, tube_set, K, offsets, curvatures, section_start, out):
    N, n = rho.shape
    start, ell, present, k, points = link_buffers(n, section_start)
    trig = np.empty((2, n))
    for t in range(N):
        s = tube_set[t]
        m = links_kernel(rho[t], offsets[s], curvatures[s], section_start, n, start, ell, present, k, points)
        _tip_pose(theta[t], K[s], n, m, ell, present, k, out[t], trig)


def _tube_rows(packed: PackedTubes, N: int, tube_set) -> np.ndarray:
    if tube_set is None:
        if len(packed.K) not in (1, N):
            raise ValueError(f"{len(packed.K)} tube sets for {N} configurations")
        return np.zeros(N, dtype=np.int64) if len(packed.K) == 1 else np.arange(N, dtype=np.int64)
    return np.ascontiguousarray(tube_set, dtype=np.int64)


def warm_steps(packed: PackedTubes, rho, alpha, psi0, max_iter: int, tube_set=None) -> tuple[np.ndarray, np.ndarray]:
    """``core.equilibrium.try_steps`` for N configurations (N, n): new psi and whether each is a nearby stable minimum."""
    rho, alpha, psi0 = (np.ascontiguousarray(np.atleast_2d(v), dtype=float) for v in (rho, alpha, psi0))
    N = len(rho)
    psi = np.empty_like(psi0)
    ok = np.empty(N, dtype=np.bool_)
    _warm_steps(rho, alpha, psi0, _tube_rows(packed, N, tube_set), packed.K, packed.c, packed.offsets, packed.curvatures,
                packed.section_start, max_iter, psi, ok, False, np.empty((1, 4, 4)))
    return psi, ok


@dataclass(frozen=True)
class FoundSnaps:
    """Snaps found by ``advance_segments``, one row each: path, segment, the fractions lo < hi of the segment
    between which the branch ended, psi before (at lo) and after the fall (at hi), (F, n)."""

    path: np.ndarray
    segment: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    before: np.ndarray
    after: np.ndarray


SNAP_ROOM = 1024  # snaps recorded per compiled call before it returns for more room


def advance_segments(packed: PackedTubes, rho_path, alpha_path, index, psi0, substeps, min_dt, segment, done, stop: int,
                     waypoints, max_iter: int, tube_set=None) -> tuple[np.ndarray, FoundSnaps]:
    """``_advance_segments`` for the paths ``index`` of rho_path, alpha_path (W, N, n), substeps and min_dt
    (W - 1, N) (``continuation._step_plan``), each carried to waypoint ``stop`` through every fold: psi there
    and the snaps on the way; the states at the waypoints reached are written into ``waypoints`` (W, N, n)."""
    n = rho_path.shape[2]
    psi = np.array(psi0, dtype=float, order="C")
    index = np.ascontiguousarray(index, dtype=np.int64)
    segment, done = np.array(segment, dtype=np.int64), np.array(done, dtype=np.int64)
    rows = _tube_rows(packed, rho_path.shape[1], tube_set)[index]
    min_dt = np.ascontiguousarray(min_dt, dtype=float)
    found: list[tuple] = [(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0),
                           np.zeros((0, n)), np.zeros((0, n)))]  # no path to advance: no snaps, not a failure
    room = SNAP_ROOM
    pending = np.arange(len(index))
    while pending.size:
        ok = np.empty(len(pending), dtype=np.bool_)
        snap_path, snap_segment = np.empty(room, dtype=np.int64), np.empty(room, dtype=np.int64)
        snap_fraction, snap_before, snap_after = np.empty((room, 2)), np.empty((room, n)), np.empty((room, n))
        count = np.zeros(1, dtype=np.int64)
        part_psi, part_segment, part_done = psi[pending], segment[pending], done[pending]
        _advance_segments(rho_path, alpha_path, index[pending], part_psi, substeps, min_dt, part_segment, part_done, stop,
                          rows[pending], packed.K, packed.c, packed.offsets, packed.curvatures, packed.section_start,
                          max_iter, waypoints, ok, snap_path, snap_segment, snap_fraction, snap_before, snap_after, count)
        psi[pending], segment[pending], done[pending] = part_psi, part_segment, part_done
        e = int(count[0])
        found.append((snap_path[:e], snap_segment[:e], snap_fraction[:e, 0], snap_fraction[:e, 1], snap_before[:e],
                      snap_after[:e]))
        pending = pending[~ok]
        room *= 4
    return psi, FoundSnaps(*(np.concatenate(column) for column in zip(*found)))


def warm_poses(packed: PackedTubes, rho, alpha, psi0, max_iter: int = 8, tube_set=None):
    """Batch forward kinematics from warm starts (N, n): psi, whether each is a nearby stable minimum, tip poses
    (N, 4, 4); links and couplings built once per configuration. Large batches run in chunks of ``CHUNK``."""
    rho, alpha, psi0 = (np.ascontiguousarray(np.atleast_2d(v), dtype=float) for v in (rho, alpha, psi0))
    N = len(rho)
    rows = _tube_rows(packed, N, tube_set)
    psi = np.empty_like(psi0)
    ok = np.empty(N, dtype=np.bool_)
    poses = np.empty((N, 4, 4))
    for a in range(0, N, CHUNK):
        b = min(N, a + CHUNK)
        _warm_steps(rho[a:b], alpha[a:b], psi0[a:b], rows[a:b], packed.K, packed.c, packed.offsets, packed.curvatures,
                    packed.section_start, max_iter, psi[a:b], ok[a:b], True, poses[a:b])
    return psi, ok, poses


def tip_poses(packed: PackedTubes, rho, theta, tube_set=None) -> np.ndarray:
    """Tip poses (N, 4, 4) of eq. (4) at translations and tube angles (N, n), as ``core.kinematics.tip_and_ends``."""
    rho, theta = (np.ascontiguousarray(np.atleast_2d(v), dtype=float) for v in (rho, theta))
    out = np.empty((len(rho), 4, 4))
    _tip_poses(rho, theta, _tube_rows(packed, len(rho), tube_set), packed.K, packed.offsets, packed.curvatures,
               packed.section_start, out)
    return out


@njit(cache=CACHE_COMPILED, inline='always')
def _energy(psi, alpha, c, A, n):
    """Eq. (3) less its constant U0 (falls compare energies of one configuration)."""
    u = 0.0
    for i in range(n):
        u += 0.5 * c[i] * (alpha[i] - psi[i]) ** 2
    for a in range(n):
        for b in range(a + 1, n):
            u -= A[a, b] * np.cos(psi[a] - psi[b])
    return u


@njit(cache=CACHE_COMPILED, inline='always')
def symmetric_eigen(H, n, w, V):
    """Eigenvalues w (ascending) and eigenvectors V (columns) of a symmetric H, as ``np.linalg.eigh`` gives them:
    for 2 x 2 the closed form (a rotation by half the angle of (a - d, 2 b); a LAPACK call per descent step cost
    more than the step), else LAPACK."""
    if n == 2:
        mean = 0.5 * (H[0, 0] + H[1, 1])
        radius = np.hypot(0.5 * (H[0, 0] - H[1, 1]), H[0, 1])
        angle = 0.5 * np.arctan2(2.0 * H[0, 1], H[0, 0] - H[1, 1])
        cos, sin = np.cos(angle), np.sin(angle)
        w[0], w[1] = mean - radius, mean + radius
        V[0, 0], V[1, 0] = -sin, cos
        V[0, 1], V[1, 1] = cos, sin
        return
    values, vectors = np.linalg.eigh(H)
    for i in range(n):
        w[i] = values[i]
        for j in range(n):
            V[i, j] = vectors[i, j]


@njit(cache=CACHE_COMPILED)
def _descend_one(psi, alpha, c, A, n, max_iter):
    """``core.equilibrium.descend_to_minimum`` for one configuration, in place: saddle-free Newton with backtracking."""
    g = np.empty(n)
    H = np.empty((n, n))
    trial = np.empty(n)
    push = np.empty(n)
    step = np.empty(n)
    tube_scale = np.empty(n)
    for i in range(n):
        tube_scale[i] = c[i]
        for b in range(n):
            tube_scale[i] += abs(A[i, b])
    scale = tube_scale.min()
    w = np.empty(n)
    V = np.empty((n, n))
    for _ in range(max_iter):
        u = _energy(psi, alpha, c, A, n)
        _gradient_hessian(psi, alpha, c, A, n, g, H)
        symmetric_eigen(H, n, w, V)
        flat = True
        for i in range(n):
            if not abs(g[i]) < 1e-7 * tube_scale[i]:
                flat = False
        if flat and w[0] > 1e-7 * scale:
            return
        if flat:
            # resting on a saddle or a flat fold: push along the softest mode, downhill side
            for i in range(n):
                push[i] = V[i, 0] * 0.05
                trial[i] = psi[i] + push[i]
            up = _energy(trial, alpha, c, A, n)
            for i in range(n):
                trial[i] = psi[i] - push[i]
            down_energy = _energy(trial, alpha, c, A, n)
            sign = 1.0 if up <= down_energy else -1.0
            for i in range(n):
                step[i] = sign * push[i]
        else:
            for i in range(n):
                step[i] = 0.0
            for q in range(n):
                proj = 0.0
                for i in range(n):
                    proj += V[i, q] * g[i]
                proj /= max(abs(w[q]), 1e-3 * scale)
                for i in range(n):
                    step[i] -= V[i, q] * proj
        largest = 0.0
        for i in range(n):
            largest = max(largest, abs(step[i]))
        factor = min(1.0, 0.5 / max(largest, 1e-300))
        slope = 0.0
        for i in range(n):
            step[i] *= factor
            slope += g[i] * step[i]
        slope = min(slope, 0.0)
        t = 1.0
        for _ in range(30):
            for i in range(n):
                trial[i] = psi[i] + t * step[i]
            if _energy(trial, alpha, c, A, n) <= u + 1e-4 * t * slope:
                for i in range(n):
                    psi[i] = trial[i]
                break
            t *= 0.5


@njit(cache=CACHE_COMPILED)
def _falls(rho, alpha, psi0, tube_set, K, c, offsets, curvatures, section_start, max_iter, psi_out):
    N, n = rho.shape
    start, ell, present, k, points = link_buffers(n, section_start)
    A = np.empty((n, n))
    psi = np.empty(n)
    for t in range(N):
        s = tube_set[t]
        m = links_kernel(rho[t], offsets[s], curvatures[s], section_start, n, start, ell, present, k, points)
        _couplings(K[s], n, m, ell, present, k, A)
        for i in range(n):
            psi[i] = psi0[t, i]
        _descend_one(psi, alpha[t], c[s], A, n, max_iter)
        for i in range(n):
            psi_out[t, i] = psi[i]


def falls(packed: PackedTubes, rho, alpha, psi0, max_iter: int = FALL_ITERATIONS, tube_set=None) -> np.ndarray:
    """Where each robot falls from psi0 at (rho, alpha) (N, n): the descent of ``core.equilibrium.descend_to_minimum``
    (before its final Newton polish: ``fallen_and_polished``)."""
    rho, alpha, psi0 = (np.ascontiguousarray(np.atleast_2d(v), dtype=float) for v in (rho, alpha, psi0))
    out = np.empty_like(psi0)
    _falls(rho, alpha, psi0, _tube_rows(packed, len(rho), tube_set), packed.K, packed.c, packed.offsets, packed.curvatures,
           packed.section_start, max_iter, out)
    return out


def fallen_and_polished(packed: PackedTubes, rho, alpha, psi0, tube_set=None) -> np.ndarray:
    """``core.equilibrium.descend_to_minimum`` compiled: the descent from psi0 (``falls``), then its Newton polish."""
    polished, _ = warm_steps(packed, rho, alpha, falls(packed, rho, alpha, psi0, tube_set=tube_set), FALL_POLISH_ITERATIONS,
                             tube_set=tube_set)
    return polished
