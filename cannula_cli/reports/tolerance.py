"""Tolerance results: JSON, tornado and histogram plots, markdown."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis.tolerance import Propagation
from .markdown import report_dir, table, write_report

PAPER_RANGES = {"b1_per_m": (3.36, 7.06), "b2": (3.14, 8.45), "beta_per_m": (-41.45, -29.41), "B": (0.630, 4.33)}


def tolerance_payload(design, result: Propagation, spread=None) -> dict:
    payload = {
        "design": design.name,
        "convention": "a stated range is +-1 sigma about its middle (the paper's)" if result.distribution == "paper"
        else "a stated range is a uniform distribution (sigma = half-range / sqrt 3)",
        "quantities": [{"name": q.name, "nominal": q.nominal, "low": q.low, "high": q.high, "unit": q.unit,
                        "sigma": q.sigma(result.distribution)} for q in result.quantities.items],
        "parameters": {r.name: {"nominal": r.nominal, "sigma": r.sigma, "low": r.low, "high": r.high,
                                "mc_low": _f(r.mc_low), "mc_high": _f(r.mc_high)} for r in result.ranges},
        "contributions": result.contributions,
    }
    if spread is not None:
        payload["tip_spread_mm"] = {
            name: {"nominal_tip_mm": nominal.tolist(), "sigma_xyz_mm": tips.std(axis=0).tolist() if len(tips) else None,
                   "sigma_radial_mm": float(np.sqrt(np.mean(np.sum((tips - tips.mean(axis=0)) ** 2, axis=1)))) if len(tips) else None,
                   "samples": int(len(tips)), "unreachable_samples": int(dropped)}
            for name, (nominal, tips, dropped) in spread.items()
        }
    return payload


def _f(x):
    return None if x is None or np.isnan(x) else float(x)


def headline_parameters(result: Propagation) -> list[str]:
    """The parameters a report leads with: the paper's four for two tubes, each pair's beta and B beyond."""
    names = list(result.contributions)
    two_tube = [n for n in ("b1_per_m", "b2", "beta_per_m", "B") if n in names]
    return two_tube or [n for n in names if n.startswith(("beta_", "B_"))][:4] or names[:4]


_PARAMETER_WORDS = {"b1": "b1 = c3/c1, eq. (7)", "b2": "b2 = c1/c2, torsional stiffness ratio",
                    "beta": "the bifurcation parameter beta", "B": "the bending stiffness ratio B",
                    "critical_overlap": "the critical overlap", "snap_full_overlap": "the snap at full overlap"}
_QUANTITY_WORDS = {"E_GPa": "Young's modulus", "G_GPa": "shear modulus", "poisson": "Poisson's ratio",
                   "od_mm": "outer diameter", "id_mm": "inner diameter", "transmission_mm": "transmission length",
                   "length_mm": "length", "curvature_per_mm": "curvature"}


def parameter_symbol(name: str) -> str:
    """A parameter's symbol without its unit: "beta", "beta (tubes 1-2)", "c2"."""
    base = name
    for suffix in ("_Nmm_per_rad", "_per_m", "_mm", "_deg"):
        base = base.removesuffix(suffix)
    stem, _, pair = base.rpartition("_")
    if stem and len(pair) == 2 and pair.isdigit():
        return f"{stem} (tubes {pair[0]}-{pair[1]})"
    return base


def parameter_words(name: str) -> str:
    """A parameter in words with its unit, for a title: "the bifurcation parameter beta [1/m]"."""
    symbol = parameter_symbol(name)
    stem, _, pair = symbol.partition(" (")
    if stem in _PARAMETER_WORDS:
        words = _PARAMETER_WORDS[stem] + (f" ({pair}" if pair else "")
    elif stem.startswith("c") and stem[1:].isdigit():
        words = f"torsional stiffness c{stem[1:]} of tube {stem[1:]}'s transmission"
    else:
        words = symbol
    return f"{words} [{unit_of(name)}]"


def quantity_words(name: str, unit: str) -> str:
    """A toleranced quantity (``Quantity.name``, "tube 2 (wire) E_GPa") in words with its unit: "tube 2 (wire)
    Young's modulus [GPa]"."""
    field = name.rpartition(" ")[2]
    return name.removesuffix(field) + _QUANTITY_WORDS.get(field, field) + ("" if unit == "-" else f" [{unit}]")


def share_words(share: float) -> str:
    """A share of variance, to the digit that keeps a small one from reading 0 %."""
    return f"{100 * share:.0f} %" if share >= 0.01 else f"{100 * share:.1f} %"


def plot_tornado(design, result: Propagation, names, path) -> Path:
    """Each tolerance moved to its low and its high end alone: the signed change of each parameter
    (first order, eq. 13), largest at the top; tolerances below 0.1 % of the variance left out."""
    from .figures import save_figure, plt  # matplotlib loads only when a figure is drawn

    quantities = result.quantities.items
    index = {q.name: k for k, q in enumerate(quantities)}
    parameter_names = list(result.contributions)
    shown = max(sum(1 for v in result.contributions[n].values() if v >= 0.001) for n in names)
    columns = min(2, len(names))  # two panels a row: each needs the width of its long tolerance labels
    rows = int(np.ceil(len(names) / columns))
    fig, axes = plt.subplots(rows, columns, figsize=(7.5 * columns, (0.42 * shown + 1.6) * rows + 1.2), squeeze=False,
                             layout="constrained")
    for ax in axes.flat[len(names):]:
        ax.set_visible(False)
    for ax, name in zip(axes.flat, names):
        row = result.jacobian[parameter_names.index(name)]
        shares = {q: v for q, v in result.contributions[name].items() if v >= 0.001}
        order = sorted(shares, key=shares.get)
        low = [row[index[q]] * (quantities[index[q]].low - quantities[index[q]].nominal) for q in order]
        high = [row[index[q]] * (quantities[index[q]].high - quantities[index[q]].nominal) for q in order]
        y = np.arange(len(order))
        ax.barh(y, low, color="#1f77b4", label="quantity at the low end of its tolerance")
        ax.barh(y, high, color="#ff7f0e", label="quantity at the high end")
        ax.axvline(0, color="k", lw=0.8)
        ax.set_yticks(y)
        ax.set_yticklabels([f"{quantity_words(q, quantities[index[q]].unit)} ({share_words(shares[q])})" for q in order], fontsize=9)
        ax.set_xlabel(f"change of {parameter_symbol(name)} [{unit_of(name)}]")
        ax.set_title(parameter_words(name), fontsize=11)
        ax.grid(True, axis="x", alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=2, fontsize=9, frameon=False)
    fig.suptitle(f"{design.name}: what each tolerance does to each parameter\n(first order, eq. 13; "
                 f"share of variance in brackets, tolerances below 0.1 % of it left out)", fontsize=12)
    return save_figure(fig, path)


def unit_of(name: str) -> str:
    """The unit a parameter's name states (b2 and B are pure numbers)."""
    for suffix, unit in (("_Nmm_per_rad", "N mm/rad"), ("_per_m", "1/m"), ("_mm", "mm"), ("_deg", "deg")):
        if name.endswith(suffix):
            return unit
    return "-"


def density_unit(unit: str) -> str:
    """The unit of a probability density over a quantity of ``unit``: per (1/m) is m."""
    if unit == "-":
        return "-"
    return unit[2:] if unit.startswith("1/") else f"1/{unit}"


HISTOGRAM_QUANTILES = (0.005, 0.995)  # a ratio of random stiffnesses has heavy tails: the axes show the middle 99 %


def plot_histograms(design, result: Propagation, names, path) -> Path:
    """The Monte Carlo samples of each parameter, with the first-order range, the samples' own and the paper's drawn
    as bars above them, one height each, so that none hides another."""
    from .figures import save_figure, plt  # matplotlib loads only when a figure is drawn

    fig, axes = plt.subplots(1, len(names), figsize=(4.8 * len(names), 4.8), squeeze=False, layout="constrained")
    low_q, high_q = HISTOGRAM_QUANTILES
    for ax, name in zip(axes[0], names):
        r = result.parameter(name)
        v = result.samples[name]
        v = v[np.isfinite(v)]
        lo, hi = np.quantile(v, [low_q, high_q])
        lo, hi = min(lo, r.low), max(hi, r.high)
        paper = PAPER_RANGES.get(name) if design.name == "webster2008" else None
        if paper:
            lo, hi = min(lo, paper[0]), max(hi, paper[1])
        outside = float(np.mean((v < lo) | (v > hi)))
        heights, _, _ = ax.hist(v[(v >= lo) & (v <= hi)], bins=80, range=(lo, hi), density=True, color="#9ecae1",
                                label=f"Monte Carlo ({len(v):,} samples; {100 * outside:.1f} % beyond the axis)")
        top = float(np.max(heights))
        bars = [((r.low, r.high), "#d62728", "first order, +-1 sigma"),
                ((r.mc_low, r.mc_high), "k", "Monte Carlo, 15.9 to 84.1 %")]
        if paper:
            bars.append((paper, "#2ca02c", "the paper's range (Sec. VI-B)"))
        for k, ((a, b), colour, label) in enumerate(bars):
            y = top * (1.1 + 0.1 * k)
            ax.plot([a, b], [y, y], "-|", color=colour, lw=2.5, ms=10, mew=2, label=label, solid_capstyle="butt")
        unit = unit_of(name)
        ax.set_xlim(lo, hi)
        ax.set_ylim(0, top * (1.15 + 0.1 * len(bars)))
        ax.set_xlabel(f"{parameter_symbol(name)} [{unit}]")
        ax.set_ylabel(f"probability density [{density_unit(unit)}]")
        ax.set_title(parameter_words(name), fontsize=10)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=9, frameon=False)
    fig.suptitle(f"{design.name}: parameter distributions from the tolerances (axes: the middle 99 % of the samples)")
    return save_figure(fig, path)


def write_tolerance_report(design, result: Propagation, payload, root) -> Path:
    folder = report_dir(root, design.name)
    main = headline_parameters(result)
    plot_tornado(design, result, main, folder / "tolerance_tornado.png")
    if result.samples:
        plot_histograms(design, result, main, folder / "tolerance_histograms.png")
    rows = []
    for r in result.ranges:
        paper = PAPER_RANGES.get(r.name) if design.name == "webster2008" else None
        rows.append([r.name, f"{r.nominal:.4g}", f"{r.sigma:.3g}", f"{r.low:.4g} to {r.high:.4g}",
                     "-" if np.isnan(r.mc_low) else f"{r.mc_low:.4g} to {r.mc_high:.4g}",
                     f"{paper[0]} to {paper[1]}" if paper else "-"])
    text = (
        f"Convention: {payload['convention']}. First-order ranges are nominal +- sigma from eq. (13), "
        "Omega_b = J Omega J^T, with the Jacobian by complex-step differentiation (exact to rounding). "
        "Monte Carlo ranges are the 15.9th to 84.1st percentiles, the same band for a normal distribution.\n\n"
        + table(["parameter", "nominal", "sigma", "first order", "Monte Carlo", "paper (Sec. VI-B)"], rows)
    )
    sections = [("Ranges", text)]
    if "B" in result.contributions:
        p = [r.name for r in result.ranges].index("B")
        sigma = np.array([q.sigma(result.distribution) for q in result.quantities.items])
        worst = float(np.sum(np.abs(result.jacobian[p]) * sigma))
        B = result.parameter("B")
        sections.append(("About B", (
            f"The same assumptions give B = {B.low:.3f} to {B.high:.3f} (root-sum-square of the first-order terms). "
            f"The paper's 0.630 to 4.33 is about twice as wide and does not follow from them; adding the first-order "
            f"terms linearly (a worst case) gives {B.nominal - worst:.3f} to {B.nominal + worst:.3f}, much closer, "
            "so the paper most likely combined the tolerances of B that way. B depends on E1/E2 and the four "
            "diameters only; its width is dominated by the two moduli."
        )))
    dominant = []
    for name in main:
        top, share = result.dominant(name)
        dominant.append([name, top, f"{100 * share:.1f} %{' each' if ' and ' in top else ''}"])
    sections.append(("Which tolerance to tighten", table(["parameter", "dominant tolerance", "share of variance"], dominant)
                     + "\n\n![tornado](tolerance_tornado.png)"))
    if result.samples:
        sections.append(("Distributions", "![histograms](tolerance_histograms.png)"))
    if "tip_spread_mm" in payload:
        rows = [[name, ", ".join(f"{x:.1f}" for x in v["nominal_tip_mm"]),
                 "-" if v["sigma_xyz_mm"] is None else ", ".join(f"{x:.2f}" for x in v["sigma_xyz_mm"]),
                 "-" if v["sigma_radial_mm"] is None else f"{v['sigma_radial_mm']:.2f}", v["samples"], v["unreachable_samples"]]
                for name, v in payload["tip_spread_mm"].items()]
        sections.append(("Tip position spread (Monte Carlo through the forward kinematics)",
                         table(["configuration", "nominal tip [mm]", "1-sigma x, y, z [mm]", "RMS distance [mm]", "samples", "unreachable"], rows)))
    return write_report(folder / "tolerance.md", f"Tolerances: {design.name}", sections)
