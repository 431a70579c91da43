"""A training session's recording (uastb.record): frames, datagrams, events and checkpoints on
the sim-time axis, written from the simulation loop.

Events (record.events) may be noted from any thread; they wait in a queue until the next
``record`` call writes them, with the world's own log lines and, every ``frame_period_s`` of sim
time, a frame (the session's snapshot and its context). Every ``checkpoint_every_s`` of sim time
— never inside a tick — and when the session ends, a checkpoint (sim.checkpoint) is stored, from
which the session can be resumed or branched.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

from uastb.record.events import EventKind
from uastb.record.store import DatagramTap, Recorder
from uastb.sim import checkpoint
from uastb.stanag.adapters import entity_id
from uastb.views.snapshot import Snapshot

log = logging.getLogger(__name__)


class SessionRecorder:
    """The recording of one session (nothing is written when ``path`` is None)."""

    def __init__(
        self,
        session_id: int,
        path: Path | None,
        frame_period_s: float = 0.5,
        checkpoint_every_s: float = 10.0,  # [PROP]
    ) -> None:
        self.session_id = session_id
        self.path = path
        self.frame_period_s = frame_period_s
        self.checkpoint_every_s = checkpoint_every_s
        self.last_checkpoint_t: float | None = None
        self._recorder: Recorder | None = None
        self._notes: deque = deque()
        self._sim_events_seen = 0
        self._next_frame_t = 0.0
        self._next_checkpoint_t = 0.0

    def note(self, t_s: float, kind: EventKind | str, actor: str | None, data: dict) -> None:
        """Queue an event at sim time ``t_s`` (from any thread)."""
        self._notes.append((t_s, time.time(), str(kind), actor, data))

    def skip_sim_events(self, n: int) -> None:
        """The world's first ``n`` log lines are recorded already (a resume, a branch)."""
        self._sim_events_seen = n

    def open(self, meta: dict, links, resumed_at: float | None, origin: str, parent) -> None:
        """Create the recording with ``meta``, tap the data link's datagrams into it, and note
        where a resumed session or a branch goes on from."""
        if self.path is None:
            return
        self._recorder = Recorder(self.path, meta)
        links.capture = DatagramTap(self._recorder, entity_id, links.capture)
        if resumed_at is None:
            return
        t = resumed_at
        self._next_frame_t, self.last_checkpoint_t = t, t
        self._next_checkpoint_t = t + self.checkpoint_every_s
        if origin == "branch":
            self.note(t, EventKind.BRANCH, None, {"parent": parent})
        else:
            self._recorder.note_resume(t)
            self.note(t, EventKind.RESUME, None, {"from_t_s": t})

    def record(
        self,
        mission,
        frame: Callable[[], tuple[Snapshot, dict]],
        state: Callable[[], dict],
        final: bool = False,
    ) -> None:
        """Write what is due (sim loop): a frame (``frame()`` → snapshot, context) every
        ``frame_period_s``, a checkpoint (with the session's ``state()``) when due, the world's
        new log lines and the queued events."""
        rec = self._recorder
        if rec is None or rec.closed:
            return
        sim = mission.sim
        if final or sim.t_s + 1e-9 >= self._next_frame_t:
            snap, context = frame()
            rec.frame(snap, context)
            self._next_frame_t = sim.t_s + self.frame_period_s
        self._maybe_checkpoint(mission, state, final)
        new = sim.events[self._sim_events_seen :]
        self._sim_events_seen += len(new)
        wall = time.time()
        for t, text in new:
            rec.event(t, EventKind.SIM.value, None, {"text": text}, wall)
        while self._notes:
            t, wall, kind, actor, data = self._notes.popleft()
            rec.event(t, kind, actor, data, wall)
        if final:
            rec.commit()
        else:
            rec.maybe_commit()

    def _maybe_checkpoint(self, mission, state: Callable[[], dict], final: bool) -> None:
        sim = mission.sim
        due = final or sim.t_s + 1e-9 >= self._next_checkpoint_t
        if mission.ticking or not due or sim.t_s == self.last_checkpoint_t:
            return
        self._next_checkpoint_t = sim.t_s + self.checkpoint_every_s
        try:
            blob = mission.checkpoint({"session": state()}, tracks=False)
        except Exception:  # a checkpoint that fails must not stop the session
            log.exception("session %s: no checkpoint at t = %.1f s", self.session_id, sim.t_s)
            return
        self._recorder.checkpoint(sim.t_s, checkpoint.FORMAT_VERSION, blob)
        self.last_checkpoint_t = sim.t_s

    def close(self, mission, frame, state) -> None:
        """A last frame, checkpoint and events, then close (idempotent)."""
        if self._recorder is not None and not self._recorder.closed:
            with contextlib.suppress(Exception):
                self.record(mission, frame, state, final=True)
            self._recorder.close()
