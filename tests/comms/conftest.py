"""Fixtures for the comms tests: a real Prosody per test and a factory for either transport."""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from pathlib import Path

import pytest
import pytest_asyncio
from xmpp_support import require_prosody, start_xmpp

from uastb.comms import (
    InProcessBus,
    ManagedProsody,
    Transport,
    XmppTransport,
)

StartXmpp = Callable[[list[str]], Awaitable[list[XmppTransport]]]
MakeTransports = Callable[[list[str]], Awaitable[dict[str, Transport]]]


async def _eventually(predicate: Callable[[], bool], timeout_s: float = 5.0) -> float:
    """Wait until ``predicate()`` holds; return the seconds it took; fail after ``timeout_s``."""
    t0 = time.monotonic()
    while not predicate():
        if time.monotonic() - t0 > timeout_s:
            pytest.fail(f"condition not met within {timeout_s} s")
        await asyncio.sleep(0.01)
    return time.monotonic() - t0


@pytest.fixture
def eventually() -> Callable[..., Awaitable[float]]:
    """``await eventually(predicate, timeout_s=5.0)``: poll until true, fail on timeout."""
    return _eventually


@pytest.fixture
def needs_prosody() -> None:
    """Skip (or, under CI, fail) the test when Prosody is not installed."""
    require_prosody()


@pytest_asyncio.fixture
async def prosody(tmp_path: Path) -> AsyncIterator[ManagedProsody]:
    """A running Prosody in this test's tmp dir; stopped (and reaped) afterwards."""
    require_prosody()
    server = ManagedProsody(tmp_path / "prosody")
    await server.start()
    try:
        yield server
    finally:
        await server.stop()


@pytest_asyncio.fixture
async def xmpp_entities(prosody: ManagedProsody) -> AsyncIterator[StartXmpp]:
    """A factory ``await start(names)`` of connected XmppTransports on ``prosody``."""
    started: list[XmppTransport] = []

    async def start(names: list[str]) -> list[XmppTransport]:
        transports = await start_xmpp(prosody, names)
        started.extend(transports)
        return transports

    try:
        yield start
    finally:
        for t in started:
            await t.stop()


@pytest_asyncio.fixture(params=["inproc", "xmpp"])
async def make_transports(
    request: pytest.FixtureRequest, tmp_path: Path
) -> AsyncIterator[MakeTransports]:
    """A factory ``await make(names) -> {name: started Transport}`` for the contract tests."""
    kind: str = request.param
    bus = InProcessBus()
    started: list[Transport] = []
    server: ManagedProsody | None = None

    async def make(names: list[str]) -> dict[str, Transport]:
        nonlocal server
        if kind == "inproc":
            eps: list[Transport] = [bus.endpoint(n) for n in names]
            for ep in eps:
                await ep.start()
        else:
            if server is None:
                require_prosody()
                server = ManagedProsody(tmp_path / "prosody")
                await server.start()
            eps = list(await start_xmpp(server, names))
        started.extend(eps)
        return {ep.name: ep for ep in eps}

    try:
        yield make
    finally:
        for ep in started:
            await ep.stop()
        if server is not None:
            await server.stop()
