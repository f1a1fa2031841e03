"""Robust design optimisation: tube sets that meet their requirements for the tubes a vendor ships.

A candidate design is the design file with its decision variables
(``[optimize] vary``, paths into the file) set to new values. Its
requirements, evaluated for every tolerance sample (a manufactured tube
set, drawn as ``cannula tolerance`` draws them, with the same seed for every
candidate so that candidates are compared on the same shop floor):

- **targets**: the tip reaches every target within ``target_tolerance_mm``
  (and its approach direction within ``direction_tolerance_deg``) inside the
  joint limits. The design's own tubes are solved by damped least squares
  from home and seeded random starts; each sample from the design's
  solution, so a sample passes when a local correction of its joints
  reaches the target (transmission model, eq. 3, every sample and target in
  one compiled batch). Whether the robot gets there without snapping along
  its path is the snap requirement's business, not this one's.
- **snap_free** (when ``[requirements] snap_free`` is set): no snap within
  the joint limits (``tolerance.snap_screen``: each pair rotated as far as
  the alpha limits allow at the largest curved overlap, plus
  ``min_stability_margin_deg`` when the design states one), decided by the
  closed form of eq. (11) where it is exact and far from the limit, by
  continuation otherwise (``tolerance.samples_that_snap_screened``).
- **clearance** and **strain**: the sampled diameters keep
  ``min_clearance_mm`` between nested tubes; the sampled curvatures and
  diameters keep |k| od / 2 below each material's recoverable strain.

The yield is the share of the samples that can exist (``tolerance.physical``)
meeting every requirement, with its 95 % Wilson interval. The design's own
values must also pass every rule ``cannula check`` applies.

Search: the starting design and a seeded Latin hypercube in the bounds, then
a pattern search from the best (each variable up and down by a step that
halves when no move improves), candidates of a round evaluated side by side
(a local process pool, or a Dask cluster). The search screens candidates with
``screen_samples``; the start and the result are re-evaluated with ``samples``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..specs.design import OPTIMIZE_PATH, Design, tolerance_interval
from ..specs.paths import Target
from .tolerance import (sampled_tube_set, draw_samples, physical, quantities_from_design, samples_that_snap_screened,
                        snap_screen, wilson_interval)
from .distribute import run_map
from .workspace import joint_bounds

DEFAULT_RELATIVE_BOUND = 0.2  # a varied value without bounds may move +-20 %
REACH_RANDOM_STARTS = 12
INVALID_RULES = 1000  # a candidate that is no valid design counts as failing this many rules
REACH_TOLERANCE_MM = 0.05  # the reach solver stops at a tenth of this (far inside any target tolerance)


@dataclass(frozen=True)
class DesignVariable:
    """One decision variable: a value of the design file (``path``) and its bounds, in the value's units."""

    path: str
    tube: int
    section: int | None
    name: str
    low: float
    high: float

    def value(self, design: Design) -> float:
        tube = design.tubes[self.tube]
        return float(getattr(tube if self.section is None else tube.sections[self.section], self.name))


def design_variables(design: Design, vary: list[str] | None = None,
                     bounds: dict[str, tuple[float, float]] | None = None) -> list[DesignVariable]:
    """The decision variables: ``vary`` and ``bounds`` as given (e.g. on the command line) or the design's
    ``[optimize]`` table; a variable without bounds moves +-``DEFAULT_RELATIVE_BOUND`` of its value.
    ValueError names a path the design has not."""
    spec = design.optimize
    vary = list(vary if vary is not None else (spec.vary if spec is not None else []))
    given = {**(spec.bounds if spec is not None else {}), **(bounds or {})}
    out = []
    for path in vary:
        problem = design.optimize_path_problem(path)
        if problem:
            raise ValueError(problem)
        match = OPTIMIZE_PATH.match(path)
        tube = int(match.group(1))
        section = None if match.group(3) is None else int(match.group(3))
        name = match.group(2) or match.group(4)
        variable = DesignVariable(path, tube, section, name, 0.0, 0.0)
        value = variable.value(design)
        if path not in given and value == 0:
            raise ValueError(f"{path}: the design's value is 0, so +-{100 * DEFAULT_RELATIVE_BOUND:g} % of it is no range; "
                             "give its bounds")
        low, high = given.get(path, (value - DEFAULT_RELATIVE_BOUND * abs(value), value + DEFAULT_RELATIVE_BOUND * abs(value)))
        if not low < high:
            raise ValueError(f"{path}: bounds [{low:g}, {high:g}]: expected low < high")
        if not low <= value <= high:
            raise ValueError(f"{path}: bounds [{low:g}, {high:g}] do not contain the design's value {value:g}; the search "
                             "starts from the design as it is")
        out.append(DesignVariable(path, tube, section, name, float(low), float(high)))
    if len({v.path for v in out}) != len(out):
        raise ValueError(f"vary names a value twice: {vary}")
    return out


def design_with_values(design: Design, variables: list[DesignVariable], values) -> Design:
    """The design with each variable set to its value (a range tolerance moves with its value, keeping its
    width). Raises the design's own validation error when the values make a design that cannot exist."""
    data = design.model_dump()
    for variable, value in zip(variables, values):
        owner = data["tubes"][variable.tube]
        if variable.section is not None:
            owner = owner["sections"][variable.section]
        shift = float(value) - owner[variable.name]
        owner[variable.name] = float(value)
        tolerance = owner.get("tolerance", {}).get(variable.name)
        if isinstance(tolerance, (tuple, list)):
            owner["tolerance"][variable.name] = (tolerance[0] + shift, tolerance[1] + shift)
    return Design.model_validate(data)


@dataclass(frozen=True)
class Settings:
    """What a candidate is held to, and how it is sampled."""

    targets: tuple[Target, ...] = ()
    target_tolerance_mm: float = 0.5
    direction_tolerance_deg: float = 5.0
    samples: int = 1000
    seed: int = 0
    distribution: str = "paper"
    snap_free: bool = False
    margin_deg: float = 0.0


def settings_for(design: Design, targets=(), samples: int = 1000, seed: int = 0, snap_free: bool | None = None,
                 distribution: str = "paper") -> Settings:
    """The settings a design states (``[optimize]`` tolerances, ``[requirements]`` snap rule and margin),
    with the given targets and sampling; ``snap_free`` None: as the design's requirements say."""
    spec = design.optimize
    return Settings(targets=tuple(targets), target_tolerance_mm=spec.target_tolerance_mm if spec else 0.5,
                    direction_tolerance_deg=spec.direction_tolerance_deg if spec else 5.0, samples=samples, seed=seed,
                    distribution=distribution,
                    snap_free=design.requirements.snap_free if snap_free is None else snap_free,
                    margin_deg=design.requirements.min_stability_margin_deg or 0.0)


@dataclass
class Evaluation:
    """One candidate's requirements over its tolerance samples."""

    values: list[float]
    feasible: bool  # the values make a valid design whose own tubes pass every check rule
    reason: str  # why not, when not
    samples: int = 0
    kept: int = 0  # samples that can exist
    passed: int = 0
    requirement_pass: dict[str, float] = field(default_factory=dict)  # share of kept samples passing each requirement
    nominal_reached: list[bool] = field(default_factory=list)  # per target, the design's own tubes
    cost: dict[str, float] = field(default_factory=dict)  # strain (share of the limit), length_mm
    solutions: list[list[float]] = field(default_factory=list)  # per target, the design's joint values (rho mm, alpha rad)
    rules_failed: int = 0  # check rules the design's own values fail
    sample_kept: np.ndarray | None = field(default=None, compare=False, repr=False)  # (samples,) which can exist
    sample_passed: np.ndarray | None = field(default=None, compare=False, repr=False)  # (samples,) which meet every requirement

    @property
    def yield_share(self) -> float:
        """The share of the samples that can exist meeting every requirement; 0 for an infeasible design."""
        return self.passed / self.kept if self.kept and self.feasible else 0.0

    @property
    def progress(self) -> float:
        """How near an infeasible or zero-yield candidate is to passing (the search's second criterion): the
        mean share of samples passing each requirement, and the share of targets the design's tubes reach."""
        parts = list(self.requirement_pass.values())
        if self.nominal_reached:
            parts.append(float(np.mean(self.nominal_reached)))
        return float(np.mean(parts)) - self.rules_failed if parts else -float(self.rules_failed)

    @property
    def interval(self) -> tuple[float, float]:
        if not self.kept:
            return 0.0, 0.0
        low, high = wilson_interval(self.passed, self.kept)
        return max(0.0, low), min(1.0, high)


def _validation_reason(exc: Exception) -> str:
    """The first problem of a design that failed validation, with where it is."""
    errors = getattr(exc, "errors", None)
    if callable(errors):
        first = errors()[0]
        where = ".".join(str(part) for part in first.get("loc", ()))
        return f"{where}: {first.get('msg', '')}" if where else str(first.get("msg", ""))
    return str(exc)


def design_cost(design: Design) -> dict[str, float]:
    """The cost objectives of a design: the largest share of a tube's recoverable strain its straightening
    uses (|k| od / 2 over ``max_strain``), and the sum of the tube lengths [mm]."""
    strain = max(abs(s.curvature_per_mm) * t.od_mm / 2.0 / t.material.max_strain for t in design.tubes for s in t.sections)
    length = sum(t.transmission_mm + sum(s.length_mm for s in t.sections) for t in design.tubes)
    return {"strain": float(strain), "length_mm": float(length)}


def evaluate(design: Design, variables: list[DesignVariable], values, settings: Settings) -> Evaluation:
    """The candidate ``values``: its check rules, then every requirement for every tolerance sample."""
    from .design_rules import snap_rule, stability_margin_rule, static_rules

    values = [float(v) for v in values]
    try:
        candidate = design_with_values(design, variables, values)
    except Exception as exc:  # noqa: BLE001  a candidate that cannot exist is infeasible, not a crash
        # ranked below every design that exists (``progress``)
        return Evaluation(values, False, f"not a valid design: {_validation_reason(exc)}", rules_failed=INVALID_RULES)
    cost = design_cost(candidate)
    # the rules of ``cannula check``, the snap rule as the settings ask (--allow-snaps overrides the design's)
    rules = static_rules(candidate) + stability_margin_rule(candidate)
    if settings.snap_free:
        rules += snap_rule(candidate.model_copy(update={"requirements": candidate.requirements.model_copy(update={"snap_free": True})}))
    failed = [r for r in rules if not r.passed]
    reason = f"{failed[0].rule}: {failed[0].message}" if failed else ""
    quantities = quantities_from_design(candidate)
    if quantities is None:
        sets = [candidate.robot.tubes] * settings.samples
    else:
        x = draw_samples(quantities, settings.samples, settings.seed, settings.distribution)
        sets = [candidate.robot.with_nominal(sampled_tube_set(quantities, sample)).tubes for sample in x]
    kept = np.array([physical(t) for t in sets], dtype=bool)
    passes = {"clearance": _clearance_ok(candidate, sets), "strain": _strain_ok(candidate, sets)}
    if settings.snap_free:
        snapped, dropped, nominal_snaps = samples_that_snap_screened(candidate, sets, snap_screen(candidate, settings.margin_deg))
        if nominal_snaps and not reason:
            reason = "the design's own tubes snap within the joint limits" + (
                f" (with a {settings.margin_deg:g} deg margin)" if settings.margin_deg else "")
        kept &= ~dropped
        passes["snap_free"] = ~snapped
    nominal_reached, solutions = [], []
    if settings.targets:
        reached, nominal_reached, solutions = _reach(candidate, sets, kept, settings)
        if not all(nominal_reached) and not reason:
            missed = [t.label for t, ok in zip(settings.targets, nominal_reached) if not ok]
            reason = f"the design's own tubes do not reach {', '.join(missed)}"
        passes["targets"] = reached
    every = np.logical_and.reduce([kept] + list(passes.values()))
    share = {name: float(np.mean(ok[kept])) if kept.any() else 0.0 for name, ok in passes.items()}
    return Evaluation(values, not reason, reason, len(sets), int(kept.sum()), int(every.sum()), share, nominal_reached,
                      cost, solutions, len(failed), kept, every)


def _clearance_ok(design: Design, sets) -> np.ndarray:
    need = design.requirements.min_clearance_mm
    return np.array([all(t.tubes[i - 1].id - t.tubes[i].od >= need - 1e-12 for i in range(1, t.n)) for t in sets], dtype=bool)


def _strain_ok(design: Design, sets) -> np.ndarray:
    limits = [t.material.max_strain for t in design.tubes]
    return np.array([all(abs(k) * tube.od / 2.0 <= limit for tube, limit in zip(t.tubes, limits) for k in tube.section_curvatures)
                     for t in sets], dtype=bool)


def _reach(design: Design, sets, kept: np.ndarray, settings: Settings):
    """Per sample (S,): every target reached; per target: whether the design's own tubes reach it, and where."""
    robot = design.robot
    n = robot.n
    rho_bounds, alpha_bounds = joint_bounds(design)
    low = np.concatenate([rho_bounds[:, 0], np.radians(alpha_bounds[:, 0])])
    high = np.concatenate([rho_bounds[:, 1], np.radians(alpha_bounds[:, 1])])
    targets = settings.targets
    T = len(targets)
    # the design's own tubes: home and seeded random starts for every target, one batch
    rng = np.random.default_rng(settings.seed)
    home = np.concatenate([design.joints.home.rho_mm, np.radians(design.joints.home.alpha_deg)])
    starts = np.vstack([home] + [rng.uniform(low, high) for _ in range(REACH_RANDOM_STARTS)])
    q0 = np.repeat(starts[None], T, axis=0).reshape(-1, 2 * n)
    which = np.repeat(np.arange(T), len(starts))
    q, psi, position_error, angle_error = _reach_batch([robot.tubes], np.zeros(len(q0), dtype=np.int64), q0, which, targets,
                                                       low, high)
    ok = (position_error <= settings.target_tolerance_mm) & (angle_error <= settings.direction_tolerance_deg)
    score = np.where(ok, 0.0, 1.0) * 1e9 + position_error
    nominal_reached, solutions, branches = [], [], []
    for t in range(T):
        mine = np.flatnonzero(which == t)
        best = mine[np.argmin(score[mine])]
        nominal_reached.append(bool(ok[best]))
        solutions.append(q[best].tolist())
        branches.append(psi[best])
    if not all(nominal_reached):
        return np.zeros(len(sets), dtype=bool), nominal_reached, solutions
    index = np.flatnonzero(kept)
    reached = np.zeros(len(sets), dtype=bool)
    if index.size:
        rows = np.repeat(np.arange(index.size), T)
        q0 = np.tile(np.array(solutions), (index.size, 1))
        which = np.tile(np.arange(T), index.size)
        # each sample starts on the design's own branch at the design's solution (path dependence: restarting the
        # equilibrium at psi = alpha could land on another branch)
        psi0 = np.tile(np.array(branches), (index.size, 1))
        _, _, position_error, angle_error = _reach_batch([sets[j] for j in index], rows, q0, which, targets, low, high, psi0)
        ok = (position_error <= settings.target_tolerance_mm) & (angle_error <= settings.direction_tolerance_deg)
        reached[index] = ok.reshape(index.size, T).all(axis=1)
    return reached, nominal_reached, solutions


def _reach_batch(tube_sets, rows, q0, which, targets, low, high, psi0=None):
    """``inverse.descend_compiled`` for N problems: tube set ``rows[k]``, joints q0[k] = (rho [mm], alpha [rad])
    on the branch of psi0[k] (default: the minimum nearest psi = alpha), target ``targets[which[k]]``. Returns
    the joints, the tube angles, the position errors [mm] and the direction errors [deg] (0 without a
    direction)."""
    from .inverse import descend_compiled

    q0 = np.asarray(q0, dtype=float)
    n = tube_sets[0].n
    point = np.array([targets[w].point_mm for w in which], dtype=float)
    direction = np.array([np.full(3, np.nan) if targets[w].direction is None else targets[w].direction for w in which],
                         dtype=float)
    psi0 = q0[:, n:].copy() if psi0 is None else np.asarray(psi0, dtype=float)
    q, psi, T = descend_compiled(tube_sets, rows, q0, psi0, point, direction, low, high, REACH_TOLERANCE_MM)
    position_error = np.linalg.norm(T[:, :3, 3] - point, axis=1)
    pointed = np.all(np.isfinite(direction), axis=1)
    unit = np.where(pointed[:, None], direction, 1.0)
    unit /= np.linalg.norm(unit, axis=1)[:, None]
    cosine = np.clip(np.einsum("ni,ni->n", T[:, :3, 2], unit), -1.0, 1.0)
    angle_error = np.where(pointed, np.degrees(np.arccos(cosine)), 0.0)
    return q, psi, position_error, angle_error


@dataclass
class OptimizeResult:
    variables: list[DesignVariable]
    objective: str
    min_yield: float
    start: Evaluation  # at ``samples``
    best: Evaluation  # at ``samples``
    history: list[tuple[int, Evaluation]]  # (round, evaluation at the screening samples), in order
    sensitivity: list[dict]  # per toleranced quantity: the yield with its tolerance halved
    screen_samples: int
    settings: Settings

    @property
    def improved(self) -> bool:
        return objective_key(self.best, self.objective, self.min_yield) < objective_key(self.start, self.objective, self.min_yield)


def objective_key(e: Evaluation, objective: str, min_yield: float) -> tuple:
    """Smaller is better: feasible first (infeasible ones by their ``progress``); then the yield (``yield``,
    ties by ``progress``), or the shortfall below ``min_yield`` and then the cost (``strain``, ``length``)."""
    if not e.feasible:
        return (1, -e.progress, 0.0)
    if objective == "yield":
        return (0, -e.yield_share, -e.progress)
    cost = e.cost["strain" if objective == "strain" else "length_mm"]
    return (0, max(0.0, min_yield - e.yield_share), cost)


def drawing_value(value: float) -> float:
    """A value as a drawing states it: four significant digits (what the search evaluates and writes)."""
    return float(f"{value:.4g}")


def run_evaluations(design, variables, points, settings, executor=None) -> list[Evaluation]:
    """``evaluate`` for many candidates: one after another, or mapped over ``executor``
    (``analysis.distribute``)."""
    points = [list(map(float, p)) for p in points]
    n = len(points)
    return run_map(evaluate, [[design] * n, [variables] * n, points, [settings] * n], executor)


def optimize_design(design: Design, variables: list[DesignVariable], settings: Settings, objective: str = "yield",
                    min_yield: float = 0.9, screen_samples: int = 200, initial: int | None = None, max_rounds: int = 10,
                    executor=None, progress=None) -> OptimizeResult:
    """Search the bounds for the best candidate (module docstring)."""
    if not variables:
        raise ValueError("nothing to vary: give [optimize] vary in the design or --vary")
    d = len(variables)
    low = np.array([v.low for v in variables])
    high = np.array([v.high for v in variables])
    span = high - low
    x0 = np.clip([v.value(design) for v in variables], low, high)
    screen = replace(settings, samples=min(screen_samples, settings.samples))
    rng = np.random.default_rng(settings.seed)
    count = initial if initial is not None else 4 * d
    # a Latin hypercube: each variable's range cut in ``count`` strata, one point per stratum
    strata = np.stack([rng.permutation(count) for _ in range(d)], axis=1)
    def drawn(p):  # a candidate the search makes is stated to drawing precision, inside the bounds
        return np.clip([drawing_value(x) for x in p], low, high)

    points = [x0] + [drawn(p) for p in low + (strata + rng.uniform(size=(count, d))) / count * span]
    history: list[tuple[int, Evaluation]] = []

    def key(e):
        return objective_key(e, objective, min_yield)

    def report(text):
        if progress is not None:
            progress(text)

    evaluations = run_evaluations(design, variables, points, screen, executor)
    history += [(0, e) for e in evaluations]
    best = min(evaluations, key=key)
    report(f"start and {count} spread candidates: best yield {best.yield_share:.3f}")
    step = 0.25 * span
    for round_index in range(1, max_rounds + 1):
        if np.all(step < 0.01 * span):
            break
        centre = np.array(best.values)
        neighbours = []
        for k in range(d):
            for sign in (1.0, -1.0):
                p = centre.copy()
                p[k] = p[k] + sign * step[k]
                p = drawn(p)
                if not np.allclose(p, centre):
                    neighbours.append(p)
        evaluations = run_evaluations(design, variables, neighbours, screen, executor) if neighbours else []
        history += [(round_index, e) for e in evaluations]
        challenger = min(evaluations, key=key) if evaluations else None
        if challenger is not None and key(challenger) < key(best):
            best = challenger
        else:
            step = step / 2.0
        report(f"round {round_index}: best yield {best.yield_share:.3f} (screen of {screen.samples} samples)")
    final = run_evaluations(design, variables, [x0, best.values], settings, executor)
    start_full, best_full = final
    if key(start_full) < key(best_full):  # the screen's winner is not better on the full sample: keep the start
        best_full = start_full
    report(f"final yields on {settings.samples} samples: start {start_full.yield_share:.3f}, result {best_full.yield_share:.3f}")
    sensitivity = tolerance_sensitivity(design_with_values(design, variables, best_full.values), settings, executor) \
        if best_full.feasible else []
    report("tolerance sensitivity done")
    return OptimizeResult(variables, objective, min_yield, start_full, best_full, history, sensitivity, screen.samples, settings)


def paired_gain(base: Evaluation, other: Evaluation, z: float = 1.96) -> tuple[float, float, float]:
    """The yield's change from ``base`` to ``other`` drawn from the same random numbers, and its 95 % interval:
    per sample the difference of passing (-1, 0, 1) over the samples both keep, its mean plus or minus z standard
    errors. (The shares over each one's own kept samples can differ from the mean a little.)"""
    if base.sample_passed is None or other.sample_passed is None or len(base.sample_passed) != len(other.sample_passed):
        return other.yield_share - base.yield_share, float("nan"), float("nan")
    both = base.sample_kept & other.sample_kept
    if not both.any():
        return other.yield_share - base.yield_share, float("nan"), float("nan")
    d = other.sample_passed[both].astype(float) - base.sample_passed[both].astype(float)
    half = z * float(np.std(d, ddof=1)) / np.sqrt(len(d)) if len(d) > 1 else float("nan")
    gain = other.yield_share - base.yield_share
    return gain, gain - half, gain + half


def tolerance_sensitivity(design: Design, settings: Settings, executor=None, top: int | None = None) -> list[dict]:
    """Which tolerance limits the yield: the yield with each toleranced quantity's tolerance halved (the same
    random numbers otherwise), largest gain first, each gain with its paired 95 % interval (``paired_gain``) and
    whether that interval excludes zero."""
    quantities = quantities_from_design(design)
    if quantities is None:
        return []
    base = evaluate(design, [], [], settings)
    tightened = [_halved(design, item.key) for item in quantities.items]
    results = run_evaluations_of_designs(tightened, settings, executor)
    out = []
    for item, e in zip(quantities.items, results):
        gain, low, high = paired_gain(base, e)
        out.append({"quantity": item.name, "unit": item.unit, "yield": e.yield_share, "gain": gain,
                    "gain_ci95": [low, high], "significant": bool(np.isfinite(low) and (low > 0 or high < 0))})
    out.sort(key=lambda r: -r["gain"])
    return out[:top] if top else out


def run_evaluations_of_designs(designs: list[Design], settings: Settings, executor=None) -> list[Evaluation]:
    n = len(designs)
    return run_map(evaluate, [designs, [[]] * n, [[]] * n, [settings] * n], executor)


def _halved(design: Design, key: tuple) -> Design:
    """The design with one tolerance halved about its nominal (a range keeps its middle)."""
    i, name, section = key
    data = design.model_dump()
    tube = data["tubes"][i]
    if name in ("E_GPa", "G_GPa", "poisson"):
        owner, nominal = tube["material"], tube["material"][name]
    elif section is None:
        owner, nominal = tube, tube[name]
    else:
        owner, nominal = tube["sections"][section], tube["sections"][section][name]
    if name == "poisson" and nominal is None:
        nominal = design.tubes[i].material.nu
    lo, hi = tolerance_interval(owner["tolerance"][name], nominal)
    middle, half = 0.5 * (lo + hi), 0.25 * (hi - lo)
    owner["tolerance"][name] = (middle - half, middle + half) if isinstance(owner["tolerance"][name], (tuple, list)) else half
    return Design.model_validate(data)
