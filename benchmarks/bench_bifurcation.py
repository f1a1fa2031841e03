"""Snap-map speed (issue: bifurcation): 71 overlaps x 1-degree steps up to 360 and back.

Run: python benchmarks/bench_bifurcation.py
"""

import time
from pathlib import Path

import numpy as np

from cannula_cli.analysis.bifurcation import sweep_snaps
from cannula_cli.specs.loading import load_design

ROOT = Path(__file__).resolve().parents[1]


def main():
    webster = load_design(ROOT / "designs/webster2008.toml")
    tubes = webster.robot.tubes
    overlaps = np.arange(15.0, 86.0, 1.0)  # 71 overlaps
    t = time.perf_counter()
    m = sweep_snaps(tubes, [30.0, 40.0], [0.0, 0.0], overlaps, 1, 0, rho_max=218.5)
    elapsed = time.perf_counter() - t
    print(f"2-tube snap map, {len(m.entries)} overlaps x 721 steps: {elapsed:.2f} s   target <= 0.5 s   {'ok' if elapsed <= 0.5 else 'MISS'}")

    three = load_design(ROOT / "designs/three_tube.toml")
    tubes3 = three.robot.tubes
    t = time.perf_counter()
    m3 = sweep_snaps(tubes3, three.joints.home.rho_mm, [0.0, 0.0, 0.0], np.linspace(5.0, 40.0, 71), 2, 1, rho_max=140.0)  # inner against middle
    elapsed = time.perf_counter() - t
    print(f"3-tube snap map, {len(m3.entries)} overlaps x 721 steps ({len(m3.snapping)} snap): {elapsed:.2f} s   target <= 20 s   {'ok' if elapsed <= 20 else 'MISS'}")


if __name__ == "__main__":
    main()
