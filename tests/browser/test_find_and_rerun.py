"""Runs a team can find and reproduce, in a real browser: the history's search box and tag filter,
the experiment name on the run page, notes and tags saved (and a bad tag refused beside the
field), the Re-run button and Edit and queue (the schedule form filled in from the run)."""

from __future__ import annotations

import pytest
from browser_helpers import queue_from_form, shot, sign_in
from support.procs import wait_for

pytestmark = [pytest.mark.browser, pytest.mark.timeout(480)]
SLOW = 180_000
FINAL = ("completed", "failed", "aborted", "cancelled")


def _history_ids(page) -> list[int]:
    ids = page.eval_on_selector_all("#history-table tbody tr", "rs => rs.map(r => r.dataset.runId)")
    return [int(x) for x in ids]


def test_search_notes_tags_rerun_and_edit_and_queue(page, lab):
    alpha = lab.queue(name="Browser find ALPHA sweep", duration=0.5)
    beta = lab.queue(name="beta other", duration=0.5)
    lab.wait_state(alpha, "completed", 240)
    lab.wait_state(beta, FINAL, 240)

    sign_in(page, lab)
    page.wait_for_selector("#history-table")
    page.fill("#history-search", "alpha")
    wait_for(lambda: _history_ids(page) == [alpha], 30, lambda: f"history = {_history_ids(page)}")
    row = page.inner_text(f"#history-table tr[data-run-id='{alpha}']")
    assert "Browser find ALPHA sweep" in row
    shot(page, "history-search")

    # the run page: experiment name, notes and tags, provenance
    page.goto(f"{lab.base}/#/runs/{alpha}")
    page.wait_for_selector("#run-experiment")
    assert "Browser find ALPHA sweep" in page.inner_text("#run-experiment")
    prov = page.inner_text("#provenance")
    assert "numpy" in prov and "spec sha256" in prov and "record sha256" in prov
    page.allowed_status = {422}
    page.fill("#run-tags", "ok-tag, not ok")
    page.click("#save-notes")
    page.wait_for_selector("#notes-error:has-text('tags')")
    assert lab.run(alpha)["tags"] == []          # nothing stored
    page.fill("#run-notes", "Damper bolt re-torqued before this run")
    page.fill("#run-tags", "Browser-Tag, baseline")
    page.click("#save-notes")
    wait_for(lambda: lab.run(alpha)["tags"] == ["browser-tag", "baseline"], 30, "tags saved")
    assert lab.run(alpha)["notes"] == "Damper bolt re-torqued before this run"
    page.wait_for_selector("#run-experiment .tag:has-text('browser-tag')")
    shot(page, "run-notes-provenance")

    # search finds notes; the tag filter finds the tag
    page.goto(f"{lab.base}/#/dashboard")
    page.wait_for_selector("#history-table")
    page.fill("#history-search", "RE-TORQUED")
    wait_for(lambda: _history_ids(page) == [alpha], 30, lambda: f"history = {_history_ids(page)}")
    page.fill("#history-search", "")
    page.fill("input[name=tag]", "browser-tag")
    page.dispatch_event("input[name=tag]", "change")
    wait_for(lambda: _history_ids(page) == [alpha], 30, lambda: f"history = {_history_ids(page)}")

    # Re-run: a new run of a new experiment, the same spec
    page.goto(f"{lab.base}/#/runs/{alpha}")
    page.wait_for_selector("#rerun")
    page.click("#rerun")
    page.wait_for_url(lambda u: "#/live/" in u, timeout=SLOW)
    new_id = int(page.url.rsplit("/", 1)[1])
    assert new_id > beta
    new = lab.wait_state(new_id, FINAL, 240)
    src = lab.run(alpha)
    assert new["experiment_name"] == f"rerun of #{alpha} (Browser find ALPHA sweep)"
    assert new["spec"] == src["spec"] and new["state"] == "completed"
    assert new["provenance"]["spec_sha256"] == src["provenance"]["spec_sha256"]
    assert new["indices"] == src["indices"]

    # Edit and queue: the schedule form filled in from the run
    page.goto(f"{lab.base}/#/runs/{alpha}")
    page.wait_for_selector("#edit-and-queue")
    page.click("#edit-and-queue")
    page.wait_for_selector("#filled-from")
    assert page.input_value("input[name=duration]") == "0.5"
    assert page.input_value("select[name=controller]") == "clipped-qft"
    assert page.input_value("input[name=name]") == f"edit of #{alpha} (Browser find ALPHA sweep)"
    shot(page, "edit-and-queue")
    page.fill("input[name=scale]", "0.3")
    page.uncheck("#watch-live")
    queue_from_form(page)
    page.wait_for_selector("text=Queued experiment")
    edited = max(r["id"] for r in _runs(lab))
    run = lab.run(edited)
    assert run["spec"]["scale"] == 0.3 and run["spec"]["duration"] == 0.5
    assert run["experiment_name"] == f"edit of #{alpha} (Browser find ALPHA sweep)"


def _runs(lab) -> list[dict]:
    with lab.client() as c:
        return c.get("/runs", params={"limit": 50}).json()["data"]
