"""Matplotlib figures. Each function takes results and a path, writes a PNG, returns the path."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402
from matplotlib.transforms import Bbox  # noqa: E402

from .drawing import JOINT_COLUMNS, TUBE_COLOURS, merged_shapes  # noqa: E402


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


SHAPE_PANEL_IN = 5.0  # height of the side views' axes [in]; their widths and the 3-D panel follow from it
SHAPE_GAP_IN = 0.75  # between panels: room for a side view's tick labels and axis label [in]


def plot_shapes(shapes, tube_names, title: str, path) -> Path:
    """3-D view and two projections of one or more backbones, all to scale; each tube's extent drawn.

    ``shapes`` is a list of ``ShownShape`` (or (label, Shape) pairs). One configuration is drawn a colour per
    tube; several a colour per configuration, the tubes told apart by their outlined widths, each named in a
    legend of its own with its joint values."""
    from matplotlib import patheffects

    shapes = merged_shapes(shapes)
    several = len(shapes) > 1
    named = len(shapes) <= MAX_NAMED_SHAPES
    n = len(tube_names)
    widths = tube_widths(n)
    colours = configuration_colours(len(shapes))
    # each side view as wide as its data at the scale of z (at least a sixth of z's, room for its ticks), so that
    # neither the panel nor its axis is left empty
    all_p = np.concatenate([s.shape.p for s in shapes])
    low, high = all_p.min(axis=0), all_p.max(axis=0)
    pad = 0.05 * max(high[2] - low[2], 1.0)  # room for the tubes' widths and the markers at the ends
    z_span = high[2] - low[2] + 2 * pad
    side_span = [max(high[k] - low[k] + 2 * pad, z_span / 6) for k in (0, 1)]
    fig = plt.figure()
    ax3 = fig.add_axes((0.0, 0.0, 0.5, 0.5), projection="3d")  # placed by _lay_out_shape_panels
    ax_xz = fig.add_axes((0.5, 0.0, 0.2, 0.5))
    ax_yz = fig.add_axes((0.75, 0.0, 0.2, 0.5))
    for c, shown in enumerate(shapes):
        shape = shown.shape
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
                    label="tip" if c == 0 and ax is ax_xz else None)
    key, key_names = ax_xz.get_legend_handles_labels()
    configurations, configuration_names, heading = [], [], None
    if several:  # the key: which width is which tube; a legend of its own: which colour which configuration
        for i in range(n):
            key.append(plt.Line2D([], [], color="0.6", lw=widths[i], solid_capstyle="butt"))
            key_names.append(f"tube {i + 1} ({tube_names[i]})" + (", widest" if i == 0 else ", narrowest" if i == n - 1 else ""))
        if named:
            tabled = all(s.joints for s in shapes)
            heading = f"configuration: {JOINT_COLUMNS}" if tabled else "configuration"
            configurations = [plt.Line2D([], [], color=colours[c], lw=4) for c in range(len(shapes))]
            configuration_names = [f"{s.label}: {s.joint_columns}" if tabled else s.described for s in shapes]
        else:
            title += f" ({len(shapes)} configurations, coloured in the order given)"
    # the 3-D box to scale, each axis as long as its data (at least 0.4 of the longest, so that it reads as 3-D)
    spans = np.ptp(all_p, axis=0) + 2 * pad
    spans = np.maximum(spans, 0.4 * spans.max())
    centre = 0.5 * (high + low)
    for setter, k in ((ax3.set_xlim, 0), (ax3.set_ylim, 1), (ax3.set_zlim, 2)):
        setter(centre[k] - spans[k] / 2, centre[k] + spans[k] / 2)
    ax3.set_box_aspect(spans)
    for axis, span in zip((ax3.xaxis, ax3.yaxis, ax3.zaxis), spans):  # fewer ticks on a shorter axis: none crowd
        axis.set_major_locator(MaxNLocator(max(3, int(round(8 * span / spans.max())))))
    ax3.set_xlabel("x [mm]")
    ax3.set_ylabel("y [mm]")
    ax3.set_zlabel("z [mm]", labelpad=6)
    ax3.set_title("3-D shape (base frame, to scale)")
    for k, (ax, xl, name) in enumerate(((ax_xz, "x [mm]", "side view, x-z"), (ax_yz, "y [mm]", "side view, y-z"))):
        ax.set_xlabel(xl)
        ax.set_ylabel("z [mm]")
        ax.set_xlim(centre[k] - side_span[k] / 2, centre[k] + side_span[k] / 2)
        ax.set_ylim(low[2] - pad, high[2] + pad)
        ax.set_aspect("equal", adjustable="box")
        ax.grid(True, alpha=0.3)
        ax.set_title(name)
    _lay_out_shape_panels(fig, ax3, (ax_xz, ax_yz), [SHAPE_PANEL_IN * w / z_span for w in side_span],
                          right=1.3 if several and not named else 0.3)
    if several and not named:  # a colour bar right of the side views for the order of many configurations
        box = ax_yz.get_position()
        cax = fig.add_axes((box.x1 + 0.2 / fig.get_figwidth(), box.y0, 0.15 / fig.get_figwidth(), box.height))
        fig.colorbar(plt.cm.ScalarMappable(cmap="viridis", norm=plt.Normalize(1, len(shapes))), cax=cax,
                     label="configuration (order given)")
    # the legends below the panels, so that they cover no tube: the key, then the configurations
    below = min(ax.get_tightbbox().y0 for ax in fig.axes) / fig.dpi - 0.1  # [in] from the figure's bottom
    legends = [fig.legend(key, key_names, loc="upper left", fontsize=7, frameon=False, bbox_to_anchor=(0.2, below),
                          bbox_transform=fig.dpi_scale_trans)]
    _thin_legend_lines(legends[0])
    if configurations:
        fig.canvas.draw()
        right = legends[0].get_window_extent().x1 / fig.dpi + 0.3
        longest = max(len(name) for name in configuration_names)
        columns = int(max(1, min(3, (fig.get_figwidth() - right) // (0.065 * longest + 0.5))))
        legends.append(fig.legend(configurations, configuration_names, title=heading, title_fontsize=7, fontsize=7,
                                  frameon=False, ncol=columns, loc="upper left", alignment="left",
                                  bbox_to_anchor=(right, below), bbox_transform=fig.dpi_scale_trans))
    fig.canvas.draw()
    _grow_bottom(fig, 0.1 - min(legend.get_window_extent().y0 for legend in legends) / fig.dpi)
    fig.suptitle(title)
    return save_figure(fig, path)


def _thin_legend_lines(legend) -> None:
    """A thick tube's sample would cover its label; halved, the widths still rank."""
    for line in legend.get_lines():
        line.set_linewidth(max(0.5 * line.get_linewidth(), 1.5))


def _grow_bottom(fig, inches: float) -> None:
    """Room of ``inches`` added under a figure laid out in inches: its axes and the legends anchored in inches
    (``fig.dpi_scale_trans``) stay where they are over what is added."""
    if inches <= 0:
        return
    width, height = fig.get_size_inches()
    boxes = [(ax, ax.get_position()) for ax in fig.axes]
    fig.set_size_inches(width, height + inches)
    for ax, box in boxes:
        ax.set_position((box.x0, (box.y0 * height + inches) / (height + inches), box.width, box.height * height / (height + inches)))
    for legend in fig.legends:
        anchor = legend.get_bbox_to_anchor().transformed(fig.dpi_scale_trans.inverted())
        legend.set_bbox_to_anchor((anchor.x0, anchor.y0 + inches), transform=fig.dpi_scale_trans)


def _lay_out_shape_panels(fig, ax3, sides, side_widths_in: list[float], right: float) -> None:
    """The 3-D panel drawn as tall as the side views and the side views right beside what it draws: an Axes3D
    draws its box inside its square, so the square is scaled and moved until the box, with its ticks and labels,
    is where the panels need it (sizes in inches, the figure as large as they make it)."""
    height, gap, left, top, bottom = SHAPE_PANEL_IN, SHAPE_GAP_IN, 0.2, 0.8, 0.7
    below = 0.55  # the side views' x tick labels and axis label [in]
    fig.set_size_inches(30.0, 12.0)  # room to draw the 3-D panel at any size while it is measured
    size = 1.2 * height

    def drawn() -> tuple[float, float, float, float]:
        """What the 3-D panel draws (its panes, axes, ticks and labels), as x0, y0, width, height from its square's
        corner [in]."""
        fig.canvas.draw()
        box = Bbox.union([part.get_window_extent() if part is axis.pane else part.get_tightbbox()
                          for axis in (ax3.xaxis, ax3.yaxis, ax3.zaxis) for part in (axis, axis.pane)])
        corner = ax3.get_position().transformed(fig.transFigure)
        return ((box.x0 - corner.x0) / fig.dpi, (box.y0 - corner.y0) / fig.dpi, box.width / fig.dpi,
                box.height / fig.dpi)

    def place(ax, x, y, w, h, width, total_height):
        ax.set_position((x / width, y / total_height, w / width, h / total_height))

    place(ax3, 0.0, 0.0, size, size, 30.0, 12.0)
    size *= (height + below) / drawn()[3]  # from the side views' x axis labels to their frames' top
    place(ax3, 0.0, 0.0, size, size, 30.0, 12.0)
    x0, y0, w3, h3 = drawn()
    width = left + w3 + sum(gap + w for w in side_widths_in) + right
    total = bottom + height + top
    fig.set_size_inches(width, total)
    place(ax3, left - x0, bottom - below - y0, size, size, width, total)
    ax3.title.set_y((y0 + h3 + 0.1) / size)  # over what it draws, as high as the side views' titles
    x = left + w3
    for ax, w in zip(sides, side_widths_in):
        x += gap
        place(ax, x, bottom, w, height, width, total)
        x += w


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
