"""Who is looking: what a viewer may see of a session's snapshot, from its role and seat.

One ``ViewFlags`` serves every view (the live picture, the replay, the 3D scene and the sensor
camera); views are cached per flags, not per user. A command role (instructor, mission
commander) sees what its role allows; anyone else sees what both the role and the seat held
allow (a vehicle operator sitting as a planner sees the map only). Without a seat — a replay
after the session ended — the role alone decides.
"""

from __future__ import annotations

from dataclasses import dataclass

from uastb.domain.seat import Position
from uastb.portal.roles import COMMAND_ROLES, PERMISSIONS, Perm, Role, position_perms


@dataclass(frozen=True)
class ViewFlags:
    """What a viewer may see: the map (the GCS picture), payload/sensor data, ground truth."""

    map: bool
    sensor: bool
    truth: bool

    @classmethod
    def of(cls, role: Role | str, seat: Position | str | None = None) -> ViewFlags:
        """The flags of ``role`` sitting at ``seat`` (a position; None: no seat)."""
        role = Role(role)
        perms = PERMISSIONS[role]
        if seat is not None and role not in COMMAND_ROLES:
            perms = perms & position_perms(seat)
        return cls(Perm.VIEW_MAP in perms, Perm.VIEW_SENSOR in perms, Perm.VIEW_TRUTH in perms)


FULL = ViewFlags(map=True, sensor=True, truth=True)
"""Everything (instructors)."""
