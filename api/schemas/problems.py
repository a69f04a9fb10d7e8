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


class ReadyzOut(BaseModel):
    status: Literal["ready", "not_ready"]
    store: bool
    workers_ready: int
    workers_total: int
