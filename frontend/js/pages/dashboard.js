// Dashboard: current run(s) with progress and e-stop, the queue (reorder, cancel), history with
// search (experiment name and notes) and filters (state, controller, record, rig, tag, dates),
// engines and rigs.

import * as api from "../api.js";
import { field, fmtDuration, fmtTime, h, parseTime, select, toast } from "../dom.js";
import { controllerChoices } from "../meta.js";
import { remainingSeconds } from "../runfacts.js";
import { subscribe } from "../ws.js";

export const title = "Dashboard";

const STATES = ["queued", "running", "completed", "failed", "aborted", "cancelled"];
const PAGE = 20;

let timer = null;
let unsubs = new Map();
let session = null;
const seen = new Map();   // run id -> first and latest (ms, step) seen: a fast run's step rate

export function badge(state) {
  return h("span", { class: `badge state-${state}` }, state);
}

/** The experiment name a user typed (empty when none): shown beside every run label. */
export function expName(r) {
  return r.experiment_name ? h("span", { class: "exp-name" }, r.experiment_name) : "";
}

export function tagList(tags) {
  return h("span", { class: "tags" }, (tags || []).map((t) => h("span", { class: "tag" }, t)));
}

export function runLabel(r) {
  const rec = typeof r.record === "string" ? r.record : r.spec?.record?.upload_id ? `upload ${r.spec.record.upload_id}` : "record";
  return `#${r.id} ${rec} · ${r.controller}`;
}

function progressBar(p) {
  const pct = Math.round(100 * (p || 0));
  return h("div", { class: "progress", role: "progressbar", "aria-valuemin": 0, "aria-valuemax": 100, "aria-valuenow": pct, "aria-label": "run progress" },
    h("div", { style: `width:${pct}%` }));
}

/** Elapsed wall time since the start, and the time left from the steps still to go (not from the
 * elapsed time: that counts the start-up as run time, 37 s shown left of a 30 s run at 6 %). */
function timing(r) {
  if (!r.started_at) return { elapsed: null, remaining: null };
  const elapsed = (Date.now() - parseTime(r.started_at).getTime()) / 1000;
  const now = { t: performance.now(), step: r.step ?? 0 };
  const s = seen.get(r.id) || { first: now };
  s.now = now;
  seen.set(r.id, s);
  return { elapsed, remaining: remainingSeconds(r, r, s.first, s.now) };
}

function currentCard(r) {
  const t = timing(r);
  const card = h("div", { class: "card current-run", dataset: { runId: r.id } },
    h("h3", {}, h("a", { href: `#/live/${r.id}` }, runLabel(r)), " ", badge(r.state), " ",
      r.abort_requested ? h("span", { class: "badge state-aborted", title: r.reason || "" }, "e-stop sent") : null, " ",
      h("span", { class: "muted" }, `rig ${r.rig} · ${r.mode}`)),
    r.experiment_name ? h("p", { class: "exp-line" }, "Experiment: ", expName(r)) : null,
    progressBar(r.progress),
    h("dl", { class: "kv" },
      h("dt", {}, "progress"), h("dd", { class: "pct" }, `${(100 * (r.progress || 0)).toFixed(1)} % (step ${r.step} of ${r.n_steps})`),
      h("dt", {}, "elapsed"), h("dd", { class: "elapsed" }, fmtDuration(t.elapsed)),
      h("dt", {}, "remaining"), h("dd", { class: "remaining" }, fmtDuration(t.remaining))),
    h("div", { class: "toolbar" },
      h("a", { class: "button primary", href: `#/live/${r.id}` }, "Watch live"),
      session.hasRole("operator") ? h("button", { class: "estop", type: "button", onclick: () => abort(r.id) }, `Abort run #${r.id}`) : null));
  return card;
}

async function abort(id) {
  try {
    await api.post(`/runs/${id}/abort`, { reason: "e-stop (operator)" });
    toast(`Abort sent to run #${id}.`, "info");
    refresh();
  } catch (e) {
    toast(`Abort failed: ${e.message}`);
  }
}

async function cancel(id) {
  try {
    await api.post(`/runs/${id}/cancel`, {});
    refresh();
  } catch (e) {
    toast(`Cancel failed: ${e.message}`);
  }
}

async function approve(id) {
  try {
    await api.post(`/runs/${id}/approve`, {});
    toast(`Run #${id} approved.`, "info");
    refresh();
  } catch (e) {
    toast(`Approve failed: ${e.message}`);
  }
}

/** Hardware runs: approved, or (operators) an Approve button — the two-person rule of a rig. */
function approval(r, op) {
  if (!r.hardware) return "";
  if (r.approved_by) return h("span", { class: "badge state-completed", title: `approved ${fmtTime(r.approved_at)}` }, "approved");
  return op ? h("button", { class: "small", type: "button", "aria-label": `approve run ${r.id}`, onclick: () => approve(r.id) }, "Approve") : "not approved";
}

async function reorder(run, delta, queue) {
  // move one place: take the neighbour's priority and step past it
  const i = queue.findIndex((r) => r.id === run.id);
  const other = queue[i + delta];
  if (!other) return;
  const priority = delta < 0 ? other.priority + 1 : other.priority - 1;
  try {
    await api.post(`/runs/${run.id}/reorder`, { priority: Math.max(-1000, Math.min(1000, priority)) });
    refresh();
  } catch (e) {
    toast(`Reorder failed: ${e.message}`);
  }
}

const els = {};
const filters = { q: "", state: "", record: "", controller: "", rig: "", tag: "", since: "", until: "", offset: 0 };

export async function render(root, route, sess) {
  session = sess;
  els.current = h("div", { id: "current" });
  els.queue = h("div", { id: "queue" });
  els.history = h("div", { id: "history" });
  els.engines = h("div", { id: "engines" });
  const stateSel = field("State", select([["", "any"], ...STATES]), { name: "state" });
  const ctrlSel = field("Controller", select([["", "any"], ...controllerChoices().map(([name]) => name)]), { name: "controller" });
  const recIn = field("Record", h("input", { type: "text", placeholder: "e.g. elcentro" }), { name: "record" });
  const qIn = field("Search", h("input", { type: "search", id: "history-search", placeholder: "experiment name or notes" }), { name: "q" });
  const rigIn = field("Rig", h("input", { type: "text", placeholder: "e.g. virtual" }), { name: "rig" });
  const tagIn = field("Tag", h("input", { type: "text", placeholder: "e.g. baseline" }), { name: "tag" });
  const sinceIn = field("From", h("input", { type: "date" }), { name: "since" });
  const untilIn = field("To", h("input", { type: "date" }), { name: "until" });
  const inputs = [[qIn, "q"], [stateSel, "state"], [ctrlSel, "controller"], [recIn, "record"], [rigIn, "rig"], [tagIn, "tag"],
    [sinceIn, "since"], [untilIn, "until"]];
  for (const [f, key] of inputs) {
    f.input.value = filters[key];
    const apply = () => {
      if (filters[key] === f.input.value.trim()) return;
      filters[key] = f.input.value.trim();
      filters.offset = 0;
      refresh();
    };
    f.input.addEventListener("change", apply);
    if (key === "q") {   // search as you type, debounced
      let t = null;
      f.input.addEventListener("input", () => { clearTimeout(t); t = setTimeout(apply, 300); });
    }
  }
  const compareBtn = h("button", { type: "button", id: "compare-selected", onclick: () => {
    const ids = [...els.history.querySelectorAll("input.pick:checked")].map((c) => c.value);
    if (ids.length < 2) toast("Tick at least two runs to compare.", "info");
    else location.hash = `#/compare?ids=${ids.join(",")}`;
  } }, "Compare selected");
  root.append(
    h("h1", {}, "Dashboard"),
    h("section", { class: "card", "aria-labelledby": "cur-h" }, h("h2", { id: "cur-h" }, "Current run"), els.current),
    h("div", { class: "row" },
      h("section", { class: "card", "aria-labelledby": "q-h" }, h("h2", { id: "q-h" }, "Queue"), els.queue),
      h("section", { class: "card", "aria-labelledby": "e-h" }, h("h2", { id: "e-h" }, "Engines and rigs"), els.engines)),
    h("section", { class: "card", "aria-labelledby": "h-h" }, h("h2", { id: "h-h" }, "History"),
      h("div", { class: "toolbar filters", id: "history-filters" }, qIn.wrap, stateSel.wrap, ctrlSel.wrap, recIn.wrap, rigIn.wrap, tagIn.wrap,
        sinceIn.wrap, untilIn.wrap, compareBtn), els.history),
  );
  await refresh();
  timer = setInterval(refresh, 2000);
  window.addEventListener("qftlab:queue", refresh); // e-stop, pause, arm: show what they did now
}

let busy = false;
async function refresh() {
  if (busy) return;
  busy = true;
  try {
    const parts = await Promise.allSettled([
      api.get("/runs", { state: "running", limit: 20 }),
      api.get("/runs", { state: "queued", order: "queue", limit: 100 }),
      api.get("/runs", historyQuery()),
      api.get("/engines"),
    ]);
    const draw = [(r) => drawCurrent(api.listOf(r).data), (r) => drawQueue(api.listOf(r).data), (r) => drawHistory(api.listOf(r)),
      (r) => drawEngines(api.listOf(r).data)];
    const targets = [els.current, els.queue, els.history, els.engines];
    parts.forEach((p, i) => {
      if (p.status === "fulfilled") draw[i](p.value);
      else if (p.reason.status !== 401) targets[i].replaceChildren(h("p", { class: "error" }, `Could not load: ${p.reason.message}`));
    });
  } finally {
    busy = false;
  }
}

/** The history's GET /runs query: dates are whole local days (from 00:00 to 23:59:59.999). */
export function historyQuery(f = filters) {
  const day = (d, end) => (d ? new Date(`${d}T${end ? "23:59:59.999" : "00:00:00"}`).toISOString() : "");
  return { q: f.q, state: f.state, record: f.record, controller: f.controller, rig: f.rig, tag: f.tag,
    since: day(f.since, false), until: day(f.until, true), limit: PAGE, skip: f.offset };
}

function drawCurrent(runs) {
  if (!runs.length) {
    els.current.replaceChildren(h("p", { class: "muted" }, "No run is running. ", h("a", { href: "#/schedule" }, "Schedule an experiment"), "."));
  } else els.current.replaceChildren(...runs.map(currentCard));
  // keep a live status subscription per running run: the progress bar moves between polls
  const ids = new Set(runs.map((r) => r.id));
  for (const [id, un] of unsubs) if (!ids.has(id)) {
    un();
    unsubs.delete(id);
    seen.delete(id);
  }
  for (const r of runs) {
    if (unsubs.has(r.id)) continue;
    unsubs.set(r.id, subscribe(r.id, (msg) => {
      if (msg.type !== "status") return;
      const card = els.current.querySelector(`[data-run-id="${r.id}"]`);
      if (!card) return;
      const pct = Math.round(100 * msg.progress);
      card.querySelector(".progress > div").style.width = `${pct}%`;
      card.querySelector(".progress").setAttribute("aria-valuenow", pct);
      card.querySelector(".pct").textContent = `${(100 * msg.progress).toFixed(1)} % (step ${msg.step} of ${msg.n_steps})`;
      const t = timing({ ...r, state: msg.state || r.state, progress: msg.progress, step: msg.step, n_steps: msg.n_steps });
      card.querySelector(".elapsed").textContent = fmtDuration(t.elapsed);
      card.querySelector(".remaining").textContent = fmtDuration(t.remaining);
    }));
  }
}

function drawQueue(queue) {
  if (!queue.length) {
    els.queue.replaceChildren(h("p", { class: "muted" }, "The queue is empty."));
    return;
  }
  const op = session.hasRole("operator");
  els.queue.replaceChildren(h("table", { id: "queue-table" },
    h("thead", {}, h("tr", {}, h("th", {}, "#"), h("th", {}, "run"), h("th", {}, "rig"), h("th", { class: "num" }, "priority"), h("th", {}, "queued"), h("th", {}, "approval"), op ? h("th", {}, "actions") : null)),
    h("tbody", {}, queue.map((r, i) => h("tr", { dataset: { runId: r.id } },
      h("td", {}, i + 1),
      h("td", {}, h("a", { href: `#/runs/${r.id}` }, runLabel(r)), " ", expName(r)),
      h("td", {}, r.rig),
      h("td", { class: "num" }, r.priority),
      h("td", {}, fmtTime(r.created_at)),
      h("td", {}, approval(r, op)),
      op ? h("td", {},
        h("button", { class: "small", type: "button", "aria-label": `move run ${r.id} up`, disabled: i === 0, onclick: () => reorder(r, -1, queue) }, "▲"), " ",
        h("button", { class: "small", type: "button", "aria-label": `move run ${r.id} down`, disabled: i === queue.length - 1, onclick: () => reorder(r, 1, queue) }, "▼"), " ",
        h("button", { class: "small danger", type: "button", onclick: () => cancel(r.id) }, "Cancel")) : null)))));
}

function drawHistory({ data, count }) {
  const picked = new Set([...els.history.querySelectorAll("input.pick:checked")].map((c) => c.value));
  const pager = h("div", { class: "toolbar" },
    h("button", { type: "button", disabled: filters.offset === 0, onclick: () => { filters.offset = Math.max(0, filters.offset - PAGE); refresh(); } }, "‹ newer"),
    h("span", { class: "muted" }, count ? `${filters.offset + 1}–${filters.offset + data.length} of ${count}` : "no runs"),
    h("button", { type: "button", disabled: filters.offset + PAGE >= count, onclick: () => { filters.offset += PAGE; refresh(); } }, "older ›"));
  els.history.replaceChildren(h("div", { class: "table-wrap" }, h("table", { id: "history-table" },
    h("thead", {}, h("tr", {}, h("th", {}, "compare"), h("th", {}, "run"), h("th", {}, "experiment"), h("th", {}, "state"), h("th", {}, "rig"), h("th", { class: "num" }, "scale"), h("th", {}, "created"), h("th", {}, "tags"), h("th", {}, "reason"))),
    h("tbody", {}, data.map((r) => h("tr", { dataset: { runId: r.id } },
      h("td", {}, h("input", { type: "checkbox", class: "pick", value: r.id, "aria-label": `select run ${r.id} to compare`, checked: picked.has(String(r.id)) })),
      h("td", {}, h("a", { href: r.state === "running" ? `#/live/${r.id}` : `#/runs/${r.id}` }, runLabel(r))),
      h("td", { class: "exp" }, expName(r)),
      h("td", {}, badge(r.state)),
      h("td", {}, r.rig),
      h("td", { class: "num" }, r.spec?.scale ?? "—"),
      h("td", {}, fmtTime(r.created_at)),
      h("td", {}, tagList(r.tags)),
      h("td", {}, r.reason || "")))))), pager);
}

function drawEngines(engines) {
  if (!engines.length) {
    els.engines.replaceChildren(h("p", { class: "muted" }, "No engine has registered. Start one with ", h("code", {}, "qftlab engine"), "."));
    return;
  }
  els.engines.replaceChildren(h("table", { id: "engines-table" },
    h("thead", {}, h("tr", {}, h("th", {}, "engine"), h("th", {}, "state"), h("th", {}, "rigs"), h("th", {}, "last seen"), h("th", {}, "run"))),
    h("tbody", {}, engines.map((e) => h("tr", {},
      h("td", {}, e.name),
      h("td", {}, h("span", { class: `badge ${e.state}` }, e.state)),
      h("td", {}, e.rigs.map((r) => `${r.name} (${r.kind}${r.hardware ? ", hardware" : ""})`).join(", ")),
      h("td", {}, fmtTime(e.last_seen)),
      h("td", {}, e.run_id ? h("a", { href: `#/live/${e.run_id}` }, `#${e.run_id}`) : "idle"))))));
}

export function destroy() {
  clearInterval(timer);
  window.removeEventListener("qftlab:queue", refresh);
  for (const un of unsubs.values()) un();
  unsubs = new Map();
}
