"""Generic Ed 3 message-body codec: compiles each MessageDef once, keeps the message registry.

Body = presence vector (big-endian, `pv_bytes` wide, bit k − 1 ↔ field k) followed by the
present fields in table order. Each table is compiled into per-field converters plus, per
presence-vector value seen, one cached `struct.Struct` for all present fields (3- and 5-byte
integers are split into a high byte/short/int pair). Engineering value ↔ raw integer:

- SCALED: raw = round((v − offset)/scale), v = raw·scale + offset; out of range → error.
- TIME:   raw = round(t_s·1000) ms since 2000-01-01 UTC (U5), 0 ≤ raw < 2^40.
- BAM:    raw = round(v·2^(n−1)/π) wrapped to n bits (Integer → [−π, π), Unsigned → [0, 2π)).
"""

from __future__ import annotations

import math
import operator
import struct
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from uastb.stanag.tables import ALL_MESSAGES
from uastb.stanag.types import (
    Field,
    MessageDef,
    Semantic,
    StanagDecodeError,
    StanagDefinitionError,
    StanagEncodeError,
    StanagError,
    WireKind,
)

_FLOAT32_MAX = 3.4028234663852886e38
_PLAN_CACHE_LIMIT = 1024
_NOT_REAL = (str, bytes, bytearray, memoryview)


@dataclass(frozen=True, slots=True)
class _Slot:
    """A compiled field: PV mask, struct code(s), value → raw items, raw items → value."""

    mask: int
    name: str
    fmt: str
    width: int
    enc: Callable[[Any], Any]  # width 1: the struct item; width 2: a (high, low) tuple
    dec: Callable[..., Any] | None  # None = identity on a single item


# --- raw integer layout (1–5 bytes, 3/5 split into two struct items) ---------------------------


def _int_layout(f: Field) -> tuple[str, int, Callable[[int], tuple], Callable[..., int] | None]:
    signed = f.wire.kind is WireKind.INT
    size = f.wire.size
    if size in (1, 2, 4):
        code = {1: "b", 2: "h", 4: "i"}[size]
        return (code if signed else code.upper()), 1, lambda r: (r,), None
    shift = 16 if size == 3 else 32
    low = (1 << shift) - 1
    fmt = ("b" if signed else "B") + ("H" if size == 3 else "I")
    return fmt, 2, lambda r: (r >> shift, r & low), lambda hi, lo: (hi << shift) | lo


def _bad(f: Field, v: object, why: str) -> StanagEncodeError:
    return StanagEncodeError(f"{f.name} ({f.wire.code}): {v!r} {why}")


def _range_error(f: Field, v: object) -> StanagEncodeError:
    return _bad(f, v, f"out of range [{f.value_min:g}, {f.value_max:g}] {f.units}".rstrip())


def _real(f: Field, v: object) -> float:
    if type(v) is float:
        return v  # type: ignore[return-value]
    if isinstance(v, _NOT_REAL):
        raise _bad(f, v, "is not a number")
    try:
        return float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise _bad(f, v, "is not a number") from exc


def _scaled_converters(f: Field) -> tuple[Callable[[Any], int], Callable[[int], float]]:
    """raw = round((v − offset)·(1/scale)); an integral 1/scale is used exactly where it exists."""
    scale, offset, lo, hi = f.scale, f.offset, f.wire.raw_min, f.wire.raw_max
    inv = 1.0 / scale
    if scale < 1.0 and abs(inv - round(inv)) < 1e-9 * inv:
        inv = float(round(inv))

        def from_raw(raw: int) -> float:
            return raw / inv + offset
    else:

        def from_raw(raw: int) -> float:
            return raw * scale + offset

    def to_raw(v: Any) -> int:
        x = v if type(v) is float else _real(f, v)
        try:
            raw = round((x - offset) * inv)
        except (ValueError, OverflowError) as exc:
            raise _bad(f, v, "is not finite") from exc
        if raw < lo or raw > hi:
            raise _range_error(f, v)
        return raw

    return to_raw, from_raw


def _bam_converters(f: Field) -> tuple[Callable[[Any], int], Callable[[int], float]]:
    """BAM: LSB π/2^(n−1); encode wraps modulo 2π into the field's range (never raises on range)."""
    bits = 8 * f.wire.size
    mask, half, full = (1 << bits) - 1, 1 << (bits - 1), 1 << bits
    signed = f.wire.kind is WireKind.INT
    inv, lsb = half / math.pi, f.scale

    def to_raw(v: Any) -> int:
        x = v if type(v) is float else _real(f, v)
        try:
            raw = round(x * inv) & mask
        except (ValueError, OverflowError) as exc:
            raise _bad(f, v, "is not finite") from exc
        return raw - full if signed and raw >= half else raw

    def from_raw(raw: int) -> float:
        return raw * lsb

    return to_raw, from_raw


def _integer_to_raw(f: Field) -> Callable[[Any], int]:
    lo, hi = f.wire.raw_min, f.wire.raw_max

    def to_raw(v: Any) -> int:
        try:
            raw = operator.index(v)
        except TypeError as exc:
            raise _bad(f, v, "is not an integer") from exc
        if raw < lo or raw > hi:
            raise _range_error(f, v)
        return raw

    return to_raw


def _compile_integer(f: Field, mask: int) -> _Slot:
    fmt, width, split, join = _int_layout(f)
    if f.semantic in (Semantic.SCALED, Semantic.TIME):
        to_raw, from_raw = _scaled_converters(f)
    elif f.semantic is Semantic.BAM:
        to_raw, from_raw = _bam_converters(f)
    else:
        to_raw, from_raw = _integer_to_raw(f), None
    if from_raw is None:
        dec = join
    elif join is None:
        dec = from_raw
    else:
        dec = lambda hi, lo: from_raw(join(hi, lo))  # noqa: E731
    enc = to_raw if width == 1 else lambda v: split(to_raw(v))
    return _Slot(mask, f.name, fmt, width, enc, dec)


def _compile_float(f: Field, mask: int) -> _Slot:
    """Float32; NaN and ±inf are refused both ways (no test-bed quantity is "not a number")."""

    def enc(v: Any) -> float:
        x = _real(f, v)
        if not math.isfinite(x):
            raise _bad(f, v, "is not finite")
        if abs(x) > _FLOAT32_MAX:
            raise _bad(f, v, "exceeds the float32 range")
        return x

    def dec(x: float) -> float:
        if not math.isfinite(x):
            raise StanagDecodeError(f"{f.name} ({f.wire.code}): {x!r} is not finite")
        return x

    return _Slot(mask, f.name, "f", 1, enc, dec)


def _compile_str(f: Field, mask: int) -> _Slot:
    n = f.wire.size

    def enc(v: Any) -> bytes:
        if not isinstance(v, str):
            raise _bad(f, v, "is not a str")
        try:
            b = v.encode("ascii")
        except UnicodeEncodeError as exc:
            raise _bad(f, v, "is not ASCII") from exc
        if len(b) > n - 1 or b"\0" in b:
            raise _bad(f, v, f"needs ≤ {n - 1} ASCII characters without NUL")
        return b

    def dec(raw: bytes) -> str:
        end = raw.find(b"\0")
        if end < 0:
            raise StanagDecodeError(f"{f.name} ({f.wire.code}): no NUL terminator")
        try:
            return raw[:end].decode("ascii")
        except UnicodeDecodeError as exc:
            raise StanagDecodeError(f"{f.name} ({f.wire.code}): not ASCII") from exc

    return _Slot(mask, f.name, f"{n}s", 1, enc, dec)


def _compile_bytes(f: Field, mask: int) -> _Slot:
    n = f.wire.size

    def enc(v: Any) -> bytes:
        if not isinstance(v, bytes | bytearray | memoryview) or len(v) != n:
            raise _bad(f, v, f"is not {n} bytes")
        return bytes(v)

    return _Slot(mask, f.name, f"{n}s", 1, enc, None)


def _compile_field(f: Field) -> _Slot:
    mask = 1 << f.bit
    if f.wire.is_integer:
        return _compile_integer(f, mask)
    if f.semantic is Semantic.FLOAT:
        return _compile_float(f, mask)
    if f.semantic is Semantic.STR:
        return _compile_str(f, mask)
    return _compile_bytes(f, mask)


class CompiledMessage:
    """A MessageDef compiled for fast encode/decode (plans cached per presence-vector value)."""

    def __init__(self, definition: MessageDef) -> None:
        self.definition = definition
        self.pv_bytes = definition.pv_bytes
        self._slots = tuple(_compile_field(f) for f in definition.fields)
        self._by_name = {s.name: s for s in self._slots}
        self._all_mask = (1 << len(self._slots)) - 1
        self._plans: dict[int, tuple[struct.Struct, tuple[_Slot, ...]]] = {}

    def _plan(self, pv: int) -> tuple[struct.Struct, tuple[_Slot, ...]]:
        plan = self._plans.get(pv)
        if plan is None:
            if pv & ~self._all_mask:
                raise StanagDecodeError(
                    f"#{self.definition.number}: presence vector 0x{pv:x} names undefined fields"
                )
            slots = tuple(s for s in self._slots if s.mask & pv)
            plan = (struct.Struct(">" + "".join(s.fmt for s in slots)), slots)
            if len(self._plans) < _PLAN_CACHE_LIMIT:
                self._plans[pv] = plan
        return plan

    def encode(self, values: Mapping[str, object]) -> bytes:
        """Body bytes for the given fields; the presence vector lists exactly the keys given."""
        if not isinstance(values, Mapping):
            raise StanagEncodeError(f"#{self.definition.number}: values must be a mapping")
        pv = 0
        by_name = self._by_name
        for key in values:
            slot = by_name.get(key) if isinstance(key, str) else None
            if slot is None:
                raise StanagEncodeError(f"#{self.definition.number}: unknown field {key!r}")
            pv |= slot.mask
        st, slots = self._plan(pv)
        items: list[object] = []
        append = items.append
        for s in slots:
            if s.width == 1:
                append(s.enc(values[s.name]))
            else:
                items += s.enc(values[s.name])
        try:
            return pv.to_bytes(self.pv_bytes, "big") + st.pack(*items)
        except (struct.error, OverflowError) as exc:  # defensive: converters check ranges
            raise StanagEncodeError(f"#{self.definition.number}: {exc}") from exc

    def decode(self, body: bytes | bytearray | memoryview) -> dict[str, object]:
        """Present fields of a body, in engineering units; raises StanagDecodeError if malformed."""
        if type(body) is not bytes:
            if not isinstance(body, bytes | bytearray | memoryview):
                raise StanagDecodeError(f"body must be bytes, not {type(body).__name__}")
            try:  # a copy: len() then counts bytes whatever the view's item format or layout
                body = memoryview(body).tobytes()
            except (TypeError, ValueError, BufferError) as exc:
                raise StanagDecodeError(f"body is not a readable byte buffer: {exc}") from None
        n = self.pv_bytes
        if len(body) < n:
            raise StanagDecodeError(f"#{self.definition.number}: body shorter than its PV")
        pv = int.from_bytes(body[:n], "big")
        st, slots = self._plan(pv)
        if len(body) != n + st.size:
            raise StanagDecodeError(
                f"#{self.definition.number}: body is {len(body)} B, PV 0x{pv:x} needs {n + st.size}"
            )
        items = st.unpack_from(body, n)
        out: dict[str, object] = {}
        i = 0
        for s in slots:
            dec = s.dec
            if s.width == 1:
                out[s.name] = items[i] if dec is None else dec(items[i])
                i += 1
            else:
                out[s.name] = dec(items[i], items[i + 1])  # type: ignore[misc]
                i += 2
        return out


class Registry:
    """Message number → CompiledMessage; registering a number twice raises."""

    def __init__(self) -> None:
        self._by_number: dict[int, CompiledMessage] = {}

    def register(self, definition: MessageDef) -> CompiledMessage:
        if definition.number in self._by_number:
            old = self._by_number[definition.number].definition.name
            raise StanagDefinitionError(
                f"message #{definition.number} {definition.name!r} already registered as {old!r}"
            )
        compiled = CompiledMessage(definition)
        self._by_number[definition.number] = compiled
        return compiled

    def compiled(self, number: object) -> CompiledMessage:
        """The compiled message; StanagError (never KeyError) for unknown numbers."""
        found = self._by_number.get(number) if isinstance(number, int) else None
        if found is None:
            raise StanagError(f"unknown STANAG message number {number!r}")
        return found

    def __contains__(self, number: object) -> bool:
        return isinstance(number, int) and number in self._by_number

    def __iter__(self) -> Iterator[MessageDef]:
        return (c.definition for c in self._by_number.values())

    def numbers(self) -> tuple[int, ...]:
        return tuple(sorted(self._by_number))


REGISTRY = Registry()
for _definition in ALL_MESSAGES:
    REGISTRY.register(_definition)


def register(definition: MessageDef) -> MessageDef:
    """Add a message to the module registry (duplicate number → StanagDefinitionError)."""
    REGISTRY.register(definition)
    return definition


def message_def(number: int) -> MessageDef:
    """The definition of a registered message; StanagError for unknown numbers."""
    return REGISTRY.compiled(number).definition


def registered_numbers() -> tuple[int, ...]:
    """All registered message numbers, ascending."""
    return REGISTRY.numbers()


def encode_body(number: int, values: Mapping[str, object]) -> bytes:
    """Message data (PV + present fields) of message `number`; StanagEncodeError if invalid."""
    try:
        compiled = REGISTRY.compiled(number)
    except StanagError as exc:
        raise StanagEncodeError(str(exc)) from None
    return compiled.encode(values)


def decode_body(number: int, body: bytes | bytearray | memoryview) -> dict[str, object]:
    """Present fields of message `number`'s data; StanagDecodeError if malformed or unknown."""
    try:
        compiled = REGISTRY.compiled(number)
    except StanagError as exc:
        raise StanagDecodeError(str(exc)) from None
    return compiled.decode(body)
