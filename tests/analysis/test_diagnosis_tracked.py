"""A diagnosis that survives a rig's tracked file: two sessions, repeats, orientations, a failing candidate."""

import numpy as np
import pytest

import cannula_cli.analysis.diagnosis as diagnosis_module
from cannula_cli.analysis.diagnosis import diagnose
from cannula_cli.analysis.simulation import simulate
from cannula_cli.specs.loading import load_design
from cannula_cli.specs.measurements import read_measurements
from tests.analysis.test_lab_data import FRAME_A, FRAME_B, WEBSTER, write_file


def _tracked_rig(tmp_path):
    """Two sessions of tip and end1 poses, 4 frames per visit, a hidden 5 deg zero offset of the wire."""
    design = load_design(WEBSTER)
    path = []
    for rho2 in (40.0, 70.0):
        path += [(f"r{rho2:g}_a{a}", np.array([30.0, rho2]), np.array([0.0, float(a)]), ["tip", "end1"])
                 for a in range(0, 300, 50)]
    path += [(f"both_{a}", np.array([30.0, 60.0]), np.array([float(a), float(a) + 60.0]), ["tip", "end1"])
             for a in (-120, 0, 120)]
    rows = simulate(design, path, "transmission", {"alpha2_offset_deg": 5.0}, design.robot.known_loads, noise_mm=0.05,
                    noise_deg=0.1, frames=[FRAME_A, FRAME_B], repeats=4, seed=9)
    return design, read_measurements(design, write_file(tmp_path, design, rows, "tracked.csv"))


@pytest.mark.slow
def test_a_two_session_tracked_file_runs_to_its_verdict_with_session_folds(tmp_path):
    design, data = _tracked_rig(tmp_path)
    result = diagnose(design, data, workers=1, candidates=["angle_offset", "lengths", "precurvature"])
    assert result.recommended == ["angle_offset"]
    assert not result.unexplained
    assert result.final.heldout_error_deg is not None and result.final.heldout_error_deg < 0.5
    assert len(result.session_folds) == len(result.steps) and all(len(f) == 2 for f in result.session_folds)
    final_folds = result.session_folds[-1]
    assert all(f.mean_mm < 0.2 for f in final_folds)
    assert max(f.mean_mm for f in result.session_folds[0]) > 1.5 * max(f.mean_mm for f in final_folds)
    assert any("each session held out" in line for line in result.explanations)


def test_a_candidate_that_fails_numerically_is_reported_and_the_ladder_goes_on(tmp_path, monkeypatch):
    design, data = _tracked_rig(tmp_path)
    real = diagnosis_module.score_model

    def failing(design_, data_, effects, *args, **kwargs):
        if effects and effects[-1] == "lengths":
            raise np.linalg.LinAlgError("SVD did not converge")
        return real(design_, data_, effects, *args, **kwargs)

    monkeypatch.setattr(diagnosis_module, "score_model", failing)
    said = []
    result = diagnose(design, data, workers=1, candidates=["angle_offset", "lengths"], progress=said.append)
    assert result.recommended == ["angle_offset"]
    assert [f.effect for f in result.failed] == ["lengths"] and "SVD did not converge" in result.failed[0].reason
    assert any("lengths failed" in line for line in said)
    assert any("held-out" in line and " mm RMS" in line and " deg RMS" in line for line in said)
    assert any("failed numerically" in line for line in result.explanations)
