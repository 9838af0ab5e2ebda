// QFT designer: a Nichols chart to work on (M-circles labelled in dB, templates as lightly filled
// outlines with the nominal point, each bound in its frequency's colour with the forbidden side
// shaded, per-spec bounds toggleable, the combined bound emphasised, L0 with frequency marks and
// the design frequencies as draggable markers), a Bode companion plot of G with draggable pole /
// zero markers, a controller editor with undo/redo, axes locked while editing ("fit" rescales).
//
// Evaluation: a preset is evaluated once in full (templates, bounds: controller-independent);
// every edit redraws L0 here at once (the nominal plant P0(jω) is recovered from that result)
// and sends `parts: "analysis"` (the controller's analysis only) to POST /designs/evaluate — at
// once when nothing is in flight, otherwise the newest edit goes when the answer arrives, so
// typing is never blocked and no debounce delay adds to the verdict.

import * as api from "../api.js";
import { fmt, h, select, toast } from "../dom.js";
import { COLORS, CONFIG, layout, plot } from "../plots.js";
import { checkTF, elementsToTF, evalZPK, mCircles, nContours, rootsToElements, toNichols } from "../nichols.js";
import { MovingLayer } from "../movinglayer.js";
import { History, boundRegions, frequencyMarks, leadLag, mCircleLabel, nearestIndex, round } from "../qftchart.js";

export const title = "QFT designer";

const PRESETS = [
  ["paper-clipped", "paper-clipped (Eq 37, controller Eq 39)"],
  ["paper-model", "paper-model (Eq 48, controller Eq 50)"],
  ["vibration-clipped", "vibration-clipped (reduce the modes, clipped law)"],
  ["vibration-model", "vibration-model (reduce the modes, model-based law)"],
];
const CONTROLLER_OF = { "paper-clipped": "clipped-qft", "paper-model": "model-qft", "vibration-clipped": "clipped-qft", "vibration-model": "model-qft" };
const FREQ_COLORS = ["#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b"];
const M_LEVELS = [6, 3, 1, 0.5, 0, -3, -6, -12, -20];
// dense frequency grid for L0 and the validation plots (docs/qft.md: "grid", n in [10, 5000];
// the default 300 misses the plant's narrow resonances)
const GRID = { n: 1500 };
const DRAG_PX = 14; // a press this close to a marker drags it
const SYNC_IDLE_MS = 300; // edits paused this long: the Plotly traces catch up with the moving layer

let st = null;

const alpha = (hex, a) => `rgba(${parseInt(hex.slice(1, 3), 16)},${parseInt(hex.slice(3, 5), 16)},${parseInt(hex.slice(5, 7), 16)},${a})`;

export async function render(root, route, session) {
  st = {
    preset: route.query.get("preset") || "paper-clipped", full: null, result: null, gain: 1, elements: [], p0: null,
    seq: 0, inflight: false, pending: false, lastSent: 0, redraws: 0, loopRedraws: 0, view: null,
    history: new History(200), dyn: null, show: { combined: true }, latencies: [], loopMs: [], syncMs: [], editT0: new Map(), verdictSeq: 0,
    dynData: null, syncTimer: null,
  };
  const presetSel = select(PRESETS, st.preset);
  presetSel.id = "preset-select";
  presetSel.addEventListener("change", () => loadPreset(presetSel.value));
  const op = session.hasRole("operator");
  st.els = {
    nichols: h("div", { class: "plot tall", id: "nichols", role: "img", "aria-label": "Nichols chart" }),
    bode: h("div", { class: "plot", id: "bode-companion", role: "img", "aria-label": "controller Bode magnitude with draggable poles and zeros", style: "height: 240px" }),
    toggles: h("div", { id: "bound-toggles", class: "toolbar" }),
    validation: h("div", { class: "plot-grid", id: "validation" }),
    editor: h("div", { id: "controller-editor" }),
    verdict: h("div", { id: "verdict", "aria-live": "polite" }),
    failure: h("div", { id: "failure-explained" }),
    points: h("div", { id: "design-points" }),
    notes: h("div", { id: "design-notes" }),
    status: h("p", { class: "muted", id: "eval-status" }, "loading…"),
    saveName: h("input", { type: "text", id: "design-name", value: "my design" }),
    saved: h("div", { id: "saved", "aria-live": "polite" }),
  };
  const nicholsWrap = h("div", { class: "nichols-wrap", style: "position: relative" }, st.els.nichols);
  st.layer = new MovingLayer(st.els.nichols, nicholsWrap);
  st.els.undo = h("button", { type: "button", class: "small", id: "undo", disabled: true, title: "undo (Ctrl+Z)", onclick: undo }, "↶ undo");
  st.els.redo = h("button", { type: "button", class: "small", id: "redo", disabled: true, title: "redo (Ctrl+Y)", onclick: redo }, "↷ redo");
  const fitBtn = h("button", { type: "button", class: "small", id: "fit-view", title: "rescale the chart to the bounds, templates and L0", onclick: () => { fitView(); drawNichols(); } }, "fit");
  const autoBtn = h("button", { type: "button", id: "auto-shape", disabled: !op, onclick: autoShape }, "Automatic loop shaping");
  const saveBtn = h("button", { type: "button", class: "primary", id: "save-design", disabled: !op, onclick: save }, "Save design");
  const exportBtns = ["python", "matlab", "json"].map((f) => h("button", { type: "button", class: "small", id: `export-${f}`, onclick: () => exportController(f) },
    { python: "python-control", matlab: "MATLAB", json: "JSON" }[f]));
  root.append(h("h1", {}, "QFT designer"),
    h("div", { class: "designer" },
      h("div", {},
        h("section", { class: "card" }, h("div", { class: "field" }, h("label", { for: "preset-select" }, "Preset"), presetSel),
          h("h2", {}, "Controller G(s)"), h("p", { class: "muted" }, "G(s) = k · Π(s − zᵢ) / Π(s − pⱼ); roots in rad/s. Drag L0's diamond at a design frequency on the chart (up/down: gain, left/right: phase lag/lead) or a pole/zero in the Bode plot; edits redraw L0 at once, the bounds check follows."),
          h("div", { class: "toolbar" }, st.els.undo, st.els.redo), st.els.editor, h("div", { class: "toolbar" }, autoBtn), st.els.status),
        h("section", { class: "card" }, h("h2", {}, "Verdict"), st.els.verdict, st.els.failure, st.els.points, st.els.notes),
        h("section", { class: "card" }, h("h2", {}, "Save, export and use"),
          h("div", { class: "field" }, h("label", { for: "design-name" }, "Design name"), st.els.saveName), saveBtn,
          h("div", { class: "toolbar" }, h("span", { class: "muted" }, "export: "), ...exportBtns), st.els.saved,
          op ? null : h("p", { class: "warn" }, "Evaluating and saving designs needs the operator role."))),
      h("div", {}, h("section", { class: "card" }, h("div", { class: "toolbar" }, fitBtn, h("span", { class: "muted" }, "axes stay put while you edit; bounds shown:"), st.els.toggles), nicholsWrap),
        h("section", { class: "card" }, h("h2", {}, "Controller |G(jω)| — drag a pole (×) or zero (○) along frequency"), st.els.bode),
        h("section", { class: "card" }, h("h2", {}, "Closed-loop validation (worst case over the template vs spec)"), st.els.validation))));
  st.onKey = (e) => {
    if (!(e.ctrlKey || e.metaKey) || e.target.tagName === "INPUT") return;
    if (e.key === "z" && !e.shiftKey) { e.preventDefault(); undo(); } else if (e.key === "y" || (e.key === "z" && e.shiftKey)) { e.preventDefault(); redo(); }
  };
  document.addEventListener("keydown", st.onKey);
  installDrag(st.els.nichols, nicholsGrab);
  installDrag(st.els.bode, bodeGrab);
  window.__qftlab.designer = {
    get redraws() { return st ? st.redraws : 0; },
    get loopRedraws() { return st ? st.loopRedraws : 0; },
    /** L0 as drawn now (the moving layer while edits go on, else the Plotly trace: the same) */
    loopTrace: () => (st && st.dynData && st.els.nichols.data ? { x: Array.from(st.dynData.L0.x), y: Array.from(st.dynData.L0.y) } : null),
    get synced() { return st ? !st.layer.active : false; },
    get result() { return st ? st.result : null; },
    get controller() { return st ? { gain: st.gain, elements: JSON.parse(JSON.stringify(st.elements)) } : null; },
    get view() { return st ? st.view : null; },
    get verdictSeq() { return st ? st.verdictSeq : 0; },
    get seq() { return st ? st.seq : 0; },
    /** [edit → verdict drawn] ms, [edit → L0 redrawn] ms, for benchmarks/bench_frontend.py */
    timings: () => (st ? { verdict: st.latencies.slice(), loop: st.loopMs.slice(), sync: st.syncMs.slice() } : null),
    resetTimings: () => { if (st) { st.latencies = []; st.loopMs = []; st.syncMs = []; } },
    /** pixel position (page coordinates) of a data point on the Nichols or Bode chart */
    pixelOf: (which, x, y) => pixelOf(which === "bode" ? st.els.bode : st.els.nichols, x, y),
    setGain: (g) => { commit(); st.gain = g; drawEditor(); edited(); },
  };
  await loadPreset(st.preset);
}

// ---- evaluation ----
async function loadPreset(name) {
  st.preset = name;
  st.els.status.textContent = `evaluating preset ${name}…`;
  const mine = ++st.seq;
  try {
    const res = await evaluateFull({ description: { preset: name, grid: GRID } });
    if (!st || mine !== st.seq) return;
    st.full = res;
    st.history = new History(200);
    st.view = null;
    setController(res.controller);
    accept(res, true);
  } catch (e) {
    if (st && mine === st.seq) st.els.status.textContent = `evaluation failed: ${e.message}`;
  }
}

function setController(c) {
  st.gain = c ? c.gain : 0;
  st.elements = c ? [...rootsToElements(c.zeros, "zero"), ...rootsToElements(c.poles, "pole")] : [];
  drawEditor();
}

function currentTF() {
  return elementsToTF(st.gain, st.elements);
}

function description(tf) {
  return { preset: st.preset, controller: tf, grid: GRID };
}

/** Send the newest edit now if nothing is in flight; else it goes when the answer arrives. */
function scheduleEvaluate() {
  let tf;
  try {
    tf = designController();
  } catch (e) {
    st.els.status.textContent = e.message;
    return;
  }
  st.els.status.textContent = "re-checking…";
  if (st.inflight) {
    st.pending = true;
    return;
  }
  sendEdit(tf);
}

async function sendEdit(tf) {
  const mine = ++st.seq;
  st.inflight = true;
  st.pending = false;
  let res = null;
  try {
    res = await api.post("/designs/evaluate", { description: description(tf), parts: "analysis" });
  } catch (e) {
    if (st && mine === st.seq) st.els.status.textContent = `evaluation failed: ${e.message}`;
  }
  if (!st) return;
  st.inflight = false;
  if (st.pending) {
    scheduleEvaluate(); // the user edited again meanwhile: check the newest controller
  } else if (res && mine === st.seq) {
    const merged = { ...st.full, ...res };
    accept(merged, false);
    const t0 = st.editT0.get(st.lastEdit);
    requestAnimationFrame(() => {
      if (!st) return;
      st.verdictSeq = mine;
      if (t0 !== undefined) st.latencies.push(performance.now() - t0);
      st.editT0.clear();
      // what the user does not wait for, after the verdict is on screen
      setTimeout(() => { if (st && st.result === merged) { drawBode(); drawValidation(merged); } }, 0);
    });
  }
}

/** The nominal plant P0(jω) on the loop grid, recovered from a full result's L0 and controller. */
function plantOf(res) {
  const c = res.p0Controller || res.controller;
  if (!c || !c.gain || !res.loop) return null;
  const w = res.loop.f_hz.map((f) => 2 * Math.PI * f);
  const g = toNichols(...Object.values(evalZPK(c.gain, c.zeros, c.poles, w)));
  return { w, f: res.loop.f_hz, phase: res.loop.phase_deg.map((p, i) => p - g.phase[i]), mag: res.loop.mag_db.map((m, i) => m - g.mag[i]) };
}

/** A full result, with the loop of a unit controller when the design is G = 0 (no L0 to recover P0 from). */
async function evaluateFull(body) {
  const res = await api.post("/designs/evaluate", body);
  if (!plantOf(res)) {
    const unit = await api.post("/designs/evaluate", { description: { ...body.description, controller: { gain: 1, zeros: [], poles: [] } } });
    res.loop = unit.loop;
    res.p0Controller = unit.controller;
  }
  return res;
}

/** Take a server result (full: also templates and bounds, so the whole chart is redrawn). */
function accept(res, full) {
  st.result = res;
  if (full) st.p0 = plantOf(res);
  const t = res.template || {};
  st.els.status.textContent = `evaluated: ${res.n_template_points} template points per frequency (${t.method || "grid"}${t.converged === false ? ", NOT converged" : ""}), ${res.phase_grid_deg.length} phases`;
  if (full) {
    drawToggles();
    drawNichols();
  } else {
    drawDesignMarkers();
  }
  drawVerdict(res);
  if (full) {
    drawBode();
    // the validation plots are not what the user waits for: after the verdict is on screen
    setTimeout(() => { if (st && st.result === res) drawValidation(res); }, 0);
  } // an edit's answer: sendEdit draws these after the verdict's frame
}

// ---- edits, undo/redo ----
function snapshot() {
  return { gain: st.gain, elements: st.elements };
}

/** Record the state before an edit (undo goes back to it). */
function commit() {
  st.history.push(snapshot());
  updateUndo();
}

function updateUndo() {
  st.els.undo.disabled = !st.history.canUndo;
  st.els.redo.disabled = !st.history.canRedo;
}

function restore(s) {
  if (!s) return;
  st.gain = s.gain;
  st.elements = s.elements;
  drawEditor();
  edited();
  updateUndo();
}

function undo() { restore(st.history.undo(snapshot())); }
function redo() { restore(st.history.redo(snapshot())); }

function edited() {
  const t0 = performance.now();
  st.lastEdit = (st.lastEdit || 0) + 1;
  st.editT0.set(st.lastEdit, t0);
  scheduleEvaluate(); // the request first: it travels while L0 is drawn
  drawLoop();
  st.loopMs.push(performance.now() - t0);
}

// ---- editor ----
function numberInput(value, label, onInput, attrs = {}) {
  const inp = h("input", { type: "number", step: "any", value: String(round(value, 5)), "aria-label": label, ...attrs });
  inp.addEventListener("focus", () => commit());
  inp.addEventListener("input", () => {
    const v = Number(inp.value);
    if (inp.value.trim() !== "" && Number.isFinite(v)) onInput(v);
  });
  return inp;
}

function logSlider(value, label, onInput, lo = -2, hi = 4) {
  const s = h("input", { type: "range", min: String(lo), max: String(hi), step: "0.01", value: String(Math.log10(Math.max(1e-6, Math.abs(value)))), "aria-label": label });
  s.addEventListener("pointerdown", () => commit());
  s.addEventListener("keydown", () => commit());
  s.addEventListener("input", () => onInput(10 ** Number(s.value)));
  return s;
}

function drawEditor() {
  const rows = [];
  const gainIn = numberInput(st.gain, "controller gain k", (v) => { st.gain = v; gainSl.value = Math.log10(Math.abs(v) || 1e-6); edited(); }, { id: "gain-input" });
  const gl = Math.log10(Math.abs(st.gain) || 1);
  const gainSl = logSlider(st.gain, "controller gain (drag, log scale)", (v) => { st.gain = Math.sign(st.gain || 1) * v; gainIn.value = String(round(st.gain, 5)); edited(); }, Math.floor(gl - 3), Math.ceil(gl + 3));
  rows.push(h("div", { class: "el-row" }, h("strong", {}, "gain k"), h("div", {}, gainIn, gainSl), h("span", {})));
  st.elements.forEach((el, i) => {
    const remove = h("button", { type: "button", class: "small", "aria-label": `remove ${el.kind} ${i + 1}`, onclick: () => { commit(); st.elements.splice(i, 1); drawEditor(); edited(); } }, "✕");
    const tag = `${el.kind} ${i + 1}`;
    if (el.type === "real") {
      const inp = numberInput(el.value, `${tag}: real root [rad/s]`, (v) => { el.value = v; sl.value = Math.log10(Math.max(1e-6, Math.abs(v))); edited(); }, { class: `root-input ${el.kind}-input`, dataset: { index: i } });
      const sl = logSlider(el.value, `${tag}: drag |root| (log scale)`, (v) => { el.value = (el.value > 0 ? 1 : -1) * v; inp.value = String(round(el.value, 5)); edited(); });
      rows.push(h("div", { class: "el-row", dataset: { kind: el.kind } }, h("span", {}, `${el.kind}`, h("small", { class: "help" }, "real")), h("div", {}, inp, sl), remove));
    } else {
      const wn = numberInput(el.wn, `${tag}: natural frequency ωn [rad/s]`, (v) => { el.wn = v; edited(); }, { class: `${el.kind}-wn` });
      const ze = numberInput(el.zeta, `${tag}: damping ratio ζ`, (v) => { el.zeta = v; edited(); }, { class: `${el.kind}-zeta` });
      const sl = logSlider(el.wn, `${tag}: drag ωn (log scale)`, (v) => { el.wn = v; wn.value = String(round(v, 5)); edited(); });
      rows.push(h("div", { class: "el-row", dataset: { kind: el.kind } }, h("span", {}, `${el.kind}`, h("small", { class: "help" }, "complex pair")),
        h("div", {}, h("div", { class: "pair" }, h("label", {}, "ωn ", wn), h("label", {}, "ζ ", ze)), sl), remove));
    }
  });
  const add = (kind, type) => () => {
    commit();
    st.elements.push(type === "real" ? { kind, type, value: -10 } : { kind, type, wn: 10, zeta: 0.5 });
    if (st.gain === 0) st.gain = 1;
    drawEditor();
    edited();
  };
  st.els.editor.replaceChildren(...rows, h("div", { class: "toolbar" },
    h("button", { type: "button", class: "small", onclick: add("pole", "real") }, "+ real pole"),
    h("button", { type: "button", class: "small", onclick: add("zero", "real") }, "+ real zero"),
    h("button", { type: "button", class: "small", onclick: add("pole", "pair") }, "+ complex poles"),
    h("button", { type: "button", class: "small", onclick: add("zero", "pair") }, "+ complex zeros")));
  updateUndo();
}

// ---- Nichols chart ----
let gridCache = null;
function gridTraces() {
  if (gridCache) return gridCache;
  const t = [];
  const lo = -540;
  const opts = { lo, magMin: -80, magMax: 80 };
  // two phase windows so the grid covers (−540°, 180°]: loops often wrap past −360°
  for (const shift of [0, 360]) {
    for (const c of mCircles(M_LEVELS, opts)) {
      t.push({ type: "scatter", mode: "lines", x: c.x.map((x) => (x === null ? null : x + shift)), y: c.y, line: { color: c.level === 0 ? "#aab6c3" : "#c9d2dc", width: 0.8 }, hoverinfo: "skip", showlegend: false, legendgroup: "grid" });
    }
    for (const c of nContours([-5, -20, -60, -120, -180, -240, -300, -340], opts)) {
      t.push({ type: "scatter", mode: "lines", x: c.x.map((x) => (x === null ? null : x + shift)), y: c.y, line: { color: "#e6ddd0", width: 0.6, dash: "dot" }, hoverinfo: "skip", showlegend: false, legendgroup: "grid" });
    }
  }
  t[0].showlegend = true;
  t[0].name = "M-circles (|T| in dB)";
  const labels = [];
  // every other level labelled (the −3/−6 dB labels would sit on the 0 dB one)
  for (const c of [-180, -540, 180]) for (const lev of [6, 3, 1, 0.5, 0, -6, -12, -20]) labels.push(mCircleLabel(lev, c));
  t.push({ type: "scatter", mode: "text", x: labels.map((l) => l.x + 4), y: labels.map((l) => l.y), text: labels.map((l) => l.text), textposition: "middle right",
    textfont: { size: 10, color: "#6b7a8a" }, hoverinfo: "skip", showlegend: false, meta: "M-labels" });
  gridCache = t;
  return t;
}

function regionTraces(bound, phases, col, name, emphasised, visible, meta) {
  // the phase grid is one 360° window: drawn again either side (loops often wrap past −360°)
  const r = { x: [], y: [], edges: { x: [], y: [] } };
  for (const shift of [-360, 0, 360]) {
    const one = boundRegions(bound, phases.map((p) => p + shift));
    r.x.push(...one.x);
    r.y.push(...one.y);
    r.edges.x.push(...one.edges.x);
    r.edges.y.push(...one.edges.y);
  }
  return [
    { type: "scatter", mode: "lines", x: r.x, y: r.y, fill: "toself", fillcolor: alpha(col, emphasised ? 0.09 : 0.05), line: { width: 0 }, hoverinfo: "skip",
      name: `${name} forbidden`, legendgroup: name, showlegend: false, visible, meta: `${meta}:forbidden` },
    { type: "scatter", mode: "lines", x: r.edges.x, y: r.edges.y, name, legendgroup: name, showlegend: emphasised, visible, meta: `${meta}:edge`,
      line: { color: col, width: emphasised ? 3 : 1.2, dash: emphasised ? "solid" : "dash" }, hovertemplate: `%{x:.0f}°, %{y:.1f} dB<extra>${name}</extra>` },
  ];
}

function specNames() {
  return st.full ? st.full.specs.map((s) => s.name) : [];
}

function drawToggles() {
  const box = (key, label) => {
    const c = h("input", { type: "checkbox", id: `show-${slug(key)}`, dataset: { bound: key } });
    c.checked = Boolean(st.show[key]);
    c.addEventListener("change", () => {
      st.show[key] = c.checked;
      syncChart(); // a restyle redraws every trace anyway: the moving ones from their newest state
      const gd = st.els.nichols;
      const idx = [];
      gd.data.forEach((t, i) => { if (t.meta && t.meta.split(":")[0].endsWith(`|${key}`)) idx.push(i); });
      Plotly.restyle(gd, { visible: c.checked }, idx);
    });
    return h("label", { class: "small" }, c, ` ${label}`);
  };
  st.els.toggles.replaceChildren(box("combined", "combined"), ...specNames().map((n) => box(n, n)));
}

const slug = (s) => s.toLowerCase().replace(/[^a-z0-9]+/g, "-");

/** L0 on the loop grid from the local controller and the recovered nominal plant. */
function localLoop() {
  const tf = currentTF();
  if (!st.p0 || !Number.isFinite(tf.gain) || tf.gain === 0) return null;
  const g = toNichols(...Object.values(evalZPK(tf.gain, tf.zeros, tf.poles, st.p0.w)));
  let phase = st.p0.phase.map((p, i) => p + g.phase[i]);
  const mag = st.p0.mag.map((m, i) => m + g.mag[i]);
  // place the curve so the first design frequency lies in (-360, 0]
  const k0 = nearestIndex(st.p0.f, st.full.frequencies_hz[0]);
  const shift = -360 * Math.ceil(phase[k0] / 360);
  phase = phase.map((p) => p + shift);
  return { phase, mag, tf, shift };
}

/** The controller-dependent traces: templates placed at L0, L0, its marks, design markers. */
function dynamicTraces(L) {
  const res = st.full;
  const out = { templates: [], L0: null, marks: null, design: null };
  const f = st.p0 ? st.p0.f : [];
  const tx = [];
  const ty = [];
  const design = { x: [], y: [], text: [], color: [], line: [], f: [] };
  res.templates.forEach((tp, i) => {
    const col = FREQ_COLORS[i % FREQ_COLORS.length];
    if (!L) {
      out.templates.push({ x: [], y: [] }, { x: [], y: [] });
      return;
    }
    const w = 2 * Math.PI * tp.f_hz;
    const g = toNichols(...Object.values(evalZPK(L.tf.gain, L.tf.zeros, L.tf.poles, [w])));
    const [ph0, m0] = tp.nominal;
    const k = nearestIndex(f, tp.f_hz);
    let gp = g.phase[0];
    gp += 360 * Math.round((L.phase[k] - (ph0 + gp + L.shift)) / 360); // continuous with the curve
    const xs = [];
    const ys = [];
    const outlines = tp.outlines && tp.outlines.length ? tp.outlines : [{ phase_deg: tp.phase_deg, mag_db: tp.mag_db }];
    for (const o of outlines) {
      o.phase_deg.forEach((p, j) => { xs.push(p + gp + L.shift); ys.push(o.mag_db[j] + g.mag[0]); });
      xs.push(o.phase_deg[0] + gp + L.shift, null);
      ys.push(o.mag_db[0] + g.mag[0], null);
    }
    out.templates.push({ x: xs, y: ys }, { x: [ph0 + gp + L.shift], y: [m0 + g.mag[0]] });
    tx.push(ph0 + gp + L.shift);
    ty.push(m0 + g.mag[0]);
    const pt = (st.result.design_points || [])[i];
    design.x.push(ph0 + gp + L.shift);
    design.y.push(m0 + g.mag[0]);
    design.text.push(`${fmt(tp.f_hz)} Hz`);
    design.color.push(col);
    design.line.push(pt && !pt.in_bounds ? "#b3261e" : "#000");
    design.f.push(tp.f_hz);
  });
  if (L) {
    out.L0 = { x: L.phase, y: L.mag };
    const lo = Math.min(...res.frequencies_hz) / 20;
    const hi = Math.max(...res.frequencies_hz) * 20;
    const marks = frequencyMarks(Math.max(lo, f[0]), Math.min(hi, f[f.length - 1]));
    const ks = marks.map((m) => nearestIndex(f, m));
    out.marks = { x: ks.map((k) => L.phase[k]), y: ks.map((k) => L.mag[k]), text: marks.map((m) => `${m} Hz`) };
  } else {
    out.L0 = { x: [], y: [] };
    out.marks = { x: [], y: [], text: [] };
  }
  out.design = design;
  return out;
}

function drawNichols() {
  const res = st.full;
  if (!res) return;
  const traces = [...gridTraces()];
  const phases = res.phase_grid_deg;
  res.bounds.forEach((b, i) => {
    const col = FREQ_COLORS[i % FREQ_COLORS.length];
    traces.push(...regionTraces(b.combined, phases, col, `combined bound ${fmt(b.f_hz)} Hz`, true, Boolean(st.show.combined), `${i}|combined`));
    for (const [spec, sb] of Object.entries(b.specs)) {
      traces.push(...regionTraces(sb, phases, col, `${spec} @ ${fmt(b.f_hz)} Hz`, false, Boolean(st.show[spec]), `${i}|${spec}`));
    }
  });
  const L = localLoop();
  const d = dynamicTraces(L);
  const dyn = { templates: [] };
  res.templates.forEach((tp, i) => {
    const col = FREQ_COLORS[i % FREQ_COLORS.length];
    dyn.templates.push(traces.length);
    traces.push({ type: "scatter", mode: "lines", ...d.templates[2 * i], fill: "toself", fillcolor: alpha(col, 0.12), line: { color: col, width: 1 },
      name: `template ${fmt(tp.f_hz)} Hz`, meta: `template:${i}`, hovertemplate: `%{x:.1f}°, %{y:.2f} dB<extra>template ${fmt(tp.f_hz)} Hz</extra>` });
    dyn.templates.push(traces.length);
    traces.push({ type: "scatter", mode: "markers", ...d.templates[2 * i + 1], marker: { size: 7, color: "#fff", line: { color: col, width: 2 }, symbol: "circle" },
      name: `nominal plant ${fmt(tp.f_hz)} Hz`, showlegend: false, meta: `nominal:${i}`, hoverinfo: "skip" });
  });
  dyn.L0 = traces.length;
  traces.push({ type: "scatter", mode: "lines", ...d.L0, name: "L0(jω) nominal loop", meta: "L0", line: { color: "#111", width: 2.2 },
    customdata: st.p0 ? st.p0.f : [], hovertemplate: "%{customdata:.3g} Hz: %{x:.1f}°, %{y:.2f} dB<extra>L0</extra>" });
  dyn.marks = traces.length;
  traces.push({ type: "scatter", mode: "markers+text", ...d.marks, textposition: "bottom left", textfont: { size: 10, color: "#333" },
    marker: { size: 5, color: "#111" }, name: "L0 frequency marks", showlegend: false, meta: "L0-marks", hoverinfo: "text" });
  dyn.design = traces.length;
  traces.push(designTrace(d.design));
  st.dyn = dyn;
  st.dynData = d;
  clearTimeout(st.syncTimer);
  if (!st.view) fitView(d);
  const lay = layout(`Nichols chart — ${res.name}`, "open-loop phase [deg]", "open-loop magnitude [dB]", {
    xaxis: { title: { text: "open-loop phase [deg]" }, range: st.view.x.slice(), autorange: false, dtick: 45, zeroline: false, hoverformat: ".1f", automargin: true },
    yaxis: { title: { text: "open-loop magnitude [dB]" }, range: st.view.y.slice(), autorange: false, zeroline: false, hoverformat: ".1f", automargin: true },
    // the shared bottom legend (container-relative, pushes the margin): y -0.16 of the plot area
    // landed on the x-axis title on a phone, where the legend wraps to several lines
    margin: { l: 64, r: 10, t: 34, b: 62 }, hovermode: "closest", dragmode: "pan",
  });
  Plotly.react(st.els.nichols, traces, lay, CONFIG);
  // the moving layer's first draws cost 10-40 ms (the canvas sized, its font, the functions not yet
  // optimised by the JS engine): spent here, not on the first edit; cleared before any paint
  for (let k = 0; k < 3; k++) st.layer.draw(layerOf(dynamicTraces(L)));
  st.layer.clear();
  if (!st.els.nichols.__relayoutHooked) {
    st.els.nichols.__relayoutHooked = true;
    st.els.nichols.on("plotly_relayout", (ev) => {
      // the user's pan/zoom is the new locked view
      if (!st || !st.view) return;
      if (ev["xaxis.range[0]"] !== undefined) st.view.x = [ev["xaxis.range[0]"], ev["xaxis.range[1]"]];
      if (ev["yaxis.range[0]"] !== undefined) st.view.y = [ev["yaxis.range[0]"], ev["yaxis.range[1]"]];
      if (st.layer.active) st.layer.draw(layerOf(st.dynData)); // panned mid-edit: the canvas follows
    });
  }
  st.redraws++;
}

function designTrace(d) {
  return { type: "scatter", mode: "markers+text", x: d.x, y: d.y, text: d.text, textposition: "top right", customdata: d.f,
    name: "L0 at the design frequencies (drag)", meta: "design", marker: { size: 13, color: d.color, symbol: "diamond", line: { color: d.line, width: 2 } },
    hovertemplate: "L0 at %{customdata:.3g} Hz: %{x:.1f}°, %{y:.1f} dB — drag: up/down gain, left/right lead/lag<extra></extra>" };
}

const dynIndices = () => [...st.dyn.templates, st.dyn.L0, st.dyn.marks, st.dyn.design];

/** The moving layer's drawing of dynamic traces `d` (movinglayer.js). */
function layerOf(d) {
  const tpl = [];
  const nominals = [];
  st.full.templates.forEach((tp, i) => {
    const col = FREQ_COLORS[i % FREQ_COLORS.length];
    tpl.push({ ...d.templates[2 * i], color: col, fill: alpha(col, 0.12) });
    const n = d.templates[2 * i + 1];
    if (n.x.length) nominals.push({ x: n.x[0], y: n.y[0], color: col });
  });
  return { templates: tpl, nominals, L0: d.L0, marks: d.marks, design: d.design };
}

/** Redraw what the controller moves (L0, marks, templates, design markers) on the moving layer
 * at once; the Plotly traces catch up when the edits pause (syncChart). */
function drawLoop() {
  if (!st.full || !st.dyn) return;
  st.dynData = dynamicTraces(localLoop());
  if (!st.layer.active) st.layer.hideTraces(dynIndices());
  if (!st.layer.draw(layerOf(st.dynData))) {
    syncChart(true); // no layout to draw on yet: the Plotly way
    return;
  }
  st.loopRedraws++;
  clearTimeout(st.syncTimer);
  st.syncTimer = setTimeout(syncChart, SYNC_IDLE_MS);
}

/** The Plotly traces take the moving layer's state (one restyle: every trace is redrawn). */
function syncChart(force = false) {
  if (!st) return;
  clearTimeout(st.syncTimer);
  if (!(st.layer.active || force) || !st.dynData) return;
  const t0 = performance.now();
  const d = st.dynData;
  const parts = [...d.templates, d.L0, d.marks, d.design];
  Plotly.restyle(st.els.nichols, { x: parts.map((p) => p.x), y: parts.map((p) => p.y) }, dynIndices());
  Plotly.restyle(st.els.nichols, { "marker.line.color": [d.design.line] }, [st.dyn.design]);
  st.layer.clear();
  st.syncMs.push(performance.now() - t0);
}

/** The design markers' verdict colours (red: outside the bounds) from the newest result. */
function drawDesignMarkers() {
  if (!st.dyn || !st.dynData) return;
  const pts = st.result.design_points || [];
  st.dynData.design.line = st.dynData.design.line.map((_, i) => (pts[i] && !pts[i].in_bounds ? "#b3261e" : "#000"));
  if (st.layer.active) st.layer.draw(layerOf(st.dynData));
  else Plotly.restyle(st.els.nichols, { "marker.line.color": [st.dynData.design.line] }, [st.dyn.design]);
}

/** The locked view: bounds' finite edges near the loop, the templates and L0 over the design band. */
function fitView(d = dynamicTraces(localLoop())) {
  const xs = [];
  const ys = [];
  for (const t of d.templates) t.x.forEach((x, i) => { if (x !== null) { xs.push(x); ys.push(t.y[i]); } });
  const f = st.p0 ? st.p0.f : [];
  const lo = Math.min(...st.full.frequencies_hz) / 5;
  const hi = Math.max(...st.full.frequencies_hz) * 5;
  d.L0.x.forEach((x, i) => { if (f[i] >= lo && f[i] <= hi) { xs.push(x); ys.push(d.L0.y[i]); } });
  for (const b of st.full.bounds) {
    for (const col of b.combined) for (const [a, z] of col) for (const v of [a, z]) if (v !== null && Math.abs(v) < 100) ys.push(v);
  }
  const rangeOf = (v, base, step, pad) => {
    if (!v.length) return base;
    return [Math.floor((Math.min(base[0], Math.min(...v) - pad)) / step) * step, Math.ceil((Math.max(base[1], Math.max(...v) + pad)) / step) * step];
  };
  st.view = { x: rangeOf(xs, [-360, 0], 45, 10), y: rangeOf(ys, [-40, 40], 10, 6) };
  if (st.els.nichols.data) Plotly.relayout(st.els.nichols, { "xaxis.range": st.view.x.slice(), "yaxis.range": st.view.y.slice() });
}

// ---- dragging on the charts ----
function pixelOf(gd, x, y) {
  const fl = gd._fullLayout;
  const r = gd.getBoundingClientRect();
  const xv = fl.xaxis.type === "log" ? Math.log10(x) : x;
  return { x: r.left + window.scrollX + fl.xaxis._offset + fl.xaxis.l2p(xv), y: r.top + window.scrollY + fl.yaxis._offset + fl.yaxis.l2p(y) };
}

function dataOf(gd, e) {
  const fl = gd._fullLayout;
  const r = gd.getBoundingClientRect();
  const xv = fl.xaxis.p2l(e.clientX - r.left - fl.xaxis._offset);
  return { x: fl.xaxis.type === "log" ? 10 ** xv : xv, y: fl.yaxis.p2l(e.clientY - r.top - fl.yaxis._offset), px: e.clientX, py: e.clientY };
}

/** Press near a draggable marker (grab returns a move handler) starts a drag instead of Plotly's pan. */
function installDrag(gd, grab) {
  const down = (e) => {
    if (!st || !gd._fullLayout || e.button !== 0) return;
    const onMove = grab(gd, e);
    if (!onMove) return;
    e.stopPropagation();
    e.preventDefault();
    const move = (ev) => { ev.preventDefault(); onMove(dataOf(gd, ev)); };
    const up = () => {
      window.removeEventListener("mousemove", move, true);
      window.removeEventListener("mouseup", up, true);
      if (st) {
        drawEditor();
        syncChart(); // the drag ended: the chart's own traces show where it stopped
      }
    };
    window.addEventListener("mousemove", move, true);
    window.addEventListener("mouseup", up, true);
  };
  gd.addEventListener("mousedown", down, true);
  gd.addEventListener("pointerdown", (e) => { if (grab(gd, e, true)) { e.stopPropagation(); } }, true);
}

function nearestMarker(gd, e, xs, ys) {
  let best = -1;
  let bd = DRAG_PX;
  xs.forEach((x, i) => {
    const p = pixelOf(gd, x, ys[i]);
    const dd = Math.hypot(p.x - window.scrollX - e.clientX, p.y - window.scrollY - e.clientY);
    if (dd < bd) { bd = dd; best = i; }
  });
  return best;
}

function nicholsGrab(gd, e, probe = false) {
  if (!st.dyn || !st.p0 || !st.dynData) return null;
  const tr = { ...st.dynData.design, customdata: st.dynData.design.f }; // as drawn now
  const i = nearestMarker(gd, e, tr.x, tr.y);
  if (i < 0) return null;
  if (probe) return true;
  commit();
  const f = tr.customdata[i];
  const w = 2 * Math.PI * f;
  const start = dataOf(gd, e);
  const gain0 = st.gain;
  const els0 = JSON.parse(JSON.stringify(st.elements));
  return (p) => {
    const dmag = p.y - start.y;
    const dph = p.x - start.x;
    let gain = gain0 * 10 ** (dmag / 20);
    let els = JSON.parse(JSON.stringify(els0));
    if (Math.abs(dph) >= 1) {
      const ll = leadLag(w, dph);
      gain *= ll.gainFactor;
      els = [...els, { kind: "zero", type: "real", value: ll.zero }, { kind: "pole", type: "real", value: ll.pole }];
    }
    st.gain = gain;
    st.elements = els;
    const gi = document.getElementById("gain-input");
    if (gi) gi.value = String(round(gain, 5));
    edited();
  };
}

// ---- Bode companion: |G(jω)| with the poles and zeros at their corner frequencies ----
function bodeData() {
  const tf = currentTF();
  const fz = st.full ? st.full.frequencies_hz : [1];
  const f = st.p0 ? st.p0.f : Array.from({ length: 400 }, (_, i) => 10 ** (-2 + (5 * i) / 399));
  const w = f.map((x) => 2 * Math.PI * x);
  const g = toNichols(...Object.values(evalZPK(tf.gain || 1e-300, tf.zeros, tf.poles, w)));
  const marks = st.elements.map((el, i) => {
    const wn = el.type === "real" ? Math.abs(el.value) : el.wn;
    const fr = Math.max(1e-4, wn / (2 * Math.PI));
    const k = nearestIndex(f, fr);
    return { i, f: fr, y: g.mag[k], kind: el.kind };
  });
  return { f, mag: Array.from(g.mag), marks, fz };
}

function drawBode() {
  if (!st.full) return;
  const b = bodeData();
  const traces = [
    { type: "scatter", mode: "lines", x: b.f, y: st.gain ? b.mag : [], name: "|G(jω)|", line: { color: COLORS[0], width: 2 }, hovertemplate: "%{x:.3g} Hz: %{y:.1f} dB<extra>|G|</extra>" },
    { type: "scatter", mode: "markers", x: b.marks.map((m) => m.f), y: b.marks.map((m) => m.y), customdata: b.marks.map((m) => m.i), meta: "pz",
      marker: { size: 12, symbol: b.marks.map((m) => (m.kind === "pole" ? "x-thin-open" : "circle-open")), line: { width: 2.5 }, color: b.marks.map((m) => (m.kind === "pole" ? "#b3261e" : "#1f77b4")) },
      name: "poles × / zeros ○ (drag)", hovertemplate: "%{x:.3g} Hz<extra>drag along frequency</extra>" },
  ];
  const shapes = b.fz.map((fz, i) => ({ type: "line", xref: "x", yref: "paper", x0: fz, x1: fz, y0: 0, y1: 1, line: { color: FREQ_COLORS[i % FREQ_COLORS.length], width: 1, dash: "dot" } }));
  Plotly.react(st.els.bode, traces, layout("", "frequency [Hz]", "|G| [dB]", {
    xaxis: { type: "log", title: { text: "frequency [Hz]" }, range: [-2.5, 3.5], autorange: false }, yaxis: { title: { text: "|G| [dB]" } },
    shapes, showlegend: false, margin: { l: 56, r: 10, t: 10, b: 40 }, dragmode: false, uirevision: "bode",
  }), CONFIG);
}

function bodeGrab(gd, e, probe = false) {
  const tr = gd.data && gd.data[1];
  if (!tr || !tr.x.length) return null;
  const i = nearestMarker(gd, e, tr.x, tr.y);
  if (i < 0) return null;
  if (probe) return true;
  commit();
  const el = st.elements[tr.customdata[i]];
  return (p) => {
    const wn = 2 * Math.PI * Math.max(1e-4, p.x);
    if (el.type === "real") el.value = (el.value > 0 ? 1 : -1) * wn;
    else el.wn = wn;
    edited();
    drawBode();
  };
}

// ---- verdict, failure explained ----
function drawVerdict(res) {
  const v = res.verdict || {};
  const flag = (ok, text) => h("li", { class: ok === false ? "verdict-fail" : ok ? "verdict-pass" : "muted" }, `${ok === false ? "✗" : ok ? "✓" : "–"} ${text}`);
  const c = res.controller;
  const zero = c && c.gain === 0;
  st.els.verdict.replaceChildren(...[
    h("p", { class: v.ok || (zero && res.open_loop && res.open_loop.meets_specs) ? "verdict-pass" : "verdict-fail", id: "verdict-line" },
      zero ? (res.open_loop && res.open_loop.meets_specs ? "G = 0: no feedback is needed to meet every spec." : "G = 0 does not meet the specs.")
        : v.ok ? "Design meets every check." : "Design does not meet every check."),
    zero ? null : h("ul", {}, flag(v.meets_bounds, "L0 inside the combined bounds at every design frequency"), flag(v.recheck_ok, "independent re-check"),
      flag(v.robustly_stable, "closed loop stable for every template plant"), flag(v.validation_ok, "closed-loop specs on the dense grid")),
    c && !zero ? h("p", { class: "muted" }, `high-frequency gain ${fmt(c.hf_gain_db)} dB`) : null,
  ].filter(Boolean)); // replaceChildren would print a null as the text "null"
  drawFailure(res);
  const pts = res.design_points || [];
  const specs = pts.length ? Object.keys(pts[0].per_spec) : [];
  st.els.points.replaceChildren(pts.length ? h("table", {}, h("thead", {}, h("tr", {}, h("th", {}, "f [Hz]"), h("th", { class: "num" }, "L0 phase [°]"), h("th", { class: "num" }, "L0 [dB]"),
    specs.map((s) => h("th", { class: "num" }, `${s} margin [dB]`)))),
  h("tbody", {}, pts.map((p) => h("tr", {}, h("td", {}, fmt(p.f_hz)), h("td", { class: "num" }, fmt(p.phase_deg, 4)), h("td", { class: "num" }, fmt(p.mag_db, 3)),
    specs.map((s) => h("td", { class: `num ${p.per_spec_ok[s] ? "ok" : "error"}` }, p.per_spec[s] === null ? "∞ (unconstrained)" : fmt(p.per_spec[s], 3))))))) : h("span", {}));
  const notes = res.notes || [];
  st.els.notes.replaceChildren(...(notes.length ? [h("details", {}, h("summary", {}, "notes on this preset"), h("ul", {}, notes.map((n) => h("li", { class: "muted" }, n))))] : []));
}

function drawFailure(res) {
  const v = res.verdict || {};
  const items = [];
  const rows = res.recheck || [];
  for (const p of res.design_points || []) {
    for (const [spec, ok] of Object.entries(p.per_spec_ok)) {
      if (ok) continue;
      const r = rows.find((x) => x.spec === spec && Math.abs(x.f_hz - p.f_hz) < 1e-9);
      const plant = r && r.worst_params ? Object.entries(r.worst_params).map(([k, x]) => `${k} = ${fmt(x, 4)}`).join(", ") : null;
      items.push(h("li", { dataset: { spec, f: String(p.f_hz) } }, h("strong", {}, `${spec} at ${fmt(p.f_hz)} Hz`),
        `: L0 is ${fmt(-p.per_spec[spec], 3)} dB inside the forbidden side`, plant ? ` (worst template plant: ${plant})` : ""));
    }
  }
  const stab = res.stability || {};
  if (stab.nominal === false || stab.robust === false) {
    const poles = (stab.nominal_poles || []).filter(([re]) => re >= -1e-9);
    items.push(h("li", { id: "unstable-explained" }, h("strong", {}, "unstable: "),
      res.unstable_explanation || `closed loop unstable for ${stab.n_unstable_plants} of ${stab.n_plants_checked} template plants`,
      poles.length ? ` Nominal closed-loop poles in the right half-plane: ${poles.map(([re, im]) => (im ? `${fmt(re, 4)} ± ${fmt(Math.abs(im), 4)}j` : fmt(re, 4))).filter((x, i, a) => a.indexOf(x) === i).join(", ")}.` : ""));
  }
  for (const val of res.validation || []) {
    if (!val.ok) items.push(h("li", {}, h("strong", {}, `${val.spec}`), ` exceeded on the dense grid, worst at ${fmt(val.worst_at_hz)} Hz (margin ${fmt(val.margin_db, 3)} dB)`));
  }
  st.els.failure.replaceChildren(...(items.length && !v.ok ? [h("h3", {}, "Why it fails"), h("ul", { class: "error" }, items)] : []));
}

function drawValidation(res) {
  const f = res.loop ? res.loop.f_hz : [];
  const divs = (res.validation || []).map((v, i) => {
    const d = h("div", { class: "plot", id: `validation-${i}`, role: "img", "aria-label": `validation ${v.spec}` });
    return [d, v];
  });
  st.els.validation.replaceChildren(...divs.map(([d]) => d));
  for (const [d, v] of divs) {
    const traces = [
      { type: "scatter", mode: "lines", x: f, y: v.worst_db, name: "worst case over the template", line: { color: COLORS[0], width: 2 }, hovertemplate: "%{x:.3g} Hz: %{y:.2f} dB<extra>worst</extra>" },
      { type: "scatter", mode: "lines", x: f, y: v.bound_db, name: "spec", line: { color: "#b3261e", dash: "dash" }, hovertemplate: "%{x:.3g} Hz: %{y:.2f} dB<extra>spec</extra>" },
    ];
    if (v.worst_low_db) traces.push({ type: "scatter", mode: "lines", x: f, y: v.worst_low_db, name: "worst (lower)", line: { color: COLORS[2] } });
    if (v.bound_low_db) traces.push({ type: "scatter", mode: "lines", x: f, y: v.bound_low_db, name: "spec (lower)", line: { color: "#b3261e", dash: "dot" } });
    plot(d, traces, layout(`${v.spec}: ${v.ok ? "met" : "exceeded"} (margin ${fmt(v.margin_db)} dB)`, "frequency [Hz]", "magnitude [dB]",
      { xaxis: { type: "log", title: { text: "frequency [Hz]" } } }));
  }
}

// ---- auto, save, export ----
async function autoShape() {
  st.els.status.textContent = "automatic loop shaping… (up to a few seconds)";
  const tf = currentTF();
  const mine = ++st.seq;
  try {
    const res = await evaluateFull({ description: checkTF(tf) ? { preset: st.preset, grid: GRID } : description(tf), auto: true });
    if (!st || mine !== st.seq) return;
    commit();
    setController(res.controller);
    st.full = res;
    st.view = null; // a new design: fit the chart to it once
    accept(res, true);
    const a = res.auto || {};
    const passed = a.recheck ? a.recheck.ok : undefined;
    st.els.status.textContent = `automatic loop shaping ${passed === false ? "did not find a controller meeting every bound" : "done"}`
      + `${a.elapsed_s ? ` in ${fmt(a.elapsed_s)} s` : ""}${a.evaluations ? ` (${a.evaluations} evaluations)` : ""}: ${a.message || ""}`;
  } catch (e) {
    if (st && mine === st.seq) st.els.status.textContent = `automatic loop shaping failed: ${e.message}`;
  }
}

/** The controller as the design has it: G = 0 is a valid design (no feedback). */
function designController() {
  const tf = currentTF();
  if (tf.gain === 0) return { gain: 0, zeros: [], poles: [] };
  const err = checkTF(tf);
  if (err) throw new Error(err);
  return tf;
}

async function save() {
  let tf;
  try {
    tf = designController();
  } catch (e) {
    toast(e.message);
    return;
  }
  const zero = tf.gain === 0;
  try {
    // G = 0 (what automatic shaping returns when no feedback is needed) is saved as what it is
    const d = await api.post("/designs", { name: st.els.saveName.value.trim() || "design", description: description(tf) });
    st.els.saved.replaceChildren(h("div", { class: "banner ok" }, `Saved design #${d.id}. `,
      d.controller_tf ? h("a", { href: `#/schedule?design=${d.id}&controller=${CONTROLLER_OF[st.preset] || "clipped-qft"}`, id: "use-design" }, "Use it in an experiment")
        : h("span", { class: "muted" }, "G = 0: nothing for a run to use (no feedback needed).")));
  } catch (e) {
    const fe = e.status === 422 ? Object.values(e.fieldErrors()).join("; ") : "";
    st.els.saved.replaceChildren(h("p", { class: "error" }, `Save failed: ${fe || e.message}`));
  }
}

async function exportController(format) {
  let tf;
  try {
    tf = designController();
  } catch (e) {
    toast(e.message);
    return;
  }
  try {
    const name = st.els.saveName.value.trim() || "design";
    const resp = await api.request("POST", "/designs/export", { json: { controller: tf, format, name }, raw: true });
    const text = await resp.text();
    const cd = resp.headers.get("Content-Disposition") || "";
    const m = /filename="([^"]+)"/.exec(cd);
    const a = h("a", { href: URL.createObjectURL(new Blob([text], { type: "text/plain" })), download: m ? m[1] : `design.${format}`, id: "export-link" });
    document.body.append(a);
    a.click();
    a.remove();
  } catch (e) {
    toast(`export failed: ${e.message}`);
  }
}

export function destroy() {
  if (!st) return;
  clearTimeout(st.syncTimer);
  document.removeEventListener("keydown", st.onKey);
  Plotly.purge(st.els.nichols);
  Plotly.purge(st.els.bode);
  st = null;
}
