"""Robust design optimisation speed (issue 17). Run: python benchmarks/bench_optimize.py

CPU time (time.process_time), so other load on the machine does not count; evaluations in this process
(no pool), so the figure is the work itself.
- ``cannula optimize`` on examples/snapping_prototype.toml: a 2-tube design, 3 decision variables,
  20 targets, 1,000 tolerance samples (search screened on 200). Target: at most 5 minutes.
- Monte Carlo snap screening (``tolerance.snap_yield``): tolerance samples per second, transmission model,
  full overlap, 2 tubes. Target: at least 1,000 per second.
"""

import time
from pathlib import Path

from cannula_cli.analysis.optimize import Settings, design_variables, optimize_design
from cannula_cli.analysis.tolerance import quantities_from_design, snap_yield
from cannula_cli.specs.loading import load_design
from cannula_cli.specs.paths import read_targets_csv

ROOT = Path(__file__).resolve().parents[1]
design = load_design(ROOT / "examples/snapping_prototype.toml")
targets = tuple(read_targets_csv(ROOT / "examples/snapping_prototype_targets.csv"))
variables = design_variables(design)
settings = Settings(targets=targets, samples=1000, seed=0, snap_free=True)

snap_yield(quantities_from_design(design), 50, seed=0)  # the compiled kernels load once
started = time.process_time()
result = optimize_design(design, variables, settings)
spent = time.process_time() - started
print(f"optimize, 3 variables, {len(targets)} targets, 1000 samples: {spent:.1f} s CPU "
      f"({len(result.history)} candidates screened; yield {result.start.yield_share:.3f} -> {result.best.yield_share:.3f})"
      f"   target <= 300 s: {'met' if spent <= 300 else 'MISSED'}")

webster = load_design(ROOT / "designs/webster2008.toml")
quantities = quantities_from_design(webster)
started = time.process_time()
screen = snap_yield(quantities, 2000, seed=1)
rate = 2000 / (time.process_time() - started)
print(f"snap screening (2 tubes, full overlap): {rate:,.0f} samples/s   target >= 1,000/s: {'met' if rate >= 1000 else 'MISSED'}")
