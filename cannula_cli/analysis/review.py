"""A design review: every analysis of one design, run by the functions the single commands use.

Nothing here computes a number of its own: the rules are ``check``'s, the
shapes ``fk``'s, the snap map ``bifurcation --sweep``'s, the ranges
``tolerance``'s and the fits ``calibrate``'s, so a review and the single
commands always agree.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..core.forward import ForwardKinematics
from ..core.parameters import nominal_values
from ..specs.design import Design
from ..specs.loading import measurement_files
from ..specs.paths import JointPath, path_from_home
from .bifurcation import SnapMap, SnapSweep, design_overlaps, design_snap_map, snap_sweep
from .calibration import CalibrationOptions, CalibrationResult, calibrate
from .design_rules import RuleResult, all_rules, bending_strain, snap_pairs, snaps_within_limits
from .tolerance import Propagation, propagate_linear, propagate_monte_carlo, quantities_from_design
from .workspace import Workspace, sample_workspace

STAGES = ("design rules", "shapes", "workspace", "snap map", "tolerances", "calibration")


@dataclass(frozen=True)
class StrainMargin:
    tube: int  # 0-based
    section: int
    strain: float
    limit: float

    @property
    def margin(self) -> float:
        return self.limit - self.strain


@dataclass
class ReviewCounts:
    """Sample sizes; tests use small ones."""

    workspace_samples: int = 2000
    monte_carlo_samples: int = 20_000
    snap_step_deg: float = 1.0
    snap_rule_overlaps: int = 12


@dataclass
class Review:
    design: Design
    design_path: str
    mechanics: str
    rules: list[RuleResult]
    snap_limits: list[RuleResult]
    paths: dict[str, JointPath]
    shapes: dict[str, ForwardKinematics]
    workspace: Workspace
    snap_maps: list[SnapMap]
    tolerance: Propagation | None
    strains: list[StrainMargin]
    calibrations: list[tuple[str, CalibrationResult]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    sweep: SnapSweep | None = None  # the first snap map's turn through a snap

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.rules)

    @property
    def snap_free_within_limits(self) -> bool | None:
        return all(r.passed for r in self.snap_limits) if self.snap_limits else None


def model_parameters(design: Design) -> dict[str, float]:
    """What produced the review's numbers: the calibrated parameters, else the nominal two-tube ones."""
    if design.calibration is not None:
        return dict(design.calibration.parameters)
    if len(design.tubes) == 2:
        return nominal_values(design.robot.tubes, ["b1_per_m", "b2", "B"])
    return {}


def strain_margins(design: Design) -> list[StrainMargin]:
    return [
        StrainMargin(i, q, bending_strain(t.od_mm, s.curvature_per_mm), t.material.max_strain)
        for i, t in enumerate(design.tubes) for q, s in enumerate(t.sections) if s.curvature_per_mm != 0
    ]


def review_design(design: Design, design_path: str | Path, mechanics: str, counts: ReviewCounts = ReviewCounts(),
                  progress=None, executor=None) -> Review:
    """Run every analysis of the review; ``progress(stage)`` is called before each stage; the workspace's samples
    are split over ``executor`` (``analysis.distribute``) when one is given."""
    from ..specs.measurements import read_measurements

    def stage(name):
        if progress is not None:
            progress(name)

    stage("design rules")
    rules = all_rules(design)
    snap_limits = [r for r in rules if r.rule == "snap_free"]
    if not design.requirements.snap_free and len(design.tubes) > 1:
        snap_limits = snaps_within_limits(design, counts.snap_rule_overlaps)

    stage("shapes")
    names = ["home"] + list(design.joints.configurations)
    paths, shapes = {}, {}
    for name in names:
        path = path_from_home(design, [] if name == "home" else [(name, design.named_configuration(name))])
        paths[name] = path
        shapes[name] = design.robot.forward_kinematics(path.rho_mm, path.alpha_rad, mechanics)

    stage("workspace")
    notes = []
    if mechanics == "distributed":
        notes.append("The workspace is drawn with the transmission model: the rod model takes about a second per sample.")
    workspace = sample_workspace(design, counts.workspace_samples, "transmission" if mechanics == "distributed" else mechanics,
                                 executor=executor)

    stage("snap map")
    snap_maps = []
    for r, a in snap_pairs(len(design.tubes)):
        if design_overlaps(design, design.robot.tubes, r, a):
            snap_maps.append(design_snap_map(design, r, a, step_deg=counts.snap_step_deg))
    if snap_maps and mechanics == "rigid":
        notes.append("The snap maps use the transmission model: the rigid model never snaps (Sec. VI-E).")
    sweep = snap_sweep(design, snap_maps[0]) if snap_maps else None

    stage("tolerances")
    quantities = quantities_from_design(design)
    tolerance = None
    if quantities is not None:
        tolerance = propagate_linear(quantities)
        if counts.monte_carlo_samples:
            tolerance = propagate_monte_carlo(tolerance, counts.monte_carlo_samples)

    stage("calibration")
    calibrations = []
    for path in measurement_files(design, design_path):
        data = read_measurements(design, path)
        calibrations.append((str(path), calibrate(design, data, CalibrationOptions(mechanics))))

    return Review(design, str(design_path), mechanics, rules, snap_limits, paths, shapes, workspace, snap_maps,
                  tolerance, strain_margins(design), calibrations, notes, sweep)
