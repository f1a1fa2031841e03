"""Calibration speed (issue: calibrate). Run: python benchmarks/bench_calibrate.py [--write]

A paper-sized calibration: 26 configurations, 3 markers, the transmission
model, b1, b2 and the six nuisance parameters, on simulated data; then the
same at 100 and 1,000 configurations (random joint values inside the limits,
each visited from the last), to show the cost is linear in the data; and the
command on the tracked 3-tube example. CPU time.
"""

import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from page import ROOT, Figures  # noqa: E402

sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from cannula_cli.analysis.calibration import CalibrationOptions, calibrate  # noqa: E402
from cannula_cli.specs.loading import load_design  # noqa: E402
from cannula_cli.specs.measurements import read_measurements  # noqa: E402
from tests.conftest import hidden_prototype  # noqa: E402
from tests.simulated import paper_protocol, simulate, write_measurements  # noqa: E402

figures = Figures("bench_calibrate", "Calibration")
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
    figures.add(f"{mechanics} calibration, 26 configurations x 3 markers, {len(result.parameters)} + 6 parameters "
                f"(best of 3; {result.evaluations} model evaluations)", f"{best:.2f} s", f"{target:g} s", best <= target)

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
    figures.add(f"transmission calibration, {count:,} configurations x 3 markers ({spent / count * 1e3:.1f} ms per "
                f"configuration; {result.evaluations} model evaluations)", f"{spent:.2f} s",
                "-" if target is None else f"{target:g} s", None if target is None else spent <= target)

before = resource.getrusage(resource.RUSAGE_CHILDREN)
subprocess.run([str(Path(sys.executable).with_name("cannula")), "calibrate", str(ROOT / "designs/three_tube.toml"),
                str(ROOT / "examples/three_tube_tracked.csv"), "--json", "-q"], capture_output=True, check=True)
after = resource.getrusage(resource.RUSAGE_CHILDREN)
cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
figures.add("`cannula calibrate` of the tracked 3-tube example (36 configurations, 216 poses, two sessions), orientation "
            "weight estimated and each session held out, a whole process", f"{cpu:.1f} s")
figures.finish()
