"""The signature of what is left: which shape the unexplained rest takes, and which effects leave that shape.

A missing effect leaves a rest of a known shape in the joint variables. A
stage that holds the cannula tilted moves the tip once per turn of its
tube; a tube that is not round bends stiffer one way, twice per turn of the
relative rotation; a dead band (backlash, friction, hysteresis) splits the
rest by the direction of the last move; a tracker's distorted field follows
where in its volume the point is. For each marker, the held-out residual
vectors [mm, base frame] are averaged per configuration and centred, and each
signature is a linear regression of them on its few functions of one
variable, in two frames: the base frame, and the point's own (radially in
its bending plane, across it, along the base axis), which does not turn when
every tube turns together, so that what depends on a relative rotation alone
shows there:

``harmonic``  cos(k q), sin(k q) of a rotation q (alpha_i, or alpha_j - alpha_i),
              k = 1 (once per turn) and 2 (twice per turn)
``trend``     q and q^2 of an insertion rho_i or of a rotation (centred, scaled): what
              grows with a joint (a gear ratio, a lead screw's pitch)
``loop``      the direction (+1, -1) of the last move of a joint, or of a tube
              relative to the next outer one: the two sides of a hysteresis loop
``position``  x, y, z of the point where the tracker saw it

Its share of the rest is cross-validated (leave one configuration out: the
PRESS of the regression over the rest's sum of squares), so that functions
that only fit noise explain nothing; an F test on the three coordinates
pooled gives its p-value. The part it explains is reported as its RMS and its
largest size [mm].

For an effect cannula can evaluate (built in, or a user's), a score test at
the final fit says how much of the training rest lies in the span of its
parameters' derivatives beyond the span of the fitted ones (no fit: one
Jacobian), with an F test; for a cause cannula cannot model, the signatures
it is known to leave (``NOT_MODELLED``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from ..core.parameter_names import move_directions
from ..specs.measurements import MeasurementSet
from .residuals import marker_words

SIGNIFICANT_P = 0.01
MEANINGFUL_SHARE = 0.1  # a signature explaining less of the rest than this (held out) is not its shape
MIN_CONFIGURATIONS = 8

# causes cannula has no model of, each with the signatures it is known to leave (kinds as ``Signature.kind_key``)
NOT_MODELLED = (
    ("hysteresis of the superelastic material (a loop in the joints' motion)", ("loop",)),
    ("the tilt the play lets a tube take in the bore it leaves, and its play on reversing a relative motion "
     "(clearance beyond the offset cannula fits)", ("loop relative", "harmonic 1 relative")),
    ("a wobble of an inner tube's rotation stage, taken up in the outer tube's bore", ("harmonic 1 inner",)),
    ("tube ovality or wall-thickness variation (bending stiffer in one direction: twice per turn)",
     ("harmonic 2 relative", "harmonic 2 inner", "harmonic 2 outer")),
    ("a gear-ratio or encoder-scale error of a rotation stage (grows with the rotation)", ("trend rotation",)),
    ("a pitch error of a translation stage's lead screw (grows with the insertion)", ("trend insertion",)),
    ("a distortion of the tracker's field (follows where in its volume the point is)", ("position",)),
    ("external contact with tissue or fixtures (follows where the point is)", ("position",)),
)


@dataclass(frozen=True)
class Signature:
    """One signature of the rest at one marker (module docstring)."""

    kind: str  # harmonic, trend, loop, position
    variable: str  # its variable in words: "alpha1", "alpha2 - alpha1", "rho2", "the last move of alpha2"
    order: int | None  # a harmonic's: 1 once per turn, 2 twice per turn
    marker: str
    share: float  # cross-validated share of the rest's sum of squares
    rms_mm: float  # RMS size of the part it explains [mm]
    peak_mm: float  # its largest size [mm]
    p_value: float
    configurations: int
    relative: bool = False  # of a tube relative to the next outer one
    tube: int | None = None  # 1-based tube of its variable (the outer one for a relative rotation)
    x: np.ndarray | None = None  # (G,) its variable per configuration, in the units of ``unit``
    rest_mm: np.ndarray | None = None  # (G, 3) the centred rest per configuration
    fitted_mm: np.ndarray | None = None  # (G, 3) the part the signature explains
    unit: str = ""
    frame: str = "base"  # the rest's components: "base" (x, y, z) or "point" (radial, across, axial)

    @property
    def significant(self) -> bool:
        return self.p_value < SIGNIFICANT_P and self.share >= MEANINGFUL_SHARE

    @property
    def kind_key(self) -> str:
        """Its kind as ``NOT_MODELLED`` names them: ``harmonic 1 relative``, ``harmonic 2 inner``, ``loop``..."""
        if self.kind == "harmonic":
            where = "relative" if self.relative else ("outer" if self.tube == 1 else "inner")
            return f"harmonic {self.order} {where}"
        if self.kind == "loop":
            return "loop relative" if self.relative else "loop"
        if self.kind == "trend":
            return "trend rotation" if self.unit == "deg" else "trend insertion"
        return self.kind

    @property
    def shape_words(self) -> str:
        if self.kind == "harmonic":
            return f"{'once' if self.order == 1 else 'twice'} per turn of {self.variable}"
        if self.kind == "trend":
            return f"a trend along {self.variable}"
        if self.kind == "loop":
            return f"a loop: it flips with the direction of {self.variable}"
        return "where in the tracker's volume the point is"

    @property
    def words(self) -> str:
        where = marker_words(self.marker)
        frame = "in the base frame" if self.frame == "base" else "in and across its bending plane"
        return (f"{self.shape_words} at {where}, {frame}: {self.rms_mm:.3g} mm RMS, up to {self.peak_mm:.3g} mm "
                f"({100 * self.share:.0f} % of the rest, held out; p {_p_words(self.p_value)})")


@dataclass(frozen=True)
class EffectMatch:
    """An effect cannula can evaluate, scored against the rest at the final fit (module docstring)."""

    effect: str
    share: float  # share of the training rest its derivatives span beyond the fitted ones'
    p_value: float
    parameters: int

    @property
    def matches(self) -> bool:
        return self.p_value < SIGNIFICANT_P and self.share >= MEANINGFUL_SHARE

    @property
    def words(self) -> str:
        return f"{self.effect} ({100 * self.share:.0f} % of the rest, p {_p_words(self.p_value)})"


def _p_words(p: float) -> str:
    return "< 0.001" if p < 1e-3 else f"= {p:.3f}"


def _variables(data: MeasurementSet, w: np.ndarray, first_point: np.ndarray):
    """(kind, words, order, relative, tube, x for the figure, unit, features (G, q)) of every signature."""
    rho, alpha = data.rho_mm[w], np.radians(data.alpha_deg[w])
    n = rho.shape[1]
    out = []
    rotations = [(f"alpha{i + 1}", alpha[:, i], False, i + 1) for i in range(n)]
    rotations += [(f"alpha{j + 1} - alpha{j}", alpha[:, j] - alpha[:, j - 1], True, j) for j in range(1, n)]
    for words, q, relative, tube in rotations:
        if np.ptp(q) < np.radians(30.0):  # a rotation that hardly moves has no harmonics to tell
            continue
        for order in (1, 2):
            out.append(("harmonic", words, order, relative, tube, np.degrees(q), "deg",
                        np.column_stack([np.cos(order * q), np.sin(order * q)])))
        z = (q - q.mean()) / np.ptp(q)
        out.append(("trend", words, None, relative, tube, np.degrees(q), "deg", np.column_stack([z, z**2 - np.mean(z**2)])))
    for i in range(n):
        q = rho[:, i]
        if np.ptp(q) > 0:
            z = (q - q.mean()) / np.ptp(q)
            out.append(("trend", f"rho{i + 1}", None, False, i + 1, q, "mm", np.column_stack([z, z**2 - np.mean(z**2)])))
    moves = [(f"the last move of {j}{i + 1}", move_directions(v[:, i]), False, i + 1)
             for i in range(n) for j, v in (("rho", data.rho_mm), ("alpha", data.alpha_deg))]
    moves += [(f"the last move of {j}{i + 1} relative to {j}{i}", move_directions(v[:, i] - v[:, i - 1]), True, i)
              for i in range(1, n) for j, v in (("rho", data.rho_mm), ("alpha", data.alpha_deg))]
    for words, direction, relative, tube in moves:
        d = direction[w]
        if np.sum(d > 0) >= 2 and np.sum(d < 0) >= 2:
            out.append(("loop", words, None, relative, tube, d, "", d[:, None].astype(float)))
    seen = data.position_mm[first_point]
    out.append(("position", "the point's place in the tracker's volume", None, False, None, seen[:, 0], "mm",
                (seen - seen.mean(axis=0)) / max(float(np.ptp(seen)), 1e-9)))
    return out


def point_components(residuals_mm: np.ndarray, points_mm: np.ndarray) -> np.ndarray:
    """(M, 3) residuals [mm, base frame] as (radial, across, axial) components at each point (M, 3) [mm, base
    frame]: radially from the base axis, around it, along it."""
    radial = points_mm[:, :2] / np.maximum(np.linalg.norm(points_mm[:, :2], axis=1, keepdims=True), 1e-9)
    return np.column_stack([np.sum(residuals_mm[:, :2] * radial, axis=1),
                            radial[:, 0] * residuals_mm[:, 1] - radial[:, 1] * residuals_mm[:, 0], residuals_mm[:, 2]])


def rest_signatures(data: MeasurementSet, residuals_mm: np.ndarray, points_mm: np.ndarray) -> list[Signature]:
    """Every (signature, marker) of the module docstring, the most explaining first, each in the frame where it
    explains more; residuals (M, 3) [mm] and the predicted points (M, 3) [mm], base frame."""
    names = np.array([m.name for m in data.markers])
    out = []
    for marker in data.marker_names:
        mine = np.flatnonzero((names == marker) & np.all(np.isfinite(residuals_mm), axis=1))
        groups, first, inverse = np.unique(data.point_waypoint[mine], return_index=True, return_inverse=True)
        G = len(groups)
        if G < MIN_CONFIGURATIONS:
            continue
        frames = []
        for frame, rest in (("base", residuals_mm[mine]), ("point", point_components(residuals_mm[mine], points_mm[mine]))):
            y = np.zeros((G, 3))
            np.add.at(y, inverse, rest)
            y /= np.bincount(inverse)[:, None]
            y -= y.mean(axis=0)  # a constant rest is no joint's signature (a frame, an offset)
            frames.append((frame, y))
        for kind, words, order, relative, tube, x, unit, features in _variables(data, groups, mine[first]):
            found = [_regressed(y, features) for _, y in frames]
            k = int(np.argmax([-1.0 if f is None else f[0] for f in found]))
            if found[k] is None:
                continue
            share, p, fitted = found[k]
            size = np.linalg.norm(fitted, axis=1)
            out.append(Signature(kind, words, order, marker, share, float(np.sqrt(np.mean(size**2))), float(size.max()), p,
                                 G, relative, tube, np.asarray(x, dtype=float), frames[k][1], fitted, unit, frames[k][0]))
    out.sort(key=lambda s: (-s.significant, -s.share))
    return out


def _regressed(y: np.ndarray, features: np.ndarray):
    """(held-out share, F test p-value, fitted (G, 3)) of the regression of the centred rest y (G, 3) on
    ``features`` (G, q), or None where the configurations cannot fix it."""
    G = len(y)
    total = float(np.sum(y**2))
    X = np.column_stack([np.ones(G), features - features.mean(axis=0)])
    q = X.shape[1] - 1
    if total <= 0 or G - q - 1 < 3 or np.linalg.matrix_rank(X) < X.shape[1]:
        return None
    coefficients, *_ = np.linalg.lstsq(X, y, rcond=None)
    fitted = X @ coefficients
    error = y - fitted
    hat = np.einsum("ij,ji->i", X, np.linalg.pinv(X))
    press = float(np.sum((error / np.maximum(1.0 - hat, 1e-9)[:, None]) ** 2))
    left = float(np.sum(error**2))
    dof = 3 * (G - q - 1)
    F = ((total - left) / (3 * q)) / max(left / dof, 1e-300)
    return float(max(1.0 - press / total, 0.0)), float(stats.f.sf(F, 3 * q, dof)), fitted


def predictable_share(data: MeasurementSet, residuals_mm: np.ndarray, points_mm: np.ndarray,
                      signatures: list[Signature]) -> float:
    """How much of the rest the joints predict at all: the held-out share (PRESS) of one regression of each
    marker's rest on the functions of its significant signatures together, in the better of the two frames,
    pooled over the markers (0 where none is significant). The signatures join strongest first, each kept only
    where it raises the held-out share (all of them at once would outnumber the configurations); the choice
    sees the held-out share it reports, so the share leans high. A rest the joints do not predict is the rig's
    repeatability and hysteresis beyond what the path tells, not a missing deterministic effect."""
    names = np.array([m.name for m in data.markers])
    explained, total = 0.0, 0.0
    for marker in data.marker_names:
        mine = np.flatnonzero((names == marker) & np.all(np.isfinite(residuals_mm), axis=1))
        groups, first, inverse = np.unique(data.point_waypoint[mine], return_index=True, return_inverse=True)
        if len(groups) < MIN_CONFIGURATIONS:
            continue
        ranked = sorted((s for s in signatures if s.significant and s.marker == marker), key=lambda s: -s.share)
        features = {(kind, words, order): f for kind, words, order, *_, f in _variables(data, groups, mine[first])}
        candidates = [features[key] for key in dict.fromkeys((s.kind, s.variable, s.order) for s in ranked)
                      if key in features]
        best, size = 0.0, 0.0
        for rest in (residuals_mm[mine], point_components(residuals_mm[mine], points_mm[mine])):
            y = np.zeros((len(groups), 3))
            np.add.at(y, inverse, rest)
            y = y / np.bincount(inverse)[:, None]
            y -= y.mean(axis=0)
            size = float(np.sum(y**2))
            chosen, share = [], 0.0
            for f in candidates:
                found = _regressed(y, np.column_stack(chosen + [f]))
                if found is not None and found[0] > share:
                    chosen, share = chosen + [f], found[0]
            best = max(best, share)
        explained += best * size
        total += size
    return float(explained / total) if total > 0 else 0.0


def matching_causes(signatures: list[Signature]) -> list[tuple[str, float]]:
    """The causes cannula cannot model whose known signatures the rest shows, each with the held-out share of
    the rest its best-matching signature explains, the best matched first."""
    strong = [s for s in signatures if s.significant]
    scored = []
    for cause, kinds in NOT_MODELLED:
        best = max((s.share for s in strong if s.kind_key in kinds), default=None)
        if best is not None:
            scored.append((cause, best))
    return sorted(scored, key=lambda t: -t[1])


def score_test(full_J: np.ndarray, residual: np.ndarray, fitted_columns: int,
               added_room: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[float, float]:
    """The share of ``residual`` (N,) that the columns of ``full_J`` (N, X) beyond the first ``fitted_columns``
    span beyond what those span, and its F test's p-value (the Lagrange-multiplier test of the added
    parameters at zero, with the rest's own scale). ``added_room`` (lowest, highest step of each added column)
    keeps the step a Gauss-Newton fit would take (minus the regression's coefficients) inside the parameters'
    range: a dead band at zero width explains nothing by going negative."""
    from scipy import optimize

    from ..core.linalg import lstsq

    def explained(A):
        coefficients = lstsq(A, residual, rcond=None)
        return float(np.sum((A @ coefficients) ** 2))

    total = float(np.sum(residual**2))
    added = full_J.shape[1] - fitted_columns
    before = explained(full_J[:, :fitted_columns]) if fitted_columns else 0.0
    if added_room is None:
        after = explained(full_J)
    else:
        free = np.full(fitted_columns, np.inf)
        low, high = np.concatenate([-free, added_room[0]]), np.concatenate([free, added_room[1]])
        step = optimize.lsq_linear(full_J, -residual, bounds=(low, high), method="bvls").x
        after = total - float(np.sum((residual + full_J @ step) ** 2))
    gain = max(after - before, 0.0)
    dof = residual.size - full_J.shape[1]
    if total <= 0 or dof <= 0 or added <= 0:
        return 0.0, 1.0
    F = (gain / added) / max((total - after) / dof, 1e-300)
    return gain / total, float(stats.f.sf(F, added, dof))


REBUILT_AGREEMENT = 1e-6  # the rebuilt problem's residuals at the final fit, normalised: it is the same fit


def effect_matches(design, data: MeasurementSet, final, noise, effects: list[str]) -> list[EffectMatch]:
    """The score test of each effect of ``effects`` not in the final model (a ladder step, ``diagnosis.Score``) at
    its fit: one Jacobian of the final model with the effect's parameters added at their null values, under the
    final model's mechanics (an effect that needs other mechanics, or the rod model where the fit did not solve
    it, is left out: its derivative there is not the final model's). Best match first."""
    from ..core.parameter_names import LOAD_PARAMETERS
    from ..core.parameters import mechanics_for, nominal_values, null_value, parameters_for
    from .calibration import CalibrationOptions
    from .calibration.coordinates import parameter_bounds, u_from_values
    from .calibration.problem import calibration_problem

    fit = final.fit
    if fit.coordinates is None or fit.block_jacobian is None:
        return []
    n = len(design.tubes)
    old = [p.name for p in fit.parameters]
    starts = {p.name: p.start for p in fit.parameters}
    rod_fit = fit.prediction.rod_x is not None
    out = []
    for effect in effects:
        new = [name for name in parameters_for([effect], n, data) if name not in old]
        if not new or effect in final.effects or mechanics_for(final.effects + [effect]) != final.mechanics:
            continue
        if not rod_fit and any(name in LOAD_PARAMETERS for name in new):
            continue
        names = old + new
        nominal = nominal_values(design.robot.nominal, new)
        start_values = {**starts, **{name: null_value(name, nominal[name]) for name in new}}
        try:
            problem = calibration_problem(design, data, CalibrationOptions(
                final.mechanics, names, noise_mm=noise[0], noise_deg=noise[1], frame_mode=fit.frame_mode,
                hold_frame=fit.hold_frame, loads=design.robot.known_loads, start_values=start_values))
            if fit.observation.noise_deg is not None:
                problem.weigh_orientations(fit.observation.noise_deg)
            problem.held = fit.nuisance
            P = len(old)
            u_new = u_from_values(new, np.array([start_values[k] for k in new]), {k: start_values[k] for k in new})
            x = np.concatenate([fit.coordinates[:P], u_new, fit.coordinates[P:]])
            if x.size != problem.size:
                continue
            blocks, J = problem.blocks_and_jacobian(x)
        except Exception:  # noqa: BLE001 - a candidate that cannot be evaluated here is left out, not a failure
            continue
        fitted = problem.block_fit
        with np.errstate(invalid="ignore"):
            if not np.allclose(blocks[fitted], fit.block_residuals[fitted], rtol=0.0, atol=REBUILT_AGREEMENT):
                continue
        X = J.shape[-1]
        order = [k for k in range(X) if not P <= k < P + len(new)] + list(range(P, P + len(new)))
        A = J[fitted].reshape(-1, X)[:, order]
        lower, upper = parameter_bounds(new, np.array([start_values[k] for k in new]))
        share, p = score_test(A, blocks[fitted].ravel(), X - len(new), (lower - u_new, upper - u_new))
        out.append(EffectMatch(effect, share, p, len(new)))
    out.sort(key=lambda m: (-m.matches, -m.share))
    return out
