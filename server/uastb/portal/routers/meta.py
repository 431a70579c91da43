"""Static facts for the browser, named once on the server: GET /api/meta.

The role table (roles, each role's permissions, which roles may take which session position),
the seat-key format, the kinds of event a recording holds, the default cruise altitude and the
link-lost threshold. web/js/meta.js fetches it once per page; roles.js and timeline.js read it
instead of keeping copies.

No sign-in is needed (like /api/health): the answer is the same for everyone, holds nothing about
accounts or sessions, and says no more than the portal's own JavaScript always told every
visitor; the login page and the replay timeline's modules load it before anyone is signed in.
"""

from __future__ import annotations

from fastapi import APIRouter
from pydantic import BaseModel

from uastb.domain.defaults import DEFAULT_ALT_M, LINK_LOST_S
from uastb.domain.seat import PER_UAV, SESSION_POSITIONS, Position
from uastb.portal.roles import PERMISSIONS, POSITION_ROLES, SCOPED_PERMS, Perm, Role
from uastb.record.events import HANDOFF_KINDS, SEAT_KINDS, EventKind

router = APIRouter(prefix="/api/meta", tags=["meta"])

META_VERSION = 1


class SeatKeyFormat(BaseModel):
    """A seat's key: ``position:uav`` for per-UAV positions, ``position:user`` for the others
    (uastb.domain.seat.Seat.key / Seat.parse)."""

    separator: str
    per_uav: str
    per_user: str


class EventKinds(BaseModel):
    """The recording's event kinds (uastb.record.events), in declaration order."""

    kinds: list[str]
    seat: list[str]  # seat changes that are not handoffs (SEAT_KINDS)
    handoff: list[str]  # HANDOFF_KINDS


class Meta(BaseModel):
    """Facts the portal's pages share with the server; every list in declaration order."""

    version: int
    default_alt_m: float
    link_lost_s: float
    roles: list[str]
    permissions: dict[str, list[str]]  # role → permissions it holds
    positions: list[str]
    session_positions: list[str]  # the positions a user joins (the others run the session)
    per_uav: list[str]  # positions held for one UAV
    position_roles: dict[str, list[str]]  # position → account roles that may take it
    command_roles: list[str]  # roles that run sessions (may take the mission commander's seat)
    scoped_permissions: list[str]  # act on the one UAV the user holds
    seat_key: SeatKeyFormat
    events: EventKinds


def _ordered(members, enum) -> list[str]:
    return [m.value for m in enum if m in members]


def meta() -> Meta:
    """The facts, built from the tables the server itself checks against."""
    return Meta(
        version=META_VERSION,
        default_alt_m=DEFAULT_ALT_M,
        link_lost_s=LINK_LOST_S,
        roles=[r.value for r in Role],
        permissions={r.value: _ordered(PERMISSIONS[r], Perm) for r in Role},
        positions=[p.value for p in Position],
        session_positions=_ordered(SESSION_POSITIONS, Position),
        per_uav=_ordered(PER_UAV, Position),
        position_roles={p.value: _ordered(POSITION_ROLES[p], Role) for p in Position},
        command_roles=_ordered(POSITION_ROLES[Position.MISSION_COMMANDER], Role),
        scoped_permissions=_ordered(SCOPED_PERMS, Perm),
        seat_key=SeatKeyFormat(
            separator=":", per_uav="{position}:{uav}", per_user="{position}:{user}"
        ),
        events=EventKinds(
            kinds=[k.value for k in EventKind],
            seat=_ordered(SEAT_KINDS, EventKind),
            handoff=_ordered(HANDOFF_KINDS, EventKind),
        ),
    )


_META = meta()


@router.get("", response_model=Meta)
async def get_meta() -> Meta:
    """The role table, seat-key format, event kinds, default altitude and link-lost threshold.
    Public: static facts, the same for every visitor."""
    return _META
