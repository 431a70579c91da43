// The replay page's own panels: the transport bar (play, frame steps, speed, direction, the
// seek bar), the timeline of events, bookmarks, the after-action review and "branch from here",
// the recording's badge in the topbar, the recorded session figures and the replay clock's link.
//
// Store keys: rec (the recording's summary), events (prepared, in time order), hidden (event
// categories filtered out), span ([t0, t1] s), clock (the latest frame's replay clock: t_s,
// frame_t_s, speed, playing, span_s), picture (the latest frame with UAVs), link ({status,
// reason}), refusal (the reason of the last command refused).

import { get, post } from "../api.js";
import { EventList, SeekBar, clockTenths, prepare } from "../timeline.js";
import { $, clock, el, field, num } from "../ui.js";
import { panel } from "./situation.js";

const SPEEDS = [0.25, 0.5, 1, 2, 4, 8, 16, 32];

/** The transport bar in `root`: actions.toggle(), step(±1), seek(t_s), speed(signed speed). */
export function mountTransport(root, store, actions) {
  const play = el("button#play-toggle.primary", { type: "button", "aria-label": "Play", dataset: { playing: "false" }, onclick: actions.toggle }, "▶ Play");
  const back = el("button#step-back", { type: "button", "aria-label": "Step back one frame", title: "Step back one frame (←)", onclick: () => actions.step(-1) }, "−1 frame");
  const fwd = el("button#step-forward", { type: "button", "aria-label": "Step forward one frame", title: "Step forward one frame (→)", onclick: () => actions.step(1) }, "+1 frame");
  const speed = el("select#speed", {}, SPEEDS.map((s) => el("option", { value: String(s), selected: s === 1 }, `${s}×`)));
  const backwards = el("input#backwards", { type: "checkbox" });
  const setSpeed = () => actions.speed(Number(speed.value) * (backwards.checked ? -1 : 1));
  speed.addEventListener("change", setSpeed);
  backwards.addEventListener("change", setSpeed);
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

  store.subscribe("hidden", (hidden) => seek.setHidden(hidden), { now: true });
  store.subscribe("events", (events) => seek.setEvents(events), { now: true });
  seek.setSpan(store.get().span);
  store.subscribe("clock", (r) => {
    seek.setSpan(r.span_s);
    seek.setTime(r.t_s);
    time.textContent = clockTenths(r.t_s);
    time.dataset.tS = String(r.t_s);
    time.dataset.frameTS = r.frame_t_s === undefined ? "" : String(r.frame_t_s);
    span.textContent = clock(r.span_s[1]);
    const playing = Boolean(r.playing);
    play.dataset.playing = String(playing);
    play.textContent = playing ? "❚❚ Pause" : "▶ Play";
    play.setAttribute("aria-label", playing ? "Pause" : "Play");
    document.body.dataset.speed = String(r.speed);
    document.body.dataset.playing = String(playing);
  });
  store.subscribe("refusal", (reason) => { message.textContent = reason; });
}

/** The recording's badge ("session running") and the link to the live HCI, in the topbar. */
export function mountRecording(store) {
  const { sid } = store.get();
  store.subscribe("rec", (rec) => {
    const badge = $("#replay-badge");
    badge.dataset.live = String(rec.live);
    badge.textContent = rec.live ? "Replay · session running" : "Replay";
    const live = $("#live-link");
    live.hidden = !rec.live;
    live.href = `/hci/${sid}`;
  }, { now: true });
}

/** The recorded session's state, phase and coverage at the replay time (topbar). */
export function mountRecordedFigures(store) {
  store.subscribe("picture", (pic) => {
    const state = $("#session-state");
    state.textContent = pic.session?.state || "–";
    state.dataset.state = pic.session?.state || "";
    $("#phase").textContent = pic.phase || "–";
    $("#coverage").textContent = pic.search ? `${Math.round(pic.search.progress * 100)} %` : "–";
  });
}

/** The replay clock's link status, and `warn` over the map while a frame cannot be shown. */
export function mountReplayLink(warn, store) {
  store.subscribe("link", ({ status, reason }, _before, state) => {
    const link = $("#link-status");
    link.dataset.status = status;
    link.textContent = status === "open" ? "replay clock" : status === "refused" ? `refused: ${reason}`
      : status === "unreadable" ? "replay clock · frame unreadable" : "reconnecting…";
    warn.hidden = status !== "unreadable";
    const at = state.picture?.replay ? ` (sim ${clockTenths(state.picture.replay.t_s)})` : "";
    warn.textContent = warn.hidden ? "" : `⚠ ${reason || "frame unreadable"} — showing the last good frame${at}`;
  });
}

/** The timeline of events (filterable by category; a click seeks), appended to `side`. */
export function mountTimeline(side, store, { onSeek }) {
  const box = el("div");
  side.append(panel("Timeline of events", "timeline-panel", box));
  const list = new EventList(box, { onSeek, onFilter: (hidden) => store.set({ hidden: new Set(hidden) }) });
  store.set({ hidden: new Set(list.hidden) });
  store.subscribe("events", (events) => list.setEvents(events), { now: true });
  store.subscribe("clock", (r) => list.setTime(r.t_s));
}

/** Bookmarks (a click seeks), and for instructors the form that adds one at now() (sim s). */
export function mountBookmarks(side, store, { onSeek, form, now }) {
  const { sid } = store.get();
  const marks = el("ol#bookmarks.bookmarks", { "aria-label": "bookmarks" });
  const box = el("div", {}, marks);
  if (form) box.prepend(bookmarkForm());
  side.append(panel("Bookmarks", "bookmarks-panel", box));

  function bookmarkForm() {
    const label = el("input#bookmark-label", { maxlength: 200, placeholder: "e.g. late turn of UAV 2", required: true });
    const add = el("button#bookmark-add", { type: "submit" }, "Add bookmark here");
    const out = el("p#bookmark-message.hint", { "aria-live": "polite" });
    return el("form#bookmark-form", { onsubmit: async (ev) => {
      ev.preventDefault();
      const t_s = Math.round(now() * 1000) / 1000;
      try {
        const mark = await post(`/api/sessions/${sid}/bookmarks`, { t_s, label: label.value.trim() });
        store.update((s) => ({ events: prepare([...s.events, mark]) }));
        label.value = "";
        out.textContent = `Bookmark added at ${clockTenths(mark.t_s)}.`;
      } catch (err) {
        out.textContent = `Cannot add the bookmark: ${err.reason || err.message}`;
      }
    } }, field("Bookmark label", label), add, out);
  }

  store.subscribe("events", (events) => {
    const books = events.filter((e) => e.kind === "bookmark");
    marks.replaceChildren(...(books.length ? books.map((e) => el("li", { dataset: { seq: e.seq, tS: e.t_s, label: e.data.label } },
      el("button.bookmark-jump", { type: "button", "aria-label": `Jump to bookmark ${e.data.label} at ${clockTenths(e.t_s)}`, onclick: () => onSeek(e.t_s) },
        el("span.time", {}, clockTenths(e.t_s)), " ", e.data.label),
      el("span.muted", {}, ` ${e.actor || ""}`))) : [el("li.muted", {}, "No bookmarks yet.")]));
  }, { now: true });
}

/** The after-action review: the hand-out, the track exports and the key figures on demand. */
export function mountReview(side, store) {
  const { sid } = store.get();
  const base = `/api/sessions/${sid}`;
  const figures = el("div#review-figures");
  const load = el("button#review-load", { type: "button", onclick: async () => {
    figures.replaceChildren(el("p.muted", {}, "Computing the review…"));
    try {
      figures.replaceChildren(reviewFigures(await get(`${base}/recording/aar`)));
    } catch (err) {
      figures.replaceChildren(el("p.error", {}, err.reason || err.message));
    }
  } }, "Show key figures");
  side.append(panel("After-action review", "review-panel", el("div", {},
    el("ul.links", {},
      el("li", {}, el("a#review-link", { href: `${base}/recording/aar.html`, target: "_blank", rel: "noopener" }, "After-action review (hand-out, printable)")),
      el("li", {}, el("a#export-csv", { href: `${base}/recording/tracks.csv`, download: `tracks-${sid}.csv` }, "True tracks (CSV)")),
      el("li", {}, el("a#export-kml", { href: `${base}/recording/tracks.kml`, download: `tracks-${sid}.kml` }, "True tracks (KML)"))),
    load, figures), false));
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

/** "Branch from here": a new live session from the checkpoint at or before now() (sim s). */
export function mountBranch(side, store, { now }) {
  const { sid } = store.get();
  const out = el("p#branch-message.hint", { "aria-live": "polite" });
  const go = el("button#branch", { type: "button", onclick: async () => {
    const t_s = Math.round(now() * 1000) / 1000;
    go.disabled = true;
    try {
      const s = await post(`/api/sessions/${sid}/recording/branch`, { t_s });
      out.textContent = `Session ${s.id} flies on from ${clockTenths(s.sim_time_s)}.`;
      location.assign(`/hci/${s.id}`);
    } catch (err) {
      out.textContent = `Cannot branch: ${err.reason || err.message}`;
      go.disabled = false;
    }
  } }, "Branch a live session from here");
  side.append(panel("Take over from here", "branch-panel", el("div", {},
    el("p.hint", {}, "The world as it was at the checkpoint at or before the replay time (one every 10 s"
      + " of sim time), with the seats as they were; the trainees fly on from there."), go, out), false));
}
