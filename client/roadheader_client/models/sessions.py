"""Wire models of tracking sessions: the ``POST /v1/sessions`` body, measurements and
relocalisations, and the answers (``MeasurementOut``, ``SessionCreatedOut``, ``SessionOut``)."""

from __future__ import annotations

import re
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import (
    AwareDatetime,
    BaseModel,
    BeforeValidator,
    Field,
    PlainSerializer,
    WithJsonSchema,
)

from roadheader_client.models.base import INTEGRAL, PoseModel, PoseOut, Wire
from roadheader_client.models.plans import PlanOut, PlanRequestModel
from roadheader_client.models.tracker import (
    CommandOut,
    ControllerModel,
    EstimateOut,
    FaultOut,
    FilterModel,
    GateModel,
    MeasurementCheckOut,
    PoseErrorOut,
    ReplanModel,
    StepPolicyModel,
    TrackerStatus,
)

# --- requests ----------------------------------------------------------------------------------


class SessionCreateModel(Wire):
    """Body of ``POST /v1/sessions``."""

    plan_request: PlanRequestModel = Field(description="The plan to track (as POST /v1/plans).")
    controller: ControllerModel = Field(default=ControllerModel(), description="The tracking law.")
    filter: FilterModel = Field(default=FilterModel(), description="The state estimator.")
    replan: ReplanModel = Field(default=ReplanModel(), description="When to plan again.")
    step_policy: StepPolicyModel = Field(
        default=StepPolicyModel(), description="Adaptive step length."
    )
    gate: GateModel = Field(default=GateModel(), description="Checks of each measurement.")
    horizon_steps: Annotated[int, Field(ge=1, le=1000), INTEGRAL] = Field(
        default=30,
        description="Measurements after which a session that has run through its plan has "
        "succeeded.",
    )


_RFC3339 = re.compile(r"\d{4}-\d{2}-\d{2}[Tt]\d{2}:\d{2}:\d{2}(\.\d+)?([Zz]|[+-]\d{2}:\d{2})")


def _rfc3339_text(value: Any) -> Any:
    """Only an RFC 3339 date-time string (or a ``datetime``, from Python) becomes a datetime.

    The field is parsed in lax mode (a JSON string is not a ``datetime``), where pydantic would
    also take a number or a numeric string as a Unix time; the schema promises a date-time.
    """
    if isinstance(value, datetime) or (isinstance(value, str) and _RFC3339.fullmatch(value)):
        return value
    raise ValueError("must be an RFC 3339 date-time with a zone, e.g. 2026-01-02T03:04:05Z")


RFC3339 = BeforeValidator(_rfc3339_text)


class MeasurementModel(Wire):
    """Body of ``POST /v1/sessions/{id}/measurements``: one UWB pose."""

    sequence: Annotated[int, Field(ge=1, le=10**9), INTEGRAL] = Field(
        description="1 for the pose the machine starts from, then 2, 3, ... without gaps."
    )
    pose: PoseModel = Field(description="The measured pose of P (heading_deg or bearing_deg).")
    measured_at: Annotated[AwareDatetime, Field(strict=False), RFC3339] | None = Field(
        default=None, description="When the pose was measured (RFC 3339 with a zone); stored."
    )


class RelocaliseModel(Wire):
    """Body of ``POST /v1/sessions/{id}/relocalise``: a pose known to be right (a survey fix).

    It takes the session's next sequence, as a measurement would.
    """

    sequence: Annotated[int, Field(ge=1, le=10**9), INTEGRAL] = Field(
        description="The session's next sequence (measurements and relocalisations share it)."
    )
    pose: PoseModel = Field(description="The known pose of P (heading_deg or bearing_deg).")
    measured_at: Annotated[AwareDatetime, Field(strict=False), RFC3339] | None = Field(
        default=None, description="When the pose was fixed (RFC 3339 with a zone); stored."
    )


# --- answers -----------------------------------------------------------------------------------


def _isoformat(at: datetime) -> str:
    return at.isoformat()


Timestamp = Annotated[
    datetime,
    PlainSerializer(_isoformat, return_type=str, when_used="json"),
    WithJsonSchema({"type": "string", "format": "date-time"}),
]
"""A time the service recorded, written as ``datetime.isoformat`` writes it (UTC as
``+00:00``, as the answers always had it, where pydantic would write ``Z``)."""

SessionStatus = Literal["executing", "holding", "succeeded", "aborted", "cancelled"]


class MeasurementOut(BaseModel):
    """200 answer of ``POST /v1/sessions/{id}/measurements`` (and ``/relocalise``)."""

    sequence: int = Field(description="The sequence of the measurement answered.")
    estimate: EstimateOut = Field(description="The estimate after the measurement.")
    pose_error: PoseErrorOut = Field(description="The estimate against the reference pose.")
    command: CommandOut = Field(description="What the machine drives next.")
    reference_index: int = Field(description="Index of the reference step in the plan.")
    reference: PoseOut | None = Field(
        default=None, description="The plan's reference pose the command tracks."
    )
    replanned: bool = Field(description="Whether the session planned again on this step.")
    status: TrackerStatus = Field(description="The session's status after the step.")
    plan: PlanOut | None = Field(default=None, description="The new plan when replanned.")
    measurement: MeasurementCheckOut = Field(
        default_factory=MeasurementCheckOut,
        description="Whether the pose was fused (gated first), and why not.",
    )
    faults: list[FaultOut] = Field(
        default_factory=list,
        description="Rejections, replan failures, covariance repairs and holding of this step.",
    )


class SessionCreatedOut(BaseModel):
    """201 answer of ``POST /v1/sessions``."""

    session_id: str = Field(description="The session's id, for its URL.")
    status: SessionStatus = Field(description="executing: ready for measurement 1.")
    next_sequence: int = Field(description="The sequence the next measurement must carry.")
    plan: PlanOut = Field(description="The plan the session tracks.")


class MeasurementRecordOut(BaseModel):
    """One accepted measurement or relocalisation of a session's history."""

    sequence: int = Field(description="Its sequence.")
    kind: Literal["measurement", "relocalise"] = Field(
        default="measurement", description="Which endpoint took it."
    )
    request: MeasurementModel = Field(
        description="The body as stored (a pose given by bearing_deg as its heading_deg)."
    )
    response: MeasurementOut = Field(description="The answer it got.")
    recorded_at: Timestamp = Field(description="When the service stored it.")


class SessionOut(BaseModel):
    """Answer of ``GET`` and ``DELETE /v1/sessions/{id}``."""

    session_id: str = Field(description="The session's id.")
    status: SessionStatus = Field(description="Where the session is (docs/api.md, sessions).")
    next_sequence: int = Field(description="The sequence the next measurement must carry.")
    created_at: Timestamp = Field(description="When the session was created.")
    updated_at: Timestamp = Field(description="When it last changed.")
    plan: PlanOut = Field(description="The plan being tracked (the latest, after replans).")
    history: list[MeasurementRecordOut] = Field(
        description="Every accepted measurement and relocalisation, in order."
    )
