"""The design file: a tube set, its tolerances, joint values and model choice.

Defaults (stated here and in the README): a tube's material defaults to
nitinol with E = 58 GPa (the middle of the 41-75 GPa the paper quotes),
Poisson's ratio 0.35 ("often taken to be approximately 0.35", Sec. VI-B),
recoverable strain 8 % and density 6450 kg/m^3.

Tolerances: a number is a symmetric +- tolerance, a two-element list
``[low, high]`` a range whose middle must be the nominal value (the paper's
propagation treats a range as +-1 sigma about its middle), and a string such
as ``"10%"`` a relative +- tolerance.
"""

from __future__ import annotations

import dataclasses
import math
import re
from functools import cached_property
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, field_validator, model_validator

from ..core.joints import joint_space_violations
from ..core.loads import Loads
from ..core.model import Cannula
from ..core.effects import EFFECTS
from ..core.parameters import available_parameters, is_additive, mechanics_for, parameter_conflicts
from ..core.tubes import MAX_TUBES, Tube, TubeSet, shear_modulus_from_poisson
from .errors import FieldError

NITINOL_E_GPA = 58.0
NITINOL_POISSON = 0.35
# a shear modulus this far from E is a units mistake, not a tube (isotropic: E/3 to E/2; wound polymers: about E/4)
JOINT_BOUND = {"rho_mm": 10_000.0, "alpha_deg": 36_000.0}  # 10 m of travel, 100 turns: beyond, a units mistake
MAX_E_OVER_G = 100.0
MAX_G_OVER_E = 2.0


def _not_text(value):
    """A number must be written as a number: "2.39" (in quotes) or true is refused, not converted."""
    if isinstance(value, (str, bool)):
        raise ValueError(f"is {'text' if isinstance(value, str) else 'a true/false value'}; expected a number (written without quotes)")
    return value


def _a_flag(value):
    if not isinstance(value, bool):
        raise ValueError("expected true or false (written without quotes)")
    return value


Number = Annotated[float, BeforeValidator(_not_text)]
Flag = Annotated[bool, BeforeValidator(_a_flag)]


# What every command stays quick on (a design review of 10 tubes of 6 sections takes under a minute): MAX_TUBES
MAX_SECTIONS_PER_TUBE = 20
MAX_SECTIONS = 60
MAX_OPTIMIZE_SAMPLES = 100_000  # tolerance samples of an optimised design's yields


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # inf and nan are never a dimension


ToleranceValue = Union[Number, tuple[Number, Number], str]
_PERCENT = re.compile(r"^\s*(\d+(\.\d*)?|\.\d+)\s*%\s*$")


def check_tolerance(value: ToleranceValue | None) -> ToleranceValue | None:
    if value is None:
        return None
    if isinstance(value, str):
        if not _PERCENT.match(value):
            raise ValueError(f"tolerance {value!r} is not a number, a [low, high] range or a percentage like '10%'")
        return value
    if isinstance(value, tuple):
        low, high = value
        if not (math.isfinite(low) and math.isfinite(high)) or low > high:
            raise ValueError(f"range [{low}, {high}] must be finite with low <= high")
        return value
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"tolerance {value} must be a finite +- value >= 0")
    return value


def tolerance_interval(value: ToleranceValue, nominal: float) -> tuple[float, float]:
    """The (low, high) interval a tolerance states about ``nominal``."""
    if isinstance(value, str):
        delta = abs(nominal) * float(value.strip().rstrip("%")) / 100.0
        return nominal - delta, nominal + delta
    if isinstance(value, tuple):
        return value
    return nominal - value, nominal + value


def _tolerance_low(value, nominal: float) -> float:
    return nominal if value is None else tolerance_interval(value, nominal)[0]


def _tolerance_high(value, nominal: float) -> float:
    return nominal if value is None else tolerance_interval(value, nominal)[1]


def _check_range_middle(value, nominal: float, path: tuple, name: str) -> None:
    if isinstance(value, tuple):
        middle = 0.5 * (value[0] + value[1])
        if not math.isclose(middle, nominal, rel_tol=1e-9, abs_tol=1e-12):
            raise FieldError(path, (
                f"range [{value[0]:g}, {value[1]:g}] has its middle at {middle:g} but the nominal {name} is "
                f"{nominal:g}; a range is read as +-1 sigma about its middle, so set the nominal to {middle:g} "
                f"or state the tolerance as +- value"
            ))


class MaterialTolerance(Strict):
    E_GPa: ToleranceValue | None = None
    poisson: ToleranceValue | None = None
    G_GPa: ToleranceValue | None = None

    _check = field_validator("E_GPa", "poisson", "G_GPa")(check_tolerance)


class Material(Strict):
    """Elastic properties; give Poisson's ratio (isotropic) or the shear modulus, not both.

    With ``G_GPa`` the material need not be isotropic (polymer tubes often
    have G near E/4): E and G are checked each, not a Poisson's ratio range.
    """

    name: str = "nitinol"
    E_GPa: Number = Field(NITINOL_E_GPA, ge=1e-4, le=1000.0, description="Young's modulus [GPa], 1e-4 to 1000")
    poisson: Number | None = Field(None, gt=0, lt=0.5, description="Poisson's ratio, in (0, 0.5)")
    G_GPa: Number | None = Field(None, gt=0, allow_inf_nan=False, description="shear modulus [GPa]; for anisotropic tubes, instead of poisson")
    max_strain: Number = Field(0.08, gt=0, lt=1, description="recoverable strain [-]")
    density_kg_per_m3: Number = Field(6450.0, gt=0, le=100_000.0)
    tolerance: MaterialTolerance = MaterialTolerance()

    @model_validator(mode="after")
    def _consistent(self) -> "Material":
        if self.poisson is not None and self.G_GPa is not None:
            raise FieldError(("G_GPa",), (
                f"give either poisson ({self.poisson}) or G_GPa ({self.G_GPa}), not both: "
                f"they are tied by E = 2 G (1 + poisson)"
            ))
        if self.G_GPa is not None and not self.E_GPa / MAX_E_OVER_G <= self.G_GPa <= MAX_G_OVER_E * self.E_GPa:
            raise FieldError(("G_GPa",), (
                f"{self.G_GPa:g} GPa with E_GPa {self.E_GPa:g}: expected a shear modulus between E/{MAX_E_OVER_G:g} "
                f"({self.E_GPa / MAX_E_OVER_G:.4g} GPa) and {MAX_G_OVER_E:g} E ({MAX_G_OVER_E * self.E_GPa:.4g} GPa)"
            ))
        _check_range_middle(self.tolerance.E_GPa, self.E_GPa, ("tolerance", "E_GPa"), "E_GPa")
        if _tolerance_low(self.tolerance.E_GPa, self.E_GPa) <= 0:
            raise FieldError(("tolerance", "E_GPa"), "allows a Young's modulus <= 0 GPa")
        if self.G_GPa is not None and _tolerance_low(self.tolerance.G_GPa, self.G_GPa) <= 0:
            raise FieldError(("tolerance", "G_GPa"), "allows a shear modulus <= 0 GPa")
        if self.poisson is not None and self.tolerance.poisson is not None:
            low, high = tolerance_interval(self.tolerance.poisson, self.poisson)
            # the paper's own range reaches 0.55 (its E and G from separate sources): only a shear modulus
            # that turns negative or infinite, nu <= -1, is refused; below 0 would be an auxetic tube
            if not (0 < low and high < 1):
                raise FieldError(("tolerance", "poisson"), f"allows Poisson's ratios {low:g} to {high:g}: expected within (0, 1)")
        if self.poisson is not None:
            _check_range_middle(self.tolerance.poisson, self.poisson, ("tolerance", "poisson"), "poisson")
        if self.G_GPa is not None:
            _check_range_middle(self.tolerance.G_GPa, self.G_GPa, ("tolerance", "G_GPa"), "G_GPa")
        return self

    @property
    def nu(self) -> float:
        if self.poisson is not None:
            return self.poisson
        if self.G_GPa is not None:
            return self.E_GPa / (2 * self.G_GPa) - 1
        return NITINOL_POISSON

    @property
    def shear_GPa(self) -> float:
        return self.G_GPa if self.G_GPa is not None else shear_modulus_from_poisson(self.E_GPa, self.nu)


class SectionTolerance(Strict):
    length_mm: ToleranceValue | None = None
    curvature_per_mm: ToleranceValue | None = None

    _check = field_validator("length_mm", "curvature_per_mm")(check_tolerance)


class Section(Strict):
    """A pre-shaped section of constant curvature (0 for straight)."""

    length_mm: Number = Field(ge=0.01, le=10_000.0, description="arc length [mm], 0.01 to 10,000")
    curvature_per_mm: Number = Field(allow_inf_nan=False, description="curvature [1/mm], 0 for straight; |k| <= 10 (a 0.1 mm radius)")

    @field_validator("curvature_per_mm")
    @classmethod
    def _curvature_in_1_per_mm(cls, k: float) -> float:
        if abs(k) > MAX_CURVATURE_PER_MM:
            raise ValueError(f"{k:g} 1/mm is a bend radius of {1.0 / abs(k):.3g} mm, beyond {MAX_CURVATURE_PER_MM:g} 1/mm; "
                             f"is it in 1/m? {k:g} 1/m is {k / 1000.0:g} 1/mm")
        return k
    tolerance: SectionTolerance = SectionTolerance()

    @model_validator(mode="after")
    def _ranges(self) -> "Section":
        if _tolerance_low(self.tolerance.length_mm, self.length_mm) <= 0:
            raise FieldError(("tolerance", "length_mm"), "allows a section length <= 0 mm")
        _check_range_middle(self.tolerance.length_mm, self.length_mm, ("tolerance", "length_mm"), "length_mm")
        _check_range_middle(
            self.tolerance.curvature_per_mm, self.curvature_per_mm, ("tolerance", "curvature_per_mm"), "curvature_per_mm"
        )
        return self


class TubeTolerance(Strict):
    od_mm: ToleranceValue | None = None
    id_mm: ToleranceValue | None = None
    transmission_mm: ToleranceValue | None = None

    _check = field_validator("od_mm", "id_mm", "transmission_mm")(check_tolerance)


class TubeSpec(Strict):
    """One tube: a straight transmission then one or more pre-shaped sections."""

    name: str = Field(min_length=1)
    od_mm: Number = Field(ge=0.01, le=100.0, description="outer diameter [mm], 0.01 to 100")
    id_mm: Number = Field(ge=0, le=100.0, description="inner diameter [mm], 0 for a solid wire")
    transmission_mm: Number = Field(ge=0.1, le=10_000.0, description="straight transmission length L, actuator to first section [mm], 0.1 to 10,000")
    sections: list[Section] = Field(min_length=1, max_length=MAX_SECTIONS_PER_TUBE, description=(
        f"pre-shaped sections from the transmission's end to the tip, 1 to {MAX_SECTIONS_PER_TUBE}"))
    material: Material = Material()
    tolerance: TubeTolerance = TubeTolerance()

    @model_validator(mode="after")
    def _geometry(self) -> "TubeSpec":
        if self.id_mm >= self.od_mm:
            raise FieldError(("id_mm",), f"{self.id_mm:g} must be below od_mm {self.od_mm:g}")
        for name in ("od_mm", "id_mm", "transmission_mm"):
            _check_range_middle(getattr(self.tolerance, name), getattr(self, name), ("tolerance", name), name)
        od_low = _tolerance_low(self.tolerance.od_mm, self.od_mm)
        id_high = _tolerance_high(self.tolerance.id_mm, self.id_mm)
        if od_low <= 0:
            raise FieldError(("tolerance", "od_mm"), f"allows an outer diameter of {od_low:g} mm: a tolerance must keep it above 0")
        if self.id_mm > 0 and _tolerance_low(self.tolerance.id_mm, self.id_mm) < 0:
            raise FieldError(("tolerance", "id_mm"), f"allows a negative inner diameter: expected a tolerance below {self.id_mm:g} mm")
        if id_high >= od_low:
            raise FieldError(("tolerance",), (
                f"allows an inner diameter of {id_high:g} mm with an outer one of {od_low:g} mm: the wall would vanish; "
                f"tighten the od_mm or id_mm tolerance"))
        if _tolerance_low(self.tolerance.transmission_mm, self.transmission_mm) <= 0:
            raise FieldError(("tolerance", "transmission_mm"), "allows a transmission length <= 0 mm")
        return self

    @property
    def preshaped_mm(self) -> float:
        return sum(s.length_mm for s in self.sections)

    def to_core(self) -> Tube:
        return Tube(
            od=self.od_mm,
            id=self.id_mm,
            E=self.material.E_GPa * 1e3,
            G=self.material.shear_GPa * 1e3,
            L=self.transmission_mm,
            section_lengths=tuple(s.length_mm for s in self.sections),
            section_curvatures=tuple(s.curvature_per_mm for s in self.sections),
            name=self.name,
            density=self.material.density_kg_per_m3,
        )


class JointValues(Strict):
    """One configuration: a translation and a rotation per tube, outermost first."""

    rho_mm: list[Number] = Field(description="translation of each tube [mm]")
    alpha_deg: list[Number] = Field(description="rotation of each tube [deg]")

    @field_validator("rho_mm", "alpha_deg")
    @classmethod
    def _finite(cls, values: list[float], info) -> list[float]:
        bound = JOINT_BOUND[info.field_name]
        for v in values:
            if not math.isfinite(v) or abs(v) > bound:
                raise ValueError(f"{v} is not a joint value: expected a finite number within +-{bound:g}")
        return values


class JointLimits(Strict):
    rho_mm: list[tuple[Number, Number]] | None = None
    alpha_deg: list[tuple[Number, Number]] | None = None

    @field_validator("rho_mm", "alpha_deg")
    @classmethod
    def _sizes(cls, limits, info):
        bound = JOINT_BOUND[info.field_name]
        for low, high in limits or []:
            if abs(low) > bound or abs(high) > bound:
                raise ValueError(f"[{low:g}, {high:g}]: expected limits within +-{bound:g}")
        return limits


class Joints(Strict):
    home: JointValues
    limits: JointLimits = JointLimits()
    configurations: dict[str, JointValues] = {}


Vector3 = tuple[Number, Number, Number]


# the largest load a thin tube set can carry and still be the robot this models: beyond, a units slip
LOAD_LIMITS = {"gravity_m_per_s2": (1000.0, "m/s^2, 100 g"), "tip_force_N": (100.0, "N"), "tip_moment_Nmm": (1e4, "N mm")}


def load_problem(name: str, vector) -> str | None:
    """Why a load vector (the design's [model] field ``name``, or its option) is refused, or None."""
    limit, unit = LOAD_LIMITS[name]
    if len(vector) != 3 or not all(math.isfinite(x) for x in vector):
        return f"{list(vector)} must be three finite numbers"
    size = math.hypot(*vector)
    if size > limit:
        return f"{list(vector)}: its size {size:.3g} is beyond {limit:g} {unit}; check the units"
    return None


MAX_CURVATURE_PER_MM = 10.0  # a 0.1 mm radius: no tube bends tighter


def calibration_range(name: str) -> tuple[float, float]:
    """The values a saved calibration parameter may take: what a fit can reach (a scale or ratio within a thousand
    times either way, an offset or load within ten times the bound a fit gives it, a user parameter within its
    declared bounds)."""
    from ..core.parameter_names import LOG_PARAMETERS
    from ..core.parameters import parameter_info

    if name in LOG_PARAMETERS:
        return LOG_PARAMETERS[name]
    try:
        info = parameter_info(name)
    except ValueError:
        return (-math.inf, math.inf)  # an unknown name is refused by its own check, with the names that exist
    if info.low is not None:
        return (info.low, info.high)
    if info.additive:
        reach = 10.0 * info.bound * info.typical_size
        return (-reach, reach)
    return (1e-3, 1e3)


def unknown_effect_message(name: str) -> str:
    """What to do about an effect name that is neither built in nor loaded: a design names effects, never loads one."""
    built_in = [n for n, e in EFFECTS.items() if e.built_in]
    return (f"unknown effect {name!r}: neither built in ({', '.join(built_in)}) nor loaded. An effect of your own is "
            f"loaded with --effects-from FILE.py (every command but check) or from an "
            f"installed package's 'cannula.effects' entry points; a design file never loads code, and cannula check "
            f"runs none")


class ModelSpec(Strict):
    """The mechanics model and the loads on the robot (base-frame vectors)."""

    mechanics: Literal["rigid", "transmission", "distributed"] = "transmission"
    curved_torsion_scale: Number = Field(1.0, gt=0, allow_inf_nan=False, description=(
        "distributed model: torsional stiffness of each tube's pre-shaped part relative to G J"))
    gravity_m_per_s2: Vector3 = Field((0.0, 0.0, 0.0), description="gravity in the base frame, e.g. [0, -9.81, 0]; the tubes' own weight")
    tip_force_N: Vector3 = (0.0, 0.0, 0.0)
    tip_moment_Nmm: Vector3 = (0.0, 0.0, 0.0)
    effects: list[str] = Field([], description="physical effects switched on (cannula diagnose recommends them): "
                               + ", ".join(EFFECTS) + ", or one of your own, loaded with --effects-from")

    @field_validator("effects")
    @classmethod
    def _known_effects(cls, effects: list[str]) -> list[str]:
        for e in effects:
            if e not in EFFECTS:
                raise ValueError(unknown_effect_message(e))
        if len(set(effects)) != len(effects):
            raise ValueError(f"{effects} lists an effect twice")
        return effects

    @property
    def effective_mechanics(self) -> str:
        """The mechanics model with every listed effect: at least ``mechanics``."""
        return mechanics_for(self.effects, self.mechanics)

    @field_validator("gravity_m_per_s2", "tip_force_N", "tip_moment_Nmm")
    @classmethod
    def _finite_vector(cls, v, info):
        problem = load_problem(info.field_name, v)
        if problem:
            raise ValueError(problem)
        return v

    def loads(self) -> Loads:
        return Loads(self.gravity_m_per_s2, self.tip_force_N, self.tip_moment_Nmm)


class FrameSpec(Strict):
    """A measurement frame: p_meas = R(rotation_vector_rad) p_base + translation_mm."""

    rotation_vector_rad: tuple[Number, Number, Number]
    translation_mm: tuple[Number, Number, Number]


class CalibrationSpec(Strict):
    """Fitted model parameters (``cannula calibrate --save``); every command uses them.

    ``parameters`` are named as in ``cannula_cli.core.parameters`` (b1_per_m,
    b2, B, bending<i>_scale, ...). The tolerances stay about the nominal
    values above, which the calibration does not change.
    """

    parameters: dict[str, Number]
    mechanics: Literal["rigid", "transmission", "distributed"]
    measurements: str = ""
    loss: str = ""
    frame: FrameSpec | None = None
    mean_tip_error_mm: Number | None = Field(None, ge=0)

    @field_validator("parameters")
    @classmethod
    def _positive(cls, values: dict[str, float]) -> dict[str, float]:
        for name, v in values.items():
            if not math.isfinite(v) or (v <= 0 and not is_additive(name)):
                raise ValueError(f"{name} = {v} must be a finite positive number (offsets and gravity may be any finite number)")
            low, high = calibration_range(name)
            if not low <= v <= high:
                raise ValueError(f"{name} = {v:g} is outside {low:g} to {high:g}, the range a fit of it can reach; "
                                 f"a value beyond is a units slip or a failed fit")
        return values


class Requirements(Strict):
    snap_free: Flag = False
    min_clearance_mm: Number = Field(0.05, ge=0, description="least diametral clearance between nested tubes [mm]")
    min_stability_margin_deg: Number | None = Field(None, gt=0, le=360, description=(
        "least rotation any one tube may make, the others held, before the robot snaps, at home and every named "
        "configuration [deg] (transmission model)"))


# what ``cannula optimize`` may vary: a tube's diameters and transmission, a section's length and curvature
OPTIMIZE_PATH = re.compile(r"^tubes\[(\d+)\]\.(?:(od_mm|id_mm|transmission_mm)|sections\[(\d+)\]\.(length_mm|curvature_per_mm))$")
OPTIMIZE_OBJECTIVES = ("yield", "strain", "length")


class OptimizeSpec(Strict):
    """``[optimize]``: the decision variables of ``cannula optimize``, their bounds, and what it aims for."""

    vary: list[str] = Field([], description=(
        "design values to vary, as paths into this file with 0-based indices: tubes[i].od_mm, tubes[i].id_mm, "
        "tubes[i].transmission_mm, tubes[i].sections[j].length_mm, tubes[i].sections[j].curvature_per_mm"))
    bounds: dict[str, tuple[Number, Number]] = Field({}, description="[low, high] of each varied value (default: +-20 % of its value)")
    objective: Literal["yield", "strain", "length"] = Field("yield", description=(
        "yield: maximise the share of manufactured sets that meet every requirement; strain (the largest share of "
        "a tube's recoverable strain used) or length (the sum of the tube lengths [mm]): minimise it with the "
        "yield at least min_yield"))
    min_yield: Number = Field(0.9, gt=0, le=1, description="the least yield a cost objective accepts")
    samples: int = Field(1000, ge=20, le=MAX_OPTIMIZE_SAMPLES, strict=True, description="tolerance samples of the final yields")
    targets: str = Field("", description="a target file (relative to this file) every set must reach")
    target_tolerance_mm: Number = Field(0.5, gt=0, le=100, description="how close the tip must come to a target [mm]")
    direction_tolerance_deg: Number = Field(5.0, gt=0, le=180, description="how close to a target's approach direction [deg]")

    @field_validator("targets")
    @classmethod
    def _target_file_inside_the_folder(cls, path: str) -> str:
        if path:
            _check_relative_path(path)
        return path


def _check_relative_path(p: str) -> None:
    parts = p.replace("\\", "/").split("/")
    if p.startswith(("/", "\\")) or (len(p) > 1 and p[1] == ":") or ".." in parts or "\x00" in p:
        raise ValueError(f"{p!r}: expected a path relative to the design file's folder, inside it "
                         f"(no absolute path, no '..'), so that a design names only its own data")


class Design(Strict):
    """A whole design file."""

    name: str = Field(min_length=1)
    description: str = ""
    tubes: list[TubeSpec] = Field(min_length=1, max_length=MAX_TUBES, description=f"tubes, outermost first, 1 to {MAX_TUBES}")
    joints: Joints
    model: ModelSpec = ModelSpec()
    requirements: Requirements = Requirements()
    calibration: CalibrationSpec | None = None
    measurements: list[str] = Field([], description="measurement CSV files (relative to this file) that `cannula review` calibrates against")
    optimize: OptimizeSpec | None = None

    @field_validator("measurements")
    @classmethod
    def _inside_the_design_folder(cls, paths: list[str]) -> list[str]:
        for p in paths:
            _check_relative_path(p)
        return paths

    @model_validator(mode="after")
    def _cross_checks(self) -> "Design":
        sections = sum(len(t.sections) for t in self.tubes)
        if sections > MAX_SECTIONS:
            raise FieldError(("tubes",), (
                f"{sections} sections in all; at most {MAX_SECTIONS} (every section adds links to every solve: "
                f"merge sections of equal curvature, or describe a gradual curve with fewer steps)"))
        for i in range(1, len(self.tubes)):
            outer, inner = self.tubes[i - 1], self.tubes[i]
            if inner.od_mm >= outer.id_mm:
                raise FieldError(("tubes", i, "od_mm"), (
                    f"tube {i + 1} ({inner.name}): od_mm {inner.od_mm:g} must be below tube {i}'s "
                    f"({outer.name}) id_mm {outer.id_mm:g}: the tubes do not nest"
                ))
        n = len(self.tubes)
        limits = self.joints.limits
        for key in ("rho_mm", "alpha_deg"):
            bounds = getattr(limits, key)
            if bounds is None:
                continue
            if len(bounds) != n:
                raise FieldError(("joints", "limits", key), f"has {len(bounds)} entries; expected one [min, max] per tube ({n})")
            for i, (low, high) in enumerate(bounds):
                if low > high:
                    raise FieldError(("joints", "limits", key, i), f"[{low:g}, {high:g}] has min above max")
        if self.calibration is not None:
            valid = available_parameters(n)
            for name in self.calibration.parameters:
                if name not in valid:
                    raise FieldError(("calibration", "parameters", name), (
                        f"unknown parameter for {n} tubes; expected some of {', '.join(valid)}"))
            conflict = parameter_conflicts(list(self.calibration.parameters))
            if conflict:
                raise FieldError(("calibration", "parameters"), conflict)
        if self.optimize is not None:
            for k, path in enumerate(self.optimize.vary):
                problem = self.optimize_path_problem(path)
                if problem:
                    raise FieldError(("optimize", "vary", k), problem)
            for path, (low, high) in self.optimize.bounds.items():
                if path not in self.optimize.vary:
                    raise FieldError(("optimize", "bounds", path), f"bounds a value that is not in vary {self.optimize.vary}")
                if not low < high:
                    raise FieldError(("optimize", "bounds", path), f"[{low:g}, {high:g}]: expected low < high")
        self.check_joint_values(self.joints.home, ("joints", "home"))
        for name, values in self.joints.configurations.items():
            self.check_joint_values(values, ("joints", "configurations", name))
        return self

    def optimize_path_problem(self, path: str) -> str | None:
        """Why ``path`` cannot be a decision variable of this design, or None."""
        match = OPTIMIZE_PATH.match(path)
        if not match:
            return (f"{path!r} is not a value cannula optimize can vary; expected tubes[i].od_mm, tubes[i].id_mm, "
                    "tubes[i].transmission_mm, tubes[i].sections[j].length_mm or tubes[i].sections[j].curvature_per_mm "
                    "(0-based indices)")
        i = int(match.group(1))
        if i >= len(self.tubes):
            return f"{path!r}: tube index {i} is outside this design's tubes 0..{len(self.tubes) - 1} (0-based)"
        if match.group(3) is not None and int(match.group(3)) >= len(self.tubes[i].sections):
            return (f"{path!r}: section index {match.group(3)} is outside tube {i} ({self.tubes[i].name})'s sections "
                    f"0..{len(self.tubes[i].sections) - 1} (0-based)")
        return None

    def check_joint_values(self, values: JointValues, path: tuple, limits: bool = True) -> None:
        """Raise FieldError unless ``values`` fit this design's tubes and joint space.

        Without ``limits`` the joint limits are not checked (the reachable joint
        space always is: a configuration outside it cannot exist).
        """
        n = len(self.tubes)
        for key in ("rho_mm", "alpha_deg"):
            got = len(getattr(values, key))
            if got != n:
                raise FieldError(path + (key,), f"has {got} values; expected {n}, one per tube (outermost first)")
        for key in ("rho_mm", "alpha_deg") if limits else ():
            bounds = getattr(self.joints.limits, key)
            if bounds is None:
                continue
            for i, (v, (low, high)) in enumerate(zip(getattr(values, key), bounds)):
                if not low - 1e-9 <= v <= high + 1e-9:
                    raise FieldError(path + (key, i), (
                        f"tube {i + 1} ({self.tubes[i].name}): {v:g} is outside the joint limits [{low:g}, {high:g}]"
                    ))
        violations = joint_space_violations(self.robot.nominal, np.array(values.rho_mm))
        if violations:
            i, reason = violations[0]
            raise FieldError(path + ("rho_mm", i), (
                f"tube {i + 1} ({self.tubes[i].name}): {values.rho_mm[i]:g} is not reachable: {reason}"
            ))

    @cached_property
    def robot(self) -> Cannula:
        """The design as the core's robot model, built once: the nominal tubes in core units, the mechanics
        with every listed effect, the saved calibration's parameter values and the stated loads."""
        scale = self.model.curved_torsion_scale
        nominal = TubeSet(tuple(dataclasses.replace(t.to_core(), curved_torsion_scale=scale) for t in self.tubes))
        values = dict(self.calibration.parameters) if self.calibration is not None else {}
        return Cannula(nominal, self.model.effective_mechanics, values, self.model.loads(), tuple(self.model.effects))

    def named_configuration(self, name: str) -> JointValues:
        if name == "home":
            return self.joints.home
        return self.joints.configurations[name]
