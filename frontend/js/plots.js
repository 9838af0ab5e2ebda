// Shared Plotly helpers: common layout and config, display units per channel. Uses the global
// `Plotly` loaded by index.html from /vendor/plotly.min.js (no CDN, no build step).

import { unitOf } from "./channels.js";
import { COLORS, colorOf } from "./palette.js";

export { COLORS, colorOf };

/** The file name of a figure: its title, or "qftlab-plot". */
export function figureName(gd) {
  const t = gd && gd.layout && gd.layout.title;
  const text = String((t && (t.text ?? t)) || "").replace(/<[^>]*>/g, "");
  return text.toLowerCase().replace(/[^a-z0-9]+/g, "-").replace(/^-+|-+$/g, "").slice(0, 60) || "qftlab-plot";
}

// a picture icon (Plotly's own "camera" is in the bundle, but the modules also load without Plotly)
const ICON = { width: 24, height: 24, path: "M4 5h16a2 2 0 0 1 2 2v10a2 2 0 0 1-2 2H4a2 2 0 0 1-2-2V7a2 2 0 0 1 2-2zm0 2v8l4-4 3 3 4-5 5 6V7H4z" };

function saveAs(format) {
  return {
    name: `Download as ${format.toUpperCase()}`, title: `Download plot as ${format.toUpperCase()}`,
    icon: ICON, attr: `download-${format}`,
    click: (gd) => Plotly.downloadImage(gd, { format, filename: figureName(gd), scale: format === "png" ? 2 : 1 }),
  };
}

// Every plot's modebar offers the figure as SVG and as PNG (2x), named after its title.
export const CONFIG = {
  responsive: true, displaylogo: false,
  modeBarButtonsToRemove: ["lasso2d", "select2d", "toImage"],
  modeBarButtonsToAdd: [saveAs("svg"), saveAs("png")],
  toImageButtonOptions: { format: "svg", filename: "qftlab-plot" },
};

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
  return DISPLAY[name] || [1, unitText(unitOf(name) || "")];
}

/** One spelling of units on screen: the core's "m/s^2" shown as "m/s²". */
export function unitText(unit) {
  return String(unit).replace(/\^2\b/g, "²").replace(/\^3\b/g, "³");
}

export function label(name) {
  return LABEL[name] || name;
}

export function axisTitle(text, name) {
  const [, unit] = display(name);
  return unit && unit !== "1" ? `${text} [${unit}]` : text;
}

export function layout(title, xTitle, yTitle, extra = {}) {
  return narrow({
    title: { text: title, font: { size: 14 }, x: 0.01, xanchor: "left" },
    margin: { l: 64, r: 24, t: 34, b: 62 },
    xaxis: { title: { text: xTitle }, zeroline: false, automargin: true },
    yaxis: { title: { text: yTitle }, zeroline: true, automargin: true },
    // the legend sits at the bottom of the figure (container-relative), under the x-axis title,
    // and pushes the margin (y: -0.3 of the plot area landed on the axis title in short or
    // narrow plots, where the legend wraps to several lines)
    legend: { orientation: "h", x: 0, xanchor: "left", y: 0, yref: "container", yanchor: "bottom" },
    hovermode: "closest",
    paper_bgcolor: "rgba(0,0,0,0)",
    plot_bgcolor: "#fff",
    font: { family: "system-ui, sans-serif", size: 11 },
    uirevision: "keep",
    ...extra,
  });
}

const BOTTOM_LEGEND = { orientation: "h", x: 0, xanchor: "left", y: 0, yref: "container", yanchor: "bottom" };

/**
 * On a phone (≤ 700 px) a legend beside the plot (x > 1) has no room and Plotly lays it over the
 * axes: it goes under the plot instead; the title gets a line below the mode bar (always shown
 * on touch screens).
 */
function narrow(lay) {
  if (typeof window === "undefined" || !window.matchMedia || !window.matchMedia("(max-width: 700px)").matches) return lay;
  const out = { ...lay };
  if (out.legend && out.legend.x > 1) out.legend = { ...BOTTOM_LEGEND };
  if (out.title && out.title.text) {
    out.title = { ...out.title, yref: "container", y: 1, yanchor: "top", pad: { t: 30 } };
    out.margin = { ...(out.margin || {}), t: Math.max((out.margin || {}).t || 0, 64) };
  }
  return out;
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
