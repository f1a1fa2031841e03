"""Every report's figures, checked for what a test can see: legends that cover nothing, labelled axes, a title,
a sane size (the figures are also looked at by eye)."""

import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.collections import PathCollection
from matplotlib.figure import Figure
from typer.testing import CliRunner

from cannula_cli.cli.app import app
from tests.conftest import DESIGNS, ROOT

MAX_PIXELS = 3000  # at the reports' 130 dpi
EXAMPLES = ROOT / "examples"


def _data_points(ax: Axes) -> np.ndarray:
    """Display coordinates (P, 2) of the points and line vertices drawn in ``ax``."""
    points = []
    for line in ax.get_lines():
        if line.get_visible() and line.get_transform() == ax.transData:
            xy = np.column_stack(line.get_data(orig=False)).astype(float)
            if xy.size:
                points.append(ax.transData.transform(xy[np.all(np.isfinite(xy), axis=1)]))
    for collection in ax.collections:
        if isinstance(collection, PathCollection) and collection.get_visible():
            offsets = np.asarray(collection.get_offsets(), dtype=float)
            if offsets.size:
                points.append(collection.get_offset_transform().transform(offsets[np.all(np.isfinite(offsets), axis=1)]))
    return np.vstack(points) if points else np.zeros((0, 2))


def figure_problems(fig: Figure) -> list[str]:
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    problems = []
    width, height = fig.get_size_inches() * 130
    if width > MAX_PIXELS or height > MAX_PIXELS:
        problems.append(f"{width:.0f} x {height:.0f} px")
    axes = [ax for ax in fig.axes if ax.get_visible() and ax.name != "3d" and ax.get_label() != "<colorbar>"]
    if not fig.get_suptitle() and not any(ax.get_title() for ax in axes):
        problems.append("no title")
    for ax in axes:
        for which, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
            # a label, words on the ticks (categories, such as tolerances or models), or the label of an axis it
            # shares; an axis with no tick labels shows no scale to name
            ticks = [t.get_text() for t in axis.get_ticklabels() if t.get_text()]
            named = bool(axis.get_label_text()) or not ticks or any(any(c.isalpha() for c in t) for t in ticks)
            shared = ax.get_shared_x_axes() if which == "x" else ax.get_shared_y_axes()
            named = named or any(shared.joined(ax, other) and (other.get_xlabel() if which == "x" else other.get_ylabel())
                                 for other in axes if other is not ax)
            if not named:
                problems.append(f"axes {ax.get_title()!r}: its {which} axis has no label")
        legend = ax.get_legend()
        if legend is not None:
            box = legend.get_window_extent(renderer)
            inside = _data_points(ax)
            inside = inside[(inside[:, 0] > box.x0) & (inside[:, 0] < box.x1) & (inside[:, 1] > box.y0) & (inside[:, 1] < box.y1)]
            if len(inside):
                problems.append(f"axes {ax.get_title()!r}: the legend covers {len(inside)} data points")
    for legend in fig.legends:
        box = legend.get_window_extent(renderer)
        for ax in axes:
            if box.overlaps(ax.get_window_extent(renderer)):
                problems.append(f"a figure legend overlaps axes {ax.get_title()!r}")
    return problems


COMMANDS = [
    ("fk", DESIGNS / "webster2008.toml", "--alpha", "0,200", "--report"),
    ("bifurcation", DESIGNS / "webster2008.toml", "--sweep", "--report"),
    ("tolerance", DESIGNS / "webster2008.toml", "--report"),
    ("calibrate", DESIGNS / "webster2008.toml", EXAMPLES / "webster2008_measured.csv", "--model", "rigid,transmission", "--report"),
    ("compare", EXAMPLES / "webster2008_measured.csv", DESIGNS / "webster2008.toml", "--report"),
]


SLOW_COMMANDS = [
    ("diagnose", DESIGNS / "webster2008.toml", EXAMPLES / "webster2008_measured.csv", "--report"),
    ("optimize", EXAMPLES / "snapping_prototype.toml", "--samples", "300", "--report"),
    ("review", DESIGNS / "webster2008.toml", DESIGNS / "three_tube.toml"),
]


@pytest.mark.slow  # every command that writes figures, each run once: about a minute
@pytest.mark.parametrize("command", COMMANDS + SLOW_COMMANDS, ids=[c[0] for c in COMMANDS + SLOW_COMMANDS])
def test_every_figure_of_a_report_keeps_its_legend_off_the_data_and_its_axes_labelled(command, tmp_path, monkeypatch):
    checked, problems = [], []
    original = Figure.savefig

    def checked_savefig(fig, path, *args, **kwargs):
        checked.append(str(path))
        problems.extend(f"{path}: {p}" for p in figure_problems(fig))
        return original(fig, path, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", checked_savefig)
    extra = ["-o", str(tmp_path / "optimised.toml")] if command[0] == "optimize" else []
    if command[0] == "optimize":  # the optimised design names the targets beside it: work in a copy
        import shutil

        shutil.copytree(EXAMPLES, tmp_path / "examples")
        command = (command[0], tmp_path / "examples" / command[1].name) + command[2:]
    result = CliRunner().invoke(app, [str(a) for a in command] + extra + ["--reports-dir", str(tmp_path), "--quiet"])
    assert result.exit_code in ((0, 1) if command[0] == "optimize" else (0,)), result.output
    assert checked, "the report drew no figure"
    assert not problems, problems


def test_the_check_sees_a_legend_over_the_data_and_an_unlabelled_axis():
    """The checks themselves: a legend placed over the points and a missing axis label are reported; the same
    figure with its legend below the axes and both labels passes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.linspace(0.0, 1.0, 50)
    fig, ax = plt.subplots()
    ax.plot(x, x, "o", label="points")
    ax.set_title("a figure")
    ax.set_xlabel("x [mm]")
    ax.legend(loc="center")
    found = figure_problems(fig)
    assert any("legend covers" in p for p in found) and any("y axis has no label" in p for p in found)
    ax.get_legend().remove()
    ax.set_ylabel("y [mm]")
    fig.legend(loc="lower center")
    fig.subplots_adjust(bottom=0.25)
    assert figure_problems(fig) == []
    plt.close(fig)
