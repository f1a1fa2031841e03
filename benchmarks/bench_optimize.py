"""Robust design optimisation speed (issue 17). Run: python benchmarks/bench_optimize.py [--write]

CPU time (time.process_time), so other load on the machine does not count; evaluations in this process
(no pool), so the figure is the work itself.
- ``cannula optimize`` on examples/snapping_prototype.toml: a 2-tube design, 3 decision variables,
  20 targets, 1,000 tolerance samples (search screened on 200). Target: at most 5 minutes.

The snap screening's own speed is bench_tolerance's.
"""

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from page import ROOT, Figures  # noqa: E402

from cannula_cli.analysis.optimize import Settings, design_variables, optimize_design  # noqa: E402
from cannula_cli.analysis.tolerance import quantities_from_design, snap_yield  # noqa: E402
from cannula_cli.specs.loading import load_design  # noqa: E402
from cannula_cli.specs.paths import read_targets_csv  # noqa: E402

figures = Figures("bench_optimize", "Robust design optimisation")
design = load_design(ROOT / "examples/snapping_prototype.toml")
targets = tuple(read_targets_csv(ROOT / "examples/snapping_prototype_targets.csv"))
variables = design_variables(design)
settings = Settings(targets=targets, samples=1000, seed=0, snap_free=True)

snap_yield(quantities_from_design(design), 50, seed=0)  # the compiled kernels load once
started = time.process_time()
result = optimize_design(design, variables, settings)
spent = time.process_time() - started
figures.add(f"`cannula optimize`'s search on the example: 2 tubes, 3 variables, {len(targets)} targets, 1,000 samples, in one "
            f"process ({len(result.history)} candidates screened; yield {result.start.yield_share:.3f} -> "
            f"{result.best.yield_share:.3f})", f"{spent:.1f} s", "300 s", spent <= 300)
figures.finish()
