"""The comms panel in Debian's Chromium against the real portal (install_comms): text on a crew
channel from one HCI reaches the other (unread count, history), and push-to-talk voice between
two pages with fake audio devices connects over WebRTC with host candidates only and delivers
non-silent audio (inbound-rtp bytesReceived > 0, audio energy > 0) — only while the button is
held — with the speaking indicator lit."""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Iterator
from dataclasses import dataclass

import httpx
import pytest

from portal_server import fast_settings, serving
from uastb.comms import prosody_available
from uastb.comms.chat import ChatSettings
from uastb.portal import security
from uastb.portal.app import create_app
from uastb.portal.comms_service import CommsSettings, VoiceSettings, install_comms
from uastb.portal.users_cli import add_user

FAST_HASHER = security.make_hasher(1, 1024, 1)


def _chromium() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        if os.environ.get("CI"):
            pytest.fail("Debian's chromium is not installed")
        pytest.skip("Debian's chromium is not installed (apt-get install chromium)")
    return path


pytestmark = pytest.mark.timeout(120)

CREW = {"pilot1": ("vehicle_operator", 1), "sensor1": ("sensor_operator", 1)}
SEATED = CREW | {"watch1": ("observer", None)}  # a seated observer listens on "operations"
MEDIA_FLAGS = [
    "--use-fake-device-for-media-stream",
    "--use-fake-ui-for-media-stream",
    "--autoplay-policy=no-user-gesture-required",
]


def pw(name: str) -> str:
    return f"pw-{name}-1234"


@dataclass
class VoicePortal:
    url: str
    sid: int


@pytest.fixture(scope="module")
def voice_portal(tmp_path_factory) -> Iterator[VoicePortal]:
    """A portal with comms installed, one session with UAV 1's crew seated."""
    data = tmp_path_factory.mktemp("voice-portal")
    settings = fast_settings(data, "voice-tests-secret-key-0123456789")
    add_user(data, "ina", "instructor", pw("ina"), FAST_HASHER)
    for name, (role, _uav) in SEATED.items():
        add_user(data, name, role, pw(name), FAST_HASHER)
    app = create_app(settings)
    chat = ChatSettings(enabled=prosody_available(), sync_interval_s=0.3)
    install_comms(app, CommsSettings(chat, VoiceSettings()))  # no STUN/TURN: host candidates
    with serving(app, "voice-portal") as url:
        with httpx.Client(base_url=url, timeout=10) as api:

            def bearer(name: str) -> dict:
                r = api.post("/api/auth/token", data={"username": name, "password": pw(name)})
                r.raise_for_status()
                return {"Authorization": f"Bearer {r.json()['access_token']}"}

            r = api.post(
                "/api/sessions",
                headers=bearer("ina"),
                json={"scenario": "crossing", "n_uavs": 2, "name": "voice"},
            )
            r.raise_for_status()
            sid = r.json()["id"]
            for name, (position, uav) in SEATED.items():
                api.post(
                    f"/api/sessions/{sid}/join",
                    headers=bearer(name),
                    json={"position": position, "uav_id": uav},
                ).raise_for_status()
        yield VoicePortal(url, sid)


@pytest.fixture(scope="module")
def media_browser(playwright_driver):
    """Headless Debian Chromium with fake microphone and auto-accepted media prompts."""
    b = playwright_driver.chromium.launch(
        executable_path=_chromium(), headless=True, args=MEDIA_FLAGS
    )
    try:
        yield b
    finally:
        b.close()


@pytest.fixture
def crew_pages(media_browser, voice_portal) -> Iterator[dict]:
    """One page per crew member, signed in, with the comms panel mounted (as the HCI does)."""
    yield from _pages(media_browser, voice_portal, CREW)


@pytest.fixture
def ops_pages(media_browser, voice_portal) -> Iterator[dict]:
    """The pilot's and the observer's pages (both on the operations channel)."""
    yield from _pages(media_browser, voice_portal, ("pilot1", "watch1"))


def _pages(media_browser, voice_portal, names) -> Iterator[dict]:
    contexts, pages = [], {}
    for name in names:
        ctx = media_browser.new_context(viewport={"width": 900, "height": 700})
        ctx.set_default_timeout(10_000)
        contexts.append(ctx)
        r = ctx.request.post(
            f"{voice_portal.url}/api/auth/login", data={"name": name, "password": pw(name)}
        )
        assert r.ok, r.text()
        page = ctx.new_page()
        errors: list[str] = []
        page.on("console", lambda m, e=errors: e.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda exc, e=errors: e.append(f"pageerror: {exc}"))
        page.goto(f"{voice_portal.url}/api/health")
        page.evaluate(
            """async ([sid, name]) => {
                document.body.innerHTML = '<div id="host" style="width:420px"></div>';
                const { mountComms } = await import('/static/js/comms.js');
                window.comms = mountComms(document.querySelector('#host'), { sid, user: { name } });
            }""",
            [voice_portal.sid, name],
        )
        page.wait_for_selector("#comms-panel[data-ready=true]")
        page.errors = errors
        pages[name] = page
    try:
        yield pages
    finally:
        for ctx in contexts:
            ctx.close()


def _stats(page) -> list[dict]:
    return page.evaluate("() => window.comms.voice.stats()")


def _wait(pred, timeout_s: float, what: str):
    t0 = time.monotonic()
    while True:
        value = pred()
        if value:
            return value
        if time.monotonic() - t0 > timeout_s:
            pytest.fail(f"{what} not within {timeout_s} s")
        time.sleep(0.1)


def test_text_on_a_crew_channel_shows_unread_then_history(crew_pages):
    a, b = crew_pages["pilot1"], crew_pages["sensor1"]
    b.click('button[data-channel="all"]')
    a.click('button[data-channel="crew-1"]')
    a.fill(".comms-input", "climbing to 1200")
    a.press(".comms-input", "Enter")
    a.wait_for_selector('.comms-log li.mine:has-text("climbing to 1200")')
    badge = b.locator('button[data-channel="crew-1"] .unread')
    badge.wait_for(state="visible")
    assert badge.inner_text() == "1"
    b.click('button[data-channel="crew-1"]')
    b.wait_for_selector('.comms-log li:has-text("climbing to 1200") .sender:text("pilot1")')
    assert not badge.is_visible()
    assert a.errors == [] and b.errors == []


def test_the_xmpp_account_panel_gives_tls_fingerprint_and_nickname(crew_pages):
    """What a trainee needs to point a standard XMPP client at the channels: JID, password,
    server (STARTTLS required), the certificate's fingerprint to compare, the nickname rule."""
    if not prosody_available():
        pytest.skip("Prosody is not installed")
    a = crew_pages["pilot1"]
    a.click(".comms-account summary")
    body = a.locator(".comms-account-body")
    body.locator(".comms-fingerprint code").wait_for()
    text = body.inner_text()
    assert "pilot1@localhost" in text and "STARTTLS required" in text, text
    assert "your account name pilot1" in text
    fingerprint = body.locator(".comms-fingerprint code").inner_text()
    assert len(fingerprint.split(":")) == 32  # SHA-256 as AA:BB:…
    assert a.errors == []


def test_push_to_talk_voice_between_two_browsers(crew_pages, artifacts):
    a, b = crew_pages["pilot1"], crew_pages["sensor1"]
    for page in (a, b):
        page.click('button[data-channel="crew-1"]')
        page.click("#comms-voice-join")
    for page, other in ((a, "sensor1"), (b, "pilot1")):
        page.wait_for_selector(f'.comms-peers li[data-user="{other}"][data-state="connected"]')

    def inbound() -> dict | None:
        got = [s for s in _stats(b) if s["user"] == "pilot1"]
        return got[0] if got else None

    # not pressed: the track is disabled, so what arrives is silence
    time.sleep(1.0)
    quiet = _wait(inbound, 5, "an inbound audio stream")
    assert quiet["totalAudioEnergy"] < 1e-6, quiet

    t0 = time.monotonic()
    a.locator("#comms-ptt").dispatch_event("pointerdown")
    assert a.locator("#comms-ptt").get_attribute("aria-pressed") == "true"

    def heard() -> dict | None:
        s = inbound()
        ok = s and s["bytesReceived"] > 0 and s["totalAudioEnergy"] > quiet["totalAudioEnergy"]
        return s if ok and s["totalAudioEnergy"] > 1e-4 else None

    loud = _wait(heard, 10, "non-silent audio from pilot1")
    took = time.monotonic() - t0
    b.wait_for_selector('.comms-peers li[data-user="pilot1"].speaking', timeout=10_000)
    levels = _wait(
        lambda: [s for s in (inbound(),) if s and s["audioLevel"] > 0], 10, "an audio level"
    )
    print(
        f"PTT → audio at the other browser in {took:.2f} s; bytesReceived "
        f"{loud['bytesReceived']}, energy {loud['totalAudioEnergy']:.4f}, "
        f"level {levels[0]['audioLevel']:.3f}"
    )
    b.locator("#comms-panel").screenshot(path=str(artifacts / "comms-voice-listener.png"))

    a.locator("#comms-ptt").dispatch_event("pointerup")
    assert a.locator("#comms-ptt").get_attribute("aria-pressed") == "false"
    time.sleep(1.0)  # let the last voiced packets drain
    e1 = inbound()["totalAudioEnergy"]
    time.sleep(1.5)
    e2 = inbound()["totalAudioEnergy"]
    assert e2 - e1 < 0.01 * max(e1, 1e-9) + 1e-6, (e1, e2)  # released: silence again
    assert a.errors == [] and b.errors == []


def test_a_listen_only_observer_hears_but_its_browser_is_negotiated_receive_only(ops_pages):
    """comms.js offers send-and-receive to everyone; the portal relays a listener's offer
    receive-only, so the pilot's browser agrees to send only towards the observer (it would
    drop audio the observer sent) — and the observer still hears push-to-talk."""
    pilot, obs = ops_pages["pilot1"], ops_pages["watch1"]
    pilot.click('button[data-channel="operations"]')
    pilot.click("#comms-voice-join")
    pilot.wait_for_selector("#comms-panel .comms-voice-status:has-text('in voice')")
    obs.click('button[data-channel="operations"]')
    obs.click("#comms-voice-join")  # the newcomer offers
    pilot.wait_for_selector('.comms-peers li[data-user="watch1"][data-state="connected"]')
    obs.wait_for_selector('.comms-peers li[data-user="pilot1"][data-state="connected"]')
    directions = """() => [...window.comms.voice.peers.values()].map(
        (e) => e.pc.getTransceivers()[0].currentDirection)"""
    assert pilot.evaluate(directions) == ["sendonly"]
    assert obs.evaluate(directions) == ["recvonly"]
    assert obs.locator("#comms-ptt").is_disabled()

    def heard() -> dict | None:
        got = [s for s in _stats(obs) if s["user"] == "pilot1" and s["totalAudioEnergy"] > 1e-4]
        return got[0] if got else None

    pilot.locator("#comms-ptt").dispatch_event("pointerdown")
    _wait(heard, 10, "the pilot's voice at the observer")
    pilot.locator("#comms-ptt").dispatch_event("pointerup")
    assert not [s for s in _stats(pilot) if s["user"] == "watch1" and s["bytesReceived"] > 0]
    assert pilot.errors == [] and obs.errors == []


@pytest.fixture(scope="module")
def lan_browser(playwright_driver):
    """Chromium that reaches the loopback portal under a LAN-like name (``classroom.test``):
    over plain http that page is not a secure context, as on another PC of the classroom."""
    args = [*MEDIA_FLAGS, "--host-resolver-rules=MAP classroom.test 127.0.0.1"]
    b = playwright_driver.chromium.launch(executable_path=_chromium(), headless=True, args=args)
    try:
        yield b
    finally:
        b.close()


def test_voice_over_plain_http_from_another_pc_says_https_is_needed(lan_browser, voice_portal):
    """No microphone on an insecure page: the panel says why (and how to fix it) and the reason
    stays in view once the voice channel is joined (listen-only), instead of being replaced."""
    base = voice_portal.url.replace("127.0.0.1", "classroom.test")
    ctx = lan_browser.new_context(viewport={"width": 900, "height": 700})
    ctx.set_default_timeout(10_000)
    try:
        page = ctx.new_page()
        errors: list[str] = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda exc: errors.append(f"pageerror: {exc}"))
        page.goto(f"{base}/api/health")
        assert page.evaluate("() => window.isSecureContext") is False
        assert page.evaluate("() => navigator.mediaDevices === undefined")
        page.evaluate(
            """async ([sid, name, password]) => {
                const r = await fetch('/api/auth/login', { method: 'POST',
                    headers: { 'Content-Type': 'application/json' },
                    body: JSON.stringify({ name, password }) });
                if (!r.ok) throw new Error(`login ${r.status}`);
                document.body.innerHTML = '<div id="host" style="width:420px"></div>';
                const { mountComms } = await import('/static/js/comms.js');
                window.comms = mountComms(document.querySelector('#host'), { sid, user: { name } });
            }""",
            [voice_portal.sid, "pilot1", pw("pilot1")],
        )
        page.wait_for_selector("#comms-panel[data-ready=true]")
        page.click('button[data-channel="crew-1"]')  # a channel the pilot may talk on
        page.click("#comms-voice-join")
        status = page.locator("#comms-panel .comms-voice-status")
        page.wait_for_selector("#comms-panel .comms-voice-status:has-text('in voice')")
        text = status.inner_text()
        assert "voice needs https on other PCs" in text and "--tls-self-signed" in text, text
        assert "listening only" in text, text
        assert page.locator("#comms-ptt").is_disabled()
        assert errors == [], errors
    finally:
        ctx.close()
