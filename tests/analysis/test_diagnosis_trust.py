"""Diagnosis an engineer can trust: nested candidates, sound held-out errors, an honest stop, the effects rigs have."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from cannula_cli.analysis.heldout import fold_assignment, heldout_blocks
from cannula_cli.analysis.diagnosis import (diagnose, indistinguishable, ranked,
                                            score_model, significantly_better)
from cannula_cli.analysis.observation import Frame
from cannula_cli.analysis.simulation import simulate
from cannula_cli.specs.loading import load_design
from cannula_cli.specs.measurements import read_measurements
from tests.analysis.test_diagnosis import assert_nested
from tests.analysis.test_lab_data import grid_path, write_file
from tests.conftest import DESIGNS

WEBSTER = DESIGNS / "webster2008.toml"
FRAME = Frame(np.array([0.05, -0.1, 0.2]), np.array([20.0, -10.0, 180.0]))
NOISE_MM = 0.1


def there_and_back(rho2_values=(40.0, 78.0), angles=range(0, 241, 40)):
    """The wire turned up, then down again, at each translation: each rotation approached from both sides."""
    path = []
    for rho2 in rho2_values:
        up = [float(a) for a in angles]
        for a in up + up[-2::-1]:
            path.append((f"r{rho2:g}_{'up' if len(path) % (2 * len(up) - 1) < len(up) else 'down'}_{a:g}",
                         np.array([30.0, rho2]), np.array([0.0, a]), ["tip", "end1", "s=15"]))
    return path


def dataset(tmp_path, values, name="d.csv", path=None):
    design = load_design(WEBSTER)
    rows = simulate(design, path or there_and_back(), "transmission", values, design.robot.known_loads, noise_mm=NOISE_MM,
                    frames=[FRAME], seed=21)
    return design, read_measurements(design, write_file(tmp_path, design, rows, name))


def test_backlash_is_found_from_a_path_that_turns_both_ways(tmp_path):
    design, data = dataset(tmp_path, {"alpha2_backlash_deg": 6.0})
    result = diagnose(design, data, noise_mm=NOISE_MM, candidates=["backlash", "angle_offset", "lengths", "precurvature"], workers=1)
    assert result.ranking[0].effects[-1] == "backlash", [(s.effects[-1], s.heldout_error_mm) for s in result.ranking]
    assert result.recommended == ["backlash"]
    assert result.final.values["alpha2_backlash_deg"] == pytest.approx(6.0, abs=0.5)
    assert result.unexplained is False
    assert_nested(result)


def test_an_effect_outside_the_candidates_ends_unexplained(tmp_path):
    design, data = dataset(tmp_path, {"alpha2_backlash_deg": 6.0})
    result = diagnose(design, data, noise_mm=NOISE_MM, candidates=["lengths", "precurvature"], workers=1)
    assert result.unexplained is True and result.unexplained_ratio > 1.3
    words = " ".join(result.explanations)
    assert "Not explained" in words and "--suggest" in words and "lengths, precurvature" in words
    assert_nested(result)


def test_without_a_noise_level_the_verdict_says_it_cannot_judge(tmp_path):
    design, data = dataset(tmp_path, {}, path=grid_path(["tip", "end1"]))  # no joint values visited twice: no repeats
    result = diagnose(design, data, candidates=["lengths"], workers=1)
    assert result.unexplained is None and result.noise_rms_mm is None
    assert any("noise level is unknown" in line for line in result.explanations)


def test_a_linearised_refit_that_leaves_its_region_is_redone_exactly(tmp_path):
    """Shrink a parameter's column of the fit's Jacobian: each fold's Gauss-Newton step then grows
    beyond any trust, and the held-out errors must come from exact refits instead."""
    design, data = dataset(tmp_path, {"alpha2_offset_deg": 5.0})
    folds = fold_assignment(data, 4, 0)
    base = score_model(design, data, ["transmission_torsion"], {}, folds, noise=(NOISE_MM, None))
    score = score_model(design, data, ["transmission_torsion", "angle_offset"], base.values, folds, noise=(NOISE_MM, None), base=base.fit)
    assert "exact refit" not in score.cv_method
    broken = dataclasses.replace(score.fit, block_jacobian=score.fit.block_jacobian.copy())
    broken.block_jacobian[:, :, 2] *= 1e-4  # alpha2_offset_deg: the data seem to barely see it
    held = heldout_blocks(design, data, broken, folds, "transmission", list(score.values), design.robot.known_loads,
                          (NOISE_MM, None))
    assert held.method.endswith("exact refit in 4 of 4 folds") and not held.diverged
    assert np.sqrt(np.mean(held.squared)) < 2.0  # in noise levels: the exact refits are sound


def test_a_diverged_candidate_is_ranked_last_and_is_nobody_s_rival():
    rng = np.random.default_rng(0)
    per_config = rng.uniform(0.5, 1.5, 20)
    good = SimpleNamespace(effects=["a"], heldout_by_configuration=per_config * 0.5, heldout_score=0.7, diverged=False)
    current = SimpleNamespace(effects=[], heldout_by_configuration=per_config, heldout_score=1.0, diverged=False)
    broken = SimpleNamespace(effects=["b"], heldout_by_configuration=np.full(20, np.inf), heldout_score=float("inf"), diverged=True)
    lucky = SimpleNamespace(effects=["c"], heldout_by_configuration=per_config * 0.1, heldout_score=0.1, diverged=True)
    order = ranked([broken, lucky, good])
    assert [s.effects[-1] for s in order] == ["a", "c", "b"]
    assert not significantly_better(lucky, current)
    assert indistinguishable([good, lucky, broken]) == []


def in_and_out(rho2_values=(45.0, 60.0, 75.0, 90.0), angles=(0.0, 90.0, 180.0)):
    """The wire pushed out and pulled back at each rotation: each translation approached from both sides."""
    path = []
    for a in angles:
        for rho2 in list(rho2_values) + list(rho2_values)[-2::-1]:
            path.append((f"a{a:g}_{len(path)}", np.array([30.0, rho2]), np.array([0.0, a]), ["tip", "end1", "s=15"]))
    return path


def test_translation_backlash_is_found_and_a_stage_that_never_reverses_is_left_out(tmp_path):
    """The wire's translation stage loses 2 mm when it reverses; the tube's stage never moves, so its
    backlash is not a candidate parameter."""
    design, data = dataset(tmp_path, {"rho2_backlash_mm": 2.0}, path=in_and_out())
    result = diagnose(design, data, noise_mm=NOISE_MM, candidates=["backlash", "lengths", "base_offset", "precurvature"],
                      workers=1)
    assert result.ranking[0].effects[-1] == "backlash", [(s.effects[-1], s.heldout_error_mm) for s in result.ranking]
    assert result.final.values["rho2_backlash_mm"] == pytest.approx(2.0, abs=0.2)
    assert "rho1_backlash_mm" not in result.final.values
    assert result.unexplained is False
    assert_nested(result)


def three_tube_there_and_back():
    """The 3-tube design's inner tubes pushed out and pulled back, and turned up and down, in one path; a band at
    s = 10 mm on the outer tube (a base offset moves every tube at once: with the tips alone a frame would mimic it)."""
    path = []
    for rho3 in (75.0, 90.0, 105.0, 90.0, 75.0):
        for a3 in (0.0, 90.0, 0.0):
            path.append((f"r{rho3:g}_a{a3:g}_{len(path)}", np.array([20.0, 45.0, rho3]), np.array([0.0, 40.0, a3]),
                         ["tip", "end1", "end2", "s=10"]))
    return path


@pytest.mark.parametrize("hidden, effect, expected", [
    ({"base_offset_mm": 3.0}, "base_offset", {"base_offset_mm": 3.0}),
    ({"rho3_backlash_mm": 2.0}, "backlash", {"rho3_backlash_mm": 2.0}),
])
@pytest.mark.slow
def test_three_tube_effects_of_real_rigs_are_found(tmp_path, hidden, effect, expected):
    design = load_design(DESIGNS / "three_tube.toml")
    rows = simulate(design, three_tube_there_and_back(), "transmission", hidden, design.robot.known_loads, noise_mm=NOISE_MM,
                    frames=[FRAME], seed=23)
    data = read_measurements(design, write_file(tmp_path, design, rows, "three.csv"))
    result = diagnose(design, data, noise_mm=NOISE_MM, candidates=["backlash", "base_offset", "lengths", "precurvature"], workers=1)
    assert result.ranking[0].effects[-1] == effect or effect in indistinguishable(result.ranking), \
        [(s.effects[-1], s.heldout_error_mm) for s in result.ranking]
    values = result.final.values
    if effect == "base_offset" and "base_offset_mm" not in values:
        # lengths contains base_offset (every tube's zero offset equal): the data may rank either first
        assert np.ptp([values[f"rho{i}_offset_mm"] for i in (1, 2, 3)]) < 0.5, values
        values = {"base_offset_mm": float(np.mean([values[f"rho{i}_offset_mm"] for i in (1, 2, 3)]))}
    for name, value in expected.items():
        assert values[name] == pytest.approx(value, abs=0.3), result.final.values
    assert result.unexplained is False
    assert_nested(result)
