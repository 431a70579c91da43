// Instructor / mission commander console: session control, positions, formation waypoints to
// the swarm, injected events, and ground truth beside the GCS picture.

import { api, get, hasRoute, post } from "./api.js";
import { AckLog, clock, el, field, reallyDo } from "./ui.js";
import { label, parseSeat, seatKey } from "./roles.js";

const numberInput = (attrs) => el("input", { type: "number", inputmode: "decimal", ...attrs });

function sessionControl(ctx, acks) {
  const scale = numberInput({ name: "time_scale", min: 0.1, max: 1000, step: "any", value: "1" });
  const buttons = {};
  const act = (name) => el("button", { type: "button", dataset: { action: name }, onclick: () => {
    if (name === "stop" && !reallyDo(`Stop session ${ctx.sid}? A stopped session cannot be resumed.`)) return;
    acks.run(`session ${name}`, post(`/api/sessions/${ctx.sid}/${name}`));
  } }, name[0].toUpperCase() + name.slice(1));
  for (const a of ["start", "pause", "resume", "stop"]) buttons[a] = act(a);
  const setScale = () => acks.run(`time scale ${scale.value}×`, api("PUT", `/api/sessions/${ctx.sid}/time_scale`, { time_scale: Number(scale.value) }));
  let scaleShown = null;
  const node = el("fieldset", {}, el("legend", {}, "Session"),
    el("div.row", {}, Object.values(buttons)),
    el("div.row", {}, field("Time scale ×", scale), el("button", { type: "button", onclick: setScale }, "Set time scale")));
  const allowed = { created: ["start", "stop"], running: ["pause", "stop"], paused: ["resume", "stop"] };
  const control = {
    node,
    update(s) {
      for (const [a, b] of Object.entries(buttons)) b.disabled = !(allowed[s.state] || []).includes(a);
      if (s.time_scale !== undefined && scaleShown !== s.time_scale && document.activeElement !== scale) { scale.value = s.time_scale; scaleShown = s.time_scale; }
    },
  };
  control.update(ctx.session ? ctx.session() : {}); // no button before the first picture says so
  return control;
}

/** A warning when an assignment answered 200 but control did not follow (or the server said so). */
function assignWarning(answer) {
  if (!answer) return "";
  const notes = [];
  if (typeof answer.result === "string" && !["ok", "granted", "assigned", "pending"].includes(answer.result)) notes.push(answer.result);
  for (const c of answer.control || []) {
    if (["granted", "pending"].includes(c.result) || notes.includes(c.result)) continue;
    notes.push(c.result);
  }
  return notes.join("; ");
}

function positionsPanel(ctx, acks) {
  const table = el("tbody");
  const user = el("select", { name: "assign_user" });
  const position = el("select", { name: "assign_position" },
    ["vehicle_operator", "sensor_operator", "observer", "planner"].map((p) => el("option", { value: p }, label(p))));
  const uav = el("select", { name: "assign_uav" }, ctx.scene.uavs.map((u) => el("option", { value: u.id }, u.name)));
  const loadUsers = async () => {
    try {
      const users = await get("/api/users");
      user.replaceChildren(...users.filter((u) => !u.disabled).map((u) => el("option", { value: u.name }, `${u.name} (${label(u.role)})`)));
    } catch {
      user.replaceChildren(el("option", { value: "" }, "(cannot list users)"));
    }
  };
  const assignBtn = el("button", { type: "button", dataset: { busy: "false" }, onclick: () => assign() }, "Assign position");
  const assign = async () => {
    if (assignBtn.dataset.busy === "true") return;
    const per = ["vehicle_operator", "sensor_operator"].includes(position.value);
    assignBtn.dataset.busy = "true";
    assignBtn.disabled = true;
    assignBtn.textContent = "Assigning…";
    try {
      const what = `assign ${user.value} → ${label(position.value)}${per ? ` ${uav.value}` : ""}`;
      const answer = await acks.run(what,
        post(`/api/sessions/${ctx.sid}/assign`, { user: user.value, position: position.value, uav_id: per ? Number(uav.value) : null }),
        { pending: per ? "handing over control of the UAV…" : true, warn: assignWarning });
      if (answer && answer.previous) acks.add(what, "ok", `${answer.previous} lost the seat`);
    } finally {
      assignBtn.dataset.busy = "false";
      assignBtn.disabled = false;
      assignBtn.textContent = "Assign position";
    }
  };
  const assignForm = el("div", { hidden: true }, el("div.row", {}, field("User", user), field("Position", position), field("UAV", uav)),
    assignBtn);
  const assignNote = el("p.hint", {}, "Reassign: release a seat here, then grant a trainee's request (Handoff) or let them join from the lobby.");
  hasRoute("/api/sessions/{session_id}/assign").then((ok) => {
    if (ok) {
      assignForm.hidden = false;
      assignNote.hidden = true;
      loadUsers();
    }
  }).catch(() => {});
  const release = (kind, id, holder) => acks.run(`release ${label(kind)} of UAV ${id} (${holder})`,
    post(`/api/sessions/${ctx.sid}/uavs/${id}/handoff`, { action: "release", position: kind }));
  const node = el("fieldset", {}, el("legend", {}, "Positions"),
    el("table.compact", { "aria-label": "positions" },
      el("thead", {}, el("tr", {}, el("th", {}, "UAV"), el("th", {}, "Vehicle op"), el("th", {}, "Sensor op"))), table),
    el("p.others"), assignForm, assignNote);
  let sig = "";
  return {
    node,
    update(s) {
      const next = JSON.stringify(s.positions);
      if (next === sig) return;
      sig = next;
      const seat = (p, id) => {
        const h = s.positions[seatKey(p, id)];
        if (!h) return el("td.muted", {}, "free");
        return el("td", {}, h, " ", el("button.small", { type: "button", "aria-label": `release ${label(p)} of UAV ${id}`, onclick: () => release(p, id, h) }, "✕"));
      };
      table.replaceChildren(...ctx.scene.uavs.map((u) => el("tr", { dataset: { uavId: u.id } },
        el("td", {}, u.name), seat("vehicle_operator", u.id), seat("sensor_operator", u.id))));
      const others = Object.entries(s.positions).filter(([k]) => ["observer", "planner"].includes(parseSeat(k).position))
        .map(([k, v]) => `${v} (${label(parseSeat(k).position)})`);
      node.querySelector(".others").textContent = others.length ? `Also: ${others.join(", ")}` : "";
    },
  };
}

function formationPanel(ctx, acks) {
  const forms = ctx.scene.formations;
  const formation = el("select", { name: "formation" }, forms.map((f) => el("option", { value: f.id }, `${f.id} (${f.slots.length} UAVs)`)));
  const source = el("select", { name: "formation_route" },
    ctx.scene.routes.map((r) => el("option", { value: r.id }, `route ${r.id}: ${r.name}`)),
    el("option", { value: "drawn" }, "drawn on the map"));
  const speed = numberInput({ name: "formation_speed", min: 6, max: 99, step: "any", value: "30" });
  const laps = numberInput({ name: "formation_laps", min: 1, max: 100, value: "1" });
  const closed = el("input", { type: "checkbox", name: "formation_closed" });
  const drawn = [];
  const drawBtn = el("button.tool", { type: "button", "aria-pressed": "false", onclick: () => {
    const on = drawBtn.getAttribute("aria-pressed") !== "true";
    if (on) { drawn.length = 0; source.value = "drawn"; }
    ctx.tool(on ? "formation" : null, on ? (lon, lat) => { drawn.push([lon, lat]); ctx.map.drawDraft(drawn); } : null);
  } }, "Draw formation route");
  ctx.onTool((name) => drawBtn.setAttribute("aria-pressed", String(name === "formation")));
  const sendIt = () => {
    const wps = source.value === "drawn" ? drawn : ctx.scene.routes.find((r) => r.id === source.value)?.waypoints || [];
    const route = ctx.scene.routes.find((r) => r.id === source.value);
    acks.run(`formation ${formation.value} along ${source.value}`, post(`/api/sessions/${ctx.sid}/formation`, {
      waypoints: wps, formation: formation.value || null, speed_mps: Number(speed.value) || 30,
      closed: closed.checked || Boolean(route?.closed), laps: Number(laps.value) || 1,
    })).then((a) => { if (a && source.value === "drawn") { ctx.tool(null); ctx.map.drawDraft([]); } });
  };
  if (!forms.length) return { node: el("fieldset", {}, el("legend", {}, "Formation"), el("p.muted", {}, "This scenario has no formation.")) };
  return {
    node: el("fieldset", {}, el("legend", {}, "Formation waypoints to the swarm"),
      el("div.row", {}, field("Formation", formation), field("Route", source)),
      el("div.row", {}, drawBtn, field("Speed m/s", speed), field("Laps", laps), field("Closed loop", closed)),
      el("button.primary", { type: "button", onclick: sendIt }, "Send formation")),
  };
}

/** The server's limits of each inject field (routers/commands.py Inject* models): name → what
 * the operator is told, from the 422's bound (pydantic's ctx: ge/gt/le/lt). */
const INJECT_FIELDS = {
  east_mps: (b) => `wind speed must be ≤ ${b} m/s (the server takes at most ${b} m/s towards the east or north)`,
  north_mps: (b) => `wind speed must be ≤ ${b} m/s (the server takes at most ${b} m/s towards the east or north)`,
  radius_m: (b, e) => (e.type === "greater_than" ? "obstacle radius must be more than 0 m" : `obstacle radius must be ≤ ${b} m`),
  velocity_east_mps: (b) => `obstacle speed towards the east must be within ±${b} m/s`,
  velocity_north_mps: (b) => `obstacle speed towards the north must be within ±${b} m/s`,
  lon_deg: () => "the point's longitude must be within −180…180° (pick the point on the map)",
  lat_deg: () => "the point's latitude must be within −90…90° (pick the point on the map)",
};

/** A 422 of the inject endpoint in the operator's words ("wind speed must be ≤ 60 m/s"); other
 * refusals keep the server's reason. */
export function injectReason(err) {
  const list = err && err.status === 422 && Array.isArray(err.detail?.detail) ? err.detail.detail : null;
  if (!list) return err?.reason || String(err);
  const said = list.map((e) => {
    const name = (e.loc || []).at(-1);
    const c = e.ctx || {};
    const bound = Math.abs(Number(c.le ?? c.lt ?? c.ge ?? c.gt));
    const say = INJECT_FIELDS[name];
    return say ? say(Number.isFinite(bound) ? bound : "?", e) : `${(e.loc || []).slice(2).join(".") || name}: ${e.msg}`;
  });
  return [...new Set(said)].join("; ");
}

function injectPanel(ctx, acks) {
  const kind = el("select", { name: "inject_kind" },
    [["obstacle", "moving / pop-up obstacle"], ["target", "new target"], ["link_down", "comm link down"],
      ["link_up", "comm link up"], ["uav_lost", "UAV lost"], ["wind", "wind"]].map(([v, t]) => el("option", { value: v }, t)));
  const lon = numberInput({ name: "inject_lon", step: "any", placeholder: "lon °" });
  const lat = numberInput({ name: "inject_lat", step: "any", placeholder: "lat °" });
  // the server's bounds (InjectObstacle): 0 < radius ≤ 20000 m, velocities within ±100 m/s
  const radius = numberInput({ name: "inject_radius", min: 1, max: 20000, step: "any", value: "600" });
  const ve = numberInput({ name: "inject_ve", min: -100, max: 100, step: "any", value: "0" });
  const vn = numberInput({ name: "inject_vn", min: -100, max: 100, step: "any", value: "0" });
  const uavOptions = () => ctx.scene.uavs.map((u) => el("option", { value: u.id }, u.name));
  const linkA = el("select", { name: "inject_link_a" }, uavOptions());
  const linkB = el("select", { name: "inject_link_b" }, el("option", { value: "0" }, "GCS"), uavOptions());
  const lostUav = el("select", { name: "inject_lost_uav" }, uavOptions());
  const pick = el("button.tool", { type: "button", "aria-pressed": "false", onclick: () => {
    const on = pick.getAttribute("aria-pressed") !== "true";
    ctx.tool(on ? "inject" : null, on ? (x, y) => { lon.value = x.toFixed(5); lat.value = y.toFixed(5); ctx.tool(null); } : null);
  } }, "Pick point on map");
  ctx.onTool((name) => pick.setAttribute("aria-pressed", String(name === "inject")));
  const point = el("div.row", {}, pick, field("Lon °", lon), field("Lat °", lat));
  const obstacle = el("div.row", {}, field("Radius m", radius), field("East m/s", ve), field("North m/s", vn));
  const link = el("div.row", {}, field("Link from", linkA), field("to", linkB));
  const lost = el("div.row", {}, field("UAV", lostUav));
  const windSpeed = numberInput({ name: "inject_wind_speed", min: 0, max: 60, step: "any", value: "10" });
  const windFrom = numberInput({ name: "inject_wind_from", min: 0, max: 359, step: 1, value: "270" });
  const wind = el("div.row", {}, field("Wind m/s", windSpeed), field("From °", windFrom, "0 m/s: calm"));
  const show = () => {
    const k = kind.value;
    point.hidden = !["obstacle", "target"].includes(k);
    obstacle.hidden = k !== "obstacle";
    link.hidden = !["link_down", "link_up"].includes(k);
    lost.hidden = k !== "uav_lost";
    wind.hidden = k !== "wind";
  };
  kind.addEventListener("change", show);
  show();
  /** The first value outside its input's min/max, said as the operator typed it, or "". */
  const outOfRange = (checks) => {
    for (const [input, say] of checks) {
      const v = Number(input.value);
      if (input.value !== "" && (!Number.isFinite(v) || v < Number(input.min) || v > Number(input.max))) return say(input);
    }
    return "";
  };
  const inject = () => {
    const k = kind.value;
    let body = { kind: k };
    if (k === "obstacle" || k === "target") {
      if (lon.value === "" || lat.value === "") return acks.add(`inject ${k}`, "refused", "pick a point on the map");
      body = { ...body, lon_deg: Number(lon.value), lat_deg: Number(lat.value) };
      if (k === "obstacle") {
        const bad = outOfRange([
          [radius, (i) => `obstacle radius must be more than 0 and ≤ ${i.max} m`],
          [ve, (i) => `obstacle speed towards the east must be within ±${i.max} m/s`],
          [vn, (i) => `obstacle speed towards the north must be within ±${i.max} m/s`],
        ]);
        if (bad) return acks.add(`inject ${k}`, "refused", bad);
        Object.assign(body, { radius_m: Number(radius.value) || 600, velocity_east_mps: Number(ve.value) || 0, velocity_north_mps: Number(vn.value) || 0 });
      }
    } else if (k === "uav_lost") {
      body.uav = Number(lostUav.value);
    } else if (k === "wind") {
      const bad = outOfRange([
        [windSpeed, (i) => `wind speed must be ${i.min}–${i.max} m/s`],
        [windFrom, () => "wind direction (from) must be 0–359°"],
      ]);
      if (bad) return acks.add("inject wind", "refused", bad);
      // the air moves towards (from + 180°): east and north components of that motion
      const v = Number(windSpeed.value) || 0;
      const to = ((Number(windFrom.value) || 0) + 180) * Math.PI / 180;
      body = { ...body, east_mps: v * Math.sin(to), north_mps: v * Math.cos(to) };
    } else {
      if (linkA.value === linkB.value) return acks.add(`inject ${k}`, "refused", "a link joins two different ends");
      body.uavs = [Number(linkA.value), Number(linkB.value)];
    }
    const sent = post(`/api/sessions/${ctx.sid}/inject`, body).catch((err) => {
      err.reason = injectReason(err);
      throw err;
    });
    acks.run(`inject ${k}`, sent, { quiet: true }).then((r) => {
      if (r && !Array.isArray(r)) acks.add(`inject ${r.kind} at sim ${clock(r.t_s ?? 0)}`, "accepted", r.detail || r.id || "");
    });
  };
  return {
    node: el("fieldset", {}, el("legend", {}, "Inject events"), field("Event", kind), point, obstacle, link, lost, wind,
      el("button.primary", { type: "button", onclick: inject }, "Inject")),
  };
}

function truthPanel(ctx) {
  const show = el("input", { type: "checkbox", name: "show_truth", checked: true, dataset: { keepEnabled: "true" } });
  show.addEventListener("change", () => {
    const layer = ctx.map.layers.truth;
    if (show.checked) layer.addTo(ctx.map.map); else layer.remove();
  });
  const out = el("dl.kv");
  return {
    node: el("fieldset", {}, el("legend", {}, "Ground truth"), field("Show true positions (ghosts) and unfound targets", show), out),
    update(pic) {
      const t = pic.truth;
      const s = pic.search;
      const found = (pic.targets || []).length;
      const total = t ? t.targets.length : "?";
      const lost = t ? t.uavs.filter((u) => !u.alive).map((u) => u.id) : [];
      out.replaceChildren(
        el("dt", {}, "Coverage GCS / truth"), el("dd", {}, `${Math.round((s?.progress || 0) * 100)} % / ${t ? Math.round(t.coverage_fraction * 100) : "–"} %`),
        el("dt", {}, "Targets found"), el("dd", {}, `${found} of ${total}`),
        el("dt", {}, "UAVs lost (truth)"), el("dd", {}, lost.length ? lost.join(", ") : "none"),
      );
    },
  };
}

export function commanderConsole(root, ctx) {
  const logRoot = el("div");
  const acks = new AckLog(logRoot);
  const parts = [sessionControl(ctx, acks), positionsPanel(ctx, acks), formationPanel(ctx, acks), injectPanel(ctx, acks), truthPanel(ctx)];
  root.append(...parts.map((p) => p.node), logRoot);
  const summary = ctx.session ? ctx.session() : null;
  if (summary?.positions) parts[1].update(summary);
  return {
    update(pic) {
      for (const p of parts) {
        if (!p.update) continue;
        if (p === parts[parts.length - 1]) p.update(pic); else p.update(pic.session);
      }
    },
  };
}
