// The standard set of run plots (paper Figs. 11, 17-18, 24-27), shared by the live page and the
// run-detail page. Data comes in as columns {name: array}; derived channel "err" = xp - xp_des.

import { h } from "./dom.js";
import { decimateMinMax, stride } from "./ringbuffer.js";
import { decimateRows, fitRange, strideRows, strokeTraces, windowStart } from "./liveview.js";
import { COLORS, CONFIG, axisTitle, display, label, layout, plot } from "./plots.js";

export const PANELS = [
  { id: "ground", title: "Ground acceleration (scaled record)", x: "t", y: [["ag"]], yTitle: axisTitle("ag", "ag") },
  { id: "disp", title: "Floor displacements relative to the ground", x: "t", y: [["x1"], ["x2"], ["x3"]], yTitle: axisTitle("displacement", "x1") },
  { id: "acc", title: "Floor absolute accelerations", x: "t", y: [["a1"], ["a2"], ["a3"]], yTitle: axisTitle("acceleration", "a1") },
  { id: "damper", title: "Damper force and voltage", x: "t", y: [["f_d"], ["f_des"], ["v_cmd", "y2"], ["u_f", "y2"]], yTitle: axisTitle("force", "f_d"), y2Title: "voltage [V]" },
  { id: "hystx", title: "Hysteresis: damper force vs piston displacement", x: "xp", xTitle: "piston displacement xp [mm]", y: [["f_d"]], xy: true, yTitle: axisTitle("force f_d", "f_d") },
  { id: "hystv", title: "Hysteresis: damper force vs piston velocity", x: "vp", xTitle: "piston velocity vp [mm/s]", y: [["f_d"]], xy: true, yTitle: axisTitle("force f_d", "f_d") },
  { id: "track", title: "Actuator tracking (piston displacement)", x: "t", y: [["xp_des"], ["xp_cmd"], ["xp"], ["err", "y2"]], yTitle: axisTitle("piston displacement", "xp"), y2Title: axisTitle("tracking error", "err") },
];

const LIVE_LINE_WIDTH = 1;

export const NEEDED = ["t", "ag", "x1", "x2", "x3", "a1", "a2", "a3", "f_d", "f_des", "v_cmd", "u_f", "xp", "vp", "xp_des", "xp_cmd"];

function column(cols, name) {
  if (name === "err") {
    const a = cols.xp;
    const b = cols.xp_des;
    if (!a || !b) return [];
    const out = new Float64Array(a.length);
    for (let i = 0; i < a.length; i++) out[i] = a[i] - b[i];
    return out;
  }
  return cols[name] || [];
}

function scaleArr(arr, name) {
  const [f] = display(name);
  const out = new Array(arr.length);
  for (let i = 0; i < arr.length; i++) out[i] = arr[i] * f;
  return out;
}

export class SignalPlots {
  /**
   * @param {HTMLElement} root container (a grid is created inside)
   * @param {object} opts {panels: ids to show, maxPoints per trace, onZoom(panelId, [t0, t1])}
   */
  constructor(root, opts = {}) {
    this.panels = PANELS.filter((p) => !opts.panels || opts.panels.includes(p.id));
    this.maxPoints = opts.maxPoints || 2000;
    this.grid = h("div", { class: "plot-grid" });
    root.append(this.grid);
    this.divs = {};
    for (const p of this.panels) {
      const d = h("div", { class: "plot", id: `plot-${p.id}`, role: "img", "aria-label": p.title });
      this.grid.append(h("div", { class: "plot-wrap" }, d));
      this.divs[p.id] = d;
    }
    this.onZoom = opts.onZoom;
    this.drawn = false;
    this.redraws = 0;
    // panels scrolled out of view are redrawn at a lower rate in live mode
    this.visible = new Set(this.panels.map((p) => p.id));
    if (opts.onlyVisible && typeof IntersectionObserver !== "undefined") {
      this.observer = new IntersectionObserver((entries) => {
        for (const e of entries) {
          const id = e.target.id.replace(/^plot-/, "");
          if (e.isIntersecting) this.visible.add(id);
          else this.visible.delete(id);
        }
      });
      Object.values(this.divs).forEach((d) => this.observer.observe(d));
    }
  }

  layoutFor(p) {
    const xName = p.x;
    const xTitle = p.xTitle || (xName === "t" ? "time [s]" : axisTitle(label(xName), xName));
    const extra = {};
    // the right axis keeps ticks of its own (round numbers: 0 1 2 3 4 5 V), not ones synced to
    // the left axis' grid (0 1.3 2.6 3.9 5.2), and draws no second grid over the first
    if (p.y2Title) extra.yaxis2 = { title: { text: p.y2Title }, overlaying: "y", side: "right", zeroline: false, automargin: true,
      tickmode: "auto", nticks: 6, showgrid: false };
    return layout(p.title, xTitle, p.yTitle, extra);
  }

  traceFor(p, i, x, y) {
    const [name, axis] = p.y[i];
    const unit = display(name)[1];
    return {
      type: "scatter",
      mode: "lines",
      name: label(name),
      x,
      y,
      yaxis: axis || "y",
      line: { width: 1.2, color: COLORS[i % COLORS.length], dash: axis === "y2" ? "dot" : "solid" },
      visible: name === "f_des" ? "legendonly" : true,
      hovertemplate: `%{y:.4g} ${unit}<extra>${label(name)}</extra>`,
    };
  }

  /** Full redraw (Plotly.react) from columns, decimated to maxPoints per trace. */
  setData(cols, only = null) {
    if (this.live && !only) this.stopLive();
    for (const p of this.panels) {
      if (only && !only.has(p.id)) continue;
      const xRaw = column(cols, p.x);
      const traces = p.y.map(([name], i) => {
        const yRaw = column(cols, name);
        let x;
        let y;
        if (p.xy) [x, y] = stride([scaleArr(xRaw, p.x), scaleArr(yRaw, name)], this.maxPoints);
        else ({ x, y } = decimateMinMax(scaleArr(xRaw, p.x), scaleArr(yRaw, name), this.maxPoints));
        return this.traceFor(p, i, x, y);
      });
      plot(this.divs[p.id], traces, this.layoutFor(p));
      this.hookZoom(p);
    }
    this.drawn = true;
    this.redraws++;
  }

  // ---- live mode: Plotly draws axes/legend only, the traces are stroked on a canvas ----

  /**
   * Switch every panel to live drawing: empty Plotly traces (legend, axes with ranges we set),
   * no hover, and a canvas over each plot area. drawLive() then strokes the data every frame.
   */
  startLive() {
    this.live = {};
    this.liveFrame = 0;
    for (const p of this.panels) {
      const d = this.divs[p.id];
      const lay = this.layoutFor(p);
      lay.hovermode = false;
      lay.dragmode = false;
      lay.uirevision = "live";
      lay.xaxis = { ...lay.xaxis, autorange: false, range: p.xy ? [-1, 1] : [0, 10] };
      lay.yaxis = { ...lay.yaxis, autorange: false, range: [-1, 1] };
      if (lay.yaxis2) lay.yaxis2 = { ...lay.yaxis2, autorange: false, range: [-1, 1] };
      // one off-range point per trace: Plotly leaves traces without data out of the legend
      // live lines are 1 px and solid (Skia's hairline path; dashes and wider anti-aliased lines
      // cost several times more to rasterise in software), so the legend shows them solid too
      const traces = p.y.map((_, i) => {
        const tr = this.traceFor(p, i, [null], [null]);
        return { ...tr, line: { ...tr.line, width: LIVE_LINE_WIDTH, dash: "solid" }, hoverinfo: "skip", hovertemplate: undefined };
      });
      const canvas = h("canvas", { class: "live-canvas", "aria-hidden": "true" });
      d.parentElement.append(canvas);
      const ps = { canvas, ctx: canvas.getContext("2d"), ranges: { x: lay.xaxis.range, y: lay.yaxis.range, y2: lay.yaxis2 ? lay.yaxis2.range : null },
        geom: null, points: 0, frames: 0 };
      this.live[p.id] = ps;
      Plotly.react(d, traces, lay, { ...CONFIG, displayModeBar: false });
      this.syncGeom(p.id);
      if (typeof ResizeObserver !== "undefined") {
        ps.resize = new ResizeObserver(() => { ps.geom = null; });
        ps.resize.observe(d);
      }
    }
    this.drawn = false;
  }

  /** Place the canvas exactly over the Plotly plot area (after a draw or resize). */
  syncGeom(id) {
    const d = this.divs[id];
    const ps = this.live[id];
    const fl = d._fullLayout;
    if (!fl || !fl._size) return false;
    const { l, t, w, h: hh } = fl._size;
    const dpr = window.devicePixelRatio || 1;
    const c = ps.canvas;
    c.style.left = `${d.offsetLeft + d.clientLeft + l}px`;
    c.style.top = `${d.offsetTop + d.clientTop + t}px`;
    c.style.width = `${w}px`;
    c.style.height = `${hh}px`;
    if (c.width !== Math.round(w * dpr) || c.height !== Math.round(hh * dpr)) {
      c.width = Math.round(w * dpr);
      c.height = Math.round(hh * dpr);
    }
    ps.geom = { w, h: hh, dpr };
    return true;
  }

  /**
   * Draw the rows of a RingBuffer on every live panel. view = {mode: "window"|"full", windowSec,
   * duration (s, or null)}. Off-screen panels are drawn every 8th frame only. Returns the number
   * of panels drawn and how many were due (all due panels drawn = one full frame).
   */
  drawLive(buf, view) {
    if (!this.live || !buf || !buf.length) return { drawn: 0, due: 0 };
    this.liveFrame++;
    const ic = buf.index;
    const it = ic.t;
    const tEnd = buf.get(it, buf.length - 1);
    const full = view.mode === "full";
    const W = full ? Infinity : view.windowSec;
    let drawn = 0;
    let due = 0;
    for (const p of this.panels) {
      const ps = this.live[p.id];
      if (!this.visible.has(p.id) && this.liveFrame % 8 !== 0) continue;
      due++;
      const d = this.divs[p.id];
      if (!ps.geom && !this.syncGeom(p.id)) continue;
      const { w, h: hh, dpr } = ps.geom;
      const xc = ic[p.x];
      const [fx] = display(p.x);
      const shown = p.y.map(([name], i) => ({ name, i, axis: p.y[i][1] || "y", c: ic[name] }))
        .filter((tr) => tr.c !== undefined && (!d.data || !d.data[tr.i] || d.data[tr.i].visible === undefined || d.data[tr.i].visible === true));
      const relayout = {};
      let series;
      if (!p.xy) {
        const x0 = full ? 0 : windowStart(tEnd, W);
        const x1 = full ? Math.max(view.duration || 0, tEnd, 1) : x0 + W;
        const from = full ? 0 : buf.lowerBound("t", x0);
        const dec = decimateRows(buf, xc, shown.map((tr) => tr.c), from, buf.length, Math.max(50, Math.round(w)));
        series = shown.map((tr, j) => ({ ...tr, x: dec.x[j], y: dec.y[j], n: dec.n[j], lo: dec.lo[j], hi: dec.hi[j] }));
        if (ps.ranges.x[0] !== x0 || ps.ranges.x[1] !== x1) {
          ps.ranges.x = [x0, x1];
          relayout["xaxis.range"] = ps.ranges.x;
        }
      } else {
        const from = full ? 0 : buf.lowerBound("t", tEnd - W);
        series = shown.map((tr) => {
          const s = strideRows(buf, xc, tr.c, from, buf.length, 2000);
          return { ...tr, x: s.x, y: s.y, n: s.n, lo: s.ylo, hi: s.yhi, xlo: s.xlo, xhi: s.xhi };
        });
        if (series.length) {
          const xlo = Math.min(...series.map((s) => s.xlo)) * fx;
          const xhi = Math.max(...series.map((s) => s.xhi)) * fx;
          const nx = fitRange(ps.ranges.x, Math.min(xlo, xhi), Math.max(xlo, xhi));
          if (nx !== ps.ranges.x) {
            ps.ranges.x = nx;
            relayout["xaxis.range"] = nx;
          }
        }
      }
      for (const axis of ["y", "y2"]) {
        const on = series.filter((s) => s.axis === axis && s.n > 0);
        if (!on.length) continue;
        const f = display(on[0].name)[0];
        const lo = Math.min(...on.map((s) => s.lo * f));
        const hi = Math.max(...on.map((s) => s.hi * f));
        const key = axis === "y" ? "y" : "y2";
        const nr = fitRange(ps.ranges[key], Math.min(lo, hi), Math.max(lo, hi));
        if (nr !== ps.ranges[key]) {
          ps.ranges[key] = nr;
          relayout[`${axis === "y" ? "yaxis" : "yaxis2"}.range`] = nr;
        }
      }
      if (Object.keys(relayout).length) {
        const t0 = performance.now();
        Plotly.relayout(d, relayout);
        this.syncGeom(p.id);
        this.relayouts = (this.relayouts || 0) + 1;
        this.relayoutMs = (this.relayoutMs || 0) + performance.now() - t0;
      }
      const ctx = ps.ctx;
      ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
      ctx.clearRect(0, 0, w, hh);
      ps.points = strokeTraces(ctx, w, hh, series.map((s) => {
        const tr = d.data && d.data[s.i];
        return { x: s.x, y: s.y, n: s.n, fx, fy: display(s.name)[0], xr: ps.ranges.x, yr: ps.ranges[s.axis === "y2" ? "y2" : "y"] || [-1, 1],
          color: tr ? tr.line.color : COLORS[s.i % COLORS.length], width: LIVE_LINE_WIDTH, dash: null };
      }));
      ps.pointsPerTrace = series.length ? Math.min(...series.map((s) => s.n)) : 0;
      ps.frames++;
      drawn++;
    }
    return { drawn, due };
  }

  /** Leave live mode: remove the canvases (setData then draws real, hoverable Plotly traces). */
  stopLive() {
    if (!this.live) return;
    for (const ps of Object.values(this.live)) {
      if (ps.resize) ps.resize.disconnect();
      ps.canvas.remove();
    }
    this.live = null;
  }

  /** Points currently drawn in a panel's first trace (tests read it), live canvas or Plotly. */
  points(id) {
    if (this.live && this.live[id]) return this.live[id].pointsPerTrace || 0;
    const d = this.divs[id];
    return d && d.data && d.data[0] ? d.data[0].x.length : 0;
  }

  /** Canvas frames drawn per panel since live mode started. */
  panelFrames() {
    return this.live ? Object.fromEntries(Object.entries(this.live).map(([k, v]) => [k, v.frames])) : {};
  }

  hookZoom(p) {
    const d = this.divs[p.id];
    if (!this.onZoom || p.xy || d.__zoomHooked) return;
    d.__zoomHooked = true;
    d.on("plotly_relayout", (ev) => {
      if (ev["xaxis.autorange"]) this.onZoom(p.id, null);
      else if ("xaxis.range[0]" in ev) this.onZoom(p.id, [ev["xaxis.range[0]"], ev["xaxis.range[1]"]]);
    });
  }

  destroy() {
    this.stopLive();
    if (this.observer) this.observer.disconnect();
    for (const d of Object.values(this.divs)) Plotly.purge(d);
    this.grid.remove();
  }
}
