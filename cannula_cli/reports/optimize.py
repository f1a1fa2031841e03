"""Robust design optimisation: JSON, plots and markdown."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .markdown import report_dir, table, write_report

OBJECTIVE_TEXT = {
    "yield": "maximise the yield",
    "strain": "minimise the largest share of a tube's recoverable strain used, with the yield at least {floor:g}",
    "length": "minimise the sum of the tube lengths, with the yield at least {floor:g}",
}


def evaluation_record(e) -> dict:
    low, high = e.interval
    return {
        "values": e.values, "feasible": e.feasible, "reason": e.reason or None,
        "samples": e.samples, "samples_that_can_exist": e.kept, "passed": e.passed,
        "yield": e.yield_share if e.feasible else 0.0, "yield_ci95": [low, high] if e.feasible else None,
        "requirement_pass_share": e.requirement_pass, "cost": e.cost,
    }


def optimize_payload(design, result, out_path) -> dict:
    return {
        "design": design.name,
        "mechanics": "transmission",
        "objective": result.objective,
        "objective_meaning": OBJECTIVE_TEXT[result.objective].format(floor=result.min_yield),
        "variables": [{"path": v.path, "low": v.low, "high": v.high, "start": s, "optimised": b}
                      for v, s, b in zip(result.variables, result.start.values, result.best.values)],
        "requirements": requirement_names(result),
        "samples": result.settings.samples,
        "screen_samples": result.screen_samples,
        "seed": result.settings.seed,
        "start": evaluation_record(result.start),
        "optimised": evaluation_record(result.best),
        "improved": result.improved,
        "history": [{"round": r, **evaluation_record(e)} for r, e in result.history],
        "tolerance_sensitivity": result.sensitivity,
        "out": str(out_path) if out_path is not None else None,
    }


def requirement_names(result) -> list[str]:
    s = result.settings
    names = ["clearance", "strain"]
    if s.snap_free:
        names.append("snap_free" + (f" (margin {s.margin_deg:g} deg)" if s.margin_deg else ""))
    if s.targets:
        names.append(f"targets ({len(s.targets)}, within {s.target_tolerance_mm:g} mm and {s.direction_tolerance_deg:g} deg)")
    return names


def screened(result, evaluation):
    """The screening evaluation of the candidate with ``evaluation``'s values (None if the search never screened
    it): the yield on the samples every candidate shares."""
    return next((e for _, e in result.history if e.values == evaluation.values), None)


def plot_history(design, result, path) -> Path:
    """The yield of every candidate the search screened, in order, with the best so far (all on the screening
    samples; the optimised design's yield on the full sample is said in the legend)."""
    from .figures import save_figure, plt

    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    ys = [e.yield_share if e.feasible else 0.0 for _, e in result.history]
    xs = list(range(1, len(ys) + 1))
    feasible = [e.feasible for _, e in result.history]
    ax.scatter([x for x, f in zip(xs, feasible) if f], [y for y, f in zip(ys, feasible) if f], s=18, color="tab:blue",
               label="candidate (valid design)")
    ax.scatter([x for x, f in zip(xs, feasible) if not f], [0.0] * feasible.count(False), s=18, marker="x", color="tab:red",
               label="candidate failing a check rule (yield 0)")
    best, running = -1.0, []
    for y in ys:
        best = max(best, y)
        running.append(best)
    full = result.best.yield_share if result.best.feasible else 0.0
    ax.step(xs, running, where="post", color="black", linewidth=1.2,
            label=f"best so far (the optimised design: {full:.3f} on all {result.settings.samples} samples)")
    ax.set_xlabel("candidate evaluated (in search order)")
    ax.set_ylabel(f"yield on the {result.screen_samples} screening samples [-]")
    ax.set_ylim(bottom=-0.02)
    ax.set_title(f"{design.name}: robust optimisation, yield of each candidate")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, fontsize=8, frameon=False)  # below: covers nothing
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_tradeoff(design, result, path) -> Path:
    """Yield against each cost, over the candidates screened, every yield on the same screening samples."""
    from .figures import save_figure, plt

    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.8))
    valid = [e for _, e in result.history if e.feasible]
    for ax, key, label in ((axes[0], "strain", "largest share of recoverable strain used [-]"),
                           (axes[1], "length_mm", "sum of tube lengths [mm]")):
        ax.scatter([e.cost[key] for e in valid], [e.yield_share for e in valid], s=16, color="tab:blue", label="candidates")
        for e, name, marker in ((result.start, "start", "s"), (result.best, "optimised", "*")):
            seen = screened(result, e)
            if e.feasible and seen is not None and seen.feasible:
                ax.scatter([seen.cost[key]], [seen.yield_share], s=90, marker=marker, edgecolor="black",
                           label=f"{name} ({e.yield_share:.3f} on all {result.settings.samples} samples)")
        ax.set_xlabel(label)
        ax.set_ylabel(f"yield on the {result.screen_samples} screening samples [-]", fontsize=8)
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)  # below: covers nothing
    fig.suptitle(f"{design.name}: yield against cost over the candidates")
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return save_figure(fig, path)


def plot_sensitivity(design, result, path) -> Path | None:
    """The yield gained by halving each tolerance, largest first, with its paired 95 % interval; a gain whose
    interval holds zero drawn pale (halving that tolerance may change nothing)."""
    from .tolerance import quantity_words

    rows = [r for r in result.sensitivity][:10]
    if not rows:
        return None
    from .figures import save_figure, plt

    fig, ax = plt.subplots(figsize=(8.0, 0.45 * len(rows) + 2.0))
    y = np.arange(len(rows))
    gain = np.array([100.0 * r["gain"] for r in rows])
    low = np.array([100.0 * r["gain_ci95"][0] for r in rows])
    high = np.array([100.0 * r["gain_ci95"][1] for r in rows])
    significant = np.array([r["significant"] for r in rows])
    for mask, colour, label in ((significant, "tab:green", "gain, its 95 % interval clear of zero"),
                                (~significant, "#b7dfb7", "gain within the sampling noise (interval holds zero)")):
        if mask.any():
            ax.barh(y[mask], gain[mask], color=colour, label=label)
    finite = np.isfinite(low) & np.isfinite(high)
    ax.errorbar(gain[finite], y[finite], xerr=[gain[finite] - low[finite], high[finite] - gain[finite]], fmt="none",
                ecolor="k", elinewidth=1, capsize=3, label="95 % interval (paired samples)")
    ax.axvline(0, color="k", lw=0.8)
    ax.set_yticks(y)
    ax.set_yticklabels([quantity_words(r["quantity"], r["unit"]) for r in rows], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("yield gained by halving the tolerance [percentage points]")
    ax.set_title(f"{design.name} (optimised): which tolerance limits the yield")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, fontsize=8, frameon=False)  # below: covers nothing
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_workspaces(before, after, targets, path) -> Path:
    """Tip positions of random joint values inside the limits, before and after, with the targets (x-z view)."""
    from ..analysis.workspace import sample_workspace
    from .figures import save_figure, plt

    samples = [sample_workspace(design, 1500, "transmission", seed=0) for design in (before, after)]
    tips = np.concatenate([ws.tip_mm for ws in samples] + ([np.array([t.point_mm for t in targets])] if targets else []))
    x_span, z_span = np.ptp(tips[:, 0]) or 1.0, np.ptp(tips[:, 2]) or 1.0
    # equal axes: the panels as tall as the data, not a fixed height with empty bands
    fig, axes = plt.subplots(1, 2, figsize=(10.0, min(8.0, 1.6 + 4.4 * z_span / x_span)), sharex=True, sharey=True)
    for ax, design, name, ws in ((axes[0], before, "start", samples[0]), (axes[1], after, "optimised", samples[1])):
        ax.scatter(ws.tip_mm[:, 0], ws.tip_mm[:, 2], s=2, alpha=0.4, color="tab:blue", label="tip at random joint values")
        if targets:
            ax.scatter([t.point_mm[0] for t in targets], [t.point_mm[2] for t in targets], marker="x", s=40,
                       color="tab:red", label="targets")
        ax.set_title(f"{name}: {design.name}")
        ax.set_xlabel("x [mm]")
        ax.set_aspect("equal", adjustable="box")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("z [mm]")
    handles, labels = axes[0].get_legend_handles_labels()
    legend = fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=8, frameon=False)
    for handle in legend.legend_handles:
        handle.set_sizes([20])  # the tips' dots readable, the targets' crosses as drawn
        handle.set_alpha(1.0)
    fig.suptitle("Workspace before and after (transmission model, projected on x-z)")
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    return save_figure(fig, path)


def _share(record, name) -> str:
    share = record["requirement_pass_share"].get(name)
    return "-" if share is None else f"{share:.3f}"


def write_optimize_report(design, optimised_design, result, payload, root) -> Path:
    from ..analysis.bifurcation import design_snap_map
    from .bifurcation import plot_snap_map

    folder = report_dir(root, design.name)
    history = plot_history(design, result, folder / "optimize_history.png")
    tradeoff = plot_tradeoff(design, result, folder / "optimize_tradeoff.png")
    sensitivity = plot_sensitivity(design, result, folder / "optimize_sensitivity.png")
    workspace = plot_workspaces(design, optimised_design, result.settings.targets, folder / "optimize_workspace.png")
    snap_before = snap_after = None
    if len(design.tubes) >= 2:
        snap_before = plot_snap_map(design, design_snap_map(design), folder / "optimize_snap_map_start.png", stage="start")
        snap_after = plot_snap_map(optimised_design, design_snap_map(optimised_design),
                                   folder / "optimize_snap_map_optimised.png", stage="optimised")
    start, best = payload["start"], payload["optimised"]

    def shown(record):
        if not record["feasible"]:
            return f"0 (fails: {record['reason']})"
        low, high = record["yield_ci95"]
        return f"{record['yield']:.3f} ({low:.3f}-{high:.3f})"

    sections = [
        ("Problem", (
            f"Objective: {payload['objective_meaning']}. Requirements, for every manufactured tube set (tolerance "
            f"sample, {payload['samples']} drawn with seed {payload['seed']}): {', '.join(payload['requirements'])}; "
            "the design's own values must pass every rule of `cannula check`. The search screened candidates with "
            f"{payload['screen_samples']} samples; the start and the result were evaluated with {payload['samples']}.")),
        ("Result", table(["", "start", "optimised"], [
            ["yield (95 % interval)", shown(start), shown(best)],
            *[[f"`{v['path']}`", f"{v['start']:.6g}", f"{v['optimised']:.6g}"] for v in payload["variables"]],
            *[[f"passes {name}", _share(start, name), _share(best, name)] for name in best["requirement_pass_share"]],
            ["largest share of recoverable strain", f"{start['cost'].get('strain', float('nan')):.3f}", f"{best['cost'].get('strain', float('nan')):.3f}"],
            ["sum of tube lengths [mm]", f"{start['cost'].get('length_mm', float('nan')):.1f}", f"{best['cost'].get('length_mm', float('nan')):.1f}"],
        ]) + ("" if payload["improved"] else "\n\nNo candidate beat the start on the full sample: the start is kept.")),
        ("Search", f"![yield of each candidate]({history.name})\n\n![yield against cost]({tradeoff.name})"),
    ]
    if sensitivity is not None:
        rows = [[r["quantity"], f"{r['yield']:.3f}", f"{100 * r['gain']:+.1f}",
                 f"{100 * r['gain_ci95'][0]:+.1f} to {100 * r['gain_ci95'][1]:+.1f}", "yes" if r["significant"] else "no"]
                for r in result.sensitivity[:10]]
        sections.append(("What to ask the vendor to tighten", (
            "The optimised design's yield with one tolerance halved at a time (the same samples otherwise):\n\n"
            + table(["tolerance", "yield", "gain [points]", "95 % interval [points]", "significant"], rows) + f"\n\n![sensitivity]({sensitivity.name})")))
    sections.append(("Workspace before and after", f"![workspaces]({workspace.name})"))
    if snap_before is not None:
        sections.append(("Snap maps before and after",
                         f"Start:\n\n![snap map, start]({snap_before.name})\n\nOptimised:\n\n![snap map, optimised]({snap_after.name})"))
    return write_report(folder / "optimize.md", f"Robust design optimisation: {design.name}", sections)
