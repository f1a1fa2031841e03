"""A seeded corpus of bad input for every command: each option of each command given a hostile value, and random
edits of configuration, plan, target and snap files. Whatever the value, the command answers (exit 0 or 1) or
refuses it (exit 2); an exception that reaches the top level fails, whatever its type."""

import os
import random
import shutil

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from typer.testing import CliRunner

from cannula_cli.cli.app import app, load_command
from tests.conftest import DESIGNS, PAPER_DATA, ROOT

runner = CliRunner()
HOSTILE = ["nan", "inf", "-inf", "1e308", "-1", "0", "1e-300", "999999999", "abc", "", "1,2", "[/]", ",", "-0", "2.5",
           "\x00", "é", "tip,tip", "s=-3", "end9", "1:2:3", "true"]
DESIGN, MEASURED = "webster2008.toml", "measured.csv"
# each command with small, valid inputs, so that a value the command accepts runs it through quickly
BASE = {
    "check": [DESIGN],
    "fk": [DESIGN],
    "ik": [DESIGN, "--target", "20,-40,280"],
    "optimize": [DESIGN, "--vary", "tubes[0].od_mm=2.3:2.45", "--samples", "20", "--screen-samples", "20"],
    "bifurcation": [DESIGN, "--sweep", "--overlap", "20:22:1"],
    "tolerance": [DESIGN, "--samples", "50", "--tip-samples", "10"],
    "calibrate": [DESIGN, MEASURED],
    "compare": [MEASURED, DESIGN],
    "diagnose": [DESIGN, MEASURED, "--max-steps", "1"],
    "review": [DESIGN, "--workspace-samples", "50", "--monte-carlo", "100"],
    "plan": [DESIGN, "--effects", "lengths", "--candidates", "20", "--budget", "3", "-o", "plan.csv"],
    "simulate": [DESIGN, "path.csv", "-o", "simulated.csv"],
}
NOT_FUZZED = {"--effects-from", "--scheduler"}  # Python files a user runs, and a network address


def _options():
    pairs = []
    for name in BASE:
        for param in load_command(name).params:
            if param.param_type_name == "option" and not param.is_flag and param.opts[0] not in NOT_FUZZED:
                pairs.append((name, param.opts[0]))
    return pairs


OPTIONS = _options()


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("corpus")
    shutil.copy(DESIGNS / "webster2008.toml", folder / DESIGN)
    lines = (ROOT / "examples" / "webster2008_measured.csv").read_text().splitlines()[:100]
    (folder / MEASURED).write_text("\n".join(lines) + "\n")
    shutil.copy(ROOT / "examples" / "webster2008_path.csv", folder / "path.csv")
    shutil.copy(ROOT / "examples" / "webster2008_targets.csv", folder / "targets.csv")
    shutil.copy(PAPER_DATA / "table1_bifurcation.csv", folder / "snaps.csv")
    return folder


def _answers_or_refuses(folder, args):
    previous = os.getcwd()
    os.chdir(folder)
    try:
        result = runner.invoke(app, args)
    finally:
        os.chdir(previous)
    assert result.exception is None or isinstance(result.exception, SystemExit), (args, repr(result.exception))
    assert result.exit_code in (0, 1, 2), (args, result.output)
    return result


def test_every_command_option_is_fuzzed():
    # a new option is in the corpus without a line here; an option renamed away from it fails
    assert {("calibrate", "--noise-mm"), ("bifurcation", "--step"), ("simulate", "--set"), ("plan", "--markers")} <= set(OPTIONS)
    assert len(OPTIONS) > 80


# a fit, a sweep, a search or a whole review per value: two thirds of the corpus's time
SLOW_COMMANDS = ("diagnose", "review", "bifurcation", "calibrate", "compare", "optimize", "ik")


@pytest.mark.parametrize("command, option", [
    pytest.param(c, o, marks=pytest.mark.slow) if c in SLOW_COMMANDS else (c, o) for c, o in OPTIONS],
    ids=[f"{c} {o}" for c, o in OPTIONS])
def test_a_hostile_option_value_is_answered_or_refused(inputs, command, option):
    value = random.Random(f"{command} {option}").choice(HOSTILE)  # seeded by the option: the same corpus every run
    _answers_or_refuses(inputs, [command, *BASE[command], option, value])


# --- files the commands read besides designs and measurements -------------------------------------------------

FILES = {  # file, the command that reads it (with the file's name where it goes)
    "path.csv": ["fk", DESIGN, "--configs", "{file}"],
    "plan.csv": ["simulate", DESIGN, "{file}", "-o", "simulated.csv"],
    "targets.csv": ["ik", DESIGN, "--targets", "{file}", "--starts", "2"],
    "snaps.csv": ["bifurcation", DESIGN, "--fit", "{file}"],
}


@pytest.fixture(scope="module")
def plan_file(inputs):
    _answers_or_refuses(inputs, ["plan", DESIGN, "--effects", "lengths", "--candidates", "20", "--budget", "3", "-o", "plan.csv"])
    return inputs / "plan.csv"


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(sorted(FILES)), row=st.integers(0, 8), column=st.integers(0, 7), junk=st.sampled_from(HOSTILE),
       drop=st.booleans())
def test_edited_path_plan_target_and_snap_files_are_read_or_refused(inputs, plan_file, name, row, column, junk, drop):
    lines = (inputs / name).read_text().splitlines()
    row = min(row, len(lines) - 1)
    cells = lines[row].split(",")
    if drop and len(cells) > 1:
        del cells[min(column, len(cells) - 1)]  # a missing cell
    elif column < len(cells):
        cells[column] = junk
    else:
        cells.append(junk)
    edited = inputs / f"edited_{name}"
    edited.write_text("\n".join(lines[:row] + [",".join(cells)] + lines[row + 1:]) + "\n", encoding="utf-8")
    args = [a.format(file=edited.name) for a in FILES[name]]
    result = _answers_or_refuses(inputs, args)
    if result.exit_code == 2:
        assert edited.name in result.stderr or "Usage" in result.stderr, result.stderr
