"""How every XMPP client of the test bed secures its stream: one policy, three modes.

- ``off``: plaintext SCRAM, no STARTTLS — only for the test bed's own Prosody on loopback,
  where TLS would buy nothing and costs every session's start.
- ``optional``: STARTTLS when the server offers it, plaintext SCRAM otherwise.
- ``required``: STARTTLS or no login at all (no SASL mechanism is allowed unencrypted): what
  an external server demanding encryption (ejabberd's default, Prosody's
  ``c2s_require_encryption``) needs, and what a client on a network should insist on.

The server's certificate is checked against the system's CAs, or against ``ca_file`` (e.g.
the test bed's self-signed certificate, or a classroom CA), and must name the XMPP domain.
"""

from __future__ import annotations

import ipaddress
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from slixmpp import ClientXMPP
from slixmpp.xmlstream.handler import Callback
from slixmpp.xmlstream.matcher import MatchXPath

log = logging.getLogger(__name__)
_STREAMS = "http://etherx.jabber.org/streams"
_TLS = "urn:ietf:params:xml:ns:xmpp-tls"

TlsMode = Literal["off", "optional", "required"]
TLS_MODES: tuple[str, ...] = ("off", "optional", "required")


@dataclass(frozen=True)
class ClientTls:
    """A client's TLS policy (see the module text)."""

    mode: TlsMode = "off"
    ca_file: Path | None = None

    def __post_init__(self) -> None:
        if self.mode not in TLS_MODES:
            raise ValueError(f"TLS mode {self.mode!r} is not one of {', '.join(TLS_MODES)}")

    @classmethod
    def for_server(cls, host: str, mode: str = "auto", ca_file: Path | None = None) -> ClientTls:
        """The policy for a server at ``host``: ``auto`` is ``off`` on loopback and
        ``required`` anywhere else (a password never crosses a network in the clear)."""
        if mode == "auto":
            mode = "off" if _loopback(host) else "required"
        return cls(mode, Path(ca_file) if ca_file else None)  # type: ignore[arg-type]

    def plugin_config(self) -> dict:
        """slixmpp ``plugin_config`` for the SASL mechanisms this policy allows."""
        plain_ok = self.mode != "required"
        return {"feature_mechanisms": {"unencrypted_scram": plain_ok}}

    def apply(self, client: ClientXMPP) -> None:
        """Set ``client`` (made with ``plugin_config()``) up for this policy. A stream that
        cannot go on under it (the server demands STARTTLS this policy will not do, or will
        not offer the STARTTLS it demands, or its certificate is not trusted) is dropped at
        once and ``tls_problem(client)`` says why in words a user can act on."""
        client.enable_starttls = self.mode != "off"
        client.enable_direct_tls = False
        client.enable_plaintext = self.mode != "required"
        if self.ca_file is not None:
            client.ca_certs = Path(self.ca_file)
        client.uastb_tls_problem = ""
        client.register_handler(
            Callback(
                "uastb-tls-policy", MatchXPath(f"{{{_STREAMS}}}features"), self._features(client)
            )
        )
        client.add_event_handler("ssl_invalid_chain", self._untrusted(client))
        client.add_event_handler(
            "session_start", lambda _e: setattr(client, "uastb_tls_problem", "")
        )

    def _features(self, client: ClientXMPP):
        def check(features) -> None:
            if "starttls" in client.features:  # the stream after TLS: all is well
                return
            offered = features.xml.find(f"{{{_TLS}}}starttls")
            required = offered is not None and offered.find(f"{{{_TLS}}}required") is not None
            problem = ""
            if self.mode == "off" and required:
                problem = (
                    "the server requires STARTTLS (TLS) but this client was told not to use "
                    "it: use TLS mode 'required' (--xmpp-tls required, and --xmpp-ca FILE "
                    "for a certificate no system CA signed)"
                )
            elif self.mode == "required" and offered is None:
                problem = (
                    "the server does not offer STARTTLS, which TLS mode 'required' insists "
                    "on (a password is never sent in the clear); use --xmpp-tls off only for "
                    "a server on loopback"
                )
            if problem:
                client.uastb_tls_problem = problem
                log.warning("%s: %s", client.boundjid.bare, problem)
                client.abort()

        return check

    def _untrusted(self, client: ClientXMPP):
        def untrusted(exc) -> None:
            trusted = f"the certificate in {self.ca_file}" if self.ca_file else "the system's CAs"
            client.uastb_tls_problem = (
                f"the server's TLS certificate is not trusted ({exc}): it must be signed by "
                f"{trusted} and name the XMPP domain {client.boundjid.domain} (give the "
                "server's certificate or CA with --xmpp-ca FILE)"
            )
            log.warning("%s: %s", client.boundjid.bare, client.uastb_tls_problem)
            client.abort()

        return untrusted

    def describe(self) -> str:
        """A few words for error messages and logs."""
        ca = f", trusting {self.ca_file}" if self.ca_file else ""
        return {
            "off": "plaintext (no TLS)",
            "optional": "STARTTLS when offered",
            "required": "STARTTLS required",
        }[self.mode] + ca


def _loopback(host: str) -> bool:
    if host in {"localhost", "localhost.localdomain"}:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def tls_problem(client: ClientXMPP) -> str:
    """Why the client's last stream could not go on under its TLS policy ("" when it could)."""
    return getattr(client, "uastb_tls_problem", "")
