"""Matplotlib figures. Each function takes results and a path, writes a PNG, returns the path."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

TUBE_COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"]


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_shapes(shapes, tube_names, title: str, path) -> Path:
    """3-D view and two projections of one or more backbones; each tube's extent drawn.

    ``shapes`` is a list of (label, Shape).
    """
    fig = plt.figure(figsize=(15, 6.6))
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    ax_xz = fig.add_subplot(1, 3, 2)
    ax_yz = fig.add_subplot(1, 3, 3)
    n = len(tube_names)
    styles = ["-", "--", ":", "-."]
    for c, (label, shape) in enumerate(shapes):
        # outer tubes first and thickest, so every inner tube shows where it emerges
        for i in range(n):
            mask = shape.s <= shape.end_s[i] + 1e-9
            p = shape.p[mask]
            width = 1.5 + 2.5 * (n - i)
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
        ax3.scatter(*tip, color="k", marker=marker, s=30, label=f"tip: {label}")
        ax_xz.plot(tip[0], tip[2], "k" + marker, ms=5, label=f"tip: {label}")
        ax_yz.plot(tip[1], tip[2], "k" + marker, ms=5)
    if len(shapes) > 1:  # which line style is which configuration
        for c, (label, _) in enumerate(shapes):
            ax_xz.plot([], [], color="0.3", lw=2, ls=styles[c % len(styles)], label=f"configuration: {label}")
    all_p = np.concatenate([s.p for _, s in shapes])
    span = max(np.ptp(all_p, axis=0).max(), 1.0)
    centre = 0.5 * (all_p.max(axis=0) + all_p.min(axis=0))
    for setter, k in ((ax3.set_xlim, 0), (ax3.set_ylim, 1), (ax3.set_zlim, 2)):
        setter(centre[k] - span / 2, centre[k] + span / 2)
    ax3.set_xlabel("x [mm]")
    ax3.set_ylabel("y [mm]")
    ax3.set_zlabel("z [mm]")
    ax3.set_title("3-D shape (base frame)")
    ax3.legend(loc="upper left", fontsize=7, bbox_to_anchor=(-0.15, 1.0))
    for ax, xl, name in ((ax_xz, "x [mm]", "side view, x-z"), (ax_yz, "y [mm]", "side view, y-z")):
        ax.set_xlabel(xl)
        ax.set_ylabel("z [mm]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.set_title(name)
    # below the side views, so that it covers no tube
    ax_xz.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), fontsize=7, ncol=4, frameon=False)
    fig.subplots_adjust(wspace=0.35, bottom=0.33)
    fig.suptitle(title)
    return _save(fig, path)
