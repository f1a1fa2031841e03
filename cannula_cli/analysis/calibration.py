"""Shape calibration (Sec. VI-D, VI-E): fit model parameters and the measurement frame.

The measured points are modelled as p_meas = R(w) p_base + t, where p_base
comes from the forward kinematics (eq. 4) along the measured path in row
order, and (w, t) are the paper's six nuisance parameters: a rotation
vector w [rad] (its length is the angle) and a translation t [mm].

The frame starts from a point-set registration (Arun / Kabsch: the rotation
and translation that best map the nominal model's points onto the measured
ones), and w stays within +-``rotation_bound_rad`` of that start on each
component (the paper's +-0.349).

Losses, over the measured points j with error e_j = p_meas_j - p_j:

``distance``       sum_j |e_j|, the paper's sum of Euclidean distances
``least_squares``  sum_j |e_j|^2
``robust``         sum_j 2 s^2 (sqrt(1 + (|e_j|/s)^2) - 1): quadratic below the
                   scale s (the noise), linear above it, so outliers weigh less

Each session of the data has its own frame, a ``tool`` marker adds its
offset from the tip (and its rotation, with orientations), and measured
orientations join the positions; residuals are normalised by their noise
(``analysis.observation``), so the losses above run over normalised blocks
of three: e_j / sigma_j for positions, rotation errors over the orientation
noise. ``frame_mode``: ``fit`` (frames and parameters), ``registered``
(frames only, the model as it is), ``as-measured`` (no frame: the data are
in the base frame already).

Uncertainty: the Gauss-Newton covariance s^2 (J^T J)^-1 of the normalised
residuals at the solution, s^2 from the residuals with 3B - X degrees of
freedom, and Student-t 95 % intervals. It is exact for least squares with
Gaussian noise and a linearisation for the other losses.
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, special
from scipy.spatial.transform import Rotation

from ..core.loads import NO_LOADS, Loads
from ..core.model import Cannula
from ..core.continuation import BRANCH_JUMP_LIMIT_RAD, Snap
from ..core.equilibrium import follow_paths
from ..core.forward import uses_rod_model
from ..core.kinematics import backbone_shape, marker_frames, marker_tubes
from ..core.links import links_from_translations
from ..core.parameters import (
    LOAD_PARAMETERS,
    checked_mechanics,
    additive_bound,
    LOG_PARAMETERS,
    null_value,
    parameter_info,
    additive_scale,
    first_curvature,
    available_parameters,
    default_parameters,
    is_additive,
    nominal_values,
    parameter_conflicts,
    parameter_label,
    tubes_with_parameters,
)
from ..core.tubes import TubeSet
from ..specs.design import Design, tolerance_interval
from ..specs.measurements import MeasurementSet
from .distribute import one_blas_thread
from .observation import (FRAME_MODES, IDENTITY_FRAME, NO_TOOL, Frame, Nuisance, NuisanceLayout, Observation, Tool,
                          observation_of, orientation_errors_deg, register_points)

LOSSES = ("distance", "least_squares", "robust")
PAPER_ROTATION_BOUND_RAD = 0.349  # +-20 deg as a rotation vector, Sec. VI-D footnote 2
_DISTANCE_SMOOTHING = 1e-3  # keeps |e| differentiable at e = 0 (normalised units: noise levels)
_RELATIVE_STEP = 1e-6
DISTANCE_LOSS_SCALE = 0.01  # soft_l1 scale of the distance loss, in noise levels
_NUISANCE_STEP = 1e-7  # forward-difference step on the frame and tool coordinates [rad, mm]
_SCALE_BOUNDS = (0.02, 50.0)  # a fitted value stays within these factors of its start
# continuation steps along measured paths, longer than fk's 2 deg: each snap is bisected anyway, and the tube
# angles at the waypoints equal fk's to 1e-15 rad (eq. 3) on the paper's protocol. The rod model's steps are
# Newton solves with a fold test; at 5 deg they stay on the branch fk follows on random paths, at 15 deg not always
CONTINUATION_STEP_RAD = np.radians(5.0)
CONTINUATION_STEP_MM = 5.0
ROD_CONTINUATION_STEP_RAD = np.radians(5.0)
SNAP_RESOLUTION_RAD = 1e-2  # where a snap happens does not change the states measured after it


@dataclass(frozen=True)
class Prediction:
    """The model along a measured path: points (M, 3) [mm, base frame] with their frames (M, 3, 3) (each the
    material frame of the marker's tube, ``core.kinematics``), tube angles (W, n) [rad]."""

    p_base: np.ndarray
    R_base: np.ndarray
    theta: np.ndarray
    stable: np.ndarray
    snaps: list[Snap]
    rho_mm: np.ndarray | None = None  # (W, n) the translations the robot had (offsets applied)
    backbones: list[np.ndarray] | None = None  # the rod model's backbone (P, 3) at each measured waypoint
    rod_x: np.ndarray | None = None  # (W, U) the rod model's shooting unknowns at each waypoint, on the branch followed


PREDICTION_CACHE_POINTS = 4_000_000  # predicted points a fit keeps (about 100 bytes each)


class PredictionCache:
    """Predictions by key, the least recently used dropped once more than ``PREDICTION_CACHE_POINTS`` points
    are kept, never fewer than ``minimum`` predictions: one prediction of a long path is large (100,000
    configurations x 4 markers: 40 MB), and a fit reuses only its latest few."""

    def __init__(self, points_each: int, minimum: int):
        self._items: OrderedDict = OrderedDict()
        self.limit = max(minimum, PREDICTION_CACHE_POINTS // max(points_each, 1))

    def __contains__(self, key) -> bool:
        return key in self._items

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, key):
        self._items.move_to_end(key)
        return self._items[key]

    def get(self, key, default=None):
        return self[key] if key in self._items else default

    def __setitem__(self, key, value) -> None:
        self._items[key] = value
        self._items.move_to_end(key)
        while len(self._items) > self.limit:
            self._items.popitem(last=False)

    def items(self):
        return self._items.items()


def solved_one_by_one(mechanics: str, names: list[str], loads: Loads) -> bool:
    """Whether a fit of parameters ``names`` under known ``loads`` solves the rod model, one robot at a time
    (``predict_many``): the distributed mechanics, any load, or a load among the parameters."""
    return loads.any or any(name in LOAD_PARAMETERS for name in names) or uses_rod_model(mechanics, NO_LOADS)


def _path_joints(robot: Cannula, data: MeasurementSet) -> tuple[np.ndarray, np.ndarray]:
    """The joint values (W, n) [mm, rad] the robot really had along the measured path (``Cannula.joints``)."""
    return robot.joints(data.rho_mm, np.radians(data.alpha_deg))


def _observed(prediction: Prediction, data: MeasurementSet, robot: Cannula) -> Prediction:
    """The markers where the tracker sees them: the robot's observation effects applied (a tool on the tip: p + R o)."""
    if not robot.observed:
        return prediction
    p, R = robot.observe(prediction.p_base, prediction.R_base, [m.name for m in data.markers])
    return dataclasses.replace(prediction, p_base=p, R_base=R)


def predict_many(robots: list[Cannula], mechanics: str, data: MeasurementSet, rod: bool = False) -> list[Prediction]:
    """``predict`` for many candidate robots (``core.model.Cannula``, their parameter values applied): the eq. (3)
    continuation runs them as one batch, the rod model one by one.

    With ``rod`` every robot is solved with the rod model, loaded or not: a fit whose parameters are loads
    must not compare eq. (3) at zero load with the rod model at a small one.
    """
    joints = [_path_joints(m, data) for m in robots]
    rho_paths = np.stack([rho for rho, _ in joints], axis=1)
    alpha_paths = np.stack([alpha for _, alpha in joints], axis=1)
    checked_mechanics(mechanics)
    if rod or uses_rod_model(mechanics, NO_LOADS) or any(m.loads.any for m in robots):
        return [_observed(_predict_rod(m.tubes, data, rho_paths[:, j], alpha_paths[:, j], mechanics, m.loads), data, m)
                for j, m in enumerate(robots)]
    tube_sets = [m.tubes for m in robots]
    if mechanics == "rigid":
        theta, stable, snaps = alpha_paths, np.ones(alpha_paths.shape[:2], dtype=bool), []
    else:
        solution = follow_paths(tube_sets, rho_paths, alpha_paths, max_step_rad=CONTINUATION_STEP_RAD,
                                max_step_mm=CONTINUATION_STEP_MM, snap_resolution_rad=SNAP_RESOLUTION_RAD, snap_energies=False)
        theta, stable, snaps = solution.psi, solution.stable, solution.snaps
    w = data.point_waypoint
    tube = np.array([-1 if m.tube is None else m.tube for m in data.markers])
    s = np.array([np.nan if m.s_mm is None else m.s_mm for m in data.markers])
    out = []
    for j, tubes in enumerate(tube_sets):
        T = marker_frames(tubes, rho_paths[w, j], theta[w, j], tube, s, alpha_paths[w, j])
        out.append(_observed(Prediction(T[:, :3, 3], T[:, :3, :3], theta[:, j], stable[:, j],
                                           [sn for sn in snaps if sn.path_index == j], rho_paths[:, j]),
                                data, robots[j]))
    return out


def _predict_rod(tubes: TubeSet, data: MeasurementSet, rho: np.ndarray, alpha: np.ndarray, mechanics: str,
                 loads: Loads) -> Prediction:
    """The rod model along the measured path: markers from each configuration's backbone."""
    from ..core.cosserat import follow_rod_path, rod_problem_for  # the rod model loads only when it is used

    # a fit counts the snaps; their energies (fk's report) would cost more than the fold
    path = follow_rod_path(tubes, rho, alpha, mechanics, loads, max_step_rad=ROD_CONTINUATION_STEP_RAD,
                           max_step_mm=CONTINUATION_STEP_MM, snap_resolution_rad=SNAP_RESOLUTION_RAD, snap_energies=False)
    measured = np.unique(data.point_waypoint)
    problem = rod_problem_for(tubes, rho[measured], mechanics, loads)
    p, R, backbones = _rod_markers(data, problem, alpha, path.x)
    return Prediction(p, R, path.psi, path.stable, path.snaps, rho, backbones, path.x)


def _measured_problem(instance: Cannula, data: MeasurementSet, rho: np.ndarray, mechanics: str):
    """The measured waypoints (their indices, ascending) and one rod problem holding their translations
    (rho (W, n) of the whole path): a batch solves each as its own problem would (``RodProblem``)."""
    from ..core.cosserat import rod_problem_for  # the rod model loads only when it is used

    measured = np.unique(data.point_waypoint)
    return measured, rod_problem_for(instance.tubes, rho[measured], mechanics, instance.loads)


def _rod_markers(data: MeasurementSet, problem, alpha: np.ndarray, x: np.ndarray):
    """Marker positions (M, 3), rotations (M, 3, 3) and backbones of the measured waypoints of a rod solution
    (``backbone_frames``); ``problem`` holds the measured waypoints' translations (``_measured_problem``),
    alpha (W, n) and x (W, U) are the whole path's."""
    from ..core.cosserat import backbone_frames  # the rod model loads only when it is used

    measured = np.unique(data.point_waypoint)
    number = np.full(len(alpha), -1)
    number[measured] = np.arange(len(measured))
    end_s = problem.rho + problem.tubes.preshaped_lengths  # (W_measured, n) each tube's distal end on the backbone [mm]
    w = data.point_waypoint
    tube = np.array([-1 if m.tube is None else m.tube for m in data.markers])
    s = np.where(tube >= 0, end_s[number[w], np.maximum(tube, 0)], [np.nan if m.s_mm is None else m.s_mm for m in data.markers])
    carrier = marker_tubes(problem.tubes, problem.rho[number[w]], tube, s)
    p, R, nodes = backbone_frames([(problem, alpha[measured], x[measured])], number[w], s, carrier)
    backbones = [None] * len(alpha)
    for i, k in enumerate(measured):
        backbones[k] = nodes[i]
    return p, R, backbones


def _predict_rod_near(instance: Cannula, data: MeasurementSet, rho: np.ndarray, alpha: np.ndarray, mechanics: str,
                      near: Prediction, fragile=()) -> Prediction | None:
    """The rod model at each measured waypoint by Newton from ``near``'s solution there (no continuation): the
    same branch for a robot a finite-difference step away. Where Newton does not converge (the robot's branch
    ends nearby: a fold a parameter step moved past the waypoint), and at the ``fragile`` waypoints (where such
    a solve leaves the path's branch), that waypoint is reached as the path reaches it, by
    continuation from the measured waypoint before it (``_continued_from_previous``). None if that fails
    too."""
    from ..core.cosserat import solve_rod  # the rod model loads only when it is used

    measured, problem = _measured_problem(instance, data, rho, mechanics)
    U, n = problem.unknowns, problem.tubes.n
    guess = near.rod_x[measured]
    guess = np.pad(guess, ((0, 0), (0, U - guess.shape[1]))) if guess.shape[1] < U else guess[:, :U]  # a load's base force starts at 0
    solution = solve_rod(problem, alpha[measured], guess=guess, min_steps=1, determinant=False)
    x = np.zeros((len(rho), U))
    x[measured] = solution.x
    # a Newton solve that turned a tube by more than a continuation step may: another branch
    turned = np.max(np.abs((solution.x - guess)[:, :n] * problem.mesh.transmission / problem.mesh.GJ_transmission), axis=-1)
    failed = np.union1d(measured[~(solution.converged & (turned <= BRANCH_JUMP_LIMIT_RAD))], np.asarray(fragile, dtype=int))
    for k in failed:  # in path order: each from a waypoint already solved (the first from the aligned start)
        before = measured[measured < k]
        j = int(before[-1]) if before.size else None
        reached = _continued_from_previous(instance, rho, alpha, mechanics, j, int(k), None if j is None else x[j])
        if reached is None:
            return None
        x[k] = reached
    p, R, backbones = _rod_markers(data, problem, alpha, x)
    return _observed(dataclasses.replace(near, p_base=p, R_base=R, rho_mm=rho, backbones=backbones, rod_x=x), data,
                        instance)


def _continued_from_previous(instance: Cannula, rho: np.ndarray, alpha: np.ndarray, mechanics: str, j: int | None,
                             k: int, x_j: np.ndarray | None):
    """The rod model's unknowns at waypoint k followed along the measured path from waypoint j < k, whose
    solution x_j is (the whole path's continuation over these segments alone; j None: from the aligned start,
    as the path begins), or None if it does not converge there."""
    from ..core.cosserat import follow_rod_path  # the rod model loads only when it is used

    first = 0 if j is None else j
    path = follow_rod_path(instance.tubes, rho[first:k + 1], alpha[first:k + 1], mechanics, instance.loads,
                           max_step_rad=ROD_CONTINUATION_STEP_RAD, max_step_mm=CONTINUATION_STEP_MM,
                           snap_resolution_rad=SNAP_RESOLUTION_RAD, start_x=x_j, snap_energies=False)
    if not (path.converged[0] and path.converged[-1]):
        return None
    return path.x[-1]


CHORD_STEP_LIMIT = 1e-3  # a finite-difference neighbour's solution moves about 1e-6 of the scales: more is not one


def _predict_rod_columns(instances: list[Cannula], data: MeasurementSet, mechanics: str,
                         near: Prediction) -> list[Prediction] | None:
    """The rod model for robots a finite-difference step from ``instances[0]``, whose solution ``near`` is: at
    each measured waypoint one chord step (``cosserat.chord_step``) from ``near``'s solution with its own
    shooting Jacobian, built once for all of them (Newton per robot costs U + 2 integrations a waypoint, this
    one). Accurate to the square of the step, as one Newton step is. None where the robots' unknowns differ or
    a step moves more than ``CHORD_STEP_LIMIT`` of the scales (then Newton, ``_predict_rod_near``)."""
    from ..core.cosserat import chord_step, shooting_jacobian  # the rod model loads only when it is used

    x_near = near.rod_x
    J = None
    out = []
    for instance in instances:
        rho, alpha = _path_joints(instance, data)
        measured, problem = _measured_problem(instance, data, rho, mechanics)
        if problem.unknowns != x_near.shape[1]:
            return None
        if J is None:
            J = shooting_jacobian(problem, alpha[measured], x_near[measured])
        x = np.zeros_like(x_near)
        x[measured] = chord_step(problem, alpha[measured], x_near[measured], J)
        if not np.all(np.abs(x[measured] - x_near[measured]) <= CHORD_STEP_LIMIT * problem.configuration_scales()):
            return None
        p, R, backbones = _rod_markers(data, problem, alpha, x)
        out.append(_observed(dataclasses.replace(near, p_base=p, R_base=R, rho_mm=rho, backbones=backbones, rod_x=x),
                                data, instance))
    return out


def fitted_backbone(result: "CalibrationResult", k: int) -> np.ndarray:
    """The calibrated model's backbone (P, 3) [mm, base frame] at measured waypoint k, as the fit predicted it:
    the rod model's own, or the arcs of eq. (4) at the translations the robot had."""
    prediction = result.prediction
    if prediction.backbones is not None and prediction.backbones[k] is not None:
        return prediction.backbones[k]
    rho = prediction.rho_mm[k]
    return backbone_shape(result.tubes, links_from_translations(result.tubes, rho), prediction.theta[k], rho).p


@dataclass(frozen=True)
class ErrorSummary:
    """Distances |p_meas - p| [mm] of every point, and their mean and max per marker; the same for
    orientation errors [deg] where orientations were measured (NaN elsewhere)."""

    distances_mm: np.ndarray
    residuals_mm: np.ndarray  # (M, 3) measured minus predicted, measurement frame
    per_marker: dict[str, tuple[float, float]]  # name -> (mean, max)
    orientation_deg: np.ndarray | None = None  # (M,)
    per_marker_deg: dict[str, tuple[float, float]] = field(default_factory=dict)

    @property
    def mean_tip_mm(self) -> float:
        return self.per_marker.get("tip", (float("nan"),))[0]

    @property
    def max_tip_mm(self) -> float:
        return self.per_marker.get("tip", (float("nan"), float("nan")))[1]

    @property
    def mean_mm(self) -> float:
        return float(np.mean(self.distances_mm))

    @property
    def mean_deg(self) -> float | None:
        """Mean orientation error over the oriented points, or None without orientations."""
        if self.orientation_deg is None or not np.isfinite(self.orientation_deg).any():
            return None
        return float(np.nanmean(self.orientation_deg))


def error_summary(data: MeasurementSet, predicted_meas: np.ndarray, R_meas: np.ndarray | None = None,
                  R_obs: np.ndarray | None = None) -> ErrorSummary:
    residuals = data.position_mm - predicted_meas
    d = np.linalg.norm(residuals, axis=1)
    names = np.array([m.name for m in data.markers])
    per_marker = {name: (float(d[names == name].mean()), float(d[names == name].max())) for name in data.marker_names}
    angle = np.full(len(d), np.nan)
    per_marker_deg = {}
    oriented = data.has_orientation
    if R_meas is not None and R_obs is not None and oriented.any():
        angle[oriented] = np.linalg.norm(orientation_errors_deg(R_obs[oriented], R_meas[oriented]), axis=1)
        for name in data.marker_names:
            mine = (names == name) & oriented
            if mine.any():
                per_marker_deg[name] = (float(angle[mine].mean()), float(angle[mine].max()))
    return ErrorSummary(d, residuals, per_marker, angle, per_marker_deg)


@dataclass(frozen=True)
class FittedParameter:
    name: str
    start: float
    value: float
    std: float
    ci95_low: float
    ci95_high: float
    expected_low: float | None = None  # the design's tolerance range (the tolerance command's numbers)
    expected_high: float | None = None

    @property
    def interval_text(self) -> str:
        """The 95 % interval as reports write it; "not identifiable" where the data give none."""
        if not (np.isfinite(self.ci95_low) and np.isfinite(self.ci95_high)):
            return "not identifiable"
        return f"{self.ci95_low:.4g} to {self.ci95_high:.4g}"

    @property
    def inside_expected(self) -> bool | None:
        if self.expected_low is None or self.expected_high is None:
            return None
        return bool(self.expected_low <= self.value <= self.expected_high)


@dataclass
class CalibrationResult:
    mechanics: str
    loss: str
    parameters: list[FittedParameter]
    correlations: np.ndarray
    frames_start: tuple[Frame, ...]  # one per session
    frames: tuple[Frame, ...]
    frame_mode: str  # fit, registered, as-measured
    hold_frame: bool
    before: ErrorSummary
    after: ErrorSummary
    prediction_before: Prediction
    prediction: Prediction
    tubes: TubeSet
    data: MeasurementSet
    observation: Observation
    singular_values: np.ndarray  # of d residual / d (relative parameter change, rad, mm)
    column_names: list[str]
    evaluations: int
    converged: bool
    message: str
    warnings: list[str] = field(default_factory=list)
    fit_mask: np.ndarray | None = None  # (M,) the points the fit saw
    tool: list[FittedParameter] = field(default_factory=list)  # the tool's offset [mm] and rotation [deg], if fitted
    block_residuals: np.ndarray | None = None  # (B, 3) normalised residuals at the solution
    block_jacobian: np.ndarray | None = None  # (B, 3, X) d block / d fit coordinates at the solution
    at_bounds: list[str] = field(default_factory=list)  # model parameters that ended on a bound
    nuisance: Nuisance | None = None  # the fitted frames and tool, as a start for a refit
    step_room: tuple[np.ndarray, np.ndarray] | None = None  # (X,) lowest and highest step of each fit coordinate inside its bounds
    coordinates: np.ndarray | None = None  # (X,) the solution in the fit's coordinates (relative parameters, nuisance)
    orientation_weighting: "OrientationWeighting | None" = None  # how orientations were weighed, when estimated
    prefix_stages: tuple[int, ...] = ()  # measured configurations of each path prefix fitted first, shortest first

    @property
    def values(self) -> dict[str, float]:
        return {p.name: p.value for p in self.parameters}

    @property
    def status(self) -> str:
        """What the fit's numbers are worth: ``converged``, ``at bounds`` (a parameter ended on its bound),
        ``not identifiable`` (the data cannot fix a parameter) or ``not converged`` (the optimiser stopped early)."""
        if not self.converged:
            return "not converged"
        if self.at_bounds:
            return "at bounds"
        if any(not np.isfinite(p.std) for p in self.parameters):
            return "not identifiable"
        return "converged"

    @property
    def sessions(self) -> list[str]:
        return self.data.sessions

    @property
    def frame(self) -> Frame:
        """The first session's frame (the only one for a single-session file)."""
        return self.frames[0]

    @property
    def frame_start(self) -> Frame:
        return self.frames_start[0]

    @property
    def block_fit_mask(self) -> np.ndarray:
        return self.fit_mask[self.observation.block_point]

    @property
    def point_jacobian(self) -> np.ndarray:
        """(M, 3, X) d predicted point [mm, measurement frame] / d fit coordinates, at the solution."""
        M = len(self.data.markers)
        return -self.block_jacobian[:M] * self.observation.sigma_mm[:, None, None]

    def frame_moved(self, session: int = 0) -> tuple[float, float]:
        """(rotation [deg], origin shift [mm]) of a session's frame from its registered start."""
        f, f0 = self.frames[session], self.frames_start[session]
        delta = Rotation.from_rotvec(f.rotation_vector) * Rotation.from_rotvec(f0.rotation_vector).inv()
        return float(np.degrees(delta.magnitude())), float(np.linalg.norm(f.translation_mm - f0.translation_mm))

    @property
    def rotation_moved_deg(self) -> float:
        return self.frame_moved(0)[0]

    @property
    def origin_moved_mm(self) -> float:
        """How far the base-frame origin moved in the measurement frame."""
        return self.frame_moved(0)[1]

    def residuals_in_base(self) -> np.ndarray:
        """Position residuals (M, 3) [mm] turned into the base frame by each point's session frame."""
        R = np.stack([f.R for f in self.frames])[self.data.point_session]
        return np.einsum("mji,mj->mi", R, self.after.residuals_mm)


STRONG_CORRELATION = 0.95
B_FROM_SCALES_STEP = 1e-6  # relative step of the torsion scales for the derivatives of b1, b2


def b_values_of_torsion_scales(result: "CalibrationResult") -> list[FittedParameter]:
    """b1 and b2 (eq. 7) of a two-tube fit that fitted the transmission stiffnesses as torsion scales (as
    diagnose does), with their intervals from the scales' covariance (first order): one fit in the words of
    both calibrate and diagnose. Empty for any other fit, and where a tube is straight (b1, b2 need curvature)."""
    names = [p.name for p in result.parameters]
    scales = [p for p in result.parameters if p.name in ("torsion1_scale", "torsion2_scale")]
    if result.tubes.n != 2 or not scales or any(first_curvature(t) == 0 for t in result.tubes.tubes):
        return []
    b_names = ["b1_per_m", "b2"]

    def b_at(factors):  # b1, b2 with each scale multiplied by its factor (a scale multiplies the tube's c_i)
        tubes = tubes_with_parameters(result.tubes, {p.name: f for p, f in zip(scales, factors)})
        values = nominal_values(tubes, b_names)
        return np.array([values[b] for b in b_names])

    value = b_at([1.0, 1.0])
    start = b_at([p.start / p.value for p in scales])
    h = B_FROM_SCALES_STEP
    J = np.column_stack([(b_at(1.0 + h * e) - b_at(1.0 - h * e)) / (2.0 * h * p.value)
                         for e, p in zip(np.eye(len(scales)), scales)])
    k = [names.index(p.name) for p in scales]
    std = np.array([p.std for p in scales])
    covariance = result.correlations[np.ix_(k, k)] * np.outer(std, std)
    b_std = np.sqrt(np.clip(np.einsum("ij,jk,ik->i", J, covariance, J), 0.0, None))
    t95 = (scales[0].ci95_high - scales[0].value) / scales[0].std if np.isfinite(scales[0].std) and scales[0].std > 0 else np.nan
    return [FittedParameter(b, float(s), float(v), float(sd), float(v - t95 * sd), float(v + t95 * sd))
            for b, s, v, sd in zip(b_names, start, value, b_std)]


def identifiability(result: "CalibrationResult") -> list[str]:
    """Plain words on which fitted parameters the data cannot tell apart (from their correlations)."""
    names = [p.name for p in result.parameters]
    lines = []
    jacobian = result.block_jacobian[result.block_fit_mask] if result.block_jacobian is not None else None
    if jacobian is not None and names:
        J = jacobian.reshape(-1, jacobian.shape[-1])[:, :len(names)]
        column = np.linalg.norm(J, axis=0)
        for p, size in zip(result.parameters, column):
            name = p.name
            if size < 1e-9 * max(float(column.max()), 1e-300) or size == 0:
                lines.append(f"{parameter_label(name)} has no effect on the measured points under this model: it cannot be fitted")
            elif not np.isfinite(p.std):  # calibrate found its effect inside what the frames and the tool can do
                lines.append(f"{parameter_label(name)} changes the measured points only as a move of the measurement frame "
                             "(or the tool) would: the data cannot identify it (measure orientations, or other markers)")
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            r = result.correlations[i, j]
            if np.isfinite(r) and abs(r) >= STRONG_CORRELATION:
                lines.append(f"{parameter_label(names[i])} and {parameter_label(names[j])} are {r:+.2f} correlated on this data: "
                             "the data cannot separate them, only a combination of the two is measured")
    if jacobian is not None and len(names) > 1:
        # the least-constrained combination of the parameters (each column per typical size), frame marginalised
        J = jacobian.reshape(-1, jacobian.shape[-1])
        model, frame = J[:, :len(names)], J[:, len(names):]
        if frame.shape[1]:
            model = model - frame @ np.linalg.lstsq(frame, model, rcond=None)[0]
        scale = np.linalg.norm(model, axis=0)
        if np.all(scale > 0):
            _, sv, vt = np.linalg.svd(model / scale, full_matrices=False)
            if sv[-1] < 0.05 * sv[0]:
                v = vt[-1] / scale
                v = v / np.max(np.abs(v))
                terms = " + ".join(f"{c:+.2f} {parameter_label(k)}" for k, c in zip(names, v) if abs(c) > 0.05)
                lines.append(f"the data barely constrain the combination {terms} (its singular value is "
                             f"{sv[-1] / sv[0]:.3f} of the largest): moving along it changes the fit little")
    for p in result.parameters:
        if np.isfinite(p.std) and p.std > 0.5 * abs(p.value) and p.value != 0:
            lines.append(f"{parameter_label(p.name)} is barely constrained (standard error {p.std:.3g} against a value of {p.value:.3g})")
    return lines


def check_parameter_names(names: list[str], n: int) -> None:
    """ValueError naming the bad parameter and the valid ones."""
    valid = available_parameters(n)
    for name in names:
        if name not in valid:
            raise ValueError(f"unknown parameter {name!r} for {n} tubes; expected some of {', '.join(valid)}")
    if len(set(names)) != len(names):
        raise ValueError(f"a parameter is listed twice in {names}")
    conflict = parameter_conflicts(names)
    if conflict:
        raise ValueError(conflict)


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


class CalibrationProblem:
    """One fit's residuals and Jacobian (module docstring).

    Coordinates x = (u, v): u (P,) the model parameters relative to their
    start (``_fit_coordinates``), v the nuisance (``NuisanceLayout``). Model
    solves are cached by u and run as one batch where the mechanics allows;
    the nuisance changes no solve.
    """

    def __init__(self, nominal_tubes: TubeSet, data: MeasurementSet, mechanics: str, names: list[str],
                 start: np.ndarray, loads: Loads, fixed: dict[str, float], observation: Observation,
                 layout: NuisanceLayout, fit: np.ndarray):
        self.nominal_tubes, self.data, self.mechanics, self.names = nominal_tubes, data, mechanics, names
        self.loads, self.fixed, self.observation, self.layout = loads, fixed, observation, layout
        self.values_from = _fit_coordinates(names, start)
        self.start, self.fit = start, fit
        self.P = len(names)
        self.block_fit = fit[observation.block_point]
        self.held = Nuisance(tuple(IDENTITY_FRAME for _ in data.sessions), NO_TOOL)
        # a finite-difference Jacobian's predictions (both sides) and the trial step after it stay cached
        self.cache = PredictionCache(len(data.markers), minimum=2 * self.P + 3)
        self.evaluations = 0  # predictions the fit asked for that it had not seen (each a model solve or a shared one)
        self.rod = loads.any or any(name in LOAD_PARAMETERS for name in names)
        self.solved_one_by_one = solved_one_by_one(mechanics, names, loads)
        # rod model: while ``trials_near`` the fit's trial points are solved at the measured waypoints from the
        # nearest solved point (``trial_prediction``), and the fit's end is checked against the whole path
        self.trials_near = False
        self.near_cache: dict[bytes, tuple[np.ndarray, Prediction]] = {}  # u and its trial prediction
        self.fragile = np.zeros(0, dtype=int)  # waypoints trial solves reach along the path (``_local_fit``)
        self.shared: dict | None = None  # predictions kept across fits of the same data and loads (``calibrate``)
        self.progress = None  # told of each iteration (``calibrate``)
        self.iterations = 0

    @property
    def size(self) -> int:
        return self.P + self.layout.size

    def instance(self, u: np.ndarray) -> Cannula:
        """The robot at fit coordinates u: the nominal tubes with the held and fitted values, the known loads."""
        return Cannula(self.nominal_tubes, self.mechanics, {**self.fixed, **dict(zip(self.names, self.values_from(u)))},
                       self.loads)

    def predictions(self, us: list[np.ndarray]) -> list[Prediction]:
        """Predictions at relative parameter values u, the missing ones in one batch."""
        found, missing = {}, {}
        for u in us:
            key = np.asarray(u, dtype=float).tobytes()
            if key in found or key in missing:
                continue
            known = self.cache.get(key)
            if known is None and self.shared is not None:
                known = self.shared.get(self._shared_key(u))
                self.evaluations += known is not None
            if known is not None:
                found[key] = known
            else:
                missing[key] = u
        if missing:
            instances = [self.instance(u) for u in missing.values()]
            for (key, u), prediction in zip(missing.items(), predict_many(instances, self.mechanics, self.data, rod=self.rod)):
                found[key] = prediction
                if self.shared is not None:
                    self.shared[self._shared_key(u)] = prediction
            self.evaluations += len(missing)
        for key, prediction in found.items():
            self.cache[key] = prediction
        return [found[np.asarray(u, dtype=float).tobytes()] for u in us]

    def _shared_key(self, u: np.ndarray) -> tuple:
        """What a prediction depends on besides the data: the mechanics and every parameter's value."""
        values = {**self.fixed, **dict(zip(self.names, self.values_from(u)))}
        return (self.mechanics, self.rod, tuple(sorted((name, float(v)) for name, v in values.items())))

    def near_prediction(self, near: Prediction, u: np.ndarray) -> Prediction:
        """The rod model at relative values u a finite-difference step from ``near``'s: each measured waypoint
        by Newton from ``near``'s solution (the branch ``near`` is on, no continuation: a quarter of the solves;
        ``_predict_rod_near``), or along the whole path where that fails."""
        instance = self.instance(u)
        rho, alpha = _path_joints(instance, self.data)
        prediction = None if near.rod_x is None else _predict_rod_near(instance, self.data, rho, alpha, self.mechanics, near,
                                                                       self.fragile)
        return prediction if prediction is not None else self.predictions([u])[0]

    def trial_prediction(self, u: np.ndarray) -> Prediction:
        """The prediction at u the fit steps with: the whole path (``predictions``), or while ``trials_near``
        and a solved point lies within ``NEAR_TRIAL_STEP`` of u (``NEAR_LOAD_TRIAL_STEP`` in a load's
        coordinates: gravity and tip-load fits on 26, 60 and 100 configurations end at the values they reach with
        every long load step on the whole path, at 0.7 times the CPU), Newton at each measured waypoint from the
        nearest (a continuation in the parameters at a tenth of a path's solves; the fit's end is then checked
        against the path, ``off_path``). A longer step can land on another branch, tens of mm away: the path.
        Longer steps are not continued in the parameters: such trial predictions can lead a fit to another
        optimum than the path's."""
        if not (self.trials_near and self.solved_one_by_one):
            return self.predictions([u])[0]
        u = np.asarray(u, dtype=float)
        key = u.tobytes()
        if key in self.cache:
            return self.cache[key]
        if key not in self.near_cache:
            solved = [(np.frombuffer(k), prediction) for k, prediction in self.cache.items()]
            solved += list(self.near_cache.values())
            reach = np.array([NEAR_LOAD_TRIAL_STEP if name in LOAD_PARAMETERS else NEAR_TRIAL_STEP for name in self.names])
            distance, nearest = min(((float(np.max(np.abs(v - u) / reach)), prediction) for v, prediction in solved),
                                    key=lambda item: item[0])
            if distance > 1.0:
                return self.predictions([u])[0]
            self.near_cache[key] = (u, self.near_prediction(nearest, u))
        return self.near_cache[key][1]

    def off_path(self, u: np.ndarray) -> np.ndarray:
        """The measured waypoints where the fit did not see the whole path's prediction at u (none where it was
        the path's, or where the trial prediction there agrees with the path: the same branch)."""
        trial = self.near_cache.get(np.asarray(u, dtype=float).tobytes())
        if trial is None:
            return np.zeros(0, dtype=int)
        path = self.predictions([u])[0]
        with np.errstate(invalid="ignore"):
            agree = (np.all(np.abs(trial[1].p_base - path.p_base) <= BRANCH_AGREEMENT_MM, axis=1)
                     & np.all(np.abs(trial[1].R_base - path.R_base) <= BRANCH_AGREEMENT_RAD, axis=(1, 2)))
        return np.unique(self.data.point_waypoint[~agree])

    def split(self, x: np.ndarray) -> tuple[np.ndarray, Nuisance]:
        return x[:self.P], self.layout.unpack(x[self.P:], self.held)

    def x_from(self, u: np.ndarray, nuisance: Nuisance) -> np.ndarray:
        return np.concatenate([u, self.layout.pack(nuisance)])

    def blocks(self, x: np.ndarray) -> np.ndarray:
        u, nuisance = self.split(x)
        prediction = self.trial_prediction(u)
        return _finite_blocks(self.observation.blocks(prediction.p_base, prediction.R_base, nuisance))

    def blocks_and_jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised residual blocks (B, 3) and their derivative (B, 3, X), by finite differences.

        Where the robot snaps, the objective jumps: a one-sided difference
        whose step crosses a snap gives a derivative of the jump over the step
        (1e6 times too large), which stalls the fit at the snap. With the eq. (3)
        batch both sides are computed; where they agree (within half their
        size) a block gets the central difference, where they do not it gets
        the smaller one, the side without the jump. The rod model, solved one
        robot at a time, uses forward differences between solutions at each
        measured waypoint taken from the path's own (one chord step with its
        shooting Jacobian, ``_predict_rod_columns``; Newton, ``near_prediction``,
        where that does not apply): on the branch the robot is on, so a step
        cannot cross a snap, at a fraction of the solves a whole path takes.
        """
        u, nuisance = self.split(x)
        steps = _RELATIVE_STEP * np.maximum(1.0, np.abs(u))
        both_sides = not self.solved_one_by_one
        shifted = [u + steps[k] * np.eye(self.P)[k] for k in range(self.P)]
        if both_sides:
            shifted += [u - steps[k] * np.eye(self.P)[k] for k in range(self.P)]
            predictions = self.predictions([u] + shifted)
        else:
            base = self.trial_prediction(u)
            # both sides of each difference taken by the same step from the solution: the path's own is
            # converged only to the shooting tolerance, which a step of 1e-6 would see
            columns = None if base.rod_x is None else _predict_rod_columns(
                [self.instance(v) for v in [u] + shifted], self.data, self.mechanics, base)
            if columns is None:
                columns = [self.near_prediction(base, v) for v in [u] + shifted]
            polished, predictions = columns[0], [base] + columns[1:]
        base = predictions[0]
        r = self.observation.blocks(base.p_base, base.R_base, nuisance)
        J = np.empty(r.shape + (self.size,))
        reference = r if both_sides else self.observation.blocks(polished.p_base, polished.R_base, nuisance)
        for k in range(self.P):
            ahead = predictions[k + 1]
            forward = (self.observation.blocks(ahead.p_base, ahead.R_base, nuisance) - reference) / steps[k]
            if both_sides:
                behind = predictions[self.P + k + 1]
                backward = (r - self.observation.blocks(behind.p_base, behind.R_base, nuisance)) / steps[k]
                J[:, :, k] = _jump_free_difference(forward, backward)
            else:
                J[:, :, k] = forward
        v = x[self.P:]
        for k in range(self.layout.size):
            h = _NUISANCE_STEP
            nudged = self.layout.unpack(v + h * np.eye(len(v))[k], self.held)
            J[:, :, self.P + k] = (self.observation.blocks(base.p_base, base.R_base, nudged) - r) / h
        if self.progress is not None:
            self.iterations += 1
            fitted = _finite_blocks(r)[self.block_fit]
            self.progress(f"iteration {self.iterations}: RMS residual {np.sqrt(np.mean(np.sum(fitted ** 2, axis=1))):.4g} "
                          f"noise levels, {self.evaluations} model solves")
        # a model solve that failed (NaN) is a very bad fit, not a crash: the optimiser steps back from it
        return _finite_blocks(r), np.nan_to_num(J, nan=0.0, posinf=0.0, neginf=0.0)

    def registered(self, prediction: Prediction, frame_mode: str, bound_about: tuple[Frame, ...] | None = None,
                   rotation_bound_rad: float = PAPER_ROTATION_BOUND_RAD) -> Nuisance:
        """Each session's frame registered to a prediction (identity ``as-measured``), the tool at zero."""
        if frame_mode == "as-measured":
            return Nuisance(self.held.frames, NO_TOOL)
        fit = self.block_fit[:len(self.data.markers)]
        frames = []
        for s, name in enumerate(self.data.sessions):
            mine = fit & (self.data.point_session == s) & np.all(np.isfinite(prediction.p_base), axis=1)
            if mine.sum() < 3:  # the model failed at this start: nothing to register to
                frames.append(self.held.frames[s] if bound_about is None else bound_about[s])
                continue
            frame = register_points(prediction.p_base[mine], self.data.position_mm[mine])
            if bound_about is not None:
                frame = _bounded_frame(frame, bound_about[s], rotation_bound_rad)
            frames.append(frame)
        return Nuisance(tuple(frames), NO_TOOL)


@one_blas_thread
def calibrate(
    design: Design,
    data: MeasurementSet,
    mechanics: str,
    parameter_names: list[str] | None = None,
    loss: str = "distance",
    noise_mm: float | None = None,
    rotation_bound_rad: float = PAPER_ROTATION_BOUND_RAD,
    hold_frame: bool = False,
    start_values: dict[str, float] | None = None,
    local_fits: int = 2,
    loads: Loads = NO_LOADS,
    grid: bool = True,
    fit_mask: np.ndarray | None = None,
    max_nfev: int = 60,
    fixed_values: dict[str, float] | None = None,
    noise_deg: float | None = None,
    frame_mode: str = "fit",
    start_nuisance: Nuisance | None = None,
    extra_starts: list[dict[str, float]] | None = None,
    prediction_cache: dict | None = None,
    progress=None,
) -> CalibrationResult:
    """Fit the model parameters and the measurement frames to measured points and poses (Sec. VI-D).

    ``parameter_names`` default to the model's own (b1, b2 for the two-tube
    transmission model; B for the rigid one). ``noise_mm`` is the position
    noise of rows without ``sigma_mm`` (module ``observation``) and the robust
    loss's scale; ``noise_deg`` the orientation noise. ``start_values``
    override the nominal starting values. The best ``local_fits`` points of a
    start grid (``start_grid``) are refined by bounded least squares (scipy's
    trust-region reflective), keeping the best; without ``grid`` the fit
    starts from ``start_values`` alone. ``loads`` are the robot's known loads
    (gravity parameters replace their gravity). ``fit_mask`` (M,) selects the
    points the fit sees (cross-validation); the errors are reported on every
    point. ``fixed_values`` are parameters of the model held at those values
    (not fitted). ``frame_mode``: see the module docstring; ``hold_frame``
    keeps the registered frames. ``start_nuisance`` (frames per session and
    tool) replaces the registration as the start, e.g. a previous fit's;
    ``extra_starts`` are further parameter values to start from (the best
    start is refined), e.g. the nominal value of a parameter whose null
    value sits on a plateau of the objective. ``prediction_cache`` (a dict
    the caller keeps) shares model solves between fits of the same data and
    loads, such as a candidate's fit and its cross-validation refits.
    ``progress(text)`` hears of every iteration (each Jacobian) with the cost reached.
    """
    if loss not in LOSSES:
        raise ValueError(f"unknown loss {loss!r}; expected one of {LOSSES}")
    if frame_mode not in FRAME_MODES:
        raise ValueError(f"unknown frame mode {frame_mode!r}; expected one of {FRAME_MODES}")
    problem = calibration_problem(design, data, mechanics, parameter_names, noise_mm, noise_deg, frame_mode, hold_frame,
                                  start_values, loads, fit_mask, fixed_values)
    if prediction_cache is None and problem.observation.oriented.any() and noise_deg is None:
        # the positions-only fit and the joint fit solve the same robots
        prediction_cache = PredictionCache(len(data.markers), minimum=2 * problem.P + 3)
    problem.shared = prediction_cache
    problem.progress = progress
    prediction_before = problem.predictions([np.ones(problem.P)])[0]
    if start_nuisance is None or frame_mode == "as-measured":
        start_nuisance = problem.registered(prediction_before, frame_mode)
    elif len(start_nuisance.frames) != len(data.sessions):
        raise ValueError(f"{len(start_nuisance.frames)} start frames for {len(data.sessions)} sessions")
    problem.held = start_nuisance
    bounds = _bounds(problem, start_nuisance, rotation_bound_rad)
    weighting = None
    if problem.observation.oriented.any() and noise_deg is None:
        # the orientations' weight is estimated: first the fit of positions alone, then the joint fit reweighted
        positions_only = calibrate(design, dataclasses.replace(data, quaternion=np.full_like(data.quaternion, np.nan)),
                                   mechanics, parameter_names, loss, noise_mm, rotation_bound_rad, hold_frame, start_values,
                                   local_fits, loads, grid, fit_mask, max_nfev, fixed_values, None, frame_mode,
                                   Nuisance(start_nuisance.frames, Tool(start_nuisance.tool.offset_mm, np.zeros(3))),
                                   extra_starts, prediction_cache,
                                   None if progress is None else lambda text: progress(f"positions alone: {text}"))
        weighting = _estimated_orientation_weight(problem, bounds, positions_only, loss, max_nfev)
        solution = weighting.solution
        prefix_stages = positions_only.prefix_stages  # the joint fit starts where the positions-only fit ended
    else:
        # a long path is first fitted on its prefix, starts and all (they take most of a fit's solves, and a
        # prefix predicts as the whole path does), then on every point from there
        waypoints = _prefix_waypoints(problem, PREFIX_CONFIGURATIONS) if grid else None
        prefix_stages = ()
        if waypoints is None:
            starts = _starts(problem, bounds, start_nuisance, frame_mode, rotation_bound_rad, loss, grid, extra_starts,
                             progress)
            solution = _solve(problem, bounds, starts, loss, local_fits, max_nfev)
        else:
            keep = data.point_waypoint < waypoints
            seed = calibrate(design, data.path_prefix(waypoints), mechanics, parameter_names, loss, noise_mm,
                             rotation_bound_rad, hold_frame, start_values, local_fits, loads, grid,
                             None if fit_mask is None else np.asarray(fit_mask)[keep], max_nfev, fixed_values, noise_deg,
                             frame_mode, start_nuisance, extra_starts, None,
                             None if progress is None else lambda text: progress(f"on the path's prefix: {text}"))
            u = np.clip(_u_from_values(problem.names, problem.start, seed.values), bounds.lower[:problem.P],
                        bounds.upper[:problem.P])
            solution = _solve(problem, bounds, [(0.0, problem.x_from(u, seed.nuisance))], loss, 1, max_nfev)
            prefix_stages = seed.prefix_stages + (seed.data.configuration_count,)
    return _result(design, problem, solution, bounds, prediction_before, start_nuisance, loss, frame_mode, hold_frame,
                   noise_deg, weighting, prefix_stages)


ORIENTATION_REWEIGHTS = 8  # refits at most while the orientations' weight settles
ORIENTATION_WEIGHT_SETTLED = 0.05  # relative change of the orientation sigma that ends the reweighting
ORIENTATION_FLOOR_DEG = 0.01  # the least orientation sigma when no repeats say how well the tracker resolves


@dataclass(frozen=True)
class OrientationWeighting:
    """How measured orientations were weighed against positions (``_estimated_orientation_weight``)."""

    sigma_deg: float  # the orientation noise per axis the fit used, beside the positions' stated noise
    floor_deg: float  # the least it could be: the tracker's repeatability, from repeated frames
    floor_source: str
    position_scatter_mm: float  # what the residuals show: per coordinate (variance components, typical sigma_mm)
    orientation_scatter_deg: float  # and per axis
    iterations: int
    positions_only: "CalibrationResult"  # the fit of the positions alone, beside the joint fit
    solution: object = field(repr=False)


def variance_components(blocks: np.ndarray, J_blocks: np.ndarray, is_orientation: np.ndarray) -> tuple[float, float]:
    """Variance factors of the position and orientation blocks of a fit (Foerstner's estimate): each group's sum
    of squared normalised residuals over its redundancy, its count less its rows' share of the fitted
    coordinates (the leverages, diag of J (J^T J)^+ J^T). 1 means a group's residuals are as large as its
    stated noise; blocks (B, 3), J_blocks (B, 3, X), is_orientation (B,)."""
    r = blocks.reshape(-1)
    J = J_blocks.reshape(len(r), -1)
    leverage = np.einsum("ij,ji->i", J, np.linalg.pinv(J.T @ J) @ J.T) if J.shape[1] else np.zeros(len(r))
    rows = np.repeat(np.asarray(is_orientation, dtype=bool), 3)
    out = []
    for group in (~rows, rows):
        redundancy = max(float(group.sum() - leverage[group].sum()), 1.0)
        out.append(float(np.sum(r[group] ** 2)) / redundancy)
    return out[0], out[1]


def _estimated_orientation_weight(problem: CalibrationProblem, bounds: _Bounds, positions_only: CalibrationResult,
                                  loss: str, max_nfev: int) -> OrientationWeighting:
    """The joint fit of positions and orientations with the orientations' weight estimated from the residuals.

    Repeated frames measure the tracker's jitter, not how well any model fits: weighed by it, orientations can
    outweigh the positions where the model errs. So each block's scatter is estimated from its residuals
    (variance components: a block's variance factor times its stated noise), never below what the repeats
    show for it (the floor), and orientations are weighed at their scatter in the units of the positions'
    (sigma_deg = orientation scatter x stated position noise / position scatter), refitting from the last
    solution until that settles. It starts at the errors left by the fit of positions alone, whose solution
    is the joint fit's first start."""
    from .observation import noise_from_repeats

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

    problem.observation = dataclasses.replace(observation, noise_deg=1.0)
    blocks = problem.blocks(start)[problem.block_fit]
    sigma, _, _ = weight(np.mean(blocks[~is_orientation] ** 2), np.mean(blocks[is_orientation] ** 2), 1.0)
    solution = None
    for iterations in range(1, ORIENTATION_REWEIGHTS + 1):
        problem.observation = dataclasses.replace(observation, noise_deg=sigma)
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


def calibration_problem(design: Design, data: MeasurementSet, mechanics: str, parameter_names: list[str] | None = None,
                        noise_mm: float | None = None, noise_deg: float | None = None, frame_mode: str = "fit",
                        hold_frame: bool = False, start_values: dict[str, float] | None = None, loads: Loads = NO_LOADS,
                        fit_mask: np.ndarray | None = None, fixed_values: dict[str, float] | None = None) -> CalibrationProblem:
    """The residuals and Jacobian of a fit (``calibrate``'s arguments), its start at the nominal parameter values."""
    nominal_tubes = design.robot.nominal
    n = nominal_tubes.n
    names = list(parameter_names) if parameter_names is not None else default_parameters(n, mechanics)
    if frame_mode == "registered":
        names = []
    check_parameter_names(names, n)
    start = nominal_values(nominal_tubes, names)
    start.update({k: v for k, v in (start_values or {}).items() if k in start})
    if "curved_torsion_scale" in names and mechanics != "distributed":
        raise ValueError("curved_torsion_scale is a parameter of the distributed model; use --model distributed")
    fit = np.ones(len(data.markers), dtype=bool) if fit_mask is None else np.asarray(fit_mask, dtype=bool)
    observation = observation_of(data, noise_mm, noise_deg)
    oriented_tool = bool(np.any(observation.oriented & observation.tool))
    layout = NuisanceLayout(data.sessions, fit_frames=frame_mode != "as-measured" and not hold_frame,
                            tool_offset=data.has_tool, tool_rotation=oriented_tool)
    if frame_mode != "as-measured":
        for s, session in enumerate(data.sessions):
            count = int(np.sum(fit & (data.point_session == s)))
            if count < 3:
                where = f"session {session!r}" if session else "the data"
                raise ValueError(f"{where} has {count} measured point(s); registering a measurement frame needs at least 3 "
                                 f"(or use --frame as-measured for data already in the base frame)")
    start_array = np.array([start[k] for k in names])
    return CalibrationProblem(nominal_tubes, data, mechanics, names, start_array, loads, dict(fixed_values or {}),
                              observation, layout, fit)


@dataclass(frozen=True)
class _Bounds:
    lower: np.ndarray
    upper: np.ndarray
    scale: np.ndarray  # typical step of each coordinate


def _bounds(problem: CalibrationProblem, start_nuisance: Nuisance, rotation_bound_rad: float) -> _Bounds:
    relative_lower, relative_upper = _parameter_bounds(problem.names, problem.start)
    nuisance_lower, nuisance_upper = problem.layout.bounds(start_nuisance, rotation_bound_rad)
    return _Bounds(np.concatenate([relative_lower, nuisance_lower]), np.concatenate([relative_upper, nuisance_upper]),
                   np.concatenate([np.ones(problem.P), problem.layout.x_scale()]))


def _starts(problem: CalibrationProblem, bounds: _Bounds, start_nuisance: Nuisance, frame_mode: str,
            rotation_bound_rad: float, loss: str, grid: bool, extra_starts, progress=None) -> list[tuple[float, np.ndarray]]:
    """Starting points (loss, x), best first: each grid point with the frames registered to its own prediction,
    and any extra starts with the start's own frames (a start that moves a few parameters is judged on its merit).
    ``progress(text)`` hears of each batch of starts before it is solved."""
    P = problem.P
    factors = start_grid(P) if grid else np.ones((1, P))

    def judged(us):
        if progress is not None:
            progress(f"judging {len(us)} starts on {problem.data.configuration_count} configurations")
        out = []
        for u, prediction in zip(us, problem.predictions(list(us))):
            nuisance = start_nuisance if not problem.layout.fit_frames else problem.registered(
                prediction, frame_mode, start_nuisance.frames, rotation_bound_rad)
            blocks = _finite_blocks(problem.observation.blocks(prediction.p_base, prediction.R_base, nuisance))[problem.block_fit]
            out.append((_loss_value(blocks, loss), problem.x_from(u, nuisance)))
        return out

    candidates = judged(factors)
    if grid and {"b1_per_m", "b2"} <= set(problem.names):
        candidates += judged(_beta_windows(problem, judged))
    elif grid and problem.nominal_tubes.n >= 2 and all(
            f"torsion{i}_scale" in problem.names for i in range(1, problem.nominal_tubes.n + 1)):
        candidates += judged(_torsion_windows(problem, judged))
    if extra_starts:
        us = [np.ones(P)] + [_u_from_values(problem.names, problem.start, extra) for extra in extra_starts]
        for u, prediction in zip(us, problem.predictions(us)):
            blocks = _finite_blocks(problem.observation.blocks(prediction.p_base, prediction.R_base, start_nuisance))[problem.block_fit]
            candidates.append((_loss_value(blocks, loss), problem.x_from(np.clip(u, bounds.lower[:P], bounds.upper[:P]), start_nuisance)))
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


NEAR_TRIAL_STEP = 0.1  # fit coordinates (relative change, typical sizes, decades) a trial solves near a solved point
NEAR_LOAD_TRIAL_STEP = 20.0  # typical sizes of a load (1 m/s^2, 0.01 N): the rod bends in proportion to it
FRAGILE_RETRIES = 2  # fits again with trials near solved points, each time with the waypoints they missed
BRANCH_AGREEMENT_MM = 1e-4  # a trial prediction on the path's branch agrees with it to the Newton tolerance
BRANCH_AGREEMENT_RAD = 1e-6


def _local_fit(problem: CalibrationProblem, bounds: _Bounds, x0: np.ndarray, loss: str, **tolerances):
    """Bounded least squares from x0 (``_least_squares``). The rod model first steps between Newton solves at
    the measured waypoints (``CalibrationProblem.trial_prediction``); its end must be the whole path's
    prediction. Where it is not (the parameters moved a snap past a waypoint, and the steps reached parameters
    on a branch the path leaves), that attempt is dropped and the fit runs again from x0, the waypoints it
    missed reached along the path in every trial (``fragile``; ``FRAGILE_RETRIES`` times), and at last with
    every trial on the whole path: the result is always a fit of the path model."""
    if not problem.solved_one_by_one or problem.size == 0:
        return _least_squares(problem, bounds, x0, loss, **tolerances)
    problem.trials_near = True
    try:
        for _ in range(FRAGILE_RETRIES + 1):
            fit = _least_squares(problem, bounds, x0, loss, **tolerances)
            off_path = problem.off_path(fit.x[:problem.P])
            if off_path.size == 0:
                return fit
            # solved on branches the path left: no start for later trials; the waypoints where Newton left it
            # are continued along the path from now on
            problem.near_cache.clear()
            problem.fragile = np.union1d(problem.fragile, off_path)
    finally:
        problem.trials_near = False
    return _least_squares(problem, bounds, x0, loss, **tolerances)


def _least_squares(problem: CalibrationProblem, bounds: _Bounds, x0: np.ndarray, loss: str, **tolerances):
    """Bounded least squares (scipy's trust-region reflective) from x0 on the points the fit sees."""
    if problem.size == 0:
        return optimize.OptimizeResult(x=x0, cost=0.0, success=True, message="nothing to fit", active_mask=np.zeros(0))
    f_scale = {"distance": DISTANCE_LOSS_SCALE, "robust": 1.0}
    return optimize.least_squares(
        lambda x: _loss_residuals(problem.blocks(x)[problem.block_fit], loss),
        np.clip(x0, bounds.lower, bounds.upper),
        jac=lambda x: _loss_jacobian(*(a[problem.block_fit] for a in problem.blocks_and_jacobian(x)), loss),
        bounds=(bounds.lower, bounds.upper), method="trf", x_scale=bounds.scale,
        loss="linear" if loss == "least_squares" else "soft_l1",
        **({} if loss == "least_squares" else {"f_scale": f_scale[loss]}), **tolerances,
    )


def _solve(problem: CalibrationProblem, bounds: _Bounds, starts, loss: str, local_fits: int, max_nfev: int):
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


def _result(design: Design, problem: CalibrationProblem, solution, bounds: _Bounds, prediction_before: Prediction, start_nuisance: Nuisance,
            loss: str, frame_mode: str, hold_frame: bool, noise_deg: float | None,
            weighting: "OrientationWeighting | None" = None, prefix_stages: tuple[int, ...] = ()) -> CalibrationResult:
    """The fit's values, intervals, errors and warnings at the solution; ``prefix_stages``: the measured
    configurations of each path prefix fitted first, if any."""
    data, observation, layout, names, P = problem.data, problem.observation, problem.layout, problem.names, problem.P
    u, nuisance = problem.split(solution.x)
    values = problem.values_from(u)
    prediction = problem.predictions([u])[0]
    blocks, J_blocks = problem.blocks_and_jacobian(solution.x)
    before = error_summary(data, *_seen(observation, prediction_before, start_nuisance))
    after = error_summary(data, *_seen(observation, prediction, nuisance))

    covariance, singular_values, dof = _uncertainty(problem, u, blocks, J_blocks)
    std = np.sqrt(np.clip(np.diag(covariance), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        correlations = covariance / np.outer(std, std)
    # a parameter whose effect the nuisance (frames, tool) can mimic exactly has no interval, not a zero-width one
    unidentified = _confounded_with_nuisance(J_blocks[problem.block_fit], P)
    std[:P][unidentified] = np.inf
    t95 = float(special.stdtrit(dof, 0.975))  # Student's t quantile (scipy.stats.t.ppf, without loading scipy.stats)
    expected = expected_ranges(design, names)
    fitted = [
        FittedParameter(name, float(problem.start[k]), float(values[k]), float(std[k]),
                        float(values[k] - t95 * std[k]), float(values[k] + t95 * std[k]),
                        *expected.get(name, (None, None)))
        for k, name in enumerate(names)
    ]
    tool = []
    for k, name in enumerate(layout.names[:layout.tool_size]):
        factor = 1.0 if name.endswith("_mm") else np.degrees(1.0)
        label = name if name.endswith("_mm") else name.replace("_rad", "_deg")
        value, sd = solution.x[P + k] * factor, std[P + k] * factor
        tool.append(FittedParameter(label, 0.0, float(value), float(sd), float(value - t95 * sd), float(value + t95 * sd)))
    column_names = names + layout.names
    at_bounds = [column_names[k] for k in np.flatnonzero(np.asarray(solution.active_mask) != 0)
                 if not (column_names[k] in LOG_PARAMETERS and np.isclose(values[k], null_value(column_names[k], 1.0)))]
    warnings = [f"{name} ended at its bound; the fit may want to go further" for name in at_bounds]
    warnings += _worse_than_start(before, after)
    if weighting is not None:
        alone = weighting.positions_only.after.mean_mm
        if after.mean_mm > POSITIONS_ONLY_AGREEMENT * alone:
            warnings.append(f"with orientations the mean position error is {after.mean_mm:.3g} mm, against {alone:.3g} mm "
                            f"from the positions alone: the model cannot match both; compare the two fits")
    return CalibrationResult(
        mechanics=problem.mechanics, loss=loss, parameters=fitted,
        correlations=correlations[:P, :P], frames_start=start_nuisance.frames, frames=nuisance.frames,
        frame_mode=frame_mode, hold_frame=hold_frame,
        before=before, after=after, prediction_before=prediction_before, prediction=prediction,
        tubes=tubes_with_parameters(problem.nominal_tubes, {**problem.fixed, **dict(zip(names, values))}), data=data,
        observation=observation, fit_mask=problem.fit, tool=tool, block_residuals=blocks, block_jacobian=J_blocks,
        singular_values=singular_values, column_names=column_names,
        evaluations=problem.evaluations, converged=bool(solution.success), message=str(solution.message),
        warnings=warnings, at_bounds=[name for name in at_bounds if name in names], nuisance=nuisance,
        step_room=(bounds.lower - solution.x, bounds.upper - solution.x), coordinates=np.array(solution.x),
        orientation_weighting=weighting, prefix_stages=prefix_stages,
    )


POSITIONS_ONLY_AGREEMENT = 1.15  # a joint fit's position error beyond this factor of the positions-only fit's is reported


def _worse_than_start(before: ErrorSummary, after: ErrorSummary) -> list[str]:
    """Warnings for each kind of error the fit left above where it started."""
    out = []
    if after.mean_mm > before.mean_mm * (1.0 + 1e-9):
        out.append(f"the mean position error rose from {before.mean_mm:.3g} mm to {after.mean_mm:.3g} mm in the fit")
    if before.mean_deg is not None and after.mean_deg is not None and after.mean_deg > before.mean_deg * (1.0 + 1e-9):
        out.append(f"the mean orientation error rose from {before.mean_deg:.3g} deg to {after.mean_deg:.3g} deg in the fit")
    return out


CONFOUNDED_RATIO = 1e-6  # what is left of a parameter's effect once the nuisance has absorbed all it can


def _confounded_with_nuisance(J_blocks: np.ndarray, P: int) -> np.ndarray:
    """(P,) whether each model column lies in the span of the nuisance columns (or is zero)."""
    if P == 0:
        return np.zeros(0, dtype=bool)
    J = J_blocks.reshape(-1, J_blocks.shape[-1])
    model, nuisance = J[:, :P], J[:, P:]
    size = np.linalg.norm(model, axis=0)
    if nuisance.shape[1]:
        model = model - nuisance @ np.linalg.lstsq(nuisance, model, rcond=None)[0]
    return np.linalg.norm(model, axis=0) <= CONFOUNDED_RATIO * np.maximum(size, 1e-300)


FAILED_SOLVE_RESIDUAL = 1e3  # noise levels: the residual of a point whose model solve failed


def _jump_free_difference(forward: np.ndarray, backward: np.ndarray) -> np.ndarray:
    """Per block (B, 3): the central difference where the one-sided ones agree, else the smaller of them.

    >>> forward, backward = np.array([[1.0, 0, 0], [5e5, 0, 0]]), np.array([[1.2, 0, 0], [0.8, 0, 0]])
    >>> _jump_free_difference(forward, backward)[:, 0].tolist()   # the second block's forward step crossed a jump
    [1.1, 0.8]
    """
    size_f, size_b = np.linalg.norm(forward, axis=-1), np.linalg.norm(backward, axis=-1)
    agree = np.linalg.norm(forward - backward, axis=-1) <= 0.5 * np.maximum(size_f, size_b)
    smaller = np.where((size_f <= size_b)[..., None], forward, backward)
    return np.where(agree[..., None], 0.5 * (forward + backward), smaller)


def _finite_blocks(blocks: np.ndarray) -> np.ndarray:
    return np.nan_to_num(blocks, nan=FAILED_SOLVE_RESIDUAL, posinf=FAILED_SOLVE_RESIDUAL, neginf=-FAILED_SOLVE_RESIDUAL)


def _seen(observation: Observation, prediction: Prediction, nuisance: Nuisance):
    """(positions, rotations, measured rotations) for ``error_summary``."""
    p, R = observation.seen(prediction.p_base, prediction.R_base, nuisance)
    return p, R, observation.R_obs


def _uncertainty(problem: CalibrationProblem, u: np.ndarray, blocks: np.ndarray, J_blocks: np.ndarray):
    """Gauss-Newton covariance of (parameter values, nuisance), singular values, degrees of freedom."""
    P, X = problem.P, problem.size
    if X == 0:
        return np.zeros((0, 0)), np.zeros(0), max(int(problem.block_fit.sum()) * 3, 1)
    J = J_blocks[problem.block_fit].reshape(-1, X)
    dof = max(J.shape[0] - X, 1)
    s2 = float(np.sum(blocks[problem.block_fit] ** 2) / dof)
    # d value / d u, to carry the covariance from the fit's coordinates to the parameters
    D = np.eye(X)
    for k in range(P):
        h = 1e-7
        D[:P, k] = (problem.values_from(u + h * np.eye(P)[k]) - problem.values_from(u)) / h
    J_value = J @ np.linalg.inv(D)
    # model columns per relative change of each parameter, nuisance columns per rad and mm
    typical = np.array([additive_scale(k) if is_additive(k) else abs(v) for k, v in zip(problem.names, problem.values_from(u))])
    singular_values = np.linalg.svd(J_value * np.concatenate([typical, np.ones(X - P)]), compute_uv=False) if X else np.zeros(0)
    covariance = s2 * np.linalg.pinv(J_value.T @ J_value) if X else np.zeros((0, 0))
    return covariance, singular_values, dof


def _fit_coordinates(names: list[str], start: np.ndarray):
    """values(u): the parameters at the fit's relative coordinates u (u = 1 at the start).

    Mostly value = u * start; an additive parameter (offsets, gravity) moves
    by one typical size per unit of u instead, and a parameter of
    ``LOG_PARAMETERS`` by a decade per unit (value = start 10^(u - 1)). When b1 and b2 are fitted together the fit moves
    beta = -b1 (1 + b2) and b2 instead: where the robot snaps depends on beta
    alone (eq. 11), so the jumps of the objective lie along constant beta and
    the fit can slide along b2 without meeting them.
    """
    additive = np.array([is_additive(k) for k in names], dtype=bool)
    logarithmic = np.array([k in LOG_PARAMETERS for k in names], dtype=bool)
    steps = np.array([additive_scale(k) if is_additive(k) else 0.0 for k in names])

    def plain(u):
        u = np.asarray(u, dtype=float)
        return np.where(additive, start + (u - 1.0) * steps,
                        np.where(logarithmic, start * 10.0 ** (np.where(logarithmic, u, 1.0) - 1.0), u * start))

    if not {"b1_per_m", "b2"} <= set(names):
        return plain
    i1, i2 = names.index("b1_per_m"), names.index("b2")
    beta0 = -start[i1] * (1.0 + start[i2])

    def values(u):
        v = plain(u)
        v[i1] = -(u[i1] * beta0) / (1.0 + v[i2])
        return v

    return values


def _parameter_bounds(names: list[str], start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on the fit's relative coordinates u: scales within factors ``_SCALE_BOUNDS`` of their start,
    additive parameters within 50 typical sizes, logarithmic ones within their stated values."""
    lower, upper = [], []
    for name, value in zip(names, start):
        info = parameter_info(name)
        if name in LOG_PARAMETERS:
            low, high = LOG_PARAMETERS[name]
            lower.append(1.0 + np.log10(low / value))
            upper.append(1.0 + np.log10(high / value))
        elif info.low is not None:  # a user effect's parameter: its own bounds, in typical sizes from the start
            lower.append(1.0 + (info.low - value) / info.typical_size)
            upper.append(1.0 + (info.high - value) / info.typical_size)
        elif is_additive(name):
            lower.append(1.0 - additive_bound(name))
            upper.append(1.0 + additive_bound(name))
        else:
            lower.append(_SCALE_BOUNDS[0])
            upper.append(_SCALE_BOUNDS[1])
    return np.array(lower), np.array(upper)


def _u_from_values(names: list[str], start: np.ndarray, values: dict[str, float]) -> np.ndarray:
    """The relative coordinates of parameter values (the inverse of ``_fit_coordinates``, names not coupled)."""
    u = np.ones(len(names))
    for k, name in enumerate(names):
        if name not in values:
            continue
        v = values[name]
        if is_additive(name):
            u[k] = 1.0 + (v - start[k]) / additive_scale(name)
        elif name in LOG_PARAMETERS:
            u[k] = 1.0 + np.log10(v / start[k])
        else:
            u[k] = v / start[k]
    return u


def _bounded_frame(frame: Frame, start: Frame, bound_rad: float) -> Frame:
    """A registered frame pulled inside the rotation bounds about the start."""
    w = np.clip(frame.rotation_vector, start.rotation_vector - bound_rad, start.rotation_vector + bound_rad)
    return Frame(w, frame.translation_mm)


def _loss_value(blocks: np.ndarray, loss: str) -> float:
    """The loss of normalised residual blocks (B, 3) (module docstring; the robust scale is one noise level)."""
    d = np.linalg.norm(blocks, axis=1)
    if loss == "distance":
        return float(d.sum())
    if loss == "least_squares":
        return float(np.sum(d**2))
    return float(np.sum(2 * (np.sqrt(1 + d**2) - 1)))


def _distances(e: np.ndarray) -> np.ndarray:
    return np.sqrt(np.sum(e**2, axis=1) + _DISTANCE_SMOOTHING**2)


def _loss_residuals(e: np.ndarray, loss: str) -> np.ndarray:
    """The residuals scipy's least_squares robustifies into the loss.

    The distance sum is soft_l1 on |e| at a scale far below any error:
    soft_l1 is 2 s^2 (sqrt(1 + (d/s)^2) - 1), which is 2 s d for d >> s; scipy
    reweights its Gauss-Newton steps for it, which converges where a plain
    square-root residual does not.
    """
    if loss == "least_squares":
        return e.ravel()
    return _distances(e)


def _loss_jacobian(e: np.ndarray, de: np.ndarray, loss: str) -> np.ndarray:
    """Chain rule from the blocks' Jacobian ``de`` (B, 3, X)."""
    if loss == "least_squares":
        return de.reshape(-1, de.shape[-1])
    d = _distances(e)
    return np.einsum("mi,mix->mx", e, de) / d[:, None]


def expected_ranges(design: Design, names: list[str]) -> dict[str, tuple[float, float]]:
    """The range each parameter's tolerances predict (eq. 13, as the tolerance command computes it)."""
    from .tolerance import propagate_linear, quantities_from_design

    out: dict[str, tuple[float, float]] = {}
    quantities = quantities_from_design(design)
    propagation = propagate_linear(quantities) if quantities is not None else None
    n = len(design.tubes)
    for name in names:
        if propagation is not None and name in ("b1_per_m", "b2", "B"):
            r = propagation.parameter(name)
            out[name] = (r.low, r.high)
        elif propagation is not None and parameter_info(name).kind == "torsion":
            r = propagation.parameter(f"c{parameter_info(name).tube + 1}_Nmm_per_rad")
            out[name] = (r.low / r.nominal, r.high / r.nominal)
        elif propagation is not None and name == "bending2_scale" and n > 2:
            r = propagation.parameter("B_12")
            out[name] = (r.nominal / r.high, r.nominal / r.low)
        elif parameter_info(name).kind == "curvature":
            tube = design.tubes[parameter_info(name).tube]
            section = next((s for s in tube.sections if s.curvature_per_mm != 0), None)
            if section is not None and section.tolerance.curvature_per_mm is not None:
                low, high = tolerance_interval(section.tolerance.curvature_per_mm, section.curvature_per_mm)
                out[name] = (low / section.curvature_per_mm, high / section.curvature_per_mm)
    return out


__all__ = [
    "LOSSES", "Frame", "register_points", "CalibrationProblem", "Tool", "Prediction", "predict_many", "ErrorSummary", "error_summary",
    "FittedParameter", "CalibrationResult", "calibrate", "check_parameter_names", "expected_ranges",
]
