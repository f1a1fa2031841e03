"""Each command imports only what its work needs: a cold start pays for every module it loads (scipy.stats
alone costs 0.4 s), so the modules a command must not load are listed here and checked in a fresh process."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from tests.conftest import DESIGNS, ROOT

CANNULA = ("cannula_cli.cli", "cannula_cli.core", "cannula_cli.specs", "cannula_cli.analysis", "cannula_cli.reports")
NUMERICS = ("numpy", "scipy", "numba", "matplotlib", "plotly")
ROD_MODEL = "cannula_cli.core.cosserat"
FITS = ("scipy.stats", "scipy.optimize")

# (command line, modules it must not load: a name forbids the module and everything under it)
BUDGETS = [
    (["--help"], NUMERICS + tuple(m for m in CANNULA if m != "cannula_cli.cli")),
    (["fk", "--help"], NUMERICS),
    (["fk", "design.toml"], ("scipy", "numba", "matplotlib", "plotly", ROD_MODEL, "cannula_cli.analysis.bifurcation")),
    (["fk", "design.toml", "--report"], FITS + ("numba", "plotly", ROD_MODEL)),
    (["fk", "design.toml", "--html"], ("scipy", "numba", "matplotlib", ROD_MODEL)),
    (["check", "design.toml"], ("scipy", "numba", "matplotlib", "plotly", ROD_MODEL)),
    (["tolerance", "design.toml"], FITS + ("matplotlib", "plotly", ROD_MODEL)),
    (["bifurcation", "design.toml", "--sweep", "--step", "2"], FITS + ("matplotlib", "plotly", ROD_MODEL)),
    (["ik", "design.toml", "--target", "0,20,90"], FITS + ("matplotlib", "plotly", ROD_MODEL)),
    (["calibrate", "design.toml", "measured.csv"], ("scipy.stats", "matplotlib", "plotly", ROD_MODEL)),
] + [([command, "--help"], ("scipy", "numba", "matplotlib", "plotly"))
     for command in ("ik", "path", "optimize", "check", "bifurcation", "tolerance", "calibrate", "compare", "diagnose",
                     "review", "plan", "simulate", "effects")]

RUN = """
import json, sys
sys.argv = ["cannula"] + json.loads(sys.argv[1])
try:
    from cannula_cli.cli.app import main
    main()
except SystemExit:
    pass
print("MODULES=" + json.dumps(sorted(sys.modules)))
"""


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("budget")
    shutil.copy(DESIGNS / "webster2008.toml", folder / "design.toml")
    lines = (ROOT / "examples" / "webster2008_measured.csv").read_text().splitlines()[:40]
    (folder / "measured.csv").write_text("\n".join(lines) + "\n")
    return folder


def loaded_modules(args: list[str], folder) -> list[str]:
    done = subprocess.run([sys.executable, "-c", RUN, json.dumps(args)], cwd=folder, capture_output=True, text=True,
                          timeout=120)
    line = next((x for x in done.stdout.splitlines() if x.startswith("MODULES=")), None)
    assert line is not None, done.stderr[-2000:]
    return json.loads(line.removeprefix("MODULES="))


def over_budget(modules: list[str], forbidden) -> list[str]:
    """The forbidden names of which a module is loaded (the name itself or a module under it).

    >>> over_budget(["numpy", "scipy.stats._stats_py", "scipyx"], ("scipy.stats", "scipy.linalg", "scipy"))
    ['scipy.stats', 'scipy']
    """
    return [f for f in forbidden if any(m == f or m.startswith(f + ".") for m in modules)]


@pytest.mark.parametrize("args, forbidden", BUDGETS, ids=[" ".join(a) for a, _ in BUDGETS])
def test_a_command_loads_only_what_its_work_needs(args, forbidden, folder):
    extra = over_budget(loaded_modules(args, folder), forbidden)
    assert not extra, f"cannula {' '.join(args)} loaded {', '.join(extra)}, outside its budget"
