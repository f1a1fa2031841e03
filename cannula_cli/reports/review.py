"""The design review document: one markdown file and its plots, and the JSON summary."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.patches import Circle, Rectangle

from ..analysis.review import Review, model_parameters
from .bifurcation import plot_snap_map, snap_map_payload, snap_map_words
from .calibration import plot_residuals, plot_worst_shapes
from .drawing import TUBE_COLOURS, ShownShape
from .figures import save_figure, plot_shapes, plt
from .fk import CONFIGURATION_HEADER, configuration_record, configuration_rows
from .markdown import report_dir, table, write_report
from .tolerance import headline_parameters, plot_tornado


def _dominant(review: Review, name: str) -> tuple[str, float]:
    return review.tolerance.dominant(name)


def review_payload(review: Review, report_path: Path | None) -> dict:
    design = review.design
    names = [t.name for t in design.tubes]
    snaps = [snap_map_payload(design, m) for m in review.snap_maps]
    snap = snaps[0] if snaps else None
    payload = {
        "design": design.name,
        "file": review.design_path,
        "mechanics": review.mechanics,
        "parameters": model_parameters(review.design),
        "parameters_source": "calibrated ([calibration] table)" if design.calibration is not None else "nominal (tube dimensions and materials)",
        "passed": review.passed,
        "checks": [{"rule": r.rule, "passed": r.passed, "message": r.message} for r in review.rules],
        "snap_free_within_limits": review.snap_free_within_limits,
        "snaps_within_limits": [r.message for r in review.snap_limits],
        "critical_overlap_mm": snap["critical_overlap_mm"] if snap else None,
        "critical_overlap_words": snap["critical_overlap_words"] if snap else None,
        "shortest_snapping_overlap_mm": snap["shortest_snapping_overlap_mm"] if snap else None,
        "snap_maps": [{k: m[k] for k in ("rotate", "against", "beta_per_m", "critical_overlap_mm", "critical_overlap_source",
                                          "critical_overlap_bracket_mm", "critical_overlap_words",
                                          "shortest_snapping_overlap_mm")} for m in snaps],
        "configurations": {
            name: configuration_record(name, fk.configurations[-1], names, review.paths[name].alpha_deg[-1].tolist())
            for name, fk in review.shapes.items()
        },
        "workspace": {"samples": int(len(review.workspace.tip_mm)), "rejected_unreachable": review.workspace.rejected,
                      "snapped_on_the_way": int(review.workspace.snapped.sum()), "extent_mm": review.workspace.extent_mm,
                      "median_snap_margin_deg": _median_margin(review.workspace)},
        "tolerance": None if review.tolerance is None else {
            r.name: {"nominal": r.nominal, "low": r.low, "high": r.high, "dominant": _dominant(review, r.name)[0],
                     "dominant_share": _dominant(review, r.name)[1]} for r in review.tolerance.ranges
        },
        "strain": [{"tube": s.tube + 1, "section": s.section + 1, "strain_percent": 100 * s.strain,
                    "limit_percent": 100 * s.limit, "margin_percent": 100 * s.margin} for s in review.strains],
        "calibration": [
            {"measurements": path, "model": c.mechanics, "parameters": c.values,
             "before_mean_tip_error_mm": c.before.mean_tip_mm, "after_mean_tip_error_mm": c.after.mean_tip_mm,
             "after_max_tip_error_mm": c.after.max_tip_mm}
            for path, c in review.calibrations
        ],
        "notes": review.notes,
        "report": str(report_path) if report_path else None,
    }
    return payload


def plot_tube_set(review: Review, path) -> Path:
    """The tubes to scale: lengths at the home configuration, and the cross-section."""
    design = review.design
    n = len(design.tubes)
    rho = np.array(design.joints.home.rho_mm)
    fig, (ax, ax_cs) = plt.subplots(1, 2, figsize=(14, 1.4 + 0.9 * n), gridspec_kw={"width_ratios": [4, 1]})
    for i, tube in enumerate(design.tubes):
        y = n - 1 - i
        colour = TUBE_COLOURS[i % len(TUBE_COLOURS)]
        start = rho[i] - tube.transmission_mm
        ax.add_patch(Rectangle((start, y - 0.15), tube.transmission_mm, 0.3, color=colour, alpha=0.35,
                               label="straight transmission" if i == 0 else None))
        s = rho[i]
        for q, section in enumerate(tube.sections):
            curved = section.curvature_per_mm != 0
            ax.add_patch(Rectangle((s, y - 0.25), section.length_mm, 0.5, color=colour, alpha=0.9 if curved else 0.55,
                                   hatch=None if curved else "//", label=None))
            text = f"k = {section.curvature_per_mm:g}/mm (r = {1 / abs(section.curvature_per_mm):.0f} mm)" if curved else "straight"
            # straight sections labelled below the bar, curved ones above, so short neighbours do not collide
            ax.text(s + section.length_mm / 2, y + 0.32 if curved else y - 0.45, text, ha="center", fontsize=7)
            s += section.length_mm
        ax.text(start - 3, y, f"tube {i + 1} ({tube.name})\nod {tube.od_mm:g} / id {tube.id_mm:g} mm", ha="right", va="center", fontsize=8)
    ax.axvline(0, color="k", lw=1, ls="--", label="base frame origin, s = 0")
    lows = [r - t.transmission_mm for r, t in zip(rho, design.tubes)]
    highs = [r + t.preshaped_mm for r, t in zip(rho, design.tubes)]
    ax.set_xlim(min(lows) - 0.25 * (max(highs) - min(lows)), max(highs) + 10)
    ax.set_ylim(-0.7, n + 0.4)  # headroom for the legend
    ax.set_yticks([])
    ax.set_xlabel("arc length s at the home configuration [mm] (actuators at the left ends)")
    ax.set_title("lengths to scale: transmissions (light), pre-shaped sections (dark; hatched = straight)")
    ax.legend(fontsize=7, loc="upper left", ncol=2)
    for i, tube in enumerate(design.tubes):
        colour = TUBE_COLOURS[i % len(TUBE_COLOURS)]
        ax_cs.add_patch(Circle((0, 0), tube.od_mm / 2, color=colour, alpha=0.8, label=f"tube {i + 1}"))
        ax_cs.add_patch(Circle((0, 0), tube.id_mm / 2, color="white"))
    r_max = design.tubes[0].od_mm / 2
    ax_cs.set_xlim(-1.1 * r_max, 1.1 * r_max)
    ax_cs.set_ylim(-1.1 * r_max, 1.1 * r_max)
    ax_cs.set_aspect("equal")
    ax_cs.set_xlabel("[mm]")
    ax_cs.set_ylabel("[mm]")
    ax_cs.set_title("cross-section to scale")
    ax_cs.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))  # beside the rings, over none
    fig.suptitle(f"{design.name}: the tube set")
    fig.tight_layout()
    return save_figure(fig, path)


def _median_margin(workspace) -> float | None:
    """The median snap margin of the samples, a sample with no fold within a turn counted as 360 deg."""
    if workspace.margin_deg is None or not len(workspace.margin_deg):
        return None
    return float(np.median(np.minimum(workspace.margin_deg, 360.0)))


def plot_workspace(review: Review, path) -> Path:
    """Tip positions of the sampled joint values, coloured by their snap margin; those reached through a snap marked."""
    w = review.workspace
    fig, axes = plt.subplots(1, 3, figsize=(15, 5.6), layout="constrained")
    margin = np.minimum(w.margin_deg, 360.0) if w.margin_deg is not None else np.full(len(w.tip_mm), 360.0)
    points = None
    low, high = w.tip_mm.min(axis=0), w.tip_mm.max(axis=0)
    pad = 0.04 * float(np.max(high - low))
    for ax, (a, b) in zip(axes, ((0, 1), (0, 2), (1, 2))):
        # a red ring (red is in no part of viridis) under each sample reached through a snap: the ring shows, the
        # sample's colour stays uncovered
        ax.plot(w.tip_mm[w.snapped, a], w.tip_mm[w.snapped, b], "o", ms=5.5, mfc="none", mew=0.8, color="#e41a1c",
                label="a snap on the way from home (ringed)", zorder=1)
        points = ax.scatter(w.tip_mm[:, a], w.tip_mm[:, b], c=margin, s=3, cmap="viridis", vmin=0.0, vmax=360.0,
                            label="reached from home (colour: snap margin)", zorder=2)
        ax.set_xlabel(f"tip {'xyz'[a]} [mm]")
        ax.set_ylabel(f"tip {'xyz'[b]} [mm]")
        ax.set_xlim(low[a] - pad, high[a] + pad)
        ax.set_ylim(low[b] - pad, high[b] + pad)
        ax.set_aspect("equal", adjustable="box")  # to scale, the panel as tall as the data rather than the axis
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{'xyz'[a]}-{'xyz'[b]} projection (base frame)")
    handles, names = axes[0].get_legend_handles_labels()
    fig.legend(handles[::-1], names[::-1], fontsize=8, markerscale=2, loc="outside lower center", ncol=2)
    fig.colorbar(points, ax=list(axes), label="snap margin [deg] (360: none within a turn)", shrink=0.85)
    fig.suptitle(f"{review.design.name}: tip positions of {len(w.tip_mm)} joint values drawn inside the joint limits, "
                 f"each reached from home ({review.mechanics} model);\ncolour: the smallest rotation of one tube, the "
                 f"others held, before the robot snaps")
    return save_figure(fig, path)


RULE_HEADER = ["rule", "result", "numbers"]


def rule_rows(review: Review) -> list[list[str]]:
    """The design rules as the report and the page write them (result "pass" or "FAIL")."""
    return [[r.rule, "pass" if r.passed else "FAIL", r.message] for r in review.rules]


def sweep_payload(review: Review) -> dict | None:
    """The turn through a snap the page's slider shows (``analysis.review.SnapSweep``)."""
    sweep = review.sweep
    if sweep is None:
        return None
    names = [t.name for t in review.design.tubes]
    return {"rotate": f"tube {sweep.rotate + 1} ({names[sweep.rotate]})",
            "against": f"tube {sweep.against + 1} ({names[sweep.against]})", "l2_mm": sweep.l2_mm,
            "labels": sweep.path.labels, "rho_mm": sweep.path.rho_mm.tolist(), "alpha_deg": sweep.path.alpha_deg.tolist(),
            "tip_mm": [c.T_tip[:3, 3].tolist() for c in sweep.fk.configurations],
            "margin_deg": sweep.margin_deg.tolist(), "snaps": sweep.snaps}


def named_shapes(review: Review) -> list[ShownShape]:
    """The review's named configurations as its shape plots draw them, each with its joint values."""
    return [ShownShape(name, fk.shape(len(fk.configurations) - 1), tuple(fk.configurations[-1].rho),
                       tuple(np.degrees(fk.configurations[-1].alpha))) for name, fk in review.shapes.items()]


def write_review_page(review: Review, root, payload: dict) -> Path:
    """The interactive review page (``reports.html``) beside review.md, from the same payload."""
    from .html import (along_the_turn, figure_html, html_table, measurements_figure, note_html, path_figure, shapes_figure,
                       snap_map_figure, workspace_figure, write_page)

    design = review.design
    folder = report_dir(root, design.name)
    snaps = [snap_map_payload(design, m) for m in review.snap_maps]
    data = {**payload, "snap_maps": snaps, "sweep": sweep_payload(review)}
    verdict = "pass" if review.passed else "fail"
    sections = [("Summary", note_html(f'{verdict.upper()}: {sum(r.passed for r in review.rules)} of '
                                      f'{len(review.rules)} design rules pass ({review.mechanics} model, parameters '
                                      f'{payload["parameters_source"]}).', verdict)
                            + note_html("Key numbers: " + "; ".join(key_facts(review, payload)) + ".")
                            + html_table(RULE_HEADER, rule_rows(review)))]
    shapes = named_shapes(review)
    sections.append(("Shapes at the named configurations",
                     figure_html(shapes_figure(design, shapes, f"{design.name}: the named configurations to scale, each "
                                                                f"tube its outer diameter ({review.mechanics} model)"),
                                 "shapes") + html_table(CONFIGURATION_HEADER, configuration_rows(payload["configurations"].items()))))
    if review.sweep is not None:
        sweep = data["sweep"]
        words = (f"{sweep['rotate']} turned against {sweep['against']} at a curved overlap of {sweep['l2_mm']:.1f} mm "
                 f"(the swept overlap whose snap releases the most energy), from home, in {review.sweep.path.labels[2]} "
                 "steps; move the slider to follow it.")
        sections.append(("Turning through a snap", note_html(words) + figure_html(path_figure(
            design, review.sweep.path.labels, review.sweep.fk, review.sweep.margin_deg, review.sweep.snaps,
            f"{design.name}: {sweep['rotate']} turned at {sweep['l2_mm']:.1f} mm overlap ({review.sweep.fk.mechanics} model)",
            along_the_turn(design, review.sweep)), "path")))
    for m, snap in zip(review.snap_maps, snaps):
        sections.append((f"Snap map, {snap['rotate']} against {snap['against']}", note_html(snap_map_words(m, snap)) + figure_html(snap_map_figure(
            snap, f"{design.name}: where {snap['rotate']} snaps against {snap['against']} ({snap['mechanics']} model)"),
            f"snap-map-{m.rotate + 1}-{m.against + 1}")))
    w = payload["workspace"]
    sections.append(("Workspace", note_html(f'{w["samples"]} joint values drawn inside the joint limits, each '
                                            f'reached from home; {w["snapped_on_the_way"]} snap on the way.') + figure_html(
        workspace_figure(review.workspace, f"{design.name}: tip positions coloured by their snap margin"), "workspace")))
    for k, (path, c) in enumerate(review.calibrations):
        figure, scale = measurements_figure(c, f"{design.name}: {Path(path).name}, measured and predicted ({c.mechanics} model)")
        sections.append((f"Calibration on {Path(path).name}", note_html(
            f'mean tip error {c.before.mean_tip_mm:.2f} mm before, {c.after.mean_tip_mm:.2f} mm (max '
            f'{c.after.max_tip_mm:.2f}) after; errors drawn {scale:g} times their size.') + figure_html(figure, f"calibration-{k + 1}")))
    return write_page(folder / "review.html", f"Design review: {design.name}", sections, data)


def key_facts(review: Review, payload: dict, strong=str, code=str) -> list[str]:
    """The review's key numbers in words, as its summary and its page give them (``strong`` and ``code`` mark
    what markdown sets in bold and as code)."""
    facts = []
    if payload["critical_overlap_words"] is not None:
        facts.append(f"critical overlap {payload['critical_overlap_words']}")
    if review.snap_free_within_limits is not None:
        facts.append("snap-free within the joint limits" if review.snap_free_within_limits else strong("snaps within the joint limits"))
    if review.strains:
        worst = min(review.strains, key=lambda s: s.margin)
        facts.append(f"least strain margin {100 * worst.margin:.2f} % (tube {worst.tube + 1}, section {worst.section + 1})")
    if review.tolerance is not None and "beta_per_m" in review.tolerance.contributions:
        beta = review.tolerance.parameter("beta_per_m")
        facts.append(f"beta {beta.low:.1f} to {beta.high:.1f} 1/m from the tolerances, dominated by "
                     f"{review.tolerance.dominant_words('beta_per_m')}")
    ext = review.workspace.extent_mm
    facts.append("tip workspace x " + ", y ".join(f"{lo:.0f} to {hi:.0f}" for lo, hi in (ext["x"], ext["y"])) + f", z {ext['z'][0]:.0f} to {ext['z'][1]:.0f} mm")
    for path, c in review.calibrations:
        facts.append(f"calibrated on {code(Path(path).name)}: mean tip error {c.before.mean_tip_mm:.2f} -> {c.after.mean_tip_mm:.2f} mm")
    return facts


def write_review(review: Review, root) -> Path:
    design = review.design
    folder = report_dir(root, design.name)
    figures = {"tube set": plot_tube_set(review, folder / "review_tubes.png"),
               "workspace": plot_workspace(review, folder / "review_workspace.png")}
    shapes = named_shapes(review)
    figures["shapes"] = plot_shapes(shapes, [t.name for t in design.tubes],
                                    f"{design.name}: shape at each named configuration ({review.mechanics} model)",
                                    folder / "review_shapes.png")
    for m in review.snap_maps:
        figures[f"snap map {m.rotate + 1}-{m.against + 1}"] = plot_snap_map(design, m, folder / f"review_snap_map_{m.rotate + 1}_{m.against + 1}.png")
    if review.tolerance is not None:
        main = headline_parameters(review.tolerance)
        figures["tolerances"] = plot_tornado(design, review.tolerance, main, folder / "review_tornado.png")
    for k, (_, c) in enumerate(review.calibrations):
        figures[f"calibration {k + 1} residuals"] = plot_residuals(design, [c], folder / f"review_calibration_{k + 1}_residuals.png")
        figures[f"calibration {k + 1} shapes"] = plot_worst_shapes(design, [c], folder / f"review_calibration_{k + 1}_shapes.png")
    payload = review_payload(review, folder / "review.md")

    summary = [f"**{'PASS' if review.passed else 'FAIL'}**: {sum(r.passed for r in review.rules)} of {len(review.rules)} design rules pass "
               f"(the rules of `cannula check`).", ""]
    summary.append(table(RULE_HEADER, [[rule, "**FAIL**" if result == "FAIL" else result, numbers]
                                       for rule, result, numbers in rule_rows(review)]))
    facts = key_facts(review, payload, strong=lambda text: f"**{text}**", code=lambda text: f"`{text}`")
    summary += ["", "Key numbers: " + "; ".join(facts) + "."]

    params = payload["parameters"]
    sections = [("Summary", "\n".join(summary)), ("Model", (
        f"Mechanics model **{review.mechanics}**; parameters {payload['parameters_source']}"
        + (": " + ", ".join(f"{k} = {v:.4g}" for k, v in params.items()) if params else "") + ". "
        "Every number below comes from the functions of the single commands (`check`, `fk`, `bifurcation --sweep`, "
        "`tolerance`, `calibrate`) on this file." + (" " + " ".join(review.notes) if review.notes else "")
    ))]
    rows = []
    for i, t in enumerate(design.tubes):
        sections_text = "; ".join(f"{s.length_mm:g} mm at {s.curvature_per_mm:g}/mm" for s in t.sections)
        rows.append([f"{i + 1} ({t.name})", f"{t.od_mm:g}", f"{t.id_mm:g}", f"{t.transmission_mm:g}", sections_text,
                     t.material.name, f"{t.material.E_GPa:g}", f"{t.material.nu:.3g}", f"{t.material.shear_GPa:.4g}", f"{100 * t.material.max_strain:g}"])
    sections.append(("Tube set", table(["tube", "od [mm]", "id [mm]", "transmission L [mm]", "pre-shaped sections", "material",
                                        "E [GPa]", "Poisson", "G [GPa]", "max strain [%]"], rows) + f"\n\n![tube set]({figures['tube set'].name})"))
    w = payload["workspace"]
    sections.append(("Workspace", (
        f"{w['samples']} joint values drawn uniformly inside the joint limits ({w['rejected_unreachable']} unreachable ones rejected), "
        f"each reached from home; {w['snapped_on_the_way']} of them snap on the way. Colour: each sample's snap margin, the "
        f"smallest rotation of one tube (the others held) before the robot snaps"
        + ("" if w["median_snap_margin_deg"] is None else f" (median {w['median_snap_margin_deg']:.0f} deg, a full turn counted for none)")
        + f".\n\n![workspace]({figures['workspace'].name})"
    )))
    rows = [row[:-1] + ["**no**" if row[-1] == "no" else row[-1]] for row in configuration_rows(payload["configurations"].items())]
    sections.append(("Shapes at the named configurations", table(CONFIGURATION_HEADER, rows)
                     + f"\n\n![shapes]({figures['shapes'].name})"))
    if len(design.tubes) > 1:
        text = ["Each tube is rotated against each tube around it, from 0 to 360 deg and back, over the curved overlaps its "
                "translation limits reach, by continuation with the transmission model. The other tubes stay at home and still press on the rotated one, so a snap can come from its overlap with any of them.", ""]
        for m in review.snap_maps:
            snap = snap_map_payload(design, m)
            line = f"- **{snap['rotate']} against {snap['against']}**: "
            if snap["beta_per_m"] is not None:
                line += (f"closed form b1 = {snap['b1_per_m']:.3f} 1/m, b2 = {snap['b2']:.3f}, beta = {snap['beta_per_m']:.3f} 1/m, "
                         f"critical overlap -1/beta = {snap['critical_overlap_mm']:.1f} mm; ")
            line += (f"shortest swept overlap that snaps {snap['shortest_snapping_overlap_mm']:.1f} mm."
                     if snap["shortest_snapping_overlap_mm"] is not None else "no swept overlap snaps.")
            text.append(line)
        if not review.snap_maps:
            text.append("No pair of tubes has a curved overlap within the translation limits.")
        text += ["", "Within the joint limits (the `snap_free` rule's sweep):", ""] + [f"- {r.message}" for r in review.snap_limits]
        text += [""] + [f"![{name}]({p.name})" for name, p in figures.items() if name.startswith("snap map")]
        sections.append(("Snapping", "\n".join(text)))
    if review.tolerance is not None:
        rows = [[r.name, f"{r.nominal:.4g}", f"{r.low:.4g} to {r.high:.4g}",
                 "-" if r.mc_low != r.mc_low else f"{r.mc_low:.4g} to {r.mc_high:.4g}",
                 review.tolerance.dominant_words(r.name)] for r in review.tolerance.ranges]
        sections.append(("Tolerances", table(["parameter", "nominal", "first order (eq. 13)", "Monte Carlo", "dominant tolerance"], rows)
                         + f"\n\nA stated range is read as +-1 sigma about its middle (the paper's convention).\n\n![tornado]({figures['tolerances'].name})"))
    rows = [[f"{s.tube + 1} ({design.tubes[s.tube].name})", s.section + 1, f"{100 * s.strain:.2f}", f"{100 * s.limit:g}", f"{100 * s.margin:.2f}"]
            for s in review.strains]
    sections.append(("Strain margins", "Straightening a section of curvature k strains its outer fibre by |k| od / 2.\n\n"
                     + (table(["tube", "section", "strain [%]", "limit [%]", "margin [%]"], rows) if rows else "No pre-curved section.")))
    if review.calibrations:
        text = []
        for k, (path, c) in enumerate(review.calibrations):
            params_text = ", ".join(f"{p.name} = {p.value:.4g} ({p.interval_text})" for p in c.parameters)
            text += [f"`{path}` ({c.data.configuration_count} configurations, {len(c.data.markers)} points), {c.mechanics} model, "
                     f"{c.loss} loss: {params_text}; mean tip error {c.before.mean_tip_mm:.2f} mm before, {c.after.mean_tip_mm:.2f} mm "
                     f"(max {c.after.max_tip_mm:.2f}) after.", "",
                     f"![residuals]({figures[f'calibration {k + 1} residuals'].name})", "",
                     f"![worst shapes]({figures[f'calibration {k + 1} shapes'].name})", ""]
        sections.append(("Calibration", "\n".join(text)))
    else:
        saved = design.calibration
        words = "The design names no measurement files (`measurements = [...]`), so nothing was calibrated here."
        if saved is not None and saved.parameters:
            source = f" on `{saved.measurements}`" if saved.measurements else ""
            error = f", mean tip error {saved.mean_tip_error_mm:.2f} mm then" if saved.mean_tip_error_mm is not None else ""
            words = (f"Its `[calibration]` table holds parameters calibrated{source} ({saved.mechanics} model{error}), which "
                     f"every number above applies; {words[0].lower()}{words[1:]}")
        sections.append(("Calibration", words))
    return write_report(folder / "review.md", f"Design review: {design.name}", sections), payload
