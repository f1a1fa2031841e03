"""Snap maps, energy landscapes, hysteresis and beta fits: JSON, figures, markdown."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..analysis.bifurcation import BetaFit, SnapMap, energy_landscape, landscape_index
from .markdown import report_dir, run_name, table, verdict_section, write_report


def _num(x):
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else float(x)


def snap_map_payload(design, snap_map: SnapMap) -> dict:
    cf = snap_map.closed_form
    entries = []
    for e in snap_map.entries:
        entries.append({
            "l2_mm": e.l2_mm,
            "rho_mm": e.rho_mm,
            "snap_alpha_deg": _num(e.snap_alpha_deg),
            "return_alpha_deg": _num(e.return_alpha_deg),
            "energy_released_mJ": e.energy_released_mJ,
            "tip_jump_mm": e.tip_jump_mm,
            "return_energy_released_mJ": e.return_energy_released_mJ,
            "return_tip_jump_mm": e.return_tip_jump_mm,
            "closed_form_snap_alpha_deg": _num(float(cf.snap_deg(e.l2_mm))) if cf else None,
        })
    names = [t.name for t in design.tubes]
    return {
        "design": design.name,
        "rotate": f"tube {snap_map.rotate + 1} ({names[snap_map.rotate]})",
        "against": f"tube {snap_map.against + 1} ({names[snap_map.against]})",
        "mechanics": snap_map.mechanics,
        "max_relative_deg": snap_map.max_deg,
        "step_deg": snap_map.step_deg,
        "beta_per_m": 1000 * cf.beta if cf else None,
        "b1_per_m": 1000 * cf.b1 if cf else None,
        "b2": cf.b2 if cf else None,
        "critical_overlap_mm": cf.critical_overlap_mm if cf else None,
        "critical_overlap_source": "closed form, -1/beta" if cf else "no closed form here (more than two tubes press on the turned one)",
        "critical_overlap_bracket_mm": overlap_bracket(snap_map),
        "critical_overlap_words": critical_overlap_words(snap_map, cf),
        "shortest_snapping_overlap_mm": _num(snap_map.numerical_critical_overlap_mm),
        "map": entries,
        "skipped": [{"l2_mm": l2, "reason": why} for l2, why in snap_map.skipped],
    }


def overlap_bracket(snap_map: SnapMap) -> list | None:
    """Where the sweep puts the critical overlap: [the longest swept overlap below the first that snapped, that one]
    ([None, it] where the shortest swept overlap already snapped), or None where none snapped."""
    swept = sorted(e.l2_mm for e in snap_map.entries)
    first = snap_map.numerical_critical_overlap_mm
    if not np.isfinite(first):
        return None
    below = [l2 for l2 in swept if l2 < first]
    return [below[-1] if below else None, first]


def critical_overlap_words(snap_map: SnapMap, cf) -> str:
    """The critical overlap in words: the closed form's where it applies, else what the sweep shows of it."""
    if cf is not None:
        return f"{cf.critical_overlap_mm:.1f} mm (closed form, -1/beta)"
    bracket = overlap_bracket(snap_map)
    swept = sorted(e.l2_mm for e in snap_map.entries)
    if bracket is None:
        return f"above the swept range: no swept overlap up to {swept[-1]:.1f} mm snaps" if swept else "not swept"
    if bracket[0] is None:
        return f"below the swept range: the shortest swept overlap, {bracket[1]:.1f} mm, already snaps"
    return f"between {bracket[0]:.1f} and {bracket[1]:.1f} mm (the swept overlaps either side of the first snap)"


def sweep_headline(snap: dict) -> tuple[str, list[str], list[list[str]]]:
    """The verdict of a sweep (``snap_map_payload``) in words, with its table of headline numbers (the report and the
    page open with it)."""
    rows = snap["map"]
    overlaps = [r["l2_mm"] for r in rows]
    snapping = [r for r in rows if r["snap_alpha_deg"] is not None]
    if not rows:
        return f"No overlap of {snap['rotate']} and {snap['against']} could be swept.", ["quantity", "value"], []
    swept = f"{min(overlaps):.1f} to {max(overlaps):.1f} mm"
    if not snapping:
        sentence = (f"{snap['rotate']} does not snap against {snap['against']} at any curved overlap swept ({swept}) "
                    f"within {snap['max_relative_deg']:g} deg; critical overlap {snap['critical_overlap_words']}.")
    else:
        energy = max(snapping, key=lambda r: r["energy_released_mJ"])
        sentence = (f"{snap['rotate']} snaps against {snap['against']} at {len(snapping)} of the {len(rows)} curved "
                    f"overlaps swept ({swept}), the shortest {min(r['l2_mm'] for r in snapping):.1f} mm; critical overlap "
                    f"{snap['critical_overlap_words']}. The largest snap, at {energy['l2_mm']:.1f} mm, comes at "
                    f"{energy['snap_alpha_deg']:.1f} deg, releases {energy['energy_released_mJ']:.3g} mJ and throws the "
                    f"tip {energy['tip_jump_mm']:.1f} mm"
                    + (f"; turning back, it returns at {energy['return_alpha_deg']:.1f} deg."
                       if energy["return_alpha_deg"] is not None else "."))

    def shown(value, spec, unit=""):
        return "-" if value is None else f"{value:{spec}}{unit}"

    table_rows = [["beta (closed form, two tubes) [1/m]", shown(snap["beta_per_m"], ".3f") if snap["beta_per_m"] is not None
                   else "no closed form here"],
                  ["b1 [1/m], b2", "-" if snap["b1_per_m"] is None else f"{snap['b1_per_m']:.3f}, {snap['b2']:.3f}"],
                  ["critical overlap", snap["critical_overlap_words"]],
                  ["shortest swept overlap that snaps [mm]", shown(snap["shortest_snapping_overlap_mm"], ".1f")],
                  ["overlaps swept [mm]", swept]]
    if snapping:
        jump = max(snapping, key=lambda r: r["tip_jump_mm"])
        table_rows += [["largest energy released [mJ] (at l2 [mm])", f"{energy['energy_released_mJ']:.3g} ({energy['l2_mm']:.1f})"],
                       ["largest tip jump [mm] (at l2 [mm])", f"{jump['tip_jump_mm']:.1f} ({jump['l2_mm']:.1f})"]]
    return sentence[0].upper() + sentence[1:], ["quantity", "value"], table_rows


def comparison_payload(distributed: SnapMap, transmission: SnapMap) -> dict:
    """The distributed model's snaps beside the transmission model's, overlap by overlap."""
    lumped = {e.l2_mm: e for e in transmission.entries}
    rows = []
    for e in distributed.entries:
        t = lumped.get(e.l2_mm)
        rows.append({
            "l2_mm": e.l2_mm,
            "snap_distributed_deg": _num(e.snap_alpha_deg), "snap_transmission_deg": _num(t.snap_alpha_deg) if t else None,
            "return_distributed_deg": _num(e.return_alpha_deg), "return_transmission_deg": _num(t.return_alpha_deg) if t else None,
        })
    return {
        "shortest_snapping_overlap_mm": {"distributed": _num(distributed.numerical_critical_overlap_mm),
                                         "transmission": _num(transmission.numerical_critical_overlap_mm)},
        "closed_form_critical_overlap_mm": transmission.closed_form.critical_overlap_mm if transmission.closed_form else None,
        "rows": rows,
    }


def plot_snap_map(design, snap_map: SnapMap, path, fit: BetaFit | None = None, stage: str | None = None) -> Path:
    """Where a tube pair snaps over the overlaps swept, against the closed form; ``stage`` names which design it is
    in the title (e.g. the start and the optimised design, which share a name). The legend lists what is drawn."""
    from .figures import save_figure, plt  # matplotlib loads only when a figure is drawn

    fig, ax = plt.subplots(figsize=(8, 5.5))
    l2 = np.array([e.l2_mm for e in snap_map.entries])
    up = np.array([e.snap_alpha_deg for e in snap_map.entries])
    down = np.array([e.return_alpha_deg for e in snap_map.entries])
    if np.any(np.isfinite(up)):
        ax.plot(l2, up, "o", ms=4, color="#d62728", label="snap, rotating up (continuation)")
    if np.any(np.isfinite(down)):
        ax.plot(l2, down, "s", ms=4, color="#1f77b4", label="return snap, rotating back down")
    cf = snap_map.closed_form
    snaps = bool(np.any(np.isfinite(up)))
    if cf is not None and l2.size and snaps:
        fine = np.linspace(l2.min(), l2.max(), 400)
        if np.any(np.isfinite(cf.snap_deg(fine))):
            ax.plot(fine, cf.snap_deg(fine), "-", color="k", lw=1,
                    label=f"closed form, corrected eq. (11), beta = {1000 * cf.beta:.2f} 1/m")
            ax.plot(fine, 360 - cf.snap_deg(fine), "--", color="k", lw=1, label="closed form, 360 deg minus it")
        ax.axvline(cf.critical_overlap_mm, color="grey", ls=":", label=f"critical overlap {cf.critical_overlap_mm:.1f} mm")
    notes = []
    if cf is None and l2.size:
        bracket = overlap_bracket(snap_map)
        if bracket is not None and bracket[0] is not None:
            ax.axvline(bracket[1], color="grey", ls=":", label=f"shortest swept overlap that snaps, {bracket[1]:.1f} mm")
        no_closed_form, monotone = closed_form_notes(snap_map)
        notes += [no_closed_form, "critical overlap " + critical_overlap_words(snap_map, cf), monotone]
    if fit is not None:
        ax.plot(fit.l2_mm, fit.observed_deg, "k^", label="observed snaps")
    ax.axhline(180, color="grey", lw=0.5, label="180 deg, where the closed form's snaps begin")
    if l2.size and not snaps:
        # nothing snaps: the overlaps swept, and where the closed form puts the first snap beyond them (near enough
        # to draw beside them)
        notes.insert(0, f"no snap at overlaps {l2.min():.1f}-{l2.max():.1f} mm within a full turn")
        ax.axvspan(l2.min(), max(l2.max(), l2.min() + 0.5), color="#1f77b4", alpha=0.15,
                   label="overlaps swept: no snap within a full turn")
        right = max(l2.max(), l2.min() + 1.0) + 1.0
        critical = cf.critical_overlap_mm if cf is not None else float("nan")
        if np.isfinite(critical) and l2.max() < critical <= 3.0 * max(l2.max(), 1.0):
            right = critical + 0.25 * (critical - l2.min())
            fine = np.linspace(critical, right, 200)
            ax.plot(fine, cf.snap_deg(fine), "-", color="k", lw=1,
                    label=f"closed form, corrected eq. (11), beta = {1000 * cf.beta:.2f} 1/m")
            ax.plot(fine, 360 - cf.snap_deg(fine), "--", color="k", lw=1, label="closed form, 360 deg minus it")
            ax.axvline(critical, color="grey", ls=":", label=f"critical overlap {critical:.1f} mm (closed form)")
        elif np.isfinite(critical):
            notes.append(f"beta = {1000 * cf.beta:.2f} 1/m: the first snap beyond a critical overlap of {critical:.1f} mm")
        ax.set_xlim(l2.min() - 1.0, right)
        ax.set_ylim(0.0, 360.0)
    names = [t.name for t in design.tubes]
    ax.set_xlabel(f"curved overlap l2 of tube {snap_map.rotate + 1} and tube {snap_map.against + 1} [mm]")
    ax.set_ylabel(f"relative rotation alpha{snap_map.rotate + 1} - alpha{snap_map.against + 1} at the snap [deg]")
    ax.set_title(f"{design.name}{f' ({stage})' if stage else ''}: where {names[snap_map.rotate]} snaps against "
                 f"{names[snap_map.against]}" + "".join(f"\n{n}" for n in notes if n), fontsize=9 if notes else None)
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:  # below the axes: snaps can fill any corner of them
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, frameon=False)
    fig.tight_layout()
    return save_figure(fig, path)


def closed_form_notes(snap_map: SnapMap) -> list[str]:
    """What a snap map without the closed form says in words beside its critical overlap: why there is none, and
    what its curve does that the closed form's would not (empty where it is monotone); none with a closed form."""
    if snap_map.closed_form is not None or not snap_map.entries:
        return []
    l2 = np.array([e.l2_mm for e in snap_map.entries])
    up = np.array([e.snap_alpha_deg for e in snap_map.entries])
    return ["no closed form: the corrected eq. (11) holds for two tubes of one curved section each", _monotone_words(l2, up)]


def snap_map_words(snap_map: SnapMap, snap: dict) -> str:
    """A snap map's critical overlap and what its figure notes, as a sentence for a page."""
    words = "; ".join(n for n in [f"critical overlap {snap['critical_overlap_words']}"] + closed_form_notes(snap_map) if n)
    return words[0].upper() + words[1:] + "."


def _monotone_words(l2_mm, snap_deg) -> str:
    """What a snap curve does that the two-tube closed form's (monotone) does not: an earliest snap inside the
    sweep, in words (empty where the curve is monotone)."""
    finite = np.isfinite(snap_deg)
    l2_mm, snap_deg = np.asarray(l2_mm)[finite], np.asarray(snap_deg)[finite]
    if len(snap_deg) < 3:
        return ""
    k = int(np.argmin(snap_deg))
    if 0 < k < len(snap_deg) - 1 and min(snap_deg[0], snap_deg[-1]) - snap_deg[k] > 1.0:
        return (f"not monotone: the earliest snap, at {snap_deg[k]:.0f} deg, is at l2 = {l2_mm[k]:.0f} mm, later at "
                f"shorter and longer overlaps")
    return ""


def plot_landscapes(design, snap_map: SnapMap, relative_degs, path) -> Path:
    """Energy over (psi_against, psi_rotate) at chosen relative rotations (Fig. 5), rotating up, on one colour
    scale so that the panels compare."""
    from .figures import save_figure, plt  # matplotlib loads only when a figure is drawn

    entry = snap_map.entries[landscape_index(snap_map)]
    r, a = snap_map.rotate, snap_map.against
    cols = len(relative_degs)
    lands = [energy_landscape(snap_map, rel) for rel in relative_degs]
    levels = np.linspace(min(float(np.min(land.energy_mJ)) for land in lands),
                         max(float(np.max(land.energy_mJ)) for land in lands), 31)
    fig, axes = plt.subplots(1, cols, figsize=(3.9 * cols + 1.2, 4.6), squeeze=False, layout="constrained")
    cs = None
    for ax, land in zip(axes[0], lands):
        A, R = np.meshgrid(np.degrees(land.psi_against), np.degrees(land.psi_rotate), indexing="xy")
        cs = ax.contourf(A, R, land.energy_mJ, levels=levels, cmap="viridis")
        ax.contour(A, R, land.energy_mJ, levels=levels, colors="k", linewidths=0.2)
        ax.plot(np.degrees(land.robot_psi[a]), np.degrees(land.robot_psi[r]), "r*", ms=14, label="robot (continuation)")
        for q in land.saddles:
            ax.plot(np.degrees(q[a]), np.degrees(q[r]), "wX", ms=9, mec="k", label="saddle")
        for q in land.other_minima:
            ax.plot(np.degrees(q[a]), np.degrees(q[r]), "wo", ms=7, mec="k", label="other minimum")
        ax.set_xlabel(f"psi{a + 1} [deg]")
        ax.set_ylabel(f"psi{r + 1} [deg]")
        ax.set_title(f"alpha{r + 1} - alpha{a + 1} = {land.relative_deg:.0f} deg")
    fig.colorbar(cs, ax=list(axes[0]), label="energy, eq. (3) [mJ] (one scale for all panels)", shrink=0.85)
    unique = {}
    for ax in axes[0]:  # one legend under the panels: on them it would cover contours
        unique.update(zip(*ax.get_legend_handles_labels()[::-1]))
    fig.legend(unique.values(), unique.keys(), fontsize=8, loc="outside lower center", ncol=len(unique))
    fig.suptitle(f"{design.name}: energy landscape at l2 = {entry.l2_mm:.1f} mm while rotating up")
    return save_figure(fig, path)


def plot_hysteresis(design, snap_map: SnapMap, path) -> Path:
    from .figures import save_figure, plt  # matplotlib loads only when a figure is drawn

    p = landscape_index(snap_map)
    entry = snap_map.entries[p]
    r, a = snap_map.rotate, snap_map.against
    steps = int(round(snap_map.max_deg / snap_map.step_deg))
    rel = snap_map.relative_deg
    twist = np.degrees(snap_map.psi[:, p, r] - snap_map.psi[:, p, a])
    fig, ax = plt.subplots(figsize=(7, 5))
    ax.plot(rel[: steps + 1], twist[: steps + 1], "-", color="#d62728", label="rotating up")
    ax.plot(rel[steps:], twist[steps:], "-", color="#1f77b4", label="rotating back down")
    ax.plot(rel, rel, ":", color="grey", label="no wind-up (rigid model)")
    for angle, colour, name in ((entry.snap_alpha_deg, "#d62728", "snap up"), (entry.return_alpha_deg, "#1f77b4", "snap down")):
        if not np.isnan(angle):
            ax.axvline(angle, color=colour, ls="--", lw=0.8, label=f"{name} at {angle:.1f} deg")
    ax.set_xlabel(f"input relative rotation alpha{r + 1} - alpha{a + 1} [deg]")
    ax.set_ylabel(f"relative tube angle psi{r + 1} - psi{a + 1} at the curves [deg]")
    ax.set_title(f"{design.name}: hysteresis at l2 = {entry.l2_mm:.1f} mm")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3, frameon=False)  # snap lines cross any corner
    return save_figure(fig, path)


def plot_tip_path(design, snap_map: SnapMap, path) -> Path:
    from .figures import save_figure, plt  # matplotlib loads only when a figure is drawn

    p = landscape_index(snap_map)
    entry = snap_map.entries[p]
    steps = int(round(snap_map.max_deg / snap_map.step_deg))
    tips = snap_map.tips[:, p]
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    ax.plot(tips[: steps + 1, 0], tips[: steps + 1, 1], "-", color="#d62728", label="tip, rotating up")
    ax.plot(tips[steps:, 0], tips[steps:, 1], "-", color="#1f77b4", lw=1, label="tip, rotating back down")
    for angle, part, colour, name in ((entry.snap_alpha_deg, slice(0, steps + 1), "#d62728", "up"), (entry.return_alpha_deg, slice(steps, None), "#1f77b4", "down")):
        if np.isnan(angle):
            continue
        seg = tips[part]
        jumps = np.linalg.norm(np.diff(seg, axis=0), axis=1)
        j = int(np.argmax(jumps))
        ax.annotate("", xy=seg[j + 1, :2], xytext=seg[j, :2], arrowprops=dict(arrowstyle="->", color=colour, lw=2))
        ax.plot(*seg[j, :2], "o", color=colour, label=f"snap {name}: tip jumps {jumps[j]:.1f} mm")
    ax.set_xlabel("tip x [mm]")
    ax.set_ylabel("tip y [mm]")
    low, high = tips[:, :2].min(axis=0), tips[:, :2].max(axis=0)
    pad = 0.05 * float(np.max(high - low))
    ax.set_xlim(low[0] - pad, high[0] + pad)
    ax.set_ylim(low[1] - pad, high[1] + pad)
    ax.set_aspect("equal", adjustable="box")  # to scale, the panel as wide as the path rather than the axis
    ax.grid(True, alpha=0.3)
    ax.set_title(f"{design.name}: tip path seen from above, l2 = {entry.l2_mm:.1f} mm")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2, frameon=False)
    return save_figure(fig, path)


def beta_fit_curves(fit: BetaFit) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The fitted eq. (11) over the observed overlaps from the critical one: overlaps (400,) [mm], the snap angle
    at beta and at either end of its 95 % interval [deg] (what the figure and the page draw)."""
    from ..core.two_tube import snap_relative_angle

    fine = np.linspace(min(fit.l2_mm.min(), fit.critical_overlap_mm), fit.l2_mm.max() * 1.05, 400)
    curve, low, high = (np.degrees(snap_relative_angle(fine, b * 1e-3)) for b in (
        fit.beta_per_m, fit.beta_per_m - fit.ci95_per_m, fit.beta_per_m + fit.ci95_per_m))
    return fine, curve, low, high


def beta_fit_label(fit: BetaFit) -> str:
    return f"fit: beta = {fit.beta_per_m:.2f} +- {fit.ci95_per_m:.2f} 1/m (95 %)"


def beta_band_label(fit: BetaFit) -> str:
    return f"the curve at beta's 95 % interval ({beta_band_words(fit)})"


def plot_beta_fit(design, fit: BetaFit, path) -> Path:
    from .figures import save_figure, plt  # matplotlib loads only when a figure is drawn

    fig, ax = plt.subplots(figsize=(7.5, 5))
    fine, curve, low, high = beta_fit_curves(fit)
    ax.plot(fit.l2_mm, fit.observed_deg, "ko", label="observed snaps")
    ax.plot(fine, curve, "-", color="#d62728", label=beta_fit_label(fit))
    ax.fill_between(fine, low, high, color="#d62728", alpha=0.15, lw=0, label=beta_band_label(fit))
    ax.axvline(fit.critical_overlap_mm, color="grey", ls="--", label=f"predicted critical overlap {fit.critical_overlap_mm:.1f} mm")
    ax.set_xlabel("curved overlap l2 [mm]")
    ax.set_ylabel("relative rotation at the snap [deg]")
    ax.set_title(f"{design.name}: bifurcation parameter fitted to observed snaps")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")  # the observed snaps climb from lower left to upper right
    return save_figure(fig, path)


def outside_band(fit: BetaFit) -> np.ndarray:
    """(P,) True where an observed snap lies outside the curves of beta's 95 % interval."""
    from ..core.two_tube import snap_relative_angle

    low, high = (np.degrees(snap_relative_angle(fit.l2_mm, b * 1e-3)) for b in (fit.beta_per_m - fit.ci95_per_m,
                                                                                fit.beta_per_m + fit.ci95_per_m))
    return (fit.observed_deg < np.minimum(low, high)) | (fit.observed_deg > np.maximum(low, high))


def beta_band_words(fit: BetaFit) -> str:
    """How many observed snaps lie outside the band, in words."""
    return f"{int(np.sum(outside_band(fit)))} of {len(fit.l2_mm)} snaps outside"


def residual_runs(fit: BetaFit) -> tuple[int, bool]:
    """How many runs of one sign the residuals make in the order of the overlaps, and whether that is a systematic
    misfit of the closed form's shape: a run of one sign at each end, not scatter (scatter changes sign about every
    other point)."""
    residual = fit.residuals_deg[np.argsort(fit.l2_mm)]
    signs = np.sign(residual[residual != 0])
    runs = 1 + int(np.sum(signs[1:] != signs[:-1])) if len(signs) else 0
    return runs, len(signs) >= 5 and runs <= 2


def misfit_words(fit: BetaFit) -> str:
    """The residuals' trend in words (``residual_runs``)."""
    order = np.argsort(fit.l2_mm)
    residual = fit.residuals_deg[order]
    runs, systematic = residual_runs(fit)
    text = (f"Residuals (predicted minus observed) from {residual[0]:+.1f} deg at l2 = {fit.l2_mm[order][0]:.1f} mm to "
            f"{residual[-1]:+.1f} deg at {fit.l2_mm[order][-1]:.1f} mm, in {runs} run{'s' if runs != 1 else ''} of one sign")
    if systematic:
        return text + ": a systematic misfit of the curve's shape, not scatter about it."
    return text + "."


def fit_headline(fit: BetaFit, info: dict) -> tuple[str, list[str], list[list[str]]]:
    """The verdict of a fit of beta (``fit_payload``) in words, with its table of headline numbers (the report and
    the page open with it)."""
    n = len(fit.l2_mm)
    outside = int(np.sum(outside_band(fit)))
    runs, systematic = residual_runs(fit)
    sentence = (f"Beta fitted to {n} observed snaps: {fit.beta_per_m:.2f} +- {fit.ci95_per_m:.2f} 1/m (95 %), no snap "
                f"below a curved overlap of {fit.critical_overlap_mm:.1f} mm. RMS residual {fit.rms_deg:.2f} deg; {outside} "
                f"of {n} snaps lie outside the curves of that interval"
                + (", and the residuals keep one sign at each end (a systematic misfit of the curve's shape, not scatter)"
                   if systematic else "") + ".")
    rows = [["beta fitted [1/m] (95 % interval)", f"{fit.beta_per_m:.2f} ({info['ci95_low_per_m']:.2f} to "
                                                  f"{info['ci95_high_per_m']:.2f})"],
            ["critical overlap predicted, -1/beta [mm]", f"{fit.critical_overlap_mm:.2f}"],
            ["RMS residual [deg]", f"{fit.rms_deg:.2f}"],
            ["observed snaps outside the interval's curves", f"{outside} of {n}"],
            ["runs of one sign in the residuals", f"{runs}" + (" (systematic)" if systematic else " (scatter)")]]
    if "expected_range_per_m" in info:
        low, high = info["expected_range_per_m"]
        where = "inside" if info["inside_expected_range"] else "OUTSIDE"
        sentence += f" The fit is {where} the range the design's tolerances predict ({low:.2f} to {high:.2f} 1/m)."
        rows.append(["beta from the design's tolerances [1/m] (first order, +-1 sigma)", f"{low:.2f} to {high:.2f}: fit {where}"])
    return sentence, ["quantity", "value"], rows


def bifurcation_headline(snap: dict | None, fit: BetaFit | None, fit_info: dict | None):
    """The verdict of a sweep (``snap_map_payload``), a fit, or both: their sentences and their rows, in that
    order."""
    parts = ([sweep_headline(snap)] if snap is not None else []) + ([fit_headline(fit, fit_info)] if fit is not None else [])
    return " ".join(part[0] for part in parts), ["quantity", "value"], [row for part in parts for row in part[2]]


def fit_payload(fit: BetaFit, expected=None) -> dict:
    out = {
        "beta_per_m": fit.beta_per_m,
        "ci95_per_m": fit.ci95_per_m,
        "ci95_low_per_m": fit.beta_per_m - fit.ci95_per_m,
        "ci95_high_per_m": fit.beta_per_m + fit.ci95_per_m,
        "critical_overlap_mm": fit.critical_overlap_mm,
        "rms_residual_deg": fit.rms_deg,
        "points": [
            {"l2_mm": float(l), "observed_deg": float(o), "residual_deg": float(r)}
            for l, o, r in zip(fit.l2_mm, fit.observed_deg, fit.residuals_deg)
        ],
    }
    if expected is not None:
        low, high = expected
        out["expected_range_per_m"] = [low, high]
        out["inside_expected_range"] = bool(low <= fit.beta_per_m <= high)
    return out


def bifurcation_name(snap_map, fit_path) -> str:
    """``bifurcation_sweep``, ``bifurcation_fit_<observations>``, or both: a sweep's report and a fit's never share files."""
    return run_name("bifurcation", "sweep" if snap_map is not None else None,
                    None if fit_path is None else f"fit_{Path(fit_path).stem}")


def write_bifurcation_report(design, snap_map, payload, fit, fit_info, root, landscapes_deg, fit_path=None) -> Path:
    folder = report_dir(root, design.name)
    stem = bifurcation_name(snap_map, fit_path)
    sections = [verdict_section(*bifurcation_headline(None if snap_map is None else snap_map_payload(design, snap_map),
                                                      fit, fit_info))]
    if snap_map is not None:
        plot_snap_map(design, snap_map, folder / f"{stem}_snap_map.png", fit)
        cf = snap_map.closed_form
        summary = (
            f"Tube {snap_map.rotate + 1} rotated against tube {snap_map.against + 1} from 0 to {snap_map.max_deg:g} deg "
            f"and back in {snap_map.step_deg:g} deg steps, following the equilibrium by continuation ({snap_map.mechanics} model).\n\n"
        )
        if cf is not None:
            summary += (
                f"Closed form (2 tubes): b1 = {1000 * cf.b1:.3f} 1/m, b2 = {cf.b2:.3f}, beta = {1000 * cf.beta:.3f} 1/m; "
                f"no snap below l2 = {cf.critical_overlap_mm:.2f} mm. "
            )
        summary += f"Shortest swept overlap that snapped: {payload['shortest_snapping_overlap_mm']} mm."
        rows = []
        for e in payload["map"]:
            fmt = lambda v, d=2: "-" if v is None else f"{v:.{d}f}"  # noqa: E731
            rows.append([f"{e['l2_mm']:.1f}", fmt(e["snap_alpha_deg"]), fmt(e["closed_form_snap_alpha_deg"]),
                         fmt(e["return_alpha_deg"]), f"{e['energy_released_mJ']:.3g}", f"{e['tip_jump_mm']:.2f}"])
        sections.append(("Snap map", summary + f"\n\n![snap map]({stem}_snap_map.png)\n\n" + table(
            ["l2 [mm]", "snap up [deg]", "closed form [deg]", "return [deg]", "energy released [mJ]", "tip jump [mm]"], rows)))
        if "comparison" in payload:
            c = payload["comparison"]
            fmt = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
            rows = [[f"{r['l2_mm']:.1f}", fmt(r["snap_transmission_deg"]), fmt(r["snap_distributed_deg"]),
                     fmt(None if r["snap_transmission_deg"] is None or r["snap_distributed_deg"] is None
                         else r["snap_distributed_deg"] - r["snap_transmission_deg"]),
                     fmt(r["return_transmission_deg"]), fmt(r["return_distributed_deg"])] for r in c["rows"]]
            short = c["shortest_snapping_overlap_mm"]
            text = (f"The same sweep under the transmission model (eq. 3: tubes rigid in torsion beyond their transmissions) and "
                    f"the distributed model (every tube twists along its length). Shortest swept overlap that snaps: "
                    f"{fmt(short['transmission'])} mm (transmission), {fmt(short['distributed'])} mm (distributed)"
                    + (f"; closed-form critical overlap -1/beta = {c['closed_form_critical_overlap_mm']:.2f} mm." if c["closed_form_critical_overlap_mm"] else ".")
                    + "\n\n" + table(["l2 [mm]", "snap, transmission [deg]", "snap, distributed [deg]", "difference [deg]",
                                        "return, transmission [deg]", "return, distributed [deg]"], rows))
            sections.append(("Distributed against transmission torsion", text))
        if snap_map.entries and snap_map.mechanics == "distributed":
            plot_hysteresis(design, snap_map, folder / f"{stem}_hysteresis.png")
            plot_tip_path(design, snap_map, folder / f"{stem}_tip_path.png")
            sections.append(("Hysteresis", f"![hysteresis]({stem}_hysteresis.png)"))
            sections.append(("Tip path and jump", f"![tip path]({stem}_tip_path.png)"))
        elif snap_map.entries:
            plot_landscapes(design, snap_map, landscapes_deg, folder / f"{stem}_landscapes.png")
            plot_hysteresis(design, snap_map, folder / f"{stem}_hysteresis.png")
            plot_tip_path(design, snap_map, folder / f"{stem}_tip_path.png")
            sections.append(("Energy landscapes (Fig. 5)", f"![landscapes]({stem}_landscapes.png)"))
            sections.append(("Hysteresis", f"![hysteresis]({stem}_hysteresis.png)"))
            sections.append(("Tip path and jump", f"![tip path]({stem}_tip_path.png)"))
    if fit is not None:
        plot_beta_fit(design, fit, folder / f"{stem}_beta_fit.png")
        text = (
            f"beta = {fit.beta_per_m:.2f} 1/m, 95 % interval +-{fit.ci95_per_m:.2f} 1/m (least squares on the corrected eq. (11), "
            f"Student's t on the Jacobian's standard error, as nlinfit); predicted critical overlap {fit.critical_overlap_mm:.2f} mm; "
            f"RMS residual {fit.rms_deg:.2f} deg; {beta_band_words(fit)} the band of that interval. {misfit_words(fit)}"
        )
        if "expected_range_per_m" in fit_info:
            low, high = fit_info["expected_range_per_m"]
            where = "inside" if fit_info["inside_expected_range"] else "outside"
            text += f"\n\nThe design's tolerances predict beta in [{low:.2f}, {high:.2f}] 1/m (first order, +-1 sigma): the fit is **{where}**."
        rows = [[f"{p['l2_mm']:.1f}", f"{p['observed_deg']:.1f}", f"{p['residual_deg']:+.2f}"] for p in fit_info["points"]]
        sections.append(("Fit of beta to observed snaps", text + f"\n\n![fit]({stem}_beta_fit.png)\n\n" + table(["l2 [mm]", "observed [deg]", "residual [deg]"], rows)))
    return write_report(folder / f"{stem}.md", f"Snapping: {design.name}", sections)


def write_bifurcation_page(design, snap_map: SnapMap | None, payload: dict, root, fit: BetaFit | None = None,
                           fit_info: dict | None = None, fit_path=None) -> Path:
    """The interactive page of a sweep, a fit or both (``reports.html``), named as the report: the snap map,
    hoverable, and the turn through the snap of the overlap that releases the most energy, frame by frame; the
    fitted curve over the observed snaps, each with its residual on hover."""
    from ..analysis.bifurcation import snap_sweep
    from .html import (along_the_turn, beta_fit_figure, figure_html, html_table, note_html, path_figure,
                       snap_map_figure, verdict_html, write_page)
    from .markdown import report_dir

    folder = report_dir(root, design.name)
    snap = None if snap_map is None else snap_map_payload(design, snap_map)
    sections = [verdict_html(*bifurcation_headline(snap, fit, fit_info))]
    if snap_map is not None:
        sections.append(("Snap map", note_html(snap_map_words(snap_map, snap)) + figure_html(snap_map_figure(
            snap, f"{design.name}: where {snap['rotate']} snaps against {snap['against']} ({snap['mechanics']} model)"),
            "snap-map")))
        sweep = snap_sweep(design, snap_map)
        if sweep is not None:
            sections.append(("Turning through a snap", figure_html(path_figure(
                design, sweep.path.labels, sweep.fk, sweep.margin_deg, sweep.snaps,
                f"{design.name}: {snap['rotate']} turned at {sweep.l2_mm:.1f} mm overlap ({sweep.fk.mechanics} model)",
                along_the_turn(design, sweep)), "path")))
    if fit is not None:
        fine, curve, low, high = beta_fit_curves(fit)
        rows = [[f"{p['l2_mm']:.1f}", f"{p['observed_deg']:.1f}", f"{p['residual_deg']:+.2f}"] for p in fit_info["points"]]
        sections.append(("Fit of beta to observed snaps", figure_html(beta_fit_figure(
            fit_info, outside_band(fit), (fine, curve, low, high), (beta_fit_label(fit), beta_band_label(fit)),
            f"{design.name}: the bifurcation parameter fitted to observed snaps"), "beta-fit")
            + html_table(["l2 [mm]", "observed [deg]", "residual [deg]"], rows)))
    return write_page(folder / f"{bifurcation_name(snap_map, fit_path)}.html", f"Snapping: {design.name}", sections, payload)
