"""`uastb serve` as a user runs it (a real process on a free loopback port): the first run prints
the instructor's password once and the URL; a busy port or a data dir already served is refused
at once with one line, touching nothing; Ctrl-C ends it cleanly without a traceback."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

pytestmark = pytest.mark.timeout(120)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(data: Path, port: int) -> subprocess.Popen:
    env = os.environ | {"UASTB_CHAT_XMPP": "0", "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "uastb.cli", "serve", "--data-dir", str(data)]
    cmd += ["--port", str(port), "--scenario", "crossing", "--transport", "inproc"]
    return subprocess.Popen(
        cmd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _until_url(proc: subprocess.Popen, timeout_s: float = 60.0) -> list[str]:
    lines: list[str] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line.rstrip("\n"))
        if "portal at http://" in line:
            return lines
    proc.kill()
    pytest.fail(f"no URL printed: {lines} {proc.stderr.read()}")


@pytest.fixture
def running(tmp_path):
    port = _free_port()
    proc = _serve(tmp_path / "data", port)
    try:
        lines = _until_url(proc)
        yield proc, port, tmp_path / "data", lines
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)


def test_first_run_password_url_refusals_and_a_clean_ctrl_c(running, tmp_path):
    proc, port, data, lines = running
    (first,) = [ln for ln in lines if ln.startswith("first run:")]
    password = first.split("password ")[1].split()[0]
    base = f"http://127.0.0.1:{port}"
    token = httpx.post(
        f"{base}/api/auth/token", data={"username": "instructor", "password": password}
    )
    assert token.status_code == 200, token.text
    h = {"Authorization": f"Bearer {token.json()['access_token']}"}
    before = httpx.get(f"{base}/api/sessions/history", headers=h).json()
    assert [s["state"] for s in before] == ["running"]

    # the same port again, or the same data dir on another port: one line, exit 2, nothing touched
    busy = _serve(tmp_path / "other", port)
    out, err = busy.communicate(timeout=60)
    assert busy.returncode == 2 and "cannot listen" in err and "--port" in err, err
    assert "Traceback" not in err and "session" not in out
    twice = _serve(data, _free_port())
    out, err = twice.communicate(timeout=60)
    assert twice.returncode == 2 and "another `uastb serve` is using" in err, err
    assert httpx.get(f"{base}/api/sessions/history", headers=h).json() == before

    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C in the terminal
    assert proc.wait(30) == 0
    err = proc.stderr.read()
    assert "Traceback" not in err, err
