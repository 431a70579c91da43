// Small DOM helpers shared by the pages: element builder, formatting, the acknowledgement log.

/** el("tag#id.class", {onclick, …}, "text", child …) — tag, id, classes, attributes, children. */
export function el(spec, attrs = {}, ...children) {
  const [head, ...classes] = spec.split(".");
  const [tag, id] = head.split("#");
  const node = document.createElement(tag || "div");
  if (id) node.id = id;
  if (classes.length) node.className = classes.join(" ");
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
    else if (k === "dataset") Object.assign(node.dataset, v);
    else if (k in node && typeof v !== "string") node[k] = v;
    else node.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children.flat(Infinity)) {
    if (c === null || c === undefined || c === false) continue;
    node.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return node;
}

export const $ = (sel, root = document) => root.querySelector(sel);

let uid = 0;
/** A labelled control: <label for=id>text</label> + the control (given an id). */
export function field(text, control, hint) {
  if (!control.id) control.id = `f${++uid}`;
  return el("div.field", {}, el("label", { for: control.id }, text), control,
    hint ? el("span.hint", {}, hint) : null);
}

export function num(value, digits = 1) {
  return value === null || value === undefined || Number.isNaN(value) ? "–" : Number(value).toFixed(digits);
}

/** An angle for display, in whole degrees everywhere (payload azimuth, elevation, field of view). */
export function deg(value) {
  if (value === null || value === undefined || !Number.isFinite(Number(value))) return "–";
  const r = Math.round(Number(value));
  return `${r === 0 ? 0 : r}°`; // no "-0°"
}

export function clock(t_s) {
  if (t_s === undefined || t_s === null) return "–";
  const s = Math.max(0, Math.floor(t_s));
  const h = Math.floor(s / 3600);
  const m = Math.floor((s % 3600) / 60);
  const pad = (x) => String(x).padStart(2, "0");
  return `${h ? `${h}:` : ""}${pad(m)}:${pad(s % 60)}`;
}

const OK = new Set(["accepted", "ok", "granted"]);
const CLASS = { pending: "pending", warning: "warn" };

/** How an answer reads: "accepted", "not authorised", "no answer" … */
const RESULT_WORDS = { not_authorised: "not authorised", no_answer: "no answer" };
export const resultWords = (result) => RESULT_WORDS[result] || String(result).replaceAll("_", " ");

/** The list of command outcomes (acknowledgements or refusals) shown under a console.
 * Options: `toast(text, kind)` shows each UAV's answer over the map too (where the eye is);
 * `report(what, reason)` records the page's own refusals (the session's timeline and AAR);
 * `uavName(id)` names the UAVs in the answers. */
export class AckLog {
  constructor(root, { toast = null, report = null, uavName = (id) => `UAV-${id}` } = {}) {
    this.list = el("ol.acklog", { "aria-live": "polite", "aria-label": "command acknowledgements" });
    this.toast = toast;
    this.report = report;
    this.uavName = uavName;
    root.append(this.list);
  }

  /** Log one outcome; returns its list item (give it back to `add` to replace it in place). */
  add(what, result, detail = "", replace = null) {
    const cls = OK.has(result) ? "ok" : CLASS[result] || "bad";
    const time = new Date().toLocaleTimeString([], { hour12: false });
    const item = el(`li.${cls}`, { dataset: { result } },
      el("span.time", {}, time), el("span.what", {}, what), el("span.result", {}, resultWords(result)),
      detail ? el("span.detail", {}, detail) : null);
    if (replace && replace.parentNode === this.list) replace.replaceWith(item);
    else this.list.prepend(item);
    while (this.list.children.length > 30) this.list.lastChild.remove();
    return item;
  }

  /** The page refuses an attempt by its own checks: logged, shown, and recorded. */
  refuse(what, reason, uav = null) {
    const item = this.add(what, "refused", reason);
    if (this.toast) this.toast(`${what}: ${reason}`, "warn");
    if (this.report) Promise.resolve(this.report(what, reason, uav)).catch(() => {});
    return item;
  }

  /**
   * Log the acks of one command (a list of {uav, message, result, reason}) or its refusal
   * (ApiError): "heading 090 accepted by UAV-2", the STANAG message in the details line.
   * `pending`: show "pending" while the request runs (replaced by the outcome);
   * `warn(answer)`: a text when a 200 answer is not a plain success (logged as a warning).
   */
  async run(what, promise, { quiet = false, pending = false, warn = null } = {}) {
    const wait = pending ? this.add(what, "pending", typeof pending === "string" ? pending : "") : null;
    try {
      const answer = await promise;
      if (Array.isArray(answer)) {
        if (wait) wait.remove();
        for (const a of answer) {
          const who = this.uavName(a.uav);
          const why = OK.has(a.result) ? "" : a.reason || a.detail || "";
          const stanag = a.message ? `STANAG #${a.message}` : "";
          this.add(`${what} → ${who}`, a.result, [why, stanag].filter(Boolean).join(" · "));
          if (this.toast) this.toast(`${what} ${resultWords(a.result)} by ${who}${why ? `: ${why}` : ""}`, OK.has(a.result) ? "ok" : "warn");
        }
      } else {
        const warning = warn ? warn(answer) : "";
        if (warning) this.add(what, "warning", warning, wait);
        else if (!quiet || wait) this.add(what, "ok", "", wait);
      }
      return answer;
    } catch (err) {
      this.add(what, err.status ? `refused ${err.status}` : "error", err.reason || String(err), wait);
      if (this.toast) this.toast(`${what} refused: ${err.reason || String(err)}`, "warn");
      return null;
    }
  }
}

/** Ask before an action that cannot be undone (a confirm dialog). */
export const reallyDo = (question) => window.confirm(question);

export function userBadge(user, extra = "") {
  return el("span.user", {}, el("strong", {}, user.name), " · ", user.role.replaceAll("_", " "),
    extra ? ` · ${extra}` : "");
}
