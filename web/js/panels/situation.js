// Panels the live HCI and the replay share: the moving map with its toolbar and 3D view, the
// states table, the health panel, the legend and the account corner of the topbar. Each is
// mount(root, store, options): it renders from the page's store and subscribes to what it shows.
//
// The store's keys they read: sid, user, scene (fixed); picture (the latest picture shown);
// selection ({ uav }: a new object at each pick, so picking the selected UAV again re-centres
// a followed map); focus (an operator's UAV to show with the area once it is on the map).

import { logout } from "../api.js";
import { mapLegend } from "../legend.js";
import { MissionMap, setTileUrl, tileUrl } from "../map.js";
import { seatKey } from "../roles.js";
import { StatesTable, renderHealth } from "../tables.js";
import { $, el, field, userBadge } from "../ui.js";
import { mountView3d } from "../view3d.js";

/** A collapsible side panel: <details class=panel id=…><summary>title</summary>body</details>. */
export function panel(title, id, body, open = true) {
  return el("details.panel", { id, open }, el("summary", {}, title), body);
}

/** The UAV's name from the scene ("UAV-3" for one the scene does not know). */
export const uavName = (scene, id) => scene.uavs.find((u) => u.id === id)?.name || `UAV-${id}`;

/** The UAV picked on the map or in the table (null for none). */
export const selectedOf = (state) => state.selection.uav;

/** Pick a UAV: the displays follow it. */
export const select = (store, uav) => store.set({ selection: { uav } });

/** Who holds the vehicle and sensor seats of UAV `id`, from a session's positions. */
export function holdersOf(positions, id) {
  const p = positions || {};
  return { vehicle: p[seatKey("vehicle_operator", id)], sensor: p[seatKey("sensor_operator", id)] };
}

/** The signed-in user, sign-out and the instructor link of the topbar. */
export function mountAccount(store, { instructor }) {
  $("#user").replaceChildren(userBadge(store.get().user));
  $("#logout").addEventListener("click", logout);
  if (instructor) $("#instructor-link").hidden = false;
}

/** The map legend (ground-truth symbols only for who sees ground truth), over the map. */
export function mountLegend(wrap, { truth }) {
  wrap.append(mapLegend({ truth }));
}

/**
 * The moving map in `wrap` (.map-wrap: #map, #view3d-pane, #map-tools): the toolbar (3D view,
 * show area, follow selected, and the tile URL with `tiles`), the selection, the pictures.
 * Options: view3d() → extra options of the 3D view when it is first opened (the replay time);
 * reselect3d: tell the 3D view every pick (else only a change of UAV); beforeUpdate(pic, before,
 * map) runs before the map draws a picture; clock: follow the replay clock (key `clock`).
 * Returns { map }.
 */
export function mountMap(wrap, store, { tiles = false, view3d = () => ({}), reselect3d = true, beforeUpdate = null, clock = false } = {}) {
  const { sid, user, scene } = store.get();
  const map = new MissionMap($("#map", wrap), { onSelect: (id) => select(store, id) });
  map.setScene(scene);

  const follow = el("input", { type: "checkbox", id: "follow-selected" });
  follow.addEventListener("change", () => map.setFollow(follow.checked));
  map.onFollowChange = (on) => { follow.checked = on; };
  // the 3D view: mounted on first use (its renderer is costly), over the whole map area; the
  // 2D map's own controls are hidden meanwhile (app.css)
  let v3d = null;
  const pane = $("#view3d-pane", wrap);
  const toggle3d = el("button#toggle-3d", { type: "button", "aria-pressed": "false", onclick: () => {
    const on = pane.hidden;
    pane.hidden = !on;
    wrap.dataset.view = on ? "3d" : "2d";
    toggle3d.setAttribute("aria-pressed", String(on));
    toggle3d.textContent = on ? "2D map" : "3D view";
    if (on && !v3d) v3d = mountView3d(pane, { sid, user, uav: selectedOf(store.get()), ...view3d() });
    if (!on) map.invalidate();
  } }, "3D view");
  // back to the whole area after following a UAV or zooming in (stops following)
  const showArea = el("button#show-area", { type: "button", onclick: () => { map.setFollow(false); map.fitArea(); } }, "Show area");
  const tools = [toggle3d, showArea, el("label.inline", { for: "follow-selected" }, follow, " Follow selected")];
  if (tiles) {
    const url = el("input", { type: "url", id: "tile-url", placeholder: "https://tiles.example/{z}/{x}/{y}.png", value: tileUrl() });
    const apply = el("button", { type: "button", onclick: () => { setTileUrl(url.value.trim()); map.applyTiles(); } }, "Apply");
    tools.push(el("details.tiles", {}, el("summary", {}, "Map settings"), field("Tile URL (optional)", url), apply));
  }
  $("#map-tools", wrap).append(...tools);

  let shown = selectedOf(store.get());
  store.subscribe("selection", ({ uav }) => {
    const changed = uav !== shown;
    shown = uav;
    map.select(uav);
    if (v3d && (reselect3d || changed)) v3d.select(uav);
  });
  // operators find their own UAV: shown with the area once it is on the map (then followed)
  const focus = () => {
    const { focus: id } = store.get();
    if (id !== null && id !== undefined && map.focusUav(id)) store.set({ focus: null });
  };
  store.subscribe("picture", (pic, before) => {
    if (beforeUpdate) beforeUpdate(pic, before, map);
    map.update(pic);
    focus();
  });
  store.subscribe("focus", focus);
  if (clock) store.subscribe("clock", (r) => { if (v3d) v3d.setTime(r.t_s); });
  window.addEventListener("resize", () => map.invalidate());

  return { map };
}

/** Trails would draw a straight line across a jump (a replay's seek): start them afresh. */
export function resetTrails(map) {
  for (const v of map.uavs.values()) v.trail.setLatLngs([]);
}

/** The inertial states of all UAVs; a click on a row picks its UAV. */
export function mountStates(root, store) {
  const { scene } = store.get();
  const table = new StatesTable(root, { onSelect: (id) => select(store, id), names: (id) => uavName(scene, id) });
  store.subscribe(["picture", "selection"], ([pic, { uav }]) => {
    if (pic) table.update(pic.uavs || [], uav);
  });
}

/** The health of the picked UAV into `node`; positions(state) are the seats it names holders from. */
export function mountHealth(node, store, { positions }) {
  const { scene } = store.get();
  store.subscribe(["picture", "selection"], ([pic, { uav }], _before, state) => {
    if (!pic) return;
    renderHealth(node, (pic.uavs || []).find((u) => u.id === uav), scene.uavs.find((u) => u.id === uav), holdersOf(positions(state), uav));
  });
}
