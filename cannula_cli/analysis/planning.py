"""Which configurations to measure: D-optimal plans and candidate-separating suggestions.

Candidate configurations are drawn uniformly (seeded) inside the joint
limits; the plan has the robot return home between them (waypoint rows), so
each is reached from home along a straight line and its prediction does not
depend on the plan's order. A candidate is kept only if the robot can be
measured there as the plan says (``safe_candidates``): the straight path from
home and back does not snap, and no single tube's rotation of less than the
snap margin ends the branch it sits on (eq. 3; a measurement a few degrees
from a fold is at the mercy of every error of the model).

``plan_for_effects`` (before any measurement): greedy D-optimal selection on
the effects' parameters with the measurement frame marginalised out: the
Fisher information of the selected points, F = J^T J / sigma^2 over the
effects' parameters and the six frame parameters; the criterion is
log det of its Schur complement on the effects' parameters, whose inverse is
their expected covariance.

``plan_revisits``: planned configurations measured again at the end, each
twice: from home as before (the rig's repeatability from one direction of
approach) and from a point beyond it (every joint that moved overshoots and
turns back: the gap between the two sides is hysteresis), so that a diagnosis
can judge the model against the rig's own floor.

``separating_configurations`` (after a diagnosis the data cannot settle): the
configurations where two fitted candidate models' predictions differ most,
in units of the noise: sum over markers of |p_A - p_B|^2 / sigma^2.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..core.differential import SNAP_MARGIN_DEG
from ..core.joints import joint_space_violations
from ..core.linalg import pinv
from ..core.parameters import nominal_values
from ..specs.design import Design
from ..specs.measurements import Marker, MeasurementSet
from ..core.model import Cannula
from .calibration import CalibrationOptions, calibration_problem, predict_many
from .workspace import followed_paths, joint_bounds, visits_from_home


def candidate_configurations(design: Design, count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Reachable joint values inside the limits: rho (N, n) [mm], alpha (N, n) [deg]."""
    tubes = design.robot.nominal
    rho_bounds, alpha_bounds = joint_bounds(design)
    rng = np.random.default_rng(seed)
    n = len(design.tubes)
    rho = rng.uniform(rho_bounds[:, 0], rho_bounds[:, 1], (count, n))
    alpha = np.round(rng.uniform(alpha_bounds[:, 0], alpha_bounds[:, 1], (count, n)), 1)
    keep = np.array([not joint_space_violations(tubes, r) for r in rho], dtype=bool)
    return np.round(rho[keep], 2), alpha[keep]




@dataclass(frozen=True)
class Candidates:
    """Configurations a plan may use: rho (N, n) [mm], alpha (N, n) [deg], each one's snap margin [deg], and how
    many drawn ones were left out because they break the joint space (a tube's curve or end inside the tube
    around it, eq. 1's ordering), because the path there or back snaps, or because they sit too near a fold."""

    rho_mm: np.ndarray
    alpha_deg: np.ndarray
    margin_deg: np.ndarray
    snapping: int
    near_a_fold: int
    outside_joint_space: int = 0
    # per kept configuration: None (the straight path from home and back), or the safe route's waypoints there and
    # back (K, 2n) [mm, deg] where the straight path snaps (``analysis.safe_path.routes_from_home``)
    routes: list | None = None

    @property
    def routed(self) -> int:
        return sum(r is not None for r in self.routes or [])


def path_mechanics(design: Design) -> str:
    """The model a plan's paths are checked for snaps with: eq. (3), or the rigid model (which never snaps)."""
    return "rigid" if design.model.effective_mechanics == "rigid" else "transmission"


def safe_candidates(design: Design, count: int, seed: int = 0, margin_deg: float = SNAP_MARGIN_DEG,
                    routes: bool = False) -> Candidates:
    """``candidate_configurations`` the robot reaches from home and leaves for home without a snap, each at least
    ``margin_deg`` from a fold (eq. 3 with the design's calibrated joints; the rigid model never snaps). With
    ``routes``, one whose straight path snaps is kept where a safe route there and back exists (one joint group at
    a time, or retracting first: ``analysis.safe_path.routes_from_home``), with that route."""
    rho, alpha = candidate_configurations(design, count, seed)
    outside = count - len(rho)
    if len(rho) == 0:
        return Candidates(rho, alpha, np.zeros(0), 0, 0, outside, [])
    visit = visits_from_home(design, rho, alpha, path_mechanics(design), back_home=True)
    snapped, margin = visit.snapped, visit.margin_deg.copy()
    near = ~snapped & (margin < margin_deg)
    keep = ~snapped & ~near
    way = [None] * len(rho)
    if routes and snapped.any():
        from .safe_path import routes_from_home

        for k, route in zip(np.flatnonzero(snapped), routes_from_home(design, rho[snapped], alpha[snapped], margin_deg)):
            if route is not None:
                way[k], margin[k], keep[k] = route[:2], route[2], True
    return Candidates(rho[keep], alpha[keep], margin[keep], int(snapped.sum()), int(near.sum()), outside,
                      [way[k] for k in np.flatnonzero(keep)])


def default_markers(n: int) -> list[Marker]:
    return [Marker("tip", tube=n - 1)] + [Marker(f"end{i + 1}", tube=i) for i in range(n - 1)]


def plan_data(design: Design, rho: np.ndarray, alpha_deg: np.ndarray, markers: list[Marker], labels=None,
              routes=None) -> MeasurementSet:
    """A measurement set with no positions: home, config 1, home, config 2, ... each with ``markers``; a
    configuration with a route (``Candidates.routes``) is reached and left through its waypoints."""
    home_rho, home_alpha = np.array(design.joints.home.rho_mm), np.array(design.joints.home.alpha_deg)
    n = len(home_rho)
    W = len(rho)
    labels = labels or [f"plan_{k + 1}" for k in range(W)]
    routes = routes or [None] * W
    rows_rho, rows_alpha, names, measured, at = [], [], [], [], []
    for k in range(W):
        there, back = routes[k] if routes[k] is not None else (np.zeros((0, 2 * n)), np.zeros((0, 2 * n)))
        rows_rho += [home_rho] + [q[:n] for q in there]
        rows_alpha += [home_alpha] + [q[n:] for q in there]
        names += [f"home before {labels[k]}"] + [f"on the way to {labels[k]}"] * len(there)
        measured += [False] * (1 + len(there))
        at.append(len(rows_rho))
        rows_rho += [rho[k]] + [q[:n] for q in back]
        rows_alpha += [alpha_deg[k]] + [q[n:] for q in back]
        names += [labels[k]] + [f"on the way back from {labels[k]}"] * len(back)
        measured += [True] + [False] * len(back)
    waypoint = np.repeat(np.array(at, dtype=int), len(markers))
    return MeasurementSet("plan", names, np.array(rows_rho, dtype=float), np.array(rows_alpha, dtype=float),
                          np.array(measured), waypoint, [m for _ in range(W) for m in markers],
                          np.zeros((len(waypoint), 3)), np.zeros(len(waypoint), dtype=int))


def point_jacobian(design: Design, data: MeasurementSet, mechanics: str, names: list[str], values: dict[str, float]) -> np.ndarray:
    """d residual / d (parameters in their own units, frame) at ``values`` and the identity frame, (M, 3, P + 6) [per mm
    of noise]: the calibration problem's own Jacobian, its fit coordinates mapped back to the parameters' units."""
    problem = calibration_problem(design, data, CalibrationOptions(mechanics, names, noise_mm=1.0, start_values=values,
                                                                   loads=design.robot.known_loads))
    P = problem.P
    _, J = problem.blocks_and_jacobian(problem.x_from(np.ones(P), problem.held))
    h = 1e-6
    dv_du = np.column_stack([(problem.values_from(1.0 + h * e) - problem.values_from(1.0 - h * e)) / (2 * h)
                             for e in np.eye(P)])
    J[..., :P] = J[..., :P] @ np.linalg.inv(dv_du)
    return J


def marginal_information(F: np.ndarray, P: int) -> np.ndarray:
    """Schur complement of the frame block: the information on the first P parameters (frame unknown)."""
    A, B, C = F[:P, :P], F[:P, P:], F[P:, P:]
    return A - B @ np.linalg.solve(C + 1e-12 * np.eye(C.shape[0]) * max(np.trace(C), 1.0), B.T)


def log_det(S: np.ndarray) -> float:
    sign, value = np.linalg.slogdet(S + 1e-12 * np.eye(len(S)) * max(np.trace(S), 1e-300))
    return float(value) if sign > 0 else -np.inf


NO_INFORMATION = 1e-10  # a parameter whose information is this small a share of the largest: the plan tells nothing of it


def unidentifiable(design: Design, names: list[str], S: np.ndarray, rho: np.ndarray, alpha_deg: np.ndarray) -> dict[str, str]:
    """The parameters the planned configurations cannot fix, each with why: its marginal information ``S``
    (frame marginalised) is zero to rounding, because the joint it belongs to never moves across the plan (its
    limits, or the plan) or because no planned marker moves with it."""
    from ..core.parameters import parameter_info

    diagonal = np.diag(S)
    top = max(float(np.max(diagonal)), 1e-300) if diagonal.size else 1e-300
    out = {}
    for i, name in enumerate(names):
        if diagonal[i] > NO_INFORMATION * top:
            continue
        info = parameter_info(name)
        joint = None
        if info.tube is not None and info.kind.split("_")[0] in ("rho", "alpha"):
            joint = info.kind.split("_")[0]
        if joint is not None:
            values = (rho if joint == "rho" else alpha_deg)[:, info.tube]
            unit = "mm" if joint == "rho" else "deg"
            low, high = joint_bounds(design)[0 if joint == "rho" else 1][info.tube]
            if low == high:
                out[name] = f"{joint}{info.tube + 1} never moves: its joint limits are {low:g} to {high:g} {unit}"
                continue
            if np.ptp(values) == 0:
                out[name] = f"{joint}{info.tube + 1} does not move across the planned configurations"
                continue
        out[name] = "no planned marker moves with it, the measurement frame taken out"
    return out


@dataclass
class Plan:
    rho_mm: np.ndarray
    alpha_deg: np.ndarray
    markers: list[Marker]
    names: list[str]
    criterion: float  # log det of the effects' marginal information
    expected_std: dict[str, float | None]  # each parameter's expected standard error (None: not identifiable)
    random_criterion: float  # the same criterion for random configurations (median of draws)
    gains: list[float]  # criterion after each added configuration
    margin_deg: np.ndarray  # each planned configuration's snap margin
    candidates: Candidates  # what the plan chose from
    not_identifiable: dict[str, str] = dataclasses.field(default_factory=dict)  # parameter: why the plan cannot fix it
    revisits: Revisits | None = None  # configurations measured again from both sides (``plan_revisits``)
    routes: list | None = None  # per planned configuration: None (straight from home and back) or its safe route

    @property
    def routed(self) -> list[int]:
        """The planned configurations (0-based) reached by a safe route because the straight path snaps."""
        return [k for k, r in enumerate(self.routes or []) if r is not None]


def plan_for_effects(design: Design, effects: list[str], budget: int, noise_mm: float = 0.5, candidates: int = 200,
                     seed: int = 0, random_draws: int = 20, markers: list[Marker] | None = None,
                     margin_deg: float = SNAP_MARGIN_DEG, routes: bool = True) -> Plan:
    """The best ``budget`` configurations to identify ``effects``' parameters (module docstring), measured at
    ``markers`` (default: the tip and every tube's end), among the safe candidates (``safe_candidates``; with
    ``routes``, also those a safe route reaches where the straight path snaps)."""
    from ..core.parameters import mechanics_for, parameters_for

    n = len(design.tubes)
    mechanics = mechanics_for(effects)
    names = parameters_for(effects, n)
    if not names:
        raise ValueError(f"the effects {effects} have no parameters for {n} tubes")
    values = nominal_values(design.robot.nominal, names)
    drawn = safe_candidates(design, candidates, seed, margin_deg, routes)
    if len(drawn.rho_mm) == 0:
        raise ValueError(f"none of {candidates} drawn configurations is reached from home without a snap and "
                         f"{margin_deg:g} deg from a fold ({drawn.outside_joint_space} outside the joint space, "
                         f"{drawn.snapping} snap on the way, {drawn.near_a_fold} nearer a fold); draw more "
                         "(--candidates), widen the joint limits or lower the margin (--snap-margin-deg)")
    rho, alpha = drawn.rho_mm, drawn.alpha_deg
    markers = markers or default_markers(n)
    data = plan_data(design, rho, alpha, markers, routes=drawn.routes)
    J = point_jacobian(design, data, mechanics, names, values) / noise_mm
    per_config = J.reshape(len(rho), len(markers) * 3, -1)
    infos = np.einsum("kmi,kmj->kij", per_config, per_config)
    P = len(names)
    chosen, F, gains = [], np.zeros(infos.shape[1:]), []
    for _ in range(min(budget, len(rho))):
        scores = [log_det(marginal_information(F + infos[k], P)) if k not in chosen else -np.inf for k in range(len(rho))]
        best = int(np.argmax(scores))
        chosen.append(best)
        F = F + infos[best]
        gains.append(scores[best])
    S = marginal_information(F, P)
    loose = unidentifiable(design, names, S, rho[chosen], alpha[chosen])
    tight = [i for i, k in enumerate(names) if k not in loose]
    covariance = np.full((P, P), np.nan)
    covariance[np.ix_(tight, tight)] = pinv(S[np.ix_(tight, tight)])
    rng = np.random.default_rng(seed + 1)
    random_scores = []
    for _ in range(random_draws):
        pick = rng.choice(len(rho), size=len(chosen), replace=False)
        random_scores.append(log_det(marginal_information(infos[pick].sum(axis=0), P)))
    return Plan(rho[chosen], alpha[chosen], markers, names, gains[-1],
                {k: None if k in loose else float(np.sqrt(max(covariance[i, i], 0.0))) for i, k in enumerate(names)},
                float(np.median(random_scores)), gains, drawn.margin_deg[chosen], drawn, not_identifiable=loose,
                routes=[drawn.routes[k] for k in chosen])


REVISIT_OVERSHOOT_MM = 5.0  # how far past a configuration a revisit from the other side goes before turning back
REVISIT_OVERSHOOT_DEG = 10.0  # wider than the dead bands (backlash, friction) it is meant to show


@dataclass(frozen=True)
class Revisits:
    """Planned configurations measured again (``plan_revisits``): their indices in the plan (K,), the point beyond
    each where the revisit from the other side turns back (K, n) [mm, deg], and how many planned configurations
    were passed over because that way leaves the joint space or snaps."""

    index: np.ndarray
    beyond_rho_mm: np.ndarray
    beyond_alpha_deg: np.ndarray
    passed_over: int


def plan_revisits(design: Design, rho: np.ndarray, alpha_deg: np.ndarray, count: int, routes: list | None = None) -> Revisits:
    """The first ``count`` planned configurations (in plan order) that can be revisited from both sides: from
    home (the first visit's direction), and from beyond (each joint that moves from home carried on by
    ``REVISIT_OVERSHOOT_MM`` or ``_DEG`` within its limits, then back), the way home -> beyond -> the
    configuration -> home inside the joint space and without a snap (eq. 3 with the design's calibrated joints);
    a configuration with a safe route (``Plan.routes``) is revisited along it: home -> its waypoints there ->
    beyond -> the configuration -> its waypoints back -> home."""
    n = len(design.tubes)
    home_rho, home_alpha = np.array(design.joints.home.rho_mm, dtype=float), np.array(design.joints.home.alpha_deg, dtype=float)
    rho_bounds, alpha_bounds = joint_bounds(design)
    beyond_rho = np.clip(rho + REVISIT_OVERSHOOT_MM * np.sign(rho - home_rho), rho_bounds[:, 0], rho_bounds[:, 1])
    beyond_alpha = np.clip(alpha_deg + REVISIT_OVERSHOOT_DEG * np.sign(alpha_deg - home_alpha),
                           alpha_bounds[:, 0], alpha_bounds[:, 1])
    if len(rho) == 0:
        return Revisits(np.zeros(0, dtype=int), np.zeros((0, n)), np.zeros((0, n)), 0)
    inside = np.array([not joint_space_violations(design.robot.nominal, r) for r in beyond_rho], dtype=bool)
    routes = routes or [None] * len(rho)
    home_q = np.concatenate([home_rho, home_alpha])
    ways = []
    for k, route in enumerate(routes):
        there, back = route if route is not None else (np.zeros((0, 2 * n)), np.zeros((0, 2 * n)))
        ways.append(np.concatenate([[home_q], there, [np.concatenate([beyond_rho[k], beyond_alpha[k]])],
                                    [np.concatenate([rho[k], alpha_deg[k]])], back, [home_q]]))
    W = max(len(w) for w in ways)
    ways = np.stack([np.concatenate([w, np.repeat(w[-1:], W - len(w), axis=0)]) for w in ways], axis=1)  # (W, K, 2n)
    _, _, _, snapped = followed_paths(design, ways[..., :n], ways[..., n:], path_mechanics(design))
    fit = inside & ~snapped
    chosen = np.flatnonzero(fit)[:count]
    looked_at = chosen[-1] + 1 if len(chosen) == count and count > 0 else len(rho)
    return Revisits(chosen, beyond_rho[chosen], beyond_alpha[chosen], int(np.sum(~fit[:looked_at])))


@dataclass
class Suggestion:
    rho_mm: np.ndarray
    alpha_deg: np.ndarray
    markers: list[Marker]
    separation: np.ndarray  # (N,) sum over markers of |p_A - p_B|^2 / sigma^2 at each suggested configuration
    random_separation: float  # the same for random configurations (mean per configuration)
    models: tuple[str, str]
    unsolved: int = 0  # candidates where a model had no solution (left out)


def separating_configurations(design: Design, first, second, count: int, noise_mm: float, candidates: int = 150,
                              seed: int = 0) -> Suggestion:
    """The ``count`` configurations where two fitted candidates (diagnosis Scores) disagree most."""
    n = len(design.tubes)
    drawn = safe_candidates(design, candidates, seed)
    rho, alpha = drawn.rho_mm, drawn.alpha_deg
    markers = default_markers(n)
    data = plan_data(design, rho, alpha, markers)
    nominal = design.robot.nominal
    loads = design.robot.known_loads
    points = []
    for score in (first, second):
        robot = Cannula(nominal, score.mechanics, score.values, loads)
        points.append(predict_many([robot], score.mechanics, data)[0].p_base)
    difference = np.sum((points[0] - points[1]) ** 2, axis=1) / noise_mm**2
    per_config = difference.reshape(len(rho), len(markers)).sum(axis=1)
    # a candidate where either model has no solution (a failed rod solve) is neither suggested nor averaged
    solved = np.flatnonzero(np.isfinite(per_config))
    order = solved[np.argsort(-per_config[solved])][:count]
    return Suggestion(rho[order], alpha[order], markers, per_config[order], float(per_config[solved].mean()),
                      (first.effects[-1], second.effects[-1]), len(rho) - len(solved))


def write_plan_csv(path, design: Design, rho: np.ndarray, alpha_deg: np.ndarray, markers: list[Marker], prefix: str = "plan",
                   revisits: Revisits | None = None, routes: list | None = None) -> None:
    """The plan in the measurement format, positions left empty for the lab; home waypoints between configurations
    (and a configuration's safe route, ``Plan.routes``, as waypoints there and back), then the ``revisits``: each
    configuration again from home (``<label>_again``) and from beyond it (a waypoint there, then
    ``<label>_from_beyond``), with the same joint values as written the first time."""
    import csv

    n = len(design.tubes)
    header = ["config"] + [c for i in range(1, n + 1) for c in (f"rho{i}_mm", f"alpha{i}_deg")] + ["marker", "x_mm", "y_mm", "z_mm"]
    home = [x for pair in zip(design.joints.home.rho_mm, design.joints.home.alpha_deg) for x in pair]

    def joints(r, a):
        return [f"{v:g}" for pair in zip(r, a) for v in pair]

    with open(path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)

        def visit(label, r, a, via=None, route=None):
            writer.writerow(["", *home, "", "", "", ""])
            for q in (route[0] if route is not None else []):
                writer.writerow(["", *joints(q[:n], q[n:]), "", "", "", ""])
            if via is not None:
                writer.writerow(["", *joints(*via), "", "", "", ""])
            for m in markers:
                writer.writerow([label, *joints(r, a), m.name, "", "", ""])
            for q in (route[1] if route is not None else []):
                writer.writerow(["", *joints(q[:n], q[n:]), "", "", "", ""])

        for k in range(len(rho)):
            visit(f"{prefix}_{k + 1}", rho[k], alpha_deg[k], route=None if routes is None else routes[k])
        if revisits is not None:
            for j, k in enumerate(revisits.index):
                route = None if routes is None else routes[k]
                visit(f"{prefix}_{k + 1}_again", rho[k], alpha_deg[k], route=route)
                visit(f"{prefix}_{k + 1}_from_beyond", rho[k], alpha_deg[k],
                      via=(revisits.beyond_rho_mm[j], revisits.beyond_alpha_deg[j]), route=route)
