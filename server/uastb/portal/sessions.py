"""Training sessions: a mission flown in (scaled) real time, its life cycle, positions and picture.

A session owns one WireMission (its own world, its own data link: in-process bus or its own
managed Prosody, so sessions are isolated) and a task that paces the lockstep ticks against the
wall clock × ``time_scale``. The world runs on the simulation thread's loop (portal.simthread), so
the portal's loop only serves; after ticks the session publishes an immutable snapshot
(views.snapshot) that the portal's threads read. Its state follows an explicit transition table;
an illegal change raises SessionError. Trainees take positions (vehicle or sensor operator of one
UAV, observer, planner) as their role permits. ``picture()`` is the GCS's picture of the latest
snapshot — what the data link delivered — tailored to the viewer (views.picture, views.flags);
instructors may add ground truth.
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
from dataclasses import dataclass, field
from pathlib import Path

from uastb.domain.messages import GCS_ID
from uastb.domain.seat import PER_UAV, Position
from uastb.geo import FastLocalMap
from uastb.portal.command_desk import CommandDesk
from uastb.portal.control import ControlDesk
from uastb.portal.publication import Publication
from uastb.portal.seats import SeatBoard, SessionError
from uastb.portal.session_alerts import SessionAlerts
from uastb.portal.session_recorder import SessionRecorder
from uastb.portal.simthread import SimulationThread
from uastb.record.events import EventKind
from uastb.record.store import Recording, RecordingError
from uastb.runtime import WireMission
from uastb.scenario.customise import Customisation, CustomisationError
from uastb.scenario.customise import customise as scenario_customise
from uastb.scenario.schema import Scenario
from uastb.sim import checkpoint, injects
from uastb.sim.checkpoint import Checkpoint, CheckpointError
from uastb.sim.injects import Inject
from uastb.views import picture
from uastb.views.alerts import facts_of
from uastb.views.flags import ViewFlags
from uastb.views.snapshot import Snapshot

__all__ = [
    "ENDED",
    "PER_UAV",
    "RESUMABLE",
    "Position",
    "SessionError",
    "SessionManager",
    "SessionParams",
    "SessionState",
    "TrainingSession",
    "customise",
]

log = logging.getLogger(__name__)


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

    def customisation(self) -> Customisation:
        """The scenario changes these parameters make (scenario.customise)."""
        return Customisation(
            n_uavs=self.n_uavs,
            cruise_mps=self.cruise_mps,
            sensor_radius_m=self.sensor_radius_m,
            telemetry_rate_hz=self.telemetry_rate_hz,
            link_latency_s=self.link_latency_s,
            link_loss=self.link_loss,
        )


def customise(scenario: Scenario, params: SessionParams) -> Scenario:
    """The scenario with the session's parameters applied; SessionError when invalid."""
    try:
        return scenario_customise(scenario, params.customisation())
    except CustomisationError as exc:
        raise SessionError(str(exc)) from exc.__cause__


@dataclass
class TrainingSession:
    """One training session: its life cycle and the pacing of its world, with parts that each
    do one job — the seats and handoff queue (portal.seats), the command desk with its ack
    correlation (portal.command_desk), the recording (portal.session_recorder) and the
    publication of snapshots and pictures (portal.publication)."""

    id: int
    owner: str
    params: SessionParams
    scenario: Scenario
    state: SessionState = SessionState.CREATED
    time_scale: float = 1.0
    created_at: float = field(default_factory=time.time)
    mission: WireMission | None = None
    error: str | None = None
    on_change: object = None  # called with the session after every state change
    sim_thread: SimulationThread | None = None  # where the world runs (None: the caller's loop)
    desk: ControlDesk | None = None  # operators' control stations (set in __post_init__)
    injects: list = field(default_factory=list)  # sim.injects.Inject records, in order
    publish_interval_s: float = 0.01  # wall time between snapshots (at most 100 per second)
    frame_period_s: float = 0.5  # sim time between recorded frames
    checkpoint_every_s: float = 10.0  # sim time between checkpoints in the recording [PROP]
    parent: dict | None = None  # a branch's origin: {"session": id, "t_s": sim time}
    refusals_noted: dict[str, int] = field(default_factory=dict)  # user → refused attempts
    supervisor: object = None  # comms.supervisor.Supervisor of its data-link server (xmpp)
    link_run_dir: Path | None = None  # where its data-link Prosody lives (None: a temp dir)
    link_down_since_s: float | None = None  # sim time the data link went down (None: it is up)
    link_down_endpoints: tuple[str, ...] = ()  # the endpoints without a session then
    seats: SeatBoard = field(init=False)
    commands: CommandDesk = field(init=False)
    recorder: SessionRecorder = field(init=False)
    publication: Publication = field(init=False)
    alerts: SessionAlerts = field(init=False)
    _map: object = None  # FastLocalMap of the scenario frame (the picture converts many points)
    _task: asyncio.Task | None = None
    _reconciler: asyncio.Future | None = None
    _running: asyncio.Event | None = None  # created on the simulation loop
    _restore: Checkpoint | None = None  # start from this checkpoint (resume or branch)
    _resumed_at: float | None = None  # sim time of the checkpoint it started from
    _origin: str = "resume"  # what starting from ``_restore`` is: "resume" or "branch"
    _loop: asyncio.AbstractEventLoop | None = None  # the loop the world runs on
    _ending: asyncio.Future | None = None  # the wind-down under way or done (_stop_here)
    _stack: contextlib.AsyncExitStack | None = None  # what _start_here entered (the mission)

    def __post_init__(self) -> None:
        if self.desk is None:
            self.desk = ControlDesk.for_uavs(tuple(u.id for u in self.scenario.uavs))
        self.seats = SeatBoard((u.id for u in self.scenario.uavs), self.note)
        self.recorder = SessionRecorder(self.id, None, self.frame_period_s, self.checkpoint_every_s)
        self.publication = Publication(f"session {self.id}")
        self.alerts = SessionAlerts(
            facts_of(self.scenario, self.scenario.frame()),
            self.seats,
            self.note,
            self.publication.notify,
        )
        self.commands = CommandDesk(
            lambda: self.seats.positions,
            self.desk,
            self.link_down_reason,
            lambda: self.state is SessionState.PAUSED,
            self._publish,
            self.note,
        )

    # -- what the parts hold, as the portal reads it ---------------------------------------------
    @property
    def positions(self) -> dict[str, str]:
        """Seat key ("vehicle_operator:3", "observer:alice") → user."""
        return self.seats.positions

    @property
    def handoff_requests(self) -> dict[str, list[str]]:
        """Seat key → users who asked for it, in order."""
        return self.seats.handoff_requests

    @property
    def snapshot(self) -> Snapshot | None:
        """The latest published instant (read from any thread)."""
        return self.publication.snapshot

    @snapshot.setter
    def snapshot(self, snap: Snapshot | None) -> None:
        self.publication.snapshot = snap

    @property
    def recording_path(self) -> Path | None:
        """Where the session records (None: not recorded)."""
        return self.recorder.path

    @recording_path.setter
    def recording_path(self, path: Path | None) -> None:
        self.recorder.path = path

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
        self.publication.notify()  # the picture names the state: a new one is due
        self.note(EventKind.STATE, None, state=new.value)
        if callable(self.on_change):
            self.on_change(self)

    # -- the recording ----------------------------------------------------------------------------
    def note(self, kind: EventKind | str, actor: str | None = None, **data) -> None:
        """Record an event at the current sim time (from any thread; written by the sim loop)."""
        snap = self.snapshot
        self.recorder.note(snap.t_s if snap is not None else 0.0, kind, actor, data)

    def _frame(self) -> tuple[Snapshot, dict]:
        """A recorded frame: the snapshot of the world as it is and its context (the session
        summary, who sits at each control station) — what a replay builds pictures from."""
        sim = self.mission.sim
        if self.snapshot is None or self.snapshot.t_s < sim.t_s:
            self._publish()
        context = {"session": self.summary(), "stations": self.desk.names()}
        return self.snapshot, context | {"alerts": self.alerts.listing()}

    def _record(self, final: bool = False) -> None:
        self.recorder.record(self.mission, self._frame, self.checkpoint_state, final)

    def _open_recording(self) -> None:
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
        self.recorder.open(meta, self.mission.links, self._resumed_at, self._origin, self.parent)

    def _close_recording(self) -> None:
        self.recorder.close(self.mission, self._frame, self.checkpoint_state)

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
        self.recorder.skip_sim_events(len(ckpt.sim.events))  # recorded before (or the parent)
        self._resumed_at = ckpt.sim.t_s
        return WireMission(
            ckpt.sim.scenario, transport=self.params.transport, checkpoint=ckpt, **self._link_kw()
        )

    def checkpoint_state(self) -> dict:
        """The session's own state for a checkpoint, as plain data (seats, handoff queue,
        operators' stations, injects, time scale, counters)."""
        return {
            "id": self.id,
            "owner": self.owner,
            "params": dataclasses.asdict(self.params),
            "state": self.state.value,
            "time_scale": self.time_scale,
            **self.seats.state(),
            "stations": dict(self.desk.stations),
            "pool_size": self.desk.pool_size,
            "injects": [dataclasses.asdict(i) for i in self.injects],
            "parent": self.parent,
            "seq": self.publication.seq,
            "alerts": self.alerts.state(),
        }

    def restore_state(self, state: dict) -> None:
        """Take back the session's own state from a checkpoint (before ``start``)."""
        self.time_scale = float(state["time_scale"])
        self.seats.restore(state)
        self.desk.stations = dict(state["stations"])
        self.desk.pool_size = int(state["pool_size"])
        self.injects = [Inject(**i) for i in state["injects"]]
        self.publication.seq = int(state["seq"])
        self.alerts.restore(state.get("alerts"))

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
        self.note(EventKind.DATA_LINK_SERVER, None, event=event.kind, detail=event.detail)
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
            self.note(EventKind.DATA_LINK, None, state="down", endpoints=down)
            self._publish()
        elif not down and self.link_down_since_s is not None:
            down_s = round(t - self.link_down_since_s, 2)
            self.note(EventKind.DATA_LINK, None, state="up", down_s=down_s)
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
        self._stack = contextlib.AsyncExitStack()
        await self._stack.enter_async_context(self.mission)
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
        self.note(EventKind.TIME_SCALE, None, time_scale=self.time_scale)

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
        if self.mission is not None:
            self._close_recording()
        if self._stack is not None:
            with contextlib.suppress(Exception):
                await self._stack.aclose()  # the mission: its transports and data-link server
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
            self.note(EventKind.STATE, None, state="stopped", error=self.error)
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
        moves = [
            {"uav": u, "station": st, "holder": self._name(want[(u, st)]), "result": r}
            for (u, st), r in results.items()
        ]
        if results:
            self.note(EventKind.CONTROL, None, moves=moves)
        return moves

    def _name(self, station_id: int | None) -> str | None:
        return self.commands.name(station_id)

    # -- commands to the UAVs (portal.command_desk) ----------------------------------------------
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
        sim = self.mission.sim
        return await self._on_sim(self.commands.send(sim, uav_ids, make, timeout_s, user))

    # -- instructor injects (ground truth changes; the GCS learns of them as in flight) -----------
    async def inject(self, kind: str, actor: str | None = None, **args) -> Inject:
        """Apply one inject (sim.injects) to the running world; the record is kept."""
        self._require_flying()
        rec = await self._on_sim(self._inject_here(kind, args))
        self.note(EventKind.INJECT, actor, inject=kind, args=args, id=rec.id, detail=rec.detail)
        return rec

    async def _inject_here(self, kind: str, args: dict) -> Inject:
        try:
            rec = injects.apply(self.mission.sim, kind, args)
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
        self.publication.publish(self.mission.sim)
        self.alerts.update(self.publication.snapshot)

    def watch_publish(self, notify) -> None:
        """Call ``notify()`` after every new snapshot — on the simulation thread, so it must be
        thread-safe and quick (e.g. ``loop.call_soon_threadsafe(event.set)``)."""
        self.publication.watch(notify)

    def unwatch_publish(self, notify) -> None:
        """Stop calling ``notify`` (idempotent)."""
        self.publication.unwatch(notify)

    def picture(self, view: ViewFlags) -> dict:
        """The GCS picture (what arrived over the data link) of the latest snapshot, for a view."""
        if self._map is None and self.mission is not None:
            self._map = FastLocalMap(self.mission.sim.frame)
        return picture.build(
            self.snapshot,
            self.scenario,
            self._map,
            self.summary(),
            view,
            self.desk.names(),
            self.alerts.listing(),
        )

    def picture_json(self, view: ViewFlags) -> str:
        """``picture(view)`` serialised; built once per snapshot, state, alerts and view, shared
        by clients."""
        shown = f"{self.state.value}#{self.alerts.version}"
        return self.publication.cached(shown, view, lambda: picture.to_json(self.picture(view)))

    def acknowledge_alert(self, alert_id: int, user: str) -> dict:
        """``user`` acknowledges an active alert (SessionError when none has that id)."""
        snap = self.snapshot
        try:
            return self.alerts.acknowledge(alert_id, user, snap.t_s if snap is not None else 0.0)
        except KeyError:
            raise SessionError(f"no active alert {alert_id} in session {self.id}") from None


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
