"""Test-bed chat on Prosody: a members-only MUC room per session channel, bridged to the portal.

One test-bed-wide ManagedProsody (separate from the sessions' STANAG servers) carries the chat.
Each session channel (portal.channels) is the room ``s<session>-<channel>@conference.<domain>``,
members-only and moderated; the room's member list is the channel table's listeners and its
voice list (a room-config field of the project's Prosody module mod_uastb_chat) their talk
right. The server itself enforces the rules at the moment they matter: a member enters as a
visitor unless on the voice list, the nickname is the account name, bodies over MAX_BODY
characters or with control characters are refused (never cut), private messages in rooms and
direct messages between accounts are refused. The chat server requires STARTTLS (a certificate
the test bed makes and keeps in its data dir, or one given), so standard clients connect with
their default settings.

Accounts: every enabled portal user has the XMPP account ``<name lowercased>@<domain>`` whose
password is derived from the portal's secret key, the user's id and name and their current
portal password hash (``xmpp_password``): the portal can show it to its owner and log in on
their behalf, nothing extra is stored, and it changes when the portal password does. The
server's accounts follow the portal's (``reconcile_accounts``): a changed password is changed
and a disabled or deleted account removed at once through the server's admin commands
(XEP-0133), which also end that user's XMPP sessions. The bridge (account ``_bridge``, a server
admin, hence owner of every room) keeps affiliations and voice in step with the channel table,
and sees (and persists) every message. An HCI user speaks through a puppet client logged in as
their own account, so web users and standard XMPP clients are peers under the same rules.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import hashlib
import hmac
import itertools
import logging
import os
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from slixmpp import JID
from slixmpp.exceptions import IqError, IqTimeout

from uastb import tlscert
from uastb.comms.clienttls import ClientTls
from uastb.comms.prosody import ManagedProsody, ProsodyError, TlsFiles, prosody_available
from uastb.comms.reconnect import KeptConnection, PolicyClient
from uastb.comms.supervisor import ChildEvent, Supervisor

log = logging.getLogger(__name__)

BRIDGE_USER = "_bridge"  # never a portal name: NAME_PATTERN starts with a letter or digit
BRIDGE_NICK = "_portal"  # nor a nickname of one (a user's nick is their account name)
PUPPET_RESOURCE = "portal-hci"
MAX_BODY = 4000  # characters of one message [PROP]
VOICE_FIELD = "uastb#voice"  # the room-config field of mod_uastb_chat: members with voice
_ADMIN_NODE = "http://jabber.org/protocol/admin#"
_ADMIN_FORM = "http://jabber.org/protocol/admin"
# Control characters: C0 but tab, newline and carriage return (XML cannot carry them), DEL, C1,
# and what is no XML character at all (surrogates, U+FFFE/U+FFFF).
_CONTROL = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f\ud800-\udfff\ufffe\uffff]")
_RECONNECTING = "the chat XMPP connection was lost; reconnecting"
_ROOM_RE = re.compile(r"^s(\d+)-([a-z0-9-]+)$")


class ChatError(RuntimeError):
    """The chat service could not do what was asked (not running, send not confirmed …)."""


class JoinRefused(ChatError):
    """A MUC room refused entry (``condition``: e.g. registration-required: not a member)."""

    def __init__(self, room: str, condition: str) -> None:
        super().__init__(f"{room} refused entry: {condition}")
        self.room = room
        self.condition = condition


@dataclass(frozen=True)
class ChatSettings:
    """Where the chat Prosody listens and how the bridge behaves (env: ``UASTB_CHAT_*``)."""

    enabled: bool = True
    domain: str = "localhost"
    host: str = "127.0.0.1"  # c2s address; "0.0.0.0" lets XMPP clients on the LAN in
    port: int | None = None  # None: a free port (status() tells clients which)
    run_dir: Path | None = None  # None: <portal data_dir>/chat-xmpp
    xmpp_history: int = 50  # messages Prosody replays to a joining XMPP client
    sync_interval_s: float = 1.0
    connect_timeout_s: float = 10.0
    send_timeout_s: float = 5.0
    puppet_linger_s: float = 30.0
    tls: bool = True  # STARTTLS required on every stream (False: plaintext, loopback only)
    tls_cert: Path | None = None  # None: the test bed's self-signed one in <data_dir>/tls
    tls_key: Path | None = None

    @classmethod
    def from_env(cls, env: Mapping[str, str] = os.environ) -> ChatSettings:
        """UASTB_CHAT_XMPP (0/off disables), _DOMAIN, _HOST, _PORT, _DIR, _TLS (0/off: no
        TLS), _TLS_CERT and _TLS_KEY (PEM files; default: a self-signed certificate)."""

        def get(name: str) -> str | None:
            return env.get(f"UASTB_CHAT_{name}") or None

        def off(name: str) -> bool:
            return (get(name) or "1").lower() in {"0", "off", "false", "no"}

        port = get("PORT")
        run_dir, cert, key = get("DIR"), get("TLS_CERT"), get("TLS_KEY")
        return cls(
            enabled=not off("XMPP"),
            domain=get("DOMAIN") or cls.domain,
            host=get("HOST") or cls.host,
            port=int(port) if port else None,
            run_dir=Path(run_dir) if run_dir else None,
            tls=not off("TLS"),
            tls_cert=Path(cert) if cert else None,
            tls_key=Path(key) if key else None,
        )


def body_problem(body: str, max_chars: int = MAX_BODY) -> str | None:
    """Why a chat message body cannot be sent (blank, over ``max_chars`` characters, holding
    control characters), or None when it can. The portal's routes and the chat server apply
    the same rule; a body is refused, never cut."""
    if not body.strip():
        return "an empty message is not sent"
    if len(body) > max_chars:
        return f"a message is at most {max_chars} characters (this one has {len(body)})"
    bad = _CONTROL.search(body)
    if bad is not None:
        return (
            f"control character U+{ord(bad.group()):04X} at position {bad.start()} is not "
            "allowed in a message"
        )
    return None


def xmpp_localpart(name: str) -> str:
    """The XMPP localpart of portal user ``name`` (localparts are case-insensitive)."""
    return name.lower()


def xmpp_password(secret_key: str, user_id: int, name: str, stamp: str = "") -> str:
    """The XMPP password of a portal account:
    base64url(HMAC-SHA256(secret, "xmpp|id|name|stamp"))[:24].

    Derived, not stored: the portal can show it to its owner and log in as them. ``stamp``
    is what changes with the portal password (its stored hash), so a password change gives a
    new XMPP password; a new portal secret or a re-created account (new id) does too."""
    msg = f"uastb-xmpp|{int(user_id)}|{name}|{stamp}".encode()
    digest = hmac.new(secret_key.encode(), msg, hashlib.sha256).digest()
    return base64.urlsafe_b64encode(digest).decode()[:24]


def room_localpart(session_id: int, channel_id: str) -> str:
    """The room localpart of a session channel: ``s<session>-<channel>``."""
    return f"s{int(session_id)}-{channel_id}"


def parse_room(localpart: str) -> tuple[int, str] | None:
    """(session id, channel id) of a room localpart, or None when it is not one of ours."""
    m = _ROOM_RE.match(localpart)
    return (int(m.group(1)), m.group(2)) if m else None


# -- what the portal provides ---------------------------------------------------------------------


class Directory(Protocol):
    """The portal side: accounts, channel tables and message storage (portal.comms_service).

    ``accounts`` and ``store_message`` block (they run in a worker thread); ``channel_ids``
    and ``rights`` are pure and cheap."""

    def accounts(self) -> Mapping[str, tuple[int, str, str]]:
        """Enabled portal accounts with a unique XMPP name: name → (id, role, stamp), the
        stamp changing whenever the account's portal password does."""
        ...

    def channel_ids(self, sess: Any) -> list[str]:
        """The channel ids of training session ``sess``."""
        ...

    def rights(self, sess: Any, user: str, role: str, channel_id: str) -> tuple[bool, bool]:
        """(may listen, may talk) of ``user`` on a channel of ``sess``."""
        ...

    def store_message(self, sid: int, channel: str, sender: str, body: str, via: str) -> dict:
        """Persist a message; the stored row as a dict with at least id, session, channel."""
        ...


# -- XMPP clients ---------------------------------------------------------------------------------


class _Client(PolicyClient):
    """A client of the chat Prosody with MUC support, kept connected by the one reconnect
    policy (comms.reconnect) once started, secured by ``tls`` (comms.clienttls: STARTTLS
    required, trusting the server's own certificate; or plaintext when it runs without TLS)."""

    def __init__(self, jid: str, password: str, tls: ClientTls | None = None) -> None:
        tls = tls or ClientTls()
        super().__init__(jid, password, plugin_config=tls.plugin_config())
        tls.apply(self)
        self.use_ipv6 = False
        self.register_plugin("xep_0045")
        self.joined: set[str] = set()  # bare room JIDs we are in
        self.kept: KeptConnection | None = None
        self.add_event_handler("session_start", self._on_session_start)
        self.add_event_handler("disconnected", self._on_disconnected)

    @property
    def muc(self) -> Any:
        return self.plugin["xep_0045"]

    @property
    def online(self) -> bool:
        return self.kept is not None and self.kept.online

    def _on_session_start(self, _event: object) -> None:
        self.send_presence()

    def _on_disconnected(self, _event: object) -> None:
        self.joined.clear()  # the server forgot us: every room is joined again

    async def start(
        self,
        host: str,
        port: int,
        timeout_s: float,
        on_up: Callable[[], None] | None = None,
        on_down: Callable[[], None] | None = None,
    ) -> None:
        """Connect, authenticate and send presence (then stay connected until ``close``);
        ChatError when the first session does not start in ``timeout_s``."""
        self.kept = KeptConnection(self, host, port, on_up=on_up, on_down=on_down)
        try:
            await self.kept.start(timeout_s)
        except ConnectionError as exc:
            raise ChatError(str(exc)) from None

    async def join(self, room: str, nick: str, timeout_s: float) -> None:
        """Enter ``room`` as ``nick`` (no history replay); JoinRefused when the room says no.

        (Prosody's refusal carries no MUC payload, so slixmpp's join_muc_wait would not see
        it and wait out its timeout: the generic presence_error is watched as well.)"""
        if room in self.joined:
            return
        refused: asyncio.Future = asyncio.get_running_loop().create_future()

        def on_error(pr: Any) -> None:
            if pr["from"].bare == room and not refused.done():
                refused.set_exception(JoinRefused(room, pr["error"]["condition"]))

        self.add_event_handler("presence_error", on_error)
        joining = asyncio.ensure_future(
            self.muc.join_muc_wait(JID(room), nick, maxstanzas=0, timeout=timeout_s)
        )
        try:
            done, _ = await asyncio.wait(
                {joining, refused}, timeout=timeout_s, return_when=asyncio.FIRST_COMPLETED
            )
            if not done:
                raise ChatError(f"no answer from {room} within {timeout_s} s")
            (done.pop()).result()
        finally:
            self.del_event_handler("presence_error", on_error)
            joining.cancel()
            if not refused.done():
                refused.cancel()
        self.joined.add(room)

    async def close(self) -> None:
        """Disconnect, stop reconnecting and end every task of the stream. Idempotent."""
        if self.kept is not None:
            await self.kept.stop()


class Puppet(_Client):
    """A portal user's own XMPP session, through which the HCI speaks in the rooms."""

    def __init__(self, jid: str, password: str, nick: str, tls: ClientTls | None = None) -> None:
        super().__init__(f"{jid}/{PUPPET_RESOURCE}", password, tls)
        self.nick = nick
        self.refs = 0
        self.linger: asyncio.TimerHandle | None = None
        self.add_event_handler("groupchat_presence", self._on_presence)

    def _on_presence(self, pr: Any) -> None:
        if pr["type"] == "unavailable" and pr["from"].resource == self.nick:
            self.joined.discard(pr["from"].bare)  # left, kicked or membership revoked


class Bridge(_Client):
    """The portal's account in every room: owner, keeper of affiliations, message recorder."""

    def __init__(
        self,
        jid: str,
        password: str,
        on_message: Callable[..., None],
        tls: ClientTls | None = None,
    ) -> None:
        super().__init__(jid, password, tls)
        self.register_plugin("xep_0004")
        self.register_plugin("xep_0050")
        self.on_message = on_message
        self.on_occupant: Callable[[str], None] | None = None
        self.occupants: dict[str, dict[str, tuple[str, str]]] = {}  # room → nick → (jid, role)
        self.members: dict[str, set[str]] = {}  # room → bare JIDs affiliated "member"
        self.voices: dict[str, set[str]] = {}  # room → bare JIDs on the voice list
        self.add_event_handler("groupchat_message", self._on_groupchat)
        self.add_event_handler("groupchat_presence", self._on_presence)

    def _on_presence(self, pr: Any) -> None:
        room, nick = pr["from"].bare, pr["from"].resource
        people = self.occupants.setdefault(room, {})
        if pr["type"] == "unavailable":
            people.pop(nick, None)
            return
        people[nick] = (JID(pr["muc"]["jid"]).bare, pr["muc"]["role"])
        if self.on_occupant is not None and nick != BRIDGE_NICK:
            self.on_occupant(room)

    def _on_groupchat(self, msg: Any) -> None:
        room, nick = msg["from"].bare, msg["from"].resource
        if not nick or nick == BRIDGE_NICK or msg.get_plugin("delay", check=True) is not None:
            return
        real, _role = self.occupants.get(room, {}).get(nick, ("", ""))
        self.on_message(room, nick, real, msg["body"], msg["id"])

    async def ensure_room(self, room: str, timeout_s: float) -> None:
        """Join (creating it if needed) and learn its member list once."""
        if room in self.joined:
            return
        await self.join(room, BRIDGE_NICK, timeout_s)
        found = await self.muc.get_affiliation_list(room, "member", timeout=timeout_s)
        self.members[room] = {JID(j).bare for j in found}

    async def set_members(self, room: str, want: set[str], timeout_s: float) -> None:
        """Make the room's member list ``want`` (bare JIDs); the others lose membership (and
        Prosody removes them from the members-only room)."""
        have = set(self.members.get(room, set()))
        delta = [(j, "member") for j in sorted(want - have)]
        delta += [(j, "none") for j in sorted(have - want)]
        for jid, affiliation in delta:  # Prosody 0.12 applies one item per muc#admin iq
            await self.muc.set_affiliation(room, affiliation, jid=jid, timeout=timeout_s)
            if affiliation == "member":
                have.add(jid)
            else:
                have.discard(jid)
        self.members[room] = have

    async def set_voices(self, room: str, want: set[str], timeout_s: float) -> None:
        """Make the room's voice list ``want`` (bare JIDs of members who may talk): the server
        gives a member voice at the moment of joining only if listed, and changes the roles of
        occupants at once when the list changes (mod_uastb_chat)."""
        if self.voices.get(room) == want:
            return
        form = self.plugin["xep_0004"].make_form(ftype="submit")
        form.add_field(
            var="FORM_TYPE", ftype="hidden", value="http://jabber.org/protocol/muc#roomconfig"
        )
        form.add_field(var=VOICE_FIELD, ftype="jid-multi", value=sorted(want))
        await self.muc.set_room_config(room, form, timeout=timeout_s)
        self.voices[room] = set(want)

    async def admin_command(self, command: str, fields: dict[str, Any], timeout_s: float) -> None:
        """Run the server's XEP-0133 admin command ``command`` (e.g. ``delete-user``) with the
        form ``fields``; ChatError with the server's note when it does not complete."""
        adhoc, server = self.plugin["xep_0050"], JID(self.boundjid.domain)
        node = _ADMIN_NODE + command
        try:
            first = await adhoc.send_command(server, node, action="execute", timeout=timeout_s)
            form = self.plugin["xep_0004"].make_form(ftype="submit")
            form.add_field(var="FORM_TYPE", ftype="hidden", value=_ADMIN_FORM)
            for var, value in fields.items():
                form.add_field(var=var, value=value)
            done = await adhoc.send_command(
                server,
                node,
                action="complete",
                payload=form,
                sessionid=first["command"]["sessionid"],
                timeout=timeout_s,
            )
        except (IqError, IqTimeout) as exc:
            raise ChatError(f"the chat server's {command} failed: {exc}") from None
        note = done["command"]["notes"]
        if done["command"]["status"] != "completed" or any(t == "error" for t, _ in note):
            raise ChatError(f"the chat server's {command} failed: {note}")


# -- the service ----------------------------------------------------------------------------------

_listener_ids = itertools.count(1)


@dataclass
class Listener:
    """A portal connection following a session's channels (a websocket of the HCI)."""

    user: str
    role: str
    deliver: Callable[[dict], None]
    id: int = field(default_factory=lambda: next(_listener_ids))


class ChatService:
    """The test bed's chat: Prosody, bridge, puppets, and the portal's listeners.

    ``sessions()`` returns the live training sessions (id → TrainingSession-like: ``id``,
    ``positions``, ``scenario.uavs``). Without Prosody (not installed, disabled, failed to
    start) the service keeps working inside the portal only — messages persisted and relayed
    among HCI users — and ``status()`` says why XMPP is off."""

    def __init__(
        self,
        directory: Directory,
        secret_key: str,
        sessions: Callable[[], Mapping[int, Any]],
        data_dir: Path,
        settings: ChatSettings | None = None,
        supervisor: Supervisor | None = None,
    ) -> None:
        self.directory = directory
        self.supervisor = supervisor
        self.secret_key = secret_key
        self.sessions = sessions
        self.settings = settings or ChatSettings.from_env()
        self.data_dir = Path(data_dir)
        self.server: ManagedProsody | None = None
        self.bridge: Bridge | None = None
        self.reason = "not started"
        self._puppets: dict[str, Puppet] = {}
        self._provisioned: dict[str, str] = {}  # name → the XMPP password the server has
        self._account_lock = asyncio.Lock()
        self.tls: tlscert.TlsIdentity | None = None
        self.client_tls = ClientTls()
        self._listeners: dict[int, dict[int, Listener]] = {}
        self._pending: dict[str, asyncio.Future] = {}
        self._sync_lock = asyncio.Lock()
        self._sync_wanted = asyncio.Event()
        self._puppet_lock = asyncio.Lock()
        self._tasks: set[asyncio.Task] = set()
        self._sync_task: asyncio.Task | None = None
        self._stopping = False
        self._ids = itertools.count(1)
        self._accounts: dict[str, tuple[int, str, str]] = {}

    # -- life cycle -------------------------------------------------------------------------------
    @property
    def online(self) -> bool:
        """True while messages go through Prosody (the bridge is connected)."""
        return self.bridge is not None and self.bridge.online and not self.reason

    @property
    def muc_domain(self) -> str:
        return f"conference.{self.settings.domain}"

    def status(self) -> dict:
        """Where XMPP clients connect (or why there is no XMPP)."""
        srv = self.server
        return {
            "available": self.online,
            "reason": "" if self.online else self.reason,
            "domain": self.settings.domain,
            "muc_domain": self.muc_domain,
            "host": self.settings.host,
            "port": srv.port if srv is not None and self.online else None,
            "tls": self.tls is not None,
            "fingerprint_sha256": self.tls.fingerprint_sha256 if self.tls is not None else None,
        }

    async def start(self) -> None:
        """Start Prosody and the bridge; on failure log why and run portal-only."""
        s = self.settings
        if not s.enabled:
            self.reason = "XMPP chat is disabled (UASTB_CHAT_XMPP=0): chat is portal-only"
        elif not prosody_available():
            self.reason = "Prosody is not installed (apt-get install prosody): chat is portal-only"
        else:
            try:
                await self._start_xmpp()
            except (ProsodyError, ChatError, OSError, tlscert.TlsError) as exc:
                self.reason = f"the chat XMPP server failed to start ({exc}): chat is portal-only"
                await self._stop_xmpp()
        if self.reason:
            log.warning("comms: %s", self.reason)
        self._sync_task = asyncio.create_task(self._sync_forever(), name="chat-sync")

    def _tls_identity(self) -> tlscert.TlsIdentity:
        """The chat server's certificate: the one given, or the test bed's kept self-signed one
        (DATA/tls, which ``uastb serve --tls-self-signed`` serves the portal with too, so users
        compare one fingerprint), valid for the XMPP domain and the server's addresses."""
        s = self.settings
        if s.tls_cert is not None or s.tls_key is not None:
            if s.tls_cert is None or s.tls_key is None:
                raise tlscert.TlsError("UASTB_CHAT_TLS_CERT and UASTB_CHAT_TLS_KEY go together")
            return tlscert.load(s.tls_cert, s.tls_key)
        names = [*tlscert.default_names(s.host), s.domain]
        return tlscert.kept_self_signed(self.data_dir / "tls", list(dict.fromkeys(names)))

    async def _start_xmpp(self) -> None:
        s = self.settings
        files = None
        if s.tls:
            self.tls = await asyncio.to_thread(self._tls_identity)
            files = TlsFiles(self.tls.cert_path, self.tls.key_path)
            # the bridge and puppets trust exactly this certificate (self-signed or not)
            self.client_tls = ClientTls("required", self.tls.cert_path)
        self.server = ManagedProsody(
            s.run_dir or self.data_dir / "chat-xmpp",
            domain=s.domain,
            port=s.port,
            host=s.host,
            tls=files,
            modules=["adhoc", "admin_adhoc", "uastb_chat"],
            muc_modules=["uastb_chat"],
            options={"uastb_chat_max_body": MAX_BODY},
            admins=[f"{BRIDGE_USER}@{s.domain}"],
            muc_options={
                "restrict_room_creation": True,  # only the bridge (an admin) makes rooms
                "muc_room_default_members_only": True,
                "muc_room_default_moderated": True,
                "muc_room_default_persistent": True,
                "muc_room_default_public": False,
                "muc_room_default_history_length": s.xmpp_history,
            },
            supervisor=self.supervisor,
            on_event=self._on_server_event,
        )
        bridge_pw = xmpp_password(self.secret_key, 0, BRIDGE_USER)
        await self._accounts_on_disk(bridge_pw)
        await self.server.start()
        self.bridge = Bridge(
            f"{BRIDGE_USER}@{s.domain}/bridge", bridge_pw, self._on_room_message, self.client_tls
        )
        self.bridge.on_occupant = self._on_occupant
        await self.bridge.start(
            s.host,
            self.server.port,
            s.connect_timeout_s,
            on_up=self._on_bridge_up,
            on_down=self._on_bridge_down,
        )
        self.reason = ""
        log.info(
            "comms: chat XMPP on %s:%s (%s), %s",
            s.host,
            self.server.port,
            s.domain,
            f"STARTTLS required, certificate SHA-256 {self.tls.fingerprint_sha256}"
            if self.tls is not None
            else "no TLS",
        )

    def _on_server_event(self, event: ChildEvent) -> None:
        """The supervisor's news of the chat Prosody (its thread): after the last failed
        restart chat is portal-only, and says why."""
        if event.kind == "failed":
            self.reason = (
                f"the chat XMPP server could not be restarted ({event.detail}): chat is portal-only"
            )

    def _on_bridge_down(self) -> None:
        if self._stopping or self.bridge is None:
            return
        self.bridge.occupants.clear()
        self.reason = _RECONNECTING

    def _on_bridge_up(self) -> None:
        if self.reason == _RECONNECTING:
            self.reason = ""
        self._sync_wanted.set()  # rooms, members and voices again

    async def stop(self) -> None:
        """Stop the sync loop, the clients and Prosody."""
        self._stopping = True
        if self._sync_task is not None:
            self._sync_task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._sync_task
        for t in list(self._tasks):
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        await self._stop_xmpp()

    async def _stop_xmpp(self) -> None:
        for p in list(self._puppets.values()):
            await p.close()
        self._puppets.clear()
        if self.bridge is not None:
            await self.bridge.close()
            self.bridge = None
        if self.server is not None:
            await self.server.stop()

    def _spawn(self, coro) -> None:
        task = asyncio.create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    # -- accounts ---------------------------------------------------------------------------------
    async def accounts(self) -> dict[str, tuple[int, str, str]]:
        """Reload the portal's enabled accounts (name → (id, role, stamp))."""
        self._accounts = dict(await asyncio.to_thread(self.directory.accounts))
        return self._accounts

    def _password(self, name: str, accounts: Mapping[str, tuple[int, str, str]]) -> str | None:
        """The XMPP password ``name`` should have now, or None when it should have no account."""
        if name not in accounts:
            return None
        user_id, _role, stamp = accounts[name]
        return xmpp_password(self.secret_key, user_id, name, stamp)

    async def _accounts_on_disk(self, bridge_pw: str) -> None:
        """Before the server starts: its accounts are exactly the bridge's and the portal's
        enabled users' with their current passwords (accounts of users disabled, deleted or
        renamed while the test bed was down are removed)."""
        accounts = await self.accounts()
        want = {xmpp_localpart(n): self._password(n, accounts) for n in accounts}
        want[BRIDGE_USER] = bridge_pw
        have = await asyncio.to_thread(self.server.account_names)
        await asyncio.to_thread(self.server.forget_accounts, have - set(want))
        await self.server.register_many(want)
        self._provisioned = {n: want[xmpp_localpart(n)] for n in accounts}

    async def reconcile_accounts(self) -> None:
        """Bring the chat server's accounts in line with the portal's at once: a user whose
        portal password changed gets the new XMPP password, a disabled, deleted or renamed
        one loses the account; either way the server ends their XMPP sessions (XEP-0133 admin
        commands through the bridge) and their HCI puppet is dropped. Without a running
        server the account files are changed directly (nobody can be logged in)."""
        accounts = await self.accounts()
        async with self._account_lock:
            for name, have in list(self._provisioned.items()):
                want = self._password(name, accounts)
                if want == have:
                    continue
                self._drop_puppet_now(name)
                await self._set_account(name, want)
                if want is None:
                    del self._provisioned[name]
                else:
                    self._provisioned[name] = want
                log.info(
                    "comms: XMPP account of %s %s",
                    name,
                    "removed" if want is None else "given its new password",
                )

    async def _set_account(self, name: str, password: str | None) -> None:
        jid, t = self.jid_of(name), self.settings.send_timeout_s
        if self.bridge is not None and self.online:
            try:
                if password is None:
                    await self.bridge.admin_command("delete-user", {"accountjids": [jid]}, t)
                else:
                    fields = {"accountjid": jid, "password": password}
                    await self.bridge.admin_command("change-user-password", fields, t)
                return
            except ChatError as exc:
                log.warning("comms: %s; changing the account file instead", exc)
        if self.server is None:
            return
        if password is None:
            await asyncio.to_thread(self.server.forget_accounts, {xmpp_localpart(name)})
        else:
            await self.server.register(xmpp_localpart(name), password)

    def _drop_puppet_now(self, user: str) -> None:
        p = self._puppets.pop(user, None)
        if p is not None:
            if p.linger is not None:
                p.linger.cancel()
            self._spawn(p.close())

    def jid_of(self, name: str) -> str:
        return f"{xmpp_localpart(name)}@{self.settings.domain}"

    def _user_of_jid(self, bare: str) -> str | None:
        local, _, domain = bare.partition("@")
        if domain != self.settings.domain:
            return None
        return next((n for n in self._accounts if xmpp_localpart(n) == local), None)

    async def provision(self, name: str) -> dict:
        """Create (or refresh) ``name``'s XMPP account: its JID and password, and the server."""
        await self.reconcile_accounts()  # reloads the accounts (a password changed just now?)
        accounts = self._accounts
        if name not in accounts:
            raise ChatError(f"no enabled account {name!r} with a unique XMPP name")
        if self.server is None or not self.online:
            raise ChatError(self.reason or "the chat XMPP server is not running")
        pw = self._password(name, accounts)
        async with self._account_lock:
            if self._provisioned.get(name) != pw:
                await self._set_account(name, pw)
                self._provisioned[name] = pw
        return {"jid": self.jid_of(name), "password": pw, **self.status()}

    # -- rooms follow the channel table -----------------------------------------------------------
    def room_jid(self, session_id: int, channel_id: str) -> str:
        return f"{room_localpart(session_id, channel_id)}@{self.muc_domain}"

    def may(self, sess: Any, user: str, role: str, channel_id: str) -> tuple[bool, bool]:
        """(listen, talk) of ``user`` on a channel of ``sess`` (the portal's channel table)."""
        return self.directory.rights(sess, user, role, channel_id)

    async def _sync_forever(self) -> None:
        while True:
            try:
                await self.sync()
            except asyncio.CancelledError:
                raise
            except Exception:
                log.exception("comms: room sync failed")
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._sync_wanted.wait(), self.settings.sync_interval_s)
            self._sync_wanted.clear()

    async def sync(self, only: int | None = None) -> None:
        """Bring the sessions' rooms (members, voices) in line with their channel tables."""
        await self.reconcile_accounts()
        accounts = self._accounts
        if not self.online:
            return
        async with self._sync_lock:
            for sid, sess in list(self.sessions().items()):
                if only is None or sid == only:
                    for channel_id in self.directory.channel_ids(sess):
                        await self._sync_room(sid, sess, channel_id, accounts)

    async def _sync_room(self, sid: int, sess: Any, channel_id: str, accounts: dict) -> None:
        bridge, t = self.bridge, self.settings.send_timeout_s
        room = self.room_jid(sid, channel_id)
        rights = {n: self.may(sess, n, a[1], channel_id) for n, a in accounts.items()}
        await bridge.ensure_room(room, t)
        # voice first: a new member enters with the voice the list gives them, never more
        await bridge.set_voices(room, {self.jid_of(n) for n, r in rights.items() if r[1]}, t)
        await bridge.set_members(room, {self.jid_of(n) for n, r in rights.items() if r[0]}, t)

    def _on_occupant(self, _room: str) -> None:
        self._sync_wanted.set()  # someone entered a room: set their voice soon

    # -- messages ---------------------------------------------------------------------------------
    def subscribe(self, session_id: int, listener: Listener) -> None:
        self._listeners.setdefault(session_id, {})[listener.id] = listener

    def unsubscribe(self, session_id: int, listener: Listener) -> None:
        self._listeners.get(session_id, {}).pop(listener.id, None)

    def _fan_out(self, sess: Any, message: dict) -> None:
        for lst in list(self._listeners.get(message["session"], {}).values()):
            if self.may(sess, lst.user, lst.role, message["channel"])[0]:
                lst.deliver(message)

    def _on_room_message(self, room: str, nick: str, real: str, body: str, msg_id: str) -> None:
        parsed = parse_room(JID(room).user)
        sess = self.sessions().get(parsed[0]) if parsed else None
        if sess is None or not body:
            return
        sid, channel = parsed
        name = self._user_of_jid(real) if real else None
        account = self._accounts.get(name) if name else None
        if account is None or not self.may(sess, name, account[1], channel)[1]:
            log.warning(
                "comms: dropped a message in %s from %s (%s): may not talk", room, nick, real
            )
            return
        problem = body_problem(body)
        if problem is not None:  # the server refuses these: only an older server lets one by
            log.warning("comms: dropped a message in %s from %s: %s", room, nick, problem)
            return
        via = "portal" if msg_id in self._pending else "xmpp"
        self._spawn(self._record(sess, sid, channel, name, body, via, msg_id))

    async def _record(self, sess, sid, channel, sender, body, via, msg_id) -> None:
        store = self.directory.store_message
        message = await asyncio.to_thread(store, sid, channel, sender, body, via)
        self._fan_out(sess, message)
        waiter = self._pending.pop(msg_id, None)
        if waiter is not None and not waiter.done():
            waiter.set_result(message)

    async def post(self, sess: Any, user: str, channel: str, body: str) -> dict:
        """``user`` says ``body`` on ``channel`` (the caller checked the talk right): the stored
        message. It goes through the user's own XMPP account while the chat server runs.
        ValueError (nothing sent) for a body ``body_problem`` refuses."""
        problem = body_problem(body)
        if problem is not None:
            raise ValueError(problem)
        body = body.strip()
        if not self.online:
            store = self.directory.store_message
            message = await asyncio.to_thread(store, sess.id, channel, user, body, "portal")
            self._fan_out(sess, message)
            return message
        await self.sync(only=sess.id)  # the membership of a seat just taken
        puppet = await self.acquire(user)
        try:
            return await self._say(puppet, self.room_jid(sess.id, channel), user, body)
        finally:
            self.release(user)

    async def _say(self, puppet: Puppet, room: str, nick: str, body: str) -> dict:
        await puppet.join(room, nick, self.settings.send_timeout_s)
        msg = puppet.make_message(mto=room, mbody=body, mtype="groupchat")
        msg_id = f"hci-{next(self._ids)}-{os.urandom(4).hex()}"
        msg["id"] = msg_id
        waiter = asyncio.get_running_loop().create_future()
        self._pending[msg_id] = waiter
        msg.send()
        try:
            return await asyncio.wait_for(waiter, self.settings.send_timeout_s)
        except TimeoutError:
            raise ChatError("the chat server did not confirm the message") from None
        finally:
            self._pending.pop(msg_id, None)

    # -- puppets ----------------------------------------------------------------------------------
    async def acquire(self, user: str) -> Puppet:
        """The user's connected puppet (made on first use), held until ``release``. A puppet
        whose connection dropped is not made anew: its own reconnect loop brings it back,
        and this waits for that (ChatError after ``connect_timeout_s``)."""
        async with self._puppet_lock:
            p = self._puppets.get(user)
            if p is None:
                creds = await self.provision(user)
                p = Puppet(creds["jid"], creds["password"], nick=user, tls=self.client_tls)
                await p.start(self.settings.host, self.server.port, self.settings.connect_timeout_s)
                self._puppets[user] = p
            p.refs += 1
            if p.linger is not None:
                p.linger.cancel()
                p.linger = None
        try:
            await p.kept.wait_online(self.settings.connect_timeout_s)
        except (TimeoutError, ConnectionError):
            self.release(user)
            raise ChatError(f"{user}'s XMPP session is not back yet; try again") from None
        return p

    async def hold(self, user: str) -> bool:
        """``acquire`` when the chat server runs, so the user's first message is quick; False
        (nothing held) when it does not or the login fails."""
        if not self.online:
            return False
        try:
            await self.acquire(user)
        except (ChatError, OSError) as exc:
            log.warning("comms: no XMPP session for %s: %s", user, exc)
            return False
        return True

    def release(self, user: str) -> None:
        """Drop a hold on the user's puppet; it logs out after ``puppet_linger_s`` unheld."""
        p = self._puppets.get(user)
        if p is None:
            return
        p.refs = max(0, p.refs - 1)
        if p.refs == 0 and p.linger is None:
            loop = asyncio.get_running_loop()
            p.linger = loop.call_later(self.settings.puppet_linger_s, self._drop_puppet, user, p)

    def _drop_puppet(self, user: str, p: Puppet) -> None:
        if self._puppets.get(user) is p and p.refs == 0:
            del self._puppets[user]
            self._spawn(p.close())
