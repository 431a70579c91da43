"""The simulation server's own event loop, in a thread: worlds tick there, the portal's loop serves.

Sessions' worlds (their lockstep ticks, their data links, their XMPP clients) run on this loop,
so a long tick — a replan with many obstacles, a burst of reports — never delays the portal's
websocket frames or HTTP answers, which run on uvicorn's loop. The GIL still serialises Python
bytecode, but it is handed over every ``sys.getswitchinterval()`` (5 ms), so the portal waits
at most that long. Cross-thread use is through ``run`` (await a coroutine on this loop from
another loop) and ``call`` (schedule a plain function here); nothing else crosses over.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from collections.abc import Callable, Coroutine
from typing import Any, TypeVar

T = TypeVar("T")


class SimulationThread:
    """A daemon thread running one asyncio loop for the simulation server."""

    def __init__(self, name: str = "simulation") -> None:
        self.name = name
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    @property
    def loop(self) -> asyncio.AbstractEventLoop:
        self.start()
        assert self._loop is not None
        return self._loop

    def start(self) -> None:
        """Start the thread (idempotent); returns once its loop runs."""
        with self._lock:
            if self._thread is not None and self._thread.is_alive():
                return
            ready = threading.Event()
            self._thread = threading.Thread(
                target=self._main, args=(ready,), name=self.name, daemon=True
            )
            self._thread.start()
            ready.wait(timeout=10.0)

    def _main(self, ready: threading.Event) -> None:
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        self._loop = loop
        loop.call_soon(ready.set)
        try:
            loop.run_forever()
        finally:
            pending = [t for t in asyncio.all_tasks(loop) if not t.done()]
            for task in pending:
                task.cancel()
            with contextlib.suppress(Exception):
                loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
                loop.run_until_complete(loop.shutdown_asyncgens())
            loop.close()

    def on_this_loop(self) -> bool:
        try:
            return asyncio.get_running_loop() is self._loop
        except RuntimeError:
            return False

    async def run(self, coro: Coroutine[Any, Any, T]) -> T:
        """Await ``coro`` on the simulation loop (directly when already on it)."""
        if self.on_this_loop():
            return await coro
        future = asyncio.run_coroutine_threadsafe(coro, self.loop)
        return await asyncio.wrap_future(future)

    def call(self, fn: Callable[..., Any], *args: Any) -> None:
        """Run ``fn(*args)`` on the simulation loop, soon (thread-safe)."""
        if self.on_this_loop():
            fn(*args)
        else:
            self.loop.call_soon_threadsafe(fn, *args)

    def stop(self, timeout_s: float = 10.0) -> None:
        """Stop the loop (its remaining tasks are cancelled) and join the thread."""
        with self._lock:
            thread, loop = self._thread, self._loop
            self._thread = None
        if thread is None or loop is None or not thread.is_alive():
            return
        loop.call_soon_threadsafe(loop.stop)
        thread.join(timeout=timeout_s)
