// Schedule an experiment (contracts.md §2): record (built-in or upload with preview), scale,
// controller/law or a saved QFT design, rig, mode, Ts, duration, limit overrides; batch records x
// controllers; envelope-check verdict for hardware rigs (POST /experiments/check, re-run whenever
// the form changes); 422 messages beside their fields.

import * as api from "../api.js";
import { field, fmt, h, select, showFieldErrors, toast } from "../dom.js";
import { go } from "../main.js";
import { layout, plot } from "../plots.js";
import { parseRecordFile } from "../records.js";

export const title = "Schedule";

const CONTROLLERS = [
  ["clipped-qft", "clipped QFT (Eq 39)"],
  ["model-qft", "model-based QFT (Eq 50)"],
  ["passive-off", "passive off (0 V)"],
  ["passive-on", "passive on (5 V)"],
  ["uncontrolled", "uncontrolled (no damper)"],
];

let els = {};

let openapi = null;
/** Does the backend offer `method path`? (read from /openapi.json once; no 404 probing) */
async function hasRoute(path, method) {
  try {
    if (!openapi) openapi = fetch("/openapi.json").then((r) => (r.ok ? r.json() : { paths: {} }));
    const doc = await openapi;
    return !!(doc.paths && doc.paths[path] && doc.paths[path][method]);
  } catch {
    return false;
  }
}

const LIMIT_UNITS = { stroke_m: ["stroke", 1000, "mm"], force_n: ["force", 1, "N"], velocity_mps: ["velocity", 1, "m/s"], voltage_max: ["voltage", 1, "V"], drift_m: ["drift", 1000, "mm"] };

// the limit overrides the form offers (rt_engine.safety.Limits keys, SI units as in the spec)
const LIMIT_FIELDS = [["stroke_m", "Stroke limit [m]"], ["force_n", "Force limit [N]"], ["velocity_mps", "Velocity limit [m/s]"], ["drift_m", "Drift limit [m]"]];

function peaksText(pk) {
  return Object.entries(LIMIT_UNITS).map(([k, [n, f, u]]) => `${n} ${pk[k] == null ? "—" : fmt(pk[k] * f, 4)} ${u}`).join(", ");
}

/** The verdict of POST /experiments/check (contracts.md: {ok, rig, hardware, limits, peaks, violations, runs}). */
export function checkVerdictView(v) {
  const n = (v.runs || []).length;
  const violations = (v.violations || []).map((x) => (typeof x === "string" ? x : x.message || JSON.stringify(x)));
  const head = v.ok
    ? `Envelope check passes: the predicted response stays inside the limits of ${v.rig} (${limitsText(v.limits)}).`
    : `Envelope check fails: ${violations.join("; ") || "limits exceeded"}.`;
  const tail = v.ok ? "" : v.queueable === false ? " The run on this hardware rig would not be queued." : " The engine would trip the run.";
  return h("div", { id: "envelope-verdict", dataset: { ok: String(!!v.ok) } },
    h("div", { class: `banner ${v.ok ? "ok" : "error"}` }, head, tail,
      h("div", { id: "envelope-peaks" }, `Predicted peaks${n > 1 ? ` (the largest over the ${n} runs)` : ""}: ${peaksText(v.peaks || {})}.`)));
}

function limitsText(limits) {
  return Object.entries(LIMIT_UNITS).filter(([k]) => limits && limits[k] != null)
    .map(([k, [n, f, u]]) => `${n} ≤ ${fmt(limits[k] * f, 4)} ${u}`).join(", ") || "limits not advertised";
}

/** Peaks of a predicted run (rows of xp,f_d,vp,v_cmd,x1,x2,x3) against a rig's limits (rt_engine.safety). */
export function envelopeVerdict(sig, limits) {
  const c = Object.fromEntries(sig.channels.map((n, i) => [n, i]));
  const pk = { stroke_m: 0, force_n: 0, velocity_mps: 0, voltage_max: -Infinity, drift_m: 0 };
  let finite = true;
  for (const r of sig.data) {
    if (r.some((v) => v === null || !Number.isFinite(v))) finite = false;
    pk.stroke_m = Math.max(pk.stroke_m, Math.abs(r[c.xp]));
    pk.force_n = Math.max(pk.force_n, Math.abs(r[c.f_d]));
    pk.velocity_mps = Math.max(pk.velocity_mps, Math.abs(r[c.vp]));
    pk.voltage_max = Math.max(pk.voltage_max, r[c.v_cmd]);
    pk.drift_m = Math.max(pk.drift_m, Math.abs(r[c.x1]), Math.abs(r[c.x2] - r[c.x1]), Math.abs(r[c.x3] - r[c.x2]));
  }
  const bad = finite ? [] : ["the prediction contains NaN/inf"];
  for (const [k, [n, f, u]] of Object.entries(LIMIT_UNITS)) {
    if (limits[k] != null && pk[k] > limits[k]) bad.push(`predicted ${n} ${fmt(pk[k] * f, 4)} ${u} exceeds the limit ${fmt(limits[k] * f, 4)} ${u}`);
  }
  const peaks = Object.entries(LIMIT_UNITS).map(([k, [n, f, u]]) => `${n} ${fmt(pk[k] * f, 4)} ${u}`).join(", ");
  return { bad, peaks, pk };
}

function recordOption(r) {
  return [r.name, `${r.name} — PGA ${fmt(r.pga_g)} g, ${fmt(r.duration)} s (${r.source === "builtin" ? "built-in" : "upload"})`];
}

// the ceiling a spec's override must stay under: the rig's hard limits tightened by the lab's
// (the backend's tighter-of; voltage_min is the one lower bound)
function tighterOf(hard, lab) {
  const out = { ...(hard || {}) };
  for (const [k, v] of Object.entries(lab || {})) {
    out[k] = out[k] == null ? v : k === "voltage_min" ? Math.max(out[k], v) : Math.min(out[k], v);
  }
  return out;
}

export async function render(root, route, session) {
  const [recs, engines, designs, rigList] = await Promise.all([
    api.get("/records"), api.get("/engines").catch(() => ({ data: [] })), api.get("/designs").catch(() => ({ data: [] })),
    api.get("/rigs").catch(() => ({ data: [] })),
  ]);
  const records = api.listOf(recs).data;
  const rigs = new Map();   // a rig several engines advertise: online if any of them is
  for (const e of api.listOf(engines).data) for (const r of e.rigs) {
    const seen = rigs.get(r.name);
    rigs.set(r.name, { ...(seen || r), online: Boolean(seen?.online) || e.state === "online" });
  }
  for (const r of api.listOf(rigList).data) if (rigs.has(r.name)) rigs.get(r.name).limits = tighterOf(r.hard_limits, r.lab_limits);
  if (!rigs.has("virtual")) rigs.set("virtual", { name: "virtual", kind: "virtual", hardware: false, limits: {}, online: false });
  const designList = api.listOf(designs).data;
  const pre = route.query;

  els = {};
  const recSel = select(records.map(recordOption), records.some((r) => r.name === "elcentro") ? "elcentro" : records[0]?.name);
  const rec = field("Ground-motion record", recSel, { name: "record", help: "PGA and duration are of the unscaled record" });
  const up = field("…or upload an AT2/CSV file", h("input", { type: "file", accept: ".at2,.AT2,.csv,.txt" }), { name: "file", help: "CSV: time [s], acceleration [g]" });
  const scale = field("Scale", h("input", { type: "number", step: "0.05", min: "0", value: "0.4" }), { name: "scale", help: "the paper scales every record by 0.4" });
  const ctrl = field("Controller", select(CONTROLLERS, pre.get("controller") || "clipped-qft"), { name: "controller" });
  const design = field("Saved QFT design", select([["", "— the paper's controller —"], ...designList.map((d) => [d.id, `#${d.id} ${d.name}`])], pre.get("design") || ""), { name: "design_id", help: "replaces the controller of a QFT law" });
  const sc = field("Scale factor SC", h("input", { type: "number", step: "any", value: "175.1" }), { name: "law.sc" });
  const sign = field("Feedback sign", select([["-1", "−1 (negative feedback)"], ["1", "+1"]], "-1"), { name: "law.feedback_sign" });
  const coupling = h("input", { type: "checkbox", id: "law-coupling", checked: true });
  const couplingWrap = h("div", { class: "field", dataset: { field: "law.coupling" } },
    h("span", { class: "check" }, coupling, h("label", { for: "law-coupling" }, "include the floor-2 coupling terms (c12, k12)")), h("span", { class: "field-error" }));
  const rig = field("Rig", select([...rigs.values()].map((r) => [r.name, `${r.name} (${r.kind}${r.hardware ? ", hardware" : ""}${r.online ? "" : ", no engine online"})`]), "virtual"), { name: "rig" });
  const mode = field("Mode", select([["fast", "fast (as fast as possible)"], ["realtime", "real time (paced)"]], "fast"), { name: "mode", help: "hardware rigs always run in real time" });
  const dt = field("Loop step Ts [s]", h("input", { type: "number", step: "0.0001", min: "0", value: "0.0005" }), { name: "dt", help: "RK4 is stable only below about 8.9e-4 s (MODEL.md)" });
  const dur = field("Duration [s]", h("input", { type: "number", step: "any", min: "0", placeholder: "whole record" }), { name: "duration" });
  const name = field("Experiment name", h("input", { type: "text", placeholder: "optional" }), { name: "name" });
  const prio = field("Priority", h("input", { type: "number", step: "1", value: "0" }), { name: "priority", help: "higher runs first" });
  const limitFields = LIMIT_FIELDS.map(([k, label]) => [k, field(label, h("input", { type: "number", step: "any", min: "0" }), { name: `limits.${k}` })]);
  const limitsError = h("div", { class: "field", dataset: { field: "limits" } }, h("span", { class: "field-error", id: "limits-error", role: "alert" }));
  const limitsBox = h("div", { class: "limit-overrides" }, h("strong", {}, "Limit overrides (optional)"),
    h("small", { class: "help" }, " only tighter than the rig's and the lab's limits (shown greyed)"),
    h("div", { class: "inline-fields" }, limitFields.map(([, f]) => f.wrap)), limitsError);
  const showRigLimits = () => {
    const r = rigs.get(rig.input.value) || {};
    for (const [k, f] of limitFields) f.input.placeholder = r.limits && r.limits[k] != null ? String(r.limits[k]) : "";
  };

  const batchRecs = h("div", { class: "batch-records" }, records.map((r) => h("label", { class: "check" }, h("input", { type: "checkbox", value: r.name, name: "batch-record" }), `${r.name}`)));
  const batchCtrls = h("div", { class: "batch-controllers" }, CONTROLLERS.map(([v, t]) => h("label", { class: "check" }, h("input", { type: "checkbox", value: v, name: "batch-controller" }), t)));
  const batchCount = h("p", { class: "muted", id: "batch-count" });
  const envelope = h("div", { id: "envelope", "aria-live": "polite" });
  const general = h("div", { id: "form-errors", class: "error", role: "alert" });
  const result = h("div", { id: "schedule-result", "aria-live": "polite" });
  const watch = h("input", { type: "checkbox", id: "watch-live", checked: true });
  const submit = h("button", { type: "submit", class: "primary", id: "queue-btn" }, "Queue experiment");
  const previewDiv = h("div", { class: "plot", id: "record-preview", hidden: true, role: "img", "aria-label": "uploaded record preview" });
  const canOperate = session.hasRole("operator");

  const form = h("form", { id: "schedule-form", novalidate: true },
    h("div", { class: "cols-2" },
      h("fieldset", {}, h("legend", {}, "Ground motion"), rec.wrap, up.wrap, previewDiv, scale.wrap),
      h("fieldset", {}, h("legend", {}, "Control"), ctrl.wrap, design.wrap, h("div", { class: "inline-fields" }, sc.wrap, sign.wrap), couplingWrap),
      h("fieldset", {}, h("legend", {}, "Rig and timing"), rig.wrap, mode.wrap, h("div", { class: "inline-fields" }, dt.wrap, dur.wrap), limitsBox, envelope),
      h("fieldset", {}, h("legend", {}, "Batch (records × controllers)"),
        h("p", { class: "muted" }, "Tick several to queue one run per combination; unticked means the choice above."),
        h("div", { class: "inline-fields" }, h("div", { class: "field", dataset: { field: "batch.records" } }, h("strong", {}, "Records"), batchRecs, h("span", { class: "field-error" })),
          h("div", { class: "field", dataset: { field: "batch.controllers" } }, h("strong", {}, "Controllers"), batchCtrls, h("span", { class: "field-error" }))),
        batchCount, h("div", { class: "inline-fields" }, name.wrap, prio.wrap))),
    general,
    h("div", { class: "toolbar" }, submit, h("label", { class: "check" }, watch, "watch the first run live"),
      canOperate ? null : h("span", { class: "warn" }, "Your role is viewer: queueing needs operator.")),
    result);
  submit.disabled = !canOperate;

  let upload = null; // {upload_id, name} once uploaded
  up.input.addEventListener("change", async () => {
    const f = up.input.files[0];
    upload = null;
    showFieldErrors(form, {});
    if (!f) return;
    const text = await f.text();
    let parsed;
    try {
      parsed = parseRecordFile(f.name, text);
    } catch (e) {
      showFieldErrors(form, { file: e.message });
      return;
    }
    previewDiv.hidden = false;
    const t = parsed.accel_g.map((_, i) => i * parsed.dt);
    plot(previewDiv, [{ type: "scatter", mode: "lines", x: t, y: parsed.accel_g, name: f.name, line: { width: 1 }, hovertemplate: "%{y:.4f} g at %{x:.2f} s<extra></extra>" }],
      layout(`${f.name}: PGA ${fmt(parsed.pga_g)} g, ${fmt(parsed.duration)} s, dt ${parsed.dt} s`, "time [s]", "acceleration [g] (unscaled)"));
    try {
      const fd = new FormData();
      fd.append("file", f, f.name);
      const r = await api.request("POST", "/records", { body: fd });
      upload = { upload_id: r.id, name: r.name };
      recSel.append(h("option", { value: `upload:${r.id}` }, recordOption(r)[1]));
      recSel.value = `upload:${r.id}`;
    } catch (e) {
      if (e.status === 422) showFieldErrors(form, { file: Object.values(e.fieldErrors()).join("; ") || e.message });
      else toast(`Upload failed: ${e.message}`);
    }
  });

  const updateBatch = () => {
    const nr = form.querySelectorAll("input[name=batch-record]:checked").length;
    const nc = form.querySelectorAll("input[name=batch-controller]:checked").length;
    batchCount.textContent = nr || nc ? `${Math.max(1, nr) * Math.max(1, nc)} runs will be queued.` : "One run will be queued.";
  };
  form.addEventListener("change", updateBatch);
  updateBatch();

  let checkSeq = 0; // answers of superseded checks are dropped
  let checkTimer = null;
  let checkMarked = false; // the last check marked fields invalid (a 422)
  const updateEnvelope = async () => {
    clearTimeout(checkTimer);
    const seq = ++checkSeq;
    const r = rigs.get(rig.input.value);
    envelope.replaceChildren();
    if (!r || !r.hardware) {
      mode.input.disabled = false;
      return;
    }
    mode.input.value = "realtime";
    mode.input.disabled = true;
    envelope.append(h("p", { class: "muted", id: "envelope-checking" }, "Hardware rig: checking the pre-run envelope…"));
    if (await hasRoute("/api/v1/experiments/check", "post")) {
      try {
        const v = await api.post("/experiments/check", queueBody());
        if (seq !== checkSeq) return;
        envelope.replaceChildren(checkVerdictView(v));
        // a valid spec now: drop what the last check (or a refused queueing) marked
        if (checkMarked) showFieldErrors(form, {});
        checkMarked = false;
        limitsError.querySelector(".field-error").textContent = "";
        limitsError.classList.remove("invalid");
      } catch (e) {
        if (seq !== checkSeq) return;
        if (e.status === 422) {
          checkMarked = true;
          const rest = showFieldErrors(form, e.fieldErrors());
          const msgs = Object.entries(rest).map(([k, m]) => (k ? `${k}: ${m}` : m));
          envelope.replaceChildren(h("div", { id: "envelope-verdict" }, h("div", { class: "banner error" },
            `Envelope check: the spec is not valid${msgs.length ? ` (${msgs.join("; ")})` : " (see the marked fields)"}.`)));
        } else {
          envelope.replaceChildren(h("div", { id: "envelope-verdict" }, h("div", { class: "banner error" }, `Envelope check unavailable: ${e.message}`)));
        }
      }
      return;
    }
    // No check route on this backend: the engine runs the check when the run starts (a refused
    // run ends "failed" with the violations as its reason). Offer the same prediction on demand:
    // a fast run of this spec on the virtual rig, its peaks compared with this rig's limits.
    const btn = h("button", { type: "button", id: "envelope-predict", disabled: !canOperate }, "Predict on the virtual rig");
    const out = h("div", { id: "envelope-verdict", "aria-live": "polite" });
    btn.addEventListener("click", () => predictEnvelope(r, btn, out));
    envelope.replaceChildren(h("div", { class: "banner info", id: "envelope-info" },
      `Pre-run envelope check for ${r.name}: the engine predicts the run and refuses it before it starts if the prediction exceeds the rig limits `,
      `(${limitsText(r.limits)}); a refused run ends failed with the reason.`),
    h("div", { class: "toolbar" }, btn, h("small", { class: "help" }, "queues a fast virtual run of this spec (it shows in the history)")), out);
  };

  async function predictEnvelope(r, btn, out) {
    btn.disabled = true;
    out.replaceChildren(h("p", { class: "muted" }, "predicting on the virtual rig…"));
    try {
      const exp = await api.post("/experiments", { ...spec(), rig: "virtual", mode: "fast", name: `envelope prediction for ${r.name}`, priority: 100 });
      const id = exp.run_ids[0];
      let run;
      for (let i = 0; i < 600; i++) {
        run = await api.get(`/runs/${id}`);
        if (["completed", "failed", "aborted", "cancelled"].includes(run.state)) break;
        out.replaceChildren(h("p", { class: "muted" }, `predicting on the virtual rig… run #${id} ${run.state} ${fmt(100 * (run.progress || 0), 3)} %`));
        await new Promise((ok) => setTimeout(ok, 1000));
      }
      if (run.state !== "completed") throw new Error(`prediction run #${id} ${run.state}${run.reason ? `: ${run.reason}` : ""}`);
      const sig = await api.get(`/runs/${id}/signals`, { channels: "xp,f_d,vp,v_cmd,x1,x2,x3", max_points: 40000 });
      const v = envelopeVerdict(sig, r.limits || {});
      out.replaceChildren(h("div", { class: `banner ${v.bad.length ? "error" : "ok"}` },
        v.bad.length ? `Envelope check would refuse the run: ${v.bad.join("; ")}.` : "Envelope check passes: the predicted response stays inside the rig limits.",
        ` Predicted peaks (run #${id}${sig.decimation > 1 ? `, every ${sig.decimation}th step` : ""}): ${v.peaks}.`));
    } catch (e) {
      out.replaceChildren(h("div", { class: "banner error" }, `Prediction failed: ${e.message}`));
    } finally {
      btn.disabled = !canOperate;
    }
  }
  rig.input.addEventListener("change", () => {
    showRigLimits();
    updateEnvelope();
  });
  // any other edit re-checks a hardware run (debounced; typing fires "input", selects "change")
  const recheck = (ev) => {
    if (ev.target === rig.input || !(rigs.get(rig.input.value) || {}).hardware) return;
    clearTimeout(checkTimer);
    checkTimer = setTimeout(updateEnvelope, 400);
  };
  form.addEventListener("input", recheck);
  form.addEventListener("change", recheck);
  showRigLimits();

  function spec() {
    const num = (inp) => (inp.value.trim() === "" ? null : Number(inp.value));
    const recVal = recSel.value.startsWith("upload:") ? { upload_id: Number(recSel.value.slice(7)) } : recSel.value;
    const s = {
      record: recVal,
      scale: num(scale.input),
      controller: ctrl.input.value,
      law: { sc: num(sc.input), feedback_sign: Number(sign.input.value), coupling: coupling.checked },
      rig: rig.input.value,
      mode: mode.input.value,
      dt: num(dt.input),
      duration: num(dur.input),
    };
    if (design.input.value) s.design_id = Number(design.input.value);
    const limits = {};
    for (const [k, f] of limitFields) if (f.input.value.trim() !== "") limits[k] = Number(f.input.value);
    if (Object.keys(limits).length) s.limits = limits;
    return s;
  }

  /** What "Queue experiment" posts (and the envelope check checks): the spec, batch, name, priority. */
  function queueBody() {
    const body = { ...spec(), name: name.input.value.trim(), priority: Number(prio.input.value || 0) };
    const br = [...form.querySelectorAll("input[name=batch-record]:checked")].map((c) => c.value);
    const bc = [...form.querySelectorAll("input[name=batch-controller]:checked")].map((c) => c.value);
    if (br.length || bc.length) body.batch = { records: br, controllers: bc };
    return body;
  }

  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    general.textContent = "";
    result.replaceChildren();
    showFieldErrors(form, {});
    const body = queueBody();
    submit.disabled = true;
    try {
      const exp = await api.post("/experiments", body);
      result.replaceChildren(h("div", { class: "banner ok" }, `Queued experiment #${exp.id}: `,
        exp.run_ids.map((id, i) => [i ? ", " : "", h("a", { href: `#/live/${id}` }, `run #${id}`)])));
      if (watch.checked && exp.run_ids.length) go(`#/live/${exp.run_ids[0]}`);
    } catch (e) {
      if (e.status === 422) {
        const rest = showFieldErrors(form, e.fieldErrors());
        const msgs = Object.entries(rest).map(([k, m]) => (k ? `${k}: ${m}` : m));
        general.textContent = msgs.join("; ");
      } else general.textContent = e.message;
    } finally {
      submit.disabled = !canOperate;
    }
  });

  root.append(h("h1", {}, "Schedule an experiment"), h("div", { class: "card" }, form));
  if (upload) recSel.value = `upload:${upload.upload_id}`;
}
