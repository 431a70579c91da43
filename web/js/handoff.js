// Handoff of a UAV between operators: request control; the holder (or an instructor) sees the
// pending requests and grants or denies them. The console follows the session's positions.

import { post } from "./api.js";
import { AckLog, el, field, reallyDo } from "./ui.js";
import { has, isCommand, label, parseSeat } from "./roles.js";

export function handoffPanel(root, ctx) {
  const position = ctx.position?.kind === "sensor_operator" || ctx.user.role === "sensor_operator" ? "sensor_operator" : "vehicle_operator";
  const uav = el("select", { name: "handoff_uav" }, ctx.scene.uavs.map((u) => el("option", { value: u.id }, u.name)));
  const pending = el("ul.pending", { "aria-label": "pending handoff requests" });
  // the page's log when it keeps one (it survives the rebuild a grant causes), else our own
  const logRoot = ctx.handoffLog ? ctx.handoffLog.root : el("div");
  const acks = ctx.handoffLog ? ctx.handoffLog.acks : new AckLog(logRoot);
  const call = (uid, body, what) => acks.run(what, post(`/api/sessions/${ctx.sid}/uavs/${uid}/handoff`, { position, ...body }), { quiet: ["request", "grant"].includes(body.action) })
    .then((r) => {
      if (!r) return r;
      if (body.action === "request") acks.add(`UAV ${uid}`, r.granted ? "granted" : "pending", r.granted ? `you hold ${r.position}` : `held by ${r.holder}; queue: ${r.pending.join(", ")}`);
      if (body.action === "grant") {
        const seat = `${label(body.position || position)} of UAV ${uid}`;
        acks.add(`handed UAV ${uid} to ${body.to}`, "ok", `${body.to} now holds ${seat}`);
        if (ctx.toast) ctx.toast(`Handed UAV ${uid} to ${body.to} (${seat}).`);
      }
      ctx.refresh();
      return r;
    });
  /** Ask for a UAV; a seat held for another UAV is given up when it is granted: ask first, as
   * the lobby does. */
  const request = (uid) => {
    if (mine && mine.uav !== uid && !reallyDo(`Ask for UAV ${uid}? You hold ${label(mine.kind)} of UAV ${mine.uav}: `
      + `when the request is granted you give it up (one seat per trainee).`)) return null;
    return call(uid, { action: "request" }, `request control of UAV ${uid}`);
  };
  const canRequest = has(ctx.user.role, "request_handoff");
  const canGrant = has(ctx.user.role, "grant_handoff");
  const mine = ctx.position && ctx.position.uav !== null ? ctx.position : null;
  root.append(...[
    mine ? el("div.row", {}, el("span", {}, `You hold ${label(mine.kind)} of UAV ${mine.uav}.`),
      el("button", { type: "button", onclick: () => call(mine.uav, { action: "release", position: mine.kind }, `release UAV ${mine.uav}`) }, "Release")) : null,
    canRequest ? el("div.row", {}, field("UAV", uav),
      el("button", { type: "button", onclick: () => request(Number(uav.value)) }, "Request control")) : null,
    canGrant ? el("div", {}, el("h4", {}, "Requests to you"), pending) : null,
    logRoot,
  ].filter(Boolean)); // (append would write "null" for a part not shown)
  let sig = "";
  return {
    update(session) {
      if (!canGrant) return;
      const requests = session.handoff_requests;
      const next = JSON.stringify([requests, session.positions]);
      if (next === sig) return;
      sig = next;
      if (requests === undefined) {
        pending.replaceChildren(el("li.muted", {}, "(this server does not report pending requests)"));
        return;
      }
      const items = [];
      for (const [seat, users] of Object.entries(requests || {})) {
        const { position: kind, of: uid } = parseSeat(seat);
        const holder = session.positions[seat];
        if (!isCommand(ctx.user.role) && holder !== ctx.user.name) continue;
        const as = { position: kind };
        for (const u of users) {
          items.push(el("li", { dataset: { uavId: uid, requester: u, seat } }, `${u} asks for ${label(kind)} of UAV ${uid}${holder ? ` (held by ${holder})` : ""} `,
            el("span", {},
              el("button", { type: "button", onclick: () => call(uid, { action: "grant", to: u, ...as }, `grant UAV ${uid} to ${u}`) }, "Grant"),
              " ",
              el("button", { type: "button", onclick: () => call(uid, { action: "deny", to: u, ...as }, `deny ${u} UAV ${uid}`) }, "Deny"))));
        }
      }
      pending.replaceChildren(...(items.length ? items : [el("li.muted", {}, "none")]));
    },
  };
}
