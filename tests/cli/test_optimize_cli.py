"""``cannula optimize``: the optimised design is written over a copy of the user's file and passes check."""

import json

import pytest
from typer.testing import CliRunner

from cannula_cli.cli.app import app

from ..conftest import ROOT

runner = CliRunner()
EXAMPLE = ROOT / "examples" / "snapping_prototype.toml"


def without_targets(tmp_path):
    path = tmp_path / "snapping.toml"
    path.write_text(EXAMPLE.read_text().replace('targets = "snapping_prototype_targets.csv"\n', ""))
    return path


def test_the_optimised_design_keeps_the_comments_and_passes_check(tmp_path):
    design = without_targets(tmp_path)
    out = tmp_path / "optimised.toml"
    assert runner.invoke(app, ["check", str(design)]).exit_code == 1  # it snaps as built
    result = runner.invoke(app, ["optimize", str(design), "--samples", "100", "--screen-samples", "40", "-o", str(out),
                                 "--json", "-q"])
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert payload["start"]["feasible"] is False and payload["optimised"]["feasible"] is True
    assert payload["optimised"]["yield"] >= 0.9 and payload["optimised"]["yield_ci95"][0] <= payload["optimised"]["yield"]
    text = out.read_text()
    assert "# tolerances (Sec. VI-B), held to snap_free." in text and "cannula optimize: was 0.0138" in text
    checked = runner.invoke(app, ["check", str(out)])
    assert checked.exit_code == 0, checked.output


@pytest.mark.parametrize("args, expected", [
    (["--vary", "tubes[9].od_mm=1:2"], "--vary: 'tubes[9].od_mm': tube index 9 is outside"),
    (["--vary", "tubes[1].od_mm"], "--vary: 'tubes[1].od_mm': expected path=low:high"),
    (["--vary", "tubes[1].od_mm=2:1"], "bounds [2, 1]: expected low < high"),
    (["--vary", "tubes[1].transmission_mm=150:200"], "bounds [150, 200] do not contain the design's value 218.5"),
    (["--vary", "tubes[1].id_mm"], "expected path=low:high"),
    (["--objective", "cheapest"], "--objective: 'cheapest': expected one of yield, strain, length"),
    (["--samples", "5"], "--samples: 5: expected 20 to 100,000"),
])
def test_bad_options_exit_2_with_the_option_named(tmp_path, args, expected):
    result = runner.invoke(app, ["optimize", str(without_targets(tmp_path))] + args)
    assert result.exit_code == 2
    assert expected in " ".join(result.output.split()), result.output


def test_a_bad_path_in_the_design_file_names_the_field(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(EXAMPLE.read_text().replace('"tubes[1].transmission_mm"]', '"tubes[1].sections[3].length_mm"]', 1))
    result = runner.invoke(app, ["optimize", str(path)])
    assert result.exit_code == 2
    text = " ".join(result.output.split())
    assert "optimize.vary" in text and "section index 3 is outside" in text, result.output


def test_the_example_targets_are_what_their_script_makes(tmp_path):
    import runpy
    import shutil

    (tmp_path / "examples").mkdir()
    for name in ("snapping_prototype.toml", "snapping_prototype_targets.csv", "make_optimize_targets.py"):
        shutil.copy(ROOT / "examples" / name, tmp_path / "examples" / name)
    (tmp_path / "examples" / "snapping_prototype_targets.csv").unlink()
    import os

    previous = os.getcwd()
    os.chdir(tmp_path)
    try:
        runpy.run_path("examples/make_optimize_targets.py")
    finally:
        os.chdir(previous)
    assert (tmp_path / "examples" / "snapping_prototype_targets.csv").read_text() == \
        (ROOT / "examples" / "snapping_prototype_targets.csv").read_text()


@pytest.mark.slow
def test_a_process_pool_gives_the_in_process_result(tmp_path):
    design = without_targets(tmp_path)
    runs = []
    for workers in ("1", "2"):
        result = runner.invoke(app, ["optimize", str(design), "--samples", "60", "--screen-samples", "30", "--workers", workers,
                                     "--json", "-q"])
        assert result.exit_code in (0, 1), result.output
        payload = json.loads(result.stdout)
        runs.append((payload["history"], payload["optimised"], payload["tolerance_sensitivity"]))
    assert runs[0] == runs[1]
