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

The package's modules, in the order a fit uses them: ``options`` (what to
fit, and a design's defaults), ``prediction`` (the model along a measured
path), ``coordinates`` (fit coordinates and bounds), ``losses``, ``problem``
(residual blocks and their Jacobian), ``strategy`` (starts, retries, the
solve: ``calibrate``) and ``result`` (values, uncertainty, identifiability).
"""

from .coordinates import PAPER_ROTATION_BOUND_RAD, check_parameter_names
from .losses import LOSSES
from .options import CalibrationOptions, fit_defaults
from .prediction import Prediction, predict_many, solved_one_by_one
from .problem import CalibrationProblem, calibration_problem
from .result import (CalibrationResult, ErrorSummary, FittedParameter, OrientationWeighting, b_values_of_torsion_scales,
                     error_summary, expected_ranges, fitted_backbone, identifiability)
from .strategy import calibrate, start_grid, variance_components

__all__ = [
    "LOSSES", "PAPER_ROTATION_BOUND_RAD", "CalibrationOptions", "fit_defaults", "Prediction", "predict_many", "solved_one_by_one",
    "CalibrationProblem", "calibration_problem", "CalibrationResult", "ErrorSummary", "FittedParameter",
    "b_values_of_torsion_scales", "error_summary", "expected_ranges", "fitted_backbone", "identifiability",
    "OrientationWeighting", "calibrate", "check_parameter_names", "start_grid", "variance_components",
]
