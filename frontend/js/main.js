// Router and page shell: sign-in gate, header (user, role, connection state, lab queue state and
// its e-stop / pause / arm: queue.js), hash routes.

import * as api from "./api.js";
import { toast } from "./dom.js";
import { loadMeta } from "./meta.js";
import { initQueueControls, startQueue, stopQueue } from "./queue.js";
import { onConnectionState, startFollowing } from "./ws.js";

const ROUTES = {
  login: () => import("./pages/login.js"),
  dashboard: () => import("./pages/dashboard.js"),
  schedule: () => import("./pages/schedule.js"),
  live: () => import("./pages/live.js"),
  runs: () => import("./pages/run.js"),
  compare: () => import("./pages/compare.js"),
  designer: () => import("./pages/designer.js"),
  study: () => import("./pages/study.js"),
  admin: () => import("./pages/admin.js"),
};

const RANK = { viewer: 0, operator: 1, admin: 2 };

export const session = {
  user: null,
  hasRole(role) {
    return !!this.user && RANK[this.user.role] >= RANK[role];
  },
};

// Exposed for automation and the benchmark (read-only diagnostics).
window.__qftlab = window.__qftlab || {};
window.__qftlab.session = session;

let current = null; // {mod, name}

function parseHash() {
  const raw = location.hash.replace(/^#\/?/, "");
  const [path, query = ""] = raw.split("?");
  const parts = path.split("/").filter(Boolean);
  return { name: parts[0] || "dashboard", args: parts.slice(1), query: new URLSearchParams(query) };
}

export function go(hash) {
  if (location.hash === hash) route();
  else location.hash = hash;
}

async function loadUser() {
  if (!api.getToken()) return null;
  try {
    return await api.get("/auth/me");
  } catch (e) {
    if (e.status === 401) api.setToken(null);
    else toast(`Could not load your account: ${e.message}`);
    return null;
  }
}

function renderHeader() {
  const u = session.user;
  document.getElementById("nav").hidden = !u;
  document.getElementById("session").hidden = !u;
  if (!u) {
    stopQueue();
    return;
  }
  document.getElementById("who").textContent = `${u.username} · ${u.role}`;
  startQueue(session); // the queue state for everyone; e-stop, pause, arm for operators
  document.querySelectorAll("#nav [data-role]").forEach((a) => {
    a.hidden = !session.hasRole(a.dataset.role);
  });
}

function markNav(name) {
  document.querySelectorAll("#nav a").forEach((a) => {
    const target = a.getAttribute("href").slice(2);
    if (target === name || (name === "runs" && target === "dashboard")) a.setAttribute("aria-current", "page");
    else a.removeAttribute("aria-current");
  });
}

async function route() {
  const r = parseHash();
  if (!session.user && r.name !== "login") {
    session.user = await loadUser();
    renderHeader();
    if (!session.user) {
      const next = encodeURIComponent(location.hash || "#/dashboard");
      location.hash = `#/login?next=${next}`;
      return;
    }
  }
  const loader = ROUTES[r.name] || ROUTES.dashboard;
  if (current && current.mod.destroy) {
    try {
      current.mod.destroy();
    } catch (e) {
      console.warn("page cleanup failed", e);
    }
  }
  // each route renders into a view of its own: a page whose render was still awaiting when the
  // user moved on appends into its detached view, not under the next page (seen: the dashboard
  // left above the live page after a quick navigation)
  const page = document.getElementById("page");
  const root = document.createElement("div");
  root.className = "view";
  page.replaceChildren(root);
  page.dataset.page = r.name;
  markNav(r.name);
  const mod = await loader();
  current = { mod, name: r.name };
  document.title = `${mod.title || r.name} — qftlab`;
  try {
    if (session.user) await loadMeta();   // the core's facts the pages use (controllers, channels, ...)
    await mod.render(root, r, session);
  } catch (e) {
    if (e instanceof api.ApiError) {
      root.append(Object.assign(document.createElement("p"), { className: "error", textContent: e.message }));
    } else throw e;
  }
}

export function signedIn(user) {
  session.user = user;
  renderHeader();
}

function init() {
  api.setUnauthorizedHandler(() => {
    session.user = null;
    renderHeader();
    if (!location.hash.startsWith("#/login")) location.hash = "#/login";
  });
  onConnectionState((s) => {
    const el = document.getElementById("conn");
    el.textContent = s;
    el.className = `conn conn-${s}`;
  });
  initQueueControls();
  document.getElementById("logout").addEventListener("click", async () => {
    try {
      await api.post("/auth/logout", {});
    } catch {
      // the token is dropped locally either way
    }
    api.setToken(null);
    session.user = null;
    renderHeader();
    go("#/login");
  });
  window.addEventListener("hashchange", route);
  route();
  startFollowing();   // notices of runs scheduled here before a reload
}

init();
