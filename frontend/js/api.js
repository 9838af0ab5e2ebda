// The REST client: bearer token in sessionStorage, JSON in/out, errors as ApiError carrying the
// API's 422 field locations so forms can show each message beside its field.

const BASE = "/api/v1";
const TOKEN_KEY = "qftlab.token";

export class ApiError extends Error {
  constructor(status, detail, path, errors = null) {
    super(ApiError.describe(status, errors && errors.length && typeof detail !== "string" ? errors : detail, path));
    this.status = status;
    this.detail = detail;
    this.errors = Array.isArray(errors) ? errors : Array.isArray(detail) ? detail : [];
    this.path = path;
  }

  static describe(status, detail, path) {
    if (Array.isArray(detail)) return detail.map((d) => `${fieldPath(d.loc) || "request"}: ${d.msg}`).join("; ");
    if (typeof detail === "string") return detail;
    if (detail && typeof detail === "object") return detail.message || JSON.stringify(detail);
    return `${path}: HTTP ${status}`;
  }

  /** {"field.path": "message"} from a FastAPI 422 detail list. */
  fieldErrors() {
    const out = {};
    for (const d of this.errors) {
      const key = fieldPath(d.loc);
      out[key] = out[key] ? `${out[key]}; ${d.msg}` : d.msg;
    }
    return out;
  }
}

/** "body.law.sc" style locations, without the leading body/query/path part. */
export function fieldPath(loc) {
  if (!Array.isArray(loc)) return "";
  const parts = loc.slice();
  if (["body", "query", "path", "header", "form"].includes(parts[0])) parts.shift();
  return parts.join(".");
}

export function getToken() {
  return sessionStorage.getItem(TOKEN_KEY);
}

export function setToken(tok) {
  if (tok) sessionStorage.setItem(TOKEN_KEY, tok);
  else sessionStorage.removeItem(TOKEN_KEY);
}

let onUnauthorized = () => {};
export function setUnauthorizedHandler(fn) {
  onUnauthorized = fn;
}

function qs(params) {
  if (!params) return "";
  const p = new URLSearchParams();
  for (const [k, v] of Object.entries(params)) {
    if (v === undefined || v === null || v === "") continue;
    if (Array.isArray(v)) v.forEach((x) => p.append(k, x));
    else p.append(k, v);
  }
  const s = p.toString();
  return s ? `?${s}` : "";
}

export function url(path, params) {
  return `${BASE}${path}${qs(params)}`;
}

export async function request(method, path, { params, json, body, headers = {}, raw = false, auth = true } = {}) {
  const h = { ...headers };
  const tok = getToken();
  if (auth && tok) h.Authorization = `Bearer ${tok}`;
  let payload = body;
  if (json !== undefined) {
    h["Content-Type"] = "application/json";
    payload = JSON.stringify(json);
  }
  const resp = await fetch(url(path, params), { method, headers: h, body: payload });
  if (raw && resp.ok) return resp;
  if (resp.status === 204) return null;
  const text = await resp.text();
  let data = null;
  try {
    data = text ? JSON.parse(text) : null;
  } catch {
    data = text;
  }
  if (!resp.ok) {
    const obj = data && typeof data === "object" ? data : null;
    const err = new ApiError(resp.status, obj && "detail" in obj ? obj.detail : data, path, obj ? obj.errors : null);
    if (resp.status === 401 && auth) onUnauthorized(err);
    throw err;
  }
  return data;
}

export const get = (path, params) => request("GET", path, { params });
export const post = (path, json, params) => request("POST", path, { json, params });
export const put = (path, json) => request("PUT", path, { json });
export const patch = (path, json) => request("PATCH", path, { json });
export const del = (path) => request("DELETE", path);

/** Lists come as {data, count} (or a bare array): always return {data, count}. */
export function listOf(res) {
  if (Array.isArray(res)) return { data: res, count: res.length };
  if (res && Array.isArray(res.data)) return { data: res.data, count: res.count ?? res.data.length };
  if (res && Array.isArray(res.items)) return { data: res.items, count: res.total ?? res.items.length };
  return { data: [], count: 0 };
}

/** Text of a GET (e.g. signals.csv). */
export async function getText(path, params) {
  const resp = await request("GET", path, { params, raw: true });
  return resp.text();
}
