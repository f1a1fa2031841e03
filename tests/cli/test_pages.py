"""`--html` on fk, bifurcation, path, calibrate and diagnose: a page beside the report that loads nothing from the network
and carries the numbers the command prints with --json (the browser checks are in tests/browser)."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cannula_cli.cli.app import app
from tests.conftest import DESIGNS, ROOT

MEASURED = ROOT / "examples" / "webster2008_measured.csv"
SNAPS = ROOT / "tests" / "data" / "table1_bifurcation.csv"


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
    ("bifurcation", ["bifurcation", DESIGNS / "webster2008.toml", "--sweep", "--step", "4"], "webster2008/bifurcation_sweep.html",
     ["snap-map", "path"]),
    ("bifurcation-fit", ["bifurcation", DESIGNS / "webster2008.toml", "--fit", SNAPS],
     "webster2008/bifurcation_fit_table1_bifurcation.html", ["beta-fit"]),
    ("path", ["path", DESIGNS / "webster2008.toml", "--to", "30,0,40,270"], "webster2008/path_home_to_30_0_40_270.html",
     ["path"]),
    pytest.param("calibrate", ["calibrate", DESIGNS / "webster2008.toml", MEASURED], "webster2008/calibration_webster2008_measured.html",
                 ["measured-1"], marks=pytest.mark.slow),
    pytest.param("diagnose", ["diagnose", DESIGNS / "webster2008.toml", MEASURED, "--max-steps", "1"],
                 "webster2008/diagnosis_webster2008_measured.html", ["ladder", "measured-1"], marks=pytest.mark.slow),
]


@pytest.mark.parametrize("command, args, page, figures", CASES,
                         ids=[case.values[0] if hasattr(case, "values") else case[0] for case in CASES])
def test_the_page_carries_the_commands_numbers(tmp_path, command, args, page, figures):
    payload = _run(tmp_path, *args)
    assert payload["page"] == str(tmp_path / page)
    text, data = _page(tmp_path, page)
    for key, value in payload.items():
        if key != "page":
            assert data[key] == value, key
    for div in figures:
        assert f'id="{div}"' in text


def _markdown_verdict(report: str) -> tuple[str, list[list[str]]]:
    """The sentence and the table rows of a markdown report's opening Verdict section."""
    assert report.split("\n## ")[1].startswith("Verdict"), "the report opens with its verdict"
    section = report.split("## Verdict\n\n", 1)[1].split("\n## ", 1)[0]
    sentence, table = section.split("\n\n", 1)
    rows = [[cell.strip().replace("\\|", "|") for cell in line.strip().strip("|").split(" | ")]
            for line in table.strip().splitlines()[2:]]
    return sentence, rows


def _page_verdict(text: str) -> tuple[str, list[list[str]]]:
    """The sentence and the table rows of a page's first section, which must be its verdict."""
    import html

    first = re.search(r'<section id="section-([^"]+)"><h2>[^<]*</h2>\n(.*?)\n</section>', text, re.S)
    assert first.group(1) == "verdict", "the page opens with its verdict"
    sentence = html.unescape(re.search(r'<p class="verdict">(.*?)</p>', first.group(2), re.S).group(1))
    rows = [[html.unescape(c) for c in re.findall(r"<td>(.*?)</td>", row, re.S)]
            for row in re.findall(r"<tr>(.*?)</tr>", first.group(2).split("<tbody>", 1)[1], re.S)]
    return sentence, rows


VERDICT_CASES = [
    ("fk", ["fk", DESIGNS / "three_tube.toml", "--configs", ROOT / "examples" / "three_tube_path.csv"], "three_tube/fk",
     "18 configurations under the transmission model"),
    ("bifurcation", ["bifurcation", DESIGNS / "webster2008.toml", "--sweep", "--step", "4"], "webster2008/bifurcation_sweep",
     "Tube 2 (wire) snaps against tube 1 (tube)"),
    ("bifurcation-fit", ["bifurcation", DESIGNS / "webster2008.toml", "--fit", SNAPS],
     "webster2008/bifurcation_fit_table1_bifurcation", "Beta fitted to 7 observed snaps"),
    ("path", ["path", DESIGNS / "webster2008.toml", "--to", "30,0,40,270"], "webster2008/path_home_to_30_0_40_270",
     "Safe path found: 4 waypoints"),
    pytest.param("calibrate", ["calibrate", DESIGNS / "webster2008.toml", MEASURED],
                 "webster2008/calibration_webster2008_measured", "The transmission model: mean tip error",
                 marks=pytest.mark.slow),
    pytest.param("diagnose", ["diagnose", DESIGNS / "webster2008.toml", MEASURED, "--max-steps", "1"],
                 "webster2008/diagnosis_webster2008_measured", "Recommended: angle_offset.", marks=pytest.mark.slow),
]


VERDICT_IDS = [case.values[0] if hasattr(case, "values") else case[0] for case in VERDICT_CASES]


@pytest.mark.parametrize("command, args, stem, opening", VERDICT_CASES, ids=VERDICT_IDS)
def test_the_page_opens_with_the_reports_verdict_and_headline_table(tmp_path, command, args, stem, opening):
    """The markdown report and the page open with one verdict sentence and one headline table, cell for cell."""
    result = CliRunner().invoke(app, [str(a) for a in args] + ["--html", "--report", "-q", "--reports-dir", str(tmp_path)])
    assert result.exit_code == 0, result.output
    report = next(p for p in (tmp_path / stem.split("/")[0]).glob("*.md")
                  if p.stem == Path(stem).name or (command == "fk" and p.name == "fk.md")).read_text()
    sentence, rows = _markdown_verdict(report)
    assert sentence.startswith(opening), sentence
    assert (sentence, rows) == _page_verdict((tmp_path / f"{stem}.html").read_text())
    assert rows and all(len(row) > 1 for row in rows)


def test_a_sweep_and_a_fit_open_with_one_verdict_of_both(tmp_path):
    """bifurcation --sweep --fit: the report and its page open with the sweep's verdict and then the fit's, their
    rows one table, cell for cell the same."""
    args = ["bifurcation", DESIGNS / "webster2008.toml", "--sweep", "--step", "8", "--fit", SNAPS]
    result = CliRunner().invoke(app, [str(a) for a in args] + ["--html", "--report", "-q", "--reports-dir", str(tmp_path)])
    assert result.exit_code == 0, result.output
    stem = tmp_path / "webster2008" / "bifurcation_sweep_fit_table1_bifurcation"
    sentence, rows = _markdown_verdict(stem.with_suffix(".md").read_text())
    assert sentence.startswith("Tube 2 (wire) snaps against tube 1 (tube)") and " Beta fitted to 7 observed snaps" in sentence
    names = [row[0] for row in rows]
    assert "critical overlap" in names and "beta fitted [1/m] (95 % interval)" in names
    assert (sentence, rows) == _page_verdict(stem.with_suffix(".html").read_text())


HOSTILE = ['tube<script>alert(3)</script>', 'wire" onmouseover="alert(4)" x="', "a & b </script><img src=x onerror=alert(5)>"]


class _Elements(__import__("html.parser").parser.HTMLParser):
    """Every element of a page with its attributes, and the text inside each script element."""

    def __init__(self):
        super().__init__()
        self.elements, self.scripts, self._in_script = [], [], None

    def handle_starttag(self, tag, attrs):
        self.elements.append((tag, dict(attrs)))
        if tag == "script":
            self._in_script = dict(attrs)
            self.scripts.append([dict(attrs), ""])

    def handle_endtag(self, tag):
        if tag == "script":
            self._in_script = None

    def handle_data(self, data):
        if self._in_script is not None:
            self.scripts[-1][1] += data


def assert_runs_only_its_own_code(page):
    parsed = _Elements()
    parsed.feed(page.read_text())
    for tag, attrs in parsed.elements:
        assert tag not in ("img", "a", "iframe", "object", "embed"), (page, tag, attrs)
        assert not any(name.lower().startswith("on") for name in attrs), (page, tag, attrs)
    for attrs, text in parsed.scripts:
        if attrs:  # the plotly library beside the page, and the page's data
            assert attrs in ({"src": "plotly.min.js"}, {"type": "application/json", "id": "cannula-data"}), (page, attrs)
        else:  # a figure: plotly's own call, its data a JSON literal with < and > escaped
            assert text.strip().startswith("window.PLOTLYENV") and "Plotly.newPlot" in text, (page, text[:200])
            assert "<" not in text and ">" not in text.replace("=>", ""), (page, text[:200])


def hostile_design(tmp_path):
    text = (DESIGNS / "webster2008.toml").read_text()
    text = text.replace('name = "webster2008"', 'name = "hostile"').replace(
        'description = "', 'description = "<script>alert(1)</script> & ', 1)
    text = text.replace('name = "tube"', f'name = {json.dumps(HOSTILE[0])}', 1).replace(
        'name = "wire"', f'name = {json.dumps(HOSTILE[1])}', 1).replace('name = "nitinol"', f'name = {json.dumps(HOSTILE[2])}', 1)
    design = tmp_path / "hostile.toml"
    design.write_text(text)
    return design


def test_names_from_a_design_file_reach_a_markdown_report_as_text(tmp_path):
    """A markdown viewer renders raw HTML: outside code, no < of a user's name may open a tag."""
    design = hostile_design(tmp_path)
    for command in (["review", str(design)], ["fk", str(design), "--alpha", "0,150", "--report"]):
        result = CliRunner().invoke(app, command + ["-q", "--reports-dir", str(tmp_path)])
        assert result.exit_code == 0, result.output
    for report in (tmp_path / "hostile").glob("*.md"):
        text = re.sub(r"```.*?```", "", report.read_text(), flags=re.S)
        text = re.sub(r"`[^`\n]*`", "", text)
        assert "alert(" in report.read_text()  # the names are there
        assert not re.search(r"<[A-Za-z/!?]", text), (report.name, re.search(r".{30}<[A-Za-z/!?].{30}", text))


@pytest.mark.parametrize("command, page", [
    (["review", "{design}", "--html"], "hostile/review.html"),
    (["fk", "{design}", "--alpha", "0,150", "--html"], "hostile/fk.html"),
    (["bifurcation", "{design}", "--sweep", "--step", "8", "--html"], "hostile/bifurcation_sweep.html"),
])
def test_names_from_a_design_file_reach_a_page_as_text_never_as_code(tmp_path, command, page):
    design = hostile_design(tmp_path)
    args = [str(design) if a == "{design}" else a for a in command]
    result = CliRunner().invoke(app, args + ["-q", "--reports-dir", str(tmp_path)])
    assert result.exit_code == 0, result.output
    written = (tmp_path / page).read_text()
    assert "alert(3)" in written or "alert(4)" in written  # the names are there, as text
    assert_runs_only_its_own_code(tmp_path / page)


def _plotly_figure(text: str, div: str) -> tuple[list[dict], dict]:
    """The traces and layout a page hands ``Plotly.newPlot`` for ``div``."""
    start = re.search(r'Plotly\.newPlot\(\s*"' + re.escape(div) + r'",\s*', text).end()
    decoder = json.JSONDecoder()
    traces, end = decoder.raw_decode(text, start)
    layout, _ = decoder.raw_decode(text, text.index("{", end))
    return traces, layout


def _values(array) -> np.ndarray:
    """A plotly array as numbers: a list, or the typed array plotly writes numpy's as ({"dtype", "bdata"})."""
    if isinstance(array, dict):
        import base64

        return np.frombuffer(base64.b64decode(array["bdata"]), dtype=np.dtype(array["dtype"])).astype(float)
    return np.array(array, dtype=float)


def _margin_axis(text: str) -> tuple[np.ndarray, str, list[str], list[tuple[str, float]]]:
    """The path view's margin against its x axis: the x of each waypoint, the axis title, the slider's labels, and
    each snap's line (the waypoint it comes before, its x)."""
    traces, layout = _plotly_figure(text, "path")
    margin = next(t for t in traces if t.get("name") == "snap margin [deg]")
    snaps = [(t["name"].split(":")[0].removeprefix("snap before "), float(_values(t["x"])[0])) for t in traces
             if t.get("name", "").startswith("snap before ")]
    return (_values(margin["x"]), layout["xaxis"]["title"]["text"],
            [step["label"].removesuffix(" (just snapped)") for step in layout["sliders"][0]["steps"]], snaps)


def test_the_path_views_x_axis_is_the_quantity_its_slider_shows(tmp_path):
    """A turn through a snap: the margin's x axis is the rotation the slider names each frame by ("185 deg"), the
    snap drawn between the frames it falls between; a path of named configurations (fk --configs) or a planned
    path: the length along it in cannula path's metric [mm], recomputed from the joint values."""
    from cannula_cli.specs.loading import load_design

    _run(tmp_path, "bifurcation", DESIGNS / "webster2008.toml", "--sweep", "--step", "4")
    x, title, labels, snaps = _margin_axis((tmp_path / "webster2008" / "bifurcation_sweep.html").read_text())
    assert title == "rotation of tube 2 (wire) against tube 1 (tube) [deg]"
    assert labels[0] == "home" and x[1:] == pytest.approx([float(label.removesuffix(" deg")) for label in labels[1:]])
    assert snaps and all(x[labels.index(label) - 1] <= at <= x[labels.index(label)] for label, at in snaps)

    configs = ROOT / "examples" / "three_tube_path.csv"
    payload = _run(tmp_path, "fk", DESIGNS / "three_tube.toml", "--configs", configs)
    x, title, labels, snaps = _margin_axis(Path(payload["page"]).read_text())
    assert title == "length along the path [mm] (0.2 mm per deg of rotation)"
    home = load_design(DESIGNS / "three_tube.toml").joints.home
    joints = np.vstack([np.concatenate([home.rho_mm, home.alpha_deg])]
                       + [np.loadtxt(configs, delimiter=",", skiprows=1, usecols=range(1, 7))[:, [0, 2, 4, 1, 3, 5]]])
    steps = np.diff(joints, axis=0) * np.array([1, 1, 1, 0.2, 0.2, 0.2])
    assert labels[0] == "home" and x == pytest.approx(np.concatenate([[0.0], np.cumsum(np.linalg.norm(steps, axis=1))]))
    assert len(snaps) == len(payload["snaps"]) and len({at for _, at in snaps}) == len(snaps)  # two in one segment apart
    assert all(x[labels.index(label) - 1] <= at <= x[labels.index(label)] for label, at in snaps)

    payload = _run(tmp_path, "path", DESIGNS / "webster2008.toml", "--to", "30,0,40,270")
    x, title, labels, _ = _margin_axis(Path(payload["page"]).read_text())
    assert title == "length along the path [mm] (0.2 mm per deg of rotation)"
    assert x[0] == 0.0 and np.all(np.diff(x) >= 0) and x[-1] == pytest.approx(payload["path"]["length"])
