"""What the figures (matplotlib) and the pages (plotly) draw alike, without loading either library."""

from __future__ import annotations

import numpy as np

TUBE_COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
                "#17becf"]  # one for each of the ten tubes a design may have


def merged_shapes(shapes):
    """(label, Shape) pairs with configurations of the same shape merged into one, under every name they have
    ("home = full_overlap")."""
    merged: list[tuple[str, object]] = []
    for label, shape in shapes:
        same = next((k for k, (_, other) in enumerate(merged) if other.p.shape == shape.p.shape
                     and np.allclose(other.p, shape.p, atol=1e-6)), None)
        if same is None:
            merged.append((label, shape))
        else:
            merged[same] = (f"{merged[same][0]} = {label}", merged[same][1])
    return merged
