"""Diagnosis speed (issue: diagnose). Run: python benchmarks/bench_diagnose.py

A paper-sized data set (Sec. VI-D protocol: 26 configurations, tip, end1 and a
base fiducial) simulated with torsion in the curved sections, diagnosed with
every candidate and 5-fold cross-validation; then the candidates that need no
rod-model solve alone.
"""

import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cannula_cli.analysis.diagnosis import diagnose  # noqa: E402
from cannula_cli.specs.loading import load_design  # noqa: E402
from cannula_cli.specs.measurements import read_measurements  # noqa: E402
from tests.simulated import paper_protocol, simulate, write_measurements  # noqa: E402

design = load_design(ROOT / "designs/webster2008.toml")
with tempfile.TemporaryDirectory() as folder:
    rows = simulate(design.to_core(), paper_protocol(), noise_mm=0.1, seed=3, mechanics="distributed")
    data = read_measurements(design, write_measurements(Path(folder) / "shape.csv", rows))

cheap = ["precurvature", "lengths", "angle_offset", "stiffness"]
for label, pool, target in (("all candidates", None, 120.0), ("candidates with no rod-model solve", cheap, 10.0)):
    stages = []
    t = time.perf_counter()
    result = diagnose(design, data, noise_mm=0.1, candidates=pool, progress=lambda text: stages.append((text, time.perf_counter())))
    total = time.perf_counter() - t
    print(f"diagnosis, 26 configurations x 3 markers, {label}: {total:.1f} s   target: {target:g} s   {'ok' if total <= target else 'MISS'}"
          f"   (recommended: {', '.join(result.recommended) or 'nothing'})")
    for (text, start), (_, end) in zip(stages, stages[1:] + [("end", t + total)]):
        print(f"    {end - start:6.1f} s  {text}")
