// Instruments of the selected UAV, as a GCS shows them: a heading indicator with the actual
// heading and the commanded heading bug; altitude, speed, climb and turn rate beside their
// commanded values; the active route's next waypoint, distance, time to it and progress; the
// wind. Units per user: metric (m, m/s) or aviation (ft, kt, ft/min), kept in localStorage.
//
// Store keys read: picture (uavs[…].commanded / progress, wind), selection, seat, scene, user.

import { el } from "../ui.js";
import { selectedOf, uavName } from "./situation.js";

const FT = 3.28084;
const KT = 1.943844;
/** How each unit system writes altitude, speed, climb and distance. */
export const UNITS = {
  metric: { alt: (m) => `${Math.round(m)} m`, spd: (v) => `${v.toFixed(1)} m/s`, vs: (v) => `${v >= 0 ? "+" : ""}${v.toFixed(1)} m/s`, dist: (m) => (m >= 1000 ? `${(m / 1000).toFixed(2)} km` : `${Math.round(m)} m`) },
  aviation: { alt: (m) => `${Math.round(m * FT)} ft`, spd: (v) => `${Math.round(v * KT)} kt`, vs: (v) => `${v >= 0 ? "+" : ""}${Math.round(v * FT * 60)} ft/min`, dist: (m) => `${(m / 1852).toFixed(2)} NM` },
};

const prefKey = (user) => `uastb.units.${user}`;
/** The unit system a user chose ("metric" or "aviation"; metric until they choose). */
export const unitsOf = (user) => (localStorage.getItem(prefKey(user)) === "aviation" ? "aviation" : "metric");
const pad3 = (deg) => String(Math.round(((deg % 360) + 360) % 360)).padStart(3, "0");
const mmss = (s) => `${Math.floor(s / 60)}:${String(Math.round(s % 60)).padStart(2, "0")}`;

/** The heading indicator: a rose turning under a fixed lubber line (heading up), the
 * commanded heading as a bug on the rose. */
function headingIndicator() {
  const ns = "http://www.w3.org/2000/svg";
  const svg = document.createElementNS(ns, "svg");
  svg.setAttribute("viewBox", "-50 -50 100 100");
  svg.setAttribute("class", "hsi");
  svg.setAttribute("role", "img");
  const rose = document.createElementNS(ns, "g");
  rose.setAttribute("class", "hsi-rose");
  const ring = document.createElementNS(ns, "circle");
  ring.setAttribute("r", "44");
  rose.append(ring);
  for (let d = 0; d < 360; d += 30) {
    const tick = document.createElementNS(ns, "line");
    tick.setAttribute("x1", "0"); tick.setAttribute("y1", "-44");
    tick.setAttribute("x2", "0"); tick.setAttribute("y2", d % 90 ? "-38" : "-34");
    tick.setAttribute("transform", `rotate(${d})`);
    rose.append(tick);
    if (d % 90 === 0) {
      const t = document.createElementNS(ns, "text");
      t.textContent = { 0: "N", 90: "E", 180: "S", 270: "W" }[d];
      t.setAttribute("x", "0"); t.setAttribute("y", "-24");
      t.setAttribute("transform", `rotate(${d})`);
      rose.append(t);
    }
  }
  const bug = document.createElementNS(ns, "path");
  bug.setAttribute("d", "M -5 -47 L 5 -47 L 5 -41 L 0 -38 L -5 -41 Z");
  bug.setAttribute("class", "hsi-bug");
  bug.style.display = "none";
  rose.append(bug);
  const plane = document.createElementNS(ns, "path");
  plane.setAttribute("d", "M 0 -16 L 4 -4 L 14 2 L 14 5 L 4 2 L 3 11 L 7 14 L 7 16 L 0 14 L -7 16 L -7 14 L -3 11 L -4 2 L -14 5 L -14 2 L -4 -4 Z");
  plane.setAttribute("class", "hsi-plane");
  const lubber = document.createElementNS(ns, "path");
  lubber.setAttribute("d", "M -4 -50 L 4 -50 L 0 -43 Z");
  lubber.setAttribute("class", "hsi-lubber");
  svg.append(rose, plane, lubber);
  return {
    svg,
    set(heading, commanded) {
      rose.setAttribute("transform", `rotate(${-heading})`);
      svg.dataset.heading = String(Math.round(heading));
      if (commanded === null || commanded === undefined) {
        bug.style.display = "none";
        delete svg.dataset.commanded;
      } else {
        bug.style.display = "";
        bug.setAttribute("transform", `rotate(${commanded})`);
        svg.dataset.commanded = String(Math.round(commanded));
      }
      svg.setAttribute("aria-label", `heading ${pad3(heading)}°${commanded == null ? "" : `, commanded ${pad3(commanded)}°`}`);
    },
  };
}

export function mountInstruments(root, store) {
  const { user, scene } = store.get();
  let units = unitsOf(user.name);
  const hsi = headingIndicator();
  const title = el("b.instr-title");
  const unitsBtn = el("button#units.quiet", { type: "button", title: "Units: metric (m, m/s) or aviation (ft, kt, ft/min)" });
  const cell = (id, label, hint) => {
    const value = el(`span.instr-value`, { id });
    const cmd = el("span.instr-cmd");
    return { node: el("div.instr-cell", { title: hint }, el("span.instr-label", {}, label), value, cmd), value, cmd };
  };
  const hdg = cell("instr-hdg", "HDG", "heading (true) · commanded");
  const alt = cell("instr-alt", "ALT MSL", "altitude as reported, above the scenario's reference height · commanded");
  const spd = cell("instr-spd", "SPD", "airspeed · commanded");
  const vs = cell("instr-vs", "V/S", "climb rate");
  const turn = cell("instr-turn", "TURN", "turn rate (R = clockwise)");
  const route = el("div#instr-route.instr-route");
  const bar = el("progress#instr-progress", { max: "1", value: "0" });
  const wind = el("span#instr-wind.instr-wind");
  const box = el("section#instruments.instruments", { "aria-label": "instruments of the selected UAV" },
    el("header.instr-head", {}, title, wind, unitsBtn),
    el("div.instr-body", {}, hsi.svg,
      el("div.instr-grid", {}, hdg.node, alt.node, spd.node, vs.node, turn.node)),
    el("div.instr-foot", {}, route, bar));
  root.append(box);
  title.addEventListener("click", () => { box.dataset.folded = box.dataset.folded === "true" ? "false" : "true"; });
  const showUnits = () => { unitsBtn.textContent = units === "metric" ? "m · m/s" : "ft · kt"; box.dataset.units = units; };
  unitsBtn.addEventListener("click", () => {
    units = units === "metric" ? "aviation" : "metric";
    localStorage.setItem(prefKey(user.name), units);
    showUnits();
    render(store.get());
  });
  showUnits();

  function render(state) {
    const pic = state.picture || {};
    const id = state.seat?.uav ?? selectedOf(state);
    const u = (pic.uavs || []).find((x) => x.id === id);
    const U = UNITS[units];
    const w = pic.wind;
    wind.textContent = w && w.speed_mps > 0.05 ? `wind ${pad3(w.from_deg)}° / ${U.spd(w.speed_mps)}` : "wind calm";
    box.hidden = false;
    if (!u) {
      title.textContent = id === null || id === undefined ? "No UAV selected" : `${uavName(scene, id)}: no report`;
      for (const c of [hdg, alt, spd, vs, turn]) { c.value.textContent = "–"; c.cmd.textContent = ""; }
      route.textContent = "";
      bar.value = 0;
      box.dataset.uavId = "";
      return;
    }
    box.dataset.uavId = String(u.id);
    title.textContent = `${uavName(scene, u.id)} · ${u.mode_label || u.mode}`;
    const c = u.commanded || {};
    hsi.set(u.bearing_deg, c.heading_deg);
    hdg.value.textContent = `${pad3(u.bearing_deg)}°`;
    hdg.cmd.textContent = c.heading_deg != null ? `→ ${pad3(c.heading_deg)}°` : "";
    alt.value.textContent = U.alt(u.alt_m);
    alt.cmd.textContent = c.altitude_m != null ? `→ ${U.alt(c.altitude_m)}` : "";
    spd.value.textContent = U.spd(u.speed_mps);
    spd.cmd.textContent = c.speed_mps != null ? `→ ${U.spd(c.speed_mps)}` : "";
    vs.value.textContent = U.vs(u.climb_mps || 0);
    const tr = u.turn_rate_dps || 0;
    turn.value.textContent = Math.abs(tr) < 0.05 ? "0.0°/s" : `${tr > 0 ? "R" : "L"} ${Math.abs(tr).toFixed(1)}°/s`;
    const p = u.progress;
    if (p) {
      route.textContent = `WP ${p.next_index + 1}/${p.waypoints} · ${U.dist(p.distance_m)} · ETA ${p.eta_s == null ? "–" : mmss(p.eta_s)} · ${Math.round(p.fraction * 100)} % flown`;
      bar.value = p.fraction;
      bar.hidden = false;
    } else {
      route.textContent = u.loiter ? `loitering, radius ${U.dist(u.loiter.radius_m)}` : "no route";
      bar.hidden = true;
    }
  }
  store.subscribe(["picture", "selection", "seat"], () => render(store.get()), { now: true });
}
