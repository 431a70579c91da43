"""The 3D view through the portal's proxy: who gets which scene, and what is refused (no seat,
no credentials, another Origin, a direct connection to the loopback viser server)."""

from __future__ import annotations

import time

import httpx
import pytest
from vizsnap import camera_message
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from uastb.viz.server import Binding, View3DServer

pytestmark = pytest.mark.timeout(60)
PROTO = ["viser-v1.1.1"]


def ws_url(portal, sid: int, kind: str, key: str, token: str | None = None) -> str:
    q = f"?token={token}" if token else ""
    return portal.url.replace("http", "ws") + f"/view3d/{sid}/{kind}/{key}{q}"


def view_of(portal, key: str, timeout_s: float = 10.0, want: str = "/uav/1"):
    viz = portal.app.state.view3d
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        views = [c for c in viz.clients() if c.binding.key == key]
        if views and want in views[0].nodes:
            return views[0]
        time.sleep(0.1)
    raise AssertionError(f"no scene with {want} for view {key}")


class Viewer:
    """A scripted viser client through the proxy (sends the camera message, drains frames)."""

    def __init__(self, url: str, **kw) -> None:
        self.ws = connect(url, subprotocols=PROTO, max_size=None, open_timeout=5, **kw)
        self.ws.send(camera_message())

    def drain(self, seconds: float) -> int:
        n, end = 0, time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                self.ws.recv(timeout=0.2)
                n += 1
            except TimeoutError:
                pass
        return n

    def close(self) -> None:
        self.ws.close()


def cookie_of(portal, name: str) -> str:
    r = portal.api.post("/api/auth/login", json={"name": name, "password": portal.passwords[name]})
    r.raise_for_status()
    return "; ".join(f"{k}={v}" for k, v in r.cookies.items())


def test_viser_binds_loopback_only(portal):
    viz = portal.app.state.view3d
    assert viz.running and viz.viser.get_host() == "127.0.0.1"
    with pytest.raises(ValueError, match="loopback"):
        View3DServer(lambda sid: None, host="0.0.0.0")


def test_page_needs_credentials_and_a_seat(portal):
    sid = portal.session_id
    path = f"/view3d/{sid}/map/key-abcdefgh/"
    assert portal.api.get(path).status_code == 401
    r = portal.api.get(path, headers=portal.bearer("nobody"))
    assert r.status_code == 403 and "no seat" in r.text
    r = portal.api.get(f"/view3d/{sid}/sensor/key-abcdefgh/", headers=portal.bearer("plan"))
    assert r.status_code == 403 and "sensor output" in r.text
    r = portal.api.get(path, headers=portal.bearer("plan"))
    assert r.status_code == 200 and r.text.startswith("<!")
    assert r.headers["x-frame-options"] == "SAMEORIGIN" and len(r.content) > 100_000
    assert (
        portal.api.get("/view3d/999/map/key-abcdefgh/", headers=portal.bearer("obs")).status_code
        == 404
    )
    assert (
        portal.api.get(f"/view3d/{sid}/map/bad/", headers=portal.bearer("obs")).status_code == 404
    )


def test_websocket_refuses_the_unauthenticated_and_other_origins(portal):
    sid = portal.session_id
    with pytest.raises(InvalidStatus):
        connect(ws_url(portal, sid, "map", "anon-view-1"), subprotocols=PROTO, open_timeout=5)
    with pytest.raises(InvalidStatus):  # a valid token, but no seat
        connect(ws_url(portal, sid, "map", "noseat-view", portal.token("nobody")), open_timeout=5)
    cookie = cookie_of(portal, "obs")
    with pytest.raises(InvalidStatus):  # the browser's cookie, sent from another site
        connect(
            ws_url(portal, sid, "map", "csrf-view-1"),
            subprotocols=PROTO,
            open_timeout=5,
            additional_headers={"Cookie": cookie},
            origin="http://evil.example",
        )
    v = Viewer(
        ws_url(portal, sid, "map", "cookie-view-1"),
        additional_headers={"Cookie": cookie},
        origin=portal.url,
    )
    try:
        view = view_of(portal, "cookie-view-1")
        assert view.binding.user == "obs"
    finally:
        v.close()


def test_direct_connections_to_viser_get_nothing(portal):
    viz = portal.app.state.view3d
    before = viz.refused
    url = f"ws://127.0.0.1:{viz.port}/"
    ws = connect(url, subprotocols=PROTO, max_size=None, open_timeout=5)
    ws.send(camera_message())
    with pytest.raises(ConnectionClosed) as info:
        for _ in range(50):
            ws.recv(timeout=1)
    assert info.value.rcvd.code == 4403
    # a real ticket, presented with another Host (a rebinding page), is refused as well
    binding = Binding(portal.session_id, "obs", "map", "direct-view", viz_flags())
    ticket = viz.issue_ticket(binding)
    ws = connect(
        f"{url}t/{ticket}",
        subprotocols=PROTO,
        open_timeout=5,
        additional_headers={"Host": "evil.example"},
    )
    ws.send(camera_message())
    with pytest.raises(ConnectionClosed):
        for _ in range(50):
            ws.recv(timeout=1)
    # and a ticket is single-use
    ws = connect(f"{url}t/{ticket}", subprotocols=PROTO, open_timeout=5)
    ws.send(camera_message())
    with pytest.raises(ConnectionClosed):
        for _ in range(50):
            ws.recv(timeout=1)
    assert viz.refused == before + 3
    assert not [c for c in viz.clients() if c.binding.key == "direct-view"]


def viz_flags():
    from uastb.views.flags import ViewFlags

    return ViewFlags(map=True, sensor=True, truth=False)


def test_each_seat_gets_its_own_scene(portal):
    sid = portal.session_id
    viewers = {
        "plan": Viewer(ws_url(portal, sid, "map", "plan-view-1", portal.token("plan"))),
        "obs": Viewer(ws_url(portal, sid, "map", "obs-view-1", portal.token("obs"))),
        "instructor": Viewer(ws_url(portal, sid, "map", "inst-view-1", portal.token("instructor"))),
    }
    try:
        plan = view_of(portal, "plan-view-1")
        obs = view_of(portal, "obs-view-1", want="/frustums")
        inst = view_of(portal, "inst-view-1", want="/target/T4")
        for v in (plan, obs, inst):
            view_of(portal, v.binding.key, want="/uav/6/label")  # the frame is fully built
            names = set(v.names())
            assert {f"/uav/{i}" for i in range(1, 7)} <= names  # the labels
            assert {"/ground", "/graticule", "/area", "/search/progress", "/obstacle/0"} <= names
            assert "/uavs" in names and v.drawn == (1, 2, 3, 4, 5, 6)  # one batched glyph node
            assert "/uav/1/body" not in names and not [n for n in names if "/trail/" in n]
            assert v.nodes["/uavs"].batched_positions.shape == (6, 3)
        assert not [n for n in plan.names() if n.startswith("/frustum")]  # planners: no sensor
        assert obs.nodes["/frustums"].points.shape[0] % 8 == 0  # 8 segments per UAV
        assert not [n for n in obs.names() if n.startswith("/target/")] or all(
            n in inst.names() for n in obs.names() if n.startswith("/target/")
        )
        truth = {n for n in inst.names() if n.count("/") == 2 and n.startswith("/target/")}
        assert truth == {"/target/T1", "/target/T2", "/target/T3", "/target/T4"}
        assert plan.binding.view.truth is False and inst.binding.view.truth is True
    finally:
        for v in viewers.values():
            v.close()


def test_choosing_a_uav_or_a_session_switches_the_scene(portal):
    sid = portal.session_id
    sop = portal.bearer("sop")
    r = portal.api.put(
        f"/api/sessions/{sid}/view3d/sop-cam-001", headers=sop, json={"kind": "sensor", "uav": 2}
    )
    assert r.status_code == 200 and r.json()["uav"] == 2
    v = Viewer(ws_url(portal, sid, "sensor", "sop-cam-001", portal.token("sop")))
    try:
        view = view_of(portal, "sop-cam-001", want="/uavs")
        deadline = time.monotonic() + 5
        while 2 in view.drawn and time.monotonic() < deadline:
            time.sleep(0.1)
        assert 2 not in view.drawn and 3 in view.drawn  # the camera sits in UAV 2
        assert view.nodes["/uavs"].batched_positions.shape == (len(view.drawn), 3)
        assert not [n for n in view.names() if n.startswith("/uav/")]  # no labels in a camera
        r = portal.api.put(
            f"/api/sessions/{sid}/view3d/sop-cam-001",
            headers=sop,
            json={"kind": "sensor", "uav": 3},
        )
        assert r.status_code == 200
        deadline = time.monotonic() + 5
        while 3 in view.drawn and time.monotonic() < deadline:
            time.sleep(0.1)
        assert 3 not in view.drawn and 2 in view.drawn
        state = portal.api.get(
            f"/api/sessions/{sid}/view3d/sop-cam-001?kind=sensor", headers=sop
        ).json()
        assert state["clients"] == 1 and state["sensor"]["uav"] == 3
        assert state["sensor"]["sensor"] in ("eo", "ir")
    finally:
        v.close()
    # another session: its own scene (the crossing scenario has other obstacles and UAVs)
    inst = portal.bearer("instructor")
    r = portal.api.post("/api/sessions", headers=inst, json={"scenario": "crossing"})
    other = r.json()["id"]
    portal.api.post(f"/api/sessions/{other}/start", headers=inst).raise_for_status()
    a = Viewer(ws_url(portal, sid, "map", "inst-sess-a", portal.token("instructor")))
    b = Viewer(ws_url(portal, other, "map", "inst-sess-b", portal.token("instructor")))
    try:
        va, vb = view_of(portal, "inst-sess-a"), view_of(portal, "inst-sess-b", want="/ground")
        time.sleep(0.5)
        assert va.binding.session_id == sid and vb.binding.session_id == other
        assert va.names() != vb.names()
    finally:
        a.close()
        b.close()
        portal.api.post(f"/api/sessions/{other}/stop", headers=inst)


def test_leaving_the_seat_closes_the_view(portal):
    sid = portal.session_id
    v = Viewer(ws_url(portal, sid, "map", "obs2-view-1", portal.token("obs2")))
    view_of(portal, "obs2-view-1")
    portal.api.post(f"/api/sessions/{sid}/leave", headers=portal.bearer("obs2")).raise_for_status()
    with pytest.raises(ConnectionClosed) as info:
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            v.ws.recv(timeout=0.5)
    assert info.value.rcvd is not None and info.value.rcvd.code == 4403
    r = httpx.get(f"{portal.url}/view3d/{sid}/map/obs2-view-1/", headers=portal.bearer("obs2"))
    assert r.status_code == 403
