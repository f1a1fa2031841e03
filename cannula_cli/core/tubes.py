"""Tube geometry and stiffness.

Glossary (core units, see ``cannula_cli.core``):

``od``, ``id``  outer and inner diameter [mm] (``id`` = 0 for a solid wire)
``E``, ``G``    Young's and shear modulus [MPa]
``I``           second moment of area, pi/64 (od^4 - id^4) [mm^4] (Sec. VI-B)
``J``           polar moment of area, J = 2 I [mm^4]
``K``           bending stiffness E I [N mm^2]
``L``           length of the straight transmission, actuator to the first
                transition point [mm]
``c``           transmission torsional stiffness c_i = G_i J_i / L_i [N mm/rad]
                (Sec. V)
``density``     [kg/m^3], for the tubes' weight (``core.cosserat``)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np


def second_moment_of_area(od, id):
    """Second moment of area of an annulus, I = pi/64 (od^4 - id^4) (Sec. VI-B); arrays and complex values too.

    >>> round(float(second_moment_of_area(1.60, 0.0)), 4)   # the paper's wire [mm^4]
    0.3217
    """
    return np.pi / 64.0 * (od**4 - id**4)


def transmission_torsional_stiffness(G, I, L):
    """c = G J / L with J = 2 I, the straight transmission's torsional stiffness (Sec. V) [N mm/rad]."""
    return G * 2.0 * I / L


# a torsional stiffness this many times the tube's own acts as rigid (tests: 1e-5 deg from the limit)
STIFF_SCALE = 1e6


def shear_modulus_from_poisson(E: float, poisson: float) -> float:
    """Shear modulus of an isotropic material, G = E / (2 (1 + nu)) (Sec. VI-B).

    >>> shear_modulus_from_poisson(58000.0, 0.45)
    20000.0
    """
    return E / (2.0 * (1.0 + poisson))


MAX_TUBES = 10  # the most tubes a design may have

@dataclass(frozen=True)
class Tube:
    """One tube: a straight transmission of length ``L`` then pre-shaped sections.

    ``section_lengths`` [mm] and ``section_curvatures`` [1/mm] describe the
    piecewise circular/straight tube of Fig. 2 (bottom), beginning at the
    tube's first transition point. A curvature bends the tube toward its own
    +x axis (angular velocity (0, k, 0) in the tube frame).
    """

    od: float
    id: float
    E: float
    G: float
    L: float
    section_lengths: tuple[float, ...]
    section_curvatures: tuple[float, ...]
    name: str = ""
    density: float = 6450.0  # [kg/m^3], nitinol; only the gravity model uses it
    curved_torsion_scale: float = 1.0  # rod model: G J of the pre-shaped part relative to the transmission's

    @property
    def I(self) -> float:  # noqa: E743 - the paper's symbol
        return second_moment_of_area(self.od, self.id)

    @property
    def J(self) -> float:
        return 2.0 * self.I

    @property
    def K(self) -> float:
        """Bending stiffness E I [N mm^2]."""
        return self.E * self.I

    @property
    def c(self) -> float:
        """Transmission torsional stiffness G J / L [N mm/rad]."""
        return transmission_torsional_stiffness(self.G, self.I, self.L)

    @property
    def poisson(self) -> float:
        """Poisson's ratio that E = 2 G (1 + nu) assigns the tube (eq. 12 is written with it; the tube need not be
        isotropic)."""
        return self.E / (2.0 * self.G) - 1.0

    @property
    def area(self) -> float:
        """Cross-section area pi/4 (od^2 - id^2) [mm^2]."""
        return float(np.pi / 4.0 * (self.od**2 - self.id**2))

    @property
    def mass_per_length(self) -> float:
        """Mass per unit length [kg/mm] (density in kg/m^3, 1 m^3 = 1e9 mm^3)."""
        return self.density * 1e-9 * self.area

    @property
    def preshaped_length(self) -> float:
        """Length beyond the first transition point [mm]."""
        return float(sum(self.section_lengths))


@dataclass(frozen=True)
class TubeSet:
    """Tubes numbered from the outermost (index 0 = the paper's tube 1)."""

    tubes: tuple[Tube, ...]

    @property
    def n(self) -> int:
        return len(self.tubes)

    @property
    def K(self) -> np.ndarray:
        """Bending stiffnesses, shape (n,) [N mm^2]."""
        return np.array([t.K for t in self.tubes])

    @property
    def c(self) -> np.ndarray:
        """Transmission torsional stiffnesses, shape (n,) [N mm/rad]."""
        return np.array([t.c for t in self.tubes])

    @property
    def preshaped_lengths(self) -> np.ndarray:
        return np.array([t.preshaped_length for t in self.tubes])

    def with_shear_moduli_scaled(self, factor: float) -> "TubeSet":
        """The same tubes with every G multiplied by ``factor`` (limit studies)."""
        return TubeSet(tuple(dataclasses.replace(t, G=t.G * factor) for t in self.tubes))
