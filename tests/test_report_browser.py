"""report.html in a real browser (Debian's chromium-headless-shell driven by Playwright), at 1280 px and on a phone.

Skipped where no such browser is installed; `.ci/run` installs it.
"""

from __future__ import annotations

import shutil

import pytest
from conftest import ROOT

from ftcollide.robot.load import load_model
from ftcollide.run import RunOptions, run_pipeline

BROWSER = shutil.which("chromium-headless-shell") or shutil.which("chromium")
playwright = pytest.importorskip("playwright.sync_api")
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(BROWSER is None, reason="no chromium-headless-shell (apt-get install it)")]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "out"
    run_pipeline(ROOT / "samples" / "logs" / "demo.parquet", load_model(ROOT / "samples" / "models" / "aubo_i5.toml"),
                 out, ROOT / "samples" / "logs" / "demo_truth.csv", options=RunOptions(events_mcap=False))
    return out / "report.html"


@pytest.mark.parametrize("screen", ["desktop-1280", "phone-390"])
def test_the_report_reads_on_every_screen_without_errors_requests_or_overflow(report, screen):
    url = report.as_uri()
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=BROWSER, args=["--no-sandbox"])
        if screen == "phone-390":
            context = browser.new_context(viewport={"width": 390, "height": 844}, device_scale_factor=3,
                                          is_mobile=True, has_touch=True)
        else:
            context = browser.new_context(viewport={"width": 1280, "height": 900})
        page = context.new_page()
        errors, requests = [], []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("request", lambda r: requests.append(r.url))
        page.goto(url)
        page.wait_for_load_state("load")
        assert errors == []
        assert [u for u in requests if not u.startswith("data:")] == [url]  # self-contained: the file alone
        width = page.evaluate("document.documentElement.scrollWidth")
        assert width <= page.evaluate("window.innerWidth")  # nothing overflows the page sideways
        images = page.evaluate("""[...document.images].map(i => ({ok: i.complete && i.naturalWidth > 0,
                                   w: i.getBoundingClientRect().width, alt: i.alt}))""")
        assert len(images) >= 6 and all(i["ok"] and i["w"] > 0 for i in images)
        assert all(len(i["alt"]) > 20 for i in images)  # they say what they show
        assert page.evaluate("document.querySelector('meta[name=viewport]') !== null")
        browser.close()
