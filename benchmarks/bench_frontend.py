"""Browser dashboard speed: live redraw rate with four plots during a real-time run (target >= 20 fps)
and page load time on localhost (target <= 1 s).

Starts the real backend + engine (`qftlab serve`, or uvicorn + `qftlab engine` when serve is absent) in
a temporary QFTLAB_HOME on a free port, queues a realtime El Centro run and drives Debian's Chromium.
Baseline measured in the same run: the bare requestAnimationFrame rate of the same page (the most a
rAF-driven redraw could reach on this machine now), so the figure can be read as a ratio.

    .venv/bin/python benchmarks/bench_frontend.py
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "browser"))

import conftest as lab_utils  # noqa: E402  (the browser tests' process launcher, reused)

PANELS = "ground,disp,acc,damper"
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
                # warm-up run first: the engine's first run compiles its numba kernels
                lab.wait_state(lab.queue(duration=1), ("completed", "failed"), 180)
                run_id = lab.queue(mode="realtime", duration=25)
                lab.wait_state(run_id, "running", 60)
                page.goto(lab.base + f"/#/live/{run_id}?panels={PANELS}")
                ready = "() => window.__qftlab.live && window.__qftlab.live.points('ground') > 50"
                try:
                    page.wait_for_function(ready, timeout=60000)
                except Exception:
                    print("live page never filled:", page.url, page.inner_text("#page")[:500],
                          lab.run(run_id)["state"])
                    raise
                page.evaluate("() => window.__qftlab.live.resetCounters()")
                time.sleep(6)
                fps = page.evaluate("() => window.__qftlab.live.fps")
                rows = page.evaluate("() => window.__qftlab.live.rows")
                b.close()
        finally:
            gen.close()
    print(f"page load (dashboard, reload until tables filled): median {statistics.median(loads):.3f} s, "
          f"max {max(loads):.3f} s over {len(loads)} (target <= 1 s)")
    print(f"live redraw rate, four plots ({PANELS}): {fps:.1f} fps (target >= 20); "
          f"bare rAF rate of the page {raf:.1f} fps; ratio {fps / raf:.2f}; display rows received {rows}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
