import numpy as np
import pytest

from hypothesis import given, settings, strategies as st

from cannula_cli.core.links import section_curvature_at, links_from_translations
from cannula_cli.core.tubes import Tube, TubeSet

from ..conftest import FULL_OVERLAP_RHO, PARTIAL_OVERLAP_RHO


def test_full_and_partial_overlap_links_match_sec_VI_D(prototype):
    full = links_from_translations(prototype, FULL_OVERLAP_RHO)
    np.testing.assert_allclose(full.ell, [30.0, 10.0, 82.3, 2.7], atol=1e-9)
    partial = links_from_translations(prototype, PARTIAL_OVERLAP_RHO)
    np.testing.assert_allclose(partial.ell, [30.0, 48.0, 44.3, 40.7], atol=1e-9)
    # which tubes are curved in each link: (tube curved, wire straight), (both), (wire alone)
    assert (partial.k[:, 1] != 0).tolist() == [True, False]
    assert (partial.k[:, 2] != 0).tolist() == [True, True]
    assert partial.present[:, 3].tolist() == [False, True]


def test_three_tube_links_match_eq_1():
    # Fig. 3: each tube a transmission then one arc; rho3 beyond the outer arc's end
    t = [Tube(3.0 - i, 2.5 - i, 5e4, 2e4, 300.0 + 50 * i, (d,), (0.01,)) for i, d in enumerate((40.0, 50.0, 45.0))]
    tubes = TubeSet(tuple(t))
    rho1, rho2, rho3 = 10.0, 20.0, 60.0
    d1, d2, d3 = 40.0, 50.0, 45.0
    links = links_from_translations(tubes, [rho1, rho2, rho3])
    expected = [rho1, rho2 - rho1, rho1 + d1 - rho2, rho3 - rho1 - d1, rho2 + d2 - rho3, rho3 + d3 - rho2 - d2]
    np.testing.assert_allclose(links.ell, expected)


def test_zero_length_links_when_transition_points_align(prototype):
    links = links_from_translations(prototype, [30.0, 30.0])
    assert links.ell.shape == (4,)
    assert np.isclose(links.ell.sum(), 30.0 + 92.3)  # the tube reaches farther than the wire
    assert np.sum(links.ell == 0) == 1


def test_batch_matches_single(prototype):
    rho = np.array([[30.0, 40.0], [30.0, 78.0], [0.0, 60.0]])
    batch = links_from_translations(prototype, rho)
    for r, ell in zip(rho, batch.ell):
        np.testing.assert_allclose(links_from_translations(prototype, r).ell, ell)


def test_piecewise_tube_sections_are_located():
    tube = Tube(1.0, 0.5, 5e4, 2e4, 100.0, (20.0, 30.0, 10.0), (0.0, 0.02, -0.01))
    links = links_from_translations(TubeSet((tube,)), [5.0])
    np.testing.assert_allclose(links.ell, [5.0, 20.0, 30.0, 10.0])
    np.testing.assert_allclose(links.k[0], [0.0, 0.0, 0.02, -0.01])


@pytest.mark.parametrize("rho2", [35.0, 40.0, 90.0])
def test_link_lengths_sum_to_the_reach(prototype, rho2):
    links = links_from_translations(prototype, [30.0, rho2])
    assert np.isclose(links.ell.sum(), max(30.0 + 92.3, rho2 + 85.0))


@pytest.mark.parametrize("design", ["webster2008", "three_tube"])
def test_the_rod_models_compiled_links_are_eq_1s(design):
    """The rod model builds its mesh at every step of a translation with the compiled eq. (1): the same links,
    exactly, including aligned transition points."""
    from cannula_cli.core.cosserat.equations import one_configuration_links
    from cannula_cli.specs.loading import load_design

    from ..conftest import DESIGNS

    tubes = load_design(DESIGNS / f"{design}.toml").robot.tubes
    rng = np.random.default_rng(3)
    for _ in range(500):
        rho = rng.uniform(0.0, 60.0, tubes.n)
        rho[rng.uniform(size=tubes.n) < 0.3] = 30.0  # aligned ends: zero-length links
        numpy_links, compiled = links_from_translations(tubes, rho), one_configuration_links(tubes, rho)
        for name in ("start", "ell", "present", "k"):
            assert np.array_equal(getattr(numpy_links, name), getattr(compiled, name)), name


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_each_link_takes_the_curvature_of_the_section_holding_it(seed):
    # the definition, section by section: rho_i + o_q <= s < rho_i + o_(q+1); also at the bounds themselves
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 5))
    tubes = []
    for i in range(n):
        lengths = tuple(np.round(rng.uniform(0.1, 20.0, rng.integers(1, 30)), 1))
        tubes.append(Tube(3.0 - 0.4 * i, 2.8 - 0.4 * i, 5e4, 2e4, 100.0 + 50 * i, lengths, tuple(rng.uniform(0, 0.02, len(lengths)))))
    tubes = TubeSet(tuple(tubes))
    rho = np.round(rng.uniform(0.0, 60.0, (20, n)), 1)
    links = links_from_translations(tubes, rho)
    mid = links.start + 0.5 * links.ell
    for i, tube in enumerate(tubes.tubes):
        bounds = rho[:, i, None] + np.concatenate([[0.0], np.cumsum(tube.section_lengths)])
        for s in (mid, bounds):  # the links' midpoints and every transition point
            expected = np.zeros(s.shape)
            for q, kappa in enumerate(tube.section_curvatures):
                expected[(s >= bounds[:, q : q + 1]) & (s < bounds[:, q + 1 : q + 2])] = kappa
            got = links.k[:, i, :] if s is mid else section_curvature_at(tube, rho[:, i, None], s)
            np.testing.assert_array_equal(got, expected)
