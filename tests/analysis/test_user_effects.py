"""Effects of a user's own: loaded from a file, checked before they are trusted, refused when not loaded."""

import numpy as np
import pytest
from typer.testing import CliRunner

from cannula_cli.analysis.effect_checks import check_effect
from cannula_cli.analysis.simulation import simulate
from cannula_cli.cli.app import app
from cannula_cli.core.effects import EFFECTS, EffectError
from cannula_cli.specs.errors import SpecError
from cannula_cli.specs.loading import load_design
from cannula_cli.specs.plugins import load_effects_file
from tests.conftest import DESIGNS, ROOT

EFFECT_FILES = ROOT / "tests" / "data" / "effects"
WEBSTER = DESIGNS / "webster2008.toml"


def test_a_user_effect_is_applied_as_a_built_in_is():
    load_effects_file(ROOT / "examples" / "gear_ratio.py")
    assert "gear_ratio" in EFFECTS and not EFFECTS["gear_ratio"].built_in
    design = load_design(WEBSTER)
    path = [("0", np.array([30.0, 60.0]), np.array([0.0, 100.0]), ["tip"])]
    geared = simulate(design, path, "transmission", {"alpha2_gear_ratio": 1.1}, design.robot.known_loads)
    turned = [("0", np.array([30.0, 60.0]), np.array([0.0, 110.0]), ["tip"])]
    plain = simulate(design, turned, "transmission", {}, design.robot.known_loads)
    np.testing.assert_allclose(geared[0].position_mm, plain[0].position_mm, atol=1e-9)


def test_every_rule_an_effect_breaks_is_reported_by_the_check():
    names = load_effects_file(EFFECT_FILES / "broken.py")
    assert set(names) == {"not_null", "no_effect", "fragile", "boom"}
    design = load_design(WEBSTER)
    failed = {e: [o.rule for o in check_effect(design, EFFECTS[e]) if not o.passed] for e in names}
    assert failed["not_null"] == ["null values change nothing"]
    assert failed["no_effect"] == ["alpha2_ignored_deg moves a prediction"]
    assert failed["fragile"] == ["finite at the low bounds and the joint limits"]
    assert "curvature2_boom_scale moves a prediction" in failed["boom"]
    outcome = next(o for o in check_effect(design, EFFECTS["boom"]) if not o.passed)
    assert "boom" in outcome.detail and "broken.py" in outcome.detail and "ZeroDivisionError" in outcome.detail
    load_effects_file(ROOT / "examples" / "gear_ratio.py")
    assert all(o.passed for o in check_effect(design, EFFECTS["gear_ratio"]))


def test_bounds_that_miss_the_null_value_are_refused_when_the_file_loads():
    with pytest.raises(SpecError, match="do not contain its null value"):
        load_effects_file(EFFECT_FILES / "bad_bounds.py")


def test_a_name_or_parameter_that_clashes_is_refused(tmp_path):
    clash = tmp_path / "clash.py"
    clash.write_text("from cannula_cli.api import effect, parameter\n"
                     "X = effect('gravity', 'again', 'loads', lambda loads, v: loads,"
                     " [parameter('g_extra_m_per_s2', '-', 0.0, (-1.0, 1.0), 0.1)])\n")
    with pytest.raises(SpecError, match="'gravity'.*already defined"):
        load_effects_file(clash)
    taken = tmp_path / "taken.py"
    taken.write_text("from cannula_cli.api import effect, parameter\n"
                     "X = effect('my_offset', 'again', 'joints', lambda r, a, v: (r, a),"
                     " [parameter('alpha2_offset_deg', 'deg', 0.0, (-5.0, 5.0), 1.0)])\n")
    with pytest.raises(SpecError, match="alpha2_offset_deg.*already a parameter"):
        load_effects_file(taken)


def test_effects_a_test_loads_are_gone_after_it():
    """(the conftest fixture): tests that run commands in one process start as a fresh process would"""
    assert all(e.built_in for e in EFFECTS.values())


def test_a_user_effect_that_raises_names_itself_its_file_and_line():
    load_effects_file(EFFECT_FILES / "broken.py")
    design = load_design(WEBSTER)
    with pytest.raises(EffectError) as caught:
        simulate(design, [("0", np.array([30.0, 60.0]), np.array([0.0, 10.0]), ["tip"])], "transmission",
                 {"curvature2_boom_scale": 1.05}, design.robot.known_loads)
    text = str(caught.value)
    assert "'boom'" in text and "broken.py:" in text and "ZeroDivisionError" in text


def test_a_design_naming_an_effect_not_loaded_is_refused_and_check_runs_no_user_code(tmp_path):
    marker = tmp_path / "ran.txt"
    plugin = tmp_path / "side_effect.py"
    plugin.write_text(f"open({str(marker)!r}, 'w').write('ran')\n"
                      "from cannula_cli.api import effect, parameter\n"
                      "X = effect('not_loaded_here', 'x', 'joints', lambda r, a, v: (r, a),"
                      " [parameter('alpha2_x_deg', 'deg', 0.0, (-1.0, 1.0), 0.1)])\n")
    design = tmp_path / "design.toml"
    design.write_text(WEBSTER.read_text().replace('[model]\n', '[model]\neffects = ["not_loaded_here"]\n', 1))
    result = CliRunner().invoke(app, ["check", str(design)])
    assert result.exit_code == 2 and "--effects-from" in result.output and "not_loaded_here" in result.output
    assert not marker.exists()
    result = CliRunner().invoke(app, ["fk", str(design)])
    assert result.exit_code == 2 and "nor loaded" in result.output
    result = CliRunner().invoke(app, ["fk", str(design), "--effects-from", str(plugin)])
    assert result.exit_code == 0, result.output
    assert marker.exists()


@pytest.mark.slow  # about a minute: two diagnoses with every candidate
@pytest.mark.parametrize("effect_file, hidden, effect", [
    (ROOT / "examples" / "gear_ratio.py", {"alpha2_gear_ratio": 1.04}, "gear_ratio"),
    (EFFECT_FILES / "arc_length.py", {"tube1_arc_extra_mm": 5.0}, "outer_arc_length"),
])
def test_effects_in_two_layers_made_by_simulate_are_found_by_diagnose(tmp_path, effect_file, hidden, effect):
    from cannula_cli.analysis.diagnosis import diagnose
    from cannula_cli.specs.measurements import read_measurements
    from tests.analysis.test_lab_data import grid_path, write_file

    load_effects_file(effect_file)
    design = load_design(WEBSTER)
    rows = simulate(design, grid_path(["tip", "end1"], rho2_values=(40.0, 60.0, 80.0)), "transmission", hidden,
                    design.robot.known_loads, noise_mm=0.05, repeats=2, seed=17)
    data = read_measurements(design, write_file(tmp_path, design, rows, "hidden.csv"))
    result = diagnose(design, data, workers=1)
    assert result.recommended[0] == effect and not result.unexplained
    (name, truth), = hidden.items()
    fitted = result.steps[1].fit.parameters
    p = next(p for p in fitted if p.name == name)
    assert p.ci95_low <= truth <= p.ci95_high, p
    if effect == "gear_ratio":
        without = diagnose(design, data, workers=1, candidates=[e for e in EFFECTS if EFFECTS[e].built_in])
        assert without.unexplained and any("alpha2" in d.variable for d in without.dependence if d.significant)


def test_an_installed_package_provides_effects_through_its_entry_points(tmp_path, monkeypatch):
    """A distribution on the path whose entry points (group cannula.effects) name an effect: loaded by every command
    that loads user effects, with the entry point as its origin."""
    from cannula_cli.specs.plugins import load_installed_effects

    (tmp_path / "my_rig_effects.py").write_text(
        "from cannula_cli.api import effect, parameter\n"
        "STAGE = effect('stage_coupling', 'turning stage 1 drags stage 2', 'joints',"
        " lambda rho, alpha, v: (rho, alpha + 0 * alpha), [parameter('alpha21_coupling', '-', 0.0, (-0.1, 0.1), 0.005)])\n")
    info = tmp_path / "my_rig-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: my-rig\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[cannula.effects]\nstage = my_rig_effects:STAGE\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "stage_coupling" in load_installed_effects()
    assert EFFECTS["stage_coupling"].origin.startswith("entry point stage")
    assert load_installed_effects() == ["stage_coupling"]  # loaded once


def test_a_parameter_whose_name_does_not_end_in_its_unit_is_refused():
    from cannula_cli.api import parameter
    from cannula_cli.core.effects import user_effect

    def nothing(rho_mm, alpha_rad, values):
        return rho_mm, alpha_rad

    with pytest.raises(ValueError, match="must end in '_mm'"):
        user_effect("stretchy", "a stretch", "joints", nothing,
                    [parameter("stretch", unit="mm", null=0.0, bounds=(-1.0, 1.0), scale=0.1)])
    user_effect("stretchy", "a stretch", "joints", nothing,
                [parameter("stretch_mm", unit="mm", null=0.0, bounds=(-1.0, 1.0), scale=0.1)])
