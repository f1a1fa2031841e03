"""What the figures (matplotlib) and the pages (plotly) draw alike, without loading either library."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

TUBE_COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
                "#17becf"]  # one for each of the ten tubes a design may have


class ShownShape(NamedTuple):
    """A configuration a shape plot draws: its name, its ``core.kinematics.Shape`` and, where the caller has
    them, its joint values (rho [mm], alpha [deg])."""

    label: str
    shape: object
    rho_mm: tuple[float, ...] | None = None
    alpha_deg: tuple[float, ...] | None = None

    @property
    def joints(self) -> str:
        """The joint values in words ("rho = [30, 40] mm, alpha = [0, 0] deg"), empty without them."""
        if self.rho_mm is None:
            return ""
        return f"rho = [{listed(self.rho_mm)}] mm, alpha = [{listed(self.alpha_deg)}] deg"

    @property
    def described(self) -> str:
        """The name with its joint values ("home (rho = [30, 40] mm, alpha = [0, 0] deg)")."""
        return f"{self.label} ({self.joints})" if self.joints else self.label

    @property
    def joint_columns(self) -> str:
        """The joint values as a legend titled by ``JOINT_COLUMNS`` lists them ("30, 40 | 0, 0")."""
        return f"{listed(self.rho_mm)} | {listed(self.alpha_deg)}" if self.joints else ""


JOINT_COLUMNS = "rho [mm] | alpha [deg]"


def listed(values) -> str:
    """Joint values as a reader reads them: "30, 40" (to a thousandth, no trailing zeros)."""
    return ", ".join(f"{v:g}" for v in np.round(np.asarray(values, dtype=float), 3))


def merged_shapes(shapes) -> list[ShownShape]:
    """``ShownShape`` items (or (label, Shape) pairs) with configurations of the same shape merged into one,
    under every name they have ("home = full_overlap"), their joint values said once where they are the same."""
    merged: list[ShownShape] = []
    for item in shapes:
        item = ShownShape(*item)
        same = next((k for k, other in enumerate(merged) if other.shape.p.shape == item.shape.p.shape
                     and np.allclose(other.shape.p, item.shape.p, atol=1e-6)), None)
        if same is None:
            merged.append(item)
            continue
        first = merged[same]
        if first.joints == item.joints:
            merged[same] = first._replace(label=f"{first.label} = {item.label}")
        else:  # the same shape at other joint values (a turn further): each name with its own
            merged[same] = ShownShape(f"{first.described} = {item.described}", first.shape)
    return merged
