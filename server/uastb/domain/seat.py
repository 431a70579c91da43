"""Seats of a training session: a position, and the UAV it is for (vehicle and sensor operators)
or the user who holds it (observers, planners). Its key — ``vehicle_operator:3``,
``observer:alice`` — is how sessions, recordings and the HCI name a seat."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class Position(StrEnum):
    """A seat in a training session; it carries the permissions of the role of the same name."""

    INSTRUCTOR = "instructor"
    MISSION_COMMANDER = "mission_commander"
    VEHICLE_OPERATOR = "vehicle_operator"
    SENSOR_OPERATOR = "sensor_operator"
    OBSERVER = "observer"
    PLANNER = "planner"


SESSION_POSITIONS = frozenset(
    {Position.VEHICLE_OPERATOR, Position.SENSOR_OPERATOR, Position.OBSERVER, Position.PLANNER}
)
"""The positions a user takes in a session (instructors and mission commanders run it)."""
PER_UAV = frozenset({Position.VEHICLE_OPERATOR, Position.SENSOR_OPERATOR})
"""Positions held for one UAV (one holder each); the others are held per user."""


@dataclass(frozen=True)
class Seat:
    """A position and what it is for: the UAV (per-UAV positions) or the user (the others)."""

    position: Position
    of: int | str  # UAV id, or user name

    @classmethod
    def for_uav(cls, position: Position | str, uav_id: int) -> Seat:
        return cls(Position(position), int(uav_id))

    @classmethod
    def for_user(cls, position: Position | str, user: str) -> Seat:
        return cls(Position(position), user)

    @classmethod
    def parse(cls, key: str) -> Seat:
        """The seat of a key ``position:uav`` or ``position:user``; ValueError if it is none."""
        head, sep, tail = key.partition(":")
        position = Position(head)
        if not sep or not tail:
            raise ValueError(f"not a seat key: {key!r}")
        return cls(position, int(tail) if position in PER_UAV else tail)

    @property
    def key(self) -> str:
        return f"{self.position.value}:{self.of}"

    @property
    def uav_id(self) -> int | None:
        return self.of if self.position in PER_UAV else None  # type: ignore[return-value]

    def __str__(self) -> str:
        return self.key
