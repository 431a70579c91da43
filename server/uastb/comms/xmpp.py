"""XMPP transport: one slixmpp client per entity; datagrams go base64 in <dli/> message children."""

from __future__ import annotations

import asyncio
import base64
import binascii
import logging
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import ClassVar

from slixmpp import JID
from slixmpp.stanza import Message
from slixmpp.xmlstream import ElementBase, register_stanza_plugin
from slixmpp.xmlstream.handler import Callback
from slixmpp.xmlstream.matcher import StanzaPath

from uastb.comms.clienttls import ClientTls, tls_problem
from uastb.comms.reconnect import Backoff, KeptConnection, PolicyClient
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
    reconnect_first_s: float = 0.1  # back-off between attempts (comms.reconnect): first delay
    reconnect_max_s: float = 1.0  # … doubling up to this
    keepalive_interval_s: float = 2.0
    keepalive_timeout_s: float = 2.0
    start_timeout_s: float = 10.0
    tls: ClientTls = field(default_factory=ClientTls)  # plaintext: the managed loopback server

    def password(self, name: str) -> str:
        if callable(self.password_for):
            return self.password_for(name)
        return self.password_for[name]

    def jid(self, name: str) -> str:
        return f"{name}@{self.domain}/{self.resource}"


class _Client(PolicyClient):
    """A slixmpp client under the settings' TLS policy (comms.clienttls): plaintext SCRAM for
    the managed server on loopback (stack-notes §4.3), STARTTLS for a server elsewhere."""

    def __init__(self, jid: str, password: str, settings: XmppSettings) -> None:
        super().__init__(jid, password, plugin_config=settings.tls.plugin_config())
        settings.tls.apply(self)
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
    session is down it drops the datagram and counts it in ``stats.lost``. The connection is
    kept by comms.reconnect.KeptConnection (one loop, bounded back-off) until ``stop``.
    """

    def __init__(self, name: str, settings: XmppSettings) -> None:
        self.name = name
        self.settings = settings
        self.jid = settings.jid(name)
        self.stats = TransportStats()
        self._receiver: Receiver = ignore
        self._client: _Client | None = None
        self._kept: KeptConnection | None = None
        self._warned: set[str] = set()
        self._jids: dict[str, JID] = {}

    @property
    def online(self) -> bool:
        """True while an XMPP session is up."""
        return self._kept is not None and self._kept.online

    @property
    def session_started_at(self) -> float | None:
        """time.monotonic() of the last session start."""
        return self._kept.session_started_at if self._kept is not None else None

    @property
    def down_since(self) -> float | None:
        """time.monotonic() when the session was lost, while it is down."""
        return self._kept.down_since if self._kept is not None else None

    @property
    def reconnect_attempts(self) -> int:
        """connect() calls made by the reconnect policy."""
        return self._kept.attempts if self._kept is not None else 0

    def set_receiver(self, receiver: Receiver) -> None:
        self._receiver = receiver

    # -- life cycle ---------------------------------------------------------------------------

    async def start(self) -> None:
        """Connect and authenticate; return when the session has started."""
        if self._client is not None:
            raise RuntimeError(f"transport {self.jid} already started")
        st = self.settings
        client = _Client(self.jid, st.password(self.name), st)
        client.add_event_handler("session_start", self._on_session_start)
        client.add_event_handler("message_error", self._on_message_error)
        client.register_handler(Callback("uastb-dli", StanzaPath("message/dli"), self._on_dli))
        self._client = client
        self._kept = KeptConnection(
            client,
            st.host,
            st.port,
            backoff=Backoff(first_s=st.reconnect_first_s, max_s=st.reconnect_max_s),
            on_up=self._count_reconnect,
        )
        starting = asyncio.ensure_future(self._kept.start(st.start_timeout_s))
        try:
            while not starting.done() and not tls_problem(client):
                await asyncio.wait({starting}, timeout=0.05)
            problem = tls_problem(client)
            if problem and not starting.done():  # a TLS mismatch does not heal by retrying
                raise ConnectionError(problem)
            await starting
        except ConnectionError as exc:
            starting.cancel()
            kept, self._client, self._kept = self._kept, None, None
            await kept.stop()
            problem = tls_problem(client)
            raise XmppConnectError(
                f"XMPP session for {self.jid} did not start: {problem}"
                if problem
                else f"XMPP session for {self.jid} did not start within {st.start_timeout_s} s "
                f"(server {st.host}:{st.port} up? account registered? password right? TLS: "
                f"{st.tls.describe()}): {exc}"
            ) from None

    async def stop(self) -> None:
        """Close the stream and stop reconnecting. Idempotent."""
        kept, self._kept, self._client = self._kept, None, None
        if kept is not None:
            await kept.stop()

    # -- sending ------------------------------------------------------------------------------

    def send(self, dest: str, datagram: bytes) -> None:
        data = check_datagram(datagram)
        client = self._client
        if client is None or not self.online:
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
        if self._client is not None:
            self._client.send_presence()

    def _count_reconnect(self) -> None:
        if self._kept is not None and self._kept.reconnects:
            self.stats.reconnects = self._kept.reconnects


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
