"""Every command's headline numbers, recomputed by a second route: the printed words against the JSON beside them,
and the JSON against a closed form, another command or the file the command wrote.

``CLAIMS`` holds one check per command; a command the CLI gains fails ``test_every_command_has_its_claims_checked``
until it has one here.
"""

import csv
import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from cannula_cli.cli.app import COMMANDS, app
from tests.conftest import DESIGNS, ROOT

WEBSTER = str(DESIGNS / "webster2008.toml")
MEASURED = str(ROOT / "examples" / "webster2008_measured.csv")
PROTOTYPE = str(ROOT / "examples" / "snapping_prototype.toml")


def run(*args, wide=True):
    result = CliRunner().invoke(app, [str(a) for a in args], env={"COLUMNS": "200"} if wide else None)
    assert result.exit_code in (0, 1), result.output
    return result


def words(*args) -> str:
    return " ".join(run(*args).output.split())


def payload(*args) -> dict:
    out = run(*args, "--json").stdout
    return json.loads(out[out.index("{"):])


def fk_claims(tmp_path):
    """The tip and the stored energy printed are the JSON's; the JSON's energy is eq. (3)'s at its tube angles."""
    from cannula_cli.core.energy import coupling_from_links, energy
    from cannula_cli.core.links import links_from_translations
    from cannula_cli.specs.loading import load_design

    args = ("fk", WEBSTER, "--rho", "30,70", "--alpha", "0,100")
    record = payload(*args)["configurations"][-1]
    text = words(*args)
    assert "tip position (" + ", ".join(f"{x:.2f}" for x in record["tip_mm"]) + ") mm" in text
    assert f"stored energy {record['energy_mJ']:.4g} mJ" in text
    tubes = load_design(WEBSTER).robot.tubes
    rho, alpha, psi = (np.array(record[k]) for k in ("rho_mm", "alpha_deg", "psi_deg"))
    again = energy(np.radians(psi), np.radians(alpha), coupling_from_links(tubes, links_from_translations(tubes, rho)))
    assert float(again) == pytest.approx(record["energy_mJ"], rel=1e-6)  # psi as printed: to its last digits


def tolerance_claims(tmp_path):
    """beta = -b1 (1 + b2) and the critical overlap -1/beta (eqs. 7, 11) hold between the JSON's nominals."""
    p = payload("tolerance", WEBSTER, "--samples", "0", "--tip-samples", "0")["parameters"]
    b1, b2, beta = p["b1_per_m"]["nominal"], p["b2"]["nominal"], p["beta_per_m"]["nominal"]
    assert beta == pytest.approx(-b1 * (1 + b2), rel=1e-9)
    assert p["critical_overlap_mm"]["nominal"] == pytest.approx(-1000 / beta, rel=1e-9)


def bifurcation_claims(tmp_path):
    """The sweep's critical overlap is -1/beta of its closed form, and the words say it."""
    args = ("bifurcation", WEBSTER, "--sweep", "--step", "4")
    p = payload(*args)
    assert p["critical_overlap_mm"] == pytest.approx(-1000 / p["beta_per_m"], rel=1e-9)
    assert f"critical overlap {p['critical_overlap_words']}" in words(*args)


def calibrate_claims(tmp_path):
    """The verdict's expected mean error is 2 s sqrt(2 / pi) of the noise it names, and its mean is the JSON's."""
    args = ("calibrate", WEBSTER, MEASURED, "--fit", "alpha2_offset_deg")
    p = payload(*args)
    noise = p["noise_estimate"]["used_mm"]
    line = next(s for s in p["summary"] if "expected from" in s)
    assert f"Mean error {p['after']['mean_error_mm']:.2f} mm against {2 * noise * math.sqrt(2 / math.pi):.2f} mm" in line
    assert line in words(*args)


def compare_claims(tmp_path):
    """Each model's held-out error against the noise is the ratio of the two JSON numbers."""
    p = payload("compare", MEASURED, WEBSTER, "--folds", "3")
    for model in p["models"]:
        if model.get("heldout_error_mm") is not None and p.get("noise_rms_mm"):
            assert model["heldout_over_noise"] == pytest.approx(model["heldout_error_mm"] / p["noise_rms_mm"], rel=1e-9)


def diagnose_claims(tmp_path):
    """The verdict's ratio is the final held-out error over the noise, as printed."""
    args = ("diagnose", WEBSTER, MEASURED, "--effects", "angle_offset", "--max-steps", "1")
    p = payload(*args)
    final = p["steps"][-1]["heldout_error_mm"]
    assert p["unexplained_ratio"] == pytest.approx(final / p["noise_rms_mm"], rel=1e-9)
    repeats = p["steps"][-1]["heldout_error_mm_per_repetition"]  # the pooled RMS lies within its repetitions'
    assert min(repeats) - 1e-12 <= final <= max(repeats) + 1e-12


def ik_claims(tmp_path):
    """A solution's tip is where fk puts the tip at its joints, within the stated error."""
    target = "56.70,20.39,130.10"
    solution = payload("ik", WEBSTER, "--target", target)["targets"][0]["solutions"][0]
    rho, alpha = ",".join(f"{x!r}" for x in solution["rho_mm"]), ",".join(f"{x!r}" for x in solution["alpha_deg"])
    tip = payload("fk", WEBSTER, "--rho", rho, "--alpha", alpha)["configurations"][-1]["tip_mm"]
    assert np.linalg.norm(np.array(tip) - np.array(solution["tip_mm"])) < 1e-6
    assert np.linalg.norm(np.array(solution["tip_mm"]) - np.array([56.70, 20.39, 130.10])) == pytest.approx(
        solution["error_mm"], abs=1e-9)


def optimize_claims(tmp_path):
    """The yield is the share of the samples that can exist passing, as the JSON counts them."""
    import shutil

    for name in ("snapping_prototype.toml", "snapping_prototype_targets.csv"):  # a design names files beside it
        shutil.copy(ROOT / "examples" / name, tmp_path / name)
    p = payload("optimize", tmp_path / "snapping_prototype.toml", "--samples", "60", "--screen-samples", "30",
                "-o", tmp_path / "opt.toml")
    for record in (p["start"], p["optimised"]):
        if record["feasible"]:
            assert record["yield"] == pytest.approx(record["passed"] / record["samples_that_can_exist"], rel=1e-12)


def plan_claims(tmp_path):
    """The plan's count is the file's: one configuration per label, each with the markers it names."""
    out = tmp_path / "plan.csv"
    p = payload("plan", WEBSTER, "--effects", "angle_offset", "--budget", "3", "--candidates", "30", "-o", out)
    with open(out, newline="") as handle:
        labels = {row["config"] for row in csv.DictReader(handle) if row["config"]}
    assert len(labels) == p["planned"] == len(p["configurations"])


def review_claims(tmp_path):
    """The review's critical overlap is -1/beta of its own parameters."""
    p = payload("review", WEBSTER, "--workspace-samples", "100", "--monte-carlo", "0", "--snap-step", "8",
                "--reports-dir", tmp_path)["reviews"][0]
    beta = -p["parameters"]["b1_per_m"] * (1 + p["parameters"]["b2"])
    assert p["critical_overlap_mm"] == pytest.approx(-1000 / beta, rel=1e-6)


def check_claims(tmp_path):
    """"pass (N rules)" counts the JSON's rules."""
    rules = payload("check", WEBSTER)["files"][0]["rules"]
    assert f"pass ({len(rules)} rules)" in words("check", WEBSTER)


def simulate_claims(tmp_path):
    """The summary's counts are the written file's rows."""
    out = tmp_path / "sim.csv"
    text = words("simulate", WEBSTER, ROOT / "examples" / "webster2008_path.csv", "-o", out, "--markers", "tip,end1")
    with open(out, newline="") as handle:
        rows = list(csv.DictReader(handle))
    measured = [r for r in rows if r["marker"]]
    visited = len({r["config"] for r in measured})
    assert f"{len(measured)} measured rows at {visited} visited configurations" in text


def path_claims(tmp_path):
    """The printed length is the written file's rows' length in the stated metric and the least margin the JSON's;
    the straight path's snap is where and what fk finds along the same two configurations."""
    out = tmp_path / "path.csv"
    args = ("path", PROTOTYPE, "--to", "30,0,40,270", "-o", out)
    p = payload(*args)
    text = words(*args)
    with open(out, newline="") as handle:
        rows = list(csv.DictReader(handle))
    rho = np.array([[float(r[f"rho{i}_mm"]) for i in (1, 2)] for r in rows])
    alpha = np.array([[float(r[f"alpha{i}_deg"]) for i in (1, 2)] for r in rows])
    step = np.concatenate([np.diff(rho, axis=0), p["metric"]["mm_per_deg"] * np.diff(alpha, axis=0)], axis=1)
    length = float(np.sum(np.linalg.norm(step, axis=1)))
    assert p["path"]["length"] == pytest.approx(length, rel=1e-9)
    assert f"length {length:.1f}" in text
    assert f"least margin is {p['path']['least_margin_deg']:.1f} deg" in text
    snap = payload("fk", PROTOTYPE, "--rho", "30,40", "--alpha", "0,270")["snaps"][0]
    straight = p["straight"]["snaps"][0]
    assert straight["alpha_deg"][1] == pytest.approx(snap["alpha_deg"][1], abs=0.05)
    assert straight["energy_released_mJ"] == pytest.approx(snap["energy_released_mJ"], rel=1e-2)
    assert f"releasing {snap['energy_released_mJ']:.3g} mJ" in text


def effects_claims(tmp_path):
    """The listed effects are the registry's, with their parameters for the design's tubes."""
    from cannula_cli.core.effects import EFFECTS

    listed = payload("effects", "list")["effects"]
    assert [e["effect"] for e in listed] == list(EFFECTS)
    assert all(e["parameters_for_3_tubes"] == EFFECTS[e["effect"]].parameters(3) for e in listed)


CLAIMS = {"fk": fk_claims, "tolerance": tolerance_claims, "bifurcation": bifurcation_claims, "calibrate": calibrate_claims,
          "compare": compare_claims, "diagnose": diagnose_claims, "ik": ik_claims, "optimize": optimize_claims,
          "plan": plan_claims, "review": review_claims, "check": check_claims, "simulate": simulate_claims,
          "effects": effects_claims, "path": path_claims}
SLOW = {"optimize", "review", "compare", "diagnose"}


def test_every_command_has_its_claims_checked():
    assert set(COMMANDS) == set(CLAIMS), set(COMMANDS) ^ set(CLAIMS)


@pytest.mark.parametrize("command", [pytest.param(c, marks=pytest.mark.slow) if c in SLOW else c for c in CLAIMS])
def test_a_command_s_numbers_hold_by_a_second_route(command, tmp_path):
    CLAIMS[command](tmp_path)
