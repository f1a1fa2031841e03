"""Reading a design must stay light: no numba, no matplotlib (issue 15; `cannula check` in CI imports only this)."""

import subprocess
import sys


def test_loading_a_design_imports_neither_numba_nor_matplotlib():
    out = subprocess.run([sys.executable, "-X", "importtime", "-c", "import cannula_cli.specs.loading"],
                         capture_output=True, text=True, check=True)
    modules = {line.split("|")[-1].strip().split(".")[0] for line in out.stderr.splitlines() if "|" in line}
    assert "cannula_cli" in modules
    assert "numba" not in modules and "matplotlib" not in modules
