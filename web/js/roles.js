// The role table, for display only (the server refuses anyway): read from the server's
// GET /api/meta (meta.js), never copied here; server/uastb/portal/roles.py is the one table.

import { META } from "./meta.js";

/** Role → the permissions it holds. */
export const PERMISSIONS = META.permissions;
/** Account roles, in the server's order. */
export const ROLES = META.roles;
/** Session position → the account roles that may take it. */
export const POSITION_ROLES = META.position_roles;
/** Positions held for one UAV (their seat key names the UAV; the others name the user). */
export const PER_UAV = META.per_uav;
const COMMAND = META.command_roles;
const SEP = META.seat_key.separator;

export const has = (role, perm) => (PERMISSIONS[role] || []).includes(perm);
export const canTake = (role, position) => (POSITION_ROLES[position] || []).includes(role);
export const isCommand = (role) => COMMAND.includes(role);
export const label = (s) => (s || "").replaceAll("_", " ");

/** A seat's key: "vehicle_operator:3" (per-UAV positions) or "observer:alice" (per user). */
export const seatKey = (position, of) => `${position}${SEP}${of}`;
/** {position, of} of a seat key; `of` is the UAV id (a number) for per-UAV positions. */
export function parseSeat(key) {
  const s = String(key || "");
  const i = s.indexOf(SEP);
  const position = i < 0 ? s : s.slice(0, i);
  const rest = i < 0 ? "" : s.slice(i + SEP.length);
  return { position, of: PER_UAV.includes(position) ? Number(rest) : rest };
}

/** The seat `name` holds in a session's positions: {kind, uav} (uav null for a seat per user), or null. */
export function heldSeat(positions, name) {
  for (const [key, holder] of Object.entries(positions || {})) {
    if (holder !== name) continue;
    const { position, of } = parseSeat(key);
    return { kind: position, uav: PER_UAV.includes(position) ? of : null };
  }
  return null;
}
