"""The 3D view and the sensor camera in Debian's headless Chromium (software WebGL), through the
portal's proxy: the swarm shows in a screenshot, and the sensor view changes when the payload is
steered and when IR is selected. The module web/js/view3d.js is loaded from the portal and
mounted into a bare page on the portal's origin; no request leaves that origin."""

from __future__ import annotations

import io
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest

from portal_server import RunningPortal, fast_settings, serving

pytestmark = pytest.mark.timeout(180)

REPO = Path(__file__).resolve().parents[2]
SEATS = {"obs": {"position": "observer"}, "sop": {"position": "sensor_operator", "uav_id": 2}}


USERS = {"obs": "observer", "sop": "sensor_operator", "plan": "planner"}


@pytest.fixture(scope="module")
def portal(tmp_path_factory) -> Iterator[RunningPortal]:
    """The real portal as in conftest.py (which ``tabs`` then uses), with the 3D view installed
    (install_view3d is idempotent, so this keeps working once create_app installs it)."""
    from uastb.portal import security
    from uastb.portal.app import create_app
    from uastb.portal.db import DB_FILENAME, Database
    from uastb.portal.users_cli import add_user, bootstrap_instructor
    from uastb.portal.view3d_service import install_view3d

    hasher = security.make_hasher(1, 1024, 1)
    data = tmp_path_factory.mktemp("portal3d")
    settings = fast_settings(data)
    passwords = {"instructor": bootstrap_instructor(Database(data / DB_FILENAME), hasher)}
    for name, role in USERS.items():
        passwords[name] = f"pw-{name}-1234"
        add_user(data, name, role, passwords[name], hasher)
    app = create_app(settings)
    install_view3d(app)
    with serving(app, "portal3d") as url, httpx.Client(base_url=url, timeout=10) as api:
        p = RunningPortal(url, passwords, api, app)
        inst = p.bearer("instructor")
        r = api.post("/api/sessions", headers=inst, json={"scenario": "kabul", "time_scale": 4})
        r.raise_for_status()
        p.session_id = sid = r.json()["id"]
        api.post(f"/api/sessions/{sid}/start", headers=inst).raise_for_status()
        for name, seat in SEATS.items():
            api.post(f"/api/sessions/{sid}/join", headers=p.bearer(name), json=seat)
        try:
            yield p
        finally:
            api.post(f"/api/sessions/{sid}/stop", headers=inst)
    assert not app.state.view3d.running, "the viser server outlived the app"


HOST_PAGE = """<!doctype html><html><head><meta charset="utf-8"><title>3D host</title></head>
<body style="margin:0" data-ready="true"></body></html>"""
"""A bare same-origin page to mount the modules in (the HCI's own map and consoles compete with
software WebGL for the one renderer thread; hci.js wiring is the HCI's own test)."""

MOUNT = """async ([fn, sid, uav]) => {
  const m = await import('/static/js/view3d.js');
  const box = document.createElement('div');
  box.id = 'v3d-' + fn; box.style.cssText = 'width:640px';
  document.body.append(box);
  window['v3d_' + fn] = m[fn](box, {sid, user: null, uav});
  return window['v3d_' + fn].key;
}"""


def open_view(tab, portal, user: str, fn: str, uav: int | None):
    page = tab.page
    tab.login(user, portal.passwords[user])
    host = f"{portal.url}/__view3d_host"
    page.route(host, lambda route: route.fulfill(body=HOST_PAGE, content_type="text/html"))
    page.goto(host)
    key = page.evaluate(MOUNT, [fn, portal.session_id, uav])
    frame = page.frame_locator(f"#v3d-{fn} iframe")
    frame.locator("canvas").first.wait_for(timeout=20_000)
    page.wait_for_selector(f"#v3d-{fn} .view3d[data-state=open]", timeout=20_000)
    wait_nodes(portal, key, {"/ground", "/area"})
    # the first frames compile the scene's shaders in SwiftShader, which holds the renderer's
    # thread for many seconds: wait for two drawn frames before anything needs the page
    for _ in range(2):
        page.evaluate(RAF)
    return page, key


RAF = "() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))"


def wait_nodes(portal, key: str, want: set[str], timeout_s: float = 20.0) -> list[str]:
    viz = portal.app.state.view3d
    deadline = time.monotonic() + timeout_s
    names: list[str] = []
    while time.monotonic() < deadline:
        views = [c for c in viz.clients() if c.binding.key == key]
        names = views[0].names() if views else []
        if want <= set(names):
            return names
        time.sleep(0.2)
    raise AssertionError(f"scene nodes {sorted(want - set(names))} missing; have {names}")


def shot(page, selector: str) -> np.ndarray:
    from PIL import Image

    box = page.locator(selector).bounding_box()  # (no stability wait: WebGL keeps drawing)
    png = page.screenshot(clip=box, timeout=20_000)
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def settle(page, ms: int = 2500) -> None:
    page.wait_for_timeout(ms)  # software WebGL: let viser draw the frames sent


def test_3d_view_shows_the_swarm(tabs, portal, artifacts):
    tab = tabs()
    page, key = open_view(tab, portal, "obs", "mountView3d", None)
    labels = {f"/uav/{i}" for i in range(1, 7)}  # one label per UAV; the glyphs: one batch
    wait_nodes(portal, key, labels | {"/uavs", "/ground", "/area", "/graticule", "/obstacle/0"})
    inst = portal.bearer("instructor")
    sid = portal.session_id
    portal.api.post(f"/api/sessions/{sid}/pause", headers=inst).raise_for_status()
    try:
        view = next(c for c in portal.app.state.view3d.clients() if c.binding.key == key)
        cam = view.client.camera  # zoom onto UAV 1 so its glyph fills part of the frame
        assert view.drawn == (1, 2, 3, 4, 5, 6)
        x, y, z = view.uav_position(1)
        # close enough that the glyph covers ~10^3 pixels whatever its heading and bank (from
        # 2 km a banked glyph seen edge-on came to 99 blue pixels on CI)
        cam.position = (x - 300.0, y - 300.0, z + 530.0)
        cam.look_at = (x, y, z)
        settle(page)
        with_uavs = shot(page, "#v3d-mountView3d iframe")
        page.screenshot(path=str(artifacts / "view3d-swarm.png"))
        for name in labels | {"/uavs"}:
            view.nodes[name].visible = False
        settle(page)
        without = shot(page, "#v3d-mountView3d iframe")
        page.screenshot(path=str(artifacts / "view3d-swarm-hidden.png"))
        for name in labels | {"/uavs"}:
            view.nodes[name].visible = True
    finally:
        portal.api.post(f"/api/sessions/{sid}/resume", headers=inst).raise_for_status()
    changed = np.abs(with_uavs - without).sum(axis=2) > 60
    assert changed.sum() > 400, f"only {changed.sum()} pixels differ with and without the UAVs"
    blue = (with_uavs[..., 2] > with_uavs[..., 0] + 60) & changed  # the UAV glyph colour
    assert blue.sum() > 400, f"the UAV glyph is not drawn ({blue.sum()} blue pixels)"
    tab.clean()


def hud(page) -> dict:
    return page.eval_on_selector("#v3d-mountSensorCamera .view3d-hud", "e => ({...e.dataset})")


def wait_hud(page, test, timeout_s: float = 15.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        d = hud(page)
        if d.get("uav") and test(d):
            return d
        page.wait_for_timeout(250)
    raise AssertionError(f"sensor HUD never matched: {hud(page)}")


def test_sensor_view_follows_the_payload(tabs, portal, artifacts):
    tab = tabs()
    page, key = open_view(tab, portal, "sop", "mountSensorCamera", 2)
    sid = portal.session_id
    sop = portal.bearer("sop")
    wait_hud(page, lambda d: d["uav"] == "2")
    settle(page)
    before = shot(page, "#v3d-mountSensorCamera iframe")
    page.screenshot(path=str(artifacts / "view3d-sensor-eo-down.png"))
    # look at target T4 (the centre of the area): its label shows in the sensor view
    scene = portal.api.get(f"/api/sessions/{sid}/scene", headers=sop).json()
    r = portal.api.post(
        f"/api/sessions/{sid}/uavs/2/payload",
        headers=sop,
        json={"look_at": [69.195036, 34.533143], "hfov_deg": 20},
    )
    r.raise_for_status()
    assert r.json()[0]["result"] == "accepted", r.json()
    d = wait_hud(page, lambda d: "T4" in d["inView"].split(",") and float(d["hfov"]) < 21)
    assert float(d["elevation"]) > -89, d
    wait_nodes(portal, key, {"/target/T4", "/target/T4/label"})
    wait_nodes(portal, key, {"/ground", "/uavs"})
    view = next(c for c in portal.app.state.view3d.clients() if c.binding.key == key)
    assert 2 not in view.drawn and 3 in view.drawn, "own UAV hides the view"
    settle(page)
    steered = shot(page, "#v3d-mountSensorCamera iframe")
    page.screenshot(path=str(artifacts / "view3d-sensor-eo-target.png"))
    diff = np.abs(steered - before).sum(axis=2) > 60
    assert diff.mean() > 0.05, f"the sensor view barely changed ({diff.mean():.3f})"
    # IR: the thermal palette (dark scene, the hot target white)
    r = portal.api.post(f"/api/sessions/{sid}/uavs/2/sensor", headers=sop, json={"sensor": "ir"})
    r.raise_for_status()
    wait_hud(page, lambda d: d["sensor"] == "ir")
    settle(page, 3000)
    ir = shot(page, "#v3d-mountSensorCamera iframe")
    page.screenshot(path=str(artifacts / "view3d-sensor-ir.png"))
    assert ir.mean() < steered.mean() - 30, (ir.mean(), steered.mean())
    assert (ir.min(axis=2) > 230).sum() > 20, "no white-hot target pixels in the IR view"
    assert len(scene["uavs"]) == 6
    tab.clean()


def test_planner_gets_no_sensor_camera(tabs, portal):
    tab = tabs()
    page = tab.page
    tab.login("plan", portal.passwords["plan"])
    portal.api.post(
        f"/api/sessions/{portal.session_id}/join",
        headers=portal.bearer("plan"),
        json={"position": "planner"},
    ).raise_for_status()
    host = f"{portal.url}/__view3d_host"
    page.route(host, lambda route: route.fulfill(body=HOST_PAGE, content_type="text/html"))
    page.goto(host)
    page.evaluate(MOUNT, ["mountSensorCamera", portal.session_id, 2])
    page.wait_for_selector("#v3d-mountSensorCamera .view3d[data-state=refused]", timeout=10_000)
    text = page.inner_text("#v3d-mountSensorCamera .view3d-notice")
    assert "sensor output" in text, text
    assert page.locator("#v3d-mountSensorCamera iframe").get_attribute("src") is None
    tab.errors = [e for e in tab.errors if "403" not in e]  # the refused PUT is logged
    tab.clean()
