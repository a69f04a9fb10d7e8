"""The PostgreSQL ledger's schema and its migrations (``api.pg_store`` uses them).

The schema is versioned in a one-row table ``schema_version``: ``MIGRATIONS[i]`` takes a
database from version i to i + 1, and ``migrate`` applies the missing ones in the caller's
transaction, under an advisory lock, so that replicas starting together migrate once; a database
newer than this code is refused (``SchemaTooNew``), as SQLite's is. These versions count
PostgreSQL's own history, which starts at SQLite's current schema (``api.sqlite_store``).
"""

from __future__ import annotations

from typing import Any

import psycopg

from api.store import SchemaTooNew

# --- the schema -------------------------------------------------------------------------------

# Migration i (0-based) takes the schema from version i to i + 1. Append, never edit.
MIGRATIONS: tuple[tuple[str, ...], ...] = (
    (
        """
        CREATE TABLE schema_version (
            one     BOOLEAN PRIMARY KEY DEFAULT TRUE CHECK (one),
            version INTEGER NOT NULL
        )
        """,
        """
        CREATE TABLE sessions (
            session_id    TEXT PRIMARY KEY,
            created_at    DOUBLE PRECISION NOT NULL,
            config_json   TEXT NOT NULL,
            plan_json     TEXT NOT NULL,
            state_json    TEXT NOT NULL,
            status        TEXT NOT NULL,
            next_sequence BIGINT NOT NULL,
            updated_at    DOUBLE PRECISION NOT NULL
        )
        """,
        """
        CREATE TABLE measurements (
            session_id    TEXT NOT NULL REFERENCES sessions(session_id) ON DELETE CASCADE,
            sequence      BIGINT NOT NULL,
            request_json  TEXT NOT NULL,
            response_json TEXT NOT NULL,
            created_at    DOUBLE PRECISION NOT NULL,
            kind          TEXT NOT NULL DEFAULT 'measurement',
            PRIMARY KEY (session_id, sequence)
        )
        """,
        "CREATE INDEX sessions_by_created_at ON sessions(created_at)",
    ),
)
SCHEMA_VERSION = len(MIGRATIONS)

# Key of the transaction-scoped advisory lock that serialises migrations (any constant that no
# other application on the database uses; these are the bytes of "roadhead").
MIGRATION_LOCK = 0x726F616468656164


def schema_version(cur: psycopg.Cursor[tuple[Any, ...]]) -> int:
    """The version of the schema ``cur``'s ``search_path`` finds (0: no ledger there yet)."""
    cur.execute("SELECT to_regclass('schema_version') IS NOT NULL")
    row = cur.fetchone()
    if row is None or not row[0]:
        return 0
    cur.execute("SELECT version FROM schema_version")
    found = cur.fetchone()
    return 0 if found is None else int(found[0])


def migrate(cur: psycopg.Cursor[tuple[Any, ...]]) -> None:
    """Bring the schema to ``SCHEMA_VERSION`` inside the transaction ``cur`` is in.

    Raises SchemaTooNew if the database is newer (nothing is changed then).
    """
    cur.execute("SELECT pg_advisory_xact_lock(%s)", (MIGRATION_LOCK,))
    version = schema_version(cur)
    if version > SCHEMA_VERSION:
        raise SchemaTooNew(version, SCHEMA_VERSION)
    for step in MIGRATIONS[version:]:
        for statement in step:
            cur.execute(statement)
    if version != SCHEMA_VERSION:
        cur.execute(
            "INSERT INTO schema_version (one, version) VALUES (TRUE, %s)"
            " ON CONFLICT (one) DO UPDATE SET version = EXCLUDED.version",
            (SCHEMA_VERSION,),
        )
