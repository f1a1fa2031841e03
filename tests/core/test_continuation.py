"""The one continuation engine, as both mechanics models use it (issue 15)."""

import numpy as np
import pytest

from cannula_cli.core.continuation import LEAD_IN_SEGMENT
from cannula_cli.core.cosserat import follow_rod_path
from cannula_cli.core.equilibrium import follow_paths
from tests.conftest import prototype_tubes

FULL_OVERLAP = np.array([30.0, 40.0])


def test_a_snap_on_the_way_to_the_first_waypoint_is_reported_as_the_lead_in_by_both_models():
    """The robot starts aligned; a first waypoint past the snap angle is reached through a snap."""
    tubes = prototype_tubes()
    rho = np.tile(FULL_OVERLAP, (2, 1))
    alpha = np.radians([[0.0, 290.0], [0.0, 300.0]])  # it snaps at about 268 deg
    lumped = follow_paths(tubes, rho, alpha)
    rod = follow_rod_path(tubes, rho, alpha, "transmission")
    for snaps in (lumped.snaps, rod.snaps):
        assert len(snaps) == 1
        assert snaps[0].segment == LEAD_IN_SEGMENT and snaps[0].on_lead_in
    # the rod model's stiff limit is eq. (3): both put the snap at the same input angle
    assert np.degrees(rod.snaps[0].alpha[1]) == pytest.approx(np.degrees(lumped.snaps[0].alpha[1]), abs=0.05)


def test_a_snap_is_located_to_the_resolution_asked():
    """A coarse and a fine resolution agree to the coarse one (bisection, not luck)."""
    tubes = prototype_tubes()
    rho = np.tile(FULL_OVERLAP, (2, 1))
    alpha = np.radians([[0.0, 0.0], [0.0, 300.0]])
    coarse, fine = (follow_paths(tubes, rho, alpha, snap_resolution_rad=r).snaps[0].alpha[1] for r in (1e-2, 1e-7))
    assert 0 < fine - coarse <= 1e-2  # the coarse one is the last accepted point below the fold


@pytest.mark.parametrize("design, loaded", [("webster2008", False), ("webster2008", True), ("three_tube", False)])
def test_the_compiled_rod_steps_are_the_python_steps(monkeypatch, design, loaded):
    """A segment's rod-model steps in one compiled call (``RodBranches.advance``) give what stepping from
    Python gives, bit for bit, on a random path through snaps (translating and turning at once)."""
    from cannula_cli.core.cosserat import Loads
    from cannula_cli.core.cosserat.branches import RodBranches
    from cannula_cli.specs.loading import load_design
    from tests.conftest import DESIGNS

    tubes = load_design(DESIGNS / f"{design}.toml").robot.tubes
    loads = Loads(gravity=(0.0, -9.81, 0.0)) if loaded else Loads()
    rng = np.random.default_rng(4)
    W, n = 12, tubes.n
    alpha = np.radians(rng.uniform(-180, 180, (W, n)))
    rho = (np.column_stack([np.full(W, 30.0), rng.uniform(40, 100, W)]) if n == 2
           else np.array([0.0, 20.0, 40.0]) + rng.uniform(0, 10, (W, 1)))
    compiled = follow_rod_path(tubes, rho, alpha, "distributed", loads, max_step_rad=np.radians(5))
    monkeypatch.setattr(RodBranches, "advance", None)
    stepped = follow_rod_path(tubes, rho, alpha, "distributed", loads, max_step_rad=np.radians(5))
    assert len(compiled.snaps) == len(stepped.snaps) > 0
    assert np.array_equal(compiled.x, stepped.x)
    assert [s.fraction for s in compiled.snaps] == [s.fraction for s in stepped.snaps]


def test_snaps_without_their_energies_are_the_same_snaps():
    """A fit counts snaps and skips their energies (``snap_energies=False``): the states and the snaps
    (where, on which path and segment, from which psi to which) are the same, the energies NaN."""
    tubes = prototype_tubes()
    rng = np.random.default_rng(4)
    W, N = 6, 40
    rho = np.broadcast_to(np.column_stack([np.full(N, 30.0), rng.uniform(40, 100, N)]), (W, N, 2)).copy()
    alpha = np.cumsum(rng.uniform(-2.5, 2.5, (W, N, 2)), axis=0)
    full = follow_paths(tubes, rho, alpha, psi_start=alpha[0])
    bare = follow_paths(tubes, rho, alpha, psi_start=alpha[0], snap_energies=False)
    assert len(full.snaps) > 5
    assert np.array_equal(full.psi, bare.psi)
    assert [(s.path_index, s.segment, s.fraction) for s in full.snaps] == [(s.path_index, s.segment, s.fraction) for s in bare.snaps]
    assert all(np.array_equal(a.psi_after, b.psi_after) for a, b in zip(full.snaps, bare.snaps))
    assert all(np.isfinite(s.energy_released) for s in full.snaps)
    assert all(np.isnan(s.energy_before) and np.isnan(s.energy_after) for s in bare.snaps)


@pytest.mark.parametrize("design, per_path", [("webster2008", False), ("three_tube", False), ("webster2008", True)])
@pytest.mark.parametrize("progress", [False, pytest.param(True, marks=pytest.mark.slow)])
@pytest.mark.parametrize("translating", [False, True])
def test_eq_3_paths_carried_across_segments_are_the_segment_loop(monkeypatch, design, per_path, progress, translating):
    """Eq. (3)'s compiled steps carry each path across many segments in one call (``advance_segments``), its
    folds bisected and fallen through in the same call, each path to its own resolution; the
    couplings are built once per segment (constant while only turning, linear in the fraction while the links
    keep their order). Against the segment loop (eq. 1 at every step), on random paths through many snaps, one
    tube set or one per path, with progress reported in blocks of segments or not: turning only, the same
    states and snaps bit for bit; translating too, the states to 1e-12 rad (interpolated couplings differ from
    eq. (1)'s in the last bits), the same snaps (path, segment, fraction) landing on the same minima, and psi
    before each snap, the state at the fold located to the bisection's resolution, to 1e-3 rad (at a fold psi
    moves as the square root of the distance to it: 6e-5 seen)."""
    from cannula_cli.core.equilibrium import EnergyBranches
    from cannula_cli.core.parameters import tubes_with_parameters
    from cannula_cli.specs.loading import load_design
    from tests.conftest import DESIGNS

    loaded = load_design(DESIGNS / f"{design}.toml")
    tubes = loaded.robot.tubes
    rng = np.random.default_rng(3)
    W, N = 25, 60
    rho = np.tile(np.array(loaded.joints.home.rho_mm, dtype=float), (W, N, 1))
    rho[..., -1] += rng.uniform(-20, 0, (W, N) if translating else (1, N))
    alpha = rng.uniform(-np.pi, np.pi, (W, N, tubes.n))
    if per_path:
        tubes = [tubes_with_parameters(tubes, {"torsion2_scale": float(f)}) for f in rng.uniform(0.8, 1.2, N)]
    seen = []
    options = {"progress": seen.append} if progress else {}
    across = follow_paths(tubes, rho, alpha, compiled=True, **options)
    monkeypatch.setattr(EnergyBranches, "_advance_segments", None)
    monkeypatch.setattr(EnergyBranches, "__init__", _without_segments(EnergyBranches.__init__))
    loop = follow_paths(tubes, rho, alpha, compiled=True)
    assert len(loop.snaps) > 50
    key = [(s.path_index, s.segment, s.fraction) for s in loop.snaps]
    assert [(s.path_index, s.segment, s.fraction) for s in across.snaps] == key
    if translating:
        assert np.allclose(across.psi, loop.psi, rtol=0, atol=1e-12)
        assert all(np.allclose(a.psi_after, b.psi_after, rtol=0, atol=1e-9) for a, b in zip(across.snaps, loop.snaps))
        assert all(np.allclose(a.psi_before, b.psi_before, rtol=0, atol=1e-3) for a, b in zip(across.snaps, loop.snaps))
    else:
        assert np.array_equal(across.psi, loop.psi)
        assert all(np.array_equal(a.psi_before, b.psi_before) and np.array_equal(a.psi_after, b.psi_after)
                   for a, b in zip(across.snaps, loop.snaps))
    assert not progress or (len(seen) > 5 and seen[-1] == 1.0)


def _without_segments(init):
    def without(self, *args, **kwargs):
        init(self, *args, **kwargs)
        self.advance_segments = None  # the engine's segment loop, each step a compiled warm step (``step``)
    return without


@pytest.mark.parametrize("compiled", [True, False])
def test_a_path_of_one_waypoint_stays_where_it_starts(compiled):
    """Nothing to follow: the state at the only waypoint is the start given, no snaps (both engines)."""
    tubes = prototype_tubes()
    start = np.array([[0.1, 1.0], [0.0, -2.0]])
    solution = follow_paths(tubes, np.full((1, 2, 2), [30.0, 40.0]), start[None], psi_start=start, compiled=compiled)
    assert np.array_equal(solution.psi[0], start) and solution.snaps == []


def _random_path(design, seed, waypoints=30):
    """Joint values drawn inside the limits and the joint space, in the order drawn: a path through snaps."""
    from cannula_cli.core.joints import joint_space_violations

    rng = np.random.default_rng(seed)
    limits = np.array(design.joints.limits.rho_mm)
    rho = rng.uniform(limits[:, 0], limits[:, 1], (waypoints, len(design.tubes)))
    alpha = np.radians(rng.uniform(-180.0, 180.0, rho.shape))
    keep = [k for k in range(waypoints) if not joint_space_violations(design.robot.tubes, rho[k])]
    return rho[keep], alpha[keep]


@pytest.mark.parametrize("design_name, seeds", [("webster2008", (0, 1)), ("three_tube", (2, 4))])
@pytest.mark.parametrize("mechanics", ["distributed", pytest.param("transmission", marks=pytest.mark.slow)])
def test_a_fall_lands_alike_from_states_an_ulp_apart(monkeypatch, design_name, seeds, mechanics):
    """A snap's landing does not depend on rounding: every fall met on random paths through snaps, repeated from
    its state perturbed by 1e-12 (relative) in every physical component, lands within 1e-9 rad of where it did.
    The rod model's fall leaves the fold along the direction its tube angles were moving; a fall from eq. (3)'s
    minimum at the fold's tube angles, next to a ridge, lands on another branch for some of these states."""
    from cannula_cli.core.cosserat import branches
    from cannula_cli.core.equilibrium import EnergyBranches
    from cannula_cli.specs.loading import load_design
    from tests.conftest import DESIGNS

    design = load_design(DESIGNS / f"{design_name}.toml")
    model_class = branches.RodBranches if mechanics == "distributed" else EnergyBranches
    falls, fall = [], model_class.fall

    def recorded(self, segment, t, index, state):
        falls.append((self, segment, t.copy(), index.copy(), state.copy()))
        return fall(self, segment, t, index, state)

    monkeypatch.setattr(model_class, "fall", recorded)
    for seed in seeds:
        rho, alpha = _random_path(design, seed)
        if mechanics == "distributed":
            branches.follow_rod_path(design.robot.tubes, rho, alpha, mechanics)
        else:
            follow_paths(design.robot.tubes, rho, alpha, compiled=False)
    monkeypatch.setattr(model_class, "fall", fall)
    assert len(falls) >= (4 if design_name == "three_tube" else 1)
    rng = np.random.default_rng(1)
    for model, segment, t, index, state in falls:
        for q in range(len(index)):
            landed, _ = model.fall(segment, t[q:q + 1], index[q:q + 1], state[q:q + 1])
            if mechanics == "distributed":  # x, psi and the previous x; not the branch's sign or the bookkeeping
                U, n = model.U, model.tubes.n
                physical = np.r_[0:U + n, U + n + 2:2 * U + n + 2]
            else:
                physical = np.arange(state.shape[1])
            for _ in range(6):
                nudged = state[q:q + 1].copy()
                nudged[0, physical] *= 1.0 + 1e-12 * rng.standard_normal(len(physical))
                again, _ = model.fall(segment, t[q:q + 1], index[q:q + 1], nudged)
                np.testing.assert_allclose(model.psi(again), model.psi(landed), rtol=0, atol=1e-9)


def test_advancing_no_path_finds_no_snaps_rather_than_failing():
    """A review of a ten-tube design came to the compiled steps with no path left to advance and ended in a
    TypeError building its (empty) record of snaps."""
    from cannula_cli.core.compiled_transmission import advance_segments, pack_tubes
    from cannula_cli.specs.loading import load_design
    from tests.conftest import DESIGNS

    tubes = load_design(DESIGNS / "webster2008.toml").robot.tubes
    W, N, n = 3, 2, tubes.n
    rho, alpha = np.full((W, N, n), 40.0), np.zeros((W, N, n))
    psi, found = advance_segments(pack_tubes(tubes), rho, alpha, np.zeros(0, dtype=np.int64), np.zeros((0, n)),
                                  np.ones((W - 1, N), dtype=np.int64), np.full((W - 1, N), 1e-3), np.zeros(0), np.zeros(0),
                                  W - 1, np.zeros((W, N, n)), 8)
    assert psi.shape == (0, n) and len(found.path) == 0 and found.before.shape == (0, n)
