"""Test and benchmark support: a real `uastb serve` process, its children's pid files, and a probe
that keeps asking /api/health while a test breaks things (one copy for the fault tests and
benchmarks/bench_faults.py)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pid_alive(pid: int) -> bool:
    """The process exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2] != "Z"


@dataclass
class ServeProcess:
    """``uastb serve`` on a free loopback port with its own data dir (a context manager)."""

    data_dir: Path
    args: list[str] = field(default_factory=list)
    env: dict[str, str] = field(default_factory=dict)
    port: int = field(default_factory=free_port)
    lines: list[str] = field(default_factory=list)
    password: str | None = None
    proc: subprocess.Popen | None = None
    scheme: str = "http"  # "https" once it printed an https URL (--tls-*)
    _api: httpx.Client | None = None

    @property
    def url(self) -> str:
        return f"{self.scheme}://127.0.0.1:{self.port}"

    def _popen(self) -> subprocess.Popen:
        env = os.environ | {"PYTHONUNBUFFERED": "1"} | self.env
        cmd = [sys.executable, "-m", "uastb.cli", "serve", "--data-dir", str(self.data_dir)]
        cmd += ["--port", str(self.port), *self.args]
        self.proc = subprocess.Popen(
            cmd,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        return self.proc

    def run_to_exit(self, timeout_s: float = 60.0) -> tuple[int, str, str]:
        """Run it expecting it to end by itself (a refusal): (exit status, stdout, stderr)."""
        out, err = self._popen().communicate(timeout=timeout_s)
        return self.proc.returncode, out, err

    def start(self, timeout_s: float = 60.0) -> ServeProcess:
        """Start it and return once it prints its URL (its password noted on a first run)."""
        self._popen()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            self.lines.append(line.rstrip("\n"))
            if line.startswith("first run:"):
                self.password = line.split("password ")[1].split()[0]
            if "portal at http://" in line or "portal at https://" in line:
                self.scheme = line.split("portal at ")[1].split(":", 1)[0]
                threading.Thread(target=self._drain, daemon=True).start()
                return self
        self.kill()
        raise RuntimeError(f"uastb serve printed no URL: {self.lines} {self.proc.stderr.read()}")

    def _drain(self) -> None:  # keep reading so that a full pipe never blocks the server
        proc = self.proc
        for line in proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def login(self, name: str = "instructor", password: str | None = None) -> httpx.Client:
        """An API client with a bearer token (the instructor with the first run's password)."""
        r = httpx.post(
            f"{self.url}/api/auth/token",
            data={"username": name, "password": password or self.password},
            timeout=10,
        )
        r.raise_for_status()
        client = httpx.Client(
            base_url=self.url,
            headers={"Authorization": f"Bearer {r.json()['access_token']}"},
            timeout=15,
        )
        self._api = client
        return client

    def pid_of(self, child: str) -> int | None:
        """The pid its supervisor recorded for ``child`` (e.g. "prosody-chat-xmpp")."""
        path = self.data_dir / "run" / "pids" / f"{child}.json"
        try:
            return int(json.loads(path.read_text())["pid"])
        except (OSError, ValueError, KeyError):
            return None

    def kill(self) -> None:
        """SIGKILL the server process alone (its children must die with it)."""
        if self.proc is not None and self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)

    def stop(self, timeout_s: float = 30.0) -> int | None:
        """SIGINT (Ctrl-C) and wait; SIGKILL of the whole group if it does not end."""
        if self._api is not None:
            self._api.close()
        if self.proc is None or self.proc.poll() is not None:
            return None if self.proc is None else self.proc.returncode
        os.kill(self.proc.pid, signal.SIGINT)
        try:
            return self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)
            return None

    def __enter__(self) -> ServeProcess:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


class HealthProbe:
    """Asks GET /api/health every ``period_s`` in a thread; keeps every latency and failure."""

    def __init__(self, url: str, period_s: float = 0.05, timeout_s: float = 2.0) -> None:
        self.url, self.period_s, self.timeout_s = url, period_s, timeout_s
        self.latencies_s: list[float] = []
        self.failures: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        with httpx.Client(timeout=self.timeout_s) as client:
            while not self._stop.is_set():
                t0 = time.perf_counter()
                try:
                    r = client.get(f"{self.url}/api/health")
                    r.raise_for_status()
                    self.latencies_s.append(time.perf_counter() - t0)
                except httpx.HTTPError as exc:
                    self.failures.append(f"{type(exc).__name__}: {exc}")
                self._stop.wait(self.period_s)

    def __enter__(self) -> HealthProbe:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(5)

    def percentile_ms(self, q: float) -> float:
        xs = sorted(self.latencies_s)
        if not xs:
            return float("nan")
        return 1000.0 * xs[min(len(xs) - 1, int(q / 100.0 * len(xs)))]
