"""Model parameters a calibration can fit, and the tube set each value implies.

One place turns named parameter values into a ``TubeSet``, so that
calibration, saved designs and every later command agree on what a
parameter means. Values are in the units their names state (the paper's:
b1 per metre, b2 and B pure numbers).

Glossary:

``b1_per_m``            b1 = c3 / c1 of eq. (7) [1/m] (two tubes)
``b2``                  b2 = c1 / c2 of eq. (7) [-] (two tubes)
``B``                   bending-stiffness ratio E1 I1 / (E2 I2) [-] (two
                        tubes), the torsionless model's parameter (Sec. VI-E)
``bending<i>_scale``    factor on tube i's bending stiffness E_i I_i, i >= 2
                        (only ratios shape the robot, so tube 1 is the reference)
``torsion<i>_scale``    factor on tube i's transmission stiffness c_i
``curvature<i>_scale``  factor on every precurvature of tube i
``curved_torsion_scale`` the distributed model's torsional stiffness of every
                        pre-shaped part relative to G J (``core.cosserat``)

Additive parameters (their nominal is 0; they act on the loads and joints,
not on the tubes, through ``loads_with_parameters`` and ``joints_with_parameters``):

``gravity_<x|y|z>_m_per_s2``  gravity in the base frame [m/s^2]
``tip_force_<x|y|z>_N``       a constant force on the tip in the base frame [N] (a tool's weight, a cable)
``rho<i>_offset_mm``          zero offset of tube i's translation [mm]
``base_offset_mm``            where the cannula leaves the actuation unit (the base-frame origin) relative
                              to the point the joint zeros are measured from, along the insertion axis [mm]:
                              every rho moves by it
``alpha<i>_offset_deg``       zero offset of tube i's rotation actuator [deg], i >= 2
                              (a common offset of every tube is a frame rotation)
``tool_offset_<x|y|z>_mm``    the point tracked as the tip is a tool's, at this fixed offset from the
                              tip in the tip frame (the innermost tube's material frame) [mm] (a tool screwed on, a marker's stalk)
``rho<i>_backlash_mm``        lost motion of tube i's translation stage [mm]
``alpha<i>_backlash_deg``     lost motion of tube i's rotation actuator [deg]
``rho<i>_friction_mm``        dead band of tube i's insertion in tube i - 1 (friction between them) [mm], i >= 2
``alpha<i>_friction_deg``     dead band of tube i's rotation in tube i - 1 (friction between them) [deg], i >= 2
``curvature<i>_grade``        how much tube i's precurvature changes along each pre-shaped section, distal end
                              minus proximal end over the section's curvature [-]
``stage_tilt_<x|y>_deg``      tube 1's rotation stage holds the cannula tilted from its rotation axis [deg]
``stage_eccentricity_<x|y>_mm`` tube 1's axis offset from its stage's rotation axis [mm]
``tracker_scale_percent``     the tracker reads every distance this many per cent long [%]
``clearance<i>_fraction``     how far tube i's axis sits off tube i - 1's where it leaves that bore, as a fraction
                              of the radial play (-1 to 1; > 0 toward tube i's own bending direction) [-], i >= 2

Backlash: the tube lags its command by half the lost motion, against the
direction of its last move along the path (``joints_with_parameters``, rows
in visiting order); before its first move it sits where it was commanded.
Friction between tubes i - 1 and i does the same to the relative motion: tube
i lags by half the dead band against the direction of the last move of its
joint relative to tube i - 1's.

Null values (``null_value``): the value at which a parameter leaves the model
as it was, so that a model with an effect added contains the model without
it. For ``curved_torsion_scale`` that is the stiff limit ``STIFF_SCALE`` (the
transmission model), fitted in decades (``LOG_PARAMETERS``).

How b1 and b2 map onto tubes (the paper fits them as the transmission model's
parameters). They are torsion parameters and change only the torsional
stiffnesses: the bending stiffnesses, hence B and c3 = K1 K2 / (K1 + K2) k1 k2,
stay as they are, b1 sets c1 = c3 / b1 and b2 sets c2 = c1 / b2, through G1
and G2. Eq. (12) relates b2 to B through the materials (b2 = B r with
r = (G1/E1) / (G2/E2) * L2 / L1), but a fit of the torsion must not move the
shapes, so that relation is not imposed: B changes only when ``B`` (or
``bending2_scale``) is fitted, and then it sets E1 (tube 2 is the reference)
before b1 and b2 are applied. At the nominal b1 and b2 this reproduces the
nominal tubes exactly.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np

from .loads import Loads
from .parameter_names import (GRAVITY_PARAMETERS, STAGE_ECCENTRICITY_PARAMETERS, STAGE_TILT_MIN_SPAN_DEG, STAGE_TILT_PARAMETERS,
                              TIP_FORCE_PARAMETERS, TOOL_OFFSET_PARAMETERS, TRACKER_SCALE_PARAMETER, TWO_TUBE_PARAMETERS,
                              Parameter, built_in_parameter)
from .tubes import MAX_TUBES, Tube, TubeSet
from .two_tube import b_parameters, bending_stiffness_ratio, c3_from_stiffness

def parameter_info(name: str, user: bool = True) -> Parameter:
    """The registry entry of a parameter name: cannula's own, or (``user``) one a user's effect declares
    (``core.effects``); ValueError for a name that is neither.

    >>> parameter_info("alpha2_offset_deg").kind, parameter_info("alpha2_offset_deg").tube
    ('alpha_offset', 1)
    """
    if user:
        from .effects import EFFECTS

        declared = EFFECTS.declared_parameter(name)
        if declared is not None:
            return declared
    return built_in_parameter(name)


def available_parameters(n: int) -> list[str]:
    """Every parameter name defined for a set of ``n`` tubes."""
    names = list(TWO_TUBE_PARAMETERS) if n == 2 else []
    names += [f"bending{i}_scale" for i in range(2, n + 1)]
    names += [f"torsion{i}_scale" for i in range(1, n + 1)]
    names += [f"curvature{i}_scale" for i in range(1, n + 1)]
    names += ["curved_torsion_scale", *GRAVITY_PARAMETERS, *TIP_FORCE_PARAMETERS, *TOOL_OFFSET_PARAMETERS]
    names += [f"rho{i}_offset_mm" for i in range(1, n + 1)] + ["base_offset_mm"]
    names += [f"alpha{i}_offset_deg" for i in range(2, n + 1)]
    names += [f"rho{i}_backlash_mm" for i in range(1, n + 1)] + [f"alpha{i}_backlash_deg" for i in range(1, n + 1)]
    names += [f"rho{i}_friction_mm" for i in range(2, n + 1)] + [f"alpha{i}_friction_deg" for i in range(2, n + 1)]
    names += [f"curvature{i}_grade" for i in range(1, n + 1)]
    names += [*STAGE_TILT_PARAMETERS, *STAGE_ECCENTRICITY_PARAMETERS, TRACKER_SCALE_PARAMETER]
    names += [f"clearance{i}_fraction" for i in range(2, n + 1)]
    from .effects import EFFECTS

    return names + EFFECTS.user_parameters()


def parameter_forms() -> list[str]:
    """The built-in parameter names as families, for help texts: ``torsion<i>_scale``, ``alpha<i>_offset_deg
    (i >= 2)``, ``gravity_<x|y|z>_m_per_s2``, each once, in ``available_parameters``' order (two and three tubes).

    >>> parameter_forms()[:4]
    ['b1_per_m (two tubes)', 'b2 (two tubes)', 'B (two tubes)', 'bending<i>_scale (i >= 2)']
    """
    from .effects import EFFECTS

    user = set(EFFECTS.user_parameters())
    forms: dict[str, tuple[int, set[str]]] = {}
    for name in dict.fromkeys(available_parameters(2) + available_parameters(3)):
        if name in user:
            continue
        tube = None if name in TWO_TUBE_PARAMETERS else re.search(r"(?<=[a-z])(\d+)(?=_)", name)
        component = re.search(r"_([xyz])_", name)
        form = re.sub(r"(?<=[a-z])\d+(?=_)", "<i>", name) if tube else name
        form = re.sub(r"_[xyz]_", "_<c>_", form) if component else form
        low, components = forms.get(form, (10**9, set()))
        forms[form] = (min(low, int(tube.group(1)) if tube else 0), components | ({component.group(1)} if component else set()))
    out = []
    for form, (low, components) in forms.items():
        text = form.replace("<c>", "<" + "|".join(sorted(components)) + ">")
        if form in TWO_TUBE_PARAMETERS:
            text += " (two tubes)"
        elif low > 1:
            text += f" (i >= {low})"
        out.append(text)
    return out


def why_not_a_parameter(name: str, n: int) -> str | None:
    """Why a name of a known family is no parameter of ``n`` tubes (None where it is one, or of no family)."""
    if name in available_parameters(n):
        return None
    if name in TWO_TUBE_PARAMETERS:
        return f"{name} is a parameter of the two-tube closed form (eq. 7); this design has {n} tubes"
    tube = re.search(r"(?<=[a-z])(\d+)(?=_)", name)
    if tube is None:
        return None
    i = int(tube.group(1))
    if i < 1 or i > n:
        return f"{name}: the design has tubes 1 to {n}"
    if name == "alpha1_offset_deg":
        return ("a zero offset of tube 1's rotation turns the whole robot about the insertion axis, which the "
                "registration of the measurement frame takes: fit alpha<i>_offset_deg for i >= 2")
    if name == "bending1_scale":
        return "only ratios of bending stiffness shape the robot, tube 1's is the reference: fit bending<i>_scale for i >= 2"
    if i == 1 and re.match(r"^(rho|alpha)1_friction_|^clearance1_", name):
        return f"{name}: friction and clearance are between a tube and the next outer one: i >= 2"
    return None


MECHANICS = ("rigid", "transmission", "distributed")  # in order of fidelity


def checked_mechanics(name: str) -> str:
    """``name`` if it is a mechanics model; ValueError naming the models otherwise (the one check every layer uses)."""
    if name not in MECHANICS:
        raise ValueError(f"unknown mechanics model {name!r}; expected one of {', '.join(MECHANICS)}")
    return name


def effect_parameters(effects: list[str], n: int) -> list[str]:
    """The parameters of a set of effects (``core.effects``), in order."""
    from .effects import EFFECTS

    return EFFECTS.parameters(effects, n)


def mechanics_for(effects: list[str], floor: str = "rigid") -> str:
    """The simplest mechanics model (at least ``floor``) that has every effect."""
    from .effects import EFFECTS

    need = [floor] + [EFFECTS[e].mechanics for e in effects if EFFECTS[e].mechanics]
    return max(need, key=MECHANICS.index)


def effects_of_mechanics(mechanics: str) -> list[str]:
    """The effects a mechanics model has by construction."""
    return {"rigid": [], "transmission": ["transmission_torsion"],
            "distributed": ["transmission_torsion", "curved_torsion"]}[mechanics]


def is_additive(name: str) -> bool:
    """Whether a parameter adds to a nominal 0 (else it is a positive factor or ratio)."""
    try:
        return parameter_info(name).additive
    except ValueError:
        return False


def additive_scale(name: str) -> float:
    return parameter_info(name).typical_size


def additive_bound(name: str) -> float:
    return parameter_info(name).bound


def null_value(name: str, nominal: float) -> float:
    return parameter_info(name).null_value(nominal)


def loads_with_parameters(loads: Loads, values: dict[str, float]) -> Loads:
    """The loads with the load effects applied (``core.effects``): gravity and the tip force replaced by the
    parameters given, the rest kept."""
    from .effects import EFFECTS

    return EFFECTS.applied("loads", loads, values, 0)


def observed_with_parameters(p_mm: np.ndarray, R: np.ndarray, markers, values: dict[str, float],
                             rho_mm: np.ndarray | None = None, alpha_rad: np.ndarray | None = None, exits=None):
    """Marker positions (M, 3) [mm] and frames (M, 3, 3) as the tracker sees them: the placement effects applied
    (``core.effects``: where the rig puts the cannula, given each marker's configuration's actual joints
    ``rho_mm``, ``alpha_rad`` (M, n) and the model's ``exits``, ``core.kinematics.Exits``), then the observation
    effects (a tool on the tip, the tracker's scale); ``markers`` (M,) names. ValueError where a placement
    effect is on and the joints are not given, or one that needs the exits (``clearance``) lacks them."""
    from .effects import EFFECTS

    markers = np.asarray(markers)
    if rho_mm is not None:
        rho_mm, alpha_rad = np.atleast_2d(np.asarray(rho_mm, dtype=float)), np.atleast_2d(np.asarray(alpha_rad, dtype=float))
        if exits is None and any(name.startswith("clearance") for name in values):
            raise ValueError("the clearance effect needs the model's frames where each tube leaves the one around it")
        p_mm, R = EFFECTS.applied("placement", (p_mm, R), values, rho_mm.shape[-1], markers, rho_mm, alpha_rad, exits)
    elif observes(values, MAX_TUBES, ("placement",)):  # every tube-numbered name a design can have
        raise ValueError("a placement effect needs each marker's joint values")
    return EFFECTS.applied("observation", (p_mm, R), values, 0, markers)


def observes(values: dict[str, float], n: int, layers: tuple[str, ...] = ("placement", "observation")) -> bool:
    """Whether any effect of ``layers`` (placement, observation) has a parameter among ``values`` (for ``n``
    tubes)."""
    from .effects import EFFECTS

    return any(e.acts_on in layers and set(e.parameters(n)) & set(values) for e in EFFECTS.values())


def joints_with_parameters(rho: np.ndarray, alpha_rad: np.ndarray, values: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """Joint values (W, n) [mm, rad] as the robot really had them: the joint effects applied (``core.effects``:
    measured plus the zero offsets, minus the backlash; rows in visiting order, see the module docstring).

    >>> rho, alpha = joints_with_parameters([[30, 40], [30, 40], [30, 40]], np.radians([[0, 0], [0, 20], [0, 10]]),
    ...                                     {"alpha2_backlash_deg": 4.0})
    >>> np.round(np.degrees(alpha[:, 1]), 6).tolist()   # lags 2 deg behind each move
    [0.0, 18.0, 12.0]
    """
    from .effects import EFFECTS

    rho, alpha = np.array(rho, dtype=float), np.array(alpha_rad, dtype=float)
    return EFFECTS.applied("joints", (rho, alpha), values, rho.shape[-1])


def data_can_tell(name: str, rho_mm: np.ndarray, alpha_deg: np.ndarray) -> bool:
    """Whether a path (W, n) in visiting order can tell a parameter from the others: a backlash only where its
    actuator reverses (else it is a zero offset), a friction only where its tube's motion relative to the next
    outer tube reverses, a stage's wobble only where tube 1 turns by ``STAGE_TILT_MIN_SPAN_DEG`` or more (else
    it is a fixed rotation of the whole robot, the frame's). Other parameters: True."""
    info = parameter_info(name)
    alpha_deg = np.asarray(alpha_deg, dtype=float)
    if info.kind in ("stage_tilt", "stage_eccentricity"):
        return bool(np.ptp(alpha_deg[:, 0]) >= STAGE_TILT_MIN_SPAN_DEG)
    if not info.kind.endswith(("_backlash", "_friction")):
        return True
    joint = np.asarray(rho_mm if info.kind.startswith("rho") else alpha_deg, dtype=float)
    q = joint[:, info.tube] - (joint[:, info.tube - 1] if info.kind.endswith("_friction") else 0.0)
    steps = np.sign(np.diff(q))
    return bool(np.any(steps > 0) and np.any(steps < 0))


def parameters_for(effects: list[str], n: int, data=None) -> list[str]:
    """The parameters of a set of effects; with ``data`` (measured joint values ``rho_mm`` and ``alpha_deg`` in
    visiting order, as a ``specs.measurements.MeasurementSet`` has them), without those the measured path cannot
    tell from the others (``data_can_tell``: the backlash of an actuator that never reverses is a zero offset)."""
    names = effect_parameters(effects, n)
    if data is None:
        return names
    return [name for name in names if data_can_tell(name, data.rho_mm, data.alpha_deg)]


def default_parameters(n: int, mechanics: str) -> list[str]:
    """What a calibration fits unless told otherwise: the paper's choice for two tubes."""
    if n == 2:
        return ["B"] if mechanics == "rigid" else ["b1_per_m", "b2"]
    bending = [f"bending{i}_scale" for i in range(2, n + 1)]
    if mechanics == "rigid":
        return bending
    return bending + [f"torsion{i}_scale" for i in range(1, n + 1)]


def parameter_conflicts(names: list[str]) -> str | None:
    """Why a set of parameter names cannot be fitted together, or None."""
    names = set(names)
    stiffness_ratio = names & {"B", "bending2_scale"}
    if len(stiffness_ratio) > 1:
        return f"{sorted(stiffness_ratio)} all set the stiffness ratio of tubes 1 and 2; choose one"
    if names & {"b1_per_m", "b2"} and names & {"torsion1_scale", "torsion2_scale"}:
        return "b1_per_m and b2 set the transmission stiffnesses of tubes 1 and 2; do not combine them with torsion1/2_scale"
    return None


def first_curved_section(tube: Tube) -> int | None:
    """The index of the tube's first curved section (None if it is straight)."""
    return next((q for q, k in enumerate(tube.section_curvatures) if k != 0), None)


def first_curvature(tube: Tube) -> float:
    """The curvature of the tube's first curved section [1/mm] (0 if it is straight)."""
    q = first_curved_section(tube)
    return 0.0 if q is None else tube.section_curvatures[q]


def nominal_values(tubes: TubeSet, names: list[str]) -> dict[str, float]:
    """The values the named parameters take for ``tubes`` as they are.

    >>> from cannula_cli.core.tubes import second_moment_of_area as I
    >>> t1 = Tube(2.39, 2.01, 58e3, 58e3 / 2.85, 93.5, (92.3,), (0.0099,))
    >>> t2 = Tube(1.60, 0.0, 58e3, 58e3 / 2.85, 218.5, (85.0,), (0.0138,))
    >>> v = nominal_values(TubeSet((t1, t2)), ["b1_per_m", "b2", "B"])
    >>> round(v["b1_per_m"], 2), round(v["b2"], 2), round(v["B"], 2)
    (5.22, 5.81, 2.49)
    """
    out = {}
    for name in names:
        if name in TWO_TUBE_PARAMETERS:
            b1, b2, B = two_tube_values(tubes)
            out[name] = {"b1_per_m": 1000.0 * b1, "b2": b2, "B": B}[name]
        elif name == "curved_torsion_scale":
            out[name] = tubes.tubes[0].curved_torsion_scale
        elif parameter_info(name).additive:
            out[name] = parameter_info(name).null_value(0.0)
        else:
            out[name] = 1.0
    return out


def two_tube_values(tubes: TubeSet) -> tuple[float, float, float]:
    """b1 [1/mm], b2 and B of two tubes (eq. 7 with c3 from their first curved sections; Sec. VI-E)."""
    t1, t2 = tubes.tubes
    c3 = c3_from_stiffness(t1.K, t2.K, first_curvature(t1), first_curvature(t2))
    b1, b2 = b_parameters(t1.c, t2.c, c3)
    return b1, b2, bending_stiffness_ratio(t1.K, t2.K)


def tubes_with_parameters(nominal: TubeSet, values: dict[str, float]) -> TubeSet:
    """The tube set the parameter ``values`` imply, starting from the ``nominal`` tubes.

    Scale factors apply first, then the two-tube parameters (see the module
    docstring). Raises ValueError for an unknown name, a value <= 0, or names
    that set the same thing twice.
    """
    conflict = parameter_conflicts(list(values))
    if conflict:
        raise ValueError(conflict)
    for name, value in values.items():
        info = parameter_info(name)
        if info.additive:
            if not np.isfinite(value):
                raise ValueError(f"{name} = {value} must be finite")
            if info.kind == "curvature_grade" and not info.tube < nominal.n:
                raise ValueError(f"{name}: no such tube parameter for {nominal.n} tubes")
            continue
        if not value > 0:
            raise ValueError(f"{name} = {value} must be positive")
        if name in TWO_TUBE_PARAMETERS and nominal.n != 2:
            raise ValueError(f"{name} is defined for two tubes; this design has {nominal.n}")
        if info.tube is not None and (not 0 <= info.tube < nominal.n or (info.kind == "bending" and info.tube == 0)):
            raise ValueError(f"{name}: no such tube parameter for {nominal.n} tubes")
    from .effects import EFFECTS

    # a grade splits each pre-shaped section, and the two-tube parameters read the first section's curvature:
    # it comes last
    graded = {k: v for k, v in values.items() if parameter_info(k).kind == "curvature_grade"}
    tubes = EFFECTS.applied("tubes", nominal, {k: v for k, v in values.items() if k not in graded}, nominal.n)
    if any(name in values for name in TWO_TUBE_PARAMETERS):
        tubes = TubeSet(tuple(_apply_two_tube(nominal, tubes, values)))
    return EFFECTS.applied("tubes", tubes, graded, nominal.n) if graded else tubes


def _apply_two_tube(nominal: TubeSet, scaled: TubeSet, values: dict[str, float]) -> list[Tube]:
    b1_nom, b2_nom, _ = two_tube_values(nominal)
    t1, t2 = scaled.tubes
    if "B" in values:
        t1 = dataclasses.replace(t1, E=values["B"] * t2.K / t1.I)
    if not ({"b1_per_m", "b2"} & set(values)):
        return [t1, t2]
    k1, k2 = first_curvature(t1), first_curvature(t2)
    if k1 == 0 or k2 == 0:
        raise ValueError("b1_per_m and b2 need both tubes to have a curved section")
    c3 = c3_from_stiffness(t1.K, t2.K, k1, k2)
    b1 = values.get("b1_per_m", 1000.0 * b1_nom) / 1000.0
    b2 = values.get("b2", b2_nom)
    c1 = c3 / b1
    c2 = c1 / b2
    t1 = dataclasses.replace(t1, G=c1 * t1.L / t1.J)
    t2 = dataclasses.replace(t2, G=c2 * t2.L / t2.J)
    return [t1, t2]


def parameter_label(name: str) -> str:
    """How reports write a parameter: the paper's symbol where it has one."""
    return {"b1_per_m": "b1 [1/m]", "b2": "b2", "B": "B"}.get(name, name)


__all__ = [
    "Parameter",
    "parameter_info",
    "available_parameters",
    "default_parameters",
    "parameter_conflicts",
    "nominal_values",
    "tubes_with_parameters",
    "parameter_label",
    "first_curvature",
    "first_curved_section",
    "null_value",
    "is_additive",
    "loads_with_parameters",
    "joints_with_parameters",
]

