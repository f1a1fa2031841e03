"""The parameter registry: every name a design may use is known once, with its tube, unit and null value."""

import numpy as np
import pytest

from cannula_cli.core.effects import EFFECTS
from cannula_cli.core.parameters import (available_parameters, effect_parameters, nominal_values, parameter_info,
                                         tubes_with_parameters)
from tests.conftest import prototype_tubes


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_every_available_name_is_in_the_registry_with_a_tube_inside_the_set(n):
    for name in available_parameters(n):
        info = parameter_info(name)
        assert info.name == name
        assert info.tube is None or 0 <= info.tube < n
        assert info.unit


@pytest.mark.parametrize("name", ["torsion0_scale", "curvature_scale", "rho1_offset_in", "gravity_w_m_per_s2", "b3"])
def test_a_name_outside_the_registry_is_refused(name):
    with pytest.raises(ValueError, match="unknown parameter"):
        parameter_info(name)


def test_every_effect_at_its_null_values_leaves_the_tubes_as_they_were():
    tubes = prototype_tubes()
    for effect in EFFECTS:
        names = effect_parameters([effect], 2)
        nominal = nominal_values(tubes, names)
        values = {k: parameter_info(k).null_value(nominal[k]) for k in names}
        changed = tubes_with_parameters(tubes, {k: v for k, v in values.items() if k != "curved_torsion_scale"})
        assert np.allclose([t.K for t in changed.tubes], [t.K for t in tubes.tubes])
        assert np.allclose(changed.c, tubes.c)


@pytest.mark.parametrize("values", [{"b1_per_m": 3.0}, {"b2": 9.0}, {"b1_per_m": 7.0, "b2": 3.5}])
def test_b1_and_b2_change_only_the_torsional_stiffnesses(values):
    """b1 = c3 / c1 and b2 = c1 / c2 (eq. 7) are torsion parameters: fitting them must not bend the tubes."""
    tubes = prototype_tubes()
    changed = tubes_with_parameters(tubes, values)
    assert [t.K for t in changed.tubes] == [t.K for t in tubes.tubes]
    got = nominal_values(changed, ["b1_per_m", "b2", "B"])
    expected = {**nominal_values(tubes, ["b1_per_m", "b2", "B"]), **values}
    assert got == pytest.approx(expected, rel=1e-12)


def test_B_with_b1_and_b2_sets_all_three():
    tubes = prototype_tubes()
    values = {"B": 3.1, "b1_per_m": 6.0, "b2": 4.0}
    assert nominal_values(tubes_with_parameters(tubes, values), list(values)) == pytest.approx(values, rel=1e-12)
    with pytest.raises(ValueError, match="stiffness ratio"):
        tubes_with_parameters(tubes, {"B": 3.0, "bending2_scale": 1.1})
