"""What a training session shows the portal's threads: the latest immutable snapshot of its
world (views.snapshot), who to tell when there is a new one, and each view's picture built once
per snapshot.

The simulation loop publishes; any thread reads ``snapshot`` (a reference swap, never a half
update). Watchers are called on the simulation thread: they must be thread-safe and quick.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Hashable

from uastb.views.snapshot import Snapshot
from uastb.views.snapshot import take as take_snapshot

log = logging.getLogger(__name__)


class Publication:
    """The latest snapshot of one session, its watchers and its picture cache."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.snapshot: Snapshot | None = None
        self.seq = 0
        self._watchers: list[Callable[[], None]] = []
        self._cache: dict = {}

    def publish(self, sim) -> None:
        """Take a snapshot of ``sim`` (on the simulation loop) and tell the watchers."""
        self.seq += 1
        self.snapshot = take_snapshot(sim, self.seq, sim.controllers)
        self.notify()

    def notify(self) -> None:
        """Tell the watchers something they show changed (a snapshot, the session's state)."""
        for watcher in tuple(self._watchers):
            try:
                watcher()
            except Exception:  # a watcher whose loop has gone: forget it
                log.exception("%s: publish watcher failed; dropped", self.name)
                self.unwatch(watcher)

    @property
    def watchers(self) -> int:
        """How many watchers are told of each snapshot."""
        return len(self._watchers)

    def watch(self, notify: Callable[[], None]) -> None:
        self._watchers.append(notify)

    def unwatch(self, notify: Callable[[], None]) -> None:
        """Stop calling ``notify`` (idempotent)."""
        with contextlib.suppress(ValueError):
            self._watchers.remove(notify)

    def cached(self, state: str, view: Hashable, build: Callable[[], str]) -> str:
        """``build()`` for the latest snapshot, session state and view, built once and shared
        (only the latest snapshot's entries are kept, one per view)."""
        snap = self.snapshot
        key = (snap.seq if snap is not None else -1, state, view)
        got = self._cache.get(key)
        if got is None:
            got = build()
            cache = {k: v for k, v in self._cache.items() if k[:2] == key[:2]}
            cache[key] = got
            self._cache = cache
        return got
