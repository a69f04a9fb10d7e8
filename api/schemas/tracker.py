"""The tracker on the server: its wire parameters (``roadheader_client.models.tracker``) to the
planner's (controller gains, filter, replan, step policy, gates), and one step's outputs from the
planner's types to the wire."""

from __future__ import annotations

import math
from typing import Any

from api.schemas.base import pose_out
from planner.control.config import FilterConfig, ReplanPolicy, StepPolicy
from planner.control.law import Command, ControllerGains
from planner.control.state import Fault
from planner.estimation.gating import GateConfig, MeasurementCheck
from planner.model.vehicle import WheelSpeeds
from roadheader_client.models.base import PoseOut, WheelSpeedsOut
from roadheader_client.models.tracker import (
    CommandOut,
    ControllerModel,
    FaultOut,
    FilterModel,
    GateModel,
    MeasurementCheckOut,
    PoseErrorOut,
    ReplanModel,
    StepPolicyModel,
)

# --- parameters --------------------------------------------------------------------------------


def gains_to_planner(controller: ControllerModel) -> ControllerGains:
    """The planner's ``ControllerGains`` of ``controller`` (angles in radians)."""
    return ControllerGains(
        k1=controller.k1_per_step,
        k2=controller.k2_per_step,
        eps1=controller.eps1_m_per_step,
        eps2=math.radians(controller.eps2_deg_per_step),
        delta1=controller.delta1_m,
        delta2=math.radians(controller.delta2_deg),
        k_lateral=controller.k_lateral_per_m,
    )


def controller_model(gains: ControllerGains) -> ControllerModel:
    """The wire form of ``gains``, the inverse of ``gains_to_planner`` (angles in
    degrees; ``roadheader tune`` prints its best gains so)."""
    return ControllerModel(
        k1_per_step=gains.k1,
        k2_per_step=gains.k2,
        eps1_m_per_step=gains.eps1,
        eps2_deg_per_step=math.degrees(gains.eps2),
        delta1_m=gains.delta1,
        delta2_deg=math.degrees(gains.delta2),
        k_lateral_per_m=gains.k_lateral,
    )


def filter_to_planner(model: FilterModel) -> FilterConfig:
    """The planner's ``FilterConfig`` of ``model`` (the heading sigma in radians)."""
    return FilterConfig(
        kind=model.kind,
        position_sigma_m=model.position_sigma_m,
        heading_sigma_rad=math.radians(model.heading_sigma_deg),
        slip_low=model.slip_low,
        slip_high=model.slip_high,
        slip_walk_std=model.slip_walk_std,
        slip_per_step_random=model.slip_per_step_random,
        slip_prior_sigma=model.slip_prior_sigma,
    )


def replan_to_planner(model: ReplanModel) -> ReplanPolicy:
    """The planner's ``ReplanPolicy`` of ``model`` (angles in radians)."""
    return ReplanPolicy(
        enabled=model.enabled,
        lateral_threshold_m=model.lateral_threshold_m,
        heading_threshold_rad=math.radians(model.heading_threshold_deg),
        along_threshold_m=model.along_threshold_m,
        max_replans=model.max_replans,
    )


def step_policy_to_planner(model: StepPolicyModel) -> StepPolicy:
    """The planner's ``StepPolicy`` of ``model``."""
    return StepPolicy(model.adaptive, model.target_lateral_m, model.min_step_m)


def gate_to_planner(model: GateModel) -> GateConfig:
    """The planner's ``GateConfig`` of ``model`` (angles in radians)."""
    return GateConfig(
        innovation_gate=model.innovation_gate,
        innovation_probability=model.innovation_probability,
        noise_sigmas=model.noise_sigmas,
        corridor_margin_m=model.corridor_margin_m,
        start_radius_m=model.start_radius_m,
        start_heading_tolerance_rad=min(math.radians(model.start_heading_tolerance_deg), math.pi),
        max_consecutive_rejections=model.max_consecutive_rejections,
    )


# --- one step's outputs ------------------------------------------------------------------------


def command_out(command: Command, step_s: float) -> CommandOut:
    """A tracking command on the wire; wheel speeds from rad/step to rad/s over ``step_s``."""
    return CommandOut(
        v_m_per_step=command.v_m_per_step,
        turn_deg_per_step=math.degrees(command.omega_rad_per_step),
        wheel_speeds=WheelSpeedsOut.model_validate(
            WheelSpeeds(
                command.wheel_left_rad_per_step / step_s,
                command.wheel_right_rad_per_step / step_s,
            )
        ),
        saturated=command.saturated,
    )


def pose_array_out(p: Any) -> PoseOut:
    """A pose (x [m], y [m], theta [rad]) of the tracker's arrays on the wire."""
    return pose_out(float(p[0]), float(p[1]), float(p[2]))


def pose_error_out(e: Any) -> PoseErrorOut:
    """A pose error (along [m], lateral [m], heading [rad]) on the wire."""
    return PoseErrorOut(along_m=float(e[0]), lateral_m=float(e[1]), heading_deg=math.degrees(e[2]))


def check_out(check: MeasurementCheck) -> MeasurementCheckOut:
    """The gate's verdict on the wire (the planner's ``mahalanobis`` is named for what it is of)."""
    return MeasurementCheckOut(
        accepted=check.accepted,
        reason=check.reason,
        innovation_mahalanobis=check.mahalanobis,
    )


def faults_out(faults: tuple[Fault, ...]) -> list[FaultOut]:
    return [FaultOut.model_validate(f) for f in faults]
