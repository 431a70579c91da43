// Operator alerts (server: uastb.views.alerts): the count in the topbar, the list over the map
// (newest first, acknowledge per alert, Grant/Deny in a handoff request), an audible cue per
// severity (WebAudio; spoken text optional; both muted per user), and the UAVs concerned
// highlighted on the map.
//
// Store keys read: picture (its `alerts`), user, sid. Each alert element carries
// data-alert-id, data-alert-kind (separation, obstacle, link, energy, area, handoff),
// data-uav-id (the first UAV; data-uav-ids all of them) and data-severity.
// window.uastbAlerts.cues lists the cues played ({id, kind, severity, audio}) for scripts and tests.

import { post } from "../api.js";
import { isCommand } from "../roles.js";
import { $, clock, el } from "../ui.js";

const RANK = { caution: 1, warning: 2 };
const KIND_LABEL = {
  separation: "Separation", obstacle: "Obstacle", link: "Link", energy: "Energy", area: "Area", handoff: "Handoff",
};

/** Tones of each severity: [frequency Hz, start s, length s]. Caution: two mid beeps; warning:
 * a fast high–low triple, as cockpit cautions and warnings differ. */
const TONES = {
  caution: [[660, 0, 0.16], [660, 0.24, 0.16]],
  warning: [[990, 0, 0.12], [740, 0.16, 0.12], [990, 0.32, 0.12], [740, 0.48, 0.12]],
};

const prefKey = (user, what) => `uastb.alerts.${what}.${user}`;

/** The audible cues: one AudioContext, resumed on the first click (browsers start it
 * suspended until the user has interacted with the page). */
class Cues {
  constructor(user) {
    this.user = user;
    this.muted = localStorage.getItem(prefKey(user, "mute")) === "1";
    this.speak = localStorage.getItem(prefKey(user, "speak")) === "1";
    this.ctx = null;
    this.log = [];
    const wake = () => this.context()?.resume?.();
    document.addEventListener("pointerdown", wake, { capture: true });
    document.addEventListener("keydown", wake, { capture: true });
  }

  context() {
    if (this.ctx) return this.ctx;
    const Ctx = window.AudioContext || window.webkitAudioContext;
    if (!Ctx) return null;
    this.ctx = new Ctx();
    return this.ctx;
  }

  setMuted(muted) {
    this.muted = muted;
    localStorage.setItem(prefKey(this.user, "mute"), muted ? "1" : "0");
  }

  setSpeak(speak) {
    this.speak = speak;
    localStorage.setItem(prefKey(this.user, "speak"), speak ? "1" : "0");
  }

  /** Play the cue of one alert (unless muted); say its text when speaking is on. */
  play(alert) {
    const entry = { id: alert.id, kind: alert.kind, severity: alert.severity, audio: "muted" };
    this.log.push(entry);
    if (this.muted) return entry;
    const ctx = this.context();
    if (ctx) {
      ctx.resume?.();
      const t0 = ctx.currentTime + 0.02;
      for (const [freq, start, len] of TONES[alert.severity] || TONES.caution) {
        const osc = ctx.createOscillator();
        const gain = ctx.createGain();
        osc.type = "square";
        osc.frequency.value = freq;
        gain.gain.setValueAtTime(0.0001, t0 + start);
        gain.gain.exponentialRampToValueAtTime(0.12, t0 + start + 0.01);
        gain.gain.exponentialRampToValueAtTime(0.0001, t0 + start + len);
        osc.connect(gain).connect(ctx.destination);
        osc.start(t0 + start);
        osc.stop(t0 + start + len + 0.02);
      }
      entry.audio = ctx.state;
    } else {
      entry.audio = "unavailable";
    }
    if (this.speak && window.speechSynthesis) {
      window.speechSynthesis.speak(new SpeechSynthesisUtterance(`${alert.severity}: ${alert.text}`));
    }
    return entry;
  }
}

/** Whether this user is shown the alert: handoff requests go to the holder who must answer
 * (and to instructors and mission commanders); the others to everyone watching. */
function mine(alert, user) {
  return alert.kind !== "handoff" || alert.to === user.name || isCommand(user.role);
}

/** The alert list, its topbar count, the cues and the map highlight; `map` is the MissionMap. */
export function mountAlerts(store, { map, toast = () => {} }) {
  const { sid, user } = store.get();
  const cues = new Cues(user.name);
  window.uastbAlerts = { cues: cues.log };
  const heard = new Map(); // alert id → the severity its cue was played at
  const box = el("section#alerts.alerts", { "aria-live": "assertive", "aria-label": "Alerts", hidden: true });
  const list = el("ol.alert-list");
  const mute = el("button#alert-mute.quiet", { type: "button", title: "Mute or unmute the alert sounds (for you only)" });
  const speak = el("button#alert-speak.quiet", { type: "button", title: "Say each new alert aloud" });
  const showMute = () => {
    mute.textContent = cues.muted ? "Sound off" : "Sound on";
    mute.setAttribute("aria-pressed", String(cues.muted));
    speak.textContent = cues.speak ? "Voice on" : "Voice off";
    speak.setAttribute("aria-pressed", String(cues.speak));
  };
  mute.addEventListener("click", () => { cues.setMuted(!cues.muted); showMute(); });
  speak.addEventListener("click", () => { cues.setSpeak(!cues.speak); showMute(); });
  showMute();
  box.append(el("header.alert-head", {}, el("b", {}, "Alerts"), mute, speak), list);
  $(".map-wrap").append(box);

  const count = el("button#alert-count.alert-count", { type: "button", title: "Active alerts (click to show or hide the list)", "data-count": "0" }, "⚠ 0");
  count.addEventListener("click", () => { box.dataset.folded = box.dataset.folded === "true" ? "false" : "true"; });
  const bar = $("#alert-slot") || $(".topbar") || document.body;
  bar.append(count);

  async function acknowledge(alert, button) {
    button.disabled = true;
    try {
      await post(`/api/sessions/${sid}/alerts/${alert.id}/ack`, {});
    } catch (err) {
      button.disabled = false;
      toast(`Could not acknowledge: ${err.reason || err.message}`, "warn");
    }
  }

  async function answerHandoff(alert, action, button) {
    button.disabled = true;
    try {
      await post(`/api/sessions/${sid}/uavs/${alert.uavs[0]}/handoff`, { action, to: alert.by });
      toast(action === "grant" ? `Handed over to ${alert.by}` : `Refused ${alert.by}'s request`);
    } catch (err) {
      button.disabled = false;
      toast(`Handoff: ${err.reason || err.message}`, "warn");
    }
  }

  function item(alert) {
    const li = el(`li.alert.${alert.severity}`, {
      "data-alert-id": String(alert.id),
      "data-alert-kind": alert.kind,
      "data-uav-id": String(alert.uavs[0] ?? ""),
      "data-uav-ids": alert.uavs.join(" "),
      "data-severity": alert.severity,
      role: alert.severity === "warning" ? "alert" : "status",
    });
    li.append(
      el("span.alert-kind", {}, KIND_LABEL[alert.kind] || alert.kind),
      el("span.alert-text", {}, alert.text),
      el("time.alert-since", { title: "sim time it started" }, clock(alert.start_s)),
    );
    const actions = el("span.alert-actions");
    if (alert.kind === "handoff" && alert.to === user.name && alert.by) {
      const grant = el("button.alert-grant", { type: "button" }, "Grant");
      const deny = el("button.alert-deny.quiet", { type: "button" }, "Deny");
      grant.addEventListener("click", () => answerHandoff(alert, "grant", grant));
      deny.addEventListener("click", () => answerHandoff(alert, "deny", deny));
      actions.append(grant, deny);
    }
    if (alert.end_s !== null && alert.end_s !== undefined) {
      li.classList.add("cleared");
      actions.append(el("span.alert-cleared", { title: "the condition is over; acknowledge to remove it" }, `cleared ${clock(alert.end_s)}`));
    }
    if (alert.acked_by) {
      li.classList.add("acked");
      actions.append(el("span.alert-acked", {}, `ack ${alert.acked_by}`));
    } else {
      const ack = el("button.alert-ack", { type: "button", title: "Acknowledge (stops the cue for everyone)" }, "Ack");
      ack.addEventListener("click", () => acknowledge(alert, ack));
      actions.append(ack);
    }
    li.append(actions);
    return li;
  }

  // keyed by alert id: an alert whose text only changes ("in 12 s" → "in 11 s") keeps its
  // element (a click on its button is never lost to a re-render); one whose state changes is
  // rebuilt in place
  const shown = new Map(); // id → {li, shape}
  const shapeOf = (a) => JSON.stringify([a.severity, a.acked_by, a.end_s, a.kind, a.to, a.by]);
  store.subscribe("picture", (pic) => {
    const alerts = (pic.alerts || []).filter((a) => mine(a, user));
    // a cue for each new alert and each one that got worse, unless already acknowledged
    for (const a of alerts) {
      const was = heard.get(a.id);
      const over = a.end_s !== null && a.end_s !== undefined;
      if (!a.acked_by && !over && (was === undefined || RANK[a.severity] > RANK[was])) cues.play(a);
      heard.set(a.id, a.severity);
    }
    const keep = new Set(alerts.map((a) => a.id));
    for (const [id, v] of shown) if (!keep.has(id)) { v.li.remove(); shown.delete(id); }
    alerts.forEach((a, i) => {
      let v = shown.get(a.id);
      const shape = shapeOf(a);
      if (!v || v.shape !== shape) {
        const li = item(a);
        if (v) v.li.replaceWith(li);
        v = { li, shape };
        shown.set(a.id, v);
      } else {
        const text = v.li.querySelector(".alert-text");
        if (text.textContent !== a.text) text.textContent = a.text;
      }
      if (list.children[i] !== v.li) list.insertBefore(v.li, list.children[i] || null);
    });
    box.hidden = alerts.length === 0;
    const open = alerts.filter((a) => !a.acked_by);
    const worst = alerts.reduce((w, a) => Math.max(w, RANK[a.severity] || 0), 0);
    count.textContent = `⚠ ${alerts.length}`;
    count.dataset.count = String(alerts.length);
    count.dataset.severity = worst === 2 ? "warning" : worst === 1 ? "caution" : "none";
    count.classList.toggle("unacked", open.length > 0);
    // the UAVs concerned, highlighted on the map (worst severity wins)
    const level = new Map();
    for (const a of alerts) {
      if (a.end_s !== null && a.end_s !== undefined) continue; // cleared: no longer on the map
      for (const u of a.uavs) level.set(u, Math.max(level.get(u) || 0, RANK[a.severity] || 0));
    }
    for (const [id, v] of map.uavs) {
      const node = v.marker.getElement()?.querySelector(".uav-marker");
      if (!node) continue;
      node.classList.toggle("alert-caution", level.get(id) === 1);
      node.classList.toggle("alert-warning", level.get(id) === 2);
    }
  });
  return { cues };
}
