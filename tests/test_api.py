"""The API is the commands' front door from Python: each function takes a path or a loaded design, and gives what
the command prints."""

import json

import numpy as np
from typer.testing import CliRunner

from cannula_cli import api
from cannula_cli.cli.app import app
from tests.conftest import DESIGNS, ROOT

WEBSTER = DESIGNS / "webster2008.toml"
runner = CliRunner()


def test_a_path_and_a_loaded_design_give_the_same_answers():
    design = api.load(WEBSTER)
    by_path = api.fk(str(WEBSTER), rho_mm=[30, 70], alpha_deg=[0, 120]).configurations[-1].T_tip
    loaded = api.fk(design, rho_mm=[30, 70], alpha_deg=[0, 120]).configurations[-1].T_tip
    np.testing.assert_array_equal(by_path, loaded)
    assert api.tolerance(WEBSTER).parameter("b2").nominal == api.tolerance(design).parameter("b2").nominal
    assert api.check(WEBSTER).status == api.check(design).status == "pass"


def test_check_plan_and_simulate_give_what_their_commands_print(tmp_path):
    broken = tmp_path / "tight.toml"
    broken.write_text(WEBSTER.read_text().replace("min_clearance_mm = 0.05", "min_clearance_mm = 1.0", 1))
    checked = api.check(broken)
    printed = runner.invoke(app, ["check", str(broken), "--json"])
    assert checked.status == "fail" and printed.exit_code == 1
    assert json.loads(printed.stdout)["files"][0]["rules"] == checked.as_dict()["rules"]
    out = tmp_path / "plan.csv"
    planned = runner.invoke(app, ["plan", str(WEBSTER), "--effects", "angle_offset", "--budget", "3", "--candidates", "30",
                                  "-o", str(out), "--json"])
    assert planned.exit_code == 0, planned.output
    plan = api.plan(WEBSTER, ["angle_offset"], budget=3, candidates=30)
    assert [c["rho_mm"] for c in json.loads(planned.stdout)["configurations"]] == plan.rho_mm.tolist()
    simulated_file = tmp_path / "sim.csv"
    run = runner.invoke(app, ["simulate", str(WEBSTER), str(ROOT / "examples" / "webster2008_path.csv"), "-o", str(simulated_file),
                              "--effects", "angle_offset", "--set", "alpha2_offset_deg=6", "--markers", "tip", "--seed", "3"])
    assert run.exit_code == 0, run.output
    rows = api.simulate(WEBSTER, ROOT / "examples" / "webster2008_path.csv", ["angle_offset"], {"alpha2_offset_deg": 6.0},
                        markers=["tip"], seed=3).rows
    written = [line.split(",") for line in simulated_file.read_text().splitlines()[1:]]
    assert len(written) == len(rows)
    measured = [(r, w) for r, w in zip(rows, written) if r.marker is not None]
    np.testing.assert_allclose([r.position_mm for r, _ in measured], [[float(v) for v in w[-3:]] for _, w in measured],
                               atol=1e-4)
