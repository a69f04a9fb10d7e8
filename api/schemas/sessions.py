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

from api.schemas.base import INTEGRAL, PoseModel, PoseOut, Wire
from api.schemas.plans import PlanOut, PlanRequestModel
from api.schemas.tracker import (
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
    check_out,
    command_out,
    faults_out,
    pose_array_out,
    pose_error_out,
)
from planner.control.config import TrackerConfig
from planner.control.state import TrackerOutput

# --- requests ----------------------------------------------------------------------------------


class SessionCreateModel(Wire):
    """Body of ``POST /v1/sessions``."""

    plan_request: PlanRequestModel
    controller: ControllerModel = ControllerModel()
    filter: FilterModel = FilterModel()
    replan: ReplanModel = ReplanModel()
    step_policy: StepPolicyModel = StepPolicyModel()
    gate: GateModel = GateModel()
    horizon_steps: Annotated[int, Field(ge=1, le=1000), INTEGRAL] = 30
    """Measurements after which a session that has run through its plan has succeeded."""

    def to_planner(self) -> TrackerConfig:
        """The tracker configuration; raises planner InvalidParameter/InvalidGeometry."""
        return TrackerConfig(
            request=self.plan_request.to_planner(),
            gains=self.controller.to_planner(),
            filter=self.filter.to_planner(),
            replan=self.replan.to_planner(),
            step_policy=self.step_policy.to_planner(),
            gate=self.gate.to_planner(),
            horizon_steps=self.horizon_steps,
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
    pose: PoseModel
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
    pose: PoseModel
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

    sequence: int
    estimate: EstimateOut
    pose_error: PoseErrorOut
    command: CommandOut
    reference_index: int
    reference: PoseOut | None = Field(
        default=None, description="The plan's reference pose the command tracks."
    )
    replanned: bool
    status: TrackerStatus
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

    session_id: str
    status: SessionStatus
    next_sequence: int
    plan: PlanOut


class MeasurementRecordOut(BaseModel):
    sequence: int
    kind: Literal["measurement", "relocalise"] = "measurement"
    request: MeasurementModel
    response: MeasurementOut
    recorded_at: Timestamp


class SessionOut(BaseModel):
    """Answer of ``GET`` and ``DELETE /v1/sessions/{id}``."""

    session_id: str
    status: SessionStatus
    next_sequence: int
    created_at: Timestamp
    updated_at: Timestamp
    plan: PlanOut = Field(description="The plan being tracked (the latest, after replans).")
    history: list[MeasurementRecordOut]


def measurement_out(out: TrackerOutput, step_s: float, plan: PlanOut | None) -> MeasurementOut:
    """The wire answer of one tracking step (``plan``: the new plan's wire form if replanned)."""
    return MeasurementOut(
        sequence=out.sequence,
        estimate=EstimateOut(
            pose=pose_array_out(out.estimate), slip_left=out.slip.left, slip_right=out.slip.right
        ),
        pose_error=pose_error_out(out.error),
        command=command_out(out.command, step_s),
        reference_index=out.reference_index,
        reference=pose_array_out(out.reference),
        replanned=out.replanned,
        status=out.status,
        plan=plan,
        measurement=check_out(out.measurement),
        faults=faults_out(out.faults),
    )
