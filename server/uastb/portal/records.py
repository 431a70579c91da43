"""Durable records of training sessions (who ran what, with which parameters, how it ended).

The worlds themselves live in memory (and in their recordings' checkpoints); a restarted server
lists the sessions it ran before as records — "interrupted" at their last checkpoint's sim time if
they were still flying when it went down, so they can be resumed — and numbers new sessions
after them.
"""

from __future__ import annotations

import json
from datetime import UTC, datetime

from sqlalchemy import Integer, String, Text, select
from sqlalchemy.orm import Mapped, mapped_column

from uastb.portal.db import Base, Database, UTCDateTime


class SessionRecord(Base):
    """One training session as the portal remembers it."""

    __tablename__ = "session_records"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(120))
    scenario: Mapped[str] = mapped_column(String(120))
    owner: Mapped[str] = mapped_column(String(64))
    params_json: Mapped[str] = mapped_column(Text)
    state: Mapped[str] = mapped_column(String(16))
    sim_time_s: Mapped[float] = mapped_column(default=0.0)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=lambda: datetime.now(UTC))
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime, default=lambda: datetime.now(UTC))


class SessionRecords:
    """Reads and writes session records in the portal database."""

    def __init__(self, db: Database) -> None:
        self.db = db
        db.create_all()

    def save(self, summary: dict, params: dict) -> None:
        with self.db.session() as s:
            rec = s.get(SessionRecord, summary["id"])
            if rec is None:
                rec = SessionRecord(id=summary["id"], params_json=json.dumps(params))
                s.add(rec)
            rec.name, rec.scenario, rec.owner = (
                summary["name"],
                summary["scenario"],
                summary["owner"],
            )
            rec.state, rec.sim_time_s = summary["state"], float(summary["sim_time_s"])
            rec.updated_at = datetime.now(UTC)

    def all(self) -> list[dict]:
        with self.db.session() as s:
            rows = s.scalars(select(SessionRecord).order_by(SessionRecord.id)).all()
            return [
                {
                    "id": r.id,
                    "name": r.name,
                    "scenario": r.scenario,
                    "owner": r.owner,
                    "state": r.state,
                    "sim_time_s": r.sim_time_s,
                    "params": json.loads(r.params_json),
                    "created_at": r.created_at.isoformat(),
                    "updated_at": r.updated_at.isoformat(),
                }
                for r in rows
            ]

    def mark_interrupted(self, last_checkpoint_t=lambda session_id: None) -> None:
        """After a restart: sessions that were flying when the server went down are
        "interrupted", at the sim time of their last checkpoint (``last_checkpoint_t(id)``, None
        when there is none); sessions created but never started are "stopped"."""
        with self.db.session() as s:
            for r in s.scalars(
                select(SessionRecord).where(
                    SessionRecord.state.in_(("created", "running", "paused"))
                )
            ):
                if r.state == "created":
                    r.state = "stopped"
                    continue
                r.state = "interrupted"
                t = last_checkpoint_t(r.id)
                if t is not None:
                    r.sim_time_s = float(t)
                r.updated_at = datetime.now(UTC)

    def get(self, session_id: int) -> dict | None:
        """The record of one session (None if there is none)."""
        return next((r for r in self.all() if r["id"] == session_id), None)
