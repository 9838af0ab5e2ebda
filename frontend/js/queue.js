// The lab queue in the header: its state for everyone signed in (polled from GET /queue), and
// for operators EMERGENCY STOP (one call, no confirmation), Pause, and Arm (asks for the reason
// in a small dialog: re-arming is the step that needs a person to say why it is safe).

import * as api from "./api.js";
import { toast } from "./dom.js";

const POLL_MS = 2000;
const LABEL = { armed: "queue armed", paused: "queue paused", held: "queue HELD" };
const TITLE = {
  armed: "Runs are started as engines claim them",
  paused: "The current run finishes; nothing new starts",
  held: "E-stopped: nothing starts until an operator re-arms",
};

let timer = null;
let session = null;
let current = null; // the last GET /queue answer

const $ = (id) => document.getElementById(id);

/** The header's text for a queue answer (pure: exported for tests and the benchmark). */
export function describe(q) {
  if (!q) return { text: "queue …", cls: "queue queue-unknown", title: "Lab queue state not known yet" };
  const who = q.by ? ` — ${q.by}` : "";
  const why = q.reason ? `: ${q.reason}` : "";
  return { text: LABEL[q.state] || `queue ${q.state}`, cls: `queue queue-${q.state}`, title: `${TITLE[q.state] || ""}${who}${why}` };
}

/** Tell the page the queue changed (the dashboard re-reads its runs at once). */
function changed() {
  draw();
  window.dispatchEvent(new CustomEvent("qftlab:queue", { detail: current }));
}

function draw() {
  const d = describe(current);
  const el = $("queue-state");
  el.textContent = d.text;
  el.className = d.cls;
  el.title = d.title;
  const op = !!session && session.hasRole("operator");
  const state = current ? current.state : null;
  $("estop").hidden = !op;
  $("queue-pause").hidden = !op || state !== "armed";
  $("queue-arm").hidden = !op || !state || state === "armed";
}

export async function refreshQueue() {
  try {
    current = await api.get("/queue");
  } catch (e) {
    if (e.status !== 401) console.warn("queue state", e.message);
  }
  draw();
  return current;
}

/** Start showing the queue for a signed-in user (idempotent); stop() when signed out. */
export function startQueue(sess) {
  session = sess;
  draw();
  refreshQueue();
  if (!timer) timer = setInterval(refreshQueue, POLL_MS);
}

export function stopQueue() {
  clearInterval(timer);
  timer = null;
  current = null;
  session = null;
}

async function estop() {
  const btn = $("estop");
  btn.disabled = true;
  try {
    const ans = await api.post("/queue/estop", { reason: "e-stop (operator)" });
    current = ans;
    changed();
    const runs = ans.aborted_runs || [];
    toast(runs.length
      ? `EMERGENCY STOP: run${runs.length > 1 ? "s" : ""} ${runs.map((i) => `#${i}`).join(", ")} aborted; the queue is held.`
      : "EMERGENCY STOP: no run was running; the queue is held.", "info");
  } catch (e) {
    toast(`Emergency stop failed: ${e.message}`);
  } finally {
    btn.disabled = false;
  }
}

async function pause() {
  try {
    current = await api.post("/queue/pause", { reason: "paused (operator)" });
    changed();
    toast("Queue paused: the current run finishes, nothing new starts.", "info");
  } catch (e) {
    toast(`Pause failed: ${e.message}`);
  }
}

function openArmDialog() {
  const dlg = $("arm-dialog");
  const form = $("arm-form");
  form.reset();
  $("arm-reason-err").textContent = "";
  form.querySelector("[data-field=reason]").classList.remove("invalid");
  $("arm-was").textContent = current ? describe(current).title : "";
  dlg.showModal();
  $("arm-reason").focus();
}

async function submitArm(ev) {
  ev.preventDefault();
  const reason = $("arm-reason").value;
  const err = $("arm-reason-err");
  const fieldEl = ev.target.querySelector("[data-field=reason]");
  if (!reason.trim()) {
    // the backend refuses it too (422 at body.reason); say so before the round trip
    err.textContent = "Say why it is safe to run again.";
    fieldEl.classList.add("invalid");
    return;
  }
  try {
    current = await api.post("/queue/arm", { reason });
    $("arm-dialog").close();
    changed();
    toast("Queue armed: queued runs start again.", "info");
  } catch (e) {
    err.textContent = (e.fieldErrors && e.fieldErrors().reason) || e.message;
    fieldEl.classList.add("invalid");
  }
}

/** Wire the header's buttons and the dialog (once, at start). */
export function initQueueControls() {
  $("estop").addEventListener("click", estop);
  $("queue-pause").addEventListener("click", pause);
  $("queue-arm").addEventListener("click", openArmDialog);
  $("arm-form").addEventListener("submit", submitArm);
  $("arm-cancel").addEventListener("click", () => $("arm-dialog").close());
  $("arm-reason").addEventListener("input", () => {
    $("arm-reason-err").textContent = "";
    $("arm-form").querySelector("[data-field=reason]").classList.remove("invalid");
  });
}
