"""The Study page's new buttons in Chromium: "Robustness of this design" prefills a study over a
saved QFT design's template (case count with its vertices), the study runs live (WebSocket),
"Store signals of the 5 worst" stores runs that plot in the run page, "Run this case" queues a
paced run (a perturbed plant only after the user accepts the nominal one)."""

from __future__ import annotations

import httpx
import pytest
from browser_helpers import shot, sign_in
from support.procs import wait_for

pytestmark = pytest.mark.browser


def test_robustness_of_a_design_signals_and_run_this_case(page, lab):
    with lab.client() as c:
        c.timeout = httpx.Timeout(300)          # the toolbox's first evaluation, on a loaded box
        r = c.post("/designs", json={"name": "browser eq39", "description": {"preset": "paper-clipped"}})
        assert r.status_code == 201, r.text
        did = r.json()["id"]
        n_records = c.get("/records").json()["count"]
    sign_in(page, lab)
    page.wait_for_selector("#who")
    page.goto(lab.base + "/#/study")
    page.reload()      # the dashboard's render, still loading after sign-in, would append to this page
    page.wait_for_selector("#study-form")
    page.select_option("#study-design", str(did))
    page.click("#study-robust")
    page.wait_for_function(
        "() => document.getElementById('study-template-note').textContent.includes('vertices')")
    note = page.text_content("#study-template-note")
    assert "c11 → structure.c1" in note and "k11 → structure.k1" in note and "its 4 vertices" in note
    assert page.is_checked("#study-controller input[value=clipped-qft]")
    assert page.is_checked("#study-controller input[value=passive-on]")
    assert not page.is_checked("#study-controller input[value=model-qft]")
    assert page.input_value("input[name=building_pct]") == "0"
    page.fill("input[name=duration]", "2")
    page.fill("input[name=samples]", "1")
    n = n_records * 2 * (1 + 1 + 4)              # records x 2 laws x (nominal + 1 interior + 4 vertices)
    wait_for(lambda: page.text_content("#study-count").startswith(f"{n} cases"), 10, "the case count")
    shot(page, "study-robustness-form")
    page.get_by_role("button", name="Start study").click()
    page.wait_for_selector("#study-progress")
    wait_for(lambda: page.text_content("#study-state") == "completed", 300, "the study to complete",
             interval=0.5)
    page.wait_for_selector(f'#study-results[data-drawn="{n}"][data-final="true"]')
    assert "template.k11" in page.evaluate(
        "() => [...document.querySelectorAll('#study-param option')].map(o => o.value).join(',')")
    page.click("#study-signals")
    page.wait_for_selector("#study-signals-note a.signals-run")
    links = page.locator("#study-signals-note a.signals-run")
    assert links.count() == 5
    page.wait_for_selector("#study-worst-table a.case-run.signals")
    shot(page, "study-signals-stored")
    href = links.first.get_attribute("href")
    run_id = int(href.rsplit("/", 1)[1])
    # the signals run plots in the run page
    page.goto(lab.base + "/" + href)
    page.wait_for_selector(".main-svg")
    run = lab.run(run_id)
    assert run["state"] == "completed" and run["n_steps"] == 4000 and "case" in run["notes"]
    shot(page, "study-signals-run")
    # run this case: one of the worst with a perturbed plant (a template vertex or interior point)
    sid = run["snapshot"]["study"]["id"]
    with lab.client() as c:
        q = {"sort": "J1", "order": "desc", "limit": 10}
        top = c.get(f"/studies/{sid}/cases", params=q).json()["data"]
    idx = next(x["index"] for x in top if x["sample"] != 0)
    page.goto(lab.base + f"/#/study/{sid}")
    row = page.locator(f'#study-worst-table tr:has(td:text-is("{idx}"))')
    row.locator("button.run-case").wait_for()
    page.allowed_status = {422}
    msgs = []

    def accept(d):
        msgs.append(d.message)
        d.accept()

    page.once("dialog", accept)
    row.locator("button.run-case").click()
    row.locator("a.case-run.queued").wait_for()
    assert msgs and "nominal_plant" in msgs[0] and "nominal plant" in msgs[0]
    href = row.locator("a.case-run.queued").get_attribute("href")
    queued = int(href.rsplit("/", 1)[1])
    q = lab.run(queued)
    assert q["mode"] == "realtime" and q["rig"] == "virtual" and "nominal" in q["notes"].lower()
    shot(page, "study-run-this-case")
    # the link the designer / run pages can give: the form opens prefilled for the design
    page.goto(lab.base + f"/#/study?design={did}")
    page.wait_for_function(
        "() => (document.getElementById('study-template-note')?.textContent || '').includes('vertices')")
    assert page.input_value("#study-design") == str(did)
