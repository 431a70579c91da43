"""STANAG 4586 (Ed 3 encoding) message tables, generic codec, wrapper and pcap capture files."""

from uastb.stanag.codec import (
    REGISTRY,
    decode_body,
    encode_body,
    message_def,
    register,
    registered_numbers,
)
from uastb.stanag.types import (
    Field,
    MessageDef,
    Provenance,
    StanagDecodeError,
    StanagDefinitionError,
    StanagEncodeError,
    StanagError,
    s2000_to_unix,
    unix_to_s2000,
)
from uastb.stanag.wrapper import (
    BROADCAST_ID,
    Envelope,
    compose_id,
    decode_datagram,
    encode_datagram,
    format_id,
    split_id,
)

__all__ = [
    "BROADCAST_ID",
    "REGISTRY",
    "Envelope",
    "Field",
    "MessageDef",
    "Provenance",
    "StanagDecodeError",
    "StanagDefinitionError",
    "StanagEncodeError",
    "StanagError",
    "compose_id",
    "decode_body",
    "decode_datagram",
    "encode_body",
    "encode_datagram",
    "format_id",
    "message_def",
    "register",
    "registered_numbers",
    "s2000_to_unix",
    "split_id",
    "unix_to_s2000",
]
