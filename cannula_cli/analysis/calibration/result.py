"""What a fit found: values with their uncertainty, errors before and after, identifiability, expected ranges.

Uncertainty: the Gauss-Newton covariance s^2 (J^T J)^-1 of the normalised
residuals at the solution, s^2 from the residuals with 3B - X degrees of
freedom, and Student-t 95 % intervals. It is exact for least squares with
Gaussian noise and a linearisation for the other losses.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy import special
from scipy.spatial.transform import Rotation

from ...core.kinematics import backbone_shape
from ...core import linalg
from ...core.links import links_from_translations
from ...core.parameter_names import LOG_PARAMETERS
from ...core.parameters import additive_scale, first_curvature, is_additive, nominal_values, null_value, parameter_info, parameter_label, tubes_with_parameters
from ...core.tubes import TubeSet
from ...specs.design import Design, tolerance_interval
from ...specs.measurements import MeasurementSet
from ..observation import Frame, Nuisance, Observation, orientation_errors_deg
from .coordinates import Bounds
from .options import CalibrationOptions
from .prediction import Prediction

if TYPE_CHECKING:
    from .problem import CalibrationProblem


@dataclass(frozen=True)
class OrientationWeighting:
    """How measured orientations were weighed against positions (``strategy._estimated_orientation_weight``)."""

    sigma_deg: float  # the orientation noise per axis the fit used, beside the positions' stated noise
    floor_deg: float  # the least it could be: the tracker's repeatability, from repeated frames
    floor_source: str
    position_scatter_mm: float  # what the residuals show: per coordinate (variance components, typical sigma_mm)
    orientation_scatter_deg: float  # and per axis
    iterations: int
    positions_only: "CalibrationResult"  # the fit of the positions alone, beside the joint fit
    solution: object = field(repr=False)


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



def fitted_backbone(result: "CalibrationResult", k: int) -> np.ndarray:
    """The calibrated model's backbone (P, 3) [mm, base frame] at measured waypoint k, as the fit predicted it:
    the rod model's own, or the arcs of eq. (4) at the translations the robot had."""
    prediction = result.prediction
    if prediction.backbones is not None and prediction.backbones[k] is not None:
        return prediction.backbones[k]
    rho = prediction.rho_mm[k]
    return backbone_shape(result.tubes, links_from_translations(result.tubes, rho), prediction.theta[k], rho).p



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
            model = model - frame @ linalg.lstsq(frame, model)
        scale = np.linalg.norm(model, axis=0)
        if np.all(scale > 0):
            _, sv, vt = linalg.svd(model / scale)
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



def fit_result(design: Design, problem: CalibrationProblem, solution, bounds: Bounds, prediction_before: Prediction,
               start_nuisance: Nuisance, options: CalibrationOptions, weighting: "OrientationWeighting | None" = None,
               prefix_stages: tuple[int, ...] = ()) -> CalibrationResult:
    """The fit's values, intervals, errors and warnings at the solution; ``prefix_stages``: the measured
    configurations of each path prefix fitted first, if any."""
    data, observation, layout, names, P = problem.data, problem.observation, problem.layout, problem.names, problem.P
    loss, frame_mode, hold_frame = options.loss, options.frame_mode, options.hold_frame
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
        model = model - nuisance @ linalg.lstsq(nuisance, model)
    return np.linalg.norm(model, axis=0) <= CONFOUNDED_RATIO * np.maximum(size, 1e-300)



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
    singular_values = linalg.singular_values(J_value * np.concatenate([typical, np.ones(X - P)])) if X else np.zeros(0)
    covariance = s2 * linalg.pinv(J_value.T @ J_value) if X else np.zeros((0, 0))
    return covariance, singular_values, dof



def expected_ranges(design: Design, names: list[str]) -> dict[str, tuple[float, float]]:
    """The range each parameter's tolerances predict (eq. 13, as the tolerance command computes it)."""
    from ..tolerance import propagate_linear, quantities_from_design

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

