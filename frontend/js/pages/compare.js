// Compare runs: responses overlaid, indices in the paper's Table 2 layout (earthquake ×
// controller, J1–J6) with the paper's experimental values beside them, and a bar chart per index.

import * as api from "../api.js";
import { download, exportButtons } from "../downloads.js";
import { parseSignalsCSV } from "../csv.js";
import { fmt, h, select, toast } from "../dom.js";
import { EARTHQUAKE_NAMES, INDEX_META, earthquakeOf, paperValues } from "../paper.js";
import { CONFIG, colorOf, layout, plot } from "../plots.js";
import { decimateMinMax, stride } from "../ringbuffer.js";
import { badge, expName, runLabel } from "./dashboard.js";
import { pctChange } from "../runfacts.js";

export const title = "Compare runs";

const OVERLAYS = [
  { id: "cmp-x1", title: "Floor 1 displacement (relative)", x: "t", y: "x1", f: 100, yTitle: "x1 [cm]" },
  { id: "cmp-a3", title: "Floor 3 absolute acceleration", x: "t", y: "a3", f: 1, yTitle: "a3 [m/s²]" },
  { id: "cmp-fd", title: "Damper force", x: "t", y: "f_d", f: 1, yTitle: "f_d [N]" },
  { id: "cmp-hyst", title: "Hysteresis: force vs piston displacement", x: "xp", fx: 1000, y: "f_d", f: 1, xy: true, xTitle: "xp [mm]", yTitle: "f_d [N]" },
];
const divs = [];

export async function render(root, route) {
  const ids = (route.query.get("ids") || "").split(",").map(Number).filter((x) => x > 0);
  const recent = api.listOf(await api.get("/runs", { state: "completed,aborted,failed", limit: 50 })).data;
  const picks = h("div", { class: "channel-picks", style: "columns: 3 16rem", id: "compare-picks" },
    recent.map((r) => h("label", { class: "check" }, h("input", { type: "checkbox", value: r.id, checked: ids.includes(r.id) }), runLabel(r), " ", expName(r), " ", badge(r.state))));
  const apply = h("button", { type: "button", class: "primary", onclick: () => {
    const chosen = [...picks.querySelectorAll("input:checked")].map((i) => i.value);
    location.hash = `#/compare?ids=${chosen.join(",")}`;
  } }, "Compare");
  root.append(h("h1", {}, "Compare runs"),
    h("details", { class: "card", open: ids.length < 2 }, h("summary", {}, "Choose runs"), picks, h("div", { class: "toolbar" }, apply)));
  if (ids.length < 1) {
    root.append(h("p", { class: "muted" }, "Tick two or more runs and press Compare."));
    return;
  }
  const runs = await Promise.all(ids.map((id) => api.get(`/runs/${id}`)));
  // % change of every index against a baseline run the user chooses (default: the first)
  const baseSel = select(runs.map((r) => [String(r.id), runLabel(r)]), route.query.get("baseline") || String(runs[0].id));
  baseSel.id = "baseline-select";
  const tableBox = h("div", { id: "compare-table-box" });
  const drawTable = () => tableBox.replaceChildren(table2(runs, runs.find((r) => String(r.id) === baseSel.value)));
  baseSel.addEventListener("change", drawTable);
  drawTable();
  const table = h("section", { class: "card" }, h("h2", {}, "Indices (the paper's Table 2 layout)"),
    h("div", { class: "toolbar" }, h("label", { for: "baseline-select" }, "Change against the baseline run"), baseSel),
    tableBox,
    h("p", {}, h("a", { href: "#", id: "indices-csv", onclick: (ev) => downloadIndices(ev, ids) }, "Download these indices as CSV")),
    exportButtons("/runs/export", "/runs/report", { ids: ids.join(",") }, `compare-runs-${ids.join("-")}`));
  const bars = h("div", { class: "plot tall", id: "cmp-bars", role: "img", "aria-label": "indices bar chart" });
  const grid = h("div", { class: "plot-grid" });
  const facets = facetsOf(runs);
  divs.length = 0;
  for (const o of OVERLAYS) {
    const d = h("div", { class: "plot", id: o.id, role: "img", "aria-label": o.title, style: `height: ${facetHeight(facets.length)}px` });
    grid.append(d);
    divs.push(d);
  }
  root.append(table, h("section", { class: "card" }, h("h2", {}, "Indices side by side"), bars),
    h("section", { class: "card" }, h("h2", {}, "Responses overlaid"), grid));
  drawBars(bars, runs);
  const channels = ["t", "x1", "a3", "f_d", "xp"];
  const sigs = await Promise.all(runs.map(async (r) => {
    if (!r.stored_until) return null;
    const dec = Math.max(1, Math.ceil(r.stored_until / 4000));
    return parseSignalsCSV(await api.getText(`/runs/${r.id}/signals.csv`, { channels: channels.join(","), decimate: dec })).cols;
  }));
  OVERLAYS.forEach((o, k) => {
    const traces = runs.map((r, i) => {
      const s = sigs[i];
      if (!s) return null;
      const x = Array.from(s[o.x], (v) => v * (o.fx || 1));
      const y = Array.from(s[o.y], (v) => v * o.f);
      const [px, py] = o.xy ? stride([x, y], 3000) : ((d) => [d.x, d.y])(decimateMinMax(x, y, 3000));
      const f = facets.findIndex((fc) => fc.runs.includes(r)) + 1;
      return { type: "scatter", mode: "lines", name: runLabel(r), x: px, y: py, line: { width: 1.1, color: colorOf(i) },
        xaxis: f > 1 ? `x${f}` : "x", yaxis: f > 1 ? `y${f}` : "y", legendgroup: `r${r.id}`,
        hovertemplate: `%{y:.4g}<extra>#${r.id}</extra>` };
    }).filter(Boolean);
    plot(divs[k], traces, facetLayout(o, facets));
  });
  syncZoom(divs.filter((_, k) => !OVERLAYS[k].xy));
}

/** Runs grouped by earthquake (Table 2's order; other records by name): one facet each. */
export function facetsOf(runs) {
  const order = ["elcentro", "lomaprieta", "northridge"];
  const groups = new Map();
  for (const r of runs) {
    const eq = earthquakeOf(r.record);
    const key = eq || `record:${r.record}`;
    if (!groups.has(key)) groups.set(key, { key, title: eq ? EARTHQUAKE_NAMES[eq] : String(r.record), runs: [] });
    groups.get(key).runs.push(r);
  }
  const rank = (k) => (order.includes(k) ? order.indexOf(k) : order.length);
  return [...groups.values()].sort((a, b) => rank(a.key) - rank(b.key));
}

function facetHeight(n) {
  return 120 + 210 * Math.max(1, n);
}

/** One row per earthquake; the time axes of the rows move together (matches), y per row. */
function facetLayout(o, facets) {
  const n = facets.length;
  const lay = layout(o.title, "", "", {
    grid: { rows: n, columns: 1, pattern: "independent", roworder: "top to bottom", ygap: 0.32 },
    margin: { l: 64, r: 24, t: 34, b: 40 },
  });
  facets.forEach((fc, j) => {
    const sx = j ? String(j + 1) : "";
    lay[`xaxis${sx}`] = { title: { text: j === n - 1 ? (o.xy ? o.xTitle : "time [s]") : "" }, zeroline: false, automargin: true,
      ...(j && !o.xy ? { matches: "x" } : {}) };
    lay[`yaxis${sx}`] = { title: { text: o.yTitle }, zeroline: true, automargin: true };
  });
  lay.annotations = facets.map((fc, j) => ({ text: `<b>${fc.title}</b>`, showarrow: false, xref: `x${j ? j + 1 : ""} domain`, yref: `y${j ? j + 1 : ""} domain`,
    x: 0, y: 1, xanchor: "left", yanchor: "bottom", font: { size: 11 } }));
  return lay;
}

/** A zoom (or reset) of the time axis on one overlay applies to every other overlay. */
function syncZoom(plots) {
  let busy = false;
  for (const d of plots) {
    d.on("plotly_relayout", (ev) => {
      if (busy) return;
      const keys = Object.keys(ev).filter((k) => /^xaxis\d*\.(range\[[01]\]|autorange|range)$/.test(k));
      if (!keys.length) return;
      const upd = {};
      if (ev["xaxis.autorange"] || keys.some((k) => k.endsWith("autorange"))) upd["xaxis.autorange"] = true;
      else {
        const k = keys.find((x) => x.endsWith("range[0]"));
        if (k) upd["xaxis.range"] = [ev[k], ev[k.replace("[0]", "[1]")]];
        else if (ev["xaxis.range"]) upd["xaxis.range"] = ev["xaxis.range"];
        else return;
      }
      busy = true;
      Promise.all(plots.filter((p) => p !== d).map((p) => Plotly.relayout(p, upd))).finally(() => { busy = false; });
    });
  }
}

function table2(runs, baseline) {
  // group like Table 2: earthquake, then controller
  const order = ["elcentro", "lomaprieta", "northridge", null];
  const sorted = runs.slice().sort((a, b) => order.indexOf(earthquakeOf(a.record)) - order.indexOf(earthquakeOf(b.record)) || a.controller.localeCompare(b.controller) || a.id - b.id);
  const head = h("tr", {}, h("th", {}, "Earthquake"), h("th", {}, "Controller"), h("th", {}, "Run"),
    INDEX_META.map(([k, , u]) => h("th", { class: "num" }, u !== "-" ? `${k} (${u})` : k)));
  const bi = baseline ? baseline.indices || {} : {};
  const body = [];
  let lastEq;
  for (const r of sorted) {
    const eq = earthquakeOf(r.record);
    const ind = r.indices || {};
    const isBase = baseline && r.id === baseline.id;
    const colour = colorOf(runs.indexOf(r));
    body.push(h("tr", { dataset: { runId: r.id }, class: isBase ? "baseline" : null },
      h("td", {}, eq !== lastEq ? (EARTHQUAKE_NAMES[eq] || r.record) : ""),
      h("td", {}, r.controller), h("td", {}, h("span", { class: "swatch", style: `background: ${colour}`, "aria-hidden": "true" }),
        h("a", { href: `#/runs/${r.id}` }, `#${r.id}`), ` ${r.record}, scale ${r.spec?.scale} `, expName(r),
        isBase ? h("span", { class: "badge" }, "baseline") : null, r.state !== "completed" && r.indices ? h("span", { class: "badge partial" }, "partial") : null),
      INDEX_META.map(([k]) => {
        const pc = isBase ? null : pctChange(ind[k], bi[k]);
        return h("td", { class: "num", dataset: { index: k, change: pc === null ? "" : pc.toFixed(2) } }, fmt(ind[k], 3),
          pc === null ? null : h("small", { class: `change ${pc > 0 ? "up" : pc < 0 ? "down" : ""}` }, ` ${pc > 0 ? "+" : pc < 0 ? "−" : "±"}${fmt(Math.abs(pc), 3)} %`));
      })));
    const p = paperValues(r.record, r.controller);
    if (p) body.push(h("tr", { class: "paper-row muted" }, h("td", {}, ""), h("td", {}, ""), h("td", {}, h("em", {}, "paper (experimental)")),
      p.map((v) => h("td", { class: "num" }, h("em", {}, fmt(v, 4))))));
    lastEq = eq;
  }
  return h("div", { class: "table-wrap" }, h("table", { id: "compare-table" }, h("thead", {}, head), h("tbody", {}, body)));
}

function drawBars(div, runs) {
  const traces = [];
  const n = INDEX_META.length;
  // each run's bar (filled) and, in the same place and the same colour, the paper's value for its
  // earthquake and controller (outlined): the outline belongs to the run it sits on
  runs.forEach((r, i) => {
    const p = paperValues(r.record, r.controller);
    INDEX_META.forEach(([k], j) => {
      traces.push({ type: "bar", x: [k], y: [r.indices ? r.indices[k] : null], name: runLabel(r), legendgroup: `r${r.id}`, showlegend: j === 0,
        marker: { color: colorOf(i), opacity: 0.55 }, xaxis: `x${j + 1}`, yaxis: `y${j + 1}`, offsetgroup: `r${r.id}`,
        hovertemplate: `${k} = %{y:.4g}<extra>#${r.id}</extra>` });
      if (p) {
        traces.push({ type: "bar", x: [k], y: [p[j]], name: `paper, for #${r.id} (${EARTHQUAKE_NAMES[earthquakeOf(r.record)]} ${r.controller})`,
          legendgroup: `r${r.id}`, showlegend: j === 0, base: 0,
          marker: { color: "rgba(0,0,0,0)", line: { color: colorOf(i), width: 2.5 } }, xaxis: `x${j + 1}`, yaxis: `y${j + 1}`, offsetgroup: `r${r.id}`,
          hovertemplate: `paper ${k} = %{y:.4g}<extra>for #${r.id}</extra>` });
      }
    });
  });
  const lay = layout("J1–J6 per run (filled: the run; outlined in its colour: the paper's Table 2)", "", "",
    { grid: { rows: 1, columns: n, pattern: "independent", xgap: 0.35 }, barmode: "group" });
  INDEX_META.forEach(([k, , u], j) => {
    lay[`xaxis${j + 1}`] = { title: { text: "" }, automargin: true };
    lay[`yaxis${j + 1}`] = { title: { text: u !== "-" ? `${k} [${u}]` : `${k} [-]` }, automargin: true, rangemode: "tozero" };
  });
  delete lay.xaxis;
  delete lay.yaxis;
  Plotly.react(div, traces, lay, CONFIG);
}

async function downloadIndices(ev, ids) {
  ev.preventDefault();
  await download("/runs/indices.csv", { ids: ids.join(",") }, "indices.csv");
}

export function destroy() {
  for (const d of divs) Plotly.purge(d);
  const b = document.getElementById("cmp-bars");
  if (b) Plotly.purge(b);
}
