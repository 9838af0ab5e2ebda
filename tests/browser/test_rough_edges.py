"""Issue 15's rough edges of the dashboard, each as seen on screen (Chromium against `qftlab serve`).

Every test here failed before its fix (noted on each); screenshots go to artifacts/screenshots/.
"""

from __future__ import annotations

import httpx
import pytest
from browser_helpers import ADMIN_PW, queue_from_form, shot, sign_in
from support.procs import wait_for

pytestmark = [pytest.mark.browser, pytest.mark.timeout(480)]

SLOW = 180_000
FINAL_PLOTS = ("() => document.querySelector('#plot-ground') && document.querySelector('#plot-ground').data"
               " && window.__qftlab.live && window.__qftlab.live.points('ground') > 0")
NO_OVERFLOW = "() => document.scrollingElement.scrollWidth <= innerWidth"
OVERFLOWING = ("() => [...document.querySelectorAll('body *')].filter(e => e.getBoundingClientRect().right"
               " > innerWidth + 1 && !e.closest('.table-wrap')).slice(0, 5).map(e => e.tagName + '#' + e.id)")
# rectangles of each plot's legend, x-axis titles and plot area: the legend must cross none
LEGEND_CLEAR = """(sel) => { const out = [];
  for (const d of document.querySelectorAll(sel)) {
    const lg = d.querySelector('.legend'); if (!lg) continue;
    const a = lg.getBoundingClientRect();
    const others = [...d.querySelectorAll('.xtitle, .x2title, .nsewdrag, .xtick text')];
    for (const o of others) { const b = o.getBoundingClientRect();
      if (b.width && a.left < b.right - 1 && b.left < a.right - 1
          && a.top < b.bottom - 1 && b.top < a.bottom - 1)
        out.push(d.id + ': legend over ' + (o.getAttribute('class') || o.tagName)); } }
  return out; }"""


def _signed_in(page, lab):
    sign_in(page, lab)
    page.wait_for_selector("#who:has-text('admin')")


def _login(lab, username, password) -> int:
    return httpx.post(lab.api + "/auth/token", data={"username": username, "password": password},
                      timeout=10).status_code


def _schedule(page, lab):
    page.goto(lab.base + "/#/schedule")
    page.wait_for_selector("#schedule-form")
    page.wait_for_function("() => document.querySelector('select[name=controller]')?.value === 'clipped-qft'",
                           timeout=20_000)


def test_the_header_hides_nav_and_sign_out_before_sign_in(page, lab):
    # before: `#nav { display: flex }` and `.session { display: flex }` beat the `hidden` attribute
    page.goto(lab.base + "/")
    page.wait_for_selector("form.login")
    assert not page.is_visible("#nav") and not page.is_visible("#logout")
    shot(page, "edges-login")
    _signed_in(page, lab)
    assert page.is_visible("#nav") and page.is_visible("#logout")


def test_schedule_mode_errors_units_help_preview_and_confirm(page, lab):
    page.allowed_status = {422}
    _signed_in(page, lab)
    _schedule(page, lab)
    # the built-in record's acceleration is plotted when chosen (before: only uploads were)
    page.wait_for_function("() => (document.querySelector('#record-preview').data || []).length === 1")
    assert "elcentro" in page.inner_text("#record-preview")
    page.select_option("select[name=record]", "northridge")
    page.wait_for_function("() => document.querySelector('#record-preview').innerText.includes('northridge')")
    # the law's fields are explained
    for f in ("law.sc", "law.feedback_sign", "law.coupling"):
        assert page.inner_text(f".field[data-field='{f}'] small.help").strip(), f
    # emulator (forces real time) then virtual again: back to the default fast (before: stayed real time)
    page.select_option("select[name=rig]", "emulator")
    assert page.input_value("select[name=mode]") == "realtime"
    page.select_option("select[name=rig]", "virtual")
    assert page.input_value("select[name=mode]") == "fast" and page.is_enabled("select[name=mode]")
    # ...but a mode the user chose is kept
    page.select_option("select[name=mode]", "realtime")
    page.select_option("select[name=rig]", "emulator")
    page.select_option("select[name=rig]", "virtual")
    assert page.input_value("select[name=mode]") == "realtime"
    page.select_option("select[name=mode]", "fast")
    # a red Ts error goes once the value is fixed (before: it stayed until the next queueing)
    page.fill("input[name=dt]", "0.5")
    queue_from_form(page)
    page.wait_for_selector(".field[data-field=dt].invalid .field-error:not(:empty)")
    page.fill("input[name=dt]", "0.0005")
    assert page.locator(".field[data-field=dt].invalid").count() == 0
    assert page.inner_text(".field[data-field=dt] .field-error") == ""
    # limits in the verdict's unit: the stroke field is in mm, labelled so, and sent in m
    assert page.inner_text(".field[data-field='limits.stroke_m'] label") == "Stroke limit [mm]"
    assert page.inner_text(".field[data-field='limits.drift_m'] label") == "Drift limit [mm]"
    # the summary before queueing: 2 records x 2 controllers, 3 s each, paced, on the virtual rig
    page.select_option("select[name=mode]", "realtime")
    page.fill("input[name=duration]", "3")
    for rec in ("elcentro", "northridge"):
        page.check(f"input[name=batch-record][value={rec}]")
    for ctl in ("clipped-qft", "model-qft"):
        page.check(f"input[name=batch-controller][value={ctl}]")
    page.get_by_role("button", name="Queue experiment").click()
    page.wait_for_selector("#queue-confirm-btn")
    assert page.inner_text("#queue-summary") == "Queue 4 paced runs, 12 s, virtual rig?"
    shot(page, "edges-schedule-confirm")
    page.click("#queue-back")
    assert not page.is_visible("#queue-confirm") and page.is_visible("#queue-btn")
    for rec in ("elcentro", "northridge"):
        page.uncheck(f"input[name=batch-record][value={rec}]")
    for ctl in ("clipped-qft", "model-qft"):
        page.uncheck(f"input[name=batch-controller][value={ctl}]")
    page.select_option("select[name=mode]", "fast")
    page.fill("input[name=duration]", "1")
    page.fill("input[name='limits.stroke_m']", "9.5")
    page.uncheck("#watch-live")
    assert queue_from_form(page) == "Queue 1 fast run, 1 s of record, not paced, virtual rig?"
    page.wait_for_selector("#schedule-result .banner.ok")
    run_id = int(page.locator("#schedule-result a").first.inner_text().split("#")[1])
    assert lab.run(run_id)["spec"]["limits"]["stroke_m"] == pytest.approx(0.0095)


def test_live_of_a_tripped_run_says_it_once_offers_a_rerun_and_hides_abort(page, lab):
    tripped = lab.queue(duration=3, limits={"stroke_m": 0.0002})
    run = lab.wait_state(tripped, ("aborted", "completed", "failed"))
    assert run["state"] == "aborted" and run["trip_step"] is not None, run
    _signed_in(page, lab)
    page.goto(lab.base + f"/#/live/{tripped}")
    page.wait_for_function(FINAL_PLOTS, timeout=SLOW)
    page.wait_for_selector("#rerun-live")
    text = page.inner_text("#live-status")
    # before: "... (step 3689) (at step 3689)"
    assert text.count(str(run["trip_step"])) == 1 and text.startswith("aborted — tripped at step"), text
    assert not page.is_visible("#abort-run")            # before: shown (disabled) after the end
    assert page.locator("#timing-hint").count() == 0    # a stroke trip is not the host's timing
    # clean ticks on the voltage axis (before: synced to the force grid, 0 1.3 2.6 3.9 5.2)
    ticks = page.evaluate("() => [...document.querySelectorAll('#plot-damper .y2tick text')]"
                          ".map(t => Number(t.textContent.replace('\u2212', '-')))")
    assert ticks and all(t == round(t) for t in ticks), ticks
    # one spelling of the acceleration unit
    assert "m/s²" in page.inner_text("#plot-acc") and "m/s^2" not in page.inner_text("#live-plots")
    shot(page, "edges-live-tripped")
    page.click("#rerun-live")
    page.wait_for_function(f"() => /#\\/live\\/\\d+$/.test(location.hash)"
                           f" && location.hash !== '#/live/{tripped}'", timeout=SLOW)


def test_live_of_a_run_without_a_damper_shows_no_tracking(page, lab):
    rid = lab.queue(duration=1, controller="uncontrolled")
    lab.wait_state(rid, "completed")
    _signed_in(page, lab)
    page.goto(lab.base + f"/#/live/{rid}")
    page.wait_for_function(FINAL_PLOTS, timeout=SLOW)
    page.wait_for_selector("#live-stats dt")
    # before: "tracking error RMS — mm" and an actuator tracking plot of zeros
    assert "tracking" not in page.inner_text("#live-stats")
    assert page.locator("#plot-track").count() == 0 and page.locator("#plot-ground").count() == 1
    shot(page, "edges-live-no-damper")


def test_live_opened_mid_run_has_the_recent_window_progress_and_remaining_from_steps(page, lab):
    _signed_in(page, lab)
    rid = lab.queue(mode="realtime", duration=20)
    wait_for(lambda: lab.run(rid)["step"] > 4000, SLOW / 1000, "the paced run to pass 2 s", interval=0.2)
    step_at_open = lab.run(rid)["step"]
    page.goto(lab.base + f"/#/live/{rid}")
    page.wait_for_function("() => window.__qftlab.live && window.__qftlab.live.firstRows", timeout=SLOW)
    first = page.evaluate("() => window.__qftlab.live.firstRows")
    # the first rows are the recent window, from before the page connected (not only new rows)
    assert first["start"] < step_at_open and first["rows"] > 100, (first, step_at_open)
    page.wait_for_function("() => window.__qftlab.live.points('ground') > 0", timeout=SLOW)
    # remaining shown from the steps while it runs (on a loaded box the run may end first)
    page.wait_for_function("() => { const e = document.querySelector('#live-remaining');"
                           " return (e && e.textContent !== '—')"
                           " || window.__qftlab.live.state !== 'running'; }", timeout=SLOW)
    left = page.inner_text("#live-remaining")
    now = lab.run(rid)
    if now["state"] == "running" and left != "—":
        # a paced run: (n_steps - step)·Ts, never more than what is left of its 20 s
        secs = float(left.split()[0]) if "min" not in left else 60.0
        assert secs <= 20 - step_at_open * 5e-4 + 0.5, (left, step_at_open)
        width = page.evaluate("() => parseFloat(document.querySelector('#live-progress > div').style.width)")
        assert width > 100 * step_at_open / now["n_steps"] - 1, width
        assert page.is_visible("#abort-run")
        shot(page, "edges-live-running")
    # the dashboard's card says the same: the steps still to go, not elapsed·(1-p)/p (which counts
    # the start-up as run time)
    before = lab.run(rid)
    if before["state"] == "running":
        page.goto(lab.base + "/#/")
        card = f'.current-run[data-run-id="{rid}"] .remaining'
        page.wait_for_function(f"() => {{ const e = document.querySelector('{card}');"
                               " return (e && e.textContent !== '—')"
                               " || !document.querySelector('.current-run'); }",
                               timeout=SLOW)
        if page.locator(card).count():
            left = page.inner_text(card)
            secs = float(left.split()[0]) if "min" not in left else 60.0
            assert secs <= (before["n_steps"] - before["step"]) * 5e-4 + 0.5, (left, before["step"])
    lab.wait_state(rid, ("completed", "aborted", "failed"), SLOW / 1000)
    page.wait_for_function("() => !document.querySelector('#abort-run') || "
                           "document.querySelector('#abort-run').hidden", timeout=SLOW)


def test_run_detail_marks_partial_indices_ordinals_and_decade_log_labels(page, lab):
    tripped = lab.queue(duration=3, limits={"stroke_m": 0.0002})
    lab.wait_state(tripped, ("aborted", "completed", "failed"))
    full = lab.queue(duration=10)
    lab.wait_state(full, "completed")
    _signed_in(page, lab)
    page.goto(lab.base + f"/#/runs/{tripped}")
    page.wait_for_selector("#indices")
    assert page.get_attribute("#indices", "data-partial") == "true"
    assert "Partial: computed from the first" in page.inner_text("#indices-partial")
    reason = page.inner_text("#run-reason")
    assert reason.count(str(lab.run(tripped)["trip_step"])) == 1, reason
    shot(page, "edges-run-partial")
    page.goto(lab.base + f"/#/runs/{full}")
    page.wait_for_function("() => (document.querySelector('#plot-ground') || {}).data")
    assert page.get_attribute("#indices", "data-partial") == "false"
    # a zoom of 8 s = 16 000 rows: every 3rd of them (before: "every 3th sample")
    page.evaluate("() => Plotly.relayout('plot-ground', {'xaxis.range[0]': 0.5, 'xaxis.range[1]': 8.5})")
    page.wait_for_selector("#zoom-note[data-decimation]")
    assert "every 3rd sample" in page.inner_text("#zoom-note")
    # the log axes of the timing histogram are labelled once per decade (before: 2 and 5 between)
    page.wait_for_function("() => (document.querySelector('#plot-telemetry') || {}).data")
    for axis in ("xtick", "ytick"):
        labels = page.evaluate(f"() => [...document.querySelectorAll('#plot-telemetry .{axis} text')]"
                               ".map(t => t.textContent.replace(/,/g, ''))")
        assert labels and all(set(x.lstrip("0.").rstrip("0") or "1") <= {"1"} for x in labels), (axis, labels)
    shot(page, "edges-run-detail")


def test_compare_baseline_run_colours_facets_synced_zoom_and_clear_legends(page, lab):
    a = lab.queue(duration=2)
    b = lab.queue(duration=2, controller="model-qft")
    c = lab.queue(duration=2, record="northridge")
    for r in (a, b, c):
        lab.wait_state(r, "completed")
    _signed_in(page, lab)
    page.goto(lab.base + f"/#/compare?ids={a},{b},{c}")
    page.wait_for_function("() => ((document.querySelector('#cmp-x1') || {}).data || []).length === 3",
                           timeout=SLOW)
    runs = {r: lab.run(r)["indices"] for r in (a, b, c)}

    def change(run, k="J1"):
        cell = f"#compare-table tr[data-run-id='{run}'] td[data-index={k}]"
        return float(page.get_attribute(cell, "data-change"))

    assert change(b) == pytest.approx(100 * (runs[b]["J1"] - runs[a]["J1"]) / runs[a]["J1"], abs=0.01)
    page.select_option("#baseline-select", str(c))
    assert change(a, "J3") == pytest.approx(100 * (runs[a]["J3"] - runs[c]["J3"]) / runs[c]["J3"], abs=0.01)
    assert page.get_attribute(f"#compare-table tr[data-run-id='{c}'] td[data-index=J1]", "data-change") == ""
    # the paper's outline for each run is drawn in that run's colour (before: all black)
    pairs = page.evaluate("""() => document.querySelector('#cmp-bars').data.filter(t => t.xaxis === 'x')
        .map(t => [t.legendgroup,
                   t.marker.line && t.marker.line.width > 1 ? t.marker.line.color : t.marker.color])""")
    by_group = {}
    for g, col in pairs:
        by_group.setdefault(g, set()).add(col)
    assert len(by_group) == 3 and all(len(cols) == 1 for cols in by_group.values()), pairs
    assert len({next(iter(cols)) for cols in by_group.values()}) == 3
    # faceted by earthquake: El Centro (2 runs) and Northridge (1) in rows of their own
    facets = page.evaluate("() => document.querySelector('#cmp-x1').layout.annotations.map(a => a.text)")
    assert facets == ["<b>El Centro</b>", "<b>Northridge</b>"]
    # a zoom on one time overlay zooms the others (facets share the time axis)
    page.evaluate("() => Plotly.relayout('cmp-x1', {'xaxis.range': [0.5, 1.5]})")
    page.wait_for_function("() => { const r = document.querySelector('#cmp-fd').layout.xaxis.range;"
                           " return r && Math.abs(r[0] - 0.5) < 1e-9 && Math.abs(r[1] - 1.5) < 1e-9; }")
    x2 = page.evaluate("() => document.querySelector('#cmp-a3')._fullLayout.xaxis2.range")
    assert x2 == pytest.approx([0.5, 1.5])
    assert page.evaluate(LEGEND_CLEAR, "#cmp-bars, .plot-grid .plot") == []
    shot(page, "edges-compare")


def test_admin_password_reset_token_revoke_limit_labels_and_failed_sign_ins(page, lab):
    with lab.client() as c:
        r = c.post("/users", json={"username": "edges-olga", "password": "first-pass-1", "role": "operator"})
        assert r.status_code == 201, r.text
        uid = r.json()["id"]
        made = c.post(f"/users/{uid}/tokens", json={"name": "olga's script"}).json()
    assert _login(lab, "edges-olga", "wrong-one") == 401
    _signed_in(page, lab)
    page.goto(lab.base + "/#/admin")
    page.wait_for_selector("#tokens-table")
    # the failed sign-in is in the audit log, its detail readable (before: not logged; JSON blobs)
    page.wait_for_selector("#audit-table")
    row = page.locator("#audit-table tr", has_text="auth.login_failed").first
    assert "wrong password" in row.inner_text() and "edges-olga" in row.inner_text()
    assert "{" not in page.inner_text("#audit-table")
    # revoke a token from the list (before: by typing an id shown nowhere)
    page.click(f"#tokens-table tr[data-token='{made['id']}'] button:has-text('Revoke')")
    page.wait_for_selector(f"#tokens-table tr[data-token='{made['id']}']", state="detached")
    assert httpx.get(lab.api + "/auth/me", headers={"Authorization": f"Bearer {made['token']}"},
                     timeout=10).status_code == 401
    # reset the password from the user's row
    user_row = page.locator("#users-table tr[data-user='edges-olga']")
    user_row.get_by_role("button", name="Reset password…").click()
    user_row.locator("input[type=password]").fill("second-pass-2")
    user_row.get_by_role("button", name="Set password").click()
    page.wait_for_selector("#audit-table:has-text('user.password_reset')", timeout=SLOW)
    assert _login(lab, "edges-olga", "second-pass-2") == 200
    # limit keys with human labels and the unit they are typed in
    rigs = page.inner_text("#rigs")
    page.locator("#rigs details.rig summary", has_text="emulator").first.click()
    rigs = page.inner_text("#rigs")
    assert "Force limit [N]" in rigs and "Stroke limit [mm]" in rigs and "force n" not in rigs, rigs
    assert page.locator("form.lab-limits label", has_text="Stroke limit [mm]").count() >= 1
    shot(page, "edges-admin")


@pytest.fixture
def phone(browser, lab):
    # not is_mobile: a mobile viewport widens itself to its content, which would hide an overflow
    ctx = browser.new_context(viewport={"width": 390, "height": 844})
    pg = ctx.new_page()
    pg.set_default_timeout(90_000)
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    yield pg
    ctx.close()
    assert not errors, errors


def test_phone_layout_of_sign_in_dashboard_live_and_designer(phone, lab):
    rid = lab.queue(duration=1)
    lab.wait_state(rid, "completed")
    page = phone
    page.goto(lab.base + "/")
    page.wait_for_selector("form.login")
    assert page.evaluate(NO_OVERFLOW), page.evaluate(OVERFLOWING)
    shot(page, "edges-phone-login")
    page.get_by_label("User name").fill("admin")
    page.get_by_label("Password").fill(ADMIN_PW)
    page.get_by_role("button", name="Sign in").click()
    page.wait_for_selector("#engines-table")
    assert page.evaluate(NO_OVERFLOW), page.evaluate(OVERFLOWING)
    shot(page, "edges-phone-dashboard")
    page.goto(lab.base + f"/#/live/{rid}")
    page.wait_for_function(FINAL_PLOTS, timeout=SLOW)
    assert page.evaluate(NO_OVERFLOW), page.evaluate(OVERFLOWING)
    # the legends (several lines on a phone) sit under the axis titles, not on them
    assert page.evaluate(LEGEND_CLEAR, "#live-plots .plot") == []
    shot(page, "edges-phone-live")
    page.goto(lab.base + "/#/designer")
    page.wait_for_function("() => window.__qftlab.designer && window.__qftlab.designer.loopTrace()",
                           timeout=SLOW)
    assert page.evaluate(NO_OVERFLOW), page.evaluate(OVERFLOWING)
    assert page.evaluate(LEGEND_CLEAR, "#page .plot") == []
    shot(page, "edges-phone-designer")
