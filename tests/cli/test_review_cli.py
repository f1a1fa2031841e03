import json
import shutil

import pytest
from typer.testing import CliRunner

from cannula_cli.cli.app import app

from ..conftest import DESIGNS

runner = CliRunner()
SMALL = ("--workspace-samples", "150", "--monte-carlo", "0", "--snap-step", "4")
SECTIONS = ("## Summary", "## Model", "## Tube set", "## Workspace", "## Shapes at the named configurations",
            "## Snapping", "## Tolerances", "## Strain margins", "## Calibration")


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module", params=["webster2008", pytest.param("three_tube", marks=pytest.mark.slow)])
def reviewed(request, tmp_path_factory):
    folder = tmp_path_factory.mktemp("review")
    design = DESIGNS / f"{request.param}.toml"
    result = run("review", design, *SMALL, "--json", "--html", "--reports-dir", folder)
    assert result.exit_code == 0, result.output
    return design, json.loads(result.stdout)["reviews"][0], folder / request.param


def test_the_review_has_every_section_and_its_plots(reviewed):
    _, payload, folder = reviewed
    text = (folder / "review.md").read_text()
    for heading in SECTIONS:
        assert heading in text
    for png in folder.glob("*.png"):
        assert f"]({png.name})" in text
    assert {"review_tubes.png", "review_workspace.png", "review_shapes.png", "review_tornado.png"} <= {p.name for p in folder.glob("*.png")}
    assert any(p.name.startswith("review_snap_map") for p in folder.glob("*.png"))
    assert text.index("## Summary") < text.index("## Tube set")


def test_review_numbers_are_those_of_the_single_commands(reviewed):
    design, payload, _ = reviewed
    check = json.loads(run("check", design, "--json").stdout)["files"][0]
    assert [(c["rule"], c["passed"], c["message"]) for c in payload["checks"]] == [(r["rule"], r["passed"], r["message"]) for r in check["rules"]]
    tolerance = json.loads(run("tolerance", design, "--samples", "0", "--tip-samples", "0", "--json").stdout)
    for name, r in tolerance["parameters"].items():
        assert payload["tolerance"][name]["low"] == r["low"] and payload["tolerance"][name]["high"] == r["high"]
    for name, rec in payload["configurations"].items():
        args = ("--config", name) if name != "home" else ()
        fk = json.loads(run("fk", design, *args, "--json").stdout)["configurations"][0]
        assert rec["tip_mm"] == fk["tip_mm"] and rec["psi_deg"] == fk["psi_deg"]
    for m in payload["snap_maps"]:
        rotate, against = m["rotate"].split()[1], m["against"].split()[1]
        sweep = json.loads(run("bifurcation", design, "--sweep", "--step", "4", "--rotate", rotate, "--against", against, "--json").stdout)
        assert m["critical_overlap_mm"] == sweep["critical_overlap_mm"]
        assert m["shortest_snapping_overlap_mm"] == sweep["shortest_snapping_overlap_mm"]


def test_the_prototype_review_states_its_snapping(reviewed):
    design, payload, folder = reviewed
    if design.stem != "webster2008":
        pytest.skip("the paper's numbers belong to the prototype")
    assert payload["critical_overlap_mm"] == pytest.approx(28.1, abs=0.05)
    assert payload["snap_free_within_limits"] is False
    assert payload["parameters"]["b1_per_m"] == pytest.approx(5.22, abs=0.005)
    assert "critical overlap 28.1 mm" in (folder / "review.md").read_text()


def test_a_design_that_breaks_a_rule_fails_review_and_check_with_the_same_numbers(tmp_path):
    text = (DESIGNS / "webster2008.toml").read_text().replace("curvature_per_mm = 0.0138", "curvature_per_mm = 0.12")
    bad = tmp_path / "bent.toml"
    bad.write_text(text)
    review = run("review", bad, *SMALL, "--reports-dir", tmp_path / "reports")
    check = run("check", bad)
    assert review.exit_code == 1 and check.exit_code == 1
    line = next(x for x in check.stdout.splitlines() if "strain" in x)
    assert line.startswith(f"{bad}:")
    message = line.split(": strain: ")[1]
    assert "exceeds the recoverable 8 %" in message
    assert message in (tmp_path / "reports" / "webster2008" / "review.md").read_text()
    assert "**FAIL**" in (tmp_path / "reports" / "webster2008" / "review.md").read_text()


@pytest.mark.slow  # a review with a calibration: 10 s
def test_a_design_with_measurements_gets_its_calibration_reviewed(tmp_path, paper_protocol_csv):
    shutil.copy(paper_protocol_csv, tmp_path / "shape.csv")
    text = (DESIGNS / "webster2008.toml").read_text().replace('description = "', 'measurements = ["shape.csv"]\ndescription = "', 1)
    design = tmp_path / "measured.toml"
    design.write_text(text)
    review = json.loads(run("review", design, *SMALL, "--json", "--reports-dir", tmp_path / "reports").stdout)["reviews"][0]
    calibrate = json.loads(run("calibrate", design, tmp_path / "shape.csv", "--json").stdout)
    (entry,) = review["calibration"]
    assert entry["after_mean_tip_error_mm"] == calibrate["after"]["mean_tip_error_mm"]
    assert entry["parameters"] == {k: v["value"] for k, v in calibrate["parameters"].items()}
    assert "## Calibration" in (tmp_path / "reports" / "webster2008" / "review.md").read_text()


def test_an_invalid_design_exits_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text((DESIGNS / "webster2008.toml").read_text().replace("od_mm = 1.60", "od_mm = 2.30"))
    result = run("review", bad, *SMALL, "--reports-dir", tmp_path)
    assert result.exit_code == 2 and "od_mm" in result.stderr


@pytest.mark.slow
def test_a_saved_designs_review_says_where_its_calibration_came_from(tmp_path):
    """A design whose [calibration] table names the file it was fitted on, and no measurements of its own: the
    review says the numbers apply that calibration and where it came from, not only that nothing was fitted."""
    design = tmp_path / "saved.toml"
    design.write_text((DESIGNS / "webster2008.toml").read_text() + '\n[calibration]\nmechanics = "transmission"\n'
                      'parameters = { alpha2_offset_deg = 6.0 }\nmeasurements = "rig_day1.csv"\nmean_tip_error_mm = 0.17\n')
    result = run("review", design, "--reports-dir", tmp_path / "reports", "--quiet")
    assert result.exit_code == 0, result.output
    text = " ".join((tmp_path / "reports" / "webster2008" / "review.md").read_text().split())
    assert "parameters calibrated on `rig_day1.csv` (transmission model, mean tip error 0.17 mm then)" in text


def _page_data(page):
    import re

    text = page.read_text()
    blob = re.search(r'<script type="application/json" id="cannula-data">(.*?)</script>', text, re.S).group(1)
    return text, json.loads(blob.replace("<\\/", "</"))


def _html_tables(text):
    import html
    import re

    return [[[html.unescape(c) for c in re.findall(r"<t[dh]>(.*?)</t[dh]>", row)] for row in re.findall(r"<tr>(.*?)</tr>", t)]
            for t in re.findall(r"<table>(.*?)</table>", text, re.S)]


def _markdown_table(text, heading):
    block = []
    for line in text[text.index(heading):].splitlines():
        if line.startswith("|"):
            block.append(line)
        elif block:
            break
    rows = [[c.strip().replace("**", "").replace("\\|", "|") for c in line.strip("|").split(" | ")] for line in block]
    return [rows[0]] + rows[2:]


def test_the_page_opens_offline_and_has_the_reports_numbers(reviewed):
    """review --html: the page loads nothing from the network (plotly's script beside it), and its numbers are the
    markdown report's and the JSON's: the same rule and configuration rows, the same payload."""
    import re

    _, payload, folder = reviewed
    page = folder / "review.html"
    text, data = _page_data(page)
    assert re.findall(r'<script src="([^"]+)"', text) == ["plotly.min.js"]
    assert (folder / "plotly.min.js").stat().st_size > 1_000_000
    assert not re.search(r'(src|href)="(https?:)?//', text)
    assert page.stat().st_size < 5_000_000
    for key, value in payload.items():
        if key not in ("snap_maps", "page"):
            assert data[key] == value, key
    assert [{k: m[k] for k in payload["snap_maps"][0]} for m in data["snap_maps"]] == payload["snap_maps"]
    markdown = (folder / "review.md").read_text()
    tables = _html_tables(text)
    assert tables[0] == _markdown_table(markdown, "## Summary")
    assert tables[1] == _markdown_table(markdown, "## Shapes at the named configurations")
    # the page states the report's verdict in words: pass or fail, and its key numbers (snapping among them)
    import html

    notes = [html.unescape(n) for n in re.findall(r'<p class="[a-z]+">(.*?)</p>', text.split("</section>")[0], re.S)]
    key = next(line for line in markdown.splitlines() if line.startswith("Key numbers: "))
    assert notes[0].startswith(("PASS: ", "FAIL: ")) and key.replace("**", "").replace("`", "") in notes
    # the snap map's hover values are the bifurcation command's JSON cells
    entry = next(e for e in data["snap_maps"][0]["map"] if e["snap_alpha_deg"] is not None)
    assert {"l2_mm", "snap_alpha_deg", "return_alpha_deg", "energy_released_mJ", "tip_jump_mm",
            "closed_form_snap_alpha_deg"} <= set(entry)
    if data["sweep"] is not None:  # the slider's snap is the snap map's, at the overlap it was taken from
        cell = next(e for e in data["snap_maps"][0]["map"] if e["l2_mm"] == data["sweep"]["l2_mm"])
        snap = data["sweep"]["snaps"][0]
        assert snap["energy_released_mJ"] == pytest.approx(cell["energy_released_mJ"], rel=1e-3)
        # the map places a snap to 5e-5 rad; next to a fold the tube angles move as the square root of the
        # rotation left, sqrt(5e-5) = 7e-3 rad, which moves a tip some 40 mm off the axis by 0.3 mm
        assert snap["tip_jump_mm"] == pytest.approx(cell["tip_jump_mm"], abs=0.5)
