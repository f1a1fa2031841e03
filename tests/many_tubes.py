"""Design files of many nested tubes, written as a user would: for the design rules' bounds on tubes and sections."""


def nested_design_text(n: int, sections: int = 1, name: str = "many") -> str:
    """n nested nitinol tubes (clearance 0.06 mm, wall 0.05 mm), each with ``sections`` curved sections of 30 mm in
    all; home at rho_i = 10 i mm, limits +-3 mm around it, one bent configuration."""
    lines = [f'name = "{name}"', "", "[model]", 'mechanics = "transmission"', ""]
    od = 2.0
    for i in range(n):
        lines += ["[[tubes]]", f'name = "t{i + 1}"', f"od_mm = {od:.2f}", f"id_mm = {od - 0.1:.2f}",
                  f"transmission_mm = {100 + 20 * i}", "[tubes.material]", "E_GPa = 58.0", "poisson = 0.35"]
        for j in range(sections):
            lines += ["[[tubes.sections]]", f"length_mm = {30.0 / sections!r}", f"curvature_per_mm = {0.01 + 0.001 * i + 0.0005 * j:.4f}"]
        lines.append("")
        od -= 0.16
    rho = [10.0 * (i + 1) for i in range(n)]
    limits = ", ".join(f"[{r - 3}, {r + 3}]" for r in rho)
    bent = [float((37 * i) % 180) for i in range(n)]
    lines += ["[joints]", f"home = {{ rho_mm = {rho}, alpha_deg = {[0.0] * n} }}", "[joints.limits]", f"rho_mm = [{limits}]",
              f"alpha_deg = [{', '.join(['[-180.0, 180.0]'] * n)}]", "[joints.configurations]",
              f"bent = {{ rho_mm = {rho}, alpha_deg = {bent} }}", ""]
    return "\n".join(lines)
