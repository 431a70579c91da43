"""`uastb serve` as a user runs it (a real process on a free loopback port): the first run prints
the instructor's password once and the URL; a busy port or a data dir already served is refused
at once with one line, touching nothing; Ctrl-C ends it cleanly without a traceback."""

from __future__ import annotations

import os
import signal
import stat

import httpx
import pytest

from serve_process import ServeProcess

pytestmark = pytest.mark.timeout(120)
ARGS = ["--scenario", "crossing", "--transport", "inproc"]


@pytest.fixture
def running(tmp_path):
    serve = ServeProcess(tmp_path / "data", ARGS)
    try:
        yield serve.start()
    finally:
        if serve.proc is not None and serve.proc.poll() is None:
            os.killpg(serve.proc.pid, signal.SIGKILL)
            serve.proc.wait(10)


def test_first_run_password_url_refusals_and_a_clean_ctrl_c(running, tmp_path):
    proc, port, data, lines = running.proc, running.port, running.data_dir, list(running.lines)
    (first,) = [ln for ln in lines if ln.startswith("first run:")]
    password = first.split("password ")[1].split()[0]
    base = running.url
    token = httpx.post(
        f"{base}/api/auth/token", data={"username": "instructor", "password": password}
    )
    assert token.status_code == 200, token.text
    h = {"Authorization": f"Bearer {token.json()['access_token']}"}
    before = httpx.get(f"{base}/api/sessions/history", headers=h).json()
    assert [s["state"] for s in before] == ["running"]

    # the same port again, or the same data dir on another port: one line, exit 2, nothing touched
    code, out, err = ServeProcess(tmp_path / "other", ARGS, port=port).run_to_exit()
    assert code == 2 and "cannot listen" in err and "--port" in err, err
    assert "Traceback" not in err and "session" not in out
    code, out, err = ServeProcess(data, ARGS).run_to_exit()
    assert code == 2 and "another `uastb serve` is using" in err, err
    assert httpx.get(f"{base}/api/sessions/history", headers=h).json() == before

    # the data is its owner's alone: the dir 0700, the database, key and recordings 0600
    assert stat.S_IMODE(data.stat().st_mode) == 0o700
    private = [data / "portal.sqlite3", data / "secret.key", *data.glob("recordings/*")]
    assert len(private) >= 3
    assert {p.name: oct(stat.S_IMODE(p.stat().st_mode)) for p in private} == {
        p.name: "0o600" for p in private
    }

    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C in the terminal
    assert proc.wait(30) == 0
    err = proc.stderr.read()
    assert "Traceback" not in err, err
