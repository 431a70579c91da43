#!/usr/bin/env bash
# Set up the test bed on a fresh Debian/Ubuntu machine and run it.
#   server/bootstrap.sh run  [uastb serve options]      set up, then serve the portal flying Kabul
#   server/bootstrap.sh test [pytest options]           set up, then run the whole test suite
#   server/bootstrap.sh setup                           only set up (.venv with the package and tools)
# Idempotent: a second call skips what is already there.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
VENV="$ROOT/.venv"

as_root() { if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi; }

apt_packages=(python3 python3-venv python3-dev gcc prosody tcpdump)
# A Python 3.11+ on PATH that can make venvs with pip (e.g. pyenv) makes Debian's python3 optional.
python_ok=0
if python3 -c 'import sys, venv, ensurepip; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
    python_ok=1
fi
missing=()
for p in "${apt_packages[@]}"; do
    case "$p" in python3*) [ "$python_ok" -eq 1 ] && continue ;; esac
    dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ] && command -v apt-get >/dev/null; then
    echo "[bootstrap] installing system packages: ${missing[*]}"
    as_root apt-get update -qq
    DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq "${missing[@]}"
fi

if [ ! -x "$VENV/bin/python" ]; then
    echo "[bootstrap] creating $VENV"
    python3 -m venv "$VENV"
fi
if [ ! -x "$VENV/bin/uv" ]; then
    "$VENV/bin/python" -m pip --version >/dev/null 2>&1 || "$VENV/bin/python" -m ensurepip >/dev/null
    "$VENV/bin/python" -m pip install -q --disable-pip-version-check uv
fi
stamp="$VENV/.installed-$(sha1sum pyproject.toml | cut -c1-12)"
if [ ! -f "$stamp" ]; then
    echo "[bootstrap] installing the uastb package and its dependencies"
    # --system-certs: trust the system's CA store (sites behind a TLS-inspecting proxy), as pip does
    VIRTUAL_ENV="$VENV" "$VENV/bin/uv" pip install -q --system-certs --python "$VENV/bin/python" \
        -e ".[dev]"
    rm -f "$VENV"/.installed-*; touch "$stamp"
fi

cmd=${1:-run}; shift || true
case "$cmd" in
    setup) echo "[bootstrap] ready: $VENV/bin/uastb" ;;
    run)   exec "$VENV/bin/uastb" serve --data-dir data --scenario kabul "$@" ;;
    test)
        # browser tests drive Debian's Chromium through Playwright (never a downloaded browser)
        if ! command -v chromium >/dev/null && command -v apt-get >/dev/null; then
            echo "[bootstrap] installing chromium for the browser tests"
            as_root apt-get update -qq
            DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq chromium
        fi
        if [ $# -gt 0 ]; then exec "$VENV/bin/python" -m pytest "$@"; fi
        # The whole suite: the non-browser tests on up to 2 workers (pytest-xdist; a module's
        # tests stay together, see tests/conftest.py), then the browser tests in a process of
        # their own, so what the earlier tests' in-process portals leave behind cannot slow
        # their page waits.
        rc=0
        workers=$(nproc 2>/dev/null || echo 1)
        [ "$workers" -gt 2 ] && workers=2
        [ "$workers" -lt 2 ] && workers=0
        "$VENV/bin/python" -m pytest -n "$workers" --dist loadgroup --ignore=tests/web || rc=$?
        "$VENV/bin/python" -m pytest tests/web || rc=$?
        exit $rc ;;
    *)     echo "usage: server/bootstrap.sh {run|test|setup} [args...]" >&2; exit 2 ;;
esac
