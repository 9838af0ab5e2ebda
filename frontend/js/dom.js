// Small DOM helpers shared by the pages.

/** h("div", {class: "x", onclick: fn}, child, "text", [children]) */
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k.startsWith("on") && typeof v === "function") el.addEventListener(k.slice(2), v);
    else if (k === "class") el.className = v;
    else if (k === "dataset") Object.assign(el.dataset, v);
    else if (k === "value") el.value = v;
    else if (k === "checked") el.checked = !!v;
    else if (v === true) el.setAttribute(k, "");
    else el.setAttribute(k, v);
  }
  append(el, children);
  return el;
}

function append(el, children) {
  for (const c of children) {
    if (c === null || c === undefined || c === false) continue;
    if (Array.isArray(c)) append(el, c);
    else el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
}

let uid = 0;
/** A labelled form field: returns {wrap, input, error}; the error span sits beside the input. */
export function field(label, input, { name, help } = {}) {
  const id = input.id || `f${++uid}`;
  input.id = id;
  if (name) input.name = name;
  const error = h("span", { class: "field-error", id: `${id}-err`, role: "alert" });
  input.setAttribute("aria-describedby", `${id}-err`);
  const wrap = h("div", { class: "field", dataset: { field: name || "" } },
    h("label", { for: id }, label), input, help ? h("small", { class: "help" }, help) : null, error);
  return { wrap, input, error };
}

export function select(options, value) {
  const s = h("select", {});
  for (const o of options) {
    const [v, text] = Array.isArray(o) ? o : [o, o];
    s.append(h("option", { value: v }, text));
  }
  if (value !== undefined) s.value = value;
  return s;
}

export function fmt(x, digits = 3) {
  if (x === null || x === undefined || x === "") return "—";
  if (typeof x !== "number") return String(x);
  if (!Number.isFinite(x)) return String(x);
  const a = Math.abs(x);
  if (a !== 0 && (a >= 1e5 || a < 1e-3)) return x.toExponential(digits - 1);
  return Number(x.toPrecision(digits)).toString();
}

/** The API's times are UTC without an offset: parse them as UTC. */
export function parseTime(iso) {
  if (!iso) return null;
  const s = String(iso);
  return new Date(/[zZ]|[+-]\d\d:?\d\d$/.test(s) ? s : `${s}Z`);
}

export function fmtTime(iso) {
  if (!iso) return "—";
  const d = parseTime(iso);
  return Number.isNaN(d.getTime()) ? String(iso) : d.toLocaleString();
}

/** 1st, 2nd, 3rd, 4th, 11th, 12th, 13th, 21st, ... */
export function ordinal(n) {
  const k = Math.abs(n) % 100;
  const suffix = k >= 11 && k <= 13 ? "th" : ["th", "st", "nd", "rd"][k % 10] || "th";
  return `${n}${suffix}`;
}

export function fmtDuration(s) {
  if (s === null || s === undefined || !Number.isFinite(s)) return "—";
  s = Math.max(0, Math.round(s));
  const m = Math.floor(s / 60);
  return m ? `${m} min ${s % 60} s` : `${s} s`;
}

let toastTimer = null;
export function toast(msg, kind = "error") {
  const t = document.getElementById("toast");
  t.textContent = msg;
  t.className = `toast-${kind}`;
  t.hidden = false;
  clearTimeout(toastTimer);
  toastTimer = setTimeout(() => {
    t.hidden = true;
  }, 6000);
}

/** Drop the error shown beside the field that holds ``input`` (it was edited). */
export function clearFieldError(input) {
  const wrap = input && input.closest ? input.closest(".field.invalid") : null;
  if (!wrap) return;
  wrap.classList.remove("invalid");
  const span = wrap.querySelector(".field-error");
  if (span) span.textContent = "";
}

/** Put each {"field": msg} beside its field inside `form` (matched by data-field); returns the rest. */
export function showFieldErrors(form, errors) {
  form.querySelectorAll(".field-error").forEach((e) => {
    e.textContent = "";
  });
  form.querySelectorAll(".invalid").forEach((e) => e.classList.remove("invalid"));
  const rest = {};
  for (const [key, msg] of Object.entries(errors)) {
    let target = null;
    // most specific match first: "law.sc", then "law"
    const parts = key.split(".");
    for (let n = parts.length; n > 0 && !target; n--) {
      target = form.querySelector(`[data-field="${CSS.escape(parts.slice(0, n).join("."))}"]`);
    }
    if (target) {
      const span = target.querySelector(".field-error");
      span.textContent = span.textContent ? `${span.textContent}; ${msg}` : msg;
      target.classList.add("invalid");
    } else rest[key] = msg;
  }
  return rest;
}
