"""Checks of an effect before it is trusted: ``cannula effects check``, run on a user's effects and the built-ins alike.

On a design's configurations (home, its named ones, seeded random ones
inside the joint limits, and corners of the limits), every marker (tip and
each tube's end, positions and frames) is predicted as ``simulate`` predicts
it, and:

- at its null values the effect changes no prediction (to 1e-9 mm and 1e-9 deg);
- each parameter, moved by its typical size from its null value, changes some
  prediction (else it has no effect the data could show);
- its bounds contain its null value (declared: refused when the file loads);
- at its bounds, on the joint-limit corners, it neither raises nor gives NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..core.effects import EFFECTS, Effect, EffectError
from ..core.joints import in_joint_space
from ..core.parameters import mechanics_for, nominal_values, null_value, parameter_info
from ..specs.design import Design
from .simulation import simulate

UNCHANGED_MM = 1e-9
UNCHANGED_DEG = 1e-9
RANDOM_CONFIGURATIONS = 12


@dataclass(frozen=True)
class CheckOutcome:
    effect: str
    rule: str
    passed: bool
    detail: str


def check_effect(design: Design, effect: Effect, seed: int = 0) -> list[CheckOutcome]:
    """The module docstring's checks of one effect on one design."""
    n = len(design.tubes)
    names = effect.parameters(n)
    mechanics = mechanics_for([effect.name], design.model.effective_mechanics)
    nominal = nominal_values(design.robot.nominal, names)
    null = {name: null_value(name, nominal[name]) for name in names}
    inside, corners = _configurations(design, seed)
    out = []

    def predicted(values, path):
        rows = simulate(design, path, mechanics, values, design.robot.known_loads, noise_mm=0.0, noise_deg=0.0)
        p = np.array([r.position_mm for r in rows])
        q = np.array([r.quaternion for r in rows])
        return p, q

    def rule(name, call):
        try:
            passed, detail = call()
        except EffectError as exc:
            passed, detail = False, str(exc)
        except Exception as exc:  # noqa: BLE001 - what the effect made of the model broke it: a failed check
            passed, detail = False, f"the prediction failed: {type(exc).__name__}: {exc}"
        out.append(CheckOutcome(effect.name, name, bool(passed), detail))

    p0, q0 = predicted({}, inside)

    def unchanged_at_null():
        p, q = predicted(null, inside)
        dp, dq = float(np.max(np.abs(p - p0))), _max_angle_deg(q, q0)
        return dp <= UNCHANGED_MM and dq <= UNCHANGED_DEG, f"largest change {dp:.2g} mm, {dq:.2g} deg at the null values"

    rule("null values change nothing", unchanged_at_null)
    for name in names:
        info = parameter_info(name)
        step = info.typical_size if info.low is None or null[name] + info.typical_size <= info.high else -info.typical_size

        def moves(name=name, step=step):
            p, q = predicted({**null, name: null[name] + step}, inside)
            dp, dq = float(np.max(np.abs(p - p0))), _max_angle_deg(q, q0)
            return dp > UNCHANGED_MM or dq > UNCHANGED_DEG, (
                f"{name} moved by {step:g} changes the predictions by up to {dp:.3g} mm, {dq:.3g} deg"
                + ("" if dp > UNCHANGED_MM or dq > UNCHANGED_DEG else ": it has no effect"))

        rule(f"{name} moves a prediction", moves)

    def bounds_hold_null():
        bad = [n_ for n_ in names if parameter_info(n_).low is not None
               and not parameter_info(n_).low <= null[n_] <= parameter_info(n_).high]
        return not bad, "every bound contains its null value" if not bad else f"{bad}: the bounds miss the null value"

    rule("bounds contain the null value", bounds_hold_null)
    for side in ("low", "high"):
        values = {name: _bound(name, side, null[name]) for name in names}

        def finite(values=values, side=side):
            p, q = predicted(values, corners)
            bad = int(np.sum(~np.all(np.isfinite(p), axis=1)))
            return bad == 0, (f"every parameter at its {side} bound, {len(corners)} configurations at the joint limits: "
                              + ("all finite" if bad == 0 else f"{bad} predictions are NaN or infinite"))

        rule(f"finite at the {side} bounds and the joint limits", finite)
    return out


def _bound(name: str, side: str, null: float) -> float:
    info = parameter_info(name)
    if info.low is not None:
        return info.low if side == "low" else info.high
    return null + (-1 if side == "low" else 1) * info.typical_size * 10.0 if info.additive else null * (0.5 if side == "low" else 2.0)


def _max_angle_deg(q, q0) -> float:
    if q.size == 0:
        return 0.0
    a = Rotation.from_quat(q[:, [1, 2, 3, 0]])
    b = Rotation.from_quat(q0[:, [1, 2, 3, 0]])
    return float(np.degrees(np.max((a * b.inv()).magnitude())))


def _configurations(design: Design, seed: int):
    """Paths of separate visits (label, rho, alpha, markers): inside the limits, and the limits' corners."""
    n = len(design.tubes)
    markers = ["tip"] + [f"end{i}" for i in range(1, n)]
    limits = design.joints.limits
    rho_lim = np.array(limits.rho_mm, dtype=float) if limits is not None and limits.rho_mm else None
    alpha_lim = np.array(limits.alpha_deg, dtype=float) if limits is not None and limits.alpha_deg else np.tile([-180.0, 180.0], (n, 1))
    home = design.joints.home
    tubes = design.robot.nominal
    L = np.array([t.L for t in tubes.tubes])
    rng = np.random.default_rng(seed)
    rows = [(np.array(home.rho_mm, float), np.array(home.alpha_deg, float))]
    rows += [(np.array(c.rho_mm, float), np.array(c.alpha_deg, float)) for c in design.joints.configurations.values()]
    rho_low, rho_high = (rho_lim[:, 0], rho_lim[:, 1]) if rho_lim is not None else (np.zeros(n), L)
    for _ in range(40 * RANDOM_CONFIGURATIONS):
        if len(rows) >= RANDOM_CONFIGURATIONS + 1 + len(design.joints.configurations):
            break
        rho = rng.uniform(rho_low, rho_high)
        if in_joint_space(L, tubes.preshaped_lengths, rho[None])[0]:
            rows.append((rho, rng.uniform(alpha_lim[:, 0], alpha_lim[:, 1])))
    corners = []
    for k in range(2 ** min(2 * n, 8)):
        bits = [(k >> b) & 1 for b in range(2 * n)]
        rho = np.where(bits[:n], rho_high, rho_low)
        alpha = np.where(bits[n:2 * n], alpha_lim[:, 1], alpha_lim[:, 0])
        if in_joint_space(L, tubes.preshaped_lengths, rho[None])[0]:
            corners.append((rho, alpha))

    def path(visits):
        return [(f"c{k}", rho, alpha, markers) for k, (rho, alpha) in enumerate(visits)]

    return path(rows), path(corners or rows)


def effects_of(source_names: list[str]) -> list[Effect]:
    return [EFFECTS[name] for name in source_names]
