// Compare runs: responses overlaid, indices in the paper's Table 2 layout (earthquake ×
// controller, J1–J6) with the paper's experimental values beside them, and a bar chart per index.

import * as api from "../api.js";
import { parseSignalsCSV } from "../csv.js";
import { fmt, h, toast } from "../dom.js";
import { EARTHQUAKE_NAMES, INDEX_META, earthquakeOf, paperValues } from "../paper.js";
import { COLORS, CONFIG, layout, plot } from "../plots.js";
import { decimateMinMax, stride } from "../ringbuffer.js";
import { badge, runLabel } from "./dashboard.js";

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
    recent.map((r) => h("label", { class: "check" }, h("input", { type: "checkbox", value: r.id, checked: ids.includes(r.id) }), runLabel(r), " ", badge(r.state))));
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
  const table = h("section", { class: "card" }, h("h2", {}, "Indices (the paper's Table 2 layout)"), table2(runs),
    h("p", {}, h("a", { href: "#", id: "indices-csv", onclick: (ev) => downloadIndices(ev, ids) }, "Download these indices as CSV")));
  const bars = h("div", { class: "plot tall", id: "cmp-bars", role: "img", "aria-label": "indices bar chart" });
  const grid = h("div", { class: "plot-grid" });
  divs.length = 0;
  for (const o of OVERLAYS) {
    const d = h("div", { class: "plot", id: o.id, role: "img", "aria-label": o.title });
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
      return { type: "scatter", mode: "lines", name: runLabel(r), x: px, y: py, line: { width: 1.1, color: COLORS[i % COLORS.length] },
        hovertemplate: `%{y:.4g}<extra>#${r.id}</extra>` };
    }).filter(Boolean);
    plot(divs[k], traces, layout(o.title, o.xy ? o.xTitle : "time [s]", o.yTitle));
  });
}

function table2(runs) {
  // group like Table 2: earthquake, then controller
  const order = ["elcentro", "lomaprieta", "northridge", null];
  const sorted = runs.slice().sort((a, b) => order.indexOf(earthquakeOf(a.record)) - order.indexOf(earthquakeOf(b.record)) || a.controller.localeCompare(b.controller) || a.id - b.id);
  const head = h("tr", {}, h("th", {}, "Earthquake"), h("th", {}, "Controller"), h("th", {}, "Run"),
    INDEX_META.map(([k, , u]) => h("th", { class: "num" }, u !== "-" ? `${k} (${u})` : k)));
  const body = [];
  let lastEq;
  for (const r of sorted) {
    const eq = earthquakeOf(r.record);
    const ind = r.indices || {};
    body.push(h("tr", { dataset: { runId: r.id } },
      h("td", {}, eq !== lastEq ? (EARTHQUAKE_NAMES[eq] || r.record) : ""),
      h("td", {}, r.controller), h("td", {}, h("a", { href: `#/runs/${r.id}` }, `#${r.id}`), ` ${r.record}, scale ${r.spec?.scale}`),
      INDEX_META.map(([k]) => h("td", { class: "num" }, fmt(ind[k], 3)))));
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
  runs.forEach((r, i) => {
    INDEX_META.forEach(([k], j) => {
      traces.push({ type: "bar", x: [k], y: [r.indices ? r.indices[k] : null], name: runLabel(r), legendgroup: `r${r.id}`, showlegend: j === 0,
        marker: { color: COLORS[i % COLORS.length] }, xaxis: `x${j + 1}`, yaxis: `y${j + 1}`, offsetgroup: `r${r.id}`,
        hovertemplate: `${k} = %{y:.4g}<extra>#${r.id}</extra>` });
    });
  });
  const seen = new Set();
  runs.forEach((r) => {
    const p = paperValues(r.record, r.controller);
    const key = `${earthquakeOf(r.record)}/${r.controller}`;
    if (!p || seen.has(key)) return;
    seen.add(key);
    INDEX_META.forEach(([k], j) => {
      traces.push({ type: "bar", x: [k], y: [p[j]], name: `paper: ${EARTHQUAKE_NAMES[earthquakeOf(r.record)]} ${r.controller}`, legendgroup: key, showlegend: j === 0,
        marker: { color: "rgba(0,0,0,0)", line: { color: "#333", width: 1.5 } }, xaxis: `x${j + 1}`, yaxis: `y${j + 1}`, offsetgroup: key,
        hovertemplate: `paper ${k} = %{y:.4g}<extra></extra>` });
    });
  });
  const lay = layout("J1–J6 per run (outlined: the paper's Table 2)", "", "", { grid: { rows: 1, columns: n, pattern: "independent", xgap: 0.35 }, barmode: "group", legend: { orientation: "h", y: -0.12 } });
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
  try {
    const resp = await api.request("GET", "/runs/indices.csv", { raw: true, params: { ids: ids.join(",") } });
    const a = h("a", { href: URL.createObjectURL(await resp.blob()), download: "indices.csv" });
    document.body.append(a);
    a.click();
    setTimeout(() => { URL.revokeObjectURL(a.href); a.remove(); }, 1000);
  } catch (e) {
    toast(`Download failed: ${e.message}`);
  }
}

export function destroy() {
  for (const d of divs) Plotly.purge(d);
  const b = document.getElementById("cmp-bars");
  if (b) Plotly.purge(b);
}
