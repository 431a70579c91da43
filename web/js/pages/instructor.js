// The instructor page: create sessions with their initial parameters, run them (start, pause,
// resume, stop, time scale), and manage users (list, add, change role, reset password,
// disable / enable, delete).

import { api, get, logout, me, post } from "../api.js";
import { ROLES, has, label } from "../roles.js";
import { $, AckLog, clock, el, field, reallyDo, userBadge } from "../ui.js";

let acks = null;
/** Where a generated password is shown, once: cleared by the next action of any kind. */
const secret = {
  node: null,
  show(text) {
    this.node.textContent = text;
    this.node.hidden = false;
  },
  clear() {
    if (!this.node) return;
    this.node.textContent = "";
    this.node.hidden = true;
  },
};

/** The outcomes log; every action it logs first clears a password shown before. */
class Outcomes extends AckLog {
  run(...args) {
    secret.clear();
    return super.run(...args);
  }
}
const optNum = (input) => (input.value === "" ? null : Number(input.value));

function createForm() {
  const scenario = el("select", { name: "scenario" });
  get("/api/sessions/scenarios").then((names) => scenario.replaceChildren(...names.map((n) => el("option", { value: n }, n))));
  const name = el("input", { name: "name", maxlength: 80, placeholder: "e.g. Morning search drill" });
  const n = el("input", { type: "number", name: "n_uavs", min: 1, max: 64, placeholder: "all" });
  // step "any": every value in [min, max] validates (a step counts from min: 0.1 + k·0.5 ≠ 1)
  const cruise = el("input", { type: "number", name: "cruise_mps", min: 6, max: 99, step: "any", placeholder: "scenario" });
  const sensor = el("input", { type: "number", name: "sensor_radius_m", min: 11, max: 19999, step: "any", placeholder: "scenario" });
  const scale = el("input", { type: "number", name: "time_scale", min: 0.1, max: 1000, step: "any", value: "1" });
  const transport = el("select", { name: "transport" }, el("option", { value: "inproc" }, "in-process bus"), el("option", { value: "xmpp" }, "XMPP (Prosody)"));
  const rate = el("input", { type: "number", name: "telemetry_rate_hz", min: 0.2, max: 20, step: "any", placeholder: "scenario" });
  const latency = el("input", { type: "number", name: "link_latency_s", min: 0, max: 5, step: "any", placeholder: "scenario" });
  const loss = el("input", { type: "number", name: "link_loss", min: 0, max: 0.99, step: "any", placeholder: "scenario" });
  const practice = el("input", { type: "checkbox", name: "practice" });
  const startNow = el("input", { type: "checkbox", name: "start_now", checked: true });
  const submit = async (ev) => {
    ev.preventDefault();
    const body = {
      scenario: scenario.value, name: name.value, n_uavs: optNum(n), cruise_mps: optNum(cruise),
      sensor_radius_m: optNum(sensor), time_scale: Number(scale.value) || 1, transport: transport.value,
      practice: practice.checked, telemetry_rate_hz: optNum(rate), link_latency_s: optNum(latency), link_loss: optNum(loss),
    };
    const s = await acks.run(`create session ${body.name || body.scenario}`, post("/api/sessions", body));
    if (s && startNow.checked) await acks.run(`start session ${s.id}`, post(`/api/sessions/${s.id}/start`));
    refreshSessions();
  };
  return el("form#create-session", { onsubmit: submit },
    el("div.grid", {}, field("Scenario", scenario), field("Name", name), field("Number of UAVs", n),
      field("Cruise speed m/s", cruise), field("Sensor radius m", sensor), field("Time scale ×", scale),
      field("Data link", transport), field("Telemetry rate Hz", rate), field("Link latency s", latency),
      field("Telemetry loss (0–1)", loss), field("Practice session", practice), field("Start at once", startNow)),
    el("button.primary", { type: "submit" }, "Create session"));
}

const ACTIONS = { start: ["created"], pause: ["running"], resume: ["paused"], stop: ["created", "running", "paused"] };

/** One session's row, updated in place (a time scale being typed survives the refresh). */
function sessionRow(first) {
  let s = first;
  const scale = el("input", { type: "number", min: 0.1, max: 1000, step: "any", value: String(s.time_scale), "aria-label": `time scale of session ${s.id}` });
  let shownScale = s.time_scale;
  let edited = false; // typed but not yet set: the server's value does not overwrite it
  const mark = (on) => { edited = on; scale.classList.toggle("unsaved", on); };
  scale.addEventListener("input", () => mark(true));
  const act = (a) => el("button", { type: "button", dataset: { action: a }, onclick: async () => {
    if (a === "stop" && !reallyDo(`Stop session ${s.id} (${s.name})? A stopped session cannot be resumed.`)) return;
    await acks.run(`${a} session ${s.id}`, post(`/api/sessions/${s.id}/${a}`));
    refreshSessions();
  } }, a);
  const buttons = Object.keys(ACTIONS).map(act);
  const replay = el("span");
  const cells = { state: el("span.state"), time: el("td"), seats: el("td") };
  const setScale = el("button", { type: "button", onclick: async () => {
    const ok = await acks.run(`time scale ${scale.value}× for session ${s.id}`, api("PUT", `/api/sessions/${s.id}/time_scale`, { time_scale: Number(scale.value) }));
    if (ok) mark(false);
    refreshSessions();
  } }, "Set");
  scale.addEventListener("keydown", (ev) => { if (ev.key === "Enter") setScale.click(); });
  const tr = el("tr", { dataset: { sessionId: s.id } },
    el("td", {}, s.id), el("td", {}, el("a", { href: `/hci/${s.id}` }, s.name)), el("td", {}, s.scenario),
    el("td", {}, cells.state), cells.time, cells.seats,
    el("td.actions", {}, buttons, replay), el("td", {}, scale, setScale));
  let replayShown = false;
  const update = (next) => {
    s = next;
    tr.dataset.state = s.state;
    cells.state.dataset.state = s.state;
    cells.state.textContent = s.state;
    cells.time.textContent = clock(s.sim_time_s);
    cells.seats.textContent = String(Object.keys(s.positions).length);
    for (const b of buttons) b.disabled = !ACTIONS[b.dataset.action].includes(s.state);
    if ((s.state !== "created") !== replayShown) { // a started session records: link its replay
      replayShown = s.state !== "created";
      replay.replaceChildren(...[replayLinks(s)].filter(Boolean));
    }
    const typing = edited || document.activeElement === scale;
    if (!typing && shownScale !== s.time_scale) { scale.value = String(s.time_scale); shownScale = s.time_scale; }
  };
  update(s);
  return { tr, update };
}

/** Replay and review of a session that was started (every started session records). */
function replayLinks(s) {
  if (s.state === "created") return null;
  return el("span.replay-links", {},
    el("a", { href: `/replay/${s.id}`, dataset: { replay: s.id }, "aria-label": `Replay session ${s.id}` }, "Replay"), " ",
    el("a", { href: `/api/sessions/${s.id}/recording/aar.html`, target: "_blank", rel: "noopener", dataset: { review: s.id },
      "aria-label": `After-action review of session ${s.id}` }, "Review"));
}

const rows = new Map(); // session id → {tr, update}
async function refreshSessions() {
  const sessions = await get("/api/sessions");
  const body = $("#session-rows");
  const seen = new Set();
  for (const s of sessions) {
    seen.add(s.id);
    const row = rows.get(s.id);
    if (row) row.update(s); else rows.set(s.id, sessionRow(s));
  }
  for (const id of [...rows.keys()]) if (!seen.has(id)) { rows.get(id).tr.remove(); rows.delete(id); }
  // move rows only when the order changed (moving a row would take the focus from its input)
  sessions.forEach((s, i) => {
    const tr = rows.get(s.id).tr;
    if (body.children[i] !== tr) body.insertBefore(tr, body.children[i] || null);
  });
  refreshPast(sessions).catch(() => {});
}

let shownPast = "";
/** Sessions of before a restart of the server (only their recordings remain). */
async function refreshPast(current) {
  const ids = new Set(current.map((s) => s.id));
  const past = (await get("/api/sessions/history")).filter((r) => !ids.has(r.id) && r.state !== "created")
    .sort((a, b) => b.id - a.id);
  const sig = JSON.stringify(past.map((r) => [r.id, r.state]));
  if (sig === shownPast) return;
  shownPast = sig;
  let box = $("#past-sessions");
  if (!box) {
    box = el("div#past-sessions");
    $("#sessions-panel").append(box);
  }
  box.replaceChildren(...(past.length ? [el("h3", {}, "Past sessions (recordings)"),
    el("table.list", { "aria-label": "past sessions" },
      el("thead", {}, el("tr", {}, el("th", {}, "#"), el("th", {}, "Name"), el("th", {}, "Scenario"), el("th", {}, "State"), el("th", {}, "Sim time"), el("th", {}, ""))),
      el("tbody", {}, past.map((r) => el("tr", { dataset: { sessionId: r.id, state: r.state } },
        el("td", {}, r.id), el("td", {}, r.name), el("td", {}, r.scenario),
        el("td", {}, el("span.state", { dataset: { state: r.state } }, r.state)), el("td", {}, clock(r.sim_time_s)),
        el("td", {}, replayLinks(r))))))] : []));
}

function roleSelect(value, attrs = {}) {
  const s = el("select", attrs, ROLES.map((r) => el("option", { value: r }, label(r))));
  s.value = value;
  return s;
}

const MIN_PASSWORD = 8; // security.MIN_PASSWORD_LEN

/** Reset a password: to the one typed, or (`typed` null) to one the server generates, shown
 * once. */
async function resetPassword(u, typed) {
  const pw = typed === null ? "" : typed.value;
  if (typed !== null && pw.length < MIN_PASSWORD) {
    secret.clear();
    acks.add(`reset password of ${u.name}`, "refused", `type a password of at least ${MIN_PASSWORD} characters (or generate one)`);
    return;
  }
  const ends = u.name === meName ? "You will be signed out everywhere." : "Their current sign-ins end.";
  if (!reallyDo(`Reset the password of ${u.name}? ${ends}`)) return;
  const body = pw ? { password: pw } : { reset_password: true };
  const r = await acks.run(`reset password of ${u.name}`, api("PATCH", `/api/users/${encodeURIComponent(u.name)}`, body));
  if (!r) return;
  if (typed !== null) typed.value = "";
  if (r.generated_password) secret.show(`New password for ${r.name} (shown once): ${r.generated_password}`);
  else acks.add(`password of ${u.name}`, "ok", "set to the password typed");
}

function userRow(u, meName) {
  const role = roleSelect(u.role, { "aria-label": `role of ${u.name}` });
  role.addEventListener("change", async () => {
    await acks.run(`${u.name} becomes ${label(role.value)}`, api("PATCH", `/api/users/${encodeURIComponent(u.name)}`, { role: role.value }));
    refreshUsers();
  });
  const del = el("button.danger", { type: "button", disabled: u.name === meName, onclick: async () => {
    if (!confirm(`Delete user ${u.name}?`)) return;
    await acks.run(`delete user ${u.name}`, api("DELETE", `/api/users/${encodeURIComponent(u.name)}`));
    refreshUsers();
  } }, "Delete");
  // reset password: generated by the server (shown once) or typed here
  const typed = el("input", { type: "password", name: `password_of_${u.name}`, autocomplete: "new-password", minlength: MIN_PASSWORD,
    placeholder: `${MIN_PASSWORD}+ characters`, "aria-label": `new password for ${u.name}` });
  const setTyped = el("button", { type: "button", onclick: () => resetPassword(u, typed) }, "Set typed");
  typed.addEventListener("keydown", (ev) => { if (ev.key === "Enter") setTyped.click(); });
  const reset = el("details.reset-password", {}, el("summary", {}, "Reset password"),
    el("div.row", {}, el("button", { type: "button", onclick: () => resetPassword(u, null) }, "Generate new"), " or ", typed, setTyped));
  const toggle = el("button", { type: "button", disabled: u.name === meName, dataset: { action: u.disabled ? "enable" : "disable" }, onclick: async () => {
    const off = !u.disabled;
    if (off && !reallyDo(`Disable ${u.name}? They are signed out and cannot sign in until enabled.`)) return;
    await acks.run(`${off ? "disable" : "enable"} user ${u.name}`, api("PATCH", `/api/users/${encodeURIComponent(u.name)}`, { disabled: off }));
    refreshUsers();
  } }, u.disabled ? "Enable" : "Disable");
  return el("tr", { dataset: { user: u.name, disabled: String(u.disabled) } },
    el("td", {}, u.name, u.disabled ? el("span.badge.status", { title: "cannot sign in" }, "disabled") : null),
    el("td.user-actions", {}, role, el("div.row", {}, toggle, del, reset)));
}

let meName = "";
async function refreshUsers() {
  const users = await get("/api/users");
  $("#user-rows").replaceChildren(...users.map((u) => userRow(u, meName)));
}

function addUserForm() {
  const name = el("input", { name: "new_user_name", required: true, pattern: "[A-Za-z0-9_.\\-]+", autocomplete: "off" });
  const role = roleSelect("vehicle_operator", { name: "new_user_role" });
  const pw = el("input", { type: "password", name: "new_user_password", minlength: 8, autocomplete: "new-password", placeholder: "blank: generate" });
  return el("form#add-user", { onsubmit: async (ev) => {
    ev.preventDefault();
    const body = { name: name.value.trim(), role: role.value };
    if (pw.value) body.password = pw.value;
    const r = await acks.run(`add user ${body.name}`, post("/api/users", body));
    if (r && r.generated_password) secret.show(`Password for ${r.name} (shown once): ${r.generated_password}`);
    if (r) { name.value = ""; pw.value = ""; }
    refreshUsers();
  } }, el("div.row", {}, field("Name", name), field("Role", role), field("Password", pw),
    el("button.primary", { type: "submit" }, "Add user")), secret.node);
}

async function main() {
  const user = await me();
  meName = user.name;
  $("#user").replaceChildren(userBadge(user));
  $("#logout").addEventListener("click", logout);
  acks = new Outcomes($("#acks"));
  secret.node = el("p.generated", { hidden: true, "aria-live": "polite" });
  if (has(user.role, "create_session")) $("#create").append(createForm());
  if (has(user.role, "control_session")) {
    await refreshSessions();
    setInterval(() => refreshSessions().catch(() => {}), 3000);
  } else $("#sessions-panel").hidden = true;
  if (has(user.role, "manage_users")) {
    $("#users").append(addUserForm());
    await refreshUsers();
  } else $("#users-panel").hidden = true;
  document.body.dataset.ready = "true";
}

main();
