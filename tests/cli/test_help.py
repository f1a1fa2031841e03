"""Help that names a registry is generated from it and agrees with what the command accepts."""

import itertools
import re

from typer.testing import CliRunner

from cannula_cli.cli.app import app
from cannula_cli.core.effects import EFFECTS
from cannula_cli.core.parameters import available_parameters, parameter_forms
from tests.conftest import ROOT


def expanded(form: str) -> set[str]:
    """The names a form of ``parameter_forms`` stands for, for two and three tubes."""
    name, _, condition = form.partition(" (")
    low = int(re.search(r"i >= (\d+)", condition).group(1)) if "i >=" in condition else 1
    options = [[str(i) for i in range(low, 4)] if part == "<i>" else part.strip("<>").split("|") if part.startswith("<")
               else [part] for part in re.split(r"(<[^>]+>)", name) if part]
    return {"".join(choice) for choice in itertools.product(*options)}


def help_text(*command) -> str:
    return " ".join(CliRunner().invoke(app, [*command, "--help"], env={"COLUMNS": "200"}).output.split())


def test_every_form_the_fit_help_lists_is_accepted_and_every_accepted_name_is_listed():
    accepted = set(available_parameters(2)) | set(available_parameters(3))
    listed = set().union(*(expanded(f) for f in parameter_forms()))
    assert listed == accepted
    text = help_text("calibrate")
    for form in parameter_forms():
        assert form in text, form


def test_a_name_of_a_known_family_that_is_no_parameter_is_refused_with_why():
    for name, why in (("alpha1_offset_deg", "registration of the measurement frame"), ("clearance1_fraction", "i >= 2"),
                      ("torsion4_scale", "tubes 1 to 2"), ("bending1_scale", "reference")):
        result = CliRunner().invoke(app, ["calibrate", str(ROOT / "designs" / "webster2008.toml"),
                                          str(ROOT / "examples" / "webster2008_measured.csv"), "--fit", name])
        assert result.exit_code == 2 and why in " ".join(result.output.split()), (name, result.output)


def test_the_effects_a_diagnosis_tries_are_the_ones_its_help_lists():
    text = help_text("diagnose")
    for name in EFFECTS:
        assert name in text, name


def test_help_says_where_reports_go_and_what_effects_from_does_for_each_command():
    assert "--reports-dir/compare_<measurement file name>/" in help_text("compare")
    effects_list = help_text("effects", "list")
    assert "listed beside the built-in ones" in effects_list and "loaded before the design" not in effects_list


def test_tables_at_eighty_columns_keep_every_name_whole_and_fit():
    """"c1_Nmm_per_r/ad", "critical_ove/rlap_mm", "alpha2_offset_d/eg" at 80 columns."""
    import json

    runner = CliRunner()
    design, measured = str(ROOT / "designs" / "webster2008.toml"), str(ROOT / "examples" / "webster2008_measured.csv")
    for command in (["tolerance", design, "--samples", "0", "--tip-samples", "0"],
                    ["calibrate", design, measured, "--fit", "b1_per_m,b2,alpha2_offset_deg"]):
        text = runner.invoke(app, command, env={"COLUMNS": "80"}).stdout
        assert max(len(line) for line in text.splitlines()) <= 80
        payload = json.loads(runner.invoke(app, command + ["--json"]).stdout)
        names = list(payload["parameters"])
        assert names and all(name in text for name in names if name not in ("b1_per_m", "b2")), names


def test_the_losses_and_markers_a_help_names_are_the_ones_accepted():
    from cannula_cli.analysis.calibration.losses import LOSSES
    from cannula_cli.specs.measurements import parse_marker

    text = help_text("calibrate")
    assert all(name in text for name in LOSSES)
    refused = CliRunner().invoke(app, ["calibrate", str(ROOT / "designs" / "webster2008.toml"),
                                       str(ROOT / "examples" / "webster2008_measured.csv"), "--loss", "huber"])
    assert refused.exit_code == 2 and all(name in refused.output for name in LOSSES)
    simulate = help_text("simulate")
    assert "tip, tool, end<i>, s=<mm>" in simulate
    for marker in ("tip", "tool", "end1", "end2", "s=15"):
        parse_marker(marker, 3)  # every form the help names is read
