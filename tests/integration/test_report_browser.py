"""ins-gnss report in a real headless Chromium (the system's, driven by Playwright; no browser
is downloaded): no JavaScript error, the map and every panel rendered, the time axis shared, a
screenshot that is not blank.

Offline the map's background tiles fail to load: a failed request for a tile, and the console
line the browser or the map library writes about it, are ignored; every other console error
and every uncaught exception (page 'pageerror') fails the test.

    INS_GNSS_WRITE_SCREENSHOT=1 python -m pytest -q tests/integration/test_report_browser.py

also writes the README's screenshot, docs/report.png (otherwise the test writes nothing in the
repository)."""
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("plotly")

from ins_gnss import report  # noqa: E402
from support.report_run import simulated_run  # noqa: E402

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
REPO = Path(__file__).resolve().parents[2]
SCREENSHOT = REPO / "docs" / "report.png"
VIEWPORT = {"width": 1280, "height": 900}
# a request for a map tile or style resource on a tile server (offline: they fail)
TILE_URL = re.compile(r"https?://[^\s'\"]*(?:tile|basemaps|openmaptiles|cartocdn)[^\s'\"]*",
                      re.IGNORECASE)

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH (apt-get install -y "
                                                "chromium); the browser test needs the "
                                                "system's Chromium"),
]


def _tile_noise(message, failed_tiles) -> bool:
    """A console error about a map tile that could not be fetched: its source location is a
    tile URL, or its text names one (the map library's 'AJAXError: Failed to fetch URL')."""
    url = (message.location or {}).get("url", "")
    if TILE_URL.fullmatch(url) or url in failed_tiles:
        return True
    return any(TILE_URL.fullmatch(u) for u in TILE_URL.findall(message.text)) and (
        "Failed to fetch" in message.text or "Failed to load resource" in message.text)


def _map_draws_the_track(page, seconds=30.0) -> bool:
    """Whether the middle of the map (between its legend and its colour bar: the WebGL canvas
    alone) shows the track within `seconds`: more than 20 colours there (the sigma colour
    scale, the rejected fixes, the outage band) on what is a blank background offline."""
    import io

    from PIL import Image

    for _ in range(int(seconds / 0.5)):
        with Image.open(io.BytesIO(page.locator("#map").screenshot())) as image:
            w, h = image.size
            middle = np.asarray(image.convert("RGB").crop((int(0.25 * w), int(0.15 * h),
                                                           int(0.8 * w), int(0.85 * h))))
        if len(np.unique(middle.reshape(-1, 3), axis=0)) > 20:
            return True
        page.wait_for_timeout(500)
    return False


@pytest.fixture(scope="module")
def page_file(tmp_path_factory):
    folder = tmp_path_factory.mktemp("report_browser")
    files = simulated_run(folder)
    out = folder / "report.html"
    written = report.write_report(files["solution"], out, truth_csv=files["truth"],
                                  gnss_csv=files["gnss"], quality_csv=files["quality"],
                                  forward_csv=files["forward"])
    return written


def test_the_report_renders_in_headless_chromium(page_file, tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api",
                                   reason="playwright (the test extra) is not installed")
    errors, console_errors, failed_tiles = [], [], set()
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport=VIEWPORT)
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.on("requestfailed", lambda r: failed_tiles.add(r.url)
                    if TILE_URL.fullmatch(r.url) else errors.append(f"request failed: {r.url}"))
            page.on("console", lambda m: console_errors.append(m) if m.type == "error" else None)
            page.goto(page_file.path.resolve().as_uri(), wait_until="load", timeout=120_000)
            page.wait_for_function(
                "() => ['map', 'panels'].every(id => { const gd = document.getElementById(id);"
                " return gd && gd._fullLayout && gd._fullData; })"
                " && document.querySelectorAll('#map canvas').length > 0"
                " && document.querySelectorAll('#panels .scatterlayer .trace').length > 0",
                timeout=120_000)
            page.locator("#map").scroll_into_view_if_needed()
            assert _map_draws_the_track(page), "the map's canvas stayed blank for 30 s"
            dom = page.evaluate("""() => {
                const map = document.getElementById('map');
                const panels = document.getElementById('panels');
                const canvas = document.querySelector('#map canvas');
                return {
                  mapTraces: map._fullData.length, panelTraces: panels._fullData.length,
                  subplots: document.querySelectorAll('#panels .cartesianlayer > g.subplot').length,
                  yaxes: Object.keys(panels._fullLayout).filter(k => /^yaxis\\d*$/.test(k)).length,
                  svgTraces: document.querySelectorAll('#panels .scatterlayer .trace').length,
                  canvas: canvas ? [canvas.width, canvas.height] : null,
                  summaryRows: document.querySelectorAll('#summary tr').length,
                  xlabel: panels._fullLayout['xaxis' + (Object.keys(panels._fullLayout)
                      .filter(k => /^xaxis\\d*$/.test(k)).length || '')].title.text,
                };
            }""")
            figures = page_file.figures
            assert dom["mapTraces"] == len(figures["map"].data)
            assert dom["panelTraces"] == len(figures["panels"].data)
            assert dom["subplots"] == dom["yaxes"] == len(page_file.panel_titles)
            assert dom["svgTraces"] == len(figures["panels"].data)
            assert dom["canvas"] is not None and min(dom["canvas"]) > 100
            assert dom["summaryRows"] == len(page_file.summary) + 1          # and the header
            assert dom["xlabel"].startswith("time since t0 = ")
            # one time axis: zooming one panel zooms them all
            ranges = page.evaluate("""async () => {
                const gd = document.getElementById('panels');
                await Plotly.relayout(gd, {'xaxis.range': [10, 20]});
                return Object.keys(gd._fullLayout).filter(k => /^xaxis\\d*$/.test(k))
                             .map(k => gd._fullLayout[k].range);
            }""")
            assert len(ranges) == len(page_file.panel_titles)
            assert all(r == pytest.approx([10, 20]) for r in ranges)
            page.evaluate("() => Plotly.relayout(document.getElementById('panels'), "
                          "{'xaxis.autorange': true})")
            # a click in the map's legend (show the GNSS fixes): plotly re-plots the map, and
            # offline its promise fails on the tiles again; the page handles that, no error
            fixes = page.locator("#map .legend .traces", has_text="GNSS fixes")
            shown = ("() => document.getElementById('map')._fullData.some(t => "
                     "t.name.startsWith('GNSS fixes') && t.visible === VISIBLE)")
            fixes.click()
            page.wait_for_function(shown.replace("VISIBLE", "true"))
            fixes.click()                                  # and hidden again
            page.wait_for_function(shown.replace("VISIBLE", "'legendonly'"))
            page.wait_for_timeout(500)
            page.mouse.move(0, 0)                          # no hover state in the picture
            page.wait_for_timeout(500)
            shot = tmp_path / "page.png"
            page.locator("#map").scroll_into_view_if_needed()
            assert _map_draws_the_track(page)
            top = page.evaluate("() => document.getElementById('map').getBoundingClientRect()"
                                ".top + window.scrollY")
            page.screenshot(path=str(shot), full_page=True,
                            clip={"x": 0, "y": top, "width": VIEWPORT["width"], "height": 1500})
        finally:
            browser.close()
    assert errors == []
    unexpected = [f"{m.text} ({(m.location or {}).get('url', '')})" for m in console_errors
                  if not _tile_noise(m, failed_tiles)]
    assert unexpected == []
    from PIL import Image

    with Image.open(shot) as image:
        rgb = np.asarray(image.convert("RGB"))
        assert rgb.shape[0] >= 1400 and rgb.shape[1] == VIEWPORT["width"]
        assert rgb.std() > 20.0                                      # not a blank canvas
        assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 50       # track colours, curves
        if os.environ.get("INS_GNSS_WRITE_SCREENSHOT") == "1":
            small = image.convert("RGB").resize((960, 1125), Image.LANCZOS)
            small.quantize(colors=128, method=Image.Quantize.MEDIANCUT).save(
                SCREENSHOT, optimize=True)
