"""The Study page in Chromium: build a study from the form (case count shown before starting),
start it, watch it complete on the study runner ``qftlab serve`` started (one Dask worker), see the
results: a box per controller, P(J1 > 1) against scale, the scatter and the worst cases."""

from __future__ import annotations

import pytest
from browser_helpers import shot, sign_in
from support.procs import wait_for

pytestmark = pytest.mark.browser


def test_study_page_builds_runs_and_shows_results(page, lab):
    sign_in(page, lab)
    page.wait_for_selector("#who")
    page.goto(lab.base + "/#/study")
    page.wait_for_selector("#study-form")
    page.uncheck("#study-controller input[value=model-qft]")
    page.fill("input[name=scales]", "0.2, 0.4")
    page.fill("input[name=duration]", "4")
    page.fill("input[name=samples]", "4")
    page.fill("input[name=name]", "browser study")
    # 1 record x 2 scales x 2 controllers x (4 + nominal) plants
    wait_for(lambda: page.text_content("#study-count").startswith("20 cases"), 10, "the case count")
    assert "about" in page.text_content("#study-count")
    shot(page, "study-form")
    page.get_by_role("button", name="Start study").click()
    page.wait_for_selector("#study-progress")
    wait_for(lambda: page.text_content("#study-state") == "completed", 300, "the study to complete",
             interval=0.5)
    page.wait_for_selector('#study-results[data-drawn="20"]')        # the final draw, all cases
    page.wait_for_selector("#study-box .main-svg")
    page.wait_for_selector("#study-fragility .main-svg")
    page.wait_for_selector("#study-scatter .main-svg")
    assert page.locator("#study-box .box").count() == 2              # one box per controller
    rows = page.locator("#study-worst-table tr")
    assert rows.count() == 11                                         # header + the 10 worst
    assert "20 / 20 cases" in page.text_content("#study-progress")
    frag = page.evaluate("() => document.getElementById('study-fragility').data.map(t => t.x)")
    assert frag == [[0.2, 0.4], [0.2, 0.4]]
    page.select_option("#study-index", "J3")
    page.wait_for_function("() => document.getElementById('study-box').layout.title.text.startsWith('J3')")
    shot(page, "study-results")
