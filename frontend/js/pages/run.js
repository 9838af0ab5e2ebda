// Run detail: the live page's plots for a stored run (overview via signals.csv?decimate=, zoom
// fetches full resolution for the visible range via /signals?start&stop), indices J1–J6 with the
// uncontrolled reference and the paper's values, tracking indices, parameter snapshot, CSV
// download (all or chosen channels), failure/trip reason, timing telemetry.

import * as api from "../api.js";
import { CHANNELS } from "../channels.js";
import { parseSignalsCSV, rowsToColumns } from "../csv.js";
import { fmt, fmtTime, h, toast } from "../dom.js";
import { INDEX_META, REFERENCE_META, TRACKING_META, paperValues } from "../paper.js";
import { NEEDED, SignalPlots } from "../signalplots.js";
import { drawTelemetry } from "../telemetry.js";
import { badge, runLabel } from "./dashboard.js";

export const title = "Run detail";
const OVERVIEW_POINTS = 4000;

let plots = null;
let zoomSeq = 0;

export async function render(root, route) {
  const id = Number(route.args[0]);
  if (!id) {
    root.append(h("p", { class: "error" }, "No run id in the address (expected #/runs/ID)."));
    return;
  }
  const run = await api.get(`/runs/${id}`);
  const final = ["completed", "failed", "aborted", "cancelled"].includes(run.state);
  const reason = run.reason
    ? h("div", { class: `banner ${run.state === "completed" ? "info" : "error"}`, id: "run-reason" },
      `${run.state}: ${run.reason}${run.trip_step != null ? ` (trip at step ${run.trip_step}, t = ${fmt(run.trip_step * (run.spec.dt || 5e-4), 4)} s)` : ""}`)
    : null;
  const zoomNote = h("p", { class: "muted", id: "zoom-note" }, "Drag on a time plot to zoom: the visible range is fetched at full resolution; double-click to reset.");
  const plotRoot = h("div", { id: "run-plots" });
  const teleDiv = h("div", { class: "plot", id: "plot-telemetry", hidden: true, role: "img", "aria-label": "timing telemetry" });
  const teleText = h("div", { class: "muted" }, "No telemetry stored for this run.");

  root.append(
    h("h1", {}, "Run ", runLabel(run), " ", badge(run.state)),
    ...(reason ? [reason] : []), // Element.append(null) would print "null"
    h("div", { class: "toolbar" },
      !final ? h("a", { class: "button primary", href: `#/live/${id}` }, "Watch live") : null,
      h("a", { class: "button", href: `#/compare?ids=${id}` }, "Compare with…")),
    h("div", { class: "row" },
      h("section", { class: "card", "aria-labelledby": "ind-h" }, h("h2", { id: "ind-h" }, "Performance indices"), indicesTable(run)),
      h("section", { class: "card", "aria-labelledby": "dl-h" }, h("h2", { id: "dl-h" }, "Download signals (CSV)"), downloadForm(run)),
      h("section", { class: "card", "aria-labelledby": "info-h" }, h("h2", { id: "info-h" }, "Run"), infoList(run))),
    h("section", { class: "card", "aria-labelledby": "sig-h" }, h("h2", { id: "sig-h" }, "Signals"), zoomNote, plotRoot),
    h("section", { class: "card" }, h("h2", {}, "Timing telemetry"), teleText, teleDiv),
    h("section", { class: "card" }, h("h2", {}, "Parameter snapshot"),
      h("details", {}, h("summary", {}, "every parameter the run used (JSON)"),
        h("pre", { id: "snapshot" }, JSON.stringify(run.snapshot || run.spec, null, 2)))),
  );
  if (run.telemetry) drawTelemetry(teleDiv, teleText, run.telemetry);

  const stored = run.stored_until || 0;
  if (!stored) {
    plotRoot.append(h("p", { class: "muted" }, "No samples stored for this run."));
    return;
  }
  const dt = run.spec.dt || 5e-4;
  plots = new SignalPlots(plotRoot, { maxPoints: OVERVIEW_POINTS, onZoom: (panel, range) => zoom(id, dt, range, zoomNote) });
  const decimate = Math.max(1, Math.ceil(stored / OVERVIEW_POINTS));
  const text = await api.getText(`/runs/${id}/signals.csv`, { decimate, channels: NEEDED.join(",") });
  const parsed = parseSignalsCSV(text);
  plots.overview = parsed.cols;
  plots.setData(parsed.cols);
  plotRoot.dataset.rows = parsed.rows;
  plotRoot.dataset.decimation = decimate;
}

async function zoom(id, dt, range, note) {
  const mine = ++zoomSeq;
  if (!range) {
    plots.setData(plots.overview);
    note.textContent = "Overview (downsampled). Drag on a time plot to zoom at full resolution.";
    return;
  }
  const [t0, t1] = range.map(Number);
  const start = Math.max(0, Math.floor(t0 / dt));
  const stop = Math.max(start + 2, Math.ceil(t1 / dt) + 1);
  try {
    const res = await api.get(`/runs/${id}/signals`, { start, stop, max_points: 6000, channels: NEEDED.join(",") });
    if (mine !== zoomSeq || !plots) return;
    plots.setData(rowsToColumns(res.channels, res.data));
    note.textContent = `Showing t = ${fmt(t0, 4)} … ${fmt(t1, 4)} s: ${res.data.length} rows, ${res.decimation === 1 ? "full resolution" : `every ${res.decimation}th sample`}. Double-click a plot to reset.`;
    note.dataset.decimation = res.decimation;
  } catch (e) {
    toast(`Zoom fetch failed: ${e.message}`);
  }
}

function indicesTable(run) {
  const ind = run.indices;
  if (!ind) return h("p", { class: "muted", id: "indices" }, `No indices yet (state ${run.state}).`);
  const paper = paperValues(run.record, run.controller);
  const rows = INDEX_META.map(([k, d, u], i) => h("tr", {},
    h("th", { scope: "row" }, k), h("td", {}, d), h("td", {}, u),
    h("td", { class: "num", dataset: { index: k } }, fmt(ind[k], 4)),
    h("td", { class: "num" }, paper ? fmt(paper[i], 4) : "—")));
  const more = [...TRACKING_META, ...REFERENCE_META].map(([k, d, u]) => h("tr", {},
    h("th", { scope: "row" }, k.replaceAll("_", " ")), h("td", {}, d), h("td", {}, u),
    h("td", { class: "num", dataset: { index: k } }, fmt(ind[k], 4)), h("td", {}, "")));
  return h("table", { id: "indices" },
    h("thead", {}, h("tr", {}, h("th", {}, "index"), h("th", {}, "meaning"), h("th", {}, "unit"), h("th", { class: "num" }, "this run"),
      h("th", { class: "num" }, paper ? "paper Table 2" : "paper (n/a)"))),
    h("tbody", {}, rows, more));
}

function downloadForm(run) {
  const boxes = CHANNELS.map((c) => h("label", { class: "check", title: c.description },
    h("input", { type: "checkbox", name: "dl-channel", value: c.name }), `${c.name} [${c.unit}]`));
  const dec = h("input", { type: "number", min: "1", step: "1", value: "1", id: "dl-decimate" });
  const link = h("a", { class: "button primary", id: "download-csv", href: "#", download: `run-${run.id}.csv` }, "Download CSV");
  const params = () => {
    const chosen = boxes.map((b) => b.querySelector("input")).filter((i) => i.checked).map((i) => i.value);
    return { channels: chosen.join(","), decimate: Number(dec.value) > 1 ? dec.value : "" };
  };
  const update = () => {
    link.href = api.url(`/runs/${run.id}/signals.csv`, params());
  };
  // a plain link cannot send the bearer header: fetch with it, then save the blob
  link.addEventListener("click", async (ev) => {
    ev.preventDefault();
    try {
      const resp = await api.request("GET", `/runs/${run.id}/signals.csv`, { raw: true, params: params() });
      const blob = await resp.blob();
      const a = h("a", { href: URL.createObjectURL(blob), download: `run-${run.id}.csv` });
      document.body.append(a);
      a.click();
      setTimeout(() => { URL.revokeObjectURL(a.href); a.remove(); }, 1000);
    } catch (e) {
      toast(`Download failed: ${e.message}`);
    }
  });
  const form = h("div", { id: "download-form" },
    h("p", { class: "muted" }, `${run.stored_until} rows stored. Tick channels to choose (none ticked = all ${CHANNELS.length}).`),
    h("div", { class: "channel-picks", style: "columns: 3 9rem" }, boxes),
    h("div", { class: "field" }, h("label", { for: "dl-decimate" }, "Keep every n-th sample"), dec),
    link);
  form.addEventListener("change", update);
  update();
  return form;
}

function infoList(run) {
  const s = run.spec || {};
  const items = [
    ["record", typeof s.record === "object" ? `upload #${s.record.upload_id}` : s.record], ["scale", s.scale], ["controller", s.controller],
    ["design", s.design_id ? `#${s.design_id}` : s.controller_tf ? "custom controller" : "paper's"], ["rig", `${run.rig}${run.hardware ? " (hardware)" : ""}`],
    ["mode", run.mode], ["Ts", `${s.dt} s`], ["duration", s.duration ? `${s.duration} s` : "whole record"],
    ["steps", `${run.step} of ${run.n_steps}`], ["queued", fmtTime(run.created_at)], ["started", fmtTime(run.started_at)], ["finished", fmtTime(run.finished_at)],
  ];
  return h("dl", { class: "kv" }, items.map(([k, v]) => [h("dt", {}, k), h("dd", {}, v ?? "—")]));
}

export function destroy() {
  zoomSeq++;
  if (plots) plots.destroy();
  plots = null;
}
