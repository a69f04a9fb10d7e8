"""The session ledger on both back ends: round trips, sequence rules, atomicity, threads, crash
durability.

Every test that takes the ``ledger`` (or ``store``) fixture runs twice: on a SQLite file and on
a schema of its own on a real PostgreSQL server (``tests/postgres.py``, started once per run).
The tests of one back end's own machinery (SQLite's pragmas and file migrations here,
PostgreSQL's pool, locks and version table in ``test_pg_store.py``) take that back end directly.
"""

from __future__ import annotations

import os
import random
import signal
import sqlite3
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from api.settings import Settings
from api.sqlite_store import MIGRATIONS, SCHEMA_VERSION, SQLiteSessionStore
from api.store import (
    MeasurementRecord,
    SchemaTooNew,
    SequenceConflict,
    SessionClosed,
    SessionExists,
    SessionNotFound,
    SessionRecord,
    SessionStore,
    StoreError,
    StoreUnavailable,
)
from api.store_factory import open_store
from tests.servers import checkout_pythonpath

REPO = Path(__file__).resolve().parents[2]
T0 = 1_700_000_000.0  # [s] an arbitrary epoch time


def _new_session(store: SessionStore, session_id: str = "s1", at: float = T0) -> None:
    store.create(
        session_id,
        config_json='{"config": 1}',
        plan_json='{"plan": 0}',
        state_json='{"state": 0}',
        status="executing",
        created_at=at,
    )


def _record(
    store: SessionStore,
    session_id: str,
    sequence: int,
    *,
    plan_json: str | None = None,
    status: str = "executing",
    tag: str = "",
) -> None:
    store.record_measurement(
        session_id,
        sequence,
        request_json=f'{{"sequence": {sequence}, "tag": "{tag}"}}',
        response_json=f'{{"sequence": {sequence}, "status": "{status}"}}',
        state_json=f'{{"state": {sequence}}}',
        plan_json=plan_json,
        status=status,
        at=T0 + sequence,
    )


def _session(store: SessionStore, session_id: str) -> SessionRecord:
    session = store.get(session_id)
    assert session is not None, session_id
    return session


BACKENDS = ("sqlite", "postgresql")


@dataclass
class Ledger:
    """One new, empty ledger of a back end. ``open()`` opens a store on it with
    ``api.store_factory.open_store``, each call a store of its own (as another process would
    open it); ``target`` names it: the SQLite file or the PostgreSQL URL."""

    backend: str
    target: str
    opened: list[SessionStore] = field(default_factory=list)

    def settings(self) -> Settings:
        if self.backend == "sqlite":
            return Settings(database_path=Path(self.target), database_url=None)
        return Settings(database_url=self.target)

    def open(self) -> SessionStore:
        store = open_store(self.settings())
        self.opened.append(store)
        return store


@pytest.fixture(params=BACKENDS)
def ledger(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Ledger]:
    if request.param == "sqlite":
        target = str(tmp_path / "ledger.sqlite3")
    else:
        target = request.getfixturevalue("postgres").fresh_ledger_url()
    ledger = Ledger(request.param, target)
    yield ledger
    for store in ledger.opened:
        store.close()


@pytest.fixture
def store(ledger: Ledger) -> SessionStore:
    return ledger.open()


def test_each_backend_is_its_own_store_class(ledger: Ledger, store: SessionStore) -> None:
    expected = {"sqlite": "SQLiteSessionStore", "postgresql": "PostgresSessionStore"}
    assert type(store).__name__ == expected[ledger.backend]


# --- round trips and rules --------------------------------------------------------------------


def test_store_implements_the_protocol(store: SessionStore) -> None:
    assert isinstance(store, SessionStore)


def test_create_get_round_trip(store: SessionStore) -> None:
    _new_session(store)
    assert store.get("s1") == SessionRecord(
        session_id="s1",
        created_at=T0,
        config_json='{"config": 1}',
        plan_json='{"plan": 0}',
        state_json='{"state": 0}',
        status="executing",
        next_sequence=1,
        updated_at=T0,
    )
    assert store.get("nope") is None
    assert store.count() == 1


def test_duplicate_session_id_raises(store: SessionStore) -> None:
    _new_session(store)
    with pytest.raises(SessionExists) as info:
        _new_session(store, at=T0 + 5)
    assert info.value.session_id == "s1"
    assert _session(store, "s1").created_at == T0


def test_record_measurement_advances_the_session(store: SessionStore) -> None:
    _new_session(store)
    _record(store, "s1", 1)
    _record(store, "s1", 2, plan_json='{"plan": 2}')
    _record(store, "s1", 3)  # no replan: the plan of sequence 2 stays
    session = store.get("s1")
    assert session is not None
    assert (session.next_sequence, session.state_json, session.plan_json, session.updated_at) == (
        4,
        '{"state": 3}',
        '{"plan": 2}',
        T0 + 3,
    )
    assert store.get_measurement("s1", 2) == MeasurementRecord(
        "s1", 2, '{"sequence": 2, "tag": ""}', '{"sequence": 2, "status": "executing"}', T0 + 2
    )
    assert store.get_measurement("s1", 4) is None
    assert [m.sequence for m in store.history("s1")] == [1, 2, 3]
    assert store.history("nope") == []


@pytest.mark.parametrize(("sequence", "expected"), [(1, 3), (2, 3), (4, 3), (9, 3), (0, 3)])
def test_sequence_conflicts_carry_expected_and_got(
    store: SessionStore, sequence: int, expected: int
) -> None:
    _new_session(store)
    _record(store, "s1", 1)
    _record(store, "s1", 2)
    before = store.get("s1")
    with pytest.raises(SequenceConflict) as info:
        _record(store, "s1", sequence, tag="retry")
    assert (info.value.expected, info.value.got) == (expected, sequence)
    assert store.get("s1") == before
    assert len(store.history("s1")) == 2


def test_first_measurement_must_be_sequence_one(store: SessionStore) -> None:
    _new_session(store)
    with pytest.raises(SequenceConflict) as info:
        _record(store, "s1", 2)
    assert (info.value.expected, info.value.got) == (1, 2)


def test_unknown_session_raises_not_found(store: SessionStore) -> None:
    with pytest.raises(SessionNotFound):
        _record(store, "ghost", 1)
    with pytest.raises(SessionNotFound):
        store.cancel("ghost", at=T0)


@pytest.mark.parametrize("final", ["succeeded", "aborted"])
def test_finished_session_takes_no_measurement(store: SessionStore, final: str) -> None:
    _new_session(store)
    _record(store, "s1", 1, status=final)
    with pytest.raises(SessionClosed) as info:
        _record(store, "s1", 2)
    assert info.value.status == final
    # cancelling a finished session keeps its outcome
    assert store.cancel("s1", at=T0 + 100).status == final


def test_cancel_is_idempotent_and_closes(store: SessionStore) -> None:
    _new_session(store)
    _record(store, "s1", 1)
    first = store.cancel("s1", at=T0 + 10)
    assert (first.status, first.updated_at, first.next_sequence) == ("cancelled", T0 + 10, 2)
    assert store.get("s1") == first
    assert store.cancel("s1", at=T0 + 20) == first
    with pytest.raises(SessionClosed):
        _record(store, "s1", 2)


def test_list_sessions_newest_first(store: SessionStore) -> None:
    for i in range(5):
        _new_session(store, f"s{i}", at=T0 + i)
    assert [s.session_id for s in store.list_sessions()] == ["s4", "s3", "s2", "s1", "s0"]
    assert [s.session_id for s in store.list_sessions(limit=2)] == ["s4", "s3"]
    assert store.count() == 5
    with pytest.raises(ValueError, match="limit"):
        store.list_sessions(limit=-1)


def test_error_hierarchy() -> None:
    for error in (
        SessionExists,
        SessionNotFound,
        SessionClosed,
        SequenceConflict,
        SchemaTooNew,
        StoreUnavailable,
    ):
        assert issubclass(error, StoreError)
        assert error.__doc__


def test_closed_store_is_unavailable(ledger: Ledger) -> None:
    store = ledger.open()
    assert store.ping()
    store.close()
    store.close()
    assert not store.ping()
    with pytest.raises(StoreUnavailable):
        store.get("s1")


def test_memory_store_works_across_threads() -> None:
    with SQLiteSessionStore(":memory:") as store:
        _new_session(store)
        worker = threading.Thread(target=_record, args=(store, "s1", 1))
        worker.start()
        worker.join()
        assert [m.sequence for m in store.history("s1")] == [1]


# --- schema and durability settings -----------------------------------------------------------


def test_pragmas_on_a_file_store(tmp_path: Path) -> None:
    store = SQLiteSessionStore(tmp_path / "ledger.sqlite3")
    conn = store._connection()  # the store's own connection: synchronous is per connection
    assert conn.execute("PRAGMA journal_mode").fetchone() == ("wal",)
    assert conn.execute("PRAGMA synchronous").fetchone() == (2,)  # FULL
    assert conn.execute("PRAGMA foreign_keys").fetchone() == (1,)
    assert conn.execute("PRAGMA busy_timeout").fetchone() == (5000,)
    assert conn.execute("PRAGMA user_version").fetchone() == (SCHEMA_VERSION,)
    store.close()


def test_schema_columns(tmp_path: Path) -> None:
    store = SQLiteSessionStore(tmp_path / "ledger.sqlite3")
    conn = store._connection()

    def columns(table: str) -> list[tuple[str, str]]:
        return [(r[1], r[2]) for r in conn.execute(f"PRAGMA table_info({table})")]

    assert columns("sessions") == [
        ("session_id", "TEXT"),
        ("created_at", "REAL"),
        ("config_json", "TEXT"),
        ("plan_json", "TEXT"),
        ("state_json", "TEXT"),
        ("status", "TEXT"),
        ("next_sequence", "INTEGER"),
        ("updated_at", "REAL"),
    ]
    assert columns("measurements") == [
        ("session_id", "TEXT"),
        ("sequence", "INTEGER"),
        ("request_json", "TEXT"),
        ("response_json", "TEXT"),
        ("created_at", "REAL"),
        ("kind", "TEXT"),
    ]
    store.close()


def test_entries_record_their_kind(store: SessionStore) -> None:
    _new_session(store)
    _record(store, "s1", 1)
    store.record_measurement(
        "s1",
        2,
        '{"sequence": 2}',
        '{"sequence": 2}',
        '{"state": 2}',
        None,
        "executing",
        T0,
        "relocalise",
    )
    assert [m.kind for m in store.history("s1")] == ["measurement", "relocalise"]
    assert store.get_measurement("s1", 2) is not None
    assert store.get_measurement("s1", 2).kind == "relocalise"
    with pytest.raises(ValueError, match="kind"):
        store.record_measurement("s1", 3, "{}", "{}", "{}", None, "executing", T0, "teleport")
    assert _session(store, "s1").next_sequence == 3


def test_a_version_1_ledger_is_migrated_and_keeps_its_entries(tmp_path: Path) -> None:
    path = tmp_path / "ledger.sqlite3"
    raw = sqlite3.connect(path)
    for statement in MIGRATIONS[0]:
        raw.execute(statement)
    raw.execute("PRAGMA user_version = 1")
    raw.execute("INSERT INTO sessions VALUES ('s1', 1.0, '{}', '{}', '{}', 'executing', 2, 1.0)")
    raw.execute("INSERT INTO measurements VALUES ('s1', 1, '{\"a\": 1}', '{}', 1.0)")
    raw.commit()
    raw.close()
    with SQLiteSessionStore(path) as store:
        (entry,) = store.history("s1")
        assert (entry.sequence, entry.request_json, entry.kind) == (1, '{"a": 1}', "measurement")
        conn = store._connection()
        assert conn.execute("PRAGMA user_version").fetchone() == (SCHEMA_VERSION,)


def test_newer_schema_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "ledger.sqlite3"
    SQLiteSessionStore(path).close()
    raw = sqlite3.connect(path)
    raw.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    raw.close()
    with pytest.raises(SchemaTooNew) as info:
        SQLiteSessionStore(path)
    assert (info.value.found, info.value.supported) == (SCHEMA_VERSION + 1, SCHEMA_VERSION)


def test_everything_persists_across_reopening(ledger: Ledger) -> None:
    first = ledger.open()
    _new_session(first)
    for seq in range(1, 6):
        _record(first, "s1", seq, plan_json='{"plan": 3}' if seq == 3 else None)
    session, history = first.get("s1"), first.history("s1")
    first.close()
    second = ledger.open()
    assert second.get("s1") == session
    assert second.history("s1") == history
    assert second.get_measurement("s1", 3) == history[2]
    _record(second, "s1", 6)  # the session continues where it was
    assert _session(second, "s1").next_sequence == 7


def test_a_failed_transaction_leaves_nothing(
    ledger: Ledger, monkeypatch: pytest.MonkeyPatch
) -> None:
    store = ledger.open()
    _new_session(store)
    _record(store, "s1", 1)
    before = store.get("s1")
    real_advance = type(store)._advance_session  # type: ignore[attr-defined]

    def advance_then_fail(
        conn: object, sid: str, state: str, plan: str | None, status: str, at: float
    ) -> None:
        real_advance(conn, sid, state, plan, status, at)
        raise RuntimeError("crash after both writes, before COMMIT")

    monkeypatch.setattr(store, "_advance_session", advance_then_fail)
    with pytest.raises(RuntimeError, match="before COMMIT"):
        _record(store, "s1", 2)
    assert store.get_measurement("s1", 2) is None
    assert store.get("s1") == before
    other = ledger.open()  # nor to another connection
    assert other.get("s1") == before
    assert len(other.history("s1")) == 1
    monkeypatch.undo()
    _record(store, "s1", 2)  # the lock and the write lock (or the row lock) were released
    assert [m.sequence for m in store.history("s1")] == [1, 2]


# --- threads ----------------------------------------------------------------------------------


def _run_threads(n: int, target: Callable[[int], None]) -> list[BaseException | None]:
    errors: list[BaseException | None] = [None] * n

    def run(i: int) -> None:
        try:
            target(i)
        except BaseException as exc:
            errors[i] = exc

    threads = [threading.Thread(target=run, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    assert not any(t.is_alive() for t in threads)
    return errors


def test_parallel_sessions_do_not_mix(store: SessionStore) -> None:
    n_threads, n_steps = 8, 50
    for i in range(n_threads):
        _new_session(store, f"s{i}")
    barrier = threading.Barrier(n_threads)

    def append(i: int) -> None:
        barrier.wait()
        for seq in range(1, n_steps + 1):
            _record(store, f"s{i}", seq, tag=f"thread-{i}")

    assert _run_threads(n_threads, append) == [None] * n_threads
    for i in range(n_threads):
        history = store.history(f"s{i}")
        assert [m.sequence for m in history] == list(range(1, n_steps + 1))
        assert all(f'"thread-{i}"' in m.request_json for m in history)
        assert _session(store, f"s{i}").next_sequence == n_steps + 1


@pytest.mark.parametrize("connections", [1, 2], ids=["one-store", "two-stores-one-file"])
def test_racing_on_the_same_sequence_one_wins(ledger: Ledger, connections: int) -> None:
    stores = [ledger.open() for _ in range(connections)]
    _new_session(stores[0])
    _record(stores[0], "s1", 1)
    n_threads = 8
    barrier = threading.Barrier(n_threads)

    def race(i: int) -> None:
        barrier.wait()
        _record(stores[i % connections], "s1", 2, tag=f"thread-{i}")

    errors = _run_threads(n_threads, race)
    winners = [i for i, e in enumerate(errors) if e is None]
    assert len(winners) == 1
    conflicts = [e for e in errors if isinstance(e, SequenceConflict)]
    assert len(conflicts) == n_threads - 1, errors
    assert all((e.expected, e.got) == (3, 2) for e in conflicts)
    stored = stores[0].get_measurement("s1", 2)
    assert stored is not None
    assert f'"thread-{winners[0]}"' in stored.request_json
    assert len(stores[0].history("s1")) == 2


# --- crash durability -------------------------------------------------------------------------

# Records measurements one after another and prints each sequence once its call has returned,
# flushed before the next call; then ends the way argv[2] says, without closing the store.
CHILD = textwrap.dedent(
    """
    import os, signal, sys, time
    from pathlib import Path
    from api.settings import Settings
    from api.store_factory import open_store

    target, ending, last = sys.argv[1], sys.argv[2], int(sys.argv[3])
    if target.startswith("postgresql://"):
        store = open_store(Settings(database_url=target))
    else:
        store = open_store(Settings(database_path=Path(target), database_url=None))
    store.create("s1", "{}", '{"plan": 0}', '{"state": 0}', "executing", 0.0)
    print("ready", flush=True)
    for seq in range(1, last + 1):
        store.record_measurement(
            "s1", seq, '{"seq": %d}' % seq, '{"resp": %d}' % seq, '{"state": %d}' % seq,
            None, "executing", float(seq),
        )
        if seq == last and ending == "exit":
            os._exit(0)
        if seq == last and ending == "sigkill-self":
            os.kill(os.getpid(), signal.SIGKILL)
        print(seq, flush=True)
    time.sleep(60)  # the parent kills us before this
    """
)


def _start_child(ledger: Ledger, ending: str, last: int) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": checkout_pythonpath()}
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, ledger.target, ending, str(last)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
        env=env,
    )


def _check_ledger(ledger: Ledger, printed: list[int]) -> None:
    """Every printed sequence is stored; the ledger is gap-free and the session continues."""
    store = ledger.open()
    stored = [m.sequence for m in store.history("s1")]
    assert set(printed) <= set(stored)
    assert stored == list(range(1, len(stored) + 1))
    # at most the one call that committed but had not printed yet
    assert len(stored) - len(printed) in (0, 1)
    session = store.get("s1")
    assert session is not None
    assert session.next_sequence == len(stored) + 1
    assert session.state_json == f'{{"state": {len(stored)}}}'
    _record(store, "s1", session.next_sequence)


# on PostgreSQL an exit and a SIGKILL end the same way for the server (the connection closes)
@pytest.mark.parametrize(
    ("ledger", "ending"),
    [("sqlite", "exit"), ("sqlite", "sigkill-self"), ("postgresql", "sigkill-self")],
    indirect=["ledger"],
)
def test_child_dying_right_after_a_commit_loses_nothing(ledger: Ledger, ending: str) -> None:
    last = 12
    with _start_child(ledger, ending, last) as child:
        out, err = child.communicate(timeout=30)
    assert child.returncode == (0 if ending == "exit" else -signal.SIGKILL), err
    lines = out.split()
    assert lines[0] == "ready"
    printed = [int(x) for x in lines[1:]]
    assert printed == list(range(1, last))  # the last call returned, then the process died
    assert [m.sequence for m in ledger.open().history("s1")] == list(range(1, last + 1))
    _check_ledger(ledger, [*printed, last])


# three kill points on SQLite, where the client process writes the file itself; one on
# PostgreSQL, where the kill only cuts the connection (the server rolls back what it had)
@pytest.mark.parametrize(
    ("ledger", "seed"),
    [("sqlite", 1), ("sqlite", 2), ("sqlite", 3), ("postgresql", 1)],
    indirect=["ledger"],
)
def test_sigkill_at_a_random_point_loses_no_returned_measurement(ledger: Ledger, seed: int) -> None:
    rng = random.Random(seed)
    with _start_child(ledger, "killed-by-parent", 100_000) as child:  # closes the pipes
        try:
            assert child.stdout is not None
            assert child.stdout.readline().strip() == "ready"
            printed = []
            for _ in range(rng.randint(1, 40)):
                printed.append(int(child.stdout.readline()))
            time.sleep(rng.uniform(0.0, 0.005))  # land anywhere in the loop, mid-transaction too
            child.send_signal(signal.SIGKILL)
            # read through the text buffer readline() filled (communicate() would bypass it)
            out = child.stdout.read()
            child.wait(timeout=30)
        finally:
            if child.poll() is None:
                child.kill()
    assert child.returncode == -signal.SIGKILL
    printed += [int(x) for x in out.split()]
    assert printed == list(range(1, len(printed) + 1))
    _check_ledger(ledger, printed)
