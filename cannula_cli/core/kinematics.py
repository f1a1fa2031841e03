"""From tube angles to arc parameters, eq. (2), and to the shape, eq. (4).

Glossary:

``theta``        tube angles in each link, shape (..., n) [rad]: psi for the
                 transmission model, alpha for the rigid one. Tubes are
                 torsionally rigid beyond their first transition point, so one
                 angle per tube serves every link (Sec. IV-B).
``chi, gamma``   x and y components of a link's bending direction times its
                 curvature, eq. (2) [1/mm]
``kappa, phi``   link curvature [1/mm] and bending-plane angle [rad]: the link
                 bends toward (cos phi, sin phi, 0) of its frame
``T``            homogeneous transforms, shape (..., 4, 4); ``T_0x`` maps
                 coordinates in frame x to the base frame 0.

Frames (docs/conventions.md): the base frame has +z along the straight entry; a
link frame is the base frame slid along the backbone without rotation about
its own z axis, so a single tube at angle 0 bends toward +x. In twist terms
each link is exp(l_j xi_j) with linear part (0, 0, 1) and angular part
kappa_j (-sin phi_j, cos phi_j, 0). Eq. (4) writes the same product as
prod_j exp(xi_phi dphi_j) exp(xi_j l_j) with an in-plane twist; its factors
telescope to prod_j Rz(phi_j) Arc(kappa_j, l_j) Rz(-phi_j) Rz(phi_m), which
differs from ours only by the final rotation Rz(phi_m) of the tip frame about
its own axis.

Two frames live on the backbone. The **backbone frame** (``link_frames``,
``frames_at_arc_length``, ``Shape.R``) is carried along without twist: the
frame in which the tube angles theta are measured. A tube's **material
frame** is the backbone frame turned about the tangent by that tube's angle,
R Rz(theta_i): it rolls with the tube, so a sensor or tool fixed to tube i
sees it (``material_rotations``). Every marker pose and the tip pose
(``tip_and_ends``, ``marker_frames``, ``Shape.T_tip``) are material frames:
turning every tube by d turns each of them by Rz(d) about the base axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .links import Links, links_from_translations, transition_points
from .tubes import TubeSet


def arc_parameters(tubes: TubeSet, links: Links, theta: np.ndarray) -> tuple[np.ndarray, ...]:
    """Link curvature components (chi, gamma) and arc parameters (kappa, phi), eq. (2).

    chi_j = sum_i E_i I_i k_ij cos(theta_i) / sum_i E_i I_i over the tubes
    present in link j; gamma_j likewise with sin. Returns arrays of shape
    (..., m): ``chi, gamma, kappa, phi``.

    Examples
    --------
    >>> from cannula_cli.core.tubes import Tube, TubeSet
    >>> from cannula_cli.core.links import links_from_translations
    >>> t = Tube(2.0, 1.0, 50e3, 2e4, 100.0, (50.0,), (0.02,))
    >>> tubes = TubeSet((t,))
    >>> chi, gamma, kappa, phi = arc_parameters(tubes, links_from_translations(tubes, [0.0]), [np.pi / 2])
    >>> round(float(kappa[0]), 6), round(float(np.degrees(phi[0])), 6)
    (0.02, 90.0)
    """
    theta = np.asarray(theta, dtype=float)
    K = tubes.K
    weights = K[:, None] * links.present
    W = weights.sum(axis=-2)
    safe_W = np.where(W > 0, W, 1.0)
    bend = weights * links.k
    chi = np.einsum("...ij,...i->...j", bend, np.cos(theta)) / safe_W
    gamma = np.einsum("...ij,...i->...j", bend, np.sin(theta)) / safe_W
    return chi, gamma, np.hypot(chi, gamma), np.arctan2(gamma, chi)


def transform_from_arc(chi: np.ndarray, gamma: np.ndarray, ell: np.ndarray) -> np.ndarray:
    """exp(l xi) for a constant-curvature arc, the factor of eq. (4); shape (..., 4, 4).

    The arc starts along +z and bends toward (chi, gamma, 0)/kappa with
    curvature kappa = |(chi, gamma)|, for arc length ``ell`` [mm].

    Examples
    --------
    A quarter circle of radius 10 mm bending toward +x ends at (10, 0, 10):

    >>> T = transform_from_arc(np.array(0.1), np.array(0.0), np.array(5 * np.pi))
    >>> np.round(T[:3, 3], 6).tolist()
    [10.0, 0.0, 10.0]
    """
    chi, gamma, ell = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (chi, gamma, ell)))
    kappa = np.hypot(chi, gamma)
    angle = kappa * ell
    safe_kappa = np.where(kappa > 0, kappa, 1.0)
    dx = np.where(kappa > 0, chi / safe_kappa, 1.0)
    dy = np.where(kappa > 0, gamma / safe_kappa, 0.0)
    s, c = np.sin(angle), np.cos(angle)
    # (1 - cos x)/kappa and sin x / kappa, written to stay exact as kappa -> 0
    sinc = np.sinc(angle / np.pi)
    one_minus_cos_over_kappa = ell * angle * 0.5 * np.sinc(angle / (2 * np.pi)) ** 2
    T = np.zeros(chi.shape + (4, 4))
    # rotation about the axis (-dy, dx, 0) by angle (Rodrigues)
    v = 1.0 - c
    T[..., 0, 0] = c + dy * dy * v
    T[..., 0, 1] = -dx * dy * v
    T[..., 0, 2] = dx * s
    T[..., 1, 0] = -dx * dy * v
    T[..., 1, 1] = c + dx * dx * v
    T[..., 1, 2] = dy * s
    T[..., 2, 0] = -dx * s
    T[..., 2, 1] = -dy * s
    T[..., 2, 2] = c
    T[..., 0, 3] = dx * one_minus_cos_over_kappa
    T[..., 1, 3] = dy * one_minus_cos_over_kappa
    T[..., 2, 3] = ell * sinc
    T[..., 3, 3] = 1.0
    return T


def link_frames(chi: np.ndarray, gamma: np.ndarray, ell: np.ndarray) -> np.ndarray:
    """Frames at the start of every link and at the tip: the running product of eq. (4).

    Returns ``T_0j`` of shape (..., m + 1, 4, 4); the last entry is the tip.
    """
    arcs = transform_from_arc(chi, gamma, ell)
    m = arcs.shape[-3]
    frames = np.empty(arcs.shape[:-3] + (m + 1, 4, 4))
    frames[..., 0, :, :] = np.eye(4)
    for j in range(m):
        frames[..., j + 1, :, :] = frames[..., j, :, :] @ arcs[..., j, :, :]
    return frames


def frames_at_arc_length(
    links: Links, chi: np.ndarray, gamma: np.ndarray, s: np.ndarray
) -> np.ndarray:
    """Backbone frames ``T_0s`` at arc lengths ``s`` (..., P) [mm]; shape (..., P, 4, 4).

    Arc lengths beyond the robot's distal end are clamped to it; callers that
    accept user input check the range first.
    """
    s = np.asarray(s, dtype=float)
    frames = link_frames(chi, gamma, links.ell)
    m = links.ell.shape[-1]
    end = links.end[..., -1:]
    s = np.minimum(s, end)
    # the link holding each s: the last link whose start is at or before s
    j = np.sum(links.start[..., None, :] <= s[..., :, None], axis=-1) - 1
    j = np.clip(j, 0, m - 1)
    start = np.take_along_axis(links.start, j, axis=-1)
    ch = np.take_along_axis(chi, j, axis=-1)
    ga = np.take_along_axis(gamma, j, axis=-1)
    base = np.take_along_axis(frames, j[..., None, None], axis=-3)
    return base @ transform_from_arc(ch, ga, s - start)


@dataclass(frozen=True)
class Shape:
    """The cannula's backbone: samples ``s`` (P,) [mm], positions ``p`` (P, 3) [mm],
    backbone frames ``R`` (P, 3, 3) (zero twist, module docstring); the tip pose
    ``T_tip`` (4, 4), the innermost tube's material frame; and each tube's
    distal end ``ends`` (n, 3) [mm] with its arc length ``end_s`` (n,)."""

    s: np.ndarray
    p: np.ndarray
    R: np.ndarray
    T_tip: np.ndarray
    ends: np.ndarray
    end_s: np.ndarray


def tube_end_arc_lengths(tubes: TubeSet, rho: np.ndarray) -> np.ndarray:
    """Arc length of each tube's distal end, rho_i + its pre-shaped length, shape (..., n)."""
    return np.asarray(rho, dtype=float) + tubes.preshaped_lengths


def tip_and_ends(
    tubes: TubeSet, links: Links, theta: np.ndarray, rho: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Tip pose (..., 4, 4) and tube distal-end positions (..., n, 3) by eq. (4).

    The tip pose's rotation is the innermost tube's material frame (module docstring). Every distal end is a transition point, so it is a link boundary: the
    running product of eq. (4) already holds its frame.
    """
    chi, gamma, _, _ = arc_parameters(tubes, links, theta)
    frames = link_frames(chi, gamma, links.ell)
    end_s = tube_end_arc_lengths(tubes, rho)
    boundaries = np.concatenate([links.start, links.end[..., -1:]], axis=-1)
    j = np.argmin(np.abs(boundaries[..., None, :] - end_s[..., :, None]), axis=-1)
    ends = np.take_along_axis(frames[..., :3, 3], j[..., None], axis=-2)
    T_tip = frames[..., -1, :, :].copy()
    T_tip[..., :3, :3] = material_rotations(T_tip[..., :3, :3], np.asarray(theta, dtype=float)[..., -1])
    return T_tip, ends


def material_rotations(R_backbone: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """A tube's material frames R Rz(theta) (..., 3, 3): backbone frames (..., 3, 3) turned about their tangent
    by the tube's angle theta (...) [rad].

    >>> R = material_rotations(np.eye(3), np.pi / 2)
    >>> np.round(R[:, 0], 12).tolist()   # the tube's x axis points along the backbone frame's y
    [0.0, 1.0, 0.0]
    """
    theta = np.asarray(theta, dtype=float)
    c, s = np.cos(theta), np.sin(theta)
    out = np.array(R_backbone, dtype=float, copy=True)
    x, y = R_backbone[..., :, 0], R_backbone[..., :, 1]
    out[..., :, 0] = c[..., None] * x + s[..., None] * y
    out[..., :, 1] = c[..., None] * y - s[..., None] * x
    return out


def marker_tubes(tubes: TubeSet, rho: np.ndarray, tube: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The tube (M,) whose material frame each marker carries: its own (``tube`` >= 0, a distal end), or for a
    backbone point at arc length ``s`` [mm] (``tube`` -1) the outermost tube there, on whose surface a band
    or sensor sits. ``rho`` (M, n) [mm]."""
    tube = np.asarray(tube, dtype=int)
    end_s = tube_end_arc_lengths(tubes, rho)
    covering = end_s >= np.asarray(s, dtype=float)[:, None] - 1e-9
    outermost = np.where(covering.any(axis=-1), np.argmax(covering, axis=-1), tubes.n - 1)
    return np.where(tube >= 0, tube, outermost)


def tube_angles_at(tubes: TubeSet, rho: np.ndarray, alpha: np.ndarray, theta: np.ndarray, tube: np.ndarray,
                   s: np.ndarray) -> np.ndarray:
    """Angle (M,) [rad] of tube ``tube`` (M,) at arc length ``s`` (M,) [mm] under the arc models: theta_i
    beyond rho_i (the tube is torsionally rigid there), and along the straight transmission before it the
    twist of eq. (3)'s spring, linear from alpha_i at the actuator (s = rho_i - L_i) to theta_i at rho_i.
    ``rho``, ``alpha``, ``theta`` (M, n); the rigid model has theta = alpha, so alpha_i everywhere."""
    at = np.arange(len(tube))
    rho_i, alpha_i, theta_i = rho[at, tube], alpha[at, tube], theta[at, tube]
    L_i = np.array([t.L for t in tubes.tubes])[tube]
    fraction = np.clip((np.asarray(s, dtype=float) - (rho_i - L_i)) / L_i, 0.0, 1.0)
    return alpha_i + fraction * (theta_i - alpha_i)


@dataclass(frozen=True)
class Exits:
    """Where each tube leaves the one around it, in each marker's configuration: ``s_mm`` (M, n) the arc length
    of tube i - 1's distal end (0 for tube 1, which leaves the actuation unit at the base), ``frames`` (M, n, 4, 4)
    tube i's material frame there in the base frame, ``marker_s_mm`` (M,) each marker's own arc length (a marker
    at a larger arc length than ``s_mm[:, i]`` is on tube i or one inside it, beyond that exit), and ``play_mm``
    (n,) the radial play of tube i in tube i - 1's bore, (inner diameter - outer diameter) / 2 (0 for tube 1)."""

    s_mm: np.ndarray
    frames: np.ndarray
    marker_s_mm: np.ndarray
    play_mm: np.ndarray


def radial_play_mm(tubes: TubeSet) -> np.ndarray:
    """Each tube's radial play in the bore of the tube around it (n,) [mm], 0 for the outermost."""
    play = np.zeros(tubes.n)
    for i in range(1, tubes.n):
        play[i] = 0.5 * (tubes.tubes[i - 1].id - tubes.tubes[i].od)
    return play


def marker_arc_lengths(tubes: TubeSet, rho: np.ndarray, tube: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Each marker's arc length (M,) [mm]: its tube's distal end (``tube`` >= 0), else ``s``; ``rho`` (M, n)."""
    tube = np.asarray(tube, dtype=int)
    end_s = tube_end_arc_lengths(tubes, rho)
    return np.where(tube >= 0, np.take_along_axis(end_s, np.maximum(tube, 0)[:, None], axis=-1)[:, 0], s)


def exit_arc_lengths(end_s: np.ndarray) -> np.ndarray:
    """Where each tube leaves the one around it (M, n) [mm], from each tube's distal end ``end_s`` (M, n): tube i
    at tube i - 1's end, tube 1 at the base (0)."""
    return np.concatenate([np.zeros((len(end_s), 1)), end_s[:, :-1]], axis=1)


def exits_from_points(tubes: TubeSet, exit_s: np.ndarray, p: np.ndarray, R: np.ndarray,
                      marker_s: np.ndarray) -> Exits:
    """``Exits`` from tube i's position and material frame at each exit, stacked tube by tube: ``p`` (n M, 3),
    ``R`` (n M, 3, 3), as a rod model's backbone gives them at the arc lengths ``exit_s`` (M, n) taken column by
    column."""
    M, n = exit_s.shape
    frames = np.zeros((M, n, 4, 4))
    frames[..., 3, 3] = 1.0
    frames[..., :3, :3] = np.swapaxes(np.reshape(R, (n, M, 3, 3)), 0, 1)
    frames[..., :3, 3] = np.swapaxes(np.reshape(p, (n, M, 3)), 0, 1)
    return Exits(exit_s, frames, marker_s, radial_play_mm(tubes))


def tube_exits(tubes: TubeSet, rho: np.ndarray, theta: np.ndarray, tube: np.ndarray, s: np.ndarray,
               alpha: np.ndarray | None = None) -> Exits:
    """``Exits`` of markers (``marker_frames``' arguments) by eq. (4): the backbone frame at each exit turned by
    the emerging tube's angle there (``tube_angles_at``)."""
    rho = np.asarray(rho, dtype=float)
    theta = np.asarray(theta, dtype=float)
    alpha = theta if alpha is None else np.asarray(alpha, dtype=float)
    M, n = rho.shape
    exit_s = exit_arc_lengths(tube_end_arc_lengths(tubes, rho))
    links = links_from_translations(tubes, rho)
    chi, gamma, _, _ = arc_parameters(tubes, links, theta)
    T = frames_at_arc_length(links, chi, gamma, exit_s)
    for i in range(n):
        T[:, i, :3, :3] = material_rotations(T[:, i, :3, :3],
                                             tube_angles_at(tubes, rho, alpha, theta, np.full(M, i), exit_s[:, i]))
    return Exits(exit_s, T, marker_arc_lengths(tubes, rho, tube, s), radial_play_mm(tubes))


def marker_frames(
    tubes: TubeSet, rho: np.ndarray, theta: np.ndarray, tube: np.ndarray, s: np.ndarray,
    alpha: np.ndarray | None = None,
) -> np.ndarray:
    """Frames ``T_0j`` (M, 4, 4) of measured markers in the base frame, by eq. (4).

    Point j sits in configuration ``rho[j]``, ``theta[j]`` (M, n) [mm, rad] at
    tube ``tube[j]``'s distal end, or at arc length ``s[j]`` [mm] where
    ``tube[j]`` is -1. A distal end is a link boundary, so both kinds are
    frames of the same running product. The rotation is the material frame of
    the marker's tube (``marker_tubes``) at that point: the backbone frame
    turned by the tube's angle (``tube_angles_at``; ``alpha`` (M, n) [rad] the
    actuators' angles, which only points on a transmission need: None means
    theta, the rigid model).
    """
    rho = np.asarray(rho, dtype=float)
    theta = np.asarray(theta, dtype=float)
    alpha = theta if alpha is None else np.asarray(alpha, dtype=float)
    tube = np.asarray(tube, dtype=int)
    arc = marker_arc_lengths(tubes, rho, tube, s)
    links = links_from_translations(tubes, rho)
    chi, gamma, _, _ = arc_parameters(tubes, links, theta)
    T = frames_at_arc_length(links, chi, gamma, arc[:, None])[:, 0]
    carrier = marker_tubes(tubes, rho, tube, arc)
    T[:, :3, :3] = material_rotations(T[:, :3, :3], tube_angles_at(tubes, rho, alpha, theta, carrier, arc))
    return T


def marker_positions(
    tubes: TubeSet, rho: np.ndarray, theta: np.ndarray, tube: np.ndarray, s: np.ndarray
) -> np.ndarray:
    """Positions (M, 3) [mm] of measured markers in the base frame, by eq. (4) (see ``marker_frames``).

    >>> from cannula_cli.core.tubes import Tube, TubeSet
    >>> one = TubeSet((Tube(1.0, 0.0, 5e4, 2e4, 100.0, (50.0,), (0.02,)),))
    >>> p = marker_positions(one, [[10.0]], [[0.0]], [0], [0.0])
    >>> np.round(p, 3).tolist()   # 10 mm straight, then 1 rad of a 50 mm radius arc
    [[22.985, 0.0, 52.074]]
    """
    return marker_frames(tubes, rho, theta, tube, s)[:, :3, 3]


def backbone_shape(
    tubes: TubeSet, links: Links, theta: np.ndarray, rho: np.ndarray, spacing: float = 1.0
) -> Shape:
    """The sampled backbone of one configuration by eq. (4) (``spacing`` in mm)."""
    chi, gamma, _, _ = arc_parameters(tubes, links, theta)
    end_s = tube_end_arc_lengths(tubes, rho)
    total = float(np.max(end_s))
    count = max(2, int(np.ceil(total / spacing)) + 1)
    s = np.unique(np.concatenate([np.linspace(0.0, total, count), links.start, end_s]))
    T = frames_at_arc_length(links, chi, gamma, s)
    T_ends = frames_at_arc_length(links, chi, gamma, end_s)
    T_tip = T[-1].copy()
    T_tip[:3, :3] = material_rotations(T_tip[:3, :3], np.asarray(theta, dtype=float)[-1])
    return Shape(s=s, p=T[:, :3, 3], R=T[:, :3, :3], T_tip=T_tip, ends=T_ends[:, :3, 3], end_s=end_s)


__all__ = [
    "arc_parameters",
    "transform_from_arc",
    "link_frames",
    "frames_at_arc_length",
    "marker_positions",
    "marker_frames",
    "marker_tubes",
    "marker_arc_lengths",
    "Exits",
    "tube_exits",
    "exit_arc_lengths",
    "exits_from_points",
    "radial_play_mm",
    "material_rotations",
    "tube_angles_at",
    "tip_and_ends",
    "backbone_shape",
    "tube_end_arc_lengths",
    "transition_points",
    "Shape",
]
