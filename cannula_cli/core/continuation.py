"""Path following for any equilibrium model: the robot stays on its branch until the branch ends (Sec. IV-B).

The robot moves "adiabatically": each equilibrium is warm-started from the
previous one, in steps small enough never to jump to another branch by
accident. A step that cannot be completed on the current branch is bisected
down to ``snap_resolution_rad`` (as an input angle); if it still fails, the
branch has ended (a local minimum merged with a saddle, eq. (8)) and the robot
snaps: it falls to the minimum below. Every snap is reported with the segment
it happened on.

This module is the one continuation engine. A mechanics model takes part by
implementing ``BranchModel`` (``core.equilibrium`` for eq. (3),
``core.cosserat`` for the rod model); the engine owns the stepping, the
bisection, the fall and the snap bookkeeping.

Glossary: a *state* is one path's solution as a float vector (its layout is
the model's business); *segment* k is the straight joint-space move from
waypoint k to k + 1, and segment -1 is the lead-in from the aligned start
(every tube at alpha_1, psi = alpha exactly) to the first waypoint.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

DEFAULT_MAX_STEP_RAD = np.deg2rad(2.0)
DEFAULT_MAX_STEP_MM = 1.0
# a branch step that moves any psi by more than this has left its basin
BRANCH_JUMP_LIMIT_RAD = 0.25
DEFAULT_SNAP_RESOLUTION_RAD = 5e-5  # 0.003 deg: a snap map agrees with eq. (11) to 0.005 deg (tests)
LEAD_IN_SEGMENT = -1
# folds crossed within one continuation step before the engine stops looking (a step of 2 deg holds one or two)
MAX_FALLS_PER_STEP = 64
# the equilibrium solvers' settings, shared by the numpy reference (core.equilibrium) and the compiled loop
NEWTON_TOL_RAD = 1e-10
NEWTON_STEP_BOUND_RAD = 0.5  # the largest Newton step of any tube angle
NEWTON_ITERATIONS = 30  # also the polish of where a fall lands
FALL_ITERATIONS = 500  # the descent's cap
STABILITY_FACTOR = 1e-12  # a Hessian eigenvalue above this times the softest tube's scale is stable
CONTINUATION_NEWTON_ITERATIONS = 8


@dataclass(frozen=True)
class Snap:
    """The robot's branch ended and it fell to another local minimum."""

    path_index: int
    segment: int  # the waypoint the snap happened after (LEAD_IN_SEGMENT: on the way to the first one)
    fraction: float  # position within that segment, 0..1
    rho: np.ndarray  # joint values at the snap [mm]
    alpha: np.ndarray  # [rad]
    psi_before: np.ndarray
    psi_after: np.ndarray
    energy_before: float  # [mJ]
    energy_after: float  # [mJ]
    tip_before: np.ndarray | None = None  # [mm], set by the rod model (its shape is not a function of psi alone)
    tip_after: np.ndarray | None = None

    @property
    def energy_released(self) -> float:
        return self.energy_before - self.energy_after

    @property
    def on_lead_in(self) -> bool:
        return self.segment == LEAD_IN_SEGMENT


class Segment:
    """Straight joint-space moves of N paths from waypoint ``number`` to the next: rho, alpha (N, n). With
    ``numbers`` (N,) each path is on its own segment (its row holds that segment's move); ``number_of`` says which."""

    def __init__(self, number: int, rho0, alpha0, rho1, alpha1, numbers: np.ndarray | None = None):
        self.number = number
        self.numbers = numbers
        self.rho0, self.alpha0 = rho0, alpha0
        self.d_rho, self.d_alpha = rho1 - rho0, alpha1 - alpha0
        self.translating = bool(np.any(self.d_rho != 0))

    def number_of(self, path_index: int) -> int:
        return self.number if self.numbers is None else int(self.numbers[path_index])

    def joints(self, t, index) -> tuple[np.ndarray, np.ndarray]:
        """rho, alpha (len(index), n) at fractions ``t`` (len(index),) of the segment."""
        t = np.asarray(t, dtype=float)[..., None]
        return self.rho0[index] + t * self.d_rho[index], self.alpha0[index] + t * self.d_alpha[index]


class BranchModel(Protocol):
    """What a mechanics model gives the engine. Every method works on the paths ``index`` of a segment."""

    def prepare(self, segment: Segment) -> None:
        """Called once before the engine works on ``segment`` (for caches)."""

    def step(self, segment: Segment, t: np.ndarray, index: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Warm-started solves at ``t``: the new states and whether each stayed on its branch."""

    def fall(self, segment: Segment, t: np.ndarray, index: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where each robot lands at ``t`` when its branch has ended just before: states and whether it landed."""

    def psi(self, state: np.ndarray) -> np.ndarray:
        """The tube angles (..., n) [rad] of states: a fall that moves them by more than a limit is a snap."""

    def snaps(self, segment: Segment, index, t_before, t_after, before, after) -> list[Snap]:
        """The snaps of paths ``index`` falling from ``before`` (at t_before) to ``after`` (at t_after)."""

    def settle(self, segment: Segment, state: np.ndarray) -> np.ndarray:
        """The states at the segment's end waypoint, polished if the model wants to."""

    # optional: ``advance(segment, index, state, substeps, done)`` takes paths ``index`` from step ``done`` to
    # ``substeps`` of the segment, stopping each at its first failed step; returns (states, last step passed,
    # reached the end). The engine then need not return to Python between steps (``_advance_through_folds``).
    # optional, for a model whose ``settle`` changes nothing: ``advance_segments(rho_path, alpha_path, state,
    # substeps, min_dt (W - 1, N), first_segment, start, stop, states)`` carries every path from waypoint
    # ``start`` to waypoint ``stop`` through every fold as ``_through_folds`` does (its own bisection and fall),
    # writing the states at the waypoints into ``states`` (W, N, S); returns (states at ``stop``, snaps). The
    # engine then never returns to Python between waypoints (``_follow_across_segments``).


def follow_branches(model: BranchModel, rho_path: np.ndarray, alpha_path: np.ndarray, start: np.ndarray,
                    max_step_rad: float = DEFAULT_MAX_STEP_RAD, max_step_mm: float = DEFAULT_MAX_STEP_MM,
                    snap_resolution_rad: float = DEFAULT_SNAP_RESOLUTION_RAD, first_segment: int = 0,
                    progress=None) -> tuple[np.ndarray, list[Snap]]:
    """Carry N robots along their paths (W, N, n) [mm, rad] from ``start`` (N, S), their states at waypoint 0.

    Each path's segments are subdivided so that no step moves an actuator by more than
    ``max_step_rad`` or ``max_step_mm`` (a short move takes few steps however far
    the other paths go). Returns the states (W, N, S) at the
    waypoints and every snap, sorted by path, segment and fraction. Segments
    are numbered from ``first_segment`` (LEAD_IN_SEGMENT when waypoint 0 is
    the aligned start). ``progress`` takes the fraction of segments done.
    """
    W, N, _ = rho_path.shape
    state = np.array(start, dtype=float)
    states = np.empty((W,) + state.shape)
    states[0] = state
    snaps: list[Snap] = []
    if getattr(model, "advance_segments", None) is not None:
        _follow_across_segments(model, rho_path, alpha_path, state, states, snaps, max_step_rad, max_step_mm,
                                snap_resolution_rad, first_segment, progress)
        snaps.sort(key=lambda sn: (sn.path_index, sn.segment, sn.fraction))
        return states, snaps
    for k in range(W - 1):
        segment = Segment(first_segment + k, rho_path[k], alpha_path[k], rho_path[k + 1], alpha_path[k + 1])
        model.prepare(segment)
        substeps, min_dt = _step_plan(np.abs(segment.d_alpha).max(axis=-1, initial=0.0),
                                      np.abs(segment.d_rho).max(axis=-1, initial=0.0), max_step_rad, max_step_mm,
                                      snap_resolution_rad)
        advance = getattr(model, "advance", None)  # a model may step a whole segment at once (optional)
        if advance is not None:
            state = _advance_through_folds(model, advance, segment, state, substeps, min_dt, snaps)
        else:
            for s in range(1, int(substeps.max(initial=0)) + 1):
                moving = np.flatnonzero(substeps >= s)
                t0, t1 = (s - 1) / substeps[moving], s / substeps[moving]
                trial, ok = model.step(segment, t1, moving, state[moving])
                failed = np.flatnonzero(~ok)
                if failed.size:
                    trial[failed], found = _through_folds(model, segment, moving[failed], state[moving[failed]], t0[failed],
                                                          t1[failed], min_dt[moving[failed]])
                    snaps.extend(found)
                state[moving] = trial
        state = model.settle(segment, state)
        states[k + 1] = state
        if progress is not None:
            progress((k + 1) / (W - 1))
    snaps.sort(key=lambda sn: (sn.path_index, sn.segment, sn.fraction))
    return states, snaps


def _step_plan(d_alpha, d_rho, max_step_rad, max_step_mm, snap_resolution_rad):
    """Each segment's step count (no step moves an actuator by more than max_step_rad or max_step_mm) and the
    smallest segment fraction a fold is bisected to, from the largest move of an actuator [rad, mm] (..., N)."""
    substeps = np.maximum(1, np.ceil(np.maximum(d_alpha / max_step_rad, d_rho / max_step_mm) - 1e-9)).astype(np.int64)
    span = np.maximum(np.maximum(d_alpha, d_rho * max_step_rad / max_step_mm), 1e-300)
    return substeps, snap_resolution_rad / span


PROGRESS_REPORTS = 20  # with a progress callback, paths are carried across this many blocks of segments


def _follow_across_segments(model: BranchModel, rho_path, alpha_path, state, states, snaps, max_step_rad, max_step_mm,
                            snap_resolution_rad, first_segment, progress) -> None:
    """``follow_branches`` by a model's ``advance_segments``: every path carried across its segments and through
    its folds by the model, in blocks of segments when progress is reported: the steps, folds and states of
    the segment loop. ``states`` (W, N, S) is filled in place."""
    W, N, _ = rho_path.shape
    if W < 2:  # a path of one waypoint: nothing to follow
        return
    rho_path, alpha_path = np.ascontiguousarray(rho_path, dtype=float), np.ascontiguousarray(alpha_path, dtype=float)
    substeps, min_dt = _step_plan(np.abs(alpha_path[1:] - alpha_path[:-1]).max(axis=-1, initial=0.0),
                                  np.abs(rho_path[1:] - rho_path[:-1]).max(axis=-1, initial=0.0), max_step_rad,
                                  max_step_mm, snap_resolution_rad)
    block = W - 1 if progress is None else max(1, int(np.ceil((W - 1) / PROGRESS_REPORTS)))
    reached = 0
    while reached < W - 1:
        stop = min(reached + block, W - 1)
        state[:], found = model.advance_segments(rho_path, alpha_path, state, substeps, min_dt, first_segment, reached,
                                                 stop, states)
        snaps.extend(found)
        reached = stop
        if progress is not None:
            progress(stop / (W - 1))


def _advance_through_folds(model: BranchModel, advance, segment: Segment, state: np.ndarray, substeps: np.ndarray,
                          min_dt: np.ndarray, snaps: list[Snap]) -> np.ndarray:
    """The substep loop of ``follow_branches`` by a model's ``advance`` (every path's steps in one call, back
    only where a step fails): the same steps, the same folds, the same states."""
    done = np.zeros(len(state), dtype=np.int64)
    pending = np.flatnonzero(done < substeps)
    while pending.size:
        state[pending], done[pending], ok = advance(segment, pending, state[pending], substeps[pending], done[pending])
        failed = pending[~ok]
        if failed.size:
            t0, t1 = done[failed] / substeps[failed], (done[failed] + 1) / substeps[failed]
            state[failed], found = _through_folds(model, segment, failed, state[failed], t0, t1, min_dt[failed])
            snaps.extend(found)
            done[failed] += 1
        pending = np.flatnonzero(done < substeps)
    return state


def _through_folds(model: BranchModel, segment: Segment, index: np.ndarray, state: np.ndarray,
                   t0: np.ndarray, t1: np.ndarray, min_dt: np.ndarray) -> tuple[np.ndarray, list[Snap]]:
    """Carry the paths ``index``, whose steps from t0 to t1 (each path's own) failed, to t1: bisect each to its
    fold (to its ``min_dt``), fall, go on. Vectorised over the paths: every path bisects at once."""
    state = state.copy()
    t = np.array(t0, dtype=float)
    t1 = np.asarray(t1, dtype=float)
    pending = np.arange(len(index))
    snaps: list[Snap] = []
    # each path bisects its own failed step to its own resolution: a path's result does not depend on its batch
    bisections = np.ceil(np.log2(np.maximum((t1 - t) / min_dt, 2.0))).astype(np.int64)
    for attempt in range(MAX_FALLS_PER_STEP):
        if attempt:
            trial, ok = model.step(segment, t1[pending], index[pending], state[pending])
            state[pending[ok]] = trial[ok]
            pending = pending[~ok]
        if pending.size == 0:
            break
        lo, hi, before = t[pending], t1[pending].copy(), state[pending]
        for b in range(int(bisections[pending].max())):
            rows = np.flatnonzero(bisections[pending] > b)
            mid = 0.5 * (lo[rows] + hi[rows])
            trial, ok = model.step(segment, mid, index[pending[rows]], before[rows])
            lo[rows], hi[rows] = np.where(ok, mid, lo[rows]), np.where(ok, hi[rows], mid)
            before[rows] = np.where(ok[:, None], trial, before[rows])
        after, landed = model.fall(segment, hi, index[pending], before)
        jumped = landed & (np.max(np.abs(model.psi(after) - model.psi(before)), axis=-1) > BRANCH_JUMP_LIMIT_RAD)
        if jumped.any():
            snaps += model.snaps(segment, index[pending[jumped]], lo[jumped], hi[jumped], before[jumped], after[jumped])
        t[pending], state[pending] = hi, after
        # a robot that found nowhere to land is carried on as it is; the model reports it unconverged
        pending = pending[landed]
    return state, snaps
