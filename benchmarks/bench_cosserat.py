"""Rod-model speed (issues: Cosserat; compiled-loop speed). Run: python benchmarks/bench_cosserat.py [--write]

A warm-started solve: Newton shooting from the solution one degree of input
rotation away, as continuation along a path does it, in CPU time (best of 10
runs of 50 solves; the machine is shared). Beside each, the tip's distance
from the same solve with a 16 times finer integration step: the accuracy the
default step buys.
"""

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from page import ROOT, Figures  # noqa: E402

from cannula_cli.core.cosserat import DEFAULT_STEP_MM, Loads, RodProblem, rod_shape, solve_rod  # noqa: E402
from cannula_cli.specs.loading import load_design  # noqa: E402


def cpu_per_call(fn, calls=50, repeat=10):
    best = np.inf
    for _ in range(repeat):
        t = time.process_time()
        for _ in range(calls):
            fn()
        best = min(best, (time.process_time() - t) / calls)
    return best


figures = Figures("bench_cosserat", "The rod model")
for design, rho, alpha in (("webster2008", [30.0, 40.0], [0.0, 120.0]), ("three_tube", [20.0, 40.0, 70.0], [0.0, 90.0, -90.0])):
    tubes = load_design(ROOT / f"designs/{design}.toml").robot.tubes
    for loads, label in ((Loads(), "unloaded"), (Loads(gravity=(0.0, -9.81, 0.0)), "with gravity")):
        # issue 18: 0.4 ms for three tubes at the default step; the first round's 2 ms (free) and 10 ms (loaded)
        target = 0.4e-3 if (tubes.n == 3 and not loads.any) else (10e-3 if loads.any else 2e-3)
        problem = RodProblem(tubes, rho, loads)
        a = np.radians(alpha)
        previous = solve_rod(problem, a)
        step = a + np.radians([0.0] * (len(a) - 1) + [1.0])
        solution = solve_rod(problem, step, guess=previous.x)  # compile and warm caches
        cpu = cpu_per_call(lambda: solve_rod(problem, step, guess=previous.x))
        fine = RodProblem(tubes, rho, loads, step_mm=DEFAULT_STEP_MM / 16)
        fine_solution = solve_rod(fine, step, guess=solution.x)
        error_mm = np.linalg.norm(rod_shape(problem, step, solution.x, with_energy=False).p[-1]
                                  - rod_shape(fine, step, fine_solution.x, with_energy=False).p[-1])
        figures.add(f"warm-started rod solve, {design} ({tubes.n} tubes), {label} ({solution.iterations} Newton iterations, "
                    f"{tubes.n + (2 if loads.any else 0) + 1} trajectories each; tip {error_mm:.1e} mm from a "
                    f"{DEFAULT_STEP_MM / 16:g} mm step's)", f"{1e3 * cpu:.2f} ms", f"{1e3 * target:g} ms", cpu <= target)
figures.finish()
