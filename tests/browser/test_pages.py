"""The dashboard in a real browser against the real backend + engine (see conftest.py)."""

from __future__ import annotations

import pytest
from conftest import ADMIN_PW, shot, sign_in, wait_for

from rt_engine.channels import CHANNEL_NAMES, csv_header

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]

HAS_POINTS = "() => window.__qftlab.live && window.__qftlab.live.points('ground') > 0"
GROUND_DRAWN = "() => document.querySelector('#plot-ground') && document.querySelector('#plot-ground').data"
DESIGNER_READY = "() => window.__qftlab.designer && window.__qftlab.designer.loopTrace()"
MODEL_LOADED = "() => (window.__qftlab.designer.result || {}).name === 'paper-model'"
POLE_AT_20 = ("() => window.__qftlab.designer.result.controller.poles"
              ".some(p => Math.abs(Math.hypot(p[0], p[1]) - 20) < 1e-6)")
TWO_OVERLAID = "() => (document.querySelector('#cmp-x1').data || []).length === 2"


def live_points(page, panel="ground") -> int:
    return page.evaluate(f"() => window.__qftlab.live ? window.__qftlab.live.points('{panel}') : 0")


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
    page.goto(lab.base + "/#/schedule")
    page.wait_for_selector("#schedule-form")
    # defaults of the paper: El Centro, 0.4, clipped QFT, virtual rig
    assert page.input_value("select[name=record]") == "elcentro"
    assert page.input_value("input[name=scale]") == "0.4"
    assert page.input_value("select[name=controller]") == "clipped-qft"
    assert page.input_value("select[name=rig]") == "virtual"
    assert "PGA" in page.inner_text("select[name=record]")
    page.select_option("select[name=mode]", "realtime")
    page.fill("input[name=duration]", "6")
    shot(page, "schedule")
    page.get_by_role("button", name="Queue experiment").click()
    page.wait_for_url("**/#/live/*")
    run_id = int(page.url.rsplit("/", 1)[1])
    page.wait_for_function(HAS_POINTS, timeout=60000)
    first = live_points(page)
    wait_for(lambda: live_points(page) > first + 20, 30, "more live points")
    for panel in ("disp", "acc", "damper", "hystx", "hystv", "track"):
        assert live_points(page, panel) > 0, panel
    assert page.inner_text("#conn") in ("live", "ended")
    shot(page, "live")
    lab.wait_state(run_id, "completed", 90)
    page.wait_for_selector("#live-status:has-text('completed')", timeout=30000)


def test_abort_a_running_run_shows_the_trip_reason(page, lab):
    run_id = lab.queue(mode="realtime", duration=30)
    sign_in(page, lab)
    page.wait_for_selector("#who")
    lab.wait_state(run_id, "running", 60)
    page.goto(lab.base + f"/#/live/{run_id}")
    page.wait_for_function(HAS_POINTS, timeout=60000)
    page.click("#abort-run")
    run = lab.wait_state(run_id, ("aborted", "failed"), 60)
    assert run["state"] == "aborted" and run["reason"], run
    page.wait_for_selector("#live-status:has-text('aborted')", timeout=30000)
    assert "e-stop" in page.inner_text("#live-status")
    shot(page, "live-aborted")
    page.goto(lab.base + f"/#/runs/{run_id}")
    page.wait_for_selector("#run-reason")
    assert "e-stop" in page.inner_text("#run-reason")


@pytest.fixture(scope="module")
def two_runs(lab):
    ids = [lab.queue(duration=3, controller=c) for c in ("clipped-qft", "passive-on")]
    return [lab.wait_state(i, "completed", 120) for i in ids]


def test_run_detail_and_csv_download_header_and_rows(page, lab, two_runs):
    run = two_runs[0]
    sign_in(page, lab)
    page.wait_for_selector("#who")
    page.goto(lab.base + f"/#/runs/{run['id']}")
    page.wait_for_selector("#indices td[data-index=J1]")
    assert page.inner_text("#indices td[data-index=J1]") not in ("", "—")
    page.wait_for_function(GROUND_DRAWN)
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
    page.wait_for_function(DESIGNER_READY, timeout=30000)
    page.select_option("#preset-select", "paper-model")
    page.wait_for_function(MODEL_LOADED, timeout=30000)
    before = page.evaluate("() => window.__qftlab.designer.loopTrace()")
    wn = page.locator("input.pole-wn").first
    wn.fill("20")
    after = page.evaluate("() => window.__qftlab.designer.loopTrace()")
    assert after["y"] != before["y"], "the loop trace did not change after editing a pole"
    assert len(after["y"]) == len(before["y"])
    # the server re-evaluation follows (debounced) with the edited controller
    page.wait_for_function(POLE_AT_20, timeout=30000)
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
    page.wait_for_function(TWO_OVERLAID)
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
    page.get_by_role("button", name="Queue experiment").click()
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
    shot(page, "admin")
