"""Tolerance speed (issue: tolerance). Run: python benchmarks/bench_tolerance.py"""

import time
from pathlib import Path

from cannula_cli.analysis.tolerance import propagate_linear, propagate_monte_carlo, quantities_from_design, tip_spread
from cannula_cli.specs.loading import load_design

q = quantities_from_design(load_design(Path(__file__).resolve().parents[1] / "designs/webster2008.toml"))
t = time.process_time(); lin = propagate_linear(q); a = time.process_time() - t
print(f"linear propagation: {1e3 * a:.2f} ms   target: milliseconds   {'ok' if a < 0.01 else 'MISS'}")
t = time.process_time(); propagate_monte_carlo(lin, 100_000, 0); b = time.process_time() - t
print(f"100,000 Monte Carlo samples of the parameters: {b:.2f} s   target: about 1 s   {'ok' if b < 1.5 else 'MISS'}")
t = time.process_time(); tip_spread(q, 1000, 0); c = time.process_time() - t
print(f"tip spread, 1,000 samples x 2 distinct configurations through fk: {c:.1f} s   target: a few seconds   {'ok' if c < 5 else 'MISS'}"
      " (every sample's path in one batch, each with its own tubes)")

from cannula_cli.analysis.tolerance import snap_yield  # noqa: E402

snap_yield(q, 20, 0)  # load the compiled loop
t = time.process_time(); y = snap_yield(q, 2000, 1); d = time.process_time() - t
rate = 2000 / d
print(f"snap-yield screening, 2 tubes at full overlap, 2,000 tolerance samples: {rate:,.0f} samples/s "
      f"(snap-free share {y.share:.3f})   target: >= 1,000 samples/s   {'ok' if rate >= 1000 else 'MISS'}")
