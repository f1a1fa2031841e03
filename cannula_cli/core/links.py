"""Links: regions of unique tube overlap between sorted transition points, eq. (1).

Glossary:

``rho``        translation of each tube, shape (..., n) [mm]: the arc length at
               which tube i's transmission ends and its first pre-shaped
               section begins (docs/conventions.md)
``start``      arc length at which each link begins, shape (..., m) [mm]
``ell``        link lengths l_j, shape (..., m) [mm]
``present``    whether tube i overlaps link j, shape (..., n, m)
``k``          precurvature k_ij of tube i in link j, shape (..., n, m) [1/mm]
               (0 where tube i is straight there or absent)

Links start at the base-frame origin s = 0, so the first link is the straight
stretch before any tube's first transition point (T_0 to T_1 in Fig. 3), and
end at the distal end of the longest-reaching tube. Their number is fixed by
the tube set (zero-length links appear where transition points coincide), so
that a batch of configurations shares one array shape.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .tubes import TubeSet


@dataclass(frozen=True)
class Links:
    """Links of a tube set at one or many translations (eq. (1))."""

    start: np.ndarray
    ell: np.ndarray
    present: np.ndarray
    k: np.ndarray

    @property
    def end(self) -> np.ndarray:
        return self.start + self.ell


def transition_points(tubes: TubeSet, rho: np.ndarray) -> list[np.ndarray]:
    """Each tube's transition points, a list of arrays of shape (..., S_i + 1) [mm].

    The first is rho_i (end of the transmission), the last the tube's distal end.
    """
    rho = np.asarray(rho, dtype=float)
    points = []
    for i, tube in enumerate(tubes.tubes):
        offsets = np.concatenate([[0.0], np.cumsum(tube.section_lengths)])
        points.append(rho[..., i, None] + offsets)
    return points


def links_from_translations(tubes: TubeSet, rho: np.ndarray) -> Links:
    """Link lengths from sorted transition points, eq. (1), for any n tubes.

    Parameters
    ----------
    tubes : TubeSet
    rho : array, shape (..., n) [mm]; each rho_i >= 0.

    Examples
    --------
    The paper's full-overlap position (rho = 30, 40 mm; curved lengths 92.3
    and 85 mm) has links of 30 (straight), 10, 82.3 and 2.7 mm:

    >>> from cannula_cli.core.tubes import Tube, TubeSet
    >>> tube = Tube(2.39, 2.01, 58e3, 2e4, 93.5, (92.3,), (0.0099,))
    >>> wire = Tube(1.60, 0.0, 58e3, 2e4, 218.5, (85.0,), (0.0138,))
    >>> links = links_from_translations(TubeSet((tube, wire)), [30.0, 40.0])
    >>> [round(float(x), 1) for x in links.ell]
    [30.0, 10.0, 82.3, 2.7]
    """
    rho = np.asarray(rho, dtype=float)
    per_tube = transition_points(tubes, rho)
    zero = np.zeros(rho.shape[:-1] + (1,))
    points = np.sort(np.concatenate([zero] + per_tube, axis=-1), axis=-1)
    start = points[..., :-1]
    ell = np.diff(points, axis=-1)
    mid = start + 0.5 * ell

    present = np.empty(rho.shape[:-1] + (tubes.n, start.shape[-1]), dtype=bool)
    k = np.zeros(present.shape)
    for i, tube in enumerate(tubes.tubes):
        bounds = per_tube[i]
        present[..., i, :] = mid < bounds[..., -1:]
        k[..., i, :] = section_curvature_at(tube, rho[..., i, None], mid)
    return Links(start=start, ell=ell, present=present, k=k)


def section_curvature_at(tube, rho_i: np.ndarray, s_mm: np.ndarray) -> np.ndarray:
    """The tube's precurvature at arc lengths ``s_mm`` (0 before its first section and past its end): section q
    holds rho_i + o_q <= s < rho_i + o_(q+1), o the cumulative section lengths. A binary search in the tube's
    own coordinates, then one step either way so that the comparisons are exactly those of the bounds
    rho_i + o_q (a design may have hundreds of sections)."""
    offsets = np.concatenate([[0.0], np.cumsum(tube.section_lengths)])
    S = len(offsets) - 1
    q = np.searchsorted(offsets, s_mm - rho_i, side="right") - 1
    low = rho_i + offsets[np.clip(q, 0, S)]
    q = np.where((q >= 0) & (s_mm < low), q - 1, q)
    high = rho_i + offsets[np.clip(q + 1, 0, S)]
    q = np.where((q < S) & (s_mm >= high), q + 1, q)
    curvatures = np.append(np.asarray(tube.section_curvatures, dtype=float), 0.0)  # index -1 and S: no section
    return np.where((q >= 0) & (q < S), curvatures[np.clip(q, 0, S)], 0.0)
