// Router and page shell: sign-in gate, header (user, role, connection state, e-stop), hash routes.

import * as api from "./api.js";
import { toast } from "./dom.js";
import { onConnectionState } from "./ws.js";

const ROUTES = {
  login: () => import("./pages/login.js"),
  dashboard: () => import("./pages/dashboard.js"),
  schedule: () => import("./pages/schedule.js"),
  live: () => import("./pages/live.js"),
  runs: () => import("./pages/run.js"),
  compare: () => import("./pages/compare.js"),
  designer: () => import("./pages/designer.js"),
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
  if (!u) return;
  document.getElementById("who").textContent = `${u.username} · ${u.role}`;
  document.getElementById("estop").hidden = !session.hasRole("operator");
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
  const root = document.getElementById("page");
  root.replaceChildren();
  root.dataset.page = r.name;
  markNav(r.name);
  const mod = await loader();
  current = { mod, name: r.name };
  document.title = `${mod.title || r.name} — qftlab`;
  try {
    await mod.render(root, r, session);
  } catch (e) {
    if (e instanceof api.ApiError) {
      root.append(Object.assign(document.createElement("p"), { className: "error", textContent: e.message }));
    } else throw e;
  }
}

async function estop() {
  const btn = document.getElementById("estop");
  btn.disabled = true;
  try {
    const running = api.listOf(await api.get("/runs", { state: "running", limit: 100 })).data;
    if (!running.length) {
      toast("No run is running — nothing to stop.", "info");
      return;
    }
    await Promise.all(running.map((r) => api.post(`/runs/${r.id}/abort`, { reason: "e-stop (operator)" })));
    toast(`Emergency stop sent to run${running.length > 1 ? "s" : ""} ${running.map((r) => `#${r.id}`).join(", ")}.`, "info");
  } catch (e) {
    toast(`Emergency stop failed: ${e.message}`);
  } finally {
    btn.disabled = false;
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
  document.getElementById("estop").addEventListener("click", estop);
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
}

init();
