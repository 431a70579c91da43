"""Checkpoints: a whole Simulation (world, agents, GCS, link model, metrics …) as bytes and back.

Layout of a checkpoint::

    MAGIC (12 bytes) | format version (uint16, big-endian) | header length (uint32) |
    header (JSON: uastb version, sim time, scenario name) | zlib(pickle of {"sim", "extra"})

The body is only ever read back through a restricted unpickler: it may name the classes of the
pure layers (``uastb.sim``, ``uastb.autonomy``, ``uastb.scenario``, ``uastb.geo`` and the link
model of ``uastb.comms.wire``), numpy's reconstruction functions and a few builtins — anything
else (``os.system``, ``builtins.eval`` …) is refused with CheckpointError before it is looked up,
so nothing named by a hostile checkpoint runs. A wrong magic or a format version this code does
not know is refused with a message saying so. Parts with I/O (a WireLinks' transports and
capture) leave themselves out when pickled (``__getstate__``) and are rebound on restore.
"""

from __future__ import annotations

import importlib
import io
import itertools
import json
import pickle
import struct
import types
import zlib
from dataclasses import dataclass, field

import uastb
from uastb.sim.simulation import Simulation, TrackLog

MAGIC = b"UASTB-CKPT\r\n"
FORMAT_VERSION = 1
"""Bump when a checkpoint of the old layout can no longer be read (refused, not guessed)."""

_PREFIX = struct.Struct(">HI")

_PURE_PACKAGES = ("uastb.sim.", "uastb.autonomy.", "uastb.scenario.", "uastb.domain.")
_MOVED = {"uastb.sim.messages": "uastb.domain.messages"}
"""Modules whose classes moved since format 1 was written: checkpoints made before still load."""
_MOVED_NAMES = {("uastb.sim.authority", "Loi"): "uastb.domain.loi"}
_PURE_MODULES = frozenset({"uastb.geo"})
_EXCLUDED_MODULES = frozenset({"uastb.sim.outputs"})  # writes files
_CLASSES = {
    "uastb.comms.wire": frozenset({"WireLinks"}),
}
_GLOBALS = {
    "builtins": frozenset({"set", "frozenset", "complex", "slice", "range", "bytearray"}),
    "collections": frozenset({"deque", "OrderedDict"}),
    "itertools": frozenset({"count"}),
    "numpy": frozenset({"dtype", "ndarray"}),
    "numpy.core.multiarray": frozenset({"_reconstruct", "scalar"}),
    "numpy._core.multiarray": frozenset({"_reconstruct", "scalar"}),
    "numpy.core.numeric": frozenset({"_frombuffer"}),
    "numpy._core.numeric": frozenset({"_frombuffer"}),
    "numpy.random._pickle": frozenset({"__generator_ctor", "__bit_generator_ctor"}),
    "numpy.random._pcg64": frozenset({"PCG64"}),
    "numpy.random.bit_generator": frozenset({"SeedSequence", "__pyx_unpickle_SeedSequence"}),
    "uastb.sim.checkpoint": frozenset({"_bound_method"}),
}


class CheckpointError(ValueError):
    """Not a checkpoint, one of a format this code cannot read, or one naming forbidden code."""


@dataclass(frozen=True)
class Checkpoint:
    """A restored checkpoint: the simulation, what its owner stored beside it, the header."""

    sim: Simulation
    extra: dict = field(default_factory=dict)
    header: dict = field(default_factory=dict)


def dumps(sim: Simulation, extra: dict | None = None, *, tracks: bool = True) -> bytes:
    """The checkpoint of ``sim`` (and ``extra``: plain data its owner restores itself).

    ``tracks=False`` leaves the TrackLog's rows out (a session records its truth in frames, so
    its checkpoints need not carry the growing log); the restored simulation logs on from then.
    """
    if sim.remote:
        raise CheckpointError(
            f"UAV(s) {sorted(sim.remote)} fly agents in other processes, whose planners a "
            "checkpoint cannot hold"
        )
    buf = io.BytesIO()
    _Pickler(buf, tracks=tracks).dump({"sim": sim, "extra": dict(extra or {})})
    header = json.dumps(
        {"uastb": uastb.__version__, "t_s": sim.t_s, "scenario": sim.scenario.name},
        separators=(",", ":"),
    ).encode()
    body = zlib.compress(buf.getvalue(), 6)
    return MAGIC + _PREFIX.pack(FORMAT_VERSION, len(header)) + header + body


def read_header(blob: bytes) -> dict:
    """The header of a checkpoint (format version, uastb version, sim time); CheckpointError
    when it is not one this code can read."""
    header, _ = _split(blob)
    return header


def loads(blob: bytes) -> Checkpoint:
    """Restore a checkpoint (refused with CheckpointError unless its format is known and it
    names only the allowed classes)."""
    header, body = _split(blob)
    try:
        raw = zlib.decompress(body)
    except zlib.error as exc:
        raise CheckpointError(f"checkpoint body is damaged ({exc})") from None
    try:
        data = _Unpickler(io.BytesIO(raw)).load()
    except CheckpointError:
        raise
    except Exception as exc:
        raise CheckpointError(f"checkpoint body is damaged ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("sim"), Simulation):
        raise CheckpointError("checkpoint holds no simulation")
    return Checkpoint(data["sim"], data.get("extra") or {}, header)


def _split(blob: bytes) -> tuple[dict, bytes]:
    blob = bytes(blob)
    if not blob.startswith(MAGIC):
        raise CheckpointError("not a uastb checkpoint (wrong magic)")
    start = len(MAGIC)
    if len(blob) < start + _PREFIX.size:
        raise CheckpointError("checkpoint is truncated")
    version, n = _PREFIX.unpack_from(blob, start)
    if version != FORMAT_VERSION:
        raise CheckpointError(
            f"checkpoint format version {version} is not readable by uastb {uastb.__version__} "
            f"(it reads version {FORMAT_VERSION}); refused"
        )
    start += _PREFIX.size
    try:
        header = json.loads(blob[start : start + n])
    except ValueError:
        raise CheckpointError("checkpoint header is damaged") from None
    header["format_version"] = version
    return header, blob[start + n :]


# -- pickling -------------------------------------------------------------------------------------
class _Pickler(pickle.Pickler):
    """Pickles bound methods and counters without ``getattr`` or copyreg tricks, and may leave
    the TrackLog's rows out."""

    def __init__(self, file, *, tracks: bool) -> None:
        super().__init__(file, protocol=5)
        self._tracks = tracks

    def reducer_override(self, obj):
        if isinstance(obj, types.MethodType) and not isinstance(obj.__self__, type):
            return _bound_method, (obj.__self__, obj.__func__.__name__)
        if isinstance(obj, itertools.count):
            return itertools.count, (int(repr(obj)[len("count(") : -1]),)
        if isinstance(obj, TrackLog) and not self._tracks:
            return TrackLog, ()
        return NotImplemented


def _bound_method(obj, name: str):
    """``obj.name`` for a plain method of an allowed class (the reconstruction of a bound method;
    no dunder names, nothing but functions defined on the class)."""
    cls = type(obj)
    if name.startswith("__") or not _allowed_class(cls):
        raise CheckpointError(f"checkpoint names method {cls.__qualname__}.{name}; refused")
    if not isinstance(getattr(cls, name, None), types.FunctionType):
        raise CheckpointError(f"checkpoint names {cls.__qualname__}.{name}, not a method; refused")
    return getattr(obj, name)


def _pure_module(module: str) -> bool:
    return module not in _EXCLUDED_MODULES and (
        module in _PURE_MODULES or module.startswith(_PURE_PACKAGES)
    )


def _allowed_class(cls: type) -> bool:
    module = getattr(cls, "__module__", "")
    return _pure_module(module) or cls.__name__ in _CLASSES.get(module, ())


class _Unpickler(pickle.Unpickler):
    """Looks up only what a checkpoint may contain; everything else is refused unseen."""

    def find_class(self, module: str, name: str):
        module = _MOVED_NAMES.get((module, name), _MOVED.get(module, module))
        if name in _GLOBALS.get(module, ()):
            return super().find_class(module, name)
        if _pure_module(module) or name in _CLASSES.get(module, ()):
            if "." not in name and not name.startswith("__"):
                obj = getattr(importlib.import_module(module), name, None)
                # classes defined there (not functions, not names it imported)
                if isinstance(obj, type) and obj.__module__ == module:
                    return obj
        raise CheckpointError(
            f"checkpoint refers to {module}.{name}, which a checkpoint may not contain; refused "
            "(nothing was run)"
        )
