"""The interactive pages in a real browser (headless Chromium, driven by Playwright): every bundled design's
review page opens from disk with no console error, its 3-D view and snap map draw, moving the slider to the snap
redraws the shape, a hover on the snap map shows the numbers the page's JSON has for that point, and a hover on a
3-D marker (a tip, a workspace sample) shows what it is.

Chromium is Debian's (``.ci/run`` installs it); these cases skip only where it is missing outside CI."""

import json
import os
import re
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from cannula_cli.cli.app import app
from tests.cli.test_pages import VERDICT_CASES, VERDICT_IDS, _markdown_verdict
from tests.conftest import DESIGNS

pytestmark = pytest.mark.slow
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
SMALL = ("--workspace-samples", "150", "--monte-carlo", "0", "--snap-step", "2")
SHOTS = os.environ.get("CANNULA_SCREENSHOTS")  # a folder to keep the screenshots in, to look at them
SMALLEST_MARKER_PX = 6  # a 3-D marker a pointer finds without hunting for it


@pytest.fixture(scope="module")
def browser():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        sync_playwright = None
    if CHROMIUM is None or sync_playwright is None:
        if os.environ.get("CI"):
            pytest.fail("CI must have Chromium (Debian's chromium package) and the playwright package")
        pytest.skip("no Chromium or playwright on this machine")
    with sync_playwright() as p:
        # as root, in a closed network: no sandbox, and no background connections that would be refused
        instance = p.chromium.launch(executable_path=CHROMIUM, args=[
            "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--no-first-run", "--disable-quic"])
        yield instance
        instance.close()


def _pixels(png: bytes) -> np.ndarray:
    import io

    import matplotlib.image

    return matplotlib.image.imread(io.BytesIO(png), format="png")[..., :3]


def _drawn(png: bytes) -> bool:
    """A screenshot with something on it: many distinct colours, not one flat field."""
    pixels = _pixels(png)
    return float(pixels.std()) > 0.05 and len(np.unique(pixels.reshape(-1, 3).round(2), axis=0)) > 50


def _keep(name: str, png: bytes) -> None:
    if SHOTS:
        os.makedirs(SHOTS, exist_ok=True)
        with open(os.path.join(SHOTS, name), "wb") as f:
            f.write(png)


# each point of the 3-D traces of a name (x, y, z [mm]) and where the page draws it (window px): through the scene's
# camera (model, view and projection of its WebGL plot) onto the scene's rectangle
PROJECT = """([div, name]) => {
    const d = document.getElementById(div), out = [];
    const times = (m, v) => [0, 1, 2, 3].map(i => m[i] * v[0] + m[4 + i] * v[1] + m[8 + i] * v[2] + m[12 + i] * v[3]);
    for (const trace of d._fullData.filter(t => t.name === name)) {
        const scene = d._fullLayout[trace.scene]._scene, camera = scene.glplot.cameraParams, scale = scene.dataScale;
        const box = scene.container.getBoundingClientRect();
        trace.x.forEach((x, k) => {
            const q = times(camera.projection, times(camera.view, times(camera.model,
                [x * scale[0], trace.y[k] * scale[1], trace.z[k] * scale[2], 1])));
            out.push([box.left + (1 + q[0] / q[3]) / 2 * box.width, box.top + (1 - q[1] / q[3]) / 2 * box.height,
                      x, trace.y[k], trace.z[k]]);
        });
    }
    return out;
}"""


def hover_a_3d_marker(page, div: str, name: str) -> tuple[np.ndarray, str]:
    """Move the pointer onto the marker of the 3-D traces ``name`` farthest on screen from every other 3-D marker
    of the figure (so that none covers it); its x, y, z [mm] and the hover label's text, "" if none shows."""
    from playwright.sync_api import TimeoutError as NoLabel

    page.locator(f"#{div}").scroll_into_view_if_needed()
    page.wait_for_timeout(300)
    points = np.array(page.evaluate(PROJECT, [div, name]))
    names = page.evaluate(f"() => [...new Set(document.getElementById('{div}')._fullData"
                          ".filter(t => t.type === 'scatter3d' && t.mode.includes('markers')).map(t => t.name))]")
    every = np.concatenate([np.array(page.evaluate(PROJECT, [div, other])).reshape(-1, 5) for other in names])
    distance = np.sort(np.linalg.norm(points[:, None, :2] - every[None, :, :2], axis=-1), axis=1)
    # the nearest but itself (a ring round it is at 0: never the one chosen)
    k = int(np.argmax(distance[:, 1])) if distance.shape[1] > 1 else 0
    page.mouse.move(float(points[k, 0]) - 40, float(points[k, 1]) - 40)
    page.mouse.move(float(points[k, 0]), float(points[k, 1]), steps=4)
    try:
        page.wait_for_selector(f"#{div} .hovertext", timeout=3000)
    except NoLabel:
        return points[k, 2:], ""
    return points[k, 2:], page.locator(f"#{div} .hovertext").first.text_content()


def assert_names_the_tip(shown: str, tip: np.ndarray, tips: dict[str, list]) -> None:
    """The hover label ``shown`` over the tip at ``tip`` names each configuration there and gives the tip."""
    here = [label for label, at in tips.items() if np.allclose(at, tip, atol=1e-6)]
    assert here, (tip, tips)
    assert all(label in shown for label in here), (here, shown)
    assert f"tip ({tip[0]:.2f}, {tip[1]:.2f}, {tip[2]:.2f}) mm" in shown, shown


def assert_3d_markers_are_large_enough(page) -> None:
    """Every 3-D marker on the page at least ``SMALLEST_MARKER_PX`` across."""
    sizes = page.evaluate("() => [...document.querySelectorAll('.js-plotly-plot')].flatMap(d => d._fullData"
                          ".filter(t => t.type === 'scatter3d' && t.mode.includes('markers'))"
                          ".map(t => [d.id, t.name, Math.min(...[].concat(t.marker.size))]))")
    assert sizes and all(size >= SMALLEST_MARKER_PX for _, _, size in sizes), sizes


@pytest.mark.parametrize("name", ["webster2008", "three_tube"])
def test_the_review_page_works_in_a_browser(browser, tmp_path, name):
    result = CliRunner().invoke(app, ["review", str(DESIGNS / f"{name}.toml"), *SMALL, "--html", "--json", "-q",
                                      "--reports-dir", str(tmp_path)])
    assert result.exit_code == 0, result.output
    page_path = tmp_path / name / "review.html"
    text = page_path.read_text()
    data = json.loads(re.search(r'id="cannula-data">(.*?)</script>', text, re.S).group(1).replace("<\\/", "</"))
    page = browser.new_page(viewport={"width": 1300, "height": 900})
    errors, requests = [], []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("request", lambda r: requests.append(r.url))
    page.goto(page_path.as_uri())
    page.wait_for_function("() => document.querySelectorAll('.js-plotly-plot').length > 0 && "
                           "[...document.querySelectorAll('.js-plotly-plot')].every(d => d._fullLayout)")
    page.wait_for_timeout(1000)
    assert errors == []
    assert all(url.startswith("file://") for url in requests), requests  # nothing from the network

    # the 3-D view and the snap map draw
    for div in ["shapes"] + [m for m in re.findall(r'id="(snap-map-[0-9-]+)"', text)]:
        element = page.locator(f"#{div}")
        element.scroll_into_view_if_needed()
        shot = element.screenshot()
        _keep(f"{name}_{div}.png", shot)
        assert _drawn(shot), div

    # a hover on a 3-D marker shows what it is: a configuration's tip, a workspace sample
    tip, shown = hover_a_3d_marker(page, "shapes", "tips (hover for each)")
    _keep(f"{name}_shapes_hover.png", page.locator("#shapes").screenshot())
    assert_names_the_tip(shown, tip, {label: record["tip_mm"] for label, record in data["configurations"].items()})
    sample, shown = hover_a_3d_marker(page, "workspace", "reached from home")
    _keep(f"{name}_workspace_hover.png", page.locator("#workspace").screenshot())
    assert "snap margin" in shown or "no fold within a turn" in shown, shown
    assert f"tip ({sample[0]:.2f}, {sample[1]:.2f}, {sample[2]:.2f}) mm" in shown, shown
    assert_3d_markers_are_large_enough(page)

    # the slider: the waypoint before the snap, then the one after it; the shape changes and the page says so
    sweep = data["sweep"]
    assert sweep is not None and sweep["snaps"], "every bundled design snaps somewhere in its snap map"
    after = sweep["snaps"][0]["after_waypoint"] + 1
    path = page.locator("#path")
    path.scroll_into_view_if_needed()

    def move_slider_to(step: int) -> bytes:
        ticks = page.locator("#path .slider-tick-rect")
        rail = page.locator("#path .slider-rail-touch-rect").bounding_box()
        box = ticks.nth(step).bounding_box()
        page.mouse.click(box["x"] + box["width"] / 2, rail["y"] + rail["height"] / 2)
        page.wait_for_timeout(600)
        assert page.evaluate("() => document.getElementById('path')._fullLayout.sliders[0].active") == step
        return path.screenshot()

    before_shot = move_slider_to(after - 1)
    after_shot = move_slider_to(after)
    _keep(f"{name}_path_before_snap.png", before_shot)
    _keep(f"{name}_path_after_snap.png", after_shot)
    assert _drawn(before_shot) and _drawn(after_shot)
    difference = np.abs(_pixels(before_shot) - _pixels(after_shot)).max(axis=-1)
    assert (difference > 0.1).mean() > 0.002  # the shape and the marker moved
    note = page.evaluate("() => document.getElementById('path')._fullLayout.annotations[0].text")
    assert "snapped" in note and f"{sweep['snaps'][0]['tip_jump_mm']:.1f} mm" in note

    # a hover on the snap map shows that point's numbers
    div = re.findall(r'id="(snap-map-[0-9-]+)"', text)[0]
    cells = data["snap_maps"][0]["map"]
    k = next(i for i, e in enumerate(cells) if e["snap_alpha_deg"] is not None and i >= len(cells) // 2)
    page.locator(f"#{div}").scroll_into_view_if_needed()
    x, y = page.evaluate(f"""() => {{
        const d = document.getElementById('{div}'), L = d._fullLayout, r = d.getBoundingClientRect();
        return [r.left + L._size.l + L.xaxis.l2p({cells[k]['l2_mm']}), r.top + L._size.t + L.yaxis.l2p({cells[k]['snap_alpha_deg']})];
    }}""")
    page.mouse.move(x, y)
    page.wait_for_selector(f"#{div} .hovertext", timeout=5000)
    shown = page.locator(f"#{div} .hovertext").first.text_content()
    _keep(f"{name}_{div}_hover.png", page.locator(f"#{div}").screenshot())
    cell = cells[k]
    for key, words, spec in (("l2_mm", "overlap", ".2f"), ("snap_alpha_deg", "snap going up", ".2f"),
                             ("return_alpha_deg", "snap coming back", ".2f"),
                             ("energy_released_mJ", "energy released", ".3g"), ("tip_jump_mm", "tip jump", ".2f")):
        assert f"{words} {cell[key]:{spec}}" in shown, (key, shown)  # an energy to three significant digits
    page.close()


@pytest.mark.parametrize("command, args, stem, opening", VERDICT_CASES, ids=VERDICT_IDS)
def test_each_commands_page_opens_with_its_verdict_in_a_browser(browser, tmp_path, command, args, stem, opening):
    """The page of fk, bifurcation --sweep, calibrate and diagnose opens, with no console error, on the verdict
    sentence and headline table of its markdown report, seen at the top of the window, and its figures draw."""
    result = CliRunner().invoke(app, [str(a) for a in args] + ["--html", "--report", "-q", "--reports-dir", str(tmp_path)])
    assert result.exit_code == 0, result.output
    folder = tmp_path / stem.split("/")[0]
    report = (folder / ("fk.md" if command == "fk" else f"{stem.split('/')[1]}.md")).read_text()
    sentence, rows = _markdown_verdict(report)
    assert sentence.startswith(opening)
    page = browser.new_page(viewport={"width": 1300, "height": 900})
    errors = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto((tmp_path / f"{stem}.html").as_uri())
    page.wait_for_function("() => [...document.querySelectorAll('.js-plotly-plot')].every(d => d._fullLayout)")
    page.wait_for_timeout(500)
    assert errors == []
    assert page.locator("h2").first.text_content() == "Verdict"
    verdict = page.locator("p.verdict")
    assert verdict.text_content() == sentence
    box = verdict.bounding_box()
    assert box is not None and box["y"] + box["height"] < 900  # in the first screen, above every figure
    cells = page.locator("#section-verdict table tbody tr").evaluate_all(
        "rows => rows.map(r => [...r.querySelectorAll('td')].map(c => c.textContent))")
    assert cells == rows
    shot = page.screenshot(full_page=True)
    _keep(f"{command}_page.png", shot)
    for div in page.evaluate("() => [...document.querySelectorAll('.js-plotly-plot')].map(d => d.id)"):
        element = page.locator(f"#{div}")
        element.scroll_into_view_if_needed()
        assert _drawn(element.screenshot()), div
    page.close()


def test_a_hover_on_a_tip_of_the_fk_page_names_the_configuration(browser, tmp_path):
    """fk --configs draws every configuration as lines beyond eight: a hover on a tip names the configurations
    there, with their joint values and the tip the page's JSON has for them."""
    result = CliRunner().invoke(app, ["fk", str(DESIGNS / "three_tube.toml"), "--configs",
                                      str(DESIGNS.parent / "examples" / "three_tube_path.csv"), "--html", "-q",
                                      "--reports-dir", str(tmp_path)])
    assert result.exit_code == 0, result.output
    page_path = tmp_path / "three_tube" / "fk.html"
    data = json.loads(re.search(r'id="cannula-data">(.*?)</script>', page_path.read_text(), re.S).group(1)
                      .replace("<\\/", "</"))
    page = browser.new_page(viewport={"width": 1300, "height": 900})
    page.goto(page_path.as_uri())
    page.wait_for_function("() => [...document.querySelectorAll('.js-plotly-plot')].every(d => d._fullLayout)")
    page.wait_for_timeout(1000)
    tip, shown = hover_a_3d_marker(page, "shapes", "tips (hover for each)")
    _keep("fk_shapes_hover.png", page.locator("#shapes").screenshot())
    records = {rec["label"]: rec for rec in data["configurations"]}
    assert_names_the_tip(shown, tip, {label: rec["tip_mm"] for label, rec in records.items()})
    here = next(rec for rec in records.values() if np.allclose(rec["tip_mm"], tip, atol=1e-6))
    assert f"alpha = [{', '.join(f'{a:g}' for a in here['alpha_deg'])}] deg" in shown, shown
    assert_3d_markers_are_large_enough(page)
    page.close()
