"""Operator alerts: what the GCS picture says is dangerous now or soon, per UAV (pure).

``conditions`` reads one snapshot — the GCS's knowledge only (state reports that arrived, the
obstacles on the map), never the ground truth — and says what holds at that instant:

- ``separation``: two UAVs closer than the separation minimum now (warning), or predicted to be
  within ``SEPARATION_HORIZON_S`` by the closest point of approach of their reported
  straight-line motion (caution);
- ``obstacle``: a UAV inside an obstacle (incursion, warning), inside the planner's safety margin
  around it (caution), or on a straight course into it within ``OBSTACLE_HORIZON_S`` (caution);
- ``link``: lost (no report for ``LINK_LOST_S``, warning) or degraded (fewer than half of the
  expected reports, caution);
- ``energy``: below the UAV's bingo level (caution), none left (warning);
- ``area``: outside the search area (caution).

``AlertBoard`` turns the conditions of successive snapshots into alerts with an id, a start and an
end: an alert lasts while its condition holds, takes the worst severity it reached, and ends
once the condition has been absent for ``clear_after_s`` (so a figure hovering at a threshold
does not flicker). An alert that ended before anyone acknowledged it stays listed ("cleared",
with its end) for ``keep_cleared_s``, like a cockpit's latched caution, so a condition the
autonomy resolved in a second is still seen. Operators acknowledge alerts; ``handoff`` alerts
come from the session's seat board (a request waiting for the holder), not from the snapshot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np
from scipy.spatial import cKDTree

from uastb.autonomy.polygon import points_in_polygon
from uastb.domain.defaults import DEFAULT_BINGO_PCT, DEGRADED_LINK_QUALITY, LINK_LOST_S
from uastb.views.snapshot import Snapshot

SEPARATION_HORIZON_S = 15.0  # [PROP] how far ahead a loss of separation is predicted
OBSTACLE_HORIZON_S = 20.0  # [PROP] how far ahead a course into an obstacle is predicted
"""The issue proposed 30 s for both. Measured on the whole Kabul mission (no pair ever closer
than the minimum): 30 s raised 69 separation and 12 obstacle cautions (one every 31 s), 20 s
29 and 8, 15 s 14 and 6 — the planner resolves what straight-line motion predicts beyond
~15 s (it replans every second within 3 km), so longer horizons mostly cry wolf."""
CLEAR_AFTER_S = 2.0  # [PROP] an alert ends when its condition has been gone this long
KEEP_CLEARED_S = 60.0  # [PROP] an ended alert nobody acknowledged stays listed this long


class AlertKind(StrEnum):
    SEPARATION = "separation"
    OBSTACLE = "obstacle"
    LINK = "link"
    ENERGY = "energy"
    AREA = "area"
    HANDOFF = "handoff"


class Severity(StrEnum):
    """Caution (amber: act soon) and warning (red: act now), as in a cockpit."""

    CAUTION = "caution"
    WARNING = "warning"


RANK = {Severity.CAUTION: 1, Severity.WARNING: 2}


@dataclass(frozen=True)
class Condition:
    """One dangerous state at one instant; ``key`` names it while it lasts."""

    key: tuple
    kind: AlertKind
    severity: Severity
    uavs: tuple[int, ...]
    text: str
    obstacle: str | None = None
    to: str | None = None  # who must answer (a handoff's holder)
    by: str | None = None  # who raised it (a handoff's requester)


@dataclass(frozen=True)
class AlertFacts:
    """What the conditions are judged against, from the scenario (local metres)."""

    separation_m: float
    safety_margin_m: float
    bingo_pct: dict[int, float]
    area_m: np.ndarray  # (n, 2) the search area's polygon
    names: dict[int, str] = field(default_factory=dict)  # UAV id → its name

    def name(self, uid: int) -> str:
        return self.names.get(uid, f"UAV-{uid}")


def _known(snap: Snapshot) -> tuple[list[int], np.ndarray, np.ndarray]:
    """The UAVs whose link is up, their positions extrapolated to the snapshot's time along
    their reported course, and their velocities (n, 2)."""
    ids, pos, vel = [], [], []
    for uid, rep in snap.reports.items():
        age = snap.t_s - rep.t_s
        if age > LINK_LOST_S or rep.mode.value == "lost":
            continue
        v = (rep.speed_mps * math.cos(rep.theta_rad), rep.speed_mps * math.sin(rep.theta_rad))
        ids.append(uid)
        pos.append((rep.x_m + v[0] * age, rep.y_m + v[1] * age))
        vel.append(v)
    return ids, np.array(pos, float).reshape(-1, 2), np.array(vel, float).reshape(-1, 2)


def _cpa(r: np.ndarray, w: np.ndarray, horizon_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Closest point of approach of relative positions ``r`` moving at ``w`` (k, 2) within
    [0, horizon]: (its time, the distance then)."""
    ww = np.einsum("ij,ij->i", w, w)
    t = np.where(ww > 1e-9, -np.einsum("ij,ij->i", r, w) / np.maximum(ww, 1e-9), 0.0)
    t = np.clip(t, 0.0, horizon_s)
    return t, np.linalg.norm(r + w * t[:, None], axis=1)


def _entry_s(r: np.ndarray, w: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """When a point at relative position ``r`` moving at ``w`` (k, 2) first comes within
    ``radius`` (k,) of the origin: the smaller root of |r + w t| = radius (inf: never, or past)."""
    a = np.einsum("ij,ij->i", w, w)
    b = np.einsum("ij,ij->i", r, w)
    c = np.einsum("ij,ij->i", r, r) - radius**2
    disc = b * b - a * c
    ok = (a > 1e-9) & (disc >= 0.0)
    t = np.where(ok, (-b - np.sqrt(np.maximum(disc, 0.0))) / np.maximum(a, 1e-9), np.inf)
    return np.where(t >= 0.0, t, np.inf)


def _separation(ids, pos, vel, facts: AlertFacts, horizon_s: float) -> list[Condition]:
    if len(ids) < 2:
        return []
    speeds = np.linalg.norm(vel, axis=1)
    reach = facts.separation_m + 2.0 * float(speeds.max()) * horizon_s
    pairs = np.array(sorted(cKDTree(pos).query_pairs(reach)), dtype=int).reshape(-1, 2)
    if not len(pairs):
        return []
    i, j = pairs[:, 0], pairs[:, 1]
    r, w = pos[j] - pos[i], vel[j] - vel[i]
    now = np.linalg.norm(r, axis=1)
    t, d = _cpa(r, w, horizon_s)
    out = []
    for k in range(len(pairs)):
        a, b = sorted((ids[i[k]], ids[j[k]]))
        who = f"{facts.name(a)} and {facts.name(b)}"
        if now[k] < facts.separation_m:
            sev, text = Severity.WARNING, f"{who} are {now[k]:.0f} m apart"
        elif d[k] < facts.separation_m:
            sev, text = Severity.CAUTION, f"{who} will be {d[k]:.0f} m apart in {t[k]:.0f} s"
        else:
            continue
        text += f" (minimum {facts.separation_m:.0f} m)"
        out.append(Condition((AlertKind.SEPARATION, a, b), AlertKind.SEPARATION, sev, (a, b), text))
    return out


def _obstacles(snap, ids, pos, vel, facts: AlertFacts, horizon_s: float) -> list[Condition]:
    obs = snap.obstacles
    if not len(obs) or not ids:
        return []
    oids = snap.obstacle_ids or tuple(f"obstacle {k + 1}" for k in range(len(obs)))
    out = []
    for n, uid in enumerate(ids):
        r = obs[:, :2] - pos[n]  # obstacle relative to the UAV
        w = obs[:, 2:4] - vel[n]
        edge = np.linalg.norm(r, axis=1) - obs[:, 4]
        enter = _entry_s(-r, -w, obs[:, 4])  # the UAV relative to each obstacle
        for k in range(len(obs)):
            name = facts.name(uid)
            if edge[k] < 0.0:
                sev, text = Severity.WARNING, f"{name} is {-edge[k]:.0f} m inside {oids[k]}"
            elif edge[k] < facts.safety_margin_m:
                sev = Severity.CAUTION
                text = (
                    f"{name} is {edge[k]:.0f} m from {oids[k]}"
                    f" (safety margin {facts.safety_margin_m:.0f} m)"
                )
            elif enter[k] <= horizon_s:
                sev = Severity.CAUTION
                text = f"{name} is on course into {oids[k]} in {enter[k]:.0f} s"
            else:
                continue
            key = (AlertKind.OBSTACLE, uid, oids[k])
            out.append(Condition(key, AlertKind.OBSTACLE, sev, (uid,), text, obstacle=oids[k]))
    return out


def _per_uav(snap: Snapshot, facts: AlertFacts, entered: set[int] | None) -> list[Condition]:
    """Link, energy and area conditions; ``area`` only for UAVs in ``entered`` (None: all)."""
    out = []
    uids = list(snap.reports)
    inside = (
        points_in_polygon(
            np.array([(snap.reports[u].x_m, snap.reports[u].y_m) for u in uids]), facts.area_m
        )
        if uids and len(facts.area_m) >= 3
        else np.ones(len(uids), bool)
    )
    for uid, ok in zip(uids, inside, strict=True):
        rep, name = snap.reports[uid], facts.name(uid)
        age = snap.t_s - rep.t_s
        quality = snap.link_quality.get(uid, 0.0)
        if age > LINK_LOST_S:
            out.append(
                Condition(
                    (AlertKind.LINK, uid),
                    AlertKind.LINK,
                    Severity.WARNING,
                    (uid,),
                    f"{name}: link lost, last report {age:.0f} s ago",
                )
            )
        elif quality < DEGRADED_LINK_QUALITY:
            out.append(
                Condition(
                    (AlertKind.LINK, uid),
                    AlertKind.LINK,
                    Severity.CAUTION,
                    (uid,),
                    f"{name}: degraded link, {quality * 100:.0f} % of reports arriving",
                )
            )
        bingo = facts.bingo_pct.get(uid, DEFAULT_BINGO_PCT)
        if rep.energy_pct <= 0.0:
            sev, text = Severity.WARNING, f"{name}: engine out, no energy left"
        elif rep.energy_pct < bingo:
            sev, text = Severity.CAUTION, f"{name}: bingo energy, {rep.energy_pct:.0f} % left"
        else:
            sev = None
        if sev is not None:
            out.append(Condition((AlertKind.ENERGY, uid), AlertKind.ENERGY, sev, (uid,), text))
        if ok and entered is not None:
            entered.add(uid)
        if not ok and (entered is None or uid in entered):
            text = f"{name} is outside the search area"
            out.append(
                Condition((AlertKind.AREA, uid), AlertKind.AREA, Severity.CAUTION, (uid,), text)
            )
    return out


def conditions(
    snap: Snapshot,
    facts: AlertFacts,
    separation_horizon_s: float = SEPARATION_HORIZON_S,
    obstacle_horizon_s: float = OBSTACLE_HORIZON_S,
    entered: set[int] | None = None,
) -> list[Condition]:
    """Every dangerous state the GCS picture of ``snap`` shows (see the module's list).

    ``entered``: the UAVs seen inside the search area so far (updated here); a UAV outside the
    area is an alert only once it has been in (they start at its edge and fly in). None: all."""
    ids, pos, vel = _known(snap)
    return (
        _separation(ids, pos, vel, facts, separation_horizon_s)
        + _obstacles(snap, ids, pos, vel, facts, obstacle_horizon_s)
        + _per_uav(snap, facts, entered)
    )


def handoff_conditions(
    requests: dict[str, list[str]], positions: dict[str, str], facts: AlertFacts
) -> list[Condition]:
    """A handoff request waiting for the seat's holder (seat key → requesters; seat → user)."""
    from uastb.domain.seat import Seat

    out = []
    for key, queue in requests.items():
        holder = positions.get(key)
        if not queue or holder is None:
            continue
        seat = Seat.parse(key)
        uid = seat.uav_id
        what = "vehicle" if seat.position.value == "vehicle_operator" else "sensor"
        for user in queue:
            text = f"{user} asks for the {what} seat of {facts.name(uid)} (held by {holder})"
            out.append(
                Condition(
                    (AlertKind.HANDOFF, key, user),
                    AlertKind.HANDOFF,
                    Severity.CAUTION,
                    (uid,),
                    text,
                    to=holder,
                    by=user,
                )
            )
    return out


@dataclass(frozen=True)
class Alert:
    """An alert over its life: what, who is concerned, when, and who acknowledged it."""

    id: int
    kind: AlertKind
    severity: Severity
    uavs: tuple[int, ...]
    text: str
    start_s: float
    obstacle: str | None = None
    to: str | None = None
    by: str | None = None
    end_s: float | None = None
    acked_by: str | None = None
    acked_s: float | None = None
    key: tuple = ()

    def as_dict(self) -> dict:
        return {
            "id": self.id,
            "kind": self.kind.value,
            "severity": self.severity.value,
            "uavs": list(self.uavs),
            "text": self.text,
            "start_s": round(self.start_s, 2),
            "end_s": None if self.end_s is None else round(self.end_s, 2),
            "obstacle": self.obstacle,
            "to": self.to,
            "by": self.by,
            "acked_by": self.acked_by,
            "acked_s": None if self.acked_s is None else round(self.acked_s, 2),
        }


@dataclass
class Changes:
    """What an update changed: alerts that started, escalated (a worse severity) or ended."""

    started: list[Alert] = field(default_factory=list)
    escalated: list[Alert] = field(default_factory=list)
    ended: list[Alert] = field(default_factory=list)

    def __bool__(self) -> bool:
        return bool(self.started or self.escalated or self.ended)


class AlertBoard:
    """The alerts of one session: active ones by condition key, and a version that changes
    with every start, escalation, text change, end or acknowledgement (pictures cache on it)."""

    def __init__(
        self,
        clear_after_s: float = CLEAR_AFTER_S,
        keep_ended: int = 50,
        keep_cleared_s: float = KEEP_CLEARED_S,
    ) -> None:
        self.clear_after_s = clear_after_s
        self.keep_ended = keep_ended
        self.keep_cleared_s = keep_cleared_s
        self.active: dict[tuple, Alert] = {}
        self.cleared: dict[int, Alert] = {}  # ended, not acknowledged: id → alert
        self.ended: list[Alert] = []  # the latest ones, newest last
        self._last_seen: dict[tuple, float] = {}
        self._next_id = 1
        self.version = 0

    def update(self, t_s: float, conds: list[Condition]) -> Changes:
        """The conditions that hold at ``t_s`` → what started, escalated and ended."""
        out = Changes()
        for c in conds:
            self._last_seen[c.key] = t_s
            alert = self.active.get(c.key)
            if alert is None:
                alert = Alert(
                    self._next_id,
                    c.kind,
                    c.severity,
                    c.uavs,
                    c.text,
                    t_s,
                    c.obstacle,
                    c.to,
                    c.by,
                    key=c.key,
                )
                self._next_id += 1
                self.active[c.key] = alert
                out.started.append(alert)
                self.version += 1
                continue
            worse = RANK[c.severity] > RANK[alert.severity]
            if worse:  # a worse severity must be acknowledged again
                alert = replace(alert, severity=c.severity, acked_by=None, acked_s=None)
                out.escalated.append(alert)
            if alert.text != c.text or worse:
                self.active[c.key] = replace(alert, text=c.text)
                self.version += 1
        for key in [k for k in self.active if t_s - self._last_seen[k] >= self.clear_after_s]:
            alert = replace(self.active.pop(key), end_s=self._last_seen.pop(key))
            self.ended = [*self.ended, alert][-self.keep_ended :]
            if alert.acked_by is None and alert.kind != AlertKind.HANDOFF:  # answered: gone
                self.cleared[alert.id] = alert
            out.ended.append(alert)
            self.version += 1
        for aid in [i for i, a in self.cleared.items() if t_s - a.end_s >= self.keep_cleared_s]:
            del self.cleared[aid]
            self.version += 1
        return out

    def acknowledge(self, alert_id: int, user: str, t_s: float) -> Alert:
        """``user`` acknowledges a listed alert (active, or cleared: it then leaves the list);
        KeyError when none has that id."""
        for key, alert in self.active.items():
            if alert.id == alert_id:
                if alert.acked_by is None:
                    alert = self.active[key] = replace(alert, acked_by=user, acked_s=t_s)
                    self.version += 1
                return alert
        if alert_id in self.cleared:
            self.version += 1
            return replace(self.cleared.pop(alert_id), acked_by=user, acked_s=t_s)
        raise KeyError(alert_id)

    def listing(self) -> list[dict]:
        """The listed alerts, newest first (what the picture carries): the active ones and the
        cleared ones nobody acknowledged yet (``end_s`` set)."""
        shown = [*self.active.values(), *self.cleared.values()]
        return [a.as_dict() for a in sorted(shown, key=lambda a: -a.id)]

    # -- checkpoints (plain data) -----------------------------------------------------------------
    def state(self) -> dict:
        return {
            "next_id": self._next_id,
            "active": [
                {
                    "alert": a.as_dict(),
                    "key": _plain_key(k),
                    "seen_s": self._last_seen.get(k, a.start_s),
                }
                for k, a in self.active.items()
            ],
            "cleared": [a.as_dict() | {"key": _plain_key(a.key)} for a in self.cleared.values()],
        }

    def restore(self, state: dict) -> None:
        self._next_id = int(state.get("next_id", 1))
        self.active, self._last_seen = {}, {}
        for row in state.get("active", []):
            key = tuple(row["key"])
            self.active[key] = _alert_of(row["alert"], key)
            self._last_seen[key] = float(row["seen_s"])
        self.cleared = {}
        for d in state.get("cleared", []):
            alert = _alert_of(d, tuple(d["key"]))
            self.cleared[alert.id] = alert
        self.version += 1


def _plain_key(key: tuple) -> list:
    return [x.value if isinstance(x, StrEnum) else x for x in key]


def _alert_of(d: dict, key: tuple) -> Alert:
    return Alert(
        id=int(d["id"]),
        kind=AlertKind(d["kind"]),
        severity=Severity(d["severity"]),
        uavs=tuple(d["uavs"]),
        text=d["text"],
        start_s=float(d["start_s"]),
        obstacle=d.get("obstacle"),
        to=d.get("to"),
        by=d.get("by"),
        end_s=d.get("end_s"),
        acked_by=d.get("acked_by"),
        acked_s=d.get("acked_s"),
        key=key,
    )


def facts_of(scenario, frame) -> AlertFacts:
    """The alert facts of a scenario; ``frame`` maps lon/lat to local metres (``to_local``)."""
    poly = scenario.area.lonlat_array()
    x, y = frame.to_local(poly[:, 0], poly[:, 1])
    return AlertFacts(
        separation_m=scenario.planner.uav_separation_m,
        safety_margin_m=scenario.planner.safety_margin_m,
        bingo_pct={u.id: u.bingo_pct for u in scenario.uavs},
        area_m=np.column_stack((np.atleast_1d(x), np.atleast_1d(y))),
        names={u.id: u.name for u in scenario.uavs},
    )
