"""How the tracker sees the model: measurement frames per session, a tool on the tip, residuals.

A model predicts, for every measured point j, a base-frame position p_j [mm]
and rotation R_j: the material frame of the tube the marker is fixed to (the
backbone frame turned by that tube's angle, ``core.kinematics``; the
innermost tube's for ``tip`` and ``tool``), so it rolls with the tube. The
tracker sees

    p_meas_j = R_s p_j' + t_s,      R_meas_j = R_s R_j'

with (R_s, t_s) the measurement frame of the point's session s (the paper's
six nuisance parameters, one set per session), and for the ``tool`` marker
p_j' = p_j + R_j o, R_j' = R_j R_o: a point at the fixed offset o [mm] in the
innermost tube's material frame at the tip, with the tool's own rotation R_o when orientations are measured.
Other markers have p_j' = p_j, R_j' = R_j.

Residuals are stacked in blocks of three, each normalised by its noise so
that positions and orientations share one loss: a position block is
(p_obs - p_meas) / sigma_j [-], sigma_j the row's ``sigma_mm`` or the stated
noise; an orientation block is the rotation vector of R_obs R_meas^T [deg]
over the orientation noise [deg per axis].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..specs.measurements import MeasurementSet

DEFAULT_NOISE_MM = 1.0  # the position scale when neither --noise-mm nor sigma_mm says
DEFAULT_NOISE_DEG = 1.0  # the orientation scale when neither --noise-deg nor repeats say
FRAME_MODES = ("fit", "registered", "as-measured")


@dataclass(frozen=True)
class Frame:
    """Measurement frame: p_meas = R p_base + t; ``rotation_vector`` [rad], ``translation_mm``."""

    rotation_vector: np.ndarray
    translation_mm: np.ndarray

    @property
    def R(self) -> np.ndarray:
        return Rotation.from_rotvec(self.rotation_vector).as_matrix()

    def apply(self, p_base: np.ndarray) -> np.ndarray:
        return p_base @ self.R.T + self.translation_mm

    def to_base(self, p_meas: np.ndarray) -> np.ndarray:
        return (p_meas - self.translation_mm) @ self.R


IDENTITY_FRAME = Frame(np.zeros(3), np.zeros(3))


def register_points(p_base: np.ndarray, p_meas: np.ndarray) -> Frame:
    """The rigid transform that best maps ``p_base`` onto ``p_meas`` (Arun's method), (M, 3) each.

    >>> rng = np.random.default_rng(0)
    >>> p = rng.normal(size=(10, 3))
    >>> true = Frame(np.array([0.1, -0.2, 0.3]), np.array([1.0, 2.0, 3.0]))
    >>> f = register_points(p, true.apply(p))
    >>> bool(np.allclose(f.rotation_vector, true.rotation_vector) and np.allclose(f.translation_mm, true.translation_mm))
    True
    """
    import warnings

    c_base, c_meas = p_base.mean(axis=0), p_meas.mean(axis=0)
    with warnings.catch_warnings():
        # points on a line leave the rotation about it open: the fit that follows decides it, and the
        # calibration's identifiability report says what the data cannot fix
        warnings.simplefilter("ignore", UserWarning)
        rotation, _ = Rotation.align_vectors(p_meas - c_meas, p_base - c_base)
    return Frame(rotation.as_rotvec(), c_meas - rotation.apply(c_base))


@dataclass(frozen=True)
class Tool:
    """A tool fixed to the tip: its point's offset [mm] and its rotation vector [rad], in the innermost tube's
    material frame at the tip (it turns with that tube)."""

    offset_mm: np.ndarray
    rotation_vector: np.ndarray

    @property
    def R(self) -> np.ndarray:
        return Rotation.from_rotvec(self.rotation_vector).as_matrix()


NO_TOOL = Tool(np.zeros(3), np.zeros(3))


@dataclass(frozen=True)
class Nuisance:
    """What the measurement adds to the model: a frame per session and the tool."""

    frames: tuple[Frame, ...]
    tool: Tool = NO_TOOL


@dataclass(frozen=True)
class NuisanceLayout:
    """Which nuisance parameters a fit moves, and their place in its coordinate vector.

    Order: the tool's offset (3) and rotation (3) if fitted, then each fitted
    session frame's rotation vector (3) and translation (3).
    """

    sessions: list[str]
    fit_frames: bool
    tool_offset: bool
    tool_rotation: bool

    @property
    def names(self) -> list[str]:
        out = ["tool_x_mm", "tool_y_mm", "tool_z_mm"] if self.tool_offset else []
        out += ["tool_wx_rad", "tool_wy_rad", "tool_wz_rad"] if self.tool_rotation else []
        if self.fit_frames:
            for s in self.sessions:
                tag = f"[{s}]" if len(self.sessions) > 1 else ""
                out += [f"w_x{tag}", f"w_y{tag}", f"w_z{tag}", f"t_x{tag}", f"t_y{tag}", f"t_z{tag}"]
        return out

    @property
    def size(self) -> int:
        return len(self.names)

    @property
    def tool_size(self) -> int:
        return 3 * self.tool_offset + 3 * self.tool_rotation

    def pack(self, nuisance: Nuisance) -> np.ndarray:
        parts = []
        if self.tool_offset:
            parts.append(nuisance.tool.offset_mm)
        if self.tool_rotation:
            parts.append(nuisance.tool.rotation_vector)
        if self.fit_frames:
            for f in nuisance.frames:
                parts += [f.rotation_vector, f.translation_mm]
        return np.concatenate(parts) if parts else np.zeros(0)

    def unpack(self, v: np.ndarray, held: Nuisance) -> Nuisance:
        """The nuisance that coordinates ``v`` describe; what is not fitted stays as in ``held``."""
        k = 0
        offset, rotation = held.tool.offset_mm, held.tool.rotation_vector
        if self.tool_offset:
            offset, k = v[k:k + 3], k + 3
        if self.tool_rotation:
            rotation, k = v[k:k + 3], k + 3
        frames = held.frames
        if self.fit_frames:
            frames = tuple(Frame(v[k + 6 * i:k + 6 * i + 3], v[k + 6 * i + 3:k + 6 * i + 6]) for i in range(len(self.sessions)))
        return Nuisance(frames, Tool(np.asarray(offset), np.asarray(rotation)))

    def x_scale(self) -> np.ndarray:
        """Typical sizes: tool offsets 1 mm, rotations 0.01 rad, translations 1 mm."""
        out = [np.ones(3)] if self.tool_offset else []
        out += [np.full(3, 0.01)] if self.tool_rotation else []
        out += [np.concatenate([np.full(3, 0.01), np.ones(3)])] * (len(self.sessions) if self.fit_frames else 0)
        return np.concatenate(out) if out else np.zeros(0)

    def bounds(self, start: Nuisance, rotation_bound_rad: float) -> tuple[np.ndarray, np.ndarray]:
        """Frame rotations within +-bound of their registered start on each component; the rest free."""
        low = [np.full(3, -np.inf)] if self.tool_offset else []
        high = [np.full(3, np.inf)] if self.tool_offset else []
        if self.tool_rotation:
            low.append(np.full(3, -np.pi))
            high.append(np.full(3, np.pi))
        if self.fit_frames:
            for f in start.frames:
                low += [f.rotation_vector - rotation_bound_rad, np.full(3, -np.inf)]
                high += [f.rotation_vector + rotation_bound_rad, np.full(3, np.inf)]
        if not low:
            return np.zeros(0), np.zeros(0)
        return np.concatenate(low), np.concatenate(high)


@dataclass(frozen=True)
class Observation:
    """The measured side of a data set, ready for residuals (module docstring).

    ``sigma_mm`` (M,) per point, ``noise_deg`` the orientation noise per axis;
    ``R_obs`` (M, 3, 3) the measured rotations (identity where none);
    ``oriented`` (M,) which points carry one.
    """

    position_mm: np.ndarray
    R_obs: np.ndarray
    oriented: np.ndarray
    session: np.ndarray
    tool: np.ndarray
    sigma_mm: np.ndarray
    noise_deg: float

    @property
    def block_point(self) -> np.ndarray:
        """The point of each residual block (B,): every point's position, then the oriented points'."""
        return np.concatenate([np.arange(len(self.position_mm)), np.flatnonzero(self.oriented)])

    @property
    def block_is_orientation(self) -> np.ndarray:
        return np.concatenate([np.zeros(len(self.position_mm), bool), np.ones(int(self.oriented.sum()), bool)])

    def seen(self, p_base: np.ndarray, R_base: np.ndarray, nuisance: Nuisance) -> tuple[np.ndarray, np.ndarray]:
        """What the tracker would see: positions (M, 3) [mm] and rotations (M, 3, 3) in the measurement frames."""
        p, R = p_base, R_base
        if self.tool.any():
            p = p + self.tool[:, None] * np.einsum("mij,j->mi", R_base, nuisance.tool.offset_mm)
            R = np.where(self.tool[:, None, None], R_base @ nuisance.tool.R, R_base)
        R_frames = np.stack([f.R for f in nuisance.frames])[self.session]
        t_frames = np.stack([f.translation_mm for f in nuisance.frames])[self.session]
        return np.einsum("mij,mj->mi", R_frames, p) + t_frames, R_frames @ R

    def blocks(self, p_base: np.ndarray, R_base: np.ndarray, nuisance: Nuisance) -> np.ndarray:
        """Normalised residual blocks (B, 3): positions, then orientations (module docstring)."""
        p, R = self.seen(p_base, R_base, nuisance)
        position = (self.position_mm - p) / self.sigma_mm[:, None]
        if not self.oriented.any():
            return position
        return np.vstack([position, orientation_errors_deg(self.R_obs[self.oriented], R[self.oriented]) / self.noise_deg])


def orientation_errors_deg(R_obs: np.ndarray, R_pred: np.ndarray) -> np.ndarray:
    """Rotation vectors (Q, 3) [deg] of R_obs R_pred^T: how far the prediction must turn to match."""
    if len(R_obs) == 0:
        return np.zeros((0, 3))
    return np.degrees(Rotation.from_matrix(R_obs @ np.swapaxes(R_pred, -1, -2)).as_rotvec())


def observation_of(data: MeasurementSet, noise_mm: float | None = None, noise_deg: float | None = None) -> Observation:
    """The data as residuals see it: each point's sigma is its ``sigma_mm``, else ``noise_mm``, else the
    median of the given sigmas, else ``DEFAULT_NOISE_MM``."""
    given = data.sigma_mm[np.isfinite(data.sigma_mm)]
    fallback = noise_mm if noise_mm is not None else float(np.median(given)) if given.size else DEFAULT_NOISE_MM
    sigma = np.where(np.isfinite(data.sigma_mm), data.sigma_mm, fallback)
    oriented = data.has_orientation
    R_obs = np.broadcast_to(np.eye(3), (len(data.markers), 3, 3)).copy()
    if oriented.any():
        q = data.quaternion[oriented]
        R_obs[oriented] = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()  # scipy is scalar last
    return Observation(data.position_mm, R_obs, oriented, data.point_session, np.array([m.tool for m in data.markers]),
                       sigma, DEFAULT_NOISE_DEG if noise_deg is None else float(noise_deg))


def quaternion_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4), scalar first (the measurement file's order), with qw >= 0."""
    q = Rotation.from_matrix(R).as_quat()[..., [3, 0, 1, 2]]
    return np.where(q[..., :1] < 0, -q, q)


@dataclass(frozen=True)
class RepeatNoise:
    """Noise estimated from repeated frames: per coordinate [mm] and per axis [deg] (None: no repeats)."""

    sigma_mm: float | None
    sigma_deg: float | None
    groups: int
    source: str  # which repeats were used, in words


def noise_from_repeats(data: MeasurementSet) -> RepeatNoise:
    """Pooled spread of repeated measurements of one marker in one configuration.

    Repeated frames of one visit are used where the file has them (the robot
    did not move between them); otherwise repeated visits of the same joint
    values within a session (which include any hysteresis). Each group's
    deviations from its mean carry (k - 1) of its k frames' variance.
    """
    within = _repeat_groups(data, by_visit=True)
    groups, source = (within, "repeated frames within a visit") if within else (
        _repeat_groups(data, by_visit=False), "repeated visits of the same joint values")
    if not groups:
        return RepeatNoise(None, None, 0, "no repeated measurements")
    squares, dof, angle_squares, angle_dof = 0.0, 0, 0.0, 0
    for members in groups:
        p = data.position_mm[members]
        squares += float(np.sum((p - p.mean(axis=0)) ** 2))
        dof += 3 * (len(members) - 1)
        oriented = [j for j in members if data.has_orientation[j]]
        if len(oriented) > 1:
            q = data.quaternion[oriented][:, [1, 2, 3, 0]]
            rotations = Rotation.from_quat(q)
            deviation = (rotations * rotations.mean().inv()).as_rotvec()
            angle_squares += float(np.sum(np.degrees(deviation) ** 2))
            angle_dof += 3 * (len(oriented) - 1)
    # exactly repeated rows (copies, not new frames) show no spread: they say nothing of the noise
    sigma_mm = float(np.sqrt(squares / dof)) if dof and squares > 0 else None
    sigma_deg = float(np.sqrt(angle_squares / angle_dof)) if angle_dof and angle_squares > 0 else None
    if sigma_mm is None and sigma_deg is None:
        return RepeatNoise(None, None, 0, f"no spread among the {source} (exact copies of rows)")
    return RepeatNoise(sigma_mm, sigma_deg, len(groups), source)


def position_noise(data: MeasurementSet, noise_mm: float | None = None,
                   rig: Repeatability | None = None) -> tuple[float | None, str]:
    """The position noise per coordinate [mm] a verdict is judged against, and where it comes from in words: the
    stated ``noise_mm``; else the rig's repeatability where the data revisit configurations at other times
    (``rig_repeatability``, or ``rig`` where the caller has it: the floor any model of the commanded joints can
    reach); else the spread of frames within a visit; else None (unknown)."""
    rig = rig_repeatability(data) if rig is None else rig
    if noise_mm is not None:
        return float(noise_mm), f"stated: {noise_mm:g} mm per coordinate" + (f" ({rig.words})" if rig.groups else "")
    if rig.floor_mm is not None:
        return rig.floor_mm, f"the rig's repeatability: {rig.words}"
    repeats = noise_from_repeats(data)
    if repeats.sigma_mm is not None:
        return repeats.sigma_mm, (f"estimated from {repeats.source} ({repeats.groups} groups): "
                                  f"{repeats.sigma_mm:.3g} mm per coordinate")
    return None, "unknown (no --noise-mm and no repeated measurements)"


MIN_REVISITED = 3  # configurations visited more than once before their spread is the rig's floor


@dataclass(frozen=True)
class Repeatability:
    """How well the rig repeats itself, per coordinate [mm] (``rig_repeatability``).

    ``jitter_mm``: the tracker's, frames within one visit; ``revisit_mm``: one frame's spread about what the
    configuration gives on average over visits at other times (jitter and the visits' own spread);
    ``same_direction_mm``: the same over visits approached from the same direction (hysteresis taken out);
    ``approach_gap_mm``: how far apart, on average, the visits approached from other directions land (the
    hysteresis loop's width, a distance); ``floor_mm``: the floor a verdict is judged against.
    """

    jitter_mm: float | None
    revisit_mm: float | None
    same_direction_mm: float | None
    approach_gap_mm: float | None
    groups: int  # configurations visited more than once
    visits: int  # their visits
    floor_mm: float | None  # the same-direction repeatability, where enough configurations were revisited so

    @property
    def words(self) -> str:
        if not self.groups:
            return "no configuration is visited more than once"
        jitter = "unknown (one frame per visit)" if self.jitter_mm is None else f"{self.jitter_mm:.3g} mm"
        text = (f"{self.groups} configurations visited {self.visits} times: a visit repeats to {self.revisit_mm:.3g} mm "
                f"per coordinate, the tracker's jitter within a visit is {jitter}")
        if self.approach_gap_mm is not None:
            text += f"; visits approached from other directions land {self.approach_gap_mm:.3g} mm apart on average"
        if self.same_direction_mm is not None:
            text += f", from the same direction they repeat to {self.same_direction_mm:.3g} mm"
        if self.floor_mm is None:
            return text + (f" (fewer than {MIN_REVISITED} configurations visited twice from the same direction: not "
                           f"the floor, since the gap between approaches is a backlash or friction a model can have)")
        return text + (f"; the floor is the same-direction repeatability, {self.floor_mm:.3g} mm per coordinate (the "
                       f"direction of approach is a joint effect a model can have)")


def rig_repeatability(data: MeasurementSet) -> Repeatability:
    """The rig's repeatability from configurations visited more than once (the same commanded joints, in one
    session, at different waypoints of the path), marker by marker.

    Each visit's points are averaged; the visits' means scatter by the rig's repeatability plus the jitter
    left in a mean of k frames (sigma_j^2 / k), which is taken out, so that one frame's floor is
    sqrt(sigma_j^2 + sigma_visits^2). The visits of a configuration are split by the direction of approach
    (the sign of each joint's last move): the means of opposite approaches differ by the hysteresis, those of
    one approach by the rest.
    """
    from ..core.parameter_names import move_directions

    jitter = noise_from_repeats(data)
    jitter_mm = jitter.sigma_mm if jitter.source == "repeated frames within a visit" else None
    w = data.point_waypoint
    approach = np.concatenate([move_directions(data.rho_mm), move_directions(data.alpha_deg)], axis=1)
    names = np.array([m.name for m in data.markers])
    places: dict[tuple, dict[int, list[int]]] = {}
    for j in range(len(w)):
        key = (int(data.point_session[j]), names[j], tuple(np.round(data.rho_mm[w[j]], 9)),
               tuple(np.round(data.alpha_deg[w[j]], 9)))
        places.setdefault(key, {}).setdefault(int(w[j]), []).append(j)
    revisited = {k: v for k, v in places.items() if len(v) > 1}
    if not revisited:
        return Repeatability(jitter_mm, None, None, None, 0, 0, None)
    jitter2 = 0.0 if jitter_mm is None else jitter_mm**2

    def spread(groups: list[list[tuple[np.ndarray, int]]]) -> float | None:
        """Between-visit variance per coordinate of groups of (visit mean, frames), the jitter in the means out."""
        squares, dof, left_in = 0.0, 0, 0.0
        for g in groups:
            if len(g) < 2:
                continue
            means = np.array([m for m, _ in g])
            squares += float(np.sum((means - means.mean(axis=0)) ** 2))
            dof += 3 * (len(g) - 1)
            left_in += 3 * (len(g) - 1) * np.mean([jitter2 / k for _, k in g])
        return None if dof == 0 else max(squares - left_in, 0.0) / dof

    every, same, gaps = [], [], []
    same_configurations: set[int] = set()  # a configuration (its first waypoint) visited twice from one direction
    for visits in revisited.values():
        group = [(data.position_mm[js].mean(axis=0), len(js)) for js in visits.values()]
        every.append(group)
        by_direction: dict[tuple, list] = {}
        for (waypoint, js), item in zip(visits.items(), group):
            by_direction.setdefault(tuple(approach[waypoint]), []).append(item)
        same += list(by_direction.values())
        repeated_here = any(len(g) > 1 for g in by_direction.values())
        if repeated_here:
            same_configurations.add(next(iter(visits)))
        if len(by_direction) > 1:
            centres = [np.mean([m for m, _ in g], axis=0) for g in by_direction.values()]
            gaps += [float(np.linalg.norm(a - b)) for i, a in enumerate(centres) for b in centres[i + 1:]]
    configurations = {(k[0],) + k[2:] for k in revisited}
    visit_count = len({(k[0],) + k[2:] + (v,) for k, vs in revisited.items() for v in vs})
    between = spread(every)
    between_same = spread(same)
    revisit_mm = float(np.sqrt(jitter2 + between))
    same_mm = None if between_same is None else float(np.sqrt(jitter2 + between_same))
    # the floor takes only visits from one direction: the gap between approaches is a backlash or a
    # friction, which a model of the commanded joints along the path can have
    enough = len(same_configurations) >= MIN_REVISITED
    return Repeatability(jitter_mm, revisit_mm, same_mm, float(np.mean(gaps)) if gaps else None, len(configurations),
                         visit_count, same_mm if enough else None)


def _repeat_groups(data: MeasurementSet, by_visit: bool) -> list[list[int]]:
    groups: dict[tuple, list[int]] = {}
    for j, m in enumerate(data.markers):
        w = data.point_waypoint[j]
        place = (w,) if by_visit else (tuple(np.round(data.rho_mm[w], 9)), tuple(np.round(data.alpha_deg[w], 9)))
        groups.setdefault((int(data.point_session[j]), m.name) + place, []).append(j)
    return [g for g in groups.values() if len(g) > 1]
