"""The lab queue in the header, in a real browser against the real backend + engine: EMERGENCY
STOP (readable in every state) aborts the running run and the header reads held; the next run
does not start; arming asks for the reason and the header reads armed again; pause; a viewer
sees the state but no e-stop. Screenshots go to the test's tmp dir."""

from __future__ import annotations

import re

import httpx
import pytest
from browser_helpers import sign_in
from support.procs import wait_for

pytestmark = [pytest.mark.browser, pytest.mark.timeout(480)]
SLOW = 180_000  # ms: the shared box is often heavily loaded; every wait is on a condition

STYLE = """(sel) => { const s = getComputedStyle(document.querySelector(sel));
  return [s.color, s.backgroundColor]; }"""


def _rgb(css: str) -> tuple[float, float, float]:
    r, g, b = (float(x) for x in re.findall(r"[\d.]+", css)[:3])
    return r, g, b


def contrast(fg: str, bg: str) -> float:
    """WCAG contrast ratio of two opaque CSS colours."""
    def lum(c):
        ch = [v / 255 for v in _rgb(c)]
        ch = [v / 12.92 if v <= 0.03928 else ((v + 0.055) / 1.055) ** 2.4 for v in ch]
        return 0.2126 * ch[0] + 0.7152 * ch[1] + 0.0722 * ch[2]

    a, b = sorted((lum(fg), lum(bg)), reverse=True)
    return (a + 0.05) / (b + 0.05)


@pytest.fixture
def armed_after(lab):
    """The lab fixture is shared by the session: leave its queue armed whatever happens here."""
    yield
    with lab.client() as c:
        c.post("/queue/arm", json={"reason": "browser test teardown"})


def _shot(page, tmp_path, name):
    page.evaluate("window.scrollTo(0, 0)")
    path = tmp_path / f"{name}.png"
    page.screenshot(path=str(path))
    return path


def test_estop_holds_and_arm_with_a_reason_rearms(page, lab, tmp_path, armed_after):
    sign_in(page, lab)
    page.wait_for_selector("#queue-state:has-text('queue armed')", timeout=SLOW)
    running = lab.queue(mode="realtime", duration=120)
    waiting = lab.queue(duration=0.5)
    wait_for(lambda: lab.run(running)["stored_until"] > 0, 240, "the run to stream samples", interval=0.3)
    estop = page.locator("#estop")
    assert estop.is_visible() and not page.is_visible("#queue-arm")
    # readable in every state: plain, hovered, focused (it was white on near-white on hover)
    for state in ("plain", "hover", "focus"):
        if state == "hover":
            estop.hover()
        elif state == "focus":
            estop.focus()
        fg, bg = page.evaluate(STYLE, "#estop")
        assert contrast(fg, bg) >= 4.5, (state, fg, bg)
    _shot(page, tmp_path, "header-armed-estop-hover")
    estop.click()                                                      # one click, no confirmation
    page.wait_for_selector("#queue-state:has-text('queue HELD')", timeout=SLOW)
    run = lab.wait_state(running, ("aborted", "failed", "completed"), 120)
    assert run["state"] == "aborted" and "e-stop" in run["reason"], run
    assert "before the run started" not in run["reason"] and run["stored_until"] > 0, run   # mid-run
    assert page.is_visible("#queue-arm") and not page.is_visible("#queue-pause")
    assert lab.run(waiting)["state"] == "queued"
    held = _shot(page, tmp_path, "header-held")
    # arming asks why; an empty reason is not sent
    page.click("#queue-arm")
    page.wait_for_selector("#arm-dialog[open]")
    page.click("#arm-submit")
    page.wait_for_selector("#arm-reason-err:has-text('safe to run again')")
    assert page.is_visible("#arm-dialog") and lab.run(waiting)["state"] == "queued"
    page.fill("#arm-reason", "actuator and hoses inspected")
    assert page.inner_text("#arm-reason-err") == ""          # typing clears the message
    dialog = _shot(page, tmp_path, "arm-dialog")
    page.click("#arm-submit")
    page.wait_for_selector("#queue-state:has-text('queue armed')", timeout=SLOW)
    assert not page.is_visible("#arm-dialog")
    assert "actuator and hoses inspected" in page.get_attribute("#queue-state", "title")
    lab.wait_state(waiting, ("running", "completed"), 240)
    # pause: the header says so, and arming leaves it
    page.click("#queue-pause")
    page.wait_for_selector("#queue-state:has-text('queue paused')", timeout=SLOW)
    paused = _shot(page, tmp_path, "header-paused")
    page.click("#queue-arm")
    page.fill("#arm-reason", "pause over")
    page.click("#arm-submit")
    page.wait_for_selector("#queue-state:has-text('queue armed')", timeout=SLOW)
    with lab.client() as c:
        assert c.get("/queue").json()["state"] == "armed"
    for p in (held, dialog, paused):
        assert p.stat().st_size > 5000, p


def test_a_viewer_sees_the_queue_state_but_no_controls(page, lab, tmp_path, armed_after):
    with lab.client() as c:
        r = c.post("/users", json={"username": "queue-viewer", "password": "viewer-pass-1", "role": "viewer"})
        assert r.status_code in (201, 409), r.text
        assert c.post("/queue/estop", json={"reason": "viewer test"}).status_code == 200
    page.goto(lab.base + "/")
    page.get_by_label("User name").fill("queue-viewer")
    page.get_by_label("Password").fill("viewer-pass-1")
    page.get_by_role("button", name="Sign in").click()
    page.wait_for_selector("#queue-state:has-text('queue HELD')", timeout=SLOW)
    assert not page.is_visible("#estop") and not page.is_visible("#queue-arm")
    assert not page.is_visible("#queue-pause")
    _shot(page, tmp_path, "viewer-held")
    with lab.client() as c:
        c.post("/queue/arm", json={"reason": "viewer test done"})
    page.wait_for_selector("#queue-state:has-text('queue armed')", timeout=SLOW)
    with httpx.Client(base_url=lab.api) as anon:
        assert anon.get("/queue").status_code == 401
    wait_for(lambda: page.is_visible("#queue-state"), 10, "the state to stay shown")
