"""The supervisor of the test bed's children: notices exits, reaps, restarts, keeps pid files.

Every child the test bed starts (the chat Prosody, each session's Prosody) is ``adopt``-ed by one
``Supervisor``: a thread that polls its children every ``poll_s`` (0.2 s), so an exit is noticed
within a second whatever the event loops are doing, reaps the process, logs the event once and
restarts it in place (same ports, same data, hence the same accounts) after a bounded back-off.
After ``max_failures`` failed restarts in a row it gives up and tells the child's owner, who
decides what that means (a session goes to ``error``; chat falls back to portal-only).

Children die with the server: they are started with the parent-death signal set (SIGKILL when
the thread that started them ends, i.e. the server) in a process group of their own. A server
killed with SIGKILL cannot stop them itself, so the supervisor also keeps a pid file per child
in ``pid_dir``; ``reap_orphans`` (called by the next server on the same data dir) ends the
children of a crashed run — only after checking that the process is really the one recorded
(its start time and its command line, which names a config under that data dir), never by name.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import json
import logging
import os
import shutil
import signal
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from uastb.comms.reconnect import Backoff

log = logging.getLogger(__name__)

_PR_SET_PDEATHSIG = 1


def _load_prctl() -> Callable[..., int] | None:
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        return ctypes.CDLL(name, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


_prctl = _load_prctl()  # loaded here: between fork and exec a child must not load libraries


def child_preexec() -> None:
    """``preexec_fn`` of every supervised child: SIGKILL when the thread that started it (the
    server's) ends. Only one system call, no allocation beyond the call itself."""
    if _prctl is not None:
        _prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)


class Supervised(Protocol):
    """What the supervisor needs of a child (comms.prosody.ManagedProsody is one)."""

    name: str

    def exit_status(self) -> int | None:
        """The exit status once the process has ended (reaping it), else None."""
        ...

    def respawn(self) -> None:
        """Start the process again in place (quick: called on the supervisor's thread, which
        lives as long as the server, so the parent-death signal holds); raise if it cannot."""
        ...

    def wait_ready_blocking(self) -> None:
        """Wait until the respawned process serves; raise (having killed it) if it does not.
        (Called on a short-lived thread of its own.)"""
        ...


@dataclass(frozen=True)
class ChildEvent:
    """What happened to a supervised child: ``kind`` is "exited", "restarted" or "failed"."""

    kind: str
    child: str
    detail: str
    at: float  # time.monotonic()


Listener = Callable[[ChildEvent], None]


STABLE_S = 2.0
"""[PROP] A restarted child that stays up this long is well again (failures and back-off
reset); one that dies sooner counts as a failed restart, so a crash loop ends in "failed".
(Prosody serves ~0.3 s after it starts; 2 s lets a deliberate kill every few seconds, as in
benchmarks/bench_faults.py, count as separate outages.)"""


@dataclass
class _Watch:
    child: Supervised
    listener: Listener | None
    backoff: Backoff
    failures: int = 0
    retry_at: float | None = None  # monotonic time of the next restart attempt, while down
    down_since: float | None = None
    up_since: float | None = None  # when its last restart came up (until it is stable)
    restarting: threading.Thread | None = None  # the restart under way (a thread of its own)
    restart_error: Exception | None = None


# -- pid files ------------------------------------------------------------------------------------


def _proc_start_ticks(pid: int) -> int | None:
    """The process's start time in clock ticks since boot (/proc/PID/stat field 22)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2 :].split()
    return int(fields[19])


def _proc_cmdline(pid: int) -> list[str] | None:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return None
    return [a.decode(errors="replace") for a in raw.split(b"\0") if a]


class PidFiles:
    """One JSON file per running child in ``directory``: pid, start time, command line."""

    def __init__(self, directory: Path) -> None:
        self.directory = Path(directory)

    def _path(self, name: str) -> Path:
        safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in name)
        return self.directory / f"{safe}.json"

    def write(self, name: str, pid: int, argv: Sequence[str]) -> None:
        self.directory.mkdir(parents=True, exist_ok=True)
        record = {"name": name, "pid": pid, "start": _proc_start_ticks(pid), "argv": list(argv)}
        path = self._path(name)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(record))
        tmp.replace(path)

    def remove(self, name: str) -> None:
        with contextlib.suppress(FileNotFoundError):
            self._path(name).unlink()

    def records(self) -> list[tuple[Path, dict]]:
        out = []
        for path in sorted(self.directory.glob("*.json")):
            try:
                out.append((path, json.loads(path.read_text())))
            except (OSError, ValueError):
                out.append((path, {}))
        return out


def _is_ours(record: dict, owner_dir: Path) -> bool:
    """The recorded process still runs, is the same process (start time), runs the recorded
    command and its command line names a file under ``owner_dir`` (its config): never judged
    by name alone. The command's arguments must end its command line: a script started
    through its ``#!`` line runs as ``interpreter script args`` (Prosody is a Lua script)."""
    pid, start, argv = record.get("pid"), record.get("start"), record.get("argv")
    if not isinstance(pid, int) or pid <= 1 or not isinstance(argv, list) or not argv:
        return False
    if start is None or _proc_start_ticks(pid) != start:
        return False
    now = _proc_cmdline(pid)
    if now is None or len(now) < len(argv):
        return False
    program, args = argv[0], argv[1:]
    if now[len(now) - len(args) :] != args:
        return False
    if not any(Path(a).name == Path(program).name for a in now[: len(now) - len(args)]):
        return False
    root = str(owner_dir.resolve()) + os.sep
    return any(a.startswith(root) for a in args)


def _end_process(pid: int, grace_s: float = 3.0) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    while time.monotonic() < deadline:
        if _proc_start_ticks(pid) is None or _is_zombie(pid):
            return
        time.sleep(0.05)
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGKILL)


def _is_zombie(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat[stat.rindex(")") + 2 :].split()[0] == "Z"


def reap_orphans(pid_dir: Path, owner_dir: Path, scratch: Sequence[Path] = ()) -> list[str]:
    """End the children a crashed server left running (pid files in ``pid_dir``, checked to be
    really ours, see ``_is_ours``), remove their pid files and the stale ``scratch`` folders.
    Returns what was done, one line each (also logged)."""
    done: list[str] = []
    for path, record in PidFiles(pid_dir).records():
        if _is_ours(record, owner_dir):
            _end_process(record["pid"])
            done.append(f"ended {record.get('name')} (pid {record['pid']}) left by a previous run")
        path.unlink(missing_ok=True)
    for folder in scratch:
        if folder.exists():
            shutil.rmtree(folder, ignore_errors=True)
            done.append(f"removed stale scratch folder {folder}")
    for line in done:
        log.warning("supervisor: %s", line)
    return done


# -- the supervisor -------------------------------------------------------------------------------


class Supervisor:
    """Watches children in a thread of its own; see the module docstring."""

    def __init__(
        self,
        pid_dir: Path | None = None,
        *,
        poll_s: float = 0.2,
        max_failures: int = 3,
        backoff: Callable[[], Backoff] = lambda: Backoff(first_s=0.2, max_s=2.0),
    ) -> None:
        self.pid_files = PidFiles(pid_dir) if pid_dir is not None else None
        self.poll_s = poll_s
        self.max_failures = max_failures
        self._backoff = backoff
        self._watches: dict[int, _Watch] = {}
        self._lock = threading.Lock()  # guards the watch table
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False
        self.events: list[ChildEvent] = []  # every event, in order (for tests and benchmarks)

    # -- children ---------------------------------------------------------------------------------
    def adopt(self, child: Supervised, listener: Listener | None = None) -> None:
        """Watch ``child`` (already running) from now on; ``listener`` hears its events (on
        the supervisor's thread: it must be quick and thread-safe)."""
        with self._lock:
            self._watches[id(child)] = _Watch(child, listener, self._backoff())
        self._ensure_thread()

    def release(self, child: Supervised) -> None:
        """Stop watching ``child`` (its owner stops it on purpose; a restart under way is then
        the owner's to stop: ManagedProsody.stop does)."""
        with self._lock:
            self._watches.pop(id(child), None)

    def spawned(self, name: str, pid: int, argv: Sequence[str]) -> None:
        """A child process started (first start or restart): keep its pid file."""
        if self.pid_files is not None:
            self.pid_files.write(name, pid, argv)

    def ended(self, name: str) -> None:
        """A child process is gone for good (stopped or reaped): drop its pid file."""
        if self.pid_files is not None:
            self.pid_files.remove(name)

    def close(self) -> None:
        """Stop the thread (children are their owners' to stop)."""
        self._closed = True
        self._wake.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=15.0)

    # -- the thread -------------------------------------------------------------------------------
    def _ensure_thread(self) -> None:
        with self._lock:
            if self._thread is None or not self._thread.is_alive():
                self._closed = False
                self._thread = threading.Thread(target=self._main, name="supervisor", daemon=True)
                self._thread.start()

    def _main(self) -> None:
        while not self._closed:
            with self._lock:
                watches = list(self._watches.values())
            for w in watches:
                try:
                    self._check(w)
                except Exception:
                    log.exception("supervisor: checking %s failed", w.child.name)
            self._wake.wait(self.poll_s)

    def _watched(self, w: _Watch) -> bool:
        with self._lock:
            return self._watches.get(id(w.child)) is w

    def _check(self, w: _Watch) -> None:
        """One look at a child (on the supervisor's thread). A restart runs in a thread of its
        own, so one slow child never delays noticing another; no lock is held meanwhile."""
        if not self._watched(w):
            return
        now = time.monotonic()
        if w.restarting is not None:
            if not w.restarting.is_alive():
                self._restarted(w, now)
            return
        if w.down_since is None:
            status = w.child.exit_status()
            if status is None:
                if w.up_since is not None and now - w.up_since >= STABLE_S:
                    w.failures, w.up_since = 0, None
                    w.backoff.reset()
                return
            if w.up_since is not None:  # died again before it was stable: a failed restart
                w.up_since = None
                if self._failed(w, f"exited with status {status} {STABLE_S:g} s after it"):
                    return
            w.down_since = now
            w.retry_at = now + w.backoff.next_delay_s()
            self._emit(w, "exited", f"exited with status {status}; restarting")
            return
        if w.retry_at is not None and now >= w.retry_at:
            w.retry_at, w.restart_error = None, None
            try:
                w.child.respawn()  # here: the child's parent-death signal follows this thread
            except Exception as exc:
                if not self._failed(w, str(exc)):
                    w.retry_at = now + w.backoff.next_delay_s()
                return
            w.restarting = threading.Thread(
                target=self._wait_ready, args=(w,), name=f"ready-{w.child.name}", daemon=True
            )
            w.restarting.start()

    def _wait_ready(self, w: _Watch) -> None:
        try:
            w.child.wait_ready_blocking()
        except Exception as exc:
            w.restart_error = exc

    def _restarted(self, w: _Watch, now: float) -> None:
        w.restarting = None
        if not self._watched(w):
            return  # stopped by its owner meanwhile
        if w.restart_error is not None:
            if not self._failed(w, str(w.restart_error)):
                w.retry_at = now + w.backoff.next_delay_s()
            return
        down_s = now - (w.down_since or now)
        w.down_since, w.up_since = None, now
        self._emit(w, "restarted", f"back after {down_s:.2f} s")

    def _failed(self, w: _Watch, why: str) -> bool:
        """Count a failed restart; True when that was the last one allowed (gave up)."""
        w.failures += 1
        if w.failures < self.max_failures:
            log.info("supervisor: restart %d of %s failed: %s", w.failures, w.child.name, why)
            return False
        with self._lock:
            self._watches.pop(id(w.child), None)
        self._emit(w, "failed", f"{w.failures} restarts failed, giving up; the last: {why}")
        return True

    def _emit(self, w: _Watch, kind: str, detail: str) -> None:
        event = ChildEvent(kind, w.child.name, detail, time.monotonic())
        self.events.append(event)
        level = logging.ERROR if kind == "failed" else logging.WARNING
        log.log(level, "supervisor: %s %s", w.child.name, detail)
        if w.listener is not None:
            try:
                w.listener(event)
            except Exception:
                log.exception("supervisor: listener of %s failed", w.child.name)
