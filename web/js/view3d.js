// The 3D situational view and the sensor camera: viser pages served through the portal's
// access-checked proxy (/view3d/{sid}/{kind}/{key}/), embedded as same-origin iframes.
//
//   const v = mountView3d(container, { sid, user, uav });        // the 3D tab
//   const s = mountSensorCamera(container, { sid, user, uav });  // the sensor view panel
//   v.select(uavId); s.select(uavId);  // follow / highlight another UAV (no reload)
//   v.setSession(otherSid);            // another session: a new scene
//   v.destroy();
//
//   const r = mountView3d(container, { sid, user, uav, replay: t_s });  // a replay's 3D view
//   r.setTime(t_s);  // follow the replay clock (PUTs at most 5 times a second, the last wins)
//
// Each mount has its own random key; the UAV it follows is kept under that key on the server
// (PUT /api/sessions/{sid}/view3d/{key}), so the viser client switches at its next frame.

import { api, get } from "./api.js";
import { deg, el } from "./ui.js";

const CSS = "/static/css/view3d.css";

function ensureStyles() {
  if (document.querySelector(`link[href="${CSS}"]`)) return;
  document.head.append(el("link", { rel: "stylesheet", href: CSS }));
}

function newKey() {
  const bytes = new Uint8Array(12);
  crypto.getRandomValues(bytes);
  return btoa(String.fromCharCode(...bytes)).replace(/\+/g, "-").replace(/\//g, "_").replace(/=+$/, "");
}

const SENSOR_RENDER_W = 960; // CSS px the sensor camera is rendered at (then scaled to fit)

const REPLAY_PUT_MS = 200; // setTime sends at most this often

function mount(container, { sid, user, uav = null, kind, title, hud = false, pollMs = 1000, replay = null }) {
  ensureStyles();
  const key = newKey();
  const frame = el("iframe.view3d-frame", { title, referrerpolicy: "same-origin", dataset: { kind } });
  const notice = el("p.view3d-notice", { role: "status", hidden: true });
  const info = hud ? el("p.view3d-hud", { "aria-live": "polite", dataset: { sensor: "", inView: "" } }) : null;
  // A small panel would put viser in its phone layout (its control sheet over the picture):
  // render at a desktop size and scale it down to the panel instead.
  const viewport = kind === "sensor" ? el("div.view3d-viewport", {}, frame) : frame;
  const root = el(`div.view3d.view3d-${kind}`, { dataset: { state: "loading", key } }, viewport, notice, info);
  container.append(root);
  if (kind === "sensor" && typeof ResizeObserver !== "undefined") {
    const fit = () => { frame.style.transform = `scale(${viewport.clientWidth / SENSOR_RENDER_W})`; };
    new ResizeObserver(fit).observe(viewport);
    fit();
  }
  const state = { sid, uav, timer: null, destroyed: false, t_s: replay, sent: 0, timeTimer: null, busy: false };
  if (replay !== null) root.dataset.replay = "true";
  // the view's choices for the server: in replay mode the recorded time it shows, too
  const body = () => (state.t_s === null ? { kind, uav: state.uav } : { kind, uav: state.uav, replay_t_s: Math.max(0, state.t_s) });

  const refuse = (reason) => {
    root.dataset.state = "refused";
    frame.hidden = true;
    notice.hidden = false;
    notice.textContent = `${title} not available: ${reason}`;
  };

  function showHud(view) {
    const s = view.sensor;
    if (!info || !s) return;
    info.dataset.sensor = s.sensor;
    info.dataset.uav = String(s.uav);
    info.dataset.inView = s.in_view.join(",");
    info.dataset.azimuth = String(s.azimuth_deg);
    info.dataset.elevation = String(s.elevation_deg);
    info.dataset.hfov = String(s.hfov_deg);
    const mode = s.sensor === "ir" ? `IR ${s.polarity.replace("_", "-")}` : "EO";
    const seen = s.in_view.length ? `in view: ${s.in_view.join(", ")}` : "no target in view";
    info.textContent = `UAV ${s.uav} · ${mode} · az ${deg(s.azimuth_deg)} el ${deg(s.elevation_deg)} FOV ${deg(s.hfov_deg)} · ${seen}`;
  }

  async function poll() {
    if (state.destroyed || !hud) return;
    try {
      showHud(await get(`/api/sessions/${state.sid}/view3d/${key}?kind=${kind}`, { redirect: false }));
    } catch (err) {
      if (err.status === 403 || err.status === 404) return refuse(err.reason);
    }
    state.timer = setTimeout(poll, pollMs);
  }

  async function open() {
    clearTimeout(state.timer);
    root.dataset.state = "loading";
    try {
      const view = await api("PUT", `/api/sessions/${state.sid}/view3d/${key}`, body(), { redirect: false });
      showHud(view);
    } catch (err) {
      return refuse(err.reason || err.message);
    }
    frame.hidden = false;
    notice.hidden = true;
    frame.src = `/view3d/${state.sid}/${kind}/${key}/`;
    frame.addEventListener("load", () => { root.dataset.state = "open"; }, { once: true });
    if (hud) state.timer = setTimeout(poll, pollMs);
  }

  open();
  const handle = {
    key,
    root,
    frame,
    user,
    /** Follow (sensor) or highlight (3D view) another UAV; the scene switches without reload. */
    async select(uavId) {
      state.uav = uavId;
      if (root.dataset.state === "refused") return;
      try {
        showHud(await api("PUT", `/api/sessions/${state.sid}/view3d/${key}`, body(), { redirect: false }));
      } catch (err) {
        refuse(err.reason || err.message);
      }
    },
    /** Replay mode: show the recording at sim time ``t_s`` (throttled; the latest time wins). */
    setTime(t_s) {
      if (state.t_s === null || state.destroyed || !Number.isFinite(t_s)) return;
      state.t_s = t_s;
      root.dataset.tS = String(t_s);
      if (state.timeTimer !== null || state.busy || root.dataset.state === "refused") return;
      const wait = Math.max(0, state.sent + REPLAY_PUT_MS - Date.now());
      state.timeTimer = setTimeout(async () => {
        state.timeTimer = null;
        if (state.destroyed) return;
        state.busy = true;
        state.sent = Date.now();
        const sent = state.t_s;
        try {
          showHud(await api("PUT", `/api/sessions/${state.sid}/view3d/${key}`, body(), { redirect: false }));
          root.dataset.shownTS = String(sent);
        } catch (err) {
          if (err.status === 403 || err.status === 404) refuse(err.reason || err.message);
        } finally {
          state.busy = false;
        }
        if (state.t_s !== sent) handle.setTime(state.t_s);
      }, wait);
    },
    /** Show another session (a new scene, checked against that session's seat). */
    setSession(newSid, uavId = null) {
      state.sid = newSid;
      state.uav = uavId;
      return open();
    },
    destroy() {
      state.destroyed = true;
      clearTimeout(state.timer);
      clearTimeout(state.timeTimer);
      frame.src = "about:blank";
      root.remove();
    },
  };
  return handle;
}

/** The 3D situational view (swarm, area, obstacles, routes, targets; frustums for sensor seats). */
export function mountView3d(container, { sid, user, uav = null, replay = null } = {}) {
  return mount(container, { sid, user, uav, kind: "map", title: "3D view", replay });
}

/** The sensor camera of one UAV: its gimbal's view, EO or IR, with the targets in view listed. */
export function mountSensorCamera(container, { sid, user, uav = null, pollMs = 1000 } = {}) {
  return mount(container, { sid, user, uav, kind: "sensor", title: "Sensor camera", hud: true, pollMs });
}
