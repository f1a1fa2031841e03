import json

from typer.testing import CliRunner

from cannula_cli.cli.app import app

from ..conftest import DESIGNS

runner = CliRunner()
BASE = (DESIGNS / "webster2008.toml").read_text()


def test_bundled_designs_pass():
    result = runner.invoke(app, ["check", *map(str, sorted(DESIGNS.glob("*.toml")))])
    assert result.exit_code == 0, result.output
    assert result.stdout.count(": pass") == len(list(DESIGNS.glob("*.toml")))


def test_rule_failures_exit_1_with_file_line_and_numbers(tmp_path):
    path = tmp_path / "tight.toml"
    path.write_text(BASE.replace("min_clearance_mm = 0.05", "min_clearance_mm = 0.5").replace("curvature_per_mm = 0.0138", "curvature_per_mm = 0.12"))
    result = runner.invoke(app, ["check", str(path)])
    assert result.exit_code == 1
    assert f"{path}:34: clearance: tube 2 (wire) in tube 1 (tube): diametral clearance 0.410 mm is below the required 0.5 mm" in result.stdout
    assert "strain: tube 2 (wire) section 1: straightening strain 9.60 % exceeds the recoverable 8 %" in result.stdout


def test_invalid_beats_failed_and_json_lists_every_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 1\n")
    result = runner.invoke(app, ["check", str(DESIGNS / "webster2008.toml"), str(bad), "--json"])
    assert result.exit_code == 2
    payload = json.loads(result.stdout)
    assert [f["status"] for f in payload["files"]] == ["pass", "invalid"]
    assert payload["passed"] is False


def test_a_design_naming_a_missing_measurement_file_is_invalid(tmp_path):
    text = (DESIGNS / "webster2008.toml").read_text().replace('description = "', 'measurements = ["absent.csv"]\ndescription = "', 1)
    design = tmp_path / "d.toml"
    design.write_text(text)
    result = runner.invoke(app, ["check", str(design)])
    assert result.exit_code == 2
    assert f"{design}:6: measurements[0]: 'absent.csv' names no file" in result.stderr


def test_the_stability_margin_rule_names_each_configuration_short_of_it(tmp_path):
    """The prototype snaps at 267.6 deg at full overlap (eq. 11): a 250 deg margin passes there, 300 deg does not."""
    path = tmp_path / "margin.toml"
    for required, code in ((250, 1), (300, 1), (150, 0)):
        path.write_text(BASE.replace("min_clearance_mm = 0.05", f"min_clearance_mm = 0.05\nmin_stability_margin_deg = {required}"))
        result = runner.invoke(app, ["check", str(path), "--json"])
        assert result.exit_code == code, result.output
        rules = [r for r in json.loads(result.stdout)["files"][0]["rules"] if r["rule"] == "stability_margin"]
        assert {r["message"].split(":")[0] for r in rules} == {"home", "full_overlap", "partial_overlap"}
        home = next(r for r in rules if r["message"].startswith("home"))
        assert home["passed"] == (required < 267.6)
        assert "267.6 deg" in home["message"]


def test_a_section_that_curls_back_on_itself_is_warned_of_and_fails_nothing(tmp_path):
    """A wire section of 300 mm at 0.0138 1/mm (237 deg) passed with no word."""
    import json

    from typer.testing import CliRunner

    from cannula_cli.cli.app import app
    from tests.conftest import DESIGNS

    design = tmp_path / "curl.toml"
    design.write_text((DESIGNS / "webster2008.toml").read_text().replace("length_mm = 85.0", "length_mm = 300.0"))
    result = CliRunner().invoke(app, ["check", str(design)])
    assert result.exit_code == 0, result.output
    assert "warning: curl: tube 2 (wire) section 1 bends 237 deg" in " ".join(result.output.split())
    record = json.loads(CliRunner().invoke(app, ["check", str(design), "--json"]).stdout)["files"][0]
    line = next(k for k, text in enumerate(design.read_text().splitlines(), 1) if "length_mm = 300.0" in text)
    assert record["status"] == "pass" and record["warnings"][0]["line"] == line
    assert json.loads(CliRunner().invoke(app, ["check", str(DESIGNS / "webster2008.toml"), "--json"]).stdout)["files"][0]["warnings"] == []
