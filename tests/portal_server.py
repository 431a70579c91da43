"""Test support: the real portal served by uvicorn on a free loopback port in a thread, and the
cheap settings tests use (one copy for every test module that needs a running portal)."""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx

from uastb.portal.deps import PortalSettings

FAST = {
    # no login delays and a cheap argon2id (the default costs ~90 ms per hash)
    "throttle_base_delay_s": 0.0,
    "throttle_max_delay_s": 0.0,
    "argon2_time_cost": 1,
    "argon2_memory_kib": 1024,
    "argon2_parallelism": 1,
}


@dataclass
class RunningPortal:
    """A portal a test fixture serves: its URL, the passwords, a bearer-authenticated API
    client, the app (for tests that look inside) and the session the fixture started."""

    url: str
    passwords: dict[str, str]
    api: httpx.Client
    app: object = None
    session_id: int = 0
    data_dir: Path | None = None

    def bearer(self, name: str) -> dict[str, str]:
        r = self.api.post(
            "/api/auth/token", data={"username": name, "password": self.passwords[name]}
        )
        r.raise_for_status()
        return {"Authorization": f"Bearer {r.json()['access_token']}"}

    def token(self, name: str) -> str:
        return self.bearer(name)["Authorization"].split(" ", 1)[1]


def fast_settings(
    data_dir: Path, secret_key: str = "web-tests-secret-key-0123456789"
) -> PortalSettings:
    return PortalSettings(data_dir=data_dir, secret_key=secret_key, **FAST)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def serving(app, name: str = "portal", timeout_s: float = 15.0) -> Iterator[str]:
    """Serve ``app`` (its lifespan included) until the block ends; yields the base URL. The
    server thread is stopped and joined on exit, also when the block raises."""
    import uvicorn

    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, name=name, daemon=True)
    thread.start()
    deadline = time.monotonic() + timeout_s
    try:
        while not server.started:
            if time.monotonic() > deadline or not thread.is_alive():
                raise RuntimeError(f"{name} did not start within {timeout_s:g} s")
            time.sleep(0.05)
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout_s)
        assert not thread.is_alive(), f"{name} did not stop"


@contextlib.contextmanager
def started_session(
    client, headers: dict[str, str], scenario: str = "crossing", time_scale: float = 20.0
) -> Iterator[int]:
    """A training session created and started through the API by ``headers`` (an instructor);
    its id; stopped afterwards."""
    sid = client.post(
        "/api/sessions", headers=headers, json={"scenario": scenario, "time_scale": time_scale}
    ).json()["id"]
    client.post(f"/api/sessions/{sid}/start", headers=headers)
    try:
        yield sid
    finally:
        client.post(f"/api/sessions/{sid}/stop", headers=headers)
