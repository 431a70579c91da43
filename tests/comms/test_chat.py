"""Session chat on the test bed's Prosody: an HCI message (portal websocket) reaches a standard
XMPP client in the channel's MUC room and the reverse, messages persist in SQLite with the
session, unread counts, and rights from the channel table — a user without the right gets a 403
from the portal AND a refusal from the XMPP room; a listen-only user cannot talk in either."""

from __future__ import annotations

import asyncio
import json
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest
from slixmpp import JID, ClientXMPP
from sqlalchemy import select
from websockets.asyncio.client import connect as ws_connect

from bounded import bounded
from portal_server import fast_settings, serving
from uastb.comms import prosody_available
from uastb.comms.chat import (
    BRIDGE_USER,
    ChatSettings,
    parse_room,
    room_localpart,
    xmpp_localpart,
    xmpp_password,
)
from uastb.comms.prosody import render_config
from uastb.portal import security
from uastb.portal.app import create_app
from uastb.portal.comms_service import CommsSettings, VoiceSettings, install_comms
from uastb.portal.db import DB_FILENAME, ChatMessage, Database
from uastb.portal.deps import PortalSettings
from uastb.portal.users_cli import add_user

pytestmark = pytest.mark.timeout(90)

HASHER = security.make_hasher(1, 1024, 1)
USERS = {
    "ina": "instructor",
    "vop": "vehicle_operator",  # seat vehicle_operator:1
    "vop2": "vehicle_operator",  # seat vehicle_operator:2
    "obs": "observer",  # seat observer (listens on operations)
    "plan": "planner",  # seat planner (only "all")
    "pl2": "planner",  # no seat: password change and disabling
    "pl3": "planner",  # no seat: deletion
}
SEATS = {
    "vop": ("vehicle_operator", 1),
    "vop2": ("vehicle_operator", 2),
    "obs": ("observer", None),
    "plan": ("planner", None),
}


def pw(name: str) -> str:
    return f"pw-{name}-12345"


@dataclass
class Bed:
    url: str
    api: httpx.Client
    sid: int
    db: Database
    headers: dict[str, dict[str, str]]

    def xmpp(self, name: str) -> dict:
        r = self.api.get("/api/comms/xmpp-account", headers=self.headers[name])
        assert r.status_code == 200, r.text
        return r.json()


def _wait(pred, timeout_s: float, what: str) -> None:
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout_s:
            pytest.fail(f"{what} not within {timeout_s} s")
        time.sleep(0.05)


@pytest.fixture(scope="module")
def bed(tmp_path_factory) -> Iterator[Bed]:
    """The real portal with install_comms under uvicorn, its chat Prosody, one seated session."""
    if not prosody_available():
        pytest.skip("Prosody is not installed (apt-get install prosody)")
    data = tmp_path_factory.mktemp("chat-portal")
    settings = fast_settings(data, "chat-tests-secret-key-0123456789")
    for name, role in USERS.items():
        add_user(data, name, role, pw(name), HASHER)
    app = create_app(settings)
    install_comms(app, CommsSettings(ChatSettings(sync_interval_s=0.2), VoiceSettings()))
    with serving(app, "chat-portal") as url, httpx.Client(base_url=url, timeout=10) as api:
        headers = {}
        for name in USERS:
            r = api.post("/api/auth/token", data={"username": name, "password": pw(name)})
            r.raise_for_status()
            headers[name] = {"Authorization": f"Bearer {r.json()['access_token']}"}
        r = api.post(
            "/api/sessions",
            headers=headers["ina"],
            json={"scenario": "crossing", "n_uavs": 2, "name": "chat"},
        )
        r.raise_for_status()
        sid = r.json()["id"]
        for name, (position, uav) in SEATS.items():
            body = {"position": position, "uav_id": uav}
            api.post(
                f"/api/sessions/{sid}/join", headers=headers[name], json=body
            ).raise_for_status()

        def online() -> bool:
            return api.get("/api/comms/status", headers=headers["ina"]).json()["xmpp"]["available"]

        _wait(online, 15, "chat XMPP server")
        port = api.get("/api/comms/status", headers=headers["ina"]).json()["xmpp"]["port"]
        CA_FILES[port] = data / "tls" / "cert.pem"
        db = Database(data / DB_FILENAME)
        try:
            yield Bed(url, api, sid, db, headers)
        finally:
            db.dispose()


CA_FILES: dict[int, Path] = {}  # chat server port → its certificate (the test bed's self-signed)


class LoginRefused(Exception):
    """The chat server refused the login."""


class Refused(Exception):
    """The MUC room refused entry; args[0] is the error condition."""


class Xmpp(ClientXMPP):
    """A standard XMPP client (slixmpp with its default settings: STARTTLS, no login in the
    clear) logged in with a portal-provisioned account, trusting the test bed's certificate."""

    def __init__(self, creds: dict, resource: str = "phone") -> None:
        super().__init__(f"{creds['jid']}/{resource}", creds["password"])
        self.ca_certs = CA_FILES[creds["port"]]
        self.use_ipv6 = False
        self.register_plugin("xep_0045")
        self.got: list[tuple[str, str, str]] = []  # (room, nick, body)
        self.direct: list[str] = []  # bodies of chat/normal messages received
        self.errors: list[str] = []
        self.error_texts: list[str] = []
        self.add_event_handler("groupchat_message", self._on_message)
        self.add_event_handler("message", self._on_direct)
        self.add_event_handler("message_error", self._on_error)
        self.creds = creds
        self.ended = asyncio.get_event_loop().create_future()  # set when the stream ends
        self.add_event_handler("disconnected", self._on_disconnected)

    def _on_message(self, msg) -> None:
        self.got.append((msg["from"].bare, msg["from"].resource, msg["body"]))

    def _on_direct(self, msg) -> None:
        if msg["type"] in ("chat", "normal") and msg["body"]:
            self.direct.append(msg["body"])

    def _on_error(self, msg) -> None:
        condition = msg["error"]["condition"]  # (slixmpp does not know RFC 6120's newer ones)
        if not condition:
            tags = [
                c.tag.split("}")[-1] for c in msg["error"].xml if c.tag.split("}")[-1] != "text"
            ]
            condition = tags[0] if tags else ""
        self.errors.append(condition)
        self.error_texts.append(msg["error"]["text"])

    def _on_disconnected(self, _e) -> None:
        if not self.ended.done():
            self.ended.set_result(time.monotonic())

    async def online(self, timeout_s: float = 10.0) -> Xmpp:
        """Log in; LoginRefused when the server refuses the account or the password."""
        started = asyncio.get_running_loop().create_future()
        self.add_event_handler("session_start", lambda _e: started.set_result(True))

        def refused(_e) -> None:
            if not started.done():
                started.set_exception(LoginRefused(self.creds["jid"]))

        self.add_event_handler("failed_all_auth", refused)
        self.connect(self.creds["host"], self.creds["port"])
        try:
            await asyncio.wait_for(started, timeout_s)
        except BaseException:
            self.disconnect()
            raise
        self.send_presence()
        return self

    async def join(self, room: str, nick: str) -> None:
        """Enter the room; Refused(condition) when the room answers with an error presence."""
        answer = asyncio.get_running_loop().create_future()

        def on_presence(pr) -> None:
            if pr["from"].bare == room and not answer.done():
                answer.set_result(pr)

        events = (f"muc::{room}::self-presence", "presence_error")
        for e in events:
            self.add_event_handler(e, on_presence)
        try:
            self.plugin["xep_0045"].join_muc(JID(room), nick, maxhistory="0")
            pr = await asyncio.wait_for(answer, 10)
        finally:
            for e in events:
                self.del_event_handler(e, on_presence)
        if pr["type"] == "error":
            raise Refused(pr["error"]["condition"])

    def say(self, room: str, body: str) -> None:
        self.make_message(mto=room, mbody=body, mtype="groupchat").send()


async def _until(pred, timeout_s: float = 10.0) -> None:
    t0 = time.monotonic()
    while not pred():
        assert time.monotonic() - t0 < timeout_s, "condition not met in time"
        await asyncio.sleep(0.02)


async def _next(ws, kind: str, timeout_s: float = 10.0) -> dict:
    """The next websocket message of type ``kind`` (others skipped)."""

    async def read() -> dict:
        while True:
            m = json.loads(await ws.recv())
            if m["type"] == kind:
                return m

    return await asyncio.wait_for(read(), timeout_s)


def _ws_url(bed: Bed) -> str:
    return bed.url.replace("http", "ws") + f"/api/comms/{bed.sid}/ws"


def _rows(bed: Bed, channel: str) -> list[tuple[str, str, str]]:
    with bed.db.session() as s:
        q = select(ChatMessage).where(
            ChatMessage.session_id == bed.sid, ChatMessage.channel == channel
        )
        return [(m.sender, m.body, m.via) for m in s.scalars(q.order_by(ChatMessage.id))]


# -- pure helpers and config ----------------------------------------------------------------------


def test_xmpp_names_passwords_and_rooms():
    assert xmpp_localpart("Vop.One") == "vop.one"
    p1 = xmpp_password("k" * 32, 7, "vop")
    assert len(p1) == 24 and p1 == xmpp_password("k" * 32, 7, "vop")
    assert p1 != xmpp_password("k" * 32, 8, "vop")  # a re-created account gets a new one
    assert p1 != xmpp_password("j" * 32, 7, "vop")  # and so does a new portal secret
    assert room_localpart(12, "crew-3") == "s12-crew-3"
    assert parse_room("s12-crew-3") == (12, "crew-3")
    assert parse_room("general") is None


def test_chat_config_loads_members_only_muc_and_passes_prosodyctl_check(tmp_path):
    if not prosody_available():
        pytest.skip("Prosody is not installed")
    (tmp_path / "data").mkdir()
    (tmp_path / "certs").mkdir()
    text = render_config(
        tmp_path,
        "localhost",
        15555,
        "127.0.0.1",
        admins=[f"{BRIDGE_USER}@localhost"],
        muc_options={"muc_room_default_members_only": True, "restrict_room_creation": True},
    )
    for must in (
        'admins = { "_bridge@localhost"; }',
        "    muc_room_locking = false",
        "    muc_room_default_members_only = true",
        "    restrict_room_creation = true",
    ):
        assert must in text, must
    cfg = tmp_path / "prosody.cfg.lua"
    cfg.write_text(text)
    check = subprocess.run(
        ["prosodyctl", "--config", str(cfg), "check", "config"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert check.returncode == 0, check.stdout + check.stderr


def test_voice_settings_offer_no_ice_servers_unless_a_turn_server_is_set():
    import base64
    import hashlib
    import hmac

    assert VoiceSettings().rtc_config("vop") == {"iceServers": [], "iceTransportPolicy": "all"}
    env = {"UASTB_TURN_URL": "turn:t.example:3478", "UASTB_TURN_USERNAME": "u"}
    static = VoiceSettings.from_env(env | {"UASTB_TURN_CREDENTIAL": "c"}).rtc_config("vop")
    assert static["iceServers"] == [
        {"urls": ["turn:t.example:3478"], "username": "u", "credential": "c"}
    ]
    env = {
        "UASTB_TURN_URL": "turn:t.example",
        "UASTB_TURN_SECRET": "s3",
        "UASTB_TURN_RELAY_ONLY": "1",
    }
    cfg = VoiceSettings.from_env(env).rtc_config("vop", now_s=1000.0)
    (server,) = cfg["iceServers"]
    assert server["username"] == f"{1000 + 12 * 3600}:vop" and cfg["iceTransportPolicy"] == "relay"
    mac = hmac.new(b"s3", server["username"].encode(), hashlib.sha1).digest()  # coturn REST API
    assert server["credential"] == base64.b64encode(mac).decode()
    assert "s3" not in repr(VoiceSettings.from_env(env))


# -- through the real portal and Prosody ---------------------------------------------------------


@bounded(40)
async def test_hci_message_reaches_xmpp_room_and_the_reverse(bed: Bed):
    room = f"s{bed.sid}-crew-1@conference.localhost"
    ina = await Xmpp(bed.xmpp("ina")).online()  # the instructor on a standard XMPP client
    try:
        await ina.join(room, "ina")
        async with ws_connect(_ws_url(bed), additional_headers=bed.headers["vop"]) as ws:
            hello = await _next(ws, "hello")
            crew = {c["id"]: c for c in hello["channels"]}["crew-1"]
            assert (crew["listen"], crew["talk"], crew["room"]) == (True, True, room)
            t0 = time.monotonic()
            await ws.send(
                json.dumps({"type": "send", "channel": "crew-1", "body": "hdg 270", "ref": 1})
            )
            echo = await _next(ws, "message")
            await _until(lambda: any(b == "hdg 270" for *_, b in ina.got))
            took = time.monotonic() - t0
            assert (echo["sender"], echo["body"], echo["via"]) == ("vop", "hdg 270", "portal")
            assert (await _next(ws, "sent"))["ref"] == 1
            assert (room, "vop", "hdg 270") in ina.got  # from the user's own nick
            print(f"HCI → XMPP room: {took * 1000:.0f} ms (first message: puppet login + join)")

            ina.say(room, "roger, 270")
            back = await _next(ws, "message")
            assert (back["sender"], back["body"], back["via"]) == ("ina", "roger, 270", "xmpp")
            assert back["id"] > echo["id"]
    finally:
        ina.disconnect()
    assert _rows(bed, "crew-1")[-2:] == [
        ("vop", "hdg 270", "portal"),
        ("ina", "roger, 270", "xmpp"),
    ]
    hist = bed.api.get(f"/api/comms/{bed.sid}/channels/crew-1/messages", headers=bed.headers["vop"])
    assert [m["body"] for m in hist.json()][-2:] == ["hdg 270", "roger, 270"]


@bounded(40)
async def test_user_without_the_right_is_refused_by_portal_and_room(bed: Bed):
    base = f"/api/comms/{bed.sid}/channels"
    h2 = bed.headers["vop2"]  # crew of UAV 2, not 1
    r = bed.api.get(f"{base}/crew-1/messages", headers=h2)
    assert r.status_code == 403 and "crew-1" in r.json()["detail"]["reason"]
    assert (
        bed.api.post(f"{base}/crew-1/messages", headers=h2, json={"body": "x"}).status_code == 403
    )
    assert (
        bed.api.get(f"{base}/instructors/messages", headers=bed.headers["vop"]).status_code == 403
    )
    assert bed.api.get(f"{base}/crew-2/messages", headers=h2).status_code == 200
    assert bed.api.get(f"{base}/nope/messages", headers=h2).status_code == 404
    async with ws_connect(_ws_url(bed), additional_headers=h2) as ws:
        hello = await _next(ws, "hello")
        rights = {c["id"]: (c["listen"], c["talk"]) for c in hello["channels"]}
        assert rights["crew-1"] == (False, False) and rights["crew-2"] == (True, True)
        await ws.send(json.dumps({"type": "send", "channel": "crew-1", "body": "x", "ref": 9}))
        err = await _next(ws, "error")
        assert (err["status"], err["ref"]) == (403, 9)
        await ws.send(json.dumps({"type": "voice_join", "channel": "crew-1"}))
        assert (await _next(ws, "error"))["status"] == 403

    crew1 = f"s{bed.sid}-crew-1@conference.localhost"
    ops = f"s{bed.sid}-operations@conference.localhost"
    vop2 = await Xmpp(bed.xmpp("vop2")).online()
    plan = await Xmpp(bed.xmpp("plan")).online()
    try:
        with pytest.raises(Refused) as refused:
            await vop2.join(crew1, "vop2")
        assert refused.value.args[0] == "registration-required"  # members-only room
        with pytest.raises(Refused) as refused:
            await plan.join(ops, "plan")
        assert refused.value.args[0] == "registration-required"
        await plan.join(f"s{bed.sid}-all@conference.localhost", "plan")  # but "all" is open to him
    finally:
        vop2.disconnect()
        plan.disconnect()


@bounded(40)
async def test_listen_only_observer_hears_but_cannot_talk(bed: Bed):
    ops = f"s{bed.sid}-operations@conference.localhost"
    base = f"/api/comms/{bed.sid}/channels/operations/messages"
    obs_h = bed.headers["obs"]
    assert bed.api.get(base, headers=obs_h).status_code == 200
    assert bed.api.post(base, headers=obs_h, json={"body": "x"}).status_code == 403
    obs = await Xmpp(bed.xmpp("obs")).online()
    try:
        visitor = asyncio.get_running_loop().create_future()

        def on_presence(pr) -> None:
            if pr["from"] == JID(f"{ops}/obs") and pr["muc"]["role"] == "visitor":
                if not visitor.done():
                    visitor.set_result(True)

        obs.add_event_handler("groupchat_presence", on_presence)
        await obs.join(ops, "obs")  # a member: may enter …
        await asyncio.wait_for(visitor, 10)  # … and the bridge takes the listener's voice
        obs.say(ops, "can you hear me")
        await _until(lambda: obs.errors)
        assert obs.errors[-1] == "forbidden"  # moderated room: visitors have no voice
        r = bed.api.post(base, headers=bed.headers["vop"], json={"body": "ops check"})
        assert r.status_code == 201 and r.json()["via"] == "portal"
        await _until(lambda: any(b == "ops check" for *_, b in obs.got))
    finally:
        obs.disconnect()
    assert all(body != "can you hear me" for _s, body, _v in _rows(bed, "operations"))


@bounded(30)
async def test_a_listeners_voice_offer_reaches_the_talker_receive_only(bed: Bed):
    """The talk right holds for the audio itself: whatever a listen-only observer's browser
    offers, the portal relays it receive-only, so the operator's side never takes its audio;
    the operator's own offer passes unchanged."""
    offer = "v=0\r\ns=-\r\nm=audio 9 UDP/TLS/RTP/SAVPF 111\r\na=mid:0\r\na=sendrecv\r\n"
    async with (
        ws_connect(_ws_url(bed), additional_headers=bed.headers["obs"]) as obs,
        ws_connect(_ws_url(bed), additional_headers=bed.headers["vop"]) as vop,
    ):
        await _next(obs, "hello")
        await _next(vop, "hello")
        await vop.send(json.dumps({"type": "voice_join", "channel": "operations"}))
        await _next(vop, "voice_joined")
        await obs.send(json.dumps({"type": "voice_join", "channel": "operations"}))
        joined = await _next(obs, "voice_joined")
        (peer,) = [p for p in joined["peers"] if p["user"] == "vop"]
        assert peer["talk"] and joined["you"]
        desc = {"type": "offer", "sdp": offer}
        await obs.send(json.dumps({"type": "rtc", "to": peer["id"], "data": {"sdp": desc}}))
        got = (await _next(vop, "rtc"))["data"]["sdp"]
        assert got["type"] == "offer" and "a=recvonly" in got["sdp"]
        assert "a=sendrecv" not in got["sdp"]
        await vop.send(json.dumps({"type": "rtc", "to": joined["you"], "data": {"sdp": desc}}))
        assert (await _next(obs, "rtc"))["data"]["sdp"]["sdp"] == offer  # a talker's: as sent


@bounded(40)
async def test_unread_counts_and_a_seat_change_moves_room_membership(bed: Bed):
    base = f"/api/comms/{bed.sid}/channels"
    for text in ("one", "two"):
        r = bed.api.post(f"{base}/all/messages", headers=bed.headers["plan"], json={"body": text})
        assert r.status_code == 201
    listed = {c["id"]: c for c in bed.api.get(base, headers=bed.headers["ina"]).json()}
    assert listed["all"]["unread"] >= 2 and listed["instructors"]["talk"]
    last = r.json()["id"]
    assert (
        bed.api.post(
            f"{base}/all/read", headers=bed.headers["ina"], json={"upto": last}
        ).status_code
        == 204
    )
    listed = {c["id"]: c for c in bed.api.get(base, headers=bed.headers["ina"]).json()}
    assert listed["all"]["unread"] == 0
    mine = {c["id"]: c for c in bed.api.get(base, headers=bed.headers["plan"]).json()}
    assert mine["all"]["unread"] == 0  # own messages are never unread
    assert [c for c, v in mine.items() if v["listen"]] == ["all"]

    # vop2 leaves UAV 2's seat for an observer's: Prosody removes them from the crew room
    crew2 = f"s{bed.sid}-crew-2@conference.localhost"
    vop2 = await Xmpp(bed.xmpp("vop2")).online()
    left = asyncio.get_running_loop().create_future()

    def on_presence(pr) -> None:
        if pr["from"].bare == crew2 and pr["type"] == "unavailable" and not left.done():
            left.set_result(time.monotonic())

    vop2.add_event_handler("groupchat_presence", on_presence)
    seat = f"/api/sessions/{bed.sid}/join"
    try:
        await vop2.join(crew2, "vop2")
        t0 = time.monotonic()
        r = bed.api.post(seat, headers=bed.headers["vop2"], json={"position": "observer"})
        r.raise_for_status()
        took = await asyncio.wait_for(left, 10) - t0
        print(f"seat left → removed from the crew room in {took * 1000:.0f} ms")
        r = bed.api.get(f"{base}/crew-2/messages", headers=bed.headers["vop2"])
        assert r.status_code == 403
        again = await Xmpp(bed.xmpp("vop2"), resource="laptop").online()
        try:
            with pytest.raises(Refused):
                await again.join(crew2, "vop2")
        finally:
            again.disconnect()
    finally:
        vop2.disconnect()
        body = {"position": "vehicle_operator", "uav_id": 2}
        bed.api.post(seat, headers=bed.headers["vop2"], json=body).raise_for_status()


def test_without_prosody_chat_stays_in_the_portal(tmp_path):
    """Chat XMPP disabled: a clear reason, and messages still persist and reach the HCI."""
    from fastapi.testclient import TestClient

    settings = PortalSettings(
        data_dir=tmp_path,
        secret_key="s" * 32,
        argon2_time_cost=1,
        argon2_memory_kib=1024,
        argon2_parallelism=1,
    )
    add_user(tmp_path, "ina", "instructor", pw("ina"), HASHER)
    app = create_app(settings)
    install_comms(app, CommsSettings(ChatSettings(enabled=False), VoiceSettings()))
    with TestClient(app) as c:
        r = c.post("/api/auth/token", data={"username": "ina", "password": pw("ina")})
        h = {"Authorization": f"Bearer {r.json()['access_token']}"}
        sid = c.post("/api/sessions", headers=h, json={"scenario": "crossing", "n_uavs": 2}).json()[
            "id"
        ]
        status = c.get("/api/comms/status", headers=h).json()["xmpp"]
        assert not status["available"] and "UASTB_CHAT_XMPP=0" in status["reason"]
        assert c.get("/api/comms/xmpp-account", headers=h).status_code == 503
        with c.websocket_connect(f"/api/comms/{sid}/ws", headers=h) as ws:
            assert ws.receive_json()["type"] == "hello"
            ws.send_json({"type": "send", "channel": "instructors", "body": "note", "ref": "a"})
            got = ws.receive_json()
            assert (got["type"], got["body"], got["via"]) == ("message", "note", "portal")
            assert ws.receive_json()["type"] == "sent"
            # garbage on the wire: a clear error each, and the connection goes on
            for junk in (
                "not json",
                "[1, 2]",
                '{"type": "read", "channel": "instructors", "upto": "abc"}',
                '{"type": "nope"}',
            ):
                ws.send_text(junk)
                err = ws.receive_json()
                assert err["type"] == "error" and err["reason"], (junk, err)
            for junk in (
                '{"type": "read", "channel": "instructors", "upto": 1e30}',
                '{"type": "read", "channel": "instructors", "upto": 100000000000000000000000}',
                '{"type": "send", "channel": "instructors", "body": "   "}',
            ):
                ws.send_text(junk)
                err = ws.receive_json()
                assert err["type"] == "error" and err["status"] == 422, (junk, err)
            ws.send_json({"type": "ping"})
            assert ws.receive_json()["type"] == "pong"
        base = f"/api/comms/{sid}/channels/instructors"
        assert c.post(f"{base}/read", headers=h, json={"upto": 10**30}).status_code == 422
        assert c.get(f"{base}/messages?after_id={10**30}", headers=h).status_code == 422
        assert c.post(f"{base}/messages", headers=h, json={"body": "  "}).status_code == 422
        assert c.get(f"/api/comms/{sid}/channels", headers=h).status_code == 200  # unharmed
        hist = c.get(f"/api/comms/{sid}/channels/instructors/messages", headers=h).json()
        assert [m["body"] for m in hist] == ["note"]


# -- rules the chat server itself enforces (issue 14 item 3) -------------------------------------


def _room(bed: Bed, channel: str) -> str:
    return f"s{bed.sid}-{channel}@conference.localhost"


@bounded(40)
async def test_a_listen_only_member_cannot_speak_even_in_the_write_that_joins(bed: Bed):
    """The reviewers' attack: the join presence and a groupchat message in one write. The
    server decides voice at the moment of joining, so no occupant ever sees the message."""
    ops = _room(bed, "operations")
    ina = await Xmpp(bed.xmpp("ina")).online()
    obs = await Xmpp(bed.xmpp("obs"), resource="raw").online()
    try:
        await ina.join(ops, "ina")
        for i in range(3):
            obs.send_raw(
                f"<presence to='{ops}/obs'><x xmlns='http://jabber.org/protocol/muc'>"
                "<history maxstanzas='0'/></x></presence>"
                f"<message to='{ops}' type='groupchat'><body>sneak {i}</body></message>"
            )
            await _until(lambda i=i: len(obs.errors) > i)
            assert obs.errors[i] == "forbidden"
            obs.send_raw(f"<presence to='{ops}/obs' type='unavailable'/>")
        r = bed.api.post(
            f"/api/comms/{bed.sid}/channels/operations/messages",
            headers=bed.headers["ina"],
            json={"body": "after the sneaks"},
        )
        assert r.status_code == 201
        await _until(lambda: any(b == "after the sneaks" for *_, b in ina.got))
        assert not [b for *_, b in ina.got if b.startswith("sneak")]  # 0 of 3 reached anyone
    finally:
        ina.disconnect()
        obs.disconnect()
    assert not [b for _s, b, _v in _rows(bed, "operations") if b.startswith("sneak")]


@bounded(40)
async def test_the_nickname_is_the_account_name(bed: Bed):
    crew1 = _room(bed, "crew-1")
    vop = await Xmpp(bed.xmpp("vop"), resource="nick").online()
    try:
        for other in ("ina", "instructor", "vop-phone", "_portal"):
            with pytest.raises(Refused) as refused:
                await vop.join(crew1, other)
            assert refused.value.args[0] == "not-acceptable", other
        await vop.join(crew1, "vop")  # their own name: in
    finally:
        vop.disconnect()


@bounded(40)
async def test_direct_and_private_messages_are_refused(bed: Bed):
    crew1 = _room(bed, "crew-1")
    ina = await Xmpp(bed.xmpp("ina"), resource="dm").online()
    vop = await Xmpp(bed.xmpp("vop"), resource="dm").online()
    try:
        vop.make_message(mto=bed.xmpp("ina")["jid"], mbody="psst", mtype="chat").send()
        await _until(lambda: vop.errors)
        assert vop.errors[-1] == "policy-violation" and "channel" in vop.error_texts[-1]
        await ina.join(crew1, "ina")
        await vop.join(crew1, "vop")
        vop.make_message(mto=f"{crew1}/ina", mbody="private", mtype="chat").send()
        await _until(lambda: len(vop.errors) > 1)
        assert vop.errors[-1] == "policy-violation"
        await asyncio.sleep(0.3)
        assert ina.direct == []
    finally:
        ina.disconnect()
        vop.disconnect()


def _login(bed: Bed, name: str, password: str) -> dict[str, str]:
    r = bed.api.post("/api/auth/token", data={"username": name, "password": password})
    r.raise_for_status()
    return {"Authorization": f"Bearer {r.json()['access_token']}"}


@bounded(60)
async def test_xmpp_credentials_follow_the_portal_account_at_once(bed: Bed):
    """A portal password change gives a new XMPP password (the old one and its sessions
    end at once); disabling or deleting an account logs it out of XMPP and refuses it."""
    ina_h = bed.headers["ina"]
    old = bed.xmpp("pl2")
    client = await Xmpp(old, resource="a").online()
    r = bed.api.patch("/api/users/pl2", headers=ina_h, json={"password": "pw-pl2-new-12345"})
    assert r.status_code == 200, r.text
    t0 = time.monotonic()
    await asyncio.wait_for(client.ended, 5)  # the server ended the session
    print(f"password change → XMPP session ended in {(time.monotonic() - t0) * 1000:.0f} ms")
    with pytest.raises(LoginRefused):
        await Xmpp(old, resource="b").online()
    h = _login(bed, "pl2", "pw-pl2-new-12345")
    new = bed.api.get("/api/comms/xmpp-account", headers=h).json()
    assert new["password"] != old["password"]
    client = await Xmpp(new, resource="c").online()
    r = bed.api.patch("/api/users/pl2", headers=ina_h, json={"disabled": True})
    assert r.status_code == 200
    await asyncio.wait_for(client.ended, 5)
    with pytest.raises(LoginRefused):
        await Xmpp(new, resource="d").online()

    gone = bed.xmpp("pl3")
    client = await Xmpp(gone, resource="a").online()
    assert bed.api.delete("/api/users/pl3", headers=ina_h).status_code == 204
    await asyncio.wait_for(client.ended, 5)
    with pytest.raises(LoginRefused):
        await Xmpp(gone, resource="b").online()


@bounded(40)
async def test_bodies_are_refused_whole_never_cut(bed: Bed):
    base = f"/api/comms/{bed.sid}/channels/operations/messages"
    h = bed.headers["ina"]
    t0 = time.monotonic()
    r = bed.api.post(base, headers=h, json={"body": "bell \x07 ring"})
    assert r.status_code == 422 and "U+0007" in r.text and time.monotonic() - t0 < 4.5
    r = bed.api.post(base, headers=h, json={"body": "x" * 4001})
    assert r.status_code == 422 and "at most 4000 characters" in r.text
    r = bed.api.post(base, headers=h, json={"body": "y" * 4000})
    assert r.status_code == 201 and len(r.json()["body"]) == 4000
    async with ws_connect(_ws_url(bed), additional_headers=h) as ws:
        await _next(ws, "hello")
        for body, words in (("\x1b[31mred", "U+001B"), ("z" * 4001, "at most 4000")):
            msg = {"type": "send", "channel": "operations", "body": body, "ref": 5}
            await ws.send(json.dumps(msg))
            err = await _next(ws, "error")
            assert err["status"] == 422 and words in err["reason"], err
    ops = _room(bed, "operations")
    ina = await Xmpp(bed.xmpp("ina"), resource="long").online()
    try:
        await ina.join(ops, "ina")
        ina.say(ops, "w" * 4001)
        ina.say(ops, "c1 \u0085 control")
        await _until(lambda: len(ina.errors) >= 2)
        assert ina.errors[:2] == ["not-acceptable", "not-acceptable"]
        assert "at most 4000 characters (this one has 4001)" in ina.error_texts[0]
    finally:
        ina.disconnect()
    bodies = [b for _s, b, _v in _rows(bed, "operations")]
    assert "y" * 4000 in bodies and not [b for b in bodies if b.startswith("w") or "c1" in b]


@bounded(30)
async def test_the_chat_server_requires_starttls_with_the_test_beds_certificate(bed: Bed):
    from uastb import tlscert

    status = bed.api.get("/api/comms/status", headers=bed.headers["ina"]).json()["xmpp"]
    cert = CA_FILES[status["port"]]
    kept = tlscert.load(cert, cert.with_name("key.pem"))
    assert status["tls"] and status["fingerprint_sha256"] == kept.fingerprint_sha256
    assert "localhost" in kept.names  # the XMPP domain, which clients check
    # what a client sees before TLS: STARTTLS required and no way to log in (no mechanisms)
    reader, writer = await asyncio.open_connection("127.0.0.1", status["port"])
    try:
        writer.write(
            b"<?xml version='1.0'?><stream:stream to='localhost' version='1.0' "
            b"xmlns='jabber:client' xmlns:stream='http://etherx.jabber.org/streams'>"
        )
        seen = b""
        while b"</stream:features>" not in seen:
            seen += await asyncio.wait_for(reader.read(4096), 5)
    finally:
        writer.close()
    assert b"<starttls" in seen and b"<required/>" in seen, seen
    assert b"mechanisms" not in seen, seen
