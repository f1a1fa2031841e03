"""Tolerance propagation (Sec. VI-B): eqs. (12)-(13), Monte Carlo, sensitivities.

Quantities: every design value that carries a tolerance (Young's modulus and
Poisson's ratio of each tube, od, id, transmission length L, and each
section's length and curvature). Each tube's material values are independent
quantities, as in the paper's propagation (E1 and E2 vary separately).

Convention (the paper's footnote 1): a stated range is +-1 sigma about its
middle, the middle being the nominal value ("equally-scaled variances"). The
alternative ``distribution="uniform"`` reads the range as a uniform
distribution, sigma = half-range / sqrt(3).

Parameters, for two tubes (eq. 12 and Sec. VI-E): b1 [1/m], b2, beta =
-b1 (b2 + 1) [1/m] and B = E1 I1 / (E2 I2). For n tubes, the generalisation:
each tube's transmission stiffness c_i = G_i J_i / L_i [N mm/rad], and for each
adjacent pair (i, i+1) the two-tube parameters of that pair taken alone
(b1, b2, beta from their first curved sections, B = E_i I_i / (E_{i+1} I_{i+1})).

Predictions (two tubes, single-section tubes): the critical overlap -1/beta
[mm] and the snap angle at full overlap (the corrected eq. (11) at the design's
``full_overlap`` configuration, else its home) [deg]. The tip spread at the
design's configurations is propagated by Monte Carlo through the forward
kinematics (``tip_spread``).

First-order ranges are nominal +- sigma; Monte Carlo ranges are the 15.9th and
84.1st percentiles, the same +-1 sigma band for a normal distribution.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..core import two_tube
from ..core.parameters import first_curved_section
from ..core.tubes import Tube, TubeSet, shear_modulus_from_poisson
from ..specs.design import Design, tolerance_interval


@dataclass(frozen=True)
class Quantity:
    name: str  # e.g. "tube 1 (tube) E_GPa"
    key: tuple  # (tube index, field, section index or None)
    nominal: float
    low: float
    high: float
    unit: str

    def sigma(self, distribution: str = "paper") -> float:
        half = 0.5 * (self.high - self.low)
        return half / np.sqrt(3.0) if distribution == "uniform" else half


@dataclass
class Quantities:
    design: Design
    items: list[Quantity]
    full_overlap_rho: np.ndarray

    @property
    def nominal(self) -> np.ndarray:
        return np.array([q.nominal for q in self.items])


def quantities_from_design(design: Design) -> Quantities | None:
    """Every toleranced quantity of the design (None if nothing carries a tolerance)."""
    items = []
    for i, tube in enumerate(design.tubes):
        label = f"tube {i + 1} ({tube.name})"
        mat = tube.material
        shear = ("G_GPa", mat.G_GPa, mat.tolerance.G_GPa, "GPa") if mat.G_GPa is not None else (
            "poisson", mat.nu, mat.tolerance.poisson, "-")
        for name, nominal, tol, unit in (
            ("E_GPa", mat.E_GPa, mat.tolerance.E_GPa, "GPa"),
            shear,
            ("od_mm", tube.od_mm, tube.tolerance.od_mm, "mm"),
            ("id_mm", tube.id_mm, tube.tolerance.id_mm, "mm"),
            ("transmission_mm", tube.transmission_mm, tube.tolerance.transmission_mm, "mm"),
        ):
            if tol is not None:
                low, high = tolerance_interval(tol, nominal)
                items.append(Quantity(f"{label} {name}", (i, name, None), nominal, low, high, unit))
        for q, section in enumerate(tube.sections):
            for name, nominal, tol, unit in (
                ("length_mm", section.length_mm, section.tolerance.length_mm, "mm"),
                ("curvature_per_mm", section.curvature_per_mm, section.tolerance.curvature_per_mm, "1/mm"),
            ):
                if tol is not None:
                    low, high = tolerance_interval(tol, nominal)
                    items.append(Quantity(f"{label} section {q + 1} {name}", (i, name, q), nominal, low, high, unit))
    if not items:
        return None
    configs = design.joints.configurations
    rho = (configs["full_overlap"] if "full_overlap" in configs else design.joints.home).rho_mm
    return Quantities(design, items, np.array(rho, dtype=float))


# a toleranced quantity's field -> the Tube attribute it sets and the factor to core units (GPa -> MPa)
_TUBE_FIELDS = {"E_GPa": ("E", 1e3), "G_GPa": ("G", 1e3), "od_mm": ("od", 1.0), "id_mm": ("id", 1.0),
                "transmission_mm": ("L", 1.0), "length_mm": ("section_lengths", 1.0),
                "curvature_per_mm": ("section_curvatures", 1.0)}


def sampled_tubes(quantities: Quantities, x: np.ndarray) -> list[Tube]:
    """The design's nominal tubes with the quantity values x (..., Q): each toleranced field an array over the
    samples (complex x too), in core units; everything not toleranced kept."""
    design = quantities.design
    fields = []
    for spec, nominal in zip(design.tubes, design.robot.nominal.tubes):
        fields.append({"E": nominal.E, "G": nominal.G, "od": nominal.od, "id": nominal.id, "L": nominal.L,
                       "section_lengths": list(nominal.section_lengths),
                       "section_curvatures": list(nominal.section_curvatures), "poisson": spec.material.nu})
    for k, q in enumerate(quantities.items):
        i, name, section = q.key
        if name == "poisson":
            fields[i]["poisson"] = x[..., k]
            continue
        attribute, factor = _TUBE_FIELDS[name]
        if section is None:
            fields[i][attribute] = factor * x[..., k]
        else:
            fields[i][attribute][section] = factor * x[..., k]
    tubes = []
    for spec, nominal, f in zip(design.tubes, design.robot.nominal.tubes, fields):
        poisson = f.pop("poisson")
        if spec.material.G_GPa is None:  # a material given by Poisson's ratio: G follows E
            f["G"] = shear_modulus_from_poisson(f["E"], poisson)
        tubes.append(replace(nominal, **{**f, "section_lengths": tuple(f["section_lengths"]),
                                         "section_curvatures": tuple(f["section_curvatures"])}))
    return tubes


def sampled_tube_set(quantities: Quantities, x: np.ndarray) -> TubeSet:
    """The design's nominal tubes with one sample's values x (Q,), as floats."""
    tubes = []
    for t in sampled_tubes(quantities, x):
        tubes.append(replace(t, od=float(t.od), id=float(t.id), E=float(t.E), G=float(t.G), L=float(t.L),
                             section_lengths=tuple(float(v) for v in t.section_lengths),
                             section_curvatures=tuple(float(v) for v in t.section_curvatures)))
    return TubeSet(tuple(tubes))


def _curvature_of_first_curved(tube: Tube, nominal: Tube):
    """The sampled curvature of the section that is the nominal tube's first curved one (0 if it is straight)."""
    q = first_curved_section(nominal)
    return tube.section_curvatures[0] * 0 if q is None else tube.section_curvatures[q]


def parameters_from_quantities(quantities: Quantities, x: np.ndarray) -> dict[str, np.ndarray]:
    """Model parameters and predictions from quantity values x (..., Q); works for complex x."""
    design = quantities.design
    tubes = sampled_tubes(quantities, x)
    nominal = design.robot.nominal.tubes
    out: dict[str, np.ndarray] = {}
    n = len(tubes)
    for i, t in enumerate(tubes):
        out[f"c{i + 1}_Nmm_per_rad"] = t.c
    for i in range(n - 1):
        t1, t2 = tubes[i], tubes[i + 1]
        k1 = _curvature_of_first_curved(t1, nominal[i])
        k2 = _curvature_of_first_curved(t2, nominal[i + 1])
        b1, b2 = two_tube.b_from_physical(t1.E, t2.E, t1.I, t2.I, t1.L, t2.L, k1, k2, t1.poisson, t2.poisson)
        suffix = "" if n == 2 else f"_{i + 1}{i + 2}"
        out[f"b1{suffix}_per_m"] = 1000 * b1
        out[f"b2{suffix}"] = b2
        out[f"beta{suffix}_per_m"] = 1000 * two_tube.beta_from_b(b1, b2)
        out[f"B{suffix}"] = two_tube.bending_stiffness_ratio(t1.K, t2.K)
    single_section = n == 2 and all(len(t.sections) == 1 for t in design.tubes)
    if single_section:
        with np.errstate(divide="ignore", invalid="ignore"):  # beta = 0 (a straight tube): no snap, inf or NaN
            beta = out["beta_per_m"] * 1e-3
            out["critical_overlap_mm"] = two_tube.critical_overlap(beta)
            rho1, rho2 = quantities.full_overlap_rho
            end1 = rho1 + tubes[0].section_lengths[0]
            end2 = rho2 + tubes[1].section_lengths[0]
            # the overlap of the curves; min/max chosen on real parts so complex steps pass through
            l2 = np.where(np.real(end1) < np.real(end2), end1, end2) - max(rho1, rho2)
            out["snap_full_overlap_deg"] = (180.0 / np.pi) * two_tube.snap_relative_angle(l2, beta)
    return out


TIED_SHARE = 1e-9  # relative: variance shares this close are one share


@dataclass(frozen=True)
class ParameterRange:
    name: str
    nominal: float
    sigma: float
    low: float
    high: float
    mc_low: float = float("nan")
    mc_high: float = float("nan")
    mc_mean: float = float("nan")


@dataclass
class Propagation:
    quantities: Quantities
    distribution: str
    ranges: list[ParameterRange]
    jacobian: np.ndarray  # (P, Q)
    contributions: dict[str, dict[str, float]]  # parameter -> quantity -> share of variance
    samples: dict[str, np.ndarray] = field(default_factory=dict)

    def parameter(self, name: str) -> ParameterRange:
        return next(r for r in self.ranges if r.name == name)

    def dominant(self, name: str) -> tuple[str, float]:
        """The quantity with the largest share of a parameter's variance, in words, and that share. Quantities
        whose shares are equal to rounding (symmetric ones, such as the two tubes' curvatures in beta) are named
        together, in the design's order ("A and B", each with that share)."""
        shares = self.contributions[name]
        largest = max(shares.values())
        tied = [q for q, share in shares.items() if share >= largest * (1.0 - TIED_SHARE)]
        return " and ".join(tied), shares[tied[0]]

    def dominant_words(self, name: str, digits: int = 0) -> str:
        """``dominant`` as the reports write it: "A (34 %)", or "A and B (34 % each)"."""
        top, share = self.dominant(name)
        return f"{top} ({100 * share:.{digits}f} %{' each' if ' and ' in top else ''})"


def jacobian(quantities: Quantities, x0: np.ndarray | None = None, step: float = 1e-30) -> tuple[list[str], np.ndarray, dict]:
    """d parameter / d quantity by complex-step differentiation: exact to rounding, no step to tune."""
    x0 = quantities.nominal if x0 is None else x0
    Q = x0.size
    perturbed = np.tile(x0.astype(complex), (Q, 1)) + 1j * step * np.eye(Q)
    values = parameters_from_quantities(quantities, perturbed)
    names = list(values)
    J = np.array([np.imag(values[name]) / step for name in names])
    nominal = {name: float(np.real(parameters_from_quantities(quantities, x0.astype(complex))[name])) for name in names}
    return names, J, nominal


def propagate_linear(quantities: Quantities, distribution: str = "paper") -> Propagation:
    """First-order propagation, eq. (13): Omega_b = J Omega J^T with Omega = diag(sigma^2)."""
    names, J, nominal = jacobian(quantities)
    sigma = np.array([q.sigma(distribution) for q in quantities.items])
    omega = np.diag(sigma**2)
    covariance = J @ omega @ J.T
    ranges, contributions = [], {}
    for p, name in enumerate(names):
        s = float(np.sqrt(covariance[p, p]))
        ranges.append(ParameterRange(name, nominal[name], s, nominal[name] - s, nominal[name] + s))
        shares = (J[p] * sigma) ** 2
        total = shares.sum()
        contributions[name] = {q.name: float(v / total) if total > 0 else 0.0 for q, v in zip(quantities.items, shares)}
    return Propagation(quantities, distribution, ranges, J, contributions)


def draw_samples(quantities: Quantities, count: int, seed: int, distribution: str = "paper") -> np.ndarray:
    rng = np.random.default_rng(seed)
    nominal = quantities.nominal
    if distribution == "uniform":
        low = np.array([q.low for q in quantities.items])
        high = np.array([q.high for q in quantities.items])
        return rng.uniform(low, high, (count, nominal.size))
    sigma = np.array([q.sigma(distribution) for q in quantities.items])
    return nominal + sigma * rng.standard_normal((count, nominal.size))


def propagate_monte_carlo(linear: Propagation, count: int, seed: int = 0) -> Propagation:
    """Monte Carlo beside the linear result: the same band (15.9th-84.1st percentiles)."""
    x = draw_samples(linear.quantities, count, seed, linear.distribution)
    with np.errstate(invalid="ignore"):  # samples with no snap give NaN predictions; counted below
        values = parameters_from_quantities(linear.quantities, x)
    ranges = []
    for r in linear.ranges:
        v = np.real(values[r.name])
        v = v[np.isfinite(v)]
        lo, hi = np.percentile(v, [15.865, 84.135]) if v.size else (np.nan, np.nan)
        ranges.append(replace(r, mc_low=float(lo), mc_high=float(hi), mc_mean=float(np.mean(v)) if v.size else np.nan))
    return Propagation(linear.quantities, linear.distribution, ranges, linear.jacobian, linear.contributions,
                       {k: np.real(v) for k, v in values.items()})


def tip_spread(quantities: Quantities, count: int, seed: int, distribution: str = "paper", mechanics: str = "transmission",
               progress=None, executor=None):
    """Tip position spread [mm] at each named configuration by Monte Carlo through the forward kinematics.

    Each sample is the design's robot with sampled nominal tubes: its
    calibration, loads, joint offsets, densities and curved-section torsion
    stay as the design has them. Returns {configuration: (nominal tip (3,),
    samples (count, 3), dropped)}. Samples that cannot exist (``physical``) or
    whose geometry leaves the reachable joint space are dropped and counted. ``progress`` takes the
    fraction of samples done. With an ``executor`` (``analysis.distribute``) the samples are split into chunks
    mapped over it (the same numbers).
    """
    from .distribute import chunks_of, run_map

    x = draw_samples(quantities, count, seed, distribution)
    parts = chunks_of(len(x), executor)
    k = len(parts)
    results = run_map(_spread_of_samples, [[quantities] * k, [x[part] for part in parts], [mechanics] * k,
                                           [progress if k == 1 else None] * k], executor if k > 1 else None)
    first = results[0]
    return {name: (first[name][0], np.concatenate([r[name][1] for r in results]).reshape(-1, 3),
                   sum(r[name][2] for r in results)) for name in first}


def _spread_of_samples(quantities: Quantities, x: np.ndarray, mechanics: str, progress=None) -> dict:
    """``tip_spread`` of the samples x (S, Q)."""
    from ..core.joints import joint_space_violations

    design = quantities.design
    configs = {"home": design.joints.home, **design.joints.configurations}
    configs = {name: c for k, (name, c) in enumerate(configs.items()) if c not in list(configs.values())[:k]}
    home = design.joints.home
    rho_path = {name: np.array([home.rho_mm, c.rho_mm]) for name, c in configs.items()}
    alpha_path = {name: np.radians([home.alpha_deg, c.alpha_deg]) for name, c in configs.items()}
    robot = design.robot
    out = {}
    for name in configs:
        fk = robot.forward_kinematics(rho_path[name], alpha_path[name], mechanics)
        out[name] = [fk.configurations[-1].T_tip[:3, 3], [], 0]
    made = [robot.with_nominal(sampled_tube_set(quantities, sample)) for sample in x]
    if x.shape[0] and not robot.with_mechanics(mechanics).needs_rod_model:
        # eq. (3) or the rigid model: every sample's path in one batch, each with its own tubes
        from ..core.equilibrium import follow_paths
        from ..core.forward import tip_positions_of_sets

        for q, name in enumerate(configs):
            if progress is not None:
                progress(q / len(configs))
            rho, alpha = robot.joints(rho_path[name], alpha_path[name])  # offsets do not depend on the tubes
            keep = [j for j, m in enumerate(made)
                    if physical(m.tubes) and not any(joint_space_violations(m.tubes, r) for r in rho)]
            out[name][2] = len(made) - len(keep)
            if not keep:
                continue
            sets = [made[j].tubes for j in keep]
            rho_paths = np.repeat(rho[:, None, :], len(keep), axis=1)
            alpha_paths = np.repeat(alpha[:, None, :], len(keep), axis=1)
            theta = alpha_paths[-1] if mechanics == "rigid" else follow_paths(sets, rho_paths, alpha_paths).psi[-1]
            out[name][1] = list(tip_positions_of_sets(sets, rho_paths[-1], theta))
    else:
        for done, sample_robot in enumerate(made):
            if progress is not None:
                progress(done / len(made))
            for name in configs:
                if not physical(sample_robot.tubes) or any(
                        joint_space_violations(sample_robot.tubes, rho) for rho in sample_robot.joints(rho_path[name], alpha_path[name])[0]):
                    out[name][2] += 1
                    continue
                fk = sample_robot.forward_kinematics(rho_path[name], alpha_path[name], mechanics)
                out[name][1].append(fk.configurations[-1].T_tip[:3, 3])
    return {name: (nominal, np.array(tips).reshape(-1, 3), dropped) for name, (nominal, tips, dropped) in out.items()}


def physical(tubes) -> bool:
    """Whether a sampled tube set can exist: positive moduli, lengths and wall (a normal reading of a wide range,
    such as E 41-75 GPa, reaches zero in its tails; such a sample is dropped, not solved)."""
    return all(t.E > 0 and t.G > 0 and t.L > 0 and t.od > t.id >= 0 and all(length > 0 for length in t.section_lengths)
               for t in tubes.tubes)


@dataclass(frozen=True)
class SnapYield:
    """The share of manufactured tube sets (tolerance samples) that do not snap within the joint limits."""

    samples: int
    snap_free: int
    dropped: int  # samples that cannot exist (``physical``) or cannot reach a screened configuration
    low: float  # 95 % Wilson interval of the share
    high: float
    nominal_snap_free: bool
    screened: list[dict]  # per tube pair: rotated, against, rho_mm, reach_deg

    @property
    def share(self) -> float:
        kept = self.samples - self.dropped
        return self.snap_free / kept if kept else float("nan")


def wilson_interval(successes: int, trials: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a binomial share (95 % by default)."""
    if trials == 0:
        return float("nan"), float("nan")
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * np.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    return float(centre - half), float(centre + half)


def snap_yield(quantities: Quantities, count: int, seed: int, distribution: str = "paper",
               step_deg: float = 2.0, executor=None) -> SnapYield:
    """Monte Carlo over the tolerances: does each manufactured tube set snap within the joint limits?

    For each tube pair (r against a, as ``check``'s snap rule), tube r is rotated from the aligned state as far
    as the alpha limits allow (a full turn without limits) at the translations that give the largest curved
    overlap the rho limits reach (the worst case for one-section tubes, where the snap angle falls as the
    overlap grows, eq. 11). Transmission model, every sample's path in one batch with its own tubes; with an
    ``executor`` (``analysis.distribute``) the samples are split into chunks mapped over it (the same numbers).
    """
    from .distribute import chunks_of, run_map

    design = quantities.design
    screened = snap_screen(design)
    x = draw_samples(quantities, count, seed, distribution)
    sets = [design.robot.with_nominal(sampled_tube_set(quantities, sample)).tubes for sample in x]
    parts = chunks_of(len(sets), executor)
    k = len(parts)
    results = run_map(samples_that_snap_screened, [[design] * k, [sets[part] for part in parts], [screened] * k, [step_deg] * k],
                      executor if k > 1 else None)
    snapped = np.concatenate([r[0] for r in results]) if results else np.zeros(0, dtype=bool)
    dropped = np.concatenate([r[1] for r in results]) if results else np.zeros(0, dtype=bool)
    nominal_snaps = any(r[2] for r in results)
    free = int(np.sum(~snapped & ~dropped))
    kept = int(np.sum(~dropped))
    low, high = (min(1.0, max(0.0, v)) for v in wilson_interval(free, kept))
    return SnapYield(len(sets), free, int(dropped.sum()), low, high, not nominal_snaps,
                     [{**p, "rho_mm": [float(v) for v in p["rho_mm"]]} for p in screened])


def snap_screen(design: Design, margin_deg: float = 0.0) -> list[dict]:
    """The worst case of each tube pair (``snap_yield``): rotated, against, rho_mm, reach_deg (the alpha limits'
    relative rotation plus ``margin_deg``, so that a set passes only with that margin left before it snaps)."""
    from .bifurcation import overlaps_between, rho_for_overlaps
    from .design_rules import snap_pairs

    robot = design.robot
    home_rho = np.array(design.joints.home.rho_mm, dtype=float)
    limits = design.joints.limits
    screened = []
    for r, a in snap_pairs(len(design.tubes)):
        low, high = limits.rho_mm[r] if limits.rho_mm else (0.0, design.tubes[r].transmission_mm)
        overlaps = overlaps_between(robot.tubes, home_rho, r, a, low, high)
        if not overlaps:
            continue
        rho = rho_for_overlaps(robot.tubes, home_rho, r, a, [max(overlaps)], high)[0]
        if limits.alpha_deg:
            (lo_a, hi_a), (lo_r, hi_r) = limits.alpha_deg[a], limits.alpha_deg[r]
            reach = min(max(abs(hi_r - lo_a), abs(lo_r - hi_a)) + margin_deg, 1080.0)
        else:
            reach = 360.0
        if rho is not None and reach > 0:
            screened.append({"rotated": r, "against": a, "rho_mm": rho, "reach_deg": reach})
    return screened


CLOSED_FORM_BAND_DEG = 5.0  # samples whose closed-form snap angle lies this near the reach are swept by continuation


def samples_that_snap_screened(design: Design, sets: list, screened: list[dict], step_deg: float = 2.0):
    """``samples_that_snap``, with the closed form deciding where it is exact.

    For two tubes with one curved section each (the paper's case) the snap
    angle at an overlap is eq. (11)'s, which the continuation of eq. (3)
    reproduces to 0.005 deg: a sample whose closed-form snap angle at the
    screened overlap lies more than ``CLOSED_FORM_BAND_DEG`` from the reach
    (or that cannot snap at all, l |beta| < 0.98) is decided by it; the rest
    (also those near the critical overlap, l |beta| < 1.05, where the fold is
    too shallow for a sweep to see), and every other tube set, are swept by
    continuation.
    """
    from ..core.joints import joint_space_violations
    from ..core.parameters import two_tube_values
    from .bifurcation import closed_form_for, curved_overlap

    if len(screened) != 1 or closed_form_for(design.robot.tubes) is None:
        return samples_that_snap(design, sets, screened, step_deg)
    pair = screened[0]
    rho, r, a = pair["rho_mm"], pair["rotated"], pair["against"]
    reach = pair["reach_deg"]
    snapped = np.zeros(len(sets), dtype=bool)
    dropped = np.array([not (physical(t) and not joint_space_violations(t, rho)) for t in sets], dtype=bool)
    unsure = []
    for j, t in enumerate(sets):
        if dropped[j]:
            continue
        b1, b2, _ = two_tube_values(t)
        beta = two_tube.beta_from_b(b1, b2)
        overlap = float(curved_overlap(t, rho, r, a))
        if overlap * abs(beta) < 0.98:
            continue  # below the critical overlap: no snap at any rotation
        angle = float(np.degrees(two_tube.snap_relative_angle(overlap, beta)))
        # near the critical overlap the fold is too shallow for a sweep to register a snap: leave it to the sweep
        if not np.isfinite(angle) or abs(angle - reach) <= CLOSED_FORM_BAND_DEG or overlap * abs(beta) < 1.05:
            unsure.append(j)
        else:
            snapped[j] = angle < reach
    swept, _, nominal_snaps = samples_that_snap(design, [sets[j] for j in unsure], screened, step_deg)
    snapped[unsure] = swept
    return snapped, dropped, nominal_snaps


def samples_that_snap(design: Design, sets: list, screened: list[dict], step_deg: float = 2.0):
    """Per tube set (S,): whether it snaps in the screened sweeps, whether it was dropped (it cannot exist or
    cannot reach a screened configuration), and whether the design's own tubes snap."""
    from ..core.equilibrium import follow_paths
    from ..core.joints import joint_space_violations

    robot = design.robot
    snapped = np.zeros(len(sets), dtype=bool)
    dropped = np.zeros(len(sets), dtype=bool)
    nominal_snaps = False
    for pair in screened:
        rho = pair["rho_mm"]
        n = len(rho)
        steps = max(2, int(np.ceil(pair["reach_deg"] / step_deg)) + 1)
        alpha = np.zeros((steps, n))
        alpha[:, pair["rotated"]] = np.radians(np.linspace(0.0, pair["reach_deg"], steps))
        keep = np.array([physical(t) and not joint_space_violations(t, rho) for t in sets], dtype=bool)
        dropped |= ~keep
        index = np.flatnonzero(keep)
        if index.size:
            paths = follow_paths([sets[j] for j in index], np.broadcast_to(rho, (steps, index.size, n)),
                                 np.repeat(alpha[:, None, :], index.size, axis=1), psi_start=np.zeros((index.size, n)))
            snapped[index[sorted({s.path_index for s in paths.snaps})]] = True
        nominal = follow_paths(robot.tubes, np.broadcast_to(rho, (steps, n)), alpha, psi_start=np.zeros(n))
        nominal_snaps |= bool(nominal.snaps)
    return snapped, dropped, nominal_snaps
