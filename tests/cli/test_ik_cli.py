"""``cannula ik``: a target file in, a configuration file out that fk --configs follows to the targets."""

import json

import numpy as np
from typer.testing import CliRunner

from cannula_cli.cli.app import app

from ..conftest import DESIGNS

runner = CliRunner()
WEBSTER = str(DESIGNS / "webster2008.toml")


def test_targets_in_configurations_out_and_fk_reaches_them(tmp_path):
    tips = []
    for alpha in ("0,60", "20,-90"):
        payload = json.loads(runner.invoke(app, ["fk", WEBSTER, "--rho", "30,70", "--alpha", alpha, "--json", "--no-stability"]).stdout)
        tips.append(payload["configurations"][0]["tip_mm"])
    targets = tmp_path / "targets.csv"
    targets.write_text("target,x_mm,y_mm,z_mm\n" + "".join(f"t{k},{x},{y},{z}\n" for k, (x, y, z) in enumerate(tips)))
    out = tmp_path / "configs.csv"
    result = runner.invoke(app, ["ik", WEBSTER, "--targets", str(targets), "-o", str(out), "--starts", "3", "--json"])
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert [t["reached"] for t in payload["targets"]] == [True, True]
    assert out.read_text().splitlines()[0] == "config,rho1_mm,alpha1_deg,rho2_mm,alpha2_deg"
    # fk visits the file's rows in order from home: each row's tip is at its target when the path to it is reachable
    followed = json.loads(runner.invoke(app, ["fk", WEBSTER, "--configs", str(out), "--json", "--no-stability"]).stdout)
    first = followed["configurations"][0]
    assert np.linalg.norm(np.array(first["tip_mm"]) - tips[0]) < 0.01


def test_an_unreachable_target_exits_1_and_says_how_far(tmp_path):
    result = runner.invoke(app, ["ik", WEBSTER, "--target", "0,0,400", "--starts", "2"])
    assert result.exit_code == 1
    text = " ".join(result.stdout.split())  # rich wraps at the terminal width
    assert "not reached" in text and "mm away" in text


def test_bad_input_exits_2_with_the_option_named(tmp_path):
    for args, text in ((["--target", "1,2"], "--target"), (["--target", "1,2,3", "--direction", "0,0,0"], "--direction"),
                       (["--target", "1,2,3", "--from", "nowhere"], "--from"), ([], "--target or --targets")):
        result = runner.invoke(app, ["ik", WEBSTER, *args])
        assert result.exit_code == 2, (args, result.output)
        assert text in result.output
    bad = tmp_path / "t.csv"
    bad.write_text("x_mm,y_mm,z_mm,dx\n1,2,3,4\n")
    result = runner.invoke(app, ["ik", WEBSTER, "--targets", str(bad)])
    assert result.exit_code == 2 and "dx, dy, dz" in result.output
