// The ONE module that owns WebSockets: one connection per watched run (or study), shared by every
// widget that subscribes to it, with reconnect (backoff) and a connection state shown in the header.
// It also owns the browser notices: a Notification (with the user's permission) when a run this
// browser scheduled (`follow`) or is watching (`watch`) ends or trips.

import { get, getToken, listOf } from "./api.js";

const conns = new Map(); // runId (or "study:<id>") -> Conn
const stateListeners = new Set();

/** Overall state for the header: "idle" | "connecting" | "live" | "reconnecting" | "ended". */
export function connectionState() {
  let best = "idle";
  const rank = { idle: 0, ended: 1, connecting: 2, reconnecting: 3, live: 4 };
  for (const c of conns.values()) if (rank[c.state] > rank[best]) best = c.state;
  return best;
}

export function onConnectionState(fn) {
  stateListeners.add(fn);
  fn(connectionState());
  return () => stateListeners.delete(fn);
}

function emitState() {
  const s = connectionState();
  for (const fn of stateListeners) fn(s);
}

class Conn {
  constructor(runId, path = `runs/${runId}`) {
    this.runId = runId;
    this.path = path;
    this.subs = new Set();
    this.state = "connecting";
    this.ws = null;
    this.ended = false;
    this.retry = 0;
    this.timer = null;
    this.messages = 0;
    this.open();
  }

  open() {
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    const tok = encodeURIComponent(getToken() || "");
    const ws = new WebSocket(`${proto}//${location.host}/api/v1/${this.path}/live?token=${tok}`);
    this.ws = ws;
    ws.onopen = () => {
      this.retry = 0;
      this.set("live");
    };
    ws.onmessage = (ev) => {
      let msg;
      try {
        msg = JSON.parse(ev.data);
      } catch {
        return;
      }
      this.messages++;
      if (msg.type === "end") {
        this.ended = true;
        if (watched.has(this.runId)) noticeEnded(this.runId);
      }
      for (const s of this.subs) {
        try {
          s(msg);
        } catch (e) {
          console.warn("live subscriber failed", e); // keep other widgets alive
        }
      }
    };
    ws.onclose = (ev) => {
      this.ws = null;
      const refused = ev.code === 1008 || ev.code >= 4000;
      if (this.ended || this.subs.size === 0 || refused) {
        this.ended = true;
        this.set("ended");
        if (refused) for (const s of this.subs) s({ type: "closed", code: ev.code, reason: ev.reason });
        return;
      }
      this.set("reconnecting");
      const delay = Math.min(5000, 300 * 2 ** this.retry++);
      this.timer = setTimeout(() => this.open(), delay);
    };
    ws.onerror = () => {}; // onclose follows and handles it
  }

  set(state) {
    this.state = state;
    for (const s of this.subs) s({ type: "connection", state });
    emitState();
  }

  close() {
    clearTimeout(this.timer);
    this.ended = true;
    if (this.ws) this.ws.close(1000);
    conns.delete(this.runId);
    emitState();
  }
}

/**
 * Subscribe to a run's live stream. `handler(msg)` gets every server message (status, samples,
 * telemetry, end) plus {type: "connection", state}. Returns an unsubscribe function; the socket
 * closes when its last subscriber leaves.
 */
export function subscribe(runId, handler, path = undefined) {
  let c = conns.get(runId);
  if (!c || (c.ended && !c.ws)) {
    c = new Conn(runId, path);
    conns.set(runId, c);
  }
  c.subs.add(handler);
  handler({ type: "connection", state: c.state });
  return () => {
    c.subs.delete(handler);
    if (c.subs.size === 0) c.close();
  };
}

/** A study's progress stream (status at every report of its runner, then end): as `subscribe`. */
export function subscribeStudy(studyId, handler) {
  return subscribe(`study:${studyId}`, handler, `studies/${studyId}`);
}

/** For diagnostics and the benchmark. */
export function stats() {
  return [...conns.values()].map((c) => ({ runId: c.runId, state: c.state, messages: c.messages }));
}

// ---- browser notices
const FOLLOW_KEY = "qftlab.follow";      // {run id: ms when scheduled}, kept across reloads
const FOLLOW_FOR_MS = 24 * 3600 * 1000;
const POLL_MS = 4000;
const FINAL = "completed,failed,aborted,cancelled";
const watched = new Set();
const noticed = new Set();
let pollTimer = null;
export const shownNotices = [];          // {title, body} of each notice shown (for tests)

function followed() {
  try {
    return JSON.parse(localStorage.getItem(FOLLOW_KEY) || "{}") || {};
  } catch {
    return {};
  }
}

function saveFollowed(m) {
  localStorage.setItem(FOLLOW_KEY, JSON.stringify(m));
}

/** Ask once for the permission (browsers show the prompt only after a user action). */
export function askNotices() {
  if (typeof Notification === "undefined" || Notification.permission !== "default") return;
  try {
    const p = Notification.requestPermission();
    if (p && p.catch) p.catch(() => {});
  } catch {
    /* an old browser without the promise form */
  }
}

/** A notice's text for a final run (RunPublic): a trip says so, with its step and reason. */
export function noticeText(run) {
  const tripped = run.trip_step !== null && run.trip_step !== undefined;
  const title = tripped ? `Run #${run.id} tripped` : `Run #${run.id} ${run.state}`;
  const what = [run.record, run.controller].filter(Boolean).join(", ");
  const why = run.reason ? ` — ${run.reason}` : "";
  const step = tripped && !/\bstep\b/.test(run.reason || "") ? ` (step ${run.trip_step})` : "";
  return { title, body: `${what}${why}${step}` };
}

function show(run) {
  if (noticed.has(run.id)) return;
  noticed.add(run.id);
  watched.delete(run.id);
  const m = followed();
  if (m[run.id]) {
    delete m[run.id];
    saveFollowed(m);
  }
  if (typeof Notification === "undefined" || Notification.permission !== "granted") return;
  const { title, body } = noticeText(run);
  try {
    const n = new Notification(title, { body, tag: `qftlab-run-${run.id}` });
    n.onclick = () => {
      window.focus();
      location.hash = `#/runs/${run.id}`;
    };
    shownNotices.push({ title, body });
  } catch (e) {
    console.warn("notification failed", e);
  }
}

async function noticeEnded(runId) {
  try {
    show(await get(`/runs/${runId}`));
  } catch {
    /* signed out or gone: no notice */
  }
}

/** Notify when this run (being watched on the live page) ends or trips. */
export function watch(runId) {
  const id = Number(runId);
  if (!noticed.has(id)) watched.add(id);
  askNotices();
}

/** Notify when these runs (just scheduled here) end or trip, even with no page open on them. */
export function follow(runIds) {
  const m = followed();
  const now = Date.now();
  for (const id of runIds) m[Number(id)] = now;
  saveFollowed(m);
  askNotices();
  startFollowing();
}

async function poll() {
  pollTimer = null;
  const m = followed();
  const now = Date.now();
  for (const [id, at] of Object.entries(m)) if (now - at > FOLLOW_FOR_MS) delete m[id];
  saveFollowed(m);
  const since = Math.min(...Object.values(m));
  if (!Object.keys(m).length) return;
  if (getToken()) {
    try {
      const res = await get("/runs", { state: FINAL, since: new Date(since - 60_000).toISOString(), limit: 1000 });
      for (const r of listOf(res).data) if (m[r.id]) show(r);
    } catch {
      /* the next poll tries again */
    }
  }
  if (Object.keys(followed()).length) pollTimer = setTimeout(poll, POLL_MS);
}

/** (Re)start polling for the followed runs (called at start-up too: follows survive a reload). */
export function startFollowing() {
  if (pollTimer === null && Object.keys(followed()).length) pollTimer = setTimeout(poll, 0);
}
