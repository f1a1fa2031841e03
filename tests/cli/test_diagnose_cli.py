import json

import pytest
from typer.testing import CliRunner

from cannula_cli.cli.app import app
from cannula_cli.specs.loading import load_design
from tests.conftest import DESIGNS
from tests.simulated import rich_protocol, simulate, write_measurements

runner = CliRunner()
WEBSTER = DESIGNS / "webster2008.toml"


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def offset_csv(tmp_path_factory):
    rows = simulate(load_design(WEBSTER).robot.tubes, rich_protocol(), markers=("tip", "end1", "s=15", "s=60"), noise_mm=0.1, seed=5,
                    alpha_offset_deg=[0.0, 8.0])
    return write_measurements(tmp_path_factory.mktemp("d") / "offset.csv", rows)


@pytest.fixture(scope="module")
def diagnosed(offset_csv, tmp_path_factory):
    folder = tmp_path_factory.mktemp("out")
    result = run("diagnose", WEBSTER, offset_csv, "--noise-mm", "0.1", "--effects", "angle_offset,lengths,stiffness",
                 "--json", "--report", "--reports-dir", folder / "reports", "--save", folder / "diagnosed.toml")
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout), folder


def test_json_has_steps_ranking_and_recommendation(diagnosed):
    payload, _ = diagnosed
    for step in payload["steps"]:
        assert set(step) >= {"effects", "parameters", "train_error_mm", "heldout_error_mm", "criterion"}
    assert [r["effect"] for r in payload["ranking"]][0] == "angle_offset"
    assert payload["recommended"] == ["angle_offset"]
    assert payload["steps"][-1]["parameters"]["alpha2_offset_deg"] == pytest.approx(8.0, abs=1.0)
    assert 'effects = ["transmission_torsion", "angle_offset"]' in payload["snippet"]


def test_report_has_the_ladder_and_every_plot(diagnosed):
    _, folder = diagnosed
    text = (folder / "reports" / "webster2008" / "diagnosis_offset.md").read_text()  # named by its data: offset.csv
    for part in ("## Verdict", "## First step's candidates", "## Design-file snippet"):
        assert part in text
    # the report opens with its verdict and the ladder's table
    assert text.index("## Verdict") < text.index("Recommended: angle_offset.") < text.index("| step |") \
        < text.index("## The error falling")
    for png in ("diagnosis_offset_ladder.png", "diagnosis_offset_ranking.png", "diagnosis_offset_residuals.png"):
        assert (folder / "reports" / "webster2008" / png).stat().st_size > 10_000 and f"]({png})" in text


def test_the_saved_design_recalibrates_to_the_same_number(diagnosed, offset_csv):
    payload, folder = diagnosed
    saved = folder / "diagnosed.toml"
    again = json.loads(run("calibrate", saved, offset_csv, "--json").stdout)
    assert set(again["parameters"]) == set(payload["steps"][-1]["parameters"])
    for name, value in payload["steps"][-1]["parameters"].items():
        assert again["parameters"][name]["value"] == pytest.approx(value, rel=1e-3, abs=1e-3)
    fk = json.loads(run("fk", saved, "--json").stdout)
    assert fk["calibrated_parameters"]["alpha2_offset_deg"] == pytest.approx(payload["steps"][-1]["parameters"]["alpha2_offset_deg"])


def test_data_the_model_explains_gets_nothing(tmp_path):
    rows = simulate(load_design(WEBSTER).robot.tubes, rich_protocol(), noise_mm=0.1, seed=7)
    csv = write_measurements(tmp_path / "plain.csv", rows)
    result = run("diagnose", WEBSTER, csv, "--noise-mm", "0.1", "--effects", "precurvature,lengths,angle_offset,stiffness,backlash")
    assert result.exit_code == 0, result.output
    assert "recommended: nothing" in result.stdout and "No effect is added" in " ".join(result.stdout.split())


@pytest.mark.parametrize("args, expected", [
    (("--effects", "magnetism"), "--effects: unknown effect 'magnetism': neither built in"),
    (("--folds", "1"), "--folds: 1: expected 2 to 50"),
    (("--noise-mm", "0"), "--noise-mm: 0 mm: expected 0.0001 to 100 mm"),
    (("--suggest", "-1"), "--suggest: -1: expected 0 to 100"),
    (("--workers", "2", "--scheduler", "tcp://127.0.0.1:1"), "--workers: 2 with --scheduler tcp://127.0.0.1:1: the cluster's"),
])
def test_bad_options_exit_2(offset_csv, args, expected):
    result = run("diagnose", WEBSTER, offset_csv, *args)
    assert result.exit_code == 2 and expected in result.stderr


@pytest.mark.slow  # a diagnosis and a search for separating configurations: 11 s
def test_suggest_writes_a_measurement_plan(offset_csv, tmp_path):
    plan = tmp_path / "plan.csv"
    result = run("diagnose", WEBSTER, offset_csv, "--noise-mm", "0.1", "--effects", "lengths,stiffness", "--suggest", "3",
                 "--plan-out", plan, "--json")
    assert result.exit_code == 0, result.output
    suggestion = json.loads(result.stdout)["suggestion"]
    assert len(suggestion["configurations"]) == 3 and set(suggestion["between"]) == {"lengths", "stiffness"}
    lines = plan.read_text().splitlines()
    assert lines[0] == "config,rho1_mm,alpha1_deg,rho2_mm,alpha2_deg,marker,x_mm,y_mm,z_mm"
    assert sum(line.startswith("suggested_") for line in lines) == 3 * 2  # tip and end1 at each


def test_plan_command_beats_random_and_writes_its_plan(tmp_path):
    out = tmp_path / "plan.csv"
    result = run("plan", WEBSTER, "--effects", "transmission_torsion,precurvature", "--budget", "4", "--candidates", "40",
                 "--out", out, "--json")
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert payload["criterion"] > payload["random_criterion"]
    assert len(payload["configurations"]) == 4 and out.exists()
    bad = run("plan", WEBSTER, "--effects", "telepathy")
    assert bad.exit_code == 2 and "--effects: 'telepathy'" in bad.stderr


def test_plan_takes_the_rigs_markers_and_a_snap_margin(tmp_path):
    """-o and --markers as the other commands have them; each configuration's snap margin in the JSON, none below
    --snap-margin-deg; a tool marker (offset unknown before a calibration) and a margin beyond 90 deg refused."""
    out = tmp_path / "plan.csv"
    result = run("plan", WEBSTER, "--effects", "angle_offset", "--budget", "3", "--candidates", "40", "-o", out,
                 "--markers", "tip,s=15", "--snap-margin-deg", "8", "--json")
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert payload["markers"] == ["tip", "s=15"] and payload["snap_margin_deg"] == 8.0
    assert all(c["snap_margin_deg"] is None or c["snap_margin_deg"] >= 8.0 for c in payload["configurations"])
    # the rule had work to do: candidates whose straight path snaps, each kept with a safe route or left out
    assert payload["routed_candidates"] + payload["left_out"]["snap_on_the_way"] > 0
    assert payload["routed_planned"] == sum(c["route"] is not None for c in payload["configurations"])
    measured_rows = [line.split(",") for line in out.read_text().splitlines()[1:] if line.split(",")[0]]
    assert sorted({row[5] for row in measured_rows}) == ["s=15", "tip"]
    for args, expected in ((("--markers", "tip,tool"), "--markers: the tool marker's offset from the tip is not known"),
                           (("--snap-margin-deg", "95"), "--snap-margin-deg: 95 deg: expected 0 to 90 deg")):
        bad = run("plan", WEBSTER, "--effects", "angle_offset", "-o", out, *args)
        assert bad.exit_code == 2 and expected in bad.stderr, bad.stderr


@pytest.mark.slow
def test_the_snippet_copies_as_valid_toml_on_a_narrow_terminal(tmp_path):
    """COLUMNS=60: the design-file snippet is printed unwrapped, so the lines copied parse as TOML."""
    import os
    import subprocess
    import sys
    import tomllib

    from tests.conftest import ROOT

    env = {**os.environ, "COLUMNS": "60"}
    out = subprocess.run([sys.executable, "-m", "cannula_cli", "diagnose", "designs/webster2008.toml",
                          "examples/webster2008_measured.csv", "--effects", "angle_offset", "--workers", "1", "-q"],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    snippet = out.stdout.split("design-file snippet:\n", 1)[1].split("\n\n[calibration]")[0]
    text = out.stdout.split("design-file snippet:\n", 1)[1]
    text = "\n".join(line for line in text.splitlines() if not line.startswith(("saved", "report")))
    parsed = tomllib.loads(text)
    assert parsed["model"]["effects"][-1] == "angle_offset" and "alpha2_offset_deg" in parsed["calibration"]["parameters"]
    assert snippet


def test_reports_of_runs_on_other_data_or_in_another_mode_never_share_a_file(tmp_path):
    """Two diagnoses on different data wrote one diagnosis.md (the .md and .html of one folder could describe
    different data); a sweep's and a fit's bifurcation reports were one bifurcation.md."""
    from tests.conftest import ROOT

    measured = tmp_path / "copy_of_measured.csv"
    measured.write_text((ROOT / "examples" / "webster2008_measured.csv").read_text())
    files = []
    for args in (["diagnose", WEBSTER, ROOT / "examples" / "webster2008_measured.csv", "--max-steps", "1", "--effects", "angle_offset"],
                 ["diagnose", WEBSTER, measured, "--max-steps", "1", "--effects", "angle_offset"],
                 ["bifurcation", WEBSTER, "--sweep", "--overlap", "30:80:25"],
                 ["bifurcation", WEBSTER, "--fit", ROOT / "tests" / "data" / "table1_bifurcation.csv"]):
        before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file()}
        result = run(*args, "--report", "--reports-dir", tmp_path / "reports", "-q")
        assert result.exit_code == 0, result.output
        written = [p for p in (tmp_path / "reports").rglob("*") if p.is_file() and p.suffix in (".md", ".png")
                   and before.get(p) != p.stat().st_mtime_ns]
        assert written and not [p for p in written if p in before], (args, [p.name for p in written if p in before])
        files.append({p.name for p in written})
    assert "diagnosis_webster2008_measured.md" in files[0] and "diagnosis_copy_of_measured.md" in files[1]
    assert "bifurcation_sweep.md" in files[2] and "bifurcation_fit_table1_bifurcation.md" in files[3]
