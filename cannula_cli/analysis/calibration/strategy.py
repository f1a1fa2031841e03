"""How a fit is searched: starts, beta windows, path prefixes, orientation weighting, retries, and the solve.

The objective jumps where a snap crosses a measured configuration, so a local
fit from one start can stop at the wrong side of a jump: a fit starts from a
grid of starts (``start_grid``), adds starts inside the windows of beta where
the model snaps where the data do (``_beta_windows``), refines the best by
bounded least squares (scipy's trust-region reflective), and on the rod model
checks its end against the whole path (``_local_fit``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import optimize

from ...core.linalg import pinv
from ...specs.design import Design
from ...specs.measurements import MeasurementSet
from ..distribute import one_blas_thread
from ..observation import Nuisance, Tool
from .coordinates import Bounds, fit_bounds, u_from_values
from .losses import DISTANCE_LOSS_SCALE, finite_blocks, loss_jacobian, loss_residuals, loss_value
from .options import CalibrationOptions
from .prediction import PredictionCache
from .problem import CalibrationProblem, calibration_problem
from .result import CalibrationResult, OrientationWeighting, fit_result


def start_grid(parameter_count: int, seed: int = 0) -> np.ndarray:
    """Starting factors on the parameters' start values, (S, P): a grid, or Sobol points beyond two.

    The objective jumps where a snap crosses a measured configuration, so a
    local fit from one start can stop at the wrong side of a jump.
    """
    if parameter_count == 0:
        return np.ones((1, 0))
    if parameter_count <= 2:
        axis = np.geomspace(0.5, 2.0, 9)
        return np.stack(np.meshgrid(*[axis] * parameter_count, indexing="ij"), axis=-1).reshape(-1, parameter_count)
    from scipy.stats import qmc  # scipy.stats takes half a second to load: only when a grid is drawn

    sobol = qmc.Sobol(parameter_count, seed=seed).random(32)
    return np.vstack([np.ones(parameter_count), 2.0 ** (2.0 * sobol - 1.0)])


@one_blas_thread
def calibrate(design: Design, data: MeasurementSet, options: CalibrationOptions = CalibrationOptions(),
              prediction_cache: dict | None = None, progress=None) -> CalibrationResult:
    """Fit the model parameters and the measurement frames to measured points and poses (Sec. VI-D), as
    ``options`` say (``CalibrationOptions``; ``fit_defaults`` gives a design's own).

    ``prediction_cache`` (a dict the caller keeps) shares model solves between fits of the same data and
    loads, such as a candidate's fit and its cross-validation refits. ``progress(text)`` hears of every
    iteration (each Jacobian) with the cost reached.
    """
    problem = calibration_problem(design, data, options, prediction_cache, progress)
    estimated_orientation_weight = problem.observation.oriented.any() and options.noise_deg is None
    if prediction_cache is None and estimated_orientation_weight:
        # the positions-only fit and the joint fit solve the same robots
        prediction_cache = PredictionCache(len(data.markers), minimum=2 * problem.P + 3)
        problem = calibration_problem(design, data, options, prediction_cache, progress)
    prediction_before, start_nuisance = problem.registered_start(options.frame_mode, options.start_nuisance)
    bounds = fit_bounds(problem, start_nuisance, options.rotation_bound_rad)
    weighting = None
    if estimated_orientation_weight:
        # the orientations' weight is estimated: first the fit of positions alone, then the joint fit reweighted
        positions_only = calibrate(
            design, dataclasses.replace(data, quaternion=np.full_like(data.quaternion, np.nan)),
            options.replace(start_nuisance=Nuisance(start_nuisance.frames, Tool(start_nuisance.tool.offset_mm, np.zeros(3)))),
            prediction_cache, None if progress is None else lambda text: progress(f"positions alone: {text}"))
        weighting = _estimated_orientation_weight(problem, bounds, positions_only, options.loss, options.max_nfev)
        solution = weighting.solution
        prefix_stages = positions_only.prefix_stages  # the joint fit starts where the positions-only fit ended
    else:
        # a long path is first fitted on its prefix, starts and all (they take most of a fit's solves, and a
        # prefix predicts as the whole path does), then on every point from there
        waypoints = _prefix_waypoints(problem, PREFIX_CONFIGURATIONS) if options.grid else None
        prefix_stages = ()
        if waypoints is None:
            starts = _starts(problem, bounds, start_nuisance, options, progress)
            solution = _solve(problem, bounds, starts, options.loss, options.local_fits, options.max_nfev)
        else:
            keep = data.point_waypoint < waypoints
            seed = calibrate(design, data.path_prefix(waypoints),
                             options.replace(fit_mask=None if options.fit_mask is None else np.asarray(options.fit_mask)[keep],
                                             start_nuisance=start_nuisance),
                             None, None if progress is None else lambda text: progress(f"on the path's prefix: {text}"))
            u = np.clip(u_from_values(problem.names, problem.start, seed.values), bounds.lower[:problem.P],
                        bounds.upper[:problem.P])
            solution = _solve(problem, bounds, [(0.0, problem.x_from(u, seed.nuisance))], options.loss, 1, options.max_nfev)
            prefix_stages = seed.prefix_stages + (seed.data.configuration_count,)
    return fit_result(design, problem, solution, bounds, prediction_before, start_nuisance, options, weighting,
                      prefix_stages)


ORIENTATION_REWEIGHTS = 8  # refits at most while the orientations' weight settles
ORIENTATION_WEIGHT_SETTLED = 0.05  # relative change of the orientation sigma that ends the reweighting
ORIENTATION_FLOOR_DEG = 0.01  # the least orientation sigma when no repeats say how well the tracker resolves


def variance_components(blocks: np.ndarray, J_blocks: np.ndarray, is_orientation: np.ndarray) -> tuple[float, float]:
    """Variance factors of the position and orientation blocks of a fit (Foerstner's estimate): each group's sum
    of squared normalised residuals over its redundancy, its count less its rows' share of the fitted
    coordinates (the leverages, diag of J (J^T J)^+ J^T). 1 means a group's residuals are as large as its
    stated noise; blocks (B, 3), J_blocks (B, 3, X), is_orientation (B,)."""
    r = blocks.reshape(-1)
    J = J_blocks.reshape(len(r), -1)
    leverage = np.einsum("ij,ji->i", J, pinv(J.T @ J) @ J.T) if J.shape[1] else np.zeros(len(r))
    rows = np.repeat(np.asarray(is_orientation, dtype=bool), 3)
    out = []
    for group in (~rows, rows):
        redundancy = max(float(group.sum() - leverage[group].sum()), 1.0)
        out.append(float(np.sum(r[group] ** 2)) / redundancy)
    return out[0], out[1]


def _estimated_orientation_weight(problem: CalibrationProblem, bounds: Bounds, positions_only: CalibrationResult,
                                  loss: str, max_nfev: int) -> OrientationWeighting:
    """The joint fit of positions and orientations with the orientations' weight estimated from the residuals.

    Repeated frames measure the tracker's jitter, not how well any model fits: weighed by it, orientations can
    outweigh the positions where the model errs. So each block's scatter is estimated from its residuals
    (variance components: a block's variance factor times its stated noise), never below what the repeats
    show for it (the floor), and orientations are weighed at their scatter in the units of the positions'
    (sigma_deg = orientation scatter x stated position noise / position scatter), refitting from the last
    solution until that settles. It starts at the errors left by the fit of positions alone, whose solution
    is the joint fit's first start."""
    from ..observation import noise_from_repeats

    repeats = noise_from_repeats(problem.data)
    floor_deg = repeats.sigma_deg if repeats.sigma_deg else ORIENTATION_FLOOR_DEG
    floor_mm = repeats.sigma_mm or 0.0
    floor_source = repeats.source if repeats.sigma_deg else "no repeated orientations"
    observation = problem.observation
    typical_mm = float(np.median(observation.sigma_mm))
    is_orientation = observation.block_is_orientation[problem.block_fit]
    P = problem.P
    start = problem.x_from(positions_only.coordinates[:P], Nuisance(positions_only.nuisance.frames, Tool(
        positions_only.nuisance.tool.offset_mm, np.zeros(3))))

    def weight(position_variance, orientation_variance, sigma):
        """The orientation sigma and both blocks' scatter [mm, deg] from their variance factors at ``sigma``."""
        scatter_mm = max(floor_mm, typical_mm * float(np.sqrt(position_variance)))
        scatter_deg = max(floor_deg, sigma * float(np.sqrt(orientation_variance)))
        return scatter_deg * typical_mm / max(scatter_mm, 1e-12), scatter_mm, scatter_deg

    problem.weigh_orientations(1.0)
    blocks = problem.blocks(start)[problem.block_fit]
    sigma, _, _ = weight(np.mean(blocks[~is_orientation] ** 2), np.mean(blocks[is_orientation] ** 2), 1.0)
    solution = None
    for iterations in range(1, ORIENTATION_REWEIGHTS + 1):
        problem.weigh_orientations(sigma)
        solution = _solve(problem, bounds, [(0.0, start if solution is None else solution.x)], loss, 1, max_nfev)
        blocks, J_blocks = problem.blocks_and_jacobian(solution.x)
        variances = variance_components(blocks[problem.block_fit], J_blocks[problem.block_fit], is_orientation)
        new, scatter_mm, scatter_deg = weight(*variances, sigma)
        settled = abs(new / sigma - 1.0) < ORIENTATION_WEIGHT_SETTLED
        if settled or iterations == ORIENTATION_REWEIGHTS:
            break  # the last fit's weight is the one reported
        sigma = new
    return OrientationWeighting(sigma, floor_deg, floor_source, scatter_mm, scatter_deg, iterations, positions_only,
                                solution)


def _starts(problem: CalibrationProblem, bounds: Bounds, start_nuisance: Nuisance, options: CalibrationOptions,
            progress=None) -> list[tuple[float, np.ndarray]]:
    """Starting points (loss, x), best first: each grid point with the frames registered to its own prediction,
    and any extra starts with the start's own frames (a start that moves a few parameters is judged on its merit).
    ``progress(text)`` hears of each batch of starts before it is solved."""
    P = problem.P
    frame_mode, rotation_bound_rad, loss, grid = options.frame_mode, options.rotation_bound_rad, options.loss, options.grid
    extra_starts = options.extra_starts
    factors = start_grid(P) if grid else np.ones((1, P))

    def judged(us):
        if progress is not None:
            progress(f"judging {len(us)} starts on {problem.data.configuration_count} configurations")
        out = []
        for u, prediction in zip(us, problem.predictions(list(us))):
            nuisance = start_nuisance if not problem.layout.fit_frames else problem.registered(
                prediction, frame_mode, start_nuisance.frames, rotation_bound_rad)
            blocks = finite_blocks(problem.observation.blocks(prediction.p_base, prediction.R_base, nuisance))[problem.block_fit]
            out.append((loss_value(blocks, loss), problem.x_from(u, nuisance)))
        return out

    candidates = judged(factors)
    if grid and {"b1_per_m", "b2"} <= set(problem.names):
        candidates += judged(_beta_windows(problem, judged))
    elif grid and problem.nominal_tubes.n >= 2 and all(
            f"torsion{i}_scale" in problem.names for i in range(1, problem.nominal_tubes.n + 1)):
        candidates += judged(_torsion_windows(problem, judged))
    if extra_starts:
        us = [np.ones(P)] + [u_from_values(problem.names, problem.start, extra) for extra in extra_starts]
        for u, prediction in zip(us, problem.predictions(us)):
            blocks = finite_blocks(problem.observation.blocks(prediction.p_base, prediction.R_base, start_nuisance))[problem.block_fit]
            candidates.append((loss_value(blocks, loss), problem.x_from(np.clip(u, bounds.lower[:P], bounds.upper[:P]), start_nuisance)))
    candidates.sort(key=lambda item: item[0])
    return candidates


PREFIX_CONFIGURATIONS = 2000  # a path with more measured configurations is first fitted on a prefix at least this long
PREFIX_SHARE = 10  # ... and at least this fraction of it (1 / PREFIX_SHARE): stages of at most tenfold the data


def _prefix_waypoints(problem: CalibrationProblem, configurations: int) -> int | None:
    """The waypoints of the path's prefix up to its ``configurations``-th measured configuration, or its
    1 / PREFIX_SHARE if longer, if the path has more and the prefix registers every session's frame (3 fitted
    points each); None otherwise. Each stage's fit starts the next within its statistical reach: walls of
    the objective (snaps crossing measured configurations) come denser with the data, and a fit started from a
    much shorter prefix can stop at one several of its standard deviations short of its optimum."""
    data = problem.data
    measured = np.flatnonzero(data.measured)
    if len(measured) <= configurations:
        return None
    configurations = max(configurations, len(measured) // PREFIX_SHARE)
    waypoints = int(measured[configurations - 1]) + 1
    fitted = problem.fit & (data.point_waypoint < waypoints)
    if any(np.sum(fitted & (data.point_session == s)) < 3 for s in range(len(data.sessions))):
        return None
    return waypoints

BETA_SCAN = np.geomspace(0.5, 2.0, 49)  # factors on beta = -b1 (1 + b2): 3 % apart
BETA_WINDOWS = 3


def _beta_windows(problem: CalibrationProblem, judged) -> np.ndarray:
    """Starts inside the windows of beta where the model snaps where the data do.

    Where the robot snaps depends on beta (eq. 11; nearly so with torsion in
    the curved sections), and the objective jumps each time a snap crosses a
    measured configuration: the basin of the truth can be a window of a few
    per cent of beta, narrower than the start grid's steps. A fine scan of
    beta (the fit's first coordinate of the pair, b2 at its start) finds the
    best windows; b2 is then spread at each (beta fixed, so the snaps stay).
    """
    P = problem.P
    k = problem.names.index("b1_per_m")
    line = np.ones((len(BETA_SCAN), P))
    line[:, k] = BETA_SCAN
    losses = np.array([item[0] for item in judged(line)])
    best = []
    for i in np.argsort(losses):
        if all(abs(i - j) > 1 for j in best):  # one start per window
            best.append(int(i))
        if len(best) == BETA_WINDOWS:
            break
    b2 = problem.names.index("b2")
    out = []
    for i in best:
        for factor in np.geomspace(0.5, 2.0, 9):
            u = np.ones(P)
            u[k], u[b2] = BETA_SCAN[i], factor
            out.append(u)
    return np.array(out)


def _torsion_windows(problem: CalibrationProblem, judged) -> np.ndarray:
    """``_beta_windows`` for a fit of the transmission stiffnesses as torsion scales: scaling every c_i by one
    factor scales beta = -c3 (1/c1 + 1/c2) (and every overlap's snap angle) by its inverse, so a fine scan of
    that common factor finds the windows where the model snaps where the data do. Two tubes: the ratio
    c1/c2 (b2) is then spread at each window's beta, as for b1 and b2."""
    P, names = problem.P, problem.names
    n = problem.nominal_tubes.n
    torsion = [names.index(f"torsion{i}_scale") for i in range(1, n + 1)]
    line = np.ones((len(BETA_SCAN), P))
    line[:, torsion] = 1.0 / BETA_SCAN[:, None]
    losses = np.array([item[0] for item in judged(line)])
    best = []
    for i in np.argsort(losses):
        if all(abs(i - j) > 1 for j in best):
            best.append(int(i))
        if len(best) == BETA_WINDOWS:
            break
    if n != 2:
        return line[best]
    c = problem.nominal_tubes.c * problem.start[torsion]  # the stiffnesses at the fit's start (u = 1)
    out = []
    for i in best:
        compliance = (1.0 / c[0] + 1.0 / c[1]) * BETA_SCAN[i]  # 1/c1 + 1/c2 at this window's beta
        for ratio in np.geomspace(0.5, 2.0, 9) * c[0] / c[1]:
            c2 = (1.0 / ratio + 1.0) / compliance
            u = np.ones(P)
            u[torsion] = np.array([ratio * c2, c2]) / c
            out.append(u)
    return np.array(out)


FRAGILE_RETRIES = 2  # fits again with trials near solved points, each time with the waypoints they missed


def _local_fit(problem: CalibrationProblem, bounds: Bounds, x0: np.ndarray, loss: str, **tolerances):
    """Bounded least squares from x0 (``_least_squares``). The rod model first steps between Newton solves at
    the measured waypoints (``CalibrationProblem.trial_prediction``); its end must be the whole path's
    prediction. Where it is not (the parameters moved a snap past a waypoint, and the steps reached parameters
    on a branch the path leaves), that attempt is dropped and the fit runs again from x0, the waypoints it
    missed reached along the path in every trial (``fragile``; ``FRAGILE_RETRIES`` times), and at last with
    every trial on the whole path: the result is always a fit of the path model."""
    if not problem.solved_one_by_one or problem.size == 0:
        return _least_squares(problem, bounds, x0, loss, **tolerances)
    with problem.near_trials() as trials:
        for _ in range(FRAGILE_RETRIES + 1):
            fit = _least_squares(problem, bounds, x0, loss, **tolerances)
            off_path = problem.off_path(fit.x[:problem.P])
            if off_path.size == 0:
                return fit
            trials.missed(off_path)
    return _least_squares(problem, bounds, x0, loss, **tolerances)


def _least_squares(problem: CalibrationProblem, bounds: Bounds, x0: np.ndarray, loss: str, **tolerances):
    """Bounded least squares (scipy's trust-region reflective) from x0 on the points the fit sees."""
    if problem.size == 0:
        return optimize.OptimizeResult(x=x0, cost=0.0, success=True, message="nothing to fit", active_mask=np.zeros(0))
    f_scale = {"distance": DISTANCE_LOSS_SCALE, "robust": 1.0}

    def solve(**solver):
        return optimize.least_squares(
            lambda x: loss_residuals(problem.blocks(x)[problem.block_fit], loss),
            np.clip(x0, bounds.lower, bounds.upper),
            jac=lambda x: loss_jacobian(*(a[problem.block_fit] for a in problem.blocks_and_jacobian(x)), loss),
            bounds=(bounds.lower, bounds.upper), method="trf", x_scale=bounds.scale,
            loss="linear" if loss == "least_squares" else "soft_l1",
            **({} if loss == "least_squares" else {"f_scale": f_scale[loss]}), **tolerances, **solver,
        )

    try:
        return solve()
    except np.linalg.LinAlgError:
        # the trust region's SVD of a badly scaled Jacobian did not converge: LSMR needs no factorisation
        return solve(tr_solver="lsmr")


def _solve(problem: CalibrationProblem, bounds: Bounds, starts, loss: str, local_fits: int, max_nfev: int):
    """The best of the refined starts. Least squares first: Gauss-Newton converges fast on it; the other losses,
    nearly L1, converge slowly and are refined from the best (from a start near their optimum too: refined
    alone from there, they stop short of it)."""
    fits = [_local_fit(problem, bounds, x0, "least_squares", xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=max_nfev)
            for _, x0 in starts[:max(1, local_fits)]]
    solution = min(fits, key=lambda result: result.cost)
    if loss != "least_squares":
        # the relative change of the cost at which to stop: the optimum's own spread narrows as 1/sqrt(blocks), so
        # a fixed relative change would stop further from it, counted in its standard deviations, the more data
        ftol = REFINE_FTOL * min(1.0, REFINE_FTOL_BLOCKS / max(int(problem.block_fit.sum()), 1))
        solution = _local_fit(problem, bounds, solution.x, loss, xtol=1e-10, ftol=ftol, gtol=1e-10, max_nfev=max_nfev)
    return solution


REFINE_FTOL = 1e-4  # the nearly-L1 losses' stopping tolerance on the cost, up to REFINE_FTOL_BLOCKS residual blocks
REFINE_FTOL_BLOCKS = 1000
