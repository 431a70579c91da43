// Primary and secondary displays: the inertial-states table of all UAVs and the health panel.

import { linkLost } from "./meta.js";
import { el, num } from "./ui.js";

const COLUMNS = [
  ["UAV", (u) => u.name],
  ["Lat °", (u) => num(u.lat_deg, 5)],
  ["Lon °", (u) => num(u.lon_deg, 5)],
  ["Alt m", (u) => num(u.alt_m, 0)],
  ["Brg °", (u) => num(u.bearing_deg, 0).padStart(3, "0")],
  ["Spd m/s", (u) => num(u.speed_mps, 1)],
  ["Mode", (u) => u.mode_label || u.mode],
  ["Link s", (u) => num(u.link_age_s, 1)],
];

export class StatesTable {
  /** A table with one row per UAV (data-uav-id); clicking a row selects the UAV. */
  constructor(root, { onSelect, names }) {
    this.onSelect = onSelect;
    this.names = names;
    this.rows = new Map();
    this.body = el("tbody");
    root.append(el("table.states", { "aria-label": "inertial states of all UAVs" },
      el("thead", {}, el("tr", {}, COLUMNS.map(([h]) => el("th", { scope: "col" }, h)))), this.body));
  }

  update(uavs, selected) {
    const seen = new Set();
    for (const u of uavs) {
      seen.add(u.id);
      let row = this.rows.get(u.id);
      if (!row) {
        row = el("tr", { dataset: { uavId: u.id }, tabindex: "0", onclick: () => this.onSelect(u.id),
          onkeydown: (ev) => ev.key === "Enter" && this.onSelect(u.id) },
        COLUMNS.map(() => el("td")));
        this.rows.set(u.id, row);
        this.body.append(row);
      }
      const view = { ...u, name: this.names(u.id) };
      COLUMNS.forEach(([, f], i) => {
        const text = f(view);
        if (row.cells[i].textContent !== text) row.cells[i].textContent = text;
      });
      const stale = linkLost(u);
      row.classList.toggle("stale", stale);
      row.classList.toggle("selected", u.id === selected);
      row.setAttribute("aria-selected", String(u.id === selected));
    }
    for (const [id, row] of this.rows) if (!seen.has(id)) { row.remove(); this.rows.delete(id); }
  }
}

/** The health panel of the selected UAV: only what the picture carries (energy and engine from
 * the #3002 the UAV reports, link figures from arrivals, warnings from the GCS). */
export function renderHealth(root, u, sceneUav, holders) {
  root.replaceChildren();
  if (!u) {
    root.append(el("p.muted", {}, "Select a UAV on the map or in the table."));
    return;
  }
  const h = u.health || {};
  const q = h.link_quality ?? 0;
  const warnings = h.warnings || [];
  const meter = el("meter", { min: 0, max: 1, low: 0.5, high: 0.8, optimum: 1, value: q, id: "link-quality-meter" });
  const energy = h.energy_pct ?? null;
  const fuel = el("meter", { min: 0, max: 100, low: 20, high: 50, optimum: 100, value: energy ?? 0, id: "energy-meter" });
  const left = h.endurance_left_min;
  const rows = [
    ["Fuel / battery", energy === null ? "–" : el("span", {}, fuel, ` ${num(energy, 1)} %`)],
    ["Endurance left", left === null || left === undefined ? "–" : `${Math.floor(left / 60)} h ${String(Math.round(left % 60)).padStart(2, "0")} min`],
    ["Energy use", h.energy_use_pct_per_min === undefined ? "–" : `${num(h.energy_use_pct_per_min, 2)} %/min`],
    ["Engine", h.engine || "–"],
    ["Link quality", el("span", {}, meter, ` ${Math.round(q * 100)} %`)],
    ["Link age", `${num(u.link_age_s, 1)} s`],
    ["Autopilot mode", h.autopilot_mode || u.mode],
    ["GCS in control", u.controlled_by_gcs ? "yes" : "no"],
    ["Vehicle control", u.vehicle_holder ? `${u.vehicle_holder} (station ${u.vehicle_station})` : "–"],
    ["Payload control", u.payload_holder ? `${u.payload_holder} (station ${u.payload_station})` : "–"],
    ["Vehicle operator", holders.vehicle || "–"],
    ["Sensor operator", holders.sensor || "–"],
  ];
  if (sceneUav) {
    rows.push(["Speed limits", `${sceneUav.v_min_mps}–${sceneUav.v_max_mps} m/s (cruise ${sceneUav.cruise_mps})`]);
    rows.push(["Min turn radius", `${sceneUav.min_turn_radius_m} m`]);
  }
  root.append(
    el("h3", {}, sceneUav?.name || `UAV ${u.id}`, " ", el("span.badge", { title: `reported mode: ${u.mode}` }, u.mode_label || u.mode)),
    el("dl.kv", {}, rows.map(([k, v]) => [el("dt", {}, k), el("dd", {}, v)])),
    el("div.warnings", { dataset: { count: warnings.length } },
      warnings.length ? warnings.map((w) => el("span.warn", {}, `⚠ ${w}`)) : el("span.muted", {}, "no warnings")),
  );
}
