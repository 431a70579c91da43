// A mirror of server/uastb/portal/roles.py, for display only (the server refuses anyway).

const ALL = [
  "manage_users", "create_session", "control_session", "assign_positions", "view_map",
  "view_sensor", "view_truth", "steer_vehicle", "steer_payload", "command_swarm",
  "inject_events", "upload_routes", "request_handoff", "grant_handoff", "chat",
];

export const PERMISSIONS = {
  instructor: ALL,
  mission_commander: ALL,
  vehicle_operator: ["view_map", "view_sensor", "steer_vehicle", "upload_routes",
    "request_handoff", "grant_handoff", "chat", "create_session"],
  sensor_operator: ["view_map", "view_sensor", "steer_payload", "request_handoff",
    "grant_handoff", "chat", "create_session"],
  observer: ["view_map", "view_sensor", "chat"],
  planner: ["view_map", "chat"],
};

export const ROLES = Object.keys(PERMISSIONS);

const COMMAND = ["instructor", "mission_commander"];
/** Session positions a trainee can join, and the account roles that may take each. */
export const POSITION_ROLES = {
  vehicle_operator: [...COMMAND, "vehicle_operator"],
  sensor_operator: [...COMMAND, "sensor_operator"],
  observer: ROLES.filter((r) => r !== "planner"),
  planner: ROLES,
};
export const PER_UAV = ["vehicle_operator", "sensor_operator"];

export const has = (role, perm) => (PERMISSIONS[role] || []).includes(perm);
export const canTake = (role, position) => (POSITION_ROLES[position] || []).includes(role);
export const isCommand = (role) => COMMAND.includes(role);
export const label = (s) => (s || "").replaceAll("_", " ");
