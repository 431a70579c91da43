"""One mission in closed loop: world, environment, link model, UAV agents and the GCS, tick by tick.

Order of a tick at time t (fixed, so runs are deterministic for a seed):
1. deliver the messages that are due (link model: S(t), latency, loss);
2. the environment reports obstacle tracks and new target detections to each UAV;
3. the GCS advances its phase machine and queues commands;
4. every agent computes its (v1, v2) from what it holds;
5. the world integrates eq. (1) over dt and marks sensor coverage;
6. agents send their state reports at the state rate (through S(t)) and queued reports.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from uastb.autonomy.formation import SensingSchedule
from uastb.autonomy.kinematics import UavLimits
from uastb.autonomy.trajectory import PlannerConfig
from uastb.domain.messages import (
    ENV_ID,
    GCS_ID,
    AuthorisationResponse,
    FlightMode,
)
from uastb.scenario.schema import Scenario
from uastb.sim.environment import Environment
from uastb.sim.formation_task import same_formation
from uastb.sim.gcs import GcsConfig, MissionController, route_arrays, static_obstacle_array
from uastb.sim.links import LinkModel
from uastb.sim.metrics import FormationTrace, MetricsCollector
from uastb.sim.uav_agent import AgentConfig, UavAgent

SENSING_PERIOD_S = 0.5
"""How often the environment refreshes each UAV's obstacle tracks (they are predicted between)."""


def make_agent(scenario: Scenario, spec, stations: dict[int, tuple[int, bool]]) -> UavAgent:
    """The onboard agent of one UAV, configured from the scenario (also used by `uastb agent`)."""
    sc = scenario
    lim = spec.limits
    limits = UavLimits(
        v_min_mps=lim.v_min_mps,
        v_max_mps=lim.v_max_mps,
        omega_max_rps=lim.omega_max_rps,
        cruise_mps=lim.cruise_mps,
    )
    planner = PlannerConfig(
        heading_limit_rad=math.radians(sc.planner.heading_limit_deg),
        index=sc.planner.index,
    )
    kc = sc.sensing.kc_array() if sc.sensing is not None else np.eye(2)
    cfg = AgentConfig(
        limits=limits,
        planner=planner,
        planner_period_s=sc.planner.period_s,
        body_radius_m=spec.body_radius_m,
        sensor_radius_m=spec.sensor_radius_m,
        safety_margin_m=sc.planner.safety_margin_m,
        uav_separation_m=sc.planner.uav_separation_m,
        lookahead_m=sc.control.lookahead_m,
        consensus_gain_per_s=sc.control.consensus_gain_per_s,
        correction_max_mps=sc.control.correction_max_mps,
        kc=kc,
        loiter_radius_m=sc.control.loiter_radius_m,
        neighbour_fresh_s=1.5 / sc.sim.state_rate_hz + 1e-6,
        reference_fresh_s=1.5 / sc.sim.state_rate_hz + 1e-6,
        altitude_m=spec.alt_m,
        station_loi={sid: loi for sid, (loi, _) in stations.items()},
        override_stations=frozenset(sid for sid, (_, ov) in stations.items() if ov),
    )
    return UavAgent(spec.id, cfg)


@dataclass
class TrackLog:
    """Sampled truth for outputs: rows of (t, uav id, x, y, θ, speed, mode)."""

    rows: list[tuple[float, int, float, float, float, float, str]] = field(default_factory=list)


class Simulation:
    """Composition root of a headless mission (synchronous; the async engine wraps it)."""

    def __init__(
        self,
        scenario: Scenario,
        *,
        seed: int | None = None,
        gcs_config: GcsConfig | None = None,
        track_rate_hz: float = 1.0,
        link_factory: type[LinkModel] | None = None,
        stations: dict[int, tuple[int, bool]] | None = None,
        remote_agents: dict[int, UavAgent] | None = None,
    ) -> None:
        """``link_factory`` builds the link model (LinkModel's signature); a subclass carries the
        admitted messages over a real data link (uastb.comms.wire). ``stations`` adds control
        stations besides the GCS: entity id → (highest LOI it is authorised for, may override).
        ``remote_agents`` replaces the onboard agents of some UAVs by stand-ins for agents that
        run in their own processes (uastb.comms.remote)."""
        from uastb.sim.world import World

        self.scenario = scenario
        self.seed = scenario.sim.seed if seed is None else seed
        self.rng = np.random.default_rng(self.seed)
        self.dt = scenario.sim.dt_s
        self.world = World(scenario)
        self.frame = self.world.frame
        self.uav_ids = self.world.uav_ids
        sensing = scenario.sensing
        self.schedule = None
        if sensing is not None:
            self.schedule = SensingSchedule(
                sensing.matrix_arrays(),
                sensing.leader_arrays(),
                sensing.switch_period_s,
                sensing.schedule,
                np.random.default_rng(self.rng.integers(2**32)),
            )
        self.links = (link_factory or LinkModel)(
            self.uav_ids,
            self.schedule.matrix_at if self.schedule is not None else None,
            np.random.default_rng(self.rng.integers(2**32)),
            latency_s=scenario.links.latency_s,
            loss=scenario.links.loss,
            range_m=scenario.links.range_m,
        )
        self.environment = Environment(self.world, scenario.planner.sensing_range_m)
        self.stations = {GCS_ID: (5, True), **(stations or {})}
        self.remote = remote_agents or {}  # UAV id → stand-in for an agent in another process
        self.agents = [self._make_agent(u) for u in scenario.uavs]
        self._by_id = {a.uav_id: a for a in self.agents}
        self._row = {uid: k for k, uid in enumerate(self.uav_ids)}
        self.inboxes: dict[int, list[tuple[float, int, object]]] = {}
        self.controllers: dict[tuple[int, int], int | None] = {}  # (UAV, station) → holder
        self.control_replies: dict[tuple[int, int, int], tuple[float, AuthorisationResponse]] = {}
        self.gcs = MissionController(
            scenario,
            self.world.area_m,
            static_obstacle_array(scenario, self.frame),
            route_arrays(scenario, self.frame),
            self.schedule,
            gcs_config,
        )
        self.metrics = MetricsCollector(self.uav_ids)
        self.tracks = TrackLog()
        self._track_every = max(1, round(1.0 / (track_rate_hz * self.dt)))
        self._state_every = max(1, round(1.0 / (scenario.sim.state_rate_hz * self.dt)))
        self._sense_every = max(1, round(SENSING_PERIOD_S / self.dt))
        self._tick = 0
        self._formation_trace: FormationTrace | None = None
        self._formation_phase = -1
        self.search_end_coverage: float | None = None
        self.events: list[tuple[float, str]] = []
        self._v1 = self.world.uav.speed_mps.copy()
        self._v2 = np.zeros(len(self.uav_ids))
        self._send_states()

    def _make_agent(self, spec) -> UavAgent:
        if spec.id in self.remote:
            return self.remote[spec.id]
        return make_agent(self.scenario, spec, self.stations)

    @property
    def t_s(self) -> float:
        return self.world.t_s

    # -- one tick ------------------------------------------------------------------------------
    def step(self) -> None:
        """One tick (see the module docstring); in-process links deliver immediately."""
        self.sense()
        self.deliver()
        self.act()

    def sense(self) -> None:
        """The environment reports obstacle tracks and new detections to the UAVs (its link)."""
        t = self.world.t_s
        if self._tick % self._sense_every:
            return  # sensing runs at 1 / SENSING_PERIOD_S
        for uid, tracks in zip(self.uav_ids, self.environment.obstacle_tracks(), strict=True):
            self.links.send(t, ENV_ID, uid, tracks)
        for row, det in self.environment.new_detections():
            self.links.send(t, ENV_ID, self.uav_ids[row], det)
            self.events.append((t, f"UAV {self.uav_ids[row]} detected {det.target_id}"))

    def deliver(self) -> None:
        """Hand every message that has arrived by now to its addressee."""
        t = self.world.t_s
        for dest, source, msg in self.links.due_from(t):
            if isinstance(msg, AuthorisationResponse):
                self._note_control(t, dest, msg)
            if dest == GCS_ID:
                self.gcs.receive(t, msg, source)
            elif dest in self._by_id:
                if self.world.uav.alive[self._row[dest]]:  # a lost UAV hears nothing
                    self._by_id[dest].receive(t, msg, source)
            else:  # another control station (tests, operator positions): its inbox
                self.inboxes.setdefault(dest, []).append((t, source, msg))

    def _note_control(self, t_s: float, station_id: int, msg: AuthorisationResponse) -> None:
        """Who holds each (vehicle, station), as the #21 responses told the control stations."""
        self.control_replies[(station_id, msg.vehicle_id, msg.station)] = (t_s, msg)
        key = (msg.vehicle_id, msg.station)
        if msg.in_control and msg.loi_granted >= 3:
            self.controllers[key] = station_id
        elif self.controllers.get(key) == station_id:
            self.controllers[key] = None

    def act(self) -> None:
        """GCS and agents decide, the world moves, and the agents report."""
        t = self.world.t_s
        self._gcs_tick(t)
        u = self.world.uav
        for k, agent in enumerate(self.agents):
            if not u.alive[k]:
                self._v1[k] = self._v2[k] = 0.0
                continue
            self._v1[k], self._v2[k] = agent.control(t, u.x_m[k], u.y_m[k], u.theta_rad[k])
        alts = np.array([a.alt_m for a in self.agents], dtype=float)
        self.world.advance(self.dt, self._v1, self._v2, alts)
        self._tick += 1
        self._observe()
        if self._tick % self._state_every == 0:
            self._send_states()
        for agent in self.agents:
            for dest, msg in agent.outbox:
                self.links.send(self.world.t_s, agent.uav_id, dest, msg)
            agent.outbox.clear()

    def _gcs_tick(self, t: float) -> None:
        before = self.gcs.current
        self.gcs.tick(t)
        for dest, msg in self.gcs.outbox:
            self.gcs.note_command(dest, msg)
            self.links.send(t, GCS_ID, dest, msg)
        self.gcs.outbox.clear()
        if self.gcs.current != before:
            prev = self.gcs.phases[before] if 0 <= before < len(self.gcs.phases) else None
            if prev is not None and prev.spec.kind == "search":
                self.search_end_coverage = self.world.coverage.fraction
            ph = self.gcs.phase
            if ph is not None:
                self.events.append((t, f"phase {ph.index + 1}: {ph.spec.kind} started"))
            if ph is not None and ph.spec.kind == "formation":
                self._formation_trace = self.metrics.start_formation(ph.detail["route"], t)
                self._formation_phase = ph.index
            else:
                self._formation_trace = None

    def _send_states(self) -> None:
        u = self.world.uav
        t = self.world.t_s
        positions = {uid: (u.x_m[k], u.y_m[k]) for k, uid in enumerate(self.uav_ids)}
        for k, agent in enumerate(self.agents):
            if not u.alive[k]:
                continue
            rep = agent.state_report(
                t,
                float(u.x_m[k]),
                float(u.y_m[k]),
                float(u.theta_rad[k]),
                float(self._v1[k]),
                float(self._v2[k]),
            )
            if rep is None:  # an agent process that is gone reports nothing (comms.remote)
                continue
            rep = dataclasses.replace(  # the vehicle's own gauges
                rep,
                energy_pct=float(self.world.energy_pct[k]),
                energy_rate_pctps=float(self.world.energy_rate_pctps[k]),
            )
            self.links.broadcast_state(t, rep, positions)

    def _observe(self) -> None:
        w = self.world
        t = w.t_s
        mask = w.active_obstacle_mask()
        self.metrics.observe(
            t,
            w.positions(),
            w.uav.alive,
            w.obstacles[mask],
            [i for i, m in zip(w.obstacle_ids, mask, strict=True) if m],
        )
        if self._tick % self._track_every == 0:
            self.metrics.observe_coverage(t, w.coverage.fraction)
            u = w.uav
            for k, agent in enumerate(self.agents):
                self.tracks.rows.append(
                    (
                        t,
                        self.uav_ids[k],
                        float(u.x_m[k]),
                        float(u.y_m[k]),
                        float(u.theta_rad[k]),
                        float(u.speed_mps[k]),
                        agent.mode.value,
                    )
                )
        tr = self._formation_trace
        if tr is not None:
            ph = self.gcs.phases[self._formation_phase]
            task = ph.detail["task"]
            rows = [
                k
                for k, uid in enumerate(self.uav_ids)
                if w.uav.alive[k]
                and uid in task.slots
                and self.agents[k].mode is not FlightMode.LOST  # (an agent process gone)
            ]
            want = task.slot_positions_at(t, [self.uav_ids[k] for k in rows])
            errs = np.hypot(*(w.positions()[rows] - want).T)
            joined = all(
                a.mode in (FlightMode.FORMATION, FlightMode.AVOID)
                and a.formation is not None
                and same_formation(a.formation.command, task.command)
                for k, a in enumerate(self.agents)
                if w.uav.alive[k] and a.mode is not FlightMode.LOST  # (crashed, or its agent gone)
            )
            if joined and len(errs):
                self.metrics.observe_formation(tr, t, errs)

    # -- whole run -----------------------------------------------------------------------------
    def run(self, until_s: float | None = None, progress=None) -> RunSummary:
        """Fly until the mission is done, ``until_s`` or the scenario's duration (first wins)."""
        limit = self.scenario.sim.duration_s if until_s is None else until_s
        wall0 = time.perf_counter()
        last_report = 0.0
        while self.world.t_s < limit - 1e-9 and not self.gcs.done:
            self.step()
            if progress is not None and self.world.t_s - last_report >= 10.0:
                progress(self.world.t_s, limit, self)
                last_report = self.world.t_s
        wall = time.perf_counter() - wall0
        return self.summary(wall)

    def summary(self, wall_s: float) -> RunSummary:
        m = self.metrics
        n_alive = int(self.world.uav.alive.sum())
        formations = [tr.summary(n_alive) for tr in m.formations]
        rms = [f["rms_error_m"] for f in formations if f["rms_error_m"] is not None]
        conv = [f["converge_s"] for f in formations if f["converge_s"] is not None]
        search = next((p for p in self.gcs.phases if p.spec.kind == "search"), None)
        cover = self.search_end_coverage
        if cover is None:
            cover = self.world.coverage.fraction
        found_t = {tid: v[2] for tid, v in self.gcs.found.items()}
        metrics = {
            "scenario": self.scenario.name,
            "seed": self.seed,
            "coverage_fraction": round(float(cover), 5),
            "coverage_fraction_mission": round(float(self.world.coverage.fraction), 5),
            "min_uav_separation_m": round(m.min_separation_m, 2),
            "min_uav_separation_at": m.min_separation_at,
            "min_obstacle_clearance_m": round(m.min_clearance_m, 2)
            if math.isfinite(m.min_clearance_m)
            else None,
            "min_obstacle_clearance_at": m.min_clearance_at,
            "targets_found": len(self.gcs.found),
            "targets_total": len(self.scenario.targets),
            "target_found_s": found_t,
            "formation_rms_error_m": round(max(rms), 3) if rms else None,
            "formation_converge_s": round(max(conv), 2) if conv else None,
            "formations_converged": f"{len(conv)}/{len(formations)}",
            "formations": formations,
            "search_complete_s": search.ended_s if search is not None else None,
            "search_waypoints": search.detail.get("centres") if search is not None else None,
            "search_waypoints_per_uav": search.detail.get("per_uav")
            if search is not None
            else None,
            "mission_complete": self.gcs.done,
            "phases": [
                {
                    "kind": p.spec.kind,
                    "route": p.spec.route,
                    "started_s": p.started_s,
                    "ended_s": p.ended_s,
                }
                for p in self.gcs.phases
            ],
            "sim_seconds": round(self.world.t_s, 3),
            "wall_seconds": round(wall_s, 3),
            "real_time_factor": round(self.world.t_s / wall_s, 1) if wall_s > 0 else None,
            "planner_fallbacks": int(sum(a.fallbacks for a in self.agents)),
            "messages_delivered": self.links.delivered,
            "messages_dropped": self.links.dropped,
        }
        return RunSummary(metrics)


@dataclass(frozen=True)
class RunSummary:
    metrics: dict
