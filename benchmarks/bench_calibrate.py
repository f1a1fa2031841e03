"""Calibration speed (issue: calibrate). Run: python benchmarks/bench_calibrate.py

A paper-sized calibration: 26 configurations, 3 markers, the transmission
model, b1, b2 and the six nuisance parameters, on simulated data; then the
same at 100 and 1,000 configurations (random joint values inside the limits,
each visited from the last), to show the cost is linear in the data.
CPU time (time.process_time).
"""

import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cannula_cli.analysis.calibration import CalibrationOptions, calibrate  # noqa: E402
from cannula_cli.specs.loading import load_design  # noqa: E402
from cannula_cli.specs.measurements import read_measurements  # noqa: E402
from tests.conftest import hidden_prototype  # noqa: E402
from tests.simulated import paper_protocol, simulate, write_measurements  # noqa: E402

design = load_design(ROOT / "designs/webster2008.toml")
with tempfile.TemporaryDirectory() as folder:
    path = write_measurements(Path(folder) / "shape.csv", simulate(hidden_prototype(), paper_protocol(), noise_mm=0.5, seed=1))
    data = read_measurements(design, path)
for mechanics, target in (("transmission", 1.0), ("rigid", 1.0)):
    times = []
    for _ in range(3):
        t = time.process_time()
        result = calibrate(design, data, CalibrationOptions(mechanics))
        times.append(time.process_time() - t)
    best = min(times)
    print(f"{mechanics} calibration, 26 configurations x 3 markers, {len(result.parameters)} + 6 parameters: "
          f"{best:.2f} s (best of 3; {result.evaluations} model evaluations)   target: {target:g} s   {'ok' if best <= target else 'MISS'}")

import numpy as np  # noqa: E402

rng = np.random.default_rng(2)
for count, target in ((100, None), (1000, 20.0)):
    visits = [(f"c{k}", (30.0, float(rng.uniform(40.0, 100.0))), (float(rng.uniform(-90.0, 90.0)), float(rng.uniform(-180.0, 180.0))))
              for k in range(count)]
    with tempfile.TemporaryDirectory() as folder:
        path = write_measurements(Path(folder) / "many.csv", simulate(hidden_prototype(), visits, noise_mm=0.5, seed=3))
        many = read_measurements(design, path)
    t = time.process_time()
    result = calibrate(design, many, CalibrationOptions("transmission"))
    spent = time.process_time() - t
    verdict = "-" if target is None else f"target: {target:g} s   {'ok' if spent <= target else 'MISS'}"
    print(f"transmission calibration, {count} configurations x 3 markers: {spent:.2f} s ({spent / count * 1e3:.1f} ms per "
          f"configuration; {result.evaluations} model evaluations)   {verdict}")
