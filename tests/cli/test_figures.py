"""Every report's figures, checked for what a test can see: legends that cover nothing, labelled axes, a title,
a sane size, axes that the data fill, titles in words, every series in the legend, panels that compare on one
scale or say they do not (the figures are also looked at by eye)."""

import re

import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection, PathCollection, PolyCollection
from matplotlib.colors import to_hex, to_rgb
from matplotlib.contour import ContourSet
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.path import Path as MplPath
from matplotlib.transforms import Bbox
from typer.testing import CliRunner

from cannula_cli.cli.app import app
from tests.conftest import DESIGNS, ROOT

MAX_PIXELS = 3000  # at the reports' 130 dpi
MAX_EMPTY_SHARE = 0.4  # of an axis's range that its data may leave empty
MAX_GAP_SHARE = 0.06  # of a figure's width that a blank band between its panels may take
SHORTEST_AXIS_PX = 150  # an axis this short is as narrow as its ticks allow: what its data leave empty is not checked
EXAMPLES = ROOT / "examples"
# a field name with its unit (beta_12_per_m, E_GPa, curvature_per_mm): a column of a file, not words for a reader
IDENTIFIER = re.compile(r"\b[A-Za-z]\w*_(per_m|per_mm|mm|deg|GPa|rad|Nmm_per_rad)\b")


def _inside(box: Bbox, xy: np.ndarray) -> int:
    """How many display points (P, 2) lie inside ``box``."""
    return int(np.sum((xy[:, 0] > box.x0) & (xy[:, 0] < box.x1) & (xy[:, 1] > box.y0) & (xy[:, 1] < box.y1)))


def _covers(box: Bbox, ax: Axes, renderer) -> int:
    """How many of the artists drawn in ``ax`` (other than legends) show inside ``box`` (display coordinates),
    within the axes: points and markers, lines crossing it (a reference line through a legend), texts, filled areas
    and contours under it."""
    box = Bbox.intersection(box, ax.get_window_extent(renderer))
    if box is None:
        return 0
    count = 0
    for line in ax.get_lines():
        if not line.get_visible() or not len(line.get_xdata(orig=False)):
            continue
        xy = line.get_transform().transform(np.column_stack(line.get_data(orig=False)).astype(float))
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        if line.get_linestyle() in ("None", "", " ") or len(xy) < 2:
            count += _inside(box, xy)
        elif MplPath(xy).intersects_bbox(box, filled=False):
            count += 1
    count += sum(1 for text in ax.texts if text.get_visible() and text.get_text()
                 and text.get_window_extent(renderer).overlaps(box))  # a marker's name, a note
    for collection in ax.collections:
        if not collection.get_visible():
            continue
        if isinstance(collection, PathCollection):
            offsets = np.asarray(collection.get_offsets(), dtype=float)
            if offsets.size:
                xy = collection.get_offset_transform().transform(offsets[np.all(np.isfinite(offsets), axis=1)])
                count += _inside(box, xy)
        else:  # filled areas, contours, error bars
            transform = collection.get_transform()
            count += sum(1 for path in collection.get_paths() if len(path.vertices)
                         and path.transformed(transform).intersects_bbox(box, filled=not isinstance(collection, LineCollection)))
    return count


def _empty_shares(ax: Axes, renderer) -> tuple[float, float]:
    """The share of the axes' width and height that the union of what is drawn in it leaves empty (0 along an axis
    shared with other panels, whose range is theirs too, and along one too short to narrow)."""
    frame = ax.get_window_extent(renderer)
    boxes = []
    for artist in ax.get_lines() + list(ax.collections) + list(ax.patches):
        if not artist.get_visible() or (isinstance(artist, Line2D) and not len(artist.get_xdata(orig=False))):
            continue
        if artist in ax.collections:  # a collection's own extent misses its offsets or paths
            extent = artist.get_datalim(ax.transData).transformed(ax.transData)
        else:
            extent = artist.get_window_extent(renderer)
        if extent.width > 0 or extent.height > 0:
            clipped = Bbox.intersection(extent, frame)
            if clipped is not None:
                boxes.append(clipped)
    if not boxes:
        return 0.0, 0.0
    drawn = Bbox.union(boxes)
    shares = []
    for shared, length, covered in ((ax.get_shared_x_axes(), frame.width, drawn.width),
                                    (ax.get_shared_y_axes(), frame.height, drawn.height)):
        alone = len(shared.get_siblings(ax)) == 1
        shares.append(1.0 - covered / length if alone and length >= SHORTEST_AXIS_PX else 0.0)
    return shares[0], shares[1]


def _style(artist) -> tuple[tuple, set] | None:
    """What tells a series apart in a legend: its shape (line style and marker, or kind) and its colours; None for
    what a legend need not name (a zero line, a colour-mapped set read off its colour bar, a contour)."""
    def rgb(colour):
        return None if colour is None or (isinstance(colour, str) and colour.lower() == "none") else \
            tuple(np.round(to_rgb(colour), 2))

    if isinstance(artist, Line2D):
        x, y = (np.asarray(v, dtype=float) for v in artist.get_data(orig=False))
        if not len(x) or (np.all(x == 0) or np.all(y == 0)) and artist.get_transform() != artist.axes.transData:
            return None  # an empty placeholder of a legend entry, or a zero line
        ls = artist.get_linestyle() if artist.get_linestyle() not in ("", " ") else "None"
        marker = artist.get_marker() if artist.get_marker() not in ("", " ", None) else "None"
        colours = set()
        if ls != "None":
            colours.add(rgb(artist.get_color()))
        if marker != "None":
            colours |= {rgb(artist.get_markerfacecolor()), rgb(artist.get_markeredgecolor())}
        return ("line", ls, marker), colours - {None}
    if isinstance(artist, ContourSet) or getattr(artist, "get_array", lambda: None)() is not None:
        return None
    if isinstance(artist, (PathCollection, PolyCollection)):
        colours = {rgb(c) for c in artist.get_facecolor()} - {None}
        return (("points",) if isinstance(artist, PathCollection) else ("area",)), colours
    return None


def _unnamed_series(fig: Figure) -> list[str]:
    """Series drawn in the 2-D axes that no legend entry explains: neither the same style, nor a marker and line
    style named in a legend with colours named in it (a colour per configuration, a marker for the tip)."""
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    has_colorbar = any(ax.get_label() == "<colorbar>" for ax in fig.axes)
    entries = [_style(h) for legend in legends for h in legend.legend_handles]
    entries = [e for e in entries if e is not None]
    patches = {tuple(np.round(to_rgb(h.get_facecolor()), 2)) for legend in legends for h in legend.legend_handles
               if isinstance(h, Patch)}
    named_shapes = {shape for shape, _ in entries}
    named_colours = set().union(*(colours for _, colours in entries)) | patches if entries or patches else set()
    texts = {t.get_text() for legend in legends for t in legend.get_texts()}
    series = []
    for ax in fig.axes:
        if ax.name == "3d" or ax.get_label() == "<colorbar>" or not ax.get_visible():
            continue
        # the parts of a container a legend names by its label (an error bar's caps and bars)
        named = {id(part) for container in ax.containers if container.get_label() in texts
                 for part in container.get_children()}
        for artist in ax.get_lines() + [c for c in ax.collections if not isinstance(c, LineCollection)]:
            if id(artist) in named:
                continue
            style = _style(artist)
            if style is None or not artist.get_visible():
                if style is None and not has_colorbar and isinstance(artist, PathCollection):
                    series.append(f"axes {ax.get_title()!r}: colour-mapped points without a colour bar")
                continue
            shape, colours = style
            if shape[0] == "area" and colours <= patches:
                continue
            if (shape, colours) in entries or (shape in named_shapes and colours <= named_colours):
                continue
            drawn = "/".join(s for s in shape[1:] if s != "None") or shape[0]
            series.append(f"axes {ax.get_title()!r}: a series drawn as {drawn!r} in "
                          f"{', '.join(sorted(to_hex(c) for c in colours))} is in no legend")
    if not legends:
        distinct = {(shape, frozenset(colours)) for ax in fig.axes if ax.name != "3d" and ax.get_label() != "<colorbar>"
                    for artist in ax.get_lines() + list(ax.collections) if (style := _style(artist)) is not None
                    for shape, colours in [style]}
        return [f"{len(distinct)} series and no legend"] if len(distinct) > 1 else []
    return sorted(set(series))


def _texts_read(fig: Figure, axes: list[Axes]) -> list[str]:
    """The titles, axis labels and tick labels a reader reads first."""
    texts = [fig.get_suptitle()]
    for ax in axes:
        texts += [ax.get_title(), ax.get_title("left"), ax.get_xlabel(), ax.get_ylabel()]
        texts += [t.get_text() for t in ax.get_xticklabels() + ax.get_yticklabels()]
    return [t for t in texts if t]


def _scale_problems(fig: Figure, axes: list[Axes]) -> list[str]:
    """Panels of one quantity against another on different scales, when no title says so; colour bars of one
    quantity on different ranges."""
    said = any("scale" in t for t in [fig.get_suptitle()] + [ax.get_title() for ax in axes])
    problems = []
    by_quantity: dict[tuple, list[Axes]] = {}
    for ax in axes:
        if ax.get_xlabel() and ax.get_ylabel():
            by_quantity.setdefault((ax.get_xlabel(), ax.get_ylabel()), []).append(ax)
    for (_, ylabel), group in by_quantity.items():
        spans = np.ptp(np.array([ax.get_ylim() for ax in group]), axis=1)
        if len(group) > 1 and not said and np.max(spans) > 1.05 * np.min(spans):
            problems.append(f"panels of {ylabel!r} on different scales, said in no title")
    colorbars: dict[str, list] = {}
    for ax in fig.axes:
        if ax.get_label() == "<colorbar>":
            label = ax.get_ylabel() or ax.get_xlabel()
            colorbars.setdefault(label, []).append(tuple(np.round(ax.get_ylim() if ax.get_ylabel() else ax.get_xlim(), 6)))
    for label, limits in colorbars.items():
        if len(set(limits)) > 1 and "scale" not in label:
            problems.append(f"{len(limits)} colour bars of {label!r} on different ranges")
    return problems


def _widest_blank_band(fig: Figure, renderer) -> float:
    """The share of the figure's width taken by its widest band of blank columns between panels (over the rows
    the panels take: a 3-D panel drawn small in its square, or side views far from it, leave one)."""
    axes = [ax for ax in fig.axes if ax.get_visible() and ax.get_label() != "<colorbar>"]
    if len(axes) < 2:
        return 0.0
    pixels = np.asarray(renderer.buffer_rgba())[..., :3].astype(float) / 255.0
    height = pixels.shape[0]
    boxes = [ax.get_window_extent(renderer) for ax in axes]
    top, bottom = max(b.y1 for b in boxes), min(b.y0 for b in boxes)
    rows = pixels[max(0, int(height - top)):int(height - bottom)]
    blank = np.all(rows > 0.97, axis=(0, 2))
    drawn = np.flatnonzero(~blank)
    if not len(drawn):
        return 0.0
    inside = blank[drawn[0]:drawn[-1] + 1]
    edges = np.flatnonzero(np.diff(np.concatenate([[0], inside.astype(int), [0]])))
    runs = edges[1::2] - edges[::2]
    return float(runs.max() / pixels.shape[1]) if len(runs) else 0.0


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
            covered = _covers(legend.get_window_extent(renderer), ax, renderer)
            if covered:
                problems.append(f"axes {ax.get_title()!r}: the legend covers {covered} of the data drawn")
        if ax.get_xscale() == "linear" and ax.get_yscale() == "linear":
            for which, share in zip("xy", _empty_shares(ax, renderer)):
                if share > MAX_EMPTY_SHARE:
                    problems.append(f"axes {ax.get_title()!r}: its data leave {100 * share:.0f} % of the {which} axis empty")
    for legend in fig.legends:
        box = legend.get_window_extent(renderer)
        for ax in axes:
            if box.overlaps(ax.get_window_extent(renderer)):
                problems.append(f"a figure legend overlaps axes {ax.get_title()!r}")
    gap = _widest_blank_band(fig, renderer)
    if gap > MAX_GAP_SHARE:
        problems.append(f"a blank band {100 * gap:.0f} % of the figure's width between its panels")
    problems += [f"an identifier where words belong: {t!r}" for t in _texts_read(fig, axes) if IDENTIFIER.search(t)]
    problems += _unnamed_series(fig)
    problems += sorted(set(_scale_problems(fig, axes)))
    return problems


COMMANDS = [
    ("fk", DESIGNS / "webster2008.toml", "--alpha", "0,200", "--report"),
    ("bifurcation", DESIGNS / "webster2008.toml", "--sweep", "--report"),
    ("tolerance", DESIGNS / "webster2008.toml", "--report"),
    ("calibrate", DESIGNS / "webster2008.toml", EXAMPLES / "webster2008_measured.csv", "--model", "rigid,transmission", "--report"),
    ("compare", EXAMPLES / "webster2008_measured.csv", DESIGNS / "webster2008.toml", "--report"),
    ("path", DESIGNS / "webster2008.toml", "--to", "30,0,40,270", "--report"),
]


SLOW_COMMANDS = [
    ("fk", DESIGNS / "three_tube.toml", "--configs", EXAMPLES / "three_tube_path.csv", "--report"),
    ("bifurcation", DESIGNS / "webster2008.toml", "--fit", ROOT / "tests" / "data" / "table1_bifurcation.csv", "--report"),
    ("diagnose", DESIGNS / "webster2008.toml", EXAMPLES / "webster2008_measured.csv", "--report"),
    ("optimize", EXAMPLES / "snapping_prototype.toml", "--samples", "300", "--report"),
    ("review", DESIGNS / "webster2008.toml", DESIGNS / "three_tube.toml"),
]


@pytest.mark.slow  # every command that writes figures, each run once: about a minute
@pytest.mark.parametrize("command", COMMANDS + SLOW_COMMANDS,
                         ids=[f"{c[0]}-{c[1].stem}-{c[2] if str(c[2]).startswith('--') else c[2].stem}"
                              for c in COMMANDS + SLOW_COMMANDS])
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


def _figure(columns: int = 1):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, columns, squeeze=False, figsize=(4.0 * columns, 3.5))
    for ax in axes[0]:
        ax.set_title("a figure")
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
    return plt, fig, list(axes[0])


def test_the_check_sees_a_line_through_a_legend_and_a_legend_over_contours():
    """A reference line crossing the legend box (none of its two vertices inside it) and a legend on a filled
    contour are reported; the legend moved below the axes passes."""
    plt, fig, (ax,) = _figure()
    x = np.linspace(0.0, 1.0, 50)
    ax.plot(x, x ** 2, "-", label="curve")
    ax.axvline(0.12, color="k", ls="--", label="a snap")
    ax.legend(loc="upper left")
    assert any("legend covers" in p for p in figure_problems(fig))
    ax.get_legend().remove()
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2)
    fig.subplots_adjust(bottom=0.3)
    assert figure_problems(fig) == []
    plt.close(fig)

    plt, fig, (ax,) = _figure()
    grid = np.linspace(-1.0, 1.0, 30)
    contours = ax.contourf(grid, grid, np.add.outer(grid ** 2, grid ** 2), levels=10)
    fig.colorbar(contours, ax=ax, label="energy [mJ]")
    ax.plot([0.0], [0.0], "r*", label="robot")
    ax.legend(loc="lower right")
    assert any("legend covers" in p for p in figure_problems(fig))
    plt.close(fig)


def test_the_check_sees_an_axis_its_data_leave_mostly_empty():
    """Data from 19 to 43 mm on an axis from 0 to 62 mm (the tip path's x axis) is reported; autoscaled, it passes."""
    plt, fig, (ax,) = _figure()
    x = np.linspace(19.0, 43.0, 40)
    ax.plot(x, np.sin(x), "-", label="tip")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2))
    fig.subplots_adjust(bottom=0.3)
    ax.set_xlim(0.0, 62.0)
    assert any("of the x axis empty" in p for p in figure_problems(fig))
    ax.autoscale()
    assert figure_problems(fig) == []
    plt.close(fig)


def test_the_check_sees_an_identifier_where_words_belong():
    """A field name with its unit as a title, axis label or tick label is reported; the words pass."""
    plt, fig, (ax,) = _figure()
    ax.barh([0, 1], [1.0, -0.5], label="change")
    ax.set_yticks([0, 1])
    ax.set_yticklabels(["tube 1 (tube) E_GPa", "tube 2 (wire) Young's modulus [GPa]"])
    ax.set_title("beta_12_per_m")
    ax.set_xlabel("change of beta_12_per_m [1/m]")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.25))
    fig.subplots_adjust(bottom=0.35, left=0.4)
    found = figure_problems(fig)
    assert sum("identifier" in p for p in found) == 3, found
    ax.set_yticklabels(["tube 1 (tube) Young's modulus [GPa]", "tube 2 (wire) Young's modulus [GPa]"])
    ax.set_title("the bifurcation parameter beta (tubes 1-2) [1/m]")
    ax.set_xlabel("change of beta (tubes 1-2) [1/m]")
    assert figure_problems(fig) == []
    plt.close(fig)


def test_the_check_sees_a_series_that_no_legend_names():
    """A dotted band drawn beside a labelled fit (the beta fit's) is reported; a colour per configuration with a
    marker for the tip, each named once in the legend, passes."""
    plt, fig, (ax,) = _figure()
    x = np.linspace(0.0, 1.0, 20)
    ax.plot(x, x, "-", color="#d62728", label="fit")
    ax.plot(x, x + 0.1, ":", color="#d62728")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2))
    fig.subplots_adjust(bottom=0.3)
    assert any("in no legend" in p for p in figure_problems(fig))
    plt.close(fig)

    plt, fig, (ax,) = _figure()
    for k, colour in enumerate(("#1f77b4", "#ff7f0e", "#2ca02c")):
        ax.plot(x, x + k, "-", color=colour, label=f"configuration {k + 1}")
        ax.plot(x[-1], x[-1] + k, "o", mfc=colour, mec="k", label="tip" if k == 0 else None)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2)
    fig.subplots_adjust(bottom=0.4)
    assert figure_problems(fig) == []
    plt.close(fig)


def test_the_check_sees_panels_that_compare_on_different_scales():
    """Two panels of one quantity on different scales, said nowhere, are reported, as are colour bars of one
    quantity on different ranges; a title that says so passes."""
    plt, fig, axes = _figure(2)
    x = np.linspace(0.0, 1.0, 20)
    for ax, size in zip(axes, (30.0, 1.5)):
        ax.plot(x, size * x, "o", label="tip")
        ax.set_title("model")
    axes[0].legend(loc="upper center", bbox_to_anchor=(0.5, -0.2))
    fig.subplots_adjust(bottom=0.3, wspace=0.4)
    assert any("on different scales" in p for p in figure_problems(fig))
    fig.suptitle("errors (each panel on its own scale)")
    assert figure_problems(fig) == []
    plt.close(fig)

    plt, fig, axes = _figure(2)
    grid = np.linspace(-1.0, 1.0, 20)
    for ax, size in zip(axes, (1.0, 3.0)):
        fig.colorbar(ax.contourf(grid, grid, size * np.add.outer(grid ** 2, grid ** 2)), ax=ax, label="energy [mJ]")
    assert any("colour bars" in p for p in figure_problems(fig))
    plt.close(fig)


def test_the_check_sees_a_blank_band_between_panels():
    """Two narrow panels to scale in cells as wide as the figure (the 3-D shape beside its side views, the tip's
    trajectory in two planes) leave a blank band between them, which is reported; set side by side, they pass."""
    plt, fig, axes = _figure(2)
    fig.set_size_inches(10.0, 4.0)
    t = np.linspace(0.0, 1.0, 20)
    for ax in axes:
        ax.plot(0.1 * t, t, "-", label="shape")
        ax.set_aspect("equal", adjustable="box")
    axes[0].legend(loc="upper center", bbox_to_anchor=(0.5, -0.2))
    fig.subplots_adjust(bottom=0.3)
    assert any("blank band" in p for p in figure_problems(fig))
    plt.close(fig)

    plt, fig, axes = _figure(2)
    fig.set_size_inches(3.0, 4.0)
    for ax in axes:
        ax.plot(0.4 * t, t, "-", label="shape")
        ax.set_aspect("equal", adjustable="box")
    axes[0].legend(loc="upper center", bbox_to_anchor=(0.5, -0.25))
    fig.subplots_adjust(bottom=0.35, wspace=0.9)
    assert not any("blank band" in p for p in figure_problems(fig)), figure_problems(fig)
    plt.close(fig)


def test_a_shape_plots_legend_says_each_configuration_and_its_joint_values_once(tmp_path, monkeypatch):
    """fk --configs with a configuration given twice (out and back): one legend entry names both, with their joint
    values once, under a title that gives the units once; every configuration drawn is in that legend."""
    configs = tmp_path / "configs.csv"
    configs.write_text("config,rho1_mm,alpha1_deg,rho2_mm,alpha2_deg\nout,30,0,40,0\nturned,30,0,60,120\nback,30,0,40,0\n")
    legends = []
    original = Figure.savefig

    def kept(fig, path, *args, **kwargs):
        legends.extend(fig.legends)
        return original(fig, path, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", kept)
    result = CliRunner().invoke(app, ["fk", str(DESIGNS / "webster2008.toml"), "--configs", str(configs), "--report",
                                      "-q", "--reports-dir", str(tmp_path)])
    assert result.exit_code == 0, result.output
    titled = [legend for legend in legends if "configuration" in legend.get_title().get_text()]
    assert len(titled) == 1
    assert titled[0].get_title().get_text() == "configuration: rho [mm] | alpha [deg]"
    assert [t.get_text() for t in titled[0].get_texts()] == ["out = back: 30, 40 | 0, 0", "turned: 30, 60 | 0, 120"]
