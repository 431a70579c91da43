"""Portal store: SQLAlchemy models (users, tokens, chat messages) on one SQLite file (WAL)."""

from __future__ import annotations

import re
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sqlalchemy import (
    DateTime,
    Enum,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    TypeDecorator,
    create_engine,
    event,
    func,
    select,
)
from sqlalchemy.orm import (
    DeclarativeBase,
    Mapped,
    Session,
    mapped_column,
    relationship,
    sessionmaker,
)

from uastb.portal.roles import Role

SCHEMA_VERSION = 1
DB_FILENAME = "portal.sqlite3"
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"
"""Account names: 1-64 characters, letters/digits/``_.-``, starting with a letter or digit."""


class SchemaMismatch(RuntimeError):
    """The database file was written by another schema version (no migrations exist yet)."""


def utcnow() -> datetime:
    """The current time, timezone-aware UTC."""
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """Datetimes stored as naive UTC (SQLite has no zones) and returned timezone-aware."""

    impl = DateTime
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetime; use timezone-aware UTC")
        return value.astimezone(UTC).replace(tzinfo=None)

    def process_result_value(self, value: datetime | None, dialect: Any) -> datetime | None:
        return None if value is None else value.replace(tzinfo=UTC)


class Base(DeclarativeBase):
    """Declarative base of the portal schema."""


class SchemaVersion(Base):
    """One row: the schema version the file was created with."""

    __tablename__ = "schema_version"
    version: Mapped[int] = mapped_column(Integer, primary_key=True)


class User(Base):
    """A portal account. `password_hash` is an argon2 PHC string; it never leaves the server."""

    __tablename__ = "users"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True, index=True)
    role: Mapped[Role] = mapped_column(
        Enum(Role, native_enum=False, length=32, values_callable=lambda e: [m.value for m in e])
    )
    password_hash: Mapped[str] = mapped_column(String(256))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    disabled: Mapped[bool] = mapped_column(default=False)
    tokens: Mapped[list[Token]] = relationship(
        back_populates="user", cascade="all, delete-orphan", passive_deletes=True
    )


class Token(Base):
    """A login token (bearer, or the server side of a session cookie), stored as its sha256."""

    __tablename__ = "tokens"
    id: Mapped[int] = mapped_column(primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), index=True)
    kind: Mapped[str] = mapped_column(String(8))  # "bearer" | "cookie"
    token_hash: Mapped[str] = mapped_column(String(64), unique=True, index=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    expires_at: Mapped[datetime] = mapped_column(UTCDateTime)
    user: Mapped[User] = relationship(back_populates="tokens")


class ChatMessage(Base):
    """A text message on a session's comms channel (portal.channels), kept with the session.

    Added to schema 1 without a version bump: ``create_all`` adds this missing table to files
    made before it existed, and nothing else changed."""

    __tablename__ = "chat_messages"
    __table_args__ = (Index("ix_chat_session_channel_id", "session_id", "channel", "id"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(Integer)
    channel: Mapped[str] = mapped_column(String(32))
    sender: Mapped[str] = mapped_column(String(64))
    body: Mapped[str] = mapped_column(Text)
    via: Mapped[str] = mapped_column(String(8))  # "portal" (HCI) | "xmpp" (an XMPP client)
    sent_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


def valid_name(name: str) -> bool:
    """True when `name` matches NAME_PATTERN."""
    return re.fullmatch(NAME_PATTERN, name) is not None


def find_user(s: Session, name: str) -> User | None:
    """The user called `name` (exact match), or None."""
    return s.scalar(select(User).where(User.name == name))


def user_count(s: Session) -> int:
    """How many accounts exist."""
    return s.scalar(select(func.count()).select_from(User)) or 0


def enabled_instructor_count(s: Session) -> int:
    """How many enabled instructor accounts exist."""
    q = select(func.count()).select_from(User).where(User.role == Role.INSTRUCTOR, ~User.disabled)
    return s.scalar(q) or 0


def _sqlite_pragmas(dbapi_conn: Any, _record: Any) -> None:
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA busy_timeout=5000")
    cur.close()


class Database:
    """The portal's SQLite file: engine, schema creation and transactional sessions."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.engine = create_engine(
            f"sqlite:///{self.path}", connect_args={"check_same_thread": False}
        )
        event.listen(self.engine, "connect", _sqlite_pragmas)
        self._sessions = sessionmaker(self.engine, expire_on_commit=False)

    @classmethod
    def in_dir(cls, data_dir: Path | str) -> Database:
        """The database at `data_dir / DB_FILENAME`."""
        return cls(Path(data_dir) / DB_FILENAME)

    def create_all(self) -> None:
        """Create missing tables and stamp the schema version; refuse a file of another version."""
        Base.metadata.create_all(self.engine)
        with self.session() as s:
            found = s.scalars(select(SchemaVersion.version)).all()
            if not found:
                s.add(SchemaVersion(version=SCHEMA_VERSION))
            elif found != [SCHEMA_VERSION]:
                raise SchemaMismatch(
                    f"{self.path}: schema {found}, this build uses {SCHEMA_VERSION}"
                )

    @contextmanager
    def session(self) -> Iterator[Session]:
        """A session that commits on normal exit and rolls back on an exception."""
        s = self._sessions()
        try:
            yield s
            s.commit()
        except BaseException:
            s.rollback()
            raise
        finally:
            s.close()

    def journal_mode(self) -> str:
        """The SQLite journal mode in effect ("wal")."""
        with self.engine.connect() as conn:
            return str(conn.exec_driver_sql("PRAGMA journal_mode").scalar())

    def dispose(self) -> None:
        """Close pooled connections (call on shutdown)."""
        self.engine.dispose()
