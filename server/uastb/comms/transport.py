"""The Transport protocol: how entities exchange already-encoded datagrams (bytes only)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

Receiver = Callable[[str, bytes], None]
"""Called with (source entity name, datagram) for every datagram that arrives."""

MAX_DATAGRAM_BYTES = 64 * 1024
"""Largest datagram a transport accepts or delivers (64 KiB)."""


@dataclass
class TransportStats:
    """Running counters of one endpoint (mutable; read them, do not write them).

    sent: datagrams handed to the link by ``send``.
    received: datagrams handed to the receiver.
    dropped_malformed: incoming payloads dropped as garbage (bad encoding, empty, oversized).
    undeliverable: datagrams the link could not route (unknown or offline destination).
    lost: datagrams refused by ``send`` because this endpoint was not connected.
    reconnects: sessions re-established after a loss of connection.
    """

    sent: int = 0
    received: int = 0
    dropped_malformed: int = 0
    undeliverable: int = 0
    lost: int = 0
    reconnects: int = 0


@runtime_checkable
class Transport(Protocol):
    """One entity's endpoint on the data link ("uav3", "gcs", "env")."""

    name: str
    stats: TransportStats

    async def start(self) -> None:
        """Return once connected and ready to receive."""
        ...

    async def stop(self) -> None:
        """Disconnect; no receiver calls after this returns."""
        ...

    def send(self, dest: str, datagram: bytes) -> None:
        """Queue one datagram for entity ``dest``; never blocks."""
        ...

    def set_receiver(self, receiver: Receiver) -> None:
        """Set the callback for incoming datagrams (replaces any previous one)."""
        ...


def check_datagram(datagram: bytes) -> bytes:
    """Return ``datagram`` as bytes, or raise ValueError if it is empty or over 64 KiB."""
    if not isinstance(datagram, bytes | bytearray | memoryview):
        raise TypeError(f"datagram must be bytes, not {type(datagram).__name__}")
    data = bytes(datagram)
    if not data:
        raise ValueError("empty datagram")
    if len(data) > MAX_DATAGRAM_BYTES:
        raise ValueError(f"datagram of {len(data)} bytes exceeds {MAX_DATAGRAM_BYTES}")
    return data


def ignore(source: str, datagram: bytes) -> None:
    """Default receiver: discard."""
