"""The session ledger in one SQLite file: the schema and its migrations, and the ledger's queries.

``SQLiteSessionStore`` implements ``api.store.SessionStore`` (whose docstring states the
durability contract and the errors). The schema is versioned with SQLite's ``user_version``:
``MIGRATIONS[i]`` takes a database from version i to i + 1, and opening a store applies the
missing ones in one transaction (a database newer than this code is refused, ``SchemaTooNew``).
"""

from __future__ import annotations

import sqlite3
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from types import TracebackType

from api.store import (
    CANCELLED,
    CLOSED_STATUSES,
    FIRST_SEQUENCE,
    MEASUREMENT,
    MeasurementRecord,
    SchemaTooNew,
    SessionExists,
    SessionNotFound,
    SessionRecord,
    StoreError,
    StoreUnavailable,
    check_appendable,
    check_kind,
)

# --- the schema -------------------------------------------------------------------------------

# Migration i (0-based) takes the schema from user_version i to i + 1. Append, never edit.
MIGRATIONS: tuple[tuple[str, ...], ...] = (
    (
        """
        CREATE TABLE sessions (
            session_id    TEXT PRIMARY KEY,
            created_at    REAL NOT NULL,
            config_json   TEXT NOT NULL,
            plan_json     TEXT NOT NULL,
            state_json    TEXT NOT NULL,
            status        TEXT NOT NULL,
            next_sequence INTEGER NOT NULL,
            updated_at    REAL NOT NULL
        )
        """,
        """
        CREATE TABLE measurements (
            session_id    TEXT NOT NULL REFERENCES sessions(session_id) ON DELETE CASCADE,
            sequence      INTEGER NOT NULL,
            request_json  TEXT NOT NULL,
            response_json TEXT NOT NULL,
            created_at    REAL NOT NULL,
            PRIMARY KEY (session_id, sequence)
        )
        """,
        "CREATE INDEX sessions_by_created_at ON sessions(created_at)",
    ),
    ("ALTER TABLE measurements ADD COLUMN kind TEXT NOT NULL DEFAULT 'measurement'",),
)
SCHEMA_VERSION = len(MIGRATIONS)

_SESSION_COLUMNS = (
    "session_id, created_at, config_json, plan_json, state_json, status, next_sequence, updated_at"
)
_MEASUREMENT_COLUMNS = "session_id, sequence, request_json, response_json, created_at, kind"


class SQLiteSessionStore:
    """The session ledger in one SQLite file (WAL journal, ``synchronous=FULL``).

    Parameters
    ----------
    path
        The database file, created with its schema if missing; ``":memory:"`` for tests.
    busy_timeout_s
        How long a write waits for another process holding the file's write lock before it fails
        with StoreUnavailable. [s]

    Notes
    -----
    One connection shared by all threads behind a lock (``check_same_thread=False``), rather than a
    connection per thread: SQLite admits one writer at a time anyway, so per-thread connections
    would only buy parallel reads that take microseconds here; a single connection also works for
    ``":memory:"`` (each connection would see its own empty database), and ``close()`` can close it
    from any thread, where per-thread connections of a threadpool would leak. Other processes on
    the same file are kept out by ``BEGIN IMMEDIATE`` and the busy timeout.

    ``synchronous=FULL`` fsyncs the WAL on every commit, so a committed measurement survives a
    power loss as well as ``kill -9`` of the server.
    """

    def __init__(self, path: str | Path, *, busy_timeout_s: float = 5.0) -> None:
        if busy_timeout_s < 0:
            raise ValueError(f"busy_timeout_s: must be >= 0, got {busy_timeout_s}")
        self.path = str(path)
        self._lock = threading.Lock()
        try:
            # isolation_level=None: the sqlite3 module opens no transaction behind our back; each
            # method writes its own BEGIN IMMEDIATE ... COMMIT.
            conn = sqlite3.connect(
                self.path,
                timeout=busy_timeout_s,
                isolation_level=None,
                check_same_thread=False,
            )
        except sqlite3.Error as exc:
            raise StoreUnavailable(f"cannot open {self.path}: {exc}") from exc
        self._conn: sqlite3.Connection | None = conn
        try:
            conn.execute(f"PRAGMA busy_timeout = {int(busy_timeout_s * 1000)}")
            # not allowed inside a transaction; an in-memory database stays in "memory" mode
            (mode,) = conn.execute("PRAGMA journal_mode = WAL").fetchone()
            if mode != "wal" and self.path not in (":memory:", ""):
                raise StoreUnavailable(f"{self.path}: the file system refused WAL mode ({mode})")
            conn.execute("PRAGMA synchronous = FULL")
            conn.execute("PRAGMA foreign_keys = ON")
            self._migrate()
        except BaseException as exc:
            conn.close()
            self._conn = None
            if isinstance(exc, sqlite3.Error):
                raise StoreUnavailable(f"cannot set up {self.path}: {exc}") from exc
            raise

    # -- plumbing --

    def _connection(self) -> sqlite3.Connection:
        if self._conn is None:
            raise StoreUnavailable(f"the store on {self.path} is closed")
        return self._conn

    @contextmanager
    def _reading(self) -> Iterator[sqlite3.Connection]:
        with self._lock:
            conn = self._connection()
            try:
                yield conn
            except sqlite3.Error as exc:
                raise StoreUnavailable(str(exc)) from exc

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        """Hold the lock and one IMMEDIATE transaction: committed on success, else rolled back."""
        with self._lock:
            conn = self._connection()
            try:
                conn.execute("BEGIN IMMEDIATE")  # take the write lock now, not at the first write
                try:
                    yield conn
                except BaseException:
                    if conn.in_transaction:
                        conn.execute("ROLLBACK")
                    raise
                conn.execute("COMMIT")
            except sqlite3.Error as exc:
                raise StoreUnavailable(str(exc)) from exc

    def _migrate(self) -> None:
        with self._transaction() as conn:
            (version,) = conn.execute("PRAGMA user_version").fetchone()
            if version > SCHEMA_VERSION:
                raise SchemaTooNew(version, SCHEMA_VERSION)
            for step in MIGRATIONS[version:]:
                for statement in step:
                    conn.execute(statement)
            if version != SCHEMA_VERSION:
                conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")

    @staticmethod
    def _session(conn: sqlite3.Connection, session_id: str) -> SessionRecord | None:
        row = conn.execute(
            f"SELECT {_SESSION_COLUMNS} FROM sessions WHERE session_id = ?", (session_id,)
        ).fetchone()
        return None if row is None else SessionRecord(*row)

    @staticmethod
    def _insert_measurement(
        conn: sqlite3.Connection,
        session_id: str,
        sequence: int,
        request_json: str,
        response_json: str,
        at: float,
        kind: str,
    ) -> None:
        conn.execute(
            f"INSERT INTO measurements ({_MEASUREMENT_COLUMNS}) VALUES (?, ?, ?, ?, ?, ?)",
            (session_id, sequence, request_json, response_json, at, kind),
        )

    @staticmethod
    def _advance_session(
        conn: sqlite3.Connection,
        session_id: str,
        state_json: str,
        plan_json: str | None,
        status: str,
        at: float,
    ) -> None:
        conn.execute(
            "UPDATE sessions SET state_json = ?, plan_json = COALESCE(?, plan_json), status = ?,"
            " next_sequence = next_sequence + 1, updated_at = ? WHERE session_id = ?",
            (state_json, plan_json, status, at, session_id),
        )

    # -- the SessionStore protocol --

    def create(
        self,
        session_id: str,
        config_json: str,
        plan_json: str,
        state_json: str,
        status: str,
        created_at: float,
    ) -> None:
        """Store a new session whose next sequence is 1; raise SessionExists if the id is taken."""
        with self._transaction() as conn:
            if self._session(conn, session_id) is not None:
                raise SessionExists(session_id)
            conn.execute(
                f"INSERT INTO sessions ({_SESSION_COLUMNS}) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    session_id,
                    created_at,
                    config_json,
                    plan_json,
                    state_json,
                    status,
                    FIRST_SEQUENCE,
                    created_at,
                ),
            )

    def get(self, session_id: str) -> SessionRecord | None:
        """Return the session, or None if there is none with this id."""
        with self._reading() as conn:
            return self._session(conn, session_id)

    def record_measurement(
        self,
        session_id: str,
        sequence: int,
        request_json: str,
        response_json: str,
        state_json: str,
        plan_json: str | None,
        status: str,
        at: float,
        kind: str = MEASUREMENT,
    ) -> None:
        """Append a measurement and advance the session in one transaction, committed on return.

        Raises SessionNotFound, SessionClosed or SequenceConflict, and then writes nothing.
        ``plan_json`` None keeps the stored plan (the tracker did not replan); ``kind`` is
        "measurement" or "relocalise" (ValueError otherwise).
        """
        check_kind(kind)
        with self._transaction() as conn:
            check_appendable(self._session(conn, session_id), session_id, sequence)
            self._insert_measurement(
                conn, session_id, sequence, request_json, response_json, at, kind
            )
            self._advance_session(conn, session_id, state_json, plan_json, status, at)

    def get_measurement(self, session_id: str, sequence: int) -> MeasurementRecord | None:
        """Return one stored measurement (to answer an idempotent retry), or None."""
        with self._reading() as conn:
            row = conn.execute(
                f"SELECT {_MEASUREMENT_COLUMNS} FROM measurements"
                " WHERE session_id = ? AND sequence = ?",
                (session_id, sequence),
            ).fetchone()
        return None if row is None else MeasurementRecord(*row)

    def history(self, session_id: str) -> list[MeasurementRecord]:
        """Return the session's measurements in sequence order (empty if none or no session)."""
        with self._reading() as conn:
            rows = conn.execute(
                f"SELECT {_MEASUREMENT_COLUMNS} FROM measurements"
                " WHERE session_id = ? ORDER BY sequence",
                (session_id,),
            ).fetchall()
        return [MeasurementRecord(*row) for row in rows]

    def cancel(self, session_id: str, at: float) -> SessionRecord:
        """Mark an open session cancelled and return it; a closed one is returned unchanged.

        Cancelling twice is harmless, and a session that already succeeded or aborted keeps that
        status (its outcome is not overwritten).
        """
        with self._transaction() as conn:
            session = self._session(conn, session_id)
            if session is None:
                raise SessionNotFound(session_id)
            if session.status in CLOSED_STATUSES:
                return session
            conn.execute(
                "UPDATE sessions SET status = ?, updated_at = ? WHERE session_id = ?",
                (CANCELLED, at, session_id),
            )
        return replace(session, status=CANCELLED, updated_at=at)

    def list_sessions(self, limit: int = 100) -> list[SessionRecord]:
        """Return up to ``limit`` sessions, the most recently created first."""
        if limit < 0:
            raise ValueError(f"limit: must be >= 0, got {limit}")
        with self._reading() as conn:
            rows = conn.execute(
                f"SELECT {_SESSION_COLUMNS} FROM sessions"
                " ORDER BY created_at DESC, session_id LIMIT ?",
                (limit,),
            ).fetchall()
        return [SessionRecord(*row) for row in rows]

    def count(self) -> int:
        """Return the number of stored sessions."""
        with self._reading() as conn:
            (n,) = conn.execute("SELECT COUNT(*) FROM sessions").fetchone()
        return int(n)

    def ping(self) -> bool:
        """Return True if the database answers a query (for /readyz)."""
        try:
            with self._reading() as conn:
                conn.execute("SELECT 1 FROM sessions LIMIT 1").fetchall()
        except StoreError:
            return False
        return True

    def close(self) -> None:
        """Close the connection; later calls raise StoreUnavailable. Closing twice is harmless."""
        with self._lock:
            if self._conn is not None:
                self._conn.close()
                self._conn = None

    def __enter__(self) -> SQLiteSessionStore:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
