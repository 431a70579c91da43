"""XMPP transport: one slixmpp client per entity; datagrams go base64 in <dli/> message children."""

from __future__ import annotations

import asyncio
import base64
import binascii
import contextlib
import logging
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import ClassVar

from slixmpp import JID, ClientXMPP
from slixmpp.stanza import Message
from slixmpp.xmlstream import ElementBase, register_stanza_plugin
from slixmpp.xmlstream.handler import Callback
from slixmpp.xmlstream.matcher import StanzaPath

from uastb.comms.transport import (
    MAX_DATAGRAM_BYTES,
    Receiver,
    TransportStats,
    check_datagram,
    ignore,
)

log = logging.getLogger(__name__)

DLI_NAMESPACE = "urn:uastb:stanag4586:0"
_MAX_B64_CHARS = 4 * ((MAX_DATAGRAM_BYTES + 2) // 3)
_NEGOTIATION_TIMEOUT_S = 5.0  # TCP up but no session (e.g. a hung server): abort and retry


class DliPayload(ElementBase):
    """``<dli xmlns="urn:uastb:stanag4586:0">BASE64</dli>``: one STANAG 4586 datagram."""

    name = "dli"
    namespace = DLI_NAMESPACE
    plugin_attrib = "dli"
    interfaces: ClassVar[set[str]] = {"data"}

    def get_data(self) -> str:
        return self.xml.text or ""

    def set_data(self, value: str) -> None:
        self.xml.text = value

    def del_data(self) -> None:
        self.xml.text = None


register_stanza_plugin(Message, DliPayload)


async def finish_filter_task(client: ClientXMPP, timeout_s: float = 1.0) -> None:
    """Cancel slixmpp's outgoing-filter task, which outlives abort(), and let it finish
    cancelling (≤ ``timeout_s``) — left pending it is "destroyed but pending" when its loop
    ends."""
    task = getattr(client, "_run_out_filters", None)
    if task is not None and not task.done():
        task.cancel()
        with contextlib.suppress(Exception):
            await asyncio.wait({task}, timeout=timeout_s)


def decode_payload(text: str | None) -> bytes | None:
    """The datagram carried by a <dli/> text, or None when it is garbage.

    Garbage is: missing or empty text, text longer than a 64 KiB datagram needs, text that is
    not strict base64, or a decoded datagram that is empty or over 64 KiB.
    """
    if not text or len(text) > _MAX_B64_CHARS:
        return None
    try:
        data = base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        return None
    if not data or len(data) > MAX_DATAGRAM_BYTES:
        return None
    return data


class XmppConnectError(ConnectionError):
    """The XMPP session did not start in time."""


@dataclass(frozen=True, kw_only=True)
class XmppSettings:
    """Where the server is and how every entity logs in (JID ``{name}@{domain}/{resource}``)."""

    port: int
    password_for: Callable[[str], str] | Mapping[str, str]
    host: str = "127.0.0.1"
    domain: str = "localhost"
    resource: str = "tb"
    reconnect_interval_s: float = 0.5
    keepalive_interval_s: float = 2.0
    keepalive_timeout_s: float = 2.0
    start_timeout_s: float = 10.0

    def password(self, name: str) -> str:
        if callable(self.password_for):
            return self.password_for(name)
        return self.password_for[name]

    def jid(self, name: str) -> str:
        return f"{name}@{self.domain}/{self.resource}"


class _Client(ClientXMPP):
    """A slixmpp client set up for plaintext SCRAM on loopback (stack-notes §4.3)."""

    def __init__(self, jid: str, password: str, settings: XmppSettings) -> None:
        super().__init__(
            jid,
            password,
            plugin_config={"feature_mechanisms": {"unencrypted_scram": True}},
        )
        self.enable_plaintext = True
        self.enable_starttls = False
        self.enable_direct_tls = False
        self.use_ipv6 = False
        self.register_plugin(
            "xep_0199",
            {
                "keepalive": True,
                "interval": settings.keepalive_interval_s,
                "timeout": settings.keepalive_timeout_s,
            },
        )


class XmppTransport:
    """One entity's Transport over XMPP (slixmpp client to a Prosody server).

    ``send`` queues a ``<message type="normal">`` to ``{dest}@{domain}/{resource}``; while the
    session is down it drops the datagram and counts it in ``stats.lost``. After a loss of
    connection the client retries ``connect`` every ``reconnect_interval_s`` until stopped.
    """

    def __init__(self, name: str, settings: XmppSettings) -> None:
        self.name = name
        self.settings = settings
        self.jid = settings.jid(name)
        self.stats = TransportStats()
        self.session_started_at: float | None = None  # time.monotonic() of the last session start
        self.reconnect_attempts = 0  # connect() calls made by the retry policy
        self._receiver: Receiver = ignore
        self._client: _Client | None = None
        self._online = False
        self._stopping = False
        self._had_session = False
        self._session_event: asyncio.Event | None = None
        self._retry: asyncio.TimerHandle | None = None
        self._watchdog: asyncio.TimerHandle | None = None
        self._warned: set[str] = set()
        self._jids: dict[str, JID] = {}

    @property
    def online(self) -> bool:
        """True while an XMPP session is up."""
        return self._online

    def set_receiver(self, receiver: Receiver) -> None:
        self._receiver = receiver

    # -- life cycle ---------------------------------------------------------------------------

    async def start(self) -> None:
        """Connect and authenticate; return when the session has started."""
        if self._client is not None:
            raise RuntimeError(f"transport {self.jid} already started")
        self._stopping = False
        self._had_session = False
        self._session_event = asyncio.Event()
        client = _Client(self.jid, self.settings.password(self.name), self.settings)
        client.add_event_handler("session_start", self._on_session_start)
        client.add_event_handler("disconnected", self._on_down)
        client.add_event_handler("connection_failed", self._on_down)
        client.add_event_handler("connected", self._on_connected)
        client.add_event_handler("message_error", self._on_message_error)
        client.register_handler(Callback("uastb-dli", StanzaPath("message/dli"), self._on_dli))
        self._client = client
        client.connect(self.settings.host, self.settings.port)
        timeout = self.settings.start_timeout_s
        try:
            await asyncio.wait_for(self._session_event.wait(), timeout)
        except TimeoutError:
            await self.stop()
            raise XmppConnectError(
                f"XMPP session for {self.jid} did not start within {timeout} s "
                f"(server {self.settings.host}:{self.settings.port} up? account registered? "
                "password right?)"
            ) from None

    async def stop(self) -> None:
        """Close the stream and stop reconnecting. Idempotent."""
        self._stopping = True
        self._online = False
        for handle in (self._retry, self._watchdog):
            if handle is not None:
                handle.cancel()
        self._retry = self._watchdog = None
        client, self._client = self._client, None
        if client is None:
            return
        client.cancel_connection_attempt()
        if client.is_connected():
            with contextlib.suppress(Exception):
                await asyncio.wait_for(client.disconnect(wait=1.0), 2.0)
        client.abort()
        await finish_filter_task(client)

    # -- sending ------------------------------------------------------------------------------

    def send(self, dest: str, datagram: bytes) -> None:
        data = check_datagram(datagram)
        client = self._client
        if not self._online or client is None:
            self.stats.lost += 1
            return
        to = self._jids.get(dest)
        if to is None:
            to = self._jids[dest] = JID(self.settings.jid(dest))
        msg = client.make_message(mto=to, mtype="normal")
        msg["dli"]["data"] = base64.b64encode(data).decode("ascii")
        msg.send()
        self.stats.sent += 1

    # -- slixmpp event handlers ---------------------------------------------------------------

    def _on_dli(self, msg: Message) -> None:
        if msg["type"] == "error":
            return  # counted by _on_message_error
        source = msg["from"].user
        data = decode_payload(msg.xml.findtext(f"{{{DLI_NAMESPACE}}}dli"))
        if data is None:
            self.stats.dropped_malformed += 1
            if source not in self._warned:
                self._warned.add(source)
                log.warning(
                    "%s: dropped a malformed datagram from %s (further ones from it are "
                    "dropped silently)",
                    self.name,
                    msg["from"],
                )
            return
        self.stats.received += 1
        try:
            self._receiver(source, data)
        except Exception:
            log.exception("receiver of %s raised on a datagram from %s", self.name, source)

    def _on_message_error(self, msg: Message) -> None:
        self.stats.undeliverable += 1
        log.debug(
            "%s: message to %s bounced: %s", self.name, msg["from"], msg["error"]["condition"]
        )

    def _on_session_start(self, _event: object) -> None:
        if self._client is None:
            return
        self._client.send_presence()
        if self._had_session:
            self.stats.reconnects += 1
        self._had_session = True
        self._online = True
        self.session_started_at = time.monotonic()
        if self._watchdog is not None:
            self._watchdog.cancel()
        if self._session_event is not None:
            self._session_event.set()

    def _on_connected(self, _event: object) -> None:
        loop = asyncio.get_running_loop()
        if self._watchdog is not None:
            self._watchdog.cancel()
        self._watchdog = loop.call_later(_NEGOTIATION_TIMEOUT_S, self._check_negotiation)

    def _check_negotiation(self) -> None:
        client = self._client
        if client is not None and not self._online and not self._stopping:
            log.info(
                "%s: connected but no session after %s s; aborting",
                self.name,
                _NEGOTIATION_TIMEOUT_S,
            )
            client.abort()

    def _on_down(self, _event: object) -> None:
        self._online = False
        if self._stopping or self._client is None:
            return
        if self._retry is None:  # one pending retry at a time
            loop = asyncio.get_running_loop()
            self._retry = loop.call_later(self.settings.reconnect_interval_s, self._reconnect)

    def _reconnect(self) -> None:
        self._retry = None
        client = self._client
        if self._stopping or client is None or self._online or client.is_connected():
            return
        log.debug("%s: reconnecting to %s:%s", self.name, self.settings.host, self.settings.port)
        self.reconnect_attempts += 1
        client.connect(self.settings.host, self.settings.port)


async def connect_all(transports: Iterable[XmppTransport], timeout_s: float = 30.0) -> None:
    """Start many transports concurrently; raise XmppConnectError if any fails in ``timeout_s``."""
    items = list(transports)
    try:
        await asyncio.wait_for(asyncio.gather(*(t.start() for t in items)), timeout_s)
    except TimeoutError:
        await asyncio.gather(*(t.stop() for t in items), return_exceptions=True)
        raise XmppConnectError(
            f"not all of {len(items)} XMPP sessions started in {timeout_s} s"
        ) from None
