"""Diagnosis on data with a hidden effect (issue: diagnose).

Each test simulates a robot with one effect switched on (plus a camera frame
and noise) using the forward kinematics directly, writes the CSV a lab would,
and runs the diagnosis without telling it what made the data.
"""

import dataclasses

import numpy as np
import pytest

from cannula_cli.analysis.diagnosis import diagnose
from cannula_cli.core.cosserat import Loads
from cannula_cli.core.tubes import TubeSet
from cannula_cli.specs.loading import load_design
from cannula_cli.specs.measurements import read_measurements
from tests.conftest import DESIGNS
from tests.simulated import rich_protocol, simulate, write_measurements

NOISE_MM = 0.1
GRAVITY_NOISE_MM = 0.02  # the prototype sags about 0.1 mm: only a precise tracker sees it


def three_tube_protocol():
    visits = []
    for rho in ((20.0, 40.0, 70.0), (20.0, 60.0, 100.0)):
        for a2 in (-120.0, 0.0, 120.0):
            for a3 in (-120.0, 0.0, 120.0):
                visits.append((f"r{rho[1]:g}_{rho[2]:g}_{a2:g}_{a3:g}", rho, (0.0, a2, a3)))
    return visits


def hidden(tubes: TubeSet, effect: str) -> dict:
    """How the simulator switches each effect on: physics, not the diagnosis' parameters."""
    n = tubes.n
    if effect == "curved_torsion":
        return {"mechanics": "distributed"}
    if effect == "gravity":
        return {"loads": Loads(gravity=(0.0, -9.81, 0.0))}
    if effect == "precurvature":
        return {"tubes": TubeSet(tuple(dataclasses.replace(t, section_curvatures=tuple(1.09 * k for k in t.section_curvatures))
                                       for t in tubes.tubes))}
    if effect == "angle_offset":
        return {"alpha_offset_deg": [0.0] + [8.0] * (n - 1)}
    if effect == "transmission_torsion":
        return {"mechanics": "transmission"}
    return {}


def run_case(tmp_path, design_name: str, effect: str, base_mechanics: str = "transmission"):
    text = (DESIGNS / f"{design_name}.toml").read_text()
    if base_mechanics != "transmission":
        text = text.replace('mechanics = "transmission"', f'mechanics = "{base_mechanics}"')
    path = tmp_path / "design.toml"
    path.write_text(text)
    design = load_design(path)
    tubes = design.to_core()
    options = hidden(tubes, effect)
    truth = options.pop("tubes", tubes)
    if design_name == "webster2008":
        visits, markers = rich_protocol(), ("tip", "end1", "s=15", "s=60")
    else:
        visits, markers = three_tube_protocol(), ("tip", "end1", "end2", "s=10")
    noise = GRAVITY_NOISE_MM if effect == "gravity" else NOISE_MM
    rows = simulate(truth, visits, markers=markers, noise_mm=noise, seed=5, **options)
    data = read_measurements(design, write_measurements(tmp_path / "measured.csv", rows, n=tubes.n))
    return diagnose(design, data, noise_mm=noise), noise


# cases of 30-120 s run with `python -m pytest -m slow` (README), not in the default suite, which keeps it
# under five minutes: the 3-tube cases, and the 2-tube angle offset (the CLI tests find it too, from fewer candidates)
SLOW = pytest.mark.slow
CASES = [("webster2008", e) for e in ("curved_torsion", "gravity", "precurvature")] + \
        [pytest.param("webster2008", "angle_offset", marks=SLOW)] + \
        [pytest.param("three_tube", e, marks=SLOW) for e in ("curved_torsion", "gravity", "precurvature", "angle_offset")]


@pytest.mark.parametrize("design_name, effect", CASES)
def test_the_hidden_effect_ranks_first_and_the_error_falls_to_the_noise(tmp_path, design_name, effect):
    result, noise = run_case(tmp_path, design_name, effect)
    assert result.ranking[0].effects[-1] == effect, [(s.effects[-1], s.heldout_error_mm) for s in result.ranking]
    assert effect in result.recommended
    assert result.final.heldout_error_mm <= 1.3 * np.sqrt(3) * noise
    assert effect in result.explanations[0]


@pytest.mark.parametrize("design_name", ["webster2008", pytest.param("three_tube", marks=SLOW)])
def test_transmission_torsion_is_found_when_the_design_model_is_rigid(tmp_path, design_name):
    result, noise = run_case(tmp_path, design_name, "transmission_torsion", base_mechanics="rigid")
    assert result.ranking[0].effects[-1] == "transmission_torsion"
    assert result.final.heldout_error_mm <= 1.3 * np.sqrt(3) * noise
    assert result.final.mechanics in ("transmission", "distributed")


@pytest.mark.parametrize("design_name", ["webster2008", "three_tube"])
def test_data_the_model_explains_gets_nothing_added(tmp_path, design_name):
    result, _ = run_case(tmp_path, design_name, "none")
    assert result.recommended == []
    assert "No effect is added" in result.explanations[0]


def test_candidates_whose_held_out_errors_do_not_differ_are_called_indistinguishable():
    from types import SimpleNamespace

    from cannula_cli.analysis.diagnosis import indistinguishable

    rng = np.random.default_rng(0)
    base = rng.uniform(0.01, 0.02, 30)
    leader = SimpleNamespace(effects=["a"], heldout_by_configuration=base)
    twin = SimpleNamespace(effects=["b"], heldout_by_configuration=base + 1e-4 * (-1.0) ** np.arange(30))  # as often better as worse
    worse = SimpleNamespace(effects=["c"], heldout_by_configuration=base * 3)
    assert indistinguishable([leader, twin, worse]) == ["b"]
