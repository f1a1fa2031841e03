"""Verdicts that hold: the same data give the same answer whatever the fold seed or count, configurations next
to a snap are a branch question, linear algebra never loses a candidate, and the words match the numbers."""

import shutil

import numpy as np
import pytest

from cannula_cli.analysis.diagnosis import diagnose, implausible_values
from cannula_cli.analysis.heldout import repeated_folds
from cannula_cli.analysis.residual_dependence import Dependence, dependence_words
from cannula_cli.analysis.simulation import simulate
from cannula_cli.core import linalg
from cannula_cli.core.forward import forward_kinematics
from cannula_cli.specs.loading import load_design
from cannula_cli.specs.measurements import read_measurements
from cannula_cli.specs.plugins import load_effects_file
from tests.analysis.test_lab_data import write_file
from tests.conftest import ROOT

PROTOTYPE = ROOT / "examples" / "snapping_prototype.toml"
RATIO = 1.05  # the wire's stage turns this many times its command
NOISE_MM = 0.1


def _fold_angle_deg(tubes, rho2: float, alpha1: float) -> float:
    """The wire angle [deg] at which the prototype, the tube at alpha1, first snaps turning the wire up from alpha1
    (the continuation locates it by bisection, to 0.003 deg, however far apart the waypoints are)."""
    a2 = alpha1 + np.array([0.0, 359.95])
    rho = np.tile([30.0, rho2], (len(a2), 1))
    alpha = np.column_stack([np.full(len(a2), alpha1), a2])
    snaps = [s for s in forward_kinematics(tubes, rho, np.radians(alpha), "transmission").snaps if not s.on_lead_in]
    return float(np.degrees(snaps[0].alpha[1]))


def near_snap_path(seed: int = 0, margins_deg=(0.3,) * 8):
    """Forty configurations of the prototype: at eight translations the wire turned to 8 deg and then to
    ``margins_deg`` short of its first snap (actual angles, the stage turning RATIO times its command), then back
    to 0; the rest random."""
    design = load_design(PROTOTYPE)
    rng = np.random.default_rng(seed)
    path = []
    for rho2, margin in zip(np.linspace(40.0, 75.0, 8), margins_deg):
        a1 = rng.uniform(-30.0, 30.0)
        fold = _fold_angle_deg(design.robot.tubes, rho2, a1)
        for back in (8.0, margin):
            path.append((f"c{len(path)}", np.array([30.0, rho2]), np.array([a1, (fold - back) / RATIO]), ["tip", "end1"]))
        path.append((f"w{len(path)}", np.array([30.0, rho2]), np.zeros(2), ["tip", "end1"]))
    while len(path) < 40:
        path.append((f"c{len(path)}", np.array([30.0, rng.uniform(40.0, 100.0)]),
                     np.array([rng.uniform(-90.0, 90.0), rng.uniform(-150.0, 150.0)]), ["tip", "end1"]))
    return design, path


@pytest.fixture
def near_snap_data(tmp_path):
    effect_file = tmp_path / "my_gears.py"
    shutil.copy(ROOT / "examples" / "gear_ratio.py", effect_file)
    load_effects_file(effect_file)
    design, path = near_snap_path()
    rows = simulate(design, path, "transmission", {"alpha2_gear_ratio": RATIO}, design.robot.known_loads,
                    noise_mm=NOISE_MM, seed=1)
    return design, read_measurements(design, write_file(tmp_path, design, rows))


def test_configurations_next_to_a_snap_are_named_and_left_out_of_the_scores(near_snap_data):
    """Without the gear ratio the design model's folds move the snaps past configurations set 0.3 deg short of
    them: those held-out predictions land on another branch. They are named, with the snap they sit next to,
    and the held-out score is the RMS over the configurations left (recomputed here from the pooled blocks)."""
    design, data = near_snap_data
    result = diagnose(design, data, noise_mm=NOISE_MM, candidates=["gear_ratio"], workers=1)
    base = result.steps[0]
    assert base.branch_changes, "no configuration changed branch"
    near = {f"c{3 * k + 1}" for k in range(8)}  # the configurations set just short of a snap
    assert {b.label for b in base.branch_changes} <= near
    for b in base.branch_changes:
        assert b.next_to.startswith("next to the snap between") and 1 <= b.repeats <= len(result.fold_seeds)
    held = base.heldout
    kept = ~held.branch_changed
    assert base.heldout_score == pytest.approx(np.sqrt(np.mean(held.squared[kept])), rel=1e-12)
    assert np.isnan(base.heldout_by_configuration[[b.waypoint for b in base.branch_changes]]).all()
    low, high = base.heldout_spread_mm  # the pooled RMS lies between its repetitions' RMS
    assert low <= base.heldout_error_mm <= high and all(np.isfinite(held.repeat_scores))
    words = " ".join(result.explanations)
    assert "another branch" in words and base.branch_changes[0].label in words
    assert result.recommended == ["gear_ratio"] and result.unexplained is False
    assert result.final.values["alpha2_gear_ratio"] == pytest.approx(RATIO, abs=0.005)


@pytest.mark.slow
def test_the_verdict_and_the_ratio_hold_for_every_fold_seed_and_count(near_snap_data):
    """Seeds 0-3 of 5 folds and 10 folds: the same recommendation, the final held-out error over the noise within
    15 % of each other, the true effect explained every time."""
    design, data = near_snap_data
    runs = [diagnose(design, data, noise_mm=NOISE_MM, candidates=["gear_ratio"], workers=1, seed=seed, folds=folds)
            for seed, folds in ((0, 5), (1, 5), (2, 5), (3, 5), (0, 10))]
    ratios = [r.unexplained_ratio for r in runs]
    assert all(r.recommended == ["gear_ratio"] and r.unexplained is False for r in runs), ratios
    assert max(ratios) <= 1.15 * min(ratios), ratios


def test_repeated_folds_deal_whole_configurations_once_per_repetition(near_snap_data):
    _, data = near_snap_data
    folds = repeated_folds(data, 5, seed=3, repeats=3)
    assert folds.shape == (3, len(data.markers))
    for fold_of in folds:
        for w in np.unique(data.point_waypoint):
            assert len(set(fold_of[data.point_waypoint == w])) == 1  # a configuration stays whole
        assert sorted(set(fold_of)) == list(range(5))
    assert not np.array_equal(folds[0], folds[1])  # each repetition its own shuffle


@pytest.mark.parametrize("routine", ["lstsq", "pinv", "singular_values", "svd"])
def test_linear_algebra_falls_back_when_lapack_does_not_converge(monkeypatch, routine):
    """numpy's SVD stopping ("SVD did not converge") leaves the answer to another driver: the same answer."""
    rng = np.random.default_rng(0)
    A = rng.standard_normal((30, 4)) * np.array([1e8, 1.0, 1e-3, 1.0])  # badly scaled columns
    b = rng.standard_normal(30)
    expected = {"lstsq": lambda: np.linalg.lstsq(A, b, rcond=None)[0], "pinv": lambda: np.linalg.pinv(A),
                "singular_values": lambda: np.linalg.svd(A, compute_uv=False),
                "svd": lambda: np.linalg.svd(A, full_matrices=False)[1]}[routine]()

    def fails(*args, **kwargs):
        raise np.linalg.LinAlgError("SVD did not converge")

    for name in ("lstsq", "pinv", "svd"):
        monkeypatch.setattr(np.linalg, name, fails)
    got = {"lstsq": lambda: linalg.lstsq(A, b), "pinv": lambda: linalg.pinv(A),
           "singular_values": lambda: linalg.singular_values(A), "svd": lambda: linalg.svd(A)[1]}[routine]()
    assert np.allclose(got, expected, rtol=1e-6, atol=1e-12 * np.abs(expected).max())


def test_the_last_resort_of_least_squares_is_a_ridge_that_solves(monkeypatch):
    from scipy import linalg as scipy_linalg

    def fails(*args, **kwargs):
        raise np.linalg.LinAlgError("SVD did not converge")

    monkeypatch.setattr(np.linalg, "lstsq", fails)
    monkeypatch.setattr(scipy_linalg, "lstsq", fails)
    A = np.array([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]])
    b = np.array([1.0, 2.0, 2.0])
    assert np.allclose(linalg.lstsq(A, b), [1.0, 1.0], atol=1e-9)


def test_fitted_values_a_built_robot_cannot_have_are_named_with_their_likely_reason():
    found = implausible_values({"alpha2_offset_deg": 37.0, "alpha1_offset_deg": -3.0, "torsion1_scale": 0.12,
                                "torsion2_scale": 0.9, "curvature1_scale": 2.4, "bending2_scale": 1.1})
    assert set(found) == {"alpha2_offset_deg", "torsion1_scale", "curvature1_scale"}
    assert "zero" in found["alpha2_offset_deg"] and "8.3 times softer" in found["torsion1_scale"]


def test_the_rest_is_called_noise_only_when_its_size_is_the_noise():
    weak = [Dependence("alpha1 [deg]", "tip", 0.12, 0.3, 16, detectable=0.45)]
    assert "repeatability noise" in dependence_words(weak, at_noise=True)
    above = dependence_words(weak, at_noise=False)
    assert "noise" not in above.replace("not evidence of noise", "")
    assert "16 configurations" in above and "45 %" in above


def test_a_fit_whose_trust_region_svd_fails_is_solved_without_it(monkeypatch):
    """scipy's trust-region step factorises the Jacobian by SVD; where LAPACK does not converge the fit goes on
    with LSMR, which needs no factorisation, and ends where the factorised fit does."""
    from scipy.optimize._lsq import trf

    from cannula_cli.analysis.calibration import CalibrationOptions, calibrate

    design = load_design(ROOT / "designs" / "webster2008.toml")
    data = read_measurements(design, ROOT / "examples" / "webster2008_measured.csv")
    options = CalibrationOptions("transmission", ["b1_per_m", "b2"], grid=False, local_fits=1, max_nfev=30, noise_mm=0.1)
    plain = calibrate(design, data, options)

    def fails(*args, **kwargs):
        raise np.linalg.LinAlgError("SVD did not converge")

    monkeypatch.setattr(trf, "svd", fails)
    rescued = calibrate(design, data, options)
    for name in ("b1_per_m", "b2"):
        assert rescued.values[name] == pytest.approx(plain.values[name], rel=1e-3)


@pytest.mark.slow
def test_compare_names_the_configurations_it_left_out_next_to_a_snap(near_snap_data):
    """The comparison scores designs by the same folds: a configuration whose held-out prediction changed branch
    has no held-out error (null in JSON), is named with its snap, and the held-out RMS is over the others."""
    from cannula_cli.analysis.compare import compare
    from cannula_cli.reports.compare import compare_payload

    design, data = near_snap_data
    result = compare([("prototype", design, data)], noise_mm=NOISE_MM)
    payload = compare_payload(result)
    model = payload["models"][0]
    changed = {b["configuration"] for b in model["branch_changes"]}
    assert changed and all(model["heldout_by_configuration_mm"][c] is None or np.isnan(model["heldout_by_configuration_mm"][c])
                           for c in changed)
    kept = [v for c, v in model["heldout_by_configuration_mm"].items() if c not in changed]
    assert all(np.isfinite(kept))
    points = result.models[0].score.heldout_point_errors_mm
    assert model["heldout_error_mm"] == pytest.approx(np.sqrt(np.nanmean(points**2)), rel=1e-12)
