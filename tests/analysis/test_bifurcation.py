"""Snap maps by continuation against the corrected closed form, and the Table I fit."""

import csv

import numpy as np
import pytest

from cannula_cli.analysis.bifurcation import closed_form_for, fit_beta, sweep_snaps
from cannula_cli.core.tubes import Tube, TubeSet

from ..conftest import PAPER_DATA, prototype_tubes


@pytest.fixture(scope="module")
def prototype_map():
    tubes = prototype_tubes()
    return sweep_snaps(tubes, [30.0, 40.0], [0.0, 0.0], np.arange(20.0, 86.0, 2.5), 1, 0, rho_max=218.5)


def test_numerical_snaps_match_the_corrected_eq_11_within_0_005_deg(prototype_map):
    cf = prototype_map.closed_form
    snapping = prototype_map.snapping
    assert len(snapping) > 20
    for e in snapping:
        assert e.snap_alpha_deg == pytest.approx(float(cf.snap_deg(e.l2_mm)), abs=0.005)


def test_no_snap_below_the_critical_overlap_and_a_snap_above(prototype_map):
    cf = prototype_map.closed_form
    assert cf.critical_overlap_mm == pytest.approx(-1 / cf.beta)
    for e in prototype_map.entries:
        if e.l2_mm < cf.critical_overlap_mm - 0.01:
            assert np.isnan(e.snap_alpha_deg) and np.isnan(e.return_alpha_deg) and e.energy_released_mJ == 0
        elif e.l2_mm > cf.critical_overlap_mm + 0.5:
            assert not np.isnan(e.snap_alpha_deg)


def test_return_snap_mirrors_the_snap_up_for_two_tubes(prototype_map):
    for e in prototype_map.snapping:
        assert e.return_alpha_deg == pytest.approx(360.0 - e.snap_alpha_deg, abs=0.05)
        assert e.return_energy_released_mJ == pytest.approx(e.energy_released_mJ, rel=1e-3)
        assert e.tip_jump_mm > 0 and e.energy_released_mJ > 0


def test_paper_critical_overlaps_follow_from_the_paper_betas():
    # Sec. VI-C and VI-D: 22.3 mm for beta = -44.91 1/m, 24.7 mm for -40.49 1/m
    for beta, expected in ((-44.91, 22.3), (-40.49, 24.7)):
        tubes = scaled_to_beta(beta)
        cf = closed_form_for(tubes)
        assert 1000 * cf.beta == pytest.approx(beta, rel=1e-9)
        assert cf.critical_overlap_mm == pytest.approx(expected, abs=0.05)
        snap_map = sweep_snaps(tubes, [30.0, 40.0], [0.0, 0.0], [expected - 0.3, expected + 0.6], 1, 0, rho_max=218.5)
        below, above = snap_map.entries
        assert np.isnan(below.snap_alpha_deg) and not np.isnan(above.snap_alpha_deg)


def scaled_to_beta(beta_per_m):
    """The prototype with both shear moduli scaled so that its beta is ``beta_per_m``."""
    tubes = prototype_tubes()
    nominal = closed_form_for(tubes).beta * 1000
    # beta = -c3 (1/c1 + 1/c2) scales as 1/G
    return tubes.with_shear_moduli_scaled(nominal / beta_per_m)


def test_beta_fit_matches_table_I():
    with open(PAPER_DATA / "table1_bifurcation.csv") as f:
        rows = list(csv.DictReader(f))
    l2 = [float(r["l2_mm"]) for r in rows]
    snap = [float(r["alpha2_snap_deg"]) for r in rows]
    fit = fit_beta(l2, snap, [float(r["alpha1_deg"]) for r in rows])
    # the paper: -44.91 1/m (95 % CI +-2.02) on all twelve points; these are seven of them
    assert fit.beta_per_m == pytest.approx(-44.91, abs=0.5)
    assert 1.0 < fit.ci95_per_m < 6.0
    assert fit.critical_overlap_mm == pytest.approx(22.3, abs=0.3)


def test_beta_fit_recovers_a_known_beta_within_its_interval():
    from cannula_cli.core.two_tube import snap_relative_angle

    rng = np.random.default_rng(1)
    l2 = np.linspace(30, 85, 12)
    true_beta = -38.0
    observed = np.degrees(snap_relative_angle(l2, true_beta * 1e-3)) + rng.normal(0, 3.0, l2.size)
    fit = fit_beta(l2, observed)
    assert abs(fit.beta_per_m - true_beta) < fit.ci95_per_m


def _pair_and_triple(third_E):
    two = prototype_tubes()
    wire = two.tubes[1]
    hollow_wire = Tube(wire.od, 1.0, wire.E, wire.G, wire.L, wire.section_lengths, wire.section_curvatures, "wire")
    # straight and torsionally rigid, long enough to reach past the wire at every overlap
    third = Tube(0.9, 0.0, third_E, 2.0e4 * 1e8, 400.0, (250.0,), (0.0,), "straight rigid wire")
    return TubeSet((two.tubes[0], hollow_wire)), TubeSet((two.tubes[0], hollow_wire, third))


def test_three_tube_sweep_reduces_to_two_tubes_when_the_third_is_absent():
    pair, triple = _pair_and_triple(third_E=1e-6)  # no bending stiffness: as if absent
    overlaps = [40.0, 60.0, 80.0]
    m2 = sweep_snaps(pair, [30.0, 40.0], [0.0, 0.0], overlaps, 1, 0, rho_max=218.5)
    m3 = sweep_snaps(triple, [30.0, 40.0, 40.0], [0.0, 0.0, 0.0], overlaps, 1, 0, rho_max=218.5)
    assert not m3.skipped and len(m3.entries) == len(m2.entries) == 3
    for e2, e3 in zip(m2.entries, m3.entries):
        assert e3.snap_alpha_deg == pytest.approx(e2.snap_alpha_deg, abs=0.05)
        assert e3.return_alpha_deg == pytest.approx(e2.return_alpha_deg, abs=0.05)


def test_straight_rigid_third_tube_only_stiffens_the_pair():
    """A straight, torsionally rigid third tube decouples (psi3 = alpha3) and adds K3 to the
    bending stiffness of the links it shares: the 2-tube closed form with c3 = K1 K2 k1 k2 / (K1 + K2 + K3)."""
    from cannula_cli.core import two_tube

    _, triple = _pair_and_triple(third_E=58e3)
    K1, K2, K3 = triple.K
    c1, c2, _ = triple.c
    c3 = K1 * K2 * 0.0099 * 0.0138 / (K1 + K2 + K3)
    beta = two_tube.beta_from_b(*two_tube.b_parameters(c1, c2, c3))
    overlaps = [50.0, 80.0]
    m3 = sweep_snaps(triple, [30.0, 40.0, 40.0], [0.0, 0.0, 0.0], overlaps, 1, 0, rho_max=218.5)
    assert len(m3.entries) == 2
    for e in m3.entries:
        assert e.snap_alpha_deg == pytest.approx(np.degrees(two_tube.snap_relative_angle(e.l2_mm, beta)), abs=0.005)
