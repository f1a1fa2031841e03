import json

import pytest
from typer.testing import CliRunner

from cannula_cli.cli.app import app
from cannula_cli.specs.loading import load_design

from ..conftest import DESIGNS

runner = CliRunner()
WEBSTER = str(DESIGNS / "webster2008.toml")


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def compared(paper_protocol_csv, tmp_path_factory):
    """One run comparing both models, with a report and a saved design."""
    folder = tmp_path_factory.mktemp("calibrate")
    result = run("calibrate", WEBSTER, paper_protocol_csv, "--model", "rigid,transmission", "--json",
                 "--report", "--reports-dir", folder / "reports", "--save", folder / "fitted.toml")
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout), folder


def test_json_has_before_after_parameters_and_nuisance(compared):
    payload, _ = compared
    assert payload["model"] == "rigid" and [m["model"] for m in payload["models"]] == ["rigid", "transmission"]
    transmission = payload["models"][1]
    for stage in ("before", "after"):
        for key in ("mean_tip_error_mm", "max_tip_error_mm", "markers"):
            assert key in transmission[stage]
        assert set(transmission[stage]["markers"]) == {"tip", "end1", "s=15"}
    for name in ("b1_per_m", "b2"):
        p = transmission["parameters"][name]
        assert p["ci95_low"] < p["value"] < p["ci95_high"] and p["inside_expected"] is True
    assert set(transmission["nuisance"]) >= {"start", "fitted", "rotation_moved_deg", "origin_moved_mm"}
    assert payload["models"][0]["after"]["mean_tip_error_mm"] > 5 * transmission["after"]["mean_tip_error_mm"]
    assert len(transmission["residuals"]) == 78 and transmission["residuals"][0]["line"] == 2


def test_report_has_the_comparison_and_every_plot(compared):
    payload, folder = compared
    report = (folder / "reports" / "webster2008" / "calibration_shape.md").read_text()  # named by its data: shape.csv
    for heading in ("## Verdict", "## rigid model", "## transmission model", "**Where it fails.**",
                    "sum of Euclidean distances", "## Error of every configuration after fitting"):
        assert heading in report
    # the report opens with its verdict and the models side by side
    assert report.index("## Verdict") < report.index("The transmission model fits best") < report.index("| model |") \
        < report.index("## Data")
    for png in ("calibration_shape_errors.png", "calibration_shape_residuals.png", "calibration_shape_worst_shapes.png"):
        assert (folder / "reports" / "webster2008" / png).stat().st_size > 10_000
        assert f"]({png})" in report


def test_saved_design_keeps_the_file_and_later_commands_use_the_fit(compared):
    payload, folder = compared
    saved = folder / "fitted.toml"
    text = saved.read_text()
    assert "# The prototype of Webster, Romano and Cowan" in text  # the user's comments survive
    assert payload["saved"]["model"] == "transmission"
    design = load_design(saved)
    fitted = payload["models"][1]["parameters"]
    assert design.calibration.parameters == pytest.approx({k: v["value"] for k, v in fitted.items()})
    nominal = json.loads(run("fk", WEBSTER, "--alpha", "0,180", "--json").stdout)
    calibrated = json.loads(run("fk", saved, "--alpha", "0,180", "--json").stdout)
    assert calibrated["calibrated_parameters"] == design.calibration.parameters
    assert calibrated["configurations"][0]["psi_deg"] != nominal["configurations"][0]["psi_deg"]


def test_recalibrating_the_saved_design_gives_the_same_numbers(compared, paper_protocol_csv):
    payload, folder = compared
    again = json.loads(run("calibrate", folder / "fitted.toml", paper_protocol_csv, "--json").stdout)
    for name, p in payload["models"][1]["parameters"].items():
        assert again["parameters"][name]["value"] == pytest.approx(p["value"], rel=1e-3)
    assert again["before"]["mean_tip_error_mm"] == pytest.approx(payload["models"][1]["after"]["mean_tip_error_mm"], rel=0.05)


def test_human_output_names_the_loss_and_the_failure(paper_protocol_csv):
    result = run("calibrate", WEBSTER, paper_protocol_csv, "--model", "rigid", "--noise-mm", "0.5")
    assert result.exit_code == 0, result.output
    flat = " ".join(result.stdout.split())
    assert "sum of Euclidean distances" in flat
    assert "grows with relative rotation alpha2 - alpha1" in flat
    assert "times what the noise alone gives" in flat


@pytest.mark.parametrize("args, expected", [
    (("--fit", "b3"), "--fit: unknown parameter 'b3' for 2 tubes"),
    (("--fit", "B,bending2_scale"), "--fit: ['B', 'bending2_scale'] all set the stiffness ratio"),
    (("--loss", "l1"), "--loss: 'l1': expected one of distance, least_squares, robust"),
    (("--model", "elastic"), "--model: unknown mechanics model 'elastic'; expected one of rigid, transmission, distributed"),
    (("--noise-mm", "-1"), "--noise-mm: -1 mm: expected 0.0001 to 100 mm"),
    (("--noise-mm", "inf"), "--noise-mm: inf mm: expected 0.0001 to 100 mm"),
    (("--noise-deg", "0"), "--noise-deg: 0 deg: expected 0.0001 to 90 deg"),
    (("--frame", "camera"), "--frame: 'camera': expected one of fit, registered, as-measured"),
    (("--fit", "curved_torsion_scale"), "--fit: curved_torsion_scale is a parameter of the distributed model"),
])
def test_bad_options_exit_2_with_the_option_named(paper_protocol_csv, args, expected):
    result = run("calibrate", WEBSTER, paper_protocol_csv, *args)
    assert result.exit_code == 2 and expected in result.stderr, result.output


def test_bad_measurements_exit_2_naming_file_and_line(tmp_path):
    path = tmp_path / "m.csv"
    path.write_text("config,rho1_mm,alpha1_deg,rho2_mm,alpha2_deg,marker,x_mm,y_mm,z_mm\n0,30,0,40,0,tip,1,2,oops\n")
    result = run("calibrate", WEBSTER, path)
    assert result.exit_code == 2 and f"{path}:2: z_mm: 'oops' is not a finite number" in result.stderr
    assert "Traceback" not in result.output


def test_skip_bad_rows_reports_each_skipped_row(paper_protocol_csv, tmp_path):
    lines = paper_protocol_csv.read_text().splitlines()
    lines.insert(3, lines[2].replace("end1", "knee"))
    path = tmp_path / "with_bad_row.csv"
    path.write_text("\n".join(lines) + "\n")
    result = run("calibrate", WEBSTER, path, "--model", "rigid", "--skip-bad-rows", "--json")
    assert result.exit_code == 0, result.output
    skipped = json.loads(result.stdout)["skipped_rows"]
    assert len(skipped) == 1 and skipped[0]["line"] == 4 and "unknown marker 'knee'" in skipped[0]["message"]


def test_one_configuration_gives_no_interval_rather_than_a_zero_width_one(tmp_path):
    from tests.conftest import ROOT

    path = tmp_path / "one.csv"
    path.write_text("\n".join((ROOT / "examples" / "webster2008_measured.csv").read_text().splitlines()[:4]) + "\n")
    result = run("calibrate", WEBSTER, path, "--json")
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    for name in ("b1_per_m", "b2"):
        assert payload["parameters"][name]["identifiable"] is False
        assert payload["parameters"][name]["ci95_low"] is None and payload["parameters"][name]["ci95_high"] is None


@pytest.mark.parametrize("gravity", [
    None, pytest.param("[0.0, -9.81, 0.0]", marks=pytest.mark.slow)])  # gravity: the rod model, a minute
def test_the_command_and_the_api_calibrate_alike(tmp_path, gravity):
    """A design with [model] effects, a saved calibration (an offset it does not refit) and known loads:
    `cannula calibrate` and `api.calibrate` fit the same parameters from the same start to the same numbers."""
    import json

    from typer.testing import CliRunner

    from cannula_cli import api
    from cannula_cli.cli.app import app
    from tests.conftest import DESIGNS, ROOT

    text = (DESIGNS / "webster2008.toml").read_text().replace("[model]\n", '[model]\neffects = ["angle_offset"]\n'
                                                                        + (f"gravity_m_per_s2 = {gravity}\n" if gravity else ""), 1)
    text += '\n[calibration]\nmechanics = "transmission"\nparameters = { b1_per_m = 5.5, rho2_offset_mm = 0.4 }\n'
    design_file = tmp_path / "with_effects.toml"
    design_file.write_text(text)
    measured = ROOT / "examples" / "webster2008_measured.csv"
    result = CliRunner().invoke(app, ["calibrate", str(design_file), str(measured), "--json", "-q"])
    assert result.exit_code == 0, result.output
    printed = json.loads(result.output[result.output.index("{"):])
    design = api.load(design_file)
    fitted = api.calibrate(design, api.measurements(design, measured))
    assert set(printed["parameters"]) == set(fitted.values) == {"torsion1_scale", "torsion2_scale", "alpha2_offset_deg"}
    for name, value in fitted.values.items():
        assert printed["parameters"][name]["value"] == pytest.approx(value, rel=1e-9, abs=1e-12)
    assert printed["after"]["mean_error_mm"] == pytest.approx(fitted.after.mean_mm, rel=1e-9)


def test_recalibrating_a_saved_design_says_what_it_started_from(tmp_path):
    """A design with a [calibration] table starts its fit there, and says so, naming the file it came from."""
    from tests.conftest import ROOT

    measured = ROOT / "examples" / "webster2008_measured.csv"
    saved = tmp_path / "saved.toml"
    saved.write_text((DESIGNS / "webster2008.toml").read_text() + '\n[calibration]\nmechanics = "transmission"\n'
                     'parameters = { b1_per_m = 5.3, b2 = 5.9 }\nmeasurements = "day1.csv"\nmean_tip_error_mm = 0.2\n')
    payload = json.loads(run("calibrate", saved, measured, "--json", "--quiet").stdout)
    assert payload["started_from"] == ("the fit starts from the design's [calibration] values, calibrated on day1.csv "
                                       "(mean tip error 0.20 mm then)")
    assert payload["parameters"]["b1_per_m"]["start"] == 5.3
    assert json.loads(run("calibrate", WEBSTER, measured, "--json", "--quiet").stdout)["started_from"] is None


def test_the_noise_the_repeats_give_judges_the_fit_as_a_stated_one_does_and_the_progress_says_its_units():
    """Without --noise-mm the summary had no "against the noise" line, and the progress called residuals in units
    of the 1 mm default weight "noise levels"."""
    import re

    from ..conftest import ROOT

    measured = ROOT / "examples" / "webster2008_measured.csv"
    payload = json.loads(run("calibrate", WEBSTER, measured, "--fit", "b1_per_m,b2,alpha2_offset_deg", "--json").stdout)
    estimate = payload["noise_estimate"]
    assert estimate["stated_mm"] is None and estimate["used_mm"] == estimate["from_repeats_mm"] > 0
    verdict = [line for line in payload["summary"] if "expected from" in line]
    assert len(verdict) == 1 and f"{estimate['from_repeats_mm']:.3g} mm noise" in verdict[0]
    mean = payload["after"]["mean_error_mm"]
    expected = 2 * estimate["from_repeats_mm"] * (2 / 3.141592653589793) ** 0.5  # mean distance of 3-D Gaussian noise
    assert f"Mean error {mean:.2f} mm against {expected:.2f} mm" in verdict[0]
    progress = run("calibrate", WEBSTER, measured, "--fit", "alpha2_offset_deg").output
    assert "noise levels" not in progress and re.search(r"RMS residual \S+ in units of the 1 mm weight", progress)


def test_a_fit_that_raises_the_largest_error_says_so():
    from types import SimpleNamespace

    from cannula_cli.reports.calibration import worst_rise

    result = SimpleNamespace(before=SimpleNamespace(max_tip_mm=1.22, mean_tip_mm=0.5),
                             after=SimpleNamespace(max_tip_mm=1.87, mean_tip_mm=0.3))
    assert "rose from 1.22 to 1.87 mm" in worst_rise(result)[0]
    result.after.max_tip_mm = 1.0
    assert worst_rise(result) == []
