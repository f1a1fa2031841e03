"""Matplotlib figures. Each function takes results and a path, writes a PNG, returns the path."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .drawing import TUBE_COLOURS, merged_shapes  # noqa: E402


def save_figure(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return path


def plain_log_axis(axis) -> None:
    """A log axis's tick labels as plain numbers (0.6, not 6x10^-1), on the ticks matplotlib would label."""
    from matplotlib.ticker import LogFormatter

    class PlainLogFormatter(LogFormatter):
        def _num_to_string(self, x, vmin, vmax):
            return f"{x:g}"

    axis.set_major_formatter(PlainLogFormatter())
    axis.set_minor_formatter(PlainLogFormatter(labelOnlyBase=False, minor_thresholds=(1, 0.4)))


MAX_LABELLED_CONFIGURATIONS = 40  # configurations named one by one on an axis; beyond, every k-th


MAX_NAMED_SHAPES = 20  # configurations a shape plot names one by one in its legend, each in a colour of its own


def configuration_colours(count: int):
    """One colour per configuration: categorical up to ``MAX_NAMED_SHAPES`` (tab20's dark shades first, so
    neighbours differ), a sequential map beyond (with a colour bar)."""
    if count <= 10:
        return [plt.get_cmap("tab10")(k) for k in range(count)]
    if count <= MAX_NAMED_SHAPES:
        return [plt.get_cmap("tab20")(k) for k in list(range(0, 20, 2)) + list(range(1, 20, 2))][:count]
    return [plt.get_cmap("viridis")(k / (count - 1)) for k in range(count)]


def tube_widths(n: int) -> list[float]:
    """Line width [pt] of each tube, outermost widest, so that every tube shows on both sides of the one inside."""
    return [3.0 + 8.0 * (n - i) / n for i in range(n)]


def plot_shapes(shapes, tube_names, title: str, path) -> Path:
    """3-D view and two projections of one or more backbones; each tube's extent drawn.

    ``shapes`` is a list of (label, Shape). One configuration is drawn a colour per tube; several a colour per
    configuration, the tubes told apart by their outlined widths, each named in the legend."""
    from matplotlib import patheffects

    shapes = merged_shapes(shapes)
    several = len(shapes) > 1
    named = len(shapes) <= MAX_NAMED_SHAPES
    n = len(tube_names)
    widths = tube_widths(n)
    colours = configuration_colours(len(shapes))
    # each side view as wide as its data at the scale of z (at least a sixth of z's, room for its ticks), so that
    # neither the panel nor its axis is left empty; the figure as wide as the panels then need
    all_p = np.concatenate([s.p for _, s in shapes])
    low, high = all_p.min(axis=0), all_p.max(axis=0)
    pad = 0.05 * max(high[2] - low[2], 1.0)  # room for the tubes' widths and the markers at the ends
    z_span = high[2] - low[2] + 2 * pad
    side_span = [max(high[k] - low[k] + 2 * pad, z_span / 6) for k in (0, 1)]
    ratios = [1.4, side_span[0] / z_span, side_span[1] / z_span]
    fig = plt.figure(figsize=(min(18.0, max(11.0, 2.0 + 5.0 * sum(ratios))), 6.8))
    grid = fig.add_gridspec(1, 3, width_ratios=ratios, wspace=0.3, left=0.02, right=0.98)
    ax3 = fig.add_subplot(grid[0], projection="3d")
    ax_xz = fig.add_subplot(grid[1])
    ax_yz = fig.add_subplot(grid[2])
    for c, (label, shape) in enumerate(shapes):
        for i in range(n):  # outer tubes first and widest, each outlined, so every inner tube shows where it emerges
            p = shape.p[shape.s <= shape.end_s[i] + 1e-9]
            colour = colours[c] if several else TUBE_COLOURS[i % len(TUBE_COLOURS)]
            outline = [patheffects.Stroke(linewidth=widths[i] + 1.5, foreground="0.15"), patheffects.Normal()]
            tube_label = f"tube {i + 1} ({tube_names[i]})" if not several and c == 0 else None
            ax3.plot(p[:, 0], p[:, 1], p[:, 2], color=colour, lw=0.5 * widths[i], zorder=2 + i)
            for ax, (a, b) in ((ax_xz, (0, 2)), (ax_yz, (1, 2))):
                ax.plot(p[:, a], p[:, b], color=colour, lw=widths[i], solid_capstyle="butt", path_effects=outline,
                        zorder=2 + i + c * n, label=tube_label if ax is ax_xz else None)
        end_colour = [TUBE_COLOURS[i % len(TUBE_COLOURS)] for i in range(n)] if not several else [colours[c]] * n
        for i in range(n - 1):  # the innermost tube's end is the tip
            end = shape.ends[i]
            end_label = (f"distal end of tube {i + 1}" if not several else "distal end of a tube") \
                if c == 0 and (not several or i == 0) else None
            for ax, (a, b) in ((ax_xz, (0, 2)), (ax_yz, (1, 2))):
                ax.plot(end[a], end[b], "o", mfc="white", mec=end_colour[i], mew=2, ms=7, zorder=100,
                        label=end_label if ax is ax_xz else None)
        tip = shape.T_tip[:3, 3]
        tip_colour = colours[c] if several else "k"
        ax3.scatter(*tip, color=tip_colour, edgecolor="k", marker="o", s=30)
        for ax, (a, b) in ((ax_xz, (0, 2)), (ax_yz, (1, 2))):
            ax.plot(tip[a], tip[b], "o", mfc=tip_colour, mec="k", ms=6, zorder=101,
                    label=("tip" if several else f"tip at {label}") if c == 0 and ax is ax_xz else None)
    legend_axes = ax_xz
    if several:  # the key: which colour is which configuration, which width which tube
        for i in range(n):
            ax_xz.plot([], [], color="0.6", lw=widths[i], solid_capstyle="butt", label=f"tube {i + 1} ({tube_names[i]})"
                       + (", widest" if i == 0 else ", narrowest" if i == n - 1 else ""))
        if named:
            for c, (label, _) in enumerate(shapes):
                ax_xz.plot([], [], color=colours[c], lw=4, label=label)
        else:
            mappable = plt.cm.ScalarMappable(cmap="viridis", norm=plt.Normalize(1, len(shapes)))
            fig.colorbar(mappable, ax=ax_yz, fraction=0.05, label="configuration (order given)")
            title += f" ({len(shapes)} configurations, coloured in the order given)"
    span = max(np.ptp(all_p, axis=0).max(), 1.0)
    centre = 0.5 * (high + low)
    for setter, k in ((ax3.set_xlim, 0), (ax3.set_ylim, 1), (ax3.set_zlim, 2)):
        setter(centre[k] - span / 2, centre[k] + span / 2)
    ax3.set_xlabel("x [mm]")
    ax3.set_ylabel("y [mm]")
    ax3.set_zlabel("z [mm]", labelpad=2)
    ax3.set_box_aspect(None, zoom=1.0)
    ax3.set_title("3-D shape (base frame)")
    for k, (ax, xl, name) in enumerate(((ax_xz, "x [mm]", "side view, x-z"), (ax_yz, "y [mm]", "side view, y-z"))):
        ax.set_xlabel(xl)
        ax.set_ylabel("z [mm]")
        ax.set_xlim(centre[k] - side_span[k] / 2, centre[k] + side_span[k] / 2)
        ax.set_ylim(low[2] - pad, high[2] + pad)
        ax.set_aspect("equal", adjustable="box")
        ax.grid(True, alpha=0.3)
        ax.set_title(name)
    # one legend, below the side views, so that it covers no tube
    handles, names = legend_axes.get_legend_handles_labels()
    ncol = 3 if max(len(s) for s in names) < 45 else 2
    legend = fig.legend(handles, names, loc="lower center", bbox_to_anchor=(0.5, 0.0), fontsize=7, ncol=ncol,
                        frameon=False)
    for line in legend.get_lines():  # a thick tube's sample would cover its label; halved, the widths still rank
        line.set_linewidth(max(0.5 * line.get_linewidth(), 1.5))
    fig.subplots_adjust(bottom=0.1 + 0.03 * int(np.ceil(len(names) / ncol)))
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
    bars.set_title("per model" + ("\n(one model: give more designs or effects\nto see the error fall)" if K == 1 else ""),
                   fontsize=9)
    bars.grid(True, axis="y", alpha=0.3)
    order = np.argsort(np.asarray(per_configuration_mm)[0])[::-1]  # the first model's worst configuration first
    for k in range(K):
        lines.plot(np.arange(len(order)), np.asarray(per_configuration_mm)[k][order], "o-", ms=3, lw=1,
                   color=TUBE_COLOURS[k % len(TUBE_COLOURS)], label=labels[k])
    lines.set_yscale("log")
    plain_log_axis(lines.yaxis)
    every = int(np.ceil(len(order) / MAX_LABELLED_CONFIGURATIONS))
    lines.set_xticks(np.arange(0, len(order), every))
    lines.set_xticklabels([configuration_labels[k] for k in order[::every]], rotation=90, fontsize=6)
    lines.set_xlabel(f"configuration ({len(order)}, worst for '{labels[0]}' first"
                     + (f", every {every}th named" if every > 1 else "") + ")")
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
