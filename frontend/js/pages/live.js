// Live run: samples from the WebSocket go into a ring buffer; a fixed-rate render loop
// (requestAnimationFrame, capped at TARGET_FPS) redraws every live plot on every tick while the run
// is running, independent of the data rate. During the run the traces are stroked on a canvas
// over each Plotly plot (Plotly keeps the axes, whose ranges we set, and the legend); when the
// run is final the plots become ordinary Plotly traces with hover (SignalPlots.setData).

import * as api from "../api.js";
import { fmt, fmtDuration, h, select, toast } from "../dom.js";
import { RingBuffer } from "../ringbuffer.js";
import { PANELS, SignalPlots } from "../signalplots.js";
import { subscribe, watch as noticeAtEnd } from "../ws.js";
import { go } from "../main.js";
import { hasDamper } from "../meta.js";
import { remainingSeconds, timingCaused, tripText } from "../runfacts.js";
import { drawTelemetry } from "../telemetry.js";
import { badge, runLabel } from "./dashboard.js";

export const title = "Live run";

const TARGET_FPS = 30;
const CAPACITY = 150000;
const MAX_POINTS = 1000; // per trace in the final (hoverable Plotly) plots
const STATS_MS = 250; // the text stats are refreshed at 4 Hz

let st = null;

function newState() {
  return {
    unsub: null, raf: 0, buf: null, plots: null, windowSec: 10, mode: "window",
    lastDraw: 0, nextDue: 0, frames: 0, drawn: 0, partial: 0, dataFrames: 0, ticks: 0, t0: performance.now(), status: null,
    err: { n: 0, sq: 0, peak: 0, ref: 0 }, lastStats: 0, drawMs: 0, newRows: false,
    dirty: false, ended: false, final: false, run: null, telemetry: null, lastTelemetry: null,
  };
}

export async function render(root, route, session) {
  let id = Number(route.args[0]);
  if (!id) {
    const running = api.listOf(await api.get("/runs", { state: "running", limit: 1 })).data;
    const recent = running.length ? running : api.listOf(await api.get("/runs", { limit: 1 })).data;
    if (!recent.length) {
      root.append(h("h1", {}, "Live run"), h("p", { class: "muted" }, "No runs yet. ", h("a", { href: "#/schedule" }, "Schedule one"), "."));
      return;
    }
    id = recent[0].id;
    history.replaceState(null, "", `#/live/${id}`);
  }
  st = newState();
  const run = await api.get(`/runs/${id}`);
  st.run = run;
  const damper = hasDamper(run.controller);   // uncontrolled: no damper, no actuator tracking
  const NO_DAMPER_PANELS = ["damper", "hystx", "hystv", "track"];
  const panelsWanted = route.query.get("panels") ? route.query.get("panels").split(",")
    : damper ? null : PANELS.map((p) => p.id).filter((p) => !NO_DAMPER_PANELS.includes(p));

  const banner = h("div", { id: "live-status", class: "banner info", "aria-live": "polite" }, "connecting…");
  const bar = h("div", { class: "progress", id: "live-progress", role: "progressbar", "aria-valuemin": 0, "aria-valuemax": 100,
    "aria-valuenow": 0, "aria-label": "run progress" }, h("div", { style: "width: 0%" }));
  const after = h("div", { id: "live-after" });   // a trip's explanation, re-run
  const stats = h("dl", { class: "kv", id: "live-stats" });
  const winSel = select([["5", "last 5 s"], ["10", "last 10 s"], ["20", "last 20 s"], ["full", "full history"]], "10");
  winSel.id = "window-select";
  winSel.addEventListener("change", () => {
    st.mode = winSel.value === "full" ? "full" : "window";
    st.windowSec = Number(winSel.value) || Infinity;
    st.dirty = true; // live: the next frame uses the new window; final: a new Plotly draw
  });
  const abortBtn = session.hasRole("operator")
    ? h("button", { type: "button", class: "estop", id: "abort-run", onclick: async () => {
      try {
        await api.post(`/runs/${id}/abort`, { reason: "e-stop (operator)" });
        toast(`Abort sent to run #${id}.`, "info");
      } catch (e) {
        toast(`Abort failed: ${e.message}`);
      }
    } }, "Abort this run")
    : null;
  const plotRoot = h("div", { id: "live-plots" });
  const teleDiv = h("div", { class: "plot", id: "plot-telemetry", role: "img", "aria-label": "timing telemetry", hidden: true });
  const teleText = h("div", { class: "muted", id: "telemetry-text" }, "Timing telemetry appears here when the engine reports it.");
  root.append(
    h("h1", {}, "Live: ", runLabel(run), " ", h("span", { id: "live-badge" }, badge(run.state))),
    banner, bar, after,
    h("div", { class: "toolbar" }, h("label", { for: "window-select" }, "Show"), winSel, abortBtn,
      h("a", { class: "button", href: `#/runs/${id}` }, "Run detail")),
    stats, plotRoot,
    h("section", { class: "card" }, h("h2", {}, "Timing telemetry"), teleText, teleDiv));
  st.plots = new SignalPlots(plotRoot, { panels: panelsWanted || PANELS.map((p) => p.id), maxPoints: MAX_POINTS, onlyVisible: true });
  if (!["completed", "failed", "aborted", "cancelled"].includes(run.state)) st.plots.startLive();
  st.els = { banner, bar, after, stats, teleDiv, teleText, abortBtn, badge: root.querySelector("#live-badge") };
  st.damper = damper;
  st.canOperate = session.hasRole("operator");
  // measuring hooks (tests, benchmarks/bench_frontend.py): a "frame" is a render tick in which
  // every due live plot was actually redrawn (canvas stroked; synchronous, painted this frame)
  window.__qftlab.live = {
    get frames() { return st ? st.drawn : 0; },
    get rows() { return st && st.buf ? st.buf.total : 0; },
    points: (panel) => (st && st.plots ? st.plots.points(panel || "ground") : 0),
    panelFrames: () => (st && st.plots ? st.plots.panelFrames() : {}),
    visiblePanels: () => (st && st.plots ? [...st.plots.visible] : []),
    get live() { return !!(st && st.plots && st.plots.live); },
    get state() { return st && st.status ? st.status.state : null; },
    get reason() { return st && st.status ? st.status.reason : null; },
    // opened mid-run: when the first rows came (ms after the page opened) and which row they began at
    get firstRows() { return st && st.firstRows ? { ...st.firstRows } : null; },
    resetCounters() {
      if (!st) return;
      Object.assign(st, { drawn: 0, partial: 0, dataFrames: 0, ticks: 0, rafs: 0, drawMs: 0, t0: performance.now() });
      if (st.plots) Object.assign(st.plots, { relayouts: 0, relayoutMs: 0 });
    },
    get fps() { return st ? (1000 * st.drawn) / (performance.now() - st.t0) : 0; },
    get stats() {
      if (!st) return null;
      const el = performance.now() - st.t0;
      return { seconds: el / 1000, frames: st.drawn, partialFrames: st.partial, framesWithNewData: st.dataFrames, ticks: st.ticks,
        rafs: st.rafs, fps: (1000 * st.drawn) / el, dataFps: (1000 * st.dataFrames) / el, meanDrawMs: st.drawn ? st.drawMs / st.drawn : null,
        relayouts: st.plots ? st.plots.relayouts || 0 : 0, relayoutMs: st.plots ? st.plots.relayoutMs || 0 : 0 };
    },
  };
  drawStatus({ state: run.state, progress: run.progress, step: run.step, n_steps: run.n_steps, reason: run.reason, trip_step: run.trip_step });
  drawAfter(st, run);
  const mine = st;
  st.unsub = subscribe(id, (msg) => onMessage(mine, msg));
  if (["queued", "running"].includes(run.state)) noticeAtEnd(id);   // a browser notice when it ends
  st.raf = requestAnimationFrame((t) => frame(mine, t));
}

function onMessage(s, msg) {
  if (s !== st) return;
  if (msg.type === "samples") addSamples(s, msg);
  else if (msg.type === "status") drawStatus(msg);
  else if (msg.type === "telemetry") {
    s.telemetry = msg;
    s.dirty = true;
  } else if (msg.type === "end") {
    s.ended = true;
    s.dirty = true;
    drawStatus({ ...(s.status || {}), state: msg.state, reason: msg.reason ?? s.status?.reason ?? null });
    api.get(`/runs/${s.run.id}`).then((r) => {
      if (s !== st) return;
      s.run = r;
      drawStatus({ state: r.state, progress: r.progress, step: r.step, n_steps: r.n_steps, reason: r.reason, trip_step: r.trip_step });
      if (r.telemetry) drawTelemetry(s.els.teleDiv, s.els.teleText, r.telemetry);
      drawAfter(s, r);
    }).catch(() => {});
  } else if (msg.type === "closed") {
    drawStatus({ ...(s.status || {}), state: s.status?.state || "unknown", reason: `live stream refused (${msg.code}${msg.reason ? `: ${msg.reason}` : ""})` });
  }
}

function addSamples(s, msg) {
  if (!s.firstRows && msg.data.length) s.firstRows = { ms: performance.now() - s.t0, start: msg.start, rows: msg.data.length };
  if (!s.buf) s.buf = new RingBuffer([...msg.channels, "err"], CAPACITY);
  const dec = msg.decimation || 1;
  const idx = s.buf.index;
  const map = msg.channels.map((c) => idx[c]);
  const same = map.every((m, i) => m === i) && msg.channels.length === s.buf.channels.length - 1;
  const iErr = idx.err;
  const ixp0 = idx.xp;
  const ides0 = idx.xp_des;
  const rows = [];
  for (let i = 0; i < msg.data.length; i++) {
    const rowIndex = msg.start + i * dec;
    if (rowIndex <= s.buf.lastRow) continue; // re-sent after a reconnect
    let row = msg.data[i];
    if (!same) {
      const r = new Array(s.buf.channels.length).fill(NaN);
      map.forEach((m, j) => { if (m !== undefined) r[m] = row[j]; });
      row = r;
    } else row = row.concat(NaN);
    // derived channel: actuator tracking error xp - xp_des
    row[iErr] = ixp0 !== undefined && ides0 !== undefined ? row[ixp0] - row[ides0] : NaN;
    rows.push(row);
    s.buf.lastRow = rowIndex;
  }
  if (!rows.length) return;
  s.buf.push(rows);
  s.newRows = true;
  // running tracking error (xp - xp_des), RMS relative to the peak desired displacement
  const ixp = idx.xp;
  const ides = idx.xp_des;
  if (ixp !== undefined && ides !== undefined) {
    for (const r of rows) {
      const e = r[ixp] - r[ides];
      s.err.n++;
      s.err.sq += e * e;
      s.err.peak = Math.max(s.err.peak, Math.abs(e));
      s.err.ref = Math.max(s.err.ref, Math.abs(r[ides]));
    }
  }
  s.dirty = true;
}

function drawStatus(msg) {
  if (!st) return;
  st.status = { ...(st.status || {}), ...msg };
  const m = st.status;
  const pct = (100 * (m.progress || 0)).toFixed(1);
  const final = ["completed", "failed", "aborted", "cancelled"].includes(m.state);
  const cls = m.state === "completed" ? "ok" : final ? "error" : "info";
  const text = `${m.state}${m.state === "running" || m.state === "queued" ? ` — ${pct} % (step ${m.step ?? 0} of ${m.n_steps ?? "?"})` : ""}` +
    (m.reason ? ` — ${tripText(m.reason, m.trip_step, st.run?.spec?.dt)}` : "");
  st.els.banner.className = `banner ${cls}`;
  st.els.banner.textContent = text;
  st.els.badge.replaceChildren(badge(m.state));
  drawBar(st, m.state === "completed" ? 1 : m.progress || 0, final);
  st.els.bar.hidden = final && m.state !== "completed";
  if (st.els.abortBtn) {
    st.els.abortBtn.disabled = m.state === "queued";
    st.els.abortBtn.hidden = final;   // nothing to abort after the end
  }
}

/** After a failed or aborted end: the re-run button and, when the timing caused it, a hint. */
function drawAfter(s, run) {
  if (s !== st) return;
  const bad = ["failed", "aborted"].includes(run.state);
  if (!bad) {
    s.els.after.replaceChildren();
    return;
  }
  const tel = run.telemetry || {};
  const facts = [
    tel.measurement_timeout_steps != null ? `the measurement timeout is ${tel.measurement_timeout_steps} step${tel.measurement_timeout_steps === 1 ? "" : "s"}${tel.measurement_timeout_ms != null ? ` (${fmt(tel.measurement_timeout_ms)} ms)` : ""}` : "",
    tel.missed_deadlines ? `${tel.missed_deadlines} of ${tel.steps ?? "?"} steps missed their deadline` : "",
  ].filter(Boolean);
  const hint = timingCaused(run)
    ? h("p", { class: "warn", id: "timing-hint" }, "The host's timing caused this, not the structure: the rig's reply did not come in time",
      facts.length ? ` (${facts.join("; ")})` : "",
      ". A re-run on a quieter machine usually completes; a longer measurement timeout (a limit override) tolerates late replies.")
    : null;
  const rerun = s.canOperate ? h("button", { type: "button", id: "rerun-live", class: "primary", onclick: async (ev) => {
    ev.target.disabled = true;
    try {
      const out = await api.post(`/runs/${run.id}/rerun`, {});
      toast(`Queued run #${out.run_id}.`, "info");
      go(`#/live/${out.run_id}`);
    } catch (e) {
      ev.target.disabled = false;
      toast(`Re-run refused: ${e.message}`);
    }
  } }, "Re-run") : null;
  s.els.after.replaceChildren(h("div", { class: "toolbar" }, rerun, hint));
}

/** The progress bar at fraction ``p`` (it only moves forward while running, unless ``force``). */
function drawBar(s, p, force = false) {
  p = Math.max(0, Math.min(1, p));
  if (!force && p <= (s.barAt || 0)) return;
  s.barAt = p;
  s.els.bar.firstChild.style.width = `${(100 * p).toFixed(1)}%`;
  s.els.bar.setAttribute("aria-valuenow", Math.round(100 * p));
}

/** Remember (time, step) while running: the remaining time comes from the steps still to go. */
function noteStep(s, m) {
  if (m.state !== "running" || m.step == null) return;
  const now = performance.now();
  if (!s.steps0 || m.step < s.steps0.step) s.steps0 = { t: now, step: m.step };
  s.stepsNow = { t: now, step: m.step };
}

function frame(s, now) {
  if (s !== st) return;
  s.raf = requestAnimationFrame((t) => frame(s, t));
  s.rafs = (s.rafs || 0) + 1;
  // cap at TARGET_FPS on average (a due time advancing by the period) without halving the rate
  // when the browser's own frame interval is irregular or just under the period (under load)
  const period = 1000 / TARGET_FPS;
  if (now < s.nextDue - 6) return;
  s.nextDue = Math.max(s.nextDue + period, now); // falling behind: draw at the next tick
  s.lastDraw = now;
  s.ticks++;
  try {
    if (s.plots.live) {
      if (s.ended) finalDraw(s);
      else drawLive(s, now);
    } else if (s.dirty && s.buf && s.buf.length) finalDraw(s);
    if (s.telemetry && s.telemetry !== s.lastTelemetry) {
      drawTelemetry(s.els.teleDiv, s.els.teleText, s.telemetry);
      s.lastTelemetry = s.telemetry;
    }
  } catch (e) {
    console.warn("live redraw failed", e);
  }
}

/** One live frame: every due plot redrawn from the ring buffer (fixed rate, new data or not). */
function drawLive(s, now) {
  if (!s.buf || !s.buf.length) return;
  const t1 = performance.now();
  const view = { mode: s.mode, windowSec: s.windowSec, duration: expectedDuration(s) };
  const r = s.plots.drawLive(s.buf, view);
  if (r.due && r.drawn === r.due) {
    s.drawn++;
    s.drawMs += performance.now() - t1;
    if (s.newRows) s.dataFrames++;
  } else if (r.drawn) s.partial++;
  s.newRows = false;
  s.dirty = false;
  if (now - s.lastStats >= STATS_MS) {
    s.lastStats = now;
    drawStats(s);
  }
}

/** The run is final (or was when the page opened): ordinary Plotly traces with hover. */
function finalDraw(s) {
  s.dirty = false;
  s.final = true;
  if (!s.buf || !s.buf.length) {
    s.plots.stopLive();
    return;
  }
  const b = s.buf;
  const win = s.mode === "full" ? Infinity : s.windowSec;
  s.plots.setData(b.window(b.channels, win));
  drawStats(s);
}

function expectedDuration(s) {
  const m = s.status || {};
  const dt = s.run && s.run.spec ? s.run.spec.dt : null;
  if (m.n_steps && dt) return m.n_steps * dt;
  return s.run && s.run.spec && s.run.spec.duration ? s.run.spec.duration : null;
}

function drawStats(s) {
  const b = s.buf;
  const t = b.column("t");
  const tNow = t[t.length - 1];
  const m = s.status || {};
  const rms = s.err.n ? Math.sqrt(s.err.sq / s.err.n) : null;
  const rel = rms !== null && s.err.ref > 0 ? (100 * rms) / s.err.ref : null;
  const rowsPerStep = m.n_steps ? m.n_steps : null;
  // the newest row received is a fresher step than the last status (heartbeats come every ~1 s)
  const step = Math.max(m.step || 0, b.lastRow + 1);
  noteStep(s, { ...m, step });
  const left = s.ended ? null : remainingSeconds(s.run, { ...m, step }, s.steps0, s.stepsNow);
  if (m.state === "running" && m.n_steps) drawBar(s, step / m.n_steps);
  s.els.stats.replaceChildren(
    h("dt", {}, "record time"), h("dd", {}, `${fmt(tNow, 4)} s`),
    h("dt", {}, "samples received"), h("dd", {}, `${b.total}${rowsPerStep ? ` (display-decimated, ${m.n_steps} steps in all)` : ""}`),
    ...(s.damper ? [
      h("dt", {}, "tracking error RMS"), h("dd", { id: "tracking-rms" }, rms === null ? "—" : `${fmt(rms * 1000, 3)} mm (${fmt(rel, 3)} % of peak desired)`),
      h("dt", {}, "tracking error peak"), h("dd", {}, s.err.n ? `${fmt(s.err.peak * 1000, 3)} mm` : "—")] : []),
    h("dt", {}, "redraw rate"), h("dd", { id: "redraw-rate" }, `${fmt((1000 * s.drawn) / (performance.now() - s.t0), 3)} fps (full frames since the page opened)`),
    h("dt", {}, "remaining"), h("dd", { id: "live-remaining" }, left === null ? "—" : fmtDuration(left)),
  );
}

export function destroy() {
  if (!st) return;
  cancelAnimationFrame(st.raf);
  if (st.unsub) st.unsub();
  if (st.plots) st.plots.destroy();
  if (st.els?.teleDiv) Plotly.purge(st.els.teleDiv);
  st = null;
}
