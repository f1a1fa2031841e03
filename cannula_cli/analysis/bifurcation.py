"""Where a tube set snaps: continuation sweeps, the two-tube closed form, beta fits.

A sweep holds every tube at its home translation except the rotated tube r,
which is translated to give each requested curved overlap with tube a (the
``against`` tube); then r is rotated relative to a from 0 up to ``max_deg``
and back down, following the equilibrium the robot is in (``follow_paths``,
never re-solving from scratch). A snap is the end of the branch the robot is
on (eq. (8)); the map records, per overlap, the relative rotation at which it
snaps going up and coming back down, the energy released and the tip jump.

Overlap: the arc length over which tubes r and a are both pre-curved. The
translation giving an overlap is found on the branch where tube r extends
beyond tube a's curve (as in the paper, Sec. VI-C: shorter overlap = wire
pushed out further).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..core import two_tube
from ..core.differential import margins_and_snaps
from ..core.energy import energy
from ..core.equilibrium import coupling_at, follow_paths
from ..core.forward import snap_tip_jump, tip_positions
from ..core.joints import joint_space_violations
from ..core.links import links_from_translations
from ..core.parameters import two_tube_values
from ..core.tubes import TubeSet

if TYPE_CHECKING:
    from ..core.forward import ForwardKinematics
    from ..specs.design import Design
    from ..specs.paths import JointPath


def curved_overlap(tubes: TubeSet, rho: np.ndarray, r: int, a: int) -> np.ndarray:
    """Arc length over which tubes r and a (0-based) are both pre-curved [mm]; shape (...)."""
    links = links_from_translations(tubes, rho)
    both = (links.k[..., r, :] != 0) & (links.k[..., a, :] != 0) & links.present[..., r, :] & links.present[..., a, :]
    return np.sum(np.where(both, links.ell, 0.0), axis=-1)


def rho_for_overlaps(tubes: TubeSet, home_rho, r: int, a: int, overlaps_mm, rho_max: float) -> list[np.ndarray | None]:
    """Translations (n,) giving each overlap by moving tube r only; None where out of reach.

    The overlap is piecewise linear in rho_r; on the extending branch (past the
    far end of its plateau) it falls as tube r is pushed out.
    """
    home_rho = np.asarray(home_rho, dtype=float)
    grid = np.linspace(0.0, rho_max, 2001)
    rho_grid = np.repeat(home_rho[None], grid.size, axis=0)
    rho_grid[:, r] = grid
    values = curved_overlap(tubes, rho_grid, r, a)
    peak = int(np.flatnonzero(values >= values.max() - 1e-9)[-1])
    x, v = grid[peak:], values[peak:]

    def overlap_at(q):
        rho = home_rho.copy()
        rho[r] = q
        return float(curved_overlap(tubes, rho, r, a))

    out = []
    for overlap in overlaps_mm:
        if not v[-1] - 1e-9 <= overlap <= v[0] + 1e-9:
            out.append(None)
            continue
        hi = int(np.flatnonzero(v <= overlap + 1e-12)[0]) if np.any(v <= overlap + 1e-12) else len(v) - 1
        if hi == 0 and x.size > 1:
            # the full overlap: the far end of the plateau, found by bisection
            lo_q, hi_q = x[0], x[1]
            for _ in range(60):
                mid = 0.5 * (lo_q + hi_q)
                lo_q, hi_q = (mid, hi_q) if overlap_at(mid) >= overlap - 1e-12 else (lo_q, mid)
            solution = lo_q
        elif abs(v[hi] - overlap) < 1e-12:
            solution = x[hi]
        else:
            from scipy.optimize import brentq

            solution = brentq(lambda q: overlap_at(q) - overlap, x[hi - 1], x[hi], xtol=1e-10)
        rho = home_rho.copy()
        rho[r] = solution
        out.append(rho)
    return out


def overlaps_between(tubes: TubeSet, home_rho, r: int, a: int, rho_low: float, rho_high: float, step_mm: float = 1.0) -> list[float]:
    """Curved overlaps reachable by translating tube r over [rho_low, rho_high], every ``step_mm``."""
    home = np.asarray(home_rho, dtype=float)
    rho = np.repeat(home[None], 201, axis=0)
    rho[:, r] = np.linspace(rho_low, rho_high, 201)
    values = curved_overlap(tubes, rho, r, a)
    start, stop = max(np.ceil(values.min()), 1.0), np.floor(values.max())
    if stop < start:
        return []
    return list(np.linspace(start, stop, int(round((stop - start) / step_mm)) + 1))


def design_overlaps(design, tubes: TubeSet, r: int, a: int) -> list[float]:
    """Curved overlaps of tubes r and a that tube r's translation limits reach, in 1 mm steps."""
    limits = design.joints.limits.rho_mm
    low, high = limits[r] if limits else (0.0, design.tubes[r].transmission_mm)
    return overlaps_between(tubes, design.joints.home.rho_mm, r, a, low, high)


def design_snap_map(design, r: int | None = None, a: int = 0, overlaps_mm=None, max_deg: float = 360.0,
                    step_deg: float = 1.0, progress=None, mechanics: str = "transmission") -> "SnapMap":
    """The snap map of a design as ``cannula bifurcation --sweep`` draws it.

    Tube r (default: the innermost) against tube a (default: the outermost),
    over the overlaps its translation limits reach unless ``overlaps_mm`` are
    given (then tube r may translate over its whole transmission).
    """
    tubes = design.robot.tubes
    r = len(design.tubes) - 1 if r is None else r
    limits = design.joints.limits.rho_mm
    if overlaps_mm is None:
        overlaps_mm = design_overlaps(design, tubes, r, a)
        rho_max = limits[r][1] if limits else design.tubes[r].transmission_mm
    else:
        rho_max = design.tubes[r].transmission_mm
    return sweep_snaps(tubes, design.joints.home.rho_mm, np.radians(design.joints.home.alpha_deg), overlaps_mm, r, a,
                       rho_max=rho_max, max_deg=max_deg, step_deg=step_deg, progress=progress, mechanics=mechanics)


@dataclass(frozen=True)
class ClosedForm:
    """The two-tube closed form (Sec. V-A), in core units (1/mm)."""

    b1: float
    b2: float
    beta: float
    critical_overlap_mm: float

    def snap_deg(self, l2_mm):
        return np.degrees(two_tube.snap_relative_angle(l2_mm, self.beta))


def closed_form_for(tubes: TubeSet) -> ClosedForm | None:
    """b1, b2, beta from the design if it is the paper's case: 2 tubes, one curved section each."""
    if tubes.n != 2:
        return None
    curvatures = [[k for k in t.section_curvatures if k != 0] for t in tubes.tubes]
    if any(len(k) != 1 for k in curvatures):
        return None
    b1, b2, _ = two_tube_values(tubes)
    beta = two_tube.beta_from_b(b1, b2)
    return ClosedForm(b1, b2, beta, float(two_tube.critical_overlap(beta)))


@dataclass
class SnapEntry:
    l2_mm: float
    rho_mm: list
    snap_alpha_deg: float  # relative rotation at the snap going up (NaN: none)
    return_alpha_deg: float  # relative rotation at the snap coming back down
    energy_released_mJ: float
    tip_jump_mm: float
    return_energy_released_mJ: float
    return_tip_jump_mm: float


@dataclass
class SnapMap:
    rotate: int  # 0-based
    against: int
    max_deg: float
    step_deg: float
    entries: list[SnapEntry]
    closed_form: ClosedForm | None
    relative_deg: np.ndarray = field(repr=False)  # (W,) relative rotation at each waypoint
    psi: np.ndarray = field(repr=False)  # (W, N, n) along the up-and-down sweep
    tips: np.ndarray = field(repr=False)  # (W, N, 3)
    skipped: list = field(default_factory=list)  # (l2, reason)
    rho: np.ndarray = field(default=None, repr=False)  # (N, n) translation of each swept overlap
    mechanics: str = "transmission"
    tubes: TubeSet | None = field(default=None, repr=False)  # the tubes swept

    @property
    def snapping(self) -> list[SnapEntry]:
        return [e for e in self.entries if not np.isnan(e.snap_alpha_deg)]

    @property
    def numerical_critical_overlap_mm(self) -> float:
        """The shortest swept overlap that snapped (NaN if none did)."""
        snapped = [e.l2_mm for e in self.snapping]
        return min(snapped) if snapped else float("nan")


def sweep_snaps(
    tubes: TubeSet,
    home_rho,
    home_alpha_rad,
    overlaps_mm,
    rotate: int,
    against: int,
    rho_max: float,
    max_deg: float = 360.0,
    step_deg: float = 1.0,
    progress=None,
    mechanics: str = "transmission",
) -> SnapMap:
    """Snap map over curved overlaps by continuation up to ``max_deg`` and back.

    ``mechanics``: "transmission" (eq. 3, all overlaps as one vectorised
    batch) or "distributed" (the rod model, one overlap at a time).
    """
    home_rho = np.asarray(home_rho, dtype=float)
    rhos, kept, skipped = [], [], []
    overlaps_mm = [float(x) for x in overlaps_mm]
    for l2, rho in zip(overlaps_mm, rho_for_overlaps(tubes, home_rho, rotate, against, overlaps_mm, rho_max)):
        if rho is None:
            skipped.append((float(l2), "overlap not reachable by translating the rotated tube"))
            continue
        violations = joint_space_violations(tubes, rho)
        if violations:
            skipped.append((float(l2), f"tube {violations[0][0] + 1}: {violations[0][1]}"))
            continue
        rhos.append(rho)
        kept.append(float(l2))
    steps = int(round(max_deg / step_deg))
    up = np.linspace(0.0, max_deg, steps + 1)
    relative = np.concatenate([up, up[-2::-1]])
    N, W = len(kept), len(relative)
    alpha_start = np.asarray(home_alpha_rad, dtype=float).copy()
    alpha_start[rotate] = alpha_start[against]
    if N == 0:
        return SnapMap(rotate, against, max_deg, step_deg, [], closed_form_for(tubes), relative,
                       np.zeros((W, 0, tubes.n)), np.zeros((W, 0, 3)), skipped, tubes=tubes)
    rho_path = np.broadcast_to(np.array(rhos), (W, N, tubes.n))
    alpha_path = np.broadcast_to(alpha_start, (W, N, tubes.n)).copy()
    alpha_path[:, :, rotate] += np.radians(relative)[:, None]
    if mechanics == "distributed":
        psi, tips, snaps = _rod_sweep(tubes, rho_path, alpha_path, np.radians(step_deg), progress)
    else:
        solution = follow_paths(tubes, rho_path, alpha_path, psi_start=np.broadcast_to(alpha_start, (N, tubes.n)), progress=progress)
        psi, snaps = solution.psi, solution.snaps
        tips = tip_positions(tubes, rho_path.reshape(-1, tubes.n), psi.reshape(-1, tubes.n)).reshape(W, N, 3)
    entries = []
    for p, (l2, rho) in enumerate(zip(kept, rhos)):
        mine = [s for s in snaps if s.path_index == p]
        ups = [s for s in mine if s.segment < steps]
        downs = [s for s in mine if s.segment >= steps]
        entries.append(SnapEntry(
            l2_mm=l2, rho_mm=rho.tolist(),
            snap_alpha_deg=_relative_deg(ups[0], rotate, against) if ups else float("nan"),
            return_alpha_deg=_relative_deg(downs[0], rotate, against) if downs else float("nan"),
            energy_released_mJ=ups[0].energy_released if ups else 0.0,
            tip_jump_mm=snap_tip_jump(tubes, ups[0]) if ups else 0.0,
            return_energy_released_mJ=downs[0].energy_released if downs else 0.0,
            return_tip_jump_mm=snap_tip_jump(tubes, downs[0]) if downs else 0.0,
        ))
    return SnapMap(rotate, against, max_deg, step_deg, entries, closed_form_for(tubes), relative, psi, tips,
                   skipped, np.array(rhos), mechanics, tubes)


def _rod_sweep(tubes, rho_path, alpha_path, step_rad, progress):
    """The distributed model's sweep: each overlap's path followed by the rod model."""
    from ..core.cosserat import follow_rod_path, integrate

    W, N, n = rho_path.shape
    psi, tips, snaps = np.empty((W, N, n)), np.empty((W, N, 3)), []
    for p in range(N):
        path = follow_rod_path(tubes, rho_path[:, p], alpha_path[:, p], "distributed", max_step_rad=step_rad)
        psi[:, p] = path.psi
        problem = path.problems[0]
        end, _ = integrate(problem.mesh, problem.start_state(alpha_path[:, p], path.x[:, None, :]))
        tips[:, p] = end.p[:, 0]
        snaps += [dataclasses.replace(s, path_index=p) for s in path.snaps]
        if progress is not None:
            progress((p + 1) / N)
    return psi, tips, snaps


def _relative_deg(snap, rotate, against) -> float:
    return float(np.degrees(snap.alpha[rotate] - snap.alpha[against]))


@dataclass(frozen=True)
class BetaFit:
    """Least-squares fit of beta to observed snap angles (the paper's nlinfit, Sec. VI-C)."""

    beta_per_m: float
    ci95_per_m: float
    residuals_deg: np.ndarray
    l2_mm: np.ndarray
    observed_deg: np.ndarray
    critical_overlap_mm: float
    rms_deg: float


def fit_beta(l2_mm, alpha2_snap_deg, alpha1_deg=None, beta0_per_m: float = -40.0) -> BetaFit:
    """Fit beta in the corrected eq. (11): alpha2 - alpha1 = sqrt((l2 beta)^2 - 1) + arccos(1/(l2 beta)).

    The 95 % interval is Student's t times the standard error from the
    Jacobian at the optimum, as nlinfit/nlparci compute it.
    """
    from scipy.optimize import least_squares
    from scipy.stats import t as student_t

    l2 = np.asarray(l2_mm, dtype=float)
    observed = np.asarray(alpha2_snap_deg, dtype=float)
    offset = np.zeros_like(l2) if alpha1_deg is None else np.asarray(alpha1_deg, dtype=float)
    target = np.radians(observed - offset)

    def residual(x):
        beta = x[0] * 1e-3
        # outside the closed form's domain the prediction is the 180 deg limit
        predicted = np.where(np.abs(l2 * beta) >= 1, two_tube.snap_relative_angle(np.maximum(l2, 1e-9), beta), np.pi)
        return predicted - target

    # start where every point has a snap, so the residual is smooth
    start = min(beta0_per_m, -1000.0 / l2.min() * 1.01)
    fit = least_squares(residual, [start], bounds=([-1e4], [-1000.0 / l2.max()]))
    dof = max(len(l2) - 1, 1)
    sigma2 = float(np.sum(fit.fun**2)) / dof
    se = np.sqrt(sigma2 / float(np.sum(fit.jac**2)))
    beta = float(fit.x[0])
    return BetaFit(
        beta_per_m=beta,
        ci95_per_m=float(student_t.ppf(0.975, dof) * se),
        residuals_deg=np.degrees(fit.fun),
        l2_mm=l2,
        observed_deg=observed,
        critical_overlap_mm=float(two_tube.critical_overlap(beta * 1e-3)),
        rms_deg=float(np.degrees(np.sqrt(np.mean(fit.fun**2)))),
    )


def critical_points(tubes: TubeSet, rho, alpha, starts: int = 12) -> list[tuple[np.ndarray, int]]:
    """Critical points of eq. (3) near the robot's angles: (psi, number of negative Hessian eigenvalues).

    Newton from a grid of starts about psi = alpha; used to mark saddles on
    energy landscapes (Fig. 5, Fig. 6).
    """
    from ..core.energy import energy_gradient_and_hessian
    from ..core.equilibrium import coupling_at, newton_equilibria

    coupling = coupling_at(tubes, np.asarray(rho, dtype=float))
    offsets = np.linspace(-np.pi, np.pi, starts, endpoint=False)
    grids = np.meshgrid(*([offsets] * tubes.n), indexing="ij")
    guesses = np.asarray(alpha)[None, :] + np.stack([g.ravel() for g in grids], axis=-1)
    psi, ok = newton_equilibria(guesses, np.broadcast_to(alpha, guesses.shape), coupling)
    _, H = energy_gradient_and_hessian(psi, np.broadcast_to(alpha, psi.shape), coupling)
    negatives = np.sum(np.linalg.eigvalsh(H) < 0, axis=-1)
    found: list[tuple[np.ndarray, int]] = []
    for p, good, neg in zip(psi, ok, negatives):
        if good and not any(np.max(np.abs(p - q)) < 1e-6 for q, _ in found):
            found.append((p, int(neg)))
    return found


@dataclass(frozen=True)
class Landscape:
    """Eq. (3)'s energy U [mJ] over a grid of two tube angles (Fig. 5), with the robot and the critical points."""

    relative_deg: float  # the input relative rotation drawn
    psi_against: np.ndarray  # (A,) [rad]
    psi_rotate: np.ndarray  # (R,) [rad]
    energy_mJ: np.ndarray  # (R, A)
    robot_psi: np.ndarray  # (n,) where the continuation put the robot
    saddles: list[np.ndarray]
    other_minima: list[np.ndarray]


def landscape_index(snap_map: SnapMap) -> int:
    """The overlap shown in landscapes and loops: the longest that snaps (else the longest)."""
    snapping = [i for i, e in enumerate(snap_map.entries) if not np.isnan(e.snap_alpha_deg)]
    candidates = snapping or list(range(len(snap_map.entries)))
    return max(candidates, key=lambda i: snap_map.entries[i].l2_mm)


def energy_landscape(snap_map: SnapMap, relative_deg: float) -> Landscape:
    """The landscape at the swept waypoint nearest ``relative_deg`` on the way up, at ``landscape_index``'s overlap.

    The other tubes stay at the robot's angles; tube ``against`` at alpha 0 and
    tube ``rotate`` at the relative rotation, as in the sweep.
    """
    tubes = snap_map.tubes
    p = landscape_index(snap_map)
    rho = np.array(snap_map.entries[p].rho_mm)
    r, a = snap_map.rotate, snap_map.against
    steps = int(round(snap_map.max_deg / snap_map.step_deg))
    k = int(np.argmin(np.abs(snap_map.relative_deg[: steps + 1] - relative_deg)))
    psi_eq = snap_map.psi[k, p]
    alpha = np.zeros(tubes.n)
    alpha[r] = np.radians(snap_map.relative_deg[k])
    ga = np.linspace(psi_eq[a] - np.pi, psi_eq[a] + np.pi, 121)
    gr = np.linspace(psi_eq[r] - 1.5 * np.pi, psi_eq[r] + 1.5 * np.pi, 161)
    A, R = np.meshgrid(ga, gr, indexing="xy")
    grid = np.broadcast_to(psi_eq, A.shape + (tubes.n,)).copy()
    grid[..., a], grid[..., r] = A, R
    U = energy(grid, alpha, coupling_at(tubes, rho))
    saddles, minima = [], []
    for q, negatives in critical_points(tubes, rho, alpha):
        if not (ga[0] <= q[a] <= ga[-1] and gr[0] <= q[r] <= gr[-1]):
            continue
        if negatives == 1:
            saddles.append(q)
        elif negatives == 0 and np.max(np.abs(q - psi_eq)) > 1e-4:
            minima.append(q)
    return Landscape(float(snap_map.relative_deg[k]), ga, gr, U, psi_eq, saddles, minima)


SWEEP_STEP_DEG = 5.0  # the turn through a snap, waypoint by waypoint (the snap itself placed by the continuation)


@dataclass
class SnapSweep:
    """One tube turned against another through its snap at one overlap (the overlap of the snap map that releases
    the most energy): from home to that overlap, then a full turn, with each waypoint's snap margin."""

    rotate: int  # 0-based
    against: int
    l2_mm: float
    path: JointPath  # commanded joint values
    fk: ForwardKinematics
    margin_deg: np.ndarray  # (W,) the smallest rotation of one tube, the others held, before its branch ends (inf: none)
    snaps: list[dict]  # after_waypoint, fraction (of that segment), alpha_deg (commanded), energy_released_mJ, tip_jump_mm


def snap_sweep(design: Design, snap_map: SnapMap, step_deg: float = SWEEP_STEP_DEG) -> SnapSweep | None:
    """The turn of ``snap_map``'s rotated tube through a snap (``SnapSweep``), under the snap map's mechanics; None
    where no swept overlap snaps."""
    from ..specs.paths import JointPath

    snapping = [e for e in snap_map.entries if np.isfinite(e.snap_alpha_deg)]
    if not snapping:
        return None
    entry = max(snapping, key=lambda e: e.energy_released_mJ)
    home = design.joints.home
    start = np.array(home.alpha_deg, dtype=float)
    start[snap_map.rotate] = start[snap_map.against]
    turn = np.arange(0.0, snap_map.max_deg + 1e-9, step_deg)
    alpha = np.vstack([home.alpha_deg, np.repeat(start[None], len(turn), axis=0)])
    alpha[1:, snap_map.rotate] += turn
    rho = np.vstack([home.rho_mm, np.repeat(np.array(entry.rho_mm, dtype=float)[None], len(turn), axis=0)])
    path = JointPath(["home"] + [f"{t:g} deg" for t in turn], rho, alpha)
    fk = design.robot.forward_kinematics(path.rho_mm, path.alpha_rad, snap_map.mechanics)
    margin, snaps = margins_and_snaps(fk)
    return SnapSweep(snap_map.rotate, snap_map.against, entry.l2_mm, path, fk, margin, snaps)
