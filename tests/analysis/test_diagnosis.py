"""Diagnosis on data with a hidden effect (issue: diagnose).

Each test simulates a robot with one effect switched on (plus a camera frame
and noise) using the forward kinematics directly, writes the CSV a lab would,
and runs the diagnosis without telling it what made the data.
"""

import dataclasses

import numpy as np
import pytest

from cannula_cli.analysis.diagnosis import diagnose, indistinguishable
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
    if effect == "tool_offset":
        return {"tool_offset_mm": (1.0, -0.5, 7.0)}
    return {}


def run_case(tmp_path, design_name: str, effect: str, base_mechanics: str = "transmission", candidates=None):
    text = (DESIGNS / f"{design_name}.toml").read_text()
    if base_mechanics != "transmission":
        text = text.replace('mechanics = "transmission"', f'mechanics = "{base_mechanics}"')
    path = tmp_path / "design.toml"
    path.write_text(text)
    design = load_design(path)
    tubes = design.robot.tubes
    options = hidden(tubes, effect)
    truth = options.pop("tubes", tubes)
    if design_name == "webster2008":
        visits, markers = rich_protocol(), ("tip", "end1", "s=15", "s=60")
    else:
        visits, markers = three_tube_protocol(), ("tip", "end1", "end2", "s=10")
    noise = GRAVITY_NOISE_MM if effect == "gravity" else NOISE_MM
    rows = simulate(truth, visits, markers=markers, noise_mm=noise, seed=5, **options)
    data = read_measurements(design, write_measurements(tmp_path / "measured.csv", rows, n=tubes.n))
    return diagnose(design, data, noise_mm=noise, candidates=candidates), noise


# candidates that need no rod-model solve: the default suite's diagnoses use them to stay fast
FAST_CANDIDATES = ["precurvature", "lengths", "angle_offset", "stiffness", "backlash"]


ROD_MODEL_EFFECTS = {"curved_torsion", "gravity", "tip_load"}
# the rod model at its stiff limit and at zero load is eq. (3) to its integration error (tests/core/test_cosserat.py)
STIFF_LIMIT_RELATIVE = 1e-5


def assert_nested(result):
    """Every candidate contains the model it extends: its training fit is never worse (to the rod model's
    agreement with eq. (3) where the candidate is solved by the rod model and the base is not)."""
    for step, ranking in zip(result.steps, result.rankings):
        base_rod = bool(ROD_MODEL_EFFECTS & set(step.effects))
        for candidate in ranking:
            rod = bool(ROD_MODEL_EFFECTS & set(candidate.effects)) and not base_rod
            tolerance = STIFF_LIMIT_RELATIVE if rod else 1e-9
            assert candidate.train_score <= step.train_score * (1 + tolerance) + 1e-12, (candidate.effects, candidate.train_score, step.train_score)


# cases of 30-200 s, every candidate tried (the rod-model ones too), run with `python -m pytest -m slow`; the
# default suite keeps under two minutes with the fast candidates
SLOW = pytest.mark.slow
CASES = [pytest.param("webster2008", e, marks=SLOW) for e in ("curved_torsion", "gravity", "precurvature", "angle_offset")] + \
        [pytest.param("three_tube", e, marks=SLOW) for e in ("curved_torsion", "gravity", "precurvature", "angle_offset")]


def assert_found(result, effect, noise):
    """The hidden effect leads, or ties with a leader the data cannot tell from it (gravity and a tip load both
    bend the tip down), which the explanation then says; either way the error falls to the noise."""
    leader = result.ranking[0].effects[-1]
    rivals = indistinguishable(result.ranking)
    assert leader == effect or effect in rivals, [(s.effects[-1], s.heldout_error_mm) for s in result.ranking]
    assert effect in result.recommended or (effect in rivals and leader in result.recommended)
    assert result.final.heldout_error_mm <= 1.3 * np.sqrt(3) * noise
    assert effect in " ".join(result.explanations)
    assert result.unexplained is False
    assert_nested(result)


@pytest.mark.parametrize("design_name, effect", CASES)
def test_the_hidden_effect_ranks_first_and_the_error_falls_to_the_noise(tmp_path, design_name, effect):
    result, noise = run_case(tmp_path, design_name, effect)
    assert_found(result, effect, noise)


@pytest.mark.parametrize("effect", ["precurvature", "angle_offset"])
def test_the_hidden_effect_is_found_among_the_candidates_without_rod_solves(tmp_path, effect):
    result, noise = run_case(tmp_path, "webster2008", effect, candidates=FAST_CANDIDATES)
    assert result.ranking[0].effects[-1] == effect
    assert_found(result, effect, noise)


@pytest.mark.slow
@pytest.mark.parametrize("design_name", ["webster2008", "three_tube"])
def test_a_tool_screwed_on_the_tip_is_found_as_the_tool_offset(tmp_path, design_name):
    """The points recorded as tip are a tool's, 7 mm beyond the tip: the diagnosis adds tool_offset and
    recovers the offset."""
    result, noise = run_case(tmp_path, design_name, "tool_offset", candidates=FAST_CANDIDATES + ["tool_offset"])
    assert_found(result, "tool_offset", noise)
    fitted = result.final.fit.values
    assert np.allclose([fitted[f"tool_offset_{c}_mm"] for c in "xyz"], (1.0, -0.5, 7.0), atol=0.3), fitted


@pytest.mark.parametrize("design_name", ["webster2008", pytest.param("three_tube", marks=SLOW)])
def test_transmission_torsion_is_found_when_the_design_model_is_rigid(tmp_path, design_name):
    result, noise = run_case(tmp_path, design_name, "transmission_torsion", base_mechanics="rigid",
                             candidates=["transmission_torsion"] + FAST_CANDIDATES)
    assert result.ranking[0].effects[-1] == "transmission_torsion"
    assert result.final.heldout_error_mm <= 1.3 * np.sqrt(3) * noise
    assert result.final.mechanics in ("transmission", "distributed")


@pytest.mark.parametrize("design_name", ["webster2008", "three_tube"])
def test_data_the_model_explains_gets_nothing_added(tmp_path, design_name):
    result, _ = run_case(tmp_path, design_name, "none", candidates=FAST_CANDIDATES)
    assert result.recommended == []
    assert "No effect is added" in result.explanations[0]
    assert_nested(result)


@pytest.mark.slow  # about a minute: the rod model along 100 random configurations, many snaps on the way
def test_curved_torsion_is_reached_on_a_hundred_random_configurations(tmp_path):
    """At scale the fit of the curved-torsion candidate must reach the truth, whose basin the snaps along the
    path make narrow: it once stopped at its stiff limit (scale 1,884) and, with trials solved near earlier
    ones instead of along the path, on a branch the path leaves (train error 3.2 mm against 0.18)."""
    design = load_design(DESIGNS / "webster2008.toml")
    rng = np.random.default_rng(2)
    visits = [(f"c{k}", (30.0, float(rng.uniform(40.0, 100.0))), (float(rng.uniform(-90, 90)), float(rng.uniform(-180, 180))))
              for k in range(100)]
    rows = simulate(design.robot.tubes, visits, markers=("tip", "end1", "s=15", "s=60", "s=100"), noise_mm=0.1,
                        seed=3, mechanics="distributed")
    data = read_measurements(design, write_measurements(tmp_path / "shape.csv", rows))
    result = diagnose(design, data, noise_mm=0.1, candidates=["curved_torsion"], max_steps=1, workers=1)
    fit = result.ranking[0]
    assert fit.values["curved_torsion_scale"] == pytest.approx(1.0, abs=0.05), fit.values
    assert fit.heldout_error_mm <= 1.3 * np.sqrt(3) * 0.1
    assert result.recommended == ["curved_torsion"] and result.unexplained is False


@pytest.mark.slow
def test_data_the_model_explains_gets_nothing_added_from_every_candidate(tmp_path):
    result, _ = run_case(tmp_path, "webster2008", "none")
    assert result.recommended == []
    assert_nested(result)


def test_candidates_whose_held_out_errors_do_not_differ_are_called_indistinguishable():
    from types import SimpleNamespace

    from cannula_cli.analysis.diagnosis import indistinguishable

    rng = np.random.default_rng(0)
    base = rng.uniform(0.01, 0.02, 30)
    leader = SimpleNamespace(effects=["a"], heldout_by_configuration=base, diverged=False)
    twin = SimpleNamespace(effects=["b"], heldout_by_configuration=base + 1e-4 * (-1.0) ** np.arange(30), diverged=False)  # as often better as worse
    worse = SimpleNamespace(effects=["c"], heldout_by_configuration=base * 3, diverged=False)
    assert indistinguishable([leader, twin, worse]) == ["b"]


@pytest.mark.slow  # about two minutes: calibrate and the base fit on 1,000 random configurations
def test_the_base_fit_reaches_calibrates_optimum_where_snap_basins_matter(tmp_path):
    """1,000 random turns of the snapping prototype with only b1 changed: the path snaps at hundreds of
    configurations, and the objective's basin of the truth is a window of beta a few per cent wide. The
    diagnosis fits the base model in torsion scales; it must start in that window as calibrate's b1, b2
    fit does (the common-factor scan of the torsion scales), end at calibrate's error, and add nothing."""
    from cannula_cli.analysis.calibration import CalibrationOptions, calibrate
    from cannula_cli.analysis.simulation import simulate as simulate_rig
    from tests.analysis.test_lab_data import write_file

    design = load_design(DESIGNS / "webster2008.toml")
    rng = np.random.default_rng(3)
    path = [(str(k), np.array([30.0, rng.uniform(40, 100)]), np.array([rng.uniform(-180, 180), rng.uniform(-360, 360)]),
             ["tip"]) for k in range(1000)]
    rows = simulate_rig(design, path, "transmission", {"b1_per_m": 6.0}, design.robot.known_loads, noise_mm=0.1, seed=1)
    data = read_measurements(design, write_file(tmp_path, design, rows))
    fitted = calibrate(design, data, CalibrationOptions("transmission", loss="least_squares", noise_mm=0.1))
    result = diagnose(design, data, noise_mm=0.1, workers=2)
    base = result.steps[0]
    assert abs(fitted.values["b1_per_m"] - 6.0) < 0.02
    assert base.fit.after.mean_mm == pytest.approx(fitted.after.mean_mm, rel=1e-3)
    assert base.heldout_error_mm < 1.2 * base.train_error_mm
    assert result.recommended == [] and not result.unexplained  # the base model explains the data: nothing is added


@pytest.mark.slow  # a LocalCluster of worker processes takes seconds to start and each worker loads cannula
def test_a_dask_cluster_gives_the_in_process_ladder_with_a_user_effect_it_never_saw_on_disk(tmp_path):
    """``diagnose`` with its candidates fitted on a Dask LocalCluster of two worker processes: the same ladder,
    the same scores and values bit for bit as in this process. The user's effect file is deleted once loaded
    here: the workers load it from the content that travels with each task, not from a path of theirs."""
    import shutil

    distributed = pytest.importorskip("distributed")
    from cannula_cli.analysis.distribute import DaskExecutor
    from cannula_cli.analysis.simulation import simulate as simulate_rig
    from cannula_cli.specs.plugins import load_effects_file
    from tests.analysis.test_lab_data import grid_path, write_file
    from tests.conftest import ROOT

    effect_file = tmp_path / "my_gears.py"
    shutil.copy(ROOT / "examples" / "gear_ratio.py", effect_file)
    load_effects_file(effect_file)
    effect_file.unlink()
    design = load_design(DESIGNS / "webster2008.toml")
    rows = simulate_rig(design, grid_path(["tip", "end1"]), "transmission", {"alpha2_gear_ratio": 1.04},
                        design.robot.known_loads, noise_mm=0.05, seed=17)
    data = read_measurements(design, write_file(tmp_path, design, rows))
    candidates = ["gear_ratio", "angle_offset", "lengths"]
    here = diagnose(design, data, noise_mm=0.05, candidates=candidates, workers=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        there = diagnose(design, data, noise_mm=0.05, candidates=candidates, executor=DaskExecutor(client))
    assert here.recommended[:1] == ["gear_ratio"] and there.recommended == here.recommended
    assert not there.failed and [s.effects for s in there.steps] == [s.effects for s in here.steps]
    for a, b in zip([s for r in there.rankings for s in r], [s for r in here.rankings for s in r]):
        assert a.effects == b.effects and a.heldout_score == b.heldout_score and a.fit.values == b.fit.values
