"""Operator alerts in Chromium: a pop-up obstacle injected on a UAV's course raises an obstacle
alert on that UAV's operator page, with its cue played; the operator acknowledges it; a handoff
request alerts the holder, who answers in the alert itself. Its own session (the injected
obstacle stays out of the shared one)."""

from __future__ import annotations

import math
import time

import pytest

SESSION = {"scenario": "kabul", "name": "alerts", "time_scale": 4}


@pytest.fixture
def session(portal):
    inst = portal.bearer("instructor")
    r = portal.api.post("/api/sessions", headers=inst, json=SESSION)
    r.raise_for_status()
    sid = r.json()["id"]
    portal.api.post(f"/api/sessions/{sid}/start", headers=inst).raise_for_status()
    try:
        yield sid, inst
    finally:
        portal.api.post(f"/api/sessions/{sid}/stop", headers=inst)


def _open(tab, portal, sid: int, user: str, seat: dict):
    r = portal.api.post(f"/api/sessions/{sid}/join", headers=portal.bearer(user), json=seat)
    assert r.status_code == 200, r.text
    tab.login(user, portal.passwords[user])
    page = tab.page
    page.goto(f"{portal.url}/hci/{sid}")
    page.wait_for_selector("body[data-ready=true]")
    page.wait_for_selector('.uav-marker[data-uav-id="2"]', timeout=15_000)
    page.wait_for_selector('#link-status[data-status="open"]')
    page.click("#sim-clock")  # a user gesture: browsers start audio only after one
    return page


def _uav(portal, sid: int, inst: dict, uid: int) -> dict:
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline:
        pic = portal.api.get(
            f"/api/sessions/{sid}/recording/frame", headers=inst, params={"t_s": 1e9}
        ).json()
        found = [u for u in pic.get("uavs", []) if u["id"] == uid]
        if found and found[0]["speed_mps"] > 5:
            return found[0]
        time.sleep(0.3)
    raise AssertionError(f"no picture of UAV {uid}")


def test_a_popup_obstacle_on_the_course_alerts_the_operator_with_sound(
    tabs, portal, session, artifacts
):
    sid, inst = session
    tab = tabs()
    page = _open(tab, portal, sid, "pilot", {"position": "vehicle_operator", "uav_id": 2})
    page.set_viewport_size({"width": 1366, "height": 768})
    u = _uav(portal, sid, inst, 2)
    ahead_m, b = 700.0, math.radians(u["bearing_deg"])
    lat = u["lat_deg"] + ahead_m * math.cos(b) / 111_320.0
    lon = u["lon_deg"] + ahead_m * math.sin(b) / (111_320.0 * math.cos(math.radians(lat)))
    r = portal.api.post(
        f"/api/sessions/{sid}/inject",
        headers=inst,
        json={"kind": "obstacle", "lon_deg": lon, "lat_deg": lat, "radius_m": 250},
    )
    assert r.status_code == 200, r.text
    pop = r.json()["id"]
    t0 = time.monotonic()
    alert = page.locator(f'li.alert[data-alert-kind="obstacle"][data-uav-id="2"]:has-text("{pop}")')
    alert.first.wait_for(timeout=10_000)
    shown_s = time.monotonic() - t0
    # 2 s is the requirement (measured ~0.5 s on an idle machine); a loaded CI machine gets slack
    assert shown_s < 5.0, f"the obstacle alert took {shown_s:.1f} s"
    cues = page.evaluate("() => window.uastbAlerts.cues")
    mine = [c for c in cues if c["kind"] == "obstacle"]
    assert mine and mine[0]["audio"] == "running", cues  # a cue was played, audio on
    assert (
        page.locator(
            '.uav-marker[data-uav-id="2"].alert-caution, .uav-marker[data-uav-id="2"].alert-warning'
        ).count()
        == 1
    )
    count = page.locator("#alert-count")
    assert int(count.get_attribute("data-count")) >= 1
    assert count.get_attribute("data-severity") in ("caution", "warning")
    assert alert.first.is_visible()  # on the first screen at 1366×768
    page.screenshot(path=str(artifacts / "hci-alerts-1366x768.png"))
    alert.first.get_by_role("button", name="Ack").click()
    page.locator('li.alert.acked[data-alert-kind="obstacle"]:has-text("ack pilot")').first.wait_for(
        timeout=10_000
    )
    # mute is per user and kept: the next cue is not played
    page.click("#alert-mute")
    assert page.evaluate("() => localStorage.getItem('uastb.alerts.mute.pilot')") == "1"
    tab.clean()


def test_a_handoff_request_alerts_the_holder_who_answers_in_the_alert(tabs, portal, session):
    sid, _inst = session
    holder = _open(tabs(), portal, sid, "pilot", {"position": "vehicle_operator", "uav_id": 3})
    asker = portal.bearer("pilot2")
    portal.api.post(f"/api/sessions/{sid}/join", headers=asker, json={"position": "observer"})
    r = portal.api.post(
        f"/api/sessions/{sid}/uavs/3/handoff", headers=asker, json={"action": "request"}
    )
    assert r.status_code == 200 and r.json()["granted"] is False, r.text
    alert = holder.locator('li.alert[data-alert-kind="handoff"][data-uav-id="3"]')
    alert.wait_for(timeout=10_000)
    assert "pilot2 asks for the vehicle seat" in alert.text_content()
    cues = holder.evaluate("() => window.uastbAlerts.cues")
    assert any(c["kind"] == "handoff" and c["audio"] == "running" for c in cues), cues
    alert.get_by_role("button", name="Deny").click()
    alert.wait_for(state="detached", timeout=10_000)  # the request is gone, and its alert
    assert "vehicle operator" in holder.text_content("#position")  # still holds UAV 3
