"""The durable session ledger: tracking sessions and every accepted measurement with its response.

The service keeps a session's whole life here so that ``kill -9`` of the server at any moment loses
no accepted measurement and a restarted server continues the session exactly where it was, filter
state included. Records are opaque JSON text written by the caller (tracker state, plan, request,
response); the store does no numerics and knows nothing of pydantic or the planner.

This module is the interface: :class:`SessionStore`, the small protocol the service uses, its
records and its errors. ``api.sqlite_store.SQLiteSessionStore`` is the default implementation;
``api.pg_store.PostgresSessionStore`` implements the same protocol on PostgreSQL for several
service processes on one database (``SELECT ... FOR UPDATE`` in place of ``BEGIN IMMEDIATE``);
``api.store_factory.open_store`` picks one from the settings.

Durability contract: :meth:`SessionStore.record_measurement` returns only after its transaction is
committed, so the service may answer the measurement as soon as the call returns.

The hierarchy::

    StoreError
    ├── SessionExists      create() with an id that is already taken
    ├── SessionNotFound    no session with this id
    ├── SessionClosed      the session has finished or was cancelled; it takes no measurements
    ├── SequenceConflict   the measurement's sequence is not the session's next one
    ├── SchemaTooNew       the database was written by a newer version of this module
    └── StoreUnavailable   the database cannot be read or written (locked, disk error, closed,
                           unreachable)

``api/`` turns these into HTTP problem details (404, 409, 503).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

# Session statuses after which no measurement is accepted ("succeeded" and "aborted" are the
# tracker's own terminal statuses, "cancelled" is set by DELETE). "holding" is open: it takes
# measurements (answered with zero wheel speeds) and a relocalisation.
CLOSED_STATUSES = frozenset({"succeeded", "aborted", "cancelled"})
CANCELLED = "cancelled"
FIRST_SEQUENCE = 1  # the first measurement of a session is the pose the machine starts from


# --- errors -----------------------------------------------------------------------------------


class StoreError(Exception):
    """Root of every error the session store raises."""


class SessionExists(StoreError):
    """A session with this id already exists."""

    def __init__(self, session_id: str) -> None:
        super().__init__(f"session {session_id!r} already exists")
        self.session_id = session_id


class SessionNotFound(StoreError):
    """No session with this id."""

    def __init__(self, session_id: str) -> None:
        super().__init__(f"no session {session_id!r}")
        self.session_id = session_id


class SessionClosed(StoreError):
    """The session has finished or was cancelled and takes no more measurements."""

    def __init__(self, session_id: str, status: str) -> None:
        super().__init__(f"session {session_id!r} is {status}")
        self.session_id = session_id
        self.status = status


class SequenceConflict(StoreError):
    """The measurement's sequence is not the session's next sequence."""

    def __init__(self, session_id: str, expected: int, got: int) -> None:
        super().__init__(f"session {session_id!r} expects sequence {expected}, got {got}")
        self.session_id = session_id
        self.expected = expected
        self.got = got


class SchemaTooNew(StoreError):
    """The database schema is newer than this code knows how to read."""

    def __init__(self, found: int, supported: int) -> None:
        super().__init__(f"database schema version {found} is newer than supported {supported}")
        self.found = found
        self.supported = supported


class StoreUnavailable(StoreError):
    """The database cannot be read or written (locked past the timeout, disk error, closed)."""


# --- records ----------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SessionRecord:
    """One tracking session as stored; times are seconds since the epoch."""

    session_id: str
    created_at: float  # [s]
    config_json: str
    plan_json: str
    state_json: str
    status: str
    next_sequence: int
    updated_at: float  # [s]


MEASUREMENT = "measurement"
RELOCALISE = "relocalise"
ENTRY_KINDS = frozenset({MEASUREMENT, RELOCALISE})
"""Kinds of ledger entry; both share the session's sequence counter."""


@dataclass(frozen=True, slots=True)
class MeasurementRecord:
    """One accepted ledger entry (a measurement or a relocalisation) with its response."""

    session_id: str
    sequence: int
    request_json: str
    response_json: str
    created_at: float  # [s]
    kind: str = MEASUREMENT
    """"measurement" or "relocalise" (entries written before the kind existed: "measurement")."""


# --- the rule every store applies --------------------------------------------------------------


def check_kind(kind: str) -> None:
    """Raise ValueError unless ``kind`` is a ledger entry's kind (before any write)."""
    if kind not in ENTRY_KINDS:
        raise ValueError(f"kind: must be one of {sorted(ENTRY_KINDS)}, got {kind!r}")


def check_appendable(session: SessionRecord | None, session_id: str, sequence: int) -> None:
    """Raise what ``record_measurement`` raises when ``sequence`` cannot be appended to the
    session as read in the writing transaction: SessionNotFound, SessionClosed or
    SequenceConflict."""
    if session is None:
        raise SessionNotFound(session_id)
    if session.status in CLOSED_STATUSES:
        raise SessionClosed(session_id, session.status)
    if sequence != session.next_sequence:
        raise SequenceConflict(session_id, session.next_sequence, sequence)


# --- the interface ----------------------------------------------------------------------------


@runtime_checkable
class SessionStore(Protocol):
    """What the service needs from a session ledger; every method is safe to call from threads."""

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
        ...

    def get(self, session_id: str) -> SessionRecord | None:
        """Return the session, or None if there is none with this id."""
        ...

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
        """Append a measurement and advance the session atomically; durable once it returns.

        Raises SessionNotFound, SessionClosed or SequenceConflict (nothing is written then).
        ``plan_json`` None keeps the stored plan; ``kind`` is "measurement" or "relocalise".
        """
        ...

    def get_measurement(self, session_id: str, sequence: int) -> MeasurementRecord | None:
        """Return one stored measurement (to answer an idempotent retry), or None."""
        ...

    def history(self, session_id: str) -> list[MeasurementRecord]:
        """Return the session's measurements in sequence order (empty if none or no session)."""
        ...

    def cancel(self, session_id: str, at: float) -> SessionRecord:
        """Mark an open session cancelled and return it; a closed one is returned unchanged."""
        ...

    def list_sessions(self, limit: int = 100) -> list[SessionRecord]:
        """Return up to ``limit`` sessions, the most recently created first."""
        ...

    def count(self) -> int:
        """Return the number of stored sessions."""
        ...

    def ping(self) -> bool:
        """Return True if the database answers a query (for /readyz)."""
        ...

    def close(self) -> None:
        """Release the database; later calls raise StoreUnavailable (ping returns False)."""
        ...
