"""Comms layer: Transport protocol, in-process bus, XMPP transport and managed Prosody."""

from uastb.comms.inproc import InProcessBus
from uastb.comms.prosody import ManagedProsody, ProsodyNotFound, prosody_available
from uastb.comms.transport import MAX_DATAGRAM_BYTES, Receiver, Transport, TransportStats
from uastb.comms.xmpp import XmppConnectError, XmppSettings, XmppTransport, connect_all

__all__ = [
    "MAX_DATAGRAM_BYTES",
    "InProcessBus",
    "ManagedProsody",
    "ProsodyNotFound",
    "Receiver",
    "Transport",
    "TransportStats",
    "XmppConnectError",
    "XmppSettings",
    "XmppTransport",
    "connect_all",
    "prosody_available",
]
