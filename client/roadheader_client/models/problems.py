"""Wire models of problem details (RFC 9457) and the health endpoints."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

# --- problems, health ---------------------------------------------------------------------------


class FieldErrorOut(BaseModel):
    field: str = Field(description="Dotted path of the offending field, e.g. limits.max_step_m.")
    message: str = Field(description="What is wrong with it, and how to fix it where known.")
    type: str = Field(description="Machine-readable error kind, e.g. greater_than.")


class RelaxationOut(BaseModel):
    requirement: str = Field(description="Request field path of the blocking requirement.")
    current: float | bool | None = Field(description="Its value in the request (in unit).")
    feasible_from: float | bool | None = Field(
        description="The least relaxation found that makes a plan exist; null if none was found."
    )
    unit: str = Field(description="Unit of current and feasible_from (m, deg, steps or empty).")
    message: str = Field(description="The same for a human.")
    alone: bool = Field(
        description="Whether relaxing this alone suffices (false: all false entries together)."
    )


class ProblemOut(BaseModel):
    """An RFC 9457 problem (``application/problem+json``)."""

    type: str = Field(description="The case's URI, https://roadheader.dev/problems/<kind>.")
    title: str = Field(description="The case's short summary.")
    status: int = Field(description="The HTTP status.")
    detail: str = Field(description="This occurrence, for a human.")
    instance: str | None = Field(default=None, description="The request path.")
    request_id: str | None = Field(default=None, description="The request's id (X-Request-ID).")
    errors: list[FieldErrorOut] | None = Field(
        default=None, description="invalid-input: the fields."
    )
    blocking: list[RelaxationOut] | None = Field(
        default=None,
        description="plan-infeasible: what blocks, and from which value a plan exists.",
    )
    hint: str | None = Field(
        default=None,
        description="How to fix the input, when the service can tell (plan-infeasible: a "
        "start heading that looks like radians).",
    )
    expected: int | None = Field(default=None, description="409: the session's next sequence.")
    got: int | None = Field(default=None, description="409: the sequence that was sent.")


class LivezOut(BaseModel):
    status: Literal["alive"] = Field(description="The event loop answers.")


class PoolOut(BaseModel):
    """One worker lane."""

    workers_ready: int = Field(description="Warm workers alive (busy or idle).")
    workers_total: int = Field(description="Workers the lane is configured with.")
    jobs_in_flight: int = Field(description="Jobs admitted (running or waiting for a worker).")
    queue_limit: int = Field(description="Most jobs admitted at once; more get 503 overloaded.")


class ReadyzOut(BaseModel):
    status: Literal["ready", "not_ready"] = Field(
        description="ready: the store answers and a warm solver worker is up."
    )
    store: bool = Field(description="Whether the session store answers.")
    workers_ready: int = Field(description="Warm workers of the solver lane (pools.solver).")
    workers_total: int = Field(description="Workers of the solver lane (pools.solver).")
    pools: dict[str, PoolOut] = Field(
        default_factory=dict,
        description="Every lane by name: solver (plans, compares, session starts, "
        "simulations) and tracking (session measurements).",
    )
