"""TLS identities of the test bed: a self-signed certificate made once and kept, or one given.

The chat XMPP server and the portal's https need a certificate. A training network rarely has
a CA of its own, so the test bed makes a self-signed one (ECDSA P-256, the names and addresses
it is reached by in its subjectAltName) into its data dir, keeps it across restarts (so a
browser's or an XMPP client's exception for it holds) and prints its SHA-256 fingerprint, which
users compare with what their client shows. A certificate and key given by the operator are
checked (readable, a pair, not expired) and used as they are.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import socket
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from uastb.private import write_private

VALID_DAYS = 825  # the longest lifetime browsers accept for a server certificate [SRC: CA/B]
RENEW_DAYS = 30  # a kept certificate closer than this to its end is made anew
CERT_NAME = "cert.pem"
KEY_NAME = "key.pem"


class TlsError(ValueError):
    """A certificate or key that cannot be used (unreadable, not a pair, expired)."""


@dataclass(frozen=True)
class TlsIdentity:
    """A certificate and its key on disk, and what a user checks of it."""

    cert_path: Path
    key_path: Path
    fingerprint_sha256: str  # AA:BB:… as browsers and XMPP clients show it
    names: tuple[str, ...]  # DNS names and IP addresses it is valid for
    not_after: dt.datetime
    self_signed: bool


def fingerprint(cert: x509.Certificate) -> str:
    """The SHA-256 fingerprint of ``cert`` as colon-separated upper-case hex pairs."""
    return ":".join(f"{b:02X}" for b in cert.fingerprint(hashes.SHA256()))


def default_names(host: str | None = None) -> list[str]:
    """The names a test bed on this machine is reached by: localhost, the loopback addresses,
    the host name, and ``host`` (e.g. the address given to ``--host``) unless it is a wildcard."""
    names = ["localhost", "127.0.0.1", "::1", socket.gethostname()]
    if host and host not in {"0.0.0.0", "::", ""}:
        names.append(host)
    return list(dict.fromkeys(n for n in names if n))


def _san(names: Iterable[str]) -> list[x509.GeneralName]:
    out: list[x509.GeneralName] = []
    for name in names:
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(name)))
        except ValueError:
            out.append(x509.DNSName(name))
    return out


def _names_of(cert: x509.Certificate) -> tuple[str, ...]:
    try:
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except x509.ExtensionNotFound:
        return ()
    dns = san.get_values_for_type(x509.DNSName)
    ips = [str(a) for a in san.get_values_for_type(x509.IPAddress)]
    return (*dns, *ips)


def _identity(cert_path: Path, key_path: Path, cert: x509.Certificate) -> TlsIdentity:
    return TlsIdentity(
        cert_path=cert_path,
        key_path=key_path,
        fingerprint_sha256=fingerprint(cert),
        names=_names_of(cert),
        not_after=cert.not_valid_after_utc,
        self_signed=cert.issuer == cert.subject,
    )


def load(cert_path: Path, key_path: Path, now: dt.datetime | None = None) -> TlsIdentity:
    """The identity of a PEM certificate (chain: the first is the server's) and its PEM key;
    TlsError saying what is wrong when they cannot serve."""
    cert_path, key_path = Path(cert_path), Path(key_path)
    try:
        cert = x509.load_pem_x509_certificates(cert_path.read_bytes())[0]
    except (OSError, ValueError, IndexError) as exc:
        raise TlsError(f"{cert_path}: not a readable PEM certificate ({exc})") from None
    try:
        key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
    except (OSError, ValueError, TypeError) as exc:
        raise TlsError(f"{key_path}: not a readable unencrypted PEM private key ({exc})") from None
    pub = serialization.PublicFormat.SubjectPublicKeyInfo
    enc = serialization.Encoding.DER
    if key.public_key().public_bytes(enc, pub) != cert.public_key().public_bytes(enc, pub):
        raise TlsError(f"{key_path} is not the key of the certificate {cert_path}")
    now = now or dt.datetime.now(dt.UTC)
    if cert.not_valid_after_utc <= now:
        raise TlsError(f"{cert_path} expired on {cert.not_valid_after_utc:%Y-%m-%d}")
    return _identity(cert_path, key_path, cert)


def make_self_signed(
    folder: Path, names: Sequence[str], now: dt.datetime | None = None
) -> TlsIdentity:
    """Write a new self-signed certificate for ``names`` (DNS names or IP addresses; the first
    is its common name) and its key into ``folder`` (key 0600)."""
    if not names:
        raise TlsError("a certificate needs at least one name")
    folder = Path(folder)
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    now = now or dt.datetime.now(dt.UTC)
    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name(
        [
            x509.NameAttribute(NameOID.COMMON_NAME, names[0]),
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, "UAS test bed (self-signed)"),
        ]
    )
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=VALID_DAYS))
        .add_extension(x509.SubjectAlternativeName(_san(names)), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                key_encipherment=False,
                content_commitment=False,
                data_encipherment=False,
                key_agreement=True,
                key_cert_sign=False,
                crl_sign=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
        .sign(key, hashes.SHA256())
    )
    key_pem = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    cert_path, key_path = folder / CERT_NAME, folder / KEY_NAME
    write_private(key_path, key_pem.decode())
    write_private(cert_path, cert.public_bytes(serialization.Encoding.PEM).decode())
    return _identity(cert_path, key_path, cert)


def kept_self_signed(
    folder: Path, names: Sequence[str], now: dt.datetime | None = None
) -> TlsIdentity:
    """The self-signed identity kept in ``folder`` when it is usable, covers every name in
    ``names`` and has more than RENEW_DAYS left; otherwise a new one (for the union of the
    names, so an address seen before stays valid)."""
    folder = Path(folder)
    now = now or dt.datetime.now(dt.UTC)
    cert_path, key_path = folder / CERT_NAME, folder / KEY_NAME
    if cert_path.exists() and key_path.exists():
        try:
            have = load(cert_path, key_path, now)
        except TlsError:
            have = None
        if have is not None:
            fresh = have.not_after - now > dt.timedelta(days=RENEW_DAYS)
            if fresh and set(names) <= set(have.names):
                return have
            if fresh:
                names = [*have.names, *(n for n in names if n not in have.names)]
    return make_self_signed(folder, names, now)
