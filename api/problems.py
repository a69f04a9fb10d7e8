"""RFC 9457 problem details: the one place errors become HTTP answers.

Every error answer is ``application/problem+json`` with a distinct ``type`` URI per case (the table
``PROBLEMS``), a ``title``, the ``status``, a ``detail`` for a human, the ``instance`` (the request
path) and the ``request_id``; invalid input adds ``errors: [{"field", "message", "type"}]`` with
dotted field paths (``limits.max_step_m``, ``variants.1.limits.max_steps``), an infeasible plan
adds ``blocking`` (the planner's relaxations), a sequence conflict ``expected`` and ``got``.

The mapping::

    RequestValidationError, malformed or non-UTF-8 JSON      422 invalid-input (+ did-you-mean)
    a body without a JSON Content-Type                       422 invalid-input ("send JSON ...")
    InvalidParameter, InvalidGeometry (planner)              422 invalid-input (the field)
    PlanInfeasible                                           422 plan-infeasible (+ blocking)
    SolverFailed (numerics; deterministic, no retry)         422 solver-failed
    SolverFailed (the machine's: memory, an exception)       503 solver-failed-retryable + R-A
    FilterDiverged                                           422 filter-diverged
    SessionNotFound                                          404 session-not-found
    SequenceConflict                                         409 sequence-conflict
    SessionClosed                                            409 session-closed
    StoreUnavailable (and other store errors)                503 store-unavailable
    WorkerOverloaded                                         503 overloaded + Retry-After
    WorkerTimeout                                            503 solver-timeout + Retry-After
    WorkerCrashed                                            503 worker-crashed + Retry-After
    unknown route / method                                   404 not-found / 405 method-not-allowed
    body over the limit, missing or wrong API key            413 payload-too-large, 401 unauthorized
    anything else (a bug of ours, logged)                    500 internal-error
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Iterator
from contextvars import ContextVar
from dataclasses import dataclass
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.responses import JSONResponse, Response
from starlette.routing import Match, Route

from api.problem_hints import body_model, not_json
from api.problem_hints import field_errors as field_errors  # where the callers import it from
from api.schemas import FieldErrorOut, ProblemOut, RelaxationOut, wire_field
from api.store import (
    SequenceConflict,
    SessionClosed,
    SessionNotFound,
    StoreError,
)
from api.workers import WorkerCrashed, WorkerError, WorkerOverloaded, WorkerTimeout
from planner.model.errors import (
    FilterDiverged,
    InvalidGeometry,
    InvalidParameter,
    PlanInfeasible,
    PlannerError,
    Relaxation,
    SolverFailed,
)

PROBLEM_BASE = "https://roadheader.dev/problems/"
MEDIA_TYPE = "application/problem+json"

PROBLEMS: dict[str, tuple[int, str]] = {
    "invalid-input": (422, "Invalid input"),
    "plan-infeasible": (422, "No plan meets the requirements"),
    "solver-failed": (422, "The solver did not find a plan"),
    "solver-failed-retryable": (503, "The solver failed for a reason of the machine; retry"),
    "filter-diverged": (422, "The state estimator diverged"),
    "session-not-found": (404, "No such session"),
    "sequence-conflict": (409, "Sequence conflict"),
    "session-closed": (409, "The session is closed"),
    "not-found": (404, "Not found"),
    "method-not-allowed": (405, "Method not allowed"),
    "payload-too-large": (413, "Request body too large"),
    "unauthorized": (401, "Missing or wrong API key"),
    "overloaded": (503, "Too many solves in flight"),
    "solver-timeout": (503, "The solver ran out of time"),
    "worker-crashed": (503, "A solver worker crashed"),
    "store-unavailable": (503, "The session store is unavailable"),
    "not-ready": (503, "Not ready"),
    "internal-error": (500, "Internal server error"),
}
"""Every problem ``type`` (the URI is ``PROBLEM_BASE + key``): default status and title."""

log = logging.getLogger("api.problems")

REQUEST_ID: ContextVar[str | None] = ContextVar("request_id", default=None)
"""The current request's id (set by ``api.middleware.RequestContext``; in problems and logs)."""


@dataclass
class HTTPProblem(Exception):
    """A problem a route raises directly (the handler below answers it; the client's own
    ``api.client.ProblemError`` is what a caller gets back)."""

    kind: str
    detail: str
    status: int | None = None
    errors: list[FieldErrorOut] | None = None
    headers: dict[str, str] | None = None
    extra: dict[str, Any] | None = None

    def __str__(self) -> str:
        return f"{self.kind}: {self.detail}"


def problem_type(kind: str) -> str:
    return PROBLEM_BASE + kind


def problem(
    request: Request | None,
    kind: str,
    detail: str,
    *,
    status: int | None = None,
    headers: dict[str, str] | None = None,
    **extensions: Any,
) -> ProblemOut:
    """The problem body of ``kind`` (a key of ``PROBLEMS``)."""
    default_status, title = PROBLEMS[kind]
    return ProblemOut(
        type=problem_type(kind),
        title=title,
        status=status or default_status,
        detail=detail,
        instance=None if request is None else request.url.path,
        request_id=REQUEST_ID.get(),
        **extensions,
    )


def problem_response(body: ProblemOut, headers: dict[str, str] | None = None) -> Response:
    """The answer carrying ``body`` (unset extension members are left out).

    Only the problem's own members are dropped when null: a null inside a member (a blocking
    requirement's ``current`` or ``feasible_from``) is part of the answer and stays.
    """
    data = {k: v for k, v in body.model_dump(mode="json").items() if v is not None}
    return JSONResponse(
        data,
        status_code=body.status,
        headers=headers,
        media_type=MEDIA_TYPE,
    )


def invalid(errors: list[FieldErrorOut]) -> HTTPProblem:
    """A 422 invalid-input problem naming the fields."""
    detail = "; ".join(f"{e.field}: {e.message}" for e in errors[:5])
    if len(errors) > 5:
        detail += f"; and {len(errors) - 5} more"
    return HTTPProblem("invalid-input", detail, errors=errors)


def relaxation_out(r: Relaxation) -> RelaxationOut:
    def clean(x: float | bool | None) -> float | bool | None:
        return None if isinstance(x, float) and not math.isfinite(x) else x

    return RelaxationOut(
        requirement=wire_field(r.requirement),
        current=clean(r.current),
        feasible_from=clean(r.feasible_from),
        unit=r.unit,
        message=r.message,
        alone=r.alone,
    )


def planner_problem(request: Request | None, exc: PlannerError) -> ProblemOut:
    """The problem of a planner error.

    Planner errors are deterministic (the planner reads no clock), so none but a SolverFailed
    whose IPOPT status is the machine's (``SolverFailed.retryable``: out of memory, an exception
    in the linear solver) is worth a retry: a deadline is the edge's ``WorkerTimeout`` (503
    solver-timeout), never a planner error.
    """
    if isinstance(exc, InvalidParameter | InvalidGeometry):
        field = wire_field(exc.field)
        err = FieldErrorOut(field=field, message=exc.message, type=type(exc).__name__)
        return problem(request, "invalid-input", f"{field}: {exc.message}", errors=[err])
    if isinstance(exc, PlanInfeasible):
        blocking = [relaxation_out(r) for r in exc.blocking]
        hint = " ".join(getattr(exc, "__notes__", ())) or None  # api.problem_hints.hint_radians
        return problem(request, "plan-infeasible", exc.message, blocking=blocking, hint=hint)
    if isinstance(exc, SolverFailed):
        kind = "solver-failed-retryable" if exc.retryable else "solver-failed"
        return problem(request, kind, exc.message)
    if isinstance(exc, FilterDiverged):
        return problem(request, "filter-diverged", str(exc))
    log.error("unexpected planner error: %r", exc)
    return problem(request, "internal-error", "unexpected planner error", status=500)


def _store_problem(request: Request, exc: StoreError) -> ProblemOut:
    if isinstance(exc, SessionNotFound):
        return problem(request, "session-not-found", str(exc))
    if isinstance(exc, SequenceConflict):
        return problem(
            request,
            "sequence-conflict",
            f"expected sequence {exc.expected}, got {exc.got}",
            expected=exc.expected,
            got=exc.got,
        )
    if isinstance(exc, SessionClosed):
        return problem(request, "session-closed", str(exc))
    log.error("store error: %s", exc, extra={"error": type(exc).__name__})
    return problem(request, "store-unavailable", "the session store cannot be used right now")


def _all_routes(routes: Iterable[Any]) -> Iterator[Any]:
    """Every route, including those of included routers (FastAPI wraps them; their routes keep
    their full paths)."""
    for route in routes:
        yield route
        inner = getattr(route, "routes", None)
        if inner is None:
            inner = getattr(getattr(route, "original_router", None), "routes", None)
        if inner:
            yield from _all_routes(inner)


def _allowed_methods(request: Request) -> str:
    """The ``Allow`` header of a 405: every method of every route on the request's path.

    Starlette's own header names the methods of the first route whose path matches only, and
    a path may have several routes (``GET`` and ``DELETE /v1/sessions/{id}`` are two).
    """
    methods: set[str] = set()
    for route in _all_routes(request.app.router.routes):
        if isinstance(route, Route) and route.methods:
            match, _ = route.matches(request.scope)
            if match is not Match.NONE:
                methods |= route.methods
    return ", ".join(sorted(methods))


def install(app: FastAPI, retry_after_s: int) -> None:
    """Register the exception handlers that turn every error into a problem."""
    retry = {"Retry-After": str(retry_after_s)}

    async def on_validation(request: Request, exc: Exception) -> Response:
        assert isinstance(exc, RequestValidationError)
        model = body_model(request)
        errors = field_errors(exc.errors(), model=model)
        wrong_type = not_json(request) if model is not None else None
        if wrong_type and any(e.field == "body" for e in errors):
            errors = [FieldErrorOut(field="body", message=wrong_type, type="content_type")]
        return await on_problem(request, invalid(errors))

    async def on_problem(request: Request, exc: Exception) -> Response:
        assert isinstance(exc, HTTPProblem)
        body = problem(
            request,
            exc.kind,
            exc.detail,
            status=exc.status,
            errors=exc.errors,
            **(exc.extra or {}),
        )
        return problem_response(body, exc.headers)

    async def on_planner(request: Request, exc: Exception) -> Response:
        assert isinstance(exc, PlannerError)
        body = planner_problem(request, exc)
        return problem_response(body, retry if body.status == 503 else None)

    async def on_store(request: Request, exc: Exception) -> Response:
        assert isinstance(exc, StoreError)
        body = _store_problem(request, exc)
        return problem_response(body, retry if body.status == 503 else None)

    async def on_worker(request: Request, exc: Exception) -> Response:
        assert isinstance(exc, WorkerError)
        kind = {
            WorkerOverloaded: "overloaded",
            WorkerTimeout: "solver-timeout",
            WorkerCrashed: "worker-crashed",
        }.get(type(exc), "worker-crashed")
        return problem_response(problem(request, kind, str(exc)), retry)

    async def on_http(request: Request, exc: Exception) -> Response:
        assert isinstance(exc, StarletteHTTPException)
        if exc.status_code == 404:
            body = problem(request, "not-found", f"no resource at {request.url.path}")
        elif exc.status_code == 405:
            body = problem(request, "method-not-allowed", f"{request.method} is not allowed here")
        elif exc.status_code == 413:
            body = problem(request, "payload-too-large", str(exc.detail))
        elif exc.status_code == 400:
            # FastAPI's answer to a body it cannot even decode (e.g. invalid UTF-8): input
            # that fails validation, like malformed JSON.
            err = FieldErrorOut(field="body", message=str(exc.detail), type="body_invalid")
            body = problem(request, "invalid-input", str(exc.detail), errors=[err])
        else:
            body = ProblemOut(
                type="about:blank",
                title=str(exc.detail),
                status=exc.status_code,
                detail=str(exc.detail),
                instance=request.url.path,
                request_id=REQUEST_ID.get(),
            )
        headers = dict(exc.headers) if exc.headers else None
        if exc.status_code == 405:
            headers = {**(headers or {}), "Allow": _allowed_methods(request)}
        return problem_response(body, headers)

    app.add_exception_handler(RequestValidationError, on_validation)
    app.add_exception_handler(HTTPProblem, on_problem)
    app.add_exception_handler(PlannerError, on_planner)
    app.add_exception_handler(StoreError, on_store)
    app.add_exception_handler(WorkerError, on_worker)
    app.add_exception_handler(StarletteHTTPException, on_http)


PROBLEM_RESPONSES: dict[int | str, dict[str, Any]] = {
    status: {
        "description": description,
        "content": {MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/ProblemOut"}}},
    }
    for status, description in (
        (401, "Missing or wrong API key (when one is configured)."),
        (413, "Request body over the size limit."),
        (
            422,
            "Invalid input (type invalid-input, the fields in `errors`): a value outside its "
            "schema, or one that breaks a rule between fields that the schema cannot state "
            "(limits.min_step_m at most limits.max_step_m, roadway.width_m wider than "
            "vehicle.width_m, vehicle.track_gauge_m at most vehicle.width_m, "
            "vehicle.reference_from_front_m at most vehicle.length_m, the start within ten "
            "scene sizes of the centre line, requirements.final_along_max_m at least "
            "final_along_min_m, a roadway either straight (point, heading_deg) or a centre_line "
            "with an arc radius of at least limits.max_step_m / limits.max_turn_deg_per_step "
            "(rad), half the width below the smallest radius, arcs under a full circle, "
            "elements reaching past the plan, the start within the corridor plus half its width "
            "and at most a machine length behind the line's start, keep-out zones simple "
            "polygons with unique names, slip_high at least slip_low, k + eps/delta below 1 for "
            "the controller, unique variant names, a simulation's start_offset keeping the machine "
            "inside the corridor or no farther out than the planned start). Or a verdict on a "
            "well-formed request: no plan meets the requirements (plan-infeasible, with "
            "`blocking`, and a `hint` when the start heading looks like radians), the solver "
            "found no plan (solver-failed, final), the state estimator diverged "
            "(filter-diverged).",
        ),
        (
            503,
            "Overloaded, solver out of time, a worker crashed, the solver failed for a reason "
            "of the machine (solver-failed-retryable), or store unavailable; see Retry-After.",
        ),
    )
}
"""OpenAPI ``responses`` of every /v1 operation (404/409 are added where they apply)."""


def responses(*extra: int) -> dict[int | str, dict[str, Any]]:
    """``PROBLEM_RESPONSES`` plus the problems of ``extra`` statuses (404, 409)."""
    out = dict(PROBLEM_RESPONSES)
    for status in extra:
        out[status] = {
            "description": {404: "No such session.", 409: "Sequence conflict."}.get(
                status, "Problem."
            ),
            "content": {MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/ProblemOut"}}},
        }
    return out
