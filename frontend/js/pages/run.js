// Run detail: the live page's plots for a stored run (overview via signals.csv?decimate=, zoom
// fetches full resolution for the visible range via /signals?start&stop), indices J1–J6 with the
// uncontrolled reference and the paper's values, tracking indices, parameter snapshot, CSV
// download (all or chosen channels), failure/trip reason, timing telemetry; the experiment name,
// notes and tags (editable by operators and the submitter), provenance, Re-run / Edit and queue.

import * as api from "../api.js";
import { CHANNELS } from "../channels.js";
import { download, exportButtons } from "../downloads.js";
import { parseSignalsCSV, rowsToColumns } from "../csv.js";
import { fmt, fmtTime, h, ordinal, toast } from "../dom.js";
import { go } from "../main.js";
import { INDEX_META, REFERENCE_META, TRACKING_META, paperValues } from "../paper.js";
import { unitText } from "../plots.js";
import { tripText } from "../runfacts.js";
import { NEEDED, SignalPlots } from "../signalplots.js";
import { drawTelemetry } from "../telemetry.js";
import { badge, runLabel, tagList } from "./dashboard.js";

export const title = "Run detail";
const OVERVIEW_POINTS = 4000;

let plots = null;
let zoomSeq = 0;

export async function render(root, route, session) {
  const id = Number(route.args[0]);
  if (!id) {
    root.append(h("p", { class: "error" }, "No run id in the address (expected #/runs/ID)."));
    return;
  }
  const run = await api.get(`/runs/${id}`);
  const final = ["completed", "failed", "aborted", "cancelled"].includes(run.state);
  const reason = run.reason
    ? h("div", { class: `banner ${run.state === "completed" ? "info" : "error"}`, id: "run-reason" },
      `${run.state}: ${run.trip_step != null ? tripText(run.reason, run.trip_step, run.spec.dt || 5e-4) : run.reason}`)
    : null;
  const zoomNote = h("p", { class: "muted", id: "zoom-note" }, "Drag on a time plot to zoom: the visible range is fetched at full resolution; double-click to reset.");
  const plotRoot = h("div", { id: "run-plots" });
  const teleDiv = h("div", { class: "plot", id: "plot-telemetry", hidden: true, role: "img", "aria-label": "timing telemetry" });
  const teleText = h("div", { class: "muted" }, "No telemetry stored for this run.");

  root.append(
    h("h1", {}, "Run ", runLabel(run), " ", badge(run.state)),
    h("p", { class: "exp-line", id: "run-experiment" }, "Experiment ", h("strong", {}, run.experiment_name || "(unnamed)"),
      ` · #${run.experiment_id} `, tagList(run.tags)),
    ...(reason ? [reason] : []), // Element.append(null) would print "null"
    h("div", { class: "toolbar" },
      !final ? h("a", { class: "button primary", href: `#/live/${id}` }, "Watch live") : null,
      h("a", { class: "button", href: `#/compare?ids=${id}` }, "Compare with…"),
      session && session.hasRole("operator") ? [
        h("button", { type: "button", id: "rerun", title: "queue the same spec again as a new run", onclick: () => rerun(run) }, "Re-run"),
        h("a", { class: "button", id: "edit-and-queue", href: `#/schedule?from=${id}` }, "Edit and queue")] : null),
    h("div", { class: "row" },
      h("section", { class: "card", "aria-labelledby": "notes-h" }, h("h2", { id: "notes-h" }, "Notes and tags"), notesForm(run, session)),
      h("section", { class: "card", "aria-labelledby": "prov-h" }, h("h2", { id: "prov-h" }, "Provenance"), provenanceList(run))),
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
  const mine = plots = new SignalPlots(plotRoot, { maxPoints: OVERVIEW_POINTS, onZoom: (panel, range) => zoom(id, dt, range, zoomNote) });
  const decimate = Math.max(1, Math.ceil(stored / OVERVIEW_POINTS));
  const text = await api.getText(`/runs/${id}/signals.csv`, { decimate, channels: NEEDED.join(",") });
  if (plots !== mine) return;   // the user left the page (or opened another run) while this loaded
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
    note.textContent = `Showing t = ${fmt(t0, 4)} … ${fmt(t1, 4)} s: ${res.data.length} rows, ${res.decimation === 1 ? "full resolution" : `every ${ordinal(res.decimation)} sample`}. Double-click a plot to reset.`;
    note.dataset.decimation = res.decimation;
  } catch (e) {
    toast(`Zoom fetch failed: ${e.message}`);
  }
}

function indicesTable(run) {
  const ind = run.indices;
  if (!ind) return h("p", { class: "muted", id: "indices" }, `No indices yet (state ${run.state}).`);
  const paper = paperValues(run.record, run.controller);
  const part = partialOf(run);
  const rows = INDEX_META.map(([k, d, u], i) => h("tr", {},
    h("th", { scope: "row" }, k), h("td", {}, d), h("td", {}, u),
    h("td", { class: "num", dataset: { index: k } }, fmt(ind[k], 4)),
    h("td", { class: "num" }, paper ? fmt(paper[i], 4) : "—")));
  const more = [...TRACKING_META, ...REFERENCE_META].map(([k, d, u]) => h("tr", {},
    h("th", { scope: "row" }, k.replaceAll("_", " ")), h("td", {}, d), h("td", {}, u),
    h("td", { class: "num", dataset: { index: k } }, fmt(ind[k], 4)), h("td", {}, "")));
  const table = h("table", { id: "indices", dataset: { partial: String(!!part) } },
    h("thead", {}, h("tr", {}, h("th", {}, "index"), h("th", {}, "meaning"), h("th", {}, "unit"),
      h("th", { class: "num" }, part ? h("span", { class: "badge partial" }, "partial") : "this run"),
      h("th", { class: "num" }, paper ? "paper Table 2" : "paper (n/a)"))),
    h("tbody", {}, rows, more));
  if (!part) return table;
  return h("div", {}, h("p", { class: "banner error", id: "indices-partial" },
    `Partial: computed from the first ${fmt(part.seconds, 4)} s (${fmt(100 * part.fraction, 3)} % of the run) stored before it ${run.state === "aborted" ? "was aborted" : "failed"}; `,
    "not comparable with whole-record values such as the paper's."), table);
}

/** A run that ended early but has indices: {seconds, fraction} of what they were computed from; null otherwise. */
export function partialOf(run) {
  if (run.state === "completed" || !run.indices || !run.n_steps) return null;
  const stored = run.stored_until || 0;
  if (stored >= run.n_steps) return null;
  return { seconds: stored * (run.spec?.dt || 5e-4), fraction: stored / run.n_steps };
}

function downloadForm(run) {
  const boxes = CHANNELS.map((c) => h("label", { class: "check", title: c.description },
    h("input", { type: "checkbox", name: "dl-channel", value: c.name }), `${c.name} [${unitText(c.unit)}]`));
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
  link.addEventListener("click", (ev) => {
    ev.preventDefault();
    download(`/runs/${run.id}/signals.csv`, params(), `run-${run.id}.csv`);
  });
  const form = h("div", { id: "download-form" },
    h("p", { class: "muted" }, `${run.stored_until} rows stored. Tick channels to choose (none ticked = all ${CHANNELS.length}).`),
    h("div", { class: "channel-picks", style: "columns: 3 9rem" }, boxes),
    h("div", { class: "field" }, h("label", { for: "dl-decimate" }, "Keep every n-th sample"), dec),
    link,
    h("h3", {}, "Export and report"),
    exportButtons(`/runs/${run.id}/export`, `/runs/${run.id}/report`, {}, `run-${run.id}`));
  form.addEventListener("change", update);
  update();
  return form;
}

async function rerun(run) {
  try {
    const out = await api.post(`/runs/${run.id}/rerun`, {});
    toast(`Queued run #${out.run_id} (${out.name}).`, "info");
    go(`#/live/${out.run_id}`);
  } catch (e) {
    toast(`Re-run refused: ${e.message}`);
  }
}

/** Who may edit (the backend decides; this only hides the form): operators, admins, the submitter. */
function mayAnnotate(run, session) {
  return !!session && (session.hasRole("operator") || (session.user && session.user.id === run.created_by));
}

function notesForm(run, session) {
  const notes = h("textarea", { id: "run-notes", rows: 4, maxlength: 10000, "aria-label": "run notes" }, run.notes || "");
  const tags = h("input", { type: "text", id: "run-tags", value: (run.tags || []).join(", "), "aria-label": "run tags",
    placeholder: "comma-separated, e.g. baseline, damper-v2" });
  const err = h("span", { class: "field-error", id: "notes-error", role: "alert" });
  if (!mayAnnotate(run, session)) {
    return h("div", {}, run.notes ? h("p", { id: "run-notes" }, run.notes) : h("p", { class: "muted" }, "No notes."), tagList(run.tags));
  }
  const save = h("button", { type: "submit", class: "primary", id: "save-notes" }, "Save notes and tags");
  const form = h("form", { id: "notes-form" },
    h("div", { class: "field" }, h("label", { for: "run-notes" }, "Notes"), notes),
    h("div", { class: "field" }, h("label", { for: "run-tags" }, "Tags"), tags, err), save);
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    err.textContent = "";
    const list = tags.value.split(",").map((t) => t.trim()).filter(Boolean);
    try {
      const out = await api.patch(`/runs/${run.id}`, { notes: notes.value, tags: list });
      tags.value = out.tags.join(", ");
      const head = document.querySelector("#run-experiment .tags");
      if (head) head.replaceWith(tagList(out.tags));
      toast("Notes and tags saved.", "info");
    } catch (e) {
      const fe = e.status === 422 && e.fieldErrors ? e.fieldErrors() : {};
      err.textContent = Object.entries(fe).map(([k, m]) => `${k}: ${m}`).join("; ") || e.message;
    }
  });
  return form;
}

function provenanceList(run) {
  const p = run.provenance;
  if (!p) return h("p", { class: "muted", id: "provenance" }, "Recorded when the engine starts the run.");
  const short = (x) => (typeof x === "string" && x.length > 16 ? h("code", { title: x }, `${x.slice(0, 12)}…`) : x ?? "—");
  const items = [
    ["qftlab", p.qftlab], ["git commit", p.git_commit ? [short(p.git_commit), p.git_dirty ? " (uncommitted changes)" : ""] : "not a git checkout"],
    ["numpy", p.numpy], ["scipy", p.scipy], ["numba", p.numba],
    ["spec sha256", short(p.spec_sha256)], ["record sha256", short(p.record_sha256)],
    ["ground accel. sha256", short(p.ground_accel_sha256)], ["snapshot sha256", short(p.snapshot_sha256)],
  ];
  return h("dl", { class: "kv", id: "provenance" }, items.map(([k, v]) => [h("dt", {}, k), h("dd", {}, v ?? "—")]));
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
