"""Safe joint paths: from one configuration to another without a snap, keeping a margin to every fold.

The robot follows its branch as the actuators move (Sec. IV-B, ``core.continuation``); where the branch ends
it snaps. A path is *safe* when the robot, followed from the state it is in at the start, never snaps on it
and every configuration along it keeps ``margin_deg`` to the nearest fold: no single tube's rotation of less
than the margin, the others held, ends the branch (``core.differential.fold_distances``).

The search runs on eq. (3). The straight path first; where it is not safe, a shortest-path search on a
lattice of joint values (each joint's limits, its start and end values and evenly spaced values between;
a move takes one joint to its next lattice value), each move followed by continuation from the state it
starts in, so that a lattice node is a joint vector *and* the branch the robot is on there. The lattice path
is then shortened: from each waypoint, the farthest later one a straight move reaches safely on the same
branch replaces those between. Every move is checked at samples ``SAMPLE_DEG`` / ``SAMPLE_MM`` apart for the
margin plus ``GUARD_DEG`` (between two samples the margin can shrink by about a sample's rotation). The path
returned is followed once more as a whole by forward kinematics' own continuation (through the robot's
calibrated joints) and its margin measured at every sample: those are the numbers reported.

Proof that no safe path exists (two tubes, eq. 3). With p = psi2 - psi1 and a = alpha2 - alpha1 the energy
of eq. (3) reduces to e(p) = c/2 (p - a)^2 - A(rho) cos p, c = c1 c2 / (c1 + c2) (torsion of both
transmissions in series), whose equilibria are stable where e''(p) = c + A cos p > 0. Where A(rho) > c at
every translation the limits allow, no equilibrium with p = 180 deg (mod 360) is stable, so along a path that
never snaps p stays inside one interval (360 k - 180, 360 k + 180) deg: the branch's *turn* k cannot change.
If no stable equilibrium at the end has the start's turn (or the one that has it sits nearer a fold than the
margin), no safe path exists, however the joints move. (A < -c everywhere: the same with p = 0.)

Under the rod model (distributed) the lattice search runs on eq. (3) and the path it finds is followed under
the rod model, its margin measured with the rod model's own stability; a path that fails there is reported
as not found, never as impossible. The rigid model never snaps: the straight path is safe.

Joint units at this surface: commanded mm and deg; q = (rho_1..rho_n, alpha_1..alpha_n).
"""

from __future__ import annotations

import heapq
import time
from dataclasses import dataclass, field

import numpy as np

from ..core.continuation import Snap
from ..core.differential import SNAP_MARGIN_DEG, fold_distances
from ..core.equilibrium import branch_states, coupling_at
from ..core.joints import in_joint_space
from ..core.model import Cannula
from ..specs.design import Design
from .workspace import joint_bounds

MM_PER_DEG = 0.2  # default metric: five degrees of rotation cost as much as a millimetre of translation
ROTATION_SPACING_DEG = 30.0  # the lattice's spacing before the node budget coarsens it
TRANSLATION_SPACING_MM = 5.0
LATTICE_NODES = 40_000  # joint vectors of the lattice at most
SAMPLE_DEG = 2.0  # the margin is checked at samples this far apart along every move
SAMPLE_MM = 1.0
GUARD_DEG = 2.0  # margin asked at the samples beyond the stated one (a sample's rotation)
VERIFY_DEG = 0.5  # the returned path's margin is measured at samples this far apart
VERIFY_MM = 0.25
ROD_VERIFY_DEG = 5.0  # ... under the rod model (a margin there costs a rod continuation a turn each way)
ROD_VERIFY_MM = 2.5
PAGE_STEP_DEG = 5.0  # the page's frames along the path
PAGE_STEP_MM = 2.5
BRANCH_KEY_RAD = 0.05  # equilibria at one lattice node closer than this are one branch
EXPANSION_BATCH = 96  # lattice nodes expanded per batch of continuation
DEFAULT_SEARCH_SECONDS = 60.0  # CPU time before the lattice search gives up
OTHER_MODEL_CHECKS = 4  # eq. (3)'s safe paths checked under another model (the rod model) before giving up
SHORTER_SEARCH_SECONDS = 10.0  # ... when a path is known and the search looks for a shorter one
CHECK_SNAP_RESOLUTION_RAD = np.radians(0.05)  # a move's check needs whether it snaps, not where to 0.003 deg
PROOF_GRID_MM = 0.25  # translations sampled this finely for the proof's bound on A(rho)


@dataclass(frozen=True)
class Barrier:
    """Why no safe path exists (two tubes, eq. 3: module docstring): p = psi2 - psi1 cannot pass ``barrier_deg``
    (180 or 0, mod 360) anywhere inside the translation limits, the start's branch is on turn ``start_turn``,
    and the end's stable equilibria on ``end_turns`` (with their margins)."""

    barrier_deg: float
    least_ratio: float  # min over the translation limits of |A| / c (> 1: the barrier holds)
    least_ratio_rho_mm: np.ndarray
    start_turn: int
    end_turns: list[int]
    end_margins_deg: list[float]  # each end equilibrium's margin, in the order of end_turns
    openings: list[dict]  # each translation limit that, moved (tube, "upper"/"lower", moved_to_mm), opens a way
    grid_mm: float


@dataclass(frozen=True)
class PathCheck:
    """A commanded path (W, n) [mm, deg] followed as a whole from the start's state, sampled ``VERIFY_DEG``
    apart: the samples' joints, segment and fraction, tips (S, 3) [mm] and margins [deg] (inf: none within a
    turn), and the snaps (joints, energies, segment of the waypoints)."""

    rho_mm: np.ndarray
    alpha_deg: np.ndarray
    sample_rho_mm: np.ndarray
    sample_alpha_deg: np.ndarray
    sample_segment: np.ndarray
    sample_fraction: np.ndarray
    tip_mm: np.ndarray
    margin_deg: np.ndarray
    snaps: list[Snap]
    tip_jumps_mm: list[float]

    @property
    def least_margin(self) -> tuple[float, int]:
        """The smallest margin along the path [deg] and the sample it is at."""
        k = int(np.argmin(self.margin_deg))
        return float(self.margin_deg[k]), k


@dataclass
class SafePath:
    """The answer: ``status`` "straight" (the straight path is safe), "found", "impossible" (proved: ``barrier``)
    or "not found" (the search gave up or found none: no proof); the path's waypoints (W, n) [mm, deg] with
    its check, length and the straight path's check beside it."""

    status: str
    mechanics: str
    search_mechanics: str
    margin_deg: float
    mm_per_deg: float
    start_rho_mm: np.ndarray
    start_alpha_deg: np.ndarray
    end_rho_mm: np.ndarray
    end_alpha_deg: np.ndarray
    straight: PathCheck
    straight_length: float
    path: PathCheck | None = None
    length: float | None = None
    barrier: Barrier | None = None
    nearest: dict | None = None  # the safe configuration found nearest the end: rho_mm, alpha_deg, margin_deg, distance
    searched: dict = field(default_factory=dict)  # lattice levels, nodes reached, moves followed, CPU seconds, why it stopped
    target_mm: np.ndarray | None = None  # with an IK target: the tip's target, and how many solutions were tried
    solutions_tried: int = 0

    @property
    def safe(self) -> bool:
        return self.status in ("straight", "found")


def path_length(rho_mm: np.ndarray, alpha_deg: np.ndarray, mm_per_deg: float = MM_PER_DEG) -> float:
    """The joint-space length of a path of waypoints (W, n) [mm, deg]: the sum over its straight segments of
    sqrt(sum drho^2 + (mm_per_deg dalpha)^2) [mm]."""
    return float(lengths_along(rho_mm, alpha_deg, mm_per_deg)[-1])


def lengths_along(rho_mm: np.ndarray, alpha_deg: np.ndarray, mm_per_deg: float = MM_PER_DEG) -> np.ndarray:
    """The length (``path_length``) from the first waypoint to each (W,) [mm].

    >>> lengths_along(np.array([[30.0, 40.0], [30.0, 43.0]]), np.array([[0.0, 0.0], [0.0, 20.0]]), 0.2)
    array([0., 5.])
    """
    d_rho = np.diff(np.asarray(rho_mm, dtype=float), axis=0)
    d_alpha = np.diff(np.asarray(alpha_deg, dtype=float), axis=0) * mm_per_deg
    return np.concatenate([[0.0], np.cumsum(np.sqrt(np.sum(d_rho**2, axis=-1) + np.sum(d_alpha**2, axis=-1)))])


def start_state(robot: Cannula, home_rho_mm, home_alpha_deg, rho_mm, alpha_deg) -> np.ndarray:
    """Eq. (3)'s tube angles (n,) [rad] of the robot at a configuration reached from home along a straight path
    (as forward kinematics reaches a named configuration)."""
    fk = robot.with_mechanics("transmission").forward_kinematics(
        np.array([home_rho_mm, rho_mm], dtype=float), np.radians(np.array([home_alpha_deg, alpha_deg], dtype=float)))
    return np.asarray(fk.configurations[-1].theta, dtype=float)


def _samples(q0: np.ndarray, q1: np.ndarray, n: int, step_deg: float, step_mm: float) -> np.ndarray:
    """Fractions 0..1 (S + 1,) of straight moves q0 -> q1 (E, 2n) no sample of any move further than
    ``step_deg`` / ``step_mm`` from the next."""
    d = np.abs(q1 - q0)
    span = max(float(np.max(d[:, n:], initial=0.0)) / step_deg, float(np.max(d[:, :n], initial=0.0)) / step_mm)
    return np.linspace(0.0, 1.0, max(1, int(np.ceil(span - 1e-9))) + 1)


def _true_joints(robot: Cannula, rho_mm: np.ndarray, alpha_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Commanded waypoints (W, E, n) [mm, deg] as the robot has them [mm, rad]."""
    return robot.joints(np.asarray(rho_mm, dtype=float), np.radians(alpha_deg))


def _clear_of_folds(tubes, rho, alpha, psi, margin_rad: float) -> np.ndarray:
    """Whether no single tube's rotation of up to ``margin_rad`` either way ends the branch, (K,) for
    configurations (K, n) [mm, rad] at equilibria psi."""
    if margin_rad <= 0 or len(rho) == 0:
        return np.ones(len(rho), dtype=bool)
    # two steps: a fold within them ends the first or the second (no equilibrium of the branch past it)
    distances = fold_distances(tubes, rho, alpha, psi, step_rad=margin_rad / 2, search_rad=margin_rad)
    return np.all(np.isinf(distances), axis=(1, 2))


def safe_moves(robot: Cannula, q0: np.ndarray, q1: np.ndarray, psi0: np.ndarray, margin_deg: float,
               step_deg: float = SAMPLE_DEG, step_mm: float = SAMPLE_MM) -> tuple[np.ndarray, np.ndarray]:
    """Straight commanded moves q0 -> q1 (E, 2n) [mm, deg] from equilibria psi0 (E, n) [rad] (eq. 3): whether
    each is safe (no snap, ``margin_deg`` kept at samples ``step_deg`` / ``step_mm`` apart) and the
    equilibrium it ends in (E, n)."""
    n = robot.n
    E = len(q0)
    if E == 0:
        return np.zeros(0, dtype=bool), np.zeros((0, n))
    t = _samples(q0, q1, n, step_deg, step_mm)[:, None, None]
    q = q0[None] + t * (q1 - q0)[None]  # (S + 1, E, 2n)
    rho, alpha = _true_joints(robot, q[..., :n], q[..., n:])
    psi, snaps = branch_states(robot.tubes, rho, alpha, psi0, snap_resolution_rad=CHECK_SNAP_RESOLUTION_RAD)
    ok = np.ones(E, dtype=bool)
    ok[[s.path_index for s in snaps]] = False
    S = len(t)
    clear = _clear_of_folds(robot.tubes, rho.reshape(S * E, n), alpha.reshape(S * E, n), psi.reshape(S * E, n),
                            np.radians(margin_deg)).reshape(S, E)
    ok &= clear.all(axis=0)
    return ok, psi[-1]


def _branch_key(psi: np.ndarray) -> tuple:
    return tuple(np.round(np.asarray(psi) / BRANCH_KEY_RAD).astype(np.int64).tolist())


def _least_coupled_translation(robot: Cannula, rho_low: np.ndarray, rho_high: np.ndarray) -> np.ndarray | None:
    """The commanded translation (n,) [mm] inside the limits and the joint space where the tubes' bending
    couplings sum least (eq. 3's A_ab): where turning them costs the least twist, on a grid of up to 9 values a
    joint and ``TRANSLATION_GRID`` in all; None where no translation of the grid is reachable."""
    L = np.array([t.L for t in robot.nominal.tubes])
    d = robot.nominal.preshaped_lengths
    moving = max(1, int(np.sum(rho_high > rho_low)))
    per_axis = max(2, min(9, int(TRANSLATION_GRID ** (1.0 / moving))))
    axes = [np.linspace(lo, hi, per_axis) if hi > lo else np.array([lo]) for lo, hi in zip(rho_low, rho_high)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(rho_low))
    rho = robot.joints(grid, np.zeros_like(grid))[0]
    inside = in_joint_space(L, d, rho)
    if not inside.any():
        return None
    total = np.abs(coupling_at(robot.tubes, rho[inside]).A_pairs).sum(axis=-1)
    return grid[inside][int(np.argmin(total))]


TRANSLATION_GRID = 4096  # translations tried for the least coupled one at most
ALL_ORDERS_UP_TO = 4  # groups whose every order is tried (4! = 24); more: the few orders an operator would try


def _orders(count: int) -> list[tuple[int, ...]]:
    """Orders of moving ``count`` groups: every one for a few, else forward, backward and each group first or
    last with the others in order."""
    from itertools import permutations

    if count <= ALL_ORDERS_UP_TO:
        return list(permutations(range(count)))
    forward = tuple(range(count))
    orders = {forward, forward[::-1]}
    for g in forward:
        rest = tuple(i for i in forward if i != g)
        orders |= {(g,) + rest, rest + (g,)}
    return sorted(orders)


def candidate_paths(n: int, start_q: np.ndarray, end_q: np.ndarray, rho_free: np.ndarray | None) -> list[np.ndarray]:
    """Paths an operator would try, as waypoints (K, 2n) [mm, deg]: the joints moved one group at a time (all
    translations together, each tube's rotation alone) in every order (``_orders``), and retracting to the least
    coupled translation ``rho_free`` first (``_least_coupled_translation``; None: none), turning there (together,
    or one tube at a time in every order) and returning."""
    groups = [np.arange(n)] + [np.array([n + i]) for i in range(n)]
    out = []
    for order in _orders(len(groups)):
        q, chain = start_q.copy(), [start_q.copy()]
        for g in order:
            if np.any(q[groups[g]] != end_q[groups[g]]):
                q = q.copy()
                q[groups[g]] = end_q[groups[g]]
                chain.append(q)
        out.append(np.array(chain))
    if rho_free is not None:
        retracted = np.concatenate([rho_free, start_q[n:]])
        turned = np.concatenate([rho_free, end_q[n:]])
        out.append(np.array([start_q, retracted, turned, end_q]))
        for order in _orders(n):
            q, chain = retracted.copy(), [start_q, retracted]
            for i in order:
                q = q.copy()
                q[n + i] = end_q[n + i]
                chain.append(q)
            out.append(np.array(chain + [end_q]))
    unique = []
    for chain in out:
        if not any(len(chain) == len(u) and np.allclose(chain, u) for u in unique):
            unique.append(chain)
    return unique


def followed_chains(robot: Cannula, chains: list[np.ndarray], start_psi: np.ndarray, margin_deg: float) -> list[list | None]:
    """Each path of waypoints (K, 2n) [mm, deg] followed move by move from its start state (``start_psi`` (n,) for
    all, or (C, n) one each), every move checked by ``safe_moves``: the states at its waypoints, or None where a
    move is not safe. The moves of all paths are checked a step at a time in one batch."""
    start_psi = np.asarray(start_psi, dtype=float)
    starts = np.broadcast_to(start_psi, (len(chains), start_psi.shape[-1]))
    states: list[list | None] = [[starts[k]] for k in range(len(chains))]
    step = 1
    while True:
        moving = [k for k in range(len(chains)) if states[k] is not None and len(chains[k]) > step]
        if not moving:
            return states
        q0 = np.array([chains[k][step - 1] for k in moving])
        q1 = np.array([chains[k][step] for k in moving])
        ok, ends = safe_moves(robot, q0, q1, np.array([states[k][-1] for k in moving]), margin_deg)
        for k, good, end in zip(moving, ok, ends):
            if good:
                states[k].append(end)
            else:
                states[k] = None
        step += 1


def safe_candidate_paths(robot: Cannula, candidates: list[np.ndarray], start_psi: np.ndarray, margin_deg: float,
                         mm_per_deg: float) -> list[list[tuple[np.ndarray, np.ndarray]]]:
    """The candidate paths (``candidate_paths``) whose every move is safe, shortest first, as (q, psi) waypoints."""
    n = robot.n
    states = followed_chains(robot, candidates, start_psi, margin_deg)
    alive = [k for k in range(len(candidates)) if states[k] is not None]
    alive.sort(key=lambda k: path_length(candidates[k][:, :n], candidates[k][:, n:], mm_per_deg))
    return [list(zip(candidates[k], states[k])) for k in alive]


def few_candidate_paths(n: int, start_q: np.ndarray, end_q: np.ndarray, rho_free: np.ndarray | None) -> list[np.ndarray]:
    """The three paths an operator tries first, as waypoints (K, 2n) [mm, deg]: translate then turn, turn then
    translate, and retract to the least coupled translation ``rho_free``, turn, and return (``candidate_paths``
    has every order; this is for many configurations at once)."""
    turned = np.concatenate([start_q[:n], end_q[n:]])
    translated = np.concatenate([end_q[:n], start_q[n:]])
    out = [np.array([start_q, translated, end_q]), np.array([start_q, turned, end_q])]
    if rho_free is not None:
        out.append(np.array([start_q, np.concatenate([rho_free, start_q[n:]]), np.concatenate([rho_free, end_q[n:]]), end_q]))
    return out


def routes_from_home(design: Design, rho_mm: np.ndarray, alpha_deg: np.ndarray, margin_deg: float = SNAP_MARGIN_DEG,
                     mm_per_deg: float = MM_PER_DEG) -> list[tuple[np.ndarray, np.ndarray, float] | None]:
    """For configurations (N, n) [mm, deg]: a safe way from home there and back, each way one of
    ``few_candidate_paths`` (translate or turn first, or retract first; eq. 3), the shortest whose way back (the
    same waypoints reversed, from the state it arrives in) is safe too. Each as (waypoints there, waypoints back)
    (K, 2n) between home and the configuration, exclusive, and the margin [deg] where it arrives; None where no
    candidate is safe both ways."""
    robot = design.robot
    n = robot.n
    home = design.joints.home
    home_q = np.concatenate([home.rho_mm, home.alpha_deg]).astype(float)
    rho_bounds, _ = joint_bounds(design)
    psi_home = start_state(robot, home.rho_mm, home.alpha_deg, home.rho_mm, home.alpha_deg)
    rho_free = _least_coupled_translation(robot, rho_bounds[:, 0], rho_bounds[:, 1])  # one for every configuration
    chains, owner = [], []
    for k in range(len(rho_mm)):
        for chain in few_candidate_paths(n, home_q, np.concatenate([rho_mm[k], alpha_deg[k]]), rho_free):
            chains.append(chain)
            owner.append(k)
    guarded = margin_deg + GUARD_DEG
    there = followed_chains(robot, chains, psi_home, guarded)
    forward = [c for c in range(len(chains)) if there[c] is not None]
    back = followed_chains(robot, [chains[c][::-1] for c in forward], np.array([there[c][-1] for c in forward]), guarded) \
        if forward else []
    out: list[tuple[np.ndarray, np.ndarray, float] | None] = [None] * len(rho_mm)
    best = [np.inf] * len(rho_mm)
    arrival: dict[int, np.ndarray] = {}
    for c, states in zip(forward, back):
        if states is None:
            continue
        k = owner[c]
        length = 2 * path_length(chains[c][:, :n], chains[c][:, n:], mm_per_deg)
        if length < best[k]:
            best[k], out[k], arrival[k] = length, (chains[c][1:-1], chains[c][::-1][1:-1]), there[c][-1]
    if arrival:  # each route's margin where it arrives, on the branch it arrives on
        ks = sorted(arrival)
        rho, alpha = _true_joints(robot, rho_mm[ks], alpha_deg[ks])
        margin = np.degrees(np.min(fold_distances(robot.tubes, rho, alpha, np.array([arrival[k] for k in ks])), axis=(1, 2)))
        for k, m in zip(ks, margin):
            out[k] = out[k] + (float(m),)
    return out


def lattice_levels(low: np.ndarray, high: np.ndarray, start: np.ndarray, end: np.ndarray, n: int,
                   rotation_spacing_deg: float = ROTATION_SPACING_DEG,
                   translation_spacing_mm: float = TRANSLATION_SPACING_MM, budget: int = LATTICE_NODES) -> list[np.ndarray]:
    """Each joint's lattice values (2n lists, q order): its limits, the start's and end's values and evenly
    spaced values between, the spacing widened until the lattice has at most ``budget`` joint vectors."""
    scale = 1.0
    while True:
        levels = []
        for j in range(2 * n):
            spacing = (translation_spacing_mm if j < n else rotation_spacing_deg) * scale
            if high[j] - low[j] <= 1e-9:
                values = np.array([low[j]])
            else:
                count = max(2, int(np.ceil((high[j] - low[j]) / spacing - 1e-9)) + 1)
                values = np.concatenate([np.linspace(low[j], high[j], count), [start[j], end[j]]])
            values = np.unique(np.round(values, 9))
            levels.append(values)
        if np.prod([len(v) for v in levels], dtype=float) <= budget or scale > 64:
            return levels
        scale *= 1.25


@dataclass
class _Node:
    cost: float
    index: tuple
    psi: np.ndarray
    parent: tuple | None


def lattice_search(robot: Cannula, levels: list[np.ndarray], start_q: np.ndarray, start_psi: np.ndarray,
                   end_q: np.ndarray, margin_deg: float, mm_per_deg: float, seconds: float = DEFAULT_SEARCH_SECONDS,
                   bound: float = np.inf) -> tuple[list[tuple[np.ndarray, np.ndarray]] | None, dict, tuple[np.ndarray, np.ndarray] | None]:
    """A* over (lattice joint vector, branch) from the start to the end's joint values, every move checked
    by ``safe_moves``; nodes are expanded in batches (one continuation call each), none whose path would be
    longer than ``bound`` (a path known already). Returns the path as
    (q (2n,), psi (n,)) waypoints or None, what was searched, and the reached node nearest the end (q, psi)."""
    n = robot.n
    L = np.array([t.L for t in robot.nominal.tubes])
    d = robot.nominal.preshaped_lengths
    weights = np.concatenate([np.ones(n), np.full(n, mm_per_deg)])

    def index_of(q):
        return tuple(int(np.argmin(np.abs(levels[j] - q[j]))) for j in range(2 * n))

    def q_of(index):
        return np.array([levels[j][i] for j, i in enumerate(index)])

    start_index, end_index = index_of(start_q), index_of(end_q)
    nodes: dict[tuple, _Node] = {}
    first = (start_index, _branch_key(start_psi))
    nodes[first] = _Node(0.0, start_index, np.asarray(start_psi, dtype=float), None)

    def estimate(q):  # A*: no path is shorter than the straight line in the metric
        return float(np.linalg.norm((q - end_q) * weights))

    heap = [(estimate(q_of(start_index)), 0, first)]
    counter = 1
    settled: set = set()
    moves = 0
    began = time.process_time()
    nearest_key, nearest_distance = first, estimate(q_of(start_index))
    reason = ("every lattice node the robot reaches safely was visited" if not np.isfinite(bound) else
              "every lattice node reached safely on a path shorter than the one known was visited")
    found = None
    while heap:
        if time.process_time() - began > seconds:
            reason = f"gave up after {seconds:g} s of CPU time"
            break
        batch = []
        while heap and len(batch) < EXPANSION_BATCH:
            priority, _, key = heapq.heappop(heap)
            if key in settled or priority > nodes[key].cost + estimate(q_of(key[0])) + 1e-9:
                continue
            settled.add(key)
            if key[0] == end_index:
                found = key
                break
            batch.append(key)
        if found is not None:
            break
        starts, ends, psis, parents = [], [], [], []
        for key in batch:
            node = nodes[key]
            for j in range(2 * n):
                for step in (-1, 1):
                    i = node.index[j] + step
                    if 0 <= i < len(levels[j]):
                        index = node.index[:j] + (i,) + node.index[j + 1:]
                        starts.append(q_of(node.index))
                        ends.append(q_of(index))
                        psis.append(node.psi)
                        parents.append(key)
        if not starts:
            continue
        starts, ends, psis = np.array(starts), np.array(ends), np.array(psis)
        inside = in_joint_space(L, d, robot.joints(ends[:, :n], np.radians(ends[:, n:]))[0])
        ok = np.zeros(len(ends), dtype=bool)
        new_psi = np.zeros_like(psis)
        if inside.any():
            ok[inside], new_psi[inside] = safe_moves(robot, starts[inside], ends[inside], psis[inside], margin_deg + GUARD_DEG)
        moves += int(inside.sum())
        for k in np.flatnonzero(ok):
            index = index_of(ends[k])
            key = (index, _branch_key(new_psi[k]))
            cost = nodes[parents[k]].cost + float(np.linalg.norm((ends[k] - starts[k]) * weights))
            remaining = estimate(ends[k])
            if cost + remaining > bound:
                continue
            if key not in nodes or cost < nodes[key].cost - 1e-12:
                nodes[key] = _Node(cost, index, new_psi[k], parents[k])
                heapq.heappush(heap, (cost + remaining, counter, key))
                counter += 1
                if remaining < nearest_distance:
                    nearest_key, nearest_distance = key, remaining
    searched = {"levels": [len(v) for v in levels], "nodes_reached": len(nodes), "nodes_expanded": len(settled),
                "moves_followed": moves, "cpu_seconds": round(time.process_time() - began, 2),
                "stopped": "reached the end" if found is not None else reason,
                "complete": found is None and not heap}
    nearest = (q_of(nodes[nearest_key].index), nodes[nearest_key].psi)
    if found is None:
        return None, searched, nearest
    chain = []
    key = found
    while key is not None:
        chain.append((q_of(nodes[key].index), nodes[key].psi))
        key = nodes[key].parent
    chain.reverse()
    chain[0] = (np.asarray(start_q, dtype=float), chain[0][1])
    chain[-1] = (np.asarray(end_q, dtype=float), chain[-1][1])
    return chain, searched, nearest


def shortened(robot: Cannula, chain: list[tuple[np.ndarray, np.ndarray]], margin_deg: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """A lattice path (q, psi) with each run of waypoints a straight move passes safely replaced by that move:
    from each waypoint, the farthest later one reached safely, on the branch the path had there (any branch
    at the end)."""
    out = [chain[0]]
    i = 0
    K = len(chain) - 1
    while i < K:
        later = np.arange(K, i + 1, -1)  # farthest first
        best = i + 1
        psi_best = chain[i + 1][1]
        if len(later):
            q0 = np.repeat(chain[i][0][None], len(later), axis=0)
            q1 = np.array([chain[j][0] for j in later])
            ok, psi_end = safe_moves(robot, q0, q1, np.repeat(chain[i][1][None], len(later), axis=0), margin_deg)
            for k, j in enumerate(later):
                if ok[k] and (j == K or _branch_key(psi_end[k]) == _branch_key(chain[j][1])):
                    best, psi_best = int(j), psi_end[k]
                    break
        out.append((chain[best][0], psi_best))
        i = best
    return out


def check_path(robot: Cannula, mechanics: str, home_rho_mm, home_alpha_deg, rho_mm: np.ndarray, alpha_deg: np.ndarray,
               step_deg: float = VERIFY_DEG, step_mm: float = VERIFY_MM) -> PathCheck:
    """Forward kinematics' continuation along home -> the path's waypoints (W, n) [mm, deg], each segment
    sampled ``step_deg`` / ``step_mm`` apart, under ``mechanics``: snaps, tips and every sample's margin."""
    from ..core.differential import configuration_stability
    from ..core.forward import snap_tip_jump

    rho_mm, alpha_deg = np.asarray(rho_mm, dtype=float), np.asarray(alpha_deg, dtype=float)
    n = rho_mm.shape[1]
    rows_rho, rows_alpha, segment, fraction = [], [], [], []
    for k in range(len(rho_mm) - 1):
        t = _samples(np.concatenate([rho_mm[k], alpha_deg[k]])[None], np.concatenate([rho_mm[k + 1], alpha_deg[k + 1]])[None],
                     n, step_deg, step_mm)
        t = t[:-1] if k < len(rho_mm) - 2 else t
        rows_rho.append(rho_mm[k] + t[:, None] * (rho_mm[k + 1] - rho_mm[k]))
        rows_alpha.append(alpha_deg[k] + t[:, None] * (alpha_deg[k + 1] - alpha_deg[k]))
        segment.append(np.full(len(t), k))
        fraction.append(t)
    if len(rho_mm) == 1:
        rows_rho, rows_alpha, segment, fraction = [rho_mm], [alpha_deg], [np.zeros(1, int)], [np.zeros(1)]
    sample_rho, sample_alpha = np.concatenate(rows_rho), np.concatenate(rows_alpha)
    path_rho = np.concatenate([np.asarray(home_rho_mm, dtype=float)[None], sample_rho])
    path_alpha = np.concatenate([np.asarray(home_alpha_deg, dtype=float)[None], sample_alpha])
    fk = robot.with_mechanics(mechanics).forward_kinematics(path_rho, np.radians(path_alpha))
    configurations = fk.configurations[1:]
    if mechanics == "rigid" and configurations[0].shooting is None:
        margin = np.full(len(configurations), np.inf)
    elif configurations[0].shooting is None:
        rho = np.array([c.rho for c in configurations])
        alpha = np.array([c.alpha for c in configurations])
        theta = np.array([c.theta for c in configurations])
        margin = np.degrees(np.min(fold_distances(fk.tubes, rho, alpha, theta), axis=(1, 2)))
    else:
        margin = np.degrees([configuration_stability(fk, k + 1).margin_rad for k in range(len(configurations))])
    tips = np.array([c.T_tip[:3, 3] for c in configurations])
    # snaps on the way home -> start are the start's business (its state is where the robot is): only the path's
    sample_of_waypoint = np.concatenate([[0], np.cumsum([len(s) for s in segment])])
    path_snaps = [s for s in fk.snaps if s.segment >= 1]
    snaps = []
    for s in path_snaps:
        sample = s.segment - 1  # fk's segment k runs from its waypoint k to k + 1; waypoint 1 is the first sample
        k = int(np.searchsorted(sample_of_waypoint, sample, side="right") - 1)
        within = (sample - sample_of_waypoint[k] + s.fraction)
        span = max(len(segment[k]) - (1 if k == len(segment) - 1 else 0), 1)
        snaps.append(Snap(s.path_index, k, min(within / span, 1.0), s.rho, s.alpha, s.psi_before, s.psi_after,
                          s.energy_before, s.energy_after, s.tip_before, s.tip_after))
    return PathCheck(rho_mm, alpha_deg, sample_rho, sample_alpha, np.concatenate(segment), np.concatenate(fraction),
                     tips, margin, snaps, [snap_tip_jump(fk.tubes, s) for s in snaps])


def _translation_grid(low: np.ndarray, high: np.ndarray, step_mm: float) -> np.ndarray:
    """Every translation (G, n) [mm] on a grid ``step_mm`` fine over the limits, corners included."""
    axes = [np.unique(np.concatenate([np.arange(lo, hi, step_mm), [hi]])) if hi > lo else np.array([lo])
            for lo, hi in zip(low, high)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(low))


def two_tube_equilibria(robot: Cannula, rho_mm: np.ndarray, alpha_deg: np.ndarray) -> list[np.ndarray]:
    """Every stable equilibrium psi (n,) [rad] of eq. (3) for two tubes at commanded joints (n,) [mm, deg]: the
    roots of the reduced gradient c (p - a) + A sin p = 0 (module docstring), bracketed on a 0.001 rad grid
    over |p - a| <= |A| / c (where they all lie), with c + A cos p > 0."""
    from scipy.optimize import brentq

    rho, alpha = (v[0] for v in _true_joints(robot, np.asarray(rho_mm, dtype=float)[None], np.asarray(alpha_deg, dtype=float)[None]))
    c1, c2 = robot.tubes.c
    c = c1 * c2 / (c1 + c2)
    A = float(coupling_at(robot.tubes, rho).A_pairs[0])
    a = alpha[1] - alpha[0]
    reach = abs(A) / c + 0.01
    p = np.arange(a - reach, a + reach + 1e-3, 1e-3)
    f = c * (p - a) + A * np.sin(p)
    roots = []
    for k in np.flatnonzero(np.sign(f[:-1]) * np.sign(f[1:]) <= 0):
        root = p[k] if f[k] == 0 else brentq(lambda x: c * (x - a) + A * np.sin(x), p[k], p[k + 1], xtol=1e-13)
        if c + A * np.cos(root) > 0 and not any(abs(root - r) < 1e-9 for r in roots):
            roots.append(root)
    return [np.array([alpha[0] + A * np.sin(r) / c1, alpha[1] - A * np.sin(r) / c2]) for r in roots]


def two_tube_barrier(robot: Cannula, rho_low: np.ndarray, rho_high: np.ndarray, start_psi: np.ndarray,
                     end_rho_mm: np.ndarray, end_alpha_deg: np.ndarray, margin_deg: float) -> Barrier | None:
    """The proof of the module docstring, where it holds: two tubes, A(rho) / c beyond 1 (or below -1) at every
    commanded translation inside the limits (a ``PROOF_GRID_MM`` grid with the corners: A is piecewise linear
    in rho), and no stable equilibrium at the end on the start's turn that keeps the margin. None otherwise."""
    if robot.n != 2:
        return None
    c1, c2 = robot.tubes.c
    c = c1 * c2 / (c1 + c2)
    L = np.array([t.L for t in robot.nominal.tubes])
    d = robot.nominal.preshaped_lengths

    def ratios(grid):
        rho = robot.joints(grid, np.zeros_like(grid))[0]
        inside = in_joint_space(L, d, rho)
        return coupling_at(robot.tubes, rho[inside]).A_pairs[:, 0] / c, grid[inside]

    ratio, grid = ratios(_translation_grid(rho_low, rho_high, PROOF_GRID_MM))
    if not len(ratio):
        return None
    if np.all(ratio > 1.0):
        barrier, sign = np.pi, 1.0
    elif np.all(ratio < -1.0):
        barrier, sign = 0.0, -1.0
    else:
        return None
    k = int(np.argmin(sign * ratio))

    def turn(p):  # the interval between two barriers p lies in
        return int(np.floor((p - barrier) / (2 * np.pi))) + 1

    start_turn = turn(start_psi[1] - start_psi[0])
    ends = two_tube_equilibria(robot, end_rho_mm, end_alpha_deg)
    rho_end, alpha_end = (v[0] for v in _true_joints(robot, np.asarray(end_rho_mm, dtype=float)[None],
                                                      np.asarray(end_alpha_deg, dtype=float)[None]))
    turns, margins = [], []
    for psi in ends:
        turns.append(turn(psi[1] - psi[0]))
        margins.append(float(np.degrees(np.min(fold_distances(robot.tubes, rho_end[None], alpha_end[None], psi[None])))))
    if any(t == start_turn and m >= margin_deg for t, m in zip(turns, margins)):
        return None
    openings = []
    for j in range(2):
        for side, beyond in (("upper", np.arange(rho_high[j] + PROOF_GRID_MM, L[j] + 1e-9, PROOF_GRID_MM)),
                             ("lower", np.arange(rho_low[j] - PROOF_GRID_MM, -1e-9, -PROOF_GRID_MM))):
            for v in beyond:
                low, high = rho_low.copy(), rho_high.copy()
                low[j] = high[j] = v
                slice_ratio, _ = ratios(_translation_grid(low, high, PROOF_GRID_MM))
                if len(slice_ratio) and np.any(sign * slice_ratio < 1.0):
                    openings.append({"tube": j, "limit": side, "moved_to_mm": float(v),
                                     "fixed_by_the_design": bool(rho_high[j] - rho_low[j] <= 1e-9)})
                    break
    return Barrier(float(np.degrees(barrier)), float(sign * ratio[k]), grid[k], start_turn, turns, margins, openings,
                   PROOF_GRID_MM)


def _is_safe(check: PathCheck, margin_deg: float) -> bool:
    return not check.snaps and check.least_margin[0] >= margin_deg


NEAREST_BISECTIONS = 8  # the nearest safe configuration refined along the straight move to the end to 1/256 of it


def toward(robot: Cannula, q: np.ndarray, psi: np.ndarray, end_q: np.ndarray, margin_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """The farthest point of the straight move from q (with equilibrium psi) toward ``end_q`` that the robot
    reaches safely (``safe_moves``, bisected): a safe configuration nearer the end than a lattice node."""
    low, high = 0.0, 1.0
    best = (np.asarray(q, dtype=float), np.asarray(psi, dtype=float))
    for _ in range(NEAREST_BISECTIONS):
        t = 0.5 * (low + high)
        goal = q + t * (end_q - q)
        ok, psi_end = safe_moves(robot, q[None], goal[None], psi[None], margin_deg)
        if ok[0]:
            low, best = t, (goal, psi_end[0])
        else:
            high = t
    return best


def _chain_length(chain, n: int, mm_per_deg: float) -> float:
    q = np.array([q for q, _ in chain])
    return path_length(q[:, :n], q[:, n:], mm_per_deg)


def plan_safe_path(design: Design, start_rho_mm, start_alpha_deg, end_rho_mm, end_alpha_deg, mechanics: str,
                   margin_deg: float = SNAP_MARGIN_DEG, mm_per_deg: float = MM_PER_DEG,
                   seconds: float = DEFAULT_SEARCH_SECONDS, progress=None) -> SafePath:
    """A safe path from the start to the end (commanded (n,) [mm, deg]) under ``mechanics``: the straight one
    where it is safe, else the lattice search's (module docstring), or the proof that none exists, or that
    the search found none. ``progress`` takes a line of what is being done."""
    robot = design.robot
    n = robot.n
    home = design.joints.home
    tell = progress or (lambda text: None)
    start_rho, start_alpha, end_rho, end_alpha = (np.asarray(v, dtype=float)
                                                  for v in (start_rho_mm, start_alpha_deg, end_rho_mm, end_alpha_deg))
    tell("following the straight path")
    steps = (ROD_VERIFY_DEG, ROD_VERIFY_MM) if robot.with_mechanics(mechanics).needs_rod_model else (VERIFY_DEG, VERIFY_MM)
    straight = check_path(robot, mechanics, home.rho_mm, home.alpha_deg, np.stack([start_rho, end_rho]),
                          np.stack([start_alpha, end_alpha]), *steps)
    straight_length = path_length(straight.rho_mm, straight.alpha_deg, mm_per_deg)
    answer = SafePath("straight", mechanics, mechanics if mechanics == "rigid" else "transmission", margin_deg, mm_per_deg,
                      start_rho, start_alpha, end_rho, end_alpha, straight, straight_length)
    if _is_safe(straight, margin_deg):
        answer.path, answer.length = straight, straight_length
        return answer
    start_margin = float(straight.margin_deg[0])
    if start_margin < margin_deg:
        answer.status = "impossible"
        answer.searched = {"stopped": f"the start itself is {start_margin:.1f} deg from a fold, less than the margin"}
        return answer
    rho_bounds, alpha_bounds = joint_bounds(design)
    low = np.concatenate([rho_bounds[:, 0], alpha_bounds[:, 0]])
    high = np.concatenate([rho_bounds[:, 1], alpha_bounds[:, 1]])
    start_q, end_q = np.concatenate([start_rho, start_alpha]), np.concatenate([end_rho, end_alpha])
    psi = start_state(robot, home.rho_mm, home.alpha_deg, start_rho, start_alpha)
    tell("trying each joint in turn, and retracting before turning")
    guarded = margin_deg + GUARD_DEG
    rho_free = _least_coupled_translation(robot, rho_bounds[:, 0], rho_bounds[:, 1])
    found_by_groups = safe_candidate_paths(robot, candidate_paths(n, start_q, end_q, rho_free), psi, guarded,
                                           mm_per_deg)
    bound, budget = np.inf, seconds
    paths = []  # safe on eq. (3), shortest first: each then checked under the mechanics asked
    if found_by_groups:
        paths.append(shortened(robot, found_by_groups[0], guarded))
        bound, budget = _chain_length(paths[0], n, mm_per_deg), min(seconds, SHORTER_SEARCH_SECONDS)
    levels = lattice_levels(low, high, start_q, end_q, n)
    tell(f"searching a lattice of {' x '.join(str(len(v)) for v in levels)} joint values"
         + ("" if not paths else " for a shorter path"))
    found, answer.searched, nearest = lattice_search(robot, levels, start_q, psi, end_q, margin_deg, mm_per_deg, budget,
                                                     bound)
    answer.searched["one_group_at_a_time"] = bool(found_by_groups)
    if found is not None:
        tell(f"shortening a path of {len(found)} waypoints")
        paths.append(shortened(robot, found, guarded))
    paths.sort(key=lambda chain: _chain_length(chain, n, mm_per_deg))
    paths += found_by_groups  # as moved, unshortened: farther from every fold, for a model eq. (3) only approximates
    tried = 0
    for chain in paths[:1 if mechanics == "transmission" else OTHER_MODEL_CHECKS]:
        waypoints = np.array([q for q, _ in chain])
        tried += 1
        tell(f"checking a path of {len(chain)} waypoints under the {mechanics} model")
        check = check_path(robot, mechanics, home.rho_mm, home.alpha_deg, waypoints[:, :n], waypoints[:, n:], *steps)
        if answer.path is None or _is_safe(check, margin_deg):
            answer.path, answer.length = check, path_length(check.rho_mm, check.alpha_deg, mm_per_deg)
        if _is_safe(check, margin_deg):
            answer.status = "found"
            answer.searched["paths_checked"] = tried
            return answer
    if answer.path is not None:
        answer.status = "not found"
        least, k = answer.path.least_margin
        answer.searched["paths_checked"] = tried
        answer.searched["stopped"] = (
            f"{tried} path(s) safe under eq. (3) checked under the {mechanics} model: the shortest "
            + ("snaps there" if answer.path.snaps else f"comes {least:.1f} deg from a fold there") + " (drawn, not safe)")
        return answer
    q_near, psi_near = toward(robot, *nearest, end_q, margin_deg + GUARD_DEG)
    rho_near, alpha_near = (v[0] for v in _true_joints(robot, q_near[None, :n], q_near[None, n:]))
    answer.nearest = {"rho_mm": q_near[:n], "alpha_deg": q_near[n:],
                      "margin_deg": float(np.degrees(np.min(fold_distances(robot.tubes, rho_near[None], alpha_near[None], psi_near[None])))),
                      "distance": path_length(np.stack([q_near[:n], end_rho]), np.stack([q_near[n:], end_alpha]), mm_per_deg)}
    barrier = None if robot.needs_rod_model or mechanics != "transmission" else two_tube_barrier(
        robot, rho_bounds[:, 0], rho_bounds[:, 1], psi, end_rho, end_alpha, margin_deg)
    answer.status = "impossible" if barrier is not None else "not found"
    answer.barrier = barrier
    return answer


IK_SOLUTIONS_TRIED = 4  # a target's distinct IK solutions planned to, best first


def plan_to_target(design: Design, start_rho_mm, start_alpha_deg, target_mm, mechanics: str,
                   margin_deg: float = SNAP_MARGIN_DEG, mm_per_deg: float = MM_PER_DEG,
                   seconds: float = DEFAULT_SEARCH_SECONDS, progress=None) -> SafePath | None:
    """``plan_safe_path`` to each of the first ``IK_SOLUTIONS_TRIED`` distinct IK solutions that put the tip at
    ``target_mm`` (``analysis.inverse.solve_ik`` from the start): the shortest safe path, else the first
    solution's answer; None where no solution reaches the target."""
    from .inverse import solve_ik

    tell = progress or (lambda text: None)
    tell("solving the inverse kinematics")
    ik = solve_ik(design, target_mm, None, (start_rho_mm, start_alpha_deg), mechanics)
    if not ik.reached:
        return None
    answers = []
    for k, solution in enumerate(ik.solutions[:IK_SOLUTIONS_TRIED]):
        tell(f"IK solution {k + 1} of {min(len(ik.solutions), IK_SOLUTIONS_TRIED)}")
        answers.append(plan_safe_path(design, start_rho_mm, start_alpha_deg, solution.rho_mm, solution.alpha_deg, mechanics,
                                      margin_deg, mm_per_deg, seconds))
    safe = [a for a in answers if a.safe]
    best = min(safe, key=lambda a: a.length) if safe else answers[0]
    best.target_mm = np.asarray(target_mm, dtype=float)
    best.solutions_tried = len(answers)
    return best


def page_kinematics(design: Design, mechanics: str, check: PathCheck, step_deg: float = PAGE_STEP_DEG,
                    step_mm: float = PAGE_STEP_MM):
    """Forward kinematics along a checked path, home first and then frames ``step_deg`` / ``step_mm`` apart
    (every waypoint among them): labels and the result, for a page that shows the path frame by frame."""
    n = design.robot.n
    labels, rho, alpha = [], [], []
    W = len(check.rho_mm)
    for k in range(W - 1):
        q0 = np.concatenate([check.rho_mm[k], check.alpha_deg[k]])[None]
        q1 = np.concatenate([check.rho_mm[k + 1], check.alpha_deg[k + 1]])[None]
        t = _samples(q0, q1, n, step_deg, step_mm)
        t = t if k == W - 2 else t[:-1]
        for f in t:
            rho.append(check.rho_mm[k] + f * (check.rho_mm[k + 1] - check.rho_mm[k]))
            alpha.append(check.alpha_deg[k] + f * (check.alpha_deg[k + 1] - check.alpha_deg[k]))
            labels.append("start" if (k == 0 and f == 0) else "end" if (k == W - 2 and f == 1) else
                          f"waypoint {k + 1}" if f == 0 else f"segment {k + 1}, {100 * f:.0f} %")
    home = design.joints.home
    rho = np.concatenate([np.asarray(home.rho_mm, dtype=float)[None], np.array(rho)])
    alpha = np.concatenate([np.asarray(home.alpha_deg, dtype=float)[None], np.array(alpha)])
    fk = design.robot.with_mechanics(mechanics).forward_kinematics(rho, np.radians(alpha))
    return ["home"] + labels, fk


def with_safe_paths(design: Design, result, margin_deg: float = SNAP_MARGIN_DEG, mm_per_deg: float = MM_PER_DEG,
                    seconds: float = DEFAULT_SEARCH_SECONDS):
    """An IK result (``analysis.inverse.IkResult``) whose solutions reached only through a snap carry the safe path
    to them (``plan_safe_path`` from the result's start), kept only where it ends with the tip at the solution's
    (the same equilibrium, not another at the same joints): else a SafePath with status "not found" saying so."""
    import dataclasses

    out = []
    for solution in result.solutions:
        if solution.path != "through a snap":
            out.append(solution)
            continue
        answer = plan_safe_path(design, result.start_rho_mm, result.start_alpha_deg, solution.rho_mm, solution.alpha_deg,
                                result.mechanics, margin_deg, mm_per_deg, seconds)
        if answer.safe and np.linalg.norm(answer.path.tip_mm[-1] - solution.tip_mm) > max(10 * result.tolerance_mm, 1e-3):
            answer.status = "not found"
            answer.searched["stopped"] = ("the safe path found ends on another equilibrium at these joints, with the tip "
                                          f"{np.linalg.norm(answer.path.tip_mm[-1] - solution.tip_mm):.1f} mm from this "
                                          "solution's")
        out.append(dataclasses.replace(solution, safe_path=answer))
    result.solutions = out
    return result
