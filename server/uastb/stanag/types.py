"""STANAG 4586 Ed 3 wire types, field definitions and message definitions (data only, no codec).

Ed 3 encodings (reference/stanag4586.md §2.1): big-endian; Integer(n) signed and Unsigned(n)
n = 1…5 bytes; Float = IEEE-754 float32; Character(n) ASCII, n bytes *including* the NUL
terminator; Byte(n) raw; time = Unsigned 5, LSB 0.001 s, since 2000-01-01T00:00:00Z;
BAM LSB = π / 2^(bits−1) rad, signed field → [−π, π), unsigned field → [0, 2π).

Values at the codec API are engineering units (seconds, metres, m/s, radians, plain ints, str,
bytes). A time field takes a float "seconds since 2000-01-01 UTC" — simulation time may be
passed directly (sim t = 0 then reads as 2000-01-01T00:00:00Z); `unix_to_s2000` converts.
"""

from __future__ import annotations

import enum
import keyword
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

EPOCH_2000_UNIX_S = 946_684_800  # 2000-01-01T00:00:00Z in Unix seconds


def unix_to_s2000(t_unix_s: float) -> float:
    """Unix seconds → seconds since 2000-01-01 UTC (the Ed 3 time base)."""
    return t_unix_s - EPOCH_2000_UNIX_S


def s2000_to_unix(t_s2000: float) -> float:
    """Seconds since 2000-01-01 UTC → Unix seconds."""
    return t_s2000 + EPOCH_2000_UNIX_S


class StanagError(ValueError):
    """Base class: any malformed STANAG input or definition raises this (or a subclass)."""


class StanagDecodeError(StanagError):
    """Bytes that are not a valid message, wrapper, datagram or capture."""


class StanagEncodeError(StanagError):
    """A value that cannot be represented on the wire (type, range, unknown field)."""


class StanagDefinitionError(StanagError):
    """An invalid or duplicate message definition (raised at import/registration)."""


class WireKind(enum.Enum):
    """Storage class of a wire type."""

    INT = "Integer"
    UINT = "Unsigned"
    FLOAT = "Float"
    CHAR = "Character"
    BYTES = "Byte"


@dataclass(frozen=True)
class Wire:
    """A wire type: kind and size in bytes (e.g. I3 = signed 3-byte integer)."""

    kind: WireKind
    size: int

    @property
    def code(self) -> str:
        """Short name as used in the reference tables: I3, U5, F, C16, B4."""
        prefix = {"INT": "I", "UINT": "U", "FLOAT": "F", "CHAR": "C", "BYTES": "B"}[self.kind.name]
        return "F" if self.kind is WireKind.FLOAT else f"{prefix}{self.size}"

    @property
    def is_integer(self) -> bool:
        return self.kind in (WireKind.INT, WireKind.UINT)

    @property
    def raw_min(self) -> int:
        """Smallest raw integer value (integer wires only)."""
        return -(1 << (8 * self.size - 1)) if self.kind is WireKind.INT else 0

    @property
    def raw_max(self) -> int:
        """Largest raw integer value (integer wires only)."""
        bits = 8 * self.size
        return (1 << (bits - 1)) - 1 if self.kind is WireKind.INT else (1 << bits) - 1


I1, I2, I3, I4, I5 = (Wire(WireKind.INT, n) for n in range(1, 6))
U1, U2, U3, U4, U5 = (Wire(WireKind.UINT, n) for n in range(1, 6))
F = Wire(WireKind.FLOAT, 4)


def C(n: int) -> Wire:
    """Character(n): ASCII, n bytes including the NUL terminator (at most n − 1 characters)."""
    return Wire(WireKind.CHAR, n)


def Byte(n: int) -> Wire:
    """Byte(n): n raw bytes."""
    return Wire(WireKind.BYTES, n)


class Semantic(enum.Enum):
    """How a wire value maps to an engineering value."""

    TIME = "time"  # U5 ms since 2000 ↔ float seconds since 2000
    SCALED = "scaled"  # integer raw ↔ raw·scale + offset (float)
    BAM = "bam"  # integer raw ↔ raw·π/2^(bits−1) rad, wrapped on encode
    INT = "int"  # plain integer (counts, IDs)
    ENUM = "enum"  # integer with named values
    BITMAP = "bitmap"  # integer bit map
    FLOAT = "float"  # IEEE float32
    STR = "str"  # Character(n)
    BYTES = "bytes"  # Byte(n)


@dataclass(frozen=True)
class Field:
    """One message field. `bit` is the presence-vector bit (field k ↔ bit k − 1), set by MessageDef.

    `scale` is the LSB value and `offset` the value of raw 0 for SCALED fields (value =
    raw·scale + offset); for BAM fields `scale` is the BAM LSB π/2^(bits−1).
    """

    name: str
    wire: Wire
    semantic: Semantic
    scale: float = 1.0
    offset: float = 0.0
    units: str = ""
    enum: Mapping[int, str] | None = None
    bit: int = -1
    doc: str = ""

    @property
    def number(self) -> int:
        """Field number in the message table (1 = Time Stamp)."""
        return self.bit + 1

    @property
    def value_min(self) -> float:
        """Smallest encodable engineering value (numeric, non-angle fields)."""
        return self.wire.raw_min * self.scale + self.offset

    @property
    def value_max(self) -> float:
        """Largest encodable engineering value (numeric, non-angle fields)."""
        return self.wire.raw_max * self.scale + self.offset


# --- field constructors (used by tables.py) -------------------------------------------------


def time_field(name: str = "time_stamp_s", doc: str = "") -> Field:
    """U5, LSB 0.001 s, seconds since 2000-01-01 UTC (§2.1)."""
    return Field(name, U5, Semantic.TIME, scale=0.001, units="s", doc=doc)


def scaled(name: str, wire: Wire, scale: float, units: str, offset: float = 0.0) -> Field:
    """Integer field carrying raw·scale + offset in `units`."""
    return Field(name, wire, Semantic.SCALED, scale=scale, offset=offset, units=units)


def bam(name: str, wire: Wire = I2) -> Field:
    """Binary angle, radians; LSB = π/2^(bits−1); Integer → [−π, π), Unsigned → [0, 2π)."""
    return Field(name, wire, Semantic.BAM, scale=math.pi / (1 << (8 * wire.size - 1)), units="rad")


def integer(name: str, wire: Wire, units: str = "") -> Field:
    """Plain integer (IDs, counts, waypoint numbers)."""
    return Field(name, wire, Semantic.INT, units=units)


def enumerated(name: str, wire: Wire, values: Mapping[int, str] | None = None) -> Field:
    """Enumerated integer; `values` names the known codes (others are still encodable)."""
    return Field(name, wire, Semantic.ENUM, enum=dict(values) if values else None)


def bitmap(name: str, wire: Wire, bits: Mapping[int, str] | None = None) -> Field:
    """Bit-mapped integer; `bits` names known masks."""
    return Field(name, wire, Semantic.BITMAP, enum=dict(bits) if bits else None)


def flt(name: str, units: str) -> Field:
    """IEEE-754 float32 in `units`."""
    return Field(name, F, Semantic.FLOAT, units=units)


def chars(name: str, n: int) -> Field:
    """Character(n) string (ASCII, ≤ n − 1 characters, NUL padded)."""
    return Field(name, C(n), Semantic.STR)


def raw_bytes(name: str, n: int) -> Field:
    """Byte(n) array, exactly n bytes."""
    return Field(name, Byte(n), Semantic.BYTES)


# --- message definition -----------------------------------------------------------------------


class Provenance(enum.StrEnum):
    """Where a message table comes from (see reference/stanag4586.md confidence legend)."""

    ED3_STD = "Ed3-STD"  # Ed 3 table quoted from the standard
    ED2_IN_ED3 = "Ed2-fields-in-Ed3-encoding"  # Ed 2 field list, Ed 3 types, Ed 2 number
    ED4_IN_ED3 = "Ed4-fields-in-Ed3-encoding"  # Ed 4 / AEP-84 field list (single source)
    PRIVATE = "private"  # the test bed's own, numbers 50000–65000


PRIVATE_RANGE = range(50_000, 65_001)


@dataclass(frozen=True)
class MessageDef:
    """A message table: number, name, ordered fields (field k ↔ PV bit k − 1), PV width."""

    number: int
    name: str
    fields: tuple[Field, ...]
    pv_bytes: int
    provenance: Provenance
    doc: str = ""
    by_name: Mapping[str, Field] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        numbered = tuple(replace(f, bit=i) for i, f in enumerate(self.fields))
        object.__setattr__(self, "fields", numbered)
        object.__setattr__(self, "provenance", Provenance(self.provenance))
        object.__setattr__(self, "by_name", {f.name: f for f in numbered})
        self._validate()

    def _validate(self) -> None:
        where = f"message #{self.number} {self.name!r}"
        if not 0 <= self.number <= 0xFFFF:
            raise StanagDefinitionError(f"{where}: number is not a U2")
        if (self.provenance is Provenance.PRIVATE) != (self.number in PRIVATE_RANGE):
            raise StanagDefinitionError(f"{where}: private ⇔ number in 50000–65000")
        if self.pv_bytes not in (1, 2, 3, 4) or len(self.fields) > 8 * self.pv_bytes:
            raise StanagDefinitionError(f"{where}: {len(self.fields)} fields, PV {self.pv_bytes} B")
        if len(self.by_name) != len(self.fields):
            raise StanagDefinitionError(f"{where}: duplicate field names")
        for f in self.fields:
            if not f.name.isidentifier() or keyword.iskeyword(f.name) or f.name != f.name.lower():
                raise StanagDefinitionError(f"{where}: bad field name {f.name!r}")
            if f.wire not in _WIRES_FOR[f.semantic](f.wire):
                raise StanagDefinitionError(f"{where}: {f.name} cannot be {f.wire.code}")
            if f.semantic is Semantic.SCALED and not f.scale > 0:
                raise StanagDefinitionError(f"{where}: {f.name} needs a positive scale")


def _integer_wires(w: Wire) -> tuple[Wire, ...]:
    return (I1, I2, I3, I4, I5, U1, U2, U3, U4, U5)


def _sized(w: Wire) -> tuple[Wire, ...]:
    return (w,) if 1 <= w.size <= 4096 else ()


_WIRES_FOR = {
    Semantic.TIME: lambda w: (U5,),
    Semantic.SCALED: _integer_wires,
    Semantic.BAM: _integer_wires,
    Semantic.INT: _integer_wires,
    Semantic.ENUM: _integer_wires,
    Semantic.BITMAP: _integer_wires,
    Semantic.FLOAT: lambda w: (F,),
    Semantic.STR: lambda w: _sized(w) if w.kind is WireKind.CHAR else (),
    Semantic.BYTES: lambda w: _sized(w) if w.kind is WireKind.BYTES else (),
}
