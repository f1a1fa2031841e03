"""Leave-one-session-out: trained on the other days, right on this one?

A lab calibrates on Monday and works on Tuesday, when the tracker has been
moved: Tuesday's measurement frame is new, the robot is not. So each session
in turn is held out: the model is fitted on the others (parameters and their
frames), then only the held-out session's frame is registered to it, the
model held, and its error is that session's prediction error. It answers
whether the fitted physics carries over between sessions, which folds of
configurations within the same sessions cannot (they share each session's
frame). The robot follows the whole measured path in every fold: the
mechanics is path dependent.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..core.loads import NO_LOADS, Loads
from ..specs.design import Design
from ..specs.measurements import MeasurementSet
from .calibration import CalibrationOptions, CalibrationResult, calibrate


@dataclass(frozen=True)
class SessionFold:
    """One held-out session: its error [mm] (and [deg] with orientations) predicted by the model fitted on the
    other sessions, with only its own frame registered; the parameters that fit found."""

    session: str
    points: int
    mean_mm: float
    mean_deg: float | None
    trained_values: dict[str, float]
    training_mean_mm: float  # the same model's error on the sessions it was fitted on


def session_folds(design: Design, data: MeasurementSet, fit: CalibrationResult, loads: Loads = NO_LOADS,
                  noise_mm: float | None = None, fixed_values: dict[str, float] | None = None,
                  max_nfev: int = 60) -> list[SessionFold]:
    """Leave each session out in turn (module docstring) for the model ``fit`` calibrated on all of them under
    the known ``loads``, ``noise_mm`` and ``fixed_values`` it was fitted with: the same mechanics, parameters,
    loss and orientation weight, started from its solution. Empty for a file with one session."""
    if len(data.sessions) < 2:
        return []
    fixed = dict(fixed_values or {})
    names = [p.name for p in fit.parameters]
    noise_deg = fit.observation.noise_deg if fit.observation.oriented.any() else None
    common = CalibrationOptions(fit.mechanics, loss=fit.loss, loads=loads, noise_mm=noise_mm, noise_deg=noise_deg,
                                grid=False)
    out = []
    for k, session in enumerate(data.sessions):
        others = [j for j in range(len(data.sessions)) if j != k]
        training = calibrate(design, data.sessions_subset(others), common.replace(
            parameter_names=names, start_values=fit.values, local_fits=1, max_nfev=max_nfev, fixed_values=fixed))
        held = calibrate(design, data.sessions_subset([k]), common.replace(
            parameter_names=[], fixed_values={**fixed, **training.values}))
        out.append(SessionFold(session, len(held.data.markers), held.after.mean_mm, held.after.mean_deg,
                               training.values, training.after.mean_mm))
    return out

