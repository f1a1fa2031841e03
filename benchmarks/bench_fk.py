"""Speed figures for the foundation (issue: fk), printed beside their targets.

Run: python benchmarks/bench_fk.py [--write]
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from page import ROOT, Figures, cpu_of, paired_cpu_of  # noqa: E402

from cannula_cli.core.compiled_transmission import pack_tubes, warm_poses  # noqa: E402
from cannula_cli.core.energy import coupling_from_links  # noqa: E402
from cannula_cli.core.equilibrium import coupling_at, follow_paths, newton_equilibria, solve_equilibrium  # noqa: E402
from cannula_cli.core.kinematics import tip_and_ends  # noqa: E402
from cannula_cli.core.links import links_from_translations  # noqa: E402
from cannula_cli.specs.loading import load_design  # noqa: E402


def floor_two_tubes(tubes):
    """The floor of the batch figure: links, coupling, Newton and tip pose for two one-section tubes, written
    for that case alone (no generality: no sort of arbitrary points, no n x n algebra)."""
    from numba import njit

    (t1, t2) = tubes.tubes
    K1, K2, c1, c2 = t1.K, t2.K, t1.c, t2.c
    d1, d2 = t1.section_lengths[0], t2.section_lengths[0]
    k1, k2 = t1.section_curvatures[0], t2.section_curvatures[0]

    @njit(cache=False)
    def run(rho, alpha, psi0):
        N = rho.shape[0]
        out = np.empty((N, 3))
        pts = np.empty(5)
        for q in range(N):
            pts[0], pts[1], pts[2], pts[3], pts[4] = 0.0, rho[q, 0], rho[q, 1], rho[q, 0] + d1, rho[q, 1] + d2
            pts.sort()
            A = 0.0
            for j in range(4):
                mid = 0.5 * (pts[j] + pts[j + 1])
                if rho[q, 0] <= mid < rho[q, 0] + d1 and rho[q, 1] <= mid < rho[q, 1] + d2:
                    A += (pts[j + 1] - pts[j]) * K1 * k1 * K2 * k2 / (K1 + K2)
            p1, p2 = psi0[q, 0], psi0[q, 1]
            for _ in range(8):
                s, c = np.sin(p1 - p2), np.cos(p1 - p2)
                g1 = c1 * (p1 - alpha[q, 0]) + A * s
                g2 = c2 * (p2 - alpha[q, 1]) - A * s
                h11, h22, h12 = c1 + A * c, c2 + A * c, -A * c
                det = h11 * h22 - h12 * h12
                x1, x2 = -(h22 * g1 - h12 * g2) / det, -(h11 * g2 - h12 * g1) / det
                p1 += x1
                p2 += x2
                if max(abs(x1), abs(x2)) < 1e-10:
                    break
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
            x, y, z = 0.0, 0.0, 0.0
            for j in range(4):
                mid = 0.5 * (pts[j] + pts[j + 1])
                w, chi, gam = 0.0, 0.0, 0.0
                if mid < rho[q, 0] + d1:
                    w += K1
                    if mid >= rho[q, 0]:
                        chi += K1 * k1 * np.cos(p1)
                        gam += K1 * k1 * np.sin(p1)
                if mid < rho[q, 1] + d2:
                    w += K2
                    if mid >= rho[q, 1]:
                        chi += K2 * k2 * np.cos(p2)
                        gam += K2 * k2 * np.sin(p2)
                chi, gam = chi / w, gam / w
                ell = pts[j + 1] - pts[j]
                kap = np.sqrt(chi * chi + gam * gam)
                ang = kap * ell
                if kap > 0:
                    dx, dy = chi / kap, gam / kap
                else:
                    dx, dy = 1.0, 0.0
                sn, cs = np.sin(ang), np.cos(ang)
                v = 1.0 - cs
                if kap > 0:
                    lx, ly, lz = dx * v / kap, dy * v / kap, sn / kap
                else:
                    lx, ly, lz = 0.0, 0.0, ell
                a00, a01, a02 = cs + dy * dy * v, -dx * dy * v, dx * sn
                a10, a11, a12 = -dx * dy * v, cs + dx * dx * v, dy * sn
                a20, a21, a22 = -dx * sn, -dy * sn, cs
                x += r00 * lx + r01 * ly + r02 * lz
                y += r10 * lx + r11 * ly + r12 * lz
                z += r20 * lx + r21 * ly + r22 * lz
                r00, r01, r02 = r00 * a00 + r01 * a10 + r02 * a20, r00 * a01 + r01 * a11 + r02 * a21, r00 * a02 + r01 * a12 + r02 * a22
                r10, r11, r12 = r10 * a00 + r11 * a10 + r12 * a20, r10 * a01 + r11 * a11 + r12 * a21, r10 * a02 + r11 * a12 + r12 * a22
                r20, r21, r22 = r20 * a00 + r21 * a10 + r22 * a20, r20 * a01 + r21 * a11 + r22 * a21, r20 * a02 + r21 * a12 + r22 * a22
            out[q, 0], out[q, 1], out[q, 2] = x, y, z
        return out

    return run


FIGURES = Figures("bench_fk", "Forward kinematics and the batch")


def process_times(arguments: list[str]) -> tuple[float, float]:
    """(CPU time, wall time) [s] of one ``cannula`` process with these arguments."""
    import resource
    import time

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    subprocess.run([str(Path(sys.executable).with_name("cannula")), *arguments], capture_output=True, check=True)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime, wall


def process_cpu(arguments: list[str]) -> float:
    """CPU time [s] of one ``cannula`` process with these arguments."""
    return process_times(arguments)[0]


def line(name, value, unit, target, ok):
    FIGURES.add(name, f"{value:.3g} {unit}", target, None if target == "-" else ok)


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
    t = cpu_of(lambda: [one_solve() for _ in range(n_calls)], 3) / n_calls
    line("one warm-started solve + tip pose, 2 tubes, numpy reference", t * 1e6, "us", "-", True)

    rng = np.random.default_rng(0)
    for tubes, name, target in ((webster, "2 tubes", 1_000_000), (three, "3 tubes", 500_000)):
        N = 200_000
        if tubes.n == 2:
            rho_b = np.column_stack([np.full(N, 30.0), rng.uniform(40, 100, N)])
        else:
            rho_b = np.column_stack([np.full(N, 20.0), np.full(N, 40.0), rng.uniform(70, 110, N)])
        alpha_b = rng.uniform(-np.pi / 2, np.pi / 2, (N, tubes.n))
        coupling = coupling_at(tubes, rho_b)
        psi0, _ = newton_equilibria(alpha_b, alpha_b, coupling)
        alpha_b2 = alpha_b + np.radians(1.0)

        def reference():
            links = links_from_translations(tubes, rho_b)
            cp = coupling_from_links(tubes, links)
            psi, _ = newton_equilibria(psi0, alpha_b2, cp)
            tip_and_ends(tubes, links, psi, rho_b)

        packed = pack_tubes(tubes)
        warm_poses(packed, rho_b[:10], alpha_b2[:10], psi0[:10])  # load the compiled code
        t_ref = cpu_of(reference, 2)
        line(f"batch incl. links and tip pose, {name}, numpy reference", N / t_ref, "configs/s", "-", True)
        row = f"batch incl. links and tip pose, {name}, compiled"
        if tubes.n == 2:
            floor = floor_two_tubes(tubes)
            floor(rho_b[:10], alpha_b2[:10], psi0[:10])
            t_floor, t_fast = paired_cpu_of(lambda: floor(rho_b, alpha_b2, psi0),
                                            lambda: warm_poses(packed, rho_b, alpha_b2, psi0))
            line("  floor: a plain compiled loop for 2 one-section tubes", N / t_floor, "configs/s", "-", True)
            ok = N / t_fast >= target and t_fast <= 1.3 * t_floor
            line(row + f" ({t_fast / t_floor:.2f} x the floor)", N / t_fast, "configs/s", f">= {target:,}, <= 1.3 x floor", ok)
        else:
            t_fast = cpu_of(lambda: warm_poses(packed, rho_b, alpha_b2, psi0), 3)
            line(row, N / t_fast, "configs/s", f">= {target:,}", N / t_fast >= target)

    # peak memory of a batch of 1e6 configurations (inputs, outputs and the compiled loop's chunks), in a fresh process
    probe = (
        "import numpy as np\n"
        "from cannula_cli.core.compiled_transmission import pack_tubes, warm_poses\n"
        "from cannula_cli.specs.loading import load_design\n"
        f"tubes = load_design({str(ROOT / 'designs/three_tube.toml')!r}).robot.tubes\n"
        "N = 1_000_000\nrng = np.random.default_rng(0)\n"
        "rho = np.column_stack([np.full(N, 20.0), np.full(N, 40.0), rng.uniform(70, 110, N)])\n"
        "alpha = rng.uniform(-1, 1, (N, 3))\n"
        "warm_poses(pack_tubes(tubes), rho[:2], alpha[:2], alpha[:2])\n"  # load the compiled code first
        "warm_poses(pack_tubes(tubes), rho, alpha, alpha)\n"
        # VmHWM: this process's own peak (ru_maxrss would carry the forking parent's across exec)
        "print(next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM')) / 1024)\n"
    )
    peak_mb = float(subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout)
    line("batch of 1e6 configurations (3 tubes) incl. tip poses, peak memory", peak_mb, "MB", "<= 500 MB", peak_mb <= 500)

    rho1, alpha1 = np.array([[30.0, 40.0]]), np.radians([[0.0, 121.0]])
    psi1 = solve_equilibrium(webster, rho1[0], np.radians([0.0, 120.0])).psi[None]
    packed = pack_tubes(webster)
    t_one = cpu_of(lambda: [warm_poses(packed, rho1, alpha1, psi1) for _ in range(5000)], 3) / 5000
    line("one warm solve + tip pose, 2 tubes, compiled, in-process", t_one * 1e6, "us", "<= 50 us", t_one <= 50e-6)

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

    follow_paths(webster, np.stack([home_rho[:20], targets_rho[:20]]), np.stack([home_alpha[:20], targets_alpha[:20]]))
    t_ws = cpu_of(workspace, 2)
    snaps = len(workspace().snaps)
    line(f"10,000 workspace configs from home by continuation ({snaps} snaps), CPU", t_ws, "s", "<= 0.5 s", t_ws <= 0.5)

    help_cpu = min(process_cpu(["--help"]) for _ in range(5))
    line("`cannula --help` process, CPU", help_cpu, "s", "<= 0.3 s", help_cpu <= 0.3)
    runs = [process_times(["fk", str(ROOT / "designs/webster2008.toml")]) for _ in range(5)]
    fk_cpu, fk_wall = min(cpu for cpu, _ in runs), min(wall for _, wall in runs)
    line("cold `cannula fk designs/webster2008.toml` process, CPU", fk_cpu, "s", "<= 0.5 s", fk_cpu <= 0.5)
    line("... its wall time (best of 5)", fk_wall, "s", "<= 0.5 s", fk_wall <= 0.5)
    FIGURES.finish()


if __name__ == "__main__":
    main()
