"""`--html` on fk, bifurcation, calibrate and diagnose: a page beside the report that loads nothing from the network
and carries the numbers the command prints with --json (the browser checks are in tests/browser)."""

import json
import re

import pytest
from typer.testing import CliRunner

from cannula_cli.cli.app import app
from tests.conftest import DESIGNS, ROOT

MEASURED = ROOT / "examples" / "webster2008_measured.csv"


def _page(folder, name):
    page = folder / name
    text = page.read_text()
    assert re.findall(r'<script src="([^"]+)"', text) == ["plotly.min.js"] and (page.parent / "plotly.min.js").exists()
    assert not re.search(r'(src|href)="(https?:)?//', text)
    blob = re.search(r'<script type="application/json" id="cannula-data">(.*?)</script>', text, re.S).group(1)
    return text, json.loads(blob.replace("<\\/", "</"))


def _run(tmp_path, *args):
    result = CliRunner().invoke(app, [str(a) for a in args] + ["--html", "--json", "-q", "--reports-dir", str(tmp_path)])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


CASES = [
    ("fk", ["fk", DESIGNS / "three_tube.toml", "--configs", ROOT / "examples" / "three_tube_path.csv"], "three_tube/fk.html",
     ["shapes", "path"]),
    ("bifurcation", ["bifurcation", DESIGNS / "webster2008.toml", "--sweep", "--step", "4"], "webster2008/bifurcation.html",
     ["snap-map", "path"]),
    pytest.param("calibrate", ["calibrate", DESIGNS / "webster2008.toml", MEASURED], "webster2008/calibration.html",
                 ["measured-1"], marks=pytest.mark.slow),
    pytest.param("diagnose", ["diagnose", DESIGNS / "webster2008.toml", MEASURED, "--max-steps", "1"],
                 "webster2008/diagnosis.html", ["ladder", "measured-1"], marks=pytest.mark.slow),
]


@pytest.mark.parametrize("command, args, page, figures", CASES, ids=["fk", "bifurcation", "calibrate", "diagnose"])
def test_the_page_carries_the_commands_numbers(tmp_path, command, args, page, figures):
    payload = _run(tmp_path, *args)
    assert payload["page"] == str(tmp_path / page)
    text, data = _page(tmp_path, page)
    for key, value in payload.items():
        if key != "page":
            assert data[key] == value, key
    for div in figures:
        assert f'id="{div}"' in text


def test_a_page_without_a_sweep_is_refused(tmp_path):
    result = CliRunner().invoke(app, ["bifurcation", str(DESIGNS / "webster2008.toml"), "--fit",
                                      str(ROOT / "tests" / "data" / "table1_bifurcation.csv"), "--html"])
    assert result.exit_code == 2 and "--html" in result.output and "--sweep" in result.output
