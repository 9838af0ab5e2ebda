// Shared Plotly helpers: common layout and config, display units per channel. Uses the global
// `Plotly` loaded by index.html from /vendor/plotly.min.js (no CDN, no build step).

import { unitOf } from "./channels.js";

export const CONFIG = { responsive: true, displaylogo: false, modeBarButtonsToRemove: ["lasso2d", "select2d"] };

// Channels shown in friendlier units than SI storage.
const DISPLAY = {
  x1: [100, "cm"], x2: [100, "cm"], x3: [100, "cm"],
  xp_des: [1000, "mm"], xp_cmd: [1000, "mm"], xp: [1000, "mm"], err: [1000, "mm"],
  vp: [1000, "mm/s"],
};

const LABEL = {
  t: "time", ag: "ground acc.", x1: "floor 1", x2: "floor 2", x3: "floor 3",
  a1: "floor 1", a2: "floor 2", a3: "floor 3", xp_des: "desired", xp_cmd: "commanded", xp: "measured",
  vp: "piston velocity", v_cmd: "commanded V", u_f: "filtered u", f_des: "desired force", f_d: "damper force f_d",
  F: "force on structure F", z: "Bouc-Wen z", err: "error (meas − des)",
};

/** [factor, unit] used to display a channel. */
export function display(name) {
  return DISPLAY[name] || [1, unitOf(name) || ""];
}

export function label(name) {
  return LABEL[name] || name;
}

export function axisTitle(text, name) {
  const [, unit] = display(name);
  return unit && unit !== "1" ? `${text} [${unit}]` : text;
}

export const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#17becf", "#7f7f7f"];

export function layout(title, xTitle, yTitle, extra = {}) {
  return {
    title: { text: title, font: { size: 14 }, x: 0.01, xanchor: "left" },
    margin: { l: 64, r: 24, t: 34, b: 62 },
    xaxis: { title: { text: xTitle }, zeroline: false, automargin: true },
    yaxis: { title: { text: yTitle }, zeroline: true, automargin: true },
    legend: { orientation: "h", y: -0.3, x: 0, yanchor: "top" },
    hovermode: "closest",
    paper_bgcolor: "rgba(0,0,0,0)",
    plot_bgcolor: "#fff",
    font: { family: "system-ui, sans-serif", size: 11 },
    uirevision: "keep",
    ...extra,
  };
}

export function plot(el, traces, lay) {
  return Plotly.react(el, traces, lay, CONFIG);
}

/** Multiply a sequence for display; returns a plain array. */
export function scaled(arr, name) {
  const [f] = display(name);
  const out = new Array(arr.length);
  for (let i = 0; i < arr.length; i++) out[i] = arr[i] * f;
  return out;
}
