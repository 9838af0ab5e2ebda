// Timing telemetry of a run (rt_engine/core/telemetry.py summary): compute-time and lateness
// histograms (log-spaced bins in µs), percentiles, missed deadlines, worst step.

import { fmt, h } from "./dom.js";
import { COLORS, layout, plot } from "./plots.js";

function histTrace(summary, name, color) {
  const hist = summary && summary.hist;
  if (!hist || !Array.isArray(hist.counts)) return null;
  const e = hist.edges_us || [];
  const x = hist.counts.map((_, i) => {
    if (i + 1 < e.length) return e[i] > 0 ? Math.sqrt(e[i] * e[i + 1]) : e[i + 1] / 2;
    return (e[e.length - 1] || 1) * 1.5; // overflow bin
  });
  const keep = hist.counts.map((c, i) => [x[i], c]).filter(([, c]) => c > 0);
  return {
    type: "bar", name, x: keep.map((k) => k[0]), y: keep.map((k) => k[1]), marker: { color }, opacity: 0.75,
    hovertemplate: `%{y} steps near %{x:.3g} µs<extra>${name}</extra>`,
  };
}

/** Draw a telemetry summary into a plot div and a text element. Returns true if anything was drawn. */
export function drawTelemetry(div, textEl, tel) {
  if (!tel || typeof tel !== "object") return false;
  const items = [];
  if (tel.steps != null) items.push(["steps", tel.steps]);
  if (tel.ts_us != null) items.push(["Ts", `${fmt(tel.ts_us)} µs`]);
  if (tel.paced != null) items.push(["paced", tel.paced ? "yes (real time)" : "no (fast)"]);
  if (tel.missed_deadlines != null) items.push(["missed deadlines", tel.missed_deadlines]);
  for (const [k, label] of [["compute", "compute"], ["lateness", "lateness"], ["rtt", "rig round trip"]]) {
    const s = tel[k];
    if (s && s.n) items.push([`${label} p50 / p99 / max`, `${fmt(s.p50_us)} / ${fmt(s.p99_us)} / ${fmt(s.max_us)} µs`]);
  }
  if (tel.worst_step) items.push(["worst step", `#${tel.worst_step.step} at t = ${fmt(tel.worst_step.t)} s`]);
  for (const [k, v] of Object.entries(tel)) {
    if (["type", "steps", "ts_us", "paced", "missed_deadlines"].includes(k)) continue;
    if (typeof v === "number" || typeof v === "string") items.push([k.replaceAll("_", " "), v]);
  }
  textEl.replaceChildren(h("dl", { class: "kv telemetry-kv" }, items.map(([k, v]) => [h("dt", {}, k), h("dd", {}, typeof v === "number" ? fmt(v) : v)])));
  const traces = [histTrace(tel.compute, "compute time", COLORS[0]), histTrace(tel.lateness, "lateness vs deadline", COLORS[1]),
    histTrace(tel.rtt, "rig round trip", COLORS[2])].filter(Boolean);
  if (!traces.length) return items.length > 0;
  div.hidden = false;
  plot(div, traces, layout("Loop timing histograms", "time per step [µs] (log scale)", "steps [count]", {
    // one label per decade (Plotly's default labels 2 and 5 between decades crowd the axis)
    barmode: "overlay", xaxis: { type: "log", dtick: 1, exponentformat: "none", title: { text: "time per step [µs] (log scale)" } },
    yaxis: { type: "log", dtick: 1, exponentformat: "none", title: { text: "steps [count] (log scale)" } },
    shapes: tel.ts_us ? [{ type: "line", x0: tel.ts_us, x1: tel.ts_us, yref: "paper", y0: 0, y1: 1, line: { color: "#b3261e", dash: "dash" } }] : [],
    annotations: tel.ts_us ? [{ x: Math.log10(tel.ts_us), y: 1, yref: "paper", text: `deadline Ts = ${fmt(tel.ts_us)} µs`, showarrow: false, xanchor: "left", font: { color: "#b3261e" } }] : [],
  }));
  return true;
}
