"""Speed figures for the foundation (issue: fk), printed beside their targets.

Run: python benchmarks/bench_fk.py
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from cannula_cli.core.energy import coupling_from_links
from cannula_cli.core.equilibrium import coupling_at, follow_paths, newton_equilibria, solve_equilibrium
from cannula_cli.core.kinematics import tip_and_ends
from cannula_cli.core.links import links_from_translations
from cannula_cli.specs.loading import load_design

ROOT = Path(__file__).resolve().parents[1]


def best_of(fn, repeat=5):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def line(name, value, unit, target, ok):
    print(f"{name:<62} {value:>12.3g} {unit:<10} target {target:<14} {'ok' if ok else 'MISS'}")


def main():
    webster = load_design(ROOT / "designs/webster2008.toml").robot.tubes
    three = load_design(ROOT / "designs/three_tube.toml").robot.tubes

    rho = np.array([30.0, 40.0])
    alpha = np.radians([0.0, 120.0])
    eq = solve_equilibrium(webster, rho, alpha)
    alpha_next = alpha + np.radians([0.0, 1.0])

    def one_solve():
        e = solve_equilibrium(webster, rho, alpha_next, eq.psi)
        links = links_from_translations(webster, rho)
        tip_and_ends(webster, links, e.psi, rho)

    n_calls = 2000
    t = best_of(lambda: [one_solve() for _ in range(n_calls)], 3) / n_calls
    line("one warm-started solve + tip pose, 2 tubes", t * 1e6, "us", "<= 100 us", t <= 100e-6)

    rng = np.random.default_rng(0)
    for tubes, name, target in ((webster, "2 tubes", 1_000_000), (three, "3 tubes", 200_000)):
        N = 200_000
        if tubes.n == 2:
            rho_b = np.column_stack([np.full(N, 30.0), rng.uniform(40, 100, N)])
        else:
            rho_b = np.column_stack([np.full(N, 20.0), np.full(N, 40.0), rng.uniform(70, 110, N)])
        alpha_b = rng.uniform(-np.pi / 2, np.pi / 2, (N, tubes.n))
        coupling = coupling_at(tubes, rho_b)
        psi0, _ = newton_equilibria(alpha_b, alpha_b, coupling)
        alpha_b2 = alpha_b + np.radians(1.0)
        t_eq = best_of(lambda: newton_equilibria(psi0, alpha_b2, coupling), 3)
        line(f"batch warm-started equilibria, {name} (couplings given)", N / t_eq, "configs/s", f">= {target:,}", N / t_eq >= target)

        def full():
            links = links_from_translations(tubes, rho_b)
            cp = coupling_from_links(tubes, links)
            psi, _ = newton_equilibria(psi0, alpha_b2, cp)
            tip_and_ends(tubes, links, psi, rho_b)

        t_full = best_of(full, 2)
        line(f"batch warm-started equilibria + links + tip pose, {name}", N / t_full, "configs/s", f">= {target:,}", N / t_full >= target)

    N = 10_000
    targets_rho = np.column_stack([np.full(N, 30.0), rng.uniform(40, 100, N)])
    targets_alpha = np.column_stack([rng.uniform(-np.pi, np.pi, N), rng.uniform(-2 * np.pi, 2 * np.pi, N)])
    home_rho = np.tile([30.0, 40.0], (N, 1))
    home_alpha = np.zeros((N, 2))

    def workspace():
        sol = follow_paths(webster, np.stack([home_rho, targets_rho]), np.stack([home_alpha, targets_alpha]), psi_start=home_alpha)
        links = links_from_translations(webster, targets_rho)
        tip_and_ends(webster, links, sol.psi[-1], targets_rho)
        return sol

    t_ws = best_of(workspace, 2)
    snaps = len(workspace().snaps)
    line(f"10,000 workspace configs from home by continuation ({snaps} snaps)", t_ws, "s", "<= 0.5 s", t_ws <= 0.5)

    times = []
    for _ in range(5):
        t = time.perf_counter()
        subprocess.run([str(Path(sys.executable).with_name("cannula")), "--help"], capture_output=True, check=True)
        times.append(time.perf_counter() - t)
    line("cannula --help start-up", min(times), "s", "<= 0.3 s", min(times) <= 0.3)

    import resource

    cpu = []
    for _ in range(3):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run([str(Path(sys.executable).with_name("cannula")), "fk", str(ROOT / "designs/webster2008.toml")],
                       capture_output=True, check=True)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
    line("cold `cannula fk designs/webster2008.toml` process, CPU", min(cpu), "s", "<= 1 s", min(cpu) <= 1.0)


if __name__ == "__main__":
    main()
