"""The model along a measured path: the predictions a fit compares with the measurements.

``predict_many`` runs candidate robots (``core.model.Cannula``) along the
measured joint path in row order: eq. (3)'s continuation as one batch, the
rod model one robot at a time. The rod model's finite-difference neighbours
are solved at the measured waypoints from a solution already found
(``predict_rod_near``, ``predict_rod_columns``), so that a step in the
parameters stays on the branch the path is on.
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from ...core.continuation import BRANCH_JUMP_LIMIT_RAD, Snap
from ...core.equilibrium import follow_paths
from ...core.forward import uses_rod_model
from ...core.kinematics import Exits, exit_arc_lengths, exits_from_points, marker_frames, marker_tubes, tube_exits
from ...core.loads import NO_LOADS, Loads
from ...core.model import Cannula
from ...core.parameter_names import LOAD_PARAMETERS
from ...core.parameters import checked_mechanics
from ...core.tubes import TubeSet
from ...specs.measurements import MeasurementSet

# continuation steps along measured paths, longer than fk's 2 deg: each snap is bisected anyway, and the tube
# angles at the waypoints equal fk's to 1e-15 rad (eq. 3) on the paper's protocol. The rod model's steps are
# Newton solves with a fold test; at 5 deg they stay on the branch fk follows on random paths, at 15 deg not always
CONTINUATION_STEP_RAD = np.radians(5.0)
CONTINUATION_STEP_MM = 5.0
ROD_CONTINUATION_STEP_RAD = np.radians(5.0)
SNAP_RESOLUTION_RAD = 1e-2  # where a snap happens does not change the states measured after it


@dataclass(frozen=True)
class Prediction:
    """The model along a measured path: points (M, 3) [mm, base frame] with their frames (M, 3, 3) (each the
    material frame of the marker's tube, ``core.kinematics``), tube angles (W, n) [rad]."""

    p_base: np.ndarray
    R_base: np.ndarray
    theta: np.ndarray
    stable: np.ndarray
    snaps: list[Snap]
    rho_mm: np.ndarray | None = None  # (W, n) the translations the robot had (offsets applied)
    backbones: list[np.ndarray] | None = None  # the rod model's backbone (P, 3) at each measured waypoint
    rod_x: np.ndarray | None = None  # (W, U) the rod model's shooting unknowns at each waypoint, on the branch followed
    exits: Exits | None = None  # the rod model's frames where each tube leaves the one around it (placement effects)


PREDICTION_CACHE_POINTS = 4_000_000  # predicted points a fit keeps (about 100 bytes each)


class PredictionCache:
    """Predictions by key, the least recently used dropped once more than ``PREDICTION_CACHE_POINTS`` points
    are kept, never fewer than ``minimum`` predictions: one prediction of a long path is large (100,000
    configurations x 4 markers: 40 MB), and a fit reuses only its latest few."""

    def __init__(self, points_each: int, minimum: int):
        self._items: OrderedDict = OrderedDict()
        self.limit = max(minimum, PREDICTION_CACHE_POINTS // max(points_each, 1))

    def __contains__(self, key) -> bool:
        return key in self._items

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, key):
        self._items.move_to_end(key)
        return self._items[key]

    def get(self, key, default=None):
        return self[key] if key in self._items else default

    def __setitem__(self, key, value) -> None:
        self._items[key] = value
        self._items.move_to_end(key)
        while len(self._items) > self.limit:
            self._items.popitem(last=False)

    def items(self):
        return self._items.items()


def solved_one_by_one(mechanics: str, names: list[str], loads: Loads) -> bool:
    """Whether a fit of parameters ``names`` under known ``loads`` solves the rod model, one robot at a time
    (``predict_many``): the distributed mechanics, any load, or a load among the parameters."""
    return loads.any or any(name in LOAD_PARAMETERS for name in names) or uses_rod_model(mechanics, NO_LOADS)


def path_joints(robot: Cannula, data: MeasurementSet) -> tuple[np.ndarray, np.ndarray]:
    """The joint values (W, n) [mm, rad] the robot really had along the measured path (``Cannula.joints``)."""
    return robot.joints(data.rho_mm, np.radians(data.alpha_deg))


def marker_columns(data: MeasurementSet) -> tuple[np.ndarray, np.ndarray]:
    """Each point's marker as the kinematics takes it: its tube (M,) (-1 for a point at an arc length) and that
    arc length (M,) [mm] (NaN for a tube's end)."""
    tube = np.array([-1 if m.tube is None else m.tube for m in data.markers], dtype=int)
    s = np.array([np.nan if m.s_mm is None else m.s_mm for m in data.markers])
    return tube, s


def as_observed(prediction: Prediction, data: MeasurementSet, robot: Cannula) -> Prediction:
    """The markers where the tracker sees them: the robot's placement effects (at each marker's actual joints and
    the model's exits: the rod model's own, else eq. (4)'s at the predicted tube angles) and observation effects
    applied (a tool on the tip: p + R o)."""
    if not robot.observed:
        return prediction
    rho, alpha = path_joints(robot, data)
    w = data.point_waypoint
    exits = prediction.exits
    if exits is None and robot.placed:
        if prediction.rod_x is not None:
            raise RuntimeError("a rod-model prediction of a placed robot is made with its exits (rod_markers)")
        exits = tube_exits(robot.tubes, rho[w], prediction.theta[w], *marker_columns(data), alpha[w])
    p, R = robot.observe(prediction.p_base, prediction.R_base, [m.name for m in data.markers], rho[w], alpha[w], exits)
    return dataclasses.replace(prediction, p_base=p, R_base=R)


def predict_many(robots: list[Cannula], mechanics: str, data: MeasurementSet, rod: bool = False) -> list[Prediction]:
    """``predict`` for many candidate robots (``core.model.Cannula``, their parameter values applied): the eq. (3)
    continuation runs them as one batch, the rod model one by one.

    With ``rod`` every robot is solved with the rod model, loaded or not: a fit whose parameters are loads
    must not compare eq. (3) at zero load with the rod model at a small one.
    """
    joints = [path_joints(m, data) for m in robots]
    rho_paths = np.stack([rho for rho, _ in joints], axis=1)
    alpha_paths = np.stack([alpha for _, alpha in joints], axis=1)
    checked_mechanics(mechanics)
    if rod or uses_rod_model(mechanics, NO_LOADS) or any(m.loads.any for m in robots):
        return [as_observed(predict_rod_path(m.tubes, data, rho_paths[:, j], alpha_paths[:, j], mechanics, m.loads,
                                             m.placed), data, m)
                for j, m in enumerate(robots)]
    tube_sets = [m.tubes for m in robots]
    if mechanics == "rigid":
        theta, stable, snaps = alpha_paths, np.ones(alpha_paths.shape[:2], dtype=bool), []
    else:
        solution = follow_paths(tube_sets, rho_paths, alpha_paths, max_step_rad=CONTINUATION_STEP_RAD,
                                max_step_mm=CONTINUATION_STEP_MM, snap_resolution_rad=SNAP_RESOLUTION_RAD, snap_energies=False)
        theta, stable, snaps = solution.psi, solution.stable, solution.snaps
    w = data.point_waypoint
    tube, s = marker_columns(data)
    out = []
    for j, tubes in enumerate(tube_sets):
        T = marker_frames(tubes, rho_paths[w, j], theta[w, j], tube, s, alpha_paths[w, j])
        out.append(as_observed(Prediction(T[:, :3, 3], T[:, :3, :3], theta[:, j], stable[:, j],
                                           [sn for sn in snaps if sn.path_index == j], rho_paths[:, j]),
                                data, robots[j]))
    return out


def predict_rod_path(tubes: TubeSet, data: MeasurementSet, rho: np.ndarray, alpha: np.ndarray, mechanics: str,
                 loads: Loads, with_exits: bool = False) -> Prediction:
    """The rod model along the measured path: markers from each configuration's backbone (and ``with_exits``, the
    frames where each tube leaves the one around it, for placement effects)."""
    from ...core.cosserat import follow_rod_path, rod_problem_for  # the rod model loads only when it is used

    # a fit counts the snaps; their energies (fk's report) would cost more than the fold
    path = follow_rod_path(tubes, rho, alpha, mechanics, loads, max_step_rad=ROD_CONTINUATION_STEP_RAD,
                           max_step_mm=CONTINUATION_STEP_MM, snap_resolution_rad=SNAP_RESOLUTION_RAD, snap_energies=False)
    measured = np.unique(data.point_waypoint)
    problem = rod_problem_for(tubes, rho[measured], mechanics, loads)
    p, R, backbones, exits = rod_markers(data, problem, alpha, path.x, with_exits)
    return Prediction(p, R, path.psi, path.stable, path.snaps, rho, backbones, path.x, exits)


def measured_problem(instance: Cannula, data: MeasurementSet, rho: np.ndarray, mechanics: str):
    """The measured waypoints (their indices, ascending) and one rod problem holding their translations
    (rho (W, n) of the whole path): a batch solves each as its own problem would (``RodProblem``)."""
    from ...core.cosserat import rod_problem_for  # the rod model loads only when it is used

    measured = np.unique(data.point_waypoint)
    return measured, rod_problem_for(instance.tubes, rho[measured], mechanics, instance.loads)


def rod_markers(data: MeasurementSet, problem, alpha: np.ndarray, x: np.ndarray, with_exits: bool = False):
    """Marker positions (M, 3), rotations (M, 3, 3) and backbones of the measured waypoints of a rod solution
    (``backbone_frames``), and with ``with_exits`` their ``Exits`` (else None); ``problem`` holds the measured
    waypoints' translations (``measured_problem``), alpha (W, n) and x (W, U) are the whole path's."""
    from ...core.cosserat import backbone_frames  # the rod model loads only when it is used

    measured = np.unique(data.point_waypoint)
    number = np.full(len(alpha), -1)
    number[measured] = np.arange(len(measured))
    end_s = problem.rho + problem.tubes.preshaped_lengths  # (W_measured, n) each tube's distal end on the backbone [mm]
    w = data.point_waypoint
    tube, s = marker_columns(data)
    s = np.where(tube >= 0, end_s[number[w], np.maximum(tube, 0)], s)
    carrier = marker_tubes(problem.tubes, problem.rho[number[w]], tube, s)
    M, n = len(w), problem.tubes.n
    configs, queries, carriers = [number[w]], [s], [carrier]
    if with_exits:  # tube i's frame where tube i - 1 ends (tube 1's at the base), in the same integration
        exit_s = exit_arc_lengths(end_s[number[w]])
        configs += [number[w]] * n
        queries += [exit_s[:, i] for i in range(n)]
        carriers += [np.full(M, i) for i in range(n)]
    p, R, nodes = backbone_frames([(problem, alpha[measured], x[measured])], np.concatenate(configs),
                                  np.concatenate(queries), np.concatenate(carriers))
    backbones = [None] * len(alpha)
    for i, k in enumerate(measured):
        backbones[k] = nodes[i]
    exits = exits_from_points(problem.tubes, exit_s, p[M:], R[M:], s) if with_exits else None
    return p[:M], R[:M], backbones, exits


def predict_rod_near(instance: Cannula, data: MeasurementSet, rho: np.ndarray, alpha: np.ndarray, mechanics: str,
                      near: Prediction, fragile=()) -> Prediction | None:
    """The rod model at each measured waypoint by Newton from ``near``'s solution there (no continuation): the
    same branch for a robot a finite-difference step away. Where Newton does not converge (the robot's branch
    ends nearby: a fold a parameter step moved past the waypoint), and at the ``fragile`` waypoints (where such
    a solve leaves the path's branch), that waypoint is reached as the path reaches it, by
    continuation from the measured waypoint before it (``_continued_from_previous``). None if that fails
    too."""
    from ...core.cosserat import solve_rod  # the rod model loads only when it is used

    measured, problem = measured_problem(instance, data, rho, mechanics)
    U, n = problem.unknowns, problem.tubes.n
    guess = near.rod_x[measured]
    guess = np.pad(guess, ((0, 0), (0, U - guess.shape[1]))) if guess.shape[1] < U else guess[:, :U]  # a load's base force starts at 0
    solution = solve_rod(problem, alpha[measured], guess=guess, min_steps=1, determinant=False)
    x = np.zeros((len(rho), U))
    x[measured] = solution.x
    # a Newton solve that turned a tube by more than a continuation step may: another branch
    turned = np.max(np.abs((solution.x - guess)[:, :n] * problem.mesh.transmission / problem.mesh.GJ_transmission), axis=-1)
    failed = np.union1d(measured[~(solution.converged & (turned <= BRANCH_JUMP_LIMIT_RAD))], np.asarray(fragile, dtype=int))
    for k in failed:  # in path order: each from a waypoint already solved (the first from the aligned start)
        before = measured[measured < k]
        j = int(before[-1]) if before.size else None
        reached = _continued_from_previous(instance, rho, alpha, mechanics, j, int(k), None if j is None else x[j])
        if reached is None:
            return None
        x[k] = reached
    p, R, backbones, exits = rod_markers(data, problem, alpha, x, instance.placed)
    return as_observed(dataclasses.replace(near, p_base=p, R_base=R, rho_mm=rho, backbones=backbones, rod_x=x,
                                           exits=exits), data, instance)


def _continued_from_previous(instance: Cannula, rho: np.ndarray, alpha: np.ndarray, mechanics: str, j: int | None,
                             k: int, x_j: np.ndarray | None):
    """The rod model's unknowns at waypoint k followed along the measured path from waypoint j < k, whose
    solution x_j is (the whole path's continuation over these segments alone; j None: from the aligned start,
    as the path begins), or None if it does not converge there."""
    from ...core.cosserat import follow_rod_path  # the rod model loads only when it is used

    first = 0 if j is None else j
    path = follow_rod_path(instance.tubes, rho[first:k + 1], alpha[first:k + 1], mechanics, instance.loads,
                           max_step_rad=ROD_CONTINUATION_STEP_RAD, max_step_mm=CONTINUATION_STEP_MM,
                           snap_resolution_rad=SNAP_RESOLUTION_RAD, start_x=x_j, snap_energies=False)
    if not (path.converged[0] and path.converged[-1]):
        return None
    return path.x[-1]


CHORD_STEP_LIMIT = 1e-3  # a finite-difference neighbour's solution moves about 1e-6 of the scales: more is not one


def predict_rod_columns(instances: list[Cannula], data: MeasurementSet, mechanics: str,
                         near: Prediction) -> list[Prediction] | None:
    """The rod model for robots a finite-difference step from ``instances[0]``, whose solution ``near`` is: at
    each measured waypoint one chord step (``cosserat.chord_step``) from ``near``'s solution with its own
    shooting Jacobian, built once for all of them (Newton per robot costs U + 2 integrations a waypoint, this
    one). Accurate to the square of the step, as one Newton step is. None where the robots' unknowns differ or
    a step moves more than ``CHORD_STEP_LIMIT`` of the scales (then Newton, ``predict_rod_near``)."""
    from ...core.cosserat import chord_step, shooting_jacobian  # the rod model loads only when it is used

    x_near = near.rod_x
    J = None
    out = []
    for instance in instances:
        rho, alpha = path_joints(instance, data)
        measured, problem = measured_problem(instance, data, rho, mechanics)
        if problem.unknowns != x_near.shape[1]:
            return None
        if J is None:
            J = shooting_jacobian(problem, alpha[measured], x_near[measured])
        x = np.zeros_like(x_near)
        x[measured] = chord_step(problem, alpha[measured], x_near[measured], J)
        if not np.all(np.abs(x[measured] - x_near[measured]) <= CHORD_STEP_LIMIT * problem.configuration_scales()):
            return None
        p, R, backbones, exits = rod_markers(data, problem, alpha, x, instance.placed)
        out.append(as_observed(dataclasses.replace(near, p_base=p, R_base=R, rho_mm=rho, backbones=backbones, rod_x=x,
                                                   exits=exits), data, instance))
    return out

