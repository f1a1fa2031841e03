"""Rod-model speed (issue: Cosserat). Run: python benchmarks/bench_cosserat.py

A warm-started solve: Newton shooting from the solution one degree of input
rotation away, as continuation along a path does it.
"""

import time
from pathlib import Path

import numpy as np

from cannula_cli.core.cosserat import Loads, RodProblem, solve_rod
from cannula_cli.specs.loading import load_design

ROOT = Path(__file__).resolve().parents[1]


def best_of(fn, repeat=200):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times), float(np.median(times))


for design, rho, alpha in (("webster2008", [30.0, 40.0], [0.0, 120.0]), ("three_tube", [20.0, 40.0, 70.0], [0.0, 90.0, -90.0])):
    tubes = load_design(ROOT / f"designs/{design}.toml").robot.tubes
    for loads, label, target in ((Loads(), "unloaded", 2e-3), (Loads(gravity=(0.0, -9.81, 0.0)), "with gravity", 10e-3)):
        problem = RodProblem(tubes, rho, loads)
        a = np.radians(alpha)
        previous = solve_rod(problem, a)
        step = a + np.radians([0.0] * (len(a) - 1) + [1.0])
        solve_rod(problem, step, guess=previous.x)  # compile and warm caches
        best, median = best_of(lambda: solve_rod(problem, step, guess=previous.x))
        iterations = solve_rod(problem, step, guess=previous.x).iterations
        print(f"warm-started rod solve, {design} ({tubes.n} tubes), {label}: {1e3 * best:.2f} ms best, {1e3 * median:.2f} ms median "
              f"({iterations} Newton iterations, {tubes.n + (2 if loads.any else 0) + 1} trajectories each)   "
              f"target: {1e3 * target:g} ms   {'ok' if median <= target else 'MISS'}")
