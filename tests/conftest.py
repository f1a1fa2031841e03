from pathlib import Path

import numpy as np
import pytest

from cannula_cli.core.tubes import Tube, TubeSet, shear_modulus_from_poisson
from cannula_cli.specs.loading import load_design

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = ROOT / "designs"
# Table I of the paper (Sec. VI-C), copied from shared/data/paper so the suite runs anywhere
PAPER_DATA = ROOT / "tests" / "data"


def prototype_tubes(E=58e3, nu=0.425) -> TubeSet:
    """The paper's tube and wire (Sec. VI-A), core units."""
    G = shear_modulus_from_poisson(E, nu)
    tube = Tube(2.39, 2.01, E, G, 93.5, (92.3,), (0.0099,), "tube")
    wire = Tube(1.60, 0.0, E, G, 218.5, (85.0,), (0.0138,), "wire")
    return TubeSet((tube, wire))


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
