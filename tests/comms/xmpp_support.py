"""Support for the comms tests (one copy for conftest's fixtures and the test modules that
start servers of their own): Prosody required or skipped, entities registered and connected."""

from __future__ import annotations

import os

import pytest

from uastb.comms import ManagedProsody, XmppSettings, XmppTransport, connect_all, prosody_available

PASSWORD = "pw-test"


def require_prosody() -> None:
    """Skip when Prosody is missing, except under CI (env CI set), where that is a failure."""
    if prosody_available():
        return
    reason = "Prosody is not installed (apt-get install prosody)"
    if os.environ.get("CI"):
        pytest.fail(f"{reason}; CI must install it", pytrace=False)
    pytest.skip(reason)


async def start_xmpp(server: ManagedProsody, names: list[str]) -> list[XmppTransport]:
    """Register ``names`` on ``server`` and start one connected XmppTransport for each."""
    await server.register_many(dict.fromkeys(names, PASSWORD))
    settings = XmppSettings(port=server.port, domain=server.domain, password_for=lambda _: PASSWORD)
    transports = [XmppTransport(n, settings) for n in names]
    await connect_all(transports, timeout_s=15.0)
    return transports
