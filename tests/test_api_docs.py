"""docs/api.md runs: every python block, in order, in one namespace, from the repository's top folder."""

import os
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"^```python\n(.*?)^```", re.M | re.S)


def test_every_example_of_the_api_page_runs(capsys):
    text = (ROOT / "docs" / "api.md").read_text()
    blocks = BLOCK.findall(text)
    assert len(blocks) >= 8
    namespace: dict = {}
    here = os.getcwd()
    os.chdir(ROOT)
    try:
        for k, code in enumerate(blocks):
            exec(compile(code, f"docs/api.md block {k + 1}", "exec"), namespace)
    finally:
        os.chdir(here)
    printed = capsys.readouterr().out
    assert "recommended: ['angle_offset']" in printed
