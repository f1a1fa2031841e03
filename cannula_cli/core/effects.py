"""Physical effects: the one registry every command reads, built-in effects and a user's alike.

An effect is a switchable extension of the model with its own parameters.
It declares

- its parameters (``Parameter``: a name ending in its unit, the null value at
  which the effect vanishes, bounds, a typical size),
- the layer it changes (``acts_on``):

  ``tubes``        ``apply(tubes: TubeSet, values) -> TubeSet``: precurvature,
                   stiffness, lengths of the tubes
  ``joints``       ``apply(rho_mm (W, n), alpha_rad (W, n), values) -> (rho, alpha)``:
                   the map from commanded to actual joints, rows in visiting
                   order (so a path-dependent map, backlash say, sees the path)
  ``loads``        ``apply(loads: Loads, values) -> Loads``
  ``placement``    ``apply(p_mm (M, 3), R (M, 3, 3), markers (M,) names, rho_mm (M, n),
                   alpha_rad (M, n), exits, values) -> (p, R)``: where the rig
                   really puts each marker, given the actual joints of its
                   configuration and the model's geometry (a stage that holds
                   the cannula tilted: a wobble once per turn; a tube off the
                   axis of the bore it leaves); p and R are the model's, in
                   the base frame; ``exits`` (``core.kinematics.Exits``) where
                   each tube leaves the one around it, with its frame there
  ``observation``  ``apply(p_mm (M, 3), R (M, 3, 3), markers (M,) names, values)
                   -> (p, R)``: how the tracker sees each marker (a tool on the
                   tip, the tracker's scale); R is each marker's material frame
                   (``core.kinematics``)

- the mechanics it needs, if any (``transmission``, ``distributed``).

``values`` holds the effect's own parameters by name, in the units their
names state (``alpha2_gear_ratio``: a pure number; ``_mm``, ``_deg``), and
every array is in core units (mm, rad, N, N mm). The built-in effects below
are written through exactly this interface; ``register`` adds a user's
(``analysis.plugins`` loads them from a file or an installed package).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from .loads import Loads
from .parameter_names import (GRAVITY_PARAMETERS, STAGE_ECCENTRICITY_PARAMETERS, STAGE_TILT_PARAMETERS, TIP_FORCE_PARAMETERS,
                              TOOL_OFFSET_PARAMETERS, TRACKER_SCALE_PARAMETER, Parameter, built_in_parameter, move_directions)
from .kinematics import Exits
from .tubes import TubeSet

LAYERS = ("tubes", "joints", "loads", "placement", "observation")


@dataclass(frozen=True)
class Effect:
    """One effect (module docstring). ``parameters(n)`` names its parameters for n tubes; ``declared`` are a user
    effect's own parameter entries (the built-ins' live in ``core.parameters``); ``origin`` says where it was
    defined: ``built-in``, a file, or an installed package's entry point."""

    name: str
    summary: str
    acts_on: str
    apply: Callable
    parameters: Callable[[int], list[str]]
    mechanics: str | None = None
    declared: tuple[Parameter, ...] = ()
    origin: str = "built-in"

    @property
    def built_in(self) -> bool:
        return self.origin == "built-in"


class EffectError(RuntimeError):
    """A user's effect raised while it was applied: which effect, where it was defined, and what it raised."""

    def __init__(self, effect: Effect, where: str, exc: BaseException):
        self.effect, self.where, self.original = effect, where, exc
        super().__init__(f"effect {effect.name!r} ({where}) raised {type(exc).__name__}: {exc}")


def user_effect(name: str, summary: str, acts_on: str, apply: Callable, parameters: Sequence[Parameter],
                mechanics: str | None = None, origin: str = "user") -> Effect:
    """An effect of a user's: its parameters are the same for any number of tubes (name them by tube, e.g.
    ``alpha2_gear_ratio``). ValueError where a declaration is not one this registry can use."""
    if acts_on not in LAYERS:
        raise ValueError(f"effect {name!r}: acts_on {acts_on!r}; expected one of {', '.join(LAYERS)}")
    if mechanics not in (None, "rigid", "transmission", "distributed"):
        raise ValueError(f"effect {name!r}: mechanics {mechanics!r}; expected transmission, distributed or none")
    declared = tuple(_checked(name, p) for p in parameters)
    if not declared:
        raise ValueError(f"effect {name!r} declares no parameters")
    names = [p.name for p in declared]
    return Effect(name, summary, acts_on, apply, lambda n: list(names), mechanics, declared, origin)


def unit_suffix(unit: str) -> str | None:
    """How a parameter's name ends for its unit: ``_mm``, ``_deg``, ``_deg_per_m`` (deg/m), ``_percent`` (%);
    None for a pure number ("-", "1"), whose name may end as it likes (``alpha2_gear_ratio``).

    >>> unit_suffix("deg/m"), unit_suffix("1/mm"), unit_suffix("-")
    ('_deg_per_m', '_per_mm', None)
    """
    unit = unit.strip()
    if unit in ("-", "1", ""):
        return None
    words = unit.replace("%", "percent").replace("^", "").replace("*", "_").replace(" ", "_")
    words = words.replace("1/", "per_", 1) if words.startswith("1/") else words.replace("/", "_per_")
    return "_" + words


def _checked(effect: str, p: Parameter) -> Parameter:
    suffix = unit_suffix(p.unit)
    if suffix is not None and not p.name.endswith(suffix):
        raise ValueError(f"effect {effect!r}: parameter {p.name!r} has the unit {p.unit!r}, so its name must end in "
                         f"{suffix!r} (e.g. {p.name}{suffix}); a pure number takes unit '-'")
    if p.low is None or p.high is None or p.null is None:
        raise ValueError(f"effect {effect!r}: parameter {p.name!r} needs a null value and bounds")
    if not (np.isfinite(p.low) and np.isfinite(p.high) and p.low < p.high):
        raise ValueError(f"effect {effect!r}: parameter {p.name!r} bounds ({p.low}, {p.high}) must be finite, low < high")
    if not p.low <= p.null <= p.high:
        raise ValueError(f"effect {effect!r}: parameter {p.name!r} bounds ({p.low:g}, {p.high:g}) do not contain its null "
                         f"value {p.null:g}")
    if not (np.isfinite(p.typical_size) and p.typical_size > 0):
        raise ValueError(f"effect {effect!r}: parameter {p.name!r} needs a typical size > 0 (its scale)")
    return dataclasses.replace(p, effect=effect, additive=True)


# --- the built-in effects, through the interface above -------------------------------------------------------------

def _scaled(kind: str):
    """A tube property scaled by each tube's ``<kind><i>_scale`` (bending: E, torsion: G, curvature: every k)."""

    def apply(tubes: TubeSet, values: dict[str, float]) -> TubeSet:
        out = list(tubes.tubes)
        for name, value in values.items():
            i = built_in_parameter(name).tube
            t = out[i]
            if kind == "bending":
                out[i] = dataclasses.replace(t, E=t.E * value)
            elif kind == "torsion":
                out[i] = dataclasses.replace(t, G=t.G * value)
            else:
                out[i] = dataclasses.replace(t, section_curvatures=tuple(k * value for k in t.section_curvatures))
        return TubeSet(tuple(out))

    return apply


def _curved_torsion(tubes: TubeSet, values: dict[str, float]) -> TubeSet:
    return TubeSet(tuple(dataclasses.replace(t, curved_torsion_scale=values["curved_torsion_scale"]) for t in tubes.tubes))


def _gravity(loads: Loads, values: dict[str, float]) -> Loads:
    return dataclasses.replace(loads, gravity=tuple(values.get(k, g) for k, g in zip(GRAVITY_PARAMETERS, loads.gravity)))


def _tip_force(loads: Loads, values: dict[str, float]) -> Loads:
    return dataclasses.replace(loads, tip_force_N=tuple(values.get(k, f) for k, f in zip(TIP_FORCE_PARAMETERS, loads.tip_force_N)))


def _offsets(rho: np.ndarray, alpha: np.ndarray, values: dict[str, float]):
    """Zero offsets: tube i's translation (``rho<i>_offset_mm``), every translation (``base_offset_mm``), tube i's
    rotation (``alpha<i>_offset_deg``)."""
    rho, alpha = rho.copy(), alpha.copy()
    for name, v in values.items():
        info = built_in_parameter(name)
        if info.kind == "rho_offset":
            rho[..., info.tube] += v
        elif info.kind == "base_offset":
            rho += v
        else:
            alpha[..., info.tube] += np.radians(v)
    return rho, alpha


def _backlash(rho: np.ndarray, alpha: np.ndarray, values: dict[str, float]):
    """Lost motion: the tube lags its command by half of it, against the direction of its last move."""
    rho, alpha = rho.copy(), alpha.copy()
    for name, v in values.items():
        if v == 0:
            continue
        info = built_in_parameter(name)
        joint = rho if info.kind == "rho_backlash" else alpha
        half = 0.5 * (v if info.kind == "rho_backlash" else np.radians(v))
        joint[..., info.tube] -= half * move_directions(joint[..., info.tube])
    return rho, alpha


def _friction(rho: np.ndarray, alpha: np.ndarray, values: dict[str, float]):
    """Friction between tube i and the next outer tube i - 1 (Lock and Dupont, ICRA 2011, model it as Coulomb
    friction along the contact): the relative motion sticks until the joint has moved through a dead band,
    so tube i lags by half the band against the direction of its last move relative to tube i - 1. In rotation
    the band is 2 T (L_i / (G_i J_i) + L_(i-1) / (G_(i-1) J_(i-1))) for a friction torque T twisting both
    transmissions; in translation 2 F (L_i / (E_i A_i) + ...) for a friction force F, where the tubes' axial
    compliance and the stages' stick-slip add to it."""
    rho_given, alpha_given = rho, alpha
    rho, alpha = rho.copy(), alpha.copy()
    for name, v in values.items():
        if v == 0:
            continue
        info = built_in_parameter(name)
        rotation = info.kind == "alpha_friction"
        given, joint = (alpha_given, alpha) if rotation else (rho_given, rho)
        relative = given[..., info.tube] - given[..., info.tube - 1]
        joint[..., info.tube] -= 0.5 * (np.radians(v) if rotation else v) * move_directions(relative)
    return rho, alpha


# a graded section is solved as arcs of constant curvature, at most this many: on the prototype the tip is then within
# 0.5 % of the grade's effect from a smooth grade's (4 arcs: 15 %)
GRADE_STEPS = 16
# the arcs' error at the tip goes as g k l^2 / steps^2, so a section gets steps ~ sqrt(k l^2): the prototype's
# (k l^2 = 84 and 100 mm) 15 and 16, a 5 mm section of 0.015 / mm two
GRADE_STEPS_PER_ROOT_MM = 1.6


def grade_steps(length_mm: float, curvature_per_mm: float) -> int:
    """How many arcs a graded section of this length and mean curvature is solved as (2 to ``GRADE_STEPS``).

    >>> grade_steps(85.0, 0.0138), grade_steps(5.0, 0.015)
    (16, 2)
    """
    return int(min(GRADE_STEPS, max(2, np.ceil(GRADE_STEPS_PER_ROOT_MM * np.sqrt(abs(curvature_per_mm) * length_mm**2)))))


def _graded(tubes: TubeSet, values: dict[str, float]) -> TubeSet:
    """Precurvature that varies linearly along each pre-shaped section of tube i: k (1 + g (s / l - 1/2)) over the
    section's length l, so that its mean stays k (``curvature<i>_scale`` sets that), in ``grade_steps`` arcs
    (each at the curvature of its middle). A superelastic tube shape-set on a mandrel keeps the mandrel's
    curvature only where it was held against it; a relaxed or re-set tube changes along its length."""
    out = list(tubes.tubes)
    for name, g in values.items():  # split at g = 0 too: a batch of robots shares one count of sections
        i = built_in_parameter(name).tube
        t = out[i]
        lengths, curvatures = [], []
        for length, k in zip(t.section_lengths, t.section_curvatures):
            if k == 0:
                lengths.append(length)
                curvatures.append(k)
                continue
            steps = grade_steps(length, k)
            middles = (np.arange(steps) + 0.5) / steps
            lengths += [length / steps] * steps
            curvatures += [float(k * (1.0 + g * (m - 0.5))) for m in middles]
        out[i] = dataclasses.replace(t, section_lengths=tuple(lengths), section_curvatures=tuple(curvatures))
    return TubeSet(tuple(out))


def _about_z(angle_rad: np.ndarray) -> np.ndarray:
    """(M, 3, 3) rotations about the base z axis."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    R = np.zeros(np.shape(angle_rad) + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def _stage_wobble(p: np.ndarray, R: np.ndarray, markers, rho: np.ndarray, alpha: np.ndarray, exits,
                  values: dict[str, float]):
    """Tube 1's rotation stage holds the cannula tilted by the small rotation t = (tilt_x, tilt_y, 0) and with its
    axis off the rotation axis by e = (ecc_x, ecc_y, 0), both fixed in the stage, which turns by alpha1 about the
    insertion axis: every point is turned about the base origin by C = Rz(alpha1) Rot(t) Rz(-alpha1) and moved
    by Rz(alpha1) e, a wobble once per turn of tube 1. (A stage axis tilted against the insertion axis adds a
    constant rotation of the whole robot, which the registration of the tracker's frame takes.)"""
    from scipy.spatial.transform import Rotation  # only where a wobble is fitted: reading a design stays light

    tilt = np.radians([values.get(STAGE_TILT_PARAMETERS[0], 0.0), values.get(STAGE_TILT_PARAMETERS[1], 0.0), 0.0])
    e = np.array([values.get(STAGE_ECCENTRICITY_PARAMETERS[0], 0.0), values.get(STAGE_ECCENTRICITY_PARAMETERS[1], 0.0), 0.0])
    tilted = Rotation.from_rotvec(tilt).as_matrix()
    Rz = _about_z(alpha[:, 0])
    C = Rz @ tilted @ np.swapaxes(Rz, -1, -2)
    return np.einsum("mij,mj->mi", C, p) + Rz @ e, C @ R


def _clearance(p: np.ndarray, R: np.ndarray, markers, rho: np.ndarray, alpha: np.ndarray, exits: Exits,
               values: dict[str, float]):
    """Tube i leaves tube i - 1's bore off its axis, by the fraction f of its radial play c (``Exits.play_mm``)
    along its own bending direction (its material x there; f < 0: away from it): a precurved tube held straight
    in a bore bears on the wall on the side it bends toward where it leaves it. Every point beyond that exit,
    on tube i or inside it, moves by that offset, f c R_exit x (its direction turns with tube i against tube
    i - 1: once per relative turn); the tilt the play also allows is left out."""
    p = p.copy()
    for name, fraction in values.items():
        i = built_in_parameter(name).tube
        beyond = exits.marker_s_mm > exits.s_mm[:, i] + 1e-9
        offset = fraction * exits.play_mm[i] * exits.frames[:, i, :3, 0]
        p[beyond] += offset[beyond]
    return p, R


def _tracker_scale(p: np.ndarray, R: np.ndarray, markers, values: dict[str, float]):
    """The tracker reads every distance (1 + s / 100) long: a scale about its own origin, which is one about the
    base origin and a shift the registration of its frame takes."""
    return p * (1.0 + values[TRACKER_SCALE_PARAMETER] / 100.0), R


def _tool_on_the_tip(p: np.ndarray, R: np.ndarray, markers, values: dict[str, float]):
    """The point tracked as ``tip`` sits at a fixed offset o in the tip frame: p + R o."""
    offset = np.array([values.get(k, 0.0) for k in TOOL_OFFSET_PARAMETERS], dtype=float)
    tip = np.asarray(markers) == "tip"
    p = p.copy()
    p[tip] += R[tip] @ offset
    return p, R


def _built_in() -> dict[str, Effect]:
    def fixed(*names):
        return lambda n: list(names)

    return {e.name: e for e in (
        Effect("transmission_torsion", "torsional wind-up of the straight transmissions (eq. 3)", "tubes", _scaled("torsion"),
               lambda n: [f"torsion{i}_scale" for i in range(1, n + 1)], "transmission"),
        Effect("curved_torsion", "torsion inside the pre-curved sections (the distributed model)", "tubes", _curved_torsion,
               fixed("curved_torsion_scale"), "distributed"),
        Effect("gravity", "the tubes' own weight", "loads", _gravity, fixed(*GRAVITY_PARAMETERS)),
        Effect("precurvature", "a scale error on the tubes' precurvatures", "tubes", _scaled("curvature"),
               lambda n: [f"curvature{i}_scale" for i in range(1, n + 1)]),
        Effect("lengths", "zero offsets of the tubes' translations", "joints", _offsets,
               lambda n: [f"rho{i}_offset_mm" for i in range(1, n + 1)]),
        Effect("base_offset", "where the cannula leaves the actuation unit relative to the joint zeros, along the "
               "insertion axis", "joints", _offsets, fixed("base_offset_mm")),
        Effect("angle_offset", "zero offsets of the rotation actuators", "joints", _offsets,
               lambda n: [f"alpha{i}_offset_deg" for i in range(2, n + 1)]),
        Effect("stiffness", "the bending-stiffness ratio of the tubes", "tubes", _scaled("bending"),
               lambda n: [f"bending{i}_scale" for i in range(2, n + 1)]),
        Effect("tip_load", "a constant force on the tip (a tool's weight, a cable)", "loads", _tip_force,
               fixed(*TIP_FORCE_PARAMETERS)),
        Effect("tool_offset", "the tracked tip is a tool's point at a fixed offset from the tip (tip frame)", "observation",
               _tool_on_the_tip, fixed(*TOOL_OFFSET_PARAMETERS)),
        Effect("backlash", "lost motion of the rotation and translation actuators, depending on the direction of the "
               "last move", "joints", _backlash,
               lambda n: [f"alpha{i}_backlash_deg" for i in range(1, n + 1)] + [f"rho{i}_backlash_mm" for i in range(1, n + 1)]),
        Effect("friction", "friction between neighbouring tubes: each tube's rotation and insertion relative to the next "
               "outer one lag by a dead band, depending on the direction of the last relative move", "joints", _friction,
               lambda n: [f"alpha{i}_friction_deg" for i in range(2, n + 1)] + [f"rho{i}_friction_mm" for i in range(2, n + 1)]),
        Effect("precurvature_grade", "precurvature that varies linearly along each pre-shaped section", "tubes", _graded,
               lambda n: [f"curvature{i}_grade" for i in range(1, n + 1)]),
        Effect("stage_wobble", "tube 1's rotation stage holds the cannula tilted and off its axis: a wobble once per turn",
               "placement", _stage_wobble, fixed(*STAGE_TILT_PARAMETERS, *STAGE_ECCENTRICITY_PARAMETERS)),
        Effect("clearance", "each inner tube leaves the outer tube's bore off its axis, within the radial play, toward "
               "its own bending direction", "placement", _clearance,
               lambda n: [f"clearance{i}_fraction" for i in range(2, n + 1)]),
        Effect("tracker_scale", "the tracker reads distances a fixed fraction long", "observation", _tracker_scale,
               fixed(TRACKER_SCALE_PARAMETER)),
    )}


@dataclass
class Registry:
    """The effects by name, built-ins first, in the order they were registered (the order they are applied in)."""

    effects: dict[str, Effect] = field(default_factory=_built_in)

    def __contains__(self, name) -> bool:
        return name in self.effects

    def __getitem__(self, name: str) -> Effect:
        return self.effects[name]

    def __iter__(self):
        return iter(self.effects)

    def __len__(self) -> int:
        return len(self.effects)

    def items(self):
        return self.effects.items()

    def values(self):
        return self.effects.values()

    def register(self, effect: Effect) -> None:
        """Add a user's effect; ValueError if its name, or one of its parameters', is taken."""
        if effect.name in self.effects:
            raise ValueError(f"effect {effect.name!r} ({effect.origin}) is already defined ({self.effects[effect.name].origin})")
        for p in effect.declared:
            owner = self.parameter_owner(p.name)
            if owner is not None:
                raise ValueError(f"effect {effect.name!r} ({effect.origin}): parameter {p.name!r} is already a parameter of "
                                 f"{owner}")
        self.effects[effect.name] = effect

    def unregister(self, name: str) -> None:
        """Remove a user's effect (tests, and a file loaded again)."""
        if self.effects[name].built_in:
            raise ValueError(f"{name!r} is built in")
        del self.effects[name]

    def parameter_owner(self, name: str) -> str | None:
        """Which effect (or the built-in parameter families) already defines a parameter name."""
        for effect in self.effects.values():
            if any(p.name == name for p in effect.declared):
                return f"effect {effect.name!r}"
        try:
            built_in_parameter(name)
            return "cannula's built-in parameters"
        except ValueError:
            return None

    def declared_parameter(self, name: str) -> Parameter | None:
        for effect in self.effects.values():
            for p in effect.declared:
                if p.name == name:
                    return p
        return None

    def user_parameters(self) -> list[str]:
        return [p.name for e in self.effects.values() for p in e.declared]

    def parameters(self, effects: list[str], n: int) -> list[str]:
        """The parameters of a set of effects, in order."""
        return [p for e in effects for p in self.effects[e].parameters(n)]

    def applied(self, layer: str, state, values: dict[str, float], n: int, *extra):
        """``state`` with every effect of ``layer`` applied whose parameters (for ``n`` tubes) ``values`` name, in
        registry order; ``extra`` goes to each apply before the values. A user's effect that raises is reported
        as ``EffectError``."""
        for effect in self.effects.values():
            if effect.acts_on != layer:
                continue
            mine = {name: values[name] for name in effect.parameters(n) if name in values}
            if not mine:
                continue
            if effect.built_in:
                state = effect.apply(*_as_tuple(state), *extra, mine)
                continue
            try:
                state = _checked_output(layer, state, effect.apply(*_as_tuple(state), *extra, mine))
            except Exception as exc:  # noqa: BLE001 - the user's code: reported with where it was defined
                raise EffectError(effect, _where(effect, exc), exc) from exc
        return state


def _checked_output(layer: str, before, after):
    """What a user's apply returned, if it is what its layer needs: the same kind, shapes, and finite numbers."""
    if layer == "tubes":
        if not isinstance(after, TubeSet) or after.n != before.n:
            raise TypeError(f"a tubes effect must return a TubeSet of {before.n} tubes, not {type(after).__name__}")
        return after
    if layer == "loads":
        if not isinstance(after, Loads):
            raise TypeError(f"a loads effect must return a Loads, not {type(after).__name__}")
        return after
    if not (isinstance(after, tuple) and len(after) == 2):
        raise TypeError(f"a {layer} effect must return two arrays, {'rho and alpha' if layer == 'joints' else 'p and R'}")
    out = tuple(np.asarray(a, dtype=float) for a in after)
    for a, b in zip(out, before):
        if a.shape != np.shape(b):
            raise ValueError(f"returned an array of shape {a.shape} where {np.shape(b)} was given")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"returned {int(np.sum(~np.isfinite(a)))} values that are NaN or infinite")
    return out


def _as_tuple(state):
    return state if isinstance(state, tuple) else (state,)


def _where(effect: Effect, exc: BaseException) -> str:
    """The file and line of the user's code where ``exc`` was raised (the innermost frame in the effect's file)."""
    import traceback

    frames = traceback.extract_tb(exc.__traceback__)
    mine = [f for f in frames if effect.origin.endswith(f.filename) or f.filename in effect.origin]
    frame = (mine or frames)[-1] if frames else None
    return f"{effect.origin}, {frame.filename}:{frame.lineno}" if frame else effect.origin


EFFECTS = Registry()


def parameter(name: str, unit: str, null: float, bounds: tuple[float, float], scale: float) -> Parameter:
    """A user effect's parameter: its name (ending in its unit, e.g. ``alpha2_gear_ratio``, ``k2_drift_per_mm2``),
    unit, the null value where the effect vanishes, bounds (which must contain it) and a typical size (the
    step a fit takes in it)."""
    low, high = bounds
    return Parameter(name, "user", unit, True, typical_size=float(scale), null=float(null), low=float(low), high=float(high))


def effect(name: str, summary: str, acts_on: str, apply: Callable, parameters: Sequence[Parameter],
           mechanics: str | None = None) -> Effect:
    """A user's effect (module docstring): what it is in one line, the layer it changes, the function that changes
    it, its parameters, and the mechanics it needs if any. The built-ins are this same kind of object."""
    return user_effect(name, summary, acts_on, apply, parameters, mechanics)
