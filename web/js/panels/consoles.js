// The HCI's side column: the consoles of the caller's seat (mission command, vehicle, sensor
// output and payload), health, comms and handoff, rebuilt when the seat changes; the map tool
// they arm (one at a time) and the closing of their controls once the session has ended.
//
// Store keys: seat (the caller's {kind, uav} or null) → rebuild; session → handoff requests and
// the ended state; picture and selection → the consoles' displays; tool ({name, fn} or null: what
// a map click does); focus and selection are set here for an operator's own UAV.

import { get } from "../api.js";
import { commanderConsole } from "../commander.js";
import { mountComms } from "../comms.js";
import { handoffPanel } from "../handoff.js";
import { has, isCommand } from "../roles.js";
import { sensorConsole } from "../sensor.js";
import { SensorView } from "../sensorview.js";
import { $, AckLog, el } from "../ui.js";
import { vehicleConsole } from "../vehicle.js";
import { mountSensorCamera } from "../view3d.js";
import { panel, select, selectedOf, uavName } from "./situation.js";

/** Session states after which no command is taken (SessionState's ENDED). */
export const ENDED = new Set(["stopped", "finished", "interrupted", "error"]);
/** Consoles whose controls close when the session has ended (display toggles stay). */
const COMMAND_PANELS = "#commander-console, #vehicle-console, #sensor-console, #handoff-panel";

/** The ended session's consoles take no commands: disable their controls (and enable them
 * again, those it disabled, when it runs again). */
function closeCommands(side, ended) {
  for (const c of side.querySelectorAll(`:is(${COMMAND_PANELS}) :is(button, input, select, textarea)`)) {
    if (c.dataset.keepEnabled) continue;
    if (ended) {
      if (!c.disabled) c.dataset.closedByEnd = "true";
      c.disabled = true;
    } else if (c.dataset.closedByEnd) {
      delete c.dataset.closedByEnd;
      c.disabled = false;
    }
  }
}

/** Mount the consoles in `side`; `map` is the page's MissionMap, `health` the health panel's
 * node (placed among the consoles), toast(text, kind) a message over the map. */
export function mountConsoles(side, store, { map, toast, health }) {
  const { sid, user, scene } = store.get();
  const names = (id) => uavName(scene, id);
  const command = isCommand(user.role);
  const ended = () => ENDED.has(store.get().session.state);

  // tools on map clicks: one at a time, every console shows which is armed
  // a point tool (look at, loiter centre) disarms after its click; any tool on Esc
  store.subscribe("tool", (t) => {
    map.setClickTool(t ? t.fn : null);
    $("#tool-hint").textContent = t ? `Click on the map: ${t.name}${t.once ? "" : " (click again to add)"} — Esc to cancel` : "";
  });
  document.addEventListener("keydown", (e) => {
    if (e.key === "Escape" && store.get().tool) store.set({ tool: null });
  });
  let toolListeners = [];
  // the handoff log outlives the consoles: a holder who grants is rebuilt at once
  const handoffLog = { root: el("div") };
  handoffLog.acks = new AckLog(handoffLog.root);
  const ctx = {
    sid, user, scene, map, names, handoffLog, toast,
    session: () => store.get().session,
    get position() { return store.get().seat; },
    target: () => null,
    name: names,
    tool(name, fn, { once = false } = {}) {
      if (!fn) return store.set({ tool: null });
      const run = once ? (...args) => { store.set({ tool: null }); return fn(...args); } : fn;
      store.set({ tool: { name, fn: run, once } });
    },
    onTool(l) { toolListeners.push(store.subscribe("tool", (t) => l(t ? t.name : null))); },
    refresh: () => get(`/api/sessions/${sid}`).then((s) => store.set({ session: s })).catch(() => {}),
  };

  let consoles = [];
  let handoff = null;
  let sensorView = null;
  let comms = null;
  let cam = null;

  function build(pos) {
    ctx.tool(null);
    for (const off of toolListeners) off();
    toolListeners = [];
    consoles = [];
    side.replaceChildren();
    ctx.target = command ? () => selectedOf(store.get()) : () => (pos && pos.uav !== null ? pos.uav : null);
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
        cam = mountSensorCamera(camBox, { sid, user, uav: ctx.target() ?? selectedOf(store.get()) });
      } }, "Open sensor camera");
      side.append(panel("Sensor output", "sensor-output", el("div", {}, canvas, openCam, camBox)));
    } else sensorView = null;
    if (has(user.role, "steer_payload") && (command || pos?.kind === "sensor_operator")) {
      const c = el("div");
      side.append(panel(command ? "Payload (selected UAV)" : "Sensor console", "sensor-console", c, !command));
      consoles.push(sensorConsole(c, ctx, sensorView || new SensorView(document.createElement("canvas"))));
    }
    side.append(panel("Health", "health-panel", health));
    if (comms) comms.close(); // channel rights follow the seat: mount anew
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
    if (held !== null) select(store, held);
    // operators find their own UAV: shown with the area, then followed (a drag stops that)
    const operator = !command && pos !== null && pos.uav !== null;
    map.setFollow(operator);
    store.set({ focus: operator ? pos.uav : null });
  }

  build(store.get().seat);
  store.subscribe("seat", build);
  store.subscribe("session", (session) => {
    if (handoff) handoff.update(session);
    closeCommands(side, ended());
  }, { now: true });
  // operators look at any UAV (the selection drives the displays) but command only theirs
  store.subscribe("selection", ({ uav }) => { if (cam) cam.select(uav); });
  store.subscribe(["picture", "selection"], ([pic, { uav }]) => {
    for (const c of consoles) c.update(pic);
    if (sensorView) sensorView.draw(pic, uav, names);
    if (ended()) closeCommands(side, true); // the consoles' updates re-enable their controls
  });
}
