"""Tracking sessions on the server: the ``POST /v1/sessions`` body
(``roadheader_client.models.sessions``) to the planner's ``TrackerConfig``, and one tracking
step's answer from the planner's ``TrackerOutput``."""

from __future__ import annotations

from api.schemas.plans import plan_request_to_planner
from api.schemas.tracker import (
    check_out,
    command_out,
    faults_out,
    filter_to_planner,
    gains_to_planner,
    gate_to_planner,
    pose_array_out,
    pose_error_out,
    replan_to_planner,
    step_policy_to_planner,
)
from planner.control.config import TrackerConfig
from planner.control.state import TrackerOutput
from roadheader_client.models.plans import PlanOut
from roadheader_client.models.sessions import MeasurementOut, SessionCreateModel
from roadheader_client.models.tracker import EstimateOut


def session_to_planner(body: SessionCreateModel) -> TrackerConfig:
    """The tracker configuration; raises planner InvalidParameter/InvalidGeometry."""
    return TrackerConfig(
        request=plan_request_to_planner(body.plan_request),
        gains=gains_to_planner(body.controller),
        filter=filter_to_planner(body.filter),
        replan=replan_to_planner(body.replan),
        step_policy=step_policy_to_planner(body.step_policy),
        gate=gate_to_planner(body.gate),
        horizon_steps=body.horizon_steps,
    )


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
