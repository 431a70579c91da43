"""The permission matrix: roles, permissions, session positions (seed §5), as one table."""

from __future__ import annotations

from enum import StrEnum

from uastb.domain.seat import Position


class Role(StrEnum):
    """An account's role (seed §5)."""

    INSTRUCTOR = "instructor"
    MISSION_COMMANDER = "mission_commander"
    VEHICLE_OPERATOR = "vehicle_operator"
    SENSOR_OPERATOR = "sensor_operator"
    OBSERVER = "observer"
    PLANNER = "planner"


class Perm(StrEnum):
    """One thing a user may do in the portal or in a training session."""

    MANAGE_USERS = "manage_users"
    CREATE_SESSION = "create_session"
    CONTROL_SESSION = "control_session"  # start / pause / resume / stop / time scale
    ASSIGN_POSITIONS = "assign_positions"
    VIEW_MAP = "view_map"
    VIEW_SENSOR = "view_sensor"
    VIEW_TRUTH = "view_truth"
    STEER_VEHICLE = "steer_vehicle"  # flight mode, heading/altitude/speed, routes, loiter zones
    STEER_PAYLOAD = "steer_payload"  # payload steering and zoom
    COMMAND_SWARM = "command_swarm"  # formation waypoints to the swarm
    INJECT_EVENTS = "inject_events"
    UPLOAD_ROUTES = "upload_routes"
    REQUEST_HANDOFF = "request_handoff"
    GRANT_HANDOFF = "grant_handoff"
    CHAT = "chat"


_ALL = frozenset(Perm)
_P = Perm

PERMISSIONS: dict[Role, frozenset[Perm]] = {
    Role.INSTRUCTOR: _ALL,
    Role.MISSION_COMMANDER: _ALL,
    Role.VEHICLE_OPERATOR: frozenset(
        {
            _P.VIEW_MAP,
            _P.VIEW_SENSOR,
            _P.STEER_VEHICLE,
            _P.UPLOAD_ROUTES,
            _P.REQUEST_HANDOFF,
            _P.GRANT_HANDOFF,
            _P.CHAT,
            _P.CREATE_SESSION,
        }
    ),
    Role.SENSOR_OPERATOR: frozenset(
        {
            _P.VIEW_MAP,
            _P.VIEW_SENSOR,
            _P.STEER_PAYLOAD,
            _P.REQUEST_HANDOFF,
            _P.GRANT_HANDOFF,
            _P.CHAT,
            _P.CREATE_SESSION,
        }
    ),
    Role.OBSERVER: frozenset({_P.VIEW_MAP, _P.VIEW_SENSOR, _P.CHAT}),
    Role.PLANNER: frozenset({_P.VIEW_MAP, _P.CHAT}),
}
"""The permission matrix (seed §5). Every check in the portal reads this table."""

COMMAND_ROLES = frozenset({Role.INSTRUCTOR, Role.MISSION_COMMANDER})
"""Roles that command the whole session (any UAV, any seat, all channels)."""
_COMMAND = COMMAND_ROLES

POSITION_ROLES: dict[Position, frozenset[Role]] = {
    Position.INSTRUCTOR: frozenset({Role.INSTRUCTOR}),
    Position.MISSION_COMMANDER: _COMMAND,
    Position.VEHICLE_OPERATOR: _COMMAND | {Role.VEHICLE_OPERATOR},
    Position.SENSOR_OPERATOR: _COMMAND | {Role.SENSOR_OPERATOR},
    Position.OBSERVER: frozenset(Role) - {Role.PLANNER},
    Position.PLANNER: frozenset(Role),
}
"""Which account roles may take which session position. A role never takes a position that
carries a permission the role lacks; the instructor's seat is kept for instructors."""

SCOPED_PERMS: frozenset[Perm] = frozenset({Perm.STEER_VEHICLE, Perm.STEER_PAYLOAD})
"""Permissions acting on one UAV only (the one the user holds); the session layer scopes them."""

ROLE_SUMMARY: dict[Role, str] = {
    Role.INSTRUCTOR: "instructors manipulate all areas",
    Role.MISSION_COMMANDER: "mission commanders manipulate all areas",
    Role.VEHICLE_OPERATOR: (
        "vehicle operators drive flight controls and execute routes and loiter zones of the UAV "
        "they hold"
    ),
    Role.SENSOR_OPERATOR: "sensor operators steer and zoom the payload of the UAV they hold",
    Role.OBSERVER: "observers view the map and sensor output",
    Role.PLANNER: "planners view the map only",
}


def has_perm(role: Role | str, perm: Perm | str) -> bool:
    """True when `role` holds `perm` in the matrix; unknown roles hold nothing."""
    try:
        return Perm(perm) in PERMISSIONS[Role(role)]
    except ValueError:
        return False


def can_take(role: Role | str, position: Position | str) -> bool:
    """True when an account of `role` may take session `position`."""
    try:
        return Role(role) in POSITION_ROLES[Position(position)]
    except ValueError:
        return False


def may_manage_account(
    actor: Role | str, current: Role | str | None, new: Role | str | None
) -> bool:
    """Whether an account manager of role ``actor`` may create, change or delete an account
    whose role is ``current`` (None: it is being created) giving it role ``new`` (None: the role
    stays). Only instructors create, promote, edit or delete instructors: a mission commander
    who manages trainees cannot make itself (or anyone) an instructor."""
    if Role(actor) is Role.INSTRUCTOR:
        return True
    return Role.INSTRUCTOR not in {Role(r) for r in (current, new) if r is not None}


def position_perms(position: Position | str) -> frozenset[Perm]:
    """The permissions a session position carries (those of the role of the same name)."""
    return PERMISSIONS[Role(Position(position).value)]


def scoped(perm: Perm | str) -> bool:
    """True for permissions that act on the single UAV a user holds (enforced by sessions)."""
    return Perm(perm) in SCOPED_PERMS


def roles_with(perm: Perm | str) -> list[Role]:
    """The roles holding `perm`, in declaration order."""
    return [r for r in Role if Perm(perm) in PERMISSIONS[r]]


def explain(role: Role | str, perm: Perm | str) -> str:
    """Human-readable reason for a permission decision (the text of a 403)."""
    try:
        r = Role(role)
    except ValueError:
        return f"unknown role '{role}' holds no permissions"
    p = Perm(perm)
    if has_perm(r, p):
        return f"role '{r}' has permission '{p}'"
    holders = ", ".join(roles_with(p))
    return f"role '{r}' lacks permission '{p}' ({ROLE_SUMMARY[r]}); roles with '{p}': {holders}"
