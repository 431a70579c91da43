"""A 3D view in replay mode through the portal's proxy: it shows the recording at its key's time."""

from __future__ import annotations

import math
import time

import httpx
import pytest
from test_view3d_access import PROTO, Viewer, view_of, ws_url
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from uastb.record.store import Recording

pytestmark = pytest.mark.timeout(60)


def _recorded(portal, min_span_s: float = 12.0) -> Recording:
    path = portal.app.state.sessions.recording_path(portal.session_id)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        if path.is_file():
            rec = Recording(path)
            t0, t1 = rec.span()
            if t1 - t0 >= min_span_s:
                return rec
            rec.close()
        time.sleep(0.2)
    raise AssertionError("the session recorded too little")


def _truth_xy(rec: Recording, t_s: float, uid: int) -> tuple[float, float]:
    _t, snap, _context = rec.frame_at(t_s)
    x, y = snap.truth_xy_m[snap.uav_ids.index(uid)]
    return float(x), float(y)


def _wait_at(view, xy, timeout_s: float = 5.0, tol_m: float = 5.0) -> float:
    deadline = time.monotonic() + timeout_s
    err = math.inf
    while time.monotonic() < deadline:
        glyph = view.uav_position(1)  # UAV 1's instance in the batched /uavs node
        label = view.nodes.get("/uav/1")
        if glyph is not None and label is not None:
            err = math.hypot(glyph[0] - xy[0], glyph[1] - xy[1])
            lx, ly, _lz = label.position  # the label follows (in its turn)
            if max(err, math.hypot(lx - xy[0], ly - xy[1])) < tol_m:
                return err
        time.sleep(0.1)
    raise AssertionError(f"UAV 1 is {err:.1f} m from its recorded position {xy}")


def test_a_replay_view_follows_its_time_and_refuses_the_unauthenticated(portal):
    sid, key = portal.session_id, "replay-view-01"
    rec = _recorded(portal)
    try:
        t0, t1 = rec.span()
        ta, tb = t0 + 4.0, t1 - 1.0
        xa, xb = _truth_xy(rec, ta, 1), _truth_xy(rec, tb, 1)
    finally:
        rec.close()
    assert math.dist(xa, xb) > 50.0  # UAV 1 moved between the two times
    path = f"/api/sessions/{sid}/view3d/{key}"
    # no credentials: refused on the API and on the websocket
    anon = httpx.put(portal.url + path, json={"kind": "map", "replay_t_s": ta}, timeout=10)
    assert anon.status_code == 401
    with pytest.raises(InvalidStatus):
        connect(ws_url(portal, sid, "map", key), subprotocols=PROTO, open_timeout=5)
    # replays have no seats: "nobody" (an observer without a seat) may replay, a planner gets
    # no sensor camera
    who = portal.bearer("nobody")
    r = portal.api.put(
        path, headers=portal.bearer("plan"), json={"kind": "sensor", "replay_t_s": ta}
    )
    assert r.status_code == 403
    r = portal.api.put(path, headers=who, json={"kind": "map", "uav": 1, "replay_t_s": ta})
    assert r.status_code == 200 and r.json()["replay_t_s"] == ta
    assert portal.api.get(f"/view3d/{sid}/map/{key}/", headers=who).status_code == 200
    v = Viewer(ws_url(portal, sid, "map", key, portal.token("nobody")))
    try:
        view = view_of(portal, key)
        assert view.binding.replay and view.binding.view.truth is False
        _wait_at(view, xa)
        r = portal.api.put(path, headers=who, json={"kind": "map", "uav": 1, "replay_t_s": tb})
        assert r.status_code == 200
        _wait_at(view, xb)
        r = portal.api.put(path, headers=who, json={"kind": "map", "uav": 1, "replay_t_s": ta})
        _wait_at(view, xa)  # and back
    finally:
        v.close()
