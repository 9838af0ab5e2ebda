// Schedule an experiment (contracts.md §2): record (built-in or upload with preview), scale,
// controller/law or a saved QFT design, rig, mode, Ts, duration, limit overrides; batch records x
// controllers; envelope-check verdict for hardware rigs (POST /experiments/check, re-run whenever
// the form changes); 422 messages beside their fields. The choices, units and limit ceilings are
// the backend's (GET /meta, GET /rigs): nothing here re-derives them.

import * as api from "../api.js";
import { clearFieldError, field, fmt, fmtDuration, h, select, showFieldErrors, toast } from "../dom.js";
import { go } from "../main.js";
import { controllerChoices, limitLabel, limitSI, limitShown, meta, peakKeys } from "../meta.js";
import { layout, plot } from "../plots.js";
import { decimateMinMax } from "../ringbuffer.js";
import { parseRecordFile } from "../records.js";
import { follow } from "../ws.js";

export const title = "Schedule";

let els = {};

/** "stroke 0.33 mm, force 1016 N, ..." of the values of the peak keys in ``values`` (SI). */
function peakValuesText(values, sep = " ") {
  return peakKeys().filter((k) => values && values[k.key] !== undefined)
    .map((k) => `${k.peak}${sep}${values[k.key] == null ? "—" : fmt(values[k.key] * k.shown_factor, 4)} ${k.shown_unit}`)
    .join(", ");
}

/** The verdict of POST /experiments/check (contracts.md: {ok, rig, hardware, limits, peaks, violations, runs}). */
export function checkVerdictView(v) {
  const n = (v.runs || []).length;
  const violations = (v.violations || []).map((x) => (typeof x === "string" ? x : x.message || JSON.stringify(x)));
  const head = v.ok
    ? `Envelope check passes: the predicted response stays inside the limits of ${v.rig} (${peakValuesText(v.limits, " ≤ ") || "limits not advertised"}).`
    : `Envelope check fails: ${violations.join("; ") || "limits exceeded"}.`;
  const tail = v.ok ? "" : v.queueable === false ? " The run on this hardware rig would not be queued." : " The engine would trip the run.";
  return h("div", { id: "envelope-verdict", dataset: { ok: String(!!v.ok) } },
    h("div", { class: `banner ${v.ok ? "ok" : "error"}` }, head, tail,
      h("div", { id: "envelope-peaks" }, `Predicted peaks${n > 1 ? ` (the largest over the ${n} runs)` : ""}: ${peakValuesText(v.peaks || {})}.`)));
}

function recordOption(r) {
  return [r.name, `${r.name} — PGA ${fmt(r.pga_g)} g, ${fmt(r.duration)} s (${r.source === "builtin" ? "built-in" : "upload"})`];
}

export async function render(root, route, session) {
  const m = meta();
  const d = m.defaults;   // the core's RunSpec defaults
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
  // the ceilings of a run's own overrides: the rig's hard limits tightened by the lab's (the backend's merge)
  for (const r of api.listOf(rigList).data) if (rigs.has(r.name)) rigs.get(r.name).limits = r.effective_limits;
  if (!rigs.has("virtual")) rigs.set("virtual", { name: "virtual", kind: "virtual", hardware: false, limits: {}, online: false });
  const designList = api.listOf(designs).data;
  const pre = route.query;

  els = {};
  const recSel = select(records.map(recordOption), records.some((r) => r.name === d.record) ? d.record : records[0]?.name);
  const rec = field("Ground-motion record", recSel, { name: "record", help: "PGA and duration are of the unscaled record" });
  const up = field("…or upload an AT2/CSV file", h("input", { type: "file", accept: ".at2,.AT2,.csv,.txt" }), { name: "file", help: "CSV: time [s], acceleration [g]" });
  const scale = field("Scale", h("input", { type: "number", step: "0.05", min: "0", max: String(m.scale.max), value: String(d.scale) }), { name: "scale", help: "the paper scales every record by 0.4" });
  const controllers = controllerChoices();
  const ctrl = field("Controller", select(controllers, pre.get("controller") || d.controller), { name: "controller" });
  const design = field("Saved QFT design", select([["", "— the paper's controller —"], ...designList.map((d) => [d.id, `#${d.id} ${d.name}`])], pre.get("design") || ""), { name: "design_id", help: "replaces the controller of a QFT law" });
  const sc = field("Scale factor SC", h("input", { type: "number", step: "any", value: String(d.law.sc) }), { name: "law.sc",
    help: `gain of the clipped law on the controller's output: F_des = −sign·SC·(G∗x1) + coupling (the paper: ${d.law.sc}); the model-based law does not use it` });
  const sign = field("Feedback sign", select([["-1", "−1 (negative feedback)"], ["1", "+1"]], String(d.law.feedback_sign)), { name: "law.feedback_sign",
    help: "sign of the controller's feedback of the floor-1 displacement x1 (the paper: −1)" });
  const coupling = h("input", { type: "checkbox", id: "law-coupling", checked: d.law.coupling });
  const couplingWrap = h("div", { class: "field", dataset: { field: "law.coupling" } },
    h("span", { class: "check" }, coupling, h("label", { for: "law-coupling" }, "include the floor-2 coupling terms (c12, k12)")),
    h("small", { class: "help" }, "adds c12·ẋ2 + k12·x2 (floor 2 on floor 1) to the desired force, as the paper's laws do; off: the controller alone"),
    h("span", { class: "field-error" }));
  const rig = field("Rig", select([...rigs.values()].map((r) => [r.name, `${r.name} (${r.kind}${r.hardware ? ", hardware" : ""}${r.online ? "" : ", no engine online"})`]), d.rig), { name: "rig" });
  const MODE_LABELS = { fast: "fast (as fast as possible)", realtime: "real time (paced)" };
  const mode = field("Mode", select(m.modes.map((x) => [x, MODE_LABELS[x] || x]), d.mode), { name: "mode", help: "hardware rigs always run in real time" });
  const dt = field("Loop step Ts [s]", h("input", { type: "number", step: "0.0001", min: "0", max: String(m.dt.max), value: String(d.dt) }), { name: "dt", help: `RK4 is stable only below ${fmt(m.dt_rk4_limit, 3)} s (MODEL.md)` });
  const dur = field("Duration [s]", h("input", { type: "number", step: "any", min: "0", placeholder: "whole record" }), { name: "duration" });
  const name = field("Experiment name", h("input", { type: "text", placeholder: "optional" }), { name: "name" });
  const prio = field("Priority", h("input", { type: "number", step: "1", value: "0" }), { name: "priority", help: "higher runs first" });
  // limits are typed in the unit the verdict states them in (stroke in mm, ...), sent in SI
  const limitFields = m.limit_keys.map((k) => [k.key, field(limitLabel(k), h("input", { type: "number", step: "any", min: "0" }), { name: `limits.${k.key}` }), k]);
  const limitsError = h("div", { class: "field", dataset: { field: "limits" } }, h("span", { class: "field-error", id: "limits-error", role: "alert" }));
  const limitsBox = h("div", { class: "limit-overrides" }, h("strong", {}, "Limit overrides (optional)"),
    h("small", { class: "help" }, " only tighter than the rig's and the lab's limits (shown greyed)"),
    h("div", { class: "inline-fields" }, limitFields.map(([, f]) => f.wrap)), limitsError);
  const showRigLimits = () => {
    const r = rigs.get(rig.input.value) || {};
    for (const [k, f, lk] of limitFields) f.input.placeholder = r.limits && r.limits[k] != null ? String(limitShown(lk, r.limits[k])) : "";
  };

  const batchRecs = h("div", { class: "batch-records" }, records.map((r) => h("label", { class: "check" }, h("input", { type: "checkbox", value: r.name, name: "batch-record" }), `${r.name}`)));
  const batchCtrls = h("div", { class: "batch-controllers" }, controllers.map(([v, t]) => h("label", { class: "check" }, h("input", { type: "checkbox", value: v, name: "batch-controller" }), t)));
  const batchCount = h("p", { class: "muted", id: "batch-count" });
  const envelope = h("div", { id: "envelope", "aria-live": "polite" });
  const general = h("div", { id: "form-errors", class: "error", role: "alert" });
  const result = h("div", { id: "schedule-result", "aria-live": "polite" });
  const watch = h("input", { type: "checkbox", id: "watch-live", checked: true });
  const submit = h("button", { type: "submit", class: "primary", id: "queue-btn" }, "Queue experiment");
  const previewDiv = h("div", { class: "plot small", id: "record-preview", hidden: true, role: "img", "aria-label": "record preview" });
  const confirmBox = h("div", { id: "queue-confirm", hidden: true, "aria-live": "polite" });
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
    general, confirmBox,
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
    previewSeq++;   // a built-in's preview still loading must not replace this one
    drawPreview(f.name, parsed.dt, parsed.accel_g);
    try {
      const fd = new FormData();
      fd.append("file", f, f.name);
      const r = await api.request("POST", "/records", { body: fd });
      upload = { upload_id: r.id, name: r.name };
      byValue.set(`upload:${r.id}`, r);
      recSel.append(h("option", { value: `upload:${r.id}` }, recordOption(r)[1]));
      recSel.value = `upload:${r.id}`;
    } catch (e) {
      if (e.status === 422) showFieldErrors(form, { file: Object.values(e.fieldErrors()).join("; ") || e.message });
      else toast(`Upload failed: ${e.message}`);
    }
  });

  // a small plot of the chosen record's (unscaled) acceleration
  const byValue = new Map(records.map((r) => [r.source === "builtin" ? r.name : `upload:${r.id}`, r]));
  let previewSeq = 0;
  function drawPreview(name, dtRec, accel) {
    previewDiv.hidden = false;
    const t = Array.from(accel, (_, i) => i * dtRec);
    const dec = decimateMinMax(t, Array.from(accel), 1500);
    let pga = 0;
    for (const v of accel) pga = Math.max(pga, Math.abs(v));
    plot(previewDiv, [{ type: "scatter", mode: "lines", x: dec.x, y: dec.y, name, line: { width: 1 }, hovertemplate: "%{y:.4f} g at %{x:.2f} s<extra></extra>" }],
      layout(`${name}: PGA ${fmt(pga)} g, ${fmt(dtRec * (accel.length - 1))} s, dt ${dtRec} s`, "time [s]", "acc. [g] (unscaled)",
        { margin: { l: 56, r: 12, t: 30, b: 40 }, showlegend: false }));
  }
  const previewRecord = async () => {
    const r = byValue.get(recSel.value);
    if (!r) return;
    const seq = ++previewSeq;
    try {
      const data = await api.get(`/records/${r.id}/data`);
      if (seq === previewSeq) drawPreview(r.name, data.dt, data.accel_g);
    } catch (e) {
      if (seq === previewSeq) toast(`Record preview failed: ${e.message}`);
    }
  };
  recSel.addEventListener("change", previewRecord);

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
      // back on a simulated rig: the mode the user chose, else the default (fast)
      mode.input.disabled = false;
      mode.input.value = modeChosen || d.mode;
      return;
    }
    mode.input.value = "realtime";
    mode.input.disabled = true;
    envelope.append(h("p", { class: "muted", id: "envelope-checking" }, "Hardware rig: checking the pre-run envelope…"));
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
  };

  let modeChosen = null;   // a mode the user picked (a hardware rig forces real time meanwhile)
  mode.input.addEventListener("change", () => { modeChosen = mode.input.value; });
  // an edited field drops its red error at once (the next check or queueing says if it still is)
  form.addEventListener("input", (ev) => clearFieldError(ev.target));
  form.addEventListener("change", (ev) => clearFieldError(ev.target));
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

  // spec parts the form has no field for, kept unchanged from the run "Edit and queue" started from
  let carry = {};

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
    for (const [k, f, lk] of limitFields) if (f.input.value.trim() !== "") limits[k] = limitSI(lk, f.input.value);
    if (Object.keys(limits).length) s.limits = limits;
    if (carry.realism) s.realism = carry.realism;
    if (carry.controller_tf && !s.design_id && s.controller.endsWith("qft")) s.controller_tf = carry.controller_tf;
    return s;
  }

  /** "Edit and queue": the form filled in with run ``id``'s stored spec (#/schedule?from=ID). */
  async function fillFromRun(id) {
    let run;
    try {
      run = await api.get(`/runs/${id}`);
    } catch (e) {
      toast(`Could not load run #${id}: ${e.message}`);
      return;
    }
    const sp = run.spec || {};
    const set = (inp, v) => { if (v !== undefined && v !== null) inp.value = String(v); };
    if (typeof sp.record === "string" && [...recSel.options].some((o) => o.value === sp.record)) recSel.value = sp.record;
    set(scale.input, sp.scale);
    set(ctrl.input, sp.controller);
    set(design.input, sp.design_id ?? "");
    set(sc.input, sp.law?.sc);
    set(sign.input, sp.law?.feedback_sign);
    if (sp.law && sp.law.coupling !== undefined) coupling.checked = !!sp.law.coupling;
    if ([...rig.input.options].some((o) => o.value === run.rig)) rig.input.value = run.rig;
    set(mode.input, run.mode);
    modeChosen = run.mode;
    set(dt.input, sp.dt);
    set(dur.input, sp.duration ?? "");
    for (const [k, f, lk] of limitFields) f.input.value = sp.limits && sp.limits[k] != null ? String(limitShown(lk, sp.limits[k])) : "";
    name.input.value = `edit of #${run.id}${run.experiment_name ? ` (${run.experiment_name})` : ""}`.slice(0, 200);
    carry = { realism: sp.realism, controller_tf: sp.design_id ? null : sp.controller_tf };
    showRigLimits();
    updateEnvelope();
    const realismSet = sp.realism && Object.values(sp.realism).some((v) => v);   // defaults are 0/null
    const kept = [realismSet ? "measurement realism" : "", carry.controller_tf ? "custom controller" : ""].filter(Boolean);
    form.prepend(h("div", { class: "banner info", id: "filled-from" }, `Filled in from run #${run.id}`,
      run.experiment_name ? ` (${run.experiment_name})` : "", ". Change what you need and queue it.",
      kept.length ? ` Kept unchanged from the run: ${kept.join(", ")}.` : ""));
  }

  /** What "Queue experiment" posts (and the envelope check checks): the spec, batch, name, priority. */
  function queueBody() {
    const body = { ...spec(), name: name.input.value.trim(), priority: Number(prio.input.value || 0) };
    const br = [...form.querySelectorAll("input[name=batch-record]:checked")].map((c) => c.value);
    const bc = [...form.querySelectorAll("input[name=batch-controller]:checked")].map((c) => c.value);
    if (br.length || bc.length) body.batch = { records: br, controllers: bc };
    return body;
  }

  /** "4 paced runs, 160 s, virtual rig": what queueing ``body`` starts (durations are the record's, cut by the spec's). */
  function queueSummary(body) {
    const recs = body.batch?.records?.length ? body.batch.records : [recSel.value];
    const nc = body.batch?.controllers?.length || 1;
    let seconds = 0;
    let known = true;
    for (const name of recs) {
      const r = byValue.get(name);
      const whole = r ? r.duration : null;
      const one = body.duration != null ? (whole != null ? Math.min(body.duration, whole) : body.duration) : whole;
      if (one == null) known = false;
      else seconds += one * nc;
    }
    const n = recs.length * nc;
    const paced = body.mode === "realtime";
    const time = !known ? "duration unknown" : paced ? fmtDuration(seconds) : `${fmtDuration(seconds)} of record, not paced`;
    return `${n} ${paced ? "paced" : "fast"} run${n === 1 ? "" : "s"}, ${time}, ${body.rig} rig`;
  }

  let confirmed = null;   // the body the user confirmed (queued on the next submit)
  const hideConfirm = () => {
    confirmed = null;
    confirmBox.hidden = true;
    confirmBox.replaceChildren();
    submit.hidden = false;
  };
  form.addEventListener("input", () => { if (confirmed) hideConfirm(); });
  form.addEventListener("change", (ev) => { if (confirmed && ev.target !== watch) hideConfirm(); });

  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    general.textContent = "";
    result.replaceChildren();
    showFieldErrors(form, {});
    const body = queueBody();
    if (!confirmed || JSON.stringify(confirmed) !== JSON.stringify(body)) {
      // first press: say what will be queued; "Confirm and queue" (a submit) queues it
      confirmed = body;
      submit.hidden = true;
      confirmBox.hidden = false;
      confirmBox.replaceChildren(h("div", { class: "banner info" },
        h("span", { id: "queue-summary" }, `Queue ${queueSummary(body)}?`), " ",
        h("button", { type: "submit", class: "primary", id: "queue-confirm-btn" }, "Confirm and queue"), " ",
        h("button", { type: "button", id: "queue-back", onclick: hideConfirm }, "Back")));
      confirmBox.querySelector("#queue-confirm-btn").focus();
      return;
    }
    hideConfirm();
    submit.disabled = true;
    try {
      const exp = await api.post("/experiments", body);
      follow(exp.run_ids);   // a browser notice when each ends or trips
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
  if (pre.get("from")) await fillFromRun(Number(pre.get("from")));
  previewRecord();
}
