// Sensor operator console: payload azimuth/elevation, zoom (field of view), look-at a map point,
// EO/IR selection, for the UAV whose payload the operator holds.

import { hasRoute, post } from "./api.js";
import { AckLog, deg, el, field } from "./ui.js";

const numberInput = (attrs) => el("input", { type: "number", inputmode: "decimal", ...attrs });

export function sensorConsole(root, ctx, view) {
  const base = () => `/api/sessions/${ctx.sid}/uavs/${ctx.target()}`;
  const target = el("p.target");
  const az = numberInput({ name: "azimuth_deg", min: -180, max: 180, step: 5, placeholder: "−180…180" });
  const elev = numberInput({ name: "elevation_deg", min: -90, max: 0, step: 5, placeholder: "−90…0" });
  const hfov = el("input", { type: "range", name: "hfov_deg", min: 1, max: 90, step: 1, value: "60" });
  const hfovOut = el("output", {}, "60°");
  hfov.addEventListener("input", () => { hfovOut.textContent = `${hfov.value}°`; });
  const sensor = el("select", { name: "sensor" }, el("option", { value: "eo" }, "EO (daylight)"), el("option", { value: "ir" }, "IR (thermal)"));
  const polarity = el("select", { name: "ir_polarity" }, el("option", { value: "white_hot" }, "white hot"), el("option", { value: "black_hot" }, "black hot"));
  const logRoot = el("div");
  const acks = new AckLog(logRoot, {
    toast: ctx.toast,
    uavName: (id) => ctx.name(id),
    report: (what, reason, uav) => post(`/api/sessions/${ctx.sid}/refusals`, { what, reason, uav: uav ?? ctx.target() }),
  });
  const send = (what, path, body) => acks.run(what, post(`${base()}${path}`, body));

  const lookBtn = el("button.tool", { type: "button", "aria-pressed": "false", onclick: () => {
    const on = lookBtn.getAttribute("aria-pressed") !== "true";
    ctx.tool(on ? "look" : null, on ? (lon, lat) => send(`look at ${lat.toFixed(4)}, ${lon.toFixed(4)}`, "/payload", { look_at: [lon, lat] }) : null, { once: true });
  } }, "Look at point on map");
  ctx.onTool((name) => lookBtn.setAttribute("aria-pressed", String(name === "look")));

  const point = () => {
    const body = {};
    if (az.value !== "") body.azimuth_deg = Number(az.value);
    if (elev.value !== "") body.elevation_deg = Number(elev.value);
    if (!Object.keys(body).length) return acks.refuse("point payload", "give an azimuth or elevation");
    send(`point az ${body.azimuth_deg ?? "–"} el ${body.elevation_deg ?? "–"}`, "/payload", body);
  };
  const setSensor = async () => {
    const answer = await send(`sensor ${sensor.value.toUpperCase()}`, "/sensor", { sensor: sensor.value, ir_polarity: polarity.value });
    if (answer) view.mode = sensor.value;
  };

  const imager = el("fieldset", { hidden: true }, el("legend", {}, "Sensor"),
    el("div.row", {}, field("Imager", sensor), field("IR polarity", polarity), el("button", { type: "button", onclick: setSensor }, "Set sensor")));
  hasRoute("/api/sessions/{session_id}/uavs/{uav_id}/sensor").then((ok) => { imager.hidden = !ok; });
  root.append(
    target,
    el("fieldset", {}, el("legend", {}, "Pan / tilt"),
      el("div.row", {}, field("Azimuth ° (from nose)", az), field("Elevation °", elev)),
      el("div.row", {}, el("button.primary", { type: "button", onclick: point }, "Point payload"), lookBtn)),
    el("fieldset", {}, el("legend", {}, "Zoom"),
      el("div.row", {}, field("Field of view", hfov), hfovOut,
        el("button", { type: "button", onclick: () => send(`zoom ${hfov.value}°`, "/payload", { hfov_deg: Number(hfov.value) }) }, "Zoom"))),
    imager,
    logRoot,
  );
  return {
    update(pic) {
      const id = ctx.target();
      const p = (pic.uavs || []).find((x) => x.id === id)?.payload;
      target.textContent = id === null ? "Select a UAV." : `Payload of ${ctx.name(id)}${p ? ` — az ${deg(p.azimuth_deg)}, el ${deg(p.elevation_deg)}, fov ${deg(p.hfov_deg)}` : ""}`;
      root.querySelectorAll("button, input, select").forEach((c) => { c.disabled = id === null; });
    },
  };
}
