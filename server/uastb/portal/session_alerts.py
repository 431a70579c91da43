"""A training session's operator alerts (views.alerts): judged on each published snapshot, the
handoff requests of its seats added, every start, escalation, end and acknowledgement recorded.

``update`` runs on the simulation loop after a snapshot is published (at most every
``period_s`` of sim time); ``acknowledge`` on the portal's loop. The board's ``version`` names
what the pictures show, so a change (an acknowledgement too) makes a new picture due.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from uastb.record.events import EventKind
from uastb.views.alerts import AlertBoard, AlertFacts, conditions, handoff_conditions
from uastb.views.snapshot import Snapshot

log = logging.getLogger(__name__)

UPDATE_PERIOD_S = 0.25  # [PROP] sim time between judgements (4 per second of sim time)


class SessionAlerts:
    """The alert board of one session, fed from its snapshots and seats."""

    def __init__(
        self,
        facts: AlertFacts,
        seats,
        note: Callable[..., None],
        notify: Callable[[], None],
        period_s: float = UPDATE_PERIOD_S,
    ) -> None:
        self.facts = facts
        self.seats = seats
        self.note = note  # note(kind, actor, **data): the session's recorder
        self.notify = notify  # a new picture is due
        self.period_s = period_s
        self.board = AlertBoard()
        self._lock = threading.Lock()  # update (sim loop) and acknowledge (portal loop)
        self._last_t: float | None = None
        self.entered: set[int] = set()  # UAVs seen inside the search area (views.alerts)

    @property
    def version(self) -> int:
        return self.board.version

    def listing(self) -> list[dict]:
        with self._lock:
            return self.board.listing()

    def update(self, snap: Snapshot | None) -> None:
        """Judge ``snap`` (sim loop) unless the last judgement is less than a period old. A
        failure is logged and never stops the session (its alerts stay as they were)."""
        if snap is None:
            return
        try:
            self._update(snap)
        except Exception:
            log.exception("alerts: judging the snapshot at t = %.1f s failed", snap.t_s)

    def _update(self, snap: Snapshot) -> None:
        if self._last_t is not None and 0.0 <= snap.t_s - self._last_t < self.period_s:
            return
        self._last_t = snap.t_s
        requests = {k: list(v) for k, v in list(self.seats.handoff_requests.items())}
        conds = conditions(snap, self.facts, entered=self.entered) + handoff_conditions(
            requests, dict(self.seats.positions), self.facts
        )
        with self._lock:
            changes = self.board.update(snap.t_s, conds)
        for alert in changes.started:
            self.note(EventKind.ALERT, None, **_event(alert))
        for alert in changes.escalated:
            self.note(EventKind.ALERT, None, escalated=True, **_event(alert))
        for alert in changes.ended:
            self.note(EventKind.ALERT_END, None, **_event(alert))

    def acknowledge(self, alert_id: int, user: str, t_s: float) -> dict:
        """``user`` acknowledges an active alert; KeyError when there is none with that id."""
        with self._lock:
            alert = self.board.acknowledge(alert_id, user, t_s)
        self.note(EventKind.ALERT_ACK, user, id=alert.id, alert_kind=alert.kind.value)
        self.notify()
        return alert.as_dict()

    def state(self) -> dict:
        with self._lock:
            return self.board.state() | {"entered": sorted(self.entered)}

    def restore(self, state: dict | None) -> None:
        if state:
            with self._lock:
                self.board.restore(state)
                self.entered = {int(u) for u in state.get("entered", [])}


def _event(alert) -> dict:
    """An alert as event data (``alert_kind``: the event's own kind is ``alert``)."""
    data = alert.as_dict()
    data["alert_kind"] = data.pop("kind")
    return data
