"""Tolerance speed (issue: tolerance). Run: python benchmarks/bench_tolerance.py [--write]"""

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from page import ROOT, Figures  # noqa: E402

from cannula_cli.analysis.tolerance import (propagate_linear, propagate_monte_carlo, quantities_from_design,  # noqa: E402
                                            snap_yield, tip_spread)
from cannula_cli.specs.loading import load_design  # noqa: E402

figures = Figures("bench_tolerance", "Tolerances")
q = quantities_from_design(load_design(ROOT / "designs/webster2008.toml"))
t = time.process_time(); lin = propagate_linear(q); a = time.process_time() - t
figures.add("linear propagation, eqs. (12)-(13)", f"{1e3 * a:.2f} ms", "milliseconds", a < 0.01)
t = time.process_time(); propagate_monte_carlo(lin, 100_000, 0); b = time.process_time() - t
figures.add("100,000 Monte Carlo samples of the parameters", f"{b:.2f} s", "about 1 s", b < 1.5)
t = time.process_time(); tip_spread(q, 1000, 0); c = time.process_time() - t
figures.add("tip spread, 1,000 samples x 2 distinct configurations through fk (every sample's path in one batch)",
            f"{c:.1f} s", "a few seconds", c < 5)
snap_yield(q, 20, 0)  # load the compiled loop
t = time.process_time(); y = snap_yield(q, 2000, 1); d = time.process_time() - t
rate = 2000 / d
figures.add("snap-yield screening, 2 tubes at full overlap, 2,000 tolerance samples (closed form where it decides)",
            f"{rate:,.0f} samples/s (snap-free share {y.share:.3f})", ">= 1,000 samples/s", rate >= 1000)
figures.finish()
