// The lobby: sessions with scenario and state, positions free/taken per UAV, join buttons for
// the positions the caller's role may take (joining another gives up the seat held: asked first;
// a seat held is opened, not joined again); commanders open any session directly.

import { ApiError, get, logout, me, post } from "../api.js";
import { PER_UAV, canTake, has, isCommand, label, parseSeat, seatKey } from "../roles.js";
import { $, clock, el, field, reallyDo, userBadge } from "../ui.js";

let user = null;
let shown = "";

/** "the vehicle operator seat of UAV 3", "the observer seat": a position key for messages. */
function seatName(key) {
  const { position: kind, of: rest } = parseSeat(key);
  return PER_UAV.includes(kind) ? `the ${label(kind)} seat of UAV ${rest}` : `the ${label(kind)} seat`;
}

/** The caller's seat in session `s` (a position key), or null. */
const heldBy = (s) => Object.keys(s.positions).find((k) => s.positions[k] === user.name) || null;

async function join(s, position, uavId) {
  const sessionId = s.id;
  const held = heldBy(s);
  const wanted = seatKey(position, PER_UAV.includes(position) ? uavId : user.name);
  if (held && held !== wanted && !reallyDo(`Take ${seatName(wanted)} in "${s.name}"? You hold ${seatName(held)} there: `
    + "joining gives it up (one seat per person in a session).")) return;
  const msg = $("#lobby-message");
  try {
    await post(`/api/sessions/${sessionId}/join`, { position, uav_id: uavId ?? null });
    location.assign(`/hci/${sessionId}`);
  } catch (err) {
    msg.textContent = `Cannot join: ${err.reason}`;
    msg.hidden = false;
  }
}

/** Session states in which seats can be taken (the world is or will be flying). */
const FLYING = new Set(["created", "running", "paused"]);

function seat(s, position, uavId) {
  const key = seatKey(position, uavId);
  const holder = s.positions[key];
  const open = FLYING.has(s.state);
  if (holder && holder !== user.name) return el("td.taken", { dataset: { position: key } }, holder);
  if (holder === user.name) {
    return el("td.mine", { dataset: { position: key } }, "you · ",
      el("a.button.primary", { href: `/hci/${s.id}`, dataset: { held: key }, "aria-label": `Open your ${label(position)} seat of UAV ${uavId} in session ${s.id}` }, "Open"));
  }
  if (!canTake(user.role, position) || !open) return el("td.free", { dataset: { position: key } }, "free");
  const held = heldBy(s);
  return el("td.free", { dataset: { position: key } },
    el("button", { type: "button", "aria-label": `join ${label(position)} of UAV ${uavId} in session ${s.id}`,
      title: held ? `joining gives up ${seatName(held)}` : null, onclick: () => join(s, position, uavId) }, "Join"));
}

function card(s) {
  const open = FLYING.has(s.state);
  const others = Object.entries(s.positions).filter(([k]) => !PER_UAV.includes(parseSeat(k).position))
    .map(([k, v]) => `${v} (${label(parseSeat(k).position)})`);
  const joinOther = ["observer", "planner"].filter((p) => canTake(user.role, p) && open).map((p) =>
    (s.positions[seatKey(p, user.name)] === user.name
      ? el("a.button.primary", { href: `/hci/${s.id}`, dataset: { held: p }, "aria-label": `Open session ${s.id} as ${p} (your seat)` }, "Open")
      : el("button", { type: "button", onclick: () => join(s, p) }, `Join as ${p}`)));
  return el("article.session", { dataset: { sessionId: s.id, state: s.state } },
    el("header", {}, el("h2", {}, s.name), el("span.state", { dataset: { state: s.state } }, s.state)),
    el("p.meta", {}, `scenario ${s.scenario} · ${s.uavs.length} UAVs · sim `, el("span.simtime", { title: "simulation time (mission clock)" }, clock(s.sim_time_s)),
      ` · ×${s.time_scale} · ${s.transport}${s.practice ? " · practice" : ""} · owner ${s.owner}`),
    s.error ? el("p.error", {}, s.error) : null,
    el("table.positions", { "aria-label": `positions of session ${s.id}` },
      el("thead", {}, el("tr", {}, el("th", {}, "UAV"), el("th", {}, "Vehicle operator"), el("th", {}, "Sensor operator"))),
      el("tbody", {}, s.uavs.map((id) => el("tr", { dataset: { uavId: id } }, el("th", { scope: "row" }, `UAV ${id}`),
        seat(s, "vehicle_operator", id), seat(s, "sensor_operator", id))))),
    el("p.meta", {}, others.length ? `Also here: ${others.join(", ")}` : ""),
    el("div.row", {}, joinOther,
      isCommand(user.role) && open ? el("a.button.primary", { href: `/hci/${s.id}` }, "Open mission command") : null,
      resumeButton(s), replayLink(s)));
}

/** Every session that was started has a recording (also after a restart of the server). */
const recorded = (s) => s.state !== "created";

function replayLink(s) {
  if (!recorded(s)) return null;
  const running = s.state === "running" || s.state === "paused";
  return el("a.button.replay-link", { href: `/replay/${s.id}`, dataset: { replay: s.id },
    "aria-label": `${running ? "Replay so far" : "Replay"} of session ${s.id} (${s.name})` }, running ? "Replay so far" : "Replay");
}

let shownPast = "";
/** Sessions of before a restart of the server: only their recordings remain. */
async function refreshPast(current) {
  let history = [];
  try {
    history = await get("/api/sessions/history");
  } catch {
    return;
  }
  const ids = new Set(current.map((s) => s.id));
  const past = history.filter((r) => !ids.has(r.id) && recorded(r)).sort((a, b) => b.id - a.id);
  const sig = JSON.stringify(past.map((r) => [r.id, r.state]));
  if (sig === shownPast) return;
  shownPast = sig;
  let box = $("#past-sessions");
  if (!box) {
    box = el("section#past-sessions.card", { "aria-label": "past sessions" });
    $("#sessions").after(box);
  }
  box.hidden = !past.length;
  box.replaceChildren(el("h2", {}, "Past sessions"),
    el("p.meta", {}, "Sessions of before the server restarted: their recordings can be replayed;"
      + " an interrupted one can be resumed from its last checkpoint."),
    el("table.list", { "aria-label": "past sessions" },
      el("thead", {}, el("tr", {}, el("th", {}, "#"), el("th", {}, "Name"), el("th", {}, "Scenario"), el("th", {}, "State"), el("th", {}, "Sim time"), el("th", {}, ""))),
      el("tbody", {}, past.map((r) => el("tr", { dataset: { sessionId: r.id, state: r.state } },
        el("td", {}, r.id), el("td", {}, r.name), el("td", {}, r.scenario),
        el("td", {}, el("span.state", { dataset: { state: r.state } }, r.state)), el("td", {}, clock(r.sim_time_s)),
        el("td", {}, resumeButton(r), replayLink(r)))))));
}

/** An interrupted session (the server went down under it) or one in error (its data-link server
 * could not be restarted) resumes from its last checkpoint. */
function resumeButton(r) {
  if (r.state !== "interrupted" && r.state !== "error") return null;
  const practice = r.params?.practice ?? r.practice;
  if (!has(user.role, "control_session") && !(practice && r.owner === user.name)) return null;
  return el("button.primary", { type: "button", dataset: { resume: r.id },
    "aria-label": `Resume session ${r.id} (${r.name}) from its last checkpoint at ${clock(r.sim_time_s)}`,
    onclick: async () => {
      const msg = $("#lobby-message");
      try {
        await post(`/api/sessions/${r.id}/resume`);
        shownPast = "";
        refresh();
      } catch (err) {
        msg.textContent = `Cannot resume: ${err.reason}`;
        msg.hidden = false;
      }
    } }, "Resume");
}

async function refresh() {
  let sessions = [];
  try {
    sessions = await get("/api/sessions");
  } catch (err) {
    if (err instanceof ApiError && err.status === 403) {
      $("#sessions").replaceChildren(el("p.notice", {}, err.reason));
      return;
    }
    throw err;
  }
  refreshPast(sessions);
  const list = $("#sessions");
  const sig = JSON.stringify(sessions.map((s) => ({ ...s, sim_time_s: 0 })));
  if (sig === shown) {
    for (const s of sessions) {
      const t = list.querySelector(`[data-session-id="${s.id}"] .simtime`);
      if (t) t.textContent = clock(s.sim_time_s);
    }
    return;
  }
  shown = sig;
  list.replaceChildren(...(sessions.length ? sessions.map(card) : [el("p.muted", {}, "No sessions yet.")]));
}

function practiceForm() {
  const scenario = el("select", { id: "practice-scenario" });
  get("/api/sessions/scenarios").then((names) => scenario.replaceChildren(...names.map((n) => el("option", { value: n }, n))));
  const form = el("form.inline", { onsubmit: async (ev) => {
    ev.preventDefault();
    try {
      const s = await post("/api/sessions", { scenario: scenario.value, practice: true, name: `practice of ${user.name}` });
      await post(`/api/sessions/${s.id}/start`);
      refresh();
    } catch (err) {
      $("#lobby-message").textContent = err.reason;
      $("#lobby-message").hidden = false;
    }
  } }, field("Scenario", scenario), el("button", { type: "submit" }, "New practice session"));
  return form;
}

async function main() {
  user = await me();
  $("#user").replaceChildren(userBadge(user));
  $("#logout").addEventListener("click", logout);
  if (has(user.role, "control_session") || has(user.role, "manage_users")) $("#instructor-link").hidden = false;
  if (has(user.role, "create_session") && !has(user.role, "control_session")) {
    $("#practice").append(el("h2", {}, "Practice on your own"), practiceForm());
    $("#practice").classList.add("card");
  }
  await refresh();
  setInterval(() => refresh().catch(() => {}), 2000);
  document.body.dataset.ready = "true";
}

main();
