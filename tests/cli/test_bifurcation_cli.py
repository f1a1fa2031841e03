import json

import pytest
from typer.testing import CliRunner

from cannula_cli.cli.app import app

from ..conftest import DESIGNS, PAPER_DATA

runner = CliRunner()
WEBSTER = str(DESIGNS / "webster2008.toml")
BASE = (DESIGNS / "webster2008.toml").read_text()


def test_sweep_json_fields_and_closed_form():
    result = runner.invoke(app, ["bifurcation", WEBSTER, "--sweep", "--overlap", "20:80:20", "--json"])
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    for key in ("beta_per_m", "critical_overlap_mm", "map"):
        assert key in payload
    assert [e["l2_mm"] for e in payload["map"]] == [20.0, 40.0, 60.0, 80.0]
    first, last = payload["map"][0], payload["map"][-1]
    assert first["snap_alpha_deg"] is None
    assert last["snap_alpha_deg"] == pytest.approx(last["closed_form_snap_alpha_deg"], abs=0.005)
    for key in ("l2_mm", "snap_alpha_deg", "return_alpha_deg", "energy_released_mJ", "tip_jump_mm"):
        assert key in last


def test_fit_table_I_with_report(tmp_path):
    result = runner.invoke(app, ["bifurcation", WEBSTER, "--fit", str(PAPER_DATA / "table1_bifurcation.csv"),
                                 "--report", "--reports-dir", str(tmp_path), "--json"])
    assert result.exit_code == 0, result.output
    fit = json.loads(result.stdout)["fit"]
    assert fit["beta_per_m"] == pytest.approx(-44.91, abs=0.5)
    assert (tmp_path / "webster2008" / "bifurcation_fit_table1_bifurcation_beta_fit.png").exists()


def test_sweep_report_writes_every_plot(tmp_path):
    result = runner.invoke(app, ["bifurcation", WEBSTER, "--sweep", "--overlap", "30:80:25", "--report", "--reports-dir", str(tmp_path)])
    assert result.exit_code == 0, result.output
    folder = tmp_path / "webster2008"
    for name in ("bifurcation_sweep_snap_map.png", "bifurcation_sweep_landscapes.png", "bifurcation_sweep_hysteresis.png",
                 "bifurcation_sweep_tip_path.png", "bifurcation_sweep.md"):
        assert (folder / name).exists(), name


@pytest.mark.parametrize("args, message", [
    (["--sweep", "--overlap", "20-90"], "--overlap: '20-90' is not START:STOP:STEP"),
    (["--sweep", "--rotate", "3"], "--rotate: 3 is not a tube of this design"),
    (["--sweep", "--model", "rigid"], "the rigid (torsionless) model never snaps"),
    ([], "give --sweep, --fit observed.csv, or both"),
])
def test_bad_options_exit_2(args, message):
    result = runner.invoke(app, ["bifurcation", WEBSTER, *args])
    assert result.exit_code == 2 and message in result.stderr


def test_bad_observation_file_names_the_line(tmp_path):
    path = tmp_path / "obs.csv"
    path.write_text("l2_mm,alpha2_snap_deg\n80,290\n70,abc\n")
    result = runner.invoke(app, ["bifurcation", WEBSTER, "--fit", str(path)])
    assert result.exit_code == 2 and "obs.csv:3: alpha2_snap_deg: 'abc' is not a finite number" in result.stderr


def test_check_fails_a_snap_free_requirement_with_the_worst_configuration(tmp_path):
    path = tmp_path / "snapfree.toml"
    path.write_text(BASE.replace("snap_free = false          # the prototype is known to snap (Table I)", "snap_free = true"))
    result = runner.invoke(app, ["check", str(path), "--json"])
    assert result.exit_code == 1
    rule = [r for r in json.loads(result.stdout)["files"][0]["rules"] if r["rule"] == "snap_free"][0]
    assert not rule["passed"] and rule["worst"]["snap_alpha_deg"] > 180 and rule["line"] == 12


def test_check_passes_a_snap_free_design(tmp_path):
    # short translation range: every overlap stays below the critical 28 mm
    path = tmp_path / "safe.toml"
    text = BASE.replace("snap_free = false          # the prototype is known to snap (Table I)", "snap_free = true")
    text = text.replace("[40.0, 100.0]]", "[96.0, 100.0]]").replace("home = { rho_mm = [30.0, 40.0]", "home = { rho_mm = [30.0, 98.0]")
    text = text.replace("full_overlap = { rho_mm = [30.0, 40.0]", "full_overlap = { rho_mm = [30.0, 97.0]").replace("[30.0, 78.0]", "[30.0, 99.0]")
    path.write_text(text)
    result = runner.invoke(app, ["check", str(path)])
    assert result.exit_code == 0, result.output


def test_distributed_sweep_sits_beside_the_transmission_one(tmp_path):
    result = runner.invoke(app, ["bifurcation", WEBSTER, "--sweep", "--model", "distributed", "--overlap", "40:80:20",
                                 "--step", "2", "--json", "--report", "--reports-dir", str(tmp_path)])
    assert result.exit_code == 0, result.output
    rows = json.loads(result.stdout)["comparison"]["rows"]
    assert [r["l2_mm"] for r in rows] == [40.0, 60.0, 80.0]
    for r in rows:  # the curved sections' twist delays each snap
        assert r["snap_distributed_deg"] > r["snap_transmission_deg"] + 5
    assert "## Distributed against transmission torsion" in (tmp_path / "webster2008" / "bifurcation_sweep.md").read_text()


@pytest.mark.parametrize("rotate, against", [("2", "1"), ("3", "2")])
def test_where_no_closed_form_applies_the_critical_overlap_is_what_the_sweep_brackets_never_a_first_overlap(rotate, against):
    """On the three-tube design the first swept overlap (1.0 mm) snapped, and "critical overlap 1.0 mm" read as
    the threshold; the map's own rows decide the words here."""
    args = ["bifurcation", str(DESIGNS / "three_tube.toml"), "--sweep", "--step", "8", "--rotate", rotate, "--against", against]
    result = runner.invoke(app, args + ["--json"])
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert payload["beta_per_m"] is None and payload["critical_overlap_mm"] is None
    rows = sorted(payload["map"], key=lambda r: r["l2_mm"])
    snapped = [r["l2_mm"] for r in rows if r["snap_alpha_deg"] is not None]
    bracket, words = payload["critical_overlap_bracket_mm"], payload["critical_overlap_words"]
    if not snapped:
        assert bracket is None and words.startswith("above the swept range")
    elif snapped[0] == rows[0]["l2_mm"]:
        assert bracket == [None, rows[0]["l2_mm"]] and words.startswith("below the swept range")
    else:
        below = [r["l2_mm"] for r in rows if r["l2_mm"] < snapped[0]]
        assert bracket == [below[-1], snapped[0]] and words.startswith("between")
    text = " ".join(runner.invoke(app, args).output.split())
    assert f"critical overlap {words}" in text
