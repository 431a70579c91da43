"""Transport contract on both implementations, and XMPP-only behaviour against a real Prosody."""

from __future__ import annotations

import asyncio
import logging
import os
import random
import signal
import time
from collections import defaultdict

import pytest
from slixmpp import ClientXMPP

from bounded import bounded
from uastb.comms import MAX_DATAGRAM_BYTES, Transport, XmppConnectError, XmppSettings, XmppTransport
from uastb.comms.xmpp import decode_payload

# -- contract: runs on the in-process bus and on XMPP ---------------------------------------------


@bounded(20)
async def test_bytes_travel_between_two_entities(make_transports, eventually):
    eps = await make_transports(["uav1", "gcs"])
    assert all(isinstance(ep, Transport) for ep in eps.values())
    got: list[tuple[str, bytes]] = []
    eps["gcs"].set_receiver(lambda src, data: got.append((src, data)))
    eps["uav1"].send("gcs", b"\x01\x02hello")
    eps["uav1"].send("gcs", bytearray(b"second"))
    await eventually(lambda: len(got) == 2)
    assert got == [("uav1", b"\x01\x02hello"), ("uav1", b"second")]
    assert eps["uav1"].stats.sent == 2
    assert eps["gcs"].stats.received == 2
    assert eps["gcs"].stats.sent == 0


@bounded(30)
async def test_ten_entity_mesh_delivers_everything_in_order(make_transports, eventually):
    names = [f"uav{i}" for i in range(10)]
    eps = await make_transports(names)
    rounds = 20
    got: dict[str, list[tuple[str, int]]] = defaultdict(list)
    for name, ep in eps.items():
        ep.set_receiver(lambda src, data, me=name: got[me].append((src, int.from_bytes(data))))
    for seq in range(rounds):
        for src in names:
            for dst in names:
                if dst != src:
                    eps[src].send(dst, seq.to_bytes(4) + src.encode())
        await asyncio.sleep(0)
    expected_each = rounds * (len(names) - 1)
    await eventually(lambda: all(len(got[n]) == expected_each for n in names), 10)
    for dst in names:
        for src in names:
            if src != dst:
                seqs = [s >> (8 * len(src)) for s_name, s in got[dst] if s_name == src]
                assert seqs == list(range(rounds)), (src, dst)  # all arrived, FIFO per pair
    assert sum(ep.stats.received for ep in eps.values()) == rounds * 90
    assert all(ep.stats.sent == expected_each for ep in eps.values())


@bounded(20)
async def test_every_byte_value_and_the_size_limit_survive(make_transports, eventually):
    eps = await make_transports(["a", "b"])
    got: list[bytes] = []
    eps["b"].set_receiver(lambda _src, data: got.append(data))
    rng = random.Random(4586)
    payloads = [
        bytes(range(256)),
        bytes(range(255, -1, -1)) * 3,
        b"\x00",
        b"\xff" * 7,
        bytes(rng.getrandbits(8) for _ in range(MAX_DATAGRAM_BYTES)),
    ]
    for p in payloads:
        eps["a"].send("b", p)
    await eventually(lambda: len(got) == len(payloads))
    assert got == payloads
    with pytest.raises(ValueError, match="empty"):
        eps["a"].send("b", b"")
    with pytest.raises(ValueError, match="exceeds"):
        eps["a"].send("b", b"x" * (MAX_DATAGRAM_BYTES + 1))
    with pytest.raises(TypeError):
        eps["a"].send("b", "text")  # type: ignore[arg-type]
    assert eps["a"].stats.sent == len(payloads)


@bounded(20)
async def test_unknown_destination_is_counted_and_stopped_endpoint_loses(
    make_transports, eventually
):
    eps = await make_transports(["a", "b"])
    eps["a"].send("nobody", b"lost in space")
    await eventually(lambda: eps["a"].stats.undeliverable == 1)
    await eps["b"].stop()
    eps["b"].send("a", b"after stop")
    assert eps["b"].stats.lost == 1
    assert eps["b"].stats.sent == 0


# -- XMPP only ------------------------------------------------------------------------------------


def test_decode_payload_rules():
    assert decode_payload("AAEC/w==") == b"\x00\x01\x02\xff"
    for bad in (None, "", "@@@@", "AAE", "AA EC", "=" * 4, "A" * 87384, "A" * 87388):
        assert decode_payload(bad) is None, bad


def _plain_client(jid: str, password: str) -> ClientXMPP:
    client = ClientXMPP(
        jid, password, plugin_config={"feature_mechanisms": {"unencrypted_scram": True}}
    )
    client.enable_plaintext = True
    client.enable_starttls = False
    client.enable_direct_tls = False
    return client


@bounded(20)
async def test_garbage_is_dropped_counted_logged_once_and_harmless(
    prosody, xmpp_entities, eventually, caplog
):
    caplog.set_level(logging.WARNING, logger="uastb.comms.xmpp")
    (victim, friend) = await xmpp_entities(["victim", "friend"])
    got: list[tuple[str, bytes]] = []
    victim.set_receiver(lambda src, data: got.append((src, data)))
    await prosody.register("rogue", "rogue-pw")
    rogue = _plain_client(f"rogue@{prosody.domain}/x", "rogue-pw")
    ready = asyncio.Event()
    rogue.add_event_handler("session_start", lambda _: ready.set())
    rogue.connect(prosody.host, prosody.port)
    await asyncio.wait_for(ready.wait(), 10)
    garbage = ["%%% not base64 %%%", "", "QUJ", "A" * 90_000, "A" * 87_384]  # last: 65538 bytes
    for text in [*garbage, "QUJD"]:
        msg = rogue.make_message(mto=victim.jid, mtype="normal")
        msg["dli"]["data"] = text
        msg.send()
    friend.send("victim", b"still alive")
    await eventually(lambda: len(got) == 2 and victim.stats.dropped_malformed == len(garbage))
    assert sorted(got) == [("friend", b"still alive"), ("rogue", b"ABC")]
    warnings = [r for r in caplog.records if "malformed" in r.getMessage()]
    assert len(warnings) == 1 and "rogue" in warnings[0].getMessage()
    assert victim.online
    await asyncio.wait_for(rogue.disconnect(wait=1.0), 3)
    rogue._run_out_filters.cancel()


@bounded(15)
async def test_wrong_password_gives_a_clear_error(prosody):
    await prosody.register("uav9", "right")
    settings = XmppSettings(port=prosody.port, password_for={"uav9": "wrong"}, start_timeout_s=1.0)
    t = XmppTransport("uav9", settings)
    t0 = time.monotonic()
    with pytest.raises(XmppConnectError, match=r"uav9@localhost/tb.*1.0 s"):
        await t.start()
    assert time.monotonic() - t0 < 3.0
    assert not t.online


@bounded(30)
async def test_killed_server_comes_back_and_everyone_reconnects_within_2_s(
    prosody, xmpp_entities, eventually
):
    loop_errors: list[dict] = []
    asyncio.get_running_loop().set_exception_handler(lambda _loop, ctx: loop_errors.append(ctx))
    names = [f"k{i}" for i in range(5)]
    ts = await xmpp_entities(names)
    got: dict[str, int] = defaultdict(int)
    for t in ts:
        t.set_receiver(lambda _src, _data, me=t.name: got.__setitem__(me, got[me] + 1))
    running = True

    async def pump() -> None:  # every entity sends to the next one at 50 Hz
        seq = 0
        while running:
            for i, t in enumerate(ts):
                t.send(names[(i + 1) % len(ts)], seq.to_bytes(4))
            seq += 1
            await asyncio.sleep(0.02)

    task = asyncio.create_task(pump())
    await eventually(lambda: all(got[n] >= 10 for n in names))
    await prosody.kill()
    await eventually(lambda: not any(t.online for t in ts), 3)
    await asyncio.sleep(2.2)  # outage: sends are refused and counted
    lost = [t.stats.lost for t in ts]
    assert all(n >= 50 for n in lost), lost
    attempts = [t.reconnect_attempts for t in ts]
    assert all(3 <= n <= 6 for n in attempts), attempts  # back-off 0.1, 0.2, 0.4, 0.8, 1 s
    await prosody.start()
    back = prosody.ready_at
    await eventually(lambda: all(t.online for t in ts), 5)
    delays = [t.session_started_at - back for t in ts]
    print(f"reconnect delays after the server's return: {[round(d, 3) for d in delays]} s")
    assert max(delays) <= 2.0, delays
    assert [t.stats.reconnects for t in ts] == [1] * len(ts)
    before = dict(got)
    await eventually(lambda: all(got[n] >= before[n] + 20 for n in names), 5)
    running = False
    await task
    assert loop_errors == []


@bounded(30)
async def test_hung_server_is_detected_by_keepalive_and_recovers(
    prosody, xmpp_entities, eventually
):
    a, b = await xmpp_entities(["h1", "h2"])
    got: list[bytes] = []
    b.set_receiver(lambda _src, data: got.append(data))
    os.kill(prosody.pid, signal.SIGSTOP)
    try:
        took = await eventually(lambda: not a.online and not b.online, 8)
    finally:
        os.kill(prosody.pid, signal.SIGCONT)
    print(f"hung server detected after {took:.2f} s")
    assert 2.0 <= took <= 6.0  # keepalive interval 2 s + timeout 2 s
    a.send("h2", b"during hang")
    assert a.stats.lost == 1
    await eventually(lambda: a.online and b.online, 10)
    a.send("h2", b"after")
    await eventually(lambda: got == [b"after"])
    assert a.stats.reconnects == 1 and b.stats.reconnects == 1
