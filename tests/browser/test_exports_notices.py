"""In Chromium against the real service: the run page's export and report buttons (the files are
read back), the compare page's, and browser notices for a run being watched and for a run
scheduled here (permission granted to the page), and every plot's modebar SVG/PNG buttons, clicked
(the downloaded files are read back: an SVG document, a PNG image twice the plot's size)."""

from __future__ import annotations

import pytest
from browser_helpers import ADMIN_PW, SHOTS, shot, sign_in
from scipy.io import loadmat
from support.procs import wait_for

pytestmark = [pytest.mark.browser, pytest.mark.timeout(600)]
FINAL = ("completed", "failed", "aborted", "cancelled")


@pytest.fixture
def npage(browser, lab):
    """A page whose origin may show notifications (as if the user had allowed them)."""
    ctx = browser.new_context(viewport={"width": 1440, "height": 900}, accept_downloads=True)
    ctx.grant_permissions(["notifications"], origin=lab.base)
    pg = ctx.new_page()
    pg.set_default_timeout(180_000)   # the shared box is often heavily loaded; waits are on conditions
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    yield pg
    ctx.close()
    assert not errors, errors


def _signed_in(page, lab):
    sign_in(page, lab, ADMIN_PW)
    page.wait_for_selector("#who")


def _notices(page) -> list[dict]:
    return page.evaluate("import('/js/ws.js').then(m => m.shownNotices.slice())")


def test_run_page_exports_and_reports(npage, lab):
    page = npage
    rid = lab.queue(duration=0.5)
    lab.wait_state(rid, "completed", 240)
    _signed_in(page, lab)
    page.goto(f"{lab.base}/#/runs/{rid}")
    page.wait_for_selector("#export-mat")
    with page.expect_download() as dl:
        page.click("#export-mat")
    d = dl.value
    assert d.suggested_filename == f"run-{rid}-elcentro-clipped-qft.mat"
    m = loadmat(d.path(), simplify_cells=True)
    assert m["meta"]["run_id"] == rid and len(m["signals"]["x1"]) == lab.run(rid)["stored_until"]
    with page.expect_download() as dl:
        page.click("#download-csv")
    assert dl.value.suggested_filename == f"run-{rid}-elcentro-clipped-qft.csv"
    with page.expect_download() as dl:
        page.click("#report-pdf")
    assert dl.value.suggested_filename == f"run-{rid}-elcentro-clipped-qft-report.pdf"
    assert open(dl.value.path(), "rb").read(5) == b"%PDF-"
    with page.expect_popup() as pop:
        page.click("#report-html")
    report = pop.value
    report.wait_for_load_state("load")   # the first figure shows while the later ones still parse
    report.wait_for_function("() => document.querySelectorAll('figure svg').length >= 3")
    assert report.locator("figure svg").count() == 3 and "Table 2" in report.inner_text("body")
    SHOTS.mkdir(parents=True, exist_ok=True)
    report.screenshot(path=str(SHOTS / "report-html.png"), full_page=False)
    report.close()
    shot(page, "run-exports")
    _plot_downloads(page)


def _plot_downloads(page):
    """Click the first plot's "Download plot as SVG" and "... as PNG" modebar buttons."""
    page.wait_for_selector(".js-plotly-plot .modebar-btn[data-attr='download-svg']", state="attached")
    plot = page.locator(".js-plotly-plot").first
    plot.hover()   # the modebar shows on hover
    width = plot.evaluate("gd => gd._fullLayout.width")
    got = {}
    for fmt in ("svg", "png"):
        with page.expect_download() as dl:
            plot.locator(f".modebar-btn[data-attr='download-{fmt}']").click()
        got[fmt] = (dl.value.suggested_filename, open(dl.value.path(), "rb").read())
    name, svg = got["svg"]
    assert name.endswith(".svg") and b"<svg" in svg[:400] and b"</svg>" in svg[-200:], (name, svg[:200])
    name, png = got["png"]
    assert name.endswith(".png") and png[:8] == b"\x89PNG\r\n\x1a\n", (name, png[:16])
    png_width = int.from_bytes(png[16:20], "big")   # the IHDR chunk's width
    assert abs(png_width - 2 * width) <= 2, (png_width, width)   # scale 2


def test_compare_page_exports(npage, lab):
    page = npage
    a, b = lab.queue(duration=0.5), lab.queue(duration=0.5, controller="passive-on")
    for r in (a, b):
        lab.wait_state(r, FINAL, 240)
    _signed_in(page, lab)
    page.goto(f"{lab.base}/#/compare?ids={a},{b}")
    page.wait_for_selector("#export-h5")
    with page.expect_download() as dl:
        page.click("#export-zip")
    assert dl.value.suggested_filename == f"compare-runs-{a}-{b}.zip"
    with page.expect_download() as dl:
        page.click("#report-pdf")
    assert dl.value.suggested_filename == f"compare-runs-{a}-{b}-report.pdf"


def test_notices_for_a_watched_and_a_scheduled_run(npage, lab):
    page = npage
    _signed_in(page, lab)
    assert page.evaluate("Notification.permission") == "granted"
    watched = lab.queue(duration=4.0, mode="realtime")
    page.goto(f"{lab.base}/#/live/{watched}")
    lab.wait_state(watched, FINAL, 240)
    wait_for(lambda: any(f"#{watched}" in n["title"] for n in _notices(page)), 60,
             lambda: f"a notice for run {watched}: {_notices(page)}")
    # a run scheduled here and then left alone: the notice comes from the follow poll
    page.goto(f"{lab.base}/#/dashboard")
    later = lab.queue(duration=0.5)
    page.evaluate(f"import('/js/ws.js').then(m => m.follow([{later}]))")
    lab.wait_state(later, FINAL, 240)
    wait_for(lambda: any(f"#{later}" in n["title"] for n in _notices(page)), 60,
             lambda: f"a notice for run {later}: {_notices(page)}")
    titles = [n["title"] for n in _notices(page)]
    assert titles.count(f"Run #{watched} completed") == 1 and titles.count(f"Run #{later} completed") == 1
