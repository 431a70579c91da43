"""Who sits where in a training session, and the handoff queue of its UAV seats.

Pure bookkeeping (no I/O, no world): seat keys (domain.seat) → user, and per UAV seat the users
who asked for it. Every change is told to ``note`` (the session's recorder) with the event kinds
of record.events. Refusals: SessionError for an operation the seats' state does not allow
(unknown position, taken seat, nobody to hand to), portal.errors.Forbidden for one the caller's
role or seat does not permit.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from uastb.domain.seat import PER_UAV, SESSION_POSITIONS, Position, Seat
from uastb.portal.errors import Forbidden
from uastb.portal.roles import Role, can_take
from uastb.record.events import EventKind


class SessionError(ValueError):
    """An illegal session operation (wrong state, unknown position, position taken …)."""


Note = Callable[..., None]  # note(kind, actor, **data)


class SeatBoard:
    """The seats of one session (``positions``: seat key → user) and its handoff requests
    (``handoff_requests``: seat key → requesters, in order)."""

    def __init__(self, uav_ids: Iterable[int], note: Note) -> None:
        self.uav_ids = frozenset(uav_ids)
        self.note = note
        self.positions: dict[str, str] = {}
        self.handoff_requests: dict[str, list[str]] = {}

    # -- state for checkpoints -----------------------------------------------------------------
    def state(self) -> dict:
        return {
            "positions": dict(self.positions),
            "handoff_requests": {k: list(v) for k, v in self.handoff_requests.items()},
        }

    def restore(self, state: dict) -> None:
        self.positions = dict(state["positions"])
        self.handoff_requests = {k: list(v) for k, v in state["handoff_requests"].items()}

    # -- seats ---------------------------------------------------------------------------------
    def holder(self, position: Position | str, uav_id: int) -> str | None:
        return self.positions.get(Seat.for_uav(position, uav_id).key)

    def holds(self, user: str, position: Position | str, uav_id: int) -> bool:
        return self.holder(position, uav_id) == user

    def seat_of(self, user: str) -> Seat | None:
        """The seat ``user`` holds (one per user), or None."""
        for key, holder in self.positions.items():
            if holder == user:
                return Seat.parse(key)
        return None

    def join(self, user: str, role: Role, position: str, uav_id: int | None = None) -> str:
        """``user`` takes a seat (leaving any other: one seat per user); its key."""
        try:
            pos = Position(position)
        except ValueError:
            raise SessionError(f"unknown position {position!r}") from None
        if pos not in SESSION_POSITIONS:
            raise SessionError(f"unknown position {position!r}")
        if not can_take(role, pos.value):
            raise Forbidden(f"a {role} may not take the {pos} position")
        if pos in PER_UAV:
            if uav_id not in self.uav_ids:
                raise SessionError(
                    f"{pos} needs a UAV of this session: one of {sorted(self.uav_ids)}"
                )
            key = Seat.for_uav(pos, uav_id).key
            holder = self.positions.get(key)
            if holder not in (None, user):
                raise SessionError(f"{key} is taken by {holder}")
        else:
            key = Seat.for_user(pos, user).key
        for k in [k for k, v in self.positions.items() if v == user]:
            del self.positions[k]  # one position per trainee
        self.positions[key] = user
        self._drop_requests(user)  # seated now: a later grant elsewhere would empty this seat
        self.note(EventKind.JOIN, user, position=key)
        return key

    def _drop_requests(self, user: str) -> None:
        """Withdraw ``user``'s pending handoff requests (they hold a seat now, or none at all)."""
        for queue in self.handoff_requests.values():
            while user in queue:
                queue.remove(user)

    def remove_user(self, user: str, keep=lambda position: False) -> list[str]:
        """An account was disabled, deleted or given another role: it leaves every seat for
        which ``keep(position)`` is false, and its handoff requests are withdrawn; the seats it
        left."""
        left = [
            k
            for k, v in self.positions.items()
            if v == user and not keep(Seat.parse(k).position.value)
        ]
        for k in left:
            del self.positions[k]
        self._drop_requests(user)
        if left:
            self.note(EventKind.LEAVE, user, positions=left, reason="account changed")
        return left

    def assign(
        self, user: str, role: Role, position: str, uav_id: int | None = None, by: str | None = None
    ) -> dict:
        """An instructor puts ``user`` in a seat; whoever sat there loses it (and the UAV)."""
        previous = None
        seat_key = None
        if position in {p.value for p in PER_UAV}:
            seat_key = Seat.for_uav(position, uav_id).key if uav_id in self.uav_ids else None
            previous = self.positions.get(seat_key) if seat_key else None
            if previous not in (None, user):
                self.positions.pop(seat_key)
        try:
            key = self.join(user, role, position, uav_id)
        except (SessionError, Forbidden):
            if previous not in (None, user):
                self.positions[seat_key] = previous  # refused: nothing changes
            raise
        previous = previous if previous != user else None
        self.note(EventKind.ASSIGN, by, user=user, position=key, previous=previous)
        return {"position": key, "previous": previous}

    def leave(self, user: str) -> None:
        left = [k for k, v in self.positions.items() if v == user]
        for k in left:
            del self.positions[k]
        if left:
            self.note(EventKind.LEAVE, user, positions=left)

    # -- handoff of a UAV between operators ------------------------------------------------------
    def _holder_or_override(
        self, user: str, may_override: bool, uav_id: int, position: Position, act: str
    ) -> str | None:
        """The seat's holder, after checking that ``user`` is it or may override (an
        instructor); Forbidden saying who may ``act`` otherwise."""
        holder = self.holder(position, uav_id)
        if holder != user and not may_override:
            raise Forbidden(f"only the holder ({holder}) or an instructor may {act}")
        return holder

    def request_handoff(
        self, user: str, role: Role, uav_id: int, position: Position = Position.VEHICLE_OPERATOR
    ) -> dict:
        """Ask for a UAV; granted at once if nobody holds it, else queued for the holder."""
        if not can_take(role, position.value):
            raise Forbidden(f"a {role} may not take the {position} position")
        holder = self.holder(position, uav_id)
        seat = Seat.for_uav(position, uav_id).key
        if holder in (None, user):
            self.note(EventKind.HANDOFF_REQUEST, user, seat=seat, granted=True)
            return {"granted": True, "position": self.join(user, role, position, uav_id)}
        queue = self.handoff_requests.setdefault(seat, [])
        if user not in queue:
            queue.append(user)
        self.note(EventKind.HANDOFF_REQUEST, user, seat=seat, granted=False, holder=holder)
        return {"granted": False, "pending": list(queue), "holder": holder}

    def grant_handoff(
        self,
        granter: str,
        may_override: bool,
        uav_id: int,
        to: str,
        role_of_to: Role,
        position: Position = Position.VEHICLE_OPERATOR,
        role_of_holder: Role | None = None,
    ) -> dict:
        """The holder (or an instructor) hands the UAV to a requester; the holder loses it and,
        given ``role_of_holder`` (and a role that may observe), sits on as an observer — their
        page, the map and the "all" channel stay with them (``watching``: that seat's key)."""
        act = f"hand over UAV {uav_id}"
        holder = self._holder_or_override(granter, may_override, uav_id, position, act)
        seat = Seat.for_uav(position, uav_id).key
        queue = self.handoff_requests.get(seat, [])
        if to not in queue:
            raise SessionError(f"{to} has not requested {position} of UAV {uav_id}")
        queue.remove(to)
        if holder is not None:
            self.positions.pop(seat, None)
        key = self.join(to, role_of_to, position, uav_id)
        self.note(EventKind.HANDOFF_GRANT, granter, seat=key, to=to, previous=holder)
        out = {"granted": True, "position": key, "previous": holder, "pending": list(queue)}
        watching = self._watch_on(holder, role_of_holder)
        return out | ({"watching": watching} if watching else {})

    def _watch_on(self, user: str | None, role: Role | None) -> str | None:
        """Seat ``user``, who just lost a seat and holds none, as an observer (if their role
        may take it); the observer seat's key, or None."""
        if user is None or role is None or user in self.positions.values():
            return None
        if not can_take(role, Position.OBSERVER.value):
            return None
        return self.join(user, role, Position.OBSERVER.value)

    def revoke(
        self,
        by: str,
        may_override: bool,
        uav_id: int,
        position: Position = Position.VEHICLE_OPERATOR,
        role_of_holder: Role | None = None,
    ) -> dict:
        """Empty a seat: its holder releases it, or an instructor takes it from them; the
        holder sits on as an observer, as after a handoff (``role_of_holder``)."""
        if self.holder(position, uav_id) is None:
            raise SessionError(f"nobody holds {position} of UAV {uav_id}")
        holder = self._holder_or_override(by, may_override, uav_id, position, "release it")
        seat = Seat.for_uav(position, uav_id).key
        self.positions.pop(seat, None)
        queue = self.handoff_requests.get(seat, [])
        self.note(EventKind.HANDOFF_RELEASE, by, seat=seat, previous=holder)
        out = {"granted": False, "previous": holder, "pending": list(queue)}
        watching = self._watch_on(holder, role_of_holder)
        return out | ({"watching": watching} if watching else {})

    def deny_handoff(
        self,
        granter: str,
        may_override: bool,
        uav_id: int,
        to: str,
        position: Position = Position.VEHICLE_OPERATOR,
    ) -> dict:
        self._holder_or_override(granter, may_override, uav_id, position, "deny")
        seat = Seat.for_uav(position, uav_id).key
        queue = self.handoff_requests.get(seat, [])
        if to in queue:
            queue.remove(to)
        self.note(EventKind.HANDOFF_DENY, granter, seat=seat, to=to)
        return {"granted": False, "denied": to, "pending": list(queue)}
