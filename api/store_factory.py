"""Which session ledger a service process uses: ``open_store(settings)``.

SQLite, one file (``ROADHEADER_DATABASE_PATH``), is the default: one service process per ledger.
``ROADHEADER_DATABASE_URL=postgresql://...`` puts the ledger in PostgreSQL instead, which several
service processes (replicas behind a load balancer) share as one service (docs/deployment.md).
"""

from __future__ import annotations

from api.settings import Settings
from api.store import SessionStore


def open_store(settings: Settings) -> SessionStore:
    """Open the ledger ``settings`` name (created with its schema if missing).

    Raises StoreUnavailable if the database cannot be reached, SchemaTooNew if a newer version
    of this code wrote it.
    """
    if settings.database_url is not None:
        from api.pg_store import PostgresSessionStore  # psycopg only when it is used

        return PostgresSessionStore(settings.database_url.get_secret_value())
    from api.sqlite_store import SQLiteSessionStore

    return SQLiteSessionStore(settings.database_path)


def store_description(settings: Settings) -> str:
    """The ledger ``settings`` name, for logs: never the password of a database URL.

    >>> store_description(Settings(database_path="ledger.sqlite3"))
    'sqlite ledger.sqlite3'
    >>> store_description(Settings(database_url="postgresql://rh:pw@db:5432/ledger"))
    'postgresql user=rh host=db port=5432 dbname=ledger'
    """
    if settings.database_url is not None:
        from api.pg_store import redacted

        return f"postgresql {redacted(settings.database_url.get_secret_value())}"
    return f"sqlite {settings.database_path}"
