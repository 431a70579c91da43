"""uastb.tlscert: the self-signed identity is kept across calls and made anew only when it must
be (names it does not cover, close to its end, unusable); a given pair is refused with a clear
message when it cannot serve (not a pair, expired, unreadable); the key is its owner's alone."""

from __future__ import annotations

import datetime as dt
import hashlib
import ssl
import stat

import pytest
from cryptography import x509

from uastb import tlscert
from uastb.tlscert import RENEW_DAYS, VALID_DAYS, TlsError

T0 = dt.datetime(2030, 1, 1, tzinfo=dt.UTC)
NAMES = ["localhost", "127.0.0.1", "::1"]


def _mode(path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_self_signed_is_kept_across_calls_key_private_and_fingerprint_is_the_certs(tmp_path):
    folder = tmp_path / "tls"
    first = tlscert.kept_self_signed(folder, NAMES, now=T0)
    again = tlscert.kept_self_signed(folder, NAMES, now=T0 + dt.timedelta(days=100))
    assert again == first  # same files, same certificate: a browser's exception still holds
    assert first.self_signed and set(first.names) == set(NAMES)
    assert first.not_after == (T0 + dt.timedelta(days=VALID_DAYS)).replace(microsecond=0)
    assert _mode(folder) == 0o700 and _mode(first.key_path) == 0o600
    # the fingerprint printed is the SHA-256 of the certificate as it goes on the wire (DER)
    der = ssl.PEM_cert_to_DER_cert(first.cert_path.read_text())
    digest = hashlib.sha256(der).hexdigest().upper()
    assert first.fingerprint_sha256 == ":".join(digest[i : i + 2] for i in range(0, 64, 2))
    # IP addresses are IP entries of the subjectAltName (what TLS clients match an IP against)
    cert = x509.load_pem_x509_certificate(first.cert_path.read_bytes())
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert sorted(str(a) for a in san.get_values_for_type(x509.IPAddress)) == ["127.0.0.1", "::1"]
    assert san.get_values_for_type(x509.DNSName) == ["localhost"]


def test_self_signed_is_renewed_when_names_grow_keeping_the_old_ones(tmp_path):
    folder = tmp_path / "tls"
    first = tlscert.kept_self_signed(folder, NAMES, now=T0)
    subset = tlscert.kept_self_signed(folder, ["localhost"], now=T0)
    assert subset.fingerprint_sha256 == first.fingerprint_sha256  # fewer names: still covered
    grown = tlscert.kept_self_signed(folder, ["10.1.2.3"], now=T0)
    assert grown.fingerprint_sha256 != first.fingerprint_sha256
    assert set(grown.names) == {*NAMES, "10.1.2.3"}  # an address seen before stays valid
    assert tlscert.load(grown.cert_path, grown.key_path, now=T0) == grown  # the files agree


def test_self_signed_is_renewed_close_to_its_end(tmp_path):
    folder = tmp_path / "tls"
    first = tlscert.kept_self_signed(folder, NAMES, now=T0)
    window = first.not_after - dt.timedelta(days=RENEW_DAYS)
    before = tlscert.kept_self_signed(folder, NAMES, now=window - dt.timedelta(days=1))
    assert before.fingerprint_sha256 == first.fingerprint_sha256
    late = window + dt.timedelta(days=1)
    renewed = tlscert.kept_self_signed(folder, NAMES, now=late)
    assert renewed.fingerprint_sha256 != first.fingerprint_sha256
    assert renewed.not_after > first.not_after
    expired = first.not_after + dt.timedelta(days=400)  # long expired: made anew as well
    assert tlscert.kept_self_signed(folder, NAMES, now=expired).not_after > expired


def test_an_unusable_kept_pair_is_made_anew(tmp_path):
    folder = tmp_path / "tls"
    first = tlscert.kept_self_signed(folder, NAMES, now=T0)
    first.key_path.write_text("not a key\n")
    fresh = tlscert.kept_self_signed(folder, NAMES, now=T0)
    assert fresh.fingerprint_sha256 != first.fingerprint_sha256
    assert tlscert.load(fresh.cert_path, fresh.key_path, now=T0) == fresh


def test_load_refuses_a_mismatched_key_an_expired_cert_and_unreadable_files(tmp_path):
    a = tlscert.make_self_signed(tmp_path / "a", NAMES, now=T0)
    b = tlscert.make_self_signed(tmp_path / "b", NAMES, now=T0)
    assert tlscert.load(a.cert_path, a.key_path, now=T0) == a
    with pytest.raises(TlsError, match="is not the key of the certificate") as exc:
        tlscert.load(a.cert_path, b.key_path, now=T0)
    assert str(b.key_path) in str(exc.value) and str(a.cert_path) in str(exc.value)
    end = a.not_after + dt.timedelta(seconds=1)
    with pytest.raises(TlsError, match=f"expired on {a.not_after:%Y-%m-%d}"):
        tlscert.load(a.cert_path, a.key_path, now=end)
    with pytest.raises(TlsError, match="not a readable PEM certificate"):
        tlscert.load(a.key_path, a.key_path, now=T0)  # a key where the certificate belongs
    with pytest.raises(TlsError, match="not a readable unencrypted PEM private key"):
        tlscert.load(a.cert_path, a.cert_path, now=T0)
    with pytest.raises(TlsError, match="not a readable PEM certificate"):
        tlscert.load(tmp_path / "missing.pem", a.key_path, now=T0)
    assert issubclass(TlsError, ValueError)  # what `uastb serve` catches for a bad pair


def test_default_names_leave_out_wildcards_and_add_the_host():
    names = tlscert.default_names("0.0.0.0")
    assert names[:3] == ["localhost", "127.0.0.1", "::1"] and "0.0.0.0" not in names
    assert "::" not in tlscert.default_names("::")
    assert tlscert.default_names("192.168.5.7")[-1] == "192.168.5.7"
    assert len(set(tlscert.default_names("localhost"))) == len(tlscert.default_names("localhost"))
