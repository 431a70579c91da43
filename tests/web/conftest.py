"""Browser-test fixtures: the real portal on a loopback port, Debian's Chromium via Playwright."""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest

from portal_server import RunningPortal, fast_settings, serving
from uastb.portal import security
from uastb.portal.app import create_app
from uastb.portal.db import DB_FILENAME, Database
from uastb.portal.users_cli import add_user, bootstrap_instructor

REPO = Path(__file__).resolve().parents[2]
FAST_HASHER = security.make_hasher(1, 1024, 1)
USERS = {
    "mc": "mission_commander",
    "vop": "vehicle_operator",
    "pilot": "vehicle_operator",
    "pilot2": "vehicle_operator",
    "sop": "sensor_operator",
    "obs": "observer",
    "plan": "planner",
}
"""Accounts made for the tests besides the bootstrap instructor (password: pw-<name>-1234)."""


def password(name: str) -> str:
    return f"pw-{name}-1234"


def _chromium() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        reason = (
            "Debian's chromium is not installed (apt-get install chromium; bootstrap.sh test does)"
        )
        if os.environ.get("CI"):
            pytest.fail(reason)
        pytest.skip(reason)
    return path


@pytest.fixture(scope="session")
def portal(tmp_path_factory) -> Iterator[RunningPortal]:
    """The real portal (create_app under uvicorn in a thread) with one running Kabul session."""
    data = tmp_path_factory.mktemp("portal")
    settings = fast_settings(data)
    passwords = {"instructor": bootstrap_instructor(Database(data / DB_FILENAME), FAST_HASHER)}
    for name, role in USERS.items():
        add_user(data, name, role, password(name), FAST_HASHER)
        passwords[name] = password(name)
    with serving(create_app(settings)) as url, httpx.Client(base_url=url, timeout=10) as api:
        p = RunningPortal(url, passwords, api, data_dir=data)
        inst = p.bearer("instructor")
        r = api.post(
            "/api/sessions",
            headers=inst,
            json={"scenario": "kabul", "name": "browser tests", "time_scale": 4},
        )
        r.raise_for_status()
        p.session_id = r.json()["id"]
        api.post(f"/api/sessions/{p.session_id}/start", headers=inst).raise_for_status()
        try:
            yield p
        finally:
            api.post(f"/api/sessions/{p.session_id}/stop", headers=inst)


@pytest.fixture(scope="session")
def playwright_driver():
    """The one Playwright (sync API) of the test run; modules launch their browsers from it
    (two sync_playwright() at once in one thread are refused)."""
    _chromium()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        yield p


def launch_chromium(driver, args: tuple[str, ...] = ()):
    """Headless Debian Chromium (never a downloaded browser)."""
    return driver.chromium.launch(executable_path=_chromium(), headless=True, args=list(args))


@pytest.fixture(scope="session")
def browser(playwright_driver):
    """Headless Debian Chromium for the HCI tests."""
    b = launch_chromium(playwright_driver)
    try:
        yield b
    finally:
        b.close()


@pytest.fixture(scope="session")
def artifacts() -> Path:
    """Where screenshots go: $UASTB_ARTIFACTS or test-artifacts/web/ at the repo root."""
    root = Path(os.environ.get("UASTB_ARTIFACTS") or REPO / "test-artifacts" / "web")
    root.mkdir(parents=True, exist_ok=True)
    return root


@dataclass
class Tab:
    """A page in its own browser context, with the console errors and foreign requests it made."""

    page: object
    base: str
    errors: list[str] = field(default_factory=list)
    foreign: list[str] = field(default_factory=list)

    def login(self, name: str, pw: str) -> None:
        page = self.page
        page.goto(f"{self.base}/login")
        page.fill("#name", name)
        page.fill("#password", pw)
        page.click("#login-form button[type=submit]")
        page.wait_for_url("**/lobby", timeout=10_000)
        page.wait_for_selector("body[data-ready=true]", timeout=10_000)

    def clean(self) -> None:
        """No console errors, no uncaught exceptions, no requests off the portal's origin."""
        assert self.errors == [], self.errors
        assert self.foreign == [], self.foreign


@pytest.fixture
def tabs(browser, portal) -> Iterator:
    """A factory of Tabs (each its own context: own cookies); all closed after the test."""
    contexts = []
    local = (portal.url, portal.url.replace("http", "ws"), "data:", "blob:")

    def make() -> Tab:
        context = browser.new_context(viewport={"width": 1280, "height": 800})
        context.set_default_timeout(10_000)
        contexts.append(context)
        page = context.new_page()
        t = Tab(page, portal.url)
        page.on("console", lambda m: t.errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: t.errors.append(f"pageerror: {e}"))
        page.on("request", lambda r: None if r.url.startswith(local) else t.foreign.append(r.url))
        return t

    try:
        yield make
    finally:
        for c in contexts:
            c.close()


@pytest.fixture
def tab(tabs) -> Tab:
    return tabs()
