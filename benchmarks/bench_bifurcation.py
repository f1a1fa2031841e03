"""Snap-map speed (issue: bifurcation): 71 overlaps x 1-degree steps up to 360 and back, CPU time.

Run: python benchmarks/bench_bifurcation.py [--write]
"""

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from page import ROOT, Figures  # noqa: E402

from cannula_cli.analysis.bifurcation import sweep_snaps  # noqa: E402
from cannula_cli.specs.loading import load_design  # noqa: E402


def main():
    figures = Figures("bench_bifurcation", "Snap maps")
    webster = load_design(ROOT / "designs/webster2008.toml")
    tubes = webster.robot.tubes
    overlaps = np.arange(15.0, 86.0, 1.0)  # 71 overlaps
    sweep_snaps(tubes, [30.0, 40.0], [0.0, 0.0], overlaps[:2], 1, 0, rho_max=218.5)  # load the compiled loop
    t = time.process_time()
    m = sweep_snaps(tubes, [30.0, 40.0], [0.0, 0.0], overlaps, 1, 0, rho_max=218.5)
    elapsed = time.process_time() - t
    figures.add(f"2-tube snap map, {len(m.entries)} overlaps x 721 steps", f"{elapsed:.2f} s", "0.5 s", elapsed <= 0.5)

    three = load_design(ROOT / "designs/three_tube.toml")
    tubes3 = three.robot.tubes
    t = time.process_time()
    m3 = sweep_snaps(tubes3, three.joints.home.rho_mm, [0.0, 0.0, 0.0], np.linspace(5.0, 40.0, 71), 2, 1, rho_max=140.0)  # inner against middle
    elapsed = time.process_time() - t
    figures.add(f"3-tube snap map, {len(m3.entries)} overlaps x 721 steps ({len(m3.snapping)} snap)", f"{elapsed:.2f} s",
                "20 s", elapsed <= 20)
    figures.finish()


if __name__ == "__main__":
    main()
