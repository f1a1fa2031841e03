"""The loop's comparison: JSON, the error-falling figure first, markdown."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis.compare import Comparison
from .diagnosis import branch_change_records
from .markdown import report_dir, table, write_report


def compare_payload(result: Comparison) -> dict:
    data = result.data
    models = []
    for m in result.models:
        score = m.score
        models.append({
            "label": m.label, "design": m.design.name, "mechanics": score.mechanics, "effects": score.effects,
            "parameters": score.values, "train_error_mm": score.train_error_mm, "heldout_error_mm": score.heldout_error_mm,
            "heldout_over_noise": None if result.noise_rms_mm is None else score.heldout_error_mm / result.noise_rms_mm,
            "per_marker": {k: {"train_rms_mm": a, "heldout_rms_mm": b} for k, (a, b) in m.per_marker_mm.items()},
            "heldout_by_configuration_mm": dict(zip(result.configurations, m.heldout_by_configuration_mm.tolist())),
            "branch_changes": branch_change_records(score),
        })
    return {"measurements": data.source, "configurations": data.configuration_count, "points": len(data.markers),
            "noise_rms_mm": result.noise_rms_mm, "noise_source": result.noise_source, "models": models,
            "errors": ("RMS point distances [mm]; held-out: repeated folds of whole configurations, the same for every "
                       "design; a configuration whose held-out prediction changed branch (next to a snap) has no held-out "
                       "error (null) and is left out of its design's held-out figures")}


def write_compare_report(result: Comparison, payload: dict, root) -> Path:
    from .figures import plot_error_falling

    folder = report_dir(root, "compare_" + Path(result.data.source).stem)
    labels = [m.label for m in result.models]
    figure = plot_error_falling(
        f"{Path(result.data.source).name}: the error under each design", labels,
        [m.score.train_error_mm for m in result.models], [m.score.heldout_error_mm for m in result.models],
        np.array([m.heldout_by_configuration_mm for m in result.models]), result.configurations,
        result.noise_rms_mm, result.noise_source.split(":")[0], folder / "compare_error_falling.png")
    rows = [[m["label"], ", ".join(m["effects"]) or "-", f"{m['train_error_mm']:.3f}", f"{m['heldout_error_mm']:.3f}",
             "-" if m["heldout_over_noise"] is None else f"{m['heldout_over_noise']:.2f}"] for m in payload["models"]]
    markers = sorted({k for m in payload["models"] for k in m["per_marker"]})
    marker_rows = [[m["label"]] + [f"{m['per_marker'][k]['train_rms_mm']:.3f} / {m['per_marker'][k]['heldout_rms_mm']:.3f}"
                                   for k in markers] for m in payload["models"]]
    noise = "unknown" if result.noise_rms_mm is None else f"{result.noise_rms_mm:.3f} mm RMS ({result.noise_source})"
    sections = [
        ("The error falling", f"![the error under each design]({figure.name})"),
        ("Models", f"`{payload['measurements']}`: {payload['configurations']} configurations, {payload['points']} points; "
                   f"noise {noise}. {payload['errors']}.\n\n"
                   + table(["design", "effects", "train RMS [mm]", "held-out RMS [mm]", "held-out / noise"], rows)),
        ("Per marker (train / held-out RMS [mm])", table(["design"] + markers, marker_rows)),
    ]
    changed = [f"{m['label']}: " + "; ".join(b["words"] for b in m["branch_changes"]) for m in payload["models"] if m["branch_changes"]]
    if changed:
        sections.append(("Configurations next to a snap", "Held out, these configurations were predicted on another "
                         "branch than the design's full fit: which side of a snap they land on is a branch question, so "
                         "they are left out of the held-out figures.\n\n" + "\n".join(f"- {line}" for line in changed)))
    return write_report(folder / "compare.md", f"The loop on {Path(result.data.source).name}", sections)
