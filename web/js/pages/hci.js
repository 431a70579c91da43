// The HCI page of one session: the moving map and displays for everyone who may see them, and
// the consoles of the caller's position (vehicle, sensor, commander), rebuilt when it changes.

import { get, logout, me, openLive, post } from "../api.js";
import { commanderConsole } from "../commander.js";
import { mountComms } from "../comms.js";
import { mountSensorCamera, mountView3d } from "../view3d.js";
import { handoffPanel } from "../handoff.js";
import { MissionMap, setTileUrl, tileUrl } from "../map.js";
import { linkLost } from "../meta.js";
import { mapLegend } from "../legend.js";
import { has, isCommand, label } from "../roles.js";
import { sensorConsole } from "../sensor.js";
import { SensorView } from "../sensorview.js";
import { StatesTable, renderHealth } from "../tables.js";
import { $, AckLog, clock, el, field, userBadge } from "../ui.js";
import { vehicleConsole } from "../vehicle.js";

const sid = Number(location.pathname.split("/").filter(Boolean)[1]);
/** Session states after which no command is taken (SessionState's ENDED). */
const ENDED = new Set(["stopped", "finished", "interrupted", "error"]);
/** Ended states an instructor can resume from the last checkpoint (SessionManager). */
const RESUMABLE = new Set(["interrupted", "error"]);
/** Consoles whose controls close when the session has ended (display toggles stay). */
const COMMAND_PANELS = "#commander-console, #vehicle-console, #sensor-console, #handoff-panel";

/** "the vehicle seat of UAV 3", "an observer seat": a position for messages. */
function seatName(pos) {
  if (!pos) return "no seat";
  if (pos.uav !== null) return `the ${pos.kind === "sensor_operator" ? "sensor" : "vehicle"} seat of UAV ${pos.uav}`;
  return `${pos.kind === "observer" ? "an" : "a"} ${label(pos.kind)} seat`;
}

/** A short message over the map that survives the consoles' rebuild (stacked, fades out). */
function toast(text, kind = "ok") {
  const box = $("#toasts");
  const item = el(`p.toast.${kind}`, { role: "status" }, text);
  box.prepend(item);
  while (box.children.length > 3) box.lastChild.remove();
  setTimeout(() => item.remove(), 10_000);
}

/** The caller's position in the session: {kind, uav} from "vehicle_operator:3" → name. */
function positionOf(positions, name) {
  for (const [key, holder] of Object.entries(positions || {})) {
    if (holder !== name) continue;
    const [kind, rest] = key.split(":");
    return { kind, uav: ["vehicle_operator", "sensor_operator"].includes(kind) ? Number(rest) : null };
  }
  return null;
}

function panel(title, id, body, open = true) {
  return el("details.panel", { id, open }, el("summary", {}, title), body);
}

async function main() {
  const user = await me();
  const [scene, summary] = await Promise.all([get(`/api/sessions/${sid}/scene`), get(`/api/sessions/${sid}`)]);
  const names = (id) => scene.uavs.find((u) => u.id === id)?.name || `UAV-${id}`;
  document.title = `${summary.name} — UAS test bed`;
  let latest = { session: summary };
  let selected = null;

  const map = new MissionMap($("#map"), { onSelect: (id) => select(id) });
  map.setScene(scene);
  const table = new StatesTable($("#states"), { onSelect: (id) => select(id), names });

  // map toolbar: follow toggle, tile URL setting
  const follow = el("input", { type: "checkbox", id: "follow-selected" });
  follow.addEventListener("change", () => map.setFollow(follow.checked));
  map.onFollowChange = (on) => { follow.checked = on; };
  const tiles = el("input", { type: "url", id: "tile-url", placeholder: "https://tiles.example/{z}/{x}/{y}.png", value: tileUrl() });
  const saveTiles = el("button", { type: "button", onclick: () => { setTileUrl(tiles.value.trim()); map.applyTiles(); } }, "Apply");
  // the 3D view: mounted on first use (its renderer is costly), over the whole map area; the
  // 2D map's own controls are hidden meanwhile (app.css)
  let v3d = null;
  const pane = $("#view3d-pane");
  const toggle3d = el("button#toggle-3d", { type: "button", "aria-pressed": "false", onclick: () => {
    const on = pane.hidden;
    pane.hidden = !on;
    $(".map-wrap").dataset.view = on ? "3d" : "2d";
    toggle3d.setAttribute("aria-pressed", String(on));
    toggle3d.textContent = on ? "2D map" : "3D view";
    if (on && !v3d) v3d = mountView3d(pane, { sid, user, uav: selected });
    if (!on) map.invalidate();
  } }, "3D view");
  // back to the whole area after following a UAV or zooming in (stops following)
  const showArea = el("button#show-area", { type: "button", onclick: () => { map.setFollow(false); map.fitArea(); } }, "Show area");
  $("#map-tools").append(
    toggle3d,
    showArea,
    el("label.inline", { for: "follow-selected" }, follow, " Follow selected"),
    el("details.tiles", {}, el("summary", {}, "Map settings"), field("Tile URL (optional)", tiles), saveTiles),
  );
  $(".map-wrap").append(mapLegend({ truth: has(user.role, "view_truth") }));

  // tools on map clicks: one at a time, every console shows which is armed
  const toolListeners = [];
  // the handoff log outlives the consoles: a holder who grants is rebuilt at once
  const handoffLog = { root: el("div") };
  handoffLog.acks = new AckLog(handoffLog.root);
  const ctx = {
    sid, user, scene, map, names, handoffLog, toast,
    session: () => latest.session,
    position: null,
    target: () => null,
    name: names,
    tool(name, fn) {
      map.setClickTool(fn || null);
      $("#tool-hint").textContent = fn ? `Click on the map: ${name}` : "";
      for (const l of toolListeners) l(fn ? name : null);
    },
    onTool(l) { toolListeners.push(l); },
    refresh: () => get(`/api/sessions/${sid}`).then((s) => onSession(s)).catch(() => {}),
  };

  const side = $("#side");
  let consoles = [];
  let handoff = null;
  let sensorView = null;
  let comms = null;
  let cam = null;
  let built = "";
  let focusOn = null; // an operator's UAV to show (area + UAV) once its position is known
  const health = el("div#health");

  function build(session) {
    const pos = positionOf(session.positions, user.name);
    const key = JSON.stringify([pos, user.role]);
    if (key === built) return;
    const before = built ? ctx.position : undefined;
    built = key;
    if (before !== undefined) {
      if (before) toast(`You no longer hold ${seatName(before)}.`, pos ? "ok" : "warn");
      if (pos) toast(`You now hold ${seatName(pos)}.`);
    }
    ctx.tool(null);
    toolListeners.length = 0;
    ctx.position = pos;
    consoles = [];
    side.replaceChildren();
    const command = isCommand(user.role);
    ctx.target = command ? () => selected : () => (pos && pos.uav !== null ? pos.uav : null);
    $("#position").textContent = command ? `${label(user.role)} (all UAVs)` : pos ? `${label(pos.kind)}${pos.uav !== null ? ` of ${names(pos.uav)}` : ""}` : "no position";
    document.body.dataset.position = pos ? pos.kind : command ? "commander" : "none";
    if (!command && !pos) {
      side.append(el("p.notice", {}, "You hold no position in this session. ", el("a", { href: "/lobby" }, "Join one in the lobby"), "."));
    }
    if (command) {
      const c = el("div");
      side.append(panel("Mission command", "commander-console", c));
      consoles.push(commanderConsole(c, ctx));
    }
    if (has(user.role, "steer_vehicle") && (command || pos?.kind === "vehicle_operator")) {
      const c = el("div");
      side.append(panel(command ? "Vehicle (selected UAV)" : "Vehicle console", "vehicle-console", c, !command));
      consoles.push(vehicleConsole(c, ctx));
    }
    if (cam) cam.destroy();
    cam = null;
    if (has(user.role, "view_sensor")) {
      const canvas = el("canvas#sensor-canvas", { width: 340, height: 240, role: "img", "aria-label": "sensor output" });
      sensorView = new SensorView(canvas, scene.area[0] || null);
      // the camera through the gimbal (3D, on demand); the projected 2D view stays as the quick look
      const camBox = el("div.sensor-camera");
      const openCam = el("button#open-sensor-camera", { type: "button", onclick: () => {
        openCam.remove();
        cam = mountSensorCamera(camBox, { sid, user, uav: ctx.target() ?? selected });
      } }, "Open sensor camera");
      side.append(panel("Sensor output", "sensor-output", el("div", {}, canvas, openCam, camBox)));
    } else sensorView = null;
    if (has(user.role, "steer_payload") && (command || pos?.kind === "sensor_operator")) {
      const c = el("div");
      side.append(panel(command ? "Payload (selected UAV)" : "Sensor console", "sensor-console", c, !command));
      consoles.push(sensorConsole(c, ctx, sensorView || new SensorView(document.createElement("canvas"))));
    }
    side.append(panel("Health", "health-panel", health));
    if (comms) comms.close();  // channel rights follow the seat: mount anew
    comms = null;
    if (has(user.role, "chat")) {
      const c = el("div");
      side.append(panel("Comms", "comms-section", c));
      comms = mountComms(c, { sid, user });
    }
    if (has(user.role, "request_handoff") || has(user.role, "grant_handoff")) {
      const c = el("div");
      side.append(panel("Handoff", "handoff-panel", c, !command));
      handoff = handoffPanel(c, ctx);
    } else handoff = null;
    const held = ctx.target();
    if (held !== null) select(held);
    // operators find their own UAV: shown with the area, then followed (a drag stops that)
    const operator = !command && pos !== null && pos.uav !== null;
    focusOn = operator ? pos.uav : null;
    map.setFollow(operator);
  }

  // operators look at any UAV (the selection drives the displays) but command only theirs
  function select(id) {
    selected = id;
    map.select(id);
    v3d?.select(id);
    cam?.select(id);
    redraw();
  }

  function holders(session, id) {
    return { vehicle: session.positions[`vehicle_operator:${id}`], sensor: session.positions[`sensor_operator:${id}`] };
  }

  /** A stopped (finished, …) session takes no commands: say so and close the consoles. */
  let ended = false;
  function showEnded(session) {
    const now = ENDED.has(session.state);
    if (now && !ended) ctx.tool(null);
    ended = now;
    document.body.dataset.ended = String(now);
    const banner = $("#ended-banner");
    banner.hidden = !now;
    if (now) {
      const recorded = session.sim_time_s > 0; // a session stopped before it ran has no recording
      const why = session.error ? ` — ${session.error}` : "";
      banner.replaceChildren(`This session has ${session.state === "finished" ? "finished" : `ended (${session.state}${why})`}: commands are closed. `,
        resumeButton(session),
        recorded ? el("a", { href: `/replay/${sid}` }, "Open its replay") : null, recorded ? " · " : null,
        el("a", { href: "/lobby" }, "Lobby"));
    }
    for (const c of side.querySelectorAll(`:is(${COMMAND_PANELS}) :is(button, input, select, textarea)`)) {
      if (c.dataset.keepEnabled) continue;
      if (now) {
        if (!c.disabled) c.dataset.closedByEnd = "true";
        c.disabled = true;
      } else if (c.dataset.closedByEnd) {
        delete c.dataset.closedByEnd;
        c.disabled = false;
      }
    }
    showLink();
  }

  /** An instructor resumes a session in error (or interrupted) from its last checkpoint. */
  function resumeButton(session) {
    if (!RESUMABLE.has(session.state) || !has(user.role, "control_session")) return null;
    const go = el("button#resume-session.primary", { type: "button", dataset: { keepEnabled: "true" },
      onclick: async () => {
        go.disabled = true;
        try {
          await post(`/api/sessions/${sid}/resume`);
          location.reload(); // the resumed session is a new world: a new live picture
        } catch (err) {
          go.disabled = false;
          go.after(el("span.error", {}, ` Cannot resume: ${err.reason || err.message}`));
        }
      } }, "Resume from the last checkpoint");
    return el("span", {}, go, " ");
  }

  // the link status of the topbar, and a banner while the picture shown is not the latest
  let link = { status: "connecting", reason: "" };
  let goodAt = null; // wall time of the last good picture
  function showLink() {
    const node = $("#link-status");
    const { status, reason } = link;
    const over = ended && (status === "open" || status === "closed"); // no live picture to expect
    node.dataset.status = over ? "ended" : status;
    node.textContent = over ? "ended"
      : status === "open" ? "live"
        : status === "unreadable" ? "live · picture unreadable"
          : status === "refused" ? `refused: ${reason}`
            : status === "connecting" ? "connecting…" : "reconnecting…";
    const warn = $("#picture-warning");
    const stale = status === "unreadable" || (status === "closed" && goodAt !== null && !ended);
    warn.hidden = !stale && status !== "refused";
    if (status === "refused") {
      // the stream was refused or ended by the server (a seat given up or handed over): the
      // picture shown stops here; the lobby is where a trainee takes a seat again
      warn.replaceChildren(`⚠ ${reason || "the live picture was refused"} — the picture has stopped. `,
        el("a", { href: "/lobby" }, "Back to the lobby"));
    } else if (stale) {
      const since = goodAt === null ? "" : ` from ${goodAt.toLocaleTimeString([], { hour12: false })}`;
      const what = status === "unreadable" ? `⚠ ${reason || "picture unreadable"}` : "⚠ connection lost, reconnecting";
      warn.textContent = `${what} — showing the last good picture${since} (sim ${clock(latest.t_s)}), not the current one`;
    }
  }

  /** The time scale beside the sim clock ("×10"), and what both mean in its tooltip. */
  function showScale(scale) {
    const x = Number(scale);
    $("#time-scale").textContent = Number.isFinite(x) ? `×${x}` : "";
    $("#sim-clock").title = "Simulation time: the mission clock (min:s) since the session started; it stops while paused."
      + (Number.isFinite(x) ? ` Time scale ×${x}: ${x === 1 ? "sim time runs as fast as the wall clock" : `1 s of wall time is ${x} s of sim time`}.` : "");
  }

  function onSession(session) {
    latest.session = session;
    build(session);
    $("#session-name").textContent = session.name;
    const state = $("#session-state");
    state.textContent = session.state;
    state.dataset.state = session.state;
    $("#sim-time").textContent = clock(session.sim_time_s);
    showScale(session.time_scale);
    if (handoff) handoff.update(session);
    showEnded(session);
    showDataLink(session);
  }

  /** While the session's data link is down (its XMPP server restarting), every role sees it:
   * the positions shown are the last that arrived, and commands answer "data link down". */
  function showDataLink(session) {
    const dl = session.data_link;
    const down = !!dl && !dl.up && !ENDED.has(session.state);
    const node = $("#datalink-banner");
    node.hidden = !down;
    document.body.dataset.datalink = down ? "down" : "up";
    if (down) node.textContent = `⚠ ${dl.reason || "data link down"} — positions are stale; commands get no answer`;
  }

  function redraw() {
    const pic = latest;
    const uavs = pic.uavs || [];
    table.update(uavs, selected);
    renderHealth(health, uavs.find((u) => u.id === selected), scene.uavs.find((u) => u.id === selected), holders(pic.session, selected));
    for (const c of consoles) c.update(pic);
    if (sensorView) sensorView.draw(pic, selected, names);
    if (ended) showEnded(pic.session); // the consoles' updates re-enable their controls
  }

  function onPicture(pic) {
    if (!pic.session) throw new Error("a picture without its session");
    latest = pic;
    goodAt = new Date();
    onSession(pic.session);
    if (pic.t_s !== undefined) $("#sim-time").textContent = clock(pic.t_s);
    $("#phase").textContent = pic.phase || "–";
    $("#coverage").textContent = pic.search ? `${Math.round(pic.search.progress * 100)} %` : "–";
    const lost = (pic.uavs || []).filter(linkLost);
    const warn = $("#stale-warning");
    warn.hidden = !lost.length;
    warn.textContent = lost.length ? `⚠ link lost: ${lost.map((u) => names(u.id)).join(", ")} (stale positions)` : "";
    map.update(pic);
    if (focusOn !== null && map.focusUav(focusOn)) focusOn = null;
    if (selected === null && (pic.uavs || []).length && !ctx.position?.uav) select(pic.uavs[0].id);
    else redraw();
  }

  $("#user").replaceChildren(userBadge(user));
  $("#logout").addEventListener("click", logout);
  if (has(user.role, "control_session")) $("#instructor-link").hidden = false;
  build(summary);
  onSession(summary);
  map.fitArea();
  const rate = Number(new URLSearchParams(location.search).get("rate_hz")) || 4;
  map.animDuration = 1000 / rate;
  openLive(sid, rate, onPicture, (status, reason) => {
    link = { status, reason: reason || "" };
    showLink();
  });
  window.addEventListener("resize", () => map.invalidate());
  document.body.dataset.ready = "true";
}

main().catch((err) => {
  console.warn(err);
  const box = document.getElementById("fatal");
  box.hidden = false;
  box.textContent = `Cannot open session ${sid}: ${err.reason || err.message}`;
});
