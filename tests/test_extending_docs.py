"""docs/extending.md runs: its effect file is examples/gear_ratio.py, and its commands, in order, from a copy of the
repository, go from "not explained" (and where the rest lives) to the effect ranked first and the error at the noise."""

import json
import re
import shutil

import numpy as np

import pytest

from tests.cli.test_readme_commands import run_documented
from tests.conftest import ROOT

PAGE = (ROOT / "docs" / "extending.md").read_text()


def test_the_page_shows_the_bundled_effect_file_as_it_is():
    block = re.findall(r"```python\n(.*?)```", PAGE, flags=re.S)[0]
    assert block == (ROOT / "examples" / "gear_ratio.py").read_text()


@pytest.mark.slow  # about a minute: two diagnoses with every candidate
def test_the_tutorial_runs_from_unexplained_to_the_noise(tmp_path):
    for folder in ("designs", "examples"):
        shutil.copytree(ROOT / folder, tmp_path / folder)
    commands = [line.strip() for block in re.findall(r"```bash\n(.*?)```", PAGE, flags=re.S)
                for line in block.splitlines() if line.strip().startswith("cannula ")]
    assert len(commands) == 5
    outputs = []
    for command in commands:
        result = run_documented(command, tmp_path)
        assert result.exit_code == 0, f"{command}\n{result.output}"
        outputs.append(" ".join(result.output.split()))  # rich wraps lines at the terminal's width
    unexplained, checked, found, recalibrated, placement_checked = outputs
    assert "Not explained" in unexplained and "The rest follows alpha2 [deg] at the tip" in unexplained
    assert "The rest's shape: a trend along alpha2 at the tip" in unexplained
    assert "leaving this shape (the share of the rest its signature explains, held out): a gear-ratio" in unexplained
    assert "5 of 5 checks passed" in checked and "5 of 5 checks passed" in placement_checked
    assert "recommended: gear_ratio" in found and "Not explained" not in found
    assert re.search(r"alpha2_gear_ratio = 1\.05\d*", found)
    printed = run_documented(commands[3] + " --json", tmp_path).output  # the runner mixes in stderr's progress
    fitted = json.loads(printed[printed.index("{"):])["parameters"]["alpha2_gear_ratio"]
    assert fitted["ci95_low"] <= 1.05 <= fitted["ci95_high"] and abs(fitted["value"] - 1.05) < 0.002, fitted


def test_the_page_shows_the_placement_example_as_it_is():
    block = re.findall(r"```python\n(.*?)```", PAGE, flags=re.S)[1]
    assert block == (ROOT / "examples" / "rail_pitch.py").read_text()


def test_the_placement_example_turns_each_marker_by_its_own_configurations_pitch(tmp_path):
    """The example effect against the rotation written out by hand: at insertion rho1 every marker of the
    null-effect prediction turned about the base's x axis by pitch * rho1."""
    from cannula_cli import api

    api.load_effects(ROOT / "examples" / "rail_pitch.py")
    path = tmp_path / "path.csv"
    path.write_text("config,rho1_mm,alpha1_deg,rho2_mm,alpha2_deg,rho3_mm,alpha3_deg\n"
                    "near,5,0,30,30,60,0\nfar,60,90,90,150,130,-40\n")
    pitch_deg_per_m = 12.0

    def tips(values):
        simulation = api.simulate(ROOT / "designs" / "three_tube.toml", path, effects=["rail_pitch"], values=values,
                                  markers=["tip", "end1"], frame="identity")
        return [(row.rho_mm[0], row.position_mm) for row in simulation.rows if row.marker is not None]

    for (rho1, straight), (_, pitched) in zip(tips({"rail_pitch_deg_per_m": 0.0}), tips({"rail_pitch_deg_per_m": pitch_deg_per_m})):
        angle = np.radians(pitch_deg_per_m * rho1 / 1000.0)
        by_hand = np.array([straight[0], np.cos(angle) * straight[1] - np.sin(angle) * straight[2],
                            np.sin(angle) * straight[1] + np.cos(angle) * straight[2]])
        assert np.allclose(pitched, by_hand, atol=1e-9), (rho1, pitched, by_hand)
        assert np.linalg.norm(pitched - straight) > 1e-3  # the effect is seen at all
