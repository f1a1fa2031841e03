"""Every `cannula` command in the README, examples/README.md and docs/commands.md runs as written, from a copy of the
repository, and the bundled example data are what their documented commands make."""

import csv
import glob
import os
import re
import shlex
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cannula_cli.cli.app import app
from tests.conftest import ROOT

DOCUMENTS = [ROOT / "README.md", ROOT / "examples" / "README.md", ROOT / "docs" / "commands.md"]
# commands that take more than a few seconds: run with -m slow
SLOW = ("cannula diagnose", "cannula review designs/*.toml", "--overlap 20:90:1", "--samples 200000",
        "designs/three_tube.toml examples/three_tube_tracked.csv", "--model rigid,transmission",
        "cannula bifurcation designs/webster2008.toml --sweep --report", "diagnosed.toml",
        "examples/webster2008_measured.csv --report", "alpha2_offset_deg --loss robust", "cannula review designs/webster2008.toml --json",
        "--from partial_overlap", "webster2008_targets.csv", "--configs configs.csv", "examples/snapping_prototype.toml",
        "optimised.toml", "examples/gear_ratio_measured.csv --effects-from", "cannula review designs/three_tube.toml",
        "--html")


def documented_commands() -> list[tuple[str, str]]:
    """(document, command) for every line of a bash block that runs cannula."""
    out = []
    for document in DOCUMENTS:
        for block in re.findall(r"```bash\n(.*?)```", document.read_text(), flags=re.S):
            for line in block.splitlines():
                at = line.find("cannula ")
                if at < 0 or line.lstrip().startswith("#"):
                    continue
                if at > 0 and not line[:at].rstrip().endswith("&&"):
                    continue  # cannula is not the command of this line
                out.append((document.relative_to(ROOT).as_posix(), line[at:].strip()))
    return out


COMMANDS = documented_commands()


def test_the_readme_documents_commands_to_run():
    assert len(COMMANDS) >= 25
    assert any("cannula simulate" in c for _, c in COMMANDS) and any("examples/" in c for _, c in COMMANDS)


@pytest.fixture(scope="module")
def repository_copy(tmp_path_factory):
    """A scratch copy of what the documented commands read, so that what they write lands there."""
    root = tmp_path_factory.mktemp("repository")
    for folder in ("designs", "examples", "tests/data"):
        shutil.copytree(ROOT / folder, root / folder)
    return root


def run_documented(command: str, cwd: Path):
    words = shlex.split(command, comments=True)[1:]
    expanded = []
    for word in words:
        expanded += sorted(glob.glob(word, root_dir=cwd)) if "*" in word else [word]
    previous = os.getcwd()
    os.chdir(cwd)
    try:
        return CliRunner().invoke(app, expanded, catch_exceptions=False)
    finally:
        os.chdir(previous)


@pytest.mark.parametrize("document, command", [
    pytest.param(d, c, marks=[pytest.mark.slow] if any(s in c for s in SLOW) else [], id=f"{d}: {c[:90]}")
    for d, c in COMMANDS
])
def test_a_documented_command_runs_as_written(repository_copy, document, command):
    started = time.process_time()
    if "--scheduler tcp://host:8786" in command:  # the cluster the README starts: a LocalCluster of worker processes
        distributed = pytest.importorskip("distributed")
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster:
            result = run_documented(command.replace("tcp://host:8786", cluster.scheduler_address), repository_copy)
    else:
        result = run_documented(command, repository_copy)
    assert result.exit_code == 0, f"{command}\n{result.output}"
    print(f"{time.process_time() - started:.1f} s CPU: {command}")


def read_numbers(path: Path) -> tuple[list[list[str]], np.ndarray]:
    rows = list(csv.reader(path.read_text().splitlines()))
    numbers = [[float(x) for x in row if re.fullmatch(r"-?\d+(\.\d+)?(e-?\d+)?", x)] for row in rows[1:]]
    text = [[x for x in row if not re.fullmatch(r"-?\d+(\.\d+)?(e-?\d+)?", x)] for row in rows]
    return text, np.array(numbers, dtype=float)


@pytest.mark.parametrize("name", ["webster2008_measured.csv", "three_tube_tracked.csv", "gear_ratio_measured.csv"])
def test_the_bundled_examples_are_what_their_commands_make(tmp_path, name):
    command = next(c for d, c in COMMANDS if d == "examples/README.md" and f"-o examples/{name}" in c)
    for folder in ("designs", "examples"):
        shutil.copytree(ROOT / folder, tmp_path / folder)
    (tmp_path / "examples" / name).unlink()
    assert run_documented(command, tmp_path).exit_code == 0
    made_text, made = read_numbers(tmp_path / "examples" / name)
    bundled_text, bundled = read_numbers(ROOT / "examples" / name)
    assert made_text == bundled_text
    assert np.allclose(made, bundled, atol=2e-4, rtol=0)  # the last digit written, give or take rounding
