"""Designs at the design rules' bounds (10 tubes, 60 sections) work in every command; beyond them they are refused."""

import json

import pytest

from tests.cli.test_hardening import assert_refused, run
from tests.many_tubes import nested_design_text


def write(tmp_path, text, name="many.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("n, sections, words", [
    (11, 1, ["tubes", "11 given; at most 10"]),
    (2, 21, ["tubes[0] (t1).sections", "21 given; at most 20"]),
    (4, 16, ["tubes", "64 sections in all; at most 60"]),
])
def test_more_tubes_or_sections_than_the_rules_bound_are_refused(tmp_path, n, sections, words):
    path = write(tmp_path, nested_design_text(n, sections))
    assert_refused(run("check", path), str(path), *words)


@pytest.mark.slow
def test_ten_tubes_work_from_check_to_calibrate(tmp_path):
    design = write(tmp_path, nested_design_text(10))
    assert run("check", design).exit_code == 0
    fk = run("fk", design, "--report", "--reports-dir", tmp_path / "reports")
    assert fk.exit_code == 0, fk.output
    assert "t10" in fk.stdout
    plan = tmp_path / "plan.csv"
    planned = run("plan", design, "--effects", "precurvature", "--budget", "12", "-o", plan, "-q")
    assert planned.exit_code == 0 and "only" not in planned.stderr, planned.output
    measured = tmp_path / "m.csv"
    simulated = run("simulate", design, plan, "-o", measured, "--noise-mm", "0.1", "--effects", "precurvature",
                    "--set", "curvature2_scale=1.1", "--frame", "identity", "-q")
    assert simulated.exit_code == 0, simulated.output
    fitted = run("calibrate", design, measured, "--fit", "curvature2_scale", "--frame", "as-measured", "--json", "-q")
    assert fitted.exit_code == 0, fitted.output
    fitted_scale = json.loads(fitted.stdout)["models"][0]["parameters"]["curvature2_scale"]
    assert fitted_scale["ci95_low"] < 1.1 < fitted_scale["ci95_high"], fitted_scale
    swept = run("bifurcation", design, "--sweep", "--against", "9", "--overlap", "5:8:1", "-q")
    assert swept.exit_code == 0, swept.output


def test_a_sweep_whose_limits_reach_no_overlap_says_so(tmp_path):
    design = write(tmp_path, nested_design_text(10))
    assert_refused(run("bifurcation", design, "--sweep"), "--overlap", "no curved overlap", "tube 1 (t1)")


@pytest.mark.slow
def test_ten_tubes_of_six_sections_are_reviewed_and_diagnosed(tmp_path):
    design = write(tmp_path, nested_design_text(10, 6))
    reviewed = run("review", design, "--reports-dir", tmp_path / "reports", "-q")
    assert reviewed.exit_code in (0, 1), reviewed.output
    assert reviewed.exception is None or isinstance(reviewed.exception, SystemExit)
    plan = tmp_path / "plan.csv"
    assert run("plan", design, "--effects", "precurvature", "--budget", "12", "-o", plan, "-q").exit_code == 0
    measured = tmp_path / "m.csv"
    assert run("simulate", design, plan, "-o", measured, "--noise-mm", "0.1", "--repeats", "2", "-q").exit_code == 0
    diagnosed = run("diagnose", design, measured, "--folds", "3", "-q")
    assert diagnosed.exit_code == 0, diagnosed.output


def test_ten_tubes_are_computed_and_planned(tmp_path):
    design = write(tmp_path, nested_design_text(10))
    fk = run("fk", design, "--config", "bent", "--json")
    assert fk.exit_code == 0, fk.output
    assert len(json.loads(fk.stdout)["configurations"][-1]["psi_deg"]) == 10
    planned = run("plan", design, "--effects", "lengths", "--budget", "2", "--candidates", "20", "-o", tmp_path / "p.csv", "--json")
    assert planned.exit_code == 0, planned.output
    assert json.loads(planned.stdout)["planned"] == 2
