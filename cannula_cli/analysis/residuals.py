"""Where a calibrated model fails: residuals against joint and derived variables, in words.

Variables per measured point: each tube's rho_i [mm] and alpha_i [deg], and
for i >= 2 the relative rotation alpha_i - alpha_1 [deg] (what winds up the
transmissions, Sec. V). A variable that does not vary in the data is left
out. Association is Spearman's rank correlation, which needs no model of the
shape of the trend.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..specs.measurements import MeasurementSet

STRONG_TREND = 0.5  # |Spearman| of an error against a joint variable that reads as a trend


def marker_words(marker: str) -> str:
    """A marker's name in a sentence: "the tip", "the end1 marker".

    >>> marker_words("end1")
    'the end1 marker'
    """
    return "the tip" if marker == "tip" else f"the {marker} marker"


@dataclass(frozen=True)
class Variable:
    name: str  # e.g. "alpha2_deg - alpha1_deg"
    label: str  # for axes, e.g. "relative rotation alpha2 - alpha1 [deg]"
    values: np.ndarray  # (M,) one per measured point


def point_variables(data: MeasurementSet) -> list[Variable]:
    """Joint and derived variables at every measured point, those that vary only."""
    w = data.point_waypoint
    rho, alpha = data.rho_mm[w], data.alpha_deg[w]
    n = rho.shape[1]
    out = []
    for i in range(n):
        out.append(Variable(f"rho{i + 1}_mm", f"rho{i + 1} [mm]", rho[:, i]))
        out.append(Variable(f"alpha{i + 1}_deg", f"alpha{i + 1} [deg]", alpha[:, i]))
    for i in range(1, n):
        relative = Variable(f"alpha{i + 1}_deg - alpha1_deg", f"relative rotation alpha{i + 1} - alpha1 [deg]",
                            alpha[:, i] - alpha[:, 0])
        if np.ptp(alpha[:, 0]) == 0:  # alpha1 held: the relative rotation is alpha_i itself, named for what it does
            out = [v for v in out if v.name != f"alpha{i + 1}_deg"]
        out.append(relative)
    return [v for v in out if np.ptp(v.values) > 0]


@dataclass(frozen=True)
class Trend:
    variable: Variable
    marker: str
    spearman: float
    low_mean_mm: float  # mean error over the lower half of the variable's range
    high_mean_mm: float


def error_trends(data: MeasurementSet, distances_mm: np.ndarray) -> list[Trend]:
    """For each marker and variable, how the error follows the variable, strongest first."""
    names = np.array([m.name for m in data.markers])
    trends = []
    for marker in data.marker_names:
        mask = names == marker
        for v in point_variables(data):
            x, d = v.values[mask], distances_mm[mask]
            if x.size < 3 or np.ptp(x) == 0 or np.ptp(d) == 0:
                continue
            r = spearman(x, d)
            middle = 0.5 * (x.min() + x.max())
            low, high = d[x <= middle], d[x > middle]
            trends.append(Trend(v, marker, r, float(low.mean()) if low.size else np.nan,
                                float(high.mean()) if high.size else np.nan))
    trends.sort(key=lambda t: -abs(t.spearman) if np.isfinite(t.spearman) else 0.0)
    return trends


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation: Pearson's of the ranks, ties at their mean rank (scipy.stats.spearmanr's
    statistic, without the half second scipy.stats takes to load)."""
    rx, ry = _ranks(np.asarray(x, dtype=float)), _ranks(np.asarray(y, dtype=float))
    rx, ry = rx - rx.mean(), ry - ry.mean()
    return float(np.sum(rx * ry) / np.sqrt(np.sum(rx * rx) * np.sum(ry * ry)))


def _ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..N, tied values sharing their mean rank."""
    order = np.argsort(x, kind="stable")
    ordered = x[order]
    first = np.flatnonzero(np.r_[True, ordered[1:] != ordered[:-1]])
    last = np.r_[first[1:], len(x)]
    ranks = np.empty(len(x))
    ranks[order] = np.repeat(0.5 * (first + 1 + last), last - first)
    return ranks


def configuration_errors(data: MeasurementSet, distances_mm: np.ndarray) -> list[tuple[str, float]]:
    """(configuration label, mean error over its markers) [mm], worst first."""
    out = []
    for k in np.unique(data.point_waypoint):
        mask = data.point_waypoint == k
        out.append((data.labels[k], float(distances_mm[mask].mean())))
    return sorted(out, key=lambda item: -item[1])


def failure_summary(data: MeasurementSet, distances_mm: np.ndarray, noise_mm: float | None = None) -> list[str]:
    """Plain sentences on where the error concentrates."""
    names = np.array([m.name for m in data.markers])
    by_marker = {m: float(distances_mm[names == m].mean()) for m in data.marker_names}
    worst_marker = max(by_marker, key=by_marker.get)
    lines = [f"The error is largest at the {worst_marker} marker (mean {by_marker[worst_marker]:.2f} mm); "
             + ", ".join(f"{m} {e:.2f} mm" for m, e in by_marker.items() if m != worst_marker) + "."
             if len(by_marker) > 1 else f"Mean error at the {worst_marker} marker: {by_marker[worst_marker]:.2f} mm."]
    trends = [t for t in error_trends(data, distances_mm) if t.marker == worst_marker]
    strong = [t for t in trends if abs(t.spearman) >= STRONG_TREND]
    if strong:
        t = strong[0]
        direction = "grows" if t.spearman > 0 else "falls"
        lines.append(
            f"The {worst_marker} error {direction} with {t.variable.label} (Spearman {t.spearman:+.2f}): "
            f"mean {t.low_mean_mm:.2f} mm over the lower half of its range, {t.high_mean_mm:.2f} mm over the upper half."
        )
    elif trends:
        lines.append(f"The {worst_marker} error follows no joint variable closely "
                     f"(strongest: {trends[0].variable.label}, Spearman {trends[0].spearman:+.2f}).")
    worst = configuration_errors(data, distances_mm)[:3]
    lines.append("Worst configurations: " + ", ".join(f"{label} ({e:.2f} mm)" for label, e in worst) + ".")
    if noise_mm is not None:
        # the mean distance of 3-D Gaussian noise with sigma s per coordinate is 2 s sqrt(2/pi)
        expected = 2.0 * noise_mm * np.sqrt(2.0 / np.pi)
        mean = float(distances_mm.mean())
        verdict = "at the noise level" if mean <= 1.3 * expected else f"{mean / expected:.1f} times what the noise alone gives"
        lines.append(f"Mean error {mean:.2f} mm against {expected:.2f} mm expected from {noise_mm:.3g} mm noise per coordinate: {verdict}.")
    return lines
