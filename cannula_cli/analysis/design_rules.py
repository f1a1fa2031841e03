"""Design rules that ``cannula check`` applies to a valid design.

- clearance: each nested pair keeps at least ``requirements.min_clearance_mm``
  of diametral clearance (id of the outer tube minus od of the inner);
- strain: straightening a pre-curved section strains its outer fibre by
  |k| od / 2 (Euler-Bernoulli, as the paper's beam model); this stays below
  the material's recoverable strain;
- joint limits: each tube's translation limits stay inside 0 <= rho <= L
  (``core.joints`` rules 1-2), so every limit can be commanded;
- snap_free (only when ``[requirements] snap_free = true``): no snap within
  the joint limits;
- stability_margin (only with ``[requirements] min_stability_margin_deg``):
  at home and at every named configuration, reached from home, each tube can
  turn at least that far either way, the others held, before its branch ends
  (``core.differential.fold_distances``, transmission model).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..specs.design import Design


@dataclass(frozen=True)
class RuleResult:
    rule: str
    passed: bool
    message: str
    field: tuple = ()
    worst: dict | None = None


def clearance_rule(design: Design) -> list[RuleResult]:
    need = design.requirements.min_clearance_mm
    out = []
    for i in range(1, len(design.tubes)):
        outer, inner = design.tubes[i - 1], design.tubes[i]
        gap = outer.id_mm - inner.od_mm
        ok = gap >= need - 1e-12
        out.append(RuleResult(
            "clearance", ok,
            f"tube {i + 1} ({inner.name}) in tube {i} ({outer.name}): diametral clearance {gap:.3f} mm "
            + (f">= {need:g} mm" if ok else f"is below the required {need:g} mm"),
            ("tubes", i, "od_mm"),
        ))
    return out


def bending_strain(od_mm: float, curvature_per_mm: float) -> float:
    """Outer-fibre strain of straightening a section of curvature k: |k| od / 2."""
    return abs(curvature_per_mm) * od_mm / 2.0


def strain_rule(design: Design) -> list[RuleResult]:
    out = []
    for i, tube in enumerate(design.tubes):
        limit = tube.material.max_strain
        for q, section in enumerate(tube.sections):
            if section.curvature_per_mm == 0:
                continue
            strain = bending_strain(tube.od_mm, section.curvature_per_mm)
            ok = strain <= limit
            out.append(RuleResult(
                "strain", ok,
                f"tube {i + 1} ({tube.name}) section {q + 1}: straightening strain {100 * strain:.2f} % "
                + (f"<= {100 * limit:g} %" if ok else f"exceeds the recoverable {100 * limit:g} %"),
                ("tubes", i, "sections", q, "curvature_per_mm"),
            ))
    return out


def joint_limit_rule(design: Design) -> list[RuleResult]:
    limits = design.joints.limits.rho_mm
    if limits is None:
        return []
    out = []
    for i, (tube, (low, high)) in enumerate(zip(design.tubes, limits)):
        problems = []
        if low < 0:
            problems.append(f"min {low:g} mm is below 0 (the section would start inside the actuation unit)")
        if high > tube.transmission_mm:
            problems.append(f"max {high:g} mm exceeds the transmission length {tube.transmission_mm:g} mm")
        out.append(RuleResult(
            "joint_limits", not problems,
            f"tube {i + 1} ({tube.name}) rho limits [{low:g}, {high:g}] mm: "
            + ("; ".join(problems) if problems else "inside 0 <= rho <= L"),
            ("joints", "limits", "rho_mm", i),
        ))
    return out


def snap_rule(design: Design, overlaps_per_tube: int = 12, step_deg: float = 2.0) -> list[RuleResult]:
    """``[requirements] snap_free``: no snap anywhere in the joint limits (see ``snaps_within_limits``)."""
    if not design.requirements.snap_free:
        return []
    return snaps_within_limits(design, overlaps_per_tube, step_deg)


def snap_pairs(n: int) -> list[tuple[int, int]]:
    """Every pair (r, a), a < r (0-based): tube r rotated and translated against tube a, the rest at home."""
    return [(r, a) for r in range(1, n) for a in range(r)]


def snaps_within_limits(design: Design, overlaps_per_tube: int = 12, step_deg: float = 2.0) -> list[RuleResult]:
    """Whether the tube set can snap inside its joint limits, one result per tube r >= 2.

    Each tube r >= 2 is rotated against each tube a < r (held at home) over the largest
    relative rotation the alpha limits allow, at overlaps spanning its
    translation limits (other tubes at home), by continuation with the
    transmission model. Without alpha limits the full turn, 360 deg, is used.
    """
    from .bifurcation import overlaps_between, sweep_snaps

    tubes = design.robot.tubes
    home_rho = np.array(design.joints.home.rho_mm)
    rho_limits = design.joints.limits.rho_mm
    alpha_limits = design.joints.limits.alpha_deg
    out = []
    for r, a in snap_pairs(len(design.tubes)):
        low, high = rho_limits[r] if rho_limits else (0.0, design.tubes[r].transmission_mm)
        overlaps = overlaps_between(tubes, home_rho, r, a, low, high)
        if len(overlaps) > overlaps_per_tube:
            overlaps = list(np.linspace(overlaps[0], overlaps[-1], overlaps_per_tube))
        if alpha_limits:
            (lo_a, hi_a), (lo_r, hi_r) = alpha_limits[a], alpha_limits[r]
            reach = max(abs(hi_r - lo_a), abs(lo_r - hi_a))
        else:
            reach = 360.0
        reach = min(reach, 1080.0)
        name = f"tube {r + 1} ({design.tubes[r].name}) against tube {a + 1} ({design.tubes[a].name})"
        if not overlaps or reach <= 0:
            out.append(RuleResult("snap_free", True, f"{name}: no curved overlap or rotation to sweep", ("requirements", "snap_free")))
            continue
        snap_map = sweep_snaps(tubes, home_rho, np.radians(design.joints.home.alpha_deg), overlaps, r, a,
                               rho_max=high, max_deg=reach, step_deg=step_deg)
        snapping = snap_map.snapping
        if not snapping:
            out.append(RuleResult("snap_free", True,
                                  f"{name}: no snap for overlaps {overlaps[0]:.1f}-{overlaps[-1]:.1f} mm up to {reach:g} deg relative rotation",
                                  ("requirements", "snap_free")))
            continue
        worst = max(snapping, key=lambda e: e.energy_released_mJ)
        first = min(snapping, key=lambda e: e.snap_alpha_deg)
        out.append(RuleResult(
            "snap_free", False,
            f"{name}: snaps in {len(snapping)} of {len(snap_map.entries)} swept overlaps; worst at l2 = {worst.l2_mm:.1f} mm "
            f"(rho = {[round(x, 2) for x in worst.rho_mm]} mm) when the relative rotation reaches {worst.snap_alpha_deg:.1f} deg "
            f"(limits allow {reach:g} deg), releasing {worst.energy_released_mJ:.3g} mJ with a {worst.tip_jump_mm:.1f} mm tip jump; "
            f"earliest snap at {first.snap_alpha_deg:.1f} deg (l2 = {first.l2_mm:.1f} mm)",
            ("requirements", "snap_free"),
            worst={"l2_mm": worst.l2_mm, "rho_mm": worst.rho_mm, "snap_alpha_deg": worst.snap_alpha_deg,
                   "energy_released_mJ": worst.energy_released_mJ, "tip_jump_mm": worst.tip_jump_mm},
        ))
    return out


def stability_margin_rule(design: Design) -> list[RuleResult]:
    """The ``min_stability_margin_deg`` requirement (module docstring); nothing when the design sets none."""
    from ..core.differential import configuration_stability
    from ..specs.paths import path_from_home

    required = design.requirements.min_stability_margin_deg
    if required is None:
        return []
    names = ["home"] + list(design.joints.configurations)
    path = path_from_home(design, [(name, design.named_configuration(name)) for name in names[1:]])
    out = []
    for k, name in enumerate(names):
        # each configuration from home on its own: the margin of the configuration, not of a tour
        rho, alpha = path.rho_mm[[0, k]], path.alpha_rad[[0, k]]
        fk = design.robot.forward_kinematics(rho, alpha, "transmission" if design.robot.mechanics == "rigid" else None)
        margin = float(np.degrees(configuration_stability(fk, 1).margin_rad))
        passed = margin >= required
        shown = "no fold within a turn" if not np.isfinite(margin) else f"{margin:.1f} deg"
        out.append(RuleResult(
            "stability_margin", passed,
            f"{name}: snap margin {shown} {'>=' if passed else '<'} required {required:g} deg",
            ("requirements", "min_stability_margin_deg"),
            None if passed else {"configuration": name, "margin_deg": margin},
        ))
    return out


CURL_LIMIT_DEG = 180.0  # a section bending further curls back on itself


def design_warnings(design: Design) -> list[RuleResult]:
    """What a valid design may mean but likely does not, reported without failing the check: a pre-shaped
    section bending more than ``CURL_LIMIT_DEG`` (a tube curling back on itself: a length or a curvature in other
    units, most likely)."""
    out = []
    for i, tube in enumerate(design.tubes):
        for q, section in enumerate(tube.sections):
            bend_deg = float(np.degrees(abs(section.curvature_per_mm) * section.length_mm))
            if bend_deg > CURL_LIMIT_DEG:
                out.append(RuleResult(
                    "curl", False,
                    f"tube {i + 1} ({tube.name}) section {q + 1} bends {bend_deg:.0f} deg ({section.length_mm:g} mm at "
                    f"{section.curvature_per_mm:g} 1/mm): past {CURL_LIMIT_DEG:g} deg a tube curls back on itself; "
                    f"check the length (mm) and the curvature (1/mm)",
                    ("tubes", i, "sections", q, "length_mm")))
    return out


def all_rules(design: Design) -> list[RuleResult]:
    return static_rules(design) + snap_rule(design) + stability_margin_rule(design)


def static_rules(design: Design) -> list[RuleResult]:
    """Every rule that needs no mechanics solve."""
    return clearance_rule(design) + strain_rule(design) + joint_limit_rule(design)
