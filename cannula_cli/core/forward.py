"""Forward kinematics of a path through joint space: links, angles, arcs, pose.

The mechanics models:

``rigid``         torsionless (Sec. IV-B): theta = alpha everywhere; eq. (2)
                  gives the arcs in closed form.
``transmission``  the paper's model: the straight transmissions twist, psi
                  minimises eq. (3) locally, found by continuation along the
                  path (``core.equilibrium``).
``distributed``   every tube twists along its whole length (the Cosserat rod
                  model, ``core.cosserat``); with external loads (gravity, a
                  tip force or moment) any model is solved as a rod, the rigid
                  and transmission models being its torsionally stiff limits.

For the rod model a configuration's ``theta`` is each tube's angle where its
pre-shaped part starts (psi of eq. (3) in the stiff limit), and the link arc
parameters are not defined (the curvature varies along each link): they are NaN.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .energy import coupling_from_links, energy, torsion_energy
from .continuation import Snap
from .equilibrium import follow_paths
from .kinematics import (Exits, Shape, arc_parameters, backbone_shape, exit_arc_lengths, exits_from_points,
                         marker_arc_lengths, tip_and_ends, tube_end_arc_lengths, tube_exits)
from .links import Links, links_from_translations
from .loads import NO_LOADS, Loads
from .parameters import checked_mechanics
from .tubes import TubeSet



@dataclass(frozen=True)
class Configuration:
    """One solved configuration (rho [mm], alpha and theta [rad], pose in mm)."""

    rho: np.ndarray
    alpha: np.ndarray
    theta: np.ndarray
    links: Links
    chi: np.ndarray
    gamma: np.ndarray
    kappa: np.ndarray
    phi: np.ndarray
    T_tip: np.ndarray
    ends: np.ndarray
    energy: float
    torsion_energy: float
    hessian_min_eig: float
    stable: bool
    shape: Shape | None = None  # the rod model's backbone; arc models draw theirs from the links
    shooting: np.ndarray | None = None  # the rod model's shooting unknowns at this configuration


@dataclass(frozen=True)
class ForwardKinematics:
    mechanics: str
    configurations: list[Configuration]
    snaps: list[Snap] = field(default_factory=list)
    tubes: TubeSet | None = None  # the tubes solved, for the arc models' shapes
    loads: Loads = NO_LOADS

    def shape(self, k: int) -> Shape:
        """The backbone of configuration k: the rod model's own, or the arcs of eq. (4) sampled along s."""
        c = self.configurations[k]
        return c.shape if c.shape is not None else backbone_shape(self.tubes, c.links, c.theta, c.rho)

    def exits(self, k: int, tube: np.ndarray, s: np.ndarray) -> Exits:
        """``core.kinematics.Exits`` of markers (``tube`` (M,), ``s`` (M,) as ``marker_frames`` takes them) in
        configuration k: the rod model's own frames, or eq. (4)'s."""
        c = self.configurations[k]
        M = len(tube)
        rho, alpha = np.broadcast_to(c.rho, (M, len(c.rho))), np.broadcast_to(c.alpha, (M, len(c.alpha)))
        if c.shooting is None:
            return tube_exits(self.tubes, rho, np.broadcast_to(c.theta, rho.shape), tube, s, alpha)
        from .cosserat import backbone_frames, rod_problem_for  # the compiled rod model loads only when it is used

        problem = rod_problem_for(self.tubes, c.rho[None], self.mechanics, self.loads)
        n = len(c.rho)
        exit_s = exit_arc_lengths(tube_end_arc_lengths(self.tubes, rho))
        p, R, _ = backbone_frames([(problem, c.alpha[None], c.shooting[None])], np.zeros(M * n, dtype=int),
                                  exit_s.T.ravel(), np.repeat(np.arange(n), M))
        return exits_from_points(self.tubes, exit_s, p, R, marker_arc_lengths(self.tubes, rho, tube, s))


FK_SNAP_RESOLUTION_RAD = 1e-7  # 6e-6 deg


def tube_angles_along_path(tubes: TubeSet, rho_path, alpha_path, mechanics: str = "transmission"):
    """theta at each waypoint (W, n) [rad], min Hessian eigenvalue (W,), stability (W,), snaps."""
    rho_path = np.asarray(rho_path, dtype=float)
    alpha_path = np.asarray(alpha_path, dtype=float)
    if mechanics == "rigid":
        W = rho_path.shape[0]
        return alpha_path.copy(), np.full(W, np.nan), np.ones(W, dtype=bool), []
    if mechanics == "distributed":
        raise ValueError("the distributed model's tube angles vary along each tube; use forward_kinematics or core.cosserat")
    checked_mechanics(mechanics)
    # a single path can afford to place its snaps finely: where it says the robot snaps and where a
    # path that stops just short says it is stable must agree to this resolution
    solution = follow_paths(tubes, rho_path, alpha_path, snap_resolution_rad=FK_SNAP_RESOLUTION_RAD)
    return solution.psi, solution.hessian_min_eig, solution.stable, solution.snaps


def uses_rod_model(mechanics: str, loads: Loads) -> bool:
    """Whether a robot of this mechanics under these loads is solved by the rod model (``Cannula.needs_rod_model``)."""
    return mechanics == "distributed" or loads.any


def forward_kinematics(tubes: TubeSet, rho_path, alpha_path, mechanics: str = "transmission",
                       loads: Loads = NO_LOADS) -> ForwardKinematics:
    """Solve every waypoint of a path, in order (the mechanics is path dependent).

    Parameters
    ----------
    rho_path : array (W, n) [mm]; alpha_path : array (W, n) [rad].
    mechanics : "rigid", "transmission" or "distributed".
    loads : external loads; any load makes this a rod-model solve.
    """
    rho_path = np.atleast_2d(np.asarray(rho_path, dtype=float))
    alpha_path = np.atleast_2d(np.asarray(alpha_path, dtype=float))
    checked_mechanics(mechanics)
    if uses_rod_model(mechanics, loads):
        return _rod_forward_kinematics(tubes, rho_path, alpha_path, mechanics, loads)
    theta, min_eig, stable, snaps = tube_angles_along_path(tubes, rho_path, alpha_path, mechanics)
    configurations = []
    for k in range(rho_path.shape[0]):
        links = links_from_translations(tubes, rho_path[k])
        coupling = coupling_from_links(tubes, links)
        chi, gamma, kappa, phi = arc_parameters(tubes, links, theta[k])
        T_tip, ends = tip_and_ends(tubes, links, theta[k], rho_path[k])
        configurations.append(Configuration(
            rho=rho_path[k], alpha=alpha_path[k], theta=theta[k], links=links,
            chi=chi, gamma=gamma, kappa=kappa, phi=phi, T_tip=T_tip, ends=ends,
            energy=float(energy(theta[k], alpha_path[k], coupling)),
            torsion_energy=float(torsion_energy(theta[k], alpha_path[k], coupling)),
            hessian_min_eig=float(min_eig[k]), stable=bool(stable[k]),
        ))
    return ForwardKinematics(mechanics, configurations, snaps, tubes)


def _rod_forward_kinematics(tubes, rho_path, alpha_path, mechanics, loads) -> ForwardKinematics:
    from .cosserat import follow_rod_path, rod_shape  # the compiled rod model loads only when it is used

    path = follow_rod_path(tubes, rho_path, alpha_path, mechanics, loads, snap_resolution_rad=FK_SNAP_RESOLUTION_RAD)
    configurations = []
    nan = np.full(1, np.nan)
    for k in range(rho_path.shape[0]):
        problem = path.problems[k]
        shape = rod_shape(problem, alpha_path[k], path.x[k])
        links = problem.mesh.links
        arcs = np.full(links.ell.shape, np.nan)
        configurations.append(Configuration(
            rho=rho_path[k], alpha=alpha_path[k], theta=path.psi[k], links=links,
            chi=arcs, gamma=arcs, kappa=arcs, phi=arcs, T_tip=shape.T_tip, ends=shape.ends,
            energy=shape.energy, torsion_energy=float(nan[0]), hessian_min_eig=float(nan[0]),
            stable=bool(path.stable[k]),
            shape=Shape(shape.s, shape.p, shape.R, shape.T_tip, shape.ends, shape.end_s), shooting=path.x[k],
        ))
    return ForwardKinematics(mechanics, configurations, path.snaps, tubes, loads)


COMPILED_TIPS = 256  # from this many configurations on, the compiled loop pays for loading itself


def tip_positions(tubes: TubeSet, rho: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Tip positions (N, 3) [mm] of many configurations with known tube angles: eq. (4) by the compiled loop for
    large batches (``core.compiled_transmission``, held to this numpy path to 1e-9), numpy otherwise."""
    rho, theta = np.asarray(rho, dtype=float), np.asarray(theta, dtype=float)
    if rho.ndim == 2 and len(rho) >= COMPILED_TIPS:
        from .compiled_transmission import pack_tubes, tip_poses

        return tip_poses(pack_tubes(tubes), rho, theta)[:, :3, 3]
    links = links_from_translations(tubes, rho)
    T_tip, _ = tip_and_ends(tubes, links, theta, rho)
    return T_tip[..., :3, 3]


def tip_positions_of_sets(tube_sets, rho: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Tip positions (N, 3) [mm] of N configurations, each with its own tube set (Monte Carlo over tolerances)."""
    from .compiled_transmission import pack_tubes, tip_poses

    return tip_poses(pack_tubes(tube_sets), rho, theta)[:, :3, 3]


def snap_tips(tubes, snap) -> tuple[np.ndarray, np.ndarray]:
    """The tip (3,) [mm] just before and just after a snap: the rod model records its tips, eq. (4) gives the arc
    models'."""
    if snap.tip_before is not None:
        return snap.tip_before, snap.tip_after
    return (tip_positions(tubes, snap.rho[None], snap.psi_before[None])[0],
            tip_positions(tubes, snap.rho[None], snap.psi_after[None])[0])


def snap_tip_jump(tubes, snap) -> float:
    """How far the tip jumps at a snap [mm] (``snap_tips``)."""
    before, after = snap_tips(tubes, snap)
    return float(np.linalg.norm(after - before))
