"""The browser HCI as trainees use it: each role's view, steering that turns the icon on the
map, a route upload drawn on the map, an observer who cannot steer, handoff, the instructor
page — in Debian's Chromium against the real portal, with no console errors."""

from __future__ import annotations

import math
import re
import time
from pathlib import Path

import numpy as np
import pytest

from uastb.autonomy.polygon import points_in_polygon

REPO = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.timeout(120)

UNLABELLED = """() => [...document.querySelectorAll('input, select, textarea')]
  .filter(c => c.type !== 'hidden' && !(c.labels && c.labels.length)
    && !c.getAttribute('aria-label'))
  .map(c => c.name || c.id || c.outerHTML.slice(0, 80))"""

ROLE_SEATS = {
    "instructor": ("instructor", None),
    "mission_commander": ("mc", None),
    "vehicle_operator": ("vop", "vehicle_operator:2"),
    "sensor_operator": ("sop", "sensor_operator:2"),
    "observer": ("obs", "observer"),
    "planner": ("plan", "planner"),
}

# panel id → roles that must see it (every other role must not)
PANELS = {
    "#commander-console": {"instructor", "mission_commander"},
    "#vehicle-console": {"instructor", "mission_commander", "vehicle_operator"},
    "#sensor-console": {"instructor", "mission_commander", "sensor_operator"},
    "#sensor-output": {
        "instructor",
        "mission_commander",
        "vehicle_operator",
        "sensor_operator",
        "observer",
    },
    "#handoff-panel": {"instructor", "mission_commander", "vehicle_operator", "sensor_operator"},
    "#health-panel": set(ROLE_SEATS),
}


def open_hci(tab, portal, user: str, seat: str | None):
    """Log in, take `seat` through the lobby's join buttons (commanders open directly); a seat
    held already is opened, and giving up another seat for it is confirmed."""
    page = tab.page
    tab.login(user, portal.passwords[user])
    card = page.locator(f'[data-session-id="{portal.session_id}"]')

    def accept(dialog):
        dialog.accept()

    page.on("dialog", accept)
    held = card.locator(f'[data-held="{seat}"]')
    if seat is None:
        card.get_by_role("link", name="Open mission command").click()
    elif held.count():
        held.click()
    elif ":" in seat:
        card.locator(f'[data-position="{seat}"] button').click()
    else:
        card.get_by_role("button", name=f"Join as {seat}").click()
    page.wait_for_url(f"**/hci/{portal.session_id}")
    page.remove_listener("dialog", accept)
    page.wait_for_selector("body[data-ready=true]")
    page.wait_for_selector('.uav-marker[data-uav-id="6"]', timeout=10_000)
    page.wait_for_selector('#link-status[data-status="open"]')
    return page


SPY_SOCKETS = """window.__sockets = [];
window.WebSocket = class extends window.WebSocket {
  constructor(...args) { super(...args); window.__sockets.push(this); }
};"""
"""An init script that keeps the page's websockets (to hand one a message it did not get)."""


def acks_text(page, console: str) -> str:
    return " | ".join(page.locator(f"{console} ol.acklog li").all_text_contents())


def icon_bearing(page, uav: int) -> float:
    """The rotation of the UAV's icon on the map (deg), from its SVG transform."""
    style = page.get_attribute(f'.uav-marker[data-uav-id="{uav}"] .uav-glyph', "style") or ""
    m = re.search(r"rotate\(([-\d.]+)deg\)", style)
    assert m, f"no rotation on the icon of UAV {uav}: {style!r}"
    return float(m.group(1)) % 360


def off(a: float, b: float) -> float:
    return abs((a - b + 180) % 360 - 180)


IN_VIEW = """(id) => {
  const m = document.querySelector(`.uav-marker[data-uav-id="${id}"]`).getBoundingClientRect();
  const b = document.querySelector('#map').getBoundingClientRect();
  const x = m.left + m.width / 2, y = m.top + m.height / 2;
  return x > b.left && x < b.right && y > b.top && y < b.bottom;
}"""
"""True when the UAV's icon is inside the map's box (on screen)."""


AREA_BOX = """() => {
  const r = document.querySelector('#map path.search-area').getBoundingClientRect();
  return [r.left, r.top, r.right, r.bottom];
}"""


def show_area(page) -> list[float]:
    """Press "Show area" (following stops) and wait for the fit to settle; the search area's
    box on the page, [left, top, right, bottom] px."""
    page.click("#show-area")
    assert not page.is_checked("#follow-selected")
    last = None
    for _ in range(50):
        box = page.evaluate(AREA_BOX)
        if box == last:
            return box
        last = box
        page.wait_for_timeout(100)
    raise AssertionError(f"the map did not settle on the area: {box}")


def _mercator_y(lat_deg: float) -> float:
    return math.log(math.tan(math.pi / 4 + math.radians(lat_deg) / 2))


class AreaScreen:
    """Lon/lat of the session's area ↔ page pixels, from the area's box on the page (Leaflet's
    Web Mercator: x linear in longitude, y in the Mercator ordinate)."""

    def __init__(self, scene: dict, box: list[float]):
        self.scene = scene
        self.area = np.asarray(scene["area"], dtype=float)
        lons = [p[0] for p in scene["area"]]
        lats = [p[1] for p in scene["area"]]
        self.lon0, self.lon1 = min(lons), max(lons)
        self.lat0, self.lat1 = min(lats), max(lats)
        self.box = box

    def pixel(self, lon: float, lat: float) -> tuple[float, float]:
        left, top, right, bottom = self.box
        fx = (lon - self.lon0) / (self.lon1 - self.lon0)
        y1, y0 = _mercator_y(self.lat1), _mercator_y(self.lat0)
        fy = (y1 - _mercator_y(lat)) / (y1 - y0)
        return left + fx * (right - left), top + fy * (bottom - top)

    def clear_point(self, fx: float, fy: float, margin_m: float = 800.0) -> tuple[float, float]:
        """The point nearest to fractions (fx, fy) of the area's box (fy from the north) that
        is inside the area and `margin_m` clear of every obstacle (a 100 m grid search)."""
        lat_mid = (self.lat0 + self.lat1) / 2
        m_lon = 111_320.0 * math.cos(math.radians(lat_mid))
        m_lat = 110_574.0

        def ok(lon: float, lat: float) -> bool:
            if not points_in_polygon(np.array([[lon, lat]]), self.area)[0]:
                return False
            for o in self.scene["obstacles"]:
                d = math.hypot((lon - o["lon_deg"]) * m_lon, (lat - o["lat_deg"]) * m_lat)
                if d < o["radius_m"] + margin_m:
                    return False
            edge = min(lon - self.lon0, self.lon1 - lon) * m_lon
            return edge > margin_m and min(lat - self.lat0, self.lat1 - lat) * m_lat > margin_m

        lon = self.lon0 + fx * (self.lon1 - self.lon0)
        lat = self.lat1 - fy * (self.lat1 - self.lat0)
        for ring in range(60):
            for i in range(-ring, ring + 1):
                for j in range(-ring, ring + 1):
                    if max(abs(i), abs(j)) != ring:
                        continue
                    cand = (lon + i * 100 / m_lon, lat + j * 100 / m_lat)
                    if ok(*cand):
                        return cand
        raise AssertionError(f"no clear point near {fx}, {fy} of the area")


def area_screen(page, portal, user: str) -> AreaScreen:
    """Show the whole area and map its lon/lat to page pixels (the scene from the API)."""
    box = show_area(page)
    r = portal.api.get(f"/api/sessions/{portal.session_id}/scene", headers=portal.bearer(user))
    r.raise_for_status()
    return AreaScreen(r.json(), box)


def test_a_stranger_lands_on_the_login_page_without_errors(tab, portal):
    """The pages redirect on the server: no 401 from /api/auth/me in the console first."""
    tab.page.goto(f"{portal.url}/hci/{portal.session_id}")
    tab.page.wait_for_url(f"**/login?next=%2Fhci%2F{portal.session_id}")
    tab.page.wait_for_selector("#login-form")
    tab.clean()


@pytest.mark.parametrize("role", list(ROLE_SEATS))
def test_each_role_sees_its_view(tab, portal, artifacts, role):
    user, seat = ROLE_SEATS[role]
    page = open_hci(tab, portal, user, seat)
    assert page.locator(".uav-marker[data-uav-id]").count() == 6
    assert page.locator("table.states tr[data-uav-id]").count() == 6
    operator = role in ("vehicle_operator", "sensor_operator")
    assert page.is_checked("#follow-selected") == operator  # operators follow their own UAV
    if operator:
        assert page.evaluate(IN_VIEW, 2), "the operator's UAV is not on the map"
    # the sim clock says what it is and the time scale (the session runs at 4×)
    assert re.fullmatch(r"sim [\d:]+ ×4", page.text_content("#sim-clock").strip())
    assert "1 s of wall time is 4 s of sim time" in page.get_attribute("#sim-clock", "title")
    # the legend: collapsed at first; ground-truth symbols only for who sees ground truth
    legend = page.locator("#map-legend")
    assert legend.get_attribute("open") is None
    legend.locator("summary").click()
    assert legend.locator("li[data-legend]").count() >= 14
    truth_role = role in ("instructor", "mission_commander")
    assert (legend.locator('[data-legend="target-truth"]').count() == 1) == truth_role
    assert "link lost" in legend.text_content() and "loiter zone" in legend.text_content()
    if role != "instructor":  # the instructor's screenshot shows it open
        legend.locator("summary").click()
    for panel, roles in PANELS.items():
        assert (page.locator(panel).count() == 1) == (role in roles), f"{panel} for {role}"
    # commanders' vehicle and payload panels start collapsed
    page.evaluate("document.querySelectorAll('details.panel').forEach(d => { d.open = true; })")
    steer = page.get_by_role("button", name="Steer", exact=True)
    if role in ("instructor", "mission_commander", "vehicle_operator"):
        assert steer.is_enabled()
    else:
        assert steer.count() == 0
    point = page.get_by_role("button", name="Point payload")
    if role in ("instructor", "mission_commander", "sensor_operator"):
        assert point.is_enabled()
    else:
        assert point.count() == 0
    truth = page.locator("[data-truth-uav-id]")
    if role in ("instructor", "mission_commander"):
        truth.first.wait_for()
        assert page.get_by_role("button", name="Inject").is_enabled()
        assert page.get_by_role("button", name="Pause").is_enabled()
    else:
        assert truth.count() == 0
    if role in ("vehicle_operator", "sensor_operator"):
        assert "of UAV-2" in page.text_content("#position")
    if role != "planner":  # only roles with sensor view get footprints
        page.locator("path.footprint").first.wait_for()
    else:
        assert page.locator("path.footprint").count() == 0
    assert page.evaluate(UNLABELLED) == []
    page.locator('table.states tr[data-uav-id="2"]').click()  # the health of UAV 2
    fuel = page.locator("#health-panel #energy-meter")
    fuel.wait_for()
    assert 90 < float(fuel.get_attribute("value")) <= 100  # a nearly full tank, as reported
    text = page.text_content("#health-panel")
    assert "running" in text and "object HTMLElement" not in text
    page.wait_for_timeout(600)  # let the icons settle for the screenshot
    page.screenshot(path=str(artifacts / f"hci-{role}.png"))
    # the first screen at 1366×768 (and 1920×1080) shows the role's main controls unscrolled
    main = {
        "instructor": "Pause",
        "mission_commander": "Pause",
        "vehicle_operator": "Steer",
        "sensor_operator": "Point payload",
    }.get(role)
    for w, h in ((1366, 768), (1920, 1080)):
        page.set_viewport_size({"width": w, "height": h})
        page.evaluate("document.querySelector('#side').scrollTop = 0")
        page.wait_for_timeout(400)
        shown = [page.locator("#logout"), page.locator("#alert-count"), page.locator("#map")]
        if main:
            shown.append(page.get_by_role("button", name=main, exact=True))
        for loc in shown:
            box = loc.bounding_box()
            assert box and box["x"] >= 0 and box["x"] + box["width"] <= w + 1, (role, w, loc)
            assert box["y"] >= 0 and box["y"] + box["height"] <= h + 1, (role, w, loc)
        overflowing = page.evaluate(
            """() => { const side = document.querySelector('#side').getBoundingClientRect();
              return [...document.querySelectorAll('#side select, #side input, #side button')]
                .filter((e) => e.offsetParent && e.getBoundingClientRect().right > side.right + 1)
                .map((e) => e.name || e.id || e.textContent.trim()); }"""
        )
        assert overflowing == [], (role, w, overflowing)  # nothing sticks out of its panel
        map_h = page.locator("#map").bounding_box()["height"]
        assert map_h >= 0.6 * h, (role, w, map_h)  # the map keeps most of the height
        page.screenshot(path=str(artifacts / f"hci-{role}-{w}x{h}.jpg"), quality=60)
    tab.clean()


def test_vehicle_operator_heading_turns_the_icon(tab, portal, artifacts):
    page = open_hci(tab, portal, "pilot", "vehicle_operator:1")
    scene = portal.api.get(
        f"/api/sessions/{portal.session_id}/scene", headers=portal.bearer("pilot")
    ).json()
    spec = next(u for u in scene["uavs"] if u["id"] == 1)
    speed = page.get_by_label("Speed m/s")  # the speed envelope of UAV 1, from the scene
    assert float(speed.get_attribute("min")) == spec["v_min_mps"]
    assert float(speed.get_attribute("max")) == spec["v_max_mps"]
    page.wait_for_timeout(500)
    before = icon_bearing(page, 1)
    target = round(before + 120) % 360
    page.get_by_label("Heading °").fill(str(target))
    page.get_by_role("button", name="Steer", exact=True).click()
    ack = page.locator("#vehicle-console ol.acklog li").first
    ack.wait_for()
    assert ack.get_attribute("data-result") == "accepted", ack.text_content()
    # in words where the eye is (a toast over the map), the STANAG number only in the details
    assert f"heading {target:03d}° accepted by UAV-1" in page.text_content("#toasts")
    assert ack.locator(".what").text_content() == f"heading {target:03d}° → UAV-1"
    assert ack.locator(".detail").text_content() == "STANAG #43"
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and off(icon_bearing(page, 1), target) > 10:
        page.wait_for_timeout(250)
    assert off(icon_bearing(page, 1), target) <= 10, (before, target, icon_bearing(page, 1))
    row = page.locator('table.states tr[data-uav-id="1"]')
    assert "manual" in row.text_content()
    # the operator's UAV stays on the map (followed); dragged off, an arrow at the edge shows
    # where it is and brings it back
    assert page.is_checked("#follow-selected")
    assert page.evaluate(IN_VIEW, 1)
    box = page.locator("#map").bounding_box()
    y = box["y"] + box["height"] * 0.5
    page.mouse.move(box["x"] + box["width"] - 20, y)
    page.mouse.down()
    page.mouse.move(box["x"] + 20, y, steps=8)
    page.mouse.up()
    assert not page.is_checked("#follow-selected")  # a drag stops following
    edge = page.locator('.edge-marker[data-uav-id="1"]')
    edge.wait_for()
    assert not page.evaluate(IN_VIEW, 1)
    assert "UAV-1" in edge.text_content() and "km" in edge.text_content()
    page.screenshot(path=str(artifacts / "hci-edge-marker.png"))
    edge.click()
    page.wait_for_function(f"({IN_VIEW})(1)")
    edge.wait_for(state="hidden")
    tab.clean()


def test_route_upload_is_drawn_and_executed(tab, portal, artifacts):
    page = open_hci(tab, portal, "pilot2", "vehicle_operator:3")
    bad = {"name": "broken.xml", "mimeType": "application/xml", "buffer": b"<route><wp"}
    page.set_input_files("input[name=route_file]", files=[bad])
    page.get_by_role("button", name="Upload").click()
    log = page.locator("#vehicle-console ol.acklog li")
    log.first.wait_for()
    assert log.first.get_attribute("data-result").startswith("refused"), log.first.text_content()
    assert "broken.xml" in log.first.text_content()
    assert page.eval_on_selector("input[name=route_file]", "f => f.files.length") == 0
    page.get_by_role("button", name="Upload").click()  # nothing chosen: not sent again
    page.wait_for_function(
        "() => document.querySelectorAll('#vehicle-console ol.acklog li').length === 2"
    )
    assert "choose a route XML file" in log.first.text_content()
    tab.errors = [e for e in tab.errors if "422" not in e and "400" not in e]
    page.set_input_files("input[name=route_file]", str(REPO / "xml_routes" / "kabul_route_a.xml"))
    page.get_by_role("button", name="Upload").click()
    item = page.locator('ul.routes li[data-route-id="kabul-route-a"]')
    item.wait_for()
    drawn = page.locator('path.plan-route[data-route-id="kabul-route-a"]')
    drawn.wait_for()
    box = drawn.bounding_box()
    assert box is not None and box["width"] > 100, box
    ack = page.locator("#vehicle-console ol.acklog li").first
    assert ack.get_attribute("data-result") == "ok"
    item.get_by_role("button", name="Execute").click()
    page.locator('#vehicle-console ol.acklog li[data-result="accepted"]').first.wait_for()
    page.screenshot(path=str(artifacts / "hci-route-upload.png"))
    tab.clean()


def test_drawn_route_and_loiter_zone(tab, portal):
    page = open_hci(tab, portal, "pilot", "vehicle_operator:4")
    # the map follows the pilot's UAV: the whole area first, then points clear of obstacles
    screen = area_screen(page, portal, "pilot")
    page.get_by_role("button", name="Draw route on map").click()
    for fx, fy in ((0.3, 0.3), (0.5, 0.4), (0.6, 0.6)):
        page.mouse.click(*screen.pixel(*screen.clear_point(fx, fy)))
    assert "3 waypoint(s)" in page.text_content("#vehicle-console")
    draw = page.get_by_role("button", name="Draw route on map")
    assert draw.get_attribute("aria-pressed") == "true"  # drawing stays armed: many points
    page.keyboard.press("Escape")  # … until Esc
    assert draw.get_attribute("aria-pressed") == "false" and page.text_content("#tool-hint") == ""
    page.get_by_role("button", name="Execute drawn route").click()
    ack = page.locator("#vehicle-console ol.acklog li").first
    ack.wait_for()
    assert ack.get_attribute("data-result") == "accepted", ack.text_content()
    page.get_by_role("button", name="Pick loiter centre on map").click()
    page.mouse.click(*screen.pixel(*screen.clear_point(0.45, 0.5)))
    page.get_by_role("button", name="Send loiter zone").click()
    page.wait_for_function(
        "() => document.querySelectorAll('#vehicle-console ol.acklog li[data-result=accepted]')"
        ".length >= 2",
        timeout=30_000,  # the UAV's #17000 for the loiter zone: a tick or two on a busy machine
    )
    page.locator("path.loiter-zone").first.wait_for()
    tab.clean()


def test_sensor_operator_looks_at_a_point_and_selects_ir(tab, portal):
    page = open_hci(tab, portal, "sop", "sensor_operator:5")
    page.get_by_role("button", name="Look at point on map").click()
    box = page.locator("#map").bounding_box()
    # not the centre: the map follows the operator's UAV there, and a click on its icon
    # selects it instead of pointing the payload
    page.mouse.click(box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.25)
    ack = page.locator("#sensor-console ol.acklog li").first
    ack.wait_for()
    assert ack.get_attribute("data-result") == "accepted", ack.text_content()
    # a point tool disarms after its click: a later click on the map does not re-point
    look = page.get_by_role("button", name="Look at point on map")
    assert look.get_attribute("aria-pressed") == "false" and page.text_content("#tool-hint") == ""
    assert page.locator("#sensor-canvas").is_visible()
    # the payload readout in whole degrees (a look-at gives fractional angles)
    page.wait_for_function(
        "() => /— az -?\\d+°, el -?\\d+°, fov \\d+°$/"
        ".test(document.querySelector('#sensor-console p.target').textContent)"
    )
    imager = page.locator("select[name=sensor]")
    if not imager.is_visible():
        pytest.skip("server has no EO/IR sensor selection (POST …/uavs/{id}/sensor)")
    imager.select_option("ir")
    page.get_by_role("button", name="Set sensor").click()
    page.locator('#sensor-console ol.acklog li[data-result="accepted"]').nth(1).wait_for()
    page.wait_for_selector('#sensor-canvas[data-sensor="ir"]', timeout=10_000)
    tab.clean()


def test_observer_cannot_steer(tab, portal):
    page = open_hci(tab, portal, "obs", "observer")
    assert page.locator("#vehicle-console, #sensor-console, #commander-console").count() == 0
    assert (
        page.locator("#side button").filter(has_text=re.compile("Steer|Set mode|Point")).count()
        == 0
    )
    assert page.locator("#sensor-output canvas").is_visible()
    sid = portal.session_id
    r = page.request.post(f"{portal.url}/api/sessions/{sid}/uavs/1/steer", data={"heading_deg": 90})
    assert r.status == 403, r.text()
    r = page.request.post(f"{portal.url}/api/sessions/{sid}/uavs/1/payload", data={"hfov_deg": 10})
    assert r.status == 403, r.text()
    tab.clean()


def test_instructor_page_manages_users_and_sessions(tab, portal, artifacts):
    page = tab.page
    tab.login("instructor", portal.passwords["instructor"])
    page.goto(f"{portal.url}/instructor")
    page.wait_for_selector("body[data-ready=true]")
    row = page.locator(f'#session-rows tr[data-session-id="{portal.session_id}"]')
    assert row.get_attribute("data-state") == "running"
    assert row.get_by_role("button", name="pause").is_enabled()
    assert row.get_by_role("button", name="start").is_disabled()
    # a time scale being typed survives the table's refresh (every 3 s)
    typed = row.get_by_label(f"time scale of session {portal.session_id}")
    typed.fill("7.5")
    page.wait_for_timeout(3500)
    assert typed.input_value() == "7.5"
    assert typed.evaluate("e => e === document.activeElement")
    # the new-session form is valid with its defaults and with common values, and submits
    form = page.locator("form#create-session")
    page.wait_for_function("() => document.querySelector('select[name=scenario]').options.length")
    assert form.evaluate("f => f.checkValidity()")
    for name, value in (
        ("time_scale", "10"),
        ("sensor_radius_m", "600"),
        ("telemetry_rate_hz", "1"),
    ):
        form.locator(f"input[name={name}]").fill(value)
        assert form.evaluate("f => f.checkValidity()"), (name, value)
    form.locator("input[name=sensor_radius_m]").fill("")
    form.locator("input[name=telemetry_rate_hz]").fill("")
    form.locator("select[name=scenario]").select_option("kabul")
    page.get_by_label("Name", exact=True).first.fill("ten times")
    page.get_by_role("button", name="Create session").click()
    made = page.locator("#session-rows tr", has_text="ten times")
    made.wait_for()
    new_id = int(made.get_attribute("data-session-id"))
    made.and_(page.locator('[data-state="running"]')).wait_for()
    s = portal.api.get(f"/api/sessions/{new_id}", headers=portal.bearer("instructor")).json()
    assert s["time_scale"] == 10
    # stop asks first: dismissed, the session runs on; accepted, it stops
    asked = []
    page.once("dialog", lambda d: (asked.append(d.message), d.dismiss()))
    made.get_by_role("button", name="stop").click()
    page.wait_for_timeout(300)
    assert asked and "cannot be resumed" in asked[0]
    assert made.get_attribute("data-state") == "running"
    page.once("dialog", lambda d: d.accept())
    made.get_by_role("button", name="stop").click()
    made.and_(page.locator('[data-state="stopped"]')).wait_for()
    assert typed.input_value() == "7.5"  # still not overwritten
    page.get_by_label("Name", exact=True).last.fill("trainee7")
    page.locator("select[name=new_user_role]").select_option("observer")
    page.get_by_role("button", name="Add user").click()
    page.locator('#user-rows tr[data-user="trainee7"]').wait_for()
    assert "trainee7" in page.text_content(".generated")
    page.get_by_label("role of trainee7").select_option("planner")
    page.wait_for_function(
        "() => [...document.querySelectorAll('#acks li')].some(l => l.textContent.includes("
        "'trainee7 becomes planner'))"
    )
    assert page.locator(".generated").is_hidden()  # the next action clears the password shown

    def signs_in(pw: str) -> bool:
        r = portal.api.post("/api/auth/token", data={"username": "trainee7", "password": pw})
        return r.status_code == 200

    # reset: generated (shown once) or typed; disable / enable
    user_row = page.locator('#user-rows tr[data-user="trainee7"]')
    user_row.locator("summary", has_text="Reset password").click()
    page.once("dialog", lambda d: d.accept())
    user_row.get_by_role("button", name="Generate new").click()
    page.wait_for_function(
        "() => document.querySelector('.generated').textContent.includes('New password for "
        "trainee7')"
    )
    generated = page.text_content(".generated").rsplit(": ", 1)[1].strip()
    assert signs_in(generated)
    user_row.get_by_label("new password for trainee7").fill("typed-pw-987")
    page.once("dialog", lambda d: d.accept())
    user_row.get_by_role("button", name="Set typed").click()
    # (not "password of trainee7": the generated reset's line says that too, and is there already)
    page.locator("#acks li", has_text="set to the password typed").first.wait_for()
    assert page.locator(".generated").is_hidden()
    assert signs_in("typed-pw-987") and not signs_in(generated)
    page.once("dialog", lambda d: d.accept())
    user_row.get_by_role("button", name="Disable").click()
    page.locator('#user-rows tr[data-user="trainee7"][data-disabled="true"]').wait_for()
    assert not signs_in("typed-pw-987")
    user_row.get_by_role("button", name="Enable").click()
    page.locator('#user-rows tr[data-user="trainee7"][data-disabled="false"]').wait_for()
    assert signs_in("typed-pw-987")
    page.screenshot(path=str(artifacts / "instructor-page.png"))
    page.once("dialog", lambda d: d.accept())
    page.locator('#user-rows tr[data-user="trainee7"]').get_by_role("button", name="Delete").click()
    page.locator('#user-rows tr[data-user="trainee7"]').wait_for(state="detached")
    assert page.evaluate(UNLABELLED) == []
    tab.clean()


def test_login_refuses_a_wrong_password(tab, portal, artifacts):
    page = tab.page
    page.goto(f"{portal.url}/")  # the lobby, signed out: straight to the login page
    page.wait_for_url("**/login?next=*")
    assert not [e for e in tab.errors if e.startswith("pageerror")], tab.errors
    page.goto(f"{portal.url}/hci/{portal.session_id}")
    page.wait_for_url("**/login?next=*")
    assert not [e for e in tab.errors if e.startswith("pageerror")], tab.errors
    page.screenshot(path=str(artifacts / "login.png"))
    page.fill("#name", "obs")
    page.fill("#password", "not-the-password")
    page.click("#login-form button[type=submit]")
    page.locator("#login-error").wait_for()
    assert "Wrong name or password" in page.text_content("#login-error")
    # throttled: the page says how long to wait (the API's retry_after_s) and counts down
    page.route(
        "**/api/auth/login",
        lambda route: route.fulfill(
            status=429,
            headers={"Retry-After": "75"},
            json={"detail": {"error": "too_many_attempts", "reason": "later", "retry_after_s": 75}},
        ),
    )
    page.click("#login-form button[type=submit]")
    page.wait_for_function("() => document.querySelector('#login-error').dataset.retryAfterS")
    assert "Try again in 1 min 15 s" in page.text_content("#login-error")
    assert page.locator("#login-form button[type=submit]").is_disabled()
    page.unroute("**/api/auth/login")
    tab.errors = [e for e in tab.errors if "429" not in e]
    # the browser logs the 401s (HCI's /me before the redirect, the failed login) as errors
    tab.errors = [e for e in tab.errors if "401" not in e]
    tab.clean()


def test_handoff_request_granted_by_holder(tabs, portal, artifacts):
    summary = portal.api.get(
        f"/api/sessions/{portal.session_id}", headers=portal.bearer("instructor")
    ).json()
    if "handoff_requests" not in summary:
        pytest.skip("server does not report pending handoff requests in the session summary yet")
    holder, asker = tabs(), tabs()
    hp = open_hci(holder, portal, "vop", "vehicle_operator:6")
    ap = open_hci(asker, portal, "pilot2", "observer")
    ap.locator("select[name=handoff_uav]").select_option("6")
    ap.get_by_role("button", name="Request control").click()
    ap.locator('#handoff-panel ol.acklog li[data-result="pending"]').first.wait_for()
    req = hp.locator('ul.pending li[data-requester="pilot2"]')
    req.wait_for(timeout=10_000)
    req.get_by_role("button", name="Grant").click()
    ap.wait_for_function(
        "() => document.getElementById('position').textContent.includes('UAV-6')", timeout=10_000
    )
    assert ap.locator("#vehicle-console").count() == 1
    hp.wait_for_function(
        "() => !document.getElementById('position').textContent.includes('UAV-6')",
        timeout=10_000,
    )
    # the holder's console was rebuilt at once: the confirmation survives it
    hp.locator("#handoff-panel ol.acklog li", has_text="handed UAV 6 to pilot2").wait_for()
    assert "Handed UAV 6 to pilot2" in hp.text_content("#toasts")
    assert "You now hold the vehicle seat of UAV 6" in ap.text_content("#toasts")
    assert "null" not in hp.text_content("#handoff-panel")
    hp.screenshot(path=str(artifacts / "hci-handoff-granted.png"))
    # the former holder sits on as an observer: their live picture goes on (past the server's
    # 2 s seat re-check), the map and the "all" channel stay, and the page says what happened
    hp.wait_for_function(
        "() => document.getElementById('position').textContent.includes('observer')",
        timeout=10_000,
    )
    assert "You now hold an observer seat" in hp.text_content("#toasts")
    hp.wait_for_timeout(3_000)
    assert hp.get_attribute("#link-status", "data-status") == "open"
    assert hp.locator("#picture-warning").is_hidden()
    holder.clean()
    asker.clean()


def test_injected_link_loss_shows_stale_data(tab, portal):
    sid = portal.session_id
    inst = portal.bearer("instructor")
    r = portal.api.post(
        f"/api/sessions/{sid}/inject", headers=inst, json={"kind": "link_down", "uavs": [5, 0]}
    )
    assert r.status_code == 200, r.text
    try:
        tab.page.add_init_script(SPY_SOCKETS)
        page = open_hci(tab, portal, "instructor", None)
        # a picture that cannot be read: the last good one stays, a banner says so, no error
        for garbage in ('{"t_s": NaN}', '{"uavs": 5}'):
            shown = page.evaluate(
                """(data) => {
                  const ws = window.__sockets.find((w) => w.url.includes('/live'));
                  ws.onmessage({ data });
                  const w = document.querySelector('#picture-warning');
                  const link = document.querySelector('#link-status').dataset.status;
                  const icons = document.querySelectorAll('.uav-marker[data-uav-id]').length;
                  return [w.hidden, w.textContent, link, icons];
                }""",
                garbage,
            )
            assert shown[0] is False and "picture" in shown[1], shown
            assert shown[2] == "unreadable" and shown[3] == 6, shown
            page.locator("#picture-warning").wait_for(state="hidden")  # the next good picture
            assert page.get_attribute("#link-status", "data-status") == "open"
        page.locator('.uav-marker.stale[data-uav-id="5"]').wait_for(timeout=15_000)
        assert page.locator("#stale-warning").is_visible()
        assert "link lost" in page.text_content("#stale-warning")
        assert "stale" in page.get_attribute('table.states tr[data-uav-id="5"]', "class")
    finally:
        portal.api.post(
            f"/api/sessions/{sid}/inject", headers=inst, json={"kind": "link_up", "uavs": [5, 0]}
        )
    tab.clean()


def test_instructor_assigns_a_seat_and_injects_wind_from_the_console(tab, portal):
    sid = portal.session_id
    page = open_hci(tab, portal, "instructor", None)
    page.evaluate("document.querySelectorAll('details.panel').forEach(d => { d.open = true; })")
    page.locator("select[name=assign_user]").select_option("pilot2")
    page.locator("select[name=assign_position]").select_option("vehicle_operator")
    page.locator("select[name=assign_uav]").select_option("4")
    page.get_by_role("button", name="Assign position").click()
    deadline = time.monotonic() + 10
    seats = {}
    while time.monotonic() < deadline:
        seats = portal.api.get(f"/api/sessions/{sid}", headers=portal.bearer("instructor")).json()
        if seats["positions"].get("vehicle_operator:4") == "pilot2":
            break
        page.wait_for_timeout(200)
    assert seats["positions"].get("vehicle_operator:4") == "pilot2"
    log = page.locator("#commander-console ol.acklog li")
    done = page.locator("#commander-console ol.acklog li:not([data-result=pending])")
    done.filter(has_text="assign pilot2").first.wait_for()
    done_text = done.filter(has_text="assign pilot2").first.text_content()
    assert done.filter(has_text="assign pilot2").first.get_attribute("data-result") == "ok", (
        done_text
    )
    # the formation to the swarm: UAV 4's refusal says why (its vehicle is held by pilot2)
    page.get_by_role("button", name="Send formation").click()
    refused = log.filter(has_text="→ UAV-4").first
    refused.wait_for()
    assert refused.get_attribute("data-result") == "refused"
    detail = refused.locator(".detail").text_content()
    assert "vehicle is held by pilot2" in detail and "STANAG #50001" in detail  # number: details
    # a slow assignment shows its pending state, then the server's warning (not "ok")
    release = "UAV 2 did not answer the release in 4 s"

    held = []
    page.route(
        "**/assign", lambda route: held.append(route)
    )  # answered below, once the pending state is seen
    page.locator("select[name=assign_user]").select_option("sop")
    page.locator("select[name=assign_position]").select_option("sensor_operator")
    page.locator("select[name=assign_uav]").select_option("2")
    page.get_by_role("button", name="Assign position").click()
    busy = page.get_by_role("button", name="Assigning…")
    busy.wait_for()
    while not held:
        page.wait_for_timeout(50)
    assert busy.is_disabled()
    assert log.first.get_attribute("data-result") == "pending"
    control = [{"uav": 2, "station": 1, "holder": "sop", "result": release}]
    held[0].fulfill(
        status=200,
        json={"position": "sensor_operator:2", "session": seats, "control": control},
    )
    page.get_by_role("button", name="Assign position").wait_for()
    assert log.first.get_attribute("data-result") == "warning", log.first.text_content()
    assert release in log.first.text_content()
    page.unroute("**/assign")
    # out-of-range values are told in the operator's words: typed (the input's bounds) and the
    # server's 422 (its wind components are limited to ±60 m/s)
    page.locator("select[name=inject_kind]").select_option("obstacle")
    radius = page.locator("input[name=inject_radius]")
    assert radius.get_attribute("max") == "20000"  # InjectObstacle.radius_m ≤ 20000
    page.locator("select[name=inject_kind]").select_option("wind")
    page.get_by_label("Wind m/s").fill("70")
    page.get_by_role("button", name="Inject").click()
    assert "wind speed must be 0–60 m/s" in log.first.text_content()
    page.get_by_label("Wind m/s").evaluate("i => { i.max = '100'; }")  # past the browser's check
    page.get_by_role("button", name="Inject").click()
    said = log.filter(has_text="(the server takes at most").first
    said.wait_for()
    assert "wind speed must be ≤ 60 m/s" in said.text_content()
    assert said.get_attribute("data-result") == "refused 422"
    tab.errors = [e for e in tab.errors if "422" not in e]
    page.get_by_label("Wind m/s").fill("12")
    page.get_by_label("From °").fill("90")
    page.get_by_role("button", name="Inject").click()
    page.wait_for_function(
        "() => [...document.querySelectorAll('#commander-console ol.acklog li')]"
        ".some(li => li.textContent.includes('from 090'))",
        timeout=10_000,
    )
    portal.api.post(
        f"/api/sessions/{sid}/inject",
        headers=portal.bearer("instructor"),
        json={"kind": "wind", "east_mps": 0, "north_mps": 0},
    )
    portal.api.post(
        f"/api/sessions/{sid}/uavs/4/handoff",
        headers=portal.bearer("instructor"),
        json={"action": "release"},
    )
    tab.clean()


def test_hci_opens_the_3d_view_and_the_sensor_camera(tab, portal, artifacts):
    page = open_hci(tab, portal, "obs", "observer")
    two_d = [
        ".leaflet-control-zoom",
        ".leaflet-control-scale",
        "label[for=follow-selected]",
        "details.tiles",
    ]
    assert all(page.locator(c).is_visible() for c in two_d)
    page.get_by_role("button", name="3D view").click()
    pane = page.locator("#view3d-pane")
    assert pane.is_visible()
    page.wait_for_function(
        "() => ['open', 'loading'].includes(document.querySelector('#view3d-pane')"
        "?.querySelector('[data-state]')?.dataset.state"
        " ?? document.querySelector('#view3d-pane').dataset.state)",
        timeout=30_000,
    )
    # the 3D view covers the whole map area; the 2D map's controls are hidden meanwhile
    area = page.locator(".map-wrap").bounding_box()
    frame = page.locator("#view3d-pane iframe.view3d-frame").bounding_box()
    assert frame is not None and area is not None
    for k in ("x", "y", "width", "height"):
        assert abs(frame[k] - area[k]) <= 2, (k, frame, area)
    assert not any(page.locator(c).is_visible() for c in two_d)
    assert page.get_by_role("button", name="2D map").is_visible()
    # the viser page renders in software GL: on a loaded 2-core machine the page's main thread
    # can be busy for seconds, so the click gets the same margin as the 3D waits
    page.get_by_role("button", name="2D map").click(timeout=30_000)
    assert not pane.is_visible()
    assert all(page.locator(c).is_visible() for c in two_d)
    page.get_by_role("button", name="Open sensor camera").click()
    page.wait_for_selector(".sensor-camera [data-state]", timeout=30_000)
    page.wait_for_selector('.sensor-camera [data-state="open"]', timeout=45_000)
    page.wait_for_timeout(4000)  # software WebGL: let the first frames render for the picture
    page.screenshot(path=str(artifacts / "hci-observer-sensor-camera.png"), timeout=30_000)
    tab.clean()


def test_a_stopped_session_closes_the_consoles(tab, portal, artifacts):
    """Stop asks first; then the HCI says the session has ended and its consoles are closed.
    Before any picture, the session buttons follow the summary (a created session: Start)."""
    inst = portal.bearer("instructor")
    r = portal.api.post(
        "/api/sessions", headers=inst, json={"scenario": "kabul", "name": "to be stopped"}
    )
    r.raise_for_status()
    sid = r.json()["id"]
    page = tab.page
    tab.login("instructor", portal.passwords["instructor"])
    page.goto(f"{portal.url}/hci/{sid}")
    page.wait_for_selector("body[data-ready=true]")
    session = page.locator("#commander-console fieldset").first
    enabled = {
        a: session.locator(f'button[data-action="{a}"]').is_enabled()
        for a in ("start", "pause", "resume", "stop")
    }
    assert enabled == {"start": True, "pause": False, "resume": False, "stop": True}, enabled
    inject = page.get_by_role("button", name="Inject")
    assert inject.is_enabled() and page.locator("#ended-banner").is_hidden()
    asked = []
    page.once("dialog", lambda d: (asked.append(d.message), d.dismiss()))
    session.get_by_role("button", name="Stop").click()
    page.wait_for_timeout(300)
    assert asked and portal.api.get(f"/api/sessions/{sid}", headers=inst).json()["state"] == (
        "created"
    )
    page.once("dialog", lambda d: d.accept())
    session.get_by_role("button", name="Stop").click()
    page.locator("#ended-banner").wait_for()
    assert "ended (stopped)" in page.text_content("#ended-banner")
    assert page.get_attribute("#link-status", "data-status") in ("ended", "closed")
    assert inject.is_disabled()
    assert page.get_by_role("button", name="Send formation").is_disabled()
    assert page.get_by_role("button", name="Assign position").is_disabled()
    assert all(
        not session.locator(f'button[data-action="{a}"]').is_enabled()
        for a in ("start", "pause", "resume", "stop")
    )
    assert page.locator("input[name=show_truth]").is_enabled()  # a display toggle stays
    page.screenshot(path=str(artifacts / "hci-session-stopped.png"))
    tab.clean()


def test_lobby_joining_another_seat_gives_up_the_one_held(tab, portal):
    """A seat held is opened ("Open"), not joined again; taking another asks first."""
    sid = portal.session_id
    pilot = portal.bearer("pilot")
    r = portal.api.post(f"/api/sessions/{sid}/join", headers=pilot, json={"position": "observer"})
    assert r.status_code == 200, r.text
    page = tab.page
    tab.login("pilot", portal.passwords["pilot"])
    card = page.locator(f'[data-session-id="{sid}"]')
    opened = card.locator('[data-held="observer"]')
    assert opened.text_content() == "Open" and opened.get_attribute("href") == f"/hci/{sid}"
    assert card.get_by_role("button", name="Join as observer").count() == 0
    free = card.locator("td.free button").first
    seat = free.locator("xpath=..").get_attribute("data-position")
    asked = []
    page.once("dialog", lambda d: (asked.append(d.message), d.dismiss()))
    free.click()
    page.wait_for_timeout(300)
    assert asked and "You hold the observer seat" in asked[0] and "gives it up" in asked[0]
    positions = portal.api.get(f"/api/sessions/{sid}", headers=pilot).json()["positions"]
    assert positions.get("observer:pilot") == "pilot"  # dismissed: nothing changed
    page.once("dialog", lambda d: d.accept())
    free.click()
    page.wait_for_url(f"**/hci/{sid}")
    page.wait_for_selector("body[data-ready=true]")
    positions = portal.api.get(f"/api/sessions/{sid}", headers=pilot).json()["positions"]
    assert positions.get(seat) == "pilot" and "observer:pilot" not in positions
    page.goto(f"{portal.url}/lobby")
    page.wait_for_selector("body[data-ready=true]")
    mine = card.locator(f'td.mine[data-position="{seat}"] a[data-held="{seat}"]')
    assert mine.text_content() == "Open"
    portal.api.post(
        f"/api/sessions/{sid}/uavs/{seat.split(':')[1]}/handoff",
        headers=pilot,
        json={"action": "release", "position": seat.split(":")[0]},
    )
    tab.clean()
