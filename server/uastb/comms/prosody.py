"""Managed Prosody: a project-local XMPP server child process (config, accounts, life cycle)."""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import hmac
import logging
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import threading
import time
import urllib.parse
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING

from uastb.comms.supervisor import ChildEvent, child_preexec
from uastb.private import make_private_tree, write_private

if TYPE_CHECKING:
    from uastb.comms.supervisor import Supervisor

log = logging.getLogger(__name__)

DEBIAN_PACKAGE = "prosody"
_STOP_GRACE_S = 5.0
_SIGTERM_SAFE_DELAY_S = 0.3  # mod_posix installs its SIGTERM handler a moment after the port opens
_REGISTER_CONCURRENCY = max(2, 2 * (os.cpu_count() or 1))
SCRAM_ITERATIONS = 10000  # Prosody 0.12's default_iteration_count for SCRAM-SHA-1
_UMASK = 0o077  # the server's files (log, data, pid) are its owner's alone
# Localparts that nodeprep leaves as they are and passwords that SASLprep leaves as they are:
# their account files can be written here; anything else goes through prosodyctl on stdin.
_PLAIN_LOCALPART = re.compile(r"[a-z0-9][a-z0-9._-]{0,1022}")
_PLAIN_PASSWORD = re.compile(r"[\x21-\x7e]+")


class ProsodyNotFound(RuntimeError):
    """Raised when the prosody / prosodyctl executables are not on PATH."""

    def __init__(self) -> None:
        super().__init__(
            "Prosody is not installed: 'prosody' and 'prosodyctl' must be on PATH. "
            f"On Debian/Ubuntu: apt-get install {DEBIAN_PACKAGE}"
        )


class ProsodyError(RuntimeError):
    """Prosody failed to start, to register an account, or to stop."""


def prosody_available() -> bool:
    """True when both ``prosody`` and ``prosodyctl`` are on PATH."""
    return shutil.which("prosody") is not None and shutil.which("prosodyctl") is not None


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port on ``host`` that was free a moment ago (bind to port 0, read, close)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def _lua_str(value: str) -> str:
    """A Lua double-quoted string literal for ``value``."""
    escaped = value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{escaped}"'


def _path_encode(value: str) -> str:
    """A name as Prosody's datamanager spells it on disk: every byte but [A-Za-z0-9] as %xx."""
    return "".join(
        chr(b) if chr(b).isascii() and chr(b).isalnum() else f"%{b:02x}" for b in value.encode()
    )


def scram_sha1_keys(password: str, salt: str, iterations: int) -> tuple[str, str]:
    """(StoredKey, ServerKey) in hex of SCRAM-SHA-1 (RFC 5802 §3), as internal_hashed stores:
    SaltedPassword = PBKDF2-HMAC-SHA1(password, salt, i); StoredKey = SHA1(HMAC(SP, "Client
    Key")); ServerKey = HMAC(SP, "Server Key")."""
    salted = hashlib.pbkdf2_hmac("sha1", password.encode(), salt.encode(), iterations)
    client_key = hmac.new(salted, b"Client Key", hashlib.sha1).digest()
    server_key = hmac.new(salted, b"Server Key", hashlib.sha1).digest()
    return hashlib.sha1(client_key).hexdigest(), server_key.hex()


def account_file_text(password: str, iterations: int = SCRAM_ITERATIONS) -> str:
    """The Lua text of an internal_hashed account file for ``password`` (a fresh salt)."""
    salt = secrets.token_hex(16)
    stored_key, server_key = scram_sha1_keys(password, salt, iterations)
    return (
        "return {\n"
        f'\t["iteration_count"] = {int(iterations)};\n'
        f'\t["salt"] = "{salt}";\n'
        f'\t["stored_key"] = "{stored_key}";\n'
        f'\t["server_key"] = "{server_key}";\n'
        "};\n"
    )


def _lua_list(values: Sequence[str]) -> str:
    """The items of a Lua list of strings: ``"a"; "b";``."""
    return " ".join(f"{_lua_str(v)};" for v in values)


PROJECT_MODULES_DIR = Path(__file__).with_name("prosody_modules")
"""The project's own Prosody modules (mod_uastb_chat.lua: the chat rules)."""


@dataclass(frozen=True)
class TlsFiles:
    """A PEM certificate (chain) and its key for a server's STARTTLS."""

    cert: Path
    key: Path


def _lua_value(value: bool | int | float | str) -> str:
    """A Lua literal for a config option value (boolean, number or string)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    return _lua_str(str(value))


DEFAULT_MUC_OPTIONS: dict[str, bool | int | float | str] = {
    "muc_room_locking": False,
    "muc_room_default_history_length": 0,
}
"""Options of the MUC component (rooms usable at once, no history replay on join)."""


def render_config(
    run_dir: Path,
    domain: str,
    port: int,
    host: str,
    *,
    admins: Sequence[str] = (),
    muc_options: Mapping[str, bool | int | float | str] | None = None,
    tls: TlsFiles | None = None,
    modules: Sequence[str] = (),
    muc_modules: Sequence[str] = (),
    options: Mapping[str, bool | int | float | str] | None = None,
) -> str:
    """The Prosody 0.12 config text: no s2s, Nagle off; plaintext SCRAM on loopback, or with
    ``tls`` STARTTLS required on every c2s stream (nothing, not even SCRAM, before it).

    ``admins`` (bare JIDs) are server admins, hence owners of every MUC room; ``muc_options``
    are added to (or override) DEFAULT_MUC_OPTIONS of the ``conference.<domain>`` component.
    ``modules`` are loaded on the host, ``muc_modules`` on the MUC component (either may name
    the project's own modules in PROJECT_MODULES_DIR); ``options`` are further global options."""
    rd = run_dir.resolve()
    log_file = _lua_str(str(rd / "prosody.log"))
    root = "run_as_root = true\n" if os.geteuid() == 0 else ""
    admin_line = ""
    if admins:
        admin_line = "admins = { " + " ".join(f"{_lua_str(a)};" for a in admins) + " }\n"
    muc = {**DEFAULT_MUC_OPTIONS, **(muc_options or {})}
    muc_lines = "".join(f"    {k} = {_lua_value(v)}\n" for k, v in muc.items())
    if muc_modules:
        muc_lines += f"    modules_enabled = {{ {_lua_list(muc_modules)} }}\n"
    extra = "".join(f"{k} = {_lua_value(v)}\n" for k, v in (options or {}).items())
    enabled = ["disco", "saslauth", "roster", "ping", "posix", *modules]
    disabled = ["s2s", "offline", "smacks"]
    if tls is None:
        security = "c2s_require_encryption = false\nallow_unencrypted_plain_auth = true\n"
        disabled.append("tls")
    else:
        enabled.append("tls")
        security = (
            "c2s_require_encryption = true\nallow_unencrypted_plain_auth = false\n"
            f"ssl = {{ certificate = {_lua_str(str(tls.cert))}; "
            f"key = {_lua_str(str(tls.key))}; }}\n"
        )
    return f"""-- Generated by uastb.comms.prosody; do not edit (rewritten on every start).
{root}{admin_line}data_path = {_lua_str(str(rd / "data"))}
pidfile = {_lua_str(str(rd / "prosody.pid"))}
log = {{ {{ levels = {{ min = "info" }}, to = "file", filename = {log_file} }} }}
interfaces = {{ {_lua_str(host)} }}
c2s_interfaces = {{ {_lua_str(host)} }}
c2s_ports = {{ {int(port)} }}
s2s_ports = {{ }}
component_ports = {{ }}
http_ports = {{ }}
https_ports = {{ }}
c2s_direct_tls_ports = {{ }}
{security}authentication = "internal_hashed"
storage = "internal"
umask = "077"
network_settings = {{ nagle = false }}
certificates = {_lua_str(str(rd / "certs"))}
allow_registration = false
plugin_paths = {{ {_lua_str(str(PROJECT_MODULES_DIR))} }}
modules_enabled = {{ {_lua_list(enabled)} }}
modules_disabled = {{ {_lua_list(disabled)} }}
{extra}
VirtualHost {_lua_str(domain)}

Component {_lua_str("conference." + domain)} "muc"
{muc_lines}"""


class ManagedProsody:
    """A Prosody 0.12 server on loopback whose config, data, pid and log live in ``run_dir``.

    Use as ``async with ManagedProsody(run_dir) as server:`` or call ``start()``/``stop()``.
    Accounts can be registered before or after start: their files are written straight into
    the data dir (SCRAM keys, mode 0600), no password ever on a command line. ``run_dir`` is
    0700 and every file in it 0600. Nothing under /etc or /var is touched,
    so several instances (different run_dir and port) can run side by side. With a
    ``supervisor`` (comms.supervisor) the server is watched from its start to its ``stop``:
    restarted in place when it dies, ``on_event`` told of every exit, restart and give-up.
    The process dies with the thread that started it (parent-death signal).
    """

    def __init__(
        self,
        run_dir: Path,
        domain: str = "localhost",
        port: int | None = None,
        *,
        host: str = "127.0.0.1",
        start_timeout_s: float = 10.0,
        admins: Sequence[str] = (),
        muc_options: Mapping[str, bool | int | float | str] | None = None,
        tls: TlsFiles | None = None,
        modules: Sequence[str] = (),
        muc_modules: Sequence[str] = (),
        options: Mapping[str, bool | int | float | str] | None = None,
        supervisor: Supervisor | None = None,
        on_event: Callable[[ChildEvent], None] | None = None,
    ) -> None:
        if not prosody_available():
            raise ProsodyNotFound()
        self.run_dir = Path(run_dir).resolve()
        self.domain = domain
        self.host = host
        self.port = int(port) if port is not None else free_tcp_port(host)
        self.start_timeout_s = start_timeout_s
        self.admins = tuple(admins)
        self.muc_options = dict(muc_options or {})
        self.tls = tls
        self.modules = tuple(modules)
        self.muc_modules = tuple(muc_modules)
        self.options = dict(options or {})
        self.config_path = self.run_dir / "prosody.cfg.lua"
        self.log_path = self.run_dir / "prosody.log"
        self.ready_at: float | None = None  # time.monotonic() when the port last accepted
        self.returncode: int | None = None  # exit status of the last server process reaped
        self.supervisor = supervisor
        self.on_event = on_event
        self.name = f"prosody-{self.run_dir.name}"
        self._proc: subprocess.Popen[bytes] | None = None
        self._proc_lock = threading.Lock()  # the supervisor's thread restarts the process
        self._stopped = True
        self._write_config()

    @property
    def muc_domain(self) -> str:
        return f"conference.{self.domain}"

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None

    def _write_config(self) -> None:
        self.run_dir.mkdir(mode=0o700, parents=True, exist_ok=True)
        for sub in ("data", "certs"):
            (self.run_dir / sub).mkdir(mode=0o700, exist_ok=True)
        make_private_tree(self.run_dir)
        text = render_config(
            self.run_dir,
            self.domain,
            self.port,
            self.host,
            admins=self.admins,
            muc_options=self.muc_options,
            tls=self.tls,
            modules=self.modules,
            muc_modules=self.muc_modules,
            options=self.options,
        )
        write_private(self.config_path, text)

    # -- accounts ---------------------------------------------------------------------------

    async def register(self, user: str, password: str) -> None:
        """Create (or reset) account ``user@domain`` with ``password``."""
        await self.register_many({user: password})

    async def register_many(self, accounts: Mapping[str, str]) -> None:
        """Create (or reset) many accounts, before or while the server runs.

        Plain accounts (an ASCII localpart and password that nodeprep and SASLprep leave as
        they are; every entity's and portal user's is) get an account file written here, as
        internal_hashed stores it: a fresh salt, SCRAM-SHA-1 keys, mode 0600, renamed into
        place, so Prosody reads it at the next login (it keeps no cache of accounts). The
        others go through ``prosodyctl adduser``/``passwd`` with the password on stdin."""
        plain = {
            u: p
            for u, p in accounts.items()
            if _PLAIN_LOCALPART.fullmatch(u) and _PLAIN_PASSWORD.fullmatch(p)
        }
        if plain:
            await asyncio.to_thread(self._write_accounts, plain)
        sem = asyncio.Semaphore(_REGISTER_CONCURRENCY)

        async def one(user: str, password: str) -> None:
            async with sem:
                await self._register_on_stdin(user, password)

        await asyncio.gather(*(one(u, p) for u, p in accounts.items() if u not in plain))

    def accounts_dir(self) -> Path:
        """Where the server keeps the accounts of ``domain`` (data/<host>/accounts)."""
        return self.run_dir / "data" / _path_encode(self.domain) / "accounts"

    def account_names(self) -> set[str]:
        """The localparts of the accounts on disk (blocking; read from the account files)."""
        folder = self.accounts_dir()
        if not folder.is_dir():
            return set()
        return {
            urllib.parse.unquote(f.name.removesuffix(".dat"))
            for f in folder.iterdir()
            if f.name.endswith(".dat")
        }

    def forget_accounts(self, users: Iterable[str]) -> None:
        """Delete the account files of ``users`` (localparts), which then cannot log in: for a
        server that is not running (a running one ends sessions only through its own
        commands, e.g. XEP-0133 delete-user). Blocking."""
        folder = self.accounts_dir()
        for user in users:
            with contextlib.suppress(FileNotFoundError):
                (folder / f"{_path_encode(user)}.dat").unlink()

    def _write_accounts(self, accounts: Mapping[str, str]) -> None:
        folder = self.accounts_dir()
        folder.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        folder.mkdir(mode=0o700, exist_ok=True)
        for user, password in accounts.items():
            write_private(folder / f"{_path_encode(user)}.dat", account_file_text(password))

    async def _register_on_stdin(self, user: str, password: str) -> None:
        """``prosodyctl adduser`` (``passwd`` for an existing account) with the password twice
        on stdin (prosodyctl reads a non-tty stdin): it never appears in any argv."""
        jid = f"{user}@{self.domain}"
        feed = f"{password}\n{password}\n".encode()
        try:
            await self._prosodyctl("adduser", jid, stdin=feed)
        except ProsodyError as exc:
            if "already exists" not in str(exc):
                raise
            await self._prosodyctl("passwd", jid, stdin=feed)

    async def unregister(self, user: str) -> None:
        """Delete account ``user@domain`` (an error if it does not exist)."""
        await self._prosodyctl("deluser", f"{user}@{self.domain}")

    async def _prosodyctl(self, *args: str, stdin: bytes | None = None) -> None:
        proc = await asyncio.create_subprocess_exec(
            "prosodyctl",
            "--config",
            str(self.config_path),
            *args,
            stdin=subprocess.DEVNULL if stdin is None else subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            umask=_UMASK,
        )
        out, _ = await proc.communicate(stdin)
        if proc.returncode != 0 or b"already exists" in out:
            msg = out.decode(errors="replace").strip()
            raise ProsodyError(f"prosodyctl {' '.join(args[:2])} failed ({proc.returncode}): {msg}")

    # -- life cycle ---------------------------------------------------------------------------

    async def start(self) -> None:
        """Start ``prosody -F``; return once the c2s port accepts (plus the SIGTERM-safe delay)."""
        if self.running:
            raise ProsodyError(f"Prosody in {self.run_dir} is already running")
        self._write_config()
        self._stopped = False
        self._spawn()
        try:
            await asyncio.to_thread(self.wait_ready_blocking)  # (the loop serves meanwhile)
        except BaseException:
            self._kill_now()
            raise
        if self.supervisor is not None:
            self.supervisor.adopt(self, self.on_event)

    def _spawn(self) -> None:
        argv = ["prosody", "--config", str(self.config_path), "-F"]
        with self._proc_lock:
            if self._stopped:
                raise ProsodyError(f"Prosody in {self.run_dir} was stopped")
            fd = os.open(
                self.run_dir / "prosody.stdout", os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600
            )
            with os.fdopen(fd, "ab") as out:
                self._proc = subprocess.Popen(
                    argv,
                    stdin=subprocess.DEVNULL,
                    stdout=out,
                    stderr=subprocess.STDOUT,
                    cwd=self.run_dir,
                    start_new_session=True,
                    preexec_fn=child_preexec,
                    umask=_UMASK,  # the log is created before mod_posix applies `umask`
                )
            if self.supervisor is not None:
                self.supervisor.spawned(self.name, self._proc.pid, argv)

    # -- what the supervisor calls (on its thread) ------------------------------------------------
    def exit_status(self) -> int | None:
        """The exit status once the server process has ended (reaped), else None."""
        proc = self._proc
        if proc is None:
            return None
        status = proc.poll()
        if status is not None:
            self.returncode = status
        return status

    def respawn(self) -> None:
        """Start the server again on the same port with the same data (accounts, rooms)."""
        self._spawn()

    def wait_ready_blocking(self) -> None:
        """Wait until the server process just spawned accepts on its port (plus the SIGTERM-safe
        delay); ProsodyError, the process killed, if it exits or does not within
        ``start_timeout_s``. (Blocking: run it in a thread — the supervisor's, or to_thread.)"""
        deadline = time.monotonic() + self.start_timeout_s
        while True:
            proc = self._proc
            if proc is None or proc.poll() is not None:
                code = None if proc is None else proc.returncode
                raise ProsodyError(
                    f"Prosody exited with {code} while starting; see {self.log_path}:\n"
                    f"{self._log_tail()}"
                )
            try:
                with socket.create_connection((self.host, self.port), timeout=0.5):
                    pass
            except OSError:
                if time.monotonic() > deadline:
                    self._kill_now()
                    raise ProsodyError(
                        f"Prosody did not open {self.host}:{self.port} within "
                        f"{self.start_timeout_s} s; see {self.log_path}:\n{self._log_tail()}"
                    ) from None
                time.sleep(0.02)
                continue
            self.ready_at = time.monotonic()
            time.sleep(_SIGTERM_SAFE_DELAY_S)
            return

    def _log_tail(self, lines: int = 15) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return "(no log)"

    async def stop(self) -> None:
        """SIGTERM, then SIGKILL after 5 s; reap the process. No-op when not running."""
        if self.supervisor is not None:
            self.supervisor.release(self)
        with self._proc_lock:
            self._stopped = True  # a restart under way on the supervisor's thread stops here
        proc = self._proc
        if proc is None:
            return
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            if not await self._wait_exit(_STOP_GRACE_S):
                log.warning("Prosody %s ignored SIGTERM for %s s; killing", proc.pid, _STOP_GRACE_S)
                proc.kill()
                await self._wait_exit(_STOP_GRACE_S)
        self.returncode = proc.returncode
        self._proc = None
        if self.supervisor is not None:
            self.supervisor.ended(self.name)

    async def restart(self) -> None:
        """Stop (gracefully) and start again on the same port with the same data."""
        await self.stop()
        await self.start()

    async def kill(self) -> None:
        """SIGKILL the server (a crash, for fault tests) and reap it."""
        proc = self._proc
        if proc is None:
            return
        if proc.poll() is None:
            proc.kill()
            await self._wait_exit(_STOP_GRACE_S)
        self.returncode = proc.returncode
        with self._proc_lock:
            if self._proc is proc:  # not one the supervisor has started meanwhile
                self._proc = None

    async def _wait_exit(self, timeout_s: float) -> bool:
        proc = self._proc
        assert proc is not None
        deadline = time.monotonic() + timeout_s
        while proc.poll() is None:
            if time.monotonic() > deadline:
                return False
            await asyncio.sleep(0.01)
        return True

    def _kill_now(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait(_STOP_GRACE_S)
        if self._proc is not None:
            self.returncode = self._proc.returncode
        self._proc = None

    async def __aenter__(self) -> ManagedProsody:
        await self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.stop()

    def __del__(self) -> None:
        # Last resort so an abandoned instance never outlives the interpreter.
        with contextlib.suppress(Exception):
            self._kill_now()
