// The HCI page of one session: the moving map and displays for everyone who may see them, and
// the consoles of the caller's position (vehicle, sensor, commander), rebuilt when it changes.
// This file is the wiring: the first fetches, the store, the panels, the live picture → store.

import { get, me, openLive } from "../api.js";
import { has, heldSeat } from "../roles.js";
import { mountAlerts } from "../panels/alerts.js";
import { mountConsoles } from "../panels/consoles.js";
import { mountInstruments } from "../panels/instruments.js";
import { mountMeasure } from "../panels/measure.js";
import { mountShortcuts } from "../panels/shortcuts.js";
import { mountAccount, mountHealth, mountLegend, mountMap, mountStates, select, selectedOf } from "../panels/situation.js";
import { mountBanners, mountHeader, mountToasts } from "../panels/status.js";
import { createStore } from "../store.js";
import { $, el } from "../ui.js";

const sid = Number(location.pathname.split("/").filter(Boolean)[1]);

async function main() {
  const user = await me();
  const [scene, summary] = await Promise.all([get(`/api/sessions/${sid}/scene`), get(`/api/sessions/${sid}`)]);
  document.title = `${summary.name} — UAS test bed`;
  const store = createStore({
    sid, user, scene,
    session: summary, // the latest summary (a picture's, or fetched after a handoff)
    picture: { session: summary }, // the latest picture shown
    seat: heldSeat(summary.positions, user.name), // the caller's {kind, uav}, or null
    selection: { uav: null },
    focus: null, // an operator's UAV, to show with the area once it is on the map
    tool: null, // {name, fn}: what a click on the map does
    link: { status: "connecting", reason: "" }, // the live stream
    goodAt: null, // wall time of the last good picture
  });
  // the seat follows the session's positions (a new value only when it changes)
  store.subscribe("session", (session) => {
    const seat = heldSeat(session.positions, user.name);
    if (JSON.stringify(seat) !== JSON.stringify(store.get().seat)) store.set({ seat });
  });

  mountAccount(store, { instructor: has(user.role, "control_session") });
  const wrap = $(".map-wrap");
  const { map } = mountMap(wrap, store, { tiles: true });
  mountLegend(wrap, { truth: has(user.role, "view_truth") });
  mountStates($("#states"), store);
  const health = el("div#health");
  mountHealth(health, store, { positions: (s) => s.session.positions });
  const toast = mountToasts($("#toasts"), store);
  mountConsoles($("#side"), store, { map, toast, health });
  mountHeader(store);
  mountBanners(store);
  mountAlerts(store, { map, toast });
  mountInstruments(wrap, store);
  mountShortcuts(store, { map, toast });
  mountMeasure(wrap, store, map);
  // the first UAV is picked when nothing is (and no seat names one)
  store.subscribe("picture", (pic) => {
    const state = store.get();
    if (selectedOf(state) === null && (pic.uavs || []).length && !state.seat?.uav) select(store, pic.uavs[0].id);
  });

  map.fitArea();
  const rate = Number(new URLSearchParams(location.search).get("rate_hz")) || 4;
  map.animDuration = 1000 / rate;
  openLive(sid, rate, (pic) => {
    if (!pic.session) throw new Error("a picture without its session");
    store.set({ picture: pic, session: pic.session, goodAt: new Date() });
  }, (status, reason) => store.set({ link: { status, reason: reason || "" } }));
  document.body.dataset.ready = "true";
}

main().catch((err) => {
  console.warn(err);
  const box = document.getElementById("fatal");
  box.hidden = false;
  box.textContent = `Cannot open session ${sid}: ${err.reason || err.message}`;
});
