// The portal's JSON API and live websocket, with the cookie session (POST /api/auth/login sets it).

export class ApiError extends Error {
  constructor(status, reason, detail, retryAfterS = null) {
    super(reason);
    this.status = status;
    this.reason = reason;
    this.detail = detail;
    this.retryAfterS = retryAfterS; // seconds to wait (429: body retry_after_s or Retry-After)
  }
}

/** Seconds to wait before trying again: the body's retry_after_s, else the Retry-After header. */
function retryAfter(body, res) {
  const d = body && typeof body === "object" ? body.detail : null;
  const fromBody = d && typeof d === "object" ? Number(d.retry_after_s) : NaN;
  if (Number.isFinite(fromBody) && fromBody >= 0) return fromBody;
  const header = res.headers.get("Retry-After");
  if (!header) return null;
  const s = Number(header);
  if (Number.isFinite(s)) return Math.max(0, s);
  const at = Date.parse(header); // an HTTP date
  return Number.isNaN(at) ? null : Math.max(0, (at - Date.now()) / 1000);
}

/** A readable reason from a FastAPI error body ({detail: {reason}} | {detail: "..."} | 422 list). */
export function reasonOf(body, status) {
  const d = body && body.detail !== undefined ? body.detail : body;
  if (!d) return `HTTP ${status}`;
  if (typeof d === "string") return d;
  if (Array.isArray(d)) return d.map((e) => `${(e.loc || []).slice(1).join(".")}: ${e.msg}`).join("; ");
  if (d.reason) return d.line ? `${d.reason} (line ${d.line})` : d.reason;
  return JSON.stringify(d);
}

function toLogin() {
  const next = encodeURIComponent(location.pathname + location.search);
  location.assign(`/login?next=${next}`);
}

/** Call the API; JSON in and out. Throws ApiError (4xx/5xx); 401 sends the browser to /login. */
export async function api(method, path, body, { redirect = true, raw = null, contentType } = {}) {
  const init = { method, credentials: "same-origin", headers: { Accept: "application/json" } };
  if (raw !== null) {
    init.body = raw;
    if (contentType) init.headers["Content-Type"] = contentType;
  } else if (body !== undefined) {
    init.body = JSON.stringify(body);
    init.headers["Content-Type"] = "application/json";
  }
  const res = await fetch(path, init);
  const text = await res.text();
  let data = null;
  if (text) {
    try {
      data = JSON.parse(text);
    } catch {
      data = text;
    }
  }
  if (!res.ok) {
    if (res.status === 401 && redirect) {
      toLogin();
      return new Promise(() => {}); // the page is leaving: nothing to resolve, no error to throw
    }
    throw new ApiError(res.status, reasonOf(data, res.status), data, retryAfter(data, res));
  }
  return data;
}

export const get = (path, opts) => api("GET", path, undefined, opts);
export const post = (path, body, opts) => api("POST", path, body, opts);

/** The signed-in user {name, role, permissions}, or a redirect to /login. */
export const me = () => get("/api/auth/me");

export async function logout() {
  try {
    await post("/api/auth/logout", undefined, { redirect: false });
  } finally {
    location.assign("/login");
  }
}

/**
 * A websocket to `path()` on this host (called at every connect: a replay reconnects where it
 * was) that reconnects with back-off, 0.5 s doubling to 5 s. onOpen() when connected,
 * onText(text) for every message, onStatus("closed" | "refused", reason) when it closes: 4401
 * sends the browser to the login page; 4403 and 4404 (the server's refusals) are final.
 * Returns { send(obj) → whether it went out, close() }.
 */
export function reconnecting(path, { onOpen, onText, onStatus }) {
  let ws = null;
  let stopped = false;
  let delay = 500;
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  const connect = () => {
    ws = new WebSocket(`${proto}//${location.host}${path()}`);
    ws.onopen = () => {
      delay = 500;
      onOpen();
    };
    ws.onmessage = (ev) => onText(ev.data);
    ws.onclose = (ev) => {
      if (stopped) return;
      if (ev.code === 4401) return toLogin();
      if (ev.code === 4403 || ev.code === 4404) return onStatus("refused", ev.reason);
      onStatus("closed", ev.reason || "connection closed");
      setTimeout(connect, delay);
      delay = Math.min(delay * 2, 5000);
    };
  };
  connect();
  return {
    send(obj) {
      if (!ws || ws.readyState !== WebSocket.OPEN) return false;
      ws.send(JSON.stringify(obj));
      return true;
    },
    close() {
      stopped = true;
      if (ws) ws.close();
    },
  };
}

/**
 * Parse a stream's JSON object messages (each a `what`: "picture", "frame") and hand them on:
 * onObject(obj) for each; a message
 * that is not a JSON object, or that `check(obj)` or onObject rejects by throwing, is reported
 * once as onStatus("unreadable", reason) — the last good one stays shown — and the next good
 * one says onStatus("open") again.
 */
export function objectStream(what, onObject, onStatus, check = () => {}) {
  let bad = false;
  return (text) => {
    let obj;
    try {
      obj = JSON.parse(text);
      if (!obj || typeof obj !== "object" || Array.isArray(obj)) throw new Error("not an object");
      check(obj);
    } catch (err) {
      console.warn(`${what} unreadable`, err);
      bad = true;
      return onStatus("unreadable", `${what} unreadable (${err.message})`);
    }
    try {
      onObject(obj);
    } catch (err) {
      console.warn(`${what} not shown`, err);
      bad = true;
      return onStatus("unreadable", `${what} not shown (${err.message})`);
    }
    if (bad) {
      bad = false;
      onStatus("open");
    }
  };
}

/**
 * Follow the session's live picture over the websocket; reconnects with back-off.
 * onPicture(picture) for every message, onStatus("open" | "closed" | "refused", reason), and
 * onStatus("unreadable", reason) for a message that is not a picture (the last good one stays;
 * the next good one says "open" again).
 */
export function openLive(sessionId, rateHz, onPicture, onStatus) {
  const sock = reconnecting(() => `/api/sessions/${sessionId}/live?rate_hz=${rateHz}`, {
    onOpen: () => onStatus("open"),
    onText: objectStream("picture", onPicture, onStatus),
    onStatus,
  });
  return { close: () => sock.close() };
}

let spec = null;
/** True when the server's OpenAPI document has `path` (features that land server-side later). */
export async function hasRoute(path) {
  if (spec === null) spec = get("/openapi.json", { redirect: false }).catch(() => ({ paths: {} }));
  const s = await spec;
  return Boolean(s.paths && s.paths[path]);
}
