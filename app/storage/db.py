"""Database engine and transactions for SQLite (default) and PostgreSQL.

``Database.write()`` opens a read-write transaction; on SQLite it starts with ``BEGIN IMMEDIATE``
(the write lock is taken up front, so two writers never deadlock on a lock upgrade) and, inside one
process, writers queue on a lock instead of polling SQLite's busy handler. On PostgreSQL services
that must serialise (assignment) lock the study row with ``SELECT … FOR UPDATE``.
``Database.read()`` is a plain read transaction.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

__all__ = ["Database"]

SQLITE_BUSY_TIMEOUT_MS = 30_000
PG_TIMEOUTS = {"connect_timeout": 5, "tcp_user_timeout": 10_000}


def _sqlite_engine(url: str) -> Engine:
    parsed = make_url(url)
    if parsed.database and parsed.database != ":memory:":
        Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(url, connect_args={"check_same_thread": False,
                                              "timeout": SQLITE_BUSY_TIMEOUT_MS / 1000})

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection, _record) -> None:  # noqa: ANN001
        # Let SQLAlchemy's "begin" hook emit BEGIN itself (pysqlite's own transaction handling
        # would defer it and cannot do IMMEDIATE).
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn) -> None:  # noqa: ANN001
        mode = conn.get_execution_options().get("sqlite_begin", "DEFERRED")
        conn.exec_driver_sql(f"BEGIN {mode}")

    return engine


class Database:
    """One engine and its session factories; ``url`` is a SQLAlchemy URL."""

    def __init__(self, url: str, *, pool_size: int = 20, max_overflow: int = 20) -> None:
        self.url = url
        self.is_sqlite = url.startswith("sqlite")
        if self.is_sqlite:
            self.engine = _sqlite_engine(url)
            write_bind = self.engine.execution_options(sqlite_begin="IMMEDIATE")
        else:
            # A database behind a dead network must not hold a request for psycopg's default
            # 130 s: give up connecting after 5 s, and on unacknowledged data after 10 s (503).
            timeouts = {k: v for k, v in PG_TIMEOUTS.items() if k not in make_url(url).query}
            # No pre-ping (a round trip before every transaction, ~5% of a request's time under
            # load): a connection found dead is invalidated with the whole pool, and Site retries
            # the transaction once on a fresh one.
            self.engine = create_engine(url, pool_size=pool_size, max_overflow=max_overflow,
                                        pool_timeout=10, pool_recycle=1800, connect_args=timeouts)
            write_bind = self.engine
        self._write_sessions = sessionmaker(bind=write_bind, expire_on_commit=False)
        self._read_sessions = sessionmaker(bind=self.engine, expire_on_commit=False)
        self._write_lock = threading.Lock() if self.is_sqlite else None

    @property
    def dialect(self) -> str:
        return self.engine.dialect.name

    @contextmanager
    def write(self) -> Iterator[Session]:
        """A read-write transaction: committed when the block ends, rolled back on an exception."""
        with self._write_lock or nullcontext(), self._write_sessions() as session, session.begin():
            yield session

    @contextmanager
    def read(self) -> Iterator[Session]:
        with self._read_sessions() as session, session.begin():
            yield session

    def dispose(self) -> None:
        self.engine.dispose()
