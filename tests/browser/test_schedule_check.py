"""The schedule page's pre-run envelope check (POST /api/v1/experiments/check) in a real browser,
against the real backend + engine + rig emulator (``qftlab serve``, see conftest.py): the hardware
(emulator) rig's verdict with its predicted peaks, then a tiny stroke limit: the violation shown,
and the run refused when queued (nothing stored)."""

from __future__ import annotations

import re

import pytest
from browser_helpers import open_schedule_on_the_emulator, queue_from_form, shot

pytestmark = [pytest.mark.browser, pytest.mark.timeout(480)]

SLOW = 180_000  # ms: the shared box is often heavily loaded; every wait is on a condition


def _peak(text: str, name: str, unit: str) -> float:
    m = re.search(rf"Predicted peaks[^:]*:.*?\b{name} ([-0-9.e+]+) {re.escape(unit)}", text)
    assert m, (name, text)
    return float(m.group(1))


def _runs(lab) -> int:
    with lab.client() as c:
        return c.get("/runs").json()["count"]


def test_schedule_shows_the_envelope_check_and_a_refused_hardware_run(page, lab):
    open_schedule_on_the_emulator(page, lab)
    page.wait_for_selector("#envelope-verdict[data-ok=true] .banner", timeout=SLOW)
    text = page.inner_text("#envelope-verdict")
    assert "Envelope check passes" in text and "emulator" in text, text
    # the peaks shown are the backend's prediction of exactly this spec
    spec = {"record": "elcentro", "scale": 0.4, "controller": "clipped-qft", "rig": "emulator",
            "mode": "realtime", "dt": 0.0005, "duration": 2,
            "law": {"sc": 175.1, "feedback_sign": -1, "coupling": True}}
    with lab.client() as c:
        r = c.post("/experiments/check", json=spec)
    assert r.status_code == 200, r.text
    v = r.json()
    assert v["ok"] and v["hardware"], v
    assert _peak(text, "stroke", "mm") == pytest.approx(v["peaks"]["stroke_m"] * 1e3, rel=1e-3)
    assert _peak(text, "force", "N") == pytest.approx(v["peaks"]["force_n"], rel=1e-3)
    assert _peak(text, "drift", "mm") == pytest.approx(v["peaks"]["drift_m"] * 1e3, rel=1e-3)
    assert v["peaks"]["stroke_m"] > 1e-4
    shot(page, "schedule-check-ok")

    # a stroke limit far below the predicted stroke: the verdict turns, naming the limit
    page.fill("input[name='limits.stroke_m']", "0.1")   # mm, as the verdict states it
    page.wait_for_selector("#envelope-verdict[data-ok=false] .banner", timeout=SLOW)
    text = page.inner_text("#envelope-verdict")
    assert "Envelope check fails" in text and "predicted stroke" in text, text
    assert "exceeds the limit 0.1 mm" in text and "would not be queued" in text, text
    assert _peak(text, "stroke", "mm") == pytest.approx(v["peaks"]["stroke_m"] * 1e3, rel=1e-3)

    # queueing it anyway: refused beside the limits, nothing stored, no live page
    before = _runs(lab)
    page.allowed_status = {422}
    queue_from_form(page)
    page.wait_for_selector("#limits-error:not(:empty)", timeout=SLOW)
    err = page.inner_text("#limits-error")
    assert "not queued" in err and "predicted stroke" in err, err
    assert "#/live/" not in page.url and page.inner_text("#schedule-result") == ""
    assert _runs(lab) == before
    shot(page, "schedule-check-refused")

    # back within the limits: passes again, and queues
    page.fill("input[name='limits.stroke_m']", "10")
    page.wait_for_selector("#envelope-verdict[data-ok=true] .banner", timeout=SLOW)
    assert page.evaluate("() => document.querySelector('#limits-error').textContent") == ""
    page.uncheck("#watch-live")
    queue_from_form(page)
    page.wait_for_selector("#schedule-result .banner.ok", timeout=SLOW)
    assert _runs(lab) == before + 1


def test_limit_fields_show_the_ceiling_the_rig_and_the_lab_set(page, lab):
    with lab.client() as c:
        r = c.put("/rigs/emulator/limits", json={"limits": {"stroke_m": 0.005}})
        assert r.status_code == 200, r.text
        try:
            open_schedule_on_the_emulator(page, lab)
            stroke = "input[name='limits.stroke_m']"
            page.wait_for_function(f"() => document.querySelector(\"{stroke}\").placeholder !== ''",
                                   timeout=SLOW)
            # the lab's 5 mm under the RD-1005's 12.7 mm; force: the rig's own 3000 N
            assert page.get_attribute(stroke, "placeholder") == "5"   # mm, the field's unit
            assert page.get_attribute("input[name='limits.force_n']", "placeholder") == "3000"
        finally:
            assert c.delete("/rigs/emulator/limits").status_code == 204
