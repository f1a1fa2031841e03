"""The performance page: every benchmark prints its figures beside their targets and, run with ``--write``,
puts its own table into docs/performance.md between its markers (``<!-- bench_x: begin -->`` and ``end``),
so that the page holds the latest figures of each benchmark and nothing else."""

from __future__ import annotations

import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "performance.md"


def cpu_of(fn, repeat: int = 3) -> float:
    """Best CPU time of ``repeat`` runs [s] (the machine is shared: wall time would count other load)."""
    times = []
    for _ in range(repeat):
        started = time.process_time()
        fn()
        times.append(time.process_time() - started)
    return min(times)


def paired_cpu_of(first, second, rounds: int = 5) -> tuple[float, float]:
    """Best CPU times [s] of two jobs timed in turn, ``rounds`` times each: a figure set beside its floor sees
    the same state of a shared machine (run one after the other, a load that comes and goes would bias the
    ratio)."""
    times_first, times_second = [], []
    for _ in range(rounds):
        for job, times in ((first, times_first), (second, times_second)):
            started = time.process_time()
            job()
            times.append(time.process_time() - started)
    return min(times_first), min(times_second)


class Figures:
    """One benchmark's figures: ``add`` prints each beside its target; ``finish`` writes the table with
    ``--write``."""

    def __init__(self, name: str, title: str):
        self.name, self.title = name, title
        self.rows: list[tuple[str, str, str]] = []

    def add(self, figure: str, measured: str, target: str = "-", met: bool | None = None) -> None:
        verdict = "" if met is None else ("   ok" if met else "   MISS")
        print(f"{figure}: {measured}   target: {target}{verdict}", flush=True)
        word = "" if met is None else (" (met)" if met else " (missed)")
        self.rows.append((figure, measured, target + word))

    def finish(self) -> None:
        if "--write" not in sys.argv:
            return
        begin, end = f"<!-- {self.name}: begin -->", f"<!-- {self.name}: end -->"
        command = " ".join(["python", f"benchmarks/{self.name}.py"] + [a for a in sys.argv[1:] if a != "--write"])
        table = ["", f"## {self.title}", "", f"`{command}`, {time.strftime('%Y-%m-%d')}, CPU time on "
                 f"{platform.machine()} ({platform.python_implementation()} {platform.python_version()}):", "",
                 "| figure | measured | target |", "|---|---|---|"]
        table += [f"| {a} | {b} | {c} |" for a, b, c in self.rows] + [""]
        text = PAGE.read_text()
        if begin in text:
            head, rest = text.split(begin)
            _, tail = rest.split(end)
        else:
            head, tail = text.rstrip("\n") + "\n\n", "\n"
        PAGE.write_text(head + begin + "\n".join(table) + end + tail)
        print(f"written to {PAGE.relative_to(ROOT)}")
