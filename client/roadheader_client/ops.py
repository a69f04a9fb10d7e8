"""The v1 contract's operations as the Python client sends them: each one's method, path, body
and the model of its answer (shared by the sync and async clients of
``roadheader_client.client``)."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from pydantic import BaseModel

from roadheader_client.models import (
    CompareOut,
    CompareRequestModel,
    LivezOut,
    MeasurementModel,
    MeasurementOut,
    PlanOut,
    PlanRequestModel,
    PoseModel,
    ReadyzOut,
    RelocaliseModel,
    SessionCreatedOut,
    SessionCreateModel,
    SessionOut,
    SimulationOut,
    SimulationRequestModel,
)


@dataclass(frozen=True)
class Op:
    """One call of the contract: what to send and what to expect back."""

    method: str
    path: str
    model: type[BaseModel]
    body: Any = None
    params: dict[str, str] | None = None
    ok_statuses: tuple[int, ...] = (200,)


def request_body(body: BaseModel | Mapping[str, Any]) -> Any:
    """A request model as the JSON it sends; a mapping as it is (even one a model would refuse)."""
    if isinstance(body, BaseModel):
        return json.loads(body.model_dump_json())
    return body


def _pose(pose: PoseModel | Mapping[str, float]) -> Any:
    return request_body(pose)


class Ops:
    """The contract's operations (shared by the sync and async clients)."""

    @staticmethod
    def plan(request: PlanRequestModel | Mapping[str, Any], planner: str) -> Op:
        params = None if planner == "optimal" else {"planner": planner}
        return Op("POST", "/v1/plans", PlanOut, request_body(request), params)

    @staticmethod
    def compare(body: CompareRequestModel | Mapping[str, Any]) -> Op:
        return Op("POST", "/v1/plans/compare", CompareOut, request_body(body))

    @staticmethod
    def create_session(body: SessionCreateModel | Mapping[str, Any]) -> Op:
        return Op("POST", "/v1/sessions", SessionCreatedOut, request_body(body), ok_statuses=(201,))

    @staticmethod
    def get_session(session_id: str) -> Op:
        return Op("GET", f"/v1/sessions/{session_id}", SessionOut)

    @staticmethod
    def cancel_session(session_id: str) -> Op:
        return Op("DELETE", f"/v1/sessions/{session_id}", SessionOut)

    @staticmethod
    def send_measurement(
        session_id: str,
        sequence: int | MeasurementModel | Mapping[str, Any],
        pose: PoseModel | Mapping[str, float] | None,
        measured_at: datetime | None,
    ) -> Op:
        if isinstance(sequence, int):
            body: Any = {"sequence": sequence, "pose": None if pose is None else _pose(pose)}
            if measured_at is not None:
                body["measured_at"] = measured_at.isoformat()
        else:
            body = request_body(sequence)
        return Op("POST", f"/v1/sessions/{session_id}/measurements", MeasurementOut, body)

    @staticmethod
    def relocalise(
        session_id: str,
        sequence: int | RelocaliseModel | Mapping[str, Any],
        pose: PoseModel | Mapping[str, float] | None,
    ) -> Op:
        if isinstance(sequence, int):
            body: Any = {"sequence": sequence, "pose": None if pose is None else _pose(pose)}
        else:
            body = request_body(sequence)
        return Op("POST", f"/v1/sessions/{session_id}/relocalise", MeasurementOut, body)

    @staticmethod
    def simulate(body: SimulationRequestModel | Mapping[str, Any]) -> Op:
        return Op("POST", "/v1/simulations", SimulationOut, request_body(body))

    @staticmethod
    def livez() -> Op:
        return Op("GET", "/livez", LivezOut)

    @staticmethod
    def readyz() -> Op:
        return Op("GET", "/readyz", ReadyzOut, ok_statuses=(200, 503))
