"""Calibration speed (issue: calibrate). Run: python benchmarks/bench_calibrate.py

A paper-sized calibration: 26 configurations, 3 markers, the transmission
model, b1, b2 and the six nuisance parameters, on simulated data.
"""

import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cannula_cli.analysis.calibration import calibrate  # noqa: E402
from cannula_cli.specs.loading import load_design  # noqa: E402
from cannula_cli.specs.measurements import read_measurements  # noqa: E402
from tests.conftest import hidden_prototype  # noqa: E402
from tests.simulated import paper_protocol, simulate, write_measurements  # noqa: E402

design = load_design(ROOT / "designs/webster2008.toml")
with tempfile.TemporaryDirectory() as folder:
    path = write_measurements(Path(folder) / "shape.csv", simulate(hidden_prototype(), paper_protocol(), noise_mm=0.5, seed=1))
    data = read_measurements(design, path)
for mechanics, target in (("transmission", 2.0), ("rigid", 2.0)):
    times = []
    for _ in range(3):
        t = time.perf_counter()
        result = calibrate(design, data, mechanics)
        times.append(time.perf_counter() - t)
    best = min(times)
    print(f"{mechanics} calibration, 26 configurations x 3 markers, {len(result.parameters)} + 6 parameters: "
          f"{best:.2f} s (best of 3; {result.evaluations} model evaluations)   target: {target:g} s   {'ok' if best <= target else 'MISS'}")
