"""A safe joint path: JSON, words, markdown with figures, and the interactive page."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .markdown import finite_or_null, folder_name, report_dir, table, verdict_section, write_report

MARGIN_MEANING = ("the smallest rotation of one tube, the others held, before the branch the robot is on ends "
                  "(null: none within a turn)")
STATUS_WORDS = {"straight": "safe (straight)", "found": "safe path found", "impossible": "no safe path exists",
                "not found": "no safe path found (not a proof)"}


def _numbers(values) -> list[float]:
    """Numbers for JSON, as computed (the words round them)."""
    return [float(v) for v in values]


def _snap_record(snap, jump_mm: float) -> dict:
    return {"segment": snap.segment + 1, "fraction": float(snap.fraction), "rho_mm": _numbers(snap.rho),
            "alpha_deg": _numbers(np.degrees(snap.alpha)), "energy_released_mJ": finite_or_null(snap.energy_released),
            "tip_jump_mm": jump_mm}


def _check_record(check, length: float) -> dict:
    least, k = check.least_margin
    if check.snaps:  # the margin is the robot's only up to the first snap
        first = check.snaps[0]
        before = (check.sample_segment < first.segment) | ((check.sample_segment == first.segment)
                                                           & (check.sample_fraction <= first.fraction))
        if before.any():
            k = int(np.flatnonzero(before)[np.argmin(check.margin_deg[before])])
            least = float(check.margin_deg[k])
    return {
        "waypoints": [{"rho_mm": _numbers(r), "alpha_deg": _numbers(a)} for r, a in zip(check.rho_mm, check.alpha_deg)],
        "length": float(length),
        "snaps": [_snap_record(s, j) for s, j in zip(check.snaps, check.tip_jumps_mm)],
        "least_margin_deg": finite_or_null(least),
        "least_margin_at": None if not np.isfinite(least) else {
            "segment": int(check.sample_segment[k]) + 1, "fraction": float(check.sample_fraction[k]),
            "rho_mm": _numbers(check.sample_rho_mm[k]), "alpha_deg": _numbers(check.sample_alpha_deg[k])},
        "tip_end_mm": _numbers(check.tip_mm[-1]),
        "samples": len(check.margin_deg),
    }


def _proof_record(answer) -> dict | None:
    b = answer.barrier
    if b is None:
        return None
    return {"barrier_deg": b.barrier_deg, "least_coupling_ratio": b.least_ratio,
            "least_ratio_rho_mm": _numbers(b.least_ratio_rho_mm), "start_turn": b.start_turn,
            "end_turns": b.end_turns, "end_margins_deg": [finite_or_null(m) for m in b.end_margins_deg],
            "openings": b.openings, "grid_mm": b.grid_mm}


def path_payload(design, answer, start_label: str, end_label: str) -> dict:
    names = [t.name for t in design.tubes]
    payload = {
        "design": design.name,
        "mechanics": answer.mechanics,
        "search_mechanics": answer.search_mechanics,
        "status": answer.status,
        "safe": answer.safe,
        "from": {"label": start_label, "rho_mm": _numbers(answer.start_rho_mm), "alpha_deg": _numbers(answer.start_alpha_deg)},
        "to": {"label": end_label, "rho_mm": _numbers(answer.end_rho_mm), "alpha_deg": _numbers(answer.end_alpha_deg)},
        "target_mm": None if answer.target_mm is None else _numbers(answer.target_mm),
        "ik_solutions_tried": answer.solutions_tried,
        "snap_margin_deg": answer.margin_deg,
        "margin_meaning": MARGIN_MEANING,
        "metric": {"mm_per_deg": answer.mm_per_deg,
                   "meaning": f"length = sum over segments of sqrt(sum drho^2 + ({answer.mm_per_deg:g} mm/deg x dalpha)^2) [mm]"},
        "tubes": names,
        "path": None if answer.path is None else _check_record(answer.path, answer.length),
        "straight": _check_record(answer.straight, answer.straight_length),
        "proof": _proof_record(answer),
        "nearest": None if answer.nearest is None else {
            "rho_mm": _numbers(answer.nearest["rho_mm"]), "alpha_deg": _numbers(answer.nearest["alpha_deg"]),
            "margin_deg": finite_or_null(answer.nearest["margin_deg"]), "distance": float(answer.nearest["distance"])},
        "searched": answer.searched,
    }
    payload["verdict"] = verdict(payload)
    return payload


def _joints(rho, alpha) -> str:
    return (f"rho = ({', '.join(f'{v:.2f}'.rstrip('0').rstrip('.') for v in rho)}) mm, "
            f"alpha = ({', '.join(f'{v:.1f}'.rstrip('0').rstrip('.') for v in alpha)}) deg")


def _margin(value) -> str:
    return "no fold within a turn" if value is None else f"{value:.1f} deg"


def waypoint_labels(payload: dict) -> list[str]:
    """The path's waypoints as the path file names them: from <start>, waypoint 1, ..., to <end>."""
    count = len(payload["path"]["waypoints"]) if payload["path"] is not None else 2
    return ([f"from {payload['from']['label']}"] + [f"waypoint {k}" for k in range(1, count - 1)]
            + [f"to {payload['to']['label']}"])


def _where(payload: dict, at: dict) -> str:
    labels = ["the start"] + waypoint_labels(payload)[1:-1] + ["the end"]
    k = at["segment"]
    return f"between {labels[k - 1]} and {labels[k]}, at {_joints(at['rho_mm'], at['alpha_deg'])}"


def straight_words(payload: dict) -> str:
    s = payload["straight"]
    if not s["snaps"]:
        return (f"The straight path (length {s['length']:.1f}) does not snap; its least margin is "
                f"{_margin(s['least_margin_deg'])}.")
    first = s["snaps"][0]
    released = "" if first["energy_released_mJ"] is None else f", releasing {first['energy_released_mJ']:.3g} mJ"
    more = "" if len(s["snaps"]) == 1 else f" ({len(s['snaps'])} snaps in all)"
    return (f"The straight path (length {s['length']:.1f}) snaps {100 * first['fraction']:.0f} % of the way, at "
            f"{_joints(first['rho_mm'], first['alpha_deg'])}{released}; the tip jumps {first['tip_jump_mm']:.1f} mm{more}.")


def opening_words(opening: dict, tubes: list[str]) -> str:
    i = opening["tube"]
    text = (f"tube {i + 1} ({tubes[i]})'s translation rho{i + 1} reaching {opening['moved_to_mm']:g} mm "
            f"(its {opening['limit']} limit moved there")
    return text + (", a change of the rig: the design holds this tube fixed)" if opening["fixed_by_the_design"] else ")")


def proof_words(payload: dict) -> str:
    p = payload["proof"]
    if p is None:
        return payload["searched"].get("stopped", "")
    apart = "180 deg" if p["barrier_deg"] == 180.0 else "0 deg"
    ends = ", ".join(f"{t} turn(s) ({_margin(m)} from a fold)" for t, m in zip(p["end_turns"], p["end_margins_deg"]))
    text = (f"At every translation the limits allow (checked every {p['grid_mm']:g} mm), the bending coupling of the "
            f"curved overlap is at least {p['least_coupling_ratio']:.2f} times the torsional stiffness of the two "
            f"transmissions in series (A/c, eq. 11's lambda; least at rho = "
            f"({', '.join(f'{v:g}' for v in p['least_ratio_rho_mm'])}) mm). Above 1, no equilibrium with the curves "
            f"{apart} apart is stable, so the tubes cannot untwist through it without a snap: the number of turns "
            f"their curves are wound relative to each other stays as it is. The robot starts at "
            f"{p['start_turn']} turn(s); at the end every stable equilibrium is at {ends}.")
    if p["openings"]:
        text += (" A way opens where A/c falls below 1: with " + "; or ".join(opening_words(o, payload["tubes"])
                                                                             for o in p["openings"]) + ".")
    else:
        text += " No single translation limit, widened inside the joint space, opens a way."
    return text


def verdict(payload: dict) -> str:
    status = payload["status"]
    margin = payload["snap_margin_deg"]
    end = ("" if payload["target_mm"] is None else
           f" The tip reaches its target at {_joints(payload['to']['rho_mm'], payload['to']['alpha_deg'])}.")
    if status == "straight":
        least = payload["path"]["least_margin_deg"]
        keeps = ("no fold comes within a turn anywhere on it" if least is None else
                 f"it keeps at least {least:.1f} deg to a fold ({margin:g} deg asked)")
        return f"The straight path is safe: it never snaps and {keeps}; length {payload['path']['length']:.1f}." + end
    if status == "found":
        p = payload["path"]
        return (f"Safe path found: {len(p['waypoints'])} waypoints, length {p['length']:.1f} (straight: "
                f"{payload['straight']['length']:.1f}); it never snaps, and its least margin is {_margin(p['least_margin_deg'])} "
                f"({margin:g} deg asked), {_where(payload, p['least_margin_at'])}. " + straight_words(payload) + end)
    nearest = payload["nearest"]
    near = "" if nearest is None else (
        f" The safe configuration found nearest the end (the lattice search's nearest, then straight toward the end "
        f"as far as the robot stays safe): {_joints(nearest['rho_mm'], nearest['alpha_deg'])}, "
        f"{_margin(nearest['margin_deg'])} from a fold, {nearest['distance']:.1f} mm from the end in the path metric.")
    if status == "impossible":
        stopped = payload["searched"].get("stopped")
        if payload["proof"] is None and stopped:  # the start itself is nearer a fold than the margin
            return (f"No path from the start keeps the margin: {stopped[0].upper() + stopped[1:]} ({margin:g} deg asked); "
                    f"a smaller --snap-margin-deg lets the search try. " + straight_words(payload))
        return (f"No safe path exists within the joint limits under the {payload['search_mechanics']} model. "
                + proof_words(payload) + " " + straight_words(payload) + near)
    return (f"No safe path found, and this is not a proof that none exists: {payload['searched'].get('stopped', '')}. "
            + straight_words(payload) + near)


def searched_words(searched: dict) -> str:
    """What the search did, in words."""
    if "levels" not in searched:
        return searched.get("stopped", "the straight path")
    levels = " x ".join(str(v) for v in searched["levels"])
    return (f"a lattice of {levels} joint values: {searched['nodes_reached']} nodes (joint values and branch) reached, "
            f"{searched['moves_followed']} moves followed, {searched['cpu_seconds']:g} s of CPU; it stopped because it "
            f"{'reached the end' if searched['stopped'] == 'reached the end' else searched['stopped']}"
            + ("; a path moving one joint group at a time was safe" if searched.get("one_group_at_a_time") else ""))


def headline_rows(payload: dict) -> list[list[str]]:
    rows = []
    for name, rec in (("planned", payload["path"]), ("straight", payload["straight"])):
        if rec is None or (name == "planned" and payload["status"] == "straight"):
            continue
        rows.append([name, str(len(rec["waypoints"])), f"{rec['length']:.1f}", str(len(rec["snaps"])),
                     _margin(rec["least_margin_deg"]), ", ".join(f"{v:.1f}" for v in rec["tip_end_mm"])])
    return rows


HEADLINE_HEADER = ["path", "waypoints", "length", "snaps", "least margin (before any snap)", "tip at the end [mm]"]


def waypoint_rows(payload: dict) -> list[list[str]]:
    rec = payload["path"]
    if rec is None:
        return []
    return [[label, ", ".join(f"{v:g}" for v in w["rho_mm"]), ", ".join(f"{v:g}" for v in w["alpha_deg"])]
            for label, w in zip(waypoint_labels(payload), rec["waypoints"])]


def _moving_joints(design, answer) -> tuple[int, int]:
    """The two joints (q order: rho then alpha) to draw the paths in: first where the planned path departs most
    from the straight one (its travel beyond the straight path's, in the metric), then the one either path moves
    most; a joint the limits hold fixed never, and among joints neither path moves a translation first (the limit
    that closes a way is a translation's)."""
    n = len(answer.start_rho_mm)
    weights = np.concatenate([np.ones(n), np.full(n, answer.mm_per_deg)])

    def travel(check):
        q = np.concatenate([check.sample_rho_mm, check.sample_alpha_deg], axis=1)
        return np.sum(np.abs(np.diff(q, axis=0)), axis=0) * weights

    straight = travel(answer.straight)
    planned = travel(answer.path) if answer.path is not None and answer.status != "straight" else straight
    span = np.ptp(_joint_ranges(design), axis=1)
    free = [j for j in range(2 * n) if span[j] > 1e-9]

    def score(j, extra):
        return (extra[j] if extra is not None else 0.0, max(planned[j], straight[j]), j < n, span[j])

    first = max(free, key=lambda j: score(j, planned - straight)) if free else 0
    rest = [j for j in free if j != first]
    second = max(rest, key=lambda j: score(j, None)) if rest else (first + 1) % (2 * n)
    return tuple(sorted((first, second)))


def _joint_ranges(design) -> np.ndarray:
    """Every joint's limits (2n, 2), q order: rho [mm], then alpha [deg]."""
    from ..analysis.workspace import joint_bounds

    return np.concatenate(joint_bounds(design))


def _joint_label(j: int, n: int, names) -> str:
    return (f"translation rho{j + 1} of {names[j]} [mm]" if j < n else f"rotation alpha{j - n + 1} of {names[j - n]} [deg]")


def snap_region(design, answer, joints: tuple[int, int], cells: int = 41):
    """Where, in the plane of two joints (the others at the end's values), the straight path from the start's
    state snaps (eq. 3): grids (cells, cells) of the two joints and a boolean (cells, cells)."""
    from ..analysis.safe_path import start_state
    from ..core.equilibrium import branch_states
    from ..core.joints import in_joint_space

    robot = design.robot
    n = robot.n
    low, high = _joint_ranges(design).T
    a, b = joints
    xs, ys = np.linspace(low[a], high[a], cells), np.linspace(low[b], high[b], cells)
    X, Y = np.meshgrid(xs, ys)
    q = np.tile(np.concatenate([answer.end_rho_mm, answer.end_alpha_deg]), (X.size, 1))
    q[:, a], q[:, b] = X.ravel(), Y.ravel()
    home = design.joints.home
    psi = start_state(robot, home.rho_mm, home.alpha_deg, answer.start_rho_mm, answer.start_alpha_deg)
    start = np.concatenate([answer.start_rho_mm, answer.start_alpha_deg])
    rho, alpha = robot.joints(np.stack([np.tile(start[:n], (len(q), 1)), q[:, :n]]),
                              np.radians(np.stack([np.tile(start[n:], (len(q), 1)), q[:, n:]])))
    inside = in_joint_space(np.array([t.L for t in robot.nominal.tubes]), robot.nominal.preshaped_lengths, rho[1])
    snapped = np.zeros(len(q), dtype=bool)
    if inside.any():
        _, snaps = branch_states(robot.tubes, rho[:, inside], alpha[:, inside], np.tile(psi, (int(inside.sum()), 1)))
        snapped[np.flatnonzero(inside)[[s.path_index for s in snaps]]] = True
    return X, Y, snapped.reshape(X.shape), (~inside).reshape(X.shape)


def report_name(payload: dict) -> str:
    """The run's file names: path_<from>_to_<to> (a configuration's name or its joint values)."""
    return folder_name(f"path_{payload['from']['label']}_to_{payload['to']['label']}")


def write_path_figures(design, answer, folder: Path, name: str) -> list[tuple[str, Path]]:
    """The path in the plane of the joints it moves with the snap region, the margin along both paths, and the
    tip's trajectory: (caption, file) each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    from ..analysis.safe_path import lengths_along
    from ..core.forward import snap_tips
    from .figures import save_figure

    n = len(design.tubes)
    names = [t.name for t in design.tubes]
    out = []
    a, b = _moving_joints(design, answer)
    paths = [("straight path", answer.straight, "#d95f02", "--")]
    if answer.path is not None and answer.status != "straight":
        paths.append(("planned path" if answer.safe else "path eq. (3) gave (not safe)", answer.path, "#1b9e77", "-"))

    fig, ax = plt.subplots(figsize=(7.5, 5.6))
    if answer.mechanics != "rigid":
        X, Y, snapped, outside = snap_region(design, answer, (a, b))
        ax.contourf(X, Y, snapped.astype(float), levels=[0.5, 1.5], colors=["#f4cae4"])
        if outside.any():
            ax.contourf(X, Y, outside.astype(float), levels=[0.5, 1.5], colors=["#d9d9d9"])
    for label, check, colour, style in paths:
        q = np.concatenate([check.rho_mm, check.alpha_deg], axis=1)
        qs = np.concatenate([check.sample_rho_mm, check.sample_alpha_deg], axis=1)
        ax.plot(qs[:, a], qs[:, b], style, color=colour, lw=2.2, label=label)
        ax.plot(q[1:-1, a], q[1:-1, b], "o", color=colour, ms=6, label=f"{label}: waypoints" if len(q) > 2 else None)
        for s in check.snaps:
            qq = np.concatenate([s.rho, np.degrees(s.alpha)])  # the joints as the robot has them
            ax.plot(qq[a], qq[b], "X", color="#b3005c", ms=11, label=f"{label}: snap")
    start = np.concatenate([answer.start_rho_mm, answer.start_alpha_deg])
    end = np.concatenate([answer.end_rho_mm, answer.end_alpha_deg])
    ax.plot(start[a], start[b], "s", color="black", ms=8, label="start")
    ax.plot(end[a], end[b], "*", color="black", ms=14, label="end", zorder=1)  # under a snap's X drawn at it
    if answer.nearest is not None:
        near = np.concatenate([answer.nearest["rho_mm"], answer.nearest["alpha_deg"]])
        ax.plot(near[a], near[b], "D", color="#7570b3", ms=8, label="the safe configuration found nearest the end")
    handles, labels = ax.get_legend_handles_labels()
    seen = {}
    for h, l in zip(handles, labels):
        seen.setdefault(l, h)
    if answer.mechanics != "rigid":
        if snapped.any():
            seen["reached straight from the start only through a snap (eq. 3)"] = Patch(color="#f4cae4")
        if outside.any():
            seen["outside the joint space"] = Patch(color="#d9d9d9")
    ranges = _joint_ranges(design)
    for axis, j in ((ax.set_xlim, a), (ax.set_ylim, b)):  # a path along a limit stays in sight, off the frame
        lo, hi = ranges[j]
        pad = 0.03 * max(hi - lo, 1e-6)
        axis(lo - pad, hi + pad)
    others = [j for j in range(2 * n) if j not in (a, b)]
    ax.set_xlabel(_joint_label(a, n, names))
    ax.set_ylabel(_joint_label(b, n, names))
    held = "" if not others else "; shading with the other joints at the end's values"
    ax.set_title(f"{design.name}: the paths in two of the joints they move{held}", fontsize=10)
    fig.legend(list(seen.values()), list(seen.keys()), loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.14, 1, 1))
    out.append(("The path in the joints it moves most", save_figure(fig, folder / f"{name}_joints.png")))

    fig, ax = plt.subplots(figsize=(7.5, 4.4))
    top = 0.0
    for label, check, colour, style in paths:
        along = lengths_along(check.sample_rho_mm, check.sample_alpha_deg, answer.mm_per_deg)
        margin = np.minimum(check.margin_deg, 360.0)
        if check.snaps:
            first = check.snaps[0]
            keep = (check.sample_segment < first.segment) | ((check.sample_segment == first.segment)
                                                             & (check.sample_fraction <= first.fraction))
            ax.plot(along[keep], margin[keep], style, color=colour, lw=2, label=f"{label} (until its snap)")
            where = along[keep][-1] if keep.any() else 0.0
            ax.axvline(where, color="#b3005c", ls=":", lw=1.5, label=f"{label}: snap")
        else:
            ax.plot(along, margin, style, color=colour, lw=2, label=label)
        top = max(top, float(np.max(margin)))
    ax.axhline(answer.margin_deg, color="black", lw=1, ls="-.", label=f"margin asked ({answer.margin_deg:g} deg)")
    ax.set_xlabel(f"length along the path [mm; {answer.mm_per_deg:g} mm per deg of rotation]")
    ax.set_ylabel("snap margin [deg] (360: none within a turn)")
    ax.set_ylim(0, min(370.0, top * 1.08 + 5))
    ax.set_title(f"{design.name}: snap margin along the paths ({answer.mechanics} model)", fontsize=10)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, fontsize=8, frameon=False)
    fig.tight_layout()
    out.append(("Snap margin along the paths", save_figure(fig, folder / f"{name}_margin.png")))

    tips = np.concatenate([check.tip_mm for _, check, _, _ in paths])
    # each panel as wide as its data at one scale, the two side by side (compressed: no gap between them)
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 4.6), layout="compressed",
                             gridspec_kw={"width_ratios": np.maximum(np.ptp(tips[:, :2], axis=0), 1.0).tolist()})
    for ax, (i, j) in zip(axes, ((0, 2), (1, 2))):
        for q, (label, check, colour, style) in enumerate(paths):
            ax.plot(check.tip_mm[:, i], check.tip_mm[:, j], style, color=colour, lw=2, label=f"tip along the {label}")
            for snap in check.snaps:
                before, after = snap_tips(design.robot.tubes, snap)
                ax.annotate("", xy=(after[i], after[j]), xytext=(before[i], before[j]),
                            arrowprops=dict(arrowstyle="->", color="#b3005c", lw=1.8))
                ax.plot([before[i]], [before[j]], "o", color="#b3005c", ms=5, label="the tip's jump at a snap")
            ax.plot(check.tip_mm[0, i], check.tip_mm[0, j], "s", color="black", ms=7, label="tip at the start")
            # the straight path's end drawn larger: where both paths end alike, it shows round the planned one's
            ax.plot(check.tip_mm[-1, i], check.tip_mm[-1, j], "*", color=colour, ms=18 if q == 0 else 10,
                    label=f"tip at the end ({label})")
        ax.set_xlabel(f"{'xyz'[i]} [mm] (base frame)")
        ax.set_ylabel(f"{'xyz'[j]} [mm]")
        ax.set_title(f"seen along {'yx'[i]}: the {'xyz'[i]}-{'xyz'[j]} plane, to scale", fontsize=9)
        ax.set_aspect("equal", adjustable="box")  # to scale, the panel as wide as its data
    handles, labels = axes[0].get_legend_handles_labels()
    seen = dict(zip(labels, handles))
    fig.legend(list(seen.values()), list(seen.keys()), loc="outside lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle(f"{design.name}: the tip's trajectory along the paths ({answer.mechanics} model)", fontsize=10)
    out.append(("The tip's trajectory", save_figure(fig, folder / f"{name}_tip.png")))
    plt.close("all")
    return out


def write_path_report(design, answer, payload: dict, root) -> Path:
    folder = report_dir(root, design.name)
    name = report_name(payload)
    figures = write_path_figures(design, answer, folder, name)
    sections = [verdict_section(payload["verdict"], HEADLINE_HEADER, headline_rows(payload))]
    if payload["path"] is not None and payload["status"] != "straight":
        sections.append(("Waypoints", ("Commanded joints, in the order the robot moves through them, straight moves "
                                       "between them.\n\n" + table(["waypoint", "rho [mm]", "alpha [deg]"],
                                                                   waypoint_rows(payload)))))
    method = (
        f"The robot is followed from the state it is in at `{payload['from']['label']}`"
        + ("" if payload["from"]["label"] == "home" else " (reached from home along a straight path)")
        + f" by forward kinematics' continuation under the {payload['mechanics']} model. A path is safe when it "
        f"never snaps and every sample (every 0.5 deg / 0.25 mm; 5 deg / 2.5 mm under the rod model) keeps the margin: "
        f"{MARGIN_MEANING.replace(' (null: none within a turn)', '')}. The search runs on eq. (3): the straight path, "
        f"then each joint group in turn and retracting before turning, then a lattice search over joint values and "
        f"branches, shortened. {payload['metric']['meaning']}. Searched: {searched_words(payload['searched'])}.")
    if payload["proof"] is not None:
        method += (" Why none exists: the argument of the verdict for two tubes under eq. (3) (docs/models.md, "
                   "\"Snap margin, and when no safe path exists\").")
    sections.append(("Method", method))
    for caption, path in figures:
        sections.append((caption, f"![{caption}]({path.name})"))
    return write_report(folder / f"{name}.md",
                        f"Safe path: {design.name}", sections)


def write_path_page(design, answer, payload: dict, root) -> Path:
    """The interactive page: the verdict and the table, then the planned path frame by frame (as fk's page)."""
    from ..core.differential import margins_and_snaps
    from ..analysis.safe_path import PAGE_STEP_DEG, PAGE_STEP_MM, page_kinematics
    from .html import along_the_path, figure_html, html_table, path_figure, verdict_html, write_page

    folder = report_dir(root, design.name)
    sections = [verdict_html(payload["verdict"], HEADLINE_HEADER, headline_rows(payload))]
    if payload["path"] is not None and payload["status"] != "straight":
        sections.append(("Waypoints", html_table(["waypoint", "rho [mm]", "alpha [deg]"], waypoint_rows(payload))))
    shown = answer.path if answer.path is not None else answer.straight
    labels, fk = page_kinematics(design, answer.mechanics, shown, PAGE_STEP_DEG, PAGE_STEP_MM)
    margin, snaps = margins_and_snaps(fk)
    which = "planned" if shown is answer.path and answer.status != "straight" else "straight"
    sections.append(("Along the path", figure_html(path_figure(
        design, labels, fk, margin, snaps, f"{design.name}: the {which} path, frame by frame ({answer.mechanics} model)",
        along_the_path(fk, answer.mm_per_deg)), "path")))
    return write_page(folder / f"{report_name(payload)}.html", f"Safe path: {design.name}", sections, payload)
