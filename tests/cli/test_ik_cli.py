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


def test_a_solution_reached_only_through_a_snap_carries_a_safe_path_fk_follows_to_it(tmp_path):
    prototype = str(DESIGNS.parent / "examples" / "snapping_prototype.toml")
    target = "39.9399,-12.2598,110.8009"  # the tip at (30, 40) mm, (0, 270) deg: the straight way there snaps
    payload = json.loads(runner.invoke(app, ["ik", prototype, "--target", target, "--json"]).stdout)
    snapping = [s for s in payload["targets"][0]["solutions"] if s["path"] == "through a snap"]
    assert snapping and all(s["safe_path"] is not None for s in snapping)
    for s in snapping:
        safe = s["safe_path"]
        assert safe["status"] == "found"
        rows = tmp_path / "safe.csv"
        rows.write_text("config,rho1_mm,alpha1_deg,rho2_mm,alpha2_deg\n" + "".join(
            f"w{k},{r[0]!r},{a[0]!r},{r[1]!r},{a[1]!r}\n" for k, (r, a) in enumerate(zip(safe["rho_mm"], safe["alpha_deg"]))))
        followed = json.loads(runner.invoke(app, ["fk", prototype, "--configs", str(rows), "--json", "--no-stability"]).stdout)
        assert followed["snaps"] == []
        np.testing.assert_allclose(followed["configurations"][-1]["tip_mm"], s["tip_mm"], atol=0.01)
    reachable = [s for s in payload["targets"][0]["solutions"] if s["path"] == "reachable"]
    assert all(s["safe_path"] is None for s in reachable)
