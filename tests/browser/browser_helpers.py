"""Helpers of the browser tests (a module of its own name: ``from conftest import`` would find
another directory's conftest when several test directories run together)."""

from __future__ import annotations

from support.procs import ROOT

SHOTS = ROOT / "artifacts" / "screenshots"
ADMIN_PW = "browser-admin-pass-1"


def sign_in(page, lab, password=ADMIN_PW):
    page.goto(lab.base + "/")
    page.get_by_label("User name").fill("admin")
    page.get_by_label("Password").fill(password)
    page.get_by_role("button", name="Sign in").click()


STRAY_TEXT = """() => { const out = [];
  const w = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
  for (let n = w.nextNode(); n; n = w.nextNode()) { const t = n.textContent.trim();
    if (t === "null" || t === "undefined" || t === "NaN") out.push(t + " in <" + n.parentElement.tagName + "#"
      + n.parentElement.id + ">"); }
  return out; }"""


def open_schedule_on_the_emulator(page, lab, duration: str = "2"):
    """Signed in, on the schedule page, the hardware rig (``qftlab serve``'s rig emulator) chosen:
    the mode is forced to real time."""
    sign_in(page, lab)
    page.wait_for_selector("#who")
    page.goto(lab.base + "/#/schedule")
    page.wait_for_selector("#schedule-form")
    page.fill("input[name=duration]", duration)
    page.select_option("select[name=rig]", "emulator")
    assert page.input_value("select[name=mode]") == "realtime"


def shot(page, name: str):
    """Screenshot to artifacts/screenshots/NAME.png, after checking no stray null/undefined is printed."""
    stray = page.evaluate(STRAY_TEXT)
    assert not stray, f"{name}: stray text nodes {stray}"
    SHOTS.mkdir(parents=True, exist_ok=True)
    # a full-page shot of a scrolled page draws the sticky header where it stuck, over the content
    page.evaluate("window.scrollTo(0, 0)")
    page.screenshot(path=str(SHOTS / f"{name}.png"), full_page=True)


def queue_from_form(page) -> str:
    """Press "Queue experiment", then confirm the summary it shows ("4 paced runs, 2 min 40 s,
    virtual rig"); returns the summary."""
    page.get_by_role("button", name="Queue experiment").click()
    page.wait_for_selector("#queue-confirm-btn")
    summary = page.inner_text("#queue-summary")
    page.click("#queue-confirm-btn")
    return summary
