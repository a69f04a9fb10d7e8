"""Wire models of the tracker shared by sessions and simulations: its parameters (controller,
filter, replan, step policy, gates) and one step's outputs (estimate, pose error, command, the
measurement's verdict, faults).

The parameters' defaults are the planner's (``planner.control``, ``planner.estimation``), written
out in the wire's units; a test of the service keeps them equal to the planner's.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from roadheader_client.models.base import INTEGRAL, PoseOut, WheelSpeedsOut, Wire, degrees_at_most

# --- parameters --------------------------------------------------------------------------------

Gain = Annotated[float, Field(allow_inf_nan=False, ge=0.0, lt=1.0)]


Sigma = Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=10.0)]


Ratio = Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=0.95)]


class ControllerModel(Wire):
    """Gains of the sliding-mode tracking law, per step (planner.control.law.ControllerGains)."""

    # The degree defaults are the planner's radians (eps2 0.002 rad/step, delta2 0.01 rad) to 6
    # decimals: a round number on the wire, under 4e-6 of the gain off (a test keeps them so)
    k1_per_step: Gain = Field(
        default=0.6,
        description="Proportional gain on the along-track error [1/step].",
    )
    k2_per_step: Gain = Field(
        default=0.6,
        description="Proportional gain on the heading surface s2 = te + arctan(c vr ye) [1/step].",
    )
    eps1_m_per_step: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=1.0)] = Field(
        default=0.01,
        description="Reaching-law amplitude on the along-track error [m/step].",
    )
    eps2_deg_per_step: Annotated[
        float, Field(allow_inf_nan=False, ge=0.0, le=degrees_at_most(0.1))
    ] = Field(default=0.114592, description="Reaching-law amplitude on s2 [deg/step].")
    delta1_m: Annotated[float, Field(allow_inf_nan=False, ge=1e-6, le=10.0)] = Field(
        default=0.05, description="Boundary layer of the saturated sign on s1 [m]."
    )
    delta2_deg: Annotated[float, Field(allow_inf_nan=False, ge=1e-4, le=degrees_at_most(1.0))] = (
        Field(default=0.572958, description="Boundary layer of the saturated sign on s2 [deg].")
    )
    k_lateral_per_m: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=100.0)] = Field(
        default=1.0,
        description="Lateral gain c in arctan(c vr ye) [1/m]; 1 is the paper's law.",
    )


class FilterModel(Wire):
    """The state estimator and the UWB noise it assumes.

    (``planner.control.config.FilterConfig``)
    """

    kind: Literal["svd-ukf", "none"] = Field(
        default="svd-ukf",
        description="svd-ukf: the SVD unscented Kalman filter with slip states; none: the "
        "measured poses as they are.",
    )
    position_sigma_m: Annotated[float, Field(allow_inf_nan=False, ge=1e-6, le=10.0)] = Field(
        default=0.03,
        description="Assumed standard deviation of the UWB position, x and y each [m].",
    )
    heading_sigma_deg: Annotated[float, Field(allow_inf_nan=False, ge=1e-4, le=57.0)] = Field(
        default=1.5, description="Assumed standard deviation of the UWB heading [deg]."
    )
    slip_low: Ratio = Field(
        default=0.1,
        description="Lower end of the slip range the filter assumes.",
    )
    slip_high: Ratio = Field(
        default=0.35,
        description="Upper end of the slip range the filter assumes.",
    )
    slip_walk_std: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=0.5)] = Field(
        default=0.002,
        description="Drift of the estimated mean slip per step [1/step].",
    )
    slip_per_step_random: bool = Field(
        default=True,
        description="Whether the slip is redrawn every step (the paper) or only a fixed bias "
        "to estimate.",
    )
    slip_prior_sigma: Annotated[float, Field(allow_inf_nan=False, ge=1e-6, le=0.5)] | None = Field(
        default=None,
        description="1-sigma uncertainty of the initial mean-slip estimate; null: that of a "
        "slip drawn from U[slip_low, slip_high].",
    )


class ReplanModel(Wire):
    """When a session or simulation plans again from the estimate (``ReplanPolicy``)."""

    enabled: bool = Field(default=True, description="Whether to plan again at all.")
    lateral_threshold_m: Annotated[float, Field(allow_inf_nan=False, ge=1e-3, le=100.0)] = Field(
        default=0.5,
        description="Plan again when the estimate is this far beside the reference [m].",
    )
    heading_threshold_deg: Annotated[float, Field(allow_inf_nan=False, ge=0.01, le=180.0)] = Field(
        default=10.0, description="... or its heading this far off the reference's [deg]."
    )
    along_threshold_m: Annotated[float, Field(allow_inf_nan=False, ge=1e-3, le=1000.0)] = Field(
        default=1.5,
        description="... or this far ahead of or behind the reference [m].",
    )
    max_replans: Annotated[int, Field(ge=0, le=100), INTEGRAL] = Field(
        default=5, description="Most replans of one session or run."
    )


class StepPolicyModel(Wire):
    """Adaptive step length (``planner.control.config.StepPolicy``)."""

    adaptive: bool = Field(
        default=False,
        description="Shorter steps when the estimate is uncertain or off the line.",
    )
    target_lateral_m: Annotated[float, Field(allow_inf_nan=False, ge=1e-3, le=1.0)] = Field(
        default=0.03,
        description="Lateral accuracy the adaptive policy aims for [m].",
    )
    min_step_m: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=10.0)] = Field(
        default=0.4,
        description="Shortest step the adaptive policy commands [m/step].",
    )


class GateModel(Wire):
    """How each measurement is checked before it is fused.

    (``planner.estimation.gating.GateConfig``)
    """

    innovation_gate: bool = Field(
        default=True,
        description="Gate the SVD-UKF's innovation (the physical gates always apply).",
    )
    innovation_probability: Annotated[float, Field(allow_inf_nan=False, ge=0.5, le=1.0 - 1e-12)] = (
        Field(
            default=0.9999,
            description="Chi-square (3 dof) probability the squared Mahalanobis distance of the "
            "innovation is checked against.",
        )
    )
    noise_sigmas: Annotated[float, Field(allow_inf_nan=False, ge=1.0, le=100.0)] = Field(
        default=4.0,
        description="Standard deviations of noise the physical gate allows beyond one step "
        "length and one turn limit.",
    )
    corridor_margin_m: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=1000.0)] = Field(
        default=2.0,
        description="A pose farther than this beyond the corridor's edge holds the session.",
    )
    start_radius_m: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=10000.0)] = Field(
        default=15.0,
        description="The first pose must lie within this distance of the plan's start.",
    )
    start_heading_tolerance_deg: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=180.0)] = (
        Field(
            default=45.0,
            description="... and its heading within this angle of the start heading.",
        )
    )
    max_consecutive_rejections: Annotated[int, Field(ge=1, le=1000), INTEGRAL] = Field(
        default=3,
        description="Rejected poses in a row after which the session holds.",
    )


# --- one step's outputs ------------------------------------------------------------------------

TrackerStatus = Literal["executing", "holding", "succeeded", "aborted"]


class EstimateOut(BaseModel):
    """The state estimator's estimate after the step's measurement."""

    pose: PoseOut = Field(description="Estimated pose of P (mine frame).")
    slip_left: float = Field(description="Estimated slip of the left track.")
    slip_right: float = Field(description="Estimated slip of the right track.")


class PoseErrorOut(BaseModel):
    """Estimated (or true) pose against the reference, in the reference's frame."""

    along_m: float = Field(description="Ahead of the schedule > 0 [m].")
    lateral_m: float = Field(description="Left of the reference > 0 [m].")
    heading_deg: float = Field(
        description="Heading minus the reference's, counter-clockwise > 0 [deg]."
    )


class CommandOut(BaseModel):
    """The command of the step: what the machine drives next."""

    v_m_per_step: float = Field(description="Step length [m/step].")
    turn_deg_per_step: float = Field(description="Heading change over the step [deg/step].")
    wheel_speeds: WheelSpeedsOut = Field(description="The drive wheel speeds that give it.")
    saturated: bool = Field(description="A limit cut the control law's command.")


class MeasurementCheckOut(BaseModel):
    """Whether the pose was fused, and why not."""

    accepted: bool = Field(
        default=True, description="Whether the pose was fused into the estimate."
    )
    reason: (
        Literal[
            "outside-corridor", "far-from-start", "step-length", "turn", "innovation", "holding"
        ]
        | None
    ) = Field(default=None, description="Why the pose was not fused; null when accepted.")
    innovation_mahalanobis: float | None = Field(
        default=None,
        description="Mahalanobis distance of the SVD-UKF's innovation; null without one.",
    )


class FaultOut(BaseModel):
    """Something of this step the operator should know about."""

    model_config = ConfigDict(from_attributes=True)  # read from planner.control.state.Fault

    kind: Literal["measurement-rejected", "replan-failed", "covariance-repaired", "holding"] = (
        Field(description="What happened.")
    )
    detail: str = Field(description="The same for a human.")
