"""Matplotlib figures. Each function takes results and a path, writes a PNG, returns the path."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

TUBE_COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
                "#17becf"]  # one for each of the ten tubes a design may have


def save_figure(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return path


MAX_NAMED_SHAPES = 4  # configurations a shape plot names one by one in its legend


def merged_shapes(shapes):
    """(label, Shape) pairs with configurations of the same shape merged into one, under every name they have
    ("home = full_overlap")."""
    merged: list[tuple[str, object]] = []
    for label, shape in shapes:
        same = next((k for k, (_, other) in enumerate(merged) if other.p.shape == shape.p.shape
                     and np.allclose(other.p, shape.p, atol=1e-6)), None)
        if same is None:
            merged.append((label, shape))
        else:
            merged[same] = (f"{merged[same][0]} = {label}", merged[same][1])
    return merged


def plot_shapes(shapes, tube_names, title: str, path) -> Path:
    """3-D view and two projections of one or more backbones; each tube's extent drawn.

    ``shapes`` is a list of (label, Shape).
    """
    shapes = merged_shapes(shapes)
    few = len(shapes) <= MAX_NAMED_SHAPES  # more would fill the figure with legend: the title says how many
    if not few:
        title += f" ({len(shapes)} configurations, each tip marked)"
    fig = plt.figure(figsize=(16, 6.8))
    grid = fig.add_gridspec(1, 3, width_ratios=[1.25, 1.0, 1.0], wspace=0.45)
    ax3 = fig.add_subplot(grid[0], projection="3d")
    ax_xz = fig.add_subplot(grid[1])
    ax_yz = fig.add_subplot(grid[2])
    n = len(tube_names)
    styles = ["-", "--", ":", "-."]
    for c, (label, shape) in enumerate(shapes):
        # outer tubes first and thickest, so every inner tube shows where it emerges
        for i in range(n):
            mask = shape.s <= shape.end_s[i] + 1e-9
            p = shape.p[mask]
            width = 1.5 + 2.5 * (n - i) * min(1.0, 5.0 / n)  # outer tubes drawn thicker, the outermost at most 14 pt
            colour = TUBE_COLOURS[i % len(TUBE_COLOURS)]
            tube_label = f"tube {i + 1} ({tube_names[i]})" if c == 0 else None
            ls = styles[c % len(styles)]
            ax3.plot(p[:, 0], p[:, 1], p[:, 2], color=colour, lw=width, ls=ls, label=tube_label, zorder=2 + i)
            ax_xz.plot(p[:, 0], p[:, 2], color=colour, lw=width, ls=ls, zorder=2 + i, label=tube_label)
            ax_yz.plot(p[:, 1], p[:, 2], color=colour, lw=width, ls=ls, zorder=2 + i)
            end = shape.ends[i]
            end_label = f"distal end of tube {i + 1}" if c == 0 else None
            ax_xz.plot(end[0], end[2], "|", color=colour, ms=12, mew=2, zorder=10, label=end_label)
            ax_yz.plot(end[1], end[2], "|", color=colour, ms=12, mew=2, zorder=10)
        tip = shape.T_tip[:3, 3]
        marker = "o^sDvP*X"[c % 8]
        ax3.scatter(*tip, color="k", marker=marker, s=30)
        ax_xz.plot(tip[0], tip[2], "k" + marker, ms=5, label=f"tip at {label}" if few else None)
        ax_yz.plot(tip[1], tip[2], "k" + marker, ms=5)
    if 1 < len(shapes) and few:  # which line style is which configuration
        for c, (label, _) in enumerate(shapes):
            ax_xz.plot([], [], color="0.3", lw=2, ls=styles[c % len(styles)], label=f"configuration: {label}")
    all_p = np.concatenate([s.p for _, s in shapes])
    span = max(np.ptp(all_p, axis=0).max(), 1.0)
    centre = 0.5 * (all_p.max(axis=0) + all_p.min(axis=0))
    for setter, k in ((ax3.set_xlim, 0), (ax3.set_ylim, 1), (ax3.set_zlim, 2)):
        setter(centre[k] - span / 2, centre[k] + span / 2)
    ax3.set_xlabel("x [mm]")
    ax3.set_ylabel("y [mm]")
    ax3.set_zlabel("z [mm]", labelpad=2)
    ax3.set_box_aspect(None, zoom=0.85)  # room for the z label beside the next panel
    ax3.set_title("3-D shape (base frame)")
    for ax, xl, name in ((ax_xz, "x [mm]", "side view, x-z"), (ax_yz, "y [mm]", "side view, y-z")):
        ax.set_xlabel(xl)
        ax.set_ylabel("z [mm]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.set_title(name)
    # one legend, below the side views, so that it covers no tube
    handles, names = ax_xz.get_legend_handles_labels()
    legend = fig.legend(handles, names, loc="lower center", bbox_to_anchor=(0.6, 0.0), fontsize=7, ncol=3, frameon=False)
    for line in legend.get_lines():  # a thick tube's sample would cover its label
        line.set_linewidth(min(line.get_linewidth(), 4.0))
    fig.subplots_adjust(bottom=0.1 + 0.035 * int(np.ceil(len(names) / 3)))
    fig.suptitle(title)
    return save_figure(fig, path)


def plot_error_falling(title: str, labels: list[str], train_mm, heldout_mm, per_configuration_mm, configuration_labels,
                       noise_rms_mm: float | None, noise_words: str, path) -> Path:
    """The loop's figure: each model's training and held-out RMS error [mm] side by side (left), and each
    model's held-out error at every configuration (right, log scale), with the noise level on both.

    ``labels`` (K,) name the models in order (the design, each effect added, a saved design);
    ``per_configuration_mm`` (K, C) their held-out RMS error per configuration."""
    K = len(labels)
    fig, (bars, lines) = plt.subplots(1, 2, figsize=(6.0 + 1.3 * K, 4.6), layout="constrained",
                                      gridspec_kw={"width_ratios": [1.0 + 0.35 * K, 2.6]})
    x = np.arange(K)
    bars.bar(x - 0.2, train_mm, 0.4, color="#9ecae1", label="training (all points)")
    bars.bar(x + 0.2, heldout_mm, 0.4, color="#1f77b4", label="held-out (cross-validation)")
    bars.set_xticks(x)
    bars.set_xticklabels(labels, rotation=20, ha="right", fontsize=8)
    bars.set_ylabel("RMS point error [mm]")
    bars.set_title("per model", fontsize=9)
    bars.grid(True, axis="y", alpha=0.3)
    order = np.argsort(np.asarray(per_configuration_mm)[0])[::-1]  # the first model's worst configuration first
    for k in range(K):
        lines.plot(np.arange(len(order)), np.asarray(per_configuration_mm)[k][order], "o-", ms=3, lw=1,
                   color=TUBE_COLOURS[k % len(TUBE_COLOURS)], label=labels[k])
    lines.set_yscale("log")
    lines.set_xlabel(f"configuration ({len(order)}, worst for '{labels[0]}' first)")
    lines.set_ylabel("held-out RMS error [mm] (log scale)")
    left_out = int(np.sum((~np.isfinite(np.asarray(per_configuration_mm, dtype=float))).any(axis=0)))
    lines.set_title("per configuration" + (f" ({left_out} not drawn: held out, a model predicted them on another branch)"
                                          if left_out else ""), fontsize=9)
    lines.grid(True, which="both", alpha=0.3)
    if noise_rms_mm is not None:
        for ax in (bars, lines):
            ax.axhline(noise_rms_mm, color="#d62728", ls="--", lw=1.2)
        bars.plot([], [], color="#d62728", ls="--", label=f"noise {noise_rms_mm:.2f} mm RMS ({noise_words})")
    handles, names = bars.get_legend_handles_labels()
    more, more_names = lines.get_legend_handles_labels()
    fig.legend(handles + more, names + more_names, loc="outside lower center", ncol=min(4, len(names) + len(more_names)),
               fontsize=7)
    fig.suptitle(title, fontsize=10)
    return save_figure(fig, path)
