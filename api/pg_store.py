"""The session ledger in PostgreSQL, shared by several service processes (replicas).

``PostgresSessionStore`` implements ``api.store.SessionStore`` (whose docstring states the
durability contract and the errors) on psycopg 3 with a ``psycopg_pool.ConnectionPool``; it is
what ``ROADHEADER_DATABASE_URL=postgresql://...`` selects (``api.store_factory``).

Two processes, one session: every write is one transaction that first locks the session's row
(``SELECT ... FOR UPDATE``, where SQLite takes its file's write lock with ``BEGIN IMMEDIATE``). A
second process writing the same session waits on the lock until the first commits and then reads
the row as committed, so a sequence posted to two replicas at once is appended once; the other
gets SequenceConflict, which ``api.sessions`` answers with the stored answer or 409, as it does
for two requests in one process.

The schema and its migrations are ``api.pg_schema``'s; opening a store applies the missing ones.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from types import TracebackType
from typing import Any

import psycopg
from psycopg.conninfo import conninfo_to_dict, make_conninfo
from psycopg_pool import ConnectionPool

from api.pg_schema import migrate
from api.store import (
    CANCELLED,
    CLOSED_STATUSES,
    FIRST_SEQUENCE,
    MEASUREMENT,
    MeasurementRecord,
    SessionExists,
    SessionNotFound,
    SessionRecord,
    StoreError,
    StoreUnavailable,
    check_appendable,
    check_kind,
)

Cursor = psycopg.Cursor[tuple[Any, ...]]

_SESSION_COLUMNS = (
    "session_id, created_at, config_json, plan_json, state_json, status, next_sequence, updated_at"
)
_MEASUREMENT_COLUMNS = "session_id, sequence, request_json, response_json, created_at, kind"
_SECRET_PARAMETERS = ("password", "sslpassword")
PING_WAIT_S = 1.0  # [s] how long /readyz waits for a connection: a probe must not hang
# [s] PostgreSQL ends a session of ours that sits inside a transaction this long: ours never wait
# between their statements, so it is a replica that died mid-write (its host gone, no TCP reset),
# and its row lock would otherwise hold that session's measurements until TCP gives up (hours).
IDLE_IN_TRANSACTION_S = 2.0
# TCP keepalive of both ends (idle [s], interval [s], count): a peer whose host is gone, which
# sends no reset, is given up within about 25 s, on the server (a replica's half-sent write and
# its row lock) as on the replica (a request waiting on a database host that went away).
KEEPALIVE = (10, 5, 3)


def redacted(url: str) -> str:
    """The connection parameters of ``url`` without its password, for logs and messages.

    >>> redacted("postgresql://ledger:s3cret@db.example:5433/roadheader")
    'user=ledger host=db.example port=5433 dbname=roadheader'
    """
    try:
        params = conninfo_to_dict(url)
    except psycopg.Error:
        return "(an unparsable PostgreSQL URL)"
    shown = {k: params[k] for k in ("user", "host", "port", "dbname") if k in params}
    rest = {k: v for k, v in params.items() if k not in shown and k not in _SECRET_PARAMETERS}
    return make_conninfo("", **shown, **rest)


class PostgresSessionStore:
    """The session ledger in a PostgreSQL database, safe to share between processes.

    Parameters
    ----------
    url
        libpq connection URL (``postgresql://user:password@host:5432/dbname``; any libpq
        parameter may follow as a query, for example ``?options=-csearch_path%3Dledger`` to keep
        the tables in schema ``ledger``). The tables are created with their schema if missing.
    pool_size
        Most connections this process holds open (one is kept open while idle).
    connect_timeout_s
        How long opening the store waits for a first connection, and each new connection for
        the server, before StoreUnavailable. [s]
    lock_timeout_s
        How long a write waits for another process holding the session's row lock (or a call
        waits for a free connection of the pool) before StoreUnavailable: the counterpart of
        SQLite's busy timeout; > 0. [s]

    Notes
    -----
    Connections run in autocommit: a read is one statement, and each write opens its own
    transaction (``_transaction``). No connection runs with ``synchronous_commit = off`` (a
    server configured so is overridden for ours), so a commit has reached the WAL on disk when it
    returns, which is the store's durability contract. A connection is checked
    before it is handed out, so a restarted server costs no failed call, only a reconnect.
    """

    def __init__(
        self,
        url: str,
        *,
        pool_size: int = 4,
        connect_timeout_s: float = 10.0,
        lock_timeout_s: float = 5.0,
    ) -> None:
        if pool_size < 1:
            raise ValueError(f"pool_size: must be >= 1, got {pool_size}")
        if connect_timeout_s <= 0:
            raise ValueError(f"connect_timeout_s: must be > 0, got {connect_timeout_s}")
        if lock_timeout_s <= 0:  # PostgreSQL's lock_timeout 0 would wait for ever
            raise ValueError(f"lock_timeout_s: must be > 0, got {lock_timeout_s}")
        try:
            params = conninfo_to_dict(url)
        except psycopg.Error:
            raise ValueError("url: not a PostgreSQL connection URL libpq can parse") from None
        self.description = redacted(url)
        params.setdefault("connect_timeout", max(1, round(connect_timeout_s)))
        params.setdefault("application_name", "roadheader-planner")
        for name, value in zip(("idle", "interval", "count"), KEEPALIVE, strict=True):
            params.setdefault(f"keepalives_{name}", value)
        conninfo = make_conninfo("", **params)
        self._lock_timeout_ms = round(lock_timeout_s * 1000)
        try:
            # a connection of our own first: a failure is the server's own message (the pool
            # would only say that it timed out), and the migration needs just this one
            with psycopg.connect(conninfo, autocommit=True) as conn:
                self._configure(conn)
                with conn.transaction(), conn.cursor() as cur:
                    migrate(cur)
        except psycopg.Error as exc:
            raise StoreUnavailable(f"cannot open {self.description}: {exc}") from exc
        self._pool = ConnectionPool(
            conninfo,
            min_size=1,
            max_size=pool_size,
            timeout=lock_timeout_s,  # waiting for a free connection of the pool
            kwargs={"autocommit": True},
            configure=self._configure,
            check=ConnectionPool.check_connection,
            name="roadheader-ledger",
            open=False,
        )
        try:
            self._pool.open(wait=True, timeout=connect_timeout_s)
        except BaseException as exc:
            self._pool.close()
            if isinstance(exc, psycopg.Error):
                raise StoreUnavailable(f"cannot open {self.description}: {exc}") from exc
            raise

    # -- plumbing --

    def _configure(self, conn: psycopg.Connection[Any]) -> None:
        """Set up a new connection of the pool (called by the pool, in autocommit)."""
        conn.execute(f"SET lock_timeout = {self._lock_timeout_ms}")
        conn.execute(
            f"SET idle_in_transaction_session_timeout = {IDLE_IN_TRANSACTION_S * 1000:.0f}"
        )
        idle_s, interval_s, count = KEEPALIVE
        conn.execute(f"SET tcp_keepalives_idle = {idle_s}")
        conn.execute(f"SET tcp_keepalives_interval = {interval_s}")
        conn.execute(f"SET tcp_keepalives_count = {count}")
        (sync,) = conn.execute("SHOW synchronous_commit").fetchone() or ("on",)
        if sync == "off":
            conn.execute("SET synchronous_commit = on")

    @contextmanager
    def _reading(self, wait_s: float | None = None) -> Iterator[Cursor]:
        """A cursor of a pooled connection in autocommit (each statement its own transaction);
        ``wait_s`` bounds the wait for a connection (default: the lock timeout). [s]"""
        try:
            with self._pool.connection(timeout=wait_s) as conn, conn.cursor() as cur:
                yield cur
        except psycopg.Error as exc:
            raise StoreUnavailable(f"{self.description}: {exc}") from exc

    @contextmanager
    def _transaction(self) -> Iterator[Cursor]:
        """A cursor in one transaction: committed on success, else rolled back."""
        try:
            with self._pool.connection() as conn, conn.transaction(), conn.cursor() as cur:
                yield cur
        except psycopg.Error as exc:
            raise StoreUnavailable(f"{self.description}: {exc}") from exc

    @staticmethod
    def _session(cur: Cursor, session_id: str, *, lock: bool = False) -> SessionRecord | None:
        cur.execute(
            f"SELECT {_SESSION_COLUMNS} FROM sessions WHERE session_id = %s"
            + (" FOR UPDATE" if lock else ""),
            (session_id,),
        )
        row = cur.fetchone()
        return None if row is None else SessionRecord(*row)

    @staticmethod
    def _insert_measurement(
        cur: Cursor,
        session_id: str,
        sequence: int,
        request_json: str,
        response_json: str,
        at: float,
        kind: str,
    ) -> None:
        cur.execute(
            f"INSERT INTO measurements ({_MEASUREMENT_COLUMNS}) VALUES (%s, %s, %s, %s, %s, %s)",
            (session_id, sequence, request_json, response_json, at, kind),
        )

    @staticmethod
    def _advance_session(
        cur: Cursor,
        session_id: str,
        state_json: str,
        plan_json: str | None,
        status: str,
        at: float,
    ) -> None:
        cur.execute(
            "UPDATE sessions SET state_json = %s, plan_json = COALESCE(%s, plan_json),"
            " status = %s, next_sequence = next_sequence + 1, updated_at = %s"
            " WHERE session_id = %s",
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
        with self._reading() as cur:
            cur.execute(
                f"INSERT INTO sessions ({_SESSION_COLUMNS})"
                " VALUES (%s, %s, %s, %s, %s, %s, %s, %s) ON CONFLICT (session_id) DO NOTHING",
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
            if cur.rowcount == 0:
                raise SessionExists(session_id)

    def get(self, session_id: str) -> SessionRecord | None:
        """Return the session, or None if there is none with this id."""
        with self._reading() as cur:
            return self._session(cur, session_id)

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

        The session's row is locked first, so a concurrent write of the same session (in this
        process or another) waits and then sees this one's sequence taken. Raises
        SessionNotFound, SessionClosed or SequenceConflict, and then writes nothing.
        ``plan_json`` None keeps the stored plan; ``kind`` is "measurement" or "relocalise"
        (ValueError otherwise).
        """
        check_kind(kind)
        with self._transaction() as cur:
            check_appendable(self._session(cur, session_id, lock=True), session_id, sequence)
            # both writes in one round trip; not the lock: after a pipeline's statement the
            # server is not "idle in transaction", and IDLE_IN_TRANSACTION_S would not apply
            with cur.connection.pipeline():
                self._insert_measurement(
                    cur, session_id, sequence, request_json, response_json, at, kind
                )
                self._advance_session(cur, session_id, state_json, plan_json, status, at)

    def get_measurement(self, session_id: str, sequence: int) -> MeasurementRecord | None:
        """Return one stored measurement (to answer an idempotent retry), or None."""
        with self._reading() as cur:
            cur.execute(
                f"SELECT {_MEASUREMENT_COLUMNS} FROM measurements"
                " WHERE session_id = %s AND sequence = %s",
                (session_id, sequence),
            )
            row = cur.fetchone()
        return None if row is None else MeasurementRecord(*row)

    def history(self, session_id: str) -> list[MeasurementRecord]:
        """Return the session's measurements in sequence order (empty if none or no session)."""
        with self._reading() as cur:
            cur.execute(
                f"SELECT {_MEASUREMENT_COLUMNS} FROM measurements"
                " WHERE session_id = %s ORDER BY sequence",
                (session_id,),
            )
            rows = cur.fetchall()
        return [MeasurementRecord(*row) for row in rows]

    def cancel(self, session_id: str, at: float) -> SessionRecord:
        """Mark an open session cancelled and return it; a closed one is returned unchanged.

        Cancelling twice is harmless, and a session that already succeeded or aborted keeps that
        status (its outcome is not overwritten).
        """
        with self._transaction() as cur:
            session = self._session(cur, session_id, lock=True)
            if session is None:
                raise SessionNotFound(session_id)
            if session.status in CLOSED_STATUSES:
                return session
            cur.execute(
                "UPDATE sessions SET status = %s, updated_at = %s WHERE session_id = %s",
                (CANCELLED, at, session_id),
            )
        return replace(session, status=CANCELLED, updated_at=at)

    def list_sessions(self, limit: int = 100) -> list[SessionRecord]:
        """Return up to ``limit`` sessions, the most recently created first."""
        if limit < 0:
            raise ValueError(f"limit: must be >= 0, got {limit}")
        with self._reading() as cur:
            # ids in byte order, as SQLite sorts them, whatever the database's collation
            cur.execute(
                f"SELECT {_SESSION_COLUMNS} FROM sessions"
                ' ORDER BY created_at DESC, session_id COLLATE "C" LIMIT %s',
                (limit,),
            )
            rows = cur.fetchall()
        return [SessionRecord(*row) for row in rows]

    def count(self) -> int:
        """Return the number of stored sessions."""
        with self._reading() as cur:
            cur.execute("SELECT COUNT(*) FROM sessions")
            row = cur.fetchone()
        return 0 if row is None else int(row[0])

    def ping(self) -> bool:
        """Return True if the database answers a query (for /readyz), within about a second
        (a database that is down answers no faster than the pool's reconnection attempts)."""
        try:
            with self._reading(wait_s=PING_WAIT_S) as cur:
                cur.execute("SELECT 1 FROM sessions LIMIT 1")
                cur.fetchall()
        except StoreError:
            return False
        return True

    def close(self) -> None:
        """Close the pool's connections; later calls raise StoreUnavailable. Closing twice is
        harmless."""
        self._pool.close()

    def __enter__(self) -> PostgresSessionStore:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
