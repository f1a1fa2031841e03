"""Interactive pages: one HTML file per result beside its markdown report, drawn with plotly.

A page opens from disk with no network: plotly's JavaScript is written once
into the report folder beside it (``plotly.min.js``), and the page's numbers
ride along as JSON (``<script type="application/json" id="cannula-data">``), the
same payload the command prints with ``--json``. Figures:

- ``shapes_figure``: the backbones of named configurations, each tube a
  surface of its own outer diameter, to scale (mm);
- ``path_figure``: a joint path frame by frame with a slider, each snap
  marked with its energy and tip jump, the snap margin along the way;
- ``snap_map_figure``: snap angles over the curved overlap, hoverable, the
  closed form beside the continuation;
- ``beta_fit_figure``: observed snaps over the fitted closed form and its band;
- ``workspace_figure``: tips coloured by their snap margin;
- ``measurements_figure``: measured points against the prediction before and
  after calibration, error vectors magnified;
- ``ladder_figure``: the diagnosis ladder's held-out error per configuration.
"""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .drawing import TUBE_COLOURS, merged_shapes

PLOTLY_JS = "plotly.min.js"
TUBE_SIDES = 10  # facets around each tube's surface
SLIDER_POINT_MM = 2.0  # backbone samples of the path's frames: about one every 2 mm
ERROR_MAGNIFICATION_LIMIT = 1000.0
SNAP_COLOURS = ["#e7298a", "#1b9e77", "#7570b3", "#e6ab02", "#a6761d", "#666666"]  # one per snap on a path
SNAP_DASHES = ["dash", "dot", "dashdot"]
HOVER_MARKER_PX = 6  # the smallest 3-D marker: one a pointer finds to hover (the predictions ring it, 4 px wider)
MAX_SHAPES = 8  # configurations drawn as surfaces on one page (each a few hundred kB)
FIGURE_CONFIG = {"displaylogo": False, "responsive": True}


def _plotly():
    import plotly.graph_objects as go  # plotly loads only when a page is written

    return go


def _tube_label(design, i: int) -> str:
    return f"tube {i + 1} ({design.tubes[i].name})"


def _tube_surface(p: np.ndarray, R: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (P * sides, 3) and triangles (T, 3) of a tube of ``radius`` [mm] around backbone points p (P, 3)
    with frames R (P, 3, 3) (columns x, y across the backbone, z along it)."""
    angles = np.linspace(0.0, 2.0 * np.pi, TUBE_SIDES, endpoint=False)
    ring = np.cos(angles)[:, None] * R[:, None, :, 0] + np.sin(angles)[:, None] * R[:, None, :, 1]  # (P, sides, 3)
    vertices = (p[:, None, :] + radius * ring).reshape(-1, 3)
    P = len(p)
    k, j = np.meshgrid(np.arange(P - 1), np.arange(TUBE_SIDES), indexing="ij")
    a = k * TUBE_SIDES + j
    b = k * TUBE_SIDES + (j + 1) % TUBE_SIDES
    c, d = a + TUBE_SIDES, b + TUBE_SIDES
    triangles = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([b, d, c], -1).reshape(-1, 3)])
    return vertices, triangles


def _scene(points: np.ndarray, frame: str = "base frame", tight: bool = False) -> dict:
    """A 3-D scene to scale around ``points`` (K, 3) [mm]: a millimetre as long along each axis; the grid lines are
    the scale. A cube as long as the longest span, or ``tight``: each axis as long as its data (at least 0.4 of the
    longest, so that it reads as 3-D), so that a flat cloud of points (a workspace) spreads over the scene."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    points = points[np.all(np.isfinite(points), axis=1)]
    low, high = (points.min(axis=0), points.max(axis=0)) if len(points) else (np.zeros(3), np.ones(3))
    span = np.maximum(high - low, 1.0)
    half = 0.55 * (np.maximum(span, 0.4 * span.max()) if tight else np.full(3, span.max()))
    middle = 0.5 * (low + high)
    axis = dict(showbackground=True, backgroundcolor="#f6f6f6", gridcolor="#d0d0d0")
    shape = (dict(aspectmode="manual", aspectratio=dict(zip("xyz", (half / half.max()).tolist())),
                  camera=dict(eye=dict(x=1.1, y=-1.1, z=0.7), up=dict(x=0, y=0, z=1))) if tight else
             dict(aspectmode="cube", camera=dict(eye=dict(x=1.7, y=-1.7, z=0.9), up=dict(x=0, y=0, z=1))))
    return dict(**{f"{a}axis": dict(title=f"{a} [mm] ({frame})" if a == "x" else f"{a} [mm]", range=[m - h, m + h], **axis)
                   for a, m, h in zip("xyz", middle, half)}, **shape)


def shapes_figure(design, shapes: list[tuple[str, object]], title: str):
    """The backbones (``figures.ShownShape`` items, or (label, Shape) pairs) to scale: each tube a surface of its outer diameter from
    the base to its distal end, the tip marked; one legend entry per configuration and tube."""
    go = _plotly()
    fig = go.Figure()
    merged = merged_shapes(shapes)
    surfaces = len(merged) <= MAX_SHAPES  # more would make the page tens of megabytes: lines, every one drawn
    if not surfaces:
        title += f"<br><sup>{len(merged)} configurations, drawn as lines (their width: the tube's diameter, not to scale)</sup>"
    widths = _line_widths(design)
    several = len(merged) > 1
    for c, shown in enumerate(merged):
        label, shape, short = shown.described, shown.shape, shown.label  # the joint values go to the tip's hover
        for i, tube in enumerate(design.tubes):
            mask = shape.s <= shape.end_s[i] + 1e-9
            colour = TUBE_COLOURS[i % len(TUBE_COLOURS)]
            if surfaces:
                vertices, triangles = _tube_surface(shape.p[mask], shape.R[mask], tube.od_mm / 2)
                fig.add_trace(go.Mesh3d(x=vertices[:, 0], y=vertices[:, 1], z=vertices[:, 2], i=triangles[:, 0],
                                        j=triangles[:, 1], k=triangles[:, 2], color=colour, flatshading=False,
                                        name=f"{_tube_label(design, i)}, od {tube.od_mm:g} mm", legendgroup=f"tube {i}",
                                        showlegend=c == 0, hovertext=f"{short}: {_tube_label(design, i)}", hoverinfo="text"))
            else:
                p = shape.p[mask]
                fig.add_trace(go.Scatter3d(x=p[:, 0], y=p[:, 1], z=p[:, 2], mode="lines", line=dict(color=colour, width=widths[i]),
                                           name=f"{_tube_label(design, i)}, od {tube.od_mm:g} mm", legendgroup=f"tube {i}",
                                           showlegend=c == 0, hovertext=f"{short}: {_tube_label(design, i)}", hoverinfo="text"))
        tip = shape.T_tip[:3, 3]
        # the name on hover, not as text beside the tip: many tips' names collide
        fig.add_trace(go.Scatter3d(x=[tip[0]], y=[tip[1]], z=[tip[2]], mode="markers", legendgroup="tips",
                                   marker=dict(size=HOVER_MARKER_PX, color="black", symbol="circle"), name="tips (hover for each)",
                                   showlegend=c == 0, hovertext=f"{label}<br>tip ({tip[0]:.2f}, {tip[1]:.2f}, {tip[2]:.2f}) mm",
                                   hoverinfo="text"))
    fig.update_layout(title=title, scene=_scene(np.concatenate([shown.shape.p for shown in merged])),
                      legend=dict(font=dict(size=10), orientation="h", x=0.0, y=0.0, yanchor="top") if several
                      else dict(font=dict(size=10)), margin=dict(l=0, r=0, t=50, b=40), height=680)
    return fig


def _line_widths(design) -> list[float]:
    """Line widths [px] of the tubes drawn as lines: wider for a wider tube, so that each shows round the next."""
    return [2.0 + 10.0 * (t.od_mm / max(u.od_mm for u in design.tubes)) ** 2 for t in design.tubes]


def _thinned(shape) -> tuple[np.ndarray, np.ndarray]:
    step = max(1, int(round(SLIDER_POINT_MM / max(float(np.median(np.diff(shape.s))), 1e-9))))
    keep = np.unique(np.concatenate([np.arange(0, len(shape.s), step), [len(shape.s) - 1],
                                     np.searchsorted(shape.s, shape.end_s)]).clip(0, len(shape.s) - 1))
    return shape.s[keep], shape.p[keep]


def _tube_lines(design, shape):
    """Per tube, the backbone points (k, 3) from the base to its distal end."""
    s, p = _thinned(shape)
    return [p[s <= end + 1e-9] for end in shape.end_s]


class PathAxis(NamedTuple):
    """What the path view's right-hand panel counts along its x axis: the slider's own quantity, or the length
    along the path: each waypoint's value (W,), the axis title, and a waypoint's value in words (a format)."""

    values: np.ndarray
    title: str
    words: str


def along_the_path(fk, mm_per_deg: float | None = None) -> PathAxis:
    """The length along a path's waypoints in the joint-space metric of ``cannula path`` (``lengths_along``)."""
    from ..analysis.safe_path import MM_PER_DEG, lengths_along

    mm_per_deg = MM_PER_DEG if mm_per_deg is None else mm_per_deg
    values = lengths_along([c.rho for c in fk.configurations], [np.degrees(c.alpha) for c in fk.configurations], mm_per_deg)
    return PathAxis(values, f"length along the path [mm] ({mm_per_deg:g} mm per deg of rotation)",
                    "{:.1f} mm along the path")


def along_the_turn(design, sweep) -> PathAxis:
    """The rotated tube's rotation against the other of a sweep through a snap (``analysis.bifurcation.SnapSweep``),
    as its slider names the frames [deg]."""
    alpha = sweep.path.alpha_deg
    return PathAxis(alpha[:, sweep.rotate] - alpha[:, sweep.against],
                    f"rotation of {_tube_label(design, sweep.rotate)} against {_tube_label(design, sweep.against)} [deg]",
                    "turned {:.0f} deg")


def path_figure(design, labels: list[str], fk, margin_deg: np.ndarray, snaps: list[dict], title: str,
                along: PathAxis | None = None):
    """The robot along a joint path, one frame per waypoint with a slider; beside it the snap margin along the
    way, against ``along`` (by default the length along the path). A frame just after a snap says the energy it
    released and how far the tip jumped; each snap is drawn where it happened along the way."""
    from plotly.subplots import make_subplots

    go = _plotly()
    W = len(fk.configurations)
    n = len(design.tubes)
    widths = _line_widths(design)
    along = along_the_path(fk) if along is None else along
    x = np.asarray(along.values, dtype=float)
    margin = np.minimum(np.asarray(margin_deg, dtype=float), 360.0)
    after: dict[int, list[dict]] = {}  # the first waypoint past each snap: the snaps on the way there
    for s in snaps:
        after.setdefault(s["after_waypoint"] + 1, []).append(s)
    # no subplot titles: a frame's note is the layout's one annotation, and a frame replaces them all
    fig = make_subplots(rows=1, cols=2, column_widths=[0.6, 0.4], specs=[[{"type": "scene"}, {"type": "xy"}]],
                        horizontal_spacing=0.08)
    lines = [_tube_lines(design, fk.shape(k)) for k in range(W)]
    tips = np.array([c.T_tip[:3, 3] for c in fk.configurations])
    everything = np.concatenate([np.concatenate(frame) for frame in lines])
    for i in range(n):
        p = lines[0][i]
        fig.add_trace(go.Scatter3d(x=p[:, 0], y=p[:, 1], z=p[:, 2], mode="lines", name=_tube_label(design, i),
                                   line=dict(color=TUBE_COLOURS[i % len(TUBE_COLOURS)], width=widths[i])), row=1, col=1)
    fig.add_trace(go.Scatter3d(x=tips[:1, 0], y=tips[:1, 1], z=tips[:1, 2], mode="lines", name="the tip's path",
                               line=dict(color="#888888", width=2, dash="dot")), row=1, col=1)
    fig.add_trace(go.Scatter(x=x, y=margin, mode="lines+markers", name="snap margin [deg]", marker=dict(size=4),
                             line=dict(color="#1b9e77"),
                             text=[f"{label}<br>{along.words.format(v)}<br>{margin_words(m)}"
                                   for label, v, m in zip(labels, x, margin)],
                             hovertemplate="%{text}<extra></extra>"), row=1, col=2)
    for q, (k, s) in enumerate((k, s) for k, group in after.items() for s in group):
        # where along the segment it snapped, a colour and dash of its own per snap, so that the legend tells them apart
        at = x[k - 1] + s["fraction"] * (x[k] - x[k - 1])
        fig.add_trace(go.Scatter(x=[at, at], y=[0.0, 360.0], mode="lines", showlegend=True,
                                 name=f"snap before {labels[k]}: {_snap_words(s)}", hoverinfo="skip",
                                 line=dict(color=SNAP_COLOURS[q % len(SNAP_COLOURS)], width=2,
                                           dash=SNAP_DASHES[q // len(SNAP_COLOURS) % len(SNAP_DASHES)])), row=1, col=2)
    fig.add_trace(go.Scatter(x=[x[0]], y=[margin[0]], mode="markers", name="this waypoint",
                             marker=dict(size=12, color="#d95f02", symbol="diamond")), row=1, col=2)
    marker_trace = len(fig.data) - 1
    frames, steps = [], []
    for k in range(W):
        data = [go.Scatter3d(x=p[:, 0], y=p[:, 1], z=p[:, 2]) for p in lines[k]]
        data.append(go.Scatter3d(x=tips[: k + 1, 0], y=tips[: k + 1, 1], z=tips[: k + 1, 2]))
        data.append(go.Scatter(x=[x[k]], y=[margin[k]]))
        label = labels[k] + (" (just snapped)" if k in after else "")
        frames.append(go.Frame(name=str(k), data=data, traces=list(range(n + 1)) + [marker_trace],
                               layout=dict(annotations=_frame_note(labels[k], after.get(k), margin[k]))))
        steps.append(dict(method="animate", label=label,
                          args=[[str(k)], dict(mode="immediate", frame=dict(duration=0, redraw=True), transition=dict(duration=0))]))
    fig.frames = frames
    fig.update_layout(
        title=dict(text=title + "<br><sup>left: the shape at the waypoint (line width: tube diameter, not to scale); "
                   "right: the snap margin along the path</sup>", y=0.965, yanchor="top"),
        height=820, margin=dict(l=0, r=10, t=150, b=230),
        scene=_scene(everything),
        sliders=[dict(active=0, steps=steps, currentvalue=dict(prefix="waypoint: "), pad=dict(t=110), x=0.02, len=0.94)],
        annotations=_frame_note(labels[0], after.get(0), margin[0]),
        legend=dict(font=dict(size=10), orientation="h", x=0.0, y=-0.45, xanchor="left", yanchor="top"))
    fig.update_xaxes(title_text=along.title, row=1, col=2)
    fig.update_yaxes(title_text="snap margin [deg] (360: none within a turn)", range=[0, 370], row=1, col=2)
    return fig


def _snap_words(snap: dict) -> str:
    return f"{snap['energy_released_mJ']:.3g} mJ released, the tip jumped {snap['tip_jump_mm']:.1f} mm"


def margin_words(margin_deg: float) -> str:
    """A snap margin in words: its degrees, or that no fold lies within a turn (a margin capped at 360 deg)."""
    return "no fold within a turn of any tube" if margin_deg >= 360.0 else f"snap margin {margin_deg:.1f} deg"


def _frame_note(label: str, snaps: list[dict] | None, margin: float) -> list[dict]:
    text = f"<b>{html.escape(label)}</b>: {margin_words(margin)}"
    for snap in snaps or []:
        text += f"<br><b>snapped</b> on the way here: {_snap_words(snap)}"
    return [dict(text=text, xref="paper", yref="paper", x=0.0, y=1.04, xanchor="left", yanchor="bottom", showarrow=False, align="left",
                 font=dict(size=13, color="#b3005c" if snaps else "#333333"))]


def snap_map_figure(snap_payload: dict, title: str):
    """Snap angles over the curved overlap (``reports.bifurcation.snap_map_payload``): turning up and back down,
    by continuation, beside the closed form (eq. 11); every point's numbers on hover."""
    go = _plotly()
    rows = snap_payload["map"]
    overlap = np.array([r["l2_mm"] for r in rows])

    def column(key):
        return np.array([np.nan if r[key] is None else r[key] for r in rows], dtype=float)

    def words(key, spec, unit, missing):
        return [missing if r[key] is None or not np.isfinite(r[key]) else f"{r[key]:{spec}} {unit}" for r in rows]

    custom = np.column_stack([[f"{l2:.2f}" for l2 in overlap], words("snap_alpha_deg", ".2f", "deg", "none"),
                              words("return_alpha_deg", ".2f", "deg", "none"), words("energy_released_mJ", ".3g", "mJ", "-"),
                              words("tip_jump_mm", ".2f", "mm", "-"),
                              words("closed_form_snap_alpha_deg", ".2f", "deg",
                                    "none: no closed form here" if snap_payload.get("beta_per_m") is None else "no snap")])
    hover = ("overlap %{customdata[0]} mm<br>snap going up %{customdata[1]}<br>"
             "snap coming back %{customdata[2]}<br>energy released %{customdata[3]}<br>"
             "tip jump %{customdata[4]}<br>closed form (eq. 11) %{customdata[5]}<extra></extra>")
    fig = go.Figure()
    fig.add_trace(go.Scatter(x=overlap, y=column("snap_alpha_deg"), mode="markers+lines", name="snap turning up (continuation)",
                             customdata=custom, hovertemplate=hover, marker=dict(size=7, color="#d95f02")))
    fig.add_trace(go.Scatter(x=overlap, y=column("return_alpha_deg"), mode="markers+lines",
                             name="snap turning back down (continuation)", customdata=custom, hovertemplate=hover,
                             marker=dict(size=6, color="#7570b3", symbol="square")))
    if snap_payload.get("beta_per_m") is not None:  # eq. (11) and, by symmetry, the return at 360 deg minus it
        closed = column("closed_form_snap_alpha_deg")
        fig.add_trace(go.Scatter(x=overlap, y=closed, mode="lines", name="closed form, eq. (11), turning up",
                                 line=dict(color="black", dash="dash"), hoverinfo="skip"))
        fig.add_trace(go.Scatter(x=overlap, y=360.0 - closed, mode="lines", name="closed form, turning back: 360 deg minus it",
                                 line=dict(color="black", dash="dot"), hoverinfo="skip"))
    if snap_payload.get("critical_overlap_mm") is not None:
        fig.add_vline(x=snap_payload["critical_overlap_mm"], line=dict(color="#999999", dash="dot"),
                      annotation_text=f"critical overlap {snap_payload['critical_overlap_mm']:.1f} mm")
    fig.update_layout(title=title, height=480, hovermode="closest", legend=dict(font=dict(size=10)),
                      xaxis_title="curved overlap l2 [mm]",
                      yaxis_title=f"relative rotation of {snap_payload['rotate']} against {snap_payload['against']} [deg]")
    return fig


def beta_fit_figure(fit_payload: dict, outside: np.ndarray, curves, names: tuple[str, str], title: str):
    """The observed snaps (``reports.bifurcation.fit_payload``) over the fitted eq. (11) and the band of beta's
    95 % interval (``curves``: overlaps [mm], the curve and the band's two edges [deg]); each snap's residual on
    hover, those outside the band said so."""
    go = _plotly()
    fine, curve, low, high = curves
    points = fit_payload["points"]
    fig = go.Figure()
    fig.add_trace(go.Scatter(x=fine, y=np.minimum(low, high), mode="lines", line=dict(width=0), hoverinfo="skip",
                             showlegend=False))
    fig.add_trace(go.Scatter(x=fine, y=np.maximum(low, high), mode="lines", line=dict(width=0), fill="tonexty",
                             fillcolor="rgba(214, 39, 40, 0.15)", name=names[1], hoverinfo="skip"))
    fig.add_trace(go.Scatter(x=fine, y=curve, mode="lines", line=dict(color="#d62728"), name=names[0], hoverinfo="skip"))
    fig.add_trace(go.Scatter(
        x=[q["l2_mm"] for q in points], y=[q["observed_deg"] for q in points], mode="markers", name="observed snaps",
        marker=dict(size=9, color="black"),
        text=[f"overlap {q['l2_mm']:.1f} mm<br>observed {q['observed_deg']:.1f} deg<br>residual (predicted minus "
              f"observed) {q['residual_deg']:+.2f} deg" + ("<br>outside the band" if out else "")
              for q, out in zip(points, outside)],
        hovertemplate="%{text}<extra></extra>"))
    fig.add_vline(x=fit_payload["critical_overlap_mm"], line=dict(color="#999999", dash="dash"),
                  annotation_text=f"predicted critical overlap {fit_payload['critical_overlap_mm']:.1f} mm")
    fig.update_layout(title=title, height=480, hovermode="closest", legend=dict(font=dict(size=10)),
                      xaxis_title="curved overlap l2 [mm]", yaxis_title="relative rotation at the snap [deg]")
    return fig


def workspace_figure(workspace, title: str):
    """Tip positions coloured by snap margin, those reached through a snap marked."""
    go = _plotly()
    margin = np.minimum(workspace.margin_deg, 360.0) if workspace.margin_deg is not None else np.full(len(workspace.tip_mm), 360.0)
    tip = workspace.tip_mm
    fig = go.Figure()
    snapped = workspace.snapped
    words = [f"{margin_words(m)}<br>rho = [{', '.join(f'{v:.1f}' for v in r)}] mm, "
             f"alpha = [{', '.join(f'{v:.1f}' for v in a)}] deg<br>"
             f"tip ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) mm" + ("<br>a snap on the way from home" if s else "")
             for m, r, a, p, s in zip(margin, workspace.rho_mm, workspace.alpha_deg, tip, snapped)]
    fig.add_trace(go.Scatter3d(x=tip[:, 0], y=tip[:, 1], z=tip[:, 2], mode="markers", name="reached from home",
                               marker=dict(size=HOVER_MARKER_PX, color=margin, colorscale="Viridis", cmin=0, cmax=360,
                                           colorbar=dict(title="snap margin [deg]", x=1.0)),
                               text=words, hovertemplate="%{text}<extra></extra>"))
    # a red ring round each sample reached through a snap (red is in no part of viridis), its colour left to show
    fig.add_trace(go.Scatter3d(x=tip[snapped, 0], y=tip[snapped, 1], z=tip[snapped, 2], mode="markers",
                               name="a snap on the way from home (ringed)", hoverinfo="skip",
                               marker=dict(size=HOVER_MARKER_PX + 4, color="#e41a1c", symbol="circle-open")))
    fig.update_layout(title=title, scene=_scene(tip, tight=True), height=600, margin=dict(l=0, r=0, t=50, b=0),
                      legend=dict(font=dict(size=10), x=0.0, y=1.0))
    return fig


def error_magnification(errors_mm: np.ndarray, extent_mm: float) -> float:
    """A round factor (1, 2 or 5 times a power of ten) that draws the largest error at about a tenth of the
    shape's extent; 1 for errors that large already, at most ``ERROR_MAGNIFICATION_LIMIT``.

    >>> error_magnification(np.array([[0.1, 0.0, 0.0]]), 100.0)
    100.0
    """
    largest = float(np.nanmax(np.linalg.norm(errors_mm, axis=1))) if len(errors_mm) else 0.0
    if not (largest > 0 and np.isfinite(largest)):
        return 1.0
    wanted = min(max(0.1 * extent_mm / largest, 1.0), ERROR_MAGNIFICATION_LIMIT)
    decade = 10.0 ** np.floor(np.log10(wanted))
    return float(decade * max(m for m in (1, 2, 5) if m * decade <= wanted * (1 + 1e-12)))


def _measured_in_base(result) -> np.ndarray:
    """The measured points (M, 3) [mm] in the base frame, through each point's fitted session frame."""
    data = result.data
    return np.einsum("mji,mj->mi", np.stack([f.R for f in result.frames])[data.point_session],
                     data.position_mm - np.stack([f.translation_mm for f in result.frames])[data.point_session])


def error_scale(result) -> float:
    """The magnification ``measurements_figure`` draws a calibration's errors after the fit with."""
    measured = _measured_in_base(result)
    return error_magnification(result.residuals_in_base(), float(np.max(np.ptp(measured, axis=0))) if len(measured) else 1.0)


def measurements_figure(result, title: str, scale: float | None = None):
    """Each measured point against the model's prediction before and after the fit (base frame), with the
    errors after the fit drawn magnified (the factor in the legend; ``scale`` where figures that compare share
    one)."""
    go = _plotly()
    data = result.data
    measured = _measured_in_base(result)
    after = measured - result.residuals_in_base()
    before = result.prediction_before.p_base
    scale = error_scale(result) if scale is None else scale
    labels = np.array([f"{data.labels[w]} {m.name}" for w, m in zip(data.point_waypoint, data.markers)])
    fig = go.Figure()
    # the measured points small and grey, the predictions larger open rings around them: neither hides the other,
    # and each is big enough to hover
    fig.add_trace(go.Scatter3d(x=measured[:, 0], y=measured[:, 1], z=measured[:, 2], mode="markers", name="measured",
                               marker=dict(size=HOVER_MARKER_PX, color="#555555"), text=labels,
                               hovertemplate="%{text}<br>measured (%{x:.2f}, %{y:.2f}, %{z:.2f}) mm<extra></extra>"))
    fig.add_trace(go.Scatter3d(x=before[:, 0], y=before[:, 1], z=before[:, 2], mode="markers",
                               name=f"predicted before the fit (mean tip error {result.before.mean_tip_mm:.2f} mm)",
                               marker=dict(size=HOVER_MARKER_PX + 4, color="#d95f02", symbol="diamond-open"), text=labels,
                               hovertemplate="%{text}<br>predicted before (%{x:.2f}, %{y:.2f}, %{z:.2f}) mm<extra></extra>"))
    fig.add_trace(go.Scatter3d(x=after[:, 0], y=after[:, 1], z=after[:, 2], mode="markers",
                               name=f"predicted after the fit (mean tip error {result.after.mean_tip_mm:.2f} mm)",
                               marker=dict(size=HOVER_MARKER_PX + 4, color="#1b9e77", symbol="circle-open"), text=labels,
                               hovertemplate="%{text}<br>predicted after (%{x:.2f}, %{y:.2f}, %{z:.2f}) mm<extra></extra>"))
    tips = after + scale * (measured - after)
    xs, ys, zs = (np.column_stack([after[:, k], tips[:, k], np.full(len(after), np.nan)]).ravel() for k in range(3))
    fig.add_trace(go.Scatter3d(x=xs, y=ys, z=zs, mode="lines", line=dict(color="#e7298a", width=3),
                               name=f"error after the fit, magnified {scale:g} x", hoverinfo="skip"))
    fig.update_layout(title=title, scene=_scene(np.concatenate([measured, before, after])), height=600,
                      margin=dict(l=0, r=0, t=50, b=0),
                      legend=dict(font=dict(size=10), x=0.0, y=1.0))
    return fig, scale


def ladder_figure(steps: list[dict], configurations: list[str], title: str, noise_rms_mm: float | None = None,
                  noise_words: str = ""):
    """The diagnosis ladder: each step's held-out RMS error per configuration [mm], with the noise level."""
    go = _plotly()
    fig = go.Figure()
    for s in steps:
        fig.add_trace(go.Scatter(x=configurations, y=s["heldout_by_configuration_mm"], mode="lines+markers",
                                 name=f"{s['label']} (held-out RMS {s['heldout_error_mm']:.3f} mm)"))
    if noise_rms_mm is not None:
        fig.add_trace(go.Scatter(x=[configurations[0], configurations[-1]], y=[noise_rms_mm, noise_rms_mm], mode="lines",
                                 line=dict(color="#d62728", dash="dash"), hoverinfo="skip",
                                 name=f"noise {noise_rms_mm:.3f} mm RMS ({noise_words})"))
    fig.update_layout(title=title, height=520, hovermode="x unified", xaxis_title="measured configuration",
                      yaxis_title="held-out RMS error of the configuration's points [mm]",
                      legend=dict(font=dict(size=10), orientation="h", y=-0.45, yanchor="top"),
                      margin=dict(b=170))
    fig.update_xaxes(tickangle=-90, tickfont=dict(size=9), automargin=True)  # every name, none over its neighbour
    return fig


def figure_html(fig, div_id: str) -> str:
    return fig.to_html(full_html=False, include_plotlyjs=False, div_id=div_id, config=FIGURE_CONFIG, auto_play=False)


STYLE = """body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:1.5em auto;max-width:1280px;color:#222;padding:0 1em}
h1{font-size:1.6em}h2{font-size:1.25em;margin-top:2em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:0.6em 0}td,th{border:1px solid #ccc;padding:3px 8px;text-align:left;font-size:0.92em}
th{background:#f0f0f0}.pass{color:#1b7e3a;font-weight:bold}.fail{color:#b30000;font-weight:bold}p.note{color:#555}
p.verdict{font-size:1.08em;font-weight:600}"""


def note_html(text: str, css: str = "note") -> str:
    """A paragraph of plain text (names from a user's files among it), escaped."""
    return f'<p class="{css}">{html.escape(text)}</p>'


def verdict_html(sentence: str, header: list[str], rows: list[list]) -> tuple[str, str]:
    """The section a page opens with: the verdict and headline table of its markdown report
    (``markdown.verdict_section``)."""
    return "Verdict", note_html(sentence, "verdict") + html_table(header, rows)


def html_table(header: list[str], rows: list[list]) -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def write_page(path: Path, title: str, sections: list[tuple[str, str]], data: dict) -> Path:
    """The page at ``path``: a title, each (heading, HTML) section, and ``data`` as its JSON block; plotly's
    JavaScript written beside it."""
    from plotly.offline import get_plotlyjs

    from ..specs.output import strict_json, write_text_atomic

    path = Path(path)
    script = path.parent / PLOTLY_JS
    code = get_plotlyjs()
    if not script.exists() or script.stat().st_size != len(code.encode()):
        write_text_atomic(script, code)
    body = "\n".join(f'<section id="section-{html.escape(_anchor(h))}"><h2>{html.escape(h)}</h2>\n{content}\n</section>'
                     for h, content in sections)
    blob = json.dumps(strict_json(data), allow_nan=False).replace("</", "<\\/")
    page = (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>\n'
            f'<style>{STYLE}</style>\n<script src="{PLOTLY_JS}"></script></head>\n<body>\n<h1>{html.escape(title)}</h1>\n'
            f'{body}\n<script type="application/json" id="cannula-data">{blob}</script>\n</body></html>\n')
    write_text_atomic(path, page)
    return path


def _anchor(heading: str) -> str:
    return "".join(ch if ch.isalnum() else "-" for ch in heading.lower()).strip("-")
