"""cannula simulate and fk --csv: measurement files a lab could have written, and every bad option refused."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from cannula_cli.analysis.observation import quaternion_from_matrix
from cannula_cli.cli.app import app
from cannula_cli.specs.loading import load_design
from cannula_cli.specs.measurements import read_measurements
from tests.conftest import DESIGNS, ROOT

runner = CliRunner()
WEBSTER = DESIGNS / "webster2008.toml"
PATH = ROOT / "examples" / "webster2008_path.csv"


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_simulate_writes_what_it_was_asked_for(tmp_path):
    out, truth = tmp_path / "m.csv", tmp_path / "truth.json"
    result = run("simulate", WEBSTER, PATH, "-o", out, "--markers", "tip,end1", "--noise-mm", "0.2", "--noise-deg", "0.5",
                 "--sessions", "2", "--repeats", "3", "--set", "alpha2_offset_deg=4", "--truth", truth, "--seed", "3")
    assert result.exit_code == 0, result.output
    data = read_measurements(load_design(WEBSTER), out)
    assert data.sessions == ["session1", "session2"]
    assert len(data.markers) == 31 * 2 * 3 * 2 and data.has_orientation.all()
    written = json.loads(truth.read_text())
    assert written["parameters"] == {"alpha2_offset_deg": 4.0} and len(written["frames"]) == 2


def test_fk_csv_predictions_are_the_tip_pose_of_fk(tmp_path):
    out = tmp_path / "p.csv"
    result = run("fk", WEBSTER, "--alpha", "0,150", "--csv", out, "--markers", "tip", "--json")
    assert result.exit_code == 0, result.output
    record = json.loads(result.stdout)["configurations"][-1]
    last = out.read_text().splitlines()[-1].split(",")
    assert np.allclose([float(x) for x in last[6:9]], record["tip_mm"], atol=1e-4)
    q = [float(x) for x in last[9:13]]
    assert np.allclose(q, quaternion_from_matrix(np.array(record["tip_rotation"])), atol=1e-6)


@pytest.mark.parametrize("args, expected", [
    (["--set", "warp_factor=2"], "--set: 'warp_factor=2': unknown parameter 'warp_factor'"),
    (["--set", "alpha2_offset_deg=x"], "--set: 'x' is not a number"),
    (["--markers", "elbow"], "--markers: unknown marker 'elbow'"),
    (["--markers", "tip,tip"], "--markers: 'tip,tip' names a marker twice"),
    (["--sessions", "0"], "--sessions: 0: expected 1 to 20"),
    (["--repeats", "0"], "--repeats: 0: expected 1 to 1,000"),
    (["--frame", "camera"], "--frame: 'camera': expected random or identity"),
    (["--noise-mm", "-1"], "--noise-mm: -1 mm: expected 0 to 100 mm"),
    (["--noise-deg", "nan"], "--noise-deg: nan deg: expected 0 to 90 deg"),
    (["--tool-offset", "1,2"], "--tool-offset: '1,2' has 2 values; expected 3"),
    (["--effects", "magnetism"], "--effects: unknown effect 'magnetism': neither built in"),
    (["--model", "elastic"], "--model: unknown mechanics model 'elastic'; expected one of rigid, transmission, distributed"),
])
def test_bad_simulate_options_exit_2_naming_the_option(tmp_path, args, expected):
    result = run("simulate", WEBSTER, PATH, "-o", tmp_path / "m.csv", *args)
    assert result.exit_code == 2, result.output
    assert expected in result.stderr, result.stderr
    assert not (tmp_path / "m.csv").exists()


def test_fk_refuses_a_tool_marker_it_cannot_place(tmp_path):
    result = run("fk", WEBSTER, "--csv", tmp_path / "p.csv", "--markers", "tool")
    assert result.exit_code == 2 and "--markers: the tool marker's offset from the tip is not known" in result.stderr


def test_simulate_writes_the_joint_values_of_the_path_as_given(tmp_path):
    """The measurement file carries the configurations the path asked for, digit for digit (a lab's encoder
    values are not rounded on the way)."""
    path = tmp_path / "path.csv"
    path.write_text("config,rho1_mm,alpha1_deg,rho2_mm,alpha2_deg\na,30,-85.81961234,57.90951234,226.24251234\n"
                    "b,30,0.1,40.000001,359.9999999\n")
    out = tmp_path / "m.csv"
    assert run("simulate", WEBSTER, path, "-o", out, "--quiet").exit_code == 0
    data = read_measurements(load_design(WEBSTER), out)
    assert data.alpha_deg.tolist() == [[-85.81961234, 226.24251234], [0.1, 359.9999999]]
    assert data.rho_mm.tolist() == [[30.0, 57.90951234], [30.0, 40.000001]]


def test_a_path_in_radians_is_refused_by_every_reader_of_joint_values_as_a_measurement_file_is(tmp_path):
    import numpy as np

    from ..conftest import DESIGNS

    path = tmp_path / "radians.csv"
    path.write_text("config,rho1_mm,alpha1_deg,rho2_mm,alpha2_deg\n"
                    + "".join(f"c{k},30,0,60,{a:.3f}\n" for k, a in enumerate(np.linspace(0, 3.49, 6))))
    design = str(DESIGNS / "webster2008.toml")
    for command in (["simulate", design, str(path), "-o", str(tmp_path / "out.csv")], ["fk", design, "--configs", str(path)]):
        refused = CliRunner().invoke(app, command)
        words = " ".join(refused.output.split())
        assert refused.exit_code == 2 and "look like radians" in words and "--units-as-written" in words, refused.output
        assert CliRunner().invoke(app, command + ["--units-as-written", "-q"]).exit_code == 0


def test_comment_lines_are_skipped_and_the_summary_counts_what_was_written(tmp_path):
    """A comment line read as "rho1_mm: '' is not a finite number"; a path of 60 configurations was summed up as
    "0 waypoints"; --effects without --set simulated the effect at its null values without a word."""
    path = tmp_path / "commented.csv"
    path.write_text("# two configurations of the prototype\nconfig,rho1_mm,alpha1_deg,rho2_mm,alpha2_deg\n"
                    "c1,30,0,60,30\n  # between them\nc2,30,0,60,90\n")
    out = tmp_path / "out.csv"
    result = CliRunner().invoke(app, ["simulate", str(DESIGNS / "webster2008.toml"), str(path), "-o", str(out),
                                      "--effects", "backlash"])
    assert result.exit_code == 0, result.output
    words = " ".join(result.output.split())
    assert "2 measured rows at 2 visited configurations" in words
    assert "--effects backlash: none of its parameters is set" in words and "as if absent" in words
    assert [line.split(",")[0] for line in out.read_text().splitlines()[1:]] == ["c1", "c2"]
