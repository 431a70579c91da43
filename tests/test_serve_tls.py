"""`uastb serve` over https, as a user runs it (a real process on a free loopback port):
``--tls-self-signed`` makes a certificate into DATA/tls, prints the https URL and a fingerprint
that is the one the server presents, serves the API over https only and marks the session
cookie Secure; a given cert/key pair that cannot serve is refused at once with one line."""

from __future__ import annotations

import hashlib
import os
import signal
import ssl
import stat

import httpx
import pytest

from serve_process import ServeProcess
from uastb import tlscert

pytestmark = pytest.mark.timeout(120)
ARGS = ["--scenario", "", "--transport", "inproc"]
ENV = {"UASTB_CHAT_XMPP": "0"}  # no chat Prosody: this is about the portal's own socket


def _colon_sha256(der: bytes) -> str:
    digest = hashlib.sha256(der).hexdigest().upper()
    return ":".join(digest[i : i + 2] for i in range(0, len(digest), 2))


def test_self_signed_https_fingerprint_secure_cookie_and_no_plain_http(tmp_path):
    serve = ServeProcess(tmp_path / "data", [*ARGS, "--tls-self-signed"], env=ENV)
    try:
        serve.start()
        assert serve.scheme == "https", serve.lines
        assert any(f"portal at https://127.0.0.1:{serve.port}" in ln for ln in serve.lines)
        (line,) = [ln for ln in serve.lines if "SHA-256 fingerprint" in ln]
        printed = line.split("fingerprint ")[1].split()[0]
        cert = serve.data_dir / "tls" / "cert.pem"
        key = serve.data_dir / "tls" / "key.pem"
        assert stat.S_IMODE(key.stat().st_mode) == 0o600
        assert any(str(cert) in ln and "self-signed" in ln for ln in serve.lines)

        # what the server presents is the certificate whose fingerprint was printed
        der = ssl.PEM_cert_to_DER_cert(ssl.get_server_certificate(("127.0.0.1", serve.port)))
        assert _colon_sha256(der) == printed
        assert tlscert.load(cert, key).fingerprint_sha256 == printed

        # a client that trusts that certificate (as a browser after the user accepted it)
        trust = ssl.create_default_context(cafile=str(cert))
        with httpx.Client(base_url=serve.url, verify=trust, timeout=10) as api:
            health = api.get("/api/health")
            assert health.status_code == 200 and health.json()["ok"] is True
            login = api.post(
                "/api/auth/login", json={"name": "instructor", "password": serve.password}
            )
            assert login.status_code == 200, login.text
            cookie = login.headers["set-cookie"]
            assert "secure" in cookie.lower() and "httponly" in cookie.lower(), cookie
            assert api.get("/api/auth/me").json()["name"] == "instructor"  # cookie sent back

        # plain http on the https port gets no answer
        with pytest.raises(httpx.TransportError):
            httpx.get(f"http://127.0.0.1:{serve.port}/api/health", timeout=5)
    finally:
        if serve.proc is not None and serve.proc.poll() is None:
            os.killpg(serve.proc.pid, signal.SIGINT)
            try:
                serve.proc.wait(30)
            except Exception:
                os.killpg(serve.proc.pid, signal.SIGKILL)
                serve.proc.wait(10)
    err = serve.proc.stderr.read()
    assert serve.proc.returncode == 0 and "Traceback" not in err, err


def test_a_cert_key_pair_that_cannot_serve_is_refused_with_one_line_touching_nothing(tmp_path):
    a = tlscert.make_self_signed(tmp_path / "a", ["localhost", "127.0.0.1"])
    b = tlscert.make_self_signed(tmp_path / "b", ["localhost", "127.0.0.1"])
    data = tmp_path / "data"
    cases = {
        "is not the key of the certificate": ["--tls-cert", a.cert_path, "--tls-key", b.key_path],
        "go together": ["--tls-cert", a.cert_path],
        "not a readable PEM certificate": [
            "--tls-cert",
            tmp_path / "no.pem",
            "--tls-key",
            a.key_path,
        ],
        "not both": ["--tls-self-signed", "--tls-cert", a.cert_path, "--tls-key", a.key_path],
    }
    for expected, extra in cases.items():
        serve = ServeProcess(data, [*ARGS, *map(str, extra)], env=ENV)
        code, out, err = serve.run_to_exit(timeout_s=30)
        assert code == 2, (expected, code, out, err)
        assert out == "" and len(err.strip().splitlines()) == 1, (expected, err)
        assert err.startswith("uastb: ") and expected in err, (expected, err)
        assert not data.exists()  # nothing made, nothing bound
