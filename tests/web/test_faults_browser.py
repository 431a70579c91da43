"""What trainees see when the data link's server dies under a session (Chromium at 1366×768):
a banner on the first screen while it is down, gone when it is back, the error with its reason
when it cannot be brought back; the instructor resumes it from the HCI and branches a new
session from its replay."""

from __future__ import annotations

import json
import os
import signal
import time

import pytest

from uastb.comms.prosody import prosody_available

pytestmark = [
    pytest.mark.timeout(150),
    pytest.mark.skipif(not prosody_available(), reason="needs Prosody (apt-get install prosody)"),
]


def _pid(portal, sid: int) -> int:
    path = portal.data_dir / "run" / "pids" / f"prosody-session-{sid}-xmpp.json"
    deadline = time.monotonic() + 15
    while not path.exists():
        assert time.monotonic() < deadline, f"no pid file {path}"
        time.sleep(0.1)
    return int(json.loads(path.read_text())["pid"])


def test_data_link_down_banner_then_back_then_error_with_its_reason(portal, tab, artifacts):
    inst = portal.bearer("instructor")
    r = portal.api.post(
        "/api/sessions",
        headers=inst,
        json={"scenario": "crossing", "name": "link faults", "time_scale": 2, "transport": "xmpp"},
    )
    r.raise_for_status()
    sid = r.json()["id"]
    portal.api.post(f"/api/sessions/{sid}/start", headers=inst).raise_for_status()
    try:
        page = tab.page
        page.set_viewport_size({"width": 1366, "height": 768})
        tab.login("instructor", portal.passwords["instructor"])
        page.goto(f"{portal.url}/hci/{sid}")
        page.wait_for_selector("body[data-ready=true]")
        page.wait_for_function("document.querySelector('#sim-time').textContent !== '–'")
        banner = page.locator("#datalink-banner")
        assert banner.is_hidden()

        os.kill(_pid(portal, sid), signal.SIGKILL)
        banner.wait_for(state="visible", timeout=5_000)
        text = banner.inner_text()
        assert "data link down since" in text and "stale" in text
        box = banner.bounding_box()
        assert box["y"] >= 0 and box["y"] + box["height"] <= 768  # on the first screen
        assert box["x"] >= 0 and box["x"] + box["width"] <= 1366
        page.screenshot(path=str(artifacts / "hci-data-link-down.png"))
        banner.wait_for(state="hidden", timeout=10_000)  # the supervisor brought it back

        cfg = portal.data_dir / "run" / "sessions" / f"session-{sid}-xmpp" / "prosody.cfg.lua"
        cfg.write_text("not lua {{{\n")  # its restarts now fail
        os.kill(_pid(portal, sid), signal.SIGKILL)
        ended = page.locator("#ended-banner")
        ended.wait_for(state="visible", timeout=30_000)
        assert "error" in ended.inner_text() and "could not be restarted" in ended.inner_text()
        assert banner.is_hidden()  # the session has ended: the ended banner says why
        page.screenshot(path=str(artifacts / "hci-data-link-error.png"))

        # the instructor resumes it from the HCI: its last checkpoint, on a new data link
        page.click("#resume-session")
        page.wait_for_function(
            "document.querySelector('#session-state')?.textContent === 'running'", timeout=30_000
        )
        assert page.locator("#ended-banner").is_hidden()
        summary = portal.api.get(f"/api/sessions/{sid}", headers=inst).json()
        assert summary["state"] == "running" and summary["data_link"]["up"]

        # and branches a new live session from its replay (take over from where it stands)
        page.goto(f"{portal.url}/replay/{sid}")
        page.wait_for_selector("body[data-ready=true]")
        page.click("#branch-panel > summary")  # the panel opens (closed by default)
        page.click("#branch")
        page.wait_for_url("**/hci/*", timeout=30_000)
        branch = int(page.url.rstrip("/").split("/")[-1])
        assert branch != sid
        rec = portal.api.get(f"/api/sessions/{branch}/recording", headers=inst).json()
        assert rec["parent"]["session"] == sid
        portal.api.post(f"/api/sessions/{branch}/stop", headers=inst)
        tab.clean()
    finally:
        portal.api.post(f"/api/sessions/{sid}/stop", headers=inst)
