"""A session's recording: one append-only SQLite file on the sim-time axis.

Tables: ``meta`` (what was recorded: session, scenario, parameters, format), ``frames`` (at a
fixed sim-time rate: the session's Snapshot — views.snapshot's versioned JSON, GCS knowledge and
ground truth — and its context: the session summary and who sat at which control station; a
replay builds each viewer's picture from them with the live code), ``stanag`` (every datagram
that crossed the data link), ``events`` (life cycle, seats and handoffs, operator commands with
their acknowledgements, injects, detections and phases, chat, bookmarks), ``checkpoints`` (the
whole simulation and the session's own state every few seconds of sim time,
uastb.sim.checkpoint) and ``resumes`` (a session resumed from a checkpoint after a crash). Rows
are only ever inserted: the frames and datagrams recorded after a resume's checkpoint before the
crash stay in the file, but readers see the timeline the session went on with (the one resumed).

Durability: WAL journal, ``synchronous=NORMAL``; the writer commits at least every
``commit_every_s`` of wall time, so a server killed mid-session (kill -9) loses at most that
much and the file stays readable (SQLite's WAL recovery). Readers may open the file while it is
being written.
"""

from __future__ import annotations

import json
import sqlite3
import time
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from uastb.views import snapshot as snapshots
from uastb.views.snapshot import Snapshot, SnapshotFormatError

FORMAT = "uastb-recording-2"
OLD_FORMATS = {
    "uastb-recording-1": "frames of the instructors' picture, before snapshots were recorded",
}
"""Formats of recordings made by earlier versions (refused, saying which and why)."""

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS frames (
    seq INTEGER PRIMARY KEY, t_s REAL NOT NULL, snapshot BLOB NOT NULL, context BLOB NOT NULL);
CREATE INDEX IF NOT EXISTS frames_t ON frames (t_s);
CREATE TABLE IF NOT EXISTS stanag (
    seq INTEGER PRIMARY KEY, t_s REAL NOT NULL, src INTEGER NOT NULL, dst INTEGER NOT NULL,
    datagram BLOB NOT NULL);
CREATE INDEX IF NOT EXISTS stanag_t ON stanag (t_s);
CREATE TABLE IF NOT EXISTS events (
    seq INTEGER PRIMARY KEY, t_s REAL NOT NULL, wall REAL NOT NULL, kind TEXT NOT NULL,
    actor TEXT, data TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS events_t ON events (t_s);
CREATE TABLE IF NOT EXISTS checkpoints (
    seq INTEGER PRIMARY KEY, t_s REAL NOT NULL, wall REAL NOT NULL,
    format_version INTEGER NOT NULL, blob BLOB NOT NULL);
CREATE TABLE IF NOT EXISTS resumes (
    seq INTEGER PRIMARY KEY, from_t_s REAL NOT NULL, wall REAL NOT NULL,
    frame_seq INTEGER NOT NULL, stanag_seq INTEGER NOT NULL, checkpoint_seq INTEGER NOT NULL);
"""


class RecordingError(ValueError):
    """Not a recording, or one of another format."""


def _connect(path: Path, readonly: bool) -> sqlite3.Connection:
    """Readers open read-write but never write: that lets SQLite recover the WAL of a writer
    that was killed (a ``mode=ro`` connection could not)."""
    conn = sqlite3.connect(path, check_same_thread=False, timeout=5.0)
    if not readonly:
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=NORMAL")
    conn.row_factory = sqlite3.Row
    return conn


class Recorder:
    """Appends to a recording; used from one thread (the simulation loop's)."""

    def __init__(self, path: Path, meta: dict, commit_every_s: float = 0.5) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = _connect(self.path, readonly=False)
        self._db.executescript(SCHEMA)
        rows = {"format": FORMAT, "created_wall": repr(time.time()), **meta}
        self._db.executemany(
            "INSERT OR IGNORE INTO meta (key, value) VALUES (?, ?)",
            [(k, v if isinstance(v, str) else json.dumps(v)) for k, v in rows.items()],
        )
        self._db.commit()
        self.commit_every_s = commit_every_s
        self._last_commit = time.monotonic()
        self._pending = 0
        self.closed = False

    # -- appending -------------------------------------------------------------------------------
    def frame(self, snap: Snapshot, context: dict) -> None:
        """A frame at the snapshot's sim time: the snapshot and its ``context`` (JSON data)."""
        self._db.execute(
            "INSERT INTO frames (t_s, snapshot, context) VALUES (?, ?, ?)",
            (snap.t_s, _pack(snapshots.to_json(snap)), _pack(context)),
        )
        self._pending += 1

    def datagram(self, t_s: float, src: int, dst: int, data: bytes) -> None:
        self._db.execute(
            "INSERT INTO stanag (t_s, src, dst, datagram) VALUES (?, ?, ?, ?)",
            (t_s, src, dst, data),
        )
        self._pending += 1

    def event(self, t_s: float, kind: str, actor: str | None, data: dict, wall: float) -> None:
        self._db.execute(
            "INSERT INTO events (t_s, wall, kind, actor, data) VALUES (?, ?, ?, ?, ?)",
            (t_s, wall, kind, actor, json.dumps(data, separators=(",", ":"), default=str)),
        )
        self._pending += 1

    def checkpoint(self, t_s: float, format_version: int, blob: bytes) -> None:
        """Store a checkpoint and commit at once (with everything recorded before it)."""
        self._db.execute(
            "INSERT INTO checkpoints (t_s, wall, format_version, blob) VALUES (?, ?, ?, ?)",
            (t_s, time.time(), format_version, blob),
        )
        self.commit()

    def note_resume(self, from_t_s: float) -> None:
        """The session goes on from its checkpoint at ``from_t_s``: frames, datagrams and
        checkpoints recorded so far after that time belong to the abandoned run."""
        last = [
            self._db.execute(f"SELECT COALESCE(MAX(seq), 0) FROM {table}").fetchone()[0]
            for table in ("frames", "stanag", "checkpoints")
        ]
        self._db.execute(
            "INSERT INTO resumes (from_t_s, wall, frame_seq, stanag_seq, checkpoint_seq)"
            " VALUES (?, ?, ?, ?, ?)",
            (from_t_s, time.time(), *last),
        )
        self.commit()

    def set_meta(self, key: str, value) -> None:
        self._db.execute(
            "INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)",
            (key, value if isinstance(value, str) else json.dumps(value)),
        )
        self._pending += 1

    def maybe_commit(self) -> None:
        """Commit when ``commit_every_s`` of wall time has passed since the last commit."""
        if self._pending and time.monotonic() - self._last_commit >= self.commit_every_s:
            self.commit()

    def commit(self) -> None:
        self._db.commit()
        self._pending = 0
        self._last_commit = time.monotonic()

    def close(self) -> None:
        if not self.closed:
            self.commit()
            self._db.close()
            self.closed = True


class DatagramTap:
    """Stands where WireLinks expects its pcap writer: every datagram also goes to the recorder
    (and on to a pcap writer that was there before)."""

    def __init__(self, recorder: Recorder, stanag_id_to_entity, previous=None) -> None:
        self.recorder = recorder
        self.previous = previous
        self._entity = stanag_id_to_entity

    def write(self, t_s: float, src: int, dst: int, datagram: bytes) -> None:
        self.recorder.datagram(t_s, self._entity(src), self._entity(dst), datagram)
        if self.previous is not None:
            self.previous.write(t_s, src, dst, datagram)


@dataclass(frozen=True)
class Event:
    seq: int
    t_s: float
    wall: float
    kind: str
    actor: str | None
    data: dict

    def as_dict(self) -> dict:
        return {
            "seq": self.seq,
            "t_s": self.t_s,
            "wall": self.wall,
            "kind": self.kind,
            "actor": self.actor,
            "data": self.data,
        }


class Recording:
    """Reads a recording (also one still being written); seeks by sim time."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise RecordingError(f"no recording at {self.path}")
        try:
            self._db = _connect(self.path, readonly=True)
            meta = dict(self._db.execute("SELECT key, value FROM meta").fetchall())
        except sqlite3.DatabaseError as exc:
            raise RecordingError(f"{self.path}: not a recording ({exc})") from None
        got = meta.get("format")
        if got in OLD_FORMATS:
            raise RecordingError(
                f"{self.path.name} was recorded by an older version of the test bed (format"
                f" {got}: {OLD_FORMATS[got]}); this version replays {FORMAT} recordings only"
                " — open it with the version that made it"
            )
        if got != FORMAT:
            raise RecordingError(f"{self.path}: format {got!r}, not {FORMAT}")
        self.meta = {k: _maybe_json(v) for k, v in meta.items()}
        tables = {r[0] for r in self._db.execute("SELECT name FROM sqlite_master")}
        self._resumable = {"checkpoints", "resumes"} <= tables  # older recordings have neither

    def _kept(self, table: str) -> str:
        """SQL condition: a row of ``table`` on the timeline the session went on with (not one
        recorded after a resume's checkpoint by the run that crashed)."""
        if not self._resumable:
            return "1"
        col = {"frames": "frame_seq", "stanag": "stanag_seq", "checkpoints": "checkpoint_seq"}
        return (
            f"NOT EXISTS (SELECT 1 FROM resumes r WHERE {table}.t_s > r.from_t_s"
            f" AND {table}.seq <= r.{col[table]})"
        )

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- time axis -------------------------------------------------------------------------------
    def span(self) -> tuple[float, float]:
        """(first, last) sim time of the frames; (0, 0) when none yet."""
        row = self._db.execute(
            f"SELECT MIN(t_s), MAX(t_s) FROM frames WHERE {self._kept('frames')}"
        ).fetchone()
        return (row[0] or 0.0, row[1] or 0.0)

    def frame_count(self) -> int:
        return self._db.execute(
            f"SELECT COUNT(*) FROM frames WHERE {self._kept('frames')}"
        ).fetchone()[0]

    def frame_time_at(self, t_s: float) -> float | None:
        """Sim time of the frame ``frame_at(t_s)`` would read (None: no frames yet)."""
        kept = self._kept("frames")
        row = self._db.execute(
            f"SELECT MAX(t_s) FROM frames WHERE t_s <= ? AND {kept}", (t_s,)
        ).fetchone()
        if row[0] is None:
            row = self._db.execute(f"SELECT MIN(t_s) FROM frames WHERE {kept}").fetchone()
        return row[0]

    def frame_at(self, t_s: float, memo: dict | None = None) -> tuple[float, Snapshot, dict] | None:
        """The last frame at or before ``t_s`` (the first frame before the recording starts):
        (its sim time, the Snapshot, the context). ``memo``: see ``views.snapshot.from_json``."""
        kept = self._kept("frames")
        row = self._db.execute(
            f"SELECT t_s, snapshot, context FROM frames WHERE t_s <= ? AND {kept}"
            " ORDER BY t_s DESC, seq DESC LIMIT 1",
            (t_s,),
        ).fetchone()
        if row is None:
            row = self._db.execute(
                f"SELECT t_s, snapshot, context FROM frames WHERE {kept} ORDER BY t_s, seq LIMIT 1"
            ).fetchone()
        if row is None:
            return None
        return row["t_s"], self._snapshot(row["snapshot"], memo), _unpack(row["context"])

    def snapshots(self, t0_s: float = -1e18, t1_s: float = 1e18) -> Iterator[Snapshot]:
        """The frames' snapshots between two sim times, in time order."""
        for row in self._db.execute(
            f"SELECT snapshot FROM frames WHERE t_s BETWEEN ? AND ? AND {self._kept('frames')}"
            " ORDER BY t_s, seq",
            (t0_s, t1_s),
        ):
            yield self._snapshot(row["snapshot"])

    def _snapshot(self, blob: bytes, memo: dict | None = None) -> Snapshot:
        try:
            return snapshots.from_json(_unpack(blob), memo)
        except SnapshotFormatError as exc:
            raise RecordingError(f"{self.path.name}: a frame cannot be read: {exc}") from None

    def events(self, kinds: tuple[str, ...] | None = None) -> list[Event]:
        sql = "SELECT seq, t_s, wall, kind, actor, data FROM events"
        args: tuple = ()
        if kinds:
            sql += f" WHERE kind IN ({','.join('?' * len(kinds))})"
            args = tuple(kinds)
        sql += " ORDER BY t_s, seq"
        return [
            Event(r["seq"], r["t_s"], r["wall"], r["kind"], r["actor"], json.loads(r["data"]))
            for r in self._db.execute(sql, args)
        ]

    def datagrams(self, t0_s: float, t1_s: float) -> list[tuple[float, int, int, bytes]]:
        return [
            (r["t_s"], r["src"], r["dst"], bytes(r["datagram"]))
            for r in self._db.execute(
                "SELECT t_s, src, dst, datagram FROM stanag WHERE t_s BETWEEN ? AND ?"
                f" AND {self._kept('stanag')} ORDER BY seq",
                (t0_s, t1_s),
            )
        ]

    def datagram_count(self) -> int:
        return self._db.execute(
            f"SELECT COUNT(*) FROM stanag WHERE {self._kept('stanag')}"
        ).fetchone()[0]

    # -- checkpoints -----------------------------------------------------------------------------
    def checkpoints(self) -> list[dict]:
        """The checkpoints on the session's timeline: sim time, wall time, format, size."""
        if not self._resumable:
            return []
        return [
            {"t_s": r[0], "wall": r[1], "format_version": r[2], "bytes": r[3]}
            for r in self._db.execute(
                "SELECT t_s, wall, format_version, LENGTH(blob) FROM checkpoints"
                f" WHERE {self._kept('checkpoints')} ORDER BY t_s, seq"
            )
        ]

    def checkpoint_at(self, t_s: float = 1e18) -> tuple[float, bytes] | None:
        """The last checkpoint at or before ``t_s`` (default: the last one): (sim time, blob)."""
        if not self._resumable:
            return None
        row = self._db.execute(
            "SELECT t_s, blob FROM checkpoints WHERE t_s <= ?"
            f" AND {self._kept('checkpoints')} ORDER BY t_s DESC, seq DESC LIMIT 1",
            (t_s,),
        ).fetchone()
        return None if row is None else (row[0], bytes(row[1]))


def _pack(data) -> bytes:
    """JSON data, compressed (frames repeat routes and search plans: they compress well)."""
    return zlib.compress(json.dumps(data, separators=(",", ":")).encode(), 6)


def _unpack(blob: bytes):
    try:
        return json.loads(zlib.decompress(blob))
    except (zlib.error, ValueError) as exc:
        raise RecordingError(f"a frame is damaged ({exc})") from None


def _maybe_json(value: str):
    try:
        return json.loads(value)
    except (ValueError, TypeError):
        return value
