// Admin: users and their tokens, engine tokens, rigs and their limits, the audit log.

import * as api from "../api.js";
import { field, fmt, fmtTime, h, select, showFieldErrors, toast } from "../dom.js";
import { limitLabel, limitSI, limitShown, meta } from "../meta.js";

export const title = "Admin";

const ROLES = ["viewer", "operator", "admin"];
let els = {};

export async function render(root, route, session) {
  if (!session.hasRole("admin")) {
    root.append(h("h1", {}, "Admin"), h("p", { class: "error" }, "This page needs the admin role."));
    return;
  }
  els = { users: h("div", { id: "users" }), rigs: h("div", { id: "rigs" }), audit: h("div", { id: "audit" }), secret: h("div", { id: "new-token", "aria-live": "polite" }) };
  root.append(h("h1", {}, "Admin"),
    h("div", { class: "row" },
      h("section", { class: "card", "aria-labelledby": "u-h" }, h("h2", { id: "u-h" }, "Users and tokens"), els.secret, els.users, newUserForm()),
      h("section", { class: "card", "aria-labelledby": "r-h" }, h("h2", { id: "r-h" }, "Engines, rigs and limits"), els.rigs, engineTokenForm())),
    h("section", { class: "card", "aria-labelledby": "a-h" }, h("h2", { id: "a-h" }, "Audit log"), auditFilter(), els.audit));
  await Promise.all([drawUsers(), drawRigs(), drawAudit()]);
}

function showSecret(what, tok) {
  els.secret.replaceChildren(h("div", { class: "banner ok" }, `${what} (shown once — copy it now): `, h("code", { id: "token-value" }, tok.token),
    tok.expires_at ? ` · expires ${fmtTime(tok.expires_at)}` : ""));
}

async function drawUsers() {
  const users = api.listOf(await api.get("/users", { limit: 1000 })).data;
  els.users.replaceChildren(h("div", { class: "table-wrap" }, h("table", { id: "users-table" },
    h("thead", {}, h("tr", {}, h("th", {}, "user"), h("th", {}, "role"), h("th", {}, "active"), h("th", {}, "created"), h("th", {}, "API token"), h("th", {}, "password"))),
    h("tbody", {}, users.map((u) => {
      const role = select(ROLES, u.role);
      role.setAttribute("aria-label", `role of ${u.username}`);
      role.addEventListener("change", () => patchUser(u, { role: role.value }));
      const active = h("input", { type: "checkbox", checked: u.is_active, "aria-label": `${u.username} active` });
      active.addEventListener("change", () => patchUser(u, { is_active: active.checked }));
      const tokBtn = h("button", { type: "button", class: "small", onclick: async () => {
        try {
          showSecret(`API token for ${u.username}`, await api.post(`/users/${u.id}/tokens`, { name: "from admin page" }));
          drawAudit();
        } catch (e) {
          toast(`Token creation failed: ${e.message}`);
        }
      } }, "New token");
      return h("tr", { dataset: { user: u.username } }, h("td", {}, u.username, u.full_name ? h("small", { class: "help" }, u.full_name) : null), h("td", {}, role),
        h("td", {}, active), h("td", {}, fmtTime(u.created_at)), h("td", {}, tokBtn), h("td", {}, passwordReset(u)));
    })))),
  h("h3", {}, "API tokens"), h("div", { id: "tokens" }));
  await drawTokens(users);
}

async function patchUser(u, body) {
  try {
    await api.patch(`/users/${u.id}`, body);
    toast(`Updated ${u.username}.`, "info");
    drawAudit();
  } catch (e) {
    toast(`Update failed: ${e.message}`);
    drawUsers();
  }
}

/** "Set password…": a small form in the user's row (POST /users/{id}/password; signs the user out). */
function passwordReset(u) {
  const pass = field(`New password for ${u.username}`, h("input", { type: "password", autocomplete: "new-password" }), { name: "password", help: "at least 8 characters; signs them out" });
  const form = h("form", { class: "password-reset", novalidate: true, hidden: true }, pass.wrap,
    h("button", { type: "submit", class: "small primary" }, "Set password"), " ",
    h("button", { type: "button", class: "small", onclick: () => { form.hidden = true; open.hidden = false; } }, "Cancel"));
  const open = h("button", { type: "button", class: "small", onclick: () => { form.hidden = false; open.hidden = true; pass.input.focus(); } }, "Reset password…");
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    try {
      const out = await api.post(`/users/${u.id}/password`, { password: pass.input.value });
      showFieldErrors(form, {});
      form.reset();
      form.hidden = true;
      open.hidden = false;
      toast(`Password of ${u.username} set${out.sessions_revoked ? `; ${out.sessions_revoked} sign-in session(s) ended` : ""}.`, "info");
      drawAudit();
      drawTokens();
    } catch (e) {
      showFieldErrors(form, e.status === 422 ? e.fieldErrors() : { password: e.message });
    }
  });
  return h("div", {}, open, form);
}

let userNames = new Map();   // user id -> name, for the token list
let showSessions = false;
/** Every token that still works, with its owner, name and scopes, each with a Revoke button. */
async function drawTokens(users) {
  if (users) userNames = new Map(users.map((u) => [u.id, u.username]));
  const box = document.getElementById("tokens");
  if (!box) return;
  const all = api.listOf(await api.get("/tokens", { limit: 1000 })).data;
  // sign-in sessions (a token per sign-in, named "login") are many: listed on request
  const sessions = all.filter((t) => t.kind === "user" && t.name === "login");
  const toks = showSessions ? all : all.filter((t) => !sessions.includes(t));
  const toggle = h("label", { class: "check" }, h("input", { type: "checkbox", id: "show-sessions", checked: showSessions,
    onchange: (ev) => { showSessions = ev.target.checked; drawTokens(); } }), `also list the ${sessions.length} sign-in session${sessions.length === 1 ? "" : "s"}`);
  box.replaceChildren(toggle, toks.length ? h("div", { class: "table-wrap" }, h("table", { id: "tokens-table" },
    h("thead", {}, h("tr", {}, h("th", {}, "id"), h("th", {}, "owner"), h("th", {}, "name"), h("th", {}, "scopes"), h("th", {}, "created"), h("th", {}, "expires"), h("th", {}, ""))),
    h("tbody", {}, toks.map((t) => {
      const owner = t.kind === "engine" ? "engine" : userNames.get(t.user_id) || `user #${t.user_id}`;
      const what = `${owner}'s token "${t.name || "unnamed"}" (#${t.id})`;
      return h("tr", { dataset: { token: t.id } }, h("td", { class: "num" }, t.id), h("td", {}, owner), h("td", {}, t.name || "—"),
        h("td", {}, t.scopes), h("td", {}, fmtTime(t.created_at)), h("td", {}, t.expires_at ? fmtTime(t.expires_at) : "never"),
        h("td", {}, h("button", { type: "button", class: "small danger", "aria-label": `Revoke ${what}`, onclick: async () => {
          try {
            await api.del(`/tokens/${t.id}`);
            toast(`Revoked ${what}.`, "info");
            drawTokens();
            drawAudit();
          } catch (e) {
            toast(`Revoke failed: ${e.message}`);
          }
        } }, "Revoke")));
    })))) : h("p", { class: "muted" }, "No token is valid."));
}

function newUserForm() {
  const name = field("User name", h("input", { type: "text", autocomplete: "off" }), { name: "username" });
  const pass = field("Password", h("input", { type: "password", autocomplete: "new-password" }), { name: "password", help: "at least 8 characters" });
  const role = field("Role", select(ROLES, "viewer"), { name: "role" });
  const full = field("Full name", h("input", { type: "text" }), { name: "full_name" });
  const general = h("p", { class: "error" });
  const form = h("form", { id: "new-user-form", novalidate: true }, h("h3", {}, "New user"),
    h("div", { class: "inline-fields" }, name.wrap, pass.wrap, role.wrap, full.wrap), general, h("button", { type: "submit", class: "primary" }, "Create user"));
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    general.textContent = "";
    try {
      await api.post("/users", { username: name.input.value.trim(), password: pass.input.value, role: role.input.value, full_name: full.input.value });
      showFieldErrors(form, {});
      form.reset();
      await Promise.all([drawUsers(), drawAudit()]);
    } catch (e) {
      const rest = e.status === 422 ? showFieldErrors(form, e.fieldErrors()) : { "": e.message };
      general.textContent = Object.values(rest).join("; ");
    }
  });
  return form;
}

function engineTokenForm() {
  const name = field("Engine name", h("input", { type: "text", value: "engine" }), { name: "name" });
  const form = h("form", { class: "inline-fields", id: "engine-token-form" }, name.wrap, h("button", { type: "submit" }, "New engine token"));
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    try {
      showSecret("Engine token", await api.post("/engines/tokens", { name: name.input.value }));
      drawAudit();
    } catch (e) {
      showFieldErrors(form, e.status === 422 ? e.fieldErrors() : { name: e.message });
    }
  });
  return h("div", {}, h("h3", {}, "Add an engine"), h("p", { class: "muted" }, "An engine token reaches only the engine API; start the engine with it on the lab PC."), form);
}

async function drawRigs() {
  const engines = api.listOf(await api.get("/engines")).data;
  if (!engines.length) {
    els.rigs.replaceChildren(h("p", { class: "muted" }, "No engine has registered yet."));
    return;
  }
  els.rigs.replaceChildren(...engines.map((e) => h("div", {},
    h("h3", {}, `${e.name} `, h("span", { class: `badge ${e.state}` }, e.state), h("small", { class: "help" }, `last seen ${fmtTime(e.last_seen)}`)),
    e.rigs.map((r) => h("details", { class: "rig" }, h("summary", {}, `${r.name} — ${r.kind}${r.hardware ? ", hardware" : ""}`),
      Object.keys(r.limits || {}).length
        ? h("table", {}, h("thead", {}, h("tr", {}, h("th", {}, "limit"), h("th", { class: "num" }, "value"))),
          h("tbody", {}, Object.entries(r.limits).map(([k, v]) => h("tr", {}, h("td", {}, limitName(k)), h("td", { class: "num" }, limitValue(k, v))))))
        : h("p", { class: "muted" }, "no limits advertised"))))),
    h("h3", {}, "Lab limits per rig"),
    h("p", { class: "muted" }, "Applied to every run on the rig (the tighter of these and the experiment's own); the engine still bounds both by the rig's hard limits."),
    ...(api.listOf(await api.get("/rigs")).data.map(labLimitsForm)));
}

/** The core's label of a Limits key with the unit forms use (e.g. "… [N]"), else the key itself. */
function limitName(key) {
  const k = meta().limit_keys.find((x) => x.key === key);
  return k ? limitLabel(k) : key;
}

function limitValue(key, v) {
  const k = meta().limit_keys.find((x) => x.key === key);
  if (typeof v !== "number") return JSON.stringify(v);
  return fmt(k ? limitShown(k, v) : v, 4);
}

function labLimitsForm(rig) {
  const keys = meta().limit_keys;   // rt_engine.core.safety.Limits fields, with units (typed as shown: stroke in mm)
  const inputs = keys.map((k) => {
    const f = field(limitLabel(k), h("input", { type: "number", step: "any", value: limitShown(k, rig.lab_limits?.[k.key]), placeholder: limitShown(k, rig.hard_limits?.[k.key]) }), { name: `limits.${k.key}` });
    return [k, f];
  });
  const form = h("form", { class: "lab-limits", "data-rig": rig.name }, ...inputs.map(([, f]) => f.wrap),
    h("button", { type: "submit" }, `Save limits of ${rig.name}`), " ",
    h("button", { type: "button", class: "secondary", onclick: async () => {
      try { await api.del(`/rigs/${encodeURIComponent(rig.name)}/limits`); toast(`lab limits of ${rig.name} cleared`); drawRigs(); drawAudit(); } catch (e) { toast(e.message, "error"); }
    } }, "Clear"));
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const limits = {};
    for (const [k, f] of inputs) if (f.input.value !== "") limits[k.key] = limitSI(k, f.input.value);
    try {
      await api.put(`/rigs/${encodeURIComponent(rig.name)}/limits`, { limits });
      toast(`lab limits of ${rig.name} saved`);
      drawRigs(); drawAudit();
    } catch (e) {
      showFieldErrors(form, e.status === 422 ? e.fieldErrors() : { [`limits.${keys[0].key}`]: e.message });
    }
  });
  return h("details", { class: "rig" }, h("summary", {}, `${rig.name}${rig.updated_by ? ` — set by ${rig.updated_by}` : ""}`), form);
}

const auditState = { action: "", skip: 0 };
function auditFilter() {
  const act = field("Action", h("input", { type: "text", placeholder: "e.g. run.abort" }), { name: "action" });
  act.input.addEventListener("change", () => {
    auditState.action = act.input.value.trim();
    auditState.skip = 0;
    drawAudit();
  });
  return h("div", { class: "toolbar" }, act.wrap);
}

/** An audit entry's detail as "key: value" lines (nested objects flattened as a.b), not raw JSON. */
export function auditDetail(detail) {
  const lines = [];
  const walk = (obj, prefix) => {
    for (const [k, v] of Object.entries(obj || {})) {
      const key = prefix ? `${prefix}.${k}` : k;
      if (v && typeof v === "object" && !Array.isArray(v) && Object.keys(v).length) walk(v, key);
      else lines.push([key, Array.isArray(v) ? v.join(", ") || "—" : v === null || v === "" ? "—" : typeof v === "object" ? "—" : String(v)]);
    }
  };
  walk(detail, "");
  if (!lines.length) return h("span", { class: "muted" }, "—");
  return h("dl", { class: "kv audit-detail" }, lines.map(([k, v]) => {
    const lk = k.startsWith("limits.") ? meta().limit_keys.find((x) => x.key === k.slice(7)) : null;
    return [h("dt", {}, lk ? limitLabel(lk) : k.replaceAll("_", " ")), h("dd", {}, lk && v !== "—" ? fmt(limitShown(lk, Number(v)), 4) : v)];
  }));
}

async function drawAudit() {
  const res = await api.get("/audit", { limit: 50, skip: auditState.skip, action: auditState.action });
  const { data, count } = api.listOf(res);
  els.audit.replaceChildren(h("div", { class: "table-wrap" }, h("table", { id: "audit-table" },
    h("thead", {}, h("tr", {}, h("th", {}, "when"), h("th", {}, "who"), h("th", {}, "action"), h("th", {}, "target"), h("th", {}, "detail"))),
    h("tbody", {}, data.map((a) => h("tr", {}, h("td", {}, fmtTime(a.at)), h("td", {}, a.actor), h("td", {}, a.action), h("td", {}, a.target),
      h("td", {}, auditDetail(a.detail))))))),
  h("div", { class: "toolbar" },
    h("button", { type: "button", disabled: auditState.skip === 0, onclick: () => { auditState.skip = Math.max(0, auditState.skip - 50); drawAudit(); } }, "‹ newer"),
    h("span", { class: "muted" }, `${count ? auditState.skip + 1 : 0}–${auditState.skip + data.length} of ${count}`),
    h("button", { type: "button", disabled: auditState.skip + 50 >= count, onclick: () => { auditState.skip += 50; drawAudit(); } }, "older ›")));
}
