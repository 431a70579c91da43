// The HCI's status panels: the topbar's session figures and the caller's position, the banners
// over the map (session ended, data link down, link lost, the live picture's state) and the
// toasts that say a seat was gained or lost.
//
// Store keys: session (the latest summary), picture, seat ({kind, uav} or null), link ({status,
// reason} of the live stream), goodAt (wall time of the last good picture), selection, tool.

import { post } from "../api.js";
import { linkLost } from "../meta.js";
import { has, isCommand, label } from "../roles.js";
import { $, clock, el } from "../ui.js";
import { ENDED } from "./consoles.js";
import { uavName } from "./situation.js";

/** Ended states an instructor can resume from the last checkpoint (SessionManager). */
const RESUMABLE = new Set(["interrupted", "error"]);

/** "the vehicle seat of UAV 3", "an observer seat": a position for messages. */
function seatName(pos) {
  if (!pos) return "no seat";
  if (pos.uav !== null) return `the ${pos.kind === "sensor_operator" ? "sensor" : "vehicle"} seat of UAV ${pos.uav}`;
  return `${pos.kind === "observer" ? "an" : "a"} ${label(pos.kind)} seat`;
}

/** The session's name, state, sim clock and time scale, phase and coverage; the caller's position. */
export function mountHeader(store) {
  const { user, scene } = store.get();
  const command = isCommand(user.role);
  store.subscribe("seat", (pos) => {
    $("#position").textContent = command ? `${label(user.role)} (all UAVs)` : pos ? `${label(pos.kind)}${pos.uav !== null ? ` of ${uavName(scene, pos.uav)}` : ""}` : "no position";
    document.body.dataset.position = pos ? pos.kind : command ? "commander" : "none";
  }, { now: true });
  store.subscribe("session", (session) => {
    $("#session-name").textContent = session.name;
    const state = $("#session-state");
    state.textContent = session.state;
    state.dataset.state = session.state;
    $("#sim-time").textContent = clock(session.sim_time_s);
    showScale(session.time_scale);
  }, { now: true });
  store.subscribe("picture", (pic) => {
    if (pic.t_s !== undefined) $("#sim-time").textContent = clock(pic.t_s);
    $("#phase").textContent = pic.phase || "–";
    $("#coverage").textContent = pic.search ? `${Math.round(pic.search.progress * 100)} %` : "–";
  });
}

/** The time scale beside the sim clock ("×10"), and what both mean in its tooltip. */
function showScale(scale) {
  const x = Number(scale);
  $("#time-scale").textContent = Number.isFinite(x) ? `×${x}` : "";
  $("#sim-clock").title = "Simulation time: the mission clock (min:s) since the session started; it stops while paused."
    + (Number.isFinite(x) ? ` Time scale ×${x}: ${x === 1 ? "sim time runs as fast as the wall clock" : `1 s of wall time is ${x} s of sim time`}.` : "");
}

/** The banners: session ended (with resume and replay), data link down, link lost (stale
 * positions), and the live picture's state with the link status of the topbar. */
export function mountBanners(store) {
  const { sid, user, scene } = store.get();
  const isEnded = (session) => ENDED.has(session.state);

  /** An instructor resumes a session in error (or interrupted) from its last checkpoint. */
  function resumeButton(session) {
    if (!RESUMABLE.has(session.state) || !has(user.role, "control_session")) return null;
    const go = el("button#resume-session.primary", { type: "button", dataset: { keepEnabled: "true" },
      onclick: async () => {
        go.disabled = true;
        try {
          await post(`/api/sessions/${sid}/resume`);
          location.reload(); // the resumed session is a new world: a new live picture
        } catch (err) {
          go.disabled = false;
          go.after(el("span.error", {}, ` Cannot resume: ${err.reason || err.message}`));
        }
      } }, "Resume from the last checkpoint");
    return el("span", {}, go, " ");
  }

  // a stopped (finished, …) session takes no commands: say so (the consoles close themselves);
  // told again at each pick of a UAV, as the consoles are drawn again then
  let ended = false;
  store.subscribe(["session", "selection"], ([session]) => {
    const now = isEnded(session);
    if (now && !ended) store.set({ tool: null });
    ended = now;
    document.body.dataset.ended = String(now);
    const banner = $("#ended-banner");
    banner.hidden = !now;
    if (now) {
      const recorded = session.sim_time_s > 0; // a session stopped before it ran has no recording
      const why = session.error ? ` — ${session.error}` : "";
      banner.replaceChildren(`This session has ${session.state === "finished" ? "finished" : `ended (${session.state}${why})`}: commands are closed. `,
        resumeButton(session),
        recorded ? el("a", { href: `/replay/${sid}` }, "Open its replay") : null, recorded ? " · " : null,
        el("a", { href: "/lobby" }, "Lobby"));
    }
  }, { now: true });

  // the link status of the topbar, and a banner while the picture shown is not the latest
  store.subscribe(["link", "session", "selection"], ([{ status, reason }, session], _before, state) => {
    const { goodAt, picture } = state;
    const node = $("#link-status");
    const over = isEnded(session) && (status === "open" || status === "closed"); // no live picture to expect
    node.dataset.status = over ? "ended" : status;
    node.textContent = over ? "ended"
      : status === "open" ? "live"
        : status === "unreadable" ? "live · picture unreadable"
          : status === "refused" ? `refused: ${reason}`
            : status === "connecting" ? "connecting…" : "reconnecting…";
    const warn = $("#picture-warning");
    const stale = status === "unreadable" || (status === "closed" && goodAt !== null && !isEnded(session));
    warn.hidden = !stale && status !== "refused";
    if (status === "refused") {
      // the stream was refused or ended by the server (a seat given up or handed over): the
      // picture shown stops here; the lobby is where a trainee takes a seat again
      warn.replaceChildren(`⚠ ${reason || "the live picture was refused"} — the picture has stopped. `,
        el("a", { href: "/lobby" }, "Back to the lobby"));
    } else if (stale) {
      const since = goodAt === null ? "" : ` from ${goodAt.toLocaleTimeString([], { hour12: false })}`;
      const what = status === "unreadable" ? `⚠ ${reason || "picture unreadable"}` : "⚠ connection lost, reconnecting";
      warn.textContent = `${what} — showing the last good picture${since} (sim ${clock(picture.t_s)}), not the current one`;
    }
  }, { now: true });

  /** While the session's data link is down (its XMPP server restarting), every role sees it:
   * the positions shown are the last that arrived, and commands answer "data link down". */
  store.subscribe("session", (session) => {
    const dl = session.data_link;
    const down = !!dl && !dl.up && !isEnded(session);
    const node = $("#datalink-banner");
    node.hidden = !down;
    document.body.dataset.datalink = down ? "down" : "up";
    if (down) node.textContent = `⚠ ${dl.reason || "data link down"} — positions are stale; commands get no answer`;
  }, { now: true });

  store.subscribe("picture", (pic) => {
    const lost = (pic.uavs || []).filter(linkLost);
    const warn = $("#stale-warning");
    warn.hidden = !lost.length;
    warn.textContent = lost.length ? `⚠ link lost: ${lost.map((u) => uavName(scene, u.id)).join(", ")} (stale positions)` : "";
  });
}

/** Short messages over the map that survive the consoles' rebuild (stacked, fade out); a seat
 * gained or lost says so. Returns toast(text, kind). */
export function mountToasts(box, store) {
  function toast(text, kind = "ok") {
    const item = el(`p.toast.${kind}`, { role: "status" }, text);
    box.prepend(item);
    while (box.children.length > 3) box.lastChild.remove();
    setTimeout(() => item.remove(), 10_000);
  }
  store.subscribe("seat", (pos, before) => {
    if (before) toast(`You no longer hold ${seatName(before)}.`, pos ? "ok" : "warn");
    if (pos) toast(`You now hold ${seatName(pos)}.`);
  });
  return toast;
}
