"""Held-out errors that do not hang on one shuffle or one fold: repeated K-fold cross-validation that knows
the robot's branches.

Each repetition deals the measured configurations into K folds (whole
configurations together, shuffled by its own seed: ``seed``, ``seed + 1``,
...). A fold is refitted by one Gauss-Newton step from the full fit on its
training points (exactly, by a few optimiser steps, where that step leaves the
region a linearisation can be trusted), and its held-out points are predicted
by the model itself at the fold's parameters: along the whole measured path,
so the prediction knows where the robot snaps.

A held-out configuration whose predicted tube angles differ from the full
fit's by more than a continuation step may (``BRANCH_JUMP_LIMIT_RAD``) sits
on another branch: a parameter change of the size a fold makes moved a fold
of the energy past it. Its error then measures which side of a snap it was
predicted on, not a missing effect. Such branch changes are counted and named
by configuration with the snap they sit next to, and every score is computed
on the configurations left (two models compare on the configurations both
kept). The held-out figure pools every repetition; its
spread over repetitions says how much a single shuffle would have moved it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from ..core.continuation import BRANCH_JUMP_LIMIT_RAD, LEAD_IN_SEGMENT
from ..core.linalg import lstsq
from ..core.parameter_names import LOAD_PARAMETERS
from ..core.parameters import is_additive
from ..specs.measurements import MeasurementSet
from .calibration import CalibrationOptions, CalibrationResult, calibrate, calibration_problem

FOLD_REPEATS = 3  # shuffles pooled into one held-out figure
SCHEME = ("repeated K-fold cross-validation of whole configurations (each repetition its own shuffle, pooled): each fold "
          "refitted by one Gauss-Newton step from the full fit (exactly where that step cannot be trusted), its held-out "
          "configurations predicted by the model there along the whole path; configurations predicted on another branch "
          "than the full fit's (next to a snap) are counted, named and left out of the scores")
LSTSQ_RCOND = 1e-8  # directions the data barely see do not move a fold's linearised refit
LINEAR_STEP_LIMIT = 0.5  # a fold's step beyond this relative change of a scale or ratio is not a small step
ADDITIVE_STEP_LIMIT = 10.0  # nor beyond this many typical sizes of an offset (10 mm, 10 deg)
LOAD_STEP_LIMIT = 100.0  # a small load bends the robot in proportion: 100 m/s^2 or 1 N before a fold's step is doubted
LINEAR_RESIDUAL_LIMIT = 10.0  # held-out residuals this many times the training ones: the linearisation failed
EXACT_REFIT_EVALUATIONS = 5  # a fold refit starts at the full fit: a few steps bring it to the fold's optimum
REBUILT_AGREEMENT = 1e-6  # the full fit's residuals, recomputed, agree with its own to this (noise levels)


def fold_assignment(data: MeasurementSet, folds: int, seed: int) -> np.ndarray:
    """Fold of each point (M,): whole configurations together, configurations shuffled by ``seed``."""
    configs = np.unique(data.point_waypoint)
    order = np.random.default_rng(seed).permutation(configs)
    fold_of_config = {c: k % folds for k, c in enumerate(order)}
    return np.array([fold_of_config[w] for w in data.point_waypoint])


def repeated_folds(data: MeasurementSet, folds: int, seed: int, repeats: int = FOLD_REPEATS) -> np.ndarray:
    """(R, M) the fold of each point in each of ``repeats`` shuffles (seeds ``seed`` .. ``seed + repeats - 1``);
    at most one fold per measured configuration."""
    folds = min(folds, len(np.unique(data.point_waypoint)))
    return np.stack([fold_assignment(data, folds, seed + r) for r in range(max(1, repeats))])


@dataclass(frozen=True)
class BranchChange:
    """A held-out configuration predicted on another branch than the full fit's."""

    waypoint: int
    label: str
    repeats: int  # repetitions in which its held-out prediction changed branch
    of: int  # repetitions in all
    next_to: str  # the snap it sits next to, in words

    @property
    def words(self) -> str:
        """``c7 (next to the snap between c6 and c7; changed branch in 2 of 3 repetitions, left out of all)``."""
        return f"{self.label} ({self.next_to}; changed branch in {self.repeats} of {self.of} repetitions, left out of all)"


@dataclass
class HeldOut:
    """Held-out normalised residual blocks of a model, pooled over repeated K-fold cross-validation."""

    residuals: np.ndarray  # (B, 3) each block's held-out residual, averaged over the repetitions
    squared: np.ndarray  # (B,) each block's squared held-out residual, averaged over the repetitions
    branch_changed: np.ndarray  # (B,) the block's configuration changed branch in some repetition
    repeat_scores: np.ndarray  # (R,) RMS held-out residual of each repetition, on the blocks that kept their branch
    repeat_errors_mm: np.ndarray  # (R,) RMS held-out point distance of each repetition [mm], on the same points
    point_errors_mm: np.ndarray  # (M,) each point's held-out distance, RMS over the repetitions [mm]; NaN: changed branch
    branch_changes: list[BranchChange] = field(default_factory=list)
    method: str = ""  # what departs from the scheme: exact refits, held-out points to first order
    diverged: bool = False


def heldout_blocks(design, data: MeasurementSet, full: CalibrationResult, folds: np.ndarray, mechanics, names, loads, noise,
                   solved=None) -> HeldOut:
    """The held-out residual blocks of every repetition of ``folds`` ((R, M), or (M,) for one), pooled (module
    docstring).

    Each fold's step is the Gauss-Newton step at the full fit on its training
    blocks; a step that would leave the fit's bounds is the bounded linear
    least-squares step instead (a fit against a bound, such as gravity at its
    limit, stays there as the exact refit would). Where that step leaves the
    region in which a linearisation can be trusted (a parameter moved by more
    than ``LINEAR_STEP_LIMIT`` of its coordinate, or first-order held-out
    residuals ``LINEAR_RESIDUAL_LIMIT`` times the training ones) the fold is
    refitted exactly from the full fit. The held-out blocks are the model's
    own at the fold's parameters (first order only where the full fit's
    problem cannot be rebuilt).
    """
    folds = np.atleast_2d(np.asarray(folds))
    J, r = full.block_jacobian, full.block_residuals
    point_of = full.observation.block_point
    X = J.shape[-1]
    P = len(names)
    train_rms = float(np.sqrt(np.mean(np.sum(r**2, axis=1))))
    # a scale or ratio is nonlinear beyond a fraction of itself; an offset, a load or gravity acts nearly linearly
    step_limit = np.array([LOAD_STEP_LIMIT if name in LOAD_PARAMETERS else ADDITIVE_STEP_LIMIT if is_additive(name)
                           else LINEAR_STEP_LIMIT for name in names])
    evaluate = _fold_evaluator(design, data, full, mechanics, names, loads, noise, solved)
    theta_full = full.prediction.theta
    block_waypoint = data.point_waypoint[point_of]
    R = len(folds)
    heldout = np.empty((R,) + r.shape)
    changed = np.zeros((R, len(r)), dtype=bool)
    exact_folds = total_folds = 0
    fold_snaps: list = []
    for rep, fold_of in enumerate(folds):
        block_fold = fold_of[point_of]
        stepped: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (held-out blocks, x at the fold, first-order residuals)
        for k in np.unique(fold_of):
            total_folds += 1
            train = block_fold != k
            A = J[train].reshape(-1, X)
            step = lstsq(A, -r[train].ravel(), rcond=LSTSQ_RCOND)
            if full.step_room is not None and not np.all((full.step_room[0] <= step) & (step <= full.step_room[1])):
                room = (np.minimum(full.step_room[0], 0.0), np.maximum(full.step_room[1], 0.0))
                step = optimize.lsq_linear(A, -r[train].ravel(), bounds=room, method="bvls").x
            predicted = r[~train] + J[~train] @ step
            trusted = (np.all(np.abs(step[:P]) <= step_limit)
                       and np.sqrt(np.mean(np.sum(predicted**2, axis=1))) <= LINEAR_RESIDUAL_LIMIT * max(train_rms, 1.0))
            if trusted:
                stepped.append((~train, full.coordinates + step if full.coordinates is not None else None, predicted))
                continue
            exact_folds += 1
            refit = calibrate(design, data, CalibrationOptions(
                mechanics, names, loss="least_squares", start_values=full.values, grid=False, local_fits=1, loads=loads,
                max_nfev=EXACT_REFIT_EVALUATIONS, noise_mm=noise[0], noise_deg=noise[1], start_nuisance=full.nuisance,
                fit_mask=fold_of != k), solved)
            heldout[rep, ~train] = refit.block_residuals[~train]
            changed[rep, ~train] = _other_branch(refit.prediction.theta, theta_full, block_waypoint[~train])
            fold_snaps += refit.prediction.snaps
        if evaluate is None:
            for out, _, predicted in stepped:
                heldout[rep, out] = predicted
            continue
        for (out, _, _), (blocks, prediction) in zip(stepped, evaluate([x for _, x, _ in stepped])):
            heldout[rep, out] = blocks[out]
            changed[rep, out] = _other_branch(prediction.theta, theta_full, block_waypoint[out])
            fold_snaps += prediction.snaps
    branch_changed = changed.any(axis=0)
    kept = ~branch_changed
    squared = np.sum(heldout**2, axis=-1)
    repeat_scores = np.array([float(np.sqrt(np.mean(s[kept]))) if kept.any() else float("nan") for s in squared])
    M = len(data.markers)
    kept_points = kept[:M]
    distance2 = squared[:, :M] * full.observation.sigma_mm**2
    repeat_errors = np.array([float(np.sqrt(np.mean(d[kept_points]))) if kept_points.any() else float("nan")
                              for d in distance2])
    point_errors = np.where(kept_points, np.sqrt(distance2.mean(axis=0)), np.nan)
    how = "" if evaluate is not None else "held-out points to first order"
    if exact_folds:
        how += ("; " if how else "") + f"exact refit in {exact_folds} of {total_folds} folds"
    return HeldOut(heldout.mean(axis=0), squared.mean(axis=0), branch_changed, repeat_scores, repeat_errors, point_errors,
                   _branch_changes(data, changed, block_waypoint, full.prediction.snaps + fold_snaps), how,
                   not np.all(np.isfinite(heldout)))


def _other_branch(theta: np.ndarray, theta_full: np.ndarray, waypoints: np.ndarray) -> np.ndarray:
    """Whether each held-out block's configuration has tube angles off the full fit's branch (NaN: a solve that
    failed is no branch question)."""
    with np.errstate(invalid="ignore"):
        jump = np.max(np.abs(theta[waypoints] - theta_full[waypoints]), axis=-1)
    return jump > BRANCH_JUMP_LIMIT_RAD


def _branch_changes(data: MeasurementSet, changed: np.ndarray, block_waypoint: np.ndarray, snaps: list) -> list[BranchChange]:
    """Each configuration that changed branch, how often, and the snap nearest before it on the path."""
    out = []
    segments = sorted({s.segment for s in snaps})
    for w in np.unique(block_waypoint[changed.any(axis=0)]):
        repeats = int(np.sum(changed[:, block_waypoint == w].any(axis=1)))
        before = [s for s in segments if s < w]
        if not before:
            near = "no snap before it on the path"
        elif before[-1] == LEAD_IN_SEGMENT:
            near = "next to the snap on the way to the first configuration"
        else:
            near = f"next to the snap between {data.labels[before[-1]]} and {data.labels[before[-1] + 1]}"
        out.append(BranchChange(int(w), data.labels[w], repeats, len(changed), near))
    return out


def _fold_evaluator(design, data, full: CalibrationResult, mechanics, names, loads, noise, solved):
    """A function from the fit coordinates of several folds to (blocks, prediction) at each, the model solved along
    the whole path (one batch where the mechanics allows); None where the full fit's problem cannot be rebuilt
    to reproduce its residuals (then the held-out blocks stay first order)."""
    if full.coordinates is None:
        return None
    problem = calibration_problem(design, data, CalibrationOptions(
        mechanics, names, noise_mm=noise[0], noise_deg=noise[1], frame_mode=full.frame_mode, hold_frame=full.hold_frame,
        loads=loads, start_values={p.name: p.start for p in full.parameters}), solved)
    if problem.size != full.coordinates.size:
        return None
    if full.observation.noise_deg is not None:
        problem.weigh_orientations(full.observation.noise_deg)
    problem.held = full.nuisance
    with np.errstate(invalid="ignore"):
        if not np.allclose(problem.blocks(full.coordinates), full.block_residuals, rtol=0.0, atol=REBUILT_AGREEMENT):
            return None

    def evaluate(xs: list[np.ndarray]):
        predictions = problem.predictions([x[:problem.P] for x in xs])  # one batch; ``blocks`` then finds them solved
        return [(problem.blocks(x), prediction) for x, prediction in zip(xs, predictions)]

    return evaluate
