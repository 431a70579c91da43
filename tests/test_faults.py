"""Crash tolerance of a running `uastb serve` (a real process with its real Prosody children): each
child killed with SIGKILL under it, the portal answering /api/health all along, and what comes
back and what is lost checked as a trainee would see it — through the API."""

from __future__ import annotations

import itertools
import os
import signal
import sqlite3
import time

import pytest

from serve_process import HealthProbe, ServeProcess, pid_alive
from uastb.comms.prosody import prosody_available

pytestmark = [
    pytest.mark.timeout(180),
    pytest.mark.skipif(not prosody_available(), reason="needs Prosody (apt-get install prosody)"),
]

SESSION_SERVER = "prosody-session-1-xmpp"
CHAT_SERVER = "prosody-chat-xmpp"
CHAT_ON = {"UASTB_CHAT_XMPP": "1"}  # the suite turns the chat server off by default


def _until(predicate, timeout_s: float, what: str, period_s: float = 0.05) -> float:
    """Poll until ``predicate()`` is truthy; the seconds it took (fails after ``timeout_s``)."""
    t0 = time.monotonic()
    while True:
        if predicate():
            return time.monotonic() - t0
        if time.monotonic() - t0 > timeout_s:
            pytest.fail(f"{what}: not within {timeout_s} s")
        time.sleep(period_s)


@pytest.fixture
def bed(tmp_path):
    serve = ServeProcess(
        tmp_path / "data",
        ["--scenario", "crossing", "--transport", "xmpp", "--time-scale", "2"],
        env=CHAT_ON,
    )
    with serve:
        api = serve.login()
        _until(lambda: serve.pid_of(SESSION_SERVER), 10, "the session's Prosody pid file")
        _until(lambda: api.get("/api/comms/status").json()["xmpp"]["available"], 30, "chat XMPP")
        yield serve, api


def _session(api) -> dict:
    r = api.get("/api/sessions/1")
    r.raise_for_status()
    return r.json()


def _steer(api, heading: float) -> dict:
    r = api.post("/api/sessions/1/uavs/1/steer", json={"heading_deg": heading})
    r.raise_for_status()
    return r.json()[0]


def _frames(data_dir) -> list[float]:
    with sqlite3.connect(data_dir / "recordings" / "session-1.sqlite3") as db:
        return [t for (t,) in db.execute("SELECT t_s FROM frames ORDER BY t_s")]


def test_session_prosody_killed_the_data_link_is_back_and_only_the_outage_is_lost(bed):
    serve, api = bed
    assert _session(api)["data_link"]["up"]
    assert _steer(api, 90)["result"] == "accepted"
    old = serve.pid_of(SESSION_SERVER)
    with HealthProbe(serve.url) as probe:
        killed = time.monotonic()
        os.kill(old, signal.SIGKILL)
        _until(lambda: not _session(api)["data_link"]["up"], 5, "the session saying link down")
        during = _steer(api, 180)
        _until(lambda: _session(api)["data_link"]["up"], 10, "the data link back")
        back_s = time.monotonic() - killed
        after = _steer(api, 270)
    print(
        f"data link back {back_s:.2f} s after kill -9 of its Prosody; /api/health p50 "
        f"{probe.percentile_ms(50):.1f} ms p99 {probe.percentile_ms(99):.1f} ms "
        f"({len(probe.latencies_s)} probes)"
    )
    assert during["result"] == "no_answer" and "data link down since" in during["reason"]
    assert after["result"] == "accepted", after
    assert back_s <= 5.0
    assert probe.failures == []  # the portal answered every probe (each within 2 s)
    new = serve.pid_of(SESSION_SERVER)
    assert new != old and pid_alive(new) and not pid_alive(old)  # restarted, the old reaped
    sess = _session(api)
    assert sess["state"] == "running" and sess["error"] is None
    # the recording went on through the outage: no gap in its frames
    frames = _frames(serve.data_dir)
    assert max(b - a for a, b in itertools.pairwise(frames)) <= 1.0


def test_chat_prosody_killed_chat_is_back_within_5_s(bed):
    serve, api = bed
    old = serve.pid_of(CHAT_SERVER)
    with HealthProbe(serve.url) as probe:
        killed = time.monotonic()
        os.kill(old, signal.SIGKILL)

        def available() -> bool:
            return api.get("/api/comms/status").json()["xmpp"]["available"]

        _until(lambda: not available(), 5, "chat saying it is down", 0.01)
        _until(available, 10, "chat XMPP back")
        back_s = time.monotonic() - killed
        r = api.post("/api/comms/1/channels/all/messages", json={"body": "after the crash"})
    print(
        f"chat back {back_s:.2f} s after kill -9 of its Prosody; /api/health p99 "
        f"{probe.percentile_ms(99):.1f} ms"
    )
    assert back_s <= 5.0
    assert r.status_code == 201, r.text
    assert probe.failures == []
    assert pid_alive(serve.pid_of(CHAT_SERVER)) and not pid_alive(old)


def test_a_data_link_server_that_cannot_be_restarted_puts_the_session_in_error(bed):
    serve, api = bed
    cfg = serve.data_dir / "run" / "sessions" / "session-1-xmpp" / "prosody.cfg.lua"
    cfg.write_text("not lua {{{\n")  # every restart of the session's Prosody now fails
    with HealthProbe(serve.url) as probe:
        os.kill(serve.pid_of(SESSION_SERVER), signal.SIGKILL)
        _until(lambda: _session(api)["state"] == "error", 30, "the session in error")
    sess = _session(api)
    assert "could not be restarted" in sess["error"] and "3 restarts failed" in sess["error"]
    assert probe.failures == []
    (rec,) = [r for r in api.get("/api/sessions/history").json() if r["id"] == 1]
    assert rec["state"] == "error"  # the lobby lists it so
    assert api.get("/api/health").json()["ok"]
    stopped_at = sess["sim_time_s"]
    # an instructor resumes it from its last checkpoint, on a new data-link server
    r = api.post("/api/sessions/1/resume")
    assert r.status_code == 200, r.text
    _until(lambda: _session(api)["data_link"]["up"], 15, "the resumed session's data link")
    assert _steer(api, 45)["result"] == "accepted"
    resumed = _session(api)
    assert resumed["state"] == "running" and resumed["error"] is None
    assert stopped_at - 10.0 <= resumed["sim_time_s"]  # at most one checkpoint period lost


def test_children_die_with_a_killed_server_and_a_new_one_resumes_the_session(bed):
    serve, _api = bed
    children = [serve.pid_of(SESSION_SERVER), serve.pid_of(CHAT_SERVER)]
    assert all(pid_alive(p) for p in children)
    serve.kill()
    _until(lambda: not any(pid_alive(p) for p in children), 5, "the children gone")
    again = ServeProcess(serve.data_dir, [], env=CHAT_ON)  # no new session: resume the old
    with again:
        api = again.login(password=serve.password)
        assert not (serve.data_dir / "run" / "sessions" / "session-1-xmpp").exists()  # stale
        (rec,) = [r for r in api.get("/api/sessions/history").json() if r["id"] == 1]
        assert rec["state"] == "interrupted"  # listed so in the lobby, with its last sim time
        r = api.post("/api/sessions/1/resume")
        assert r.status_code == 200, r.text
        _until(lambda: _session(api)["data_link"]["up"], 15, "the resumed data link")
        assert _steer(api, 0)["result"] == "accepted"  # over its new Prosody, supervised
        assert pid_alive(again.pid_of(SESSION_SERVER))
        _until(lambda: api.get("/api/comms/status").json()["xmpp"]["available"], 30, "chat XMPP")
