"""Differential and inverse kinematics speed (issue 16). Run: python benchmarks/bench_ik.py [--write]

CPU time (time.process_time), so other load on the machine does not count.
- The tip Jacobian (transmission model, 2 tubes) against the fk it differentiates: a warm-started equilibrium
  of eq. (3) and the tip pose at one configuration. Target: at most 2 times that fk.
- IK per target (2 tubes, reachable targets made by fk from random joint values, 0.01 mm): transmission
  model target 10 ms, rod model 200 ms; with the default 8 random starts and with the start alone.
- A tracking step (``api.ik_track``): from the last solution to a target 0.05 mm on, as a control loop
  following a moving target asks; target 1 ms.
"""

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from page import ROOT, Figures  # noqa: E402

from cannula_cli import api  # noqa: E402
from cannula_cli.analysis.inverse import solve_ik  # noqa: E402
from cannula_cli.core.differential import tip_poses, transmission_jacobian  # noqa: E402
from cannula_cli.core.equilibrium import coupling_at, newton_equilibria  # noqa: E402

figures = Figures("bench_ik", "Differential and inverse kinematics")


def cpu_per_call(fn, repeat):
    fn()
    t = time.process_time()
    for _ in range(repeat):
        fn()
    return (time.process_time() - t) / repeat


design = api.load(ROOT / "designs/webster2008.toml")
tubes = design.robot.tubes
rho, alpha = np.array([30.0, 60.0]), np.radians([0.0, 120.0])
psi = api.fk(design, rho_mm=rho, alpha_deg=np.degrees(alpha)).configurations[-1].theta
nudged = alpha + np.radians([0.0, 1.0])


def warm_fk():
    moved, _ = newton_equilibria(psi, nudged, coupling_at(tubes, rho))
    return tip_poses(tubes, rho, moved)


fk_time = cpu_per_call(warm_fk, 2000)
jacobian_time = cpu_per_call(lambda: transmission_jacobian(tubes, rho, alpha, psi), 2000)
figures.add("tip Jacobian, 2 tubes (transmission model), against a warm numpy fk (equilibrium + tip pose)",
            f"{1e3 * jacobian_time:.2f} ms = {jacobian_time / fk_time:.1f} x the fk ({1e3 * fk_time:.2f} ms)", "2 x the fk",
            jacobian_time <= 2 * fk_time)

rng = np.random.default_rng(1)
targets = []
for _ in range(10):
    r = np.array([30.0, rng.uniform(42.0, 98.0)])
    a = np.array([rng.uniform(-60.0, 60.0), rng.uniform(-120.0, 120.0)])
    targets.append(api.fk(design, rho_mm=r, alpha_deg=a).configurations[-1].T_tip[:3, 3])
for mechanics, target_s, count in (("transmission", 0.010, 10), ("distributed", 0.200, 2)):
    t = time.process_time()
    solve_ik(design, targets[-1], starts=1, mechanics=mechanics)  # loads the compiled kernels once per process
    figures.add(f"first IK of the process ({mechanics} model, compiled kernels loaded)", f"{time.process_time() - t:.2f} s")
    for starts in (8, 0):
        t = time.process_time()
        reached = sum(solve_ik(design, x, starts=starts, mechanics=mechanics).reached for x in targets[:count])
        per = (time.process_time() - t) / count
        figures.add(f"IK per reachable target, 2 tubes, {mechanics} model, 0.01 mm, {starts} random starts "
                    f"({reached}/{count} reached)", f"{1e3 * per:.0f} ms", f"{1e3 * target_s:g} ms", per <= target_s)
solution = api.ik(design, targets[0], starts=0).best
direction = np.array([0.3, -0.2, 0.5]) / np.linalg.norm([0.3, -0.2, 0.5])
api.ik_track(design, solution, targets[0])
steps, step = 500, solution
t = time.process_time()
for k in range(steps):
    step = api.ik_track(design, step, targets[0] + 0.05 * (k + 1) * direction)
per = (time.process_time() - t) / steps
figures.add(f"IK tracking step, 2 tubes, transmission model: the target moved 0.05 mm from the last solution "
            f"({steps} steps, 25 mm in all; the last {'reached' if step.reached else 'NOT reached'})",
            f"{1e3 * per:.2f} ms", "1 ms", per <= 0.001)
figures.finish()
