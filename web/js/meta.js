// Facts the server names once (GET /api/meta, server/uastb/portal/routers/meta.py): the role
// table, the seat-key format, the recording's event kinds, the default altitude and the
// link-lost threshold. Fetched once per page (an ES module is evaluated once); the modules that
// import it wait for the answer (top-level await), so their own users read it synchronously.

import { get } from "./api.js";

/** The server's facts (public: no sign-in needed, so the login page may load it too). */
export const META = Object.freeze(await get("/api/meta", { redirect: false }));

/** A UAV whose last report is older than this (s) is shown as "link lost". */
export const LINK_LOST_S = META.link_lost_s;
/** The cruise altitude (m) of a UAV whose scenario names none. */
export const DEFAULT_ALT_M = META.default_alt_m;

/** True when a UAV of the picture shows as "link lost" (too old a report, or the server says so). */
export const linkLost = (u) => u.link_age_s > LINK_LOST_S || (u.health?.warnings || []).includes("link lost");
