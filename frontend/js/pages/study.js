// Studies: build a sweep / Monte-Carlo study from the schedule form's fields (records, scales,
// controllers, duration) plus random perturbations, see its case count and an estimated time,
// then watch its progress live (the study's WebSocket; polling while it is down) and look at the
// results: a box per controller, P(J1 > 1) against scale, a parameter-vs-index scatter and the
// worst cases -- each can be queued as an ordinary paced run, and the worst ones' full signals
// stored as runs. "Robustness of a design" prefills a study over a saved QFT design's template.

import * as api from "../api.js";
import { fmt, h, toast } from "../dom.js";
import { COLORS, layout, plot } from "../plots.js";
import { download, exportButtons } from "../downloads.js";
import { subscribeStudy } from "../ws.js";

export const title = "Studies";

const CONTROLLERS = ["clipped-qft", "model-qft", "passive-on", "passive-off", "uncontrolled"];
const BUILDING = ["m1", "m2", "m3", "k1", "k2", "k3", "c1", "c2", "c3"].map((k) => `structure.${k}`);
const DAMPER = ["alpha_a", "alpha_b", "c0a", "c0b", "k0a", "k0b", "gamma", "beta", "A", "eta"].map((k) => `damper.${k}`);
const INDICES = ["J1", "J2", "J3", "J4", "J5", "J6", "tracking_delay_ms", "tracking_rms_pct", "stroke_m", "force_n"];
const SECONDS_PER_CASE = 0.03; // one worker, a 40 s record (benchmarks/bench_study.py); refined by a finished study
let timer = null;
let unsubscribe = null;
const picked = { index: "J1", param: null }; // the user's choices survive a redraw as cases arrive
const storedSignals = { id: null, runs: [] }; // the last "store signals" answer, shown after the redraw

export function destroy() {
  if (timer) clearTimeout(timer);
  timer = null;
  if (unsubscribe) unsubscribe();
  unsubscribe = null;
}

export async function render(root, route, session) {
  destroy();
  if (route.args[0]) return renderStudy(root, Number(route.args[0]), session);
  root.append(h("h1", {}, "Studies"));
  const list = api.listOf(await api.get("/studies", { limit: 50 })).data;
  if (session.hasRole("operator")) root.append(await buildForm(list, route.query?.get("design")));
  root.append(h("section", { class: "card" }, h("h2", {}, "Recent studies"), studyTable(list)));
}

function studyTable(list) {
  if (!list.length) return h("p", { class: "muted" }, "No study yet.");
  return h("table", { class: "data", id: "study-list" },
    h("tr", {}, ["Study", "Name", "State", "Cases", "Done", "Failed", "Tripped"].map((t) => h("th", {}, t))),
    list.map((s) => h("tr", {}, h("td", {}, h("a", { href: `#/study/${s.id}` }, `#${s.id}`)), h("td", {}, s.name || "—"),
      h("td", {}, s.state), h("td", { class: "num" }, s.n_cases), h("td", { class: "num" }, s.n_done),
      h("td", { class: "num" }, s.n_failed), h("td", { class: "num" }, s.n_tripped))));
}

function checks(name, values, checked) {
  return h("div", { class: "channel-picks", id: `study-${name}` },
    values.map((v) => h("label", { class: "check" }, h("input", { type: "checkbox", name, value: v, checked: checked.includes(v) }), v)));
}

function numbers(text) {
  return text.split(",").map((x) => x.trim()).filter(Boolean).map(Number);
}

// `#/study?design=ID` opens the form prefilled for the robustness of saved design ID (a link the
// designer and run pages can give)
async function buildForm(list, designId = null) {
  const records = api.listOf(await api.get("/records")).data.map((r) => r.name);
  const recordBox = checks("record", records, ["elcentro"]);
  const ctrlBox = checks("controller", CONTROLLERS, ["clipped-qft", "model-qft", "passive-on"]);
  const inp = (name, value, attrs = {}) => h("input", { name, value, ...attrs });
  const scales = inp("scales", "0.4");
  const duration = inp("duration", "", { placeholder: "whole record" });
  const samples = inp("samples", "20", { type: "number", min: "1" });
  const seed = inp("seed", "1", { type: "number", min: "0" });
  const bpct = inp("building_pct", "10", { type: "number", min: "0", max: "100" });
  const dpct = inp("damper_pct", "20", { type: "number", min: "0", max: "100" });
  const name = inp("name", "");
  const count = h("p", { id: "study-count", role: "status" });
  const designs = api.listOf(await api.get("/designs", { limit: 100 })).data.filter((d) => d.controller_tf);
  const designPick = h("select", { id: "study-design" }, h("option", { value: "" }, "— choose a saved design —"),
    designs.map((d) => h("option", { value: String(d.id) }, `#${d.id} ${d.name}`)));
  const tplNote = h("p", { class: "muted", id: "study-template-note" });
  let template = null; // {design_id, n_vertices, controller, design} once "Robustness of this design" is chosen
  const done = list.find((s) => s.state === "completed" && s.cases_per_s);
  const perCase = done ? 1 / done.cases_per_s : SECONDS_PER_CASE;
  const spec = () => {
    const picked = (box) => [...box.querySelectorAll("input:checked")].map((i) => i.value);
    const random = [];
    if (Number(bpct.value) > 0) BUILDING.forEach((p) => random.push({ param: p, dist: "uniform", pct: Number(bpct.value) }));
    if (Number(dpct.value) > 0) DAMPER.forEach((p) => random.push({ param: p, dist: "uniform", pct: Number(dpct.value) }));
    const base = { record: picked(recordBox)[0] || "elcentro", scale: 0.4 };
    if (duration.value.trim()) base.duration = Number(duration.value);
    if (template) Object.assign(base, { design_id: template.design_id, controller: template.controller });
    const body = { name: name.value, base,
      grid: [{ param: "record", values: picked(recordBox) }, { param: "scale", values: numbers(scales.value) },
        { param: "controller", values: picked(ctrlBox) }].filter((a) => a.values.length),
      thresholds: { J1: 1.0 } };
    if (random.length || template) body.random = { samples: Number(samples.value), seed: Number(seed.value), nominal: true, params: random };
    if (template) body.random.template = { design_id: template.design_id };
    return body;
  };
  const update = () => {
    const s = spec();
    const plants = s.random ? s.random.samples + 1 + (template ? template.n_vertices : 0) : 1;
    const n = s.grid.reduce((a, g) => a * g.values.length, 1) * plants;
    const secs = n * perCase * (s.base.duration ? Math.min(1, s.base.duration / 40) : 1);
    count.textContent = `${n} cases · about ${fmt(secs, 2)} s on one worker${done ? ` (at study #${done.id}'s pace)` : ""}`;
  };
  const robust = async () => {
    if (!designPick.value) {
      template = null;
      tplNote.textContent = "";
      update();
      return;
    }
    try {
      const t = await api.get(`/studies/templates/${designPick.value}`);
      template = t;
      // sensible defaults: the design's law vs passive-on, every record at 0.4, its template only
      recordBox.querySelectorAll("input").forEach((i) => { i.checked = true; });
      ctrlBox.querySelectorAll("input").forEach((i) => { i.checked = [t.controller, "passive-on"].includes(i.value); });
      scales.value = "0.4";
      bpct.value = "0";
      dpct.value = "0";
      if (!name.value) name.value = `robustness of ${t.design}`;
      tplNote.textContent = `Template of design #${t.design_id} (${t.design}), law ${t.controller}: ${t.params.map((p) => `${p.name} → ${p.to} ${p.interval ? `[${fmt(p.interval[0], 5)}, ${fmt(p.interval[1], 5)}]` : `{${p.values.map((v) => fmt(v, 4)).join(", ")}}`}`).join("; ")} — its ${t.n_vertices} vertices, the nominal plant, and N random interior points.`;
    } catch (e) {
      template = null;
      tplNote.textContent = "";
      toast(`Design template refused: ${e.message}`);
    }
    update();
  };
  const form = h("form", { class: "card", id: "study-form", oninput: update, onsubmit: async (ev) => {
    ev.preventDefault();
    try {
      const s = await api.post("/studies", spec());
      location.hash = `#/study/${s.id}`;
    } catch (e) {
      toast(`Study refused: ${e.message}`);
    }
  } },
  h("h2", {}, "New study"),
  h("div", { class: "field" }, h("label", { for: "study-design" }, "Robustness of a design"),
    h("div", { class: "toolbar" }, designPick, h("button", { type: "button", id: "study-robust", onclick: robust }, "Robustness of this design"))),
  tplNote,
  h("div", { class: "field" }, h("label", {}, "Records"), recordBox),
  h("div", { class: "field" }, h("label", {}, "Controllers"), ctrlBox),
  ...[["Name", name], ["Scales (comma separated)", scales], ["Duration [s]", duration], ["Random plants N (+ the nominal; with a design: interior points beside its vertices)", samples],
    ["Seed", seed], ["Building ± % (masses, story stiffness and damping)", bpct], ["Damper ± % (every Bouc-Wen and filter parameter)", dpct]]
    .map(([l, i]) => h("div", { class: "field" }, h("label", { for: i.name }, l), Object.assign(i, { id: i.name }))),
  count, h("div", { class: "toolbar" }, h("button", { type: "submit", class: "primary" }, "Start study")));
  update();
  if (designId && designs.some((d) => String(d.id) === designId)) {
    designPick.value = designId;
    await robust();
  }
  return form;
}

async function allCases(id, n) {
  const out = [];
  for (let skip = 0; skip < n; skip += 1000) {
    out.push(...(await api.get(`/studies/${id}/cases`, { skip, limit: 1000 })).data);
  }
  return out;
}

async function renderStudy(root, id, session) {
  const head = h("section", { class: "card", id: "study-progress" });
  const results = h("div", { id: "study-results" });
  root.append(h("h1", {}, `Study #${id}`), head, results);
  let s = await api.get(`/studies/${id}`);
  const spec = s.spec;
  let drawn = -1;
  let drawnActive = true;
  let drawing = false;
  let live = "connecting";
  const paint = () => {
    const pct = Math.round(100 * s.progress);
    head.dataset.live = live;
    head.replaceChildren(...[
      h("p", {}, h("strong", { id: "study-state" }, s.state), ` · ${s.n_done} / ${s.n_cases} cases (${pct} %) · `,
        `${s.n_failed} failed · ${s.n_tripped} tripped`,
        s.cases_per_s ? ` · ${fmt(s.cases_per_s)} cases/s` : "", s.eta_s != null ? ` · ETA ${fmt(s.eta_s, 2)} s` : "",
        h("span", { class: "muted", id: "study-live" }, live === "live" ? " · live" : ["queued", "running"].includes(s.state) ? " · polling" : "")),
      h("progress", { max: "100", value: String(pct), "aria-label": "study progress" }),
      s.reason ? h("p", { class: "muted" }, s.reason) : null,
      h("div", { class: "toolbar" },
        session.hasRole("operator") && ["queued", "running"].includes(s.state)
          ? h("button", { type: "button", onclick: async () => { await api.post(`/studies/${id}/cancel`, {}); refresh(); } }, "Cancel study") : null,
        h("a", { href: api.url(`/studies/${id}/cases.csv`), id: "study-csv", onclick: (ev) => downloadCsv(ev, id) }, "Cases as CSV")),
      exportButtons(`/studies/${id}/export`, `/studies/${id}/report`, {}, `study-${id}`),
    ].filter(Boolean));
  };
  const show = async (st) => {
    s = { ...s, ...st, spec };
    paint();
    if (drawing) return;
    const active = ["queued", "running"].includes(s.state);
    // redraw: more cases (at most every tenth of the study while it runs), or it became final
    // (the last results may come before the finish report; the final draw has the final buttons)
    if (s.n_done && (s.n_done !== drawn || (!active && drawnActive)) && (!active || drawn < 0 || s.n_done - drawn > s.n_cases / 10)) {
      drawing = true;
      const n = s.n_done;
      try {
        await drawResults(results, s, session);
        drawn = n;
        drawnActive = active;
        results.dataset.drawn = String(n); // for tests: the results of this many cases are drawn
        results.dataset.final = String(!active);
      } finally {
        drawing = false;
      }
      if ((s.n_done !== drawn || (drawnActive && !["queued", "running"].includes(s.state)))) show({}); // a report came in meanwhile
    }
  };
  const refresh = async () => show(await api.get(`/studies/${id}`));
  // live progress from the study's WebSocket; while it is not connected, poll
  const poll = async () => {
    timer = null;
    if (!["queued", "running"].includes(s.state)) return;
    if (live !== "live") await refresh().catch(() => {});
    timer = setTimeout(poll, live === "live" ? 5000 : 1000);
  };
  if (["queued", "running"].includes(s.state)) {
    unsubscribe = subscribeStudy(id, (msg) => {
      if (msg.type === "connection") { live = msg.state; paint(); }
      else if (msg.type === "status") { const { study_id: _, type: __, ...st } = msg; show({ id, ...st }); }
      else if (msg.type === "end") { refresh(); }
    });
    timer = setTimeout(poll, 1000);
  }
  await show({});
}

async function downloadCsv(ev, id) {
  ev.preventDefault();
  await download(`/studies/${id}/cases.csv`, {}, `study-${id}-cases.csv`);
}

async function drawResults(root, s, session) {
  const [cases, summary] = await Promise.all([allCases(s.id, s.n_done), api.get(`/studies/${s.id}/summary`)]);
  const spec = s.spec;
  const tpl = spec.random?.template?.params || [];
  const random = [...tpl.flatMap((p) => [p.to, `template.${p.name}`]), ...(spec.random?.params || []).map((p) => p.param)];
  const ctrlOf = (c) => c.varied.controller || spec.base.controller || "clipped-qft";
  const ctrls = [...new Set(cases.map(ctrlOf))];
  const pickIndex = h("select", { id: "study-index" }, INDICES.map((k) => h("option", { value: k }, k)));
  const pickParam = h("select", { id: "study-param" }, random.map((k) => h("option", { value: k }, k)));
  const box = h("div", { class: "plot", id: "study-box", role: "img", "aria-label": "index distribution per controller" });
  const frag = h("div", { class: "plot", id: "study-fragility", role: "img", "aria-label": "P(J1 > 1) against scale" });
  const scatter = h("div", { class: "plot", id: "study-scatter", role: "img", "aria-label": "parameter against index" });
  const worst = h("div", { id: "study-worst" });
  const draw = () => {
    const k = pickIndex.value;
    plot(box, ctrls.map((c, i) => ({ type: "box", name: c, y: cases.filter((x) => ctrlOf(x) === c).map((x) => x.indices[k]),
      boxpoints: "outliers", marker: { color: COLORS[i % COLORS.length] } })), layout(`${k} per controller`, "controller", k));
    if (random.length) {
      const p = pickParam.value;
      plot(scatter, ctrls.map((c, i) => ({ type: "scatter", mode: "markers", name: c,
        x: cases.filter((x) => ctrlOf(x) === c).map((x) => x.varied[p]), y: cases.filter((x) => ctrlOf(x) === c).map((x) => x.indices[k]),
        marker: { size: 5, color: COLORS[i % COLORS.length] } })), layout(`${p} against ${k}`, p, k));
    }
  };
  pickIndex.value = picked.index;
  if (random.includes(picked.param)) pickParam.value = picked.param;
  pickIndex.onchange = () => { picked.index = pickIndex.value; draw(); };
  pickParam.onchange = () => { picked.param = pickParam.value; draw(); };
  // fragility: P(J1 > 1) per controller against scale, from the summary's groups
  const byCtrl = {};
  for (const g of summary.groups) {
    if (!g.n) continue;
    const c = g.values.controller || spec.base.controller || "clipped-qft";
    const scale = g.values.scale ?? spec.base.scale ?? 0.4;
    (byCtrl[c] ||= {})[scale] ||= { n: 0, over: 0 };
    byCtrl[c][scale].n += g.n;
    byCtrl[c][scale].over += g.n - g.counts["J1<1"];
  }
  const top = (await api.get(`/studies/${s.id}/cases`, { sort: "J1", order: "desc", limit: 10 })).data;
  const details = await Promise.all(top.map((c) => api.get(`/studies/${s.id}/cases/${c.index}`)));
  const gridKeys = (spec.grid || []).map((a) => a.param);
  const operator = session.hasRole("operator");
  const final = ["completed", "failed", "cancelled"].includes(s.state);
  const runLinks = (d) => d.runs.map((r) => [h("a", { href: `#/runs/${r.run_id}`, class: `case-run ${r.kind}` },
    r.kind === "signals" ? `signals #${r.run_id}` : `run #${r.run_id}`), " "]);
  const runCase = async (c, btn) => {
    btn.disabled = true;
    try {
      let res;
      try {
        res = await api.post(`/studies/${s.id}/cases/${c.index}/run`, {});
      } catch (e) {
        const nominal = (e.errors || []).some((d) => (d.loc || []).includes("nominal_plant"));
        if (!nominal || !confirm(`${e.message}\n\nRun case ${c.index} on the nominal plant (same record, scale, law, step)?`)) throw e;
        res = await api.post(`/studies/${s.id}/cases/${c.index}/run`, { nominal_plant: true });
      }
      toast(`Case ${c.index} queued as run #${res.run_ids[0]}${res.dropped.length ? ` (nominal plant: ${res.dropped.length} parameters dropped)` : ""}`, "ok");
      btn.replaceWith(h("a", { href: `#/runs/${res.run_ids[0]}`, class: "case-run queued" }, `run #${res.run_ids[0]}`));
    } catch (e) {
      btn.disabled = false;
      toast(`Case ${c.index} not queued: ${e.message}`);
    }
  };
  const signalsNote = h("p", { class: "muted", id: "study-signals-note" });
  const noteSignals = (runs) => signalsNote.replaceChildren(`Signals stored (indices re-checked against the study's): `,
    ...runs.flatMap((r) => [h("a", { href: `#/runs/${r.run_id}`, class: "signals-run" }, `case ${r.index} → run #${r.run_id}`), " "]));
  if (storedSignals.id === s.id) noteSignals(storedSignals.runs);
  const storeSignals = async (btn) => {
    btn.disabled = true;
    signalsNote.textContent = "Re-running the 5 worst cases with full signals…";
    try {
      const res = await api.post(`/studies/${s.id}/signals`, { worst: 5, by: "J1" });
      Object.assign(storedSignals, { id: s.id, runs: res.runs });
      await drawResults(root, s, session); // the table links each case to its new run; the note stays
    } catch (e) {
      btn.disabled = false;
      signalsNote.textContent = "";
      toast(`Signals not stored: ${e.message}`);
    }
  };
  worst.replaceChildren(h("div", { style: "overflow-x: auto" }, h("table", { class: "data", id: "study-worst-table" },
    h("tr", {}, ["Case", "Status", ...gridKeys, "J1", "J2", "J3", "J6", "Runs"].map((t) => h("th", {}, t))),
    top.map((c, i) => h("tr", { title: Object.entries(c.varied).map(([k, v]) => `${k} = ${fmt(v, 5)}`).join("\n") },
      h("td", {}, c.index), h("td", {}, c.status), gridKeys.map((k) => h("td", {}, fmt(c.varied[k], 4))),
      ["J1", "J2", "J3", "J6"].map((k) => h("td", { class: "num" }, fmt(c.indices[k], 4))),
      h("td", {}, ...runLinks(details[i]), operator && c.status !== "failed"
        ? h("button", { type: "button", class: "run-case", onclick: (ev) => runCase(c, ev.currentTarget) }, "Run this case") : null))))),
    operator && final ? h("div", { class: "toolbar" }, h("button", { type: "button", id: "study-signals", onclick: (ev) => storeSignals(ev.currentTarget) },
      "Store signals of the 5 worst (J1)")) : null,
    signalsNote,
    h("p", { class: "muted" }, "Hover a row for the case's perturbed parameters; GET /api/v1/studies/{id}/cases/{index} has all of them. "
      + "\"Run this case\" queues it as an ordinary paced run on the virtual rig (a run spec has no plant parameters: a perturbed plant runs nominal, after you confirm)."));
  root.replaceChildren(
    h("section", { class: "card" }, h("h2", {}, "Distributions"), h("div", { class: "toolbar" }, h("label", {}, "Index ", pickIndex),
      random.length ? h("label", {}, " Parameter ", pickParam) : null), h("div", { class: "plot-grid" }, box, random.length ? scatter : null)),
    h("section", { class: "card" }, h("h2", {}, "Exceedance"), frag),
    h("section", { class: "card" }, h("h2", {}, "Worst cases by J1"), worst));
  draw();
  // drawn once attached: Plotly sizes a plot from its container
  plot(frag, Object.entries(byCtrl).map(([c, m], i) => {
    const xs = Object.keys(m).map(Number).sort((a, b) => a - b);
    return { type: "scatter", mode: "lines+markers", name: c, x: xs, y: xs.map((x) => m[x].over / m[x].n), line: { color: COLORS[i % COLORS.length] } };
  }), layout("P(J1 > 1) against scale (failed cases count as J1 > 1)", "scale", "P(J1 > 1)", { yaxis: { range: [0, 1.05], title: { text: "P(J1 > 1)" } } }));
}
