// Sign in: POST /api/v1/auth/token → bearer token kept in sessionStorage.

import * as api from "../api.js";
import { field, h } from "../dom.js";
import { go, signedIn } from "../main.js";

export const title = "Sign in";

export async function login(username, password) {
  const body = new URLSearchParams({ username, password, grant_type: "password" });
  const tok = await api.request("POST", "/auth/token", {
    body,
    headers: { "Content-Type": "application/x-www-form-urlencoded" },
    auth: false,
  });
  api.setToken(tok.access_token);
  return api.get("/auth/me");
}

export function render(root, route) {
  const user = field("User name", h("input", { type: "text", autocomplete: "username", required: true }), { name: "username" });
  const pass = field("Password", h("input", { type: "password", autocomplete: "current-password", required: true }), { name: "password" });
  const msg = h("p", { class: "error", role: "alert", id: "login-error" });
  const btn = h("button", { type: "submit", class: "primary" }, "Sign in");
  const form = h("form", { class: "card login", "aria-labelledby": "login-title" },
    h("h1", { id: "login-title" }, "Sign in to qftlab"),
    h("p", { class: "muted" }, "Remote real-time hybrid testing: 3-story building, MR damper, QFT control."),
    user.wrap, pass.wrap, btn, msg);
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    msg.textContent = "";
    btn.disabled = true;
    try {
      const me = await login(user.input.value.trim(), pass.input.value);
      signedIn(me);
      go(route.query.get("next") || "#/dashboard");
    } catch (e) {
      api.setToken(null);
      msg.textContent = e.status === 401 || e.status === 400 ? "Wrong user name or password." : `Sign-in failed: ${e.message}`;
    } finally {
      btn.disabled = false;
    }
  });
  root.append(form);
  user.input.focus();
}
