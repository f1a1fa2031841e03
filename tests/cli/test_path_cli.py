"""``cannula path``: a path file fk follows without a snap, a proof with exit 1, and clear errors for bad input."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from cannula_cli.cli.app import app

from ..conftest import ROOT

runner = CliRunner()
PROTOTYPE = ROOT / "examples" / "snapping_prototype.toml"


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], env={"COLUMNS": "200"})


def narrowed(tmp_path):
    text = PROTOTYPE.read_text().replace("[40.0, 100.0]]", "[40.0, 70.0]]").replace("rho_mm = [30.0, 78.0]", "rho_mm = [30.0, 68.0]")
    path = tmp_path / "narrowed.toml"
    path.write_text(text)
    return path


def test_the_path_file_is_followed_by_fk_without_a_snap_and_the_straight_path_would_snap(tmp_path):
    out = tmp_path / "safe.csv"
    result = invoke("path", PROTOTYPE, "--to", "30,0,40,270", "-o", out, "--json", "--report", "--html",
                    "--reports-dir", tmp_path / "reports")
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert payload["status"] == "found" and payload["straight"]["snaps"] and not payload["path"]["snaps"]
    followed = json.loads(invoke("fk", PROTOTYPE, "--configs", out, "--json", "--no-stability").stdout)
    assert followed["snaps"] == []
    straight = json.loads(invoke("fk", PROTOTYPE, "--rho", "30,40", "--alpha", "0,270", "--json", "--no-stability").stdout)
    assert len(straight["snaps"]) == 1
    # both end on the same equilibrium (the planned path arrives where the straight one falls to)
    np.testing.assert_allclose(followed["configurations"][-1]["tip_mm"], straight["configurations"][-1]["tip_mm"], atol=1e-3)
    report = (tmp_path / "reports" / "snapping_prototype" / "path_home_to_30_0_40_270.md").read_text()
    page = (tmp_path / "reports" / "snapping_prototype" / "path_home_to_30_0_40_270.html").read_text()
    assert payload["verdict"] in report
    assert "Safe path found" in page and "<table>" in page


def test_limits_that_close_the_way_exit_1_with_the_proof_and_the_limit_to_widen(tmp_path):
    result = invoke("path", narrowed(tmp_path), "--to", "30,0,40,300", "-o", tmp_path / "none.csv")
    assert result.exit_code == 1, result.output
    text = " ".join(result.stdout.split())
    assert "No safe path exists within the joint limits" in text
    assert "tube 2 (wire)'s translation rho2 reaching 94.25 mm (its upper limit moved there)" in text
    assert "no path file written" in text
    assert not (tmp_path / "none.csv").exists()


def test_the_rigid_model_takes_the_straight_path(tmp_path):
    payload = json.loads(invoke("path", PROTOTYPE, "--to", "30,0,40,300", "--model", "rigid", "--json").stdout)
    assert payload["status"] == "straight" and len(payload["path"]["waypoints"]) == 2
    assert payload["path"]["least_margin_deg"] is None  # no fold within a turn, ever


@pytest.mark.slow
def test_a_tip_target_is_reached_along_a_safe_path(tmp_path):
    tip = json.loads(invoke("fk", PROTOTYPE, "--rho", "30,60", "--alpha", "0,300", "--json", "--no-stability").stdout)
    target = ",".join(f"{v:.4f}" for v in tip["configurations"][-1]["tip_mm"])
    result = invoke("path", PROTOTYPE, "--target", target, "--json")
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert payload["safe"] and payload["ik_solutions_tried"] >= 1
    np.testing.assert_allclose(payload["path"]["tip_end_mm"], [float(v) for v in target.split(",")], atol=0.05)


def test_bad_input_is_named(tmp_path):
    cases = [
        (("--to", "30,0,40"), "--to"),  # three numbers for two tubes
        (("--to", "30,0,400,0"), "--to"),  # outside the limits
        (("--to", "nowhere"), "--to"),
        (("--to", "home", "--target", "1,2,3"), "one of --to or --target"),
        (("--to", "home", "--snap-margin-deg", "-1"), "--snap-margin-deg"),
        (("--to", "30,0,40,1.5"), "radians"),  # a fraction of a degree: looks like radians
        (("--to", "home", "-o", tmp_path / "path.txt"), "--out"),
    ]
    for args, words in cases:
        result = invoke("path", PROTOTYPE, *args)
        assert result.exit_code == 2, (args, result.output)
        assert words in " ".join(result.output.split()), (args, result.output)
        assert "Traceback" not in result.output


def test_an_unreachable_target_is_said_in_json_too(tmp_path):
    result = invoke("path", PROTOTYPE, "--target", "1,2,3", "--json", "-q")
    assert result.exit_code == 3
    payload = json.loads(result.stdout)
    assert payload["status"] == "target not reached" and not payload["safe"] and "nothing to plan" in payload["verdict"]
