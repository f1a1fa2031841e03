import json

import numpy as np
import pytest
from typer.testing import CliRunner

from cannula_cli.cli.app import app

from ..conftest import DESIGNS

runner = CliRunner()
WEBSTER = str(DESIGNS / "webster2008.toml")


def run(*args):
    return runner.invoke(app, list(args))


def test_fk_json_has_the_promised_fields():
    result = run("fk", WEBSTER, "--alpha", "0,120", "--json")
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    rec = payload["configurations"][0]
    for key in ("rho_mm", "alpha_deg", "psi_deg", "tip_mm", "tip_rotation", "ends_mm", "links", "energy_mJ", "stable"):
        assert key in rec
    assert rec["alpha_deg"] == [0.0, 120.0]
    assert len(rec["ends_mm"]) == 2 and np.array(rec["tip_rotation"]).shape == (3, 3)
    assert [round(lk["length_mm"], 1) for lk in rec["links"]] == [30.0, 10.0, 82.3, 2.7]
    assert rec["stable"] and 0 < rec["psi_deg"][1] < 120


def test_fk_model_override_rigid_has_psi_equal_alpha():
    payload = json.loads(run("fk", WEBSTER, "--alpha", "0,120", "--model", "rigid", "--json").stdout)
    assert payload["mechanics"] == "rigid"
    assert payload["configurations"][0]["psi_deg"] == pytest.approx([0.0, 120.0])


def test_fk_named_configuration_and_human_output():
    result = run("fk", WEBSTER, "--config", "partial_overlap")
    assert result.exit_code == 0
    assert "44.30" in result.stdout and "tip position" in result.stdout


def test_fk_reports_the_snap_on_the_way(tmp_path):
    result = run("fk", WEBSTER, "--alpha", "0,300", "--json")
    payload = json.loads(result.stdout)
    assert len(payload["snaps"]) == 1
    assert 250 < payload["snaps"][0]["alpha_deg"][1] < 290


def test_fk_configs_csv_in_order(tmp_path):
    csv = tmp_path / "c.csv"
    csv.write_text("config,rho1_mm,alpha1_deg,rho2_mm,alpha2_deg\na,30,0,40,90\nb,30,0,78,90\n")
    payload = json.loads(run("fk", WEBSTER, "--configs", str(csv), "--json").stdout)
    assert [c["label"] for c in payload["configurations"]] == ["a", "b"]


def test_fk_plot_and_report(tmp_path):
    plot = tmp_path / "shape.png"
    result = run("fk", WEBSTER, "--alpha", "0,90", "--plot", str(plot), "--report", "--reports-dir", str(tmp_path / "r"))
    assert result.exit_code == 0, result.output
    assert plot.stat().st_size > 10_000
    report = (tmp_path / "r" / "webster2008" / "fk.md").read_text()
    assert "![shape](fk_shape.png)" in report and "transmission" in report


@pytest.mark.parametrize("args, message", [
    (("--rho", "30,abc"), "--rho: 'abc' is not a number"),
    (("--alpha", "0,1,2"), "--alpha: '0,1,2' has 3 values; expected 2"),
    (("--rho", "30,500"), "rho_mm[1]: tube 2 (wire): 500 is outside the joint limits"),
    (("--model", "cosserat"), "--model: unknown mechanics model 'cosserat'; expected one of rigid, transmission, distributed"),
    (("--config", "nowhere"), "--config: 'nowhere' is not a configuration"),
])
def test_fk_bad_options_exit_2_with_a_message(args, message):
    result = run("fk", WEBSTER, *args)
    assert result.exit_code == 2
    assert message in result.stderr
    assert "Traceback" not in result.output


def test_fk_bad_configs_csv_names_the_line(tmp_path):
    csv = tmp_path / "c.csv"
    csv.write_text("rho1_mm,alpha1_deg,rho2_mm,alpha2_deg\n30,0,40,90\n30,0,x,90\n")
    result = run("fk", WEBSTER, "--configs", str(csv))
    assert result.exit_code == 2 and "c.csv:3: rho2_mm: 'x' is not a finite number" in result.stderr


@pytest.mark.parametrize("text", ["this is [not valid toml\n", "[[tubes]]\nname = \"x\"\nod_mm = -1\n"])
@pytest.mark.parametrize("command", ["fk", "check"])
def test_broken_design_files_exit_2_without_traceback(tmp_path, text, command):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    result = run(command, str(path))
    assert result.exit_code == 2
    assert "bad.toml" in result.stderr and "Traceback" not in result.output


def test_version():
    result = run("--version")
    assert result.exit_code == 0 and result.stdout.startswith("cannula ")


def test_fk_distributed_model_with_gravity_reports_loads_and_a_rod_shape(tmp_path):
    plain = json.loads(run("fk", WEBSTER, "--alpha", "0,150", "--model", "distributed", "--json").stdout)
    loaded = json.loads(run("fk", WEBSTER, "--alpha", "0,150", "--model", "distributed", "--gravity", "0,-9.81,0",
                            "--json", "--plot", str(tmp_path / "s.png")).stdout)
    assert plain["loads"] is None and loaded["loads"]["gravity_m_per_s2"] == [0.0, -9.81, 0.0]
    a, b = plain["configurations"][0], loaded["configurations"][0]
    assert all(lk["curvature_per_mm"] is None for lk in a["links"])  # no single arc per link
    assert 0 < a["tip_mm"][1] - b["tip_mm"][1] < 2.0  # the robot sags toward -y under its weight
    transmission = json.loads(run("fk", WEBSTER, "--alpha", "0,150", "--json").stdout)["configurations"][0]
    assert a["psi_deg"][1] > transmission["psi_deg"][1]  # the curved sections' twist lets the wire turn further
    # the rod model's own stability eigenvalue; eq. (3)'s Hessian belongs to the transmission model
    assert a["stability"]["hessian_min_eig_Nmm"] is None and a["stability"]["rod_min_eig_Nmm"] > 0
    assert transmission["stability"]["rod_min_eig_Nmm"] is None and transmission["stability"]["hessian_min_eig_Nmm"] > 0
    assert (tmp_path / "s.png").stat().st_size > 10_000


def test_fk_rejects_a_malformed_load(tmp_path):
    result = run("fk", WEBSTER, "--gravity", "0,-9.81")
    assert result.exit_code == 2 and "--gravity: '0,-9.81' has 2 values; expected 3" in result.stderr


def test_the_snap_angle_and_the_stability_verdict_agree():
    """A path that stops just short of the fold is stable; one just past it snaps, and at an angle no
    lower than the last one called stable (to the snap resolution of fk, 1e-7 rad)."""
    def snaps_and_stable(alpha2):
        payload = json.loads(run("fk", WEBSTER, "--alpha", f"0,{alpha2!r}", "--json").stdout)
        return [s["alpha_deg"][1] for s in payload["snaps"]], payload["configurations"][-1]["stable"]

    (fold,), _ = snaps_and_stable(268.0)
    short, stable = snaps_and_stable(fold - 1e-4)
    assert short == [] and stable
    (past,), _ = snaps_and_stable(fold + 1e-4)
    assert fold - 1e-5 <= past <= fold + 1e-4


def test_fk_jacobian_and_margin_in_json_match_finite_differences_of_fk_itself():
    payload = json.loads(run("fk", WEBSTER, "--rho", "30,60", "--alpha", "0,120", "--jacobian", "--json").stdout)
    record = payload["configurations"][0]
    jac = record["jacobian"]
    assert jac["columns"] == ["rho1_mm", "rho2_mm", "alpha1_deg", "alpha2_deg"]
    h = 1e-3  # deg: small against the 110 deg to the next fold
    plus = json.loads(run("fk", WEBSTER, "--rho", "30,60", "--alpha", f"0,{120 + h}", "--json", "--no-stability").stdout)
    minus = json.loads(run("fk", WEBSTER, "--rho", "30,60", "--alpha", f"0,{120 - h}", "--json", "--no-stability").stdout)
    column = (np.array(plus["configurations"][0]["tip_mm"]) - np.array(minus["configurations"][0]["tip_mm"])) / (2 * h)
    np.testing.assert_allclose(np.array(jac["position"])[:, 3], column, rtol=1e-4, atol=1e-7)
    assert jac["manipulability"] > 0 and jac["condition_number"] >= 1
    assert record["stability"]["margin_deg"] == pytest.approx(110.1, abs=0.1)
    assert "stability" not in plus["configurations"][0]


def test_a_calibrated_clearance_moves_the_tip_the_tracker_sees_by_its_share_of_the_play(tmp_path):
    """Half the wire's radial play, (2.01 - 1.60) / 2 mm, off the tube's axis: the tracked tip sits that far from
    the model's, across the tip's own direction of the wire leaving the tube, and the output names the effect."""
    text = (DESIGNS / "webster2008.toml").read_text().replace(
        '[model]\nmechanics = "transmission"\n', '[model]\nmechanics = "transmission"\neffects = ["clearance"]\n')
    design = tmp_path / "clear.toml"
    design.write_text(text + '\n[calibration]\nmechanics = "transmission"\nparameters = { clearance2_fraction = 0.5 }\n')
    result = run("fk", str(design), "--alpha", "0,100", "--rho", "30,70", "--json")
    assert result.exit_code == 0, result.output
    rec = json.loads(result.stdout)["configurations"][-1]
    shift = np.array(rec["tool_point_mm"]) - np.array(rec["tip_mm"])
    assert np.linalg.norm(shift) == pytest.approx(0.5 * (2.01 - 1.60) / 2, rel=1e-9)
    assert rec["tool_point_effects"] == ["clearance"]
    assert "moved by the calibrated clearance" in " ".join(run("fk", str(design), "--alpha", "0,100", "--rho", "30,70").output.split())


def test_each_snap_s_printed_energy_is_the_json_s_to_three_significant_digits():
    """A snap releasing 0.0035 mJ was printed as "releasing 0.00 mJ"."""
    import re

    from ..conftest import ROOT

    args = ["fk", str(DESIGNS / "three_tube.toml"), "--configs", str(ROOT / "examples" / "three_tube_path.csv")]
    snaps = json.loads(run(*args, "--json").stdout)["snaps"]
    printed = [float(x) for x in re.findall(r"releasing (\S+) mJ", " ".join(run(*args).output.split()))]
    assert len(printed) == len(snaps) > 0
    for words, snap in zip(printed, snaps):
        assert words == pytest.approx(snap["energy_released_mJ"], rel=5e-3), (words, snap)


def test_rotations_on_the_command_line_that_look_like_radians_are_refused_with_the_factor():
    refused = run("fk", WEBSTER, "--alpha", "0,3.49")
    words = " ".join(refused.output.split())
    assert refused.exit_code == 2 and "--alpha" in words and "look like radians" in words and "57.296" in words
    assert "--units-as-written" in words and "the file" not in words
    assert run("fk", WEBSTER, "--alpha", "0,3.49", "--units-as-written", "--json").exit_code == 0
    assert run("fk", WEBSTER, "--alpha", "0,5", "--json").exit_code == 0  # five degrees: whole degrees pass
