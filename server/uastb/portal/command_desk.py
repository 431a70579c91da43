"""Operators' commands to the UAVs and the correlation of their acknowledgements.

A command built by the HCI goes out as the STANAG message of its type, from the station of the
operator who holds the UAV's seat (else from the GCS), over the session's data link; the desk
then waits for each UAV's #17000 Command Acknowledgement to that station for that message
(matched by message type and time stamp) and answers per UAV: accepted, rejected, not
authorised, malformed, refused (another station holds the UAV), pending (the session is paused)
or no answer (with the reason: the link is down, or nothing came in time). It runs on the
simulation loop, next to the world it sends into.
"""

from __future__ import annotations

import asyncio
import dataclasses
import time
from collections.abc import Callable

from uastb.domain.messages import ACK_LABELS, GCS_ID, CommandAck
from uastb.domain.seat import Seat
from uastb.portal.control import SENSOR_SEAT, VEHICLE_SEAT, ControlDesk, slot_of
from uastb.record.events import EventKind


def command_fields(msg) -> dict:
    """A command message's fields for the record (tuples as lists, no time stamp)."""
    return {k: v for k, v in dataclasses.asdict(msg).items() if k != "t_s"}


class CommandDesk:
    """Sends commands for a session and correlates the answers.

    ``positions`` (seat key → user) says who holds which UAV seat; ``stations`` maps users to
    their control stations; ``link_down_reason()`` is why nothing would arrive (None while the
    link is up); ``paused()`` whether the world holds its time; ``publish()`` takes a new
    snapshot; ``note(kind, actor, **data)`` records."""

    def __init__(
        self,
        positions: Callable[[], dict[str, str]],
        stations: ControlDesk,
        link_down_reason: Callable[[], str | None],
        paused: Callable[[], bool],
        publish: Callable[[], None],
        note: Callable[..., None],
    ) -> None:
        self.positions = positions
        self.stations = stations
        self.link_down_reason = link_down_reason
        self.paused = paused
        self.publish = publish
        self.note = note

    def name(self, station_id: int | None) -> str | None:
        if station_id is None:
            return None
        return self.stations.names().get(station_id, str(station_id))

    def _source(self, user: str | None, uid: int, station: int) -> int:
        seat = VEHICLE_SEAT if station == 0 else SENSOR_SEAT
        if user is not None and self.positions().get(Seat.for_uav(seat, uid).key) == user:
            return self.stations.station_of(user)
        return GCS_ID

    async def send(
        self, sim, uav_ids: list[int], make, timeout_s: float, user: str | None
    ) -> list[dict]:
        """Send ``make(t_s)`` to each UAV of ``uav_ids`` and await the answers (sim loop)."""
        t = sim.t_s
        msg = make(t)
        number = type(msg).MESSAGE_NUMBER  # the STANAG message the command travels as
        station = slot_of(type(msg))
        answers: dict[int, dict] = {}
        sent: dict[int, int] = {}  # UAV → source station
        for uid in uav_ids:
            source = self._source(user, uid, station)
            holder = sim.controllers.get((uid, station))
            if holder is not None and holder != source:
                what = "vehicle" if station == 0 else "payload"
                answers[uid] = {
                    "result": "refused",
                    "reason": f"UAV {uid}'s {what} is held by {self.name(holder)}",
                }
                continue
            down = self.link_down_reason()
            if down is not None:  # nothing would reach it: say why at once
                answers[uid] = {"result": "no_answer", "reason": down}
                continue
            sim.gcs.note_command(uid, msg)
            sim.links.send(t, source, uid, msg)
            sent[uid] = source
        gcs_start = len(sim.gcs.acks_from)
        inbox_start = {s: len(sim.inboxes.get(s, ())) for s in set(sent.values()) - {GCS_ID}}
        sent_wall = time.monotonic()
        answered_wall: dict[int, float] = {}
        deadline = time.monotonic() + timeout_s
        while any(u not in answers for u in sent) and time.monotonic() < deadline:
            await asyncio.sleep(0.02)
            for uid, source in sent.items():
                if uid in answers:
                    continue
                ack = _ack_for(sim, source, uid, number, t, gcs_start, inbox_start)
                if ack is not None:
                    answers[uid] = {"result": ACK_LABELS.get(ack.result, str(ack.result))}
                    answered_wall[uid] = time.monotonic()
        self.publish()
        for uid in sent:
            if uid not in answers:
                answers[uid] = self._unanswered(uid, timeout_s)
        self.note(
            EventKind.COMMAND,
            user,
            message=number,
            type=type(msg).__name__,
            fields=command_fields(msg),
            answers={
                uid: answers.get(uid, {"result": "pending"})
                | (
                    {"latency_s": round(answered_wall[uid] - sent_wall, 4)}
                    if uid in answered_wall
                    else {}
                )
                for uid in uav_ids
            },
        )
        return [
            {"uav": uid, "message": number, "t_s": t, "result": "pending"}
            | answers.get(uid, {})
            | ({"station": self.name(sent[uid])} if uid in sent else {})
            for uid in uav_ids
        ]

    def _unanswered(self, uid: int, timeout_s: float) -> dict:
        """The outcome of a command the UAV has not acknowledged in time."""
        if self.paused():
            return {"result": "pending", "reason": "session paused: the UAV answers on resume"}
        down = self.link_down_reason()
        if down is not None:
            return {"result": "no_answer", "reason": down}
        return {
            "result": "no_answer",
            "reason": f"UAV {uid} did not answer in {timeout_s:g} s (link or UAV lost?)",
        }


def _ack_for(sim, source, uid, number, t, gcs_start, inbox_start):
    """The UAV's #17000 to ``source`` for the message sent at ``t``, if it has arrived."""
    if source == GCS_ID:
        rows = ((src, m) for _t, src, m in sim.gcs.acks_from[gcs_start:])
    else:
        rows = ((src, m) for _t, src, m in sim.inboxes.get(source, [])[inbox_start[source] :])
    for src, m in rows:
        if (
            src == uid
            and isinstance(m, CommandAck)
            and m.original_type == number
            and abs(m.original_t_s - t) < 1e-3
        ):
            return m
    return None
