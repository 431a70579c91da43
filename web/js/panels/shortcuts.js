// Keyboard shortcuts of the HCI and their help overlay (`?`). Keys act only when no text field
// has the focus. Steering keys need a UAV the caller may steer (their vehicle seat, or the
// selected UAV for mission command); the server refuses anything else anyway.

import { post } from "../api.js";
import { has, isCommand } from "../roles.js";
import { $, el } from "../ui.js";
import { select, selectedOf, uavName } from "./situation.js";

const KEYS = [
  ["1 … 9", "select UAV 1 … 9"],
  ["← / →", "steer the UAV 10° left / right"],
  ["c", "centre the map on the selected UAV"],
  ["a", "acknowledge the newest alert"],
  ["t (hold)", "push to talk on the comms channel"],
  ["Esc", "cancel the map tool, close this help"],
  ["?", "show or hide this help"],
];

const typing = (e) => e.target instanceof HTMLElement && e.target.closest("input, textarea, select, [contenteditable=true]");

export function mountShortcuts(store, { map, toast = () => {} }) {
  const { sid, user, scene } = store.get();
  const help = el("div#shortcut-help.shortcut-help", { role: "dialog", "aria-label": "keyboard shortcuts", hidden: true },
    el("h3", {}, "Keyboard shortcuts"),
    el("table", {}, ...KEYS.map(([k, what]) => el("tr", {}, el("th", {}, el("kbd", {}, k)), el("td", {}, what)))),
    el("p.hint", {}, "Press ? or Esc to close."));
  document.body.append(help);
  const helpBtn = el("button#shortcuts-button.quiet", { type: "button", title: "Keyboard shortcuts (?)" }, "?");
  helpBtn.addEventListener("click", () => { help.hidden = !help.hidden; });
  ($("#alert-slot") || $(".topbar")).append(helpBtn);

  const steerable = () => {
    const state = store.get();
    if (isCommand(user.role)) return selectedOf(state);
    return state.seat?.kind === "vehicle_operator" ? state.seat.uav : null;
  };
  async function steerBy(delta) {
    const id = steerable();
    if (id === null || id === undefined || !has(user.role, "steer_vehicle")) {
      toast("No UAV to steer: hold a vehicle seat (or select one as mission command)", "warn");
      return;
    }
    const u = (store.get().picture.uavs || []).find((x) => x.id === id);
    if (!u) return;
    const from = u.commanded?.heading_deg ?? u.bearing_deg;
    const heading = Math.round((((from + delta) % 360) + 360) % 360);
    try {
      const [a] = await post(`/api/sessions/${sid}/uavs/${id}/steer`, { heading_deg: heading });
      toast(`heading ${String(heading).padStart(3, "0")}° ${a.result.replaceAll("_", " ")} by ${uavName(scene, id)}`, a.result === "accepted" ? "ok" : "warn");
    } catch (err) {
      toast(`heading ${heading}°: ${err.reason || err.message}`, "warn");
    }
  }
  let talking = false;
  const ptt = (down) => {
    const button = $("#comms-ptt");
    if (!button || button.disabled || talking === down) return;
    talking = down;
    button.dispatchEvent(new PointerEvent(down ? "pointerdown" : "pointerup", { bubbles: true }));
  };

  document.addEventListener("keydown", (e) => {
    if (e.ctrlKey || e.metaKey || e.altKey || typing(e)) return;
    if (e.key === "?") { help.hidden = !help.hidden; e.preventDefault(); return; }
    if (e.key === "Escape") { help.hidden = true; return; }
    if (/^[1-9]$/.test(e.key)) {
      const id = Number(e.key);
      if (scene.uavs.some((u) => u.id === id)) { select(store, id); e.preventDefault(); }
      return;
    }
    if (e.key === "ArrowLeft" || e.key === "ArrowRight") {
      if (e.repeat) return;
      e.preventDefault();
      steerBy(e.key === "ArrowLeft" ? -10 : 10);
      return;
    }
    if (e.key === "c") { map.centreOnSelected(); return; }
    if (e.key === "a") {
      const ack = document.querySelector("#alerts li.alert:not(.acked) button.alert-ack");
      if (ack) ack.click();
      return;
    }
    if (e.key === "t" && !e.repeat) ptt(true);
  });
  document.addEventListener("keyup", (e) => { if (e.key === "t") ptt(false); });
}
