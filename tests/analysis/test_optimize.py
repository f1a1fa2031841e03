"""Robust design optimisation: a design that snaps is made snap-free for the tubes a vendor ships."""

import numpy as np
import pytest

from cannula_cli.analysis.design_rules import snap_rule
from cannula_cli.analysis.distribute import DaskExecutor
from cannula_cli.analysis.optimize import Settings, design_variables, design_with_values, evaluate, optimize_design
from cannula_cli.analysis.tolerance import quantities_from_design, snap_yield
from cannula_cli.specs.loading import load_design
from tests.conftest import ROOT

EXAMPLE = ROOT / "examples" / "snapping_prototype.toml"
SNAP_ONLY = Settings(samples=300, seed=0, snap_free=True)


@pytest.fixture(scope="module")
def snapping():
    return load_design(EXAMPLE)


@pytest.fixture(scope="module")
def optimised(snapping):
    variables = design_variables(snapping)
    return optimize_design(snapping, variables, SNAP_ONLY, screen_samples=60, initial=6, max_rounds=4)


def test_the_example_snaps_within_its_limits_as_built(snapping):
    assert not all(r.passed for r in snap_rule(snapping))


def test_optimize_finds_a_snap_free_design_and_the_snap_rule_then_passes(snapping, optimised):
    assert not optimised.start.feasible and optimised.best.feasible and optimised.improved
    result = design_with_values(snapping, optimised.variables, optimised.best.values)
    assert all(r.passed for r in snap_rule(result))
    for v, value in zip(optimised.variables, optimised.best.values):
        assert v.low <= value <= v.high


def test_the_reported_yield_agrees_with_an_independent_monte_carlo(snapping, optimised):
    """Here every sample passes clearance and strain, so the yield is the share of snap-free sets: the
    tolerance command's own screen, with other samples (another seed), must agree within the intervals."""
    result = design_with_values(snapping, optimised.variables, optimised.best.values)
    assert optimised.best.requirement_pass["clearance"] == 1.0 and optimised.best.requirement_pass["strain"] == 1.0
    check = snap_yield(quantities_from_design(result), 400, seed=99)
    low, high = optimised.best.interval
    assert check.low <= high and low <= check.high, (optimised.best.yield_share, check.share)


def test_bounds_default_to_a_fifth_either_way_and_a_range_tolerance_moves_with_its_value(tmp_path):
    text = EXAMPLE.read_text().replace("tolerance = { od_mm = 0.0254, transmission_mm = 1.0 }",
                                       "tolerance = { od_mm = [1.5746, 1.6254], transmission_mm = 1.0 }")
    path = tmp_path / "ranged.toml"
    path.write_text(text)
    design = load_design(path)
    variables = design_variables(design, ["tubes[1].od_mm"], {})
    assert (variables[0].low, variables[0].high) == (pytest.approx(1.28), pytest.approx(1.92))
    moved = design_with_values(design, variables, [1.5])
    assert moved.tubes[1].od_mm == 1.5
    assert moved.tubes[1].tolerance.od_mm == (pytest.approx(1.4746), pytest.approx(1.5254))


def test_an_unknown_path_is_refused_with_what_is_expected(snapping):
    with pytest.raises(ValueError, match="tube index 5 is outside"):
        design_variables(snapping, ["tubes[5].od_mm"], {})
    with pytest.raises(ValueError, match="not a value cannula optimize can vary"):
        design_variables(snapping, ["tubes[0].material.E_GPa"], {})


def test_evaluations_repeat_exactly_with_the_same_seed(snapping):
    variables = design_variables(snapping)
    a = evaluate(snapping, variables, [0.006, 0.008, 200.0], SNAP_ONLY)
    b = evaluate(snapping, variables, [0.006, 0.008, 200.0], SNAP_ONLY)
    assert (a.passed, a.kept, a.requirement_pass) == (b.passed, b.kept, b.requirement_pass)


@pytest.mark.slow  # a LocalCluster takes seconds to start; the process pool's equivalence is in the default suite
def test_a_dask_cluster_gives_the_local_result(snapping):
    distributed = pytest.importorskip("distributed")
    variables = design_variables(snapping)
    settings = Settings(samples=80, seed=1, snap_free=True)
    local = optimize_design(snapping, variables, settings, screen_samples=40, initial=3, max_rounds=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        remote = optimize_design(snapping, variables, settings, screen_samples=40, initial=3, max_rounds=2,
                                 executor=DaskExecutor(client))
    assert [e.values for _, e in remote.history] == [e.values for _, e in local.history]
    assert [(e.passed, e.kept) for _, e in remote.history] == [(e.passed, e.kept) for _, e in local.history]
    assert remote.best.values == local.best.values and remote.best.passed == local.best.passed
    assert remote.sensitivity == local.sensitivity


def test_the_tolerance_monte_carlo_gives_the_same_numbers_on_a_cluster_and_a_pool():
    """Tip spread and snap yield split into chunks over a Dask LocalCluster and a process pool: the same
    numbers as in this process."""
    from concurrent.futures import ProcessPoolExecutor

    from cannula_cli.analysis.tolerance import tip_spread
    from tests.conftest import DESIGNS

    distributed = pytest.importorskip("distributed")
    design = load_design(DESIGNS / "webster2008.toml")
    quantities = quantities_from_design(design)
    example = load_design(EXAMPLE)
    gentle = quantities_from_design(design_with_values(example, design_variables(example), [0.0065, 0.0085, 150.0]))
    local_yield = snap_yield(gentle, 600, seed=3)
    assert 0.2 < local_yield.share < 0.98  # some sets snap, some do not
    local_spread = tip_spread(quantities, 600, seed=3)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        remote_yield = snap_yield(gentle, 600, seed=3, executor=DaskExecutor(client))
    with ProcessPoolExecutor(max_workers=2) as pool:
        pooled_spread = tip_spread(quantities, 600, seed=3, executor=pool)
    assert (remote_yield.snap_free, remote_yield.dropped) == (local_yield.snap_free, local_yield.dropped)
    for name, (nominal, tips, dropped) in local_spread.items():
        assert np.array_equal(pooled_spread[name][1], tips) and pooled_spread[name][2] == dropped


def test_the_workspace_map_gives_the_same_numbers_on_a_pool():
    from concurrent.futures import ProcessPoolExecutor

    from cannula_cli.analysis.workspace import sample_workspace
    from tests.conftest import DESIGNS

    design = load_design(DESIGNS / "webster2008.toml")
    local = sample_workspace(design, 2500, "transmission", seed=2)
    with ProcessPoolExecutor(max_workers=2) as pool:
        pooled = sample_workspace(design, 2500, "transmission", seed=2, executor=pool)
    assert local.snapped.any() and not local.snapped.all()
    assert np.array_equal(local.tip_mm, pooled.tip_mm) and np.array_equal(local.snapped, pooled.snapped)
    assert np.array_equal(local.margin_deg, pooled.margin_deg)


def test_a_tightened_tolerance_s_gain_has_the_interval_of_its_paired_samples():
    """The advice "+7.1 points if halved" had no interval; the gain's is that of the per-sample differences of the
    same random numbers, here against McNemar's counts by hand (b: only the base passes, c: only the other)."""
    from cannula_cli.analysis.optimize import Evaluation, paired_gain

    rng = np.random.default_rng(4)
    N = 400
    kept = np.ones(N, dtype=bool)
    base_pass = rng.random(N) < 0.4
    other_pass = base_pass | (rng.random(N) < 0.1)  # tightening only adds passes here
    base = Evaluation([], True, "", N, N, int(base_pass.sum()), sample_kept=kept, sample_passed=base_pass)
    other = Evaluation([], True, "", N, N, int(other_pass.sum()), sample_kept=kept, sample_passed=other_pass)
    gain, low, high = paired_gain(base, other)
    b, c = int(np.sum(base_pass & ~other_pass)), int(np.sum(~base_pass & other_pass))
    assert gain == pytest.approx((c - b) / N)
    variance = ((b + c) / N - ((c - b) / N) ** 2) * N / (N - 1)  # of one sample's difference, unbiased
    assert high - gain == pytest.approx(1.96 * np.sqrt(variance / N), rel=1e-9)
    assert low > 0  # 10 % more passes in 400 samples: told apart from nothing
    same = Evaluation([], True, "", N, N, int(base_pass.sum()), sample_kept=kept, sample_passed=base_pass.copy())
    assert paired_gain(base, same)[1:] == (0.0, 0.0)
