"""The live-picture hub: fresh pictures at each subscriber's rate, spread phases, role-tailored
frames, slow clients skipped (never delaying others), unsubscription on failure and disconnect."""

from __future__ import annotations

import asyncio
import math
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from uastb.portal.app import create_app
from uastb.portal.db import DB_FILENAME, Database
from uastb.portal.deps import PortalSettings
from uastb.portal.livehub import HubRegistry, LiveHub
from uastb.portal.users_cli import add_user, bootstrap_instructor


class Source:
    """A picture source whose version moves every ``step_s`` (or never, when None)."""

    def __init__(self, step_s: float | None) -> None:
        self.t0 = time.monotonic()
        self.step_s = step_s
        self.built: list[tuple[object, str]] = []
        self.seen = 0

    def version(self) -> int:
        self.seen = 0 if self.step_s is None else int((time.monotonic() - self.t0) / self.step_s)
        return self.seen

    def frame(self, view) -> str:
        """The picture of the version the hub read last (as a session's snapshot: the clock
        moving on between the two calls must not make a frame of another version)."""
        self.built.append((self.seen, view))
        return f"{view}:{self.seen}"


def recorder(out: list):
    async def send(text: str) -> None:
        out.append((time.monotonic(), text))

    return send


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 30))


class Stalls:
    """How long the event loop was held up while a test streamed: a loaded machine deschedules
    the process for 100 ms and more, and the hub skips the due times missed (no burst), so a
    count over a real-time window is short by the frames due in that time."""

    def __init__(self, tick_s: float = 0.005) -> None:
        self.tick_s = tick_s
        self.lost_s = 0.0
        self._task = asyncio.get_running_loop().create_task(self._watch())

    async def _watch(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            t = loop.time()
            await asyncio.sleep(self.tick_s)
            late = loop.time() - t - self.tick_s
            if late > 0.01:
                self.lost_s += late

    def stop(self) -> float:
        self._task.cancel()
        return self.lost_s


def fewest(period_s: float, lost_s: float, window_s: float = 1.0) -> int:
    """The fewest frames a subscriber at ``period_s`` may get in ``window_s`` (first frame
    included): one short of the rate, less those due while the loop was held up, and one more
    when it was (a late send moves the phase on)."""
    n = round(window_s / period_s) - 1
    if lost_s > 0.0:
        n -= math.ceil(lost_s / period_s) + 1
    return n


def test_each_view_gets_its_own_frame_at_its_rate():
    async def main():
        src = Source(0.025)
        hub = LiveHub(src.version, src.frame)
        a, b = [], []
        stalls = Stalls()
        sa = hub.subscribe("observer", 0.1, recorder(a))
        sb = hub.subscribe("planner", 0.05, recorder(b))
        await asyncio.sleep(1.0)
        hub.unsubscribe(sa)
        hub.unsubscribe(sb)
        return a, b, src, stalls.stop()

    a, b, src, lost = run(main())
    assert all(t.startswith("observer:") for _, t in a) and all(
        t.startswith("planner:") for _, t in b
    )
    # 10 Hz and 20 Hz over 1 s (+ the first frame)
    assert fewest(0.1, lost) <= len(a) <= 12 and fewest(0.05, lost) <= len(b) <= 22
    for out in (a, b):
        versions = [int(t.split(":")[1]) for _, t in out]
        assert versions == sorted(versions) and len(set(versions)) == len(versions)  # all fresh
    # one build per view and version, however many sends
    assert len(src.built) == len(set(src.built))


def test_frames_follow_fresh_pictures_closely():
    """A due subscriber gets a new picture within a poll of its publication, not a period later."""

    async def main():
        src = Source(0.025)
        hub = LiveHub(src.version, src.frame, poll_s=0.002)
        got = []
        sub = hub.subscribe("v", 0.1, recorder(got))
        await asyncio.sleep(1.0)
        hub.unsubscribe(sub)
        return src, got

    src, got = run(main())
    ages = [t - (src.t0 + int(text.split(":")[1]) * src.step_s) for t, text in got[1:]]
    assert len(ages) >= 8
    assert sorted(ages)[len(ages) // 2] < 0.012  # median: poll + loop latency, far below 25 ms


def test_a_late_send_is_not_followed_by_the_same_picture_again():
    """The hub's loop stalls past a due time: the late send carries the current picture, and the
    next due time is already near. The next send waits for a newer picture (or a period), instead
    of repeating that one when the grace runs out (the CI failure of stop 12)."""

    async def main():
        seq = [0]
        built = []

        def frame(view) -> str:
            built.append(seq[0])
            return f"{view}:{seq[0]}"

        got = []
        hub = LiveHub(lambda: seq[0], frame, grace_s=0.05)
        sub = hub.subscribe("v", 0.05, recorder(got))  # picture 0 now
        loop = asyncio.get_running_loop()
        due = sub.next_due
        await asyncio.sleep(0)  # the first send completes (the publisher waits: not due yet)
        seq[0] = 1
        hub._pass(due + 0.08, loop)  # 80 ms late: picture 1 goes; next due = due + 50 ms
        await asyncio.sleep(0)
        hub._pass(due + 0.11, loop)  # that due time's grace is over, no newer picture yet
        await asyncio.sleep(0)
        held = list(got)
        seq[0] = 2
        hub._pass(due + 0.115, loop)  # a newer picture: it goes at once
        await asyncio.sleep(0)
        hub.unsubscribe(sub)
        return held, got, built

    held, got, built = run(main())
    assert [t for _, t in held] == ["v:0", "v:1"]
    assert [t for _, t in got] == ["v:0", "v:1", "v:2"]
    assert built == [0, 1, 2]


def test_a_stalled_source_still_streams_at_the_rate():
    async def main():
        src = Source(None)  # a paused session: the picture never changes
        hub = LiveHub(src.version, src.frame, grace_s=0.02)
        got = []
        stalls = Stalls()
        sub = hub.subscribe("v", 0.1, recorder(got))
        await asyncio.sleep(1.0)
        hub.unsubscribe(sub)
        return got, stalls.stop()

    got, lost = run(main())
    assert fewest(0.1, lost) <= len(got) <= 12


def test_subscribers_who_join_together_are_spread_over_the_period():
    async def main():
        src = Source(0.025)
        hub = LiveHub(src.version, src.frame)
        subs = [hub.subscribe("v", 0.1, recorder([])) for _ in range(40)]
        phases = sorted((s.next_due - subs[0].next_due) % 0.1 for s in subs)
        for s in subs:
            hub.unsubscribe(s)
        return phases

    phases = run(main())
    counts = [sum(q * 0.025 <= p < (q + 1) * 0.025 for p in phases) for q in range(4)]
    assert max(counts) <= 12 and min(counts) >= 8  # ≈ 10 per snapshot interval, not 40 in one


def test_a_slow_client_is_skipped_and_does_not_delay_the_others():
    async def main():
        src = Source(0.025)
        hub = LiveHub(src.version, src.frame)
        stuck = asyncio.Event()

        async def never(text: str) -> None:
            await stuck.wait()  # a client whose socket buffer stays full

        stalls = Stalls()
        slow = hub.subscribe("v", 0.1, never)
        fast = [[] for _ in range(5)]
        subs = [hub.subscribe("v", 0.1, recorder(out)) for out in fast]
        await asyncio.sleep(1.0)
        for s in (slow, *subs):
            hub.unsubscribe(s)
        return slow, fast, stalls.stop()

    slow, fast, lost = run(main())
    assert (
        slow.sent == 1 and slow.dropped >= fewest(0.1, lost) - 3
    )  # one send pending, the rest dropped
    # none waited on the slow one: every fast one got (about) the rate, 10 Hz over 1 s
    assert all(fewest(0.1, lost) <= len(out) <= 12 for out in fast)


def test_a_failed_send_ends_the_subscription_and_the_hub():
    async def main():
        src = Source(0.025)
        gone = []
        registry = HubRegistry()
        hub = registry.hub("s", lambda on_empty: LiveHub(src.version, src.frame, on_empty=on_empty))

        async def broken(text: str) -> None:
            raise ConnectionResetError("client went away")

        sub = hub.subscribe("v", 0.1, broken)
        await asyncio.wait_for(sub.closed.wait(), 2)
        await asyncio.sleep(0.05)
        gone.append(registry.all_hubs())
        return sub, hub, gone

    sub, hub, gone = run(main())
    assert isinstance(sub.error, ConnectionResetError) and hub.subscribers == []
    assert gone == [[]]  # the registry forgot the empty hub


class Publisher:
    """A source that publishes from its own thread every ``step_s`` and tells its watchers, as a
    training session does from the simulation thread."""

    def __init__(self, step_s: float) -> None:
        import threading

        self.step_s = step_s
        self.seq = 0
        self.stamps: dict[int, float] = {}
        self.watchers: list = []
        self.built: list[tuple[int, str]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.step_s):
            self.seq += 1
            self.stamps[self.seq] = time.monotonic()
            for notify in tuple(self.watchers):
                notify()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2)

    def version(self) -> int:
        return self.seq

    def frame(self, view) -> str:
        self.built.append((self.seq, view))
        return f"{view}:{self.seq}"

    def watch(self, notify) -> None:
        self.watchers.append(notify)

    def unwatch(self, notify) -> None:
        self.watchers.remove(notify)


def test_a_watched_source_is_followed_without_polling():
    """Told of each publication (from another thread), the hub sends fresh pictures within
    loop latency and wakes about once per publication and due time — it never polls."""

    async def main():
        src = Publisher(0.025)
        hub = LiveHub(src.version, src.frame, poll_s=0.001, watch=src.watch, unwatch=src.unwatch)
        got = [[] for _ in range(4)]
        subs = [hub.subscribe("v", 0.1, recorder(out)) for out in got]
        await asyncio.sleep(1.0)
        watching = len(src.watchers)
        for s in subs:
            hub.unsubscribe(s)
        await asyncio.sleep(0.05)
        src.stop()
        return src, hub, got, watching

    src, hub, got, watching = run(main())
    assert watching == 1 and src.watchers == []  # registered while streaming, removed after
    for out in got:
        assert 8 <= len(out) <= 12
        ages = sorted(t - src.stamps[int(text.split(":")[1])] for t, text in out[1:])
        assert ages[len(ages) // 2] < 0.010  # median: loop latency, not a snapshot interval
    # ~40 publications in 1 s and nothing else: neither polls (hundreds at 1 ms) nor a wake-up
    # per due time (another ~40)
    assert hub.wakeups < 65


def test_watch_needs_unwatch():
    with pytest.raises(ValueError):
        LiveHub(lambda: 0, str, watch=lambda f: None)


# -- through the real app -------------------------------------------------------------------------
@pytest.fixture
def client(tmp_path: Path):
    settings = PortalSettings(
        data_dir=tmp_path, secret_key="k" * 32, throttle_base_delay_s=0.0, throttle_max_delay_s=0.0
    )
    password = bootstrap_instructor(Database(tmp_path / DB_FILENAME))
    for role in ("observer", "planner"):
        add_user(tmp_path, role, role, f"pw-{role}-12345")
    with TestClient(create_app(settings)) as c:
        c.passwords = {"instructor": password, "observer": "pw-observer-12345"}
        c.passwords["planner"] = "pw-planner-12345"
        yield c


def token(client, name: str) -> str:
    r = client.post("/api/auth/token", data={"username": name, "password": client.passwords[name]})
    assert r.status_code == 200, r.text
    return r.json()["access_token"]


def subscribers(client) -> int:
    registry = getattr(client.app.state, "live_hubs", None)
    return 0 if registry is None else sum(len(h.subscribers) for h in registry.all_hubs())


def wait_until(pred, timeout_s: float = 10.0) -> None:
    t0 = time.monotonic()
    while not pred():
        assert time.monotonic() - t0 < timeout_s, "condition not met in time"
        time.sleep(0.02)


def test_clients_of_one_session_share_a_hub_tailored_by_role_and_leave_it(client):
    inst = token(client, "instructor")
    h = {"Authorization": f"Bearer {inst}"}
    sid = client.post(
        "/api/sessions", headers=h, json={"scenario": "crossing", "time_scale": 20}
    ).json()["id"]
    assert client.post(f"/api/sessions/{sid}/start", headers=h).status_code == 200
    url = f"/api/sessions/{sid}/live?rate_hz=10&token="
    for name in ("planner", "observer"):  # trainees watch from a seat
        seat = {"position": name}
        bearer = {"Authorization": f"Bearer {token(client, name)}"}
        assert client.post(f"/api/sessions/{sid}/join", headers=bearer, json=seat).is_success
    with (
        client.websocket_connect(url + inst) as wi,
        client.websocket_connect(url + token(client, "planner")) as wp,
    ):
        pics = {}
        for name, ws in (("instructor", wi), ("planner", wp)):
            for _ in range(30):
                pics[name] = ws.receive_json()
                if pics[name].get("uavs"):
                    break
        assert "truth" in pics["instructor"] and "truth" not in pics["planner"]
        assert all("payload" not in u for u in pics["planner"]["uavs"])
        hubs = client.app.state.live_hubs.all_hubs()
        assert len(hubs) == 1 and len(hubs[0].subscribers) == 2
        sess = client.app.state.sessions.get(sid)
        assert sess.publication.watchers == 1  # the hub is told of each snapshot, no polling
        with client.websocket_connect(url + token(client, "observer")) as wo:
            assert wo.receive_json()["type"] == "picture"  # the current picture at once
            assert subscribers(client) == 3
        wait_until(lambda: subscribers(client) == 2)
    wait_until(lambda: client.app.state.live_hubs.all_hubs() == [])
    assert sess.publication.watchers == 0  # and stops listening when the last client leaves
    client.post(f"/api/sessions/{sid}/stop", headers=h)


def test_a_paused_source_is_not_polled():
    async def main():
        src = Source(None)
        hub = LiveHub(src.version, src.frame, poll_s=0.002, grace_s=0.02, idle_s=0.2)
        got = []
        stalls = Stalls()
        sub = hub.subscribe("v", 0.1, recorder(got))
        await asyncio.sleep(1.0)
        hub.unsubscribe(sub)
        return hub, got, stalls.stop()

    hub, got, lost = run(main())
    assert fewest(0.1, lost) <= len(got) <= 12
    # polling for 0.2 s (idle_s) costs ~ 0.2 s × (grace / period) / poll ≈ 20 passes; after it
    # the hub wakes about twice per frame, not every poll (which would be ~100 more)
    assert hub.wakeups < 60


def test_a_picture_that_cannot_be_built_ends_the_streams():
    async def main():
        src = Source(0.025)
        calls = [0]

        def frame(view) -> str:
            calls[0] += 1
            if calls[0] > 1:
                raise ValueError("broken picture")
            return src.frame(view)

        hub = LiveHub(src.version, frame)
        got = []
        sub = hub.subscribe("v", 0.1, recorder(got))
        await asyncio.wait_for(sub.closed.wait(), 2)
        return sub, hub, got

    sub, hub, got = run(main())
    assert len(got) == 1 and isinstance(sub.error, ValueError) and hub.subscribers == []
