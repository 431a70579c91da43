// The replay of one session's recording: the live HCI's map, states table and health panel
// driven by the server's replay clock, transport controls, the event timeline, bookmarks and
// (for roles that may see ground truth) the after-action review and track exports.
// This file is the wiring: the first fetches, the store, the panels, the replay clock → store.

import { get, me } from "../api.js";
import { mountBookmarks, mountBranch, mountRecordedFigures, mountRecording, mountReplayLink, mountReview, mountTimeline, mountTransport } from "../panels/replay.js";
import { mountAccount, mountHealth, mountLegend, mountMap, mountStates, panel, resetTrails, select, selectedOf } from "../panels/situation.js";
import { firstPicture, openReplay } from "../replayclock.js";
import { createStore } from "../store.js";
import { prepare } from "../timeline.js";
import { $, el } from "../ui.js";

const sid = Number(location.pathname.split("/").filter(Boolean)[1]);
const EMPTY_SCENE = { uavs: [], area: [], routes: [], obstacles: [], formations: [] };
const base = `/api/sessions/${sid}`;

/** The time between frames (s) of a recording; `fallback` while it has fewer than two. */
const periodOf = (rec, fallback) => (rec.frames > 1 ? (rec.span_s[1] - rec.span_s[0]) / (rec.frames - 1) : fallback);

async function main() {
  const user = await me();
  const may = (p) => (user.permissions || []).includes(p);
  const rec = await get(`${base}/recording`);
  // a session of before a restart of the server has no scene any more: UAVs and frames only
  const current = (await get("/api/sessions")).some((s) => s.id === sid);
  const scene = current ? await get(`${base}/scene`).catch(() => EMPTY_SCENE) : EMPTY_SCENE;
  document.title = `Replay: ${rec.name} — UAS test bed`;
  $("#session-name").textContent = rec.name;
  const store = createStore({
    sid, user, scene, rec,
    events: prepare(rec.events),
    hidden: new Set(), // event categories filtered out (the timeline sets its own)
    span: rec.span_s, // the recording's span, from the latest frame or summary
    period: periodOf(rec, 0.5), // the time between frames (s)
    clock: null, // the latest frame's replay clock
    picture: null, // the latest frame with UAVs
    selection: { uav: null },
    link: { status: "connecting", reason: "" },
    refusal: "",
  });
  store.subscribe("rec", (r) => store.set({ period: periodOf(r, store.get().period) }));

  let player = null; // the replay clock (opened below, once the first frame is known)
  let snap = null; // the time a frame step sought, until the clock is put on that frame
  const replayTime = () => player.state.t_s;
  const actions = {
    toggle() {
      const s = player.state;
      if (s.playing) return player.send({ cmd: "pause" });
      const [t0, t1] = store.get().span;
      if (s.speed > 0 && s.t_s >= t1 - 1e-3) actions.seek(t0);
      if (s.speed < 0 && s.t_s <= t0 + 1e-3) actions.seek(t1);
      player.send({ cmd: "play" });
    },
    step(dir) {
      if (player.state.playing) player.send({ cmd: "pause" });
      // land between this frame and the one after the next, then snap the clock to the frame
      const from = store.get().picture?.replay.frame_t_s ?? player.state.t_s;
      snap = Math.round((from + dir * store.get().period * (dir > 0 ? 1.5 : 0.5)) * 1000) / 1000;
      actions.seek(snap);
    },
    seek(t_s) {
      player.send({ cmd: "seek", t_s });
    },
    speed(value) {
      if (Math.sign(value) !== Math.sign(player.state.speed)) resetTrails(map);
      player.send({ cmd: "speed", speed: value });
    },
  };

  mountAccount(store, { instructor: may("control_session") });
  mountRecording(store);
  const wrap = $(".map-wrap");
  let fitted = scene.area.length > 0;
  const { map } = mountMap(wrap, store, {
    view3d: () => ({ replay: player?.state.t_s ?? store.get().span[0] }), // following the replay clock
    reselect3d: false,
    clock: true,
    beforeUpdate(pic, before) {
      const r = pic.replay;
      const expected = Math.abs(r.speed || 1) * 0.3 + 2;
      const last = before ? before.replay.frame_t_s : null;
      if (last !== null && Math.abs(r.frame_t_s - last) > expected) resetTrails(map);
      if (!fitted && pic.uavs.length) {
        fitted = true;
        map.map.fitBounds(window.L.latLngBounds(pic.uavs.map((u) => [u.lat_deg, u.lon_deg])).pad(1.5));
      }
    },
  });
  map.animDuration = 150; // a frame every 100 ms of wall time
  mountStates($("#states"), store);
  mountTransport($("#transport"), store, actions);
  const warn = el("p#picture-warning.picture-warning", { role: "alert", hidden: true });
  wrap.append(warn);
  mountReplayLink(warn, store);
  mountLegend(wrap, { truth: may("view_truth") });
  mountRecordedFigures(store);

  const side = $("#side");
  const health = el("div#health");
  side.append(panel("Health", "health-panel", health));
  mountHealth(health, store, { positions: (s) => s.picture?.session?.positions });
  mountTimeline(side, store, { onSeek: (t) => actions.seek(t) });
  mountBookmarks(side, store, { onSeek: (t) => actions.seek(t), form: may("control_session"), now: replayTime });
  if (may("view_truth")) mountReview(side, store);
  if (may("control_session")) mountBranch(side, store, { now: replayTime });
  // the first UAV is picked when nothing is
  store.subscribe("picture", (pic) => {
    if (selectedOf(store.get()) === null && pic.uavs.length) select(store, pic.uavs[0].id);
  });
  // a frame step lands between frames: then the clock is put on the frame itself
  store.subscribe("clock", (r) => {
    if (snap !== null && Math.abs(r.t_s - snap) < 1e-3) {
      snap = null;
      if (r.frame_t_s !== undefined && r.frame_t_s !== r.t_s) actions.seek(r.frame_t_s);
    }
  });

  player = openReplay(sid, await firstPicture(sid, rec.span_s), {
    onPicture: (pic) => {
      const r = pic.replay;
      store.set(pic.uavs ? { clock: r, span: r.span_s, picture: pic } : { clock: r, span: r.span_s });
    },
    onError: (reason) => store.set({ refusal: reason }),
    onStatus: (status, reason) => store.set({ link: { status, reason } }),
  });

  // a running session's recording grows: refresh its events (the span comes with each frame)
  const refresh = async () => {
    try {
      const was = store.get().rec.live;
      const next = await get(`${base}/recording`);
      store.set({ rec: next, events: prepare(next.events), span: next.span_s });
      if (next.live || was) setTimeout(refresh, 4000);
    } catch {
      setTimeout(refresh, 8000);
    }
  };
  if (rec.live) setTimeout(refresh, 4000);

  document.addEventListener("keydown", (ev) => {
    if (ev.target.closest("input, select, textarea, button, a, [contenteditable]")) return;
    if (ev.key === " " || ev.key === "k") { ev.preventDefault(); actions.toggle(); }
    else if (ev.key === "ArrowLeft") actions.step(-1);
    else if (ev.key === "ArrowRight") actions.step(1);
  });
  if (fitted) map.fitArea();
  document.body.dataset.ready = "true";
}

main().catch((err) => {
  console.warn(err);
  const box = document.getElementById("fatal");
  box.hidden = false;
  box.textContent = err.status === 404 ? `Session ${sid} has no recording.` : `Cannot open the replay of session ${sid}: ${err.reason || err.message}`;
});
