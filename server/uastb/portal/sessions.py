"""Training sessions: a mission flown in (scaled) real time, its life cycle, positions and picture.

A session owns one WireMission (its own world, its own data link: in-process bus or its own
managed Prosody, so sessions are isolated) and a task that paces the lockstep ticks against the
wall clock × ``time_scale``. The world runs on the simulation thread's loop (portal.simthread), so
the portal's loop only serves; after ticks the session publishes an immutable snapshot
(sim.snapshot) that the portal's threads read. Its state follows an explicit transition table;
an illegal change raises SessionError. Trainees take positions (vehicle or sensor operator of one
UAV, observer, planner) as their role permits. ``picture()`` is the GCS's picture of the latest
snapshot — what the data link delivered — tailored by role (portal.picture); instructors may
add ground truth.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import enum
import itertools
import logging
import math
import shutil
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

from uastb.domain.messages import GCS_ID, CommandAck
from uastb.geo import FastLocalMap
from uastb.portal import picture
from uastb.portal.control import SENSOR_SEAT, VEHICLE_SEAT, ControlDesk, slot_of_message
from uastb.portal.roles import Role, can_take
from uastb.portal.simthread import SimulationThread
from uastb.record.frames import truth_frame
from uastb.record.store import DatagramTap, Recorder, Recording, RecordingError
from uastb.runtime import WireMission
from uastb.scenario.schema import Scenario
from uastb.sim import checkpoint, injects
from uastb.sim.checkpoint import Checkpoint, CheckpointError
from uastb.sim.injects import Inject
from uastb.sim.snapshot import Snapshot
from uastb.sim.snapshot import take as take_snapshot
from uastb.sim.uav_agent import COMMAND_NUMBER
from uastb.stanag.adapters import entity_id

log = logging.getLogger(__name__)


ACK_NAMES = {0: "accepted", 1: "rejected", 2: "not_authorised", 3: "malformed"}


class SessionState(enum.StrEnum):
    CREATED = "created"
    RUNNING = "running"
    PAUSED = "paused"
    STOPPED = "stopped"
    FINISHED = "finished"
    ERROR = "error"  # a part it needs could not be brought back (its reason in ``error``)
    INTERRUPTED = "interrupted"  # the server went down under it (crash, Ctrl-C, SIGTERM)


_ENDS = frozenset({SessionState.STOPPED, SessionState.ERROR, SessionState.INTERRUPTED})
TRANSITIONS: dict[SessionState, frozenset[SessionState]] = {
    SessionState.CREATED: frozenset({SessionState.RUNNING, SessionState.STOPPED}),
    SessionState.RUNNING: frozenset({SessionState.PAUSED, SessionState.FINISHED}) | _ENDS,
    SessionState.PAUSED: frozenset({SessionState.RUNNING}) | _ENDS,
    SessionState.STOPPED: frozenset(),
    SessionState.FINISHED: frozenset(),
    SessionState.ERROR: frozenset({SessionState.STOPPED}),
    SessionState.INTERRUPTED: frozenset({SessionState.STOPPED}),
}
ENDED = frozenset({SessionState.FINISHED}) | _ENDS
"""States in which the world no longer runs."""
RESUMABLE = frozenset({SessionState.INTERRUPTED.value, SessionState.ERROR.value})
"""States from which a session goes on from its last checkpoint."""


_WIND_DOWN_S = 1.0
"""How long a stopping session's loop may take to reach the end of its tick."""


class SessionError(ValueError):
    """An illegal session operation (wrong state, unknown position, position taken …)."""


class Position(enum.StrEnum):
    VEHICLE_OPERATOR = "vehicle_operator"
    SENSOR_OPERATOR = "sensor_operator"
    OBSERVER = "observer"
    PLANNER = "planner"


PER_UAV = {Position.VEHICLE_OPERATOR, Position.SENSOR_OPERATOR}


@dataclass(frozen=True)
class SessionParams:
    """What an instructor (or a trainee, for a practice session) sets before launching."""

    scenario: str = "kabul"
    name: str = ""
    n_uavs: int | None = None
    cruise_mps: float | None = None
    sensor_radius_m: float | None = None
    time_scale: float = 1.0
    transport: str = "inproc"
    practice: bool = False
    # GCS / data-link settings
    telemetry_rate_hz: float | None = None  # state reports per second (UAV → GCS and neighbours)
    link_latency_s: float | None = None
    link_loss: float | None = None  # telemetry loss probability


def customise(scenario: Scenario, params: SessionParams) -> Scenario:
    """The scenario with the session's initial parameters applied (first n UAVs, speeds …)."""
    uavs = list(scenario.uavs)
    update: dict = {}
    if params.n_uavs is not None:
        if not 1 <= params.n_uavs <= len(uavs):
            raise SessionError(f"n_uavs must be 1…{len(uavs)} for scenario {scenario.name}")
        uavs = uavs[: params.n_uavs]
        keep = {u.id for u in uavs}
        n = len(uavs)
        if scenario.sensing is not None:
            sens = scenario.sensing
            update["sensing"] = sens.model_copy(
                update={
                    "matrices": tuple(tuple(row[:n] for row in m[:n]) for m in sens.matrices),
                    "leader_access": tuple(b[:n] for b in sens.leader_access),
                }
            )
        update["formations"] = tuple(
            f.model_copy(update={"slots": tuple(s for s in f.slots if s.uav_id in keep)})
            for f in scenario.formations
        )
    if params.cruise_mps is not None or params.sensor_radius_m is not None:
        new = []
        for u in uavs:
            changes: dict = {}
            if params.cruise_mps is not None:
                lim = u.limits.model_copy(update={"cruise_mps": params.cruise_mps})
                changes.update(limits=lim, speed_mps=params.cruise_mps)
            if params.sensor_radius_m is not None:
                changes["sensor_radius_m"] = params.sensor_radius_m
            new.append(u.model_copy(update=changes))
        uavs = new
    update["uavs"] = tuple(uavs)
    if params.telemetry_rate_hz is not None:
        update["sim"] = scenario.sim.model_copy(update={"state_rate_hz": params.telemetry_rate_hz})
    link = {
        k: v
        for k, v in (("latency_s", params.link_latency_s), ("loss", params.link_loss))
        if v is not None
    }
    if link:
        update["links"] = scenario.links.model_copy(update=link)
    data = scenario.model_dump(exclude_unset=True)
    for key, value in update.items():
        if isinstance(value, tuple):
            data[key] = [v.model_dump(exclude_unset=True) for v in value]
        else:
            data[key] = value.model_dump(exclude_unset=True)
    try:
        return Scenario.model_validate(data)  # re-checks sizes, references, limits
    except ValueError as exc:
        raise SessionError(f"parameters do not make a valid scenario: {exc}") from exc


@dataclass
class TrainingSession:
    """One training session: a paced mission plus who sits where."""

    id: int
    owner: str
    params: SessionParams
    scenario: Scenario
    state: SessionState = SessionState.CREATED
    time_scale: float = 1.0
    created_at: float = field(default_factory=time.time)
    positions: dict[str, str] = field(default_factory=dict)  # "vehicle_operator:3" → user
    handoff_requests: dict[str, list[str]] = field(default_factory=dict)  # seat → requesters
    mission: WireMission | None = None
    error: str | None = None
    on_change: object = None  # called with the session after every state change
    sim_thread: SimulationThread | None = None  # where the world runs (None: the caller's loop)
    snapshot: Snapshot | None = None  # the latest published instant (read from any thread)
    desk: ControlDesk | None = None  # operators' control stations (set in __post_init__)
    injects: list = field(default_factory=list)  # sim.injects.Inject records, in order
    publish_interval_s: float = 0.01  # wall time between snapshots (at most 100 per second)
    recording_path: Path | None = None  # where the session records (None: not recorded)
    frame_period_s: float = 0.5  # sim time between recorded frames
    _recorder: Recorder | None = None
    _notes: deque = field(default_factory=deque)  # events waiting for the recorder
    _sim_events_seen: int = 0
    _next_frame_t: float = 0.0
    _seq: int = 0
    _picture_cache: dict = field(default_factory=dict)
    _publish_watchers: list = field(default_factory=list)  # called after every new snapshot
    _map: object = None  # FastLocalMap of the scenario frame (the picture converts many points)
    _task: asyncio.Task | None = None
    _reconciler: asyncio.Future | None = None
    _running: asyncio.Event | None = None  # created on the simulation loop
    checkpoint_every_s: float = 10.0  # sim time between checkpoints in the recording [PROP]
    parent: dict | None = None  # a branch's origin: {"session": id, "t_s": sim time}
    _next_checkpoint_t: float = 0.0
    _restore: Checkpoint | None = None  # start from this checkpoint (resume or branch)
    _resumed_at: float | None = None  # sim time of the checkpoint it started from
    _origin: str = "resume"  # what starting from ``_restore`` is: "resume" or "branch"
    _last_checkpoint_t: float | None = None
    supervisor: object = None  # comms.supervisor.Supervisor of its data-link server (xmpp)
    link_run_dir: Path | None = None  # where its data-link Prosody lives (None: a temp dir)
    link_down_since_s: float | None = None  # sim time the data link went down (None: it is up)
    link_down_endpoints: tuple[str, ...] = ()  # the endpoints without a session then
    _loop: asyncio.AbstractEventLoop | None = None  # the loop the world runs on
    _ending: asyncio.Future | None = None  # the wind-down under way or done (_stop_here)

    def __post_init__(self) -> None:
        if self.desk is None:
            self.desk = ControlDesk.for_uavs(tuple(u.id for u in self.scenario.uavs))

    # -- life cycle ------------------------------------------------------------------------------
    def _require_flying(self) -> None:
        """SessionError, saying what to do, unless the world is running or paused."""
        if self.mission is not None and self.state in (SessionState.RUNNING, SessionState.PAUSED):
            return
        if self.state in ENDED:
            raise SessionError(
                f"session {self.id} is {self.state}: it has ended (its recording can be replayed);"
                " create a new session to fly again"
            )
        raise SessionError(f"session {self.id} is {self.state}; start it first")

    def _move(self, new: SessionState) -> None:
        if new not in TRANSITIONS[self.state]:
            raise SessionError(f"session {self.id} is {self.state}; cannot become {new}")
        self.state = new
        self._notify_watchers()  # the picture names the state: a new one is due
        self.note("state", None, state=new.value)
        if callable(self.on_change):
            self.on_change(self)

    # -- the recording (uastb.record): frames, datagrams, events on the sim-time axis ------------
    def note(self, kind: str, actor: str | None = None, **data) -> None:
        """Record an event at the current sim time (from any thread; written by the sim loop)."""
        t = self.snapshot.t_s if self.snapshot is not None else 0.0
        self._notes.append((t, time.time(), kind, actor, data))

    def _open_recording(self) -> None:
        if self.recording_path is None:
            return
        meta = {
            "session": self.id,
            "name": self.params.name or f"{self.scenario.name} #{self.id}",
            "owner": self.owner,
            "scenario": self.scenario.model_dump(mode="json", exclude_unset=True),
            "params": dataclasses.asdict(self.params),
            "frame_period_s": self.frame_period_s,
        }
        if self.parent is not None:
            meta["parent"] = self.parent
        self._recorder = Recorder(self.recording_path, meta)
        self._recording_opened()
        links = self.mission.links
        links.capture = DatagramTap(self._recorder, entity_id, links.capture)

    def _record(self, final: bool = False) -> None:
        """Frames at ``frame_period_s`` of sim time, new sim events and notes (sim loop)."""
        rec = self._recorder
        if rec is None or rec.closed:
            return
        sim = self.mission.sim
        if final or sim.t_s + 1e-9 >= self._next_frame_t:
            if self.snapshot is None or self.snapshot.t_s < sim.t_s:
                self._publish()
            rec.frame(sim.t_s, self.picture_json(Role.INSTRUCTOR), truth_frame(sim))
            self._next_frame_t = sim.t_s + self.frame_period_s
        self._maybe_checkpoint(final)
        new = sim.events[self._sim_events_seen :]
        self._sim_events_seen += len(new)
        wall = time.time()
        for t, text in new:
            rec.event(t, "sim", None, {"text": text}, wall)
        while self._notes:
            t, wall, kind, actor, data = self._notes.popleft()
            rec.event(t, kind, actor, data, wall)
        if final:
            rec.commit()
        else:
            rec.maybe_commit()

    def _close_recording(self) -> None:
        if self._recorder is not None and not self._recorder.closed:
            with contextlib.suppress(Exception):
                self._record(final=True)
            self._recorder.close()

    # -- checkpoints, resume and branch (uastb.sim.checkpoint) ----------------------------------
    def _new_mission(self) -> WireMission:
        """The session's mission: a new one, or the one its checkpoint holds (resume, branch)."""
        ckpt, self._restore = self._restore, None
        if ckpt is None:
            return WireMission(
                self.scenario,
                transport=self.params.transport,
                stations=self.desk.authorised(),
                **self._link_kw(),
            )
        self._sim_events_seen = len(ckpt.sim.events)  # recorded before (or in the parent's)
        self._resumed_at = ckpt.sim.t_s
        return WireMission(
            ckpt.sim.scenario, transport=self.params.transport, checkpoint=ckpt, **self._link_kw()
        )

    def _recording_opened(self) -> None:
        """Note in the recording where a resumed session or a branch goes on from."""
        t = self._resumed_at
        if t is None:
            return
        self._next_frame_t, self._last_checkpoint_t = t, t
        self._next_checkpoint_t = t + self.checkpoint_every_s
        if self._origin == "branch":
            self.note("branch", None, parent=self.parent)
        else:
            self._recorder.note_resume(t)
            self.note("resume", None, from_t_s=t)

    def _maybe_checkpoint(self, final: bool) -> None:
        """Store a checkpoint every ``checkpoint_every_s`` of sim time and when the session ends
        (never inside a tick: a tick cut short leaves the last periodic checkpoint)."""
        sim = self.mission.sim
        due = final or sim.t_s + 1e-9 >= self._next_checkpoint_t
        if self.mission.ticking or not due or sim.t_s == self._last_checkpoint_t:
            return
        self._next_checkpoint_t = sim.t_s + self.checkpoint_every_s
        try:
            blob = self.mission.checkpoint({"session": self.checkpoint_state()}, tracks=False)
        except Exception:  # a checkpoint that fails must not stop the session
            log.exception("session %s: no checkpoint at t = %.1f s", self.id, sim.t_s)
            return
        self._recorder.checkpoint(sim.t_s, checkpoint.FORMAT_VERSION, blob)
        self._last_checkpoint_t = sim.t_s

    def checkpoint_state(self) -> dict:
        """The session's own state for a checkpoint, as plain data (seats, handoff queue,
        operators' stations, injects, time scale, counters)."""
        return {
            "id": self.id,
            "owner": self.owner,
            "params": dataclasses.asdict(self.params),
            "state": self.state.value,
            "time_scale": self.time_scale,
            "positions": dict(self.positions),
            "handoff_requests": {k: list(v) for k, v in self.handoff_requests.items()},
            "stations": dict(self.desk.stations),
            "pool_size": self.desk.pool_size,
            "injects": [dataclasses.asdict(i) for i in self.injects],
            "parent": self.parent,
            "seq": self._seq,
        }

    def restore_state(self, state: dict) -> None:
        """Take back the session's own state from a checkpoint (before ``start``)."""
        self.time_scale = float(state["time_scale"])
        self.positions = dict(state["positions"])
        self.handoff_requests = {k: list(v) for k, v in state["handoff_requests"].items()}
        self.desk.stations = dict(state["stations"])
        self.desk.pool_size = int(state["pool_size"])
        self.injects = [Inject(**i) for i in state["injects"]]
        self._seq = int(state["seq"])

    # -- the data link: its supervised Prosody (comms.supervisor), up or down ------------------
    def _link_kw(self) -> dict:
        """WireMission's arguments for a supervised data-link server (xmpp sessions)."""
        if self.params.transport != "xmpp":
            return {}
        return {
            "run_dir": self.link_run_dir,
            "supervisor": self.supervisor,
            "on_server_event": self._on_link_server,
        }

    def _on_link_server(self, event) -> None:
        """The supervisor's news of the data-link Prosody (on the supervisor's thread)."""
        self.note("data_link_server", None, event=event.kind, detail=event.detail)
        if event.kind == "failed" and self._loop is not None:
            reason = f"the data-link server could not be restarted ({event.detail})"
            self._loop.call_soon_threadsafe(self._link_failed, reason)

    def _link_failed(self, reason: str) -> None:
        """Its data-link server is gone for good: the session ends in ``error`` (on the sim
        loop; the recording keeps a last checkpoint, from which it can be resumed)."""
        if self.state not in (SessionState.RUNNING, SessionState.PAUSED):
            return
        log.error("session %s: %s", self.id, reason)
        self.error = reason
        self._move(SessionState.ERROR)
        if self._ending is None:  # the wind-down (later _stop_here calls await it)
            self._ending = asyncio.ensure_future(self._wind_down_here())

    def _watch_link(self) -> None:
        """After a tick: note when the data link goes down (an endpoint lost its session) and
        when it is whole again."""
        down = self.mission.links.endpoints_down()
        t = self.mission.sim.t_s
        if down and self.link_down_since_s is None:
            self.link_down_since_s, self.link_down_endpoints = t, tuple(down)
            self.note("data_link", None, state="down", endpoints=down)
            self._publish()
        elif not down and self.link_down_since_s is not None:
            self.note("data_link", None, state="up", down_s=round(t - self.link_down_since_s, 2))
            self.link_down_since_s, self.link_down_endpoints = None, ()
            self._publish()

    def link_down_reason(self) -> str | None:
        """'data link down since mm:ss' (sim time) while it is down, else None."""
        t = self.link_down_since_s
        if t is None:
            return None
        return f"data link down since {int(t // 60):02d}:{int(t % 60):02d}"

    async def _on_sim(self, coro):
        """Run ``coro`` where the world lives: the simulation thread's loop, if there is one."""
        if self.sim_thread is None:
            return await coro
        return await self.sim_thread.run(coro)

    async def start(self) -> None:
        self._move(SessionState.RUNNING)
        try:
            await self._on_sim(self._start_here())
        except Exception as exc:
            self.state, self.error = SessionState.STOPPED, f"could not start: {exc}"
            if callable(self.on_change):
                self.on_change(self)
            raise SessionError(self.error) from exc

    async def _start_here(self) -> None:
        self._loop = asyncio.get_running_loop()
        self.mission = self._new_mission()
        await self.mission.__aenter__()
        self._map = FastLocalMap(self.mission.sim.frame)
        self._publish()
        self._open_recording()
        self._record()
        self._running = asyncio.Event()
        self._running.set()
        self._task = asyncio.create_task(self._run(), name=f"session-{self.id}")

    async def pause(self) -> None:
        """Hold sim time; returns once the world has stopped (its snapshot is the paused one)."""
        self._move(SessionState.PAUSED)
        await self._on_sim(self._set_running(False))

    async def resume(self) -> None:
        self._move(SessionState.RUNNING)
        await self._on_sim(self._set_running(True))

    async def _set_running(self, running: bool) -> None:
        if self._running is None:
            return
        if running:
            self._running.set()
        else:
            self._running.clear()
            self._publish()

    def set_time_scale(self, scale: float) -> None:
        if not 0.1 <= scale <= 1000.0 or not math.isfinite(scale):
            raise SessionError("time scale must be within 0.1…1000")
        if self.state in ENDED:
            raise SessionError(f"session {self.id} is {self.state}")
        self.time_scale = float(scale)
        self.note("time_scale", None, time_scale=self.time_scale)

    async def stop(self) -> None:
        """End the session for good (an interrupted or errored one too: no resume then)."""
        if self.state not in (SessionState.STOPPED, SessionState.FINISHED):
            self._move(SessionState.STOPPED)
        await self.wind_down()

    async def wind_down(self) -> None:
        """Stop the world and close the recording and the data link, leaving the state as it
        is; returns once that is done (also when it was already under way)."""
        if self.mission is None and self._task is None:
            return
        await self._on_sim(self._stop_here())

    async def interrupt(self) -> None:
        """The server goes down under the session (Ctrl-C, SIGTERM): a flying one stores a last
        checkpoint and becomes interrupted (it can be resumed after a restart); one in error
        stays so (resumable too); others stop."""
        if self.state is SessionState.ERROR:
            return await self.wind_down()
        if self.state not in (SessionState.RUNNING, SessionState.PAUSED):
            return await self.stop()
        self._move(SessionState.INTERRUPTED)
        await self._on_sim(self._stop_here())
        if callable(self.on_change):  # its record: the sim time of the last checkpoint
            self.on_change(self)

    async def _stop_here(self) -> None:
        """Wind the session down once (on the sim loop): a second call awaits the first."""
        if self._ending is None:
            self._ending = asyncio.ensure_future(self._wind_down_here())
        await asyncio.shield(self._ending)

    async def _wind_down_here(self) -> None:
        if self._running is not None:
            self._running.set()  # let a paused loop notice
        if self._task is not None:
            # the state has ended: the loop returns between two ticks (so the last checkpoint
            # is taken there); only a loop stuck in a tick is cancelled
            await asyncio.wait({self._task}, timeout=_WIND_DOWN_S)
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task
        self._close_recording()
        if self.mission is not None:
            with contextlib.suppress(Exception):
                await self.mission.__aexit__(None, None, None)
        if self.link_run_dir is not None:  # its data-link server's folder: not needed again
            shutil.rmtree(self.link_run_dir, ignore_errors=True)

    async def _run(self) -> None:
        """Pace lockstep ticks: sim time advances at wall time × time_scale (simulation loop)."""
        mission = self.mission
        sim = mission.sim
        try:
            anchor_wall, anchor_sim = time.monotonic(), sim.t_s
            scale = self.time_scale
            published = reconciled = time.monotonic()
            while not sim.gcs.done and sim.t_s < self.scenario.sim.duration_s:
                if not self._running.is_set():
                    self._publish()
                    await self._running.wait()
                    anchor_wall, anchor_sim = time.monotonic(), sim.t_s
                if self.state in ENDED:  # stopped or interrupted (also if a cancel was lost)
                    return
                if scale != self.time_scale:
                    scale = self.time_scale
                    anchor_wall, anchor_sim = time.monotonic(), sim.t_s
                await mission.tick()
                self._watch_link()
                now = time.monotonic()
                if now - reconciled >= 1.0:  # seats whose control has not followed yet
                    reconciled = now
                    self._reconcile_soon()
                if now - published >= self.publish_interval_s:
                    self._publish()
                    published = now
                self._record()
                ahead = (sim.t_s - anchor_sim) / scale - (now - anchor_wall)
                if ahead > 0:
                    await asyncio.sleep(ahead)
                else:
                    await asyncio.sleep(0)
            self._publish()
            self._move(SessionState.FINISHED)
            self._close_recording()
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # a crashed world must not take the server down
            log.exception("session %s failed", self.id)
            self.error = f"{type(exc).__name__}: {exc}"
            self.state = SessionState.STOPPED
            self.note("state", None, state="stopped", error=self.error)
            self._close_recording()
            if callable(self.on_change):
                self.on_change(self)

    # -- control of the UAVs follows the seats (STANAG #1/#21 over the data link) ---------------
    def _reconcile_soon(self) -> None:
        sim = self.mission.sim
        if self.desk.pending(sim, self.positions) and (
            self._reconciler is None or self._reconciler.done()
        ):
            self._reconciler = asyncio.ensure_future(
                self.desk.reconcile(sim, dict(self.positions), timeout_s=5.0)
            )

    async def sync_control(self, timeout_s: float = 4.0) -> list[dict]:
        """Move control where the seats say (the seat's operator, else the GCS); per moved slot
        the outcome: "granted", the reason it failed, or "pending" while the world is not
        running (it follows when the session runs)."""
        if self.mission is None or self.state is not SessionState.RUNNING:
            want = self.desk.desired(self.positions)
            return [
                {"uav": u, "station": st, "holder": self._name(w), "result": "pending"}
                for (u, st), w in want.items()
                if w != GCS_ID
            ]
        return await self._on_sim(self._sync_here(timeout_s))

    async def _sync_here(self, timeout_s: float) -> list[dict]:
        sim = self.mission.sim
        want = self.desk.desired(self.positions)
        results = await self.desk.reconcile(sim, dict(self.positions), timeout_s)
        self._publish()
        if results:
            self.note(
                "control",
                None,
                moves=[
                    {"uav": u, "station": st, "holder": self._name(want[(u, st)]), "result": r}
                    for (u, st), r in results.items()
                ],
            )
        return [
            {"uav": u, "station": st, "holder": self._name(want[(u, st)]), "result": r}
            for (u, st), r in results.items()
        ]

    def _name(self, station_id: int | None) -> str | None:
        return None if station_id is None else self.desk.names().get(station_id, str(station_id))

    # -- positions ------------------------------------------------------------------------------
    def join(self, user: str, role: Role, position: str, uav_id: int | None = None) -> str:
        try:
            pos = Position(position)
        except ValueError:
            raise SessionError(f"unknown position {position!r}") from None
        if not can_take(role, pos.value):
            raise PermissionError(f"a {role} may not take the {pos} position")
        if pos in PER_UAV:
            ids = {u.id for u in self.scenario.uavs}
            if uav_id not in ids:
                raise SessionError(f"{pos} needs a UAV of this session: one of {sorted(ids)}")
            key = f"{pos}:{uav_id}"
            holder = self.positions.get(key)
            if holder not in (None, user):
                raise SessionError(f"{key} is taken by {holder}")
        else:
            key = f"{pos}:{user}"
        for k in [k for k, v in self.positions.items() if v == user]:
            del self.positions[k]  # one position per trainee
        self.positions[key] = user
        self._drop_requests(user)  # seated now: a later grant elsewhere would empty this seat
        self.note("join", user, position=key)
        return key

    def _drop_requests(self, user: str) -> None:
        """Withdraw ``user``'s pending handoff requests (they hold a seat now, or none at all)."""
        for queue in self.handoff_requests.values():
            while user in queue:
                queue.remove(user)

    def remove_user(self, user: str, keep=lambda position: False) -> list[str]:
        """An account was disabled, deleted or given another role: it leaves every seat for
        which ``keep(position)`` is false, and its handoff requests are withdrawn; the seats it
        left (call ``sync_control`` to hand their UAVs back to the GCS)."""
        left = [k for k, v in self.positions.items() if v == user and not keep(k.split(":")[0])]
        for k in left:
            del self.positions[k]
        self._drop_requests(user)
        if left:
            self.note("leave", user, positions=left, reason="account changed")
        return left

    def assign(
        self, user: str, role: Role, position: str, uav_id: int | None = None, by: str | None = None
    ) -> dict:
        """An instructor puts ``user`` in a seat; whoever sat there loses it (and the UAV)."""
        previous = None
        if position in {p.value for p in PER_UAV}:
            previous = self.positions.get(f"{position}:{uav_id}")
            if previous not in (None, user):
                self.positions.pop(f"{position}:{uav_id}")
        try:
            key = self.join(user, role, position, uav_id)
        except (SessionError, PermissionError):
            if previous not in (None, user):
                self.positions[f"{position}:{uav_id}"] = previous  # refused: nothing changes
            raise
        previous = previous if previous != user else None
        self.note("assign", by, user=user, position=key, previous=previous)
        return {"position": key, "previous": previous}

    def leave(self, user: str) -> None:
        left = [k for k, v in self.positions.items() if v == user]
        for k in left:
            del self.positions[k]
        if left:
            self.note("leave", user, positions=left)

    def holds(self, user: str, position: Position, uav_id: int) -> bool:
        return self.positions.get(f"{position}:{uav_id}") == user

    def holder(self, position: Position, uav_id: int) -> str | None:
        return self.positions.get(f"{position}:{uav_id}")

    # -- handoff of a UAV between operators ------------------------------------------------------
    def request_handoff(
        self, user: str, role: Role, uav_id: int, position: Position = Position.VEHICLE_OPERATOR
    ) -> dict:
        """Ask for a UAV; granted at once if nobody holds it, else queued for the holder."""
        if not can_take(role, position.value):
            raise PermissionError(f"a {role} may not take the {position} position")
        holder = self.holder(position, uav_id)
        seat = f"{position}:{uav_id}"
        if holder in (None, user):
            self.note("handoff_request", user, seat=seat, granted=True)
            return {"granted": True, "position": self.join(user, role, position, uav_id)}
        queue = self.handoff_requests.setdefault(seat, [])
        if user not in queue:
            queue.append(user)
        self.note("handoff_request", user, seat=seat, granted=False, holder=holder)
        return {"granted": False, "pending": list(queue), "holder": holder}

    def grant_handoff(
        self,
        granter: str,
        may_override: bool,
        uav_id: int,
        to: str,
        role_of_to: Role,
        position: Position = Position.VEHICLE_OPERATOR,
    ) -> dict:
        """The holder (or an instructor) hands the UAV to a requester; the holder loses it."""
        holder = self.holder(position, uav_id)
        if holder != granter and not may_override:
            raise PermissionError(
                f"only the holder ({holder}) or an instructor may hand over UAV {uav_id}"
            )
        queue = self.handoff_requests.get(f"{position}:{uav_id}", [])
        if to not in queue:
            raise SessionError(f"{to} has not requested {position} of UAV {uav_id}")
        queue.remove(to)
        if holder is not None:
            self.positions.pop(f"{position}:{uav_id}", None)
        key = self.join(to, role_of_to, position, uav_id)
        self.note("handoff_grant", granter, seat=key, to=to, previous=holder)
        return {"granted": True, "position": key, "previous": holder, "pending": list(queue)}

    def revoke(
        self,
        by: str,
        may_override: bool,
        uav_id: int,
        position: Position = Position.VEHICLE_OPERATOR,
    ) -> dict:
        """Empty a seat: its holder releases it, or an instructor takes it from them; control of
        the UAV station goes back to the GCS (``sync_control``)."""
        holder = self.holder(position, uav_id)
        if holder is None:
            raise SessionError(f"nobody holds {position} of UAV {uav_id}")
        if holder != by and not may_override:
            raise PermissionError(f"only the holder ({holder}) or an instructor may release it")
        self.positions.pop(f"{position}:{uav_id}", None)
        queue = self.handoff_requests.get(f"{position}:{uav_id}", [])
        self.note("handoff_release", by, seat=f"{position}:{uav_id}", previous=holder)
        return {"granted": False, "previous": holder, "pending": list(queue)}

    def deny_handoff(
        self,
        granter: str,
        may_override: bool,
        uav_id: int,
        to: str,
        position: Position = Position.VEHICLE_OPERATOR,
    ) -> dict:
        holder = self.holder(position, uav_id)
        if holder != granter and not may_override:
            raise PermissionError(f"only the holder ({holder}) or an instructor may deny")
        queue = self.handoff_requests.get(f"{position}:{uav_id}", [])
        if to in queue:
            queue.remove(to)
        self.note("handoff_deny", granter, seat=f"{position}:{uav_id}", to=to)
        return {"granted": False, "denied": to, "pending": list(queue)}

    # -- commands to the UAVs (through the GCS, as STANAG messages) ------------------------------
    async def command(
        self, uav_ids: list[int], make, timeout_s: float = 3.0, user: str | None = None
    ) -> list[dict]:
        """Send a command built by ``make(t_s)`` to each UAV and await its #17000.

        It goes out from the station of ``user`` when they hold the seat of that UAV the command
        needs (vehicle or sensor operator), else from the GCS (instructors, mission commanders).
        A UAV whose control is held by another station is not sent to: its answer is "refused"
        with the holder's name (an instructor takes a UAV back by emptying the seat)."""
        self._require_flying()
        known = set(self.mission.sim.uav_ids)
        if not set(uav_ids) <= known:
            raise SessionError(f"no UAV {sorted(set(uav_ids) - known)} in session {self.id}")
        return await self._on_sim(self._command_here(uav_ids, make, timeout_s, user))

    def _source(self, user: str | None, uid: int, station: int) -> int:
        seat = VEHICLE_SEAT if station == 0 else SENSOR_SEAT
        if user is not None and self.positions.get(f"{seat}:{uid}") == user:
            return self.desk.station_of(user)
        return GCS_ID

    async def _command_here(
        self, uav_ids: list[int], make, timeout_s: float, user: str | None
    ) -> list[dict]:
        sim = self.mission.sim
        t = sim.t_s
        msg = make(t)
        number = COMMAND_NUMBER[type(msg)]
        station = slot_of_message(number)
        answers: dict[int, dict] = {}
        sent: dict[int, int] = {}  # UAV → source station
        for uid in uav_ids:
            source = self._source(user, uid, station)
            holder = sim.controllers.get((uid, station))
            if holder is not None and holder != source:
                what = "vehicle" if station == 0 else "payload"
                answers[uid] = {
                    "result": "refused",
                    "reason": f"UAV {uid}'s {what} is held by {self._name(holder)}",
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
                ack = self._ack_for(sim, source, uid, number, t, gcs_start, inbox_start)
                if ack is not None:
                    answers[uid] = {"result": ACK_NAMES.get(ack.result, str(ack.result))}
                    answered_wall[uid] = time.monotonic()
        self._publish()
        for uid in sent:
            if uid not in answers:
                answers[uid] = self._unanswered(uid, timeout_s)
        self.note(
            "command",
            user,
            message=number,
            type=type(msg).__name__,
            fields=_fields(msg),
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
            | ({"station": self._name(sent[uid])} if uid in sent else {})
            for uid in uav_ids
        ]

    def _unanswered(self, uid: int, timeout_s: float) -> dict:
        """The outcome of a command the UAV has not acknowledged in time."""
        if self.state is SessionState.PAUSED:
            return {"result": "pending", "reason": "session paused: the UAV answers on resume"}
        down = self.link_down_reason()
        if down is not None:
            return {"result": "no_answer", "reason": down}
        return {
            "result": "no_answer",
            "reason": f"UAV {uid} did not answer in {timeout_s:g} s (link or UAV lost?)",
        }

    @staticmethod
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

    # -- instructor injects (ground truth changes; the GCS learns of them as in flight) -----------
    async def inject(self, kind: str, actor: str | None = None, **args) -> Inject:
        """Apply one inject (sim.injects) to the running world; the record is kept."""
        self._require_flying()
        rec = await self._on_sim(self._inject_here(kind, args))
        self.note("inject", actor, inject=kind, args=args, id=rec.id, detail=rec.detail)
        return rec

    async def _inject_here(self, kind: str, args: dict) -> Inject:
        sim = self.mission.sim
        try:
            if kind == "obstacle":
                x, y = sim.frame.to_local(args["lon_deg"], args["lat_deg"])
                rec = injects.add_obstacle(
                    sim,
                    float(x),
                    float(y),
                    args["radius_m"],
                    args.get("velocity_east_mps", 0.0),
                    args.get("velocity_north_mps", 0.0),
                )
            elif kind == "target":
                x, y = sim.frame.to_local(args["lon_deg"], args["lat_deg"])
                rec = injects.add_target(sim, float(x), float(y))
            elif kind in ("link_down", "link_up"):
                a, b = args["uavs"]
                rec = injects.set_link(sim, a, b, up=kind == "link_up")
            elif kind == "uav_lost":
                rec = injects.lose_uav(sim, args["uav"])
            elif kind == "wind":
                rec = injects.set_wind(sim, args["east_mps"], args["north_mps"])
            else:
                raise SessionError(f"unknown inject {kind!r}")
        except injects.InjectError as exc:
            raise SessionError(str(exc)) from None
        self.injects.append(rec)
        self._publish()
        return rec

    # -- the picture ------------------------------------------------------------------------------
    def summary(self) -> dict:
        snap = self.snapshot
        return {
            "id": self.id,
            "name": self.params.name or f"{self.scenario.name} #{self.id}",
            "scenario": self.scenario.name,
            "owner": self.owner,
            "state": self.state.value,
            "practice": self.params.practice,
            "time_scale": self.time_scale,
            "transport": self.params.transport,
            "sim_time_s": round(snap.t_s, 2) if snap is not None else 0.0,
            "uavs": [u.id for u in self.scenario.uavs],
            "positions": dict(self.positions),
            "handoff_requests": {k: list(v) for k, v in self.handoff_requests.items() if v},
            "error": self.error,
            "data_link": {
                "up": self.link_down_since_s is None,
                "down_since_s": self.link_down_since_s,
                "endpoints_down": list(self.link_down_endpoints),
                "reason": self.link_down_reason(),
            },
        }

    def _publish(self) -> None:
        """Take a snapshot of the world for readers on other threads (on the simulation loop)."""
        self._seq += 1
        sim = self.mission.sim
        self.snapshot = take_snapshot(sim, self._seq, sim.controllers)
        self._notify_watchers()

    def _notify_watchers(self) -> None:
        for notify in tuple(self._publish_watchers):
            try:
                notify()
            except Exception:  # a watcher whose loop has gone: forget it
                log.exception("session %s: publish watcher failed; dropped", self.id)
                self.unwatch_publish(notify)

    def watch_publish(self, notify) -> None:
        """Call ``notify()`` after every new snapshot — on the simulation thread, so it must be
        thread-safe and quick (e.g. ``loop.call_soon_threadsafe(event.set)``)."""
        self._publish_watchers.append(notify)

    def unwatch_publish(self, notify) -> None:
        """Stop calling ``notify`` (idempotent)."""
        with contextlib.suppress(ValueError):
            self._publish_watchers.remove(notify)

    def picture(self, role: Role) -> dict:
        """The GCS picture (what arrived over the data link) of the latest snapshot, for a role."""
        if self._map is None and self.mission is not None:
            self._map = FastLocalMap(self.mission.sim.frame)
        return picture.build(
            self.snapshot,
            self.scenario,
            self._map,
            self.summary(),
            picture.View.of(role),
            self.desk.names(),
        )

    def picture_json(self, role: Role) -> str:
        """``picture(role)`` serialised; built once per snapshot and view, shared by clients."""
        snap = self.snapshot
        view = picture.View.of(role)
        key = (snap.seq if snap is not None else -1, self.state.value, view)
        cached = self._picture_cache.get(key)
        if cached is None:
            cached = picture.to_json(self.picture(role))
            cache = {k: v for k, v in self._picture_cache.items() if k[:2] == key[:2]}
            cache[key] = cached  # only the latest snapshot is kept, one entry per view
            self._picture_cache = cache
        return cached


def _fields(msg) -> dict:
    """A command message's fields for the record (tuples as lists, no time stamp)."""
    return {k: v for k, v in dataclasses.asdict(msg).items() if k != "t_s"}


class SessionManager:
    """All sessions of one server; each is isolated (own world, own data link)."""

    def __init__(
        self,
        scenarios_dir: Path,
        records=None,
        threaded: bool = True,
        recordings_dir: Path | None = None,
        supervisor=None,
        link_dir: Path | None = None,
    ) -> None:
        """``records`` (portal.records.SessionRecords) keeps sessions' records across restarts;
        ``threaded``: worlds run on the simulation thread's loop, not the caller's;
        ``recordings_dir``: every session records there (``session-ID.sqlite3``);
        ``supervisor`` (comms.supervisor) watches the sessions' data-link servers, which live
        in ``link_dir``/session-ID-xmpp (a temp dir when None)."""
        self.supervisor = supervisor
        self.link_dir = Path(link_dir) if link_dir is not None else None
        self._resuming: set[int] = set()  # sessions whose resume is under way
        self.scenarios_dir = Path(scenarios_dir)
        self.recordings_dir = Path(recordings_dir) if recordings_dir is not None else None
        self.sim_thread = SimulationThread() if threaded else None
        self.sessions: dict[int, TrainingSession] = {}
        self.records = records
        first = 1
        if records is not None:
            records.mark_interrupted(self.last_checkpoint_t)
            first = max((r["id"] for r in records.all()), default=0) + 1
        self._ids = itertools.count(first)

    def record(self, sess: TrainingSession) -> None:
        if self.records is not None:
            self.records.save(sess.summary(), dataclasses.asdict(sess.params))

    def supervise(self, sess: TrainingSession) -> None:
        """Give ``sess`` its data-link supervision: the supervisor and its server's folder."""
        sess.supervisor = self.supervisor
        if self.link_dir is not None:
            sess.link_run_dir = self.link_dir / f"session-{sess.id}-xmpp"

    def recording_path(self, session_id: int) -> Path | None:
        """Where session ``session_id`` records (also for sessions of before a restart)."""
        if self.recordings_dir is None:
            return None
        return self.recordings_dir / f"session-{session_id}.sqlite3"

    def history(self) -> list[dict]:
        """Records of every session this portal ran, including before a restart."""
        return self.records.all() if self.records is not None else []

    def scenario_names(self) -> list[str]:
        return sorted(p.stem for p in self.scenarios_dir.glob("*.xml"))

    def create(self, owner: str, params: SessionParams) -> TrainingSession:
        from uastb.scenario.loader import ScenarioError, load_scenario

        if params.scenario not in self.scenario_names():
            raise SessionError(f"no scenario {params.scenario!r}; have {self.scenario_names()}")
        if params.transport not in ("inproc", "xmpp"):
            raise SessionError("transport must be inproc or xmpp")
        try:
            base = load_scenario(self.scenarios_dir / f"{params.scenario}.xml")
        except ScenarioError as exc:
            raise SessionError(str(exc)) from exc
        sess = TrainingSession(next(self._ids), owner, params, customise(base, params))
        sess.set_time_scale(params.time_scale)
        sess.on_change = self.record
        sess.sim_thread = self.sim_thread
        self.supervise(sess)
        if self.recordings_dir is not None:
            sess.recording_path = self.recording_path(sess.id)
        self.sessions[sess.id] = sess
        self.record(sess)
        return sess

    def get(self, session_id: int) -> TrainingSession:
        try:
            return self.sessions[session_id]
        except KeyError:
            raise SessionError(f"no session {session_id}") from None

    # -- resume and branch from the checkpoints of a recording ----------------------------------
    def last_checkpoint_t(self, session_id: int) -> float | None:
        """Sim time of the last checkpoint in session ``session_id``'s recording (None: none)."""
        path = self.recording_path(session_id)
        if path is None or not path.is_file():
            return None
        try:
            with Recording(path) as rec:
                got = rec.checkpoints()
        except RecordingError:
            return None
        return got[-1]["t_s"] if got else None

    def _checkpoint_of(self, session_id: int, t_s: float = math.inf) -> Checkpoint:
        """The checkpoint at or before ``t_s`` in session ``session_id``'s recording, restored;
        SessionError (saying why) when there is none or it cannot be read."""
        path = self.recording_path(session_id)
        if path is None or not path.is_file():
            raise SessionError(f"session {session_id} has no recording to go on from")
        try:
            with Recording(path) as rec:
                got = rec.checkpoint_at(t_s)
        except RecordingError as exc:
            raise SessionError(str(exc)) from None
        if got is None:
            raise SessionError(
                f"session {session_id}'s recording holds no checkpoint at or before t = {t_s:g} s"
            )
        try:
            return checkpoint.loads(got[1])
        except CheckpointError as exc:
            raise SessionError(
                f"session {session_id}'s checkpoint at {got[0]:.1f} s: {exc}"
            ) from None

    def _from_checkpoint(
        self, session_id: int, owner: str, ckpt: Checkpoint, origin: str
    ) -> TrainingSession:
        state = ckpt.extra.get("session")
        if not isinstance(state, dict):
            raise SessionError("the checkpoint holds no session state")
        params = SessionParams(**state["params"])
        sess = TrainingSession(session_id, owner, params, ckpt.sim.scenario)
        sess.restore_state(state)
        sess.parent = state.get("parent")
        sess._restore, sess._origin = ckpt, origin
        sess.on_change = self.record
        sess.sim_thread = self.sim_thread
        self.supervise(sess)
        sess.recording_path = self.recording_path(session_id)
        return sess

    async def resume_interrupted(self, session_id: int) -> TrainingSession:
        """Resume an interrupted session — or one in error (its data-link server could not be
        brought back) — from its last checkpoint: the same id, its seats, its recording
        appended to (the resume noted in it); it runs on from there."""
        rec = self.records.get(session_id) if self.records is not None else None
        live = self.sessions.get(session_id)
        state = live.state.value if live is not None else (rec or {}).get("state")
        if state not in RESUMABLE:
            raise SessionError(
                f"session {session_id} is {state or 'unknown'}, not interrupted or in error"
            )
        if session_id in self._resuming:  # (a second click while the first one works)
            raise SessionError(f"session {session_id} is being resumed already")
        self._resuming.add(session_id)
        try:
            if live is not None:
                await live.wind_down()  # its last checkpoint written, its data link gone
            ckpt = await asyncio.to_thread(self._checkpoint_of, session_id)
            owner = live.owner if live is not None else rec["owner"]
            sess = self._from_checkpoint(session_id, owner, ckpt, "resume")
            self.sessions[session_id] = sess
            try:
                await sess.start()
            except SessionError:  # it stays interrupted: it may be resumed again
                sess.state = SessionState.INTERRUPTED
                self.record(sess)
                raise
            return sess
        finally:
            self._resuming.discard(session_id)

    async def branch(self, session_id: int, t_s: float, owner: str) -> TrainingSession:
        """A new live session from session ``session_id``'s checkpoint at or before ``t_s``
        (take over from there): the seats as they were, its recording naming its parent."""
        ckpt = await asyncio.to_thread(self._checkpoint_of, session_id, t_s)
        sess = self._from_checkpoint(next(self._ids), owner, ckpt, "branch")
        t = ckpt.sim.t_s
        sess.parent = {"session": session_id, "t_s": t}
        base = sess.params.name or f"{sess.scenario.name} #{session_id}"
        sess.params = dataclasses.replace(
            sess.params, name=f"{base} — branch at {int(t // 60):02d}:{int(t % 60):02d}"[:80]
        )
        self.sessions[sess.id] = sess
        self.record(sess)
        await sess.start()
        return sess

    async def shutdown(self) -> None:
        """The server stops: flying sessions become interrupted (a last checkpoint each, to be
        resumed after a restart), the others stop."""
        await asyncio.gather(
            *(s.interrupt() for s in self.sessions.values()), return_exceptions=True
        )
        if self.sim_thread is not None:
            self.sim_thread.stop()
