import pytest

from cannula_cli.specs.errors import SpecError
from cannula_cli.specs.loading import load_design

from ..conftest import DESIGNS

BASE = (DESIGNS / "webster2008.toml").read_text()


def write(tmp_path, text, name="d.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def errors_of(tmp_path, text):
    with pytest.raises(SpecError) as info:
        load_design(write(tmp_path, text))
    return "\n".join(info.value.lines())


def test_bundled_designs_load(webster_design, three_tube_design):
    assert [t.name for t in webster_design.tubes] == ["tube", "wire"]
    assert webster_design.tubes[0].material.nu == 0.425
    assert three_tube_design.tubes[2].sections[0].curvature_per_mm == 0.0


def test_malformed_toml_names_the_line(tmp_path):
    msg = errors_of(tmp_path, "name = 'x'\n[[tubes]\nod_mm = 1\n")
    assert "d.toml:2:" in msg and "not valid TOML" in msg


def test_unknown_field_is_named_with_its_line(tmp_path):
    msg = errors_of(tmp_path, BASE.replace("od_mm = 2.39", "od_mm = 2.39\nouter_diameter = 3"))
    assert "tubes[0] (tube).outer_diameter: unknown field" in msg
    assert "d.toml:18:" in msg


def test_missing_field(tmp_path):
    msg = errors_of(tmp_path, BASE.replace("transmission_mm = 218.5\n", ""))
    assert "tubes[1] (wire).transmission_mm: required field is missing" in msg


@pytest.mark.parametrize("old, new, field", [
    ("od_mm = 1.60", "od_mm = -1.6", "tubes[1] (wire).od_mm: -1.6"),
    ("length_mm = 85.0", "length_mm = 0", "tubes[1] (wire).sections[0].length_mm: 0"),
    ("transmission_mm = 93.5", "transmission_mm = 0.0", "tubes[0] (tube).transmission_mm: 0.0"),
])
def test_negative_or_zero_sizes(tmp_path, old, new, field):
    msg = errors_of(tmp_path, BASE.replace(old, new, 1))
    assert field in msg and "greater than" in msg


def test_id_not_below_od(tmp_path):
    msg = errors_of(tmp_path, BASE.replace("id_mm = 2.01", "id_mm = 2.50"))
    assert "tubes[0] (tube).id_mm: 2.5 must be below od_mm 2.39" in msg


@pytest.mark.parametrize("value", ["0.5", "0.0", "0.7"])
def test_poisson_outside_open_interval(tmp_path, value):
    text = BASE.replace("poisson = 0.425\nmax_strain = 0.08\ntolerance = { E_GPa = [41.0, 75.0], poisson = [0.30, 0.55] }",
                        f"poisson = {value}", 1)
    msg = errors_of(tmp_path, text)
    assert f"tubes[0] (tube).material.poisson: {value}" in msg


def test_tubes_that_do_not_nest(tmp_path):
    msg = errors_of(tmp_path, BASE.replace("od_mm = 1.60", "od_mm = 2.10"))
    assert "tubes[1] (wire).od_mm: tube 2 (wire): od_mm 2.1 must be below tube 1's (tube) id_mm 2.01" in msg


def test_unreachable_joint_values_say_which_and_why(tmp_path):
    text = BASE.replace("partial_overlap = { rho_mm = [30.0, 78.0]", "partial_overlap = { rho_mm = [30.0, 30.0]")
    text = text.replace("rho_mm = [[30.0, 30.0], [40.0, 100.0]]", "rho_mm = [[30.0, 30.0], [30.0, 100.0]]")
    msg = errors_of(tmp_path, text)
    assert "joints.configurations.partial_overlap.rho_mm[1]" in msg
    assert "distal end at 115 mm would be inside tube 1, which ends at 122.3 mm" in msg


def test_joint_values_outside_the_limits(tmp_path):
    msg = errors_of(tmp_path, BASE.replace("home = { rho_mm = [30.0, 40.0]", "home = { rho_mm = [30.0, 120.0]"))
    assert "joints.home.rho_mm[1]: tube 2 (wire): 120 is outside the joint limits [40, 100]" in msg


def test_wrong_number_of_joint_values(tmp_path):
    msg = errors_of(tmp_path, BASE.replace("alpha_deg = [0.0, 0.0] }\n\n[joints.limits]", "alpha_deg = [0.0] }\n\n[joints.limits]"))
    assert "joints.home.alpha_deg: has 1 values; expected 2" in msg


def test_tolerance_range_must_centre_on_nominal(tmp_path):
    msg = errors_of(tmp_path, BASE.replace("E_GPa = [41.0, 75.0]", "E_GPa = [41.0, 80.0]", 1))
    assert "tubes[0] (tube).material.tolerance.E_GPa" in msg and "middle at 60.5" in msg


def test_bad_tolerance_text(tmp_path):
    msg = errors_of(tmp_path, BASE.replace('curvature_per_mm = "10%"', 'curvature_per_mm = "ten percent"', 1))
    assert "tubes[0] (tube).sections[0].tolerance.curvature_per_mm" in msg and "'ten percent'" in msg


def test_file_not_found(tmp_path):
    with pytest.raises(SpecError, match="file not found"):
        load_design(tmp_path / "nope.toml")


def test_model_loads_are_validated_and_reach_the_core(tmp_path):
    base = (DESIGNS / "webster2008.toml").read_text()
    good = tmp_path / "g.toml"
    good.write_text(base.replace('mechanics = "transmission"', 'mechanics = "distributed"\ngravity_m_per_s2 = [0.0, -9.81, 0.0]\ncurved_torsion_scale = 2.0'))
    design = load_design(good)
    assert design.model.loads().gravity == (0.0, -9.81, 0.0)
    assert all(t.curved_torsion_scale == 2.0 for t in design.robot.tubes.tubes)
    bad = tmp_path / "b.toml"
    bad.write_text(base.replace('mechanics = "transmission"', 'mechanics = "transmission"\ngravity_m_per_s2 = [0.0, -9.81]'))
    with pytest.raises(SpecError, match="b.toml:10: model.gravity_m_per_s2"):
        load_design(bad)


POLYMER = BASE.replace("poisson = 0.425", "G_GPa = 14.5", 1).replace("poisson = [0.30, 0.55]", "G_GPa = 2.0", 1)


def test_a_shear_modulus_need_not_be_isotropic(tmp_path):
    """A polymer tube with G = E/4 (an isotropic Poisson's ratio of 1) is a valid tube."""
    design = load_design(write(tmp_path, POLYMER))
    tube = design.robot.tubes.tubes[0]
    assert tube.G == pytest.approx(14.5e3) and tube.E == pytest.approx(58e3)


def test_tolerance_propagates_the_shear_modulus_tolerance(tmp_path):
    from cannula_cli.analysis.tolerance import propagate_linear, quantities_from_design

    quantities = quantities_from_design(load_design(write(tmp_path, POLYMER)))
    assert "tube 1 (tube) G_GPa" in [q.name for q in quantities.items]
    c1 = propagate_linear(quantities).parameter("c1_Nmm_per_rad")
    # c1 = G J / L: a relative change of G moves c1 by the same relative amount
    J = 3.141592653589793 / 32 * (2.39**4 - 2.01**4)
    assert c1.nominal == pytest.approx(14.5e3 * J / 93.5)


@pytest.mark.parametrize("value, expected", [
    ("0.0145", "G_GPa: 0.0145 GPa with E_GPa 58: expected a shear modulus between E/100"),
    ("inf", "G_GPa"),
])
def test_an_absurd_shear_modulus_is_refused(tmp_path, value, expected):
    assert expected in errors_of(tmp_path, BASE.replace("poisson = 0.425", f"G_GPa = {value}", 1))


def test_infinite_dimensions_are_refused(tmp_path):
    assert "od_mm" in errors_of(tmp_path, BASE.replace("od_mm = 2.39", "od_mm = inf", 1))


@pytest.mark.parametrize("old, new, expected", [
    ("od_mm = 2.39", 'od_mm = "2.39"', "tubes[0] (tube).od_mm: '2.39': is text; expected a number (written without quotes)"),
    ("snap_free = false", 'snap_free = "yes"', "requirements.snap_free: 'yes': expected true or false (written without quotes)"),
    ("od_mm = 2.39", "od_mm = true", "od_mm: True: is a true/false value; expected a number"),
])
def test_values_of_the_wrong_type_are_refused_not_converted(tmp_path, old, new, expected):
    assert expected in errors_of(tmp_path, BASE.replace(old, new, 1))


def test_a_design_saved_elsewhere_is_its_own_and_finds_its_files(tmp_path):
    """Written to another folder, a design gets a name of its own (its reports do not overwrite the original's)
    and the files it names are rewritten relative to its new folder, or refused with the reason where a design
    could not name them (outside its folder)."""
    import shutil

    from cannula_cli.specs.errors import SpecError
    from cannula_cli.specs.loading import load_design
    from cannula_cli.specs.saving import write_calibrated_design, write_design_with_values
    from tests.conftest import ROOT

    (tmp_path / "a" / "sub").mkdir(parents=True)
    (tmp_path / "b").mkdir()
    shutil.copy(ROOT / "examples" / "snapping_prototype.toml", tmp_path / "a" / "sub" / "proto.toml")
    shutil.copy(ROOT / "examples" / "snapping_prototype_targets.csv", tmp_path / "a" / "sub")
    original = tmp_path / "a" / "sub" / "proto.toml"
    out = write_design_with_values(original, tmp_path / "a" / "optimised.toml", [(("tubes", 0, "od_mm"), 2.39)])
    moved = load_design(out)
    assert moved.name == "optimised"
    assert (out.parent / moved.optimize.targets).resolve() == (tmp_path / "a" / "sub" / "snapping_prototype_targets.csv").resolve()
    with pytest.raises(SpecError, match="optimize.targets.*outside"):
        write_design_with_values(original, tmp_path / "b" / "optimised.toml", [(("tubes", 0, "od_mm"), 2.39)])
    assert not (tmp_path / "b" / "optimised.toml").exists()
    measured = tmp_path / "a" / "sub" / "measured.csv"
    shutil.copy(ROOT / "examples" / "webster2008_measured.csv", measured)
    saved = write_calibrated_design(ROOT / "designs" / "webster2008.toml", tmp_path / "a" / "fitted.toml",
                                    {"mechanics": "transmission", "parameters": {"b2": 5.0}, "measurements": str(measured)})
    fitted = load_design(saved)
    assert fitted.name == "fitted"
    assert (saved.parent / fitted.calibration.measurements).resolve() == measured.resolve()
