"""Diagnosis speed (issues: diagnose, diagnosis you can trust). Run: python benchmarks/bench_diagnose.py [--quick] [--write]

Data sets simulated with torsion in the curved sections (the distributed model), 0.1 mm noise:
the paper's protocol (26 configurations, tip, end1 and a base fiducial), and 60 and 100
configurations with 5 markers drawn across the joint limits. Each is diagnosed with every
candidate and 5-fold cross-validation, then with the candidates that need no rod-model solve.
Times are CPU seconds of this process and the candidate workers (the machine is shared), with
wall-clock beside them; targets from the issues.
"""

import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from page import ROOT, Figures  # noqa: E402

sys.path.insert(0, str(ROOT))

from cannula_cli.analysis.diagnosis import diagnose  # noqa: E402
from cannula_cli.specs.loading import load_design  # noqa: E402
from cannula_cli.specs.measurements import read_measurements  # noqa: E402
from tests.simulated import paper_protocol, simulate, write_measurements  # noqa: E402


def cpu_seconds() -> float:
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def spread_protocol(count: int, seed: int):
    rng = np.random.default_rng(seed)
    visits = []
    for k in range(count):
        rho = (30.0, float(rng.uniform(40.0, 100.0)))
        visits.append((f"c{k}", rho, (float(rng.uniform(-90, 90)), float(rng.uniform(-180, 180)))))
    return visits


figures = Figures("bench_diagnose", "Diagnosis")
design = load_design(ROOT / "designs/webster2008.toml")
cheap = ["precurvature", "lengths", "angle_offset", "stiffness", "backlash"]
cases = [("paper protocol, 26 configurations x 3 markers", paper_protocol(), ("tip", "end1", "s=15"), 5.0)]
if "--quick" not in sys.argv:
    five = ("tip", "end1", "s=15", "s=60", "s=100")
    cases += [("60 configurations x 5 markers", spread_protocol(60, 1), five, 20.0),
              ("100 configurations x 5 markers", spread_protocol(100, 2), five, 40.0)]
for name, visits, markers, target in cases:
    with tempfile.TemporaryDirectory() as folder:
        rows = simulate(design.robot.tubes, visits, markers=markers, noise_mm=0.1, seed=3, mechanics="distributed")
        data = read_measurements(design, write_measurements(Path(folder) / "shape.csv", rows))
    for label, pool, goal in (("all candidates", None, target), ("no rod-model candidates", cheap, None)):
        wall, cpu = time.perf_counter(), cpu_seconds()
        result = diagnose(design, data, noise_mm=0.1, candidates=pool)
        wall, cpu = time.perf_counter() - wall, cpu_seconds() - cpu
        figures.add(f"diagnosis, {name}, {label} (recommended: {', '.join(result.recommended) or 'nothing'}; "
                    f"unexplained: {result.unexplained}), CPU of the process and its candidate workers, wall beside it",
                    f"{cpu:.1f} s CPU, {wall:.1f} s wall", "-" if goal is None else f"{goal:g} s CPU",
                    None if goal is None else cpu <= goal)
# the rig's effects (issue 43): each added to the cheap pool costs its own fit, and together no more than the sum
rig = ["friction", "precurvature_grade", "stage_wobble", "clearance", "tracker_scale"]
with tempfile.TemporaryDirectory() as folder:
    rows = simulate(design.robot.tubes, paper_protocol(), markers=("tip", "end1", "s=15"), noise_mm=0.1, seed=3,
                    mechanics="distributed")
    data = read_measurements(design, write_measurements(Path(folder) / "shape.csv", rows))


def diagnosis_cpu(pool):
    cpu = cpu_seconds()
    diagnose(design, data, noise_mm=0.1, candidates=pool, workers=1)
    return cpu_seconds() - cpu


base = diagnosis_cpu(cheap)
figures.add("diagnosis, paper protocol, the cheap candidates alone (one process)", f"{base:.2f} s CPU", "-", None)
alone = {}
for effect in rig:
    alone[effect] = diagnosis_cpu(cheap + [effect]) - base
    figures.add(f"  + {effect}: what it adds", f"{alone[effect]:.2f} s CPU", "-", None)
together = diagnosis_cpu(cheap + rig) - base
figures.add("  + all five together: what they add, beside the sum of each alone", f"{together:.2f} s CPU against "
            f"{sum(alone.values()):.2f} s", "<= 1.2 x the sum", together <= 1.2 * sum(alone.values()))
figures.finish()
