"""The replay page in Debian's Chromium against the real portal: a recorded crossing session
replayed as an instructor (map, states table equal to the recorded frame, play at 8×,
backwards, the timeline's command and inject, bookmarks, the review hand-out), as an observer
(no bookmark control, no review or exports) and of a session still running (the span grows)."""

from __future__ import annotations

import time
from types import SimpleNamespace

import httpx
import pytest

from portal_server import fast_settings, serving

pytestmark = pytest.mark.timeout(90)

UNLABELLED = """() => [...document.querySelectorAll('input, select, textarea, button')]
  .filter(c => c.type !== 'hidden' && !(c.labels && c.labels.length)
    && !c.getAttribute('aria-label') && !(c.tagName === 'BUTTON' && c.textContent.trim()))
  .map(c => c.name || c.id || c.outerHTML.slice(0, 80))"""

SPY_SOCKETS = """window.__sockets = [];
window.WebSocket = class extends window.WebSocket {
  constructor(...args) { super(...args); window.__sockets.push(this); }
};"""
"""An init script that keeps the page's websockets (to hand one a message it did not get)."""

T_JS = "Number(document.querySelector('#replay-time').dataset.tS)"
"""The replay time the page shows (sim seconds), as a JS expression."""


@pytest.fixture(scope="module")
def recorded(portal):
    """A crossing session at 40×: pilot takes the vehicle seat of UAV 2, a steering command to
    UAV 1 and a wind inject, ~60 s sim, stopped; one instructor bookmark at 20 s.
    Returns (session id, the recording's events)."""
    api, inst = portal.api, portal.bearer("instructor")
    sid = api.post(
        "/api/sessions",
        headers=inst,
        json={"scenario": "crossing", "name": "replay drill", "time_scale": 40},
    ).json()["id"]
    api.post(f"/api/sessions/{sid}/start", headers=inst).raise_for_status()

    def wait_sim(t_s: float) -> None:
        deadline = time.monotonic() + 20
        while api.get(f"/api/sessions/{sid}", headers=inst).json()["sim_time_s"] < t_s:
            assert time.monotonic() < deadline, f"session {sid} did not reach {t_s} s"
            time.sleep(0.05)

    wait_sim(5)
    joined = api.post(
        f"/api/sessions/{sid}/join",
        headers=portal.bearer("pilot"),
        json={"position": "vehicle_operator", "uav_id": 2},
    )
    assert joined.status_code == 200, joined.text
    steer = api.post(f"/api/sessions/{sid}/uavs/1/steer", headers=inst, json={"speed_mps": 25})
    assert steer.status_code == 200 and steer.json()[0]["result"] == "accepted", steer.text
    wind = api.post(
        f"/api/sessions/{sid}/inject", headers=inst, json={"kind": "wind", "east_mps": 3}
    )
    assert wind.status_code == 200, wind.text
    wait_sim(60)
    api.post(f"/api/sessions/{sid}/stop", headers=inst).raise_for_status()
    mark = api.post(
        f"/api/sessions/{sid}/bookmarks", headers=inst, json={"t_s": 20, "label": "briefing"}
    )
    assert mark.status_code == 201, mark.text
    rec = api.get(f"/api/sessions/{sid}/recording", headers=inst).json()
    return sid, rec


def wait_time(page, t_s: float, tol: float = 0.01) -> None:
    page.wait_for_function(f"Math.abs({T_JS} - {t_s}) < {tol}", timeout=5_000)


def seek(page, t_s: float) -> None:
    """Drag the seek bar to t_s (a range input: set its value and fire change)."""
    page.eval_on_selector(
        "#seek",
        "(s, t) => { s.value = String(t); s.dispatchEvent(new Event('change')); }",
        t_s,
    )
    wait_time(page, t_s)


def replay_time(page) -> float:
    return float(page.evaluate(T_JS))


def open_replay(tab, portal, user: str | None, sid: int):
    if user is not None:
        tab.login(user, portal.passwords[user])
    page = tab.page
    page.goto(f"{portal.url}/replay/{sid}")
    page.wait_for_selector("body[data-ready=true]")
    page.wait_for_selector('#link-status[data-status="open"]')
    page.wait_for_selector('.uav-marker[data-uav-id="1"]')
    return page


def states_match_frame(page, frame: dict) -> None:
    """The states table shows the frame's values as the live HCI formats them."""
    for u in frame["uavs"]:
        row = page.locator(f'table.states tr[data-uav-id="{u["id"]}"] td')
        cells = row.all_text_contents()
        assert cells[1] == f"{u['lat_deg']:.5f}", (u["id"], cells)
        assert cells[2] == f"{u['lon_deg']:.5f}", (u["id"], cells)
        assert cells[3] == f"{u['alt_m']:.0f}"
        assert cells[4] == f"{u['bearing_deg']:.0f}".zfill(3)
        assert cells[5] == f"{u['speed_mps']:.1f}"
        assert cells[6] == (u.get("mode_label") or u["mode"])


def test_instructor_replays_seeks_plays_and_bookmarks(tab, portal, recorded, artifacts):
    sid, rec = recorded
    page = tab.page
    tab.login("instructor", portal.passwords["instructor"])
    page.locator(f'[data-session-id="{sid}"] a[data-replay="{sid}"]').click()  # from the lobby
    page.wait_for_url(f"**/replay/{sid}")
    page.wait_for_selector("body[data-ready=true]")
    page.wait_for_selector('#link-status[data-status="open"]')
    page.wait_for_selector('.uav-marker[data-uav-id="4"]')
    assert page.locator(".uav-marker[data-uav-id]").count() == 4
    assert page.locator("[data-truth-uav-id]").count() == 4  # instructors see ground truth
    assert page.evaluate(UNLABELLED) == []
    assert float(page.get_attribute("#seek", "max")) == pytest.approx(rec["span_s"][1])

    # seek: the states table shows the recorded frame at that time
    inst = portal.bearer("instructor")
    for t in (12.3, 30.0, 47.5):
        seek(page, t)
        frame = portal.api.get(
            f"/api/sessions/{sid}/recording/frame", headers=inst, params={"t_s": t}
        ).json()
        shown = "document.querySelector('#replay-time').dataset.frameTS"
        page.wait_for_function(f"{shown} == {frame['replay']['frame_t_s']}")
        states_match_frame(page, frame)

    # frame steps
    seek(page, 30.0)
    page.click("#step-forward")
    wait_time(page, 30.5)  # the next frame (2 Hz), the clock on it
    page.click("#step-back")
    wait_time(page, 30.0)
    page.click("#step-back")
    wait_time(page, 29.5)

    # play at 8× forwards, then backwards
    seek(page, 20.0)
    page.select_option("#speed", "8")
    page.click("#play-toggle")
    page.wait_for_selector('#play-toggle[data-playing="true"]')
    # ~8 s of sim per second of wall: 8 s of sim take about a second (not 4 s as at 2x)
    t0, w0 = replay_time(page), time.monotonic()
    page.wait_for_function(f"{T_JS} > {t0 + 8.0}", timeout=10_000)
    rate = (replay_time(page) - t0) / (time.monotonic() - w0)
    assert rate > 3.0, rate
    page.check("#backwards")
    page.wait_for_selector('body[data-speed="-8"]')
    t1 = replay_time(page)
    page.wait_for_function(f"{T_JS} < {t1 - 3.0}", timeout=10_000)  # and back it goes
    page.click("#play-toggle")
    page.wait_for_selector('#play-toggle[data-playing="false"]')
    page.uncheck("#backwards")
    page.select_option("#speed", "1")

    # the timeline lists the command (with its result) and the inject; clicking seeks there
    # in words: who did what ("pilot took the vehicle seat of UAV 2", not "joined …:2")
    command = page.locator('#timeline-list li[data-kind="command"]')
    assert command.count() == 1
    assert "instructor sent steer (speed 25.0 m/s) → UAV 1 accepted" in command.text_content()
    inject = page.locator('#timeline-list li[data-kind="inject"]')
    assert inject.count() == 1 and "instructor injected wind" in inject.text_content()
    join = page.locator('#timeline-list li[data-kind="join"]')
    assert join.locator(".text").text_content() == "pilot took the vehicle seat of UAV 2"
    echo = page.locator('#timeline-list li[data-kind="sim"]', has_text="inject")
    assert echo.count() == 0  # the world's echo of the inject is not listed twice
    assert page.locator('.seek-marker[data-kind="command"]').count() == 1
    assert page.locator('.seek-marker[data-kind="inject"]').count() == 1
    t_inject = next(e["t_s"] for e in rec["events"] if e["kind"] == "inject")
    t_command = next(e["t_s"] for e in rec["events"] if e["kind"] == "command")
    inject.locator("button").click()
    wait_time(page, t_inject)
    assert "current" in (inject.get_attribute("class") or "")
    command.locator("button").click()
    wait_time(page, t_command)
    page.uncheck("#filter-command")  # the filter hides commands from the list and the bar
    assert command.count() == 0
    assert page.locator('.seek-marker[data-kind="command"]').count() == 0
    page.check("#filter-command")

    # a bookmark at the current time; jumping to it lands there
    seek(page, 42.0)
    page.fill("#bookmark-label", "late turn")
    page.click("#bookmark-add")
    mark = page.locator('#bookmarks li[data-label="late turn"]')
    mark.wait_for()
    seek(page, 5.0)
    mark.locator("button").click()
    wait_time(page, 42.0)
    events = portal.api.get(f"/api/sessions/{sid}/recording", headers=inst).json()["events"]
    assert any(e["kind"] == "bookmark" and e["data"]["label"] == "late turn" for e in events)
    page.wait_for_timeout(300)
    page.screenshot(path=str(artifacts / "replay-instructor.png"))

    # the review hand-out opens with its plots; exports are offered
    page.click("#review-panel summary")
    assert page.get_attribute("#export-csv", "href").endswith("/recording/tracks.csv")
    assert page.get_attribute("#export-kml", "href").endswith("/recording/tracks.kml")
    page.click("#review-load")
    page.wait_for_selector("#review-figures dl.kv")
    with page.expect_popup() as popup:
        page.click("#review-link")
    review = popup.value
    review.wait_for_load_state()
    assert review.locator("img").count() > 0
    review.screenshot(path=str(artifacts / "replay-review.png"), full_page=True)
    page.goto(f"{portal.url}/instructor")  # the instructor page links replay and review
    page.wait_for_selector("body[data-ready=true]")
    assert page.locator(f'a[data-replay="{sid}"]').count() == 1
    assert page.locator(f'a[data-review="{sid}"]').count() == 1
    tab.clean()


def test_observer_jumps_to_bookmarks_but_cannot_add_or_review(tab, portal, recorded, artifacts):
    sid, _rec = recorded
    tab.login("obs", portal.passwords["obs"])
    page = tab.page
    page.add_init_script(SPY_SOCKETS)
    page.locator(f'[data-session-id="{sid}"] a[data-replay="{sid}"]').wait_for()
    page.screenshot(path=str(artifacts / "replay-lobby.png"), full_page=True)
    page = open_replay(tab, portal, None, sid)
    assert page.locator("#bookmark-add, #bookmark-label").count() == 0
    assert page.locator("#review-panel, #review-link, #export-csv, #export-kml").count() == 0
    assert page.locator("[data-truth-uav-id]").count() == 0
    legend = page.locator("#map-legend")  # the map's legend, without ground-truth symbols
    assert legend.locator('[data-legend="footprint"]').count() == 1
    assert legend.locator('[data-legend="target-truth"], [data-legend="ghost"]').count() == 0
    mark = page.locator('#bookmarks li[data-label="briefing"]')
    mark.locator("button").click()
    wait_time(page, 20.0)
    # a frame that cannot be read: no page error, the last good frame stays, a banner says so
    shown = page.evaluate(
        """() => {
          const ws = window.__sockets.find((w) => w.url.includes('/replay'));
          ws.onmessage({ data: '{"replay": {"t_s": NaN' });
          const w = document.querySelector('#picture-warning');
          return [w.hidden, w.textContent, document.querySelector('#link-status').dataset.status];
        }"""
    )
    assert shown[0] is False and "frame unreadable" in shown[1] and shown[2] == "unreadable"
    assert replay_time(page) == pytest.approx(20.0, abs=0.01)
    seek(page, 21.0)  # the next good frame clears it
    page.locator("#picture-warning").wait_for(state="hidden")
    assert page.evaluate(UNLABELLED) == []
    page.screenshot(path=str(artifacts / "replay-observer.png"))
    page.get_by_role("button", name="3D view").click()  # the 3D view on the replay clock
    page.wait_for_selector('#view3d-pane [data-state="open"]', timeout=45_000)
    assert page.get_attribute("#toggle-3d", "aria-pressed") == "true"
    area = page.locator(".map-wrap").bounding_box()
    frame = page.locator("#view3d-pane iframe.view3d-frame").bounding_box()
    assert abs(frame["height"] - area["height"]) <= 2, (frame, area)
    assert not page.locator(".leaflet-control-zoom").is_visible()
    tab.clean()


def test_replay_of_a_running_session_grows(tab, portal, artifacts):
    page = open_replay(tab, portal, "mc", portal.session_id)
    assert page.get_attribute("#replay-badge", "data-live") == "true"
    assert page.locator("#live-link").is_visible()
    first = float(page.get_attribute("#seek", "max"))
    page.wait_for_function(
        f"Number(document.querySelector('#seek').max) > {first + 2}", timeout=8_000
    )
    tab.clean()


def serve(data):
    """A portal on `data` under uvicorn in a thread (stopped on exit): its URL."""
    from uastb.portal.app import create_app

    return serving(create_app(fast_settings(data)), "portal-replay")


def test_replay_of_a_session_from_before_a_restart(browser, tmp_path, artifacts):
    from uastb.portal import security
    from uastb.portal.db import DB_FILENAME, Database
    from uastb.portal.users_cli import bootstrap_instructor

    hasher = security.make_hasher(1, 1024, 1)
    pw = bootstrap_instructor(Database(tmp_path / DB_FILENAME), hasher)
    with serve(tmp_path) as url, httpx.Client(base_url=url, timeout=10) as api:
        tok = api.post("/api/auth/token", data={"username": "instructor", "password": pw})
        inst = {"Authorization": f"Bearer {tok.json()['access_token']}"}
        body = {"scenario": "crossing", "name": "before restart", "time_scale": 40}
        sid = api.post("/api/sessions", headers=inst, json=body).json()["id"]
        api.post(f"/api/sessions/{sid}/start", headers=inst).raise_for_status()
        deadline = time.monotonic() + 20
        while api.get(f"/api/sessions/{sid}", headers=inst).json()["sim_time_s"] < 20:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        api.post(f"/api/sessions/{sid}/stop", headers=inst).raise_for_status()
    with serve(tmp_path) as url:
        context = browser.new_context(viewport={"width": 1280, "height": 800})
        context.set_default_timeout(10_000)
        try:
            page = context.new_page()
            tab = SimpleNamespace(errors=[], foreign=[])
            page.on("console", lambda m: tab.errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: tab.errors.append(f"pageerror: {e}"))
            local = (url, url.replace("http", "ws"), "data:", "blob:")
            page.on(
                "request", lambda r: None if r.url.startswith(local) else tab.foreign.append(r.url)
            )
            page.goto(f"{url}/login")
            page.fill("#name", "instructor")
            page.fill("#password", pw)
            page.click("#login-form button[type=submit]")
            page.wait_for_url("**/lobby")
            page.locator(f'#past-sessions a[data-replay="{sid}"]').click()
            page.wait_for_url(f"**/replay/{sid}")
            page.wait_for_selector("body[data-ready=true]")
            page.wait_for_selector('.uav-marker[data-uav-id="4"]')
            seek(page, 15.0)
            assert page.locator("table.states tr[data-uav-id]").count() == 4
            page.screenshot(path=str(artifacts / "replay-after-restart.png"))
            assert tab.errors == [] and tab.foreign == [], (tab.errors, tab.foreign)
        finally:
            context.close()


DESCRIBE = """async () => {
  const { describe } = await import('/static/js/timeline.js');
  const ev = (kind, actor, data) => describe({ seq: 1, t_s: 1, kind, actor, data }).text;
  return {
    join: ev('join', 'pilot1', { position: 'vehicle_operator:1' }),
    observer: ev('join', 'obs', { position: 'observer:obs' }),
    leave: ev('leave', 'pilot1', { positions: ['sensor_operator:3'] }),
    assign: ev('assign', 'instructor', { user: 'pilot2', position: 'vehicle_operator:4',
      previous: 'pilot1' }),
    asked: ev('handoff_request', 'pilot2', { seat: 'vehicle_operator:6', granted: false,
      holder: 'vop' }),
    free: ev('handoff_request', 'pilot2', { seat: 'vehicle_operator:6', granted: true }),
    grant: ev('handoff_grant', 'vop', { seat: 'vehicle_operator:6', to: 'pilot2',
      previous: 'vop' }),
    deny: ev('handoff_deny', 'vop', { seat: 'sensor_operator:6', to: 'pilot2' }),
    release: ev('handoff_release', 'vop', { seat: 'vehicle_operator:6', previous: 'vop' }),
    emptied: ev('handoff_release', 'instructor', { seat: 'vehicle_operator:6', previous: 'vop' }),
    control: ev('control', null, { moves: [{ uav: 4, station: 0, holder: 'pilot2',
      result: 'granted' }] }),
    state: ev('state', null, { state: 'paused' }),
    scale: ev('time_scale', null, { time_scale: 10 }),
    mode: ev('command', 'pilot1', { type: 'ModeCommand', fields: { mode: 12 },
      answers: { 1: { result: 'accepted' } } }),
    heading: ev('command', 'pilot1', { type: 'SteeringCommand',
      fields: { heading_rad: 0, speed_mps: null, altitude_m: null },
      answers: { 1: { result: 'accepted' } } }),
    chat: ev('chat', 'mc', { channel: 'all', text: 'go' }),
  };
}"""


def test_timeline_describes_every_recorded_kind_in_words(tab, portal):
    """Each kind the server records (sessions.py note(...), sim events) reads as a sentence."""
    page = tab.page
    page.goto(f"{portal.url}/login")
    said = page.evaluate(DESCRIBE)
    assert said == {
        "join": "pilot1 took the vehicle seat of UAV 1",
        "observer": "obs took an observer seat",
        "leave": "pilot1 left the sensor seat of UAV 3",
        "assign": "instructor put pilot2 in the vehicle seat of UAV 4 (pilot1 lost it)",
        "asked": "pilot2 asked for the vehicle seat of UAV 6 (held by vop)",
        "free": "pilot2 asked for the vehicle seat of UAV 6 and took it (it was free)",
        "grant": "vop handed the vehicle seat of UAV 6 to pilot2",
        "deny": "vop refused pilot2 the sensor seat of UAV 6",
        "release": "vop released the vehicle seat of UAV 6",
        "emptied": "instructor emptied the vehicle seat of UAV 6 (vop lost it)",
        "control": "control of UAV 4's vehicle went to pilot2",
        "state": "session paused",
        "scale": "time scale set to ×10 (sim seconds per wall second)",
        "mode": "pilot1 sent mode: loiter here → UAV 1 accepted",
        "heading": "pilot1 sent steer (heading 090°) → UAV 1 accepted",
        "chat": "[all] mc: go",
    }
    tab.clean()
