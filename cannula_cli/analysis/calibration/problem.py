"""One fit's residuals and their Jacobian (``CalibrationProblem``), built from its options.

Model solves are cached by the fit coordinates u and run as one batch where
the mechanics allows; the nuisance (frames, tool) changes no solve. On the rod
model a fit's trial points are solved near solved ones (``NearTrials``) and
its end is checked against the whole path.
"""

from __future__ import annotations

import dataclasses
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from ...core.loads import Loads
from ...core.model import Cannula
from ...core.parameter_names import LOAD_PARAMETERS
from ...core.parameters import default_parameters, nominal_values
from ...core.tubes import TubeSet
from ...specs.design import Design
from ...specs.measurements import MeasurementSet
from ..observation import IDENTITY_FRAME, NO_TOOL, Frame, Nuisance, NuisanceLayout, Observation, observation_of, register_points
from .coordinates import PAPER_ROTATION_BOUND_RAD, bounded_frame, check_parameter_names, fit_coordinates
from .losses import finite_blocks, jump_free_difference
from .options import CalibrationOptions
from .prediction import (Prediction, PredictionCache, path_joints, predict_many, predict_rod_columns, predict_rod_near,
                         solved_one_by_one)

_RELATIVE_STEP = 1e-6  # forward-difference step on the relative parameter coordinates
_NUISANCE_STEP = 1e-7  # forward-difference step on the frame and tool coordinates [rad, mm]
NEAR_TRIAL_STEP = 0.1  # fit coordinates (relative change, typical sizes, decades) a trial solves near a solved point
NEAR_LOAD_TRIAL_STEP = 20.0  # typical sizes of a load (1 m/s^2, 0.01 N): the rod bends in proportion to it
BRANCH_AGREEMENT_MM = 1e-4  # a trial prediction on the path's branch agrees with it to the Newton tolerance
BRANCH_AGREEMENT_RAD = 1e-6


@dataclass
class NearTrials:
    """The rod model's trial policy: while ``active`` the fit's trial points are solved at the measured
    waypoints from the nearest solved point (``CalibrationProblem.trial_prediction``); the ``fragile``
    waypoints, where such solves were seen to leave the path's branch, are reached along the path."""

    active: bool = False
    cache: dict = field(default_factory=dict)  # u's bytes -> (u, its trial prediction)
    fragile: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))

    def missed(self, waypoints: np.ndarray) -> None:
        """The trials left the path's branch at ``waypoints``: no solved trial is a start any more, and those
        waypoints are continued along the path from now on."""
        self.cache.clear()
        self.fragile = np.union1d(self.fragile, waypoints)


class CalibrationProblem:
    """One fit's residuals and Jacobian (module docstring).

    Coordinates x = (u, v): u (P,) the model parameters relative to their
    start (``fit_coordinates``), v the nuisance (``NuisanceLayout``). Model
    solves are cached by u and run as one batch where the mechanics allows;
    the nuisance changes no solve.
    """

    def __init__(self, nominal_tubes: TubeSet, data: MeasurementSet, mechanics: str, names: list[str],
                 start: np.ndarray, loads: Loads, fixed: dict[str, float], observation: Observation,
                 layout: NuisanceLayout, fit: np.ndarray, shared: dict | None = None, progress=None):
        self.nominal_tubes, self.data, self.mechanics, self.names = nominal_tubes, data, mechanics, names
        self.loads, self.fixed, self.observation, self.layout = loads, fixed, observation, layout
        self.values_from = fit_coordinates(names, start)
        self.start, self.fit = start, fit
        self.P = len(names)
        self.block_fit = fit[observation.block_point]
        self.held = Nuisance(tuple(IDENTITY_FRAME for _ in data.sessions), NO_TOOL)
        # a finite-difference Jacobian's predictions (both sides) and the trial step after it stay cached
        self.cache = PredictionCache(len(data.markers), minimum=2 * self.P + 3)
        self.evaluations = 0  # predictions the fit asked for that it had not seen (each a model solve or a shared one)
        self.rod = loads.any or any(name in LOAD_PARAMETERS for name in names)
        self.solved_one_by_one = solved_one_by_one(mechanics, names, loads)
        self.trials = NearTrials()
        self.shared = shared  # predictions kept across fits of the same data and loads (``calibrate``)
        self.progress = progress  # told of each iteration
        self.iterations = 0

    @property
    def size(self) -> int:
        return self.P + self.layout.size

    def registered_start(self, frame_mode: str, given: Nuisance | None = None) -> tuple[Prediction, Nuisance]:
        """The prediction at the start values and the nuisance the fit starts from: ``given`` (frames per
        session and tool, e.g. a previous fit's) or each session's frame registered to that prediction. The
        fit's frames and tool are held there where it does not fit them."""
        prediction = self.predictions([np.ones(self.P)])[0]
        if given is None or frame_mode == "as-measured":
            given = self.registered(prediction, frame_mode)
        elif len(given.frames) != len(self.data.sessions):
            raise ValueError(f"{len(given.frames)} start frames for {len(self.data.sessions)} sessions")
        self.held = given
        return prediction, given

    @contextmanager
    def near_trials(self):
        """While inside, trial points are solved near solved ones (``trial_prediction``), on the rod model."""
        self.trials.active = True
        try:
            yield self.trials
        finally:
            self.trials.active = False

    def weigh_orientations(self, noise_deg: float) -> None:
        """Weigh measured orientations at ``noise_deg`` per axis from now on (``observation.Observation``)."""
        self.observation = dataclasses.replace(self.observation, noise_deg=noise_deg)

    def instance(self, u: np.ndarray) -> Cannula:
        """The robot at fit coordinates u: the nominal tubes with the held and fitted values, the known loads."""
        return Cannula(self.nominal_tubes, self.mechanics, {**self.fixed, **dict(zip(self.names, self.values_from(u)))},
                       self.loads)

    def predictions(self, us: list[np.ndarray]) -> list[Prediction]:
        """Predictions at relative parameter values u, the missing ones in one batch."""
        found, missing = {}, {}
        for u in us:
            key = np.asarray(u, dtype=float).tobytes()
            if key in found or key in missing:
                continue
            known = self.cache.get(key)
            if known is None and self.shared is not None:
                known = self.shared.get(self._shared_key(u))
                self.evaluations += known is not None
            if known is not None:
                found[key] = known
            else:
                missing[key] = u
        if missing:
            instances = [self.instance(u) for u in missing.values()]
            for (key, u), prediction in zip(missing.items(), predict_many(instances, self.mechanics, self.data, rod=self.rod)):
                found[key] = prediction
                if self.shared is not None:
                    self.shared[self._shared_key(u)] = prediction
            self.evaluations += len(missing)
        for key, prediction in found.items():
            self.cache[key] = prediction
        return [found[np.asarray(u, dtype=float).tobytes()] for u in us]

    def _shared_key(self, u: np.ndarray) -> tuple:
        """What a prediction depends on besides the data: the mechanics and every parameter's value."""
        values = {**self.fixed, **dict(zip(self.names, self.values_from(u)))}
        return (self.mechanics, self.rod, tuple(sorted((name, float(v)) for name, v in values.items())))

    def near_prediction(self, near: Prediction, u: np.ndarray) -> Prediction:
        """The rod model at relative values u a finite-difference step from ``near``'s: each measured waypoint
        by Newton from ``near``'s solution (the branch ``near`` is on, no continuation: a quarter of the solves;
        ``predict_rod_near``), or along the whole path where that fails."""
        instance = self.instance(u)
        rho, alpha = path_joints(instance, self.data)
        prediction = None if near.rod_x is None else predict_rod_near(instance, self.data, rho, alpha, self.mechanics, near,
                                                                       self.trials.fragile)
        return prediction if prediction is not None else self.predictions([u])[0]

    def trial_prediction(self, u: np.ndarray) -> Prediction:
        """The prediction at u the fit steps with: the whole path (``predictions``), or inside ``near_trials``
        and a solved point lies within ``NEAR_TRIAL_STEP`` of u (``NEAR_LOAD_TRIAL_STEP`` in a load's
        coordinates: gravity and tip-load fits on 26, 60 and 100 configurations end at the values they reach with
        every long load step on the whole path, at 0.7 times the CPU), Newton at each measured waypoint from the
        nearest (a continuation in the parameters at a tenth of a path's solves; the fit's end is then checked
        against the path, ``off_path``). A longer step can land on another branch, tens of mm away: the path.
        Longer steps are not continued in the parameters: such trial predictions can lead a fit to another
        optimum than the path's."""
        if not (self.trials.active and self.solved_one_by_one):
            return self.predictions([u])[0]
        u = np.asarray(u, dtype=float)
        key = u.tobytes()
        if key in self.cache:
            return self.cache[key]
        if key not in self.trials.cache:
            solved = [(np.frombuffer(k), prediction) for k, prediction in self.cache.items()]
            solved += list(self.trials.cache.values())
            reach = np.array([NEAR_LOAD_TRIAL_STEP if name in LOAD_PARAMETERS else NEAR_TRIAL_STEP for name in self.names])
            distance, nearest = min(((float(np.max(np.abs(v - u) / reach)), prediction) for v, prediction in solved),
                                    key=lambda item: item[0])
            if distance > 1.0:
                return self.predictions([u])[0]
            self.trials.cache[key] = (u, self.near_prediction(nearest, u))
        return self.trials.cache[key][1]

    def off_path(self, u: np.ndarray) -> np.ndarray:
        """The measured waypoints where the fit did not see the whole path's prediction at u (none where it was
        the path's, or where the trial prediction there agrees with the path: the same branch)."""
        trial = self.trials.cache.get(np.asarray(u, dtype=float).tobytes())
        if trial is None:
            return np.zeros(0, dtype=int)
        path = self.predictions([u])[0]
        with np.errstate(invalid="ignore"):
            agree = (np.all(np.abs(trial[1].p_base - path.p_base) <= BRANCH_AGREEMENT_MM, axis=1)
                     & np.all(np.abs(trial[1].R_base - path.R_base) <= BRANCH_AGREEMENT_RAD, axis=(1, 2)))
        return np.unique(self.data.point_waypoint[~agree])

    def split(self, x: np.ndarray) -> tuple[np.ndarray, Nuisance]:
        return x[:self.P], self.layout.unpack(x[self.P:], self.held)

    def x_from(self, u: np.ndarray, nuisance: Nuisance) -> np.ndarray:
        return np.concatenate([u, self.layout.pack(nuisance)])

    def blocks(self, x: np.ndarray) -> np.ndarray:
        u, nuisance = self.split(x)
        prediction = self.trial_prediction(u)
        return finite_blocks(self.observation.blocks(prediction.p_base, prediction.R_base, nuisance))

    def blocks_and_jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised residual blocks (B, 3) and their derivative (B, 3, X), by finite differences.

        Where the robot snaps, the objective jumps: a one-sided difference
        whose step crosses a snap gives a derivative of the jump over the step
        (1e6 times too large), which stalls the fit at the snap. With the eq. (3)
        batch both sides are computed; where they agree (within half their
        size) a block gets the central difference, where they do not it gets
        the smaller one, the side without the jump. The rod model, solved one
        robot at a time, uses forward differences between solutions at each
        measured waypoint taken from the path's own (one chord step with its
        shooting Jacobian, ``predict_rod_columns``; Newton, ``near_prediction``,
        where that does not apply): on the branch the robot is on, so a step
        cannot cross a snap, at a fraction of the solves a whole path takes.
        """
        u, nuisance = self.split(x)
        steps = _RELATIVE_STEP * np.maximum(1.0, np.abs(u))
        both_sides = not self.solved_one_by_one
        shifted = [u + steps[k] * np.eye(self.P)[k] for k in range(self.P)]
        if both_sides:
            shifted += [u - steps[k] * np.eye(self.P)[k] for k in range(self.P)]
            predictions = self.predictions([u] + shifted)
        else:
            base = self.trial_prediction(u)
            # both sides of each difference taken by the same step from the solution: the path's own is
            # converged only to the shooting tolerance, which a step of 1e-6 would see
            columns = None if base.rod_x is None else predict_rod_columns(
                [self.instance(v) for v in [u] + shifted], self.data, self.mechanics, base)
            if columns is None:
                columns = [self.near_prediction(base, v) for v in [u] + shifted]
            polished, predictions = columns[0], [base] + columns[1:]
        base = predictions[0]
        r = self.observation.blocks(base.p_base, base.R_base, nuisance)
        J = np.empty(r.shape + (self.size,))
        reference = r if both_sides else self.observation.blocks(polished.p_base, polished.R_base, nuisance)
        for k in range(self.P):
            ahead = predictions[k + 1]
            forward = (self.observation.blocks(ahead.p_base, ahead.R_base, nuisance) - reference) / steps[k]
            if both_sides:
                behind = predictions[self.P + k + 1]
                backward = (r - self.observation.blocks(behind.p_base, behind.R_base, nuisance)) / steps[k]
                J[:, :, k] = jump_free_difference(forward, backward)
            else:
                J[:, :, k] = forward
        v = x[self.P:]
        for k in range(self.layout.size):
            h = _NUISANCE_STEP
            nudged = self.layout.unpack(v + h * np.eye(len(v))[k], self.held)
            J[:, :, self.P + k] = (self.observation.blocks(base.p_base, base.R_base, nudged) - r) / h
        if self.progress is not None:
            self.iterations += 1
            fitted = finite_blocks(r)[self.block_fit]
            sigma = np.unique(self.observation.sigma_mm)
            weights = (f"the {sigma[0]:.3g} mm weight of a position coordinate" if len(sigma) == 1
                       else "each row's sigma_mm")
            self.progress(f"iteration {self.iterations}: RMS residual {np.sqrt(np.mean(np.sum(fitted ** 2, axis=1))):.4g} "
                          f"in units of {weights}, {self.evaluations} model solves")
        # a model solve that failed (NaN) is a very bad fit, not a crash: the optimiser steps back from it
        return finite_blocks(r), np.nan_to_num(J, nan=0.0, posinf=0.0, neginf=0.0)

    def registered(self, prediction: Prediction, frame_mode: str, bound_about: tuple[Frame, ...] | None = None,
                   rotation_bound_rad: float = PAPER_ROTATION_BOUND_RAD) -> Nuisance:
        """Each session's frame registered to a prediction (identity ``as-measured``), the tool at zero."""
        if frame_mode == "as-measured":
            return Nuisance(self.held.frames, NO_TOOL)
        fit = self.block_fit[:len(self.data.markers)]
        frames = []
        for s, name in enumerate(self.data.sessions):
            mine = fit & (self.data.point_session == s) & np.all(np.isfinite(prediction.p_base), axis=1)
            if mine.sum() < 3:  # the model failed at this start: nothing to register to
                frames.append(self.held.frames[s] if bound_about is None else bound_about[s])
                continue
            frame = register_points(prediction.p_base[mine], self.data.position_mm[mine])
            if bound_about is not None:
                frame = bounded_frame(frame, bound_about[s], rotation_bound_rad)
            frames.append(frame)
        return Nuisance(tuple(frames), NO_TOOL)


def calibration_problem(design: Design, data: MeasurementSet, options: CalibrationOptions, shared: dict | None = None,
                        progress=None) -> CalibrationProblem:
    """The residuals and Jacobian of a fit, its start at the nominal parameter values; ``shared`` predictions
    kept across fits of the same data and loads, ``progress(text)`` told of each iteration."""
    nominal_tubes = design.robot.nominal
    n = nominal_tubes.n
    mechanics, parameter_names, frame_mode = options.mechanics, options.parameter_names, options.frame_mode
    fit_mask = options.fit_mask
    names = list(parameter_names) if parameter_names is not None else default_parameters(n, mechanics)
    if frame_mode == "registered":
        names = []
    check_parameter_names(names, n)
    start = nominal_values(nominal_tubes, names)
    start.update({k: v for k, v in (options.start_values or {}).items() if k in start})
    if "curved_torsion_scale" in names and mechanics != "distributed":
        raise ValueError("curved_torsion_scale is a parameter of the distributed model; use --model distributed")
    fit = np.ones(len(data.markers), dtype=bool) if fit_mask is None else np.asarray(fit_mask, dtype=bool)
    observation = observation_of(data, options.noise_mm, options.noise_deg)
    oriented_tool = bool(np.any(observation.oriented & observation.tool))
    layout = NuisanceLayout(data.sessions, fit_frames=frame_mode != "as-measured" and not options.hold_frame,
                            tool_offset=data.has_tool, tool_rotation=oriented_tool)
    if frame_mode != "as-measured":
        for s, session in enumerate(data.sessions):
            count = int(np.sum(fit & (data.point_session == s)))
            if count < 3:
                where = f"session {session!r}" if session else "the data"
                raise ValueError(f"{where} has {count} measured point(s); registering a measurement frame needs at least 3 "
                                 f"(or use --frame as-measured for data already in the base frame)")
    start_array = np.array([start[k] for k in names])
    return CalibrationProblem(nominal_tubes, data, mechanics, names, start_array, options.loads,
                              dict(options.fixed_values or {}), observation, layout, fit, shared, progress)
