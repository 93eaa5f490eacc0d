// REST + WebSocket access with the operator's token, and the API's error messages as thrown errors.

const TOKEN_KEY = "reconcell.token";

export function token() {
  const m = location.hash.match(/token=([^&]+)/);
  if (m) { sessionStorage.setItem(TOKEN_KEY, decodeURIComponent(m[1])); history.replaceState(null, "", location.pathname); }
  return sessionStorage.getItem(TOKEN_KEY) || "";
}

export function setToken(t) { sessionStorage.setItem(TOKEN_KEY, t); }

export class ApiError extends Error {
  constructor(status, body) {
    super(body && body.message ? body.message : `HTTP ${status}`);
    this.status = status;
    this.detail = body ? body.detail : null;
  }
}

export async function api(method, path, body) {
  const headers = { "Accept": "application/json" };
  const t = token();
  if (t) headers["Authorization"] = `Bearer ${t}`;
  if (body !== undefined) headers["Content-Type"] = "application/json";
  let resp;
  try {
    resp = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  } catch (e) {
    throw new ApiError(0, { message: `server unreachable (${e.message})` });
  }
  let data = null;
  try { data = await resp.json(); } catch (_) { /* empty or non-JSON body */ }
  if (!resp.ok) throw new ApiError(resp.status, data);
  return data;
}

export function wsUrl(path, params) {
  const u = new URL(path, location.href);
  u.protocol = location.protocol === "https:" ? "wss:" : "ws:";
  for (const [k, v] of Object.entries(params || {})) u.searchParams.set(k, v);
  const t = token();
  if (t) u.searchParams.set("token", t);
  return u.toString();
}
