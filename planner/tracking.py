"""Online tracking of a plan: filter, sliding-mode control, replanning (the paper's section 4-5).

One ``Tracker`` serves both the offline simulation and an HTTP tracking session. Its whole state is
a plain ``TrackerState`` (the plan's controls, the filter belief, the reference index), so a
session can be stored after every measurement and resumed exactly, filter included.

Every step: the UWB pose arrives; the filter predicts with the wheel speeds commanded last step and
updates with the measurement (or, with ``filter="none"``, the raw measurement is the estimate);
the pose error against the plan's reference for this step decides whether to replan; the
sliding-mode law gives the command, whose wheel speeds use the estimated slip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from planner import estimation_model as em
from planner._checks import in_range
from planner.control import Command, CommandLimits, ControllerGains, clamp, pose_error, track
from planner.errors import FilterDiverged, InvalidParameter, PlanInfeasible, PlannerError
from planner.plan import Plan
from planner.planning import PlannerOptions, plan
from planner.problem import MAX_FOLLOW_ON_STEPS, PlanRequest, Pose
from planner.roadway import wrap_angle
from planner.ukf import UKFState, predict, update
from planner.vehicle import FloatArray, Slip, max_wheel_speed_rad_per_step

FilterKind = Literal["svd-ukf", "none"]
Status = Literal["executing", "succeeded", "aborted"]


@dataclass(frozen=True)
class FilterConfig:
    """The state estimator and the noise it assumes."""

    kind: FilterKind = "svd-ukf"
    """"svd-ukf": the SVD unscented Kalman filter with slip states; "none": raw measurements."""
    position_sigma_m: float = em.UWB_POSITION_SIGMA_M
    heading_sigma_rad: float = em.UWB_HEADING_SIGMA_RAD
    slip_low: float = em.SLIP_LOW
    slip_high: float = em.SLIP_HIGH
    slip_walk_std: float = em.SLIP_WALK_STD
    """Drift of the estimated mean slip per step [1/step]."""
    slip_per_step_random: bool = True
    """Whether the slip is redrawn every step (the paper) or only a fixed bias to estimate."""
    slip_prior_sigma: float | None = None
    """1-sigma uncertainty of the initial mean-slip estimate [1]; None: that of a slip drawn
    from U[slip_low, slip_high] (an unknown bias). When the slip is known to be drawn afresh
    every step around the nominal mean (the paper's Table 2), a small value keeps the estimate
    from chasing that white noise."""

    def __post_init__(self) -> None:
        if self.kind not in ("svd-ukf", "none"):
            raise InvalidParameter("filter.kind", f"must be 'svd-ukf' or 'none', got {self.kind!r}")
        in_range("filter.position_sigma_m", self.position_sigma_m, 1e-6, 10.0)
        in_range("filter.heading_sigma_deg", self.heading_sigma_rad, 1e-6, 1.0)
        in_range("filter.slip_low", self.slip_low, 0.0, 0.95)
        in_range("filter.slip_high", self.slip_high, self.slip_low, 0.95)
        in_range("filter.slip_walk_std", self.slip_walk_std, 0.0, 0.5)
        if self.slip_prior_sigma is not None:
            in_range("filter.slip_prior_sigma", self.slip_prior_sigma, 1e-6, 0.5)


@dataclass(frozen=True)
class ReplanPolicy:
    """When to plan again from the estimated pose."""

    enabled: bool = True
    lateral_threshold_m: float = 0.5
    """Replan when the lateral error against the reference exceeds this [m]."""
    heading_threshold_rad: float = math.radians(10.0)
    """... or the heading error exceeds this [rad]."""
    along_threshold_m: float = 1.5
    """... or the along-track lag or lead exceeds this [m]."""
    max_replans: int = 5

    def __post_init__(self) -> None:
        in_range("replan.lateral_threshold_m", self.lateral_threshold_m, 1e-3, 100.0)
        in_range("replan.heading_threshold_deg", self.heading_threshold_rad, 1e-4, math.pi)
        in_range("replan.along_threshold_m", self.along_threshold_m, 1e-3, 1000.0)
        if not 0 <= self.max_replans <= 100:
            raise InvalidParameter("replan.max_replans", "must be in [0, 100]")


@dataclass(frozen=True)
class StepPolicy:
    """Adaptive step length: shorter steps when the estimate is uncertain or off the line."""

    adaptive: bool = False
    target_lateral_m: float = 0.03
    """Lateral accuracy the adaptive policy aims for [m]."""
    min_step_m: float = 0.4
    """Shortest step the adaptive policy commands [m/step]."""

    def __post_init__(self) -> None:
        in_range("step_policy.target_lateral_m", self.target_lateral_m, 1e-3, 1.0)
        in_range("step_policy.min_step_m", self.min_step_m, 0.0, 10.0)


@dataclass(frozen=True)
class TrackerConfig:
    """Everything a tracker needs besides the plan."""

    request: PlanRequest
    """The plan request; replans use it with the start replaced."""
    gains: ControllerGains = field(default_factory=ControllerGains)
    filter: FilterConfig = field(default_factory=FilterConfig)
    replan: ReplanPolicy = field(default_factory=ReplanPolicy)
    step_policy: StepPolicy = field(default_factory=StepPolicy)
    known_slip: Slip | None = None
    """Slip to convert commands with when not estimating (default: the request's nominal slip)."""
    horizon_steps: int = 30
    """Steps the plan must cover (follow-on steps are added to reach it)."""
    step_margin: float = 0.9
    """Plans for tracking use this fraction of the step-length limit, so that the controller
    keeps authority to make up a lag (commands still use the full limit)."""
    turn_margin: float = 0.8
    """... and this fraction of the turn limit, to remove heading errors while the plan turns."""

    def __post_init__(self) -> None:
        in_range("horizon_steps", self.horizon_steps, 1, 10000)
        in_range("step_margin", self.step_margin, 0.1, 1.0)
        in_range("turn_margin", self.turn_margin, 0.1, 1.0)

    def planning_request(self, start: ArrayLike, follow_on_steps: int) -> PlanRequest:
        """The request a tracker plans with: margins applied, ``start`` (x, y, theta)."""
        s = np.asarray(start, dtype=float)
        lim = self.request.limits
        limits = replace(
            lim,
            max_step_m=lim.max_step_m * self.step_margin,
            min_step_m=min(lim.min_step_m, lim.max_step_m * self.step_margin),
            max_turn_rad_per_step=lim.max_turn_rad_per_step * self.turn_margin,
        )
        return replace(
            self.request,
            start=Pose(float(s[0]), float(s[1]), float(wrap_angle(s[2]))),
            limits=limits,
            follow_on_steps=follow_on_steps,
        )


@dataclass(frozen=True)
class TrackerState:
    """The complete, storable state of a tracker between two measurements."""

    plan_start: tuple[float, float, float]
    """Start pose of the current plan (mine frame)."""
    plan_v: tuple[float, ...]
    plan_omega: tuple[float, ...]
    plan_poses: tuple[tuple[float, float, float], ...]
    """Reference poses of the plan, start included (rolled out once, when the plan is set)."""
    transition_steps: int
    index: int
    """Steps commanded on the current plan so far (the reference index)."""
    belief_x: tuple[float, ...] | None
    belief_cov: tuple[tuple[float, ...], ...] | None
    repairs: int
    last_wheels: tuple[float, float] | None
    """Wheel speeds [rad/step] commanded last step (for the filter's prediction)."""
    replans: int
    status: Status
    sequence: int
    """Measurements accepted so far."""

    @property
    def reference_poses(self) -> FloatArray:
        """Shape (n+1, 3): the plan's poses, start included."""
        return np.array(self.plan_poses)


@dataclass(frozen=True)
class TrackerOutput:
    """What one measurement produces."""

    sequence: int
    estimate: FloatArray
    """Estimated pose (x, y, theta)."""
    slip: Slip
    """Slip used to convert the command (estimated, or the known/nominal one)."""
    error: FloatArray
    """Estimated pose against the reference, in the reference frame: (along, lateral, heading)."""
    command: Command
    reference_index: int
    reference: FloatArray
    """The reference pose the command tracked (x, y, theta)."""
    replanned: bool
    status: Status
    plan: Plan | None
    """The new plan when replanned."""


def follow_on_steps_for(covered: int) -> int:
    """Follow-on steps a tracking plan gets so that it covers ``covered`` steps (at least one
    step, so a plan is never empty)."""
    return min(max(covered - 1, 1), MAX_FOLLOW_ON_STEPS)


def _plan_for(config: TrackerConfig, start: ArrayLike, covered: int) -> Plan:
    """Plan from ``start`` with enough follow-on steps to cover ``covered`` steps in all.

    With the tracking margins first; when those leave no feasible plan, with the full limits
    (the controller then has less authority, but a plan within the limits beats none).
    """
    follow_on = follow_on_steps_for(covered)
    try:
        return plan(config.planning_request(start, follow_on), PlannerOptions())
    except PlanInfeasible:
        if config.step_margin == 1.0 and config.turn_margin == 1.0:
            raise
        full = replace(config, step_margin=1.0, turn_margin=1.0)
        return plan(full.planning_request(start, follow_on), PlannerOptions())


def start(config: TrackerConfig, initial_plan: Plan | None = None) -> tuple[TrackerState, Plan]:
    """A tracker for ``initial_plan`` (planned from the request if not given)."""
    p = initial_plan or _plan_for(config, config.request.start.as_tuple(), config.horizon_steps)
    return _state_for_plan(p, None, 0, 0, None, 0), p


def _state_for_plan(
    p: Plan,
    belief: UKFState | None,
    repairs: int,
    replans: int,
    last_wheels: tuple[float, float] | None,
    sequence: int,
) -> TrackerState:
    return TrackerState(
        plan_start=p.request.start.as_tuple(),
        plan_poses=tuple((float(a), float(b), float(c)) for a, b, c in p.poses),
        plan_v=tuple(float(x) for x in p.v),
        plan_omega=tuple(float(x) for x in p.omega),
        transition_steps=p.metrics.transition_steps,
        index=0,
        belief_x=None if belief is None else tuple(float(x) for x in belief.x),
        belief_cov=None if belief is None else tuple(tuple(float(x) for x in r) for r in belief.P),
        repairs=repairs,
        last_wheels=last_wheels,
        replans=replans,
        status="executing",
        sequence=sequence,
    )


def reference_error(pose: ArrayLike, reference: ArrayLike) -> FloatArray:
    """``pose`` against ``reference`` in the reference's frame: (along [m], lateral [m], heading
    [rad]); along > 0 is ahead of the schedule, lateral > 0 left of it."""
    p = np.asarray(pose, dtype=float)
    r = np.asarray(reference, dtype=float)
    dx, dy = p[0] - r[0], p[1] - r[1]
    c, s = math.cos(r[2]), math.sin(r[2])
    return np.array([c * dx + s * dy, -s * dx + c * dy, float(wrap_angle(p[2] - r[2]))])


def _estimate(
    config: TrackerConfig, state: TrackerState, z: FloatArray
) -> tuple[FloatArray, Slip, UKFState | None]:
    """Filter the measurement: (pose estimate, slip for control, new belief)."""
    fc = config.filter
    if fc.kind == "none":
        return z.copy(), config.known_slip or config.request.slip, None
    known = config.known_slip
    prior_var = (
        (fc.slip_high - fc.slip_low) ** 2 / 12.0
        if fc.slip_prior_sigma is None
        else fc.slip_prior_sigma**2
    )
    if state.belief_x is None or state.belief_cov is None or state.last_wheels is None:
        belief = em.initial_belief(
            z,
            known or config.request.slip,
            position_sigma_m=fc.position_sigma_m,
            heading_sigma_rad=fc.heading_sigma_rad,
            slip_variance=1e-12 if known else prior_var,
        )
    else:
        belief = UKFState(np.array(state.belief_x), np.array(state.belief_cov), state.repairs)
        wl, wr = state.last_wheels
        mid = (fc.slip_low + fc.slip_high) / 2.0
        lo, hi = (fc.slip_low, fc.slip_high) if fc.slip_per_step_random else (mid, mid)
        Q, R = em.default_noise(
            belief.x,
            wl,
            wr,
            config.request.vehicle,
            slip_low=lo,
            slip_high=hi,
            slip_walk_std=0.0 if known else fc.slip_walk_std,
            position_sigma_m=fc.position_sigma_m,
            heading_sigma_rad=fc.heading_sigma_rad,
        )
        belief = predict(belief, em.fx, Q, em.ROADHEADER_UKF, wl, wr, config.request.vehicle)
        belief = update(belief, z, em.hx, R, em.ROADHEADER_UKF)
    if not np.all(np.isfinite(belief.x)):
        raise FilterDiverged("the filter produced a non-finite estimate")
    x = belief.x
    slip = known or Slip(float(np.clip(x[3], 0.0, 0.9)), float(np.clip(x[4], 0.0, 0.9)))
    return x[:3].copy(), slip, belief


def _needs_replan(config: TrackerConfig, state: TrackerState, err: FloatArray) -> bool:
    rp = config.replan
    if not rp.enabled or state.replans >= rp.max_replans:
        return False
    return bool(
        abs(err[1]) > rp.lateral_threshold_m
        or abs(err[2]) > rp.heading_threshold_rad
        or abs(err[0]) > rp.along_threshold_m
    )


def _lateral_sigma(config: TrackerConfig, belief: UKFState | None) -> float:
    """1-sigma uncertainty of the estimate across the roadway [m] (0 without a filter)."""
    if belief is None:
        return 0.0
    n = config.request.roadway.normal
    return math.sqrt(max(float(n @ belief.P[:2, :2] @ n), 0.0))


def _step_cap(config: TrackerConfig, need_m: float) -> float:
    """Step-length cap [m/step]: the plan's max step, or the adaptive policy's.

    ``need_m`` is the lateral offset from the reference that a full step would reach if the
    heading error stayed, plus the estimate's 1-sigma lateral uncertainty. The slip's heading
    kick grows with the step, so the policy drives the full step while ``need`` is within the
    target and shortens it linearly to ``min_step_m`` at twice the target: short steps while the
    machine points away, until the controller has turned it back.
    """
    lim, sp = config.request.limits, config.step_policy
    if not sp.adaptive:
        return lim.max_step_m
    excess = float(np.clip((need_m - sp.target_lateral_m) / sp.target_lateral_m, 0.0, 1.0))
    low = min(sp.min_step_m, lim.max_step_m)
    return lim.max_step_m - (lim.max_step_m - low) * excess


def _path_reference(
    state: TrackerState, refs: FloatArray, idx: int, est: FloatArray
) -> tuple[int, FloatArray]:
    """Reference for path following (adaptive steps): the plan point abreast of the estimate.

    Advances the index past reference poses the machine has already passed, then interpolates
    between the two poses around it (linear in position and heading; steps are short arcs).
    """
    last = len(state.plan_v)
    while idx < last and reference_error(est, refs[idx + 1])[0] >= 0.0:
        idx += 1
    if idx >= last:
        return idx, refs[-1]
    a, b = refs[idx], refs[idx + 1]
    length = float(np.hypot(*(b[:2] - a[:2])))
    frac = float(np.clip(reference_error(est, a)[0] / length, 0.0, 1.0)) if length > 0 else 0.0
    heading = a[2] + frac * float(wrap_angle(b[2] - a[2]))
    return idx, np.array([*(a[:2] + frac * (b[:2] - a[:2])), heading])


def step(
    config: TrackerConfig, state: TrackerState, measurement: ArrayLike
) -> tuple[TrackerState, TrackerOutput]:
    """Take one UWB measurement (x, y, theta); return the new state and the next command."""
    z = np.asarray(measurement, dtype=float)
    if z.shape != (3,) or not np.all(np.isfinite(z)):
        raise InvalidParameter("pose", "must be three finite numbers (x_m, y_m, heading)")
    if state.status != "executing":
        raise InvalidParameter("sequence", f"the session is {state.status}")
    est, slip, belief = _estimate(config, state, z)
    refs = state.reference_poses
    idx = state.index
    replanned = False
    new_plan: Plan | None = None
    err = reference_error(est, refs[min(idx, len(refs) - 1)])
    if idx >= len(state.plan_v) or _needs_replan(config, state, err):
        try:
            remaining = max(config.horizon_steps - state.sequence, 1)
            new_plan = _plan_for(config, est, remaining)
            replanned = True
        except PlannerError:
            new_plan = None
        if new_plan is not None:
            state = _state_for_plan(
                new_plan,
                belief,
                state.repairs,
                state.replans + 1,
                state.last_wheels,
                state.sequence,
            )
            refs, idx = state.reference_poses, 0
            err = reference_error(est, refs[0])
        elif idx >= len(state.plan_v):
            out_state = replace(state, status="aborted", sequence=state.sequence + 1)
            stop = Command(0.0, 0.0, 0.0, 0.0, False)
            return out_state, TrackerOutput(
                state.sequence + 1, est, slip, err, stop, idx, refs[-1], False, "aborted", None
            )
    veh, lim = config.request.vehicle, config.request.limits
    reference = refs[idx]
    if config.step_policy.adaptive:
        # shorter steps than planned: follow the path, not the schedule
        idx, reference = _path_reference(state, refs, idx, est)
        if idx >= len(state.plan_v):
            idx = len(state.plan_v) - 1
            reference = refs[idx]
    err = reference_error(est, reference)
    # the lateral offset a full step would reach if the heading error stayed, plus 1 sigma
    ahead = abs(float(err[1] + lim.max_step_m * math.sin(err[2])))
    cap = _step_cap(config, ahead + _lateral_sigma(config, belief))
    v_r, w_r = state.plan_v[idx], state.plan_omega[idx]
    vr_dot = v_r - state.plan_v[idx - 1] if idx > 0 else 0.0
    if config.step_policy.adaptive and v_r > cap:
        w_r, v_r, vr_dot = w_r * cap / v_r, cap, 0.0  # same curvature, shorter step
    limits = CommandLimits(
        cap,
        lim.max_turn_rad_per_step,
        max_wheel_speed_rad_per_step(veh, lim.step_duration_s),
    )
    command = track(est, reference, v_r, w_r, vr_dot, config.gains, limits, veh, slip)
    status: Status = "executing"
    if idx + 1 >= len(state.plan_v) and state.sequence + 1 >= config.horizon_steps:
        status = "succeeded"
    new_state = replace(
        state,
        # path following re-finds its place each step; the schedule moves on by one step
        index=idx if config.step_policy.adaptive else idx + 1,
        belief_x=None if belief is None else tuple(float(x) for x in belief.x),
        belief_cov=None if belief is None else tuple(tuple(float(x) for x in r) for r in belief.P),
        repairs=state.repairs if belief is None else belief.repairs,
        last_wheels=(command.wheel_left_rad_per_step, command.wheel_right_rad_per_step),
        status=status,
        sequence=state.sequence + 1,
    )
    out = TrackerOutput(
        new_state.sequence, est, slip, err, command, idx, reference, replanned, status, new_plan
    )
    return new_state, out


__all__ = [
    "FilterConfig",
    "ReplanPolicy",
    "StepPolicy",
    "TrackerConfig",
    "TrackerOutput",
    "TrackerState",
    "clamp",
    "pose_error",
    "reference_error",
    "start",
    "step",
]
