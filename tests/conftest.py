from pathlib import Path

import numpy as np
import pytest

from cannula_cli.core.tubes import Tube, TubeSet, shear_modulus_from_poisson
from cannula_cli.specs.loading import load_design

collect_ignore_glob = ["data/*"]  # effect files the tests load as a user would, not test modules

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = ROOT / "designs"
# Table I of the paper (Sec. VI-C), copied from shared/data/paper so the suite runs anywhere
PAPER_DATA = ROOT / "tests" / "data"


def pytest_sessionstart(session):
    """On a cold kernel cache (a fresh install) the rod model's kernels compile in a second process while the
    first tests compile the others: on two cores the suite then waits for one compile, not for both."""
    import os
    import subprocess
    import sys

    from cannula_cli.core.compile_cache import is_warm
    from cannula_cli.core.compiled import CACHE_FOLDER

    if CACHE_FOLDER is None or is_warm(CACHE_FOLDER) or (os.cpu_count() or 1) < 2:
        return
    session.config.stash[_ROD_COMPILE] = subprocess.Popen(
        [sys.executable, "-c", "from tests.conftest import compile_rod_kernels; compile_rod_kernels()"], cwd=ROOT,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def pytest_sessionfinish(session):
    compiling = session.config.stash.get(_ROD_COMPILE, None)
    if compiling is not None:
        compiling.wait()


_ROD_COMPILE = pytest.StashKey()


def compile_rod_kernels():
    """The rod model's kernels into the cache (``pytest_sessionstart``)."""
    from cannula_cli.core.cosserat import load_compiled_kernels

    load_compiled_kernels(load_design(DESIGNS / "webster2008.toml").robot.tubes)


def prototype_tubes(E=58e3, nu=0.425) -> TubeSet:
    """The paper's tube and wire (Sec. VI-A), core units."""
    G = shear_modulus_from_poisson(E, nu)
    tube = Tube(2.39, 2.01, E, G, 93.5, (92.3,), (0.0099,), "tube")
    wire = Tube(1.60, 0.0, E, G, 218.5, (85.0,), (0.0138,), "wire")
    return TubeSet((tube, wire))


@pytest.fixture(autouse=True)
def _no_user_effects_left_over():
    """Each test starts as a fresh process does: effects a test loads are gone after it."""
    yield
    from cannula_cli.specs.plugins import unload_user_effects

    unload_user_effects()


@pytest.fixture
def prototype() -> TubeSet:
    return prototype_tubes()


@pytest.fixture
def webster_design():
    return load_design(DESIGNS / "webster2008.toml")


@pytest.fixture
def three_tube_design():
    return load_design(DESIGNS / "three_tube.toml")


FULL_OVERLAP_RHO = np.array([30.0, 40.0])
PARTIAL_OVERLAP_RHO = np.array([30.0, 78.0])


def hidden_prototype(E_MPa=50e3, nu1=0.55, nu2=0.25) -> TubeSet:
    """The prototype with materials unlike the design's nominal ones: the truth behind simulated data.

    Both tubes share one modulus, as the design's nominal materials do, so the
    bending-stiffness ratio B is the nominal one and only the torsion differs
    (Poisson's ratios away from the nominal 0.425): the two-tube b1, b2 model,
    which fits torsion only, represents it exactly (b1 5.68 /m, b2 4.69)."""
    t1, t2 = prototype_tubes().tubes
    return TubeSet((
        Tube(t1.od, t1.id, E_MPa, shear_modulus_from_poisson(E_MPa, nu1), t1.L, t1.section_lengths, t1.section_curvatures, "tube"),
        Tube(t2.od, t2.id, E_MPa, shear_modulus_from_poisson(E_MPa, nu2), t2.L, t2.section_lengths, t2.section_curvatures, "wire"),
    ))


SIMULATED_NOISE_MM = 0.5


@pytest.fixture(scope="session")
def paper_protocol_csv(tmp_path_factory):
    """Sec. VI-D's shape protocol measured on the hidden prototype: 26 configurations, 3 markers."""
    from tests.simulated import paper_protocol, simulate, write_measurements

    rows = simulate(hidden_prototype(), paper_protocol(), noise_mm=SIMULATED_NOISE_MM, seed=1)
    return write_measurements(tmp_path_factory.mktemp("measured") / "shape.csv", rows)


# property tests draw the same examples on every machine, so CI cannot fail on a draw nobody saw
from hypothesis import settings as _hypothesis_settings  # noqa: E402

_hypothesis_settings.register_profile("reproducible", derandomize=True, deadline=None)
_hypothesis_settings.load_profile("reproducible")
