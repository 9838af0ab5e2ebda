// Live run: samples from the WebSocket go into a ring buffer; a fixed-rate render loop
// (requestAnimationFrame, capped at TARGET_FPS) draws whatever arrived, independent of the data
// rate: sliding window via Plotly.extendTraces(maxPoints), full history via Plotly.react.

import * as api from "../api.js";
import { fmt, fmtDuration, h, parseTime, select, toast } from "../dom.js";
import { RingBuffer } from "../ringbuffer.js";
import { PANELS, SignalPlots } from "../signalplots.js";
import { subscribe } from "../ws.js";
import { drawTelemetry } from "../telemetry.js";
import { badge, runLabel } from "./dashboard.js";

export const title = "Live run";

const TARGET_FPS = 30;
const CAPACITY = 150000;
const MAX_POINTS = 800; // per trace on screen: every k-th received row in window mode

let st = null;

function newState() {
  return {
    unsub: null, raf: 0, buf: null, stride: 1, plots: null, drawnTotal: 0, windowSec: 10, mode: "window",
    lastDraw: 0, frames: 0, drawn: 0, t0: performance.now(), status: null, err: { n: 0, sq: 0, peak: 0, ref: 0 },
    dirty: false, ended: false, run: null, telemetry: null, lastTelemetry: null,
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
  const panelsWanted = route.query.get("panels") ? route.query.get("panels").split(",") : null;

  const banner = h("div", { id: "live-status", class: "banner info", "aria-live": "polite" }, "connecting…");
  const stats = h("dl", { class: "kv", id: "live-stats" });
  const winSel = select([["5", "last 5 s"], ["10", "last 10 s"], ["20", "last 20 s"], ["full", "full history"]], "10");
  winSel.id = "window-select";
  winSel.addEventListener("change", () => {
    st.mode = winSel.value === "full" ? "full" : "window";
    st.windowSec = Number(winSel.value) || Infinity;
    st.drawnTotal = -1; // force a full redraw
    st.dirty = true;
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
    banner,
    h("div", { class: "toolbar" }, h("label", { for: "window-select" }, "Show"), winSel, abortBtn,
      h("a", { class: "button", href: `#/runs/${id}` }, "Run detail")),
    stats, plotRoot,
    h("section", { class: "card" }, h("h2", {}, "Timing telemetry"), teleText, teleDiv));
  st.plots = new SignalPlots(plotRoot, { panels: panelsWanted || PANELS.map((p) => p.id), maxPoints: MAX_POINTS, onlyVisible: true });
  st.els = { banner, stats, teleDiv, teleText, badge: root.querySelector("#live-badge") };
  window.__qftlab.live = {
    get frames() { return st ? st.drawn : 0; },
    get rows() { return st && st.buf ? st.buf.total : 0; },
    points: (panel) => (st && st.plots ? st.plots.points(panel || "ground") : 0),
    get state() { return st && st.status ? st.status.state : null; },
    get reason() { return st && st.status ? st.status.reason : null; },
    resetCounters() { if (st) { st.drawn = 0; st.t0 = performance.now(); } },
    get fps() { return st ? (1000 * st.drawn) / (performance.now() - st.t0) : 0; },
  };
  drawStatus({ state: run.state, progress: run.progress, step: run.step, n_steps: run.n_steps, reason: run.reason });
  const mine = st;
  st.unsub = subscribe(id, (msg) => onMessage(mine, msg));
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
    drawStatus({ ...(s.status || {}), state: msg.state, reason: msg.reason ?? s.status?.reason ?? null });
    api.get(`/runs/${s.run.id}`).then((r) => {
      if (s !== st) return;
      drawStatus({ state: r.state, progress: r.progress, step: r.step, n_steps: r.n_steps, reason: r.reason, trip_step: r.trip_step });
      if (r.telemetry) drawTelemetry(s.els.teleDiv, s.els.teleText, r.telemetry);
    }).catch(() => {});
  } else if (msg.type === "closed") {
    drawStatus({ ...(s.status || {}), state: s.status?.state || "unknown", reason: `live stream refused (${msg.code}${msg.reason ? `: ${msg.reason}` : ""})` });
  }
}

function addSamples(s, msg) {
  if (!s.buf) s.buf = new RingBuffer(msg.channels, CAPACITY);
  const dec = msg.decimation || 1;
  const idx = s.buf.index;
  const map = msg.channels.map((c) => idx[c]);
  const same = map.every((m, i) => m === i) && msg.channels.length === s.buf.channels.length;
  const rows = [];
  for (let i = 0; i < msg.data.length; i++) {
    const rowIndex = msg.start + i * dec;
    if (rowIndex <= s.buf.lastRow) continue; // re-sent after a reconnect
    let row = msg.data[i];
    if (!same) {
      const r = new Array(s.buf.channels.length).fill(NaN);
      map.forEach((m, j) => { if (m !== undefined) r[m] = row[j]; });
      row = r;
    }
    rows.push(row);
    s.buf.lastRow = rowIndex;
  }
  if (!rows.length) return;
  s.buf.push(rows);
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
    (m.reason ? ` — reason: ${m.reason}` : "") + (m.trip_step != null ? ` (at step ${m.trip_step})` : "");
  st.els.banner.className = `banner ${cls}`;
  st.els.banner.textContent = text;
  st.els.badge.replaceChildren(badge(m.state));
}

function frame(s, now) {
  if (s !== st) return;
  s.raf = requestAnimationFrame((t) => frame(s, t));
  if (now - s.lastDraw < 1000 / TARGET_FPS - 2 || !s.dirty) return;
  s.lastDraw = now;
  s.dirty = false;
  try {
    draw(s);
  } catch (e) {
    console.warn("live redraw failed", e);
  }
  s.drawn++;
}

function draw(s) {
  const b = s.buf;
  if (b && b.length) {
    const names = b.channels;
    const win = s.mode === "full" ? Infinity : s.windowSec;
    const rows = rowsPerWindow(b, s.windowSec);
    const k = s.mode === "full" ? 1 : Math.max(1, Math.ceil(rows / MAX_POINTS));
    if (s.mode === "full" || s.drawnTotal < 0 || !s.plots.drawn || k !== s.stride || b.total - s.drawnTotal > b.length) {
      s.stride = k;
      s.plots.setData(strided(b.window(names, win), k, b.total));
    } else if (b.total > s.drawnTotal) {
      const back = s.plots.catchUp();
      if (back) s.plots.setData(strided(b.window(names, win), k, b.total), back);
      const n = b.total - s.drawnTotal;
      const cols = {};
      for (const c of names) {
        const col = b.column(c);
        cols[c] = col.subarray(col.length - n);
      }
      s.plots.extend(strided(cols, k, b.total), Math.ceil(rows / k));
    }
    s.drawnTotal = b.total;
    drawStats(s);
  }
  if (s.telemetry && s.telemetry !== s.lastTelemetry) {
    drawTelemetry(s.els.teleDiv, s.els.teleText, s.telemetry);
    s.lastTelemetry = s.telemetry;
  }
}

/** Keep the rows whose global index (total - len + i) is a multiple of k: stable across frames. */
function strided(cols, k, total) {
  if (k <= 1) return cols;
  const out = {};
  for (const [name, a] of Object.entries(cols)) {
    const first = total - a.length;
    const start = (k - (first % k)) % k;
    const r = new Float64Array(Math.max(0, Math.ceil((a.length - start) / k)));
    for (let i = start, j = 0; i < a.length; i += k, j++) r[j] = a[i];
    out[name] = r;
  }
  return out;
}

function rowsPerWindow(b, seconds) {
  return maxPointsFor(b, seconds);
}

function maxPointsFor(b, seconds) {
  const t = b.column("t");
  if (t.length < 2) return 1000;
  const rate = (t.length - 1) / Math.max(1e-9, t[t.length - 1] - t[0]);
  return Math.max(50, Math.ceil(rate * seconds));
}

function drawStats(s) {
  const b = s.buf;
  const t = b.column("t");
  const tNow = t[t.length - 1];
  const m = s.status || {};
  const rms = s.err.n ? Math.sqrt(s.err.sq / s.err.n) : null;
  const rel = rms !== null && s.err.ref > 0 ? (100 * rms) / s.err.ref : null;
  const rowsPerStep = m.n_steps ? m.n_steps : null;
  s.els.stats.replaceChildren(
    h("dt", {}, "record time"), h("dd", {}, `${fmt(tNow, 4)} s`),
    h("dt", {}, "samples received"), h("dd", {}, `${b.total}${rowsPerStep ? ` (display-decimated, ${m.n_steps} steps in all)` : ""}`),
    h("dt", {}, "tracking error RMS"), h("dd", { id: "tracking-rms" }, rms === null ? "—" : `${fmt(rms * 1000, 3)} mm (${fmt(rel, 3)} % of peak desired)`),
    h("dt", {}, "tracking error peak"), h("dd", {}, s.err.n ? `${fmt(s.err.peak * 1000, 3)} mm` : "—"),
    h("dt", {}, "redraw rate"), h("dd", { id: "redraw-rate" }, `${fmt((1000 * s.drawn) / (performance.now() - s.t0), 3)} fps`),
    h("dt", {}, "remaining"), h("dd", {}, m.progress > 0 && s.run.started_at ? fmtDuration(((Date.now() - parseTime(s.run.started_at)) / 1000) * (1 - m.progress) / m.progress) : "—"),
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
