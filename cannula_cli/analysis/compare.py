"""One view of the loop: the same measurements under several designs (the design as given, each effect a diagnosis
added, a saved design), each calibrated as ``calibrate`` would and cross-validated as ``diagnose`` scores a
model: training and held-out errors, per configuration and per marker, beside the noise."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.parameters import effects_of_mechanics
from ..specs.design import Design
from ..specs.measurements import MeasurementSet
from .diagnosis import Score, score_model
from .heldout import repeated_folds
from .observation import position_noise


@dataclass(frozen=True)
class Compared:
    label: str  # the design's name (or file)
    design: Design
    score: Score
    heldout_by_configuration_mm: np.ndarray  # (C,) RMS held-out point distance per measured configuration
    per_marker_mm: dict[str, tuple[float, float]]  # marker -> (training RMS, held-out RMS)


@dataclass(frozen=True)
class Comparison:
    data: MeasurementSet
    models: list[Compared]
    noise_rms_mm: float | None
    noise_source: str
    configurations: list[str]


def compare(models: list[tuple[str, Design, MeasurementSet]], noise_mm: float | None = None, folds: int = 5,
            seed: int = 0, progress=None) -> Comparison:
    """Each (label, design, data) (one measurement file, read against each design) fitted from the design's own
    [calibration] with its own effects' parameters, and scored by folds of whole configurations (the same
    folds for every design)."""
    data = models[0][2]
    noise_mm, noise_source = position_noise(data, noise_mm)
    fold_of = repeated_folds(data, folds, seed)
    configs = np.unique(data.point_waypoint)
    names = np.array([m.name for m in data.markers])
    out = []
    for k, (label, design, data) in enumerate(models):
        if progress is not None:
            progress(f"fitting and cross-validating {label}", k / len(models))
        effects = list(dict.fromkeys(effects_of_mechanics(design.model.mechanics) + design.model.effects))
        start = dict(design.calibration.parameters) if design.calibration is not None else {}
        score = score_model(design, data, effects, start, fold_of, grid=True, noise=(noise_mm, None))
        heldout = score.heldout_point_errors_mm
        train = score.fit.after.distances_mm
        per_marker = {m: (float(np.sqrt(np.mean(train[names == m] ** 2))), float(np.sqrt(np.nanmean(heldout[names == m] ** 2))))
                      for m in data.marker_names}
        out.append(Compared(label, design, score, score.heldout_by_configuration_mm, per_marker))
    return Comparison(models[0][2], out, None if noise_mm is None else float(np.sqrt(3.0) * noise_mm), noise_source,
                      [data.labels[c] for c in configs])
