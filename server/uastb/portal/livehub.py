"""Live-picture broadcast: one publisher per session sends each fresh picture to its subscribers.

Why a hub. With one timer per websocket client, N clients at R Hz cost N·R loop wake-ups a
second, and each client sends whatever picture is current when its own timer fires: up to one
snapshot interval old, and, since clients that connected together fire together, queued behind
every other client's send. The hub instead wakes for the session, sees when the simulation has
published a new snapshot, and sends it at once to the subscribers that are due — so a frame is as
fresh as the snapshot allows. Subscribers keep their own rate; their send times are spread over
the period (a low-discrepancy phase per subscriber), so each snapshot serves only a share of them.

Slow clients. A subscriber whose previous send has not completed (its socket buffer is full) is
skipped for that frame — counted as dropped, never queued — so one slow client never delays the
others nor grows memory. A send that fails ends the subscription.

The hub runs on the loop of its first subscriber (the portal's loop); the picture source is only
read (``version()`` and ``frame(view)``), never written, so the simulation may live on another
thread; a training session also announces each new snapshot (``watch``), so the hub wakes once
per publication instead of polling. When the last subscriber leaves, the publisher task ends.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import weakref
from collections.abc import Awaitable, Callable, Hashable
from dataclasses import dataclass, field

log = logging.getLogger(__name__)

GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
"""Phase step between successive subscribers (as a fraction of the period): spreads any number."""


@dataclass(eq=False)
class Subscriber:
    """One websocket client of a hub: its view, its rate, its last send."""

    view: Hashable
    period_s: float
    send: Callable[[str], Awaitable[None]]
    next_due: float = 0.0
    last_version: object = None
    sent_at: float = -math.inf  # loop time of the last send
    pending: asyncio.Task | None = None
    sent: int = 0
    dropped: int = 0
    closed: asyncio.Event = field(default_factory=asyncio.Event)  # set when the hub gives up
    error: BaseException | None = None


class LiveHub:
    """Broadcast frames of one source to its subscribers, each at its own rate.

    ``version()`` names the current picture (it changes when the source publishes a new one);
    ``frame(view)`` is the current picture's text for a view; the hub asks for it once per view
    and version, however many subscribers and passes send it. A due
    subscriber gets the first picture that appears after its due time, or the current one
    ``grace_s`` after its due time if none came (a paused session still streams at the rate).

    How the hub learns of a new picture. With ``watch``, the source tells it: ``watch(notify)``
    registers a callable the source calls (from any thread) after each publication, and
    ``unwatch(notify)`` removes it; the hub then sleeps until notified (or a grace runs out): it
    neither polls nor wakes for each subscriber's due time. Without it, while subscribers wait
    for a fresh picture the hub polls ``version()`` every ``poll_s`` — unless the source has not
    changed for ``idle_s`` (paused), then it waits out the grace."""

    def __init__(
        self,
        version: Callable[[], object],
        frame: Callable[[Hashable], str],
        poll_s: float = 0.002,
        grace_s: float = 0.05,
        idle_s: float = 1.0,
        on_empty: Callable[[LiveHub], None] | None = None,
        watch: Callable[[Callable[[], None]], None] | None = None,
        unwatch: Callable[[Callable[[], None]], None] | None = None,
    ) -> None:
        if (watch is None) != (unwatch is None):
            raise ValueError("watch and unwatch go together")
        self.version = version
        self.frame = frame
        self.poll_s = poll_s
        self.grace_s = grace_s
        self.idle_s = idle_s
        self.on_empty = on_empty
        self.watch, self.unwatch = watch, unwatch
        self.subscribers: list[Subscriber] = []
        self.passes = 0  # publisher passes that sent at least one frame
        self.wakeups = 0  # publisher passes in all
        self._epoch: float | None = None
        self._version: object = None
        self._fresh_at = -math.inf  # when the current version appeared (loop time, at the latest)
        self._last_pass = -math.inf
        self._next_check = -math.inf  # before then, an unchanged version means nothing to do
        self._count = 0
        self._task: asyncio.Task | None = None
        self._wake = asyncio.Event()
        self._notified = False  # a publication was announced since the last pass
        self._texts: dict = {}  # view -> text of the picture named ``self._texts_version``
        self._texts_version: object = None

    # -- subscribers ------------------------------------------------------------------------------
    def subscribe(
        self, view: Hashable, period_s: float, send: Callable[[str], Awaitable[None]]
    ) -> Subscriber:
        """Add a client: it gets the current picture now, then a fresh one every ``period_s``."""
        loop = asyncio.get_running_loop()
        now = loop.time()
        if self._epoch is None:
            self._epoch = now
        sub = Subscriber(view, period_s, send)
        phase = (self._count * GOLDEN) % 1.0 * period_s
        self._count += 1
        slots = math.ceil((now + period_s / 2 - self._epoch - phase) / period_s)
        sub.next_due = self._epoch + phase + slots * period_s  # ≥ half a period from now
        self.subscribers.append(sub)
        self._send(sub, self.version(), now, loop)  # first: the full current picture
        self._next_check = -math.inf
        self._wake.set()
        if self._task is None or self._task.done():
            self._task = loop.create_task(self._publish(), name="live-hub")
        return sub

    def unsubscribe(self, sub: Subscriber) -> None:
        """Remove a client (idempotent); a send still pending is cancelled."""
        with contextlib.suppress(ValueError):
            self.subscribers.remove(sub)
        if sub.pending is not None and not sub.pending.done():
            sub.pending.cancel()
        sub.closed.set()
        if not self.subscribers:
            self._wake.set()

    # -- the publisher ----------------------------------------------------------------------------
    def _text(self, version: object, view: Hashable) -> str:
        """The text of the current picture (named ``version``, just read) for ``view``."""
        if version != self._texts_version:
            self._texts, self._texts_version = {}, version
        text = self._texts.get(view)
        if text is None:
            text = self._texts[view] = self.frame(view)
        return text

    def _send(self, sub: Subscriber, version: object, now: float, loop) -> None:
        """Start sending the current picture to ``sub``, unless its last send is still pending."""
        if sub.pending is not None and not sub.pending.done():
            sub.dropped += 1
            return
        text = self._text(version, sub.view)
        sub.last_version, sub.sent_at = version, now
        sub.sent += 1
        sub.pending = loop.create_task(sub.send(text))
        sub.pending.add_done_callback(lambda task, s=sub: self._sent(s, task))

    def _sent(self, sub: Subscriber, task: asyncio.Task) -> None:
        if task.cancelled():
            return
        exc = task.exception()
        if exc is not None:
            sub.error = exc
            self.unsubscribe(sub)

    def _pass(self, now: float, loop) -> float:
        """Send to every due subscriber; the time until the hub should look again (s)."""
        self.wakeups += 1
        version = self.version()
        live = now - self._fresh_at < self.idle_s
        if version == self._version and now < self._next_check:  # a poll that found nothing
            self._last_pass = now
            self._notified = False
            poll = self.poll_s if live and self.watch is None else math.inf
            return min(poll, self._next_check - now)
        if version != self._version:  # new since the last pass: when it appeared is known
            # notified: it appeared just now; polled: within a poll; else at any time since the
            # last pass, so the earliest is assumed (it may predate a later due time: not fresh)
            known = self._notified or now - self._last_pass <= 2.0 * self.poll_s
            self._version, self._fresh_at = version, now if known else self._last_pass
            live = True
        self._notified = False
        self._last_pass = now
        wait = check = math.inf
        sent = False
        # watched, a subscriber's due time needs no wake-up of its own: the next publication
        # after it wakes the hub, or else its grace running out does
        lead = self.grace_s if self.watch is not None else 0.0
        for sub in tuple(self.subscribers):
            if now < sub.next_due:
                check = min(check, sub.next_due + lead - now)
                wait = min(wait, check)
                continue
            stale = self._fresh_at < sub.next_due or sub.last_version == version
            hold = sub.next_due + self.grace_s
            if sub.last_version == version:
                # the same picture again (a paused source) not sooner than a period after it
                # went: after a late send (a stall) the next due time may already be near
                hold = max(hold, sub.sent_at + sub.period_s)
            if stale and now < hold:
                # due: waiting for a picture newer than that, or for the grace to run out
                check = min(check, hold - now)
                wait = min(wait, self.poll_s if live and self.watch is None else check)
                continue
            self._send(sub, version, now, loop)
            sent = True
            sub.next_due += sub.period_s
            if sub.next_due + self.grace_s <= now:  # fell behind (a stall): skip, no burst
                sub.next_due += math.ceil((now - sub.next_due) / sub.period_s) * sub.period_s
            check = min(check, sub.next_due + lead - now)
            wait = min(wait, check)
        self.passes += sent
        self._next_check = now + check
        return wait

    def _announced(self) -> None:
        """On the hub's loop: the source published a new picture."""
        self._notified = True
        self._wake.set()

    async def _publish(self) -> None:
        loop = asyncio.get_running_loop()

        def notify() -> None:  # from the source's thread
            loop.call_soon_threadsafe(self._announced)

        if self.watch is not None:
            self.watch(notify)
        try:
            while self.subscribers:
                try:
                    wait = self._pass(loop.time(), loop)
                except Exception as exc:  # a picture that cannot be built: end the streams
                    log.exception("live hub: no frame")
                    for sub in tuple(self.subscribers):
                        sub.error = exc
                        self.unsubscribe(sub)
                    break
                self._wake.clear()
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(max(wait, 0.0) if wait < math.inf else None):
                        await self._wake.wait()
        finally:
            if self.unwatch is not None:
                self.unwatch(notify)
            if not self.subscribers and self.on_empty is not None:
                self.on_empty(self)


class HubRegistry:
    """The hubs of one app: one per (event loop, source key), made on first subscription."""

    def __init__(self) -> None:
        self._hubs: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

    def hub(self, key: Hashable, make: Callable[..., LiveHub]) -> LiveHub:
        """The running loop's hub for ``key``; ``make(on_empty=…)`` builds it if there is none."""
        loop = asyncio.get_running_loop()
        hubs = self._hubs.setdefault(loop, {})
        hub = hubs.get(key)
        if hub is None:

            def forget(h: LiveHub) -> None:
                if hubs.get(key) is h:
                    del hubs[key]

            hub = hubs[key] = make(on_empty=forget)
        return hub

    def all_hubs(self) -> list[LiveHub]:
        """Every live hub, on any loop (a snapshot of the registry)."""
        return [h for hubs in list(self._hubs.values()) for h in list(hubs.values())]
