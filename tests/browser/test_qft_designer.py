"""The QFT designer's chart in Chromium: forbidden sides shaded, templates as filled outlines,
M-circle labels, axes locked while editing (fit rescales), dragging L0's point at a design
frequency (gain up/down, lead/lag left/right), dragging a pole in the Bode companion, undo/redo,
per-spec bound toggles, a failing design explained, G = 0 saved, export; an edit drawn on the moving
layer at once, the chart's own traces catching up when the edits pause."""

from __future__ import annotations

import json
import math

import pytest
from browser_helpers import shot, sign_in

pytestmark = [pytest.mark.browser, pytest.mark.timeout(600)]

SLOW = 180_000
READY = "() => window.__qftlab.designer && window.__qftlab.designer.loopTrace()"
LOADED = ("(name) => window.__qftlab.designer && (window.__qftlab.designer.result || {}).name === name"
          " && window.__qftlab.designer.loopTrace()")
NICHOLS = "() => document.querySelector('#nichols')"


def traces(page, prefix: str) -> list[dict]:
    """The chart's Plotly traces whose meta holds `prefix`, once they caught up with the edits (an
    edit draws on the moving layer first; the traces follow when the edits pause)."""
    page.wait_for_function("() => window.__qftlab.designer.synced", timeout=SLOW)
    return page.evaluate(f"""() => document.querySelector('#nichols').data
        .filter(t => (t.meta || '').toString().includes({json.dumps(prefix)}))
        .map(t => ({{meta: t.meta, visible: t.visible, fill: t.fill || null,
                     fillcolor: t.fillcolor || null, n: (t.x || []).length, x: Array.from(t.x || []),
                     y: Array.from(t.y || []), text: t.text || null}}))""")


def design_markers(page) -> dict:
    return traces(page, "design")[0]


def view(page):
    return page.evaluate("() => { const l = document.querySelector('#nichols')._fullLayout;"
                         " return [l.xaxis.range.slice(), l.yaxis.range.slice()]; }")


def open_designer(page, lab, preset):
    sign_in(page, lab)
    # the dashboard first (an earlier page still rendering when the route changes can append
    # itself to the next page: main.js's route() awaits loadMeta() without checking it is current)
    page.wait_for_selector("#engines-table")
    goto_designer(page, lab, preset)


def goto_designer(page, lab, preset):
    page.goto(lab.base + f"/#/designer?preset={preset}")
    page.wait_for_function(LOADED, arg=preset, timeout=SLOW)


def wait_checked(page, seq_before):
    """Until the server's verdict for an edit after `seq_before` is drawn."""
    page.wait_for_function("(s) => window.__qftlab.designer.verdictSeq > s", arg=seq_before, timeout=SLOW)


def test_chart_shading_templates_labels_and_toggles(page, lab):
    open_designer(page, lab, "vibration-clipped")
    combined = traces(page, "|combined:forbidden")
    assert len(combined) == 4                                  # one per design frequency
    for t in combined:
        assert t["fill"] == "toself" and t["fillcolor"].startswith("rgba(") and t["n"] > 10
        assert t["visible"] is True
    edges = traces(page, "|combined:edge")
    assert len(edges) == 4 and all(any(y is not None and abs(y) < 100 for y in e["y"]) for e in edges)
    # per-spec bounds: drawn but hidden until toggled
    spec = traces(page, "|reduction at the modes:")
    assert spec and all(t["visible"] is False for t in spec)
    toggle = page.locator("#bound-toggles input[type=checkbox]").nth(1)
    toggle.check()
    name = toggle.get_attribute("data-bound")
    shown = traces(page, f"|{name}:")
    assert shown and all(t["visible"] is True for t in shown)
    # templates: closed outlines filled lightly, nominal point marked
    tmpl = traces(page, "template:")
    assert len(tmpl) == 4 and all(t["fill"] == "toself" and t["n"] >= 6 for t in tmpl)
    assert len(traces(page, "nominal:")) == 4
    # M-circle labels in dB, L0 frequency marks, design-frequency markers labelled in Hz
    labels = traces(page, "M-labels")[0]["text"]
    assert "6 dB" in labels and "-6 dB" in labels and "0 dB" in labels
    marks = traces(page, "L0-marks")[0]
    assert marks["n"] >= 3 and all(t.endswith(" Hz") for t in marks["text"])
    assert [t for t in design_markers(page)["text"]] == ["1.09 Hz", "3.17 Hz", "3.52 Hz", "4.74 Hz"]
    shot(page, "designer-vibration-clipped")


def test_drag_undo_redo_and_locked_axes(page, lab):
    open_designer(page, lab, "paper-model")
    d = page.evaluate("() => window.__qftlab.designer")
    assert d is not None
    before_view = view(page)
    g0 = page.evaluate("() => window.__qftlab.designer.controller.gain")
    m = design_markers(page)
    x0, y0 = m["x"][0], m["y"][0]
    p = page.evaluate("([x, y]) => window.__qftlab.designer.pixelOf('nichols', x, y)", [x0, y0])
    seq = page.evaluate("() => window.__qftlab.designer.verdictSeq")
    # drag straight up by 10 dB worth of pixels: the gain rises by that many dB, the phase stays
    p_up = page.evaluate("([x, y]) => window.__qftlab.designer.pixelOf('nichols', x, y)", [x0, y0 + 10])
    page.mouse.move(p["x"], p["y"])
    page.mouse.down()
    for k in range(1, 6):
        page.mouse.move(p["x"], p["y"] + (p_up["y"] - p["y"]) * k / 5)
    page.mouse.up()
    g1 = page.evaluate("() => window.__qftlab.designer.controller.gain")
    assert 20 * math.log10(g1 / g0) == pytest.approx(10, abs=0.6)
    m1 = design_markers(page)
    assert m1["y"][0] - y0 == pytest.approx(10, abs=0.6) and m1["x"][0] == pytest.approx(x0, abs=0.01)
    assert view(page) == before_view                           # axes locked while editing
    wait_checked(page, seq)
    # drag right by 20°: a lead element is added, L0's phase there moves by +20°, |L0| stays
    m = design_markers(page)
    x0, y0 = m["x"][0], m["y"][0]
    p = page.evaluate("([x, y]) => window.__qftlab.designer.pixelOf('nichols', x, y)", [x0, y0])
    p_r = page.evaluate("([x, y]) => window.__qftlab.designer.pixelOf('nichols', x, y)", [x0 + 20, y0])
    n_el = len(page.evaluate("() => window.__qftlab.designer.controller.elements"))
    page.mouse.move(p["x"], p["y"])
    page.mouse.down()
    page.mouse.move((p["x"] + p_r["x"]) / 2, p["y"])
    page.mouse.move(p_r["x"], p["y"])
    page.mouse.up()
    m2 = design_markers(page)
    assert m2["x"][0] - x0 == pytest.approx(20, abs=1.0) and m2["y"][0] == pytest.approx(y0, abs=0.3)
    assert len(page.evaluate("() => window.__qftlab.designer.controller.elements")) == n_el + 2
    # undo twice: back to the preset's controller; redo once: the gain drag again
    page.click("#undo")
    assert len(page.evaluate("() => window.__qftlab.designer.controller.elements")) == n_el
    page.click("#undo")
    assert page.evaluate("() => window.__qftlab.designer.controller.gain") == pytest.approx(g0)
    assert design_markers(page)["y"][0] == pytest.approx(m["y"][0] - 10, abs=0.6)
    page.click("#redo")
    assert page.evaluate("() => window.__qftlab.designer.controller.gain") == pytest.approx(g1)
    assert view(page) == before_view
    # "fit" rescales to what is drawn now
    page.click("#fit-view")
    assert page.evaluate("() => window.__qftlab.designer.view") is not None
    shot(page, "designer-after-drag")


MID_EDIT = """(k) => {
  const D = window.__qftlab.designer;
  const gd = document.querySelector('#nichols');
  const before = D.loopTrace();
  D.setGain(D.controller.gain * k);
  const now = D.loopTrace();
  const cv = gd.parentElement.querySelector('canvas.moving-layer');
  const groups = Array.from(gd.querySelectorAll('g.trace'))
    .filter((g) => g.__data__ && g.__data__[0].trace.meta === 'L0');
  const tr = gd.data.find((t) => t.meta === 'L0');
  // pixels drawn where L0 now passes (its middle point), in the canvas's own pixels
  const r = cv.getBoundingClientRect();
  const i = Math.floor(now.x.length / 2);
  const p = D.pixelOf('nichols', now.x[i], now.y[i]);
  const dpr = window.devicePixelRatio || 1;
  const cx = Math.round((p.x - window.scrollX - r.left) * dpr);
  const cy = Math.round((p.y - window.scrollY - r.top) * dpr);
  const px = cv.getContext('2d').getImageData(cx - 2, cy - 2, 5, 5).data;
  let ink = 0;
  for (let j = 3; j < px.length; j += 4) ink = Math.max(ink, px[j]);
  return { synced: D.synced, canvas: cv.style.display, hidden: groups.map((g) => g.style.visibility),
           before: before.y, now: now.y, plotly: Array.from(tr.y), ink };
}"""
AFTER_PAUSE = """() => {
  const gd = document.querySelector('#nichols');
  const cv = gd.parentElement.querySelector('canvas.moving-layer');
  const hidden = Array.from(gd.querySelectorAll('g.trace')).filter((g) => g.style.visibility === 'hidden');
  return { plotly: Array.from(gd.data.find((t) => t.meta === 'L0').y), canvas: cv.style.display,
           hidden: hidden.length };
}"""


def test_an_edit_draws_on_the_moving_layer_then_the_chart_catches_up(page, lab):
    open_designer(page, lab, "paper-model")
    mid = page.evaluate(MID_EDIT, 2.0)                          # read in the same task as the edit
    assert mid["synced"] is False and mid["canvas"] == "block"
    assert mid["hidden"] == ["hidden"]                          # the stale Plotly L0 is not shown beside it
    assert mid["plotly"] == mid["before"] != mid["now"]         # the chart's trace not redrawn yet
    lift = [b - a for a, b in zip(mid["before"], mid["now"], strict=True) if a is not None and b is not None]
    assert lift and all(abs(d - 20 * math.log10(2)) < 1e-9 for d in lift)   # L0 moved up 6.02 dB everywhere
    assert mid["ink"] > 0                                       # and the canvas has it drawn there
    shot(page, "designer-moving-layer")
    page.wait_for_function("() => window.__qftlab.designer.synced", timeout=SLOW)   # the edits paused
    after = page.evaluate(AFTER_PAUSE)
    assert after == {"plotly": mid["now"], "canvas": "none", "hidden": 0}


def test_bode_companion_pole_drag(page, lab):
    open_designer(page, lab, "paper-model")
    els = page.evaluate("() => window.__qftlab.designer.controller.elements")
    pz = page.evaluate("() => { const t = document.querySelector('#bode-companion').data[1];"
                       " return {x: Array.from(t.x), y: Array.from(t.y), i: Array.from(t.customdata)}; }")
    k = 0
    el = els[pz["i"][k]]
    f0 = pz["x"][k]
    p = page.evaluate("([x, y]) => window.__qftlab.designer.pixelOf('bode', x, y)", [f0, pz["y"][k]])
    p2 = page.evaluate("([x, y]) => window.__qftlab.designer.pixelOf('bode', x, y)", [f0 * 2, pz["y"][k]])
    before = page.evaluate("() => window.__qftlab.designer.loopTrace()")
    page.mouse.move(p["x"], p["y"])
    page.mouse.down()
    page.mouse.move((p["x"] + p2["x"]) / 2, p["y"])
    page.mouse.move(p2["x"], p["y"])
    page.mouse.up()
    after_el = page.evaluate("() => window.__qftlab.designer.controller.elements")[pz["i"][k]]
    old = abs(el["value"]) if el["type"] == "real" else el["wn"]
    new = abs(after_el["value"]) if after_el["type"] == "real" else after_el["wn"]
    assert new / old == pytest.approx(2, rel=0.05)
    assert page.evaluate("() => window.__qftlab.designer.loopTrace()")["y"] != before["y"]
    page.click("#undo")
    back = page.evaluate("() => window.__qftlab.designer.controller.elements")[pz["i"][k]]
    assert back == el


def test_failing_design_is_explained_and_unstable_poles_listed(page, lab):
    open_designer(page, lab, "paper-clipped")            # Eq 39: unstable as a linear loop
    page.wait_for_selector("#unstable-explained")
    txt = page.inner_text("#failure-explained")
    assert "12.45" in txt and "33.47" in txt                   # the RHP closed-loop poles
    # push the gain down 40 dB: the bounds are violated; the explanation names bound and frequency
    seq = page.evaluate("() => window.__qftlab.designer.verdictSeq")
    g = page.evaluate("() => window.__qftlab.designer.controller.gain")
    page.fill("#gain-input", str(g * 1e-2))
    wait_checked(page, seq)
    res = page.evaluate("() => window.__qftlab.designer.result")
    bad = [(p["f_hz"], s) for p in res["design_points"] for s, ok in p["per_spec_ok"].items() if not ok]
    if bad:
        f, s = bad[0]
        assert page.locator(f"#failure-explained li[data-spec='{s}']").count() >= 1
        assert f"{f:g}" in page.inner_text("#failure-explained")
    shot(page, "designer-failing")


def test_g_zero_saves_and_exports(page, lab):
    open_designer(page, lab, "paper-clipped")
    seq = page.evaluate("() => window.__qftlab.designer.seq")
    page.click("#auto-shape")
    page.wait_for_function("(s) => window.__qftlab.designer.seq > s && window.__qftlab.designer.result.auto",
                           arg=seq, timeout=SLOW)
    assert page.evaluate("() => window.__qftlab.designer.controller.gain") == 0
    assert "no feedback is needed" in page.inner_text("#verdict-line")
    page.fill("#design-name", "no feedback")
    page.click("#save-design")
    page.wait_for_selector("#saved .banner")
    assert "Saved design" in page.inner_text("#saved")
    with page.expect_download() as dl:
        page.click("#export-matlab")
    assert "tf(0)" in open(dl.value.path()).read()
    # a valid non-zero design saves with a controller and a link to use it
    goto_designer(page, lab, "paper-model")
    page.click("#save-design")
    page.wait_for_selector("#use-design")
    with page.expect_download() as dl:
        page.click("#export-python")
    text = open(dl.value.path()).read()
    assert "control.TransferFunction" in text and dl.value.suggested_filename.endswith(".py")
