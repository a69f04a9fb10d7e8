"""Wire models of problem details (RFC 9457) and the health endpoints."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

# --- problems, health ---------------------------------------------------------------------------


class FieldErrorOut(BaseModel):
    field: str = Field(description="Dotted path of the offending field, e.g. limits.max_step_m.")
    message: str
    type: str = Field(description="Machine-readable error kind, e.g. greater_than.")


class RelaxationOut(BaseModel):
    requirement: str = Field(description="Request field path of the blocking requirement.")
    current: float | bool | None
    feasible_from: float | bool | None
    unit: str
    message: str
    alone: bool


class ProblemOut(BaseModel):
    """An RFC 9457 problem (``application/problem+json``)."""

    type: str
    title: str
    status: int
    detail: str
    instance: str | None = None
    request_id: str | None = None
    errors: list[FieldErrorOut] | None = None
    blocking: list[RelaxationOut] | None = None
    expected: int | None = Field(default=None, description="409: the session's next sequence.")
    got: int | None = Field(default=None, description="409: the sequence that was sent.")


class LivezOut(BaseModel):
    status: Literal["alive"]


class PoolOut(BaseModel):
    """One worker lane."""

    workers_ready: int = Field(description="Warm workers alive (busy or idle).")
    workers_total: int = Field(description="Workers the lane is configured with.")
    jobs_in_flight: int = Field(description="Jobs admitted (running or waiting for a worker).")
    queue_limit: int = Field(description="Most jobs admitted at once; more get 503 overloaded.")


class ReadyzOut(BaseModel):
    status: Literal["ready", "not_ready"]
    store: bool
    workers_ready: int = Field(description="Warm workers of the solver lane (pools.solver).")
    workers_total: int = Field(description="Workers of the solver lane (pools.solver).")
    pools: dict[str, PoolOut] = Field(
        default_factory=dict,
        description="Every lane by name: solver (plans, compares, session starts, "
        "simulations) and tracking (session measurements).",
    )
