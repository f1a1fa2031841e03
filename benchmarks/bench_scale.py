"""Real-rig-sized data (issue: scale). Run: python benchmarks/bench_scale.py [--quick] [--write]

Random configurations of the prototype (designs/webster2008.toml: rho2 in
40-100 mm, alpha1 within +-180 deg, alpha2 within +-360 deg, each visited
from the last, so about half the steps snap), simulated with b1 = 6.0 /m
hidden (the design says 5.22) and 0.1 mm noise, then:

- ``cannula simulate`` of 10,000 and 100,000 configurations x 3 markers;
- reading and validating a 400,000-row measurement file (100,000
  configurations x 4 markers with orientations), in this process;
- ``cannula calibrate`` of 1,000 / 10,000 configurations (tip only), and of the
  100,000 x 4 markers with orientations (not with --quick: about 15 minutes);
  the interval of b1 should narrow as 1/sqrt(N);
- ``cannula diagnose`` of 1,000 configurations x 4 markers with orientations
  and a 6 deg offset of alpha2 hidden as well, every candidate, on the local
  process pool;
- a cold ``cannula calibrate`` of the paper-sized example file.

Each command runs as its own process; its CPU time (user + system, with the
worker processes it waited for) and its peak memory come from the kernel
(os.wait4), printed beside the target. ``--write`` puts the table into its
section of docs/performance.md (``page.Figures``).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from page import ROOT, Figures  # noqa: E402
DESIGN = ROOT / "designs" / "webster2008.toml"
HIDDEN = ["--set", "b1_per_m=6.0", "--noise-mm", "0.1"]


def run(*arguments: str) -> tuple[float, float, str]:
    """(CPU seconds, peak memory [MB], stdout) of one cannula command, run as its own process."""
    process = subprocess.Popen([sys.executable, "-m", "cannula_cli", *arguments], stdout=subprocess.PIPE,
                               stderr=subprocess.DEVNULL, text=True)
    out = process.stdout.read()
    _, status, usage = os.wait4(process.pid, 0)
    process.returncode = os.waitstatus_to_exitcode(status)
    if process.returncode not in (0, 1):
        raise SystemExit(f"cannula {' '.join(arguments)} exited {process.returncode}")
    return usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024, out


READ = """
import time
from cannula_cli.specs.loading import load_design
from cannula_cli.specs.measurements import read_measurements
design = load_design(r"{design}")
started = time.process_time()
data = read_measurements(design, r"{path}")
print(len(data.markers), time.process_time() - started)
"""


def write_path(path: Path, count: int) -> Path:
    rng = np.random.default_rng(2)
    rows = ["config,rho1_mm,alpha1_deg,rho2_mm,alpha2_deg"]
    rows += [f"{k + 1},30,{rng.uniform(-180, 180):.4f},{rng.uniform(40, 100):.4f},{rng.uniform(-360, 360):.4f}"
             for k in range(count)]
    path.write_text("\n".join(rows) + "\n")
    return path


FIGURES = Figures("bench_scale", "Real-rig-sized data")


def line(figure: str, measured: float, target: float | None, unit: str = "s", extra: str = "") -> None:
    FIGURES.add(figure, f"{f'{measured:.3g} {unit}'.strip()}{extra}", "-" if target is None else f"{target:g} {unit}",
                None if target is None else measured <= target)


def main(quick: bool) -> None:
    folder = Path(tempfile.mkdtemp(prefix="cannula_scale_"))
    paths = {n: write_path(folder / f"path{n}.csv", n) for n in (1_000, 10_000, 100_000)}

    for n, target in ((10_000, 5.0), (100_000, 60.0)):
        cpu, memory, _ = run("simulate", str(DESIGN), str(paths[n]), "--markers", "tip,end1,s=15", *HIDDEN,
                             "-o", str(folder / f"sim{n}.csv"), "--quiet")
        line(f"simulate {n:,} configurations x 3 markers, CPU", cpu, target, extra=f" ({memory:.0f} MB peak)")

    big = folder / "tracked100000.csv"
    run("simulate", str(DESIGN), str(paths[100_000]), "--markers", "tip,end1,s=15,s=60", *HIDDEN, "--noise-deg", "0.5",
        "-o", str(big), "--quiet")
    # in a process of its own: this one stays small, so that the commands' peak memory is their own (a child
    # counts its parent's pages until it has started)
    reading = subprocess.run([sys.executable, "-c", READ.format(design=DESIGN, path=big)], capture_output=True, text=True,
                             check=True, cwd=ROOT)
    rows, spent = reading.stdout.split()
    line(f"read and validate {int(rows):,} measurement rows (100,000 configurations x 4 markers with "
         "orientations), CPU", float(spent), 3.0)

    widths = {}
    for n, target in ((1_000, None), (10_000, 60.0)):
        tips = folder / f"tips{n}.csv"
        run("simulate", str(DESIGN), str(paths[n]), "--markers", "tip", *HIDDEN, "-o", str(tips), "--quiet")
        cpu, memory, out = run("calibrate", str(DESIGN), str(tips), "--json", "--quiet")
        b1 = json.loads(out)["parameters"]["b1_per_m"]
        widths[n] = b1["ci95_high"] - b1["ci95_low"]
        line(f"calibrate {n:,} configurations x tip (b1, b2, frame), CPU", cpu, target,
             extra=f" ({memory:.0f} MB peak; b1 {b1['value']:.4f} ({b1['ci95_low']:.4f}-{b1['ci95_high']:.4f}), 6.0 hidden)")
    line("b1's 95 % interval, 1,000 configurations against 10,000: times as wide", widths[1_000] / widths[10_000], None,
         "", extra=f" (1/sqrt(N) says {np.sqrt(10):.2f})")

    # a 6 deg zero offset of the wire's rotation hidden too: the design model cannot reach the noise, so every
    # candidate is fitted
    tracked = folder / "tracked1000.csv"
    run("simulate", str(DESIGN), str(paths[1_000]), "--markers", "tip,end1,s=15,s=60", *HIDDEN, "--set",
        "alpha2_offset_deg=6", "--noise-deg", "0.5", "-o", str(tracked), "--quiet")
    cpu, memory, out = run("diagnose", str(DESIGN), str(tracked), "--noise-mm", "0.1", "--json", "--quiet")
    line("diagnose 1,000 configurations x 4 markers with orientations, every candidate, CPU with its workers", cpu, 120.0,
         extra=f" ({memory:.0f} MB peak; recommended: {', '.join(json.loads(out)['recommended']) or 'nothing'})")

    cpu, _, _ = run("calibrate", str(DESIGN), str(ROOT / "examples" / "webster2008_measured.csv"), "--quiet")
    line("a cold calibrate of examples/webster2008_measured.csv (31 configurations, 3 markers), CPU", cpu, 1.0)

    if not quick:
        cpu, memory, out = run("calibrate", str(DESIGN), str(big), "--json", "--quiet")
        b1 = json.loads(out)["parameters"]["b1_per_m"]
        line("calibrate 100,000 configurations x 4 markers with orientations, CPU", cpu / 60, 4.0, "min",
             extra=f" (b1 {b1['value']:.4f} ({b1['ci95_low']:.4f}-{b1['ci95_high']:.4f}), 6.0 hidden)")
        line("... its peak memory", memory / 1024, 2.0, "GB")
    FIGURES.finish()
    shutil.rmtree(folder)


if __name__ == "__main__":
    main("--quick" in sys.argv)
