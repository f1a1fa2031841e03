"""Diagnosis results: JSON, the ladder plot, residual plots before and after, markdown."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis.calibration import identifiability
from ..analysis.diagnosis import Diagnosis, Score, signature_words
from ..analysis.heldout import SCHEME
from ..analysis.residuals import marker_words
from .calibration import plot_residuals
from .markdown import finite_or_null, report_dir, run_name, table, verdict_section, write_report


def paper_equivalents(score: Score) -> dict[str, float]:
    """For two tubes, the paper's b1 [1/m] and b2 of a fit in torsion scales: what ``calibrate`` reports."""
    from ..analysis.calibration import b_values_of_torsion_scales

    return {p.name: p.value for p in b_values_of_torsion_scales(score.fit)}


def branch_change_records(score: Score) -> list[dict]:
    """The held-out configurations that changed branch, for JSON (the diagnosis's and the comparison's)."""
    return [{"configuration": b.label, "repeats": b.repeats, "of": b.of, "next_to": b.next_to, "words": b.words}
            for b in score.branch_changes]


def _step(score: Score) -> dict:
    return {"effects": score.effects, "mechanics": score.mechanics, "parameters": score.values,
            "paper_equivalents": paper_equivalents(score),
            "train_error_mm": score.train_error_mm, "heldout_error_mm": finite_or_null(score.heldout_error_mm),
            "heldout_error_deg": None if score.heldout_error_deg is None else finite_or_null(score.heldout_error_deg),
            "train_score": score.train_score, "heldout_score": finite_or_null(score.heldout_score), "criterion": score.criterion,
            "crossvalidation": score.cv_method, "diverged": score.diverged, "at_bounds": score.at_bounds,
            "heldout_error_mm_per_repetition": (None if score.heldout is None
                                                else [finite_or_null(v) for v in score.heldout.repeat_errors_mm]),
            "branch_changes": branch_change_records(score),
            "correlations": {a: {b: finite_or_null(score.fit.correlations[i, j]) for j, b in enumerate(score.values)}
                             for i, a in enumerate(score.values)},
            "identifiability": identifiability(score.fit)}


def design_snippet(diagnosis: Diagnosis) -> str:
    """The design-file lines that switch on the recommended effects with their calibrated values."""
    final = diagnosis.final
    effects = ", ".join(f'"{e}"' for e in final.effects)
    parameters = ", ".join(f"{k} = {v:.6g}" for k, v in final.values.items())
    return "\n".join([
        "[model]",
        f'mechanics = "{final.mechanics}"',
        f"effects = [{effects}]",
        "",
        "[calibration]",
        f'mechanics = "{final.mechanics}"',
        f"parameters = {{ {parameters} }}",
    ])


def snippet_label(diagnosis: Diagnosis) -> str:
    """What the snippet is: the model the data support, or, after an unexplained verdict, compensations."""
    if diagnosis.unexplained and diagnosis.recommended:
        return ("design-file snippet of compensations (the verdict is unexplained: these effects lower the error, "
                "they are not shown to be the physics)")
    return "design-file snippet"


SIGNATURES_LISTED = 12  # the strongest signatures a payload lists


def repeatability_record(diagnosis: Diagnosis) -> dict | None:
    """The rig's repeatability beside the tracker's jitter, per coordinate [mm], and which floor judged the verdict."""
    rig = diagnosis.repeatability
    if rig is None:
        return None
    return {"tracker_jitter_mm": rig.jitter_mm, "revisit_mm": rig.revisit_mm, "same_direction_mm": rig.same_direction_mm,
            "approach_gap_mm": rig.approach_gap_mm, "revisited_configurations": rig.groups, "visits": rig.visits,
            "floor_mm": rig.floor_mm, "verdict_judged_against": diagnosis.floor_words if diagnosis.noise_rms_mm else None,
            "words": rig.words,
            "units": "per coordinate [mm]; approach_gap_mm: the mean distance between the means of visits approached "
                     "from different directions"}


def signature_record(sig) -> dict:
    return {"shape": sig.kind, "variable": sig.variable, "harmonic": sig.order, "marker": sig.marker, "frame": sig.frame,
            "share_of_rest": sig.share, "rms_mm": sig.rms_mm, "peak_mm": sig.peak_mm, "p_value": sig.p_value,
            "significant": sig.significant, "configurations": sig.configurations, "words": sig.words}


def diagnosis_payload(design, data, diagnosis: Diagnosis) -> dict:
    return {
        "design": design.name,
        "measurements": data.source,
        "configurations": data.configuration_count,
        "points": len(data.markers),
        "noise_rms_mm": diagnosis.noise_rms_mm,
        "noise_source": diagnosis.noise_source,
        "steps": [_step(s) for s in diagnosis.steps],
        "ranking": [{"effect": s.effects[-1], **_step(s)} for s in diagnosis.ranking],
        "recommended": diagnosis.recommended,
        "stop_reason": diagnosis.stop_reason,
        "unexplained": diagnosis.unexplained,
        "unexplained_ratio": diagnosis.unexplained_ratio,
        "tried": diagnosis.tried,
        "failed": [{"effect": f.effect, "reason": f.reason} for f in diagnosis.failed],
        "session_folds": [[{"held_out": f.session, "mean_error_mm": f.mean_mm, "mean_orientation_error_deg": f.mean_deg,
                            "training_mean_error_mm": f.training_mean_mm} for f in folds] for folds in diagnosis.session_folds],
        "where_the_rest_lives": [{"variable": d.variable, "marker": d.marker, "explained": d.explained,
                                  "p_value": d.p_value, "significant": d.significant, "configurations": d.configurations,
                                  "response": d.response}
                                 for d in diagnosis.dependence],
        "repeatability": repeatability_record(diagnosis),
        "rest_signatures": [signature_record(sig) for sig in diagnosis.signatures[:SIGNATURES_LISTED]],
        "effect_matches": [{"effect": m.effect, "share_of_rest": m.share, "p_value": m.p_value, "parameters": m.parameters,
                            "matches": m.matches} for m in diagnosis.effect_matches],
        "matching_causes": [{"cause": cause, "share_of_rest": share} for cause, share in diagnosis.matching_causes],
        "predictable_share": diagnosis.predictable,
        "decided_by": "held-out folds of whole configurations (the session folds are reported beside them)",
        "explanations": diagnosis.explanations,
        "residual_directions": diagnosis.residual_directions,
        "snippet": design_snippet(diagnosis),
        "snippet_label": snippet_label(diagnosis),
        "criterion": "BIC on the coordinate residuals: N ln(RSS/N) + k ln N, N = 3 x points, k = parameters + 6 frame",
        "crossvalidation": f"{diagnosis.folds_words}: {SCHEME}",
        "scores": ("train_error_mm, heldout_error_mm: RMS point distance [mm]; heldout_error_deg: RMS orientation error "
                   "[deg]; train_score and heldout_score: RMS residual in noise levels, positions and orientations "
                   "together: the held-out score ranks the candidates"),
    }


def _oriented(payload: dict) -> bool:
    return any(s["heldout_error_deg"] is not None for s in payload["steps"])


def ladder_rows(payload: dict) -> tuple[list[str], list[list[str]]]:
    """The ladder as a table (terminal and report): each step's errors with their units, and the score that ranks."""
    oriented = _oriented(payload)
    header = ["step", "effects", "parameters", "train RMS [mm]", "held-out RMS [mm]"]
    header += ["held-out RMS [deg]", "held-out score [noise levels]"] if oriented else []
    rows = []
    for k, s in enumerate(payload["steps"]):
        fitted = ", ".join(f"{p}={v:.4g}" for p, v in s["parameters"].items()) or "-"
        if s["paper_equivalents"]:
            fitted += f" (b1 {s['paper_equivalents']['b1_per_m']:.4g} 1/m, b2 {s['paper_equivalents']['b2']:.4g})"
        row = [str(k), ", ".join(s["effects"]) or "(none)", fitted,
               f"{s['train_error_mm']:.3f}", _held(s, "heldout_error_mm")]
        row += [_held(s, "heldout_error_deg"), _held(s, "heldout_score")] if oriented else []
        spread = [v for v in (s["heldout_error_mm_per_repetition"] or []) if v is not None]
        row.append(f"{min(spread):.3f} to {max(spread):.3f}" if spread else "-")
        row.append(str(len(s["branch_changes"])))
        rows.append(row + [f"{s['criterion']:.1f}"])
    return header + ["held-out RMS per repetition, lowest to highest [mm]", "changed branch (left out)", "BIC"], rows


def candidate_rows(payload: dict) -> tuple[list[str], list[list[str]]]:
    """The first step's candidates as a table, best first (by the held-out score)."""
    oriented = _oriented(payload)
    header = ["rank", "effect", "train RMS [mm]", "held-out RMS [mm]"]
    header += ["held-out RMS [deg]", "held-out score [noise levels]"] if oriented else []
    rows = []
    for k, r in enumerate(payload["ranking"]):
        notes = (["diverged"] if r["diverged"] else []) + ([f"on a bound: {', '.join(r['at_bounds'])}"] if r["at_bounds"] else []) + (
            [r["crossvalidation"]] if r["crossvalidation"] else []) + (
            [f"{len(r['branch_changes'])} configuration(s) changed branch"] if r["branch_changes"] else [])
        row = [str(k + 1), r["effect"], f"{r['train_error_mm']:.3f}", _held(r, "heldout_error_mm")]
        row += [_held(r, "heldout_error_deg"), _held(r, "heldout_score")] if oriented else []
        rows.append(row + [f"{r['criterion']:.1f}", "; ".join(notes)])
    return header + ["BIC", "notes"], rows


def _held(s: dict, key: str) -> str:
    return "diverged" if s["diverged"] or s[key] is None else f"{s[key]:.3f}"


def plot_ladder(design, data, diagnosis: Diagnosis, path) -> Path:
    """The ladder as the loop's figure (``figures.plot_error_falling``): each step's training and held-out error,
    and its held-out error at every configuration, beside the noise."""
    from .figures import plot_error_falling

    steps = diagnosis.steps
    labels, configurations, by_configuration = ladder_by_configuration(data, diagnosis)
    return plot_error_falling(f"{design.name}: the error falling as the diagnosis adds effects", labels,
                              [s.train_error_mm for s in steps], [s.heldout_error_mm for s in steps],
                              by_configuration, configurations,
                              diagnosis.noise_rms_mm, diagnosis.noise_source.split(";")[0].split(":")[0], path)


def ladder_by_configuration(data, diagnosis: Diagnosis) -> tuple[list[str], list[str], np.ndarray]:
    """The ladder's step labels, the measured configurations, and each step's held-out RMS point error at each
    configuration (steps, configurations) [mm]."""
    steps = diagnosis.steps
    labels = ["design model"] + [f"+ {s.effects[-1]}" for s in steps[1:]]
    configs = np.unique(data.point_waypoint)
    # pooled over the repetitions; NaN (not drawn) where the configuration changed branch and was left out
    return labels, [data.labels[c] for c in configs], np.array([s.heldout_by_configuration_mm for s in steps])


def plot_where_the_rest_lives(design, data, diagnosis: Diagnosis, path, count: int = 3) -> Path:
    """The final model's held-out residual size [mm] per configuration against the variables it follows most
    (``analysis.residual_dependence``), one panel each, with the noise level."""
    from .figures import save_figure, plt  # matplotlib loads only when a figure is drawn

    from ..analysis.residual_dependence import move_variables
    from ..analysis.residuals import point_variables

    top = []
    for d in diagnosis.dependence:
        if (d.variable, d.marker) not in [(t.variable, t.marker) for t in top]:
            top.append(d)
        if len(top) == count:
            break
    variables = {v.label: v for v in point_variables(data) + move_variables(data)}
    names = np.array([m.name for m in data.markers])
    size = np.linalg.norm(diagnosis.final.heldout_residuals_mm, axis=1)
    fig, axes = plt.subplots(1, len(top), figsize=(4.6 * len(top), 4.0), squeeze=False, layout="constrained")
    for ax, d in zip(axes[0], top):
        mine = names == d.marker
        configs = np.unique(data.point_waypoint[mine])
        x = np.array([variables[d.variable].values[mine & (data.point_waypoint == c)][0] for c in configs])
        y = np.array([np.sqrt(np.mean(size[mine & (data.point_waypoint == c)] ** 2)) for c in configs])
        ax.plot(x, y, "o", ms=4, color="#1f77b4", label=f"{d.marker}: one configuration")
        if diagnosis.noise_rms_mm is not None:
            ax.axhline(diagnosis.noise_rms_mm, color="#d62728", ls="--", label=f"noise {diagnosis.noise_rms_mm:.2f} mm RMS")
        ax.set_xlabel(d.variable)
        ax.set_ylabel(f"held-out RMS error at the {d.marker} [mm]")
        verdict = "significant" if d.significant else "not significant"
        ax.set_title(f"explains {100 * d.explained:.0f} % of the {d.response} (p {d.p_value:.3f}, {verdict})", fontsize=9)
        ax.set_ylim(bottom=0)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(f"{design.name}: where the final model's held-out rest lives")
    return save_figure(fig, path)


def plot_rest_signatures(design, diagnosis: Diagnosis, path, count: int = 3) -> Path:
    """The final rest per configuration against the variables of its strongest signatures (``rest_signature``),
    one panel each: each component of the rest as points, the signature's fit as a line through them."""
    from .figures import save_figure, plt  # matplotlib loads only when a figure is drawn

    from matplotlib.lines import Line2D

    shown = (diagnosis.strong_signatures or diagnosis.signatures)[:count]
    fig, axes = plt.subplots(1, len(shown), figsize=(4.8 * len(shown), 4.4), squeeze=False, layout="constrained")
    colours = ("#1f77b4", "#ff7f0e", "#2ca02c")
    for ax, sig in zip(axes[0], shown):
        order = np.argsort(sig.x, kind="stable")
        spread = 0.06 if sig.kind == "loop" else 0.0  # the two sides of a loop: the components side by side
        for c, colour in enumerate(colours):
            x = sig.x[order] + (c - 1) * spread
            ax.plot(x, sig.rest_mm[order, c], "o", ms=3, alpha=0.55, color=colour)
            ax.plot(x, sig.fitted_mm[order, c], "_" if sig.kind == "loop" else "-", ms=16, mew=2, lw=1.6, color=colour)
        if sig.kind == "loop":
            ax.set_xticks([-1, 1], ["-1 (down)", "+1 (up)"])
            ax.set_xlabel(f"direction of {sig.variable.replace('the ', '', 1)}")
        elif sig.kind == "position":
            ax.set_xlabel("x where the tracker saw the point [mm]")
        else:
            ax.set_xlabel(f"{sig.variable} [{sig.unit}]")
        where = marker_words(sig.marker)
        frame = "in the base frame" if sig.frame == "base" else "in the point's own frame"
        ax.set_ylabel("held-out rest per configuration [mm]")
        status = "significant" if sig.significant else "not significant"
        ax.set_title(f"{sig.shape_words} at {where},\n{frame}: {100 * sig.share:.0f} % of the rest held out,\n"
                     f"{sig.rms_mm:.2g} mm RMS ({status})", fontsize=9)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.grid(True, alpha=0.3)
    handles = [Line2D([], [], color=c, lw=2, label=label) for c, label in
               zip(colours, ("x, or radial in the bending plane", "y, or across the bending plane", "z, or along the axis"))]
    handles += [Line2D([], [], color="grey", marker="o", ls="", ms=4, label="the rest at one configuration"),
                Line2D([], [], color="grey", lw=1.6, label="the signature's fit")]
    fig.legend(handles=handles, loc="outside lower center", ncol=5, fontsize=8)
    fig.suptitle(f"{design.name}: the shape of the final model's held-out rest")
    return save_figure(fig, path)


def signature_rows(diagnosis: Diagnosis, count: int = 6) -> tuple[list[str], list[list[str]]]:
    header = ["shape", "marker", "frame", "share of the rest (held out)", "RMS [mm]", "largest [mm]", "p", "significant"]
    rows = [[sig.shape_words, sig.marker, "base" if sig.frame == "base" else "point's own", f"{100 * sig.share:.0f} %",
             f"{sig.rms_mm:.3g}", f"{sig.peak_mm:.3g}", f"{sig.p_value:.2g}", "yes" if sig.significant else "no"]
            for sig in diagnosis.signatures[:count]]
    return header, rows


def plot_ranking(design, diagnosis: Diagnosis, path) -> Path:
    from .figures import save_figure, plt  # matplotlib loads only when a figure is drawn

    ranking = diagnosis.ranking
    fig, ax = plt.subplots(figsize=(7.5, 0.45 * max(len(ranking), 1) + 1.6))
    shown = [s for s in ranking if not s.diverged and np.isfinite(s.heldout_error_mm)]
    names = [s.effects[-1] + (" (on a bound)" if s.at_bounds else "") for s in shown][::-1]
    values = [s.heldout_error_mm for s in shown][::-1]
    ax.barh(range(len(names)), values, color="#1f77b4", label="held-out error with the effect added")
    ax.axvline(diagnosis.steps[0].heldout_error_mm, color="k", ls=":", label="design model's held-out error")
    ax.set_yticks(range(len(names)))
    ax.set_yticklabels(names)
    wide = len(values) > 0 and max(values) > 20 * max(min(values), 1e-12)
    if wide:  # a diverged candidate would flatten the others
        ax.set_xscale("log")
    ax.set_xlabel("held-out RMS error [mm]" + (" (log scale)" if wide else ""))
    gone = [s.effects[-1] for s in ranking if s not in shown]
    ax.set_title(f"{design.name}: first step's candidates" + (f" ({', '.join(gone)} diverged: not shown)" if gone else ""), fontsize=10)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.06 - 0.5 / fig.get_figheight()), ncol=2,
              frameon=False)  # below: the design model's line crosses any corner
    fig.tight_layout()
    return save_figure(fig, path)


def diagnosis_headline(diagnosis: Diagnosis, payload: dict) -> tuple[str, list[str], list[list]]:
    """The verdict of a diagnosis in words (what to add, why, where it stopped, against the noise), with the ladder's
    table (the report and the page open with it)."""
    sentence = ("Recommended: " + (", ".join(diagnosis.recommended) if diagnosis.recommended else "nothing") + ". "
                + " ".join(diagnosis.explanations) + f" Stopped: {diagnosis.stop_reason}."
                + (f" Unexplained: the final held-out error is {diagnosis.unexplained_ratio:.2f} times the noise."
                   if diagnosis.unexplained else ""))
    return (sentence, *ladder_rows(payload))


def write_diagnosis_report(design, data, diagnosis: Diagnosis, payload: dict, root) -> Path:
    folder = report_dir(root, design.name)
    stem = run_name("diagnosis", data.source)
    ladder = plot_ladder(design, data, diagnosis, folder / f"{stem}_ladder.png")
    figures = []
    if diagnosis.ranking:
        figures.append(("ranking", plot_ranking(design, diagnosis, folder / f"{stem}_ranking.png")))
    first, last = diagnosis.steps[0], diagnosis.final
    residual_fits = [first.fit] + ([last.fit] if len(diagnosis.steps) > 1 else [])
    residual_labels = ["before: design model"] + ([f"after: + {', '.join(diagnosis.recommended)}"] if len(diagnosis.steps) > 1 else [])
    noise_mm = None if diagnosis.noise_rms_mm is None else diagnosis.noise_rms_mm / np.sqrt(3.0)
    figures.append(("residuals", plot_residuals(design, residual_fits, folder / f"{stem}_residuals.png", residual_labels,
                                                noise_mm, one_scale=True)))
    if diagnosis.dependence:
        figures.append(("where the rest lives", plot_where_the_rest_lives(design, data, diagnosis,
                                                                         folder / f"{stem}_where_the_rest_lives.png")))
    if diagnosis.signatures:
        figures.append(("the rest's shape", plot_rest_signatures(design, diagnosis, folder / f"{stem}_rest_signature.png")))
    ranking_header, ranking = candidate_rows(payload)
    directions = ", ".join(f"{name} {100 * share:.0f} %" for name, share in diagnosis.residual_directions.items())
    noise = (f"{diagnosis.noise_rms_mm:.3f} mm RMS ({diagnosis.noise_source})" if diagnosis.noise_rms_mm is not None
             else diagnosis.noise_source)
    sections = [
        verdict_section(*diagnosis_headline(diagnosis, payload)),
        ("The error falling", f"![the ladder: training and held-out error per step and per configuration]({ladder.name})"),
        ("Data and method", (
            f"`{data.source}`: {data.configuration_count} configurations, {len(data.markers)} points. Errors are RMS point "
            f"distances. Noise: {noise}. Held-out error: {payload['crossvalidation']}. Criterion: {payload['criterion']}. "
            "An effect is added when it lowers the held-out error by at least 5 % and a one-sided Wilcoxon test on the "
            "configurations' held-out errors gives p < 0.05.")),
        ("First step's candidates", table(ranking_header, ranking) if ranking else "No candidate was fitted (the verdict says why)."),
        ("Where the design model's residual points", f"Share of the squared residual: {directions}."),
        ("The rig's repeatability", (diagnosis.repeatability.words[0].upper() + diagnosis.repeatability.words[1:] + "."
                                     if diagnosis.repeatability is not None else "Not measured.")),
        *([("The shape of the rest", table(*signature_rows(diagnosis)) + "\n\n" + " ".join(signature_words(diagnosis)))]
          if diagnosis.signatures else []),
        ("Identifiability of the final model", " ".join(s + "." for s in payload["steps"][-1]["identifiability"])
         or "Every fitted parameter is constrained by the data (no correlation above 0.95, no loose combination)."),
        (payload["snippet_label"][0].upper() + payload["snippet_label"][1:], "```toml\n" + payload["snippet"] + "\n```"),
        ("Plots", "\n\n".join(f"![{name}]({p.name})" for name, p in figures)),
    ]
    return write_report(folder / f"{stem}.md", f"Diagnosis of {design.name} on {Path(data.source).name}", sections)


def write_diagnosis_page(design, data, diagnosis: Diagnosis, payload: dict, root) -> Path:
    """The interactive page of a diagnosis (``reports.html``): the ladder's held-out error per configuration, and
    the measured points against the design model's and the final model's predictions."""
    from .html import error_scale, figure_html, html_table, ladder_figure, measurements_figure, note_html, verdict_html, \
        write_page

    folder = report_dir(root, design.name)
    labels, configurations, errors = ladder_by_configuration(data, diagnosis)
    steps = [{"label": label, "heldout_error_mm": s.heldout_error_mm, "heldout_by_configuration_mm": row.tolist()}
             for label, s, row in zip(labels, diagnosis.steps, errors)]
    sections = [verdict_html(*diagnosis_headline(diagnosis, payload)), ("The error falling", figure_html(ladder_figure(
        steps, configurations, f"{design.name}: held-out error per configuration at each step of the diagnosis",
        diagnosis.noise_rms_mm, diagnosis.noise_source.split(";")[0].split(":")[0]), "ladder"))]
    ranking_header, ranking = candidate_rows(payload)
    sections.append(("First step's candidates", html_table(ranking_header, ranking) if ranking else
                     note_html("No candidate was fitted (the verdict says why).")))
    models = [("The design model", diagnosis.steps[0])] + ([("The final model", diagnosis.final)] if len(diagnosis.steps) > 1 else [])
    # one magnification for both, the design model's: the final model's smaller errors then look smaller
    scale = error_scale(diagnosis.steps[0].fit)
    for k, (title, score) in enumerate(models):
        figure, _ = measurements_figure(score.fit, f"{design.name}: {title.lower()}, measured and predicted", scale)
        sections.append((title, note_html(f'errors after its fit drawn {scale:g} times their size'
                                          + (", as for both models" if len(models) > 1 else ""))
                         + figure_html(figure, f"measured-{k + 1}")))
    return write_page(folder / f"{run_name('diagnosis', data.source)}.html", f"Diagnosis: {design.name} on {Path(data.source).name}", sections,
                      {**payload, "ladder_by_configuration": {"configurations": configurations, "steps": steps}})
