// The replay timeline: recorded events described by category, a seek bar over the recording's
// span with a marker per event, and a filterable list of events; both seek when clicked.

import { META } from "./meta.js";
import { parseSeat } from "./roles.js";
import { clock, el, field, num } from "./ui.js";

/** Event categories shown on the timeline, in filter order: key → label. */
export const CATEGORIES = {
  command: "Commands",
  alert: "Alerts",
  seat: "Seats & handoffs",
  inject: "Injects",
  chat: "Chat",
  sim: "Detections & phases",
  bookmark: "Bookmarks",
  session: "Session",
};

// The recording's kinds (server/uastb/record/events.py): seat changes, and the handoffs.
const SEAT_KINDS = META.events.seat;
const HANDOFF_KINDS = META.events.handoff;

export function category(kind) {
  if (kind === "command" || kind === "inject" || kind === "chat" || kind === "bookmark" || kind === "sim") return kind;
  if (kind === "refused") return "command";
  if (kind === "alert" || kind === "alert_end" || kind === "alert_ack") return "alert";
  if (SEAT_KINDS.includes(kind) || HANDOFF_KINDS.includes(kind)) return "seat";
  return "session";
}

/** Sim time with tenths: 83.27 → "01:23.2". */
export function clockTenths(t_s) {
  if (t_s === undefined || t_s === null || Number.isNaN(t_s)) return "–";
  const tenths = Math.floor((Math.max(0, t_s) % 1) * 10 + 1e-6) % 10;
  return `${clock(t_s)}.${tenths}`;
}

function fieldsText(fields) {
  return Object.entries(fields || {})
    .filter(([, v]) => v !== null && v !== undefined)
    .map(([k, v]) => `${k}=${typeof v === "number" ? num(v, Math.abs(v) < 10 ? 2 : 1) : JSON.stringify(v)}`)
    .join(" ");
}

function answersText(answers) {
  return Object.entries(answers || {}).map(([uav, a]) => {
    const ms = a.latency_s === undefined ? "" : ` ${Math.round(a.latency_s * 1000)} ms`;
    return `UAV ${uav} ${a.result}${ms}`;
  }).join(", ");
}

function commandOk(answers) {
  const results = Object.values(answers || {}).map((a) => a.result);
  if (!results.length) return "";
  if (results.every((r) => r === "accepted")) return "ok";
  return results.some((r) => r === "pending") ? "pending" : "bad";
}

/** "vehicle_operator:3" → "the vehicle seat of UAV 3"; "observer:obs" → "an observer seat". */
export function seatPhrase(key) {
  const { position: kind, of: rest } = parseSeat(key);
  if (kind === "vehicle_operator") return `the vehicle seat of UAV ${rest}`;
  if (kind === "sensor_operator") return `the sensor seat of UAV ${rest}`;
  if (kind === "observer") return "an observer seat";
  if (kind === "planner") return "a planner seat";
  return key || "a seat";
}

const seatText = {
  join: (who, d) => `${who} took ${seatPhrase(d.position)}`,
  leave: (who, d) => `${who} left ${(d.positions || []).map(seatPhrase).join(" and ") || "the session"}`,
  assign: (who, d) => `${who} put ${d.user} in ${seatPhrase(d.position)}${d.previous ? ` (${d.previous} lost it)` : ""}`,
  handoff_request: (who, d) => (d.granted ? `${who} asked for ${seatPhrase(d.seat)} and took it (it was free)`
    : `${who} asked for ${seatPhrase(d.seat)}${d.holder ? ` (held by ${d.holder})` : ""}`),
  handoff_grant: (who, d) => (d.previous && d.previous !== who
    ? `${who} handed ${seatPhrase(d.seat)} from ${d.previous} to ${d.to}`
    : `${who} handed ${seatPhrase(d.seat)} to ${d.to}`),
  handoff_deny: (who, d) => `${who} refused ${d.to} ${seatPhrase(d.seat)}`,
  handoff_release: (who, d) => (d.previous && d.previous !== who
    ? `${who} emptied ${seatPhrase(d.seat)} (${d.previous} lost it)`
    : `${who} released ${seatPhrase(d.seat)}`),
  control: (_who, d) => (d.moves || []).map((m) => {
    const what = `UAV ${m.uav}'s ${m.station ? "payload" : "vehicle"}`;
    const to = m.holder || "the GCS";
    return m.result === "granted" ? `control of ${what} went to ${to}` : `control of ${what} to ${to}: ${m.result}`;
  }).join("; ") || "control unchanged",
};

const bearing = (theta_rad) => (((90 - theta_rad * 180 / Math.PI) % 360) + 360) % 360;
const MODES = { 11: "fly the route (waypoints)", 12: "loiter here", 15: "hold heading (autopilot)" };
const deg = (rad) => `${Math.round(rad * 180 / Math.PI)}°`;

/** A recorded command's fields as an operator says them (the record keeps SI units, θ in rad). */
const commandText = {
  SteeringCommand: (f) => {
    const parts = [];
    if (f.heading_rad !== null && f.heading_rad !== undefined) parts.push(`heading ${String(Math.round(bearing(f.heading_rad)) % 360).padStart(3, "0")}°`);
    if (f.speed_mps !== null && f.speed_mps !== undefined) parts.push(`speed ${num(f.speed_mps, 1)} m/s`);
    if (f.altitude_m !== null && f.altitude_m !== undefined) parts.push(`altitude ${Math.round(f.altitude_m)} m`);
    return `steer${parts.length ? ` (${parts.join(", ")})` : ""}`;
  },
  ModeCommand: (f) => `mode: ${MODES[f.mode] || `#${f.mode}`}`,
  SearchCommand: (f) => `route of ${(f.waypoints_m || []).length} waypoint(s)${f.accept_radius_m ? `, accept radius ${Math.round(f.accept_radius_m)} m` : ""}`,
  LoiterCommand: (f) => `loiter zone, radius ${Math.round(f.radius_m)} m, ${f.direction < 0 ? "clockwise" : "counter-clockwise"}${f.target_id ? ` over target ${f.target_id}` : ""}`,
  FormationCommand: (f) => `formation along ${f.route_id || "a route"} (${(f.waypoints_m || []).length} waypoints, ${num(f.speed_mps, 0)} m/s${f.laps > 1 ? `, ${f.laps} laps` : ""})`,
  PayloadCommand: (f) => {
    const parts = [];
    if (f.look_at_m) parts.push("look at a point");
    if (f.azimuth_rad !== null && f.azimuth_rad !== undefined) parts.push(`az ${deg(f.azimuth_rad)}`);
    if (f.elevation_rad !== null && f.elevation_rad !== undefined) parts.push(`el ${deg(f.elevation_rad)}`);
    if (f.hfov_rad !== null && f.hfov_rad !== undefined) parts.push(`zoom to fov ${deg(f.hfov_rad)}`);
    return `payload${parts.length ? ` (${parts.join(", ")})` : ""}`;
  },
  SensorCommand: (f) => `sensor ${String(f.sensor || "eo").toUpperCase()}${f.sensor === "ir" ? ` (${String(f.ir_polarity || "white_hot").replace("_", "-")})` : ""}`,
};

const STATES = { running: "session running", paused: "session paused", stopped: "session stopped", finished: "session finished", created: "session created" };

/** One recorded event as {cat, text, status} for the timeline (status: ok | bad | pending | ""). */
export function describe(e) {
  const d = e.data || {};
  const actor = e.actor || "";
  const who = actor ? `${actor}: ` : "";
  const cat = category(e.kind);
  if (e.kind === "command") {
    const say = commandText[d.type];
    const what = say ? say(d.fields || {}) : `${d.type || `#${d.message}`} ${fieldsText(d.fields)}`.trim();
    return { cat, text: `${actor || "GCS"} sent ${what} → ${answersText(d.answers) || "no answer"}`, status: commandOk(d.answers) };
  }
  if (e.kind === "inject") {
    const what = String(d.inject || "").replaceAll("_", " ");
    const detail = d.detail || fieldsText(d.args);
    const said = detail.toLowerCase().startsWith(what) ? detail : `${what}: ${detail}`; // "wind 3.0 m/s from 270°"
    return { cat, text: `${actor || "instructor"} injected ${said}`, status: "" };
  }
  if (e.kind === "refused") {
    return { cat, text: `${who}${d.what} refused${d.via === "page" ? " by the page" : ""}: ${d.reason}`, status: "bad" };
  }
  if (e.kind === "alert") {
    const what = `${d.severity}${d.escalated ? " (worse)" : ""}: ${d.text}`;
    return { cat, text: `alert ${what}`, status: d.severity === "warning" ? "bad" : "pending" };
  }
  if (e.kind === "alert_end") {
    const lasted = d.end_s != null && d.start_s != null ? ` after ${num(d.end_s - d.start_s, 1)} s` : "";
    return { cat, text: `alert over${lasted}: ${d.text}${d.acked_by ? ` (acknowledged by ${d.acked_by})` : " (not acknowledged)"}`, status: "" };
  }
  if (e.kind === "alert_ack") return { cat, text: `${actor || "someone"} acknowledged alert ${d.id} (${d.alert_kind})`, status: "ok" };
  if (e.kind === "bookmark") return { cat, text: `bookmark “${d.label}”${actor ? ` (${actor})` : ""}`, status: "" };
  if (e.kind === "sim") return { cat, text: d.text || JSON.stringify(d), status: "" };
  if (e.kind === "chat") {
    const where = d.channel || d.room ? `[${d.channel || d.room}] ` : "";
    return { cat, text: `${where}${who}${d.text ?? d.body ?? d.message ?? JSON.stringify(d)}`, status: "" };
  }
  if (seatText[e.kind]) {
    const bad = (e.kind === "handoff_request" && d.holder && !d.granted) || e.kind === "handoff_deny"
      || (e.kind === "control" && (d.moves || []).some((m) => !["granted", "pending"].includes(m.result)));
    return { cat, text: seatText[e.kind](actor || "the instructor", d), status: bad ? "bad" : "" };
  }
  if (e.kind === "state") return { cat, text: `${STATES[d.state] || `session ${d.state}`}${d.error ? `: ${d.error}` : ""}`, status: d.error ? "bad" : "" };
  if (e.kind === "time_scale") return { cat, text: `time scale set to ×${d.time_scale} (sim seconds per wall second)`, status: "" };
  return { cat, text: `${who}${e.kind} ${JSON.stringify(d)}`, status: "" };
}

/** The events in time order, without the world's echo of an instructor inject (the inject
 * event itself says who did what). */
export function prepare(events) {
  const injects = events.filter((e) => e.kind === "inject");
  const echo = (e) => e.kind === "sim" && /^inject /.test(e.data?.text || "")
    && injects.some((i) => Math.abs(i.t_s - e.t_s) < 1 && e.data.text.includes(i.data?.detail || "\u0000"));
  return events.filter((e) => !echo(e)).sort((a, b) => a.t_s - b.t_s || a.seq - b.seq);
}

/** The last event at or before t_s (events sorted by t_s), or null. */
export function lastAt(events, t_s) {
  let found = null;
  for (const e of events) {
    if (e.t_s > t_s + 1e-6) break;
    found = e;
  }
  return found;
}

/**
 * The seek bar: a range input over the span (labelled, data-t-s) and a strip of event markers
 * (data-seq, data-kind); onSeek(t_s) when the user drags the bar or clicks a marker.
 */
export class SeekBar {
  constructor(root, { onSeek }) {
    this.onSeek = onSeek;
    this.span = [0, 0];
    this.events = [];
    this.hidden = new Set();
    this.dragging = false;
    this.markers = el("div.seek-markers", { "aria-hidden": "true" });
    this.played = el("div.seek-played");
    this.input = el("input#seek", { type: "range", min: "0", max: "0", step: "0.1", value: "0", "aria-label": "Replay position (sim time)" });
    const start = () => { this.dragging = true; };
    const end = () => { this.dragging = false; };
    this.input.addEventListener("pointerdown", start);
    this.input.addEventListener("pointerup", end);
    this.input.addEventListener("blur", end);
    this.input.addEventListener("input", () => this.onSeek(Number(this.input.value)));
    this.input.addEventListener("change", () => { end(); this.onSeek(Number(this.input.value)); });
    this.startLabel = el("span.seek-start", {}, "–");
    this.endLabel = el("span.seek-end", {}, "–");
    root.append(el("div.seekbar", { dataset: { role: "seekbar" } },
      el("div.seek-track", {}, this.played, this.markers, this.input),
      el("div.seek-ends", {}, this.startLabel, this.endLabel)));
  }

  frac(t_s) {
    const [t0, t1] = this.span;
    return t1 > t0 ? Math.min(1, Math.max(0, (t_s - t0) / (t1 - t0))) : 0;
  }

  setSpan(span) {
    if (span[0] === this.span[0] && span[1] === this.span[1]) return;
    this.span = [span[0], span[1]];
    this.input.min = String(span[0]);
    this.input.max = String(span[1]);
    this.startLabel.textContent = clock(span[0]);
    this.endLabel.textContent = clock(span[1]);
    this.drawMarkers();
  }

  setEvents(events) {
    this.events = events;
    this.drawMarkers();
  }

  setHidden(hidden) {
    this.hidden = hidden;
    this.drawMarkers();
  }

  drawMarkers() {
    this.markers.replaceChildren(...this.events.filter((e) => !this.hidden.has(category(e.kind))).map((e) => {
      const d = describe(e);
      return el(`span.seek-marker.cat-${d.cat}`, {
        title: `${clockTenths(e.t_s)} ${d.text}`,
        style: `left: ${(this.frac(e.t_s) * 100).toFixed(3)}%`,
        dataset: { seq: e.seq, kind: e.kind, tS: e.t_s, status: d.status },
        onclick: () => this.onSeek(e.t_s),
      });
    }));
  }

  setTime(t_s) {
    this.input.dataset.tS = String(t_s);
    this.played.style.width = `calc((100% - 16px) * ${this.frac(t_s).toFixed(5)})`; // thumb inset
    if (!this.dragging) this.input.value = String(t_s);
  }
}

/**
 * The list of events with a filter per category and a text filter; each item is a button
 * (data-seq, data-kind, data-t-s) that seeks to the event. onFilter(hiddenCategories).
 */
export class EventList {
  constructor(root, { onSeek, onFilter }) {
    this.onSeek = onSeek;
    this.onFilter = onFilter || (() => {});
    this.events = [];
    this.hidden = new Set(["session"]);
    this.items = new Map();
    this.current = null;
    const boxes = Object.entries(CATEGORIES).map(([key, text]) => {
      const box = el("input", { type: "checkbox", id: `filter-${key}`, checked: !this.hidden.has(key), dataset: { category: key } });
      box.addEventListener("change", () => {
        if (box.checked) this.hidden.delete(key);
        else this.hidden.add(key);
        this.render();
        this.onFilter(this.hidden);
      });
      return el(`label.inline.filter.cat-${key}`, { for: box.id }, box, el("span.swatch"), ` ${text}`);
    });
    this.search = el("input#timeline-search", { type: "search", placeholder: "e.g. UAV 2, wind, target" });
    this.search.addEventListener("input", () => this.render());
    this.count = el("span.muted#timeline-count");
    this.list = el("ol#timeline-list.timeline-list", { "aria-label": "recorded events" });
    root.append(el("div.timeline-filters", { role: "group", "aria-label": "show events of kind" }, boxes),
      el("div.row", {}, field("Filter text", this.search), this.count), this.list);
  }

  setEvents(events) {
    this.events = events;
    this.render();
  }

  render() {
    const needle = this.search.value.trim().toLowerCase();
    this.items.clear();
    const shown = [];
    for (const e of this.events) {
      const d = describe(e);
      if (this.hidden.has(d.cat)) continue;
      if (needle && !`${e.kind} ${e.data?.type || ""} ${d.text}`.toLowerCase().includes(needle)) continue;
      const item = el(`li.cat-${d.cat}`, { dataset: { seq: e.seq, kind: e.kind, tS: e.t_s, status: d.status } },
        el("button.event", { type: "button", "aria-label": `Seek to ${clockTenths(e.t_s)}: ${d.text}`, onclick: () => this.onSeek(e.t_s) },
          el("span.time", {}, clockTenths(e.t_s)), el("span.swatch"), el("span.text", {}, d.text)));
      this.items.set(e.seq, item);
      shown.push(item);
    }
    this.list.replaceChildren(...(shown.length ? shown : [el("li.muted", {}, "No events match.")]));
    this.count.textContent = `${shown.length} of ${this.events.length}`;
    this.current = null;
    if (this.t_s !== undefined) this.setTime(this.t_s);
  }

  /** Mark the items up to t_s as past and the last of them as current. */
  setTime(t_s) {
    this.t_s = t_s;
    const shown = this.events.filter((e) => this.items.has(e.seq));
    const cur = lastAt(shown, t_s);
    const seq = cur ? cur.seq : null;
    if (seq === this.current) return;
    this.current = seq;
    for (const e of shown) {
      const item = this.items.get(e.seq);
      item.classList.toggle("past", e.t_s <= t_s + 1e-6);
      item.classList.toggle("current", e.seq === seq);
    }
  }
}
