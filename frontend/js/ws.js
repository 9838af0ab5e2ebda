// The ONE module that owns WebSockets: one connection per watched run, shared by every widget
// that subscribes to it, with reconnect (backoff) and a connection state shown in the header.

import { getToken } from "./api.js";

const conns = new Map(); // runId -> Conn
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
  constructor(runId) {
    this.runId = runId;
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
    const ws = new WebSocket(`${proto}//${location.host}/api/v1/runs/${this.runId}/live?token=${tok}`);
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
      if (msg.type === "end") this.ended = true;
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
export function subscribe(runId, handler) {
  let c = conns.get(runId);
  if (!c || (c.ended && !c.ws)) {
    c = new Conn(runId);
    conns.set(runId, c);
  }
  c.subs.add(handler);
  handler({ type: "connection", state: c.state });
  return () => {
    c.subs.delete(handler);
    if (c.subs.size === 0) c.close();
  };
}

/** For diagnostics and the benchmark. */
export function stats() {
  return [...conns.values()].map((c) => ({ runId: c.runId, state: c.state, messages: c.messages }));
}
