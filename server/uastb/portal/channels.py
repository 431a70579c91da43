"""The comms channel table of a training session: its channels and who may listen and talk.

Pure: rights follow from the account's role (portal.roles) and the seats the user holds in the
session (``positions``: "vehicle_operator:3" → user, "observer:ann" → ann).

| channel      | talk                                              | listen only        |
|--------------|---------------------------------------------------|--------------------|
| all          | everyone in the session                           |                    |
| operations   | commanders, vehicle and sensor operators          | seated observers   |
| instructors  | instructors                                       |                    |
| crew-<uav>   | commanders, that UAV's vehicle and sensor operator|                    |

"Commanders" are instructors and mission commanders: they are in every session by role. Other
users are in a session while they hold a seat in it. A role without ``Perm.CHAT`` has no rights.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from uastb.portal.roles import COMMAND_ROLES, Perm, Role, has_perm

ALL = "all"
OPERATIONS = "operations"
INSTRUCTORS = "instructors"
CREW_PREFIX = "crew-"

CREW_SEATS = frozenset({"vehicle_operator", "sensor_operator"})


@dataclass(frozen=True)
class Channel:
    """One channel of a session; ``uav_id`` is set for a UAV crew's channel."""

    id: str
    title: str
    uav_id: int | None = None


@dataclass(frozen=True)
class Rights:
    """What a user may do on one channel (talk implies listen)."""

    listen: bool = False
    talk: bool = False


NONE = Rights()
LISTEN = Rights(listen=True)
TALK = Rights(listen=True, talk=True)


def crew_id(uav_id: int) -> str:
    """The channel id of UAV ``uav_id``'s crew."""
    return f"{CREW_PREFIX}{int(uav_id)}"


def channels(uav_ids: Iterable[int]) -> tuple[Channel, ...]:
    """The channels of a session with these UAVs, in display order."""
    fixed = (
        Channel(ALL, "All"),
        Channel(OPERATIONS, "Operations"),
        Channel(INSTRUCTORS, "Instructors"),
    )
    crews = tuple(Channel(crew_id(u), f"Crew UAV {u}", u) for u in sorted(uav_ids))
    return fixed + crews


def find(uav_ids: Iterable[int], channel_id: str) -> Channel:
    """The channel ``channel_id`` of the session; KeyError if it has none of that id."""
    for ch in channels(uav_ids):
        if ch.id == channel_id:
            return ch
    raise KeyError(channel_id)


def seats(user: str, positions: Mapping[str, str]) -> frozenset[tuple[str, int | None]]:
    """The seats ``user`` holds: (position kind, UAV id or None)."""
    held = set()
    for key, holder in positions.items():
        if holder != user:
            continue
        kind, _, rest = key.partition(":")
        uav = int(rest) if kind in CREW_SEATS and rest.lstrip("-").isdigit() else None
        held.add((kind, uav))
    return frozenset(held)


def rights(channel: Channel, user: str, role: Role | str, positions: Mapping[str, str]) -> Rights:
    """What ``user`` (account role ``role``) may do on ``channel`` given the session's seats."""
    try:
        r = Role(role)
    except ValueError:
        return NONE
    if not has_perm(r, Perm.CHAT):
        return NONE
    commander = r in COMMAND_ROLES
    held = seats(user, positions)
    kinds = {k for k, _ in held}
    if not commander and not held:
        return NONE  # not in this session
    if channel.id == ALL:
        return TALK
    if channel.id == INSTRUCTORS:
        return TALK if r is Role.INSTRUCTOR else NONE
    if channel.id == OPERATIONS:
        if commander or kinds & CREW_SEATS:
            return TALK
        return LISTEN if "observer" in kinds else NONE
    if channel.uav_id is not None:
        crew = any(k in CREW_SEATS and u == channel.uav_id for k, u in held)
        return TALK if commander or crew else NONE
    return NONE


def table(
    uav_ids: Iterable[int], user: str, role: Role | str, positions: Mapping[str, str]
) -> dict[str, Rights]:
    """Every channel of the session → ``user``'s rights on it (NONE where they have none)."""
    return {ch.id: rights(ch, user, role, positions) for ch in channels(uav_ids)}


def members(
    channel: Channel, positions: Mapping[str, str], accounts: Mapping[str, Role | str]
) -> dict[str, Rights]:
    """The accounts (name → role) that may listen on ``channel``, with their rights."""
    out = {}
    for name, role in accounts.items():
        got = rights(channel, name, role, positions)
        if got.listen:
            out[name] = got
    return out
