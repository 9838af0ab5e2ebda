"""Browser dashboard speed: live redraw rate with four plots during a real-time run (target >= 20 fps)
and page load time on localhost (target <= 1 s); the QFT designer's edit latency (issue 13).

Starts the real backend + engine (`qftlab serve`, or uvicorn + `qftlab engine` when serve is absent) in
a temporary QFTLAB_HOME on a free port, queues a realtime El Centro run and drives Debian's Chromium
(`--disable-gpu`, software rendering). Measured on the live page during the run, after the plots
filled: frames per second in which EVERY due live plot was redrawn (counted in the render callback
after the canvases were stroked; the page's own hook `window.__qftlab.live.stats`), the frames that
carried new rows, and the mean cost of one frame. Baselines in the same run: the bare
requestAnimationFrame rate of an idle page and of the live page while it streams (the most a
rAF-driven redraw can reach on this machine right now), so the figure can be read as a ratio. The
load average is printed: the box is shared, and the rAF rate itself drops under load.

QFT designer (``--designer`` runs only this part): per preset, 20 gain edits typed into the
gain field, each waited for until its server-checked verdict is drawn: edit → L0 redrawn (the
moving layer's canvas, frontend/js/movinglayer.js, target <= 16 ms; the chart's Plotly traces
catch up once the edits pause, printed apart) and edit → re-checked verdict drawn (the next animation frame
after the answer was drawn, target <= 150 ms p95), both timed inside the page with
performance.now(). Baselines in the same run: the bare round trip of the same request from the
page (fetch + JSON parse, nothing drawn), the old per-edit request (the full result, ~255 KiB)
and the core's ``evaluate_design`` in this process (no HTTP).

    .venv/bin/python benchmarks/bench_frontend.py [--designer [--base http://127.0.0.1:PORT]]
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests" / "browser"), str(ROOT / "tests")]

import conftest as lab_utils  # noqa: E402  (the browser tests' process launcher, reused)
from browser_helpers import sign_in  # noqa: E402

PANELS = "ground,disp,acc,damper"
ALL_PANELS = "ground,disp,acc,damper,hystx,hystv,track"
LOAD0 = os.getloadavg()
RAF_RATE = """() => new Promise((ok) => { let n = 0; const t0 = performance.now();
  const f = () => { n++; const dt = performance.now() - t0;
    if (dt < 2000) requestAnimationFrame(f); else ok(1000 * n / dt); };
  requestAnimationFrame(f); })"""


class _Factory:
    def __init__(self, d):
        self.d = Path(d)

    def mktemp(self, name):
        p = self.d / name
        p.mkdir()
        return p


def measure(page, lab, run_id, panels, seconds=6.0):
    page.goto(lab.base + f"/#/live/{run_id}?panels={panels}")
    ready = ("() => window.__qftlab.live && window.__qftlab.live.live"
             " && window.__qftlab.live.points('ground') > 50")
    try:
        page.wait_for_function(ready, timeout=120000)
    except Exception:
        print("live page never filled:", page.url, page.inner_text("#page")[:500], lab.run(run_id)["state"])
        raise
    raf = page.evaluate(RAF_RATE)
    page.evaluate("() => window.__qftlab.live.resetCounters()")
    time.sleep(seconds)
    stats = page.evaluate("() => window.__qftlab.live.stats")
    if lab.run(run_id)["state"] != "running":
        print(f"warning: the run ended during the measurement ({panels})")
    return {"panels": panels, "raf": raf, "stats": stats,
            "rows": page.evaluate("() => window.__qftlab.live.rows"),
            "frames": page.evaluate("() => window.__qftlab.live.panelFrames()")}


DESIGNER_PRESETS = ("paper-model", "vibration-clipped")
N_EDITS = 20
ROUND_TRIP = """async ([desc, parts, n]) => { const out = [];
  const tok = sessionStorage.getItem("qftlab.token");
  for (let i = 0; i < n; i++) { const t0 = performance.now();
    const r = await fetch("/api/v1/designs/evaluate", { method: "POST",
      headers: { "Content-Type": "application/json", Authorization: `Bearer ${tok}` },
      body: JSON.stringify({ description: desc, parts }) });
    const txt = await r.text(); JSON.parse(txt); out.push([performance.now() - t0, txt.length]); }
  return out; }"""


# the floor of any Plotly redraw on this machine now: restyle of one 1500-point line in a bare plot
BARE_RESTYLE = """() => { const d = document.createElement("div");
  d.style.width = "900px"; d.style.height = "500px"; document.body.append(d);
  const x = Array.from({ length: 1500 }, (_, i) => i);
  Plotly.newPlot(d, [{ x, y: x.map(Math.sin), type: "scatter", mode: "lines" }]); const out = [];
  for (let k = 0; k < 20; k++) { const t0 = performance.now();
    Plotly.restyle(d, { y: [x.map((v) => Math.sin(v + k))] }, [0]); out.push(performance.now() - t0); }
  Plotly.purge(d); d.remove(); return out; }"""


def pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q / 100 * (len(xs) - 1))))]


def measure_designer(page, lab, preset):
    page.goto(lab.base + f"/#/designer?preset={preset}")
    page.wait_for_function("(n) => window.__qftlab.designer"
                           " && (window.__qftlab.designer.result || {}).name === n"
                           " && window.__qftlab.designer.loopTrace()", arg=preset, timeout=180000)
    g0 = page.evaluate("() => window.__qftlab.designer.controller.gain")
    page.evaluate("() => window.__qftlab.designer.resetTimings()")
    for i in range(N_EDITS):
        seq = page.evaluate("() => window.__qftlab.designer.verdictSeq")
        page.fill("#gain-input", repr(g0 * (1.0 + 0.01 * (i + 1))))
        page.wait_for_function("(s) => window.__qftlab.designer.verdictSeq > s", arg=seq, timeout=60000)
        print(f"  {preset} edit {i + 1}/{N_EDITS}", file=sys.stderr, flush=True)
    # the edits paused: the chart's Plotly traces catch up with the moving layer (off the edit path)
    page.wait_for_function("() => window.__qftlab.designer.synced", timeout=60000)
    t = page.evaluate("() => window.__qftlab.designer.timings()")
    bare = page.evaluate(BARE_RESTYLE)
    tf = page.evaluate("() => { const c = window.__qftlab.designer.result.controller;"
                       " return {gain: c.gain, zeros: c.zeros, poles: c.poles}; }")
    desc = {"preset": preset, "controller": tf, "grid": {"n": 1500}}
    rt_analysis = page.evaluate(ROUND_TRIP, [desc, "analysis", N_EDITS])
    rt_all = page.evaluate(ROUND_TRIP, [desc, "all", 5])
    print(f"  {preset} round trips done", file=sys.stderr, flush=True)
    from rt_engine.core.qft import evaluate_design

    core = []
    for _ in range(N_EDITS):
        t0 = time.perf_counter()
        evaluate_design(desc, parts="analysis")
        core.append(1000 * (time.perf_counter() - t0))
    return {"preset": preset, "verdict": t["verdict"], "loop": t["loop"], "sync": t.get("sync", []),
            "bare": bare,
            "rt_analysis": [x[0] for x in rt_analysis], "kib_analysis": rt_analysis[0][1] / 1024,
            "rt_all": [x[0] for x in rt_all], "kib_all": rt_all[0][1] / 1024, "core": core}


def print_designer(results):
    for r in results:
        v, lp = r["verdict"], r["loop"]
        print(f"designer {r['preset']}: edit -> re-checked verdict drawn p50 {pct(v, 50):.0f} ms, "
              f"p95 {pct(v, 95):.0f} ms, max {max(v):.0f} ms over {len(v)} edits (target p95 <= 150 ms); "
              f"edit -> L0 redrawn p50 {pct(lp, 50):.1f} ms, p95 {pct(lp, 95):.1f} ms (target <= 16 ms)")
        if r["sync"]:
            print(f"  once the edits paused ({len(r['sync'])}x): the chart's Plotly traces caught up in "
                  f"{pct(r['sync'], 50):.0f} ms (a restyle redraws every trace; off the edit path)")
        print(f"  baselines: bare round trip parts=analysis ({r['kib_analysis']:.0f} KiB) "
              f"p50 {pct(r['rt_analysis'], 50):.0f} ms, p95 {pct(r['rt_analysis'], 95):.0f} ms; "
              f"full result ({r['kib_all']:.0f} KiB, the old per-edit request) "
              f"p50 {pct(r['rt_all'], 50):.0f} ms; "
              f"core evaluate_design(parts='analysis') in-process p50 {pct(r['core'], 50):.0f} ms, "
              f"p95 {pct(r['core'], 95):.0f} ms; bare Plotly restyle of one 1500-point line "
              f"p50 {pct(r['bare'], 50):.1f} ms")


def main() -> int:
    from playwright.sync_api import sync_playwright

    if "--designer" in sys.argv:
        return designer_only()

    with tempfile.TemporaryDirectory() as tmp:
        gen = lab_utils.lab.__wrapped__(_Factory(tmp))
        lab = next(gen)
        try:
            with sync_playwright() as pw:
                b = pw.chromium.launch(executable_path=lab_utils.CHROMIUM, args=lab_utils.CHROME_ARGS)
                page = b.new_page(viewport={"width": 1440, "height": 900})
                sign_in(page, lab)
                page.wait_for_selector("#engines-table")
                # page load: fresh navigation to the dashboard until its tables are filled
                loads = []
                for _ in range(5):
                    t0 = time.monotonic()
                    page.goto(lab.base + "/#/dashboard")
                    page.reload()
                    page.wait_for_selector("#engines-table")
                    loads.append(time.monotonic() - t0)
                raf = page.evaluate(RAF_RATE)
                # (the lab fixture already ran a warm-up run: the engine's kernels are loaded)
                run_id = lab.queue(mode="realtime", duration=60)
                lab.wait_state(run_id, "running", 120)
                # the ceiling while the run runs (engine pacing + backend busy): rAF of a page without plots
                page.goto(lab.base + "/#/admin")
                page.wait_for_selector("#users-table")
                raf_run = page.evaluate(RAF_RATE)
                results = []
                for panels in (PANELS, ALL_PANELS):
                    results.append(measure(page, lab, run_id, panels))
                designer = [measure_designer(page, lab, p) for p in DESIGNER_PRESETS]
                b.close()
        finally:
            gen.close()
    print(f"load average before/after: {LOAD0[0]:.2f} / {os.getloadavg()[0]:.2f} (1 min), "
          f"{os.cpu_count()} CPUs")
    print(f"page load (dashboard, reload until tables filled): median {statistics.median(loads):.3f} s, "
          f"max {max(loads):.3f} s over {len(loads)} (target <= 1 s)")
    print(f"bare rAF rate of a page without plots: {raf:.1f} fps idle, {raf_run:.1f} fps during the run")
    for r in results:
        st = r["stats"]
        print(f"live redraw rate, {len(r['panels'].split(','))} plots ({r['panels']}): {st['fps']:.1f} fps "
              f"(target >= 20), frames with new data {st['dataFps']:.1f}/s, "
              f"mean frame {st['meanDrawMs']:.1f} ms, "
              f"partial frames {st['partialFrames']}; rAF of the live page {r['raf']:.1f} fps "
              f"({st['rafs'] / st['seconds']:.1f}/s while measured), ratio {st['fps'] / r['raf']:.2f}; "
              f"{st['relayouts']} axis relayouts, {st['relayoutMs']:.0f} ms in all; "
              f"per-plot frames {json.dumps(r['frames'])}; rows {r['rows']}")
    print_designer(designer)
    return 0


class _Running:
    """A service already running (``--base URL``, admin password in QFTLAB_ADMIN_PASSWORD)."""

    def __init__(self, base):
        self.base = base


def _running_lab(base):
    yield _Running(base)


def designer_only() -> int:
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        if "--base" in sys.argv:                 # the designer needs no engine: an existing service
            gen = _running_lab(sys.argv[sys.argv.index("--base") + 1])
        else:
            gen = lab_utils.lab.__wrapped__(_Factory(tmp))
        lab = next(gen)
        try:
            with sync_playwright() as pw:
                b = pw.chromium.launch(executable_path=lab_utils.CHROMIUM, args=lab_utils.CHROME_ARGS)
                page = b.new_page(viewport={"width": 1440, "height": 900})
                page.set_default_timeout(120000)
                sign_in(page, lab, os.environ.get("QFTLAB_ADMIN_PASSWORD", lab_utils.ADMIN_PW))
                page.wait_for_selector("#engines-table")
                results = [measure_designer(page, lab, p) for p in DESIGNER_PRESETS]
                b.close()
        finally:
            gen.close()
    print(f"load average before/after: {LOAD0[0]:.2f} / {os.getloadavg()[0]:.2f} (1 min), "
          f"{os.cpu_count()} CPUs")
    print_designer(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
