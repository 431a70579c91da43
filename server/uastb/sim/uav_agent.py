"""One UAV's onboard autonomy: turns what arrived in its inbox into speed and turn-rate commands.

The agent holds only what reached it: its own measured state, the latest state reports of the
neighbours that S(t) let through, the environment's obstacle tracks and the GCS's commands. Its
behaviour per flight mode:

- SEARCH: visit the uploaded coverage waypoints in order with the replanning quartic planner
  (seed §2), which avoids obstacles and the other UAVs (moving obstacles); report targets.
- LOITER / IDLE: fly to a loiter circle (tangent entry via the planner) and orbit it; on the
  circle, which no planner watches, the collision reflex watches the obstacles too.
- FORMATION_JOIN: plan a rendezvous with the moving formation slot (position, heading and time).
- FORMATION: consensus control under S(t) (eqs. 9–10) with look-ahead feedback linearisation;
  when the slot's path ahead conflicts with an obstacle or another UAV, AVOID: plan around it to
  the slot's position just past the conflict, then resume consensus (the formation deforms and
  re-forms).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from uastb.autonomy.formation import consensus_correction, slot_reference
from uastb.autonomy.guidance import GuidanceCommand, TrajectoryFollower
from uastb.autonomy.kinematics import UavLimits, lookahead_controls, saturate, wrap_angle
from uastb.autonomy.targets import loiter_guidance
from uastb.autonomy.trajectory import PlannerConfig
from uastb.domain.defaults import DEFAULT_ALT_M
from uastb.domain.messages import (
    FLIGHT_MODE_AUTOPILOT,
    FLIGHT_MODE_LOITER,
    FLIGHT_MODE_WAYPOINT,
    GCS_ID,
    AckResult,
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
    ObstacleTracks,
    PayloadCommand,
    PayloadStatus,
    ReferenceBeacon,
    SearchCommand,
    SensorCommand,
    StateReport,
    SteeringCommand,
    TargetDetection,
    TargetReport,
    TourComplete,
)
from uastb.sim.authority import REQUIRED_LOI, AuthorityTable, StationMode
from uastb.sim.formation_task import FormationTask, same_formation


@dataclass(frozen=True)
class AgentConfig:
    """Everything an agent needs to know about itself and its control laws."""

    limits: UavLimits
    planner: PlannerConfig
    planner_period_s: float = 1.0
    body_radius_m: float = 1.5
    sensor_radius_m: float = 750.0
    safety_margin_m: float = 100.0
    uav_separation_m: float = 150.0
    lookahead_m: float = 150.0
    consensus_gain_per_s: float = 0.2
    correction_max_mps: float = 10.0
    kc: np.ndarray = field(default_factory=lambda: np.eye(2))
    loiter_radius_m: float = 450.0
    neighbour_fresh_s: float = 0.6
    reference_fresh_s: float = 0.6
    avoid_horizon_s: float = 75.0
    join_capture_m: float = 600.0
    join_approach_deg: float = 180.0
    join_align_deg: float = 180.0
    uav_prediction_s: float = 20.0
    reflex_range_m: float = 700.0
    reflex_horizon_s: float = 12.0
    reflex_period_s: float = 0.5
    reflex_buffer_m: float = 25.0  # [PROP] a resolution keeps this beyond the separation
    altitude_m: float = DEFAULT_ALT_M  # where it flies until an operator steers another altitude
    climb_rate_mps: float = 5.0  # [PROP] altitude changes at most this fast, up or down
    min_altitude_m: float = 100.0  # [PROP] steering below this is held at it
    payload_status_period_s: float = 1.0
    station_loi: dict[int, int] = field(default_factory=lambda: {GCS_ID: 5})
    override_stations: frozenset[int] = frozenset({GCS_ID})


class UavAgent:
    """Decentralised controller of one UAV; pure (no I/O): messages in, controls out."""

    def __init__(self, uav_id: int, config: AgentConfig) -> None:
        self.uav_id = uav_id
        self.cfg = config
        self.mode = FlightMode.IDLE
        self.follower = TrajectoryFollower(
            config.limits, config.planner, period_s=config.planner_period_s
        )
        self.neighbours: dict[int, tuple[float, StateReport]] = {}  # id → (arrival t, report)
        self._tracks = np.zeros((0, 7))  # x, y, vx, vy, rho, t_s, is_uav
        self._track_is_uav = np.zeros(0, dtype=bool)
        self._track_t = np.zeros(0)
        self._track_rows = np.zeros((0, 6))
        self._pred, self._pred_t = np.zeros((0, 6)), None
        self._reference_seen_s = -math.inf
        self.known_targets: dict[str, tuple[float, float]] = {}
        self._reported: set[str] = set()
        self.outbox: list[tuple[int, Message]] = []
        self.authority = AuthorityTable(
            {uav_id: 1}, config.station_loi, override=config.override_stations
        )
        self.rejected: list[tuple[float, int, int, str]] = []  # t, station, message, reason
        # search
        self._tour: list[tuple[float, float]] = []
        self._tour_index = 0
        self._accept_m = 150.0
        # loiter / hold
        self._loiter: tuple[np.ndarray, float, int] | None = None
        # formation
        self.formation: FormationTask | None = None
        self._avoid_until_s = -math.inf
        self._last_threat_check_s = -math.inf
        self._frame_cache: dict[float, tuple] = {}
        self.status = "idle"
        self.fallbacks = 0
        self.reflex_count = 0
        self.gimbal = [0.0, -math.pi / 2, math.radians(60.0)]  # azimuth, elevation, hfov (rad)
        self._look_at: tuple[float, float] | None = None
        self._payload_t = -math.inf
        self._sensor = ("eo", "white_hot")  # selected sensor and IR polarity (#201)
        self._reflex_t = -math.inf
        self._evading = False
        self._last_fallback = False
        # altitude hold: the autopilot's vertical channel, independent of the planar guidance
        self.alt_m = config.altitude_m
        self._alt_cmd_m = config.altitude_m
        self._alt_t: float | None = None
        self.climb_mps = 0.0
        # lost link: what to do after a silence of the GCS (LostLinkCommand), its heartbeats
        self.lost_link: tuple[str, float] = ("continue", math.inf)  # behaviour, timeout_s
        self._heard_gcs_s = -math.inf
        self.lost_link_since_s: float | None = None  # the behaviour was applied then
        self._home: tuple[float, float] | None = None  # the launch point (first position)

    # -- inbox ----------------------------------------------------------------------------------
    def receive(self, t_s: float, msg: Message, source: int = GCS_ID) -> None:
        """Take one delivered message into the inbox (and act on commands).

        As the vehicle's VSM it answers authorisation requests (#1 → #21) and accepts a command
        only from the station holding the LOI it needs; others get a "not authorised" #17000.
        """
        if isinstance(msg, AuthorisationRequest):
            self._authorise(t_s, msg, source)
            return
        kind = type(msg)
        if kind in REQUIRED_LOI:  # a command: the ack names it by its message number
            decision = self.authority.check_command(source, self.uav_id, kind)
            ack = int(AckResult.ACCEPTED if decision.granted else AckResult.NOT_AUTHORISED)
            number = kind.MESSAGE_NUMBER
            self.outbox.append((source, CommandAck(t_s, number, msg.t_s, ack)))
            if not decision.granted:
                self.rejected.append((t_s, source, number, decision.reason))
                return
        if isinstance(msg, StateReport):
            if msg.uav_id != self.uav_id:
                self.neighbours[msg.uav_id] = (t_s, msg)
        elif isinstance(msg, ObstacleTracks):
            self._set_tracks(msg)
        elif isinstance(msg, ReferenceBeacon):
            self._reference_seen_s = t_s
        elif isinstance(msg, TargetDetection):
            self.known_targets[msg.target_id] = (msg.x_m, msg.y_m)
            if msg.target_id not in self._reported:
                self._reported.add(msg.target_id)
                report = TargetReport(self.uav_id, t_s, msg.target_id, msg.x_m, msg.y_m)
                self.outbox.append((GCS_ID, report))
        elif isinstance(msg, TargetReport):
            self.known_targets[msg.target_id] = (msg.x_m, msg.y_m)
            self._reported.add(msg.target_id)
        elif isinstance(msg, SearchCommand):
            self._start_search(msg)
        elif isinstance(msg, LoiterCommand):
            self._start_loiter(msg)
        elif isinstance(msg, FormationCommand):
            self._start_formation(msg)
        elif isinstance(msg, SteeringCommand):
            self._start_manual(msg)
        elif isinstance(msg, ModeCommand):
            self._set_flight_mode(msg)
        elif isinstance(msg, PayloadCommand):
            self._steer_payload(msg)
        elif isinstance(msg, SensorCommand):
            self._sensor = (msg.sensor, msg.ir_polarity)
        elif isinstance(msg, LostLinkCommand):
            self.lost_link = (msg.behaviour, max(1.0, float(msg.timeout_s)))
            self._heard_gcs_s = t_s
        elif isinstance(msg, Heartbeat) and source == GCS_ID:
            self._heard_gcs_s = t_s
            self.lost_link_since_s = None  # heard again: it keeps what it is doing

    def _authorise(self, t_s: float, req: AuthorisationRequest, source: int) -> None:
        if req.vehicle_id != self.uav_id:
            return  # VSMs ignore requests for another vehicle (reference §5.2 item 6)
        d = self.authority.request(source, self.uav_id, req.station, req.loi, StationMode(req.mode))
        holds = self.authority.holder(self.uav_id, req.station) == source
        self.outbox.append(
            (
                source,
                AuthorisationResponse(
                    t_s,
                    self.uav_id,
                    req.station,
                    d.loi_authorised,
                    d.loi_granted if holds else 0,
                    holds,
                ),
            )
        )
        if d.revoked is not None and d.revoked != source:
            self.outbox.append(
                (
                    d.revoked,
                    AuthorisationResponse(
                        t_s,
                        self.uav_id,
                        req.station,
                        self.authority.authorised_loi(d.revoked),
                        0,
                        False,
                    ),
                )
            )

    def _set_tracks(self, msg: ObstacleTracks) -> None:
        own = self.cfg.body_radius_m
        rows = [
            (
                tr.x_m,
                tr.y_m,
                tr.vx_mps,
                tr.vy_mps,
                self.cfg.uav_separation_m
                if tr.is_uav
                else tr.radius_m + own + self.cfg.safety_margin_m,
                tr.t_s,
                1.0 if tr.is_uav else 0.0,
            )
            for tr in msg.tracks
        ]
        self._tracks = np.array(rows, dtype=float).reshape(-1, 7)
        self._track_is_uav = self._tracks[:, 6] > 0
        self._track_t = self._tracks[:, 5]
        self._track_rows = np.empty((len(self._tracks), 6))
        self._track_rows[:, :5] = self._tracks[:, :5]
        self._track_rows[:, 5] = np.where(self._track_is_uav, self.cfg.uav_prediction_s, np.inf)
        self._pred_t = None

    def obstacles_at(self, t_s: float, *, uavs: bool = True) -> np.ndarray:
        """Tracked obstacles predicted to ``t_s``: (k, 6) rows x, y, vx, vy, rho, trust_s.

        ``trust_s`` is how far ahead the constant-velocity prediction is used by the planner:
        the whole horizon for obstacles, ``uav_prediction_s`` for other UAVs (they replan too).
        Cached per instant (the planner, threat check and reflex ask at the same t).
        """
        if self._pred_t != t_s:
            base = self._track_rows
            out = base.copy()
            dt = t_s - self._track_t
            out[:, 0] += base[:, 2] * dt
            out[:, 1] += base[:, 3] * dt
            self._pred, self._pred_t = out, t_s
        return self._pred if uavs else self._pred[~self._track_is_uav]

    # -- commands ------------------------------------------------------------------------------
    def _start_search(self, cmd: SearchCommand) -> None:
        self._tour = list(cmd.waypoints_m)
        self._tour_index = 0
        self._accept_m = cmd.accept_radius_m
        self.formation = None
        self._loiter = None
        self.mode = FlightMode.SEARCH
        self._aim_next_waypoint()

    def _start_loiter(self, cmd: LoiterCommand) -> None:
        self._loiter = (np.asarray(cmd.centre_m, dtype=float), cmd.radius_m, cmd.direction)
        self.formation = None
        self.mode = FlightMode.TRANSIT
        self._goal_set = False

    def _start_formation(self, cmd: FormationCommand) -> None:
        if self.uav_id not in {uid for uid, _, _ in cmd.slots}:
            return
        old = self.formation
        flying = self.mode in (FlightMode.FORMATION_JOIN, FlightMode.FORMATION, FlightMode.AVOID)
        self.formation = FormationTask.from_command(cmd)
        self._frame_cache.clear()
        self._join_goal_s = -math.inf
        if flying and old is not None and same_formation(old.command, cmd):
            return  # the same formation with its slots given out anew: fly on to the new slot
        self._loiter = None
        self.mode = FlightMode.FORMATION_JOIN

    # payload (EO/IR gimbal) --------------------------------------------------------------------
    def _steer_payload(self, cmd: PayloadCommand) -> None:
        """#200: azimuth (from the nose, clockwise), elevation (−π/2 down … 0), FOV; or look at."""
        if cmd.look_at_m is not None:
            self._look_at = cmd.look_at_m
        if cmd.azimuth_rad is not None or cmd.elevation_rad is not None:
            self._look_at = None
        if cmd.azimuth_rad is not None:
            self.gimbal[0] = wrap_angle(cmd.azimuth_rad)
        if cmd.elevation_rad is not None:
            self.gimbal[1] = min(0.0, max(-math.pi / 2, cmd.elevation_rad))
        if cmd.hfov_rad is not None:
            self.gimbal[2] = min(math.radians(90.0), max(math.radians(0.5), cmd.hfov_rad))

    def _payload_tick(self, t_s: float, x: float, y: float, theta: float) -> None:
        """Keep a look-at point in view and report where the payload looks (#302, 1 Hz)."""
        alt = self.alt_m
        nose = math.pi / 2 - theta  # bearing of the nose
        if self._look_at is not None:
            dx, dy = self._look_at[0] - x, self._look_at[1] - y
            self.gimbal[0] = wrap_angle(math.atan2(dx, dy) - nose)
            self.gimbal[1] = -math.atan2(alt, max(math.hypot(dx, dy), 1e-6))
        if t_s - self._payload_t < self.cfg.payload_status_period_s - 1e-9:
            return
        self._payload_t = t_s
        az, el, fov = self.gimbal
        centre = None
        if el < -0.01:
            ground = alt / math.tan(-el)
            b = nose + az
            centre = (x + ground * math.sin(b), y + ground * math.cos(b))
        status = PayloadStatus(self.uav_id, t_s, az, el, fov, centre, *self._sensor)
        self.outbox.append((GCS_ID, status))

    def _start_manual(self, cmd: SteeringCommand) -> None:
        if self.mode is not FlightMode.MANUAL:
            self._manual = [None, self.cfg.limits.cruise_mps]
            self.formation = None
        if cmd.heading_rad is not None:
            self._manual[0] = cmd.heading_rad
        if cmd.speed_mps is not None:
            self._manual[1] = cmd.speed_mps
        if cmd.altitude_m is not None:  # held from now on, also after manual steering ends
            self._alt_cmd_m = max(self.cfg.min_altitude_m, float(cmd.altitude_m))
        self.mode = FlightMode.MANUAL

    def _set_flight_mode(self, cmd: ModeCommand) -> None:
        if cmd.mode == FLIGHT_MODE_LOITER:  # loiter where it is
            self.formation, self._loiter, self.mode = None, None, FlightMode.IDLE
        elif cmd.mode == FLIGHT_MODE_AUTOPILOT:  # hold the current heading
            self._start_manual(SteeringCommand(cmd.t_s, None, None))
        elif cmd.mode == FLIGHT_MODE_WAYPOINT and self._tour_index < len(self._tour):
            self.formation, self._loiter, self.mode = None, None, FlightMode.SEARCH
            self._aim_next_waypoint()

    def _fly_manual(self, theta: float) -> tuple[float, float]:
        """Operator steering: turn toward the commanded heading (1/s gain), commanded speed."""
        if self._manual[0] is None:
            self._manual[0] = theta
        self.status = "manual"
        return self._manual[1], 1.0 * wrap_angle(self._manual[0] - theta)

    # -- control -------------------------------------------------------------------------------
    def control(self, t_s: float, x: float, y: float, theta: float) -> tuple[float, float]:
        """Speed and turn-rate command for this tick (eq. 1 inputs), within the limits."""
        if self.mode is FlightMode.LOST:
            return 0.0, 0.0
        if getattr(self, "_home", None) is None:
            self._home = (float(x), float(y))
        self._check_lost_link(t_s, x, y)
        self._hold_altitude(t_s)
        self._payload_tick(t_s, x, y, theta)
        if self.mode is FlightMode.SEARCH:
            v1, v2 = self._search(t_s, x, y, theta)
        elif self.mode in (FlightMode.TRANSIT, FlightMode.LOITER):
            v1, v2 = self._fly_loiter(t_s, x, y, theta)
        elif self.mode is FlightMode.FORMATION_JOIN:
            v1, v2 = self._join(t_s, x, y, theta)
        elif self.mode in (FlightMode.FORMATION, FlightMode.AVOID):
            v1, v2 = self._formation(t_s, x, y, theta)
        elif self.mode is FlightMode.MANUAL:
            v1, v2 = self._fly_manual(theta)
        else:  # IDLE: hold over the current position
            self._hold_here(t_s, x, y)
            v1, v2 = self._fly_loiter(t_s, x, y, theta)
        v1, v2 = saturate(v1, v2, self.cfg.limits)
        evasive = None
        if self._evading or t_s - self._reflex_t >= self.cfg.reflex_period_s - 1e-9:
            self._reflex_t = t_s
            evasive = self._collision_reflex(t_s, x, y, theta, float(v1), float(v2))
            self._evading = evasive is not None
        if evasive is not None:
            self.status = "collision_avoidance"
            self.reflex_count += 1
            return evasive
        return float(v1), float(v2)

    def _check_lost_link(self, t_s: float, x: float, y: float) -> None:
        """After ``timeout_s`` without a GCS heartbeat, do what the lost-link behaviour says
        (once per silence): "loiter" orbits here, "return" flies to the launch point and
        orbits it; "continue" (the default) goes on with the task."""
        behaviour, timeout_s = getattr(self, "lost_link", ("continue", math.inf))
        if behaviour == "continue" or self.lost_link_since_s is not None:
            return
        if t_s - self._heard_gcs_s <= timeout_s:
            return
        self.lost_link_since_s = t_s
        if behaviour == "loiter":
            self._set_flight_mode(ModeCommand(t_s, FLIGHT_MODE_LOITER))
        elif behaviour == "return" and self._home is not None:
            self._start_loiter(LoiterCommand(t_s, self._home, self.cfg.loiter_radius_m, 1, None))

    def _hold_altitude(self, t_s: float) -> None:
        """Move the altitude toward the commanded one at no more than the climb rate."""
        dt = 0.0 if self._alt_t is None else max(0.0, t_s - self._alt_t)
        self._alt_t = t_s
        err = self._alt_cmd_m - self.alt_m
        step = math.copysign(min(abs(err), self.cfg.climb_rate_mps * dt), err)
        self.alt_m += step
        self.climb_mps = step / dt if dt > 0 else 0.0

    def _collision_reflex(
        self, t_s: float, x: float, y: float, theta: float, v1: float, v2: float
    ) -> tuple[float, float] | None:
        """Last-resort separation keeping, whatever the mode (an ACAS-like reflex).

        When another UAV is near and the current command, with the intruder flying straight,
        would bring it inside the separation distance within ``reflex_horizon_s``, it flies,
        among the turns {commanded, straight, hard left, hard right} at the speeds {commanded,
        v_min, v_max}, the one that departs least from the command while keeping
        ``reflex_buffer_m`` beyond the separation from every intruder (and beyond ρ − ½·safety
        margin from the obstacles); when none does, the one with the largest margin. It keeps
        evading until the command itself keeps the buffer. On the loiter circle, which no
        planner watches, an obstacle (predicted straight) that the current command would bring
        within ρ − ½·safety margin triggers it too.

        Why the weakest sufficient resolution, with a buffer: the largest-margin choice among
        turns at the commanded speed was too late and too weak when the intruder itself turned
        (Kabul at 23 m/s cruise: 127.7 m); resolving to the separation exactly left the pair at
        it and the next prediction error inside it (148 m at the defaults).
        """
        cfg = self.cfg
        uav = self._track_is_uav
        watch_obstacles = self.status == "loiter" and not uav.all()
        if not uav.any() and not watch_obstacles:
            return None
        tr = self.obstacles_at(t_s)
        dist = np.hypot(tr[:, 0] - x, tr[:, 1] - y)
        near = uav & (dist < cfg.reflex_range_m)
        near_obs = ~uav & (dist - tr[:, 4] < cfg.reflex_range_m) if watch_obstacles else None
        if not near.any() and (near_obs is None or not near_obs.any()):
            return None
        lim = cfg.limits
        w = lim.omega_max_rps
        cands = np.array(
            [[v, om] for v in (v1, lim.v_min_mps, lim.v_max_mps) for om in (v2, 0.0, w, -w)]
        )
        # how far each candidate departs from the command: the weakest that resolves is flown
        cost = (
            np.abs(cands[:, 0] - v1) / max(lim.v_max_mps - lim.v_min_mps, 1e-9)
            + np.abs(cands[:, 1] - v2) / (2.0 * w)
            + 1e-6 * (cands[:, 1] == w)
        )  # ties: turn right
        taus = np.arange(0.5, cfg.reflex_horizon_s + 1e-9, 0.5)
        half = 0.5 * cands[:, 1:2] * taus[None, :]
        step = cands[:, 0:1] * taus[None, :] * np.sinc(half / np.pi)
        px = x + step * np.cos(theta + half)
        py = y + step * np.sin(theta + half)

        def gaps(rows: np.ndarray, distance: np.ndarray) -> np.ndarray:
            """Per candidate: least distance over the horizon minus ``distance`` (per row)."""
            ox = rows[:, 0][None, None, :] + rows[:, 2][None, None, :] * taus[None, :, None]
            oy = rows[:, 1][None, None, :] + rows[:, 3][None, None, :] * taus[None, :, None]
            d = np.hypot(px[:, :, None] - ox, py[:, :, None] - oy) - distance[None, None, :]
            return d.min(axis=(1, 2))

        # evading, the command is taken back only once it clears the buffer too (no flicker)
        keep = cfg.reflex_buffer_m if self._evading else 0.0
        score = np.full(len(cands), np.inf)
        if near.any():
            score = gaps(tr[near], np.full(int(near.sum()), cfg.uav_separation_m))
        obs = tr[~uav]
        if len(obs):
            d_obs = gaps(obs, obs[:, 4] - 0.5 * cfg.safety_margin_m)
            if score[0] >= keep and not (watch_obstacles and d_obs[0] < 0.0):
                return None
            score = np.minimum(score, d_obs)
        elif score[0] >= keep:
            return None
        ok = score >= cfg.reflex_buffer_m
        if ok.any():  # the least departure that keeps every margin (ties: the larger margin)
            best = int(np.lexsort((-score, np.where(ok, cost, np.inf)))[0])
        else:  # none does: the largest margin (ties: the least departure)
            best = int(np.lexsort((cost, -score))[0])
        return float(cands[best, 0]), float(cands[best, 1])

    def state_report(self, t_s: float, x: float, y: float, theta: float, v1: float, v2: float):
        return StateReport(
            self.uav_id,
            t_s,
            x,
            y,
            theta,
            v1,
            v2,
            self.mode,
            alt_m=self.alt_m,
            climb_mps=self.climb_mps,
        )

    def _follow(self, t_s: float, state: tuple[float, float, float]) -> tuple[float, float]:
        cmd: GuidanceCommand = self.follower.update(t_s, state, self.obstacles_at(t_s))
        self.status = cmd.status
        if cmd.fallback and not self._last_fallback:
            self.fallbacks += 1
        self._last_fallback = cmd.fallback
        return cmd.v1_mps, cmd.v2_rps

    # search ----------------------------------------------------------------------------------
    def _aim_next_waypoint(self) -> None:
        if self._tour_index < len(self._tour):
            gx, gy = self._tour[self._tour_index]
            self.follower.set_goal(gx, gy, None, None, self.cfg.limits.cruise_mps)

    def _search(self, t_s: float, x: float, y: float, theta: float) -> tuple[float, float]:
        while self._tour_index < len(self._tour):
            gx, gy = self._tour[self._tour_index]
            if math.hypot(gx - x, gy - y) > self._accept_m:
                break
            self._tour_index += 1
            self._aim_next_waypoint()
        if self._tour_index >= len(self._tour):
            self.outbox.append((GCS_ID, TourComplete(self.uav_id, t_s)))
            self.mode = FlightMode.IDLE
            self._loiter = None
            self._hold_here(t_s, x, y)
            return self._fly_loiter(t_s, x, y, theta)
        v1, v2 = self._follow(t_s, (x, y, theta))
        if self.status == "arrived":
            # the follower passed the waypoint (wind, a late plan) without coming within the
            # accept radius, and would fly straight on: aim at it again (it turns back)
            self._aim_next_waypoint()
        return v1, v2

    @property
    def tour_progress(self) -> tuple[int, int]:
        return self._tour_index, len(self._tour)

    # loiter ----------------------------------------------------------------------------------
    def _hold_here(self, t_s: float, x: float, y: float) -> None:
        if self._loiter is None:
            r = max(self.cfg.loiter_radius_m * 0.6, 1.3 * self.cfg.limits.min_turn_radius_m)
            centre = self._clear_centre(t_s, np.array([x, y]), r)
            self._loiter = (centre, r, 1)
            self.mode = FlightMode.LOITER if self.mode is not FlightMode.IDLE else self.mode

    def _clear_centre(self, t_s: float, centre: np.ndarray, radius: float) -> np.ndarray:
        """Shift a circle centre away from static obstacles until the circle clears them."""
        obs = self.obstacles_at(t_s, uavs=False)
        c = centre.astype(float)
        for _ in range(4):
            moved = False
            for ox, oy, _vx, _vy, rho, _trust in obs:
                d_vec = c - (ox, oy)
                d = float(np.hypot(*d_vec))
                need = rho + radius + 20.0
                if d < need:
                    direction = d_vec / d if d > 1e-6 else np.array([1.0, 0.0])
                    c = np.array([ox, oy]) + direction * need
                    moved = True
            if not moved:
                break
        return c

    def _fly_loiter(self, t_s: float, x: float, y: float, theta: float) -> tuple[float, float]:
        centre, radius, direction = self._loiter
        d_vec = np.array([x, y]) - centre
        d = float(np.hypot(*d_vec))
        if self.mode is FlightMode.TRANSIT and d > radius + 350.0:
            if not getattr(self, "_goal_set", False) or t_s - getattr(self, "_goal_t", -1e9) > 20:
                phi0 = math.atan2(d_vec[1], d_vec[0])
                alpha = math.acos(min(1.0, radius / d))
                phi_t = phi0 + direction * alpha
                gx = centre[0] + radius * math.cos(phi_t)
                gy = centre[1] + radius * math.sin(phi_t)
                self.follower.set_goal(gx, gy, phi_t + direction * math.pi / 2, None, None)
                self._goal_set, self._goal_t = True, t_s
            return self._follow(t_s, (x, y, theta))
        if self.mode is FlightMode.TRANSIT:
            self.mode = FlightMode.LOITER
        self.status = "loiter"
        wx, wy = loiter_guidance(
            x, y, theta, centre, radius, direction, self.cfg.limits.cruise_mps, self.cfg.lookahead_m
        )
        return lookahead_controls(wx, wy, theta, self.cfg.lookahead_m)

    # formation -------------------------------------------------------------------------------
    def _frame(self, t_s: float):
        """Path frame at the reference arc length for time t (cached: neighbours share ticks)."""
        key = round(t_s, 6)
        hit = self._frame_cache.get(key)
        if hit is None:
            task = self.formation
            hit = task.path.frame(task.arc_at(t_s))
            if len(self._frame_cache) > 64:
                self._frame_cache.clear()
            self._frame_cache[key] = hit
        return hit

    def slot_error(self, t_s: float, uav_id: int, x: float, y: float, theta: float) -> np.ndarray:
        """x_i = φ_i − ψ_i^d (eq. 8): look-ahead point minus its slot reference at time t."""
        task = self.formation
        slot = task.slots[uav_id]
        psi, _ = slot_reference(
            self._frame(t_s), slot, task.command.speed_mps, self.cfg.lookahead_m
        )
        L = self.cfg.lookahead_m
        return np.array([x + L * math.cos(theta), y + L * math.sin(theta)]) - psi

    def slot_position(self, t_s: float) -> tuple[np.ndarray, float]:
        """Where the aircraft itself should be at time t and the path heading there."""
        task = self.formation
        f = self._frame(t_s)
        sl = task.slots[self.uav_id]
        pos = np.asarray(f.p) + sl.along_m * np.asarray(f.T) + sl.cross_m * np.asarray(f.N)
        return pos, math.atan2(f.T[1], f.T[0])

    def _slot_track(self, t_s: float, taus: np.ndarray) -> np.ndarray:
        """Aircraft slot positions at t + τ for many τ (vectorised path evaluation)."""
        return self.formation.slot_positions(t_s + taus, self.uav_id)

    def _rendezvous_time(self, t_s: float, x: float, y: float, theta: float) -> float:
        """Earliest time at which the UAV can meet its moving slot, arriving along the path.

        A candidate meeting point must be approachable with the path's heading: the line of
        sight to it within ``join_approach_deg`` of the path tangent there (the planner honours
        goal headings only within its heading limit of the line of sight). Flight time is
        estimated at the join speed with a turn allowance at the start.
        """
        lim = self.cfg.limits
        task = self.formation
        taus = np.arange(5.0, 2400.0, 5.0)
        f = task.path.frame(task.arc_at(t_s + taus))
        sl = task.slots[self.uav_id]
        tan = np.asarray(f.T)
        q = np.asarray(f.p) + sl.along_m * tan + sl.cross_m * np.asarray(f.N)
        d = np.hypot(q[:, 0] - x, q[:, 1] - y)
        los = np.arctan2(q[:, 1] - y, q[:, 0] - x)
        turn = np.abs(wrap_angle(los - theta))
        approach = np.abs(wrap_angle(np.arctan2(tan[:, 1], tan[:, 0]) - los))
        v_join = min(0.9 * lim.v_max_mps, 1.2 * lim.cruise_mps)  # must be able to catch a slot
        need = (1.1 * d + turn * lim.min_turn_radius_m * 1.5) / v_join + 10.0
        good = (taus >= need) & (approach <= math.radians(self.cfg.join_approach_deg))
        ok = np.nonzero(good)[0]
        if not len(ok):
            ok = np.nonzero(taus >= need)[0]
        return t_s + float(taus[ok[0]] if len(ok) else taus[-1])

    def _join(self, t_s: float, x: float, y: float, theta: float) -> tuple[float, float]:
        task = self.formation
        pos, heading = self.slot_position(t_s)
        aligned = abs(wrap_angle(theta - heading)) < math.radians(self.cfg.join_align_deg)
        near = np.hypot(pos[0] - x, pos[1] - y) < self.cfg.join_capture_m
        if t_s >= task.command.t_start_s and near and aligned:
            self.mode = FlightMode.FORMATION
            return self._formation(t_s, x, y, theta)
        if t_s >= self._join_goal_s - 1.0 or self.status == "arrived":
            t_r = self._rendezvous_time(t_s, x, y, theta)
            goal, g_heading = self.slot_position(t_r)
            self.follower.set_goal(goal[0], goal[1], g_heading, t_r, None)
            self._join_goal_s = t_r
        v1, v2 = self._follow(t_s, (x, y, theta))
        if self.status != "arrived":
            self.status = "join"
        return v1, v2

    def _formation(self, t_s: float, x: float, y: float, theta: float) -> tuple[float, float]:
        if t_s - self._last_threat_check_s >= self.cfg.planner_period_s:
            self._last_threat_check_s = t_s
            self._check_threats(t_s, x, y, theta)
        if self.mode is FlightMode.AVOID:
            if t_s < self._avoid_until_s:
                v1, v2 = self._follow(t_s, (x, y, theta))
                self.status = "avoid"
                return v1, v2
            self.mode = FlightMode.FORMATION
        return self._consensus(t_s, x, y, theta)

    def _consensus(self, t_s: float, x: float, y: float, theta: float) -> tuple[float, float]:
        """Eqs. (9)–(10): w_i = ψ̇_i^d + k_c(−x_i + u_i) from the neighbours' states that arrived."""
        task = self.formation
        cfg = self.cfg
        psi, psi_dot = slot_reference(
            self._frame(t_s), task.slots[self.uav_id], task.command.speed_mps, cfg.lookahead_m
        )
        own = (
            np.array([x + cfg.lookahead_m * math.cos(theta), y + cfg.lookahead_m * math.sin(theta)])
            - psi
        )
        errs = []
        for uid, (arrived, rep) in self.neighbours.items():
            if t_s - arrived > cfg.neighbour_fresh_s or uid not in task.slots:
                continue
            if rep.mode not in (FlightMode.FORMATION, FlightMode.AVOID):
                continue
            errs.append(self.slot_error(rep.t_s, uid, rep.x_m, rep.y_m, rep.theta_rad))
        has_ref = t_s - self._reference_seen_s <= cfg.reference_fresh_s
        e = consensus_correction(
            own, errs, has_ref, cfg.kc, cfg.consensus_gain_per_s, cfg.correction_max_mps
        )
        w = np.asarray(psi_dot) + e
        self.status = "formation"
        return lookahead_controls(w[0], w[1], theta, cfg.lookahead_m)

    def _check_threats(self, t_s: float, x: float, y: float, theta: float) -> None:
        """Switch to AVOID when the slot's path ahead, or this UAV's own course, meets a threat."""
        cfg = self.cfg
        obs = self.obstacles_at(t_s, uavs=False)
        taus = np.arange(0.0, cfg.avoid_horizon_s + 1e-9, 2.5)
        conflict = np.zeros(len(taus), dtype=bool)
        if len(obs):
            q = self._slot_track(t_s, taus)
            ox = obs[None, :, 0] + obs[None, :, 2] * taus[:, None]
            oy = obs[None, :, 1] + obs[None, :, 3] * taus[:, None]
            dist = np.hypot(q[:, None, 0] - ox, q[:, None, 1] - oy)
            slot_now, _ = self.slot_position(t_s)
            lag = float(np.hypot(slot_now[0] - x, slot_now[1] - y))  # the UAV may be off its slot
            conflict = (dist < obs[None, :, 4] + 30.0 + lag).any(axis=1)
        uav_conflict = self._uav_conflict(t_s, x, y, theta)
        if not conflict.any() and not uav_conflict:
            return
        if conflict.any():
            last = int(np.nonzero(conflict)[0][-1])
            if last == len(taus) - 1:  # conflict runs past the horizon: aim at its end anyway
                tau_goal = float(taus[-1])
            else:
                tau_goal = min(float(taus[last]) + 15.0, float(taus[-1]))
        else:
            tau_goal = 30.0
        t_goal = t_s + tau_goal
        if self.mode is FlightMode.AVOID and t_goal <= self._avoid_until_s + 1e-6:
            return
        goal, heading = self.slot_position(t_goal)
        self.follower.set_goal(goal[0], goal[1], heading, t_goal, None)
        self._avoid_until_s = t_goal
        self.mode = FlightMode.AVOID

    def _uav_conflict(self, t_s: float, x: float, y: float, theta: float) -> bool:
        """Closest approach to any tracked UAV within 20 s below the separation distance."""
        tr = self.obstacles_at(t_s)[self._track_is_uav]
        if not len(tr):
            return False
        v = self.cfg.limits.cruise_mps
        rel_p = tr[:, :2] - (x, y)
        rel_v = tr[:, 2:4] - (v * math.cos(theta), v * math.sin(theta))
        vv = np.einsum("ij,ij->i", rel_v, rel_v)
        t_cpa = np.clip(-np.einsum("ij,ij->i", rel_p, rel_v) / np.maximum(vv, 1e-9), 0.0, 20.0)
        cpa = rel_p + rel_v * t_cpa[:, None]
        return bool((np.hypot(cpa[:, 0], cpa[:, 1]) < self.cfg.uav_separation_m * 0.9).any())
