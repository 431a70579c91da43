"""The wheel works on its own (issue 15 item 7): built from a copy of the source tree (sdist, then
the wheel from the sdist, offline, no build isolation), installed into a fresh venv, run from a
directory outside the repository. It carries web/, scenarios/ and xml_routes/ as package data,
`uastb simulate` flies a bundled scenario named as a user types it in the repository, and
`uastb serve` starts its default Kabul session and serves the HCI pages.

The fresh venv has no pip and no dependencies of its own: a .pth file lists the test's
site-packages after its own, so uastb comes from the wheel and numpy & co. from the project's
venv (whose editable-install .pth is not read from there: only site dirs' .pth files are)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import sysconfig
import time
import zipfile
from pathlib import Path

import httpx
import pytest

from serve_process import free_port

pytestmark = pytest.mark.timeout(180)

REPO = Path(__file__).resolve().parents[1]
DATA_DIRS = ("web", "scenarios", "xml_routes")
BUILD_INPUTS = ("pyproject.toml", "setup.py", "MANIFEST.in", "README.md", "server", *DATA_DIRS)
_IGNORE = shutil.ignore_patterns("__pycache__", "*.py[co]", "*.egg-info", "build", "dist")


def _uv() -> str:
    beside = Path(sys.executable).with_name("uv")
    found = str(beside) if beside.is_file() else shutil.which("uv")
    if found is None:
        pytest.fail("uv is not installed (server/bootstrap.sh installs it into .venv)")
    return found


def _run(cmd: list, timeout: float = 60, **kw) -> subprocess.CompletedProcess:
    done = subprocess.run(
        [str(c) for c in cmd], capture_output=True, text=True, timeout=timeout, **kw
    )
    assert done.returncode == 0, f"{cmd}: exit {done.returncode}\n{done.stdout}\n{done.stderr}"
    return done


class Installed:
    """The fresh venv with the wheel in it, and how to run its Python outside the repository."""

    def __init__(self, root: Path, wheel: Path) -> None:
        self.root, self.wheel = root, wheel
        self.python = root / "env" / "bin" / "python"
        self.cwd = root / "elsewhere"
        self.env = {
            k: v for k, v in os.environ.items() if k not in {"PYTHONPATH", "VIRTUAL_ENV"}
        } | {"PYTHONUNBUFFERED": "1", "PYTHONNOUSERSITE": "1", "PYTHONSAFEPATH": "1"}

    def run(self, *args, timeout: float = 60) -> subprocess.CompletedProcess:
        return _run([self.python, *args], timeout, cwd=self.cwd, env=self.env)


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Installed:
    root = tmp_path_factory.mktemp("wheel")
    src = root / "src"
    src.mkdir()
    for name in BUILD_INPUTS:  # a copy: the build writes egg-info and build/ into its tree
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=_IGNORE, symlinks=True)
        else:
            shutil.copy2(path, src / name)
    dist = root / "dist"
    build = [_uv(), "build", "--offline", "--no-build-isolation", "--python", sys.executable]
    _run(
        [*build, "--out-dir", dist, src],
        timeout=120,
        env={k: v for k, v in os.environ.items() if k != "VIRTUAL_ENV"},
    )
    (wheel,) = dist.glob("uastb-*.whl")
    # a fresh venv of the same interpreter, without pip; the wheel alone, offline
    _run([sys.executable, "-m", "venv", "--without-pip", root / "env"])
    inst = Installed(root, wheel)
    inst.cwd.mkdir()
    _run([_uv(), "pip", "install", "--offline", "--no-deps", "--python", inst.python, wheel])
    site = inst.run("-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])")
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    Path(site.stdout.strip(), "_uastb_test_deps.pth").write_text("\n".join(sorted(deps)) + "\n")
    return inst


def _tree(path: Path) -> set[str]:
    skip = {".gitkeep", ".DS_Store"}
    return {
        p.relative_to(path).as_posix()
        for p in path.rglob("*")
        if p.is_file() and p.name not in skip and "__pycache__" not in p.parts
    }


def test_the_wheel_carries_the_three_folders(installed):
    names = set(zipfile.ZipFile(installed.wheel).namelist())
    for name in DATA_DIRS:
        prefix = f"uastb/_data/{name}/"
        inside = {n.removeprefix(prefix) for n in names if n.startswith(prefix)}
        assert inside == _tree(REPO / name), name
    assert "uastb/comms/prosody_modules/" in {n.rsplit("/", 1)[0] + "/" for n in names}


def test_the_installed_package_finds_its_data_through_the_resolver(installed):
    probe = """
import json, uastb
from uastb import resources
from uastb.scenario import loader, routes
print(json.dumps({
    "package": uastb.__file__,
    "web": str(resources.web_dir()),
    "scenarios": str(resources.scenarios_dir()),
    "xml_routes": str(resources.routes_dir()),
    "scenario_xsd": str(loader.schema_path()),
    "route_xsd": str(routes.schema_path()),
    "kabul": str(resources.bundled_scenario("kabul")),
}))
"""
    got = json.loads(installed.run("-c", probe).stdout)
    env = (installed.root / "env").resolve()
    package = Path(got["package"]).resolve()
    assert package.is_relative_to(env), got  # the wheel's copy, not the repository's source
    data = package.parent / "_data"
    assert Path(got["web"]) == data / "web" and (data / "web" / "login.html").is_file()
    assert (data / "web" / "hci.html").is_file() and (data / "web" / "js" / "api.js").is_file()
    assert Path(got["scenarios"]) == data / "scenarios"
    assert Path(got["xml_routes"]) == data / "xml_routes"
    assert Path(got["scenario_xsd"]).is_file() and Path(got["route_xsd"]).is_file()
    assert Path(got["kabul"]) == data / "scenarios" / "kabul.xml"
    for path in got.values():
        assert not Path(path).resolve().is_relative_to(REPO), got


def test_simulate_a_bundled_scenario_from_outside_the_repository(installed):
    out = installed.root / "out"
    # the path as the README writes it: it does not exist here, the bundled one is read
    assert not (installed.cwd / "scenarios").exists()
    args = ["scenarios/crossing.xml", "--out", out, "--until", "5", "--quiet"]
    installed.run("-m", "uastb.cli", "simulate", *args)
    for name in ("metrics.json", "tracks.csv", "search.png", "formation.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    # a name that is neither a file nor bundled: one line, exit 2
    bad = subprocess.run(
        [installed.python, "-m", "uastb.cli", "simulate", "nowhere", "--out", out],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=installed.cwd,
        env=installed.env,
    )
    assert bad.returncode == 2 and "nowhere" in bad.stderr and "Traceback" not in bad.stderr


def test_serve_starts_its_kabul_session_and_serves_the_pages(installed):
    port = free_port()
    cmd = [installed.python, "-m", "uastb.cli", "serve", "--data-dir", installed.root / "data"]
    cmd += ["--port", port, "--transport", "inproc"]  # the default scenario: kabul
    proc = subprocess.Popen(
        [str(c) for c in cmd],
        cwd=installed.cwd,
        env=installed.env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        lines, password = [], None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not any("portal at http://" in ln for ln in lines):
            line = proc.stdout.readline()
            if not line:
                pytest.fail(f"serve ended: {lines} {proc.stderr.read()}")
            lines.append(line)
            if line.startswith("first run:"):
                password = line.split("password ")[1].split()[0]
        assert any("portal at http://" in ln for ln in lines) and password, lines
        base = f"http://127.0.0.1:{port}"
        with httpx.Client(base_url=base, timeout=15) as web:
            login = web.get("/login")
            assert login.status_code == 200 and "<html" in login.text.lower()
            assert web.get("/static/js/api.js").status_code == 200
            assert web.get("/static/vendor/swagger-ui/swagger-ui-bundle.js").status_code == 200
            token = web.post(
                "/api/auth/token", data={"username": "instructor", "password": password}
            )
            assert token.status_code == 200, token.text
            h = {"Authorization": f"Bearer {token.json()['access_token']}"}
            scenarios = web.get("/api/sessions/scenarios", headers=h).json()
            assert {"kabul", "crossing"} <= set(scenarios), scenarios
            history = web.get("/api/sessions/history", headers=h).json()
            assert [(s["scenario"], s["state"]) for s in history] == [("kabul", "running")]
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGINT)
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(10)
