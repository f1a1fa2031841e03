"""Calibration results: JSON, residual and shape plots, markdown."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis.calibration import CalibrationResult, ErrorSummary, b_values_of_torsion_scales, fitted_backbone, identifiability
from ..analysis.residuals import configuration_errors, failure_summary, point_variables
from ..core.parameters import parameter_label
from .markdown import finite_or_null, report_dir, run_name, table, verdict_section, write_report

LOSS_WORDS = {
    "distance": "sum of Euclidean distances over all markers (the paper's objective, Sec. VI-D)",
    "least_squares": "sum of squared distances over all markers (least squares)",
    "robust": "soft-L1 robust loss on the distances, quadratic below the --noise-mm scale and linear above it",
}
MARKER_STYLES = "os^Dv<>P*X"


def errors_payload(summary: ErrorSummary) -> dict:
    markers = {name: {"mean_mm": mean, "max_mm": worst} for name, (mean, worst) in summary.per_marker.items()}
    for name, (mean, worst) in summary.per_marker_deg.items():
        markers[name].update({"mean_deg": mean, "max_deg": worst})
    return {
        "mean_tip_error_mm": summary.mean_tip_mm if "tip" in summary.per_marker else None,
        "max_tip_error_mm": summary.max_tip_mm if "tip" in summary.per_marker else None,
        "mean_error_mm": summary.mean_mm,
        "mean_orientation_error_deg": summary.mean_deg,
        "markers": markers,
    }


def _frame_payload(frame) -> dict:
    return {"rotation_vector_rad": frame.rotation_vector.tolist(), "translation_mm": frame.translation_mm.tolist()}


def _fitted_payload(p) -> dict:
    return {"value": p.value, "start": p.start, "std": finite_or_null(p.std), "ci95_low": finite_or_null(p.ci95_low), "ci95_high": finite_or_null(p.ci95_high),
            "identifiable": bool(np.isfinite(p.std)),
            "expected_low": p.expected_low, "expected_high": p.expected_high, "inside_expected": p.inside_expected}


def model_payload(result: CalibrationResult, noise_mm: float | None) -> dict:
    names = [p.name for p in result.parameters]
    data = result.data
    return {
        "model": result.mechanics,
        "loss": result.loss,
        "loss_description": LOSS_WORDS[result.loss],
        "parameters": {p.name: _fitted_payload(p) for p in result.parameters},
        "same_fit_as": {p.name: _fitted_payload(p) for p in b_values_of_torsion_scales(result)},
        "correlations": {a: {b: finite_or_null(result.correlations[i, j]) for j, b in enumerate(names)} for i, a in enumerate(names)},
        "frame_mode": result.frame_mode,
        "nuisance": {
            "start": _frame_payload(result.frame_start),
            "fitted": _frame_payload(result.frame),
            "rotation_moved_deg": result.rotation_moved_deg,
            "origin_moved_mm": result.origin_moved_mm,
            "held": result.hold_frame or result.frame_mode == "as-measured",
            "sessions": [
                {"session": name, "start": _frame_payload(result.frames_start[k]), "fitted": _frame_payload(result.frames[k]),
                 "rotation_moved_deg": result.frame_moved(k)[0], "origin_moved_mm": result.frame_moved(k)[1]}
                for k, name in enumerate(result.sessions)
            ],
        },
        "tool": {p.name: _fitted_payload(p) for p in result.tool} or None,
        "noise": {"position_mm": _noise_level(result), "orientation_deg": result.observation.noise_deg
                  if result.observation.oriented.any() else None},
        "orientation_weighting": _weighting_payload(result),
        "prefix_fitted_configurations": list(result.prefix_stages),
        "starts_words": start_words(result),
        "before": errors_payload(result.before),
        "after": errors_payload(result.after),
        "residuals": [
            {"config": data.labels[data.point_waypoint[j]], "line": int(data.point_line[j]), "marker": m.name,
             "error_before_mm": float(result.before.distances_mm[j]), "error_after_mm": float(result.after.distances_mm[j]),
             "residual_mm": result.after.residuals_mm[j].tolist(), "session": data.sessions[data.point_session[j]],
             "orientation_error_after_deg": finite_or_null(result.after.orientation_deg[j])}
            for j, m in enumerate(data.markers)
        ],
        "summary": failure_summary(data, result.after.distances_mm, noise_mm) + worst_rise(result),
        "identifiability": identifiability(result),
        "snaps_along_path": len(result.prediction.snaps),
        "singular_values": result.singular_values.tolist(),
        "status": result.status,
        "converged": result.converged,
        "message": result.message,
        "warnings": result.warnings,
        "model_evaluations": result.evaluations,
    }


def worst_rise(result: CalibrationResult) -> list[str]:
    """A sentence where the fit lowered the mean error but raised the largest one."""
    before, after = result.before, result.after
    if after.max_tip_mm > before.max_tip_mm and after.mean_tip_mm < before.mean_tip_mm:
        return [f"The largest tip error rose from {before.max_tip_mm:.3g} to {after.max_tip_mm:.3g} mm while the mean fell "
                f"from {before.mean_tip_mm:.3g} to {after.mean_tip_mm:.3g} mm: the fit traded its worst configuration for "
                f"the others (the loss weighs every point alike); look at that configuration before trusting the fit there."]
    return []


def calibration_payload(design, results: list[CalibrationResult], noise_mm: float | None, session_folds=None) -> dict:
    """The JSON of a calibration; ``session_folds`` (one list of ``SessionFold`` per result) when computed."""
    from ..analysis.observation import noise_from_repeats, position_noise

    data = results[0].data
    noise_used_mm, noise_words = position_noise(data, noise_mm)  # stated, else the repeats' (the diagnosis's rule)
    models = [model_payload(r, noise_used_mm) for r in results]
    for model, folds in zip(models, session_folds or [[] for _ in results]):
        model["session_folds"] = [{"held_out": f.session, "points": f.points, "mean_error_mm": f.mean_mm,
                                   "mean_orientation_error_deg": f.mean_deg, "training_mean_error_mm": f.training_mean_mm,
                                   "trained_values": f.trained_values} for f in folds]
        model["session_folds_words"] = session_fold_words(folds)
    payload = {
        "design": design.name,
        "measurements": data.source,
        "configurations": data.configuration_count,
        "points": len(data.markers),
        "markers": data.marker_names,
        "sessions": data.sessions,
        "oriented_points": int(data.has_orientation.sum()),
        "skipped_rows": [{"line": p.line, "field": p.field, "message": p.message} for p in data.skipped],
        "warnings_rows": [{"line": p.line, "field": p.field, "message": p.message} for p in data.warnings],
    }
    payload.update(models[0])
    payload["models"] = models
    payload["started_from"] = started_from(design)
    repeats = noise_from_repeats(data)
    payload["noise_estimate"] = {
        "stated_mm": noise_mm, "from_repeats_mm": repeats.sigma_mm, "from_repeats_deg": repeats.sigma_deg,
        "source": repeats.source, "used_mm": noise_used_mm, "words": "noise " + noise_words}
    return payload


def _weighting_payload(result: CalibrationResult) -> dict | None:
    """How orientations were weighed, when the fit estimated it, with the positions-only fit beside."""
    w = result.orientation_weighting
    if w is None:
        return None
    alone = w.positions_only
    return {"method": "variance components", "orientation_sigma_deg": w.sigma_deg,
            "position_sigma_mm": _typical_sigma_mm(result), "position_scatter_mm": w.position_scatter_mm,
            "orientation_scatter_deg": w.orientation_scatter_deg, "floor_deg": w.floor_deg,
            "floor_source": w.floor_source, "reweightings": w.iterations,
            "positions_only": {"parameters": {p.name: p.value for p in alone.parameters},
                               "mean_error_mm_after": alone.after.mean_mm}}


def session_fold_words(folds) -> list[str]:
    """Leave-one-session-out in words: each held-out session's error beside its training error."""
    if not folds:
        return []
    parts = []
    for f in folds:
        angle = f", {f.mean_deg:.3g} deg" if f.mean_deg is not None else ""
        parts.append(f"{f.session or 'the only session'} {f.mean_mm:.3g} mm{angle} (trained at {f.training_mean_mm:.3g} mm)")
    return ["held out by session (fitted on the other sessions, only the held-out session's frame registered): "
            + "; ".join(parts)]


def started_from(design) -> str | None:
    """Where the fit's start came from, when the design carries a calibration of its own (a saved design)."""
    saved = design.calibration
    if saved is None or not saved.parameters:
        return None
    source = f", calibrated on {saved.measurements}" if saved.measurements else ""
    error = f" (mean tip error {saved.mean_tip_error_mm:.2f} mm then)" if saved.mean_tip_error_mm is not None else ""
    return f"the fit starts from the design's [calibration] values{source}{error}"


def start_words(result: CalibrationResult) -> list[str]:
    """Where the fit started, when a long path was first fitted on its prefix (terminal and reports)."""
    if not result.prefix_stages:
        return []
    stages = " and ".join(f"{count:,}" for count in result.prefix_stages)
    return [f"fitted in stages on the path's first {stages} of {result.data.configuration_count:,} configurations, "
            f"its starts ranked on the first {result.prefix_stages[0]:,} (the robot's state there does not depend on what "
            f"follows), each stage's fit starting the next, the last on all of them"]


def weighting_words(result: CalibrationResult) -> list[str]:
    """The orientation weight in words, with the positions-only fit beside the joint one (reports and terminal)."""
    w = result.orientation_weighting
    if w is None:
        if result.observation.oriented.any():
            return [f"orientations weighed at {result.observation.noise_deg:.3g} deg per axis (as given)"]
        return []
    alone = w.positions_only
    lines = [f"orientations weighed by what the residuals show (variance components, {w.iterations} refit(s)): "
             f"{w.position_scatter_mm:.3g} mm per coordinate and {w.orientation_scatter_deg:.3g} deg per axis, so "
             f"{w.sigma_deg:.3g} deg per axis beside the positions' {_typical_sigma_mm(result):.3g} mm; never below the "
             f"tracker's spread, {w.floor_deg:.3g} deg ({w.floor_source})",
             f"positions alone: mean position error {alone.after.mean_mm:.3g} mm after the fit "
             f"({', '.join(f'{p.name} {p.value:.4g}' for p in alone.parameters) or 'frames only'}); "
             f"with orientations: {result.after.mean_mm:.3g} mm"]
    return lines


def _typical_sigma_mm(result: CalibrationResult) -> float:
    return float(np.median(result.observation.sigma_mm))


def _noise_level(result: CalibrationResult) -> float | None:
    """The position noise the residuals were normalised with, if one level serves every point."""
    sigma = np.unique(result.observation.sigma_mm)
    return float(sigma[0]) if sigma.size == 1 else None


def plot_residuals(design, results: list[CalibrationResult], path, labels: list[str] | None = None,
                   noise_mm: float | None = None, one_scale: bool = False) -> Path:
    """Error of every point of each fitted model against every joint and derived variable, per model (or
    ``labels``), with the band the noise alone fills (``noise_mm`` per coordinate: 95 % of its point distances lie
    below 2.80 sigma). Each row has its own error scale, or all one with ``one_scale`` (rows to compare, as a
    diagnosis's before and after)."""
    from .drawing import TUBE_COLOURS
    from .figures import save_figure, plt  # matplotlib loads only when a figure is drawn

    data = results[0].data
    variables = point_variables(data)
    names = np.array([m.name for m in data.markers])
    fig, axes = plt.subplots(len(results), len(variables), figsize=(4.0 * len(variables), 3.4 * len(results) + 0.6),
                             squeeze=False, layout="constrained",
                             sharey="all" if one_scale else "row")
    for row, result in enumerate(results):
        for col, v in enumerate(variables):
            ax = axes[row, col]
            for k, marker in enumerate(data.marker_names):
                mask = names == marker
                # hollow and half-transparent: many points share a joint value, and each stays countable
                ax.plot(v.values[mask], result.after.distances_mm[mask], MARKER_STYLES[k % len(MARKER_STYLES)],
                        color=TUBE_COLOURS[k % len(TUBE_COLOURS)], ms=5, mfc="none", mew=1.0, alpha=0.7, label=marker)
            if noise_mm is not None:
                ax.axhspan(0.0, NOISE_DISTANCE_95 * noise_mm, color="0.85", zorder=0,
                           label=f"noise alone (95 % below {NOISE_DISTANCE_95 * noise_mm:.2f} mm)")
            ax.set_xlabel(v.label)
            if col == 0:
                ax.set_ylabel("point error of the fitted model [mm]")
            model = labels[row] if labels else f"{result.mechanics} model"
            ax.set_title(f"{model}: against {v.label.rpartition(' [')[0]}", fontsize=9)
            ax.grid(True, alpha=0.3)
            ax.set_ylim(bottom=0)
    # one legend for the figure, below the panels: inside one it would cover points
    handles, names_shown = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, names_shown, loc="outside lower center", ncol=len(names_shown), fontsize=8, title="marker",
               title_fontsize=8)
    fig.suptitle(f"{design.name}: each model's error at every measured point against the joint variables"
                 + (("\n(one error scale for all rows)" if one_scale else "\n(each row on its own error scale)")
                    if len(results) > 1 else ""))
    return save_figure(fig, path)


NOISE_DISTANCE_95 = 2.7955  # the 95 % quantile of |n| for n ~ N(0, sigma^2 I_3), in sigmas (chi, 3 degrees of freedom)


def plot_errors(design, results: list[CalibrationResult], path) -> Path:
    """Mean and max error per marker before and after fitting, per model: positions, and orientations
    where they were measured (a second panel)."""
    from .drawing import TUBE_COLOURS
    from .figures import save_figure, plt  # matplotlib loads only when a figure is drawn

    markers = results[0].data.marker_names
    oriented = [m for m in markers if m in results[0].after.per_marker_deg]
    panels = [("per_marker", markers, "position error [mm]")] + ([("per_marker_deg", oriented, "orientation error [deg]")] if oriented else [])
    fig, axes = plt.subplots(1, len(panels), figsize=(len(panels) * (2.4 + 1.6 * len(markers) * len(results)), 4.6),
                             squeeze=False, layout="constrained")
    width = 0.8 / (2 * len(results))
    for ax, (field_name, names, label) in zip(axes[0], panels):
        x = np.arange(len(names))
        for r, result in enumerate(results):
            for s, (stage, summary) in enumerate((("before", result.before), ("after", result.after))):
                offset = (2 * r + s - len(results) + 0.5) * width
                table_of = getattr(summary, field_name)
                means = [table_of[m][0] for m in names]
                maxes = [table_of[m][1] for m in names]
                colour = TUBE_COLOURS[r % len(TUBE_COLOURS)]
                ax.bar(x + offset, means, width, color=colour, alpha=0.35 if stage == "before" else 0.9,
                       label=f"{result.mechanics}, {stage} fit (mean)")
                ax.plot(x + offset, maxes, "k_", ms=10, mew=1.5, label="max" if r == 0 and s == 0 else None)
        ax.set_xticks(x)
        ax.set_xticklabels(names)
        ax.set_xlabel("marker")
        shown = [v for r in results for summary in (r.before, r.after) for (v, _) in getattr(summary, field_name).values()]
        if len(shown) and min(shown) > 0 and max(shown) > 20 * min(shown):  # bars orders apart: the small ones show
            ax.set_yscale("log")
            label += " (log scale)"
        else:
            ax.set_ylim(bottom=0)
        ax.set_ylabel(label)
        ax.grid(True, axis="y", alpha=0.3)
    handles, names_shown = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, names_shown, loc="outside lower center", ncol=min(4, len(names_shown)), fontsize=7)
    fig.suptitle(f"{design.name}: error per marker before and after calibration")
    return save_figure(fig, path)


def plot_worst_shapes(design, results: list[CalibrationResult], path, count: int = 2) -> Path:
    """Measured points against each model's calibrated shape at the worst configurations (as Fig. 9).

    Everything is drawn in the base frame of the best model's fitted frame
    (the lowest mean error); each model's shape is mapped through its own
    fitted frame first. The worst configurations are those of the first model.
    """
    from .drawing import TUBE_COLOURS
    from .figures import save_figure, plt  # matplotlib loads only when a figure is drawn

    data = results[0].data
    best = min(results, key=lambda r: r.after.mean_mm)
    ordered = [label for label, _ in configuration_errors(data, results[0].after.distances_mm)]
    rho_of = {label: data.rho_mm[data.labels.index(label)] for label in ordered}
    # the worst configuration, and the worst at another translation (Fig. 9 shows one of each)
    other = [label for label in ordered[1:] if not np.allclose(rho_of[label], rho_of[ordered[0]])]
    worst_labels = (ordered[:1] + (other[:1] if other else ordered[1:2]))[:count]
    # compressed: panels to scale sit as close as their labels let them, not in cells as wide as the figure
    fig, axes = plt.subplots(len(worst_labels), 2, figsize=(8.5, 5.0 * len(worst_labels)), squeeze=False,
                             layout="compressed")
    styles = ["-", "--", ":", "-."]
    for row, label in enumerate(worst_labels):
        k = data.labels.index(label)
        mask = data.point_waypoint == k
        session = int(data.point_session[mask][0])
        reference = best.frames[session]
        measured = reference.to_base(data.position_mm[mask])
        for r, result in enumerate(results):
            p = reference.to_base(result.frames[session].apply(fitted_backbone(result, k)))
            error = result.after.distances_mm[mask].mean()
            for ax, (a, b) in zip(axes[row], ((0, 2), (1, 2))):
                ax.plot(p[:, a], p[:, b], styles[r % len(styles)], color=TUBE_COLOURS[r % len(TUBE_COLOURS)], lw=2,
                        label=f"{result.mechanics} model (mean error {error:.1f} mm)")
        # each measured point's error from the best model's prediction, magnified to be seen on a shape this size
        predicted = reference.to_base(data.position_mm[mask] - best.after.residuals_mm[mask])
        error = measured - predicted
        span = float(np.ptp(np.concatenate([measured, predicted]), axis=0).max()) or 1.0
        largest = float(np.max(np.linalg.norm(error, axis=1))) or 1e-9
        magnify = magnification(0.15 * span / largest)  # the largest arrow about a seventh of the shape
        for ax, (a, b) in zip(axes[row], ((0, 2), (1, 2))):
            ax.plot(measured[:, a], measured[:, b], "ko", ms=5, mfc="none", mew=1.2, label="measured", zorder=3)
            ax.quiver(predicted[:, a], predicted[:, b], magnify * error[:, a], magnify * error[:, b], angles="xy",
                      scale_units="xy", scale=1.0, color="#ff7f0e", units="dots", width=3.0, headwidth=3.5, zorder=4,
                      label=f"error of the {best.mechanics} model, drawn x {magnify:g}")
            names_here = [m.name for m, keep in zip(data.markers, mask) if keep]
            seen = set()
            for j, (name, point) in enumerate(zip(names_here, measured)):
                if name in seen:  # repeated frames of one marker: one label
                    continue
                seen.add(name)
                ax.annotate(name, (point[a], point[b]), textcoords="offset points", xytext=(6, -10 if j % 2 else 4),
                            fontsize=7)
            ax.set_xlabel(f"{'xyz'[a]} [mm] (base frame)")
            ax.set_ylabel(f"{'xyz'[b]} [mm] (base frame)")
            low, high = ax.dataLim.x0, ax.dataLim.x1
            pad = 0.06 * (ax.dataLim.y1 - ax.dataLim.y0)  # room for the markers' names
            ax.set_xlim(low - pad, high + pad)
            ax.set_aspect("equal", adjustable="box")  # to scale, the panel as wide as the shapes rather than the axis
            ax.grid(True, alpha=0.3)
            ax.set_title(f"{label}, {'xyz'[a]}-{'xyz'[b]} view", fontsize=9)
        # the row's legend beside its right panel, under the joint values: inside either panel it would cover the
        # shape's base or its tip
        rho = ", ".join(f"{v:g}" for v in data.rho_mm[k])
        alpha = ", ".join(f"{v:g}" for v in data.alpha_deg[k])
        axes[row, 1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.03, 1.0), title_fontsize=8,
                            title=f"{label}:\nrho = [{rho}] mm, alpha = [{alpha}] deg", alignment="left")
    fig.suptitle(f"{design.name}: measured against calibrated shapes\nat the worst configuration"
                 + (" (top) and the worst at another translation (bottom)" if len(worst_labels) > 1 else "")
                 + "\n(each panel to scale, x and z alike)", fontsize=10)
    return save_figure(fig, path)


def magnification(factor: float) -> float:
    """The largest of 1, 2, 5, 10, 20, ... not above ``factor`` (at least 1): arrows drawn that many times their
    length."""
    if factor <= 1.0:
        return 1.0
    decade = 10.0 ** np.floor(np.log10(factor))
    return float(max(step * decade for step in (1, 2, 5) if step * decade <= factor))


def _parameter_rows(result: CalibrationResult) -> list[list]:
    rows = []
    for p in result.parameters:
        expected = "-" if p.expected_low is None else f"{p.expected_low:.3g} to {p.expected_high:.3g}"
        inside = {None: "-", True: "yes", False: "no"}[p.inside_expected]
        rows.append([parameter_label(p.name), f"{p.start:.4g}", f"{p.value:.4g}", p.interval_text, expected, inside])
    for p in b_values_of_torsion_scales(result):
        rows.append([f"{parameter_label(p.name)}, {SAME_FIT}", f"{p.start:.4g}", f"{p.value:.4g}", p.interval_text, "-", "-"])
    return rows


SAME_FIT = "from the scales"  # the row label of b1, b2 beside a fit of the torsion scales


def comparison_rows(results: list[CalibrationResult]) -> list[list]:
    rows = []
    for r in results:
        params = ", ".join(f"{parameter_label(p.name)} = {p.value:.3g}" for p in r.parameters)
        rows.append([r.mechanics, f"{r.before.mean_tip_mm:.2f} ({r.before.max_tip_mm:.2f})", f"{r.after.mean_tip_mm:.2f} ({r.after.max_tip_mm:.2f})",
                     f"{r.after.mean_mm:.2f}", params, f"{r.rotation_moved_deg:.1f}", f"{r.origin_moved_mm:.2f}"])
    return rows


def calibration_headline(results: list[CalibrationResult], payload: dict) -> tuple[str, list[str], list[list]]:
    """The verdict of a calibration in words, the best model's error against the noise (judged as the diagnosis
    judges its final model, ``analysis.diagnosis.UNEXPLAINED_FACTOR``), with the models' table (the report and the
    page open with it)."""
    from ..analysis.diagnosis import UNEXPLAINED_FACTOR

    best = min(results, key=lambda r: r.after.mean_mm)
    fitted = ", ".join(f"{parameter_label(p.name)} = {p.value:.4g} ({p.interval_text})" for p in best.parameters)
    sentence = (f"The {best.mechanics} model{' fits best' if len(results) > 1 else ''}: mean tip error {best.before.mean_tip_mm:.2f} mm before the fit, "
                f"{best.after.mean_tip_mm:.2f} mm (max {best.after.max_tip_mm:.2f}) after"
                + (f"; fitted {fitted}" if fitted else "; nothing fitted but the frames") + ".")
    noise = payload["noise_estimate"]
    if noise["used_mm"] is None:
        sentence += " The noise is unknown (no --noise-mm, no repeated measurements): whether what is left is noise cannot be said."
    else:
        noise_rms = float(np.sqrt(3.0) * noise["used_mm"])
        rms = float(np.sqrt(np.mean(best.after.distances_mm ** 2)))
        ratio = rms / noise_rms
        sentence += (f" Its RMS point error, {rms:.3f} mm, is {ratio:.2f} times the noise ({noise_rms:.3f} mm RMS, "
                     f"{noise['words'].removeprefix('noise ')}): "
                     + ("at the noise, nothing left to model." if ratio <= UNEXPLAINED_FACTOR else
                        "above the noise, the model misses something (cannula diagnose looks for what)."))
    return sentence, COMPARISON_HEADER, comparison_rows(results)


COMPARISON_HEADER = ["model", "tip before: mean (max) [mm]", "tip after: mean (max) [mm]", "all markers after: mean [mm]",
                     "fitted", "frame rotation moved [deg]", "frame origin moved [mm]"]


FRAME_MODE_WORDS = {
    "fit": "frames and model parameters fitted",
    "registered": "frames registered and fitted, the model's parameters as they are (--frame registered)",
    "as-measured": "no registration: the data are compared in the base frame as measured (--frame as-measured)",
}


def frame_words(result: CalibrationResult) -> str:
    """How each session's measurement frame moved, in one sentence."""
    if result.frame_mode == "as-measured":
        return "No measurement frame: the data were compared in the base frame as measured."
    held = " (held at the registration)" if result.hold_frame else ""
    parts = []
    for k, name in enumerate(result.sessions):
        rotated, moved = result.frame_moved(k)
        who = f"session {name!r}" if len(result.sessions) > 1 else "the measurement frame"
        parts.append(f"{who} rotated {rotated:.2f} deg and its origin moved {moved:.2f} mm from the registration start")
    return "; ".join(parts).capitalize() + held + "."


def error_rows(result: CalibrationResult) -> tuple[list[str], list[list[str]]]:
    """The before/after error table per marker, with orientation columns where orientations were measured."""
    header = ["marker", "before: mean [mm]", "before: max [mm]", "after: mean [mm]", "after: max [mm]"]
    oriented = bool(result.after.per_marker_deg)
    if oriented:
        header += ["before: mean [deg]", "after: mean [deg]", "after: max [deg]"]
    rows = []
    for m in result.data.marker_names:
        b, a = result.before.per_marker[m], result.after.per_marker[m]
        row = [m, f"{b[0]:.2f}", f"{b[1]:.2f}", f"{a[0]:.2f}", f"{a[1]:.2f}"]
        if oriented:
            bd, ad = result.before.per_marker_deg.get(m), result.after.per_marker_deg.get(m)
            row += [f"{bd[0]:.2f}" if bd else "-", f"{ad[0]:.2f}" if ad else "-", f"{ad[1]:.2f}" if ad else "-"]
        rows.append(row)
    return header, rows


def write_calibration_report(design, results: list[CalibrationResult], payload: dict, root) -> Path:
    folder = report_dir(root, design.name)
    stem = run_name("calibration", results[0].data.source)
    figures = {
        "errors": plot_errors(design, results, folder / f"{stem}_errors.png"),
        "residuals": plot_residuals(design, results, folder / f"{stem}_residuals.png",
                                    noise_mm=payload["noise_estimate"]["stated_mm"] or payload["noise_estimate"]["from_repeats_mm"]),
        "shapes": plot_worst_shapes(design, results, folder / f"{stem}_worst_shapes.png"),
    }
    data = results[0].data
    sections = [verdict_section(*calibration_headline(results, payload)), ("Data", (
        f"`{data.source}`: {data.configuration_count} measured configurations, {len(data.markers)} points "
        f"(markers {', '.join(data.marker_names)}), {len(data.labels) - data.configuration_count} unmeasured waypoints, "
        f"visited in row order. " + (
            f"{len(data.skipped)} groups of rows were left out (bad rows skipped at the user's request, or flagged invalid by the tracker):\n\n" + table(
                ["line", "field", "problem"], [[p.line, p.field, p.message] for p in data.skipped])
            if data.skipped else "No rows were left out.")
        + (f" Sessions (one measurement frame each): {', '.join(repr(x) for x in data.sessions)}." if len(data.sessions) > 1 else "")
        + (f" {int(data.has_orientation.sum())} points carry a measured orientation." if data.has_orientation.any() else "")
        + ("\n\nWarnings on the data:\n\n" + table(["line", "field", "warning"], [[p.line, p.field, p.message] for p in data.warnings])
           if data.warnings else "")
    ))]
    sections.append(("Objective and method", (
        f"Loss: {LOSS_WORDS[results[0].loss]}; {FRAME_MODE_WORDS[results[0].frame_mode]}. Each session's measurement frame "
        f"(six nuisance parameters: a rotation vector and a translation) starts from a point-set registration (Arun's "
        f"method) of the model's points at the starting parameters onto the measured ones, and its rotation vector stays "
        f"within +-{payload.get('rotation_bound_rad', 0.349):g} of that start" + (" (held fixed here)" if results[0].hold_frame else "") + ". "
        "Residuals are weighed by their noise (a row's sigma_mm, else --noise-mm; orientations by --noise-deg) before "
        "the loss adds them up. 95 % intervals: Gauss-Newton covariance of the weighed residuals with Student-t quantiles."
        + (f" The {payload['started_from'].removeprefix('the ')}." if payload.get("started_from") else "")
    )))
    for result, model in zip(results, payload["models"]):
        text = [table(["parameter", "start", "fitted", "95 % interval", "range from tolerances", "inside?"], _parameter_rows(result)), ""]
        if len(result.parameters) > 1:
            names = [parameter_label(p.name) for p in result.parameters]
            text += ["Correlations of the fitted parameters:", "",
                     table([""] + names, [[a] + [f"{result.correlations[i, j]:+.2f}" for j in range(len(names))] for i, a in enumerate(names)]), ""]
        text += [frame_words(result), ""]
        text += [line for w in model["starts_words"] + weighting_words(result) + model.get("session_folds_words", [])
                 for line in (w, "")]
        if result.tool:
            text += ["The tool's offset from the tip (tip frame) and its rotation:", "",
                     table(["tool", "fitted", "95 % interval"],
                           [[p.name, f"{p.value:.4g}", p.interval_text] for p in result.tool]), ""]
        header, rows = error_rows(result)
        text += [
            table(header, rows),
            "", "**Where it fails.** " + " ".join(model["summary"]),
            "", "**Identifiability.** " + (" ".join(s + "." for s in model["identifiability"]) if model["identifiability"]
                                           else "Every fitted parameter is constrained by the data (no correlation above 0.95)."),
        ]
        if result.prediction.snaps:
            text += ["", f"The calibrated model snaps {len(result.prediction.snaps)} time(s) along the measured path."]
        if result.warnings:
            text += ["", "Warnings: " + "; ".join(result.warnings) + "."]
        if not result.converged:
            text += ["", f"The optimiser stopped without converging: {result.message}"]
        sections.append((f"{result.mechanics} model", "\n".join(text)))
    sections.append(("Plots", "\n\n".join(f"![{name}]({p.name})" for name, p in figures.items())))
    worst = []
    for result in results:
        for label, error in configuration_errors(data, result.after.distances_mm):
            worst.append([result.mechanics, label, f"{error:.2f}"])
    sections.append(("Error of every configuration after fitting", table(["model", "configuration", "mean error [mm]"], worst)))
    return write_report(folder / f"{stem}.md", f"Calibration of {design.name} on {Path(results[0].data.source).name}", sections)


def write_calibration_page(design, results: list[CalibrationResult], payload: dict, root) -> Path:
    """The interactive page of a calibration (``reports.html``): per model, each measured point against the
    prediction before and after the fit, the errors magnified."""
    from .html import figure_html, html_table, measurements_figure, note_html, verdict_html, write_page

    folder = report_dir(root, design.name)
    sections = [verdict_html(*calibration_headline(results, payload))]
    for k, result in enumerate(results):
        figure, scale = measurements_figure(result, f"{design.name}: {Path(result.data.source).name}, measured and predicted "
                                                    f"({result.mechanics} model)")
        header, rows = error_rows(result)
        sections.append((f"The {result.mechanics} model", note_html(f'errors after the fit drawn {scale:g} times '
                         f'their size') + figure_html(figure, f"measured-{k + 1}") + html_table(header, rows)))
    return write_page(folder / f"{run_name('calibration', results[0].data.source)}.html",
                      f"Calibration: {design.name} on {Path(results[0].data.source).name}", sections, payload)
