"""The dashboard in a real browser against the real backend + engine (see conftest.py)."""

from __future__ import annotations

import pytest
from browser_helpers import ADMIN_PW, open_schedule_on_the_emulator, queue_from_form, shot, sign_in
from support.procs import wait_for

from rt_engine.core.channels import CHANNEL_NAMES, csv_header

pytestmark = [pytest.mark.browser, pytest.mark.timeout(480)]

# generous waits: the box running these is shared and often heavily loaded; every wait is on a
# condition (progress, state, points), never a fixed sleep
SLOW = 180_000  # ms, for page.wait_for_*
LIVE_PANELS = ("ground", "disp", "acc", "damper", "hystx", "hystv", "track")

HAS_POINTS = "() => window.__qftlab.live && window.__qftlab.live.points('ground') > 0"
GROUND_DRAWN = "() => document.querySelector('#plot-ground') && document.querySelector('#plot-ground').data"
DESIGNER_READY = "() => window.__qftlab.designer && window.__qftlab.designer.loopTrace()"
MODEL_LOADED = "() => (window.__qftlab.designer.result || {}).name === 'paper-model'"
POLE_AT_20 = ("() => window.__qftlab.designer.result.controller.poles"
              ".some(p => Math.abs(Math.hypot(p[0], p[1]) - 20) < 1e-6)")
TWO_OVERLAID = "() => (document.querySelector('#cmp-x1').data || []).length === 2"


def live_points(page, panel="ground") -> int:
    return page.evaluate(f"() => window.__qftlab.live ? window.__qftlab.live.points('{panel}') : 0")


def _frames(page) -> dict:
    return page.evaluate("() => window.__qftlab.live.panelFrames()") or {}


def all_points(page) -> dict:
    return {p: live_points(page, p) for p in LIVE_PANELS}


def test_sign_in_shows_user_role_and_rejects_a_wrong_password(page, lab):
    page.allowed_status = {401}
    sign_in(page, lab, password="not-the-password")
    page.wait_for_selector("#login-error:has-text('Wrong user name or password')")
    shot(page, "login")
    page.get_by_label("Password").fill(ADMIN_PW)
    page.get_by_role("button", name="Sign in").click()
    page.wait_for_selector("#who:has-text('admin · admin')")
    assert page.is_visible("#estop")
    assert page.evaluate("() => sessionStorage.getItem('qftlab.token')")
    page.wait_for_selector("#engines-table")
    assert "online" in page.inner_text("#engines-table")
    shot(page, "dashboard")


def test_schedule_a_run_and_watch_the_live_plots_grow(page, lab):
    sign_in(page, lab)
    page.wait_for_selector("#who")
    page.goto(lab.base + "/#/schedule")
    page.wait_for_selector("#schedule-form")
    # the form is filled as the page's requests come back (records, rigs, designs): once seen on a
    # loaded box, the controller select read '' right after the form appeared
    page.wait_for_function("() => document.querySelector('select[name=controller]')?.value === 'clipped-qft'",
                           timeout=20_000)
    # defaults of the paper: El Centro, 0.4, clipped QFT, virtual rig
    assert page.input_value("select[name=record]") == "elcentro"
    assert page.input_value("input[name=scale]") == "0.4"
    assert page.input_value("select[name=controller]") == "clipped-qft"
    assert page.input_value("select[name=rig]") == "virtual"
    assert "PGA" in page.inner_text("select[name=record]")
    page.select_option("select[name=mode]", "realtime")
    page.fill("input[name=duration]", "20")
    shot(page, "schedule")
    queue_from_form(page)
    page.wait_for_url("**/#/live/*")
    run_id = int(page.url.rsplit("/", 1)[1])
    # the first run of a fresh engine may load/compile its kernels: wait on progress, generously
    page.wait_for_function(HAS_POINTS, timeout=SLOW)
    first = all_points(page)
    assert page.evaluate("() => window.__qftlab.live.live"), (
        "the page should draw live while the run runs", lab.run(run_id)["state"],
        page.inner_text("#live-status"), page.inner_text("#live-stats"))
    # EVERY live plot gains points (the hysteresis and tracking plots too, although below the fold)
    wait_for(lambda: all(n > first[p] for p, n in all_points(page).items()), 120,
             f"every live plot to gain points (first {first}, now {all_points(page)})", interval=0.25)
    # every panel is redrawn repeatedly while live (off-screen ones every 8th frame): wait for it
    # rather than sampling once, which on a slow machine can come after only a frame or two
    wait_for(lambda: not page.evaluate("() => window.__qftlab.live.live")
             or all(_frames(page).get(p, 0) > 1 for p in LIVE_PANELS), 60,
             "every live panel redrawn more than once", interval=0.25)
    frames = _frames(page)
    assert page.inner_text("#conn") in ("live", "ended")
    shot(page, "live")
    lab.wait_state(run_id, "completed", 240)
    page.wait_for_selector("#live-status:has-text('completed')", timeout=SLOW)
    if frames:  # drawn live: every panel was redrawn more than once, the visible ones many times
        assert all(frames[p] > 1 for p in LIVE_PANELS), frames
    # final: ordinary Plotly traces with hover, every plot filled
    page.wait_for_function("() => !window.__qftlab.live.live", timeout=SLOW)
    for p in LIVE_PANELS:
        assert page.evaluate(f"() => document.querySelector('#plot-{p}').data[0].x.length") > 100, p
    assert page.evaluate("() => document.querySelector('#plot-hystx')._fullLayout.hovermode") == "closest"
    shot(page, "live-final")


def test_abort_a_running_run_shows_the_trip_reason(page, lab):
    # real time and long enough to abort mid-run, whatever the load
    run_id = lab.queue(mode="realtime", duration=60)
    sign_in(page, lab)
    page.wait_for_selector("#who")
    lab.wait_state(run_id, "running", 240)
    page.goto(lab.base + f"/#/live/{run_id}")
    page.wait_for_function(HAS_POINTS, timeout=SLOW)
    assert lab.run(run_id)["state"] == "running"
    page.click("#abort-run")
    run = lab.wait_state(run_id, ("aborted", "failed", "completed"), 120)
    assert run["state"] == "aborted" and run["reason"], run
    page.wait_for_selector("#live-status:has-text('aborted')", timeout=SLOW)
    assert "e-stop" in page.inner_text("#live-status")
    shot(page, "live-aborted")
    page.goto(lab.base + f"/#/runs/{run_id}")
    page.wait_for_selector("#run-reason")
    assert "e-stop" in page.inner_text("#run-reason")


@pytest.fixture(scope="module")
def two_runs(lab):
    ids = [lab.queue(duration=3, controller=c) for c in ("clipped-qft", "passive-on")]
    return [lab.wait_state(i, "completed", 300) for i in ids]


def test_run_detail_and_csv_download_header_and_rows(page, lab, two_runs):
    run = two_runs[0]
    sign_in(page, lab)
    page.wait_for_selector("#who")
    page.goto(lab.base + f"/#/runs/{run['id']}")
    page.wait_for_selector("#indices td[data-index=J1]")
    assert page.inner_text("#indices td[data-index=J1]") not in ("", "—")
    page.wait_for_function(GROUND_DRAWN, timeout=SLOW)
    shot(page, "run-detail")
    # chosen channels
    page.check("input[name=dl-channel][value=t]")
    page.check("input[name=dl-channel][value=x1]")
    with page.expect_download() as dl:
        page.click("#download-csv")
    lines = open(dl.value.path()).read().splitlines()
    assert lines[0] == csv_header(["t", "x1"])
    assert len(lines) - 1 == run["stored_until"]
    # all channels
    page.uncheck("input[name=dl-channel][value=t]")
    page.uncheck("input[name=dl-channel][value=x1]")
    with page.expect_download() as dl:
        page.click("#download-csv")
    lines = open(dl.value.path()).read().splitlines()
    assert lines[0] == csv_header(CHANNEL_NAMES)
    assert len(lines) - 1 == run["stored_until"]


def test_designer_preset_then_pole_edit_moves_the_loop(page, lab):
    sign_in(page, lab)
    page.wait_for_selector("#who")
    page.goto(lab.base + "/#/designer")
    page.wait_for_function(DESIGNER_READY, timeout=SLOW)
    page.select_option("#preset-select", "paper-model")
    page.wait_for_function(MODEL_LOADED, timeout=SLOW)
    before = page.evaluate("() => window.__qftlab.designer.loopTrace()")
    # the dense grid resolves the narrow resonances (grid.n = 1500 requested)
    assert len(before["y"]) >= 1500
    # autoscaled: L0 at every design frequency, the templates and the bounds are inside the chart
    rng = page.evaluate("() => document.querySelector('#nichols')._fullLayout.yaxis.range")
    marks = page.evaluate("() => { const t = document.querySelector('#nichols').data"
                          ".find(t => t.meta === 'design');"
                          " return t.x.map((x, i) => [x, t.y[i], t.text[i]]); }")
    assert len(marks) == 3 and all(rng[0] <= y <= rng[1] for _, y, _ in marks), (rng, marks)
    assert all(t.endswith("Hz") for _, _, t in marks)
    assert "null" not in page.inner_text("#verdict")
    wn = page.locator("input.pole-wn").first
    wn.fill("20")
    after = page.evaluate("() => window.__qftlab.designer.loopTrace()")
    assert after["y"] != before["y"], "the loop trace did not change after editing a pole"
    assert len(after["y"]) == len(before["y"])
    # the server re-evaluation follows (debounced) with the edited controller
    page.wait_for_function(POLE_AT_20, timeout=SLOW)
    assert page.inner_text("#verdict-line")
    shot(page, "designer")


def test_compare_two_runs_table2_layout_and_bars(page, lab, two_runs):
    sign_in(page, lab)
    page.wait_for_selector("#who")
    ids = ",".join(str(r["id"]) for r in two_runs)
    page.goto(lab.base + f"/#/compare?ids={ids}")
    page.wait_for_selector("#compare-table")
    for r in two_runs:
        assert page.locator(f"#compare-table tr[data-run-id='{r['id']}']").count() == 1
    # the paper's clipped-QFT El Centro row sits beside the run
    assert "259.6" in page.inner_text("#compare-table")
    page.wait_for_function(TWO_OVERLAID, timeout=SLOW)
    n_bars = page.evaluate("() => document.querySelector('#cmp-bars').data.length")
    assert n_bars == 6 * 2 + 6  # two runs and the paper's values, per index
    shot(page, "compare")


def test_schedule_shows_the_api_error_beside_the_field(page, lab):
    page.allowed_status = {422}
    sign_in(page, lab)
    page.wait_for_selector("#who")
    page.goto(lab.base + "/#/schedule")
    page.wait_for_selector("#schedule-form")
    page.fill("input[name=scale]", "-1")
    page.fill("input[name=dt]", "0.05")
    queue_from_form(page)
    page.wait_for_selector(".field[data-field=scale] .field-error:not(:empty)")
    assert "greater than 0" in page.inner_text(".field[data-field=scale] .field-error")
    errs = page.evaluate("() => [...document.querySelectorAll('.field.invalid')].map(e => e.dataset.field)")
    assert errs == ["scale", "dt"], (errs, page.inner_text("#form-errors"))
    assert "less than or equal" in page.inner_text(".field[data-field=dt] .field-error")
    shot(page, "schedule-errors")


def test_admin_page_lists_users_rigs_and_audit(page, lab):
    sign_in(page, lab)
    page.wait_for_selector("#who")
    page.goto(lab.base + "/#/admin")
    page.wait_for_selector("#users-table")
    assert "admin" in page.inner_text("#users-table")
    page.wait_for_selector("#audit-table")
    assert "auth.login" in page.inner_text("#audit-table")
    assert "virtual" in page.inner_text("#rigs")
    # lab limits: a bad value is explained beside its field, a good one is stored and audited
    form = page.locator("form.lab-limits[data-rig=virtual]")
    page.locator("#rigs details.rig", has=form).locator("summary").click()
    page.allowed_status = {422}   # the deliberate bad value below
    form.locator("input[name='limits.force_n']").fill("-5")
    form.locator("button[type=submit]").click()
    page.wait_for_selector("form.lab-limits[data-rig=virtual] .field[data-field='limits.force_n'] "
                           ".field-error:not(:empty)")
    form.locator("input[name='limits.force_n']").fill("2500")
    form.locator("button[type=submit]").click()
    page.wait_for_selector("#audit-table:has-text('rig.limits.set')", timeout=SLOW)
    shot(page, "admin")


def test_schedule_hardware_rig_shows_the_envelope_verdict(page, lab):
    open_schedule_on_the_emulator(page, lab)
    assert page.is_disabled("select[name=mode]")
    page.wait_for_selector("#envelope-verdict .banner", timeout=SLOW)
    text = page.inner_text("#envelope-verdict")
    assert "Envelope check passes" in text and "stroke ≤ 12.7 mm" in text, text
    shot(page, "schedule-envelope")
