"""The workspace: tip positions over the joint limits, each reached from home.

Samples are drawn uniformly (seeded) inside the joint limits, unreachable
translations are rejected (``core.joints``), and each sample is reached from
the home configuration along a straight line in joint space, as ``cannula fk``
reaches a target, so the transmission model's tube angles are those of the
branch the robot is on, snaps included.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.differential import fold_distances
from ..core.forward import tip_positions, tube_angles_along_path
from ..core.joints import joint_space_violations
from ..specs.design import Design


@dataclass(frozen=True)
class Workspace:
    rho_mm: np.ndarray  # (N, n)
    alpha_deg: np.ndarray  # (N, n)
    tip_mm: np.ndarray  # (N, 3), base frame
    snapped: np.ndarray  # (N,) a snap happened on the way from home
    rejected: int  # samples outside the reachable joint space
    margin_deg: np.ndarray | None = None  # (N,) snap margin of each sample (inf: no fold within a turn)

    @property
    def extent_mm(self) -> dict[str, tuple[float, float]]:
        return {axis: (float(self.tip_mm[:, k].min()), float(self.tip_mm[:, k].max())) for k, axis in enumerate("xyz")}


def joint_bounds(design: Design) -> tuple[np.ndarray, np.ndarray]:
    """(rho bounds (n, 2) [mm], alpha bounds (n, 2) [deg]); without limits, 0..L and a full turn."""
    limits = design.joints.limits
    rho = np.array(limits.rho_mm if limits.rho_mm else [(0.0, t.transmission_mm) for t in design.tubes], dtype=float)
    alpha = np.array(limits.alpha_deg if limits.alpha_deg else [(-180.0, 180.0)] * len(design.tubes), dtype=float)
    return rho, alpha


def sample_workspace(design: Design, count: int, mechanics: str, seed: int = 0, executor=None) -> Workspace:
    """Tip positions of ``count`` uniformly drawn joint values (reachable ones kept), each reached from home,
    with its snap and its margin. With an ``executor`` (``analysis.distribute``) the samples are split into
    chunks mapped over it (the same numbers)."""
    from .distribute import chunks_of, run_map

    tubes = design.robot.tubes
    rho_bounds, alpha_bounds = joint_bounds(design)
    rng = np.random.default_rng(seed)
    n = len(design.tubes)
    rho = rng.uniform(rho_bounds[:, 0], rho_bounds[:, 1], (count, n))
    alpha = rng.uniform(alpha_bounds[:, 0], alpha_bounds[:, 1], (count, n))
    reachable = np.array([not joint_space_violations(tubes, r) for r in rho], dtype=bool)
    rho, alpha = rho[reachable], alpha[reachable]
    parts = chunks_of(len(rho), executor, per_chunk=1024)
    k = len(parts)
    results = run_map(_workspace_chunk, [[design] * k, [rho[part] for part in parts], [alpha[part] for part in parts],
                                         [mechanics] * k], executor if k > 1 else None)
    tips = np.concatenate([r[0] for r in results]) if results else np.zeros((0, 3))
    snapped = np.concatenate([r[1] for r in results]) if results else np.zeros(0, dtype=bool)
    margin = np.concatenate([r[2] for r in results]) if results else np.zeros(0)
    return Workspace(rho, alpha, tips, snapped, int(count - reachable.sum()), margin)


def _workspace_chunk(design: Design, rho: np.ndarray, alpha_deg: np.ndarray, mechanics: str):
    """Tips (S, 3), whether each snapped on its way from home, and its snap margin [deg], of joint values (S, n)."""
    visit = visits_from_home(design, rho, alpha_deg, mechanics)
    return tip_positions(design.robot.tubes, visit.rho_mm, visit.theta), visit.snapped, visit.margin_deg


def followed_paths(design: Design, rho_mm: np.ndarray, alpha_deg: np.ndarray, mechanics: str):
    """S paths of commanded joint values (K waypoints, S paths, n) [mm, deg], each followed along straight
    segments (eq. 3 or the rigid model): the joints as the robot has them (with its calibrated offsets) and its
    tube angles (K, S, n) [mm, rad], and whether each path snapped (S,)."""
    rho_path, alpha_path = design.robot.joints(np.asarray(rho_mm, dtype=float), np.radians(alpha_deg))
    theta, _, _, snaps = tube_angles_along_path(design.robot.tubes, rho_path, alpha_path, mechanics)
    snapped = np.zeros(rho_path.shape[1], dtype=bool)
    snapped[[s.path_index for s in snaps]] = True
    return rho_path, alpha_path, theta, snapped


@dataclass(frozen=True)
class Visits:
    """Configurations reached from home: the joints as the robot has them (S, n) [mm, rad], the tube angles there,
    whether the path snapped, and the snap margin [deg] (inf: rigid, or no fold within a turn)."""

    rho_mm: np.ndarray
    alpha_rad: np.ndarray
    theta: np.ndarray
    snapped: np.ndarray
    margin_deg: np.ndarray


def visits_from_home(design: Design, rho: np.ndarray, alpha_deg: np.ndarray, mechanics: str,
                     back_home: bool = False) -> Visits:
    """Each of the commanded joint values (S, n) [mm, deg] reached along a straight path from home (eq. 3 or the
    rigid model), and with ``back_home`` left for home again: a snap on either way counts."""
    home_rho = np.broadcast_to(np.array(design.joints.home.rho_mm, dtype=float), rho.shape)
    home_alpha = np.broadcast_to(np.array(design.joints.home.alpha_deg, dtype=float), rho.shape)
    waypoints_rho, waypoints_alpha = [home_rho, rho], [home_alpha, alpha_deg]
    if back_home:
        waypoints_rho, waypoints_alpha = waypoints_rho + [home_rho], waypoints_alpha + [home_alpha]
    rho_path, alpha_path, theta, snapped = followed_paths(design, np.stack(waypoints_rho), np.stack(waypoints_alpha),
                                                          mechanics)
    if mechanics == "rigid" or len(rho) == 0:
        margin = np.full(len(rho), np.inf)
    else:
        margin = np.degrees(np.min(fold_distances(design.robot.tubes, rho_path[1], alpha_path[1], theta[1]), axis=(1, 2)))
    return Visits(rho_path[1], alpha_path[1], theta[1], snapped, margin)
