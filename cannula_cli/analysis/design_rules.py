"""Design rules that ``cannula check`` applies to a valid design.

- clearance: each nested pair keeps at least ``requirements.min_clearance_mm``
  of diametral clearance (id of the outer tube minus od of the inner);
- strain: straightening a pre-curved section strains its outer fibre by
  |k| od / 2 (Euler-Bernoulli, as the paper's beam model); this stays below
  the material's recoverable strain;
- joint limits: each tube's translation limits stay inside 0 <= rho <= L
  (``core.joints`` rules 1-2), so every limit can be commanded.
"""

from __future__ import annotations

from dataclasses import dataclass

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


def static_rules(design: Design) -> list[RuleResult]:
    """Every rule that needs no mechanics solve."""
    return clearance_rule(design) + strain_rule(design) + joint_limit_rule(design)
