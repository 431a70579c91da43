"""In-process bus specifics: asynchronous FIFO delivery, latency, routing and error counting."""

from __future__ import annotations

import asyncio
import logging
import time

import pytest

from bounded import bounded
from uastb.comms import InProcessBus, Transport


async def _started(bus: InProcessBus, *names: str):
    eps = [bus.endpoint(n) for n in names]
    for ep in eps:
        await ep.start()
    return eps


def test_names_are_unique_and_latency_non_negative():
    bus = InProcessBus()
    ep = bus.endpoint("gcs")
    assert isinstance(ep, Transport)
    with pytest.raises(ValueError, match="already exists"):
        bus.endpoint("gcs")
    assert bus.names == ("gcs",)
    with pytest.raises(ValueError):
        InProcessBus(latency_s=-0.1)


@bounded(5)
async def test_delivery_is_asynchronous_and_fifo_across_all_pairs():
    bus = InProcessBus()
    a, b, c = await _started(bus, "a", "b", "c")
    log: list[tuple[str, str, bytes]] = []
    b.set_receiver(lambda src, d: log.append(("b", src, d)))
    c.set_receiver(lambda src, d: log.append(("c", src, d)))
    a.send("b", b"1")
    a.send("c", b"2")
    b.send("c", b"3")
    a.send("b", b"4")
    assert log == []  # nothing is delivered inside send()
    await asyncio.sleep(0)
    assert log == [("b", "a", b"1"), ("c", "a", b"2"), ("c", "b", b"3"), ("b", "a", b"4")]


@bounded(5)
async def test_latency_delays_delivery_and_keeps_order():
    bus = InProcessBus(latency_s=0.05)
    a, b = await _started(bus, "a", "b")
    arrivals: list[tuple[int, float]] = []
    b.set_receiver(lambda _src, d: arrivals.append((d[0], time.monotonic())))
    t0 = time.monotonic()
    for i in range(50):
        a.send("b", bytes([i]))
    await asyncio.sleep(0)
    assert arrivals == []  # not delivered at once (how late: the check of min(t) below)
    deadline = time.monotonic() + 2.0  # a loaded machine may run the timer late
    while len(arrivals) < 50 and time.monotonic() < deadline:
        await asyncio.sleep(0.01)
    assert [i for i, _ in arrivals] == list(range(50))
    assert min(t for _, t in arrivals) - t0 >= 0.05


@bounded(5)
async def test_unroutable_and_disconnected_sends_are_counted():
    bus = InProcessBus()
    a, b = await _started(bus, "a", "b")
    idle = bus.endpoint("idle")  # exists but never started
    a.send("ghost", b"x")
    a.send("idle", b"y")
    assert (a.stats.sent, a.stats.undeliverable) == (2, 2)
    idle.send("a", b"z")
    assert (idle.stats.sent, idle.stats.lost) == (0, 1)
    a.send("b", b"in flight")
    await b.stop()  # stops before the queued delivery runs
    await asyncio.sleep(0)
    assert a.stats.undeliverable == 3
    assert b.stats.received == 0


@bounded(5)
async def test_a_failing_receiver_is_logged_and_delivery_goes_on(caplog):
    bus = InProcessBus()
    a, b = await _started(bus, "a", "b")
    seen: list[bytes] = []

    def receiver(_src: str, data: bytes) -> None:
        seen.append(data)
        if data == b"bad":
            raise RuntimeError("boom")

    b.set_receiver(receiver)
    with caplog.at_level(logging.ERROR, logger="uastb.comms.inproc"):
        for d in (b"ok1", b"bad", b"ok2"):
            a.send("b", d)
        await asyncio.sleep(0)
    assert seen == [b"ok1", b"bad", b"ok2"]
    assert b.stats.received == 3
    assert any("receiver of b raised" in r.getMessage() for r in caplog.records)
