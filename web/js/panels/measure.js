// The map's distance/bearing tool: click two points; a line between them says how far
// (km, or NM in aviation units) and the bearing from the first to the second. Clicking the
// button again (or Esc) ends it; the last measurement stays until the next one.

import { el } from "../ui.js";
import { UNITS, unitsOf } from "./instruments.js";

const rad = (d) => (d * Math.PI) / 180;

/** Initial great-circle bearing from a to b (degrees, 0 = north, clockwise). */
export function bearingDeg(a, b) {
  const y = Math.sin(rad(b.lng - a.lng)) * Math.cos(rad(b.lat));
  const x = Math.cos(rad(a.lat)) * Math.sin(rad(b.lat)) - Math.sin(rad(a.lat)) * Math.cos(rad(b.lat)) * Math.cos(rad(b.lng - a.lng));
  return ((Math.atan2(y, x) * 180) / Math.PI + 360) % 360;
}

export function mountMeasure(wrap, store, map) {
  const { user } = store.get();
  const layer = L.layerGroup().addTo(map.map);
  let first = null;
  const button = el("button#measure.tool", { type: "button", "aria-pressed": "false", title: "Distance and bearing between two points (Esc to cancel)" }, "Measure");
  const say = (m) => UNITS[unitsOf(user.name)].dist(m);
  const click = (lon, lat) => {
    const p = L.latLng(lat, lon);
    if (!first) {
      layer.clearLayers();
      first = p;
      L.circleMarker(p, { radius: 4, color: "#fefcbf", interactive: false }).addTo(layer);
      return;
    }
    const d = map.map.distance(first, p);
    const brg = bearingDeg(first, p);
    const text = `${say(d)} · ${String(Math.round(brg) % 360).padStart(3, "0")}°`;
    L.polyline([first, p], { color: "#fefcbf", weight: 2, dashArray: "4 3", interactive: false, className: "measure-line" }).addTo(layer);
    L.circleMarker(p, { radius: 4, color: "#fefcbf", interactive: false }).addTo(layer);
    L.marker(p, { interactive: false, icon: L.divIcon({ className: "measure-tag", html: `<span id="measure-result">${text}</span>`, iconSize: null }) }).addTo(layer);
    first = null;
    store.set({ tool: null });
  };
  button.addEventListener("click", () => {
    const on = button.getAttribute("aria-pressed") !== "true";
    first = null;
    store.set({ tool: on ? { name: "measure (two points)", fn: click, once: false } : null });
  });
  store.subscribe("tool", (t) => {
    button.setAttribute("aria-pressed", String(Boolean(t && t.fn === click)));
    if (!t || t.fn !== click) first = null;
  });
  wrap.querySelector("#map-tools").append(button);
}
