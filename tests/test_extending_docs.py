"""docs/extending.md runs: its effect file is examples/gear_ratio.py, and its commands, in order, from a copy of the
repository, go from "not explained" (and where the rest lives) to the effect ranked first and the error at the noise."""

import json
import re
import shutil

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
    assert len(commands) == 4
    outputs = []
    for command in commands:
        result = run_documented(command, tmp_path)
        assert result.exit_code == 0, f"{command}\n{result.output}"
        outputs.append(" ".join(result.output.split()))  # rich wraps lines at the terminal's width
    unexplained, checked, found, recalibrated = outputs
    assert "Not explained" in unexplained and "The rest follows alpha2 [deg] at the tip" in unexplained
    assert "5 of 5 checks passed" in checked
    assert "recommended: gear_ratio" in found and "Not explained" not in found
    assert re.search(r"alpha2_gear_ratio = 1\.05\d*", found)
    printed = run_documented(commands[-1] + " --json", tmp_path).output  # the runner mixes in stderr's progress
    fitted = json.loads(printed[printed.index("{"):])["parameters"]["alpha2_gear_ratio"]
    assert fitted["ci95_low"] <= 1.05 <= fitted["ci95_high"] and abs(fitted["value"] - 1.05) < 0.002, fitted
