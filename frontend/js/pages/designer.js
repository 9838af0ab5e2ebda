// QFT designer: Nichols chart (M-circle/N-contour grid, templates at the design frequencies
// placed at the loop, bounds per spec and combined, nominal loop L0 with the design frequencies
// marked), a controller editor that redraws while typing/dragging (L0 computed here from the
// nominal plant recovered from the last server result), POST /designs/evaluate (debounced) for
// margins, stability and closed-loop validation, automatic loop shaping, save and use a design.

import * as api from "../api.js";
import { fmt, h, select, toast } from "../dom.js";
import { COLORS, CONFIG, layout, plot } from "../plots.js";
import { checkTF, elementsToTF, evalZPK, mCircles, nContours, rootsToElements, toNichols } from "../nichols.js";

export const title = "QFT designer";

const PRESETS = [["paper-clipped", "paper-clipped (Eq 37, controller Eq 39)"], ["paper-model", "paper-model (Eq 48, controller Eq 50)"]];
const CONTROLLER_OF = { "paper-clipped": "clipped-qft", "paper-model": "model-qft" };
const FREQ_COLORS = ["#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b"];
// dense frequency grid for L0 and the validation plots (docs/qft.md: "grid", n in [10, 5000];
// the default 300 misses the plant's narrow resonances; 1500 costs ~+40 ms per evaluation)
const GRID = { n: 1500 };

let st = null;

export async function render(root, route, session) {
  st = { preset: route.query.get("preset") || "paper-clipped", result: null, gain: 1, elements: [], seq: 0, timer: 0, p0: null, redraws: 0 };
  const presetSel = select(PRESETS, st.preset);
  presetSel.id = "preset-select";
  presetSel.addEventListener("change", () => loadPreset(presetSel.value));
  const op = session.hasRole("operator");
  st.els = {
    nichols: h("div", { class: "plot tall", id: "nichols", role: "img", "aria-label": "Nichols chart" }),
    validation: h("div", { class: "plot-grid", id: "validation" }),
    editor: h("div", { id: "controller-editor" }),
    verdict: h("div", { id: "verdict", "aria-live": "polite" }),
    points: h("div", { id: "design-points" }),
    status: h("p", { class: "muted", id: "eval-status" }, "loading…"),
    saveName: h("input", { type: "text", id: "design-name", value: "my design" }),
    saved: h("div", { id: "saved", "aria-live": "polite" }),
  };
  const autoBtn = h("button", { type: "button", id: "auto-shape", disabled: !op, onclick: autoShape }, "Automatic loop shaping");
  const saveBtn = h("button", { type: "button", class: "primary", id: "save-design", disabled: !op, onclick: save }, "Save design");
  root.append(h("h1", {}, "QFT designer"),
    h("div", { class: "designer" },
      h("div", {},
        h("section", { class: "card" }, h("div", { class: "field" }, h("label", { for: "preset-select" }, "Preset (the paper's designs)"), presetSel),
          h("h2", {}, "Controller G(s)"), h("p", { class: "muted" }, "G(s) = k · Π(s − zᵢ) / Π(s − pⱼ); roots in rad/s. Changes redraw L0 at once; bounds checks follow."),
          st.els.editor, h("div", { class: "toolbar" }, autoBtn), st.els.status),
        h("section", { class: "card" }, h("h2", {}, "Verdict"), st.els.verdict, st.els.points),
        h("section", { class: "card" }, h("h2", {}, "Save and use"),
          h("div", { class: "field" }, h("label", { for: "design-name" }, "Design name"), st.els.saveName), saveBtn, st.els.saved,
          op ? null : h("p", { class: "warn" }, "Evaluating and saving designs needs the operator role."))),
      h("div", {}, h("section", { class: "card" }, st.els.nichols),
        h("section", { class: "card" }, h("h2", {}, "Closed-loop validation (worst case over the template vs spec)"), st.els.validation))));
  window.__qftlab.designer = {
    get redraws() { return st ? st.redraws : 0; },
    loopTrace: () => {
      const gd = st && st.els.nichols;
      const tr = gd && gd.data ? gd.data.find((t) => t.meta === "L0") : null;
      return tr ? { x: Array.from(tr.x), y: Array.from(tr.y) } : null;
    },
    get result() { return st ? st.result : null; },
  };
  await loadPreset(st.preset);
}

async function loadPreset(name) {
  st.preset = name;
  st.els.status.textContent = `evaluating preset ${name}…`;
  const res = await evaluate({ preset: name, grid: GRID });
  if (!res) return;
  setController(res.controller);
  accept(res);
}

function setController(c) {
  st.gain = c.gain;
  st.elements = [...rootsToElements(c.zeros, "zero"), ...rootsToElements(c.poles, "pole")];
  drawEditor();
}

function currentTF() {
  return elementsToTF(st.gain, st.elements);
}

async function evaluate(description, auto = false) {
  const mine = ++st.seq;
  try {
    const res = await api.post("/designs/evaluate", { description, auto });
    if (mine !== st.seq) return null; // a newer edit superseded this one
    return res;
  } catch (e) {
    if (mine === st.seq) st.els.status.textContent = `evaluation failed: ${e.message}`;
    return null;
  }
}

/** Take a server result: recover the nominal plant P0(jω) on the loop grid, then redraw all. */
function accept(res) {
  st.result = res;
  const c = res.controller;
  const w = res.loop.f_hz.map((f) => 2 * Math.PI * f);
  const g = toNichols(...Object.values(evalZPK(c.gain, c.zeros, c.poles, w)));
  st.p0 = { w, phase: res.loop.phase_deg.map((p, i) => p - g.phase[i]), mag: res.loop.mag_db.map((m, i) => m - g.mag[i]) };
  st.els.status.textContent = `evaluated: ${res.n_template_points} template points per frequency, ${res.phase_grid_deg.length} phases`;
  drawNichols();
  drawVerdict(res);
  drawValidation(res);
}

function scheduleEvaluate() {
  clearTimeout(st.timer);
  const tf = currentTF();
  const err = checkTF(tf);
  if (err) {
    st.els.status.textContent = err;
    return;
  }
  st.els.status.textContent = "re-evaluating bounds checks…";
  st.timer = setTimeout(async () => {
    const res = await evaluate({ preset: st.preset, controller: tf, grid: GRID });
    if (res) accept(res);
  }, 250);
}

function edited() {
  drawNichols();
  scheduleEvaluate();
}

// ---- editor ----
function numberInput(value, label, onInput, attrs = {}) {
  const inp = h("input", { type: "number", step: "any", value: String(value), "aria-label": label, ...attrs });
  inp.addEventListener("input", () => {
    const v = Number(inp.value);
    if (inp.value.trim() !== "" && Number.isFinite(v)) onInput(v);
  });
  return inp;
}

function logSlider(value, label, onInput, lo = -2, hi = 4) {
  const s = h("input", { type: "range", min: String(lo), max: String(hi), step: "0.01", value: String(Math.log10(Math.max(1e-6, Math.abs(value)))), "aria-label": label });
  s.addEventListener("input", () => onInput(10 ** Number(s.value)));
  return s;
}

function drawEditor() {
  const rows = [];
  const gainIn = numberInput(st.gain, "controller gain k", (v) => { st.gain = v; gainSl.value = Math.log10(Math.abs(v) || 1e-6); edited(); }, { id: "gain-input" });
  const gl = Math.log10(Math.abs(st.gain) || 1);
  const gainSl = logSlider(st.gain, "controller gain (drag, log scale)", (v) => { st.gain = Math.sign(st.gain || 1) * v; gainIn.value = fmt(st.gain, 6); edited(); }, Math.floor(gl - 3), Math.ceil(gl + 3));
  rows.push(h("div", { class: "el-row" }, h("strong", {}, "gain k"), h("div", {}, gainIn, gainSl), h("span", {})));
  st.elements.forEach((el, i) => {
    const remove = h("button", { type: "button", class: "small", "aria-label": `remove ${el.kind} ${i + 1}`, onclick: () => { st.elements.splice(i, 1); drawEditor(); edited(); } }, "✕");
    const tag = `${el.kind} ${i + 1}`;
    if (el.type === "real") {
      const inp = numberInput(el.value, `${tag}: real root [rad/s]`, (v) => { el.value = v; sl.value = Math.log10(Math.max(1e-6, Math.abs(v))); edited(); }, { class: `root-input ${el.kind}-input`, dataset: { index: i } });
      const sl = logSlider(el.value, `${tag}: drag |root| (log scale)`, (v) => { el.value = (el.value > 0 ? 1 : -1) * v; inp.value = fmt(el.value, 6); edited(); });
      rows.push(h("div", { class: "el-row", dataset: { kind: el.kind } }, h("span", {}, `${el.kind}`, h("small", { class: "help" }, "real")), h("div", {}, inp, sl), remove));
    } else {
      const wn = numberInput(el.wn, `${tag}: natural frequency ωn [rad/s]`, (v) => { el.wn = v; edited(); }, { class: `${el.kind}-wn` });
      const ze = numberInput(el.zeta, `${tag}: damping ratio ζ`, (v) => { el.zeta = v; edited(); }, { class: `${el.kind}-zeta` });
      const sl = logSlider(el.wn, `${tag}: drag ωn (log scale)`, (v) => { el.wn = v; wn.value = fmt(v, 6); edited(); });
      rows.push(h("div", { class: "el-row", dataset: { kind: el.kind } }, h("span", {}, `${el.kind}`, h("small", { class: "help" }, "complex pair")),
        h("div", {}, h("div", { class: "pair" }, h("label", {}, "ωn ", wn), h("label", {}, "ζ ", ze)), sl), remove));
    }
  });
  const add = (kind, type) => () => {
    st.elements.push(type === "real" ? { kind, type, value: -10 } : { kind, type, wn: 10, zeta: 0.5 });
    drawEditor();
    edited();
  };
  st.els.editor.replaceChildren(...rows, h("div", { class: "toolbar" },
    h("button", { type: "button", class: "small", onclick: add("pole", "real") }, "+ real pole"),
    h("button", { type: "button", class: "small", onclick: add("zero", "real") }, "+ real zero"),
    h("button", { type: "button", class: "small", onclick: add("pole", "pair") }, "+ complex poles"),
    h("button", { type: "button", class: "small", onclick: add("zero", "pair") }, "+ complex zeros")));
}

// ---- Nichols chart ----
let gridCache = null;
function gridTraces() {
  if (gridCache) return gridCache;
  const t = [];
  for (const c of mCircles([6, 3, 1, 0.5, 0.25, 0, -1, -3, -6, -12, -20, -40], { magMin: -60, magMax: 60 })) {
    t.push({ type: "scatter", mode: "lines", x: c.x, y: c.y, line: { color: "#c9d2dc", width: 0.8 }, hoverinfo: "skip", showlegend: false, legendgroup: "grid" });
  }
  for (const c of nContours([-1, -5, -10, -20, -30, -60, -90, -120, -150, -180, -210, -240, -270, -300, -330, -355], { magMin: -60, magMax: 60 })) {
    t.push({ type: "scatter", mode: "lines", x: c.x, y: c.y, line: { color: "#e0d6c8", width: 0.7, dash: "dot" }, hoverinfo: "skip", showlegend: false, legendgroup: "grid" });
  }
  t[0].showlegend = true;
  t[0].name = "M-circles / N-contours";
  gridCache = t;
  return t;
}

function boundTraces(bound, phases, color, name, dash, visible) {
  // each phase has a list of allowed [lo, hi] intervals; finite ends are the bound's edges
  const ends = bound.map((ivs) => ivs.flatMap(([lo, hi]) => [lo, hi]).filter((v) => v !== null).sort((a, b) => a - b));
  const n = Math.max(0, ...ends.map((e) => e.length));
  const out = [];
  for (let j = 0; j < n; j++) {
    out.push({ type: "scatter", mode: "lines", x: phases, y: ends.map((e) => (e.length === n ? e[j] : null)), name, legendgroup: name, showlegend: j === 0,
      line: { color, width: dash ? 1 : 2, dash: dash || "solid" }, visible, hovertemplate: `%{x:.0f}°, %{y:.2f} dB<extra>${name}</extra>` });
  }
  return out;
}

function localLoop() {
  const tf = currentTF();
  if (checkTF(tf) || !st.p0) return null;
  const g = toNichols(...Object.values(evalZPK(tf.gain, tf.zeros, tf.poles, st.p0.w)));
  let phase = st.p0.phase.map((p, i) => p + g.phase[i]);
  const mag = st.p0.mag.map((m, i) => m + g.mag[i]);
  // place the curve so the first design frequency lies in (-360, 0]
  const res = st.result;
  const f0 = res.frequencies_hz[0];
  let k0 = 0;
  res.loop.f_hz.forEach((f, i) => { if (Math.abs(f - f0) < Math.abs(res.loop.f_hz[k0] - f0)) k0 = i; });
  const shift = -360 * Math.ceil(phase[k0] / 360);
  phase = phase.map((p) => p + shift);
  return { phase, mag, tf, shift };
}

function drawNichols() {
  const res = st.result;
  if (!res) return;
  const traces = [...gridTraces()];
  const phases = res.phase_grid_deg;
  res.bounds.forEach((b, i) => {
    const col = FREQ_COLORS[i % FREQ_COLORS.length];
    traces.push(...boundTraces(b.combined, phases, col, `bound ${fmt(b.f_hz)} Hz (combined)`, null, true));
    for (const [spec, sb] of Object.entries(b.specs)) traces.push(...boundTraces(sb, phases, col, `${spec} @ ${fmt(b.f_hz)} Hz`, "dash", "legendonly"));
  });
  // autoscale: every finite bound edge, the templates, the design points and L0 over the design
  // band (a decade either side of the design frequencies), inside a sensible default window
  const ext = { x: [], y: [] };
  const take = (xs, ys) => {
    for (let i = 0; i < ys.length; i++) {
      if (ys[i] !== null && Number.isFinite(ys[i]) && Number.isFinite(xs[i])) { ext.x.push(xs[i]); ext.y.push(ys[i]); }
    }
  };
  for (const t of traces) if (t.legendgroup !== "grid" && t.visible !== "legendonly") take(t.x, t.y);
  const L = localLoop();
  if (L) {
    const f = st.result.loop.f_hz;
    const fLo = Math.min(...res.frequencies_hz) / 10;
    const fHi = Math.max(...res.frequencies_hz) * 10;
    f.forEach((ff, i) => { if (ff >= fLo && ff <= fHi) take([L.phase[i]], [L.mag[i]]); });
    traces.push({ type: "scatter", mode: "lines", x: L.phase, y: L.mag, name: "L0(jω) nominal loop", meta: "L0", line: { color: "#111", width: 2.2 },
      customdata: f, hovertemplate: "%{customdata:.3g} Hz: %{x:.1f}°, %{y:.2f} dB<extra>L0</extra>" });
    // design frequencies on the loop, and the templates placed there (template of L = G·P)
    res.templates.forEach((tp, i) => {
      const w = 2 * Math.PI * tp.f_hz;
      const g = toNichols(...Object.values(evalZPK(L.tf.gain, L.tf.zeros, L.tf.poles, [w])));
      const [ph0, m0] = tp.nominal;
      let gp = g.phase[0];
      // keep the template phase continuous with the loop curve near this frequency
      const lp = ph0 + gp + L.shift;
      let k = 0;
      f.forEach((ff, j) => { if (Math.abs(ff - tp.f_hz) < Math.abs(f[k] - tp.f_hz)) k = j; });
      gp += 360 * Math.round((L.phase[k] - lp) / 360);
      const col = FREQ_COLORS[i % FREQ_COLORS.length];
      traces.push({ type: "scatter", mode: "markers", x: tp.phase_deg.map((p) => p + gp + L.shift), y: tp.mag_db.map((m) => m + g.mag[0]),
        name: `template ${fmt(tp.f_hz)} Hz`, marker: { size: 4, color: col, opacity: 0.55 }, hovertemplate: `%{x:.1f}°, %{y:.2f} dB<extra>template ${fmt(tp.f_hz)} Hz</extra>` });
      take(traces[traces.length - 1].x, traces[traces.length - 1].y);
      traces.push({ type: "scatter", mode: "markers+text", x: [ph0 + gp + L.shift], y: [m0 + g.mag[0]], text: [`${fmt(tp.f_hz)} Hz`], textposition: "top right",
        name: `L0 at ${fmt(tp.f_hz)} Hz`, showlegend: false, marker: { size: 10, color: col, symbol: "diamond", line: { color: "#000", width: 1 } },
        hovertemplate: `L0 at ${fmt(tp.f_hz)} Hz: %{x:.1f}°, %{y:.2f} dB<extra></extra>` });
    });
  }
  const lay = layout(`Nichols chart — ${res.name}`, "open-loop phase [deg]", "open-loop magnitude [dB]", {
    xaxis: { title: { text: "open-loop phase [deg]" }, range: nicholsRange(ext.x, [-360, 0], 45, 0), dtick: 45, zeroline: false },
    yaxis: { title: { text: "open-loop magnitude [dB]" }, range: nicholsRange(ext.y, [-40, 40], 10, 6), zeroline: false },
    legend: { orientation: "v", x: 1.02, y: 1 }, margin: { l: 64, r: 10, t: 34, b: 50 }, hovermode: "closest",
  });
  Plotly.react(st.els.nichols, traces, lay, CONFIG);
  st.redraws++;
}

/** Axis range covering `values` (plus `pad`), rounded out to `step`, never smaller than `base`. */
function nicholsRange(values, base, step, pad) {
  if (!values.length) return base;
  let lo = Math.min(base[0], Math.min(...values) - pad);
  let hi = Math.max(base[1], Math.max(...values) + pad);
  lo = Math.floor(lo / step) * step;
  hi = Math.ceil(hi / step) * step;
  return [lo, hi];
}

function drawVerdict(res) {
  const v = res.verdict || {};
  const flag = (ok, text) => h("li", { class: ok === false ? "verdict-fail" : ok ? "verdict-pass" : "muted" }, `${ok === false ? "✗" : ok ? "✓" : "–"} ${text}`);
  st.els.verdict.replaceChildren(...[
    h("p", { class: v.ok ? "verdict-pass" : "verdict-fail", id: "verdict-line" }, v.ok ? "Design meets every check." : "Design does not meet every check."),
    h("ul", {}, flag(v.meets_bounds, "L0 inside the combined bounds at every design frequency"), flag(v.recheck_ok, "independent re-check"),
      flag(v.robustly_stable, "closed loop stable for every template plant"), flag(v.validation_ok, "closed-loop specs on the dense grid")),
    v.summary && v.summary.length ? h("ul", { class: "error" }, v.summary.map((s) => h("li", {}, s))) : null,
    res.controller ? h("p", { class: "muted" }, `high-frequency gain ${fmt(res.controller.hf_gain_db)} dB`) : null,
  ].filter(Boolean)); // replaceChildren would print a null as the text "null"
  const pts = res.design_points || [];
  const specs = pts.length ? Object.keys(pts[0].per_spec) : [];
  st.els.points.replaceChildren(h("table", {}, h("thead", {}, h("tr", {}, h("th", {}, "f [Hz]"), h("th", { class: "num" }, "L0 phase [°]"), h("th", { class: "num" }, "L0 [dB]"),
    specs.map((s) => h("th", { class: "num" }, `${s} margin [dB]`)))),
  h("tbody", {}, pts.map((p) => h("tr", {}, h("td", {}, fmt(p.f_hz)), h("td", { class: "num" }, fmt(p.phase_deg, 4)), h("td", { class: "num" }, fmt(p.mag_db, 4)),
    specs.map((s) => h("td", { class: `num ${p.per_spec_ok[s] ? "ok" : "error"}` }, p.per_spec[s] === null ? "∞ (unconstrained)" : fmt(p.per_spec[s], 3))))))));
}

function drawValidation(res) {
  const f = res.loop.f_hz;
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

async function autoShape() {
  st.els.status.textContent = "automatic loop shaping… (up to a few seconds)";
  const res = await evaluate({ preset: st.preset, controller: currentTF(), grid: GRID }, true);
  if (!res) return;
  setController(res.controller);
  accept(res);
  const a = res.auto || {};
  st.els.status.textContent = `automatic loop shaping done${a.ok === false ? " — no controller met every bound" : ""}${a.seconds ? ` in ${fmt(a.seconds)} s` : ""}.`;
}

async function save() {
  const tf = currentTF();
  const err = checkTF(tf);
  if (err) {
    toast(err);
    return;
  }
  try {
    const d = await api.post("/designs", { name: st.els.saveName.value.trim() || "design", description: { preset: st.preset, controller: tf, grid: GRID } });
    st.els.saved.replaceChildren(h("div", { class: "banner ok" }, `Saved design #${d.id}. `,
      h("a", { href: `#/schedule?design=${d.id}&controller=${CONTROLLER_OF[st.preset] || "clipped-qft"}`, id: "use-design" }, "Use it in an experiment")));
  } catch (e) {
    const fe = e.status === 422 ? Object.values(e.fieldErrors()).join("; ") : "";
    st.els.saved.replaceChildren(h("p", { class: "error" }, `Save failed: ${fe || e.message}`));
  }
}

export function destroy() {
  if (!st) return;
  clearTimeout(st.timer);
  Plotly.purge(st.els.nichols);
  st = null;
}

