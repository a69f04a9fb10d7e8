"""The PostgreSQL ledger's own machinery: its schema and version table, migrations by replicas
starting together, the row lock that serialises two processes, timeouts, lost connections and
errors that never show the password. (The ledger's behaviour is ``test_store.py``'s, run on
both back ends.) Each test has a schema of its own on the run's one real server."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Iterator

import psycopg
import pytest

from api.pg_schema import SCHEMA_VERSION
from api.pg_store import IDLE_IN_TRANSACTION_S, PostgresSessionStore
from api.store import SchemaTooNew, SequenceConflict, StoreUnavailable
from tests.api.test_store import _run_threads
from tests.postgres import PostgresServer, postgres_server
from tests.servers import checkout_pythonpath

T0 = 1_700_000_000.0  # [s]


@pytest.fixture
def url(postgres: PostgresServer) -> str:
    return postgres.fresh_ledger_url()


@pytest.fixture
def store(url: str) -> Iterator[PostgresSessionStore]:
    with PostgresSessionStore(url) as s:
        yield s


def _schema(url: str) -> str:
    return url.rsplit("%3D", 1)[1]


def _start(store: PostgresSessionStore, session_id: str = "s1") -> None:
    store.create(session_id, "{}", '{"plan": 0}', '{"state": 0}', "executing", T0)


def _record(store: PostgresSessionStore, sequence: int, session_id: str = "s1") -> None:
    store.record_measurement(
        session_id, sequence, f'{{"seq": {sequence}}}', "{}", f'{{"state": {sequence}}}',
        None, "executing", T0 + sequence,
    )  # fmt: skip


def test_the_schema_and_its_version(postgres: PostgresServer, url: str) -> None:
    PostgresSessionStore(url).close()
    rows = postgres.execute(
        "SELECT table_name, column_name, data_type FROM information_schema.columns"
        " WHERE table_schema = %s ORDER BY table_name, ordinal_position",
        (_schema(url),),
    )
    assert rows == [
        ("measurements", "session_id", "text"),
        ("measurements", "sequence", "bigint"),
        ("measurements", "request_json", "text"),
        ("measurements", "response_json", "text"),
        ("measurements", "created_at", "double precision"),
        ("measurements", "kind", "text"),
        ("schema_version", "one", "boolean"),
        ("schema_version", "version", "integer"),
        ("sessions", "session_id", "text"),
        ("sessions", "created_at", "double precision"),
        ("sessions", "config_json", "text"),
        ("sessions", "plan_json", "text"),
        ("sessions", "state_json", "text"),
        ("sessions", "status", "text"),
        ("sessions", "next_sequence", "bigint"),
        ("sessions", "updated_at", "double precision"),
    ]
    version = postgres.execute(f"SELECT version FROM {_schema(url)}.schema_version")
    assert version == [(SCHEMA_VERSION,)]


def test_a_newer_schema_is_refused(postgres: PostgresServer, url: str) -> None:
    PostgresSessionStore(url).close()
    postgres.execute(f"UPDATE {_schema(url)}.schema_version SET version = {SCHEMA_VERSION + 1}")
    with pytest.raises(SchemaTooNew) as info:
        PostgresSessionStore(url)
    assert (info.value.found, info.value.supported) == (SCHEMA_VERSION + 1, SCHEMA_VERSION)


def test_replicas_opening_one_new_database_together_migrate_it_once(
    postgres: PostgresServer, url: str
) -> None:
    n = 4
    barrier = threading.Barrier(n)
    stores: list[PostgresSessionStore] = []

    def open_one(_: int) -> None:
        barrier.wait()
        stores.append(PostgresSessionStore(url, pool_size=1))

    assert _run_threads(n, open_one) == [None] * n
    _start(stores[0])
    assert all(s.get("s1") is not None for s in stores)
    assert postgres.execute(f"SELECT version FROM {_schema(url)}.schema_version") == [(1,)]
    for s in stores:
        s.close()


def test_a_second_writer_waits_for_the_row_lock_then_finds_the_sequence_taken(
    postgres: PostgresServer, url: str, store: PostgresSessionStore
) -> None:
    _start(store)
    _record(store, 1)
    schema = _schema(url)
    with psycopg.connect(postgres.url()) as other:  # another process's transaction, by hand
        row = other.execute(
            f"SELECT next_sequence FROM {schema}.sessions WHERE session_id = 's1' FOR UPDATE"
        ).fetchone()
        assert row == (2,)
        other.execute(
            f"INSERT INTO {schema}.measurements"
            " VALUES ('s1', 2, '{}', '{}', 0.0, 'measurement')"
        )
        other.execute(f"UPDATE {schema}.sessions SET next_sequence = 3 WHERE session_id = 's1'")
        outcome: list[BaseException | None] = []

        def write() -> None:
            try:
                _record(store, 2)
                outcome.append(None)
            except BaseException as exc:
                outcome.append(exc)

        writer = threading.Thread(target=write)
        writer.start()
        writer.join(timeout=0.5)
        assert writer.is_alive(), outcome  # blocked on the row lock, not failed nor applied
        other.commit()
    writer.join(timeout=10)
    assert len(outcome) == 1 and isinstance(outcome[0], SequenceConflict), outcome
    assert (outcome[0].expected, outcome[0].got) == (3, 2)
    assert [m.request_json for m in store.history("s1")] == ['{"seq": 1}', "{}"]


def test_a_row_lock_held_past_the_timeout_is_store_unavailable(
    postgres: PostgresServer, url: str
) -> None:
    with PostgresSessionStore(url, lock_timeout_s=0.2) as store:
        _start(store)
        with psycopg.connect(postgres.url()) as other:
            other.execute(f"SELECT 1 FROM {_schema(url)}.sessions FOR UPDATE")
            t0 = time.monotonic()
            with pytest.raises(StoreUnavailable, match="lock timeout"):
                _record(store, 1)
            assert time.monotonic() - t0 < 5.0
            other.rollback()
        assert store.history("s1") == []
        _record(store, 1)  # the lock is free again, and so is the store's connection
        assert [m.sequence for m in store.history("s1")] == [1]


def test_connections_the_server_dropped_are_replaced(
    postgres: PostgresServer, store: PostgresSessionStore
) -> None:
    _start(store)
    killed = postgres.execute(
        "SELECT pg_terminate_backend(pid) FROM pg_stat_activity"
        " WHERE application_name = 'roadheader-planner' AND pid <> pg_backend_pid()"
    )
    assert killed and all(ok for (ok,) in killed)
    # the pool checks a connection before it hands it out: no call fails
    assert store.ping()
    _record(store, 1)
    assert store.get("s1") is not None


def test_the_session_settings_of_the_store_connections(postgres: PostgresServer) -> None:
    url = postgres.fresh_ledger_url() + "%20-csynchronous_commit%3Doff"
    with PostgresSessionStore(url) as store, store._reading() as cur:
        cur.execute("SHOW synchronous_commit")
        assert cur.fetchone() == ("on",)
        cur.execute("SHOW lock_timeout")
        assert cur.fetchone() == ("5s",)
        cur.execute("SHOW idle_in_transaction_session_timeout")
        assert cur.fetchone() == ("2s",)
        cur.execute("SHOW tcp_keepalives_idle")
        assert cur.fetchone() == ("10",)
        assert cur.connection.info.get_parameters()["keepalives_count"] == "3"


def test_an_unreachable_server_is_store_unavailable_without_the_password(
    postgres: PostgresServer,
) -> None:
    dead = postgres.url().replace(f":{postgres.port}/", ":1/")  # nothing listens on port 1
    t0 = time.monotonic()
    with pytest.raises(StoreUnavailable) as info:
        PostgresSessionStore(dead, connect_timeout_s=2.0)
    assert time.monotonic() - t0 < 10.0
    assert postgres.password not in str(info.value)
    assert "port=1 " in str(info.value) and "127.0.0.1" in str(info.value)


def test_a_wrong_password_is_store_unavailable_and_not_shown(postgres: PostgresServer) -> None:
    wrong = postgres.url().replace(postgres.password, "not-the-password-x9")
    with pytest.raises(StoreUnavailable, match="password authentication failed") as info:
        PostgresSessionStore(wrong)
    assert "not-the-password-x9" not in str(info.value)


@pytest.mark.parametrize(
    ("option", "value"),
    [("pool_size", 0), ("connect_timeout_s", 0.0), ("lock_timeout_s", 0.0)],
)
def test_invalid_options_name_the_field(url: str, option: str, value: float) -> None:
    with pytest.raises(ValueError, match=option):
        PostgresSessionStore(url, **{option: value})  # type: ignore[arg-type]


def test_a_database_that_goes_away_is_unavailable_and_the_store_recovers() -> None:
    with (
        postgres_server() as private,
        PostgresSessionStore(private.url(), lock_timeout_s=0.5) as store,
    ):
        _start(store)
        private.stop()
        t0 = time.monotonic()
        assert not store.ping()
        assert time.monotonic() - t0 < 3.0  # a probe is answered, not held for the lock timeout
        with pytest.raises(StoreUnavailable):
            store.get("s1")
        private.start()
        deadline = time.monotonic() + 20.0  # the pool reconnects on its own, with back-off
        while not store.ping():
            assert time.monotonic() < deadline, "the store did not reconnect"
            time.sleep(0.1)
        _record(store, 1)
        assert [m.sequence for m in store.history("s1")] == [1]


# Opens a store, then freezes itself (SIGSTOP) inside a write, after the session's row is locked
# and before anything else is sent: what the server sees of a replica whose host died mid-write.
FROZEN_WRITER = textwrap.dedent(
    """
    import os, signal, sys
    from api.pg_store import IDLE_IN_TRANSACTION_S, PostgresSessionStore

    store = PostgresSessionStore(sys.argv[1])

    def freeze(*args):
        print("locked", flush=True)
        os.kill(os.getpid(), signal.SIGSTOP)

    store._insert_measurement = freeze
    store.record_measurement("s1", 1, "{}", "{}", "{}", None, "executing", 0.0)
    """
)


def test_a_replica_frozen_mid_write_loses_its_row_lock_to_the_others(
    url: str, store: PostgresSessionStore
) -> None:
    _start(store)
    env = {**os.environ, "PYTHONPATH": checkout_pythonpath()}
    with subprocess.Popen(
        [sys.executable, "-c", FROZEN_WRITER, url], stdout=subprocess.PIPE, text=True, env=env
    ) as frozen:
        try:
            assert frozen.stdout is not None and frozen.stdout.readline().strip() == "locked"
            t0 = time.monotonic()
            _record(store, 1)  # waits on the lock until the server ends the frozen session
            waited_s = time.monotonic() - t0
        finally:
            frozen.kill()
    assert IDLE_IN_TRANSACTION_S * 0.8 < waited_s < IDLE_IN_TRANSACTION_S + 2.5, waited_s
    assert [m.request_json for m in store.history("s1")] == ['{"seq": 1}']
