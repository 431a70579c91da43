// The replay of one session's recording: the live HCI's map, states table and health panel
// driven by the server's replay clock, transport controls, the event timeline, bookmarks and
// (for roles that may see ground truth) the after-action review and track exports.

import { get, logout, me, objectStream, post, reconnecting } from "../api.js";
import { mapLegend } from "../legend.js";
import { MissionMap } from "../map.js";
import { StatesTable, renderHealth } from "../tables.js";
import { $, clock, el, field, num, userBadge } from "../ui.js";
import { mountView3d } from "../view3d.js";
import { EventList, SeekBar, clockTenths, prepare } from "../timeline.js";

const sid = Number(location.pathname.split("/").filter(Boolean)[1]);
const SPEEDS = [0.25, 0.5, 1, 2, 4, 8, 16, 32];
const EMPTY_SCENE = { uavs: [], area: [], routes: [], obstacles: [], formations: [] };
const base = `/api/sessions/${sid}`;

/**
 * The replay clock over the websocket: onPicture(picture) for every frame, onError(reason) for
 * refused commands, onStatus(status, reason) — "unreadable" for a frame that cannot be read or
 * shown (the last good one stays; the next good one says "open" again). Reconnects where it
 * was (time, speed, playing).
 */
function openReplay(t_s, { onPicture, onError, onStatus }) {
  const state = { t_s, speed: 1, playing: false };
  const queue = [];
  const sock = reconnecting(() => `${base}/replay?t_s=${state.t_s}&speed=${state.speed}`, {
    onOpen: () => {
      onStatus("open");
      if (state.playing) queue.unshift({ cmd: "play" });
      while (queue.length && sock.send(queue[0])) queue.shift();
    },
    onText: objectStream("frame", (msg) => {
      if (msg.type === "error") return onError(msg.reason);
      Object.assign(state, { t_s: msg.replay.t_s, speed: msg.replay.speed ?? state.speed, playing: Boolean(msg.replay.playing) });
      onPicture(msg);
    }, onStatus, (msg) => {
      if (msg.type !== "error" && (!msg.replay || !Number.isFinite(msg.replay.t_s))) throw new Error("no replay clock");
    }),
    onStatus,
  });
  return {
    state,
    send(cmd) {
      if (!sock.send(cmd)) queue.push(cmd);
    },
  };
}

/** Where to start: the first of a few early frames that shows UAVs (the GCS's picture is empty
 * until the first telemetry arrives). */
async function firstPicture([t0, t1]) {
  for (const dt of [0, 0.5, 1, 2, 5]) {
    const t = Math.min(t0 + dt, t1);
    const pic = await get(`${base}/recording/frame?t_s=${t}`).catch(() => null);
    if (pic && (pic.uavs || []).length) return t;
  }
  return t0;
}

function panel(title, id, body, open = true) {
  return el("details.panel", { id, open }, el("summary", {}, title), body);
}

/** The transport bar: play/pause, frame steps, time readout, speed, direction, seek bar. */
function transportBar(root, actions) {
  const play = el("button#play-toggle.primary", { type: "button", "aria-label": "Play", dataset: { playing: "false" }, onclick: actions.toggle }, "▶ Play");
  const back = el("button#step-back", { type: "button", "aria-label": "Step back one frame", title: "Step back one frame (←)", onclick: () => actions.step(-1) }, "−1 frame");
  const fwd = el("button#step-forward", { type: "button", "aria-label": "Step forward one frame", title: "Step forward one frame (→)", onclick: () => actions.step(1) }, "+1 frame");
  const speed = el("select#speed", {}, SPEEDS.map((s) => el("option", { value: String(s), selected: s === 1 }, `${s}×`)));
  const backwards = el("input#backwards", { type: "checkbox" });
  speed.addEventListener("change", actions.speed);
  backwards.addEventListener("change", actions.speed);
  const time = el("output#replay-time.replay-time", { "aria-live": "off", dataset: { tS: "" } }, "–");
  const span = el("span#replay-span.muted", {}, "");
  const message = el("span#replay-message.error", { role: "status" });
  root.append(
    el("div.transport-row", {}, play, back, fwd,
      el("span.stat", { title: "Simulation time of the frame shown / the recording's span (min:s)" }, "sim ", el("strong", {}, time), " / ", span),
      el("label.inline", { for: "speed" }, "Speed", speed),
      el("label.inline", { for: "backwards" }, backwards, " Backwards"),
      message),
  );
  const seek = new SeekBar(root, { onSeek: actions.seek });
  return { play, speed, backwards, time, span, message, seek };
}

async function main() {
  const user = await me();
  const may = (p) => (user.permissions || []).includes(p);
  $("#user").replaceChildren(userBadge(user));
  $("#logout").addEventListener("click", logout);
  if (may("control_session")) $("#instructor-link").hidden = false;

  let rec = await get(`${base}/recording`);
  // a session of before a restart of the server has no scene any more: UAVs and frames only
  const current = (await get("/api/sessions")).some((s) => s.id === sid);
  const scene = current ? await get(`${base}/scene`).catch(() => EMPTY_SCENE) : EMPTY_SCENE;
  const names = (id) => scene.uavs.find((u) => u.id === id)?.name || `UAV-${id}`;
  document.title = `Replay: ${rec.name} — UAS test bed`;
  $("#session-name").textContent = rec.name;
  let events = prepare(rec.events);
  let period = rec.frames > 1 ? (rec.span_s[1] - rec.span_s[0]) / (rec.frames - 1) : 0.5;

  let selected = null;
  let latest = null;
  let lastFrame = null;
  let snap = null; // the time a frame step sought, until the clock is put on that frame
  let fitted = scene.area.length > 0;
  const map = new MissionMap($("#map"), { onSelect: (id) => select(id) });
  map.setScene(scene);
  map.animDuration = 150; // a frame every 100 ms of wall time
  const table = new StatesTable($("#states"), { onSelect: (id) => select(id), names });
  const follow = el("input", { type: "checkbox", id: "follow-selected" });
  follow.addEventListener("change", () => map.setFollow(follow.checked));
  map.onFollowChange = (on) => { follow.checked = on; };
  // the 3D view as in the HCI: mounted on first use over the map, following the replay clock
  let v3d = null;
  const pane = $("#view3d-pane");
  const toggle3d = el("button#toggle-3d", { type: "button", "aria-pressed": "false", onclick: () => {
    const on = pane.hidden;
    pane.hidden = !on;
    $(".map-wrap").dataset.view = on ? "3d" : "2d"; // the 2D map's controls hide (app.css)
    toggle3d.setAttribute("aria-pressed", String(on));
    toggle3d.textContent = on ? "2D map" : "3D view";
    if (on && !v3d) v3d = mountView3d(pane, { sid, user, uav: selected, replay: player?.state.t_s ?? rec.span_s[0] });
    if (!on) map.invalidate();
  } }, "3D view");
  const showArea = el("button#show-area", { type: "button", onclick: () => { map.setFollow(false); map.fitArea(); } }, "Show area");
  $("#map-tools").append(toggle3d, showArea, el("label.inline", { for: "follow-selected" }, follow, " Follow selected"));

  /** Trails would draw a straight line across a jump: start them afresh. */
  const resetTrails = () => { for (const v of map.uavs.values()) v.trail.setLatLngs([]); };

  const actions = {
    toggle() {
      const s = player.state;
      if (s.playing) return player.send({ cmd: "pause" });
      const [t0, t1] = rec.span_s;
      if (s.speed > 0 && s.t_s >= t1 - 1e-3) actions.seek(t0);
      if (s.speed < 0 && s.t_s <= t0 + 1e-3) actions.seek(t1);
      player.send({ cmd: "play" });
    },
    step(dir) {
      if (player.state.playing) player.send({ cmd: "pause" });
      // land between this frame and the one after the next, then snap the clock to the frame
      const from = lastFrame ?? player.state.t_s;
      snap = Math.round((from + dir * period * (dir > 0 ? 1.5 : 0.5)) * 1000) / 1000;
      actions.seek(snap);
    },
    seek(t_s) {
      player.send({ cmd: "seek", t_s });
    },
    speed() {
      const value = Number(bar.speed.value) * (bar.backwards.checked ? -1 : 1);
      if (Math.sign(value) !== Math.sign(player.state.speed)) resetTrails();
      player.send({ cmd: "speed", speed: value });
    },
  };
  const bar = transportBar($("#transport"), actions);
  const warn = el("p#picture-warning.picture-warning", { role: "alert", hidden: true });
  $(".map-wrap").append(warn, mapLegend({ truth: may("view_truth") }));
  let player = null; // the replay clock (opened below, once the first frame is known)

  // side panels: health, timeline, bookmarks, review
  const side = $("#side");
  const health = el("div#health");
  side.append(panel("Health", "health-panel", health));
  const timelineBox = el("div");
  side.append(panel("Timeline of events", "timeline-panel", timelineBox));
  const list = new EventList(timelineBox, { onSeek: (t) => actions.seek(t), onFilter: (hidden) => bar.seek.setHidden(hidden) });
  bar.seek.setHidden(list.hidden);
  const marks = el("ol#bookmarks.bookmarks", { "aria-label": "bookmarks" });
  const markBox = el("div", {}, marks);
  if (may("control_session")) markBox.prepend(bookmarkForm());
  side.append(panel("Bookmarks", "bookmarks-panel", markBox));
  if (may("view_truth")) side.append(panel("After-action review", "review-panel", reviewBox(), false));
  if (may("control_session")) side.append(panel("Take over from here", "branch-panel", branchBox(), false));

  /** "Branch from here": a new live session from the checkpoint at or before the replay time. */
  function branchBox() {
    const out = el("p#branch-message.hint", { "aria-live": "polite" });
    const go = el("button#branch", { type: "button", onclick: async () => {
      const t_s = Math.round(player.state.t_s * 1000) / 1000;
      go.disabled = true;
      try {
        const s = await post(`${base}/recording/branch`, { t_s });
        out.textContent = `Session ${s.id} flies on from ${clockTenths(s.sim_time_s)}.`;
        location.assign(`/hci/${s.id}`);
      } catch (err) {
        out.textContent = `Cannot branch: ${err.reason || err.message}`;
        go.disabled = false;
      }
    } }, "Branch a live session from here");
    return el("div", {},
      el("p.hint", {}, "The world as it was at the checkpoint at or before the replay time (one every 10 s"
        + " of sim time), with the seats as they were; the trainees fly on from there."), go, out);
  }

  function bookmarkForm() {
    const label = el("input#bookmark-label", { maxlength: 200, placeholder: "e.g. late turn of UAV 2", required: true });
    const add = el("button#bookmark-add", { type: "submit" }, "Add bookmark here");
    const out = el("p#bookmark-message.hint", { "aria-live": "polite" });
    return el("form#bookmark-form", { onsubmit: async (ev) => {
      ev.preventDefault();
      const t_s = Math.round(player.state.t_s * 1000) / 1000;
      try {
        const mark = await post(`${base}/bookmarks`, { t_s, label: label.value.trim() });
        events = prepare([...events, mark]);
        showEvents();
        label.value = "";
        out.textContent = `Bookmark added at ${clockTenths(mark.t_s)}.`;
      } catch (err) {
        out.textContent = `Cannot add the bookmark: ${err.reason || err.message}`;
      }
    } }, field("Bookmark label", label), add, out);
  }

  function reviewBox() {
    const figures = el("div#review-figures");
    const load = el("button#review-load", { type: "button", onclick: async () => {
      figures.replaceChildren(el("p.muted", {}, "Computing the review…"));
      try {
        figures.replaceChildren(reviewFigures(await get(`${base}/recording/aar`)));
      } catch (err) {
        figures.replaceChildren(el("p.error", {}, err.reason || err.message));
      }
    } }, "Show key figures");
    return el("div", {},
      el("ul.links", {},
        el("li", {}, el("a#review-link", { href: `${base}/recording/aar.html`, target: "_blank", rel: "noopener" }, "After-action review (hand-out, printable)")),
        el("li", {}, el("a#export-csv", { href: `${base}/recording/tracks.csv`, download: `tracks-${sid}.csv` }, "True tracks (CSV)")),
        el("li", {}, el("a#export-kml", { href: `${base}/recording/tracks.kml`, download: `tracks-${sid}.kml` }, "True tracks (KML)"))),
      load, figures);
  }

  function reviewFigures(aar) {
    const targets = Object.values(aar.targets || {});
    const rows = [
      ["Coverage at the end", aar.coverage ? `${Math.round(aar.coverage.final * 100)} %` : "–"],
      ["Targets found", `${targets.filter((t) => t.found_at_s !== null).length} of ${targets.length}`],
      ["Minimum separation", aar.separation?.overall_min_m == null ? "–" : `${num(aar.separation.overall_min_m, 1)} m`],
      ["Obstacle incursions", String(aar.obstacle_clearance?.incursions?.length ?? "–")],
      ["Final formation error (RMS)", aar.formation?.final_rms_m == null ? "–" : `${num(aar.formation.final_rms_m, 1)} m`],
    ];
    const people = Object.entries(aar.trainees || {}).map(([name, p]) =>
      el("tr", { dataset: { trainee: name } }, el("td", {}, name), el("td", {}, `${p.accepted}/${p.commands}`),
        el("td", {}, p.latency_s ? `${Math.round(p.latency_s.median * 1000)} ms` : "–"), el("td", {}, clock(p.seat_time_s))));
    return el("div", {},
      el("dl.kv", {}, rows.map(([k, v]) => [el("dt", {}, k), el("dd", {}, v)])),
      people.length ? el("table.list", { "aria-label": "per trainee" },
        el("thead", {}, el("tr", {}, el("th", {}, "Trainee"), el("th", {}, "Accepted"), el("th", {}, "Median ack"), el("th", {}, "Seat time"))),
        el("tbody", {}, people)) : null);
  }

  function showEvents() {
    list.setEvents(events);
    bar.seek.setEvents(events);
    const books = events.filter((e) => e.kind === "bookmark");
    marks.replaceChildren(...(books.length ? books.map((e) => el("li", { dataset: { seq: e.seq, tS: e.t_s, label: e.data.label } },
      el("button.bookmark-jump", { type: "button", "aria-label": `Jump to bookmark ${e.data.label} at ${clockTenths(e.t_s)}`, onclick: () => actions.seek(e.t_s) },
        el("span.time", {}, clockTenths(e.t_s)), " ", e.data.label),
      el("span.muted", {}, ` ${e.actor || ""}`))) : [el("li.muted", {}, "No bookmarks yet.")]));
  }

  function showRecording() {
    const badge = $("#replay-badge");
    badge.dataset.live = String(rec.live);
    badge.textContent = rec.live ? "Replay · session running" : "Replay";
    const live = $("#live-link");
    live.hidden = !rec.live;
    live.href = `/hci/${sid}`;
    period = rec.frames > 1 ? (rec.span_s[1] - rec.span_s[0]) / (rec.frames - 1) : period;
  }

  function select(id) {
    const changed = id !== selected;
    selected = id;
    map.select(id);
    if (v3d && changed) v3d.select(id);
    redraw();
  }

  function redraw() {
    if (!latest) return;
    const uavs = latest.uavs || [];
    table.update(uavs, selected);
    const positions = latest.session?.positions || {};
    renderHealth(health, uavs.find((u) => u.id === selected), scene.uavs.find((u) => u.id === selected),
      { vehicle: positions[`vehicle_operator:${selected}`], sensor: positions[`sensor_operator:${selected}`] });
  }

  function fitToUavs(uavs) {
    if (fitted || !uavs.length) return;
    fitted = true;
    const b = window.L.latLngBounds(uavs.map((u) => [u.lat_deg, u.lon_deg]));
    map.map.fitBounds(b.pad(1.5));
  }

  function onPicture(pic) {
    const r = pic.replay;
    rec.span_s = r.span_s;
    bar.seek.setSpan(r.span_s);
    bar.seek.setTime(r.t_s);
    list.setTime(r.t_s);
    bar.time.textContent = clockTenths(r.t_s);
    if (v3d) v3d.setTime(r.t_s);
    bar.time.dataset.tS = String(r.t_s);
    bar.time.dataset.frameTS = r.frame_t_s === undefined ? "" : String(r.frame_t_s);
    bar.span.textContent = clock(r.span_s[1]);
    const playing = Boolean(r.playing);
    bar.play.dataset.playing = String(playing);
    bar.play.textContent = playing ? "❚❚ Pause" : "▶ Play";
    bar.play.setAttribute("aria-label", playing ? "Pause" : "Play");
    document.body.dataset.speed = String(r.speed);
    document.body.dataset.playing = String(playing);
    if (snap !== null && Math.abs(r.t_s - snap) < 1e-3) {
      snap = null;
      if (r.frame_t_s !== undefined && r.frame_t_s !== r.t_s) actions.seek(r.frame_t_s);
    }
    if (!pic.uavs) return;
    const expected = Math.abs(r.speed || 1) * 0.3 + 2;
    if (lastFrame !== null && Math.abs(r.frame_t_s - lastFrame) > expected) resetTrails();
    lastFrame = r.frame_t_s;
    latest = pic;
    const state = $("#session-state");
    state.textContent = pic.session?.state || "–";
    state.dataset.state = pic.session?.state || "";
    $("#phase").textContent = pic.phase || "–";
    $("#coverage").textContent = pic.search ? `${Math.round(pic.search.progress * 100)} %` : "–";
    fitToUavs(pic.uavs);
    map.update(pic);
    if (selected === null && pic.uavs.length) select(pic.uavs[0].id);
    else redraw();
  }

  showRecording();
  showEvents();
  bar.seek.setSpan(rec.span_s);
  player = openReplay(await firstPicture(rec.span_s), {
    onPicture,
    onError: (reason) => { bar.message.textContent = reason; },
    onStatus: (status, reason) => {
      const link = $("#link-status");
      link.dataset.status = status;
      link.textContent = status === "open" ? "replay clock" : status === "refused" ? `refused: ${reason}`
        : status === "unreadable" ? "replay clock · frame unreadable" : "reconnecting…";
      warn.hidden = status !== "unreadable";
      const at = latest?.replay ? ` (sim ${clockTenths(latest.replay.t_s)})` : "";
      warn.textContent = warn.hidden ? "" : `⚠ ${reason || "frame unreadable"} — showing the last good frame${at}`;
    },
  });

  // a running session's recording grows: refresh its events (the span comes with each frame)
  const refresh = async () => {
    try {
      const was = rec.live;
      rec = await get(`${base}/recording`);
      events = prepare(rec.events);
      showEvents();
      showRecording();
      if (rec.live || was) setTimeout(refresh, 4000);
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
  window.addEventListener("resize", () => map.invalidate());
  if (fitted) map.fitArea();
  document.body.dataset.ready = "true";
}

main().catch((err) => {
  console.warn(err);
  const box = document.getElementById("fatal");
  box.hidden = false;
  box.textContent = err.status === 404 ? `Session ${sid} has no recording.` : `Cannot open the replay of session ${sid}: ${err.reason || err.message}`;
});
