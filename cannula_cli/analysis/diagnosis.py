"""Diagnosis: which physical effect the model is missing, found from measurements.

Effects are switchable extensions of the model, each with its own parameters
(the registry ``core.effects.EFFECTS``, a user's effects among them). A model is a set of effects; its mechanics follows from them
(transmission torsion needs the transmission model, torsion in the curved
sections the distributed one). The diagnosis calibrates the design's model,
then tries every effect not yet in it: each candidate is fitted, and scored
by its held-out error (K-fold cross-validation that leaves whole
configurations out, folds seeded) and the Bayesian information criterion, so
that parameters that only fit noise do not win. The best candidate is added
when it lowers the held-out error significantly (a one-sided Wilcoxon test on
the configurations' held-out errors, p < 0.05, and at least 5 %), and the
ladder repeats until nothing improves or the error reaches the noise.

Cross-validation is repeated K-fold and knows the robot's branches
(``analysis.heldout``): each fold is refitted by one Gauss-Newton step from the
full fit (exactly where that step cannot be trusted) and its held-out points
are predicted by the model there, along the whole path. A held-out
configuration predicted on another branch than the full fit's sits next to a
snap: it is counted and named, and left out of every score the ladder
compares, so that one configuration next to a fold cannot decide a verdict.

Errors are RMS point distances [mm]; the noise of sigma mm per coordinate
gives an RMS distance of sqrt(3) sigma.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from ..core.continuation import BRANCH_JUMP_LIMIT_RAD
from ..core.cosserat import load_compiled_kernels
from ..core.effects import EFFECTS
from ..core.parameters import effects_of_mechanics, mechanics_for, nominal_values, null_value, parameters_for
from ..specs.design import Design
from ..specs.measurements import MeasurementSet
from .calibration import CalibrationOptions, CalibrationResult, calibrate, solved_one_by_one
from .distribute import one_blas_thread, run_each_as_done
from .heldout import FOLD_REPEATS, BranchChange, HeldOut, heldout_blocks, repeated_folds
from .observation import Repeatability, position_noise, rig_repeatability
from .rest_signature import MEANINGFUL_SHARE as MEANINGFUL_SIGNATURE
from .rest_signature import EffectMatch, Signature, effect_matches, matching_causes, predictable_share, rest_signatures
from .residuals import error_trends

MIN_RELATIVE_IMPROVEMENT = 0.05
SIGNIFICANCE = 0.05
CANDIDATE_EVALUATIONS = 10  # a candidate starts from the current fit: its effect shows within a few steps
NOISE_FACTOR_STOP = 1.05  # held-out error within 5 % of the noise: nothing left to find
UNEXPLAINED_FACTOR = 1.3  # a final held-out error above this many noise levels: something is not modelled
PLAUSIBLE_ANGLE_OFFSET_DEG = 20.0  # a stage zeroed by eye is off by a few degrees, not by tens
PLAUSIBLE_SCALE = (0.5, 2.0)  # a tube's stiffness or curvature differs from its datasheet by tens of per cent
PLAUSIBLE_TORSION_SCALE = 0.2  # a transmission five times softer in torsion than its material is not the material
CURVED_TORSION_STARTS = (30.0, 10.0, 3.0, 1.0, 0.3)  # decades where torsion in the curved sections acts
DIVERGED_FACTOR = 1e3  # held-out residuals this many times the training ones even after an exact refit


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
    train_score: float = float("nan")  # RMS normalised training residual [noise levels]
    cv_method: str = ""  # where the held-out errors depart from the scheme (``heldout.SCHEME``): exact refits
    diverged: bool = False  # the held-out prediction failed: ranked last, never a rival
    heldout_error_deg: float | None = None  # RMS held-out orientation error [deg per point] (None: no orientations)
    heldout_residuals_mm: np.ndarray | None = None  # (M, 3) held-out position residuals, base frame [mm]
    heldout: HeldOut | None = None  # the cross-validation behind the held-out figures

    @property
    def branch_changes(self) -> list[BranchChange]:
        """Held-out configurations predicted on another branch than the full fit's (left out of the scores)."""
        return [] if self.heldout is None else self.heldout.branch_changes

    @property
    def heldout_point_errors_mm(self) -> np.ndarray:
        """(M,) each point's held-out distance, RMS over the repetitions [mm]; NaN where its configuration changed
        branch."""
        return self.heldout.point_errors_mm

    @property
    def heldout_by_configuration_mm(self) -> np.ndarray:
        """(C,) RMS held-out point distance of each measured configuration [mm]; NaN where it changed branch."""
        waypoint = self.fit.data.point_waypoint
        d = self.heldout_point_errors_mm
        return np.array([np.sqrt(np.mean(d[waypoint == c] ** 2)) for c in np.unique(waypoint)])

    @property
    def heldout_spread_mm(self) -> tuple[float, float] | None:
        """The lowest and highest held-out RMS point distance [mm] of the cross-validation's repetitions."""
        if self.heldout is None or not np.isfinite(self.heldout.repeat_errors_mm).all():
            return None
        return float(np.min(self.heldout.repeat_errors_mm)), float(np.max(self.heldout.repeat_errors_mm))

    def progress_words(self) -> str:
        """The held-out figures with their units, and the normalised score that ranks the candidates."""
        text = f"held-out {self.heldout_error_mm:.3g} mm RMS"
        if self.heldout_error_deg is not None:
            text += f", {self.heldout_error_deg:.3g} deg RMS (score {self.heldout_score:.3g} noise levels, which ranks)"
        return text + (" (diverged)" if self.diverged else "")

    @property
    def values(self) -> dict[str, float]:
        """Every fitted parameter of the model."""
        return self.fit.values

    @property
    def at_bounds(self) -> list[str]:
        """Its parameters that ended on a bound of their range."""
        return self.fit.at_bounds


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
    unexplained: bool | None = None  # the final held-out error stays above UNEXPLAINED_FACTOR x noise (None: noise unknown)
    unexplained_ratio: float | None = None  # final held-out error over the noise
    tried: list[str] = field(default_factory=list)  # every candidate effect tried
    failed: list["FailedCandidate"] = field(default_factory=list)  # candidates whose fit failed numerically
    session_folds: list = field(default_factory=list)  # per ladder step, each session held out (``session_folds``)
    dependence: list = field(default_factory=list)  # where the final model's rest lives (``residual_dependence``)
    fold_seeds: tuple[int, ...] = (0,)  # one shuffle of the configurations into folds per seed
    fold_count: int = 5
    repeatability: Repeatability | None = None  # the rig's, from revisited configurations (``observation``)
    signatures: list[Signature] = field(default_factory=list)  # the final rest's shapes (``rest_signature``)
    effect_matches: list[EffectMatch] = field(default_factory=list)  # score tests of the effects not in the final model
    predictable: float | None = None  # held-out share of the final rest the joints predict (``rest_signature``)

    @property
    def strong_signatures(self) -> list[Signature]:
        return [s for s in self.signatures if s.significant]

    @property
    def matching_causes(self) -> list[tuple[str, float]]:
        """The causes cannula cannot model whose known signatures the final rest shows, with the share of the rest
        their signature explains, best matched first."""
        return matching_causes(self.signatures)

    @property
    def final(self) -> Score:
        return self.steps[-1]

    @property
    def floor_words(self) -> str:
        """Which floor the verdict is judged against, in a phrase."""
        rig = self.repeatability
        per_coordinate = self.noise_rms_mm / np.sqrt(3.0)
        if rig is not None and rig.floor_mm is not None and self.noise_source.startswith("the rig's"):
            jitter = "" if rig.jitter_mm is None else f", not the tracker's jitter within a visit, {rig.jitter_mm:.3g} mm"
            return f"the floor is the rig's repeatability over revisits, {per_coordinate:.3g} mm per coordinate{jitter}"
        if self.noise_source.startswith("stated"):
            return f"the floor is the noise stated, {per_coordinate:.3g} mm per coordinate"
        return f"the floor is the spread of the repeated measurements, {per_coordinate:.3g} mm per coordinate"

    @property
    def folds_words(self) -> str:
        """The cross-validation in a phrase: how many shuffles of how many folds, their seeds."""
        seeds = ", ".join(str(s) for s in self.fold_seeds)
        return f"{len(self.fold_seeds)} x {self.fold_count}-fold (seeds {seeds})"


def candidate_starts(effect: str, n: int) -> list[dict[str, float]]:
    """Starts beyond the null value for an effect whose objective is flat at its null value.

    Torsion in the curved sections has its null at the stiff limit, where the
    shape hardly depends on it: its starts span the decades where it acts.
    """
    if effect == "curved_torsion":
        return [{"curved_torsion_scale": v} for v in CURVED_TORSION_STARTS]
    return []


def score_model(design: Design, data: MeasurementSet, effects: list[str], start: dict[str, float], folds: np.ndarray,
                grid: bool = False, noise: tuple[float | None, float | None] = (None, None),
                base: CalibrationResult | None = None) -> Score:
    """Fit a model (all points, every parameter of its effects) and cross-validate it (module docstring).

    Every parameter is fitted, not only the candidate's new ones: torsion in
    the curved sections needs the transmission stiffnesses to move with it.
    ``noise`` (mm per coordinate, deg per axis) weighs positions against
    orientations; the refits run on the normalised residual blocks, so
    measured orientations count in the held-out score. With ``base`` (the
    model this one extends) the fit starts at the base's optimum, the new
    parameters at their null values and the base's frames: its training error
    cannot end above the base's.
    """
    n = len(design.tubes)
    mechanics = mechanics_for(effects)
    names = parameters_for(effects, n, data)
    loads = design.robot.known_loads  # known loads; a gravity effect fits its own
    extra: list[dict[str, float]] = []
    start = dict(start)
    if base is not None:
        nominal = nominal_values(design.robot.nominal, names)
        for name in names:
            if name not in start:
                start[name] = null_value(name, nominal[name])
        for effect in effects:
            if effect not in base_effects(base, n):
                extra += candidate_starts(effect, n)
    start_nuisance = base.nuisance if base is not None else None
    solved: dict = {}  # model solves shared by the fits below (same data, same loads)
    new = [name for name in names if base is not None and name not in base.values]
    released: dict[str, float] = {}
    if new:
        # first the new parameters alone, the base's held: a base optimum often sits against a snap (the objective
        # jumps where a configuration snaps one step further), and a first step that moves every parameter meets
        # that wall and stalls; the full fit then starts from there, so its training error stays below the base's
        held = {name: start[name] for name in names if name not in new}
        first = calibrate(design, data, CalibrationOptions(
            mechanics, new, loss="least_squares", start_values=start, grid=False, local_fits=1, loads=loads,
            max_nfev=CANDIDATE_EVALUATIONS, noise_mm=noise[0], noise_deg=noise[1], start_nuisance=start_nuisance,
            extra_starts=extra, fixed_values=held), solved)
        # an effect the base compensated for (curved torsion lowers the transmission stiffnesses the base fitted)
        # also starts from the design's nominal values of the base's parameters, with the effect's own starts:
        # on 100 random configurations with curved torsion hidden only these reach it (scale 1.007 against a
        # stiff-limit 1,880 from the base's stiffnesses)
        nominal_base = {name: nominal[name] for name in names if name not in new}
        extra = [{**nominal_base, **values} for values in extra]
        start, start_nuisance = {**start, **first.values}, first.nuisance
        # a base parameter that ended on its bound stood in for something; the candidate may be it, so the full fit
        # may also start with those at their nominal values (a hidden base offset drove tube 1's torsion scale to
        # its bound, and from there the fit with the offset stayed at 4.8, three times the noise)
        released = {name: nominal[name] for name in base.at_bounds if name in nominal_base}
    full = calibrate(design, data, CalibrationOptions(
        mechanics, names, loss="least_squares", start_values=start, grid=grid and bool(names), local_fits=1, loads=loads,
        max_nfev=60 if grid else CANDIDATE_EVALUATIONS, noise_mm=noise[0], noise_deg=noise[1],
        start_nuisance=start_nuisance, extra_starts=extra), solved)
    if new and released:  # its own fit: judged at its start it loses to the base's optimum it is meant to leave
        again = calibrate(design, data, CalibrationOptions(
            mechanics, names, loss="least_squares", start_values={**start, **released}, grid=False, local_fits=1,
            loads=loads, max_nfev=CANDIDATE_EVALUATIONS, noise_mm=noise[0], noise_deg=noise[1],
            start_nuisance=start_nuisance), solved)
        if np.sum(again.block_residuals**2) < np.sum(full.block_residuals**2):
            full = again
    # the folds weigh orientations as the full fit ended (its estimate, when it made one): one weight per score
    noise = (noise[0], full.observation.noise_deg if full.observation.oriented.any() else noise[1])
    held = heldout_blocks(design, data, full, folds, mechanics, names, loads, noise, solved)
    M = len(data.markers)
    r = full.block_residuals
    point_of = full.observation.block_point
    kept = ~held.branch_changed
    d2 = full.after.distances_mm**2
    N = r.size
    k_params = full.block_jacobian.shape[-1]
    rss = float(np.sum(r**2))
    bic = N * np.log(max(rss, 1e-300) / N) + k_params * np.log(N)
    configs = np.unique(data.point_waypoint)
    block_waypoint = data.point_waypoint[point_of]
    by_config = np.array([np.mean(held.squared[block_waypoint == c]) if kept[block_waypoint == c].all() else np.nan
                          for c in configs])
    heldout_rms = float(np.sqrt(np.mean(held.squared[kept]))) if kept.any() else float("nan")
    train_rms = float(np.sqrt(np.mean(np.sum(r**2, axis=1))))
    diverged = held.diverged or not np.isfinite(heldout_rms) or heldout_rms > DIVERGED_FACTOR * max(train_rms, 1.0)
    oriented = full.observation.block_is_orientation & kept
    heldout_deg = (float(np.sqrt(np.mean(held.squared[oriented] * full.observation.noise_deg**2)))
                   if oriented.any() else None)
    R_frames = np.stack([f.R for f in full.frames])[data.point_session]
    heldout_base = np.einsum("mji,mj->mi", R_frames, held.residuals[:M] * full.observation.sigma_mm[:, None])
    positions = held.point_errors_mm[np.isfinite(held.point_errors_mm)]
    heldout_error = float(np.sqrt(np.mean(positions**2))) if positions.size else float("nan")
    return Score(list(effects), mechanics, full, float(np.sqrt(d2.mean())), heldout_error, float(bic),
                 by_config, heldout_rms, train_rms, held.method, bool(diverged), heldout_deg, heldout_base, held)


def base_effects(base: CalibrationResult, n: int) -> list[str]:
    """The effects whose parameters a fit already has."""
    fitted = set(base.values)
    return [e for e in EFFECTS if parameters_for([e], n, base.data) and set(parameters_for([e], n, base.data)) <= fitted]


def ranked(scores: list[Score]) -> list[Score]:
    """Best held-out score first; diverged candidates last."""
    return sorted(scores, key=lambda s: (s.diverged, s.heldout_score))


def significantly_better(candidate: Score, current: Score) -> bool:
    if candidate.diverged:
        return False
    if candidate.heldout_score > (1.0 - MIN_RELATIVE_IMPROVEMENT) * current.heldout_score:
        return False
    diff = paired_differences(current, candidate)
    if diff.size == 0 or np.all(diff == 0):
        return False
    return bool(stats.wilcoxon(diff, alternative="greater").pvalue < SIGNIFICANCE)


def paired_differences(worse: Score, better: Score) -> np.ndarray:
    """Per configuration, ``worse``'s held-out error minus ``better``'s, on the configurations both kept on their
    branch (a branch change is a question of which side of a snap, for neither model's score)."""
    diff = worse.heldout_by_configuration - better.heldout_by_configuration
    return diff[np.isfinite(diff)]


@dataclass(frozen=True)
class FailedCandidate:
    """A candidate whose fit or cross-validation failed numerically: reported, never ranked."""

    effect: str
    reason: str  # the exception, in one line


def _score_job(job) -> Score | FailedCandidate:
    """``score_model``, or what went wrong: a solve that fails inside one candidate must not end the ladder."""
    try:
        return score_model(*job)
    except Exception as exc:  # noqa: BLE001 - numpy, scipy and a user's effect raise many kinds; each is reported
        return FailedCandidate(job[2][-1], f"{type(exc).__name__}: {exc}")


def _score_all(jobs: list[tuple], workers: int, done=None, executor=None) -> list[Score | FailedCandidate]:
    """Score candidates (each is independent) on ``executor`` (``analysis.distribute``), else in parallel local
    processes when ``workers`` > 1; ``done(score)`` hears of each as it finishes."""
    if executor is not None or workers <= 1 or len(jobs) <= 1:
        return run_each_as_done(_score_job, jobs, executor, done)
    from concurrent.futures import ProcessPoolExecutor

    if any(solved_one_by_one(mechanics_for(effects), parameters_for(effects, len(design.tubes)), design.robot.known_loads)
           for design, _, effects, *_ in jobs):
        load_compiled_kernels(jobs[0][0].robot.tubes)  # once here, not once in every worker
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
        return run_each_as_done(_score_job, jobs, pool, done)


def default_workers() -> int:
    import os

    return max(1, min(4, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1))


@one_blas_thread
def diagnose(design: Design, data: MeasurementSet, noise_mm: float | None = None, folds: int = 5, seed: int = 0,
             max_steps: int = 4, candidates: list[str] | None = None, progress=None, workers: int | None = None,
             noise_deg: float | None = None, where: bool = False, executor=None, repeats: int = FOLD_REPEATS) -> Diagnosis:
    """The greedy ladder of the module docstring; ``progress(text)`` is told what is being fitted.

    ``workers``: processes that fit candidates side by side (default: the cores, up to 4); an ``executor``
    (``analysis.distribute``: a process pool, a Dask cluster) fits them there instead.
    ``noise_mm`` (per coordinate) and ``noise_deg`` (per axis), when not given,
    are estimated from repeated measurements where the data have them. Where the final held-out error stays
    above the noise, or with ``where``, the rest is tested for what it still depends on
    (``analysis.residual_dependence``).
    """
    workers = default_workers() if workers is None else workers
    n = len(design.tubes)
    pool = [e for e in (candidates or list(EFFECTS)) if parameters_for([e], n, data)]
    fold_of = repeated_folds(data, folds, seed, repeats)
    rig = rig_repeatability(data)
    noise_mm, noise_source = position_noise(data, noise_mm, rig)
    noise_rms = None if noise_mm is None else float(np.sqrt(3.0) * noise_mm)
    noise = (noise_mm, noise_deg)

    def tell(text):
        if progress is not None:
            progress(text)

    effects = list(dict.fromkeys(effects_of_mechanics(design.model.mechanics) + design.model.effects))
    tell("calibrating the design's model")
    start = dict(design.calibration.parameters) if design.calibration is not None else {}
    current = score_model(design, data, effects, start, fold_of, grid=True, noise=noise)
    weighting = current.fit.orientation_weighting
    if noise_deg is None and weighting is not None:
        # every candidate is scored with the base fit's estimate, so that their scores compare
        noise = (noise_mm, weighting.sigma_deg)
        noise_source += (f"; orientations weighed at {weighting.sigma_deg:.3g} deg per axis beside the positions, from the "
                         f"design model's residuals (they scatter {weighting.orientation_scatter_deg:.3g} deg per axis; "
                         f"the tracker's spread {weighting.floor_deg:.3g} deg is the floor)")
    elif noise_deg is not None:
        noise_source += f"; orientations {noise_deg:g} deg per axis, stated"
    steps, rankings = [current], []
    failed: list[FailedCandidate] = []
    tried: list[str] = []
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
        tell(f"step {len(steps)}: fitting {', '.join(remaining)}")
        jobs = [(design, data, current.effects + [e], current.values, fold_of, False, noise, current.fit) for e in remaining]
        outcomes = _score_all(jobs, workers, lambda sc: tell(
            f"step {len(steps)}: {sc.effect} failed ({sc.reason})" if isinstance(sc, FailedCandidate)
            else f"step {len(steps)}: {sc.effects[-1]} fitted, {sc.progress_words()}"), executor)
        failed += [o for o in outcomes if isinstance(o, FailedCandidate)]
        scores = ranked([o for o in outcomes if isinstance(o, Score)])
        tried += [e for e in remaining if e not in tried]
        if not scores:
            stop = "every candidate of this step failed numerically (see the failures)"
            break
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
                          residual_directions=directions, tried=tried, failed=failed,
                          fold_seeds=tuple(seed + r for r in range(len(fold_of))), fold_count=int(fold_of.max()) + 1)
    if noise_rms is not None:
        diagnosis.unexplained_ratio = float(steps[-1].heldout_error_mm / noise_rms)
        diagnosis.unexplained = bool(diagnosis.unexplained_ratio > UNEXPLAINED_FACTOR)
    if len(data.sessions) > 1:
        from .session_folds import session_folds

        tell(f"holding out each of {len(data.sessions)} sessions for the ladder's {len(steps)} model(s)")
        diagnosis.session_folds = [session_folds(design, data, step.fit, design.robot.known_loads, noise_mm)
                                   for step in steps]
    diagnosis.repeatability = rig
    if where or diagnosis.unexplained or diagnosis.unexplained is None:
        from .residual_dependence import residual_dependence

        tell("testing where the rest lives: held-out residuals against every joint variable")
        diagnosis.dependence = residual_dependence(data, steps[-1].heldout_residuals_mm, seed)
        tell("the rest's signature: harmonics, trends, loops; and a score test of every effect not in the model")
        points = steps[-1].fit.prediction.p_base
        diagnosis.signatures = rest_signatures(data, steps[-1].heldout_residuals_mm, points)
        diagnosis.predictable = predictable_share(data, steps[-1].heldout_residuals_mm, points, diagnosis.signatures)
        diagnosis.effect_matches = effect_matches(design, data, steps[-1], noise,
                                                  [e for e in EFFECTS if parameters_for([e], n, data)])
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
    for k, step in enumerate(diagnosis.steps):
        if step.at_bounds:
            where = _model_name(k)
            lines.append(f"In {where}, {', '.join(step.at_bounds)} ended on the bound of its range: the fit wanted to go "
                         f"further than a physical value allows, so it is likely standing in for an effect that is not "
                         f"in the model.")
    for ranking in diagnosis.rankings:
        flagged = [s.effects[-1] for s in ranking if s.diverged]
        if flagged:
            lines.append(f"The held-out prediction of {', '.join(flagged)} diverged (a numerical failure, not a score): "
                         f"ranked last.")
        rivals = indistinguishable(ranking)
        if rivals:
            lines.append(f"The data cannot tell {ranking[0].effects[-1]} from {', '.join(rivals)}: their held-out errors "
                         f"do not differ significantly, so the ranking between them is not evidence; measure configurations "
                         f"where their predictions differ to separate them.")
    for k, step in enumerate(diagnosis.steps):
        if step.branch_changes:
            where = _model_name(k)
            named = "; ".join(b.words for b in step.branch_changes)
            lines.append(f"Left out of the held-out scores of {where}: {len(step.branch_changes)} configuration(s) whose "
                         f"held-out prediction lands on another branch than the full fit's (its tube angles more than "
                         f"{np.degrees(BRANCH_JUMP_LIMIT_RAD):.0f} deg from the full fit's): {named}. Which side of a snap "
                         f"a configuration next to a snap is predicted on is a branch question, not evidence of a "
                         f"missing effect.")
    if diagnosis.session_folds:
        per_step = []
        for k, folds in enumerate(diagnosis.session_folds):
            worst = max(folds, key=lambda f: f.mean_mm)
            per_step.append(f"{'the design model' if k == 0 else '+ ' + diagnosis.steps[k].effects[-1]}: "
                            f"{sum(f.mean_mm for f in folds) / len(folds):.3g} mm mean over the sessions, worst "
                            f"{worst.session} {worst.mean_mm:.3g} mm")
        lines.append("The folds of configurations decide what is added; each session held out in turn (fitted on the "
                     "others, only its frame registered) gives: " + "; ".join(per_step) + ".")
    if diagnosis.dependence:
        from .residual_dependence import dependence_words

        lines.append(dependence_words(diagnosis.dependence, None if diagnosis.unexplained is None else not diagnosis.unexplained))
    if diagnosis.unexplained and diagnosis.recommended:
        lines.append(f"The effects the ladder added ({', '.join(diagnosis.recommended)}) are compensations that lower the "
                     f"error, not evidence of the physics: the final model is still {diagnosis.unexplained_ratio:.2f} times "
                     f"the noise, so their fitted values stand in for what is missing.")
    for k, step in enumerate(diagnosis.steps):
        for name, reason in implausible_values(step.values).items():
            where = _model_name(k)
            lines.append(f"In {where}, {name} = {step.values[name]:.3g} is physically implausible: {reason}.")
    for f in diagnosis.failed:
        lines.append(f"The candidate {f.effect} failed numerically and was left out of the ranking: {f.reason}.")
    if diagnosis.unexplained:
        lines.append(
            f"Not explained: the final held-out error {diagnosis.final.heldout_error_mm:.3g} mm is "
            f"{diagnosis.unexplained_ratio:.2f} times the noise ({diagnosis.noise_rms_mm:.3g} mm RMS; "
            f"{diagnosis.floor_words}), above {UNEXPLAINED_FACTOR:g} times: an effect outside the candidates is likely. "
            f"Tried: {', '.join(diagnosis.tried) or 'none'}.")
        lines += signature_words(diagnosis)
    elif diagnosis.unexplained is None:
        lines.append("The noise level is unknown (no --noise-mm and no repeated frames), so whether anything is left "
                     "unexplained cannot be judged.")
    return lines


def signature_words(diagnosis: Diagnosis) -> list[str]:
    """The rest's shape, the effects whose derivatives span it, and the causes cannula cannot model that leave
    that shape (``rest_signature``), in sentences."""
    lines = []
    strong = diagnosis.strong_signatures
    if strong:
        lines.append("The rest's shape: " + "; ".join(s.words for s in strong[:3]) + ".")
    else:
        lines.append("The rest shows none of the shapes a joint effect leaves (harmonics of each rotation, trends in each "
                     "insertion, a loop with the direction of a move, the point's place in the tracker's volume, each "
                     f"explaining at least {100 * MEANINGFUL_SIGNATURE:.0f} % of it held out).")
    matched = [m for m in diagnosis.effect_matches if m.matches]
    if matched:
        lines.append("Effects cannula has whose derivatives at the final fit span the rest (a score test, no fit): "
                     + ", ".join(m.words for m in matched[:3]) + ". Where the ladder did not add them, their fits did not "
                     "lower the held-out error significantly (or they were not among the --effects): measure where they act "
                     "(--suggest N), or try them on their own.")
    if diagnosis.predictable is not None:
        share = diagnosis.predictable
        rig = diagnosis.repeatability is not None and diagnosis.repeatability.floor_mm is not None
        what = ("a deterministic effect of the joints remains" if share >= MEANINGFUL_SIGNATURE else
                "what lies above the floor is an effect of a shape these tests do not see (several joints at once), or "
                + ("hysteresis and repeatability the path does not tell" if rig else
                   "the rig's repeatability beyond the floor used: revisit configurations from the same direction to "
                   "measure it"))
        lines.append(f"The joints predict {100 * share:.0f} % of the rest (its strongest shapes together, held out; the choice of shapes sees that figure, so it leans high): {what}.")
    causes = diagnosis.matching_causes
    if causes:
        lines.append("Not modelled by cannula, and leaving this shape (the share of the rest its signature explains, held "
                     "out): " + "; ".join(f"{cause} ({100 * share:.0f} %)" for cause, share in causes) + ".")
    elif strong:
        lines.append("None of the causes cannula does not model is known to leave this shape.")
    return lines


def _model_name(step: int) -> str:
    """The ladder step's model in words."""
    return "the design's model" if step == 0 else f"the model after step {step}"


def implausible_values(values: dict[str, float]) -> dict[str, str]:
    """The fitted values outside the range a built robot can have, each with its likely reason."""
    out = {}
    for name, value in values.items():
        if name.endswith("_offset_deg") and abs(value) > PLAUSIBLE_ANGLE_OFFSET_DEG:
            out[name] = (f"beyond {PLAUSIBLE_ANGLE_OFFSET_DEG:g} deg; the design's zero of that rotation likely differs from "
                         f"the rig's, or the offset stands in for a missing effect")
        elif name.startswith("torsion") and name.endswith("_scale") and value < PLAUSIBLE_TORSION_SCALE:
            out[name] = (f"a transmission {1 / value:.1f} times softer in torsion than its material gives (below "
                         f"{PLAUSIBLE_TORSION_SCALE:g}); the design's transmission lengths or diameters likely differ from "
                         f"the rig's, or the scale stands in for a missing effect")
        elif (name.startswith(("curvature", "bending")) and name.endswith("_scale")
              and not PLAUSIBLE_SCALE[0] <= value <= PLAUSIBLE_SCALE[1]):
            out[name] = (f"outside {PLAUSIBLE_SCALE[0]:g}-{PLAUSIBLE_SCALE[1]:g} of the design's value; the design's "
                         f"dimensions or material likely differ from the rig's tubes")
    return out


def indistinguishable(ranking: list[Score]) -> list[str]:
    """The candidates whose held-out errors the leader's does not beat significantly (Wilcoxon, p >= 0.05)."""
    if len(ranking) < 2:
        return []
    best = ranking[0]
    out = []
    for other in ranking[1:]:
        if other.diverged:
            continue
        diff = paired_differences(other, best)
        if diff.size == 0 or np.all(diff == 0) or stats.wilcoxon(diff, alternative="greater").pvalue >= SIGNIFICANCE:
            out.append(other.effects[-1])
    return out
