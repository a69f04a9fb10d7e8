"""Tracking sessions: the tracker's state as JSON, the worker jobs, and the session service.

What is stored per session (``api/store.py`` keeps it as opaque JSON text):

- ``config_json``: the ``POST /v1/sessions`` body as validated (defaults filled in), from which
  every measurement rebuilds the same ``TrackerConfig``;
- ``plan_json``: the wire form (``PlanOut``) of the plan being tracked, replaced on a replan;
- ``state_json``: the whole ``TrackerState`` (plan controls, filter mean and covariance,
  reference index, counters). JSON floats round-trip exactly (``repr``), so a restarted server
  continues a session bit for bit;
- per measurement or relocalisation (one sequence counter for both; the entry's ``kind`` says
  which): the request as validated and the answer as it was sent, the serialised
  ``MeasurementOut``: an idempotent retry gets those bytes back (``StoredAnswer``).

A measurement is answered only after ``record_measurement`` has committed it. The service
answers with the wire models (``SessionCreatedOut``, ``SessionOut``, ``MeasurementOut``), which
the routes return for FastAPI to check against their response models and serialise; pydantic
writes a model the same way every time, so the stored JSON of a ``MeasurementOut`` is byte for
byte the first answer.
Concurrent measurements of one session are serialised by a per-session lock in this process;
between processes sharing the database, the store's sequence check decides.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import time
import uuid
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from functools import lru_cache
from typing import Any, TypeVar

from api.schemas import (
    MeasurementModel,
    MeasurementOut,
    PlanOut,
    RelocaliseModel,
    SessionCreatedOut,
    SessionCreateModel,
    SessionOut,
    measurement_out,
    plan_out,
    plan_request_to_planner,
    prefixed_errors,
    session_to_planner,
)
from api.store import (
    CLOSED_STATUSES,
    MEASUREMENT,
    RELOCALISE,
    MeasurementRecord,
    SequenceConflict,
    SessionClosed,
    SessionNotFound,
    SessionRecord,
    SessionStore,
)
from api.workers import WorkerPool
from planner.control.config import TrackerConfig
from planner.control.state import TrackerOutput, TrackerState
from planner.control.tracking import relocalise, start, step
from planner.model.plan import Plan
from planner.planning.search import solver_set

T = TypeVar("T")

# --- TrackerState <-> JSON ---------------------------------------------------------------------


def _plain(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def _tuples(value: Any) -> Any:
    if isinstance(value, list):
        return tuple(_tuples(v) for v in value)
    return value


def state_to_json(state: TrackerState) -> str:
    """The tracker state as JSON (tuples become arrays; non-finite numbers are an error)."""
    data = {f.name: _plain(getattr(state, f.name)) for f in dataclasses.fields(state)}
    return json.dumps(data, allow_nan=False, separators=(",", ":"))


def state_from_json(text: str) -> TrackerState:
    """The tracker state stored by ``state_to_json`` (arrays become tuples again)."""
    data = json.loads(text)
    return TrackerState(**{k: _tuples(v) for k, v in data.items()})


@lru_cache(maxsize=256)
def tracker_config_from_json(config_json: str) -> TrackerConfig:
    """The tracker configuration of a stored session body (cached per worker)."""
    return session_to_planner(SessionCreateModel.model_validate_json(config_json))


def plan_id(session_id: str, replans: int) -> str:
    """Id of a session's plan: the initial one is ``...-plan-0``, replan k is ``...-plan-k``."""
    return f"{session_id}-plan-{replans}"


def _plan_json(plan: Plan, pid: str) -> str:
    return plan_out(plan, pid).model_dump_json()


# --- worker jobs (module level, plain data in and out) -----------------------------------------


def start_job(config_json: str, session_id: str) -> tuple[str, str]:
    """Plan a new session: ``(state_json, plan_json)``."""
    state, plan = start(tracker_config_from_json(config_json))
    return state_to_json(state), _plan_json(plan, plan_id(session_id, 0))


def _answer(
    config: TrackerConfig, state: TrackerState, out: TrackerOutput, session_id: str
) -> tuple[str, str, str | None, str]:
    new_plan = None if out.plan is None else plan_out(out.plan, plan_id(session_id, state.replans))
    response = measurement_out(out, config.request.limits.step_duration_s, new_plan)
    plan_json = None if new_plan is None else new_plan.model_dump_json()
    return state_to_json(state), response.model_dump_json(), plan_json, state.status


def measurement_job(
    config_json: str, state_json: str, pose: tuple[float, float, float], session_id: str
) -> tuple[str, str, str | None, str]:
    """One tracking step: ``(state_json, response_json, new plan_json or None, status)``.

    ``pose`` is (x [m], y [m], heading [rad]) in the mine frame.
    """
    config = tracker_config_from_json(config_json)
    state, out = step(config, state_from_json(state_json), pose)
    return _answer(config, state, out, session_id)


def relocalise_job(
    config_json: str, state_json: str, pose: tuple[float, float, float], session_id: str
) -> tuple[str, str, str | None, str]:
    """Re-initialise the filter at ``pose`` and replan from it: as ``measurement_job``."""
    config = tracker_config_from_json(config_json)
    state, out = relocalise(config, state_from_json(state_json), pose)
    return _answer(config, state, out, session_id)


# --- the service (event-loop side) -------------------------------------------------------------


def _time(at: float) -> datetime:
    return datetime.fromtimestamp(at, UTC)


def _session_out(record: SessionRecord, history: list[MeasurementRecord]) -> SessionOut:
    """The SessionOut of a stored session: its stored JSON texts validated into the models."""
    return SessionOut.model_validate(
        {
            "session_id": record.session_id,
            "status": record.status,
            "next_sequence": record.next_sequence,
            "created_at": _time(record.created_at),
            "updated_at": _time(record.updated_at),
            "plan": PlanOut.model_validate_json(record.plan_json),
            "history": [
                {
                    "sequence": m.sequence,
                    "kind": m.kind,
                    "request": MeasurementModel.model_validate_json(m.request_json),
                    "response": MeasurementOut.model_validate_json(m.response_json),
                    "recorded_at": _time(m.created_at),
                }
                for m in history
            ],
        }
    )


@dataclass(frozen=True)
class StoredAnswer:
    """The answer to an entry already recorded, as it was sent the first time (an identical
    retry gets exactly these bytes back)."""

    json: str
    """The stored ``MeasurementOut`` JSON."""


class SessionService:
    """Tracking sessions over a store and a worker pool."""

    def __init__(
        self, store: SessionStore, pool: WorkerPool, solve_timeout_s: float, tracking: WorkerPool
    ) -> None:
        self.store = store
        self.pool = pool
        self.tracking = tracking
        self.timeout_s = solve_timeout_s
        self._locks: weakref.WeakValueDictionary[str, asyncio.Lock] = weakref.WeakValueDictionary()

    async def track(self, kind: str, config_json: str, fn: Callable[..., T], *args: Any) -> T:
        """Run a tracking job (a measurement, a relocalisation) of the session with
        ``config_json`` in the tracking lane (its replans' solvers built outside the deadline)."""
        solvers = solver_set(tracker_config_from_json(config_json).request)
        return await self.tracking.run(
            kind, self.timeout_s, fn, config_json, *args, solvers=solvers
        )

    def _lock(self, session_id: str) -> asyncio.Lock:
        lock = self._locks.get(session_id)
        if lock is None:
            lock = asyncio.Lock()
            self._locks[session_id] = lock
        return lock

    async def create(self, body: SessionCreateModel) -> SessionCreatedOut:
        """Plan and store a new session."""
        with prefixed_errors("plan_request."):
            plan_request_to_planner(body.plan_request)
        session_to_planner(body)  # the tracker's own parameters (their fields are top level)
        config_json = body.model_dump_json()
        session_id = "ses-" + uuid.uuid4().hex
        with prefixed_errors("plan_request."):
            state_json, plan_json = await self.pool.run(
                "session start",
                self.timeout_s,
                start_job,
                config_json,
                session_id,
                solvers=solver_set(tracker_config_from_json(config_json).request),
            )
        plan = PlanOut.model_validate_json(plan_json)
        status = state_from_json(state_json).status
        await asyncio.to_thread(
            self.store.create, session_id, config_json, plan_json, state_json, status, time.time()
        )
        return SessionCreatedOut.model_validate(
            {"session_id": session_id, "status": status, "next_sequence": 1, "plan": plan}
        )

    async def _record(self, session_id: str) -> SessionRecord:
        record = await asyncio.to_thread(self.store.get, session_id)
        if record is None:
            raise SessionNotFound(session_id)
        return record

    async def get(self, session_id: str) -> SessionOut:
        """The session with its whole history."""
        record = await self._record(session_id)
        history = await asyncio.to_thread(self.store.history, session_id)
        return _session_out(record, history)

    async def cancel(self, session_id: str) -> SessionOut:
        """Cancel (status "cancelled"; a finished session keeps its status)."""
        async with self._lock(session_id):
            record = await asyncio.to_thread(self.store.cancel, session_id, time.time())
        history = await asyncio.to_thread(self.store.history, session_id)
        return _session_out(record, history)

    async def measure(
        self, session_id: str, body: MeasurementModel
    ) -> MeasurementOut | StoredAnswer:
        """Accept one measurement and answer it, or answer a retry as it was answered."""
        return await self._entry(session_id, body, MEASUREMENT, measurement_job)

    async def relocalise(
        self, session_id: str, body: RelocaliseModel
    ) -> MeasurementOut | StoredAnswer:
        """Re-initialise the session's filter at a known pose and replan from it (or answer a
        retry as it was answered)."""
        return await self._entry(session_id, body, RELOCALISE, relocalise_job)

    async def _entry(
        self,
        session_id: str,
        body: MeasurementModel | RelocaliseModel,
        kind: str,
        job: Callable[..., tuple[str, str, str | None, str]],
    ) -> MeasurementOut | StoredAnswer:
        request_json = body.model_dump_json()
        async with self._lock(session_id):
            record = await self._record(session_id)
            if body.sequence != record.next_sequence:
                return await self._replay(record, body.sequence, request_json, kind)
            if record.status in CLOSED_STATUSES:
                raise SessionClosed(session_id, record.status)
            p = body.pose
            pose = (p.x_m, p.y_m, p.heading_rad)
            state_json, response_json, plan_json, status = await self.track(
                kind, record.config_json, job, record.state_json, pose, session_id
            )
            answer = MeasurementOut.model_validate_json(response_json)
            try:
                await asyncio.to_thread(
                    self.store.record_measurement,
                    session_id,
                    body.sequence,
                    request_json,
                    answer.model_dump_json(),  # the bytes the route is about to send
                    state_json,
                    plan_json,
                    status,
                    time.time(),
                    kind,
                )
            except SequenceConflict:
                # another server process took this sequence first: answer as a retry would be
                record = await self._record(session_id)
                return await self._replay(record, body.sequence, request_json, kind)
            return answer

    async def _replay(
        self, record: SessionRecord, sequence: int, request_json: str, kind: str
    ) -> StoredAnswer:
        """The stored answer of an identical retry (same kind, same body); otherwise a 409
        naming the next sequence."""
        if sequence < record.next_sequence:
            stored = await asyncio.to_thread(
                self.store.get_measurement, record.session_id, sequence
            )
            if stored is not None and stored.kind == kind and stored.request_json == request_json:
                return StoredAnswer(stored.response_json)
        raise SequenceConflict(record.session_id, record.next_sequence, sequence)
