"""Tolerance propagation against Sec. VI-B of the paper and against itself in the small-tolerance limit."""

import json
from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from cannula_cli.analysis.tolerance import (
    parameters_from_quantities, propagate_linear, propagate_monte_carlo, quantities_from_design, jacobian,
)
from cannula_cli.cli.app import app

from ..conftest import DESIGNS


@pytest.fixture(scope="module")
def webster_quantities():
    from cannula_cli.specs.loading import load_design

    return quantities_from_design(load_design(DESIGNS / "webster2008.toml"))


@pytest.mark.parametrize("name, paper_low, paper_high", [
    ("b1_per_m", 3.36, 7.06), ("b2", 3.14, 8.45), ("beta_per_m", -41.45, -29.41),
])
def test_first_order_ranges_match_sec_VI_B_within_3_percent(webster_quantities, name, paper_low, paper_high):
    r = propagate_linear(webster_quantities).parameter(name)
    assert r.low == pytest.approx(paper_low, rel=0.03)
    assert r.high == pytest.approx(paper_high, rel=0.03)


def test_B_nominal_matches_the_middle_of_the_paper_range(webster_quantities):
    # the paper's B range 0.630-4.33 is centred on 2.48; its width does not follow (see the report)
    assert propagate_linear(webster_quantities).parameter("B").nominal == pytest.approx((0.630 + 4.33) / 2, rel=0.01)


def test_complex_step_jacobian_matches_richardson_differences(webster_quantities):
    names, J, _ = jacobian(webster_quantities)
    x0 = webster_quantities.nominal
    for k in range(x0.size):
        h = 1e-3 * max(abs(x0[k]), 1e-3)
        def diff(step):
            e = np.zeros_like(x0)
            e[k] = step
            up = parameters_from_quantities(webster_quantities, x0 + e)
            down = parameters_from_quantities(webster_quantities, x0 - e)
            return np.array([(np.real(up[n]) - np.real(down[n])) / (2 * step) for n in names])
        richardson = (4 * diff(h / 2) - diff(h)) / 3
        np.testing.assert_allclose(J[:, k], richardson, rtol=1e-6, atol=1e-9 * np.abs(J).max())


def test_monte_carlo_converges_to_first_order_as_tolerances_shrink(webster_quantities):
    gaps = []
    for scale in (1.0, 0.1, 0.01):
        items = [replace(q, low=q.nominal - scale * (q.nominal - q.low), high=q.nominal + scale * (q.high - q.nominal))
                 for q in webster_quantities.items]
        shrunk = replace(webster_quantities, items=items)
        mc = propagate_monte_carlo(propagate_linear(shrunk), 200_000, seed=3)
        r = mc.parameter("b2")
        gaps.append(abs((r.mc_high - r.mc_low) / (r.high - r.low) - 1))
    assert gaps[0] > 0.05  # first order misleads at the paper's tolerances (b2 is skewed)
    # below 10 % of the tolerances the two agree to within the Monte Carlo noise (~0.3 % at 200,000 samples)
    assert gaps[1] < 0.01 and gaps[2] < 0.01


def test_uniform_reading_narrows_sigma_by_sqrt_3(webster_quantities):
    paper = propagate_linear(webster_quantities, "paper").parameter("beta_per_m")
    uniform = propagate_linear(webster_quantities, "uniform").parameter("beta_per_m")
    assert uniform.sigma == pytest.approx(paper.sigma / np.sqrt(3), rel=1e-9)


def test_monte_carlo_is_reproducible(webster_quantities):
    a = propagate_monte_carlo(propagate_linear(webster_quantities), 5000, seed=7).parameter("b1_per_m")
    b = propagate_monte_carlo(propagate_linear(webster_quantities), 5000, seed=7).parameter("b1_per_m")
    assert a.mc_low == b.mc_low and a.mc_high == b.mc_high


@pytest.mark.slow
def test_cli_json_and_report(tmp_path):
    runner = CliRunner()
    result = runner.invoke(app, ["tolerance", str(DESIGNS / "webster2008.toml"), "--samples", "20000", "--tip-samples", "20",
                                 "--json", "--report", "--reports-dir", str(tmp_path)])
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    beta = payload["parameters"]["beta_per_m"]
    for key in ("nominal", "sigma", "low", "high", "mc_low", "mc_high"):
        assert key in beta
    assert "contributions" in payload and payload["tip_spread_mm"]["partial_overlap"]["sigma_radial_mm"] > 0
    text = (tmp_path / "webster2008" / "tolerance.md").read_text()
    assert "About B" in text and "tolerance_tornado.png" in text


def test_three_tube_generalisation_has_pair_parameters():
    runner = CliRunner()
    result = runner.invoke(app, ["tolerance", str(DESIGNS / "three_tube.toml"), "--samples", "1000", "--tip-samples", "0", "--json"])
    assert result.exit_code == 0, result.output
    params = json.loads(result.stdout)["parameters"]
    for name in ("c1_Nmm_per_rad", "c3_Nmm_per_rad", "b1_12_per_m", "beta_23_per_m", "B_12"):
        assert name in params


def test_bad_distribution_exits_2():
    result = CliRunner().invoke(app, ["tolerance", str(DESIGNS / "webster2008.toml"), "--distribution", "gauss"])
    assert result.exit_code == 2 and "--distribution: 'gauss'" in result.stderr


@pytest.mark.slow  # ten seconds: every sample swept by continuation twice
def test_the_snap_yield_is_what_an_independent_loop_over_the_same_samples_counts(tmp_path):
    """A prototype whose wire may turn 255 deg: the nominal set stops short of its 267 deg snap; sets that snap
    earlier fail. The batch screen (compiled, one path per sample) counts what a sample-by-sample numpy loop counts."""
    from cannula_cli.analysis.tolerance import sampled_tube_set, draw_samples, physical, snap_yield
    from cannula_cli.core.equilibrium import follow_paths
    from cannula_cli.core.joints import joint_space_violations
    from cannula_cli.specs.loading import load_design

    text = (DESIGNS / "webster2008.toml").read_text().replace(
        "alpha_deg = [[-180.0, 180.0], [-360.0, 360.0]]", "alpha_deg = [[0.0, 0.0], [0.0, 255.0]]")
    path = tmp_path / "limited.toml"
    path.write_text(text)
    quantities = quantities_from_design(load_design(path))
    result = snap_yield(quantities, 60, seed=2)
    assert result.nominal_snap_free and 0.05 < result.share < 0.95
    assert result.low <= result.share <= result.high
    (pair,) = result.screened
    rho = np.array(pair["rho_mm"])
    steps = int(np.ceil(pair["reach_deg"] / 2.0)) + 1
    alpha = np.zeros((steps, 2))
    alpha[:, 1] = np.radians(np.linspace(0.0, pair["reach_deg"], steps))
    free = dropped = 0
    for sample in draw_samples(quantities, 60, 2):
        tubes = quantities.design.robot.with_nominal(sampled_tube_set(quantities, sample)).tubes
        if not physical(tubes) or joint_space_violations(tubes, rho):
            dropped += 1
            continue
        path_result = follow_paths(tubes, np.broadcast_to(rho, (steps, 2)), alpha, psi_start=np.zeros(2), compiled=False)
        free += not path_result.snaps
    assert (result.snap_free, result.dropped) == (free, dropped)


def test_the_closed_form_screen_decides_the_samples_as_the_continuation_does():
    """Two one-section tubes: eq. (11) decides the samples far from the reach, continuation the rest; every
    sample gets the verdict the continuation alone gives it."""
    from cannula_cli.analysis.optimize import design_variables, design_with_values
    from cannula_cli.analysis.tolerance import (sampled_tube_set, draw_samples, quantities_from_design, samples_that_snap,
                                                samples_that_snap_screened, snap_screen)
    from cannula_cli.specs.loading import load_design
    from tests.conftest import ROOT

    example = load_design(ROOT / "examples" / "snapping_prototype.toml")
    for values in ([0.0065, 0.0085, 150.0], [0.0099, 0.0138, 218.5]):
        design = design_with_values(example, design_variables(example), values)
        quantities = quantities_from_design(design)
        sets = [design.robot.with_nominal(sampled_tube_set(quantities, x)).tubes for x in draw_samples(quantities, 400, 7)]
        screened = snap_screen(design)
        full = samples_that_snap(design, sets, screened)
        fast = samples_that_snap_screened(design, sets, screened)
        assert np.array_equal(full[0], fast[0]) and np.array_equal(full[1], fast[1]) and full[2] == fast[2]
    assert 0 < full[0].sum() or 0 < (~full[0]).sum()
