"""The kinds of event a session's recording holds: one vocabulary for the session parts that
write them (portal.sessions, portal.seats, portal.command_desk), the after-action review
(record.aar) and the replay timeline (web/js/timeline.js, which reads ``SEAT_KINDS`` and the
kinds from the portal's ``/api/meta``).

Each event is ``(t_s, wall, kind, actor, data)``; the fields of ``data`` per kind:

- ``state`` {state, error?} — the session's state changed
- ``join`` {position} · ``leave`` {positions, reason?} · ``assign`` {user, position, previous}
- ``handoff_request`` {seat, granted, holder?} · ``handoff_grant`` {seat, to, previous}
- ``handoff_release`` {seat, previous} · ``handoff_deny`` {seat, to}
- ``control`` {moves: [{uav, station, holder, result}]} — UAV stations followed the seats
- ``command`` {message, type, fields, answers: {uav: {result, reason?, latency_s?}}}
- ``refused`` {what, reason, status?, uav?, via: portal|page} — an attempt refused before it
  reached a UAV: by the portal (403/409/422) or by the page's own checks
- ``inject`` {inject, args, id, detail} · ``time_scale`` {time_scale}
- ``data_link`` {state: up|down, endpoints? | down_s?} · ``data_link_server`` {event, detail}
- ``chat`` {channel, text, via, id} · ``bookmark`` {label}
- ``alert`` {id, alert_kind, severity, uavs, text, start_s, obstacle, to, escalated?} — an
  operator alert started (or got worse) · ``alert_end`` {… end_s, acked_by, acked_s} ·
  ``alert_ack`` {id, alert_kind} (views.alerts)
- ``resume`` {from_t_s} · ``branch`` {parent} · ``sim`` {text} — the world's own log
"""

from __future__ import annotations

from enum import StrEnum


class EventKind(StrEnum):
    STATE = "state"
    JOIN = "join"
    LEAVE = "leave"
    ASSIGN = "assign"
    HANDOFF_REQUEST = "handoff_request"
    HANDOFF_GRANT = "handoff_grant"
    HANDOFF_RELEASE = "handoff_release"
    HANDOFF_DENY = "handoff_deny"
    CONTROL = "control"
    COMMAND = "command"
    REFUSED = "refused"
    INJECT = "inject"
    TIME_SCALE = "time_scale"
    DATA_LINK = "data_link"
    DATA_LINK_SERVER = "data_link_server"
    CHAT = "chat"
    BOOKMARK = "bookmark"
    RESUME = "resume"
    BRANCH = "branch"
    SIM = "sim"
    ALERT = "alert"
    ALERT_END = "alert_end"
    ALERT_ACK = "alert_ack"


ALERT_KINDS = frozenset({EventKind.ALERT, EventKind.ALERT_END, EventKind.ALERT_ACK})


HANDOFF_KINDS = frozenset(
    {
        EventKind.HANDOFF_REQUEST,
        EventKind.HANDOFF_GRANT,
        EventKind.HANDOFF_RELEASE,
        EventKind.HANDOFF_DENY,
    }
)
SEAT_KINDS = frozenset({EventKind.JOIN, EventKind.LEAVE, EventKind.ASSIGN, EventKind.CONTROL})
"""Seat changes that are not handoffs (the timeline files both under "seat")."""
