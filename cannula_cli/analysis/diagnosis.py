"""Diagnosis: which physical effect the model is missing, found from measurements.

Effects are switchable extensions of the model, each with its own parameters
(``EFFECTS``). A model is a set of effects; its mechanics follows from them
(transmission torsion needs the transmission model, torsion in the curved
sections the distributed one). The diagnosis calibrates the design's model,
then tries every effect not yet in it: each candidate is fitted, and scored
by its held-out error (K-fold cross-validation that leaves whole
configurations out, folds seeded) and the Bayesian information criterion, so
that parameters that only fit noise do not win. The best candidate is added
when it lowers the held-out error significantly (a one-sided Wilcoxon test on
the configurations' held-out errors, p < 0.05, and at least 5 %), and the
ladder repeats until nothing improves or the error reaches the noise.

Cross-validation is linearised: each fold's refit is one Gauss-Newton step
from the full fit on the training points, with the fit's own Jacobian, and
the held-out points are predicted to first order. Exact for a model linear in
its parameters near the fit; it needs no model solve, which is what makes
the rod-model candidates affordable.

Errors are RMS point distances [mm]; the noise of sigma mm per coordinate
gives an RMS distance of sqrt(3) sigma.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from ..core.parameters import EFFECTS as EFFECT_TABLE
from ..core.parameters import effect_parameters, effects_of_mechanics, mechanics_for
from ..specs.design import Design
from ..specs.measurements import MeasurementSet
from .calibration import CalibrationResult, calibrate
from .observation import noise_from_repeats
from .residuals import error_trends

MIN_RELATIVE_IMPROVEMENT = 0.05
SIGNIFICANCE = 0.05
CANDIDATE_EVALUATIONS = 10  # a candidate starts from the current fit: its effect shows within a few steps
NOISE_FACTOR_STOP = 1.05  # held-out error within 5 % of the noise: nothing left to find


@dataclass(frozen=True)
class Effect:
    name: str
    summary: str  # what it is, for explanations
    mechanics: str | None = None  # the mechanics it needs, if any

    def parameters(self, n: int) -> list[str]:
        return effect_parameters([self.name], n)


EFFECTS = {name: Effect(name, summary, mechanics) for name, (summary, _, mechanics) in EFFECT_TABLE.items()}


def parameters_for(effects: list[str], n: int) -> list[str]:
    return effect_parameters(effects, n)


@dataclass
class Score:
    effects: list[str]
    mechanics: str
    fit: CalibrationResult
    train_error_mm: float
    heldout_error_mm: float
    criterion: float  # BIC
    heldout_by_configuration: np.ndarray  # mean squared normalised held-out residual of each configuration
    heldout_score: float = float("nan")  # RMS normalised held-out residual, positions and orientations [noise levels]

    @property
    def values(self) -> dict[str, float]:
        """Every fitted parameter of the model."""
        return self.fit.values


@dataclass
class Diagnosis:
    steps: list[Score]  # the ladder: step 0 is the design's model
    ranking: list[Score]  # the first step's candidates, best first
    rankings: list[list[Score]]  # every step's candidates
    recommended: list[str]
    stop_reason: str
    noise_rms_mm: float | None
    noise_source: str
    explanations: list[str] = field(default_factory=list)
    residual_directions: dict[str, float] = field(default_factory=dict)  # share of squared residual, first step

    @property
    def final(self) -> Score:
        return self.steps[-1]


def fold_assignment(data: MeasurementSet, folds: int, seed: int) -> np.ndarray:
    """Fold of each point (M,): whole configurations together, configurations shuffled by ``seed``."""
    configs = np.unique(data.point_waypoint)
    order = np.random.default_rng(seed).permutation(configs)
    fold_of_config = {c: k % folds for k, c in enumerate(order)}
    return np.array([fold_of_config[w] for w in data.point_waypoint])


def score_model(design: Design, data: MeasurementSet, effects: list[str], start: dict[str, float], folds: np.ndarray,
                grid: bool = False, noise: tuple[float | None, float | None] = (None, None)) -> Score:
    """Fit a model (all points, every parameter of its effects) and cross-validate it (module docstring).

    Fitting only a candidate's new parameters was tried and dropped: torsion
    in the curved sections needs the transmission stiffnesses to move with it.
    ``noise`` (mm per coordinate, deg per axis) weighs positions against
    orientations; the refits run on the normalised residual blocks, so
    measured orientations count in the held-out score.
    """
    n = len(design.tubes)
    mechanics = mechanics_for(effects)
    names = parameters_for(effects, n)
    loads = design.model.loads()  # known loads; a gravity effect fits its own
    full = calibrate(design, data, mechanics, names, loss="least_squares", start_values=start, grid=grid and bool(names),
                     local_fits=1, loads=loads, max_nfev=60 if grid else CANDIDATE_EVALUATIONS,
                     noise_mm=noise[0], noise_deg=noise[1])
    J, r = full.block_jacobian, full.block_residuals
    point_of = full.observation.block_point
    block_fold = folds[point_of]
    heldout = np.empty_like(r)
    for k in np.unique(folds):
        train = block_fold != k
        step = np.linalg.lstsq(J[train].reshape(-1, J.shape[-1]), -r[train].ravel(), rcond=None)[0]
        heldout[~train] = r[~train] + J[~train] @ step
    M = len(data.markers)
    heldout_mm = np.linalg.norm(heldout[:M] * full.observation.sigma_mm[:, None], axis=1)
    d2 = full.after.distances_mm**2
    N = r.size
    k_params = len(names) + full.block_jacobian.shape[-1] - len(names)
    rss = float(np.sum(r**2))
    bic = N * np.log(max(rss, 1e-300) / N) + k_params * np.log(N)
    configs = np.unique(data.point_waypoint)
    squared = np.sum(heldout**2, axis=1)
    by_config = np.array([np.mean(squared[data.point_waypoint[point_of] == c]) for c in configs])
    return Score(list(effects), mechanics, full, float(np.sqrt(d2.mean())), float(np.sqrt(np.mean(heldout_mm**2))), float(bic),
                 by_config, float(np.sqrt(np.mean(squared))))


def significantly_better(candidate: Score, current: Score) -> bool:
    if candidate.heldout_score > (1.0 - MIN_RELATIVE_IMPROVEMENT) * current.heldout_score:
        return False
    diff = current.heldout_by_configuration - candidate.heldout_by_configuration
    if np.all(diff == 0):
        return False
    return bool(stats.wilcoxon(diff, alternative="greater").pvalue < SIGNIFICANCE)


def _score_job(job) -> Score:
    return score_model(*job)


def _score_all(jobs: list[tuple], workers: int) -> list[Score]:
    """Score candidates, in parallel processes when ``workers`` > 1 (each candidate is independent)."""
    if workers <= 1 or len(jobs) <= 1:
        return [_score_job(job) for job in jobs]
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
        return list(pool.map(_score_job, jobs))


def default_workers() -> int:
    import os

    return max(1, min(4, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1))


def diagnose(design: Design, data: MeasurementSet, noise_mm: float | None = None, folds: int = 5, seed: int = 0,
             max_steps: int = 4, candidates: list[str] | None = None, progress=None, workers: int | None = None,
             noise_deg: float | None = None) -> Diagnosis:
    """The greedy ladder of the module docstring; ``progress(text)`` is told what is being fitted.

    ``workers``: processes that fit candidates side by side (default: the cores, up to 4).
    ``noise_mm`` (per coordinate) and ``noise_deg`` (per axis), when not given,
    are estimated from repeated measurements where the data have them.
    """
    workers = default_workers() if workers is None else workers
    n = len(design.tubes)
    pool = [e for e in (candidates or list(EFFECTS)) if EFFECTS[e].parameters(n)]
    fold_of = fold_assignment(data, min(folds, len(np.unique(data.point_waypoint))), seed)
    repeats = noise_from_repeats(data)
    if noise_mm is not None:
        noise_rms, noise_source = float(np.sqrt(3.0) * noise_mm), f"stated: {noise_mm:g} mm per coordinate"
    elif repeats.sigma_mm is not None:
        noise_mm = repeats.sigma_mm
        noise_rms = float(np.sqrt(3.0) * noise_mm)
        noise_source = f"estimated from {repeats.source} ({repeats.groups} groups): {noise_mm:.3g} mm per coordinate"
    else:
        noise_rms, noise_source = None, "unknown (no --noise-mm and no repeated measurements)"
    if noise_deg is None and data.has_orientation.any() and repeats.sigma_deg is not None:
        noise_deg = repeats.sigma_deg
        noise_source += f"; orientation {noise_deg:.3g} deg per axis from the same repeats"
    noise = (noise_mm, noise_deg)

    def tell(text):
        if progress is not None:
            progress(text)

    effects = list(dict.fromkeys(effects_of_mechanics(design.model.mechanics) + design.model.effects))
    tell("calibrating the design's model")
    start = dict(design.calibration.parameters) if design.calibration is not None else {}
    current = score_model(design, data, effects, start, fold_of, grid=True, noise=noise)
    steps, rankings = [current], []
    stop = ""
    directions = residual_directions(current.fit)
    while True:
        if noise_rms is not None and current.heldout_error_mm <= NOISE_FACTOR_STOP * noise_rms:
            stop = (f"the held-out error {current.heldout_error_mm:.2f} mm is at the noise level "
                    f"({noise_rms:.2f} mm RMS): nothing is left for another effect to explain")
            break
        if len(steps) > max_steps:
            stop = f"stopped after {max_steps} effects (--max-steps)"
            break
        # torsion inside the curved sections refines transmission torsion; without it, it would bring both
        remaining = [e for e in pool if e not in current.effects
                     and (e != "curved_torsion" or "transmission_torsion" in current.effects)]
        if not remaining:
            stop = "every candidate effect is in the model"
            break
        scores = []
        tell(f"step {len(steps)}: fitting {', '.join(remaining)}")
        jobs = [(design, data, current.effects + [e], current.values, fold_of, False, noise) for e in remaining]
        scores = _score_all(jobs, workers)
        scores.sort(key=lambda s: s.heldout_score)
        rankings.append(scores)
        best = scores[0]
        if not significantly_better(best, current):
            stop = (f"no candidate lowers the held-out error significantly (best: {best.effects[-1]}, "
                    f"{best.heldout_error_mm:.2f} mm against {current.heldout_error_mm:.2f} mm)")
            break
        current = best
        steps.append(current)
    recommended = [e for e in steps[-1].effects if e not in steps[0].effects]
    diagnosis = Diagnosis(steps, rankings[0] if rankings else [], rankings, recommended, stop, noise_rms, noise_source,
                          residual_directions=directions)
    diagnosis.explanations = explain(diagnosis, data)
    return diagnosis


def residual_directions(fit: CalibrationResult) -> dict[str, float]:
    """Shares of the squared residual along the base axis, radially in each configuration's bending plane, and out of it."""
    residual = fit.residuals_in_base()
    p = fit.prediction.p_base
    radial = p[:, :2] / np.maximum(np.linalg.norm(p[:, :2], axis=1, keepdims=True), 1e-9)
    axial = residual[:, 2]
    in_plane = np.sum(residual[:, :2] * radial, axis=1)
    out_of_plane = radial[:, 0] * residual[:, 1] - radial[:, 1] * residual[:, 0]
    total = max(float(np.sum(residual**2)), 1e-300)
    return {"along the base axis": float(np.sum(axial**2) / total),
            "in the bending plane, across the axis": float(np.sum(in_plane**2) / total),
            "out of the bending plane": float(np.sum(out_of_plane**2) / total)}


def explain(diagnosis: Diagnosis, data: MeasurementSet) -> list[str]:
    """Plain words: the residual signature before each added effect, and why it fits."""
    lines = []
    for before, after in zip(diagnosis.steps, diagnosis.steps[1:]):
        added = after.effects[-1]
        trends = error_trends(data, before.fit.after.distances_mm)
        if trends and abs(trends[0].spearman) >= 0.5:
            t = trends[0]
            signature = (f"the {t.marker} error {'grows' if t.spearman > 0 else 'falls'} with {t.variable.label} "
                         f"(Spearman {t.spearman:+.2f}; {t.low_mean_mm:.2f} mm in the lower half of its range, "
                         f"{t.high_mean_mm:.2f} mm in the upper half)")
        elif trends:
            t = trends[0]
            signature = (f"the error follows no single joint variable closely (most: the {t.marker} error with "
                         f"{t.variable.label}, Spearman {t.spearman:+.2f})")
        else:
            signature = "the error follows no joint variable"
        shares = residual_directions(before.fit)
        main = max(shares, key=shares.get)
        signature += f"; {100 * shares[main]:.0f} % of it lies {main}"
        lines.append(
            f"Step {len(lines) + 1}: {signature}. Adding {added} ({EFFECTS[added].summary}, which the "
            f"{'design' if len(lines) == 0 else 'previous'} model leaves out) lowers the held-out error from "
            f"{before.heldout_error_mm:.2f} to {after.heldout_error_mm:.2f} mm."
        )
    if not lines:
        lines.append(f"No effect is added: {diagnosis.stop_reason}.")
    for ranking in diagnosis.rankings:
        rivals = indistinguishable(ranking)
        if rivals:
            lines.append(f"The data cannot tell {ranking[0].effects[-1]} from {', '.join(rivals)}: their held-out errors "
                         f"do not differ significantly, so the ranking between them is not evidence; measure configurations "
                         f"where their predictions differ to separate them.")
    return lines


def indistinguishable(ranking: list[Score]) -> list[str]:
    """The candidates whose held-out errors the leader's does not beat significantly (Wilcoxon, p >= 0.05)."""
    if len(ranking) < 2:
        return []
    best = ranking[0]
    out = []
    for other in ranking[1:]:
        diff = other.heldout_by_configuration - best.heldout_by_configuration
        if np.all(diff == 0) or stats.wilcoxon(diff, alternative="greater").pvalue >= SIGNIFICANCE:
            out.append(other.effects[-1])
    return out
