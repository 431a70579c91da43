"""The GCS's mission logic: sequences the scenario's phases and commands the swarm.

It plans the coverage search (circle cover, Voronoi assignment, nearest-unvisited tours; seed
§4.2), decides when the search is over, assigns UAVs to the found targets and loiter circles,
and issues formation routes with their timing. It also plays the virtual leader of the
formation (node 0): it tells the UAVs that hold the route reference (b_i(t) = 1) so.
What it knows of the UAVs is only what their reports brought.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from uastb.autonomy.coverage import (
    adjust_for_obstacles,
    assign_balanced,
    assign_voronoi,
    circle_cover,
    improve_two_opt,
    tour_nearest_unvisited,
)
from uastb.autonomy.formation import SensingSchedule, assign_slots
from uastb.autonomy.targets import assign_uavs_to_targets, loiter_slots, safe_loiter_radius
from uastb.domain.messages import (
    AuthorisationRequest,
    AuthorisationResponse,
    CommandAck,
    FlightMode,
    FormationCommand,
    Heartbeat,
    LoiterCommand,
    LostLinkCommand,
    Message,
    ModeCommand,
    PayloadStatus,
    ReferenceBeacon,
    SearchCommand,
    StateReport,
    SteeringCommand,
    TargetReport,
    TourComplete,
)
from uastb.scenario.schema import PhaseSpec, Scenario
from uastb.sim.formation_task import FormationTask

LOST_AFTER_S = 10.0
"""A UAV that has not reported for this long is lost to the GCS (planned around) until it does."""
HEARTBEAT_PERIOD_S = 1.0
"""#16002 heartbeats to the UAVs that listen for one (a lost-link behaviour) [PROP]."""
RETASK_AFTER_S = 5.0
"""A UAV still reporting no task this long after it was given one is given it again [PROP]."""


class PhaseState(enum.Enum):
    PENDING = "pending"
    ACTIVE = "active"
    DONE = "done"


@dataclass
class PhaseRecord:
    """What happened in one mission phase (for metrics and plots)."""

    spec: PhaseSpec
    index: int
    started_s: float | None = None
    ended_s: float | None = None
    state: PhaseState = PhaseState.PENDING
    detail: dict = field(default_factory=dict)


@dataclass(frozen=True)
class GcsConfig:
    assignment: str = "voronoi"  # the seed's method; "balanced" = capacity-limited
    accept_fraction: float = 0.2  # a coverage waypoint counts as visited within 0.2 r
    two_opt: bool = True
    lead_in_min_m: float = 1500.0
    lead_in_max_m: float = 15000.0
    converge_allowance_s: float = 150.0
    slot_assignment: bool = True  # who takes which slot: nearest (else as the scenario lists)
    reassign_period_s: float = 5.0  # [PROP] how often the slots are reviewed while joining
    reassign_gain_m: float = 200.0  # [PROP] a new assignment must cut Σ d² by this squared


class MissionController:
    """Runs the scenario's phase list; emits commands as (destination id, message) pairs."""

    def __init__(
        self,
        scenario: Scenario,
        area_m: np.ndarray,
        obstacles_m: np.ndarray,
        routes_m: dict[str, np.ndarray],
        schedule: SensingSchedule | None,
        config: GcsConfig | None = None,
    ) -> None:
        self.scenario = scenario
        self.cfg = config or GcsConfig()
        self.area_m = area_m
        self.static_obstacles = obstacles_m  # (m, 3) x, y, radius of obstacles known at planning
        self.routes_m = routes_m
        self.schedule = schedule
        self.uav_ids = tuple(u.id for u in scenario.uavs)
        self.phases = [PhaseRecord(p, k) for k, p in enumerate(scenario.phases)]
        self.current = -1
        self.states: dict[int, StateReport] = {}
        self.found: dict[str, tuple[float, float, float, int]] = {}  # id → x, y, t, reporter
        self.tours_done: set[int] = set()
        self.search_centres: np.ndarray = np.zeros((0, 2))
        self.search_labels: np.ndarray = np.zeros(0, dtype=int)
        self.search_visited: np.ndarray = np.zeros(0, dtype=bool)  # centres a report passed
        self._visit_radius_m = 0.0
        self.formation_command: FormationCommand | None = None
        self._last_assignment_s = -math.inf
        self.released: set[int] = set()  # UAVs an operator took out of the mission's formation
        self._slot_pool: list[tuple[float, float]] = []  # the formation's (along, cross) offsets
        self._formation_task: FormationTask | None = None  # the formation being flown
        self._formation_phase: PhaseRecord | None = None  # its mission phase (None: an operator's)
        self._formation_members: tuple[int, ...] = ()  # the UAVs it was commanded to
        self._told_s: dict[int, float] = {}  # when each UAV was last given its task anew
        self._cut_off_for: set[int] = set()  # the lost UAVs _cut_off was computed for
        self._cut_off = np.zeros(len(self.uav_ids), dtype=bool)  # UAVs they cut off
        self.outbox: list[tuple[int, Message]] = []
        # UAVs told a lost-link behaviour other than "continue": they get a #16002 heartbeat
        # every HEARTBEAT_PERIOD_S (the others none, so a mission without one is unchanged)
        self.heartbeat_uavs: set[int] = set()
        self._next_heartbeat_s: dict[int, float] = {}
        self.finished_s: float | None = None
        self.lost: set[int] = set()
        self.in_control: dict[int, bool] = {}
        self.payload_control: dict[int, bool] = {}
        self.payload: dict[int, PayloadStatus] = {}
        self.acks: list[tuple[float, CommandAck]] = []
        self.acks_from: list[tuple[float, int, CommandAck]] = []  # (t, UAV, ack)
        self.arrivals: dict[int, deque[float]] = {}  # arrival times of each UAV's state reports
        self.commanded: dict[int, Message] = {}  # the last route/loiter/formation/steering sent
        self._asked_control = False

    # -- inputs --------------------------------------------------------------------------------
    def receive(self, t_s: float, msg: Message, source: int | None = None) -> None:
        if isinstance(msg, StateReport):
            self.states[msg.uav_id] = msg
            self.arrivals.setdefault(msg.uav_id, deque(maxlen=256)).append(t_s)
            if len(self.search_centres):
                self._mark_visited(msg.x_m, msg.y_m)
        elif isinstance(msg, TargetReport):
            if msg.target_id not in self.found:
                self.found[msg.target_id] = (msg.x_m, msg.y_m, t_s, msg.reporter_id)
                relay = TargetReport(msg.reporter_id, t_s, msg.target_id, msg.x_m, msg.y_m)
                for uid in self.uav_ids:
                    if uid != msg.reporter_id:
                        self.outbox.append((uid, relay))
        elif isinstance(msg, TourComplete):
            self.tours_done.add(msg.uav_id)
        elif isinstance(msg, AuthorisationResponse):
            if msg.station == 0:
                self.in_control[msg.vehicle_id] = msg.in_control
            else:
                self.payload_control[msg.vehicle_id] = msg.in_control
        elif isinstance(msg, PayloadStatus):
            self.payload[msg.uav_id] = msg
        elif isinstance(msg, CommandAck):
            self.acks.append((t_s, msg))
            self.acks_from.append((t_s, source, msg))

    def _mark_visited(self, x_m: float, y_m: float) -> None:
        """Coverage progress as the GCS sees it: search centres some report came close to."""
        d2 = (self.search_centres[:, 0] - x_m) ** 2 + (self.search_centres[:, 1] - y_m) ** 2
        self.search_visited |= d2 <= self._visit_radius_m**2

    def note_command(self, uav_id: int, msg: Message) -> None:
        """Remember what a UAV was last told to fly (for the picture); a UAV told to fly
        anything but the mission's formation (by an operator) leaves it: its slot is not
        reviewed, nor is it sent the formation's new slots."""
        if isinstance(msg, SearchCommand | LoiterCommand | FormationCommand | SteeringCommand):
            self.commanded[uav_id] = msg  # (not beacons, relays or authorisation requests)
        if isinstance(msg, LostLinkCommand):
            listening = self._listening()
            if msg.behaviour == "continue":
                listening.discard(uav_id)
            else:
                listening.add(uav_id)
        flight = SearchCommand | LoiterCommand | FormationCommand | SteeringCommand | ModeCommand
        if isinstance(msg, flight) and msg is not self.formation_command:
            self.released.add(uav_id)

    def link_quality(self, uav_id: int, t_s: float, rate_hz: float, window_s: float = 5.0) -> float:
        """Fraction of the state reports expected in the last ``window_s`` that arrived (in the
        first ``window_s`` of a run, of those expected since it began)."""
        got = sum(1 for a in self.arrivals.get(uav_id, ()) if a > t_s - window_s)
        span = min(window_s, max(t_s, 0.0))
        return min(1.0, got / max(1.0, span * rate_hz))

    def _heartbeats(self, t_s: float) -> None:
        """#16002 to the UAVs whose lost-link behaviour listens for one, once a period."""
        if not getattr(self, "heartbeat_uavs", None):
            return
        for uid in sorted(self.heartbeat_uavs):
            if t_s + 1e-9 >= self._next_heartbeat_s.get(uid, -math.inf):
                self._next_heartbeat_s[uid] = t_s + HEARTBEAT_PERIOD_S
                self.outbox.append((uid, Heartbeat(t_s)))

    def _listening(self) -> set[int]:
        """``heartbeat_uavs`` (made here for a GCS restored from a checkpoint without it)."""
        if not hasattr(self, "heartbeat_uavs"):
            self.heartbeat_uavs, self._next_heartbeat_s = set(), {}
        return self.heartbeat_uavs

    @property
    def done(self) -> bool:
        return self.finished_s is not None

    @property
    def phase(self) -> PhaseRecord | None:
        return self.phases[self.current] if 0 <= self.current < len(self.phases) else None

    # -- the phase machine ---------------------------------------------------------------------
    def tick(self, t_s: float) -> None:
        """Advance the phase machine; queue commands and the virtual-leader beacons."""
        self._heartbeats(t_s)
        lost_before = self.lost
        self.lost = {u for u, rep in self.states.items() if t_s - rep.t_s > LOST_AFTER_S}
        if self.lost - lost_before:
            self._hand_over_search(t_s, self.lost - lost_before)
        if not self._asked_control:
            self._asked_control = True
            for uid in self.uav_ids:  # control of each UAV (LOI 4) and its payload (LOI 3)
                self.outbox.append((uid, AuthorisationRequest(t_s, uid, 0, 4, 1)))
                self.outbox.append((uid, AuthorisationRequest(t_s, uid, 1, 3, 1)))
        self._advance(t_s)
        self._retask(t_s)
        task = self._formation_task
        if task is not None and t_s >= task.end_time_s:
            self._formation_task = task = None  # flown to its end
        if task is not None and self.cfg.slot_assignment:
            self._review_slots(t_s)
        self._beacons(t_s)

    def _advance(self, t_s: float) -> None:
        """Start, complete and move on between the mission's phases."""
        if self.done:
            return
        if self.current < 0 and len(self.states) < len(self.uav_ids):
            return  # plan nothing before every UAV's position has arrived
        ph = self.phase
        if ph is None or ph.state is PhaseState.DONE:
            self._start_next(t_s)
            ph = self.phase
            if ph is None:
                return
        if self._phase_complete(ph, t_s):
            ph.state = PhaseState.DONE
            ph.ended_s = t_s
            self._start_next(t_s)

    def _start_next(self, t_s: float) -> None:
        nxt = self.current + 1
        if nxt >= len(self.phases):
            self.finished_s = t_s
            self.current = len(self.phases)
            return
        ph = self.phases[nxt]
        if ph.spec.start_at_s is not None and t_s < ph.spec.start_at_s:
            return
        self.current = nxt
        self._formation_task = None  # the next phase's commands replace any formation
        ph.state = PhaseState.ACTIVE
        ph.started_s = t_s
        kind = ph.spec.kind
        if kind == "search":
            self._command_search(t_s, ph)
        elif kind == "loiter":
            self._command_loiter(t_s, ph)
        elif kind == "formation":
            self._command_formation(t_s, ph)

    def _phase_complete(self, ph: PhaseRecord, t_s: float) -> bool:
        kind = ph.spec.kind
        if kind == "search":
            alive = [u for u in self.uav_ids if u not in self.lost]
            searched = all(u in self.tours_done for u in alive)
            all_found = all(t.id in self.found for t in self.scenario.targets)  # the briefed ones
            until = ph.spec.until
            if until == "area_searched":
                return searched
            if until == "targets_found":
                return all_found or searched
            return searched or all_found
        if kind == "loiter":
            return ph.spec.duration_s is not None and t_s - ph.started_s >= ph.spec.duration_s
        if kind == "formation":
            return t_s >= ph.detail["end_s"]
        return True

    def _positions(self) -> dict[int, np.ndarray]:
        return {
            uid: np.array([s.x_m, s.y_m]) for uid, s in self.states.items() if uid not in self.lost
        }

    # -- search (seed §4.2) --------------------------------------------------------------------
    def _command_search(self, t_s: float, ph: PhaseRecord) -> None:
        radius = min(u.sensor_radius_m for u in self.scenario.uavs)
        margin = self.scenario.planner.safety_margin_m
        body = max(u.body_radius_m for u in self.scenario.uavs)
        centres = circle_cover(self.area_m, radius)
        if len(self.static_obstacles):
            centres = adjust_for_obstacles(
                centres, self.static_obstacles, margin + body + 60.0, radius_m=radius
            )
        pos = self._positions()
        ids = sorted(pos)
        uav_xy = np.array([pos[u] for u in ids])
        assign = assign_balanced if self.cfg.assignment == "balanced" else assign_voronoi
        labels = assign(centres, uav_xy)
        self.search_centres, self.search_labels = centres, labels
        self.search_visited = np.zeros(len(centres), dtype=bool)
        # a waypoint is reached within accept_fraction·r; reports come ~1 s apart (≤ 60 m)
        self._visit_radius_m = self.cfg.accept_fraction * radius + 60.0
        ph.detail.update(centres=len(centres), per_uav={})
        for k, uid in enumerate(ids):
            mine = centres[labels == k]
            if len(mine):
                order = tour_nearest_unvisited(uav_xy[k], mine)
                if self.cfg.two_opt:
                    order = improve_two_opt(uav_xy[k], mine, order)
                wps = tuple((float(x), float(y)) for x, y in mine[order])
            else:
                wps = ()
            ph.detail["per_uav"][uid] = len(wps)
            self.outbox.append((uid, SearchCommand(t_s, wps, self.cfg.accept_fraction * radius)))

    def _hand_over_search(self, t_s: float, newly_lost: set[int]) -> None:
        """The search centres a UAV just lost had not reached go to the UAVs still searching,
        each to the nearest (Voronoi), which flies its own unvisited centres and the new ones
        as one tour (nearest unvisited, 2-opt) from where it is: the area is still covered."""
        ph = self.phase
        if ph is None or ph.state is not PhaseState.ACTIVE or ph.spec.kind != "search":
            return
        left = [
            w
            for uid in sorted(newly_lost)
            if isinstance(cmd := self.commanded.get(uid), SearchCommand)
            and uid not in self.tours_done
            for w in cmd.waypoints_m
            if not self._searched(w)
        ]
        pos = self._positions()
        takers = [  # searching for the mission (not steered by an operator), GCS in control
            uid
            for uid in sorted(pos)
            if isinstance(cmd := self.commanded.get(uid), SearchCommand)
            and cmd.t_s >= (ph.started_s or 0.0)
            and self.in_control.get(uid, True)
        ]
        if not left or not takers:
            return
        here = np.array([pos[uid] for uid in takers])
        labels = assign_voronoi(np.array(left), here)
        for k, uid in enumerate(takers):
            new = [w for w, lab in zip(left, labels, strict=True) if lab == k]
            if not new:
                continue
            cmd = self.commanded[uid]
            own = (
                []
                if uid in self.tours_done
                else [w for w in cmd.waypoints_m if not self._searched(w)]
            )
            wps = np.array(own + new)
            order = tour_nearest_unvisited(here[k], wps)
            if self.cfg.two_opt:
                order = improve_two_opt(here[k], wps, order)
            tour = tuple((float(x), float(y)) for x, y in wps[order])
            self.tours_done.discard(uid)
            self.outbox.append((uid, dataclasses.replace(cmd, t_s=t_s, waypoints_m=tour)))
        ph.detail["handed_over"] = ph.detail.get("handed_over", 0) + len(left)

    # -- loiter over the found targets ---------------------------------------------------------
    def _command_loiter(self, t_s: float, ph: PhaseRecord) -> None:
        pos = self._positions()
        ids = sorted(pos)
        if not self.found or not ids:
            return
        tids = sorted(self.found)
        target_xy = np.array([self.found[t][:2] for t in tids])
        uav_xy = np.array([pos[u] for u in ids])
        assignment = assign_uavs_to_targets(uav_xy, target_xy)
        base = self.scenario.control.loiter_radius_m
        slots = loiter_slots(assignment, base)
        body = max(u.body_radius_m for u in self.scenario.uavs)
        clearance = self.scenario.planner.safety_margin_m + body + 20.0
        min_r = 1.3 * min(u.limits.min_turn_radius_m for u in self.scenario.uavs)
        ph.detail["assignment"] = {}
        for uid, (tk, radius, direction) in zip(ids, slots, strict=True):
            centre = target_xy[tk]
            if len(self.static_obstacles):
                safe = safe_loiter_radius(
                    centre, radius, self.static_obstacles, clearance, min_radius_m=min_r
                )
                radius = safe if safe is not None else radius
            ph.detail["assignment"][uid] = tids[tk]
            cmd = LoiterCommand(
                t_s, (float(centre[0]), float(centre[1])), float(radius), int(direction), tids[tk]
            )
            self.outbox.append((uid, cmd))

    # -- formation along a route ---------------------------------------------------------------
    def _command_formation(self, t_s: float, ph: PhaseRecord) -> None:
        spec = ph.spec
        route = next(r for r in self.scenario.routes if r.id == spec.route)
        formation = next(f for f in self.scenario.formations if f.id == spec.formation)
        wps = self.routes_m[route.id]
        speed = route.speed_mps
        pos = self._positions()
        start = wps[0]
        cruise = min(u.limits.cruise_mps for u in self.scenario.uavs)
        far = max((float(np.hypot(*(p - start))) for p in pos.values()), default=0.0)
        # Lead-in long enough that the farthest UAV meets its slot (at the join speed) and the
        # formation has converged before the route proper begins.
        v_join = min(0.9 * max(u.limits.v_max_mps for u in self.scenario.uavs), 1.2 * cruise)
        join_s = far * 1.15 / v_join + self.cfg.converge_allowance_s
        lead_in = float(np.clip(speed * join_s, self.cfg.lead_in_min_m, self.cfg.lead_in_max_m))
        slots = tuple((s.uav_id, s.along_m, s.cross_m) for s in formation.slots)
        cmd = FormationCommand(
            t_s=t_s,
            route_id=route.id,
            waypoints_m=tuple((float(x), float(y)) for x, y in wps),
            closed=route.closed,
            laps=spec.laps,
            lead_in_m=lead_in,
            t_start_s=t_s,
            speed_mps=speed,
            slots=slots,
        )
        ph.detail["reassigned"] = 0
        cmd = self.fly_formation(t_s, cmd, ph)
        task = self._formation_task
        ph.detail.update(
            route=route.id, lead_in_m=lead_in, t_start_s=t_s, end_s=task.end_time_s, task=task
        )
        ph.detail["slots"] = {uid: (along, cross) for uid, along, cross in cmd.slots}
        self._send_formation(cmd, self.uav_ids)

    def fly_formation(
        self, t_s: float, cmd: FormationCommand, phase: PhaseRecord | None = None
    ) -> FormationCommand:
        """Take ``cmd`` as the formation the swarm flies now — the mission's (``phase``) or one
        an operator sends (the caller sends the returned command): its slots go to the UAVs
        nearest them and are reviewed while it flies, and the virtual leader's beacons give
        the UAVs with leader access its reference until it ends or the next phase begins."""
        self.released = set()
        self._slot_pool = sorted({(along, cross) for _, along, cross in cmd.slots})
        self._formation_members = tuple(uid for uid, _, _ in cmd.slots)
        if self.cfg.slot_assignment:
            cmd = self._assigned(t_s, cmd, FormationTask.from_command(cmd), force=True) or cmd
        self.formation_command = cmd
        self._formation_task = FormationTask.from_command(cmd)
        self._formation_phase = phase
        self._last_assignment_s = t_s
        return cmd

    def _send_formation(self, cmd: FormationCommand, to: tuple[int, ...] | list[int]) -> None:
        self.formation_command = cmd
        for uid in to:
            if uid not in self.lost:
                self.outbox.append((uid, cmd))

    def _assigned(
        self, t_s: float, cmd: FormationCommand, task: FormationTask, force: bool = False
    ) -> FormationCommand | None:
        """``cmd`` with its slots given to the UAVs flying nearest them now (least sum of
        squared distances, ``assign_slots``), or None when that cuts Σ d² by less than
        ``reassign_gain_m``² (unless ``force``) or changes nothing. The UAVs lost, released
        (told to fly something else by an operator) or whose vehicle another station holds (a
        trainee's seat: they refuse the GCS's commands) keep out of it; their slots are free."""
        pos = self._positions()
        out = self.lost | self.released | {u for u, held in self.in_control.items() if not held}
        members = self._formation_members or tuple(uid for uid, _, _ in cmd.slots)
        flying = [uid for uid in members if uid not in out]  # (one back from lost too)
        if len(flying) < 2 or not all(uid in pos for uid in flying):
            return None
        f = task.path.frame(task.arc_at(t_s))
        p0, tan, nor = (np.asarray(v) for v in (f.p, f.T, f.N))
        offsets = self._slot_pool  # the formation's every slot: those of lost UAVs are free
        points = np.array([p0 + a * tan + c * nor for a, c in offsets])
        here = np.array([pos[uid] for uid in flying])
        pick = assign_slots(here, points)
        new_cost = float(((here - points[pick]) ** 2).sum())
        current = {uid: (a, c) for uid, a, c in cmd.slots}
        force = force or not all(uid in current for uid in flying)
        if force:
            old_cost = math.inf
        else:
            now = np.array([points[offsets.index(current[uid])] for uid in flying])
            old_cost = float(((here - now) ** 2).sum())
        if not force and old_cost - new_cost < self.cfg.reassign_gain_m**2:
            return None  # not worth a change (and no flapping between two near-equal ones)
        slots = tuple((uid, *offsets[k]) for uid, k in zip(flying, pick, strict=True))
        if slots == tuple((uid, *current.get(uid, ())) for uid in flying):
            return None
        return dataclasses.replace(cmd, slots=slots)

    def _review_slots(self, t_s: float) -> None:
        """While a formation flies, give its slots to the UAVs nearest them when that is much
        better: a UAV on the wrong side of a neighbour would otherwise have to pass through it."""
        if t_s - self._last_assignment_s < self.cfg.reassign_period_s:
            return
        self._last_assignment_s = t_s
        better = self._assigned(t_s, self.formation_command, self._formation_task)
        if better is not None:
            self._fly_slots(better)

    def _fly_slots(self, better: FormationCommand) -> None:
        """Fly the formation with ``better``'s slots: the task, the phase's record, the UAVs."""
        self._formation_task = FormationTask.from_command(better)
        ph = self._formation_phase
        if ph is not None:
            ph.detail["task"] = self._formation_task
            ph.detail["slots"] = {uid: (along, cross) for uid, along, cross in better.slots}
            ph.detail["reassigned"] += 1
        self._send_formation(better, [uid for uid, _, _ in better.slots])

    def _retask(self, t_s: float) -> None:
        """A UAV reporting no task (IDLE) well after the phase gave it one it has not finished —
        its mission computer restarted (an agent process, uastb.comms.remote) — is asked for
        control again and given its task anew: what is left of its search tour, its loiter
        circle, or a slot of the formation flying (the slots given out again with it)."""
        ph = self.phase
        if ph is None or ph.state is not PhaseState.ACTIVE:
            return
        for uid, rep in self.states.items():
            cmd = self.commanded.get(uid)
            if cmd is None:
                continue  # never given a task (or it is being sent now)
            told = max(cmd.t_s, self._told_s.get(uid, -math.inf))
            if (
                rep.mode is not FlightMode.IDLE
                or uid in self.lost
                or rep.t_s - told < RETASK_AFTER_S
            ):
                continue
            task = self._task_anew(t_s, ph, uid, cmd)
            if task is None:
                continue
            self._told_s[uid] = t_s
            self.outbox.append((uid, AuthorisationRequest(t_s, uid, 0, 4, 1)))
            self.outbox.append((uid, AuthorisationRequest(t_s, uid, 1, 3, 1)))
            if isinstance(task, FormationCommand) and self.cfg.slot_assignment:
                better = self._assigned(t_s, task, self._formation_task, force=True)
                if better is not None and uid in {u for u, _, _ in better.slots}:
                    self._fly_slots(better)  # the others get their new slots too
                    continue
            self.outbox.append((uid, task))

    def _task_anew(self, t_s: float, ph: PhaseRecord, uid: int, cmd) -> Message | None:
        kind = ph.spec.kind
        if kind == "search" and isinstance(cmd, SearchCommand) and uid not in self.tours_done:
            left = tuple(w for w in cmd.waypoints_m if not self._searched(w))
            return dataclasses.replace(cmd, t_s=t_s, waypoints_m=left)
        if kind == "loiter" and isinstance(cmd, LoiterCommand) and cmd.t_s >= ph.started_s:
            return dataclasses.replace(cmd, t_s=t_s)
        in_formation = self._formation_task is not None and uid in self._formation_members
        if kind == "formation" and in_formation and uid not in self.released:
            return self.formation_command
        return None

    def _searched(self, waypoint: tuple[float, float]) -> bool:
        """Whether the search centre at ``waypoint`` has been passed by some UAV's report."""
        d2 = ((self.search_centres - np.asarray(waypoint)) ** 2).sum(axis=1)
        return bool(len(d2)) and bool(self.search_visited[int(np.argmin(d2))])

    def _beacons(self, t_s: float) -> None:
        """The virtual leader tells the UAVs with b_i(t) = 1 that they hold the reference of
        the formation being flown — and, while UAVs are lost, also those that the lost ones
        cut off from it (no path of the switching graph reaches them any more,
        SensingSchedule.cut_off): the GCS re-roots the graph so that the formation re-forms
        without the lost UAVs instead of leaving the cut-off ones to drift."""
        if self._formation_task is None or self.schedule is None:
            return
        b = self.schedule.leader_at(t_s)
        if self.lost:
            if self._cut_off_for != self.lost:
                alive = [uid not in self.lost for uid in self.uav_ids]
                self._cut_off_for = set(self.lost)
                self._cut_off = self.schedule.cut_off(alive)
            b = b | self._cut_off
        for k, uid in enumerate(self.uav_ids):
            if b[k] and uid not in self.lost:
                self.outbox.append((uid, ReferenceBeacon(t_s)))


def route_arrays(scenario: Scenario, frame) -> dict[str, np.ndarray]:
    """Every route's waypoints in local metres."""
    out = {}
    for r in scenario.routes:
        pts = np.array([frame.to_local(w.lon_deg, w.lat_deg) for w in r.waypoints], dtype=float)
        out[r.id] = pts
    return out


def static_obstacle_array(scenario: Scenario, frame) -> np.ndarray:
    """(m, 3) x, y, radius of the obstacles present at t = 0 and not moving (planning input)."""
    rows = []
    for o in scenario.obstacles:
        if o.appears_at_s is None and math.hypot(o.velocity_east_mps, o.velocity_north_mps) == 0:
            x, y = frame.to_local(o.center.lon_deg, o.center.lat_deg)
            rows.append((x, y, o.radius_m))
    return np.array(rows, dtype=float).reshape(-1, 3)
