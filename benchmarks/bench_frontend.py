"""Browser dashboard speed: live redraw rate with four plots during a real-time run (target >= 20 fps)
and page load time on localhost (target <= 1 s).

Starts the real backend + engine (`qftlab serve`, or uvicorn + `qftlab engine` when serve is absent) in
a temporary QFTLAB_HOME on a free port, queues a realtime El Centro run and drives Debian's Chromium
(`--disable-gpu`, software rendering). Measured on the live page during the run, after the plots
filled: frames per second in which EVERY due live plot was redrawn (counted in the render callback
after the canvases were stroked; the page's own hook `window.__qftlab.live.stats`), the frames that
carried new rows, and the mean cost of one frame. Baselines in the same run: the bare
requestAnimationFrame rate of an idle page and of the live page while it streams (the most a
rAF-driven redraw can reach on this machine right now), so the figure can be read as a ratio. The
load average is printed: the box is shared, and the rAF rate itself drops under load.

    .venv/bin/python benchmarks/bench_frontend.py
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
sys.path.insert(0, str(ROOT / "tests" / "browser"))

import conftest as lab_utils  # noqa: E402  (the browser tests' process launcher, reused)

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


def main() -> int:
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        gen = lab_utils.lab.__wrapped__(_Factory(tmp))
        lab = next(gen)
        try:
            with sync_playwright() as pw:
                b = pw.chromium.launch(executable_path=lab_utils.CHROMIUM, args=lab_utils.CHROME_ARGS)
                page = b.new_page(viewport={"width": 1440, "height": 900})
                lab_utils.sign_in(page, lab)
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
