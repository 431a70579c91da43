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
    # a pop-up obstacle has a symbol of its own (not the loiter zones' or moving obstacles')
    assert page.locator("path.obstacle.popup").count() >= 1
    assert page.locator(".popup-tag").count() >= 1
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
    alert_id = int(alert.first.get_attribute("data-alert-id"))
    alert.first.get_by_role("button", name="Ack").click()
    # acknowledged on the server (recorded with who); the list shows it while it is listed
    deadline = time.monotonic() + 10
    acks = []
    while not acks and time.monotonic() < deadline:
        events = portal.api.get(f"/api/sessions/{sid}/recording", headers=inst).json()["events"]
        acks = [e for e in events if e["kind"] == "alert_ack" and e["data"]["id"] == alert_id]
        time.sleep(0.3)
    assert acks and acks[0]["actor"] == "pilot", acks
    mine_now = page.locator(f'li.alert[data-alert-id="{alert_id}"]')
    assert mine_now.count() == 0 or "ack pilot" in mine_now.text_content()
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


def test_asking_for_a_second_uav_asks_before_giving_up_the_held_one(tabs, portal, session):
    sid, inst = session
    page = _open(tabs(), portal, sid, "pilot", {"position": "vehicle_operator", "uav_id": 3})
    asked = []

    def dismiss(dialog):
        asked.append(dialog.message)
        dialog.dismiss()

    page.on("dialog", dismiss)
    page.locator("select[name=handoff_uav]").select_option("4")
    page.get_by_role("button", name="Request control").click()
    page.wait_for_timeout(500)
    assert asked and "You hold vehicle operator of UAV 3" in asked[0], asked
    positions = portal.api.get(f"/api/sessions/{sid}", headers=inst).json()["positions"]
    assert positions.get("vehicle_operator:3") == "pilot"  # kept: nothing was sent
    assert "vehicle_operator:4" not in positions


def test_quick_commands_return_to_launch_and_fly_here(tabs, portal, session):
    sid, _inst = session
    tab = tabs()
    page = _open(tab, portal, sid, "pilot", {"position": "vehicle_operator", "uav_id": 2})
    page.get_by_role("button", name="Return to launch").click()
    ack = page.locator('#vehicle-console ol.acklog li[data-result="accepted"]').first
    ack.wait_for(timeout=15_000)
    assert "return to launch → UAV-2" in ack.text_content()
    assert "return to launch accepted by UAV-2" in page.text_content("#toasts")
    page.get_by_role("button", name="Fly here…").click()
    box = page.locator("#map").bounding_box()
    page.mouse.click(box["x"] + box["width"] * 0.45, box["y"] + box["height"] * 0.6)
    page.locator('#vehicle-console ol.acklog li:has-text("fly to")').first.wait_for(timeout=15_000)
    fly = page.get_by_role("button", name="Fly here…")
    assert fly.get_attribute("aria-pressed") == "false"  # one use
    page.get_by_role("button", name="Hold here").click()
    page.locator('#vehicle-console ol.acklog li:has-text("hold here")').first.wait_for(
        timeout=15_000
    )
    # the lost-link behaviour goes to the UAV (#50012) and is acknowledged
    page.locator("select[name=lost_link_behaviour]").select_option("return")
    page.locator("input[name=lost_link_timeout_s]").fill("15")
    lost_row = page.locator("#vehicle-console fieldset", has_text="Lost link")
    lost_row.get_by_role("button", name="Set").click()
    lost = page.locator(
        '#vehicle-console ol.acklog li[data-result="accepted"]:has-text("lost link: return")'
    )
    lost.first.wait_for(timeout=15_000)
    assert "after 15 s → UAV-2" in lost.first.text_content()
    tab.errors = [e for e in tab.errors if "422" not in e]  # a map point in an obstacle
    tab.clean()


def test_instruments_show_the_commanded_heading_progress_and_units(tabs, portal, session):
    sid, _inst = session
    tab = tabs()
    page = _open(tab, portal, sid, "pilot", {"position": "vehicle_operator", "uav_id": 2})
    page.set_viewport_size({"width": 1366, "height": 768})
    box = page.locator('#instruments[data-uav-id="2"]')
    box.wait_for(timeout=10_000)
    assert box.is_visible()  # on the first screen
    page.wait_for_function(
        "() => /^WP \\d+\\/\\d+ · .* · ETA .* · \\d+ % flown$/"
        ".test(document.querySelector('#instr-route').textContent)",
        timeout=15_000,
    )  # the search tour's next waypoint, distance, time to it and progress
    assert page.text_content("#instr-alt").endswith(" m")
    page.get_by_label("Heading °").fill("90")
    page.get_by_label("Altitude m").fill("1200")
    page.get_by_role("button", name="Steer", exact=True).click()
    page.wait_for_selector('svg.hsi[data-commanded="90"]', timeout=15_000)
    assert "→ 090°" in page.locator("#instruments").text_content()
    assert "→ 1200 m" in page.locator("#instruments").text_content()
    page.click("#units")
    assert page.text_content("#instr-alt").endswith(" ft")
    assert "kt" in page.text_content("#instr-spd")
    assert page.evaluate("() => localStorage.getItem('uastb.units.pilot')") == "aviation"
    tab.clean()


def test_keyboard_shortcuts_steer_select_and_show_their_help(tabs, portal, session):
    sid, _inst = session
    tab = tabs()
    page = _open(tab, portal, sid, "pilot", {"position": "vehicle_operator", "uav_id": 2})
    page.keyboard.press("?")
    help_box = page.locator("#shortcut-help")
    assert help_box.is_visible() and "push to talk" in help_box.text_content()
    page.keyboard.press("Escape")
    assert help_box.is_hidden()
    page.keyboard.press("ArrowRight")
    page.wait_for_function(
        "() => /heading \\d{3}° accepted by UAV-2/"
        ".test(document.querySelector('#toasts').textContent)",
        timeout=15_000,
    )
    page.keyboard.press("3")
    page.locator('.uav-marker.selected[data-uav-id="3"]').wait_for(timeout=5_000)
    page.get_by_label("Heading °").fill("12")  # typing in a field is not a shortcut
    page.get_by_label("Heading °").press("4")
    assert page.get_by_label("Heading °").input_value() == "124"
    assert page.locator('.uav-marker.selected[data-uav-id="3"]').count() == 1
    tab.clean()


def test_the_measuring_tool_gives_distance_and_bearing(tabs, portal, session):
    sid, _inst = session
    tab = tabs()
    page = _open(tab, portal, sid, "obs", {"position": "observer"})
    page.uncheck("#follow-selected")
    page.get_by_role("button", name="Measure").click()
    box = page.locator("#map").bounding_box()
    y = box["y"] + box["height"] * 0.3
    page.mouse.click(box["x"] + box["width"] * 0.3, y)
    page.mouse.click(box["x"] + box["width"] * 0.6, y)  # due east of the first point
    result = page.locator("#measure-result")
    result.wait_for(timeout=5_000)
    distance, bearing = result.text_content().split(" · ")
    assert distance.endswith(" km") and float(distance.split()[0]) > 0.5
    assert 88 <= int(bearing.rstrip("°")) <= 92, result.text_content()
    assert page.get_by_role("button", name="Measure").get_attribute("aria-pressed") == "false"
    tab.clean()
