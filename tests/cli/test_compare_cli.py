"""`cannula compare`: the same measurements under the design and the design with the effect the data hide."""

import json

from typer.testing import CliRunner

from cannula_cli.cli.app import app
from tests.conftest import DESIGNS, ROOT


def test_the_error_falls_from_the_design_to_the_design_with_the_hidden_effect(tmp_path):
    with_offset = tmp_path / "with_angle_offset.toml"
    with_offset.write_text((DESIGNS / "webster2008.toml").read_text().replace(
        "[model]\n", '[model]\neffects = ["angle_offset"]\n', 1).replace('name = "webster2008"', 'name = "with_angle_offset"', 1))
    measured = ROOT / "examples" / "webster2008_measured.csv"  # hides a 6 deg zero offset of the wire
    result = CliRunner().invoke(app, ["compare", str(measured), str(DESIGNS / "webster2008.toml"), str(with_offset),
                                      "--folds", "3", "--json", "-q", "--report", "--reports-dir", str(tmp_path / "reports")])
    assert result.exit_code == 0, result.output
    payload = json.loads(result.output[result.output.index("{"):])
    design, fitted = payload["models"]
    assert fitted["effects"] == ["transmission_torsion", "angle_offset"]
    assert fitted["heldout_error_mm"] < 0.5 * design["heldout_error_mm"]
    assert fitted["heldout_over_noise"] < 1.3 < design["heldout_over_noise"]
    assert abs(fitted["parameters"]["alpha2_offset_deg"] - 6.0) < 0.6
    report = (tmp_path / "reports" / "compare_webster2008_measured" / "compare.md").read_text()
    assert report.splitlines()[2] == "## The error falling" and "compare_error_falling.png" in report
    assert (tmp_path / "reports" / "compare_webster2008_measured" / "compare_error_falling.png").stat().st_size > 10_000
    # the API gives the numbers the command printed
    from cannula_cli import api

    compared = api.compare(measured, [DESIGNS / "webster2008.toml", with_offset], folds=3)
    assert [m.label for m in compared.models] == [m["label"] for m in payload["models"]]
    for printed, model in zip(payload["models"], compared.models):
        assert printed["heldout_error_mm"] == model.score.heldout_error_mm
        assert printed["parameters"] == model.score.values


def test_compare_refuses_more_folds_than_configurations(tmp_path):
    import pytest

    from cannula_cli import api
    from cannula_cli.specs.errors import SpecError

    measured = ROOT / "examples" / "webster2008_measured.csv"
    with pytest.raises(SpecError, match="cannot fill 50 folds"):
        api.compare(measured, [DESIGNS / "webster2008.toml"], folds=50)
    result = CliRunner().invoke(app, ["compare", str(measured), str(DESIGNS / "webster2008.toml"), "--folds", "50"])
    assert result.exit_code == 2 and "--folds" in result.output and "cannot fill 50 folds" in result.output
