"""cannula from Python: the commands' work, for notebooks and scripts (docs/api.md shows it in use).

Every function takes a design file's path or a loaded design (``load``) and
returns the result object its command prints and reports from; nothing here
prints or writes files. Units: mm and degrees at this surface, as in the design files
(the core works in mm and radians). Errors in a file raise ``SpecError``,
whose ``str`` names the file, field or line, the value and what was expected.

The robot a design describes is ``design.robot`` (``core.model.Cannula``):
its nominal and calibrated tubes, mechanics, parameter values and loads.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from .specs.errors import SpecError

if TYPE_CHECKING:
    import numpy as np

    from .core.forward import ForwardKinematics
    from .specs.design import Design

# The registries, types and helpers the commands name, each loaded from its module on first use (``__getattr__``),
# so that importing the API costs nothing until a name is used: ``cannula --help`` and a command's help stay fast.
NAMES = {
    "effect": "core.effects", "parameter": "core.effects", "EFFECTS": "core.effects", "EffectError": "core.effects",
    "Loads": "core.loads", "checked_mechanics": "core.parameters", "parameter_forms": "core.parameters",
    "parameter_label": "core.parameters", "available_parameters": "core.parameters",
    "parameter_conflicts": "core.parameters", "Design": "specs.design", "ForwardKinematics": "core.forward",
    "LOSSES": "analysis.calibration", "check_parameter_names": "analysis.calibration",
    "fit_defaults": "analysis.calibration", "b_values_of_torsion_scales": "analysis.calibration",
    "FRAME_MODES": "analysis.observation", "STAGES": "analysis.review", "ReviewCounts": "analysis.review",
    "DaskExecutor": "analysis.distribute", "measurement_table": "analysis.simulation",
    "write_plan_csv": "analysis.planning", "separating_configurations": "analysis.planning",
    "session_folds": "analysis.session_folds", "check_effect": "analysis.effect_checks",
    "effects_of": "analysis.effect_checks", "design_variables": "analysis.optimize",
    "design_with_values": "analysis.optimize", "joint_bounds": "analysis.workspace",
}


def __getattr__(name: str):
    if name not in NAMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(f"{__package__}.{NAMES[name]}"), name)


def announce_first_compile(callback) -> None:
    """``callback()`` is called once, before the first numerical kernel of this version is compiled (a few
    seconds; later runs load them from the cache)."""
    from .core import compile_cache

    compile_cache.on_first_compile = callback


def load_effects(path: str | Path) -> list[str]:
    """Register the effects a Python file defines (as ``--effects-from`` does); their names. Effects are made
    with ``effect(...)`` and ``parameter(...)`` (docs/extending.md)."""
    from .specs.plugins import load_effects_file

    return load_effects_file(Path(path))


def load(path: str | Path) -> Design:
    """A design file, validated (``SpecError`` if it is not a valid design)."""
    from .specs.loading import load_design

    return load_design(path)


def _is_design(design) -> bool:
    from .specs.design import Design

    return isinstance(design, Design)


def _loaded(design: Design | str | Path) -> Design:
    return design if _is_design(design) else load(design)


def check(design: Design | str | Path):
    """``cannula check``: a file validated and every design rule applied (``analysis.checks.FileCheck``, status
    "pass", "fail" or "invalid", each rule's result with its line in the file). A loaded design has no lines."""
    from .analysis.checks import FileCheck, check_design_file
    from .analysis.design_rules import all_rules

    if not _is_design(design):
        return check_design_file(design)
    rules = all_rules(design)
    return FileCheck(design.name, "pass" if all(r.passed for r in rules) else "fail", rules)


def review(design: Design | str | Path, mechanics: str | None = None, counts=None, design_path: str | Path | None = None,
           executor=None, progress=None):
    """``cannula review``: every analysis of a design review (``analysis.review.Review``); ``counts`` the samples
    (``analysis.review.ReviewCounts``). The design's measurement files are found beside ``design_path`` (the
    file's own path when one is given); ``progress(stage)`` is told each stage."""
    from .analysis.review import ReviewCounts, review_design

    if design_path is None and not _is_design(design):
        design_path = design
    design = _loaded(design)
    return review_design(design, design_path if design_path is not None else Path(design.name + ".toml"),
                         mechanics or design.model.effective_mechanics, counts or ReviewCounts(), progress, executor)


def plan(design: Design | str | Path, effects: list[str], budget: int = 10, noise_mm: float = 0.5, candidates: int = 200,
         seed: int = 0, markers: list[str] | None = None, snap_margin_deg: float = 5.0, revisits: int = 0):
    """``cannula plan``: the ``budget`` configurations that best identify ``effects``' parameters
    (``analysis.planning.Plan``), measured at ``markers`` (default: the tip and every tube's end), each at least
    ``snap_margin_deg`` from a fold and reached from home and back without a snap; the first ``revisits`` that
    can be measured again from home and from beyond (``analysis.planning.plan_revisits``) are."""
    import dataclasses

    from .analysis.planning import plan_for_effects, plan_revisits
    from .specs.measurements import parse_marker

    design = _loaded(design)
    chosen = None if markers is None else [parse_marker(m, len(design.tubes)) for m in markers]
    result = plan_for_effects(design, list(effects), budget, noise_mm, candidates, seed, markers=chosen,
                              margin_deg=snap_margin_deg)
    if revisits:
        result = dataclasses.replace(result, revisits=plan_revisits(design, result.rho_mm, result.alpha_deg, revisits,
                                                                    result.routes))
    return result


def simulate(design: Design | str | Path, path_file: str | Path, effects: list[str] = (), values: dict[str, float] | None = None,
             mechanics: str | None = None, markers: list[str] | None = None, noise_mm: float = 0.0,
             noise_deg: float | None = None, sessions: int = 1, frame: str = "random", repeats: int = 1,
             tool_offset_mm=None, seed: int = 0, units_as_written: bool = False):
    """``cannula simulate``: the measurement file a robot with ``effects`` and hidden parameter ``values`` (on top
    of the design's ``[calibration]``) would give along a configuration, plan or measurement file
    (``analysis.simulation.Simulation``: its rows and the truth). ``mechanics`` defaults to the simplest model
    that has the design's and the effects'."""
    import numpy as np

    from .analysis.observation import NO_TOOL, Tool
    from .analysis.simulation import simulate_path_file
    from .core.parameters import mechanics_for

    design = _loaded(design)
    hidden = dict(design.calibration.parameters) if design.calibration is not None else {}
    hidden.update(values or {})
    mechanics = mechanics or mechanics_for(list(effects), design.model.effective_mechanics)
    tool = NO_TOOL if tool_offset_mm is None else Tool(np.asarray(tool_offset_mm, dtype=float), np.zeros(3))
    return simulate_path_file(design, path_file, mechanics, hidden, markers, noise_mm, noise_deg, sessions, frame, tool,
                              repeats, seed, units_as_written)


def fk(design: Design | str | Path, rho_mm=None, alpha_deg=None, mechanics: str | None = None, loads=None) -> ForwardKinematics:
    """Forward kinematics along a path of commanded joint values from home, in order (the mechanics is path dependent).

    ``rho_mm`` and ``alpha_deg``: one configuration (n,) or a path (W, n);
    the robot starts at the design's home and moves along straight joint-space
    segments through them. The result's configuration 0 is home. A value left
    out stays at home for every waypoint; without joint values, just home (as with an empty path, (0, n)).
    ``mechanics``: rigid, transmission or distributed (default: the design's, with its effects); ``loads``
    (``core.loads.Loads``) in place of the design's.
    """
    import numpy as np

    design = _loaded(design)
    home = design.joints.home
    n = len(design.tubes)
    rho = np.atleast_2d(np.asarray(home.rho_mm if rho_mm is None else rho_mm, dtype=float))
    alpha = np.atleast_2d(np.asarray(home.alpha_deg if alpha_deg is None else alpha_deg, dtype=float))
    if rho_mm is None:
        rho = np.repeat(rho, len(alpha), axis=0)
    if alpha_deg is None:
        alpha = np.repeat(alpha, len(rho), axis=0)
    if rho.shape[-1] != n or alpha.shape != rho.shape:
        raise ValueError(f"rho_mm {rho.shape} and alpha_deg {alpha.shape}: expected the same shape, (n,) or (W, n), n = {n}")
    rho = np.vstack([home.rho_mm, rho])
    alpha = np.vstack([home.alpha_deg, alpha])
    return design.robot.forward_kinematics(rho, np.radians(alpha), mechanics, loads)


def jacobian(result: ForwardKinematics, k: int = -1, marker: str = "tip") -> np.ndarray:
    """The tip pose's Jacobian (6, 2n) at configuration k of an ``fk`` result, under its own model: rows the tip
    position [mm] and rotation [rad], columns rho_1..rho_n [mm] then alpha_1..alpha_n [rad] (``core.differential``).
    ``marker``: tip, end<i> or s=<mm> (a point along the backbone)."""
    from .core.differential import configuration_jacobian
    from .specs.measurements import parse_marker

    point = parse_marker(marker, len(result.configurations[0].rho))
    return configuration_jacobian(result, k % len(result.configurations), None if point.name == "tip" else (point.tube, point.s_mm))


def stability(result: ForwardKinematics, k: int = -1, rho_bounds_mm=None):
    """How far configuration k of an ``fk`` result is from a snap (``core.differential.Stability``): the smallest
    Hessian eigenvalue of eq. (3) and each tube's rotation, either way, to the next fold [rad]; with
    ``rho_bounds_mm`` (n, 2), each tube's translation to the next fold within them (eq. 3)."""
    from .core.differential import configuration_stability

    return configuration_stability(result, k % len(result.configurations), rho_bounds_mm)


def predictions(design: Design | str | Path, labels, rho_mm, alpha_deg, markers: list[str], mechanics: str | None = None,
                loads=None):
    """What the model predicts, without noise and in the base frame, at ``markers`` of each configuration of a
    path followed in order from home (labels, rho (W, n) [mm], alpha (W, n) [deg]): the measurement file's
    header and rows (docs/formats.md)."""
    from .analysis.simulation import measurement_table, simulate as run

    design = _loaded(design)
    values = design.calibration.parameters if design.calibration is not None else {}
    rows = [(label, r, a, markers) for label, r, a in zip(labels, rho_mm, alpha_deg)]
    return measurement_table(run(design, rows, mechanics or design.model.effective_mechanics, values, loads, 0.0, 0.0),
                             len(design.tubes))


def ik(design: Design | str | Path, target_mm, direction=None, start: str = "home", mechanics: str | None = None, starts: int = 8,
       seed: int = 0, tolerance_mm: float = 0.01, safe_paths: bool = False, snap_margin_deg: float = 5.0):
    """Joint values that put the tip at ``target_mm`` [mm, base frame] (``analysis.inverse.IkResult``), with the
    robot starting from the named configuration ``start``; each solution says whether the straight joint path from
    there reaches it without snapping, and with ``safe_paths`` one reached only through a snap carries the path
    that reaches it without (``analysis.safe_path.with_safe_paths``, keeping ``snap_margin_deg``)."""
    design = _loaded(design)
    from .analysis.inverse import solve_ik

    values = design.named_configuration(start)
    result = solve_ik(design, target_mm, direction, (values.rho_mm, values.alpha_deg), mechanics, starts, seed, tolerance_mm)
    if safe_paths:
        from .analysis.safe_path import with_safe_paths

        result = with_safe_paths(design, result, snap_margin_deg)
    return result


def ik_track(design: Design | str | Path, previous, target_mm, mechanics: str | None = None, tolerance_mm: float = 0.01):
    """One step of a control loop whose target moves: the joints that put the tip at ``target_mm`` [mm, base
    frame] from ``previous`` (an ``ik`` solution or the last step), on the branch the robot is on
    (``analysis.inverse.TrackStep``). No random starts and no path check (``ik`` does both)."""
    from .analysis.inverse import track_target

    return track_target(_loaded(design), previous, target_mm, mechanics, tolerance_mm)


def path(design: Design | str | Path, start="home", end=None, target_mm=None, mechanics: str | None = None,
         margin_deg: float = 5.0, mm_per_deg: float = 0.2, seconds: float = 60.0, progress=None):
    """``cannula path``: a joint path from ``start`` to ``end`` (each "home", a configuration of the design, or
    (rho_mm, alpha_deg)), or to the tip at ``target_mm`` [mm], that never snaps and keeps ``margin_deg`` to every
    fold (``analysis.safe_path.SafePath``: the path and its check, the straight path's, or why none exists).
    Length: sqrt(sum drho^2 + (mm_per_deg dalpha)^2) [mm]. None for a target no IK solution reaches."""
    from .analysis.safe_path import plan_safe_path, plan_to_target

    design = _loaded(design)
    mechanics = mechanics or design.model.effective_mechanics

    def values(which):
        if isinstance(which, str):
            v = design.named_configuration(which)
            return v.rho_mm, v.alpha_deg
        return which

    a = values(start)
    if target_mm is not None:
        return plan_to_target(design, *a, target_mm, mechanics, margin_deg, mm_per_deg, seconds, progress)
    return plan_safe_path(design, *a, *values(end), mechanics, margin_deg, mm_per_deg, seconds, progress)


def snap_map(design: Design | str | Path, rotate: int | None = None, against: int = 0, step_deg: float = 1.0,
             max_deg: float = 360.0, mechanics: str = "transmission", overlaps_mm=None, progress=None):
    """Where the robot snaps: tube ``rotate`` (0-based, default the innermost) turned against tube ``against``
    up to ``max_deg`` and back, at each of ``overlaps_mm`` (default: every overlap its translation limits reach,
    ``overlaps``) (``analysis.bifurcation.SnapMap``); ``progress(f)`` hears the fraction done."""
    design = _loaded(design)
    from .analysis.bifurcation import design_snap_map

    return design_snap_map(design, rotate, against, overlaps_mm, step_deg=step_deg, max_deg=max_deg, mechanics=mechanics,
                           progress=progress)


def overlaps(design: Design | str | Path, rotate: int, against: int) -> list[float]:
    """The curved overlaps [mm] of tubes ``rotate`` and ``against`` (0-based) that ``snap_map`` sweeps by default:
    those that translating tube ``rotate`` within its limits reaches (empty: none)."""
    design = _loaded(design)
    from .analysis.bifurcation import design_overlaps

    return design_overlaps(design, design.robot.tubes, rotate, against)


def beta_fit(observations):
    """Eq. (11)'s beta fitted to observed snaps (``specs.observations.SnapObservations``, or a file of them, as
    ``bifurcation --fit`` reads) by least squares (``analysis.bifurcation.BetaFit``)."""
    from .analysis.bifurcation import fit_beta
    from .specs.observations import read_snap_observations

    if isinstance(observations, (str, Path)):
        observations = read_snap_observations(observations)
    return fit_beta(observations.l2_mm, observations.alpha2_snap_deg, observations.alpha1_deg)


def tolerance(design: Design | str | Path, samples: int = 0, seed: int = 0, distribution: str = "paper"):
    """Eqs. (12)-(13): the ranges of b1, b2, beta, B (and the pair parameters of more tubes) that the design's
    tolerances imply, first order, and by Monte Carlo with ``samples`` > 0 (``analysis.tolerance.Propagation``).
    None when nothing in the design carries a tolerance."""
    design = _loaded(design)
    from .analysis.tolerance import propagate_linear, propagate_monte_carlo, quantities_from_design

    quantities = quantities_from_design(design)
    if quantities is None:
        return None
    result = propagate_linear(quantities, distribution)
    return propagate_monte_carlo(result, samples, seed) if samples else result


def tip_spread(propagation, samples: int, seed: int = 0, mechanics: str = "transmission", progress=None, executor=None):
    """The tip's spread [mm] at each named configuration of the design by Monte Carlo through the forward
    kinematics, for the tolerances of a ``tolerance`` result (``analysis.tolerance.tip_spread``); ``progress(f)``
    hears the fraction done, ``executor`` (``analysis.distribute``) shares the samples out."""
    from .analysis.tolerance import tip_spread as run

    return run(propagation.quantities, samples, seed, propagation.distribution, mechanics, progress=progress,
               executor=executor)


def snap_yield(propagation, samples: int, seed: int = 0, executor=None):
    """The share of tube sets made within the tolerances of a ``tolerance`` result that never snap within the
    joint limits (``analysis.tolerance.SnapYield``)."""
    from .analysis.tolerance import snap_yield as run

    return run(propagation.quantities, samples, seed, propagation.distribution, executor=executor)


def measurements(design: Design | str | Path, path: str | Path, allow_outside_limits: bool = False, units_as_written: bool = False,
                 skip_bad_rows: bool = False):
    """A measurement file (docs/formats.md), checked against the design (``specs.measurements.MeasurementSet``)."""
    design = _loaded(design)
    from .specs.measurements import read_measurements

    return read_measurements(design, path, allow_outside_limits=allow_outside_limits, units_as_written=units_as_written,
                             skip_bad_rows=skip_bad_rows)



def calibrate(design: Design | str | Path, data, mechanics: str | None = None, parameters: list[str] | None = None,
              progress=None, **options):
    """Fit the model to measurements (``analysis.calibration.CalibrationResult``) as ``cannula calibrate`` does:
    ``data`` a measurement file or a read one (``measurements``), ``parameters`` named as in ``core.parameters``
    (default: the design's effects', else the paper's choice), the design's mechanics and known loads, saved
    values as the start and saved offsets held (``analysis.calibration.fit_defaults``); other options as the
    fields of ``analysis.calibration.CalibrationOptions`` (given ones win). ``progress(text)`` hears of every
    iteration."""
    design = _loaded(design)
    from .analysis.calibration import calibrate as run, fit_defaults

    if isinstance(data, (str, Path)):
        data = measurements(design, data)
    fit_options = fit_defaults(design, parameters, **options)
    if mechanics is not None:
        fit_options = fit_options.replace(mechanics=mechanics)
    return run(design, data, fit_options, progress=progress)


def compare(measurements: str | Path, designs: list, noise_mm: float | None = None, folds: int = 5, seed: int = 0,
            units_as_written: bool = False, progress=None):
    """``cannula compare``: one measurement file fitted under each design (paths or loaded designs, in the order
    the loop made them) and cross-validated by ``folds`` folds of whole configurations
    (``analysis.compare.Comparison``); ``progress(text, fraction)`` hears of each fit. ``SpecError`` if the
    file has fewer configurations than folds."""
    from .analysis.compare import compare as run
    from .specs.errors import Problem
    from .specs.measurements import read_measurements

    if not designs:
        raise SpecError(str(measurements), [Problem("designs", "name at least one design file")])
    models = []
    for design in designs:
        name = design.name if _is_design(design) else Path(design).name
        design = _loaded(design)
        label = design.name if design.name not in [m[0] for m in models] else f"{design.name} ({name})"
        models.append((label, design, read_measurements(design, measurements, units_as_written=units_as_written)))
    count = models[0][2].configuration_count
    if count < folds:
        raise SpecError(str(measurements), [Problem("--folds", f"{count} configurations cannot fill {folds} folds")])
    return run(models, noise_mm, folds, seed, progress=progress)


def diagnose(design: Design | str | Path, data, candidates: list[str] | None = None, **options):
    """Which physical effect the model misses (``analysis.diagnosis.Diagnosis``): ``data`` a measurement file or a
    read one (``measurements``), ``candidates`` from ``core.effects.EFFECTS`` (default: all), other options as
    ``analysis.diagnosis.diagnose``."""
    design = _loaded(design)
    from .analysis.diagnosis import diagnose as run

    if isinstance(data, (str, Path)):
        data = measurements(design, data)
    return run(design, data, candidates=candidates, **options)


def optimize(design: Design | str | Path, vary: dict[str, tuple[float, float]] | None = None, targets: str | Path | None = None,
             objective: str = "yield", min_yield: float = 0.9, samples: int = 1000, seed: int = 0, snap_free: bool | None = None,
             **options):
    """Robust design optimisation (``analysis.optimize.OptimizeResult``): ``vary`` maps design-file paths to
    (low, high) (default: the design's ``[optimize]`` table), ``targets`` a target file; other options as
    ``analysis.optimize.optimize_design`` (``screen_samples``, ``executor``, ...)."""
    design = _loaded(design)
    from .analysis.optimize import design_variables, optimize_design, settings_for
    from .specs.paths import read_targets_csv

    variables = design_variables(design, list(vary) if vary is not None else None, dict(vary or {}))
    settings = settings_for(design, read_targets_csv(targets) if targets is not None else (), samples, seed, snap_free)
    return optimize_design(design, variables, settings, objective, min_yield, **options)


__all__ = ["SpecError", "effect", "parameter", "load_effects", "load", "check", "review", "fk", "jacobian", "stability", "ik", "ik_track", "snap_map",
           "tolerance", "measurements", "calibrate", "compare", "diagnose", "optimize", "plan", "simulate"]
