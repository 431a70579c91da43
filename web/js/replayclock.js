// The replay clock of a session's recording over its websocket (GET /api/sessions/{id}/replay):
// frames pushed at the clock's pace, and the commands that move it (play, pause, seek, speed).

import { get, objectStream, reconnecting } from "./api.js";

/**
 * The replay clock over the websocket: onPicture(picture) for every frame, onError(reason) for
 * refused commands, onStatus(status, reason) — "unreadable" for a frame that cannot be read or
 * shown (the last good one stays; the next good one says "open" again). Reconnects where it
 * was (time, speed, playing).
 */
export function openReplay(sid, t_s, { onPicture, onError, onStatus }) {
  const state = { t_s, speed: 1, playing: false };
  const queue = [];
  const sock = reconnecting(() => `/api/sessions/${sid}/replay?t_s=${state.t_s}&speed=${state.speed}`, {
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
export async function firstPicture(sid, [t0, t1]) {
  for (const dt of [0, 0.5, 1, 2, 5]) {
    const t = Math.min(t0 + dt, t1);
    const pic = await get(`/api/sessions/${sid}/recording/frame?t_s=${t}`).catch(() => null);
    if (pic && (pic.uavs || []).length) return t;
  }
  return t0;
}
