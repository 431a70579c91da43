// Vehicle operator console: flight mode, heading/altitude/speed steering, routes (drawn on the
// map or uploaded as XML) and loiter zones, for the UAV the operator holds.

import { api, post } from "./api.js";
import { AckLog, el, field } from "./ui.js";

const numberInput = (attrs) => el("input", { type: "number", inputmode: "decimal", ...attrs });

export function vehicleConsole(root, ctx) {
  const base = () => `/api/sessions/${ctx.sid}/uavs/${ctx.target()}`;
  const target = el("p.target");
  // what each mode does, in words (the API's values stay: waypoint, loiter, autopilot)
  const MODES = { waypoint: "resume mission (waypoints)", loiter: "hold here (loiter)", autopilot: "hold heading" };
  const mode = el("select", { name: "mode" },
    Object.entries(MODES).map(([m, text]) => el("option", { value: m }, text)));
  const heading = numberInput({ name: "heading_deg", min: 0, max: 359, step: 1, placeholder: "0–359" });
  const altitude = numberInput({ name: "altitude_m", min: 100, max: 10000, step: "any", placeholder: "1200", title: "altitude 100–10 000 m" });
  const speed = numberInput({ name: "speed_mps", min: 5, max: 99, step: "any", placeholder: "m/s" });
  const accept = numberInput({ name: "accept_radius_m", min: 10, max: 2000, step: "any", value: "100" });
  const radius = numberInput({ name: "loiter_radius_m", min: 100, max: 5000, step: "any", value: String(ctx.scene.loiter_radius_m || 450) });
  // the commanded UAV's speed envelope (scene: v_min_mps … v_max_mps)
  let limitsOf = null;
  const speedLimits = (id) => {
    if (id === limitsOf) return;
    limitsOf = id;
    const spec = ctx.scene.uavs.find((u) => u.id === id);
    const lo = Number.isFinite(spec?.v_min_mps) ? spec.v_min_mps : 5;
    const hi = Number.isFinite(spec?.v_max_mps) ? spec.v_max_mps : 99;
    speed.min = String(lo);
    speed.max = String(hi);
    speed.placeholder = `${Math.ceil(lo)}–${Math.floor(hi)}`;
    speed.title = `speed ${lo}–${hi} m/s for this UAV`;
  };
  const direction = el("select", { name: "loiter_direction" },
    el("option", { value: "ccw" }, "counter-clockwise"), el("option", { value: "cw" }, "clockwise"));
  const file = el("input", { type: "file", name: "route_file", accept: ".xml,application/xml,text/xml" });
  const routesList = el("ul.routes", { "aria-label": "uploaded routes" });
  const draft = { points: [], loiter: null };
  const logRoot = el("div");
  const acks = new AckLog(logRoot, {
    toast: ctx.toast,
    uavName: (id) => ctx.name(id),
    report: (what, reason, uav) => post(`/api/sessions/${ctx.sid}/refusals`, { what, reason, uav: uav ?? ctx.target() }),
  });
  const send = (what, path, body) => acks.run(what, post(`${base()}${path}`, body));

  const drawBtn = el("button.tool", { type: "button", "aria-pressed": "false", onclick: () => {
    const on = drawBtn.getAttribute("aria-pressed") !== "true";
    ctx.tool(on ? "route" : null, on ? (lon, lat) => { draft.points.push([lon, lat]); redraw(); } : null);
  } }, "Draw route on map");
  const loiterBtn = el("button.tool", { type: "button", "aria-pressed": "false", onclick: () => {
    const on = loiterBtn.getAttribute("aria-pressed") !== "true";
    ctx.tool(on ? "loiter" : null, on ? (lon, lat) => {
      draft.loiter = { centre: [lon, lat], radius_m: Number(radius.value) || 450 };
      redraw();
    } : null, { once: true });
  } }, "Pick loiter centre on map");
  ctx.onTool((name) => {
    drawBtn.setAttribute("aria-pressed", String(name === "route"));
    loiterBtn.setAttribute("aria-pressed", String(name === "loiter"));
  });
  // the commands operators reach for first: hold here, resume the mission, go home, fly there
  const flyBtn = el("button.tool", { type: "button", "aria-pressed": "false", title: "Click the map: the UAV flies there and loiters", onclick: () => {
    const on = flyBtn.getAttribute("aria-pressed") !== "true";
    ctx.tool(on ? "fly here" : null, on ? (lon, lat) => send(`fly to ${lat.toFixed(4)}, ${lon.toFixed(4)}`, "/loiter",
      { lon_deg: lon, lat_deg: lat, radius_m: Number(radius.value) || 450, direction: direction.value }) : null, { once: true });
  } }, "Fly here…");
  ctx.onTool((name) => flyBtn.setAttribute("aria-pressed", String(name === "fly here")));
  // lost link: what the UAV does after a silence of the GCS (sent to it: #50012)
  const lostBehaviour = el("select", { name: "lost_link_behaviour" },
    el("option", { value: "continue" }, "continue the task"), el("option", { value: "loiter" }, "hold where it is"),
    el("option", { value: "return" }, "return to launch"));
  const lostAfter = numberInput({ name: "lost_link_timeout_s", min: 3, max: 600, step: 1, value: "10", title: "seconds without the GCS" });
  const setLost = () => send(`lost link: ${lostBehaviour.selectedOptions[0].textContent} after ${Number(lostAfter.value) || 10} s`, "/lost_link",
    { behaviour: lostBehaviour.value, timeout_s: Number(lostAfter.value) || 10 });
  const quick = el("fieldset.quick", {}, el("legend", {}, "Quick commands"),
    el("div.row", {},
      el("button", { type: "button", title: "Abort: orbit where it is now", onclick: () => send("hold here", "/mode", { mode: "loiter" }) }, "Hold here"),
      el("button", { type: "button", title: "Go back to the mission's route or search tour", onclick: () => send("resume mission", "/mode", { mode: "waypoint" }) }, "Resume mission"),
      el("button", { type: "button", title: "Fly back to the launch point and loiter there", onclick: () => send("return to launch", "/return", {}) }, "Return to launch"),
      flyBtn));
  const draftInfo = el("span.hint");
  const redraw = () => {
    ctx.map.drawDraft(draft.points, draft.loiter ? { loiter: draft.loiter } : {});
    draftInfo.textContent = draft.loiter
      ? `loiter centre ${draft.loiter.centre[1].toFixed(4)}, ${draft.loiter.centre[0].toFixed(4)}`
      : `${draft.points.length} waypoint(s) drawn`;
  };
  radius.addEventListener("input", () => { if (draft.loiter) { draft.loiter.radius_m = Number(radius.value); redraw(); } });

  const executeDrawn = () => {
    if (!draft.points.length) return acks.refuse("execute route", "draw at least one waypoint first");
    send("execute drawn route", "/route", { waypoints: draft.points, accept_radius_m: Number(accept.value) || 100 })
      .then((a) => { if (a) { draft.points = []; ctx.tool(null); redraw(); } });
  };
  const sendLoiter = () => {
    if (!draft.loiter) return acks.refuse("loiter zone", "pick the loiter centre on the map first");
    const [lon, lat] = draft.loiter.centre;
    send("loiter zone", "/loiter", { lon_deg: lon, lat_deg: lat, radius_m: Number(radius.value) || 450, direction: direction.value })
      .then((a) => { if (a) { draft.loiter = null; ctx.tool(null); redraw(); } });
  };
  const steer = () => {
    const body = {};
    if (heading.value !== "") body.heading_deg = Number(heading.value) % 360;
    if (altitude.value !== "") body.altitude_m = Number(altitude.value);
    if (speed.value !== "") {
      const v = Number(speed.value);
      if (v < Number(speed.min) || v > Number(speed.max)) {
        return acks.refuse(`speed ${speed.value} m/s`, `outside this UAV's ${speed.min}–${speed.max} m/s`);
      }
      body.speed_mps = v;
    }
    if (!Object.keys(body).length) return acks.refuse("steer", "give a heading, altitude or speed");
    const words = [
      body.heading_deg !== undefined ? `heading ${String(Math.round(body.heading_deg)).padStart(3, "0")}°` : null,
      body.altitude_m !== undefined ? `altitude ${body.altitude_m} m` : null,
      body.speed_mps !== undefined ? `speed ${body.speed_mps} m/s` : null,
    ].filter(Boolean).join(", ");
    send(words, "/steer", body);
  };
  const upload = async () => {
    const f = file.files[0];
    if (!f) return acks.refuse("upload route", "choose a route XML file");
    file.value = ""; // sent once: a failed file is not sent again by the next click
    try {
      const out = await api("POST", `/api/sessions/${ctx.sid}/routes`, undefined, { raw: await f.text(), contentType: "application/xml" });
      acks.add(`upload ${out.name}`, "ok", `${out.waypoint_count} waypoints`);
      await listRoutes();
    } catch (err) {
      acks.add(`upload ${f.name}`, `refused ${err.status || ""}`.trim(), err.reason || String(err));
    }
  };
  const listRoutes = async () => {
    let routes = [];
    try { routes = await api("GET", `/api/sessions/${ctx.sid}/routes`); } catch { return; }
    ctx.map.clearPlans();
    routesList.replaceChildren(...routes.map((r) => {
      ctx.map.showPlan(r.id, r.waypoints, r.closed);
      return el("li", { dataset: { routeId: r.id } }, el("span", {}, `${r.name} (${r.waypoint_count} wp)`),
        el("button", { type: "button", onclick: () => send(`execute route ${r.name}`, "/route", { waypoints: r.waypoints, accept_radius_m: Number(accept.value) || 100 }) }, "Execute"));
    }));
  };

  root.append(
    target,
    quick,
    el("fieldset", {}, el("legend", {}, "Flight mode"),
      el("div.row", {}, field("Mode", mode), el("button", { type: "button", onclick: () => send(`mode ${MODES[mode.value]}`, "/mode", { mode: mode.value }) }, "Set mode"))),
    el("fieldset", {}, el("legend", {}, "Steering"),
      el("div.row", {}, field("Heading °", heading), field("Altitude m", altitude), field("Speed m/s", speed)),
      el("button.primary", { type: "button", onclick: steer }, "Steer")),
    el("fieldset", {}, el("legend", {}, "Route"),
      el("div.row", {}, drawBtn, el("button", { type: "button", onclick: () => { draft.points.pop(); redraw(); } }, "Undo point"),
        el("button", { type: "button", onclick: () => { draft.points = []; draft.loiter = null; redraw(); } }, "Clear")),
      el("div.row", {}, field("Accept radius m", accept), el("button.primary", { type: "button", onclick: executeDrawn }, "Execute drawn route")),
      draftInfo,
      el("div.row", {}, field("Route XML file", file), el("button", { type: "button", onclick: upload }, "Upload")),
      routesList),
    el("fieldset", {}, el("legend", {}, "Lost link"),
      el("div.row", {}, field("If the link is lost", lostBehaviour), field("after s", lostAfter),
        el("button", { type: "button", onclick: setLost }, "Set"))),
    el("fieldset", {}, el("legend", {}, "Loiter zone"),
      el("div.row", {}, loiterBtn),
      el("div.row", {}, field("Radius m", radius), field("Direction", direction)),
      el("button.primary", { type: "button", onclick: sendLoiter }, "Send loiter zone")),
    logRoot,
  );
  listRoutes();
  return {
    update(pic) {
      const id = ctx.target();
      const u = (pic.uavs || []).find((x) => x.id === id);
      if (id !== null) speedLimits(id);
      target.textContent = id === null ? "Select a UAV to command." : `Commanding ${ctx.name(id)}${u ? ` — ${u.mode_label || u.mode}, ${Math.round(u.bearing_deg)}°, ${u.speed_mps.toFixed(1)} m/s` : ""}`;
      root.querySelectorAll("button, input, select").forEach((c) => { c.disabled = id === null; });
    },
  };
}
