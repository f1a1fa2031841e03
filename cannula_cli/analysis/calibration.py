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

Uncertainty: the Gauss-Newton covariance sigma^2 (J^T J)^-1 of the
coordinate residuals at the solution, sigma^2 from the residuals with
3M - P degrees of freedom, and Student-t 95 % intervals. It is exact for
least squares with Gaussian noise and a linearisation for the other losses.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, stats
from scipy.spatial.transform import Rotation

from ..core.cosserat import NO_LOADS, Loads, follow_rod_path, positions_at, rod_shape
from ..core.equilibrium import Snap, follow_paths
from ..core.forward import MECHANICS, uses_rod_model
from ..core.kinematics import marker_positions
from ..core.parameters import (
    additive_scale,
    available_parameters,
    default_parameters,
    is_additive,
    joints_with_parameters,
    loads_with_parameters,
    nominal_values,
    parameter_conflicts,
    parameter_label,
    tubes_with_parameters,
)
from ..core.tubes import TubeSet
from ..specs.design import Design, tolerance_interval
from ..specs.measurements import MeasurementSet

LOSSES = ("distance", "least_squares", "robust")
PAPER_ROTATION_BOUND_RAD = 0.349  # +-20 deg as a rotation vector, Sec. VI-D footnote 2
_DISTANCE_SMOOTHING_MM = 1e-3  # keeps |e| differentiable at e = 0
_RELATIVE_STEP = 1e-6
DISTANCE_LOSS_SCALE_MM = 0.01
_SCALE_BOUNDS = (0.02, 50.0)  # a fitted value stays within these factors of its start
# continuation step along measured paths: 5 deg gave tube angles equal to 1e-15 rad to the
# default 2 deg on the paper's protocol, snaps included (each snap is bisected anyway)
CONTINUATION_STEP_RAD = np.radians(5.0)
CONTINUATION_STEP_MM = 5.0
# the rod model's continuation: each step is a Newton solve with a fold test, so larger steps stay on
# the branch; 15 deg gave the same tube angles as 2 deg to 1e-9 rad on the paper's protocol
ROD_CONTINUATION_STEP_RAD = np.radians(15.0)
SNAP_RESOLUTION_RAD = 1e-2  # where a snap happens does not change the states measured after it


@dataclass(frozen=True)
class Frame:
    """Measurement frame: p_meas = R p_base + t; ``rotation_vector`` [rad], ``translation_mm``."""

    rotation_vector: np.ndarray
    translation_mm: np.ndarray

    @property
    def R(self) -> np.ndarray:
        return Rotation.from_rotvec(self.rotation_vector).as_matrix()

    def apply(self, p_base: np.ndarray) -> np.ndarray:
        return p_base @ self.R.T + self.translation_mm

    def to_base(self, p_meas: np.ndarray) -> np.ndarray:
        return (p_meas - self.translation_mm) @ self.R


def register_points(p_base: np.ndarray, p_meas: np.ndarray) -> Frame:
    """The rigid transform that best maps ``p_base`` onto ``p_meas`` (Arun's method), (M, 3) each.

    >>> rng = np.random.default_rng(0)
    >>> p = rng.normal(size=(10, 3))
    >>> true = Frame(np.array([0.1, -0.2, 0.3]), np.array([1.0, 2.0, 3.0]))
    >>> f = register_points(p, true.apply(p))
    >>> bool(np.allclose(f.rotation_vector, true.rotation_vector) and np.allclose(f.translation_mm, true.translation_mm))
    True
    """
    c_base, c_meas = p_base.mean(axis=0), p_meas.mean(axis=0)
    rotation, _ = Rotation.align_vectors(p_meas - c_meas, p_base - c_base)
    return Frame(rotation.as_rotvec(), c_meas - rotation.apply(c_base))


@dataclass(frozen=True)
class Prediction:
    """The model along a measured path: points (M, 3) [mm, base frame], tube angles (K, n) [rad]."""

    p_base: np.ndarray
    theta: np.ndarray
    stable: np.ndarray
    snaps: list[Snap]


@dataclass(frozen=True)
class ModelInstance:
    """One candidate robot: its tubes, its loads, and the joint values it really had along the path."""

    tubes: TubeSet
    loads: Loads = NO_LOADS
    rho_mm: np.ndarray | None = None  # (K, n); None: as measured
    alpha_rad: np.ndarray | None = None


def model_instance(nominal: TubeSet, data: MeasurementSet, values: dict[str, float], loads: Loads = NO_LOADS) -> ModelInstance:
    """The robot that parameter ``values`` describe, on the path of ``data``."""
    rho, alpha = joints_with_parameters(data.rho_mm, np.radians(data.alpha_deg), values)
    return ModelInstance(tubes_with_parameters(nominal, values), loads_with_parameters(loads, values), rho, alpha)


def predict_many(instances: list[ModelInstance], mechanics: str, data: MeasurementSet) -> list[Prediction]:
    """``predict`` for many candidate robots: the eq. (3) continuation runs them as one batch, the rod model one by one."""
    rho_paths = np.stack([data.rho_mm if m.rho_mm is None else m.rho_mm for m in instances], axis=1)
    alpha_paths = np.stack([np.radians(data.alpha_deg) if m.alpha_rad is None else m.alpha_rad for m in instances], axis=1)
    if mechanics not in MECHANICS:
        raise ValueError(f"unknown mechanics model {mechanics!r}; expected one of {MECHANICS}")
    if uses_rod_model(mechanics, NO_LOADS) or any(m.loads.any for m in instances):
        return [_predict_rod(m.tubes, data, rho_paths[:, j], alpha_paths[:, j], mechanics, m.loads)
                for j, m in enumerate(instances)]
    tube_sets = [m.tubes for m in instances]
    if mechanics == "rigid":
        theta, stable, snaps = alpha_paths, np.ones(alpha_paths.shape[:2], dtype=bool), []
    else:
        solution = follow_paths(tube_sets, rho_paths, alpha_paths, max_step_rad=CONTINUATION_STEP_RAD,
                                max_step_mm=CONTINUATION_STEP_MM, snap_resolution_rad=SNAP_RESOLUTION_RAD)
        theta, stable, snaps = solution.psi, solution.stable, solution.snaps
    w = data.point_waypoint
    tube = np.array([-1 if m.tube is None else m.tube for m in data.markers])
    s = np.array([np.nan if m.s_mm is None else m.s_mm for m in data.markers])
    out = []
    for j, tubes in enumerate(tube_sets):
        p = marker_positions(tubes, rho_paths[w, j], theta[w, j], tube, s)
        out.append(Prediction(p, theta[:, j], stable[:, j], [sn for sn in snaps if sn.path_index == j]))
    return out


def _predict_rod(tubes: TubeSet, data: MeasurementSet, rho: np.ndarray, alpha: np.ndarray, mechanics: str,
                 loads: Loads) -> Prediction:
    """The rod model along the measured path: markers from each configuration's backbone."""
    path = follow_rod_path(tubes, rho, alpha, mechanics, loads, max_step_rad=ROD_CONTINUATION_STEP_RAD,
                           max_step_mm=CONTINUATION_STEP_MM, snap_resolution_rad=SNAP_RESOLUTION_RAD)
    p = np.empty((len(data.markers), 3))
    for k in np.unique(data.point_waypoint):
        shape = rod_shape(path.problems[k], alpha[k], path.x[k], with_energy=False)
        mine = np.flatnonzero(data.point_waypoint == k)
        s = [shape.end_s[data.markers[j].tube] if data.markers[j].tube is not None else data.markers[j].s_mm for j in mine]
        p[mine] = positions_at(shape, s)
    return Prediction(p, path.psi, path.stable, path.snaps)


@dataclass(frozen=True)
class ErrorSummary:
    """Distances |p_meas - p| [mm] of every point, and their mean and max per marker."""

    distances_mm: np.ndarray
    residuals_mm: np.ndarray  # (M, 3) measured minus predicted, measurement frame
    per_marker: dict[str, tuple[float, float]]  # name -> (mean, max)

    @property
    def mean_tip_mm(self) -> float:
        return self.per_marker.get("tip", (float("nan"),))[0]

    @property
    def max_tip_mm(self) -> float:
        return self.per_marker.get("tip", (float("nan"), float("nan")))[1]

    @property
    def mean_mm(self) -> float:
        return float(np.mean(self.distances_mm))


def error_summary(data: MeasurementSet, predicted_meas: np.ndarray) -> ErrorSummary:
    residuals = data.position_mm - predicted_meas
    d = np.linalg.norm(residuals, axis=1)
    names = np.array([m.name for m in data.markers])
    per_marker = {name: (float(d[names == name].mean()), float(d[names == name].max())) for name in data.marker_names}
    return ErrorSummary(d, residuals, per_marker)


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
    frame_start: Frame
    frame: Frame
    hold_frame: bool
    before: ErrorSummary
    after: ErrorSummary
    prediction_before: Prediction
    prediction: Prediction
    tubes: TubeSet
    data: MeasurementSet
    singular_values: np.ndarray  # of d p / d (relative parameter change, rad, mm) [mm]
    column_names: list[str]
    evaluations: int
    converged: bool
    message: str
    warnings: list[str] = field(default_factory=list)
    fit_mask: np.ndarray | None = None  # (M,) the points the fit saw
    point_jacobian: np.ndarray | None = None  # (M, 3, X): d predicted point / d fit coordinates, at the solution

    @property
    def values(self) -> dict[str, float]:
        return {p.name: p.value for p in self.parameters}

    @property
    def rotation_moved_deg(self) -> float:
        delta = Rotation.from_rotvec(self.frame.rotation_vector) * Rotation.from_rotvec(self.frame_start.rotation_vector).inv()
        return float(np.degrees(delta.magnitude()))

    @property
    def origin_moved_mm(self) -> float:
        """How far the base-frame origin moved in the measurement frame."""
        return float(np.linalg.norm(self.frame.translation_mm - self.frame_start.translation_mm))


STRONG_CORRELATION = 0.95


def identifiability(result: "CalibrationResult") -> list[str]:
    """Plain words on which fitted parameters the data cannot tell apart (from their correlations)."""
    names = [p.name for p in result.parameters]
    lines = []
    if result.point_jacobian is not None and names:
        J = result.point_jacobian[result.fit_mask].reshape(-1, result.point_jacobian.shape[-1])[:, :len(names)]
        column = np.linalg.norm(J, axis=0)
        for name, size in zip(names, column):
            if size < 1e-9 * max(float(column.max()), 1e-300) or size == 0:
                lines.append(f"{parameter_label(name)} has no effect on the measured points under this model: it cannot be fitted")
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            r = result.correlations[i, j]
            if np.isfinite(r) and abs(r) >= STRONG_CORRELATION:
                lines.append(f"{parameter_label(names[i])} and {parameter_label(names[j])} are {r:+.2f} correlated on this data: "
                             "the data cannot separate them, only a combination of the two is measured")
    if result.point_jacobian is not None and len(names) > 1:
        # the least-constrained combination of the parameters (each column per typical size), frame marginalised
        J = result.point_jacobian[result.fit_mask].reshape(-1, result.point_jacobian.shape[-1])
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
        if p.std > 0.5 * abs(p.value) and p.value != 0:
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
    sobol = stats.qmc.Sobol(parameter_count, seed=seed).random(32)
    return np.vstack([np.ones(parameter_count), 2.0 ** (2.0 * sobol - 1.0)])


def calibrate(
    design: Design,
    data: MeasurementSet,
    mechanics: str,
    parameter_names: list[str] | None = None,
    loss: str = "distance",
    noise_mm: float = 1.0,
    rotation_bound_rad: float = PAPER_ROTATION_BOUND_RAD,
    hold_frame: bool = False,
    start_values: dict[str, float] | None = None,
    local_fits: int = 2,
    loads: Loads = NO_LOADS,
    grid: bool = True,
    fit_mask: np.ndarray | None = None,
    max_nfev: int = 60,
    fixed_values: dict[str, float] | None = None,
) -> CalibrationResult:
    """Fit the model parameters and the measurement frame to measured points (Sec. VI-D).

    ``parameter_names`` default to the model's own (b1, b2 for the two-tube
    transmission model; B for the rigid one). ``noise_mm`` is the robust
    loss's scale. ``start_values`` override the nominal starting values. The
    best ``local_fits`` points of a start grid (``start_grid``) are refined by
    bounded least squares (scipy's trust-region reflective), keeping the best;
    without ``grid`` the fit starts from ``start_values`` alone. ``loads`` are
    the robot's known loads (gravity parameters replace their gravity).
    ``fit_mask`` (M,) selects the points the fit sees (cross-validation); the
    errors are reported on every point. ``fixed_values`` are parameters of
    the model held at those values (not fitted).
    """
    if loss not in LOSSES:
        raise ValueError(f"unknown loss {loss!r}; expected one of {LOSSES}")
    nominal_tubes = design.to_core(calibrated=False)
    n = nominal_tubes.n
    names = list(parameter_names) if parameter_names is not None else default_parameters(n, mechanics)
    check_parameter_names(names, n)
    start = nominal_values(nominal_tubes, names)
    start.update({k: v for k, v in (start_values or {}).items() if k in start})
    if "curved_torsion_scale" in names and mechanics != "distributed":
        raise ValueError("curved_torsion_scale is a parameter of the distributed model; use --model distributed")
    fit = np.ones(len(data.markers), dtype=bool) if fit_mask is None else np.asarray(fit_mask, dtype=bool)
    start_array = np.array([start[k] for k in names])
    values_from = _fit_coordinates(names, start_array)
    P = len(names)
    frame_columns = 0 if hold_frame else 6
    column_names = names + ([] if hold_frame else ["w_x", "w_y", "w_z", "t_x", "t_y", "t_z"])

    cache: dict[bytes, Prediction] = {}

    fixed = dict(fixed_values or {})

    def instance(values: dict[str, float]) -> ModelInstance:
        return model_instance(nominal_tubes, data, {**fixed, **values}, loads)

    def evaluate(us: list[np.ndarray]) -> list[Prediction]:
        """Predictions at relative parameter values u (value = u * start), new ones in one batch."""
        missing = {}
        for u in us:
            key = np.asarray(u, dtype=float).tobytes()
            if key not in cache:
                missing[key] = u
        if missing:
            instances = [instance(dict(zip(names, values_from(u)))) for u in missing.values()]
            for key, prediction in zip(missing, predict_many(instances, mechanics, data)):
                cache[key] = prediction
        return [cache[np.asarray(u, dtype=float).tobytes()] for u in us]

    u_start = np.ones(P)
    prediction_before = evaluate([u_start])[0]
    frame_start = register_points(prediction_before.p_base[fit], data.position_mm[fit])
    before = error_summary(data, frame_start.apply(prediction_before.p_base))

    def split(x: np.ndarray) -> tuple[np.ndarray, Frame]:
        if hold_frame:
            return x[:P], frame_start
        return x[:P], Frame(x[P:P + 3], x[P + 3:P + 6])

    def points_and_jacobian(x: np.ndarray, with_jacobian: bool):
        """Predicted points in the measurement frame (M, 3) and d p / d x (M, 3, X)."""
        u, frame = split(x)
        steps = _RELATIVE_STEP * np.maximum(1.0, np.abs(u))
        us = [u] + ([u + steps[k] * np.eye(P)[k] for k in range(P)] if with_jacobian else [])
        predictions = evaluate(us)
        base = predictions[0].p_base
        p = frame.apply(base)
        if not with_jacobian:
            return p, None
        J = np.empty(p.shape + (P + frame_columns,))
        for k in range(P):
            J[:, :, k] = (frame.apply(predictions[k + 1].p_base) - p) / steps[k]
        if frame_columns:
            for k in range(3):
                w = frame.rotation_vector.copy()
                w[k] += 1e-7
                J[:, :, P + k] = (Frame(w, frame.translation_mm).apply(base) - p) / 1e-7
            J[:, :, P + 3:] = np.eye(3)[None]
        return p, J

    def local_fit(x0: np.ndarray, stage_loss: str, **tolerances):
        def residuals(x):
            return _loss_residuals(data.position_mm[fit] - points_and_jacobian(x, False)[0][fit], stage_loss)

        def jacobian(x):
            p, J = points_and_jacobian(x, True)
            return _loss_jacobian(data.position_mm[fit] - p[fit], -J[fit], stage_loss)

        return optimize.least_squares(
            residuals, np.clip(x0, lower, upper), jac=jacobian, bounds=(lower, upper), method="trf",
            x_scale=np.concatenate([np.ones(P)] + ([] if hold_frame else [np.full(3, 0.01), np.ones(3)])),
            **_scipy_loss(stage_loss, noise_mm), **tolerances,
        )

    def x_from(u: np.ndarray, frame: Frame) -> np.ndarray:
        return np.concatenate([u] + ([] if hold_frame else [frame.rotation_vector, frame.translation_mm]))

    relative_lower = np.array([-_SCALE_BOUNDS[1] if is_additive(k) else _SCALE_BOUNDS[0] for k in names])
    lower = x_from(relative_lower, Frame(frame_start.rotation_vector - rotation_bound_rad, np.full(3, -np.inf)))
    upper = x_from(np.full(P, _SCALE_BOUNDS[1]), Frame(frame_start.rotation_vector + rotation_bound_rad, np.full(3, np.inf)))

    # starts: each grid point with the frame registered to its own prediction
    factors = start_grid(P) if grid else np.ones((1, P))
    candidates = []
    for u, prediction in zip(factors, evaluate(list(factors))):
        frame = frame_start if hold_frame else _bounded_frame(register_points(prediction.p_base[fit], data.position_mm[fit]), frame_start, rotation_bound_rad)
        x = x_from(u, frame)
        candidates.append((_loss_value(data.position_mm[fit] - frame.apply(prediction.p_base[fit]), loss, noise_mm), x))
    candidates.sort(key=lambda item: item[0])

    # least squares first: Gauss-Newton converges fast on it; the other losses,
    # nearly L1, converge slowly from far away and are refined from the best
    fits = [local_fit(x0, "least_squares", xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=max_nfev)
            for _, x0 in candidates[:max(1, local_fits)]]
    solution = min(fits, key=lambda result: result.cost)
    if loss != "least_squares":
        solution = local_fit(solution.x, loss, xtol=1e-10, ftol=1e-4, gtol=1e-10, max_nfev=max_nfev)
    u, frame = split(solution.x)
    prediction = evaluate([u])[0]
    p_after, J_points = points_and_jacobian(solution.x, True)
    after = error_summary(data, p_after)

    # uncertainty from the coordinate residuals (Gauss-Newton), over the points fitted
    J_coord = J_points[fit].reshape(-1, P + frame_columns)
    dof = max(J_coord.shape[0] - J_coord.shape[1], 1)
    sigma2 = float(np.sum(after.residuals_mm[fit] ** 2) / dof)
    # d value / d u, to carry the covariance from the fit's coordinates to the parameters
    D = np.eye(P + frame_columns)
    for k in range(P):
        h = 1e-7
        D[:P, k] = (values_from(u + h * np.eye(P)[k]) - values_from(u)) / h
    J_value = J_coord @ np.linalg.inv(D)
    # model columns per relative change of each parameter, frame columns per rad and mm
    typical = np.array([additive_scale(k) if is_additive(k) else abs(v) for k, v in zip(names, values_from(u))])
    singular_values = np.linalg.svd(J_value * np.concatenate([typical, np.ones(frame_columns)]), compute_uv=False)
    covariance = sigma2 * np.linalg.pinv(J_value.T @ J_value)
    std = np.sqrt(np.clip(np.diag(covariance), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        correlations = covariance / np.outer(std, std)
    t95 = float(stats.t.ppf(0.975, dof))
    values = values_from(u)
    expected = expected_ranges(design, names)
    fitted = [
        FittedParameter(name, float(start_array[k]), float(values[k]), float(std[k]),
                        float(values[k] - t95 * std[k]), float(values[k] + t95 * std[k]),
                        *expected.get(name, (None, None)))
        for k, name in enumerate(names)
    ]
    warnings = [f"{column_names[k]} ended at its bound; the fit may want to go further"
                for k in np.flatnonzero(solution.active_mask != 0)]
    return CalibrationResult(
        mechanics=mechanics, loss=loss, parameters=fitted,
        correlations=correlations[:P, :P], frame_start=frame_start, frame=frame, hold_frame=hold_frame,
        before=before, after=after, prediction_before=prediction_before, prediction=prediction,
        tubes=tubes_with_parameters(nominal_tubes, {**fixed, **dict(zip(names, values))}), data=data, fit_mask=fit,
        point_jacobian=J_points,
        singular_values=singular_values, column_names=column_names,
        evaluations=len(cache), converged=bool(solution.success), message=str(solution.message),
        warnings=warnings,
    )


def _fit_coordinates(names: list[str], start: np.ndarray):
    """values(u): the parameters at the fit's relative coordinates u (u = 1 at the start).

    Mostly value = u * start; an additive parameter (offsets, gravity) moves
    by one typical size per unit of u instead. When b1 and b2 are fitted together the fit moves
    beta = -b1 (1 + b2) and b2 instead: where the robot snaps depends on beta
    alone (eq. 11), so the jumps of the objective lie along constant beta and
    the fit can slide along b2 without meeting them.
    """
    additive = np.array([is_additive(k) for k in names], dtype=bool)
    steps = np.array([additive_scale(k) if is_additive(k) else 0.0 for k in names])

    def plain(u):
        u = np.asarray(u, dtype=float)
        return np.where(additive, start + (u - 1.0) * steps, u * start)

    if not {"b1_per_m", "b2"} <= set(names):
        return plain
    i1, i2 = names.index("b1_per_m"), names.index("b2")
    beta0 = -start[i1] * (1.0 + start[i2])

    def values(u):
        v = plain(u)
        v[i1] = -(u[i1] * beta0) / (1.0 + v[i2])
        return v

    return values


def _bounded_frame(frame: Frame, start: Frame, bound_rad: float) -> Frame:
    """A registered frame pulled inside the rotation bounds about the start."""
    w = np.clip(frame.rotation_vector, start.rotation_vector - bound_rad, start.rotation_vector + bound_rad)
    return Frame(w, frame.translation_mm)


def _loss_value(e: np.ndarray, loss: str, noise_mm: float) -> float:
    d = np.linalg.norm(e, axis=1)
    if loss == "distance":
        return float(d.sum())
    if loss == "least_squares":
        return float(np.sum(d**2))
    return float(np.sum(2 * noise_mm**2 * (np.sqrt(1 + (d / noise_mm) ** 2) - 1)))


def _distances(e: np.ndarray) -> np.ndarray:
    return np.sqrt(np.sum(e**2, axis=1) + _DISTANCE_SMOOTHING_MM**2)


def _scipy_loss(loss: str, noise_mm: float) -> dict:
    """least_squares settings: the distance sum is soft_l1 on |e| at a scale far below any error.

    soft_l1 is 2 s^2 (sqrt(1 + (d/s)^2) - 1), which is 2 s d for d >> s; scipy
    reweights its Gauss-Newton steps for it, which converges where a plain
    square-root residual does not.
    """
    if loss == "least_squares":
        return {"loss": "linear"}
    return {"loss": "soft_l1", "f_scale": DISTANCE_LOSS_SCALE_MM if loss == "distance" else noise_mm}


def _loss_residuals(e: np.ndarray, loss: str) -> np.ndarray:
    """The residuals scipy's least_squares robustifies into the loss (see ``_scipy_loss``)."""
    if loss == "least_squares":
        return e.ravel()
    return _distances(e)


def _loss_jacobian(e: np.ndarray, de: np.ndarray, loss: str) -> np.ndarray:
    """Chain rule from the coordinate residuals' Jacobian ``de`` (M, 3, X)."""
    if loss == "least_squares":
        return de.reshape(-1, de.shape[-1])
    d = _distances(e)
    dd = np.einsum("mi,mix->mx", e, de) / d[:, None]
    return dd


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
        elif propagation is not None and name.startswith("torsion"):
            i = int(name[len("torsion"):-len("_scale")])
            r = propagation.parameter(f"c{i}_Nmm_per_rad")
            out[name] = (r.low / r.nominal, r.high / r.nominal)
        elif propagation is not None and name == "bending2_scale" and n > 2:
            r = propagation.parameter("B_12")
            out[name] = (r.nominal / r.high, r.nominal / r.low)
        elif name.startswith("curvature"):
            i = int(name[len("curvature"):-len("_scale")]) - 1
            tube = design.tubes[i]
            section = next((s for s in tube.sections if s.curvature_per_mm != 0), None)
            if section is not None and section.tolerance.curvature_per_mm is not None:
                low, high = tolerance_interval(section.tolerance.curvature_per_mm, section.curvature_per_mm)
                out[name] = (low / section.curvature_per_mm, high / section.curvature_per_mm)
    return out


__all__ = [
    "LOSSES", "Frame", "register_points", "Prediction", "predict_many", "ErrorSummary", "error_summary",
    "FittedParameter", "CalibrationResult", "calibrate", "check_parameter_names", "expected_ranges",
]
