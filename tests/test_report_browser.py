"""report.html in a real browser (Debian's chromium-headless-shell driven by Playwright), at 1280 px and on a phone:
the demo's report, a UR5e (vendor meshes) report and the fleet report of a two-log batch.

Skipped where no such browser is installed; `.ci/run` installs it.
"""

from __future__ import annotations

import io
import shutil
from pathlib import Path

import pytest
from conftest import ROOT, UR5E_URDF

from ftcollide.robot.load import load_model
from ftcollide.run import RunOptions, run_pipeline

BROWSER = shutil.which("chromium-headless-shell") or shutil.which("chromium")
playwright = pytest.importorskip("playwright.sync_api")
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("browser"),  # (one worker starts the browser once)
              pytest.mark.skipif(BROWSER is None, reason="no chromium-headless-shell (apt-get install it)")]
SCREENS = {"desktop-1280": {"viewport": {"width": 1280, "height": 900}},
           "phone-390": {"viewport": {"width": 390, "height": 844}, "device_scale_factor": 3, "is_mobile": True,
                         "has_touch": True}}
# every element drawn on the page that reaches past either side of the screen (plotly's off-screen text
# measurer, which it keeps at -10000 px, excepted)
PAST_EDGE = """(() => { const W = window.innerWidth, out = [];
  for (const el of document.body.querySelectorAll('*')) {
    if (el.closest('#js-plotly-tester')) continue;
    const r = el.getBoundingClientRect(), st = getComputedStyle(el);
    if ((r.width === 0 && r.height === 0) || st.visibility === 'hidden' || st.display === 'none') continue;
    if (r.right > W + 0.5 || r.left < -0.5) {
      out.push(el.tagName + ' ' + Math.round(r.left) + '..' + Math.round(r.right));
    }
  } return out; })()"""
FIGURES = """[...document.querySelectorAll('img, .plot, .plot3d, canvas')].filter(e => !e.closest('#js-plotly-tester'))
  .map(e => e.getBoundingClientRect().width)"""


@pytest.fixture(scope="module")
def pages(tmp_path_factory) -> dict[str, str]:
    from simlog import ur5e_mesh_log

    from ftcollide.batch import run_batch

    root = tmp_path_factory.mktemp("report")
    demo = ROOT / "samples" / "logs" / "demo.parquet"
    model = ROOT / "samples" / "models" / "aubo_i5.toml"
    run_pipeline(demo, load_model(model), root / "demo", ROOT / "samples" / "logs" / "demo_truth.csv",
                 options=RunOptions(events_mcap=False))
    ur_log, ur_truth = ur5e_mesh_log(root)
    run_pipeline(ur_log, load_model(UR5E_URDF), root / "ur5e", ur_truth, options=RunOptions(events_mcap=False))
    for name in ("a", "b"):
        shutil.copy(demo, root / f"{name}.parquet")
    batch = run_batch([str(root / "a.parquet"), str(root / "b.parquet")], load_model(model), root / "fleet",
                      use_dask=False)
    return {"demo": (root / "demo" / "report.html").as_uri(), "ur5e": (root / "ur5e" / "report.html").as_uri(),
            "fleet": (batch.fleet / "report.html").as_uri(),
            "batch log": (Path(batch.logs[0].folder) / "report.html").as_uri()}


@pytest.fixture(scope="module")
def browser():
    with playwright.sync_playwright() as p:
        launched = p.chromium.launch(executable_path=BROWSER, args=["--no-sandbox"])
        yield launched
        launched.close()


def _colours(png: bytes) -> int:
    from PIL import Image

    return len(Image.open(io.BytesIO(png)).convert("RGB").getcolors(1 << 24) or [])


@pytest.mark.parametrize(("name", "screen"), [("demo", "desktop-1280"), ("demo", "phone-390"), ("ur5e", "desktop-1280"),
                                              ("fleet", "desktop-1280"), ("fleet", "phone-390"),
                                              ("batch log", "desktop-1280"), ("batch log", "phone-390")])
def test_the_report_fits_every_screen_draws_its_3d_view_and_needs_no_network(pages, browser, screen, name):
    url = pages[name]
    context = browser.new_context(**SCREENS[screen])
    try:
        page = context.new_page()
        errors, requests = [], []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("request", lambda r: requests.append(r.url))
        page.goto(url)
        page.wait_for_load_state("load")
        page.wait_for_timeout(800)
        width = page.evaluate("window.innerWidth")
        assert errors == []
        files = [u for u in requests if not u.startswith("data:")]
        if name == "batch log":  # the batch's one copy of plotly.js, beside its fleet report, by relative path
            assert files == [url, url.rsplit("/", 2)[0] + "/fleet/plotly-gl3d.min.js"]
        else:
            assert files == [url]  # self-contained: the file alone
        assert page.evaluate("document.documentElement.scrollWidth") <= width  # no sideways scroll
        assert page.evaluate(PAST_EDGE) == []
        assert all(w <= width for w in page.evaluate(FIGURES))
        assert page.evaluate("document.querySelector('meta[name=viewport]') !== null")
        if name == "fleet":
            links = page.evaluate("[...document.querySelectorAll('a')].map(a => a.href)")
            assert len(links) == 2 and all(u.endswith("/report.html") for u in links)  # each log's own report
            return
        images = page.evaluate("""[...document.images].map(i => ({ok: i.complete && i.naturalWidth > 0,
                                   w: i.getBoundingClientRect().width, alt: i.alt}))""")
        assert images and all(i["ok"] and i["w"] > 0 and len(i["alt"]) > 20 for i in images)  # they say what they show
        assert page.evaluate("!!document.querySelector('#timeline .main-svg')")  # the timeline is drawn
        view = page.locator("#view3d")
        view.scroll_into_view_if_needed()
        assert page.evaluate("!!document.querySelector('#view3d canvas')")  # a WebGL scene
        before = view.screenshot()
        assert _colours(before) > 50  # drawn: shaded links, not a blank canvas
        box = view.bounding_box()
        assert box is not None
        x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        page.mouse.move(x, y)
        page.mouse.down()
        page.mouse.move(x + 80, y + 40, steps=8)
        page.mouse.up()
        page.wait_for_timeout(300)
        assert view.screenshot() != before  # it turned
    finally:
        context.close()


def test_choosing_an_event_in_the_table_or_the_timeline_brings_up_its_3d_view(pages, browser):
    context = browser.new_context(**SCREENS["desktop-1280"])
    try:
        page = context.new_page()
        page.goto(pages["demo"])
        page.wait_for_load_state("load")
        assert page.evaluate("document.getElementById('event-pick').options.length") == 4
        first = page.locator("#view3d").screenshot()
        page.locator("tr[data-event='e3']").click()
        page.wait_for_timeout(300)
        assert page.evaluate("document.getElementById('event-pick').selectedOptions[0].textContent").startswith("e3")
        assert page.locator("tr.chosen").get_attribute("data-event") == "e3"
        assert page.locator("#view3d").screenshot() != first  # another pose, another link
    finally:
        context.close()


def _red_box(png: bytes) -> tuple[int, int, int, int, int, int] | None:
    """The bounding box (left, top, right, bottom) of the located link's red in a screenshot, and its size."""
    import numpy as np
    from PIL import Image

    im = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    red = (im[..., 0] > 140) & (im[..., 1] < 90) & (im[..., 2] < 80) & (im[..., 0] - im[..., 1] > 80)
    ys, xs = np.nonzero(red)
    if xs.size < 20:
        return None
    return int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max()), im.shape[1], im.shape[0]


@pytest.mark.parametrize("name", ["demo", "ur5e"])
def test_on_a_phone_the_3d_view_frames_the_located_link_of_every_event(pages, browser, name):
    context = browser.new_context(**SCREENS["phone-390"])
    try:
        page = context.new_page()
        page.goto(pages[name])
        page.wait_for_load_state("load")
        view = page.locator("#view3d")
        view.scroll_into_view_if_needed()
        located = page.evaluate("JSON.parse(document.getElementById('collide-data').textContent).events"
                                ".map((e, k) => e.body >= 0 ? k : -1).filter(k => k >= 0)")
        assert located
        for k in located:
            page.select_option("#event-pick", str(k))
            page.wait_for_timeout(400)
            box = _red_box(view.screenshot())
            assert box is not None, f"event {k}: the located link is not drawn in the view"
            left, top, right, bottom, width, height = box
            margin = 0.02 * width  # clear of the view's edges, not cut by them
            assert left > margin and top > margin and right < width - margin and bottom < height - margin, (k, box)
    finally:
        context.close()
