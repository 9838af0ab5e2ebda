// The standard set of run plots (paper Figs. 11, 17-18, 24-27), shared by the live page and the
// run-detail page. Data comes in as columns {name: array}; derived channel "err" = xp - xp_des.

import { h } from "./dom.js";
import { decimateMinMax, stride } from "./ringbuffer.js";
import { COLORS, axisTitle, display, label, layout, plot } from "./plots.js";

export const PANELS = [
  { id: "ground", title: "Ground acceleration (scaled record)", x: "t", y: [["ag"]], yTitle: axisTitle("ag", "ag") },
  { id: "disp", title: "Floor displacements relative to the ground", x: "t", y: [["x1"], ["x2"], ["x3"]], yTitle: axisTitle("displacement", "x1") },
  { id: "acc", title: "Floor absolute accelerations", x: "t", y: [["a1"], ["a2"], ["a3"]], yTitle: axisTitle("acceleration", "a1") },
  { id: "damper", title: "Damper force and voltage", x: "t", y: [["f_d"], ["f_des"], ["v_cmd", "y2"], ["u_f", "y2"]], yTitle: axisTitle("force", "f_d"), y2Title: "voltage [V]" },
  { id: "hystx", title: "Hysteresis: damper force vs piston displacement", x: "xp", y: [["f_d"]], xy: true, yTitle: axisTitle("force f_d", "f_d") },
  { id: "hystv", title: "Hysteresis: damper force vs piston velocity", x: "vp", y: [["f_d"]], xy: true, yTitle: axisTitle("force f_d", "f_d") },
  { id: "track", title: "Actuator tracking (piston displacement)", x: "t", y: [["xp_des"], ["xp_cmd"], ["xp"], ["err", "y2"]], yTitle: axisTitle("piston displacement", "xp"), y2Title: axisTitle("tracking error", "err") },
];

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
      this.grid.append(d);
      this.divs[p.id] = d;
    }
    this.onZoom = opts.onZoom;
    this.drawn = false;
    this.redraws = 0;
    // panels scrolled out of view are skipped by extend() and caught up when they return
    this.visible = new Set(this.panels.map((p) => p.id));
    this.stale = new Set();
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
    const xTitle = xName === "t" ? "time [s]" : axisTitle(label(xName), xName);
    const extra = {};
    if (p.y2Title) extra.yaxis2 = { title: { text: p.y2Title }, overlaying: "y", side: "right", zeroline: false, automargin: true };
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
    for (const p of this.panels) {
      if (only && !only.has(p.id)) continue;
      this.stale.delete(p.id);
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

  /** Append new rows (columns) to every trace, keeping at most maxPoints (Plotly.extendTraces). */
  extend(cols, maxPoints) {
    if (!this.drawn) {
      this.setData(cols);
      return;
    }
    for (const p of this.panels) {
      if (!this.visible.has(p.id) || this.stale.has(p.id)) {
        this.stale.add(p.id);
        continue;
      }
      const xRaw = scaleArr(column(cols, p.x), p.x);
      if (!xRaw.length) continue;
      const xs = [];
      const ys = [];
      p.y.forEach(([name]) => {
        xs.push(xRaw);
        ys.push(scaleArr(column(cols, name), name));
      });
      Plotly.extendTraces(this.divs[p.id], { x: xs, y: ys }, p.y.map((_, i) => i), maxPoints);
    }
    this.redraws++;
  }

  /** Number of points currently drawn in a panel's first trace (tests read it). */
  points(id) {
    const d = this.divs[id];
    return d && d.data && d.data[0] ? d.data[0].x.length : 0;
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

  /** Panels that missed updates while out of view and are visible again. */
  catchUp() {
    const ids = [...this.stale].filter((id) => this.visible.has(id));
    return ids.length ? new Set(ids) : null;
  }

  destroy() {
    if (this.observer) this.observer.disconnect();
    for (const d of Object.values(this.divs)) Plotly.purge(d);
    this.grid.remove();
  }
}
