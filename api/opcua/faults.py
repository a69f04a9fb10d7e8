"""Errors of the session service as OPC UA status codes and ``LastFault`` texts.

OPC UA answers a write or a call with a status code only; the text goes to the machine's
``LastFault`` variable as ``<problem kind>: <detail>``, with the problem kinds of the HTTP API
(docs/api.md, errors) so that both faces name a failure alike::

    ValidationError (a pose or sequence out of range)   BadOutOfRange        invalid-input
    planner InvalidParameter, InvalidGeometry           BadInvalidArgument   invalid-input
    PlanInfeasible, SolverFailed, FilterDiverged        BadInvalidState      (the planner's kind)
    SequenceConflict                                    BadSequenceNumberInvalid  sequence-conflict
    SessionClosed                                       BadInvalidState      session-closed
    SessionNotFound, no session on the machine          BadInvalidState      session-not-found
    WorkerOverloaded, WorkerTimeout, WorkerCrashed      BadResourceUnavailable (retry later)
    StoreError                                          BadResourceUnavailable store-unavailable
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from asyncua.ua.status_codes import StatusCodes
from asyncua.ua.uatypes import StatusCode
from pydantic import ValidationError

from api.opcua.nodes import status
from api.problems import field_errors, planner_problem
from api.store import SequenceConflict, SessionClosed, SessionNotFound, StoreError
from api.workers import WorkerCrashed, WorkerOverloaded, WorkerTimeout
from planner.model.errors import InvalidGeometry, InvalidParameter, PlannerError

log = logging.getLogger("api.opcua")

S = StatusCodes

WIRE_NAMES = {
    "pose.x_m": "X_m",
    "pose.y_m": "Y_m",
    "pose.heading_deg": "Heading_deg",
    "sequence": "Sequence",
    "plan_request.start.x_m": "X_m",
    "plan_request.start.y_m": "Y_m",
    "plan_request.start.heading_deg": "Heading_deg",
}
"""The OPC UA names of the measurement's wire fields."""


@dataclass(frozen=True)
class Refusal(Exception):
    """A write or call the service refused: its status code and the ``LastFault`` text."""

    status: int
    """A ``ua.StatusCodes`` value."""
    fault: str

    def status_code(self) -> StatusCode:
        return status(self.status)


PLAIN: tuple[tuple[str, int, type[Exception]], ...] = (
    ("session-closed", S.BadInvalidState, SessionClosed),
    ("session-not-found", S.BadInvalidState, SessionNotFound),
    ("overloaded", S.BadResourceUnavailable, WorkerOverloaded),
    ("solver-timeout", S.BadResourceUnavailable, WorkerTimeout),
    ("worker-crashed", S.BadResourceUnavailable, WorkerCrashed),
)
"""Errors whose message is the ``LastFault`` detail: (problem kind, status code, error)."""


def _field(name: str) -> str:
    return WIRE_NAMES.get(name, name)


def refusal(exc: Exception) -> Refusal:
    """The refusal of an error the session service raised (see the module docstring)."""
    if isinstance(exc, Refusal):
        return exc
    if isinstance(exc, ValidationError):
        errors = field_errors(exc.errors())
        detail = "; ".join(f"{_field(e.field)}: {e.message}" for e in errors)
        return Refusal(S.BadOutOfRange, f"invalid-input: {detail}")
    if isinstance(exc, PlannerError):
        body = planner_problem(None, exc)
        kind = body.type.rsplit("/", 1)[-1]
        bad_input = isinstance(exc, InvalidParameter | InvalidGeometry)
        status = S.BadInvalidArgument if bad_input else S.BadInvalidState
        return Refusal(status, f"{kind}: {body.detail}")
    if isinstance(exc, SequenceConflict):
        detail = f"expected sequence {exc.expected}, got {exc.got}"
        return Refusal(S.BadSequenceNumberInvalid, f"sequence-conflict: {detail}")
    for kind, status, error in PLAIN:
        if isinstance(exc, error):
            return Refusal(status, f"{kind}: {exc}")
    if isinstance(exc, StoreError):
        log.error("store error: %s", exc, extra={"error": type(exc).__name__})
        return Refusal(S.BadResourceUnavailable, "store-unavailable: the session store failed")
    log.exception("unexpected error in the OPC UA face", exc_info=exc)
    return Refusal(S.BadInternalError, "internal-error: an unexpected error (logged)")
