"""Online tracking of a plan: filter, sliding-mode control, replanning (the paper's section 4-5).

One ``Tracker`` serves both the offline simulation and an HTTP tracking session. Its whole state is
a plain ``TrackerState`` (the plan's controls, the filter belief, the reference index), so a
session can be stored after every measurement and resumed exactly, filter included.

Every step: the UWB pose arrives; the filter predicts with the wheel speeds commanded last step; the
pose is gated (``planner/estimation/gating.py``: corridor, step length, turn, innovation) and, if it
passes, fused (or, with ``filter="none"``, the raw measurement is the estimate); a rejected pose
leaves the prediction as the estimate. The pose error against the plan's reference for this step
decides whether to replan; the sliding-mode law gives the command, whose wheel speeds use the
estimated slip. What went wrong on the way is listed in ``TrackerOutput.faults``.

Session states (docs/tracking.md, "The session state machine")::

    executing --(plan run through, horizon reached)--> succeeded
    executing --(max_consecutive_rejections rejected poses in a row, a pose outside the
                 corridor plus the margin, or the plan used up and no new plan)--> holding
    holding   --(relocalise: filter re-initialised at a given pose, new plan)--> executing

While holding, every measurement is answered with zero wheel speeds and not fused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from planner.control.law import Command, CommandLimits, ControllerGains, clamp, pose_error, track
from planner.estimation import model as em
from planner.estimation.gating import (
    ACCEPTED,
    GateConfig,
    MeasurementCheck,
    check_first,
    check_step,
    corridor_excess_m,
)
from planner.estimation.ukf import (
    Innovation,
    UKFState,
    condition,
    innovation,
    predict,
    repair_floor,
)
from planner.model._checks import in_range
from planner.model.errors import FilterDiverged, InvalidParameter, PlanInfeasible, PlannerError
from planner.model.plan import Plan
from planner.model.problem import MAX_FOLLOW_ON_STEPS, PlanRequest, Pose
from planner.model.units import FloatArray, wrap_angle
from planner.model.vehicle import Slip, max_wheel_speed_rad_per_step
from planner.planning.search import PlannerOptions, WarmStart, plan

FilterKind = Literal["svd-ukf", "none"]
Status = Literal["executing", "holding", "succeeded", "aborted"]
""""aborted" is no longer produced (a used-up plan without a new one holds); sessions stored
with it stay readable."""
OPEN_STATUSES = frozenset({"executing", "holding"})
FaultKind = Literal["measurement-rejected", "replan-failed", "covariance-repaired", "holding"]
STOP = Command(0.0, 0.0, 0.0, 0.0, False)
"""Zero wheel speeds: the command while holding."""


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
    gate: GateConfig = field(default_factory=GateConfig)
    """How measurements are checked before they are fused, and when the session holds."""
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
    """Measurements and relocalisations taken so far (the session's sequence counter)."""
    symmetrisations: int = 0
    """Covariance symmetrisations beyond round-off so far (``UKFState.symmetrisations``)."""
    consecutive_rejections: int = 0
    """Poses rejected in a row up to now."""
    steps_held: int = 0
    """Measurements answered without driving (holding, or no estimate yet); they do not count
    toward the horizon."""
    raw_pose: tuple[float, float, float] | None = None
    """With ``filter="none"``: the last estimate (x, y, theta), for the physical gate."""
    raw_pose_cov: tuple[tuple[float, ...], ...] | None = None
    """With ``filter="none"``: its covariance (3, 3)."""
    hold_reason: str | None = None
    """Why the session holds (None unless holding)."""

    @property
    def steps_driven(self) -> int:
        """Measurements answered with a command to drive."""
        return self.sequence - self.steps_held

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
    measurement: MeasurementCheck = ACCEPTED
    """Whether the pose was fused, and why not."""
    faults: tuple[Fault, ...] = ()
    """What went wrong in this step (rejections, replan failures, covariance repairs, holding)."""


@dataclass(frozen=True)
class Fault:
    """Something of one step the operator should know about."""

    kind: FaultKind
    """"measurement-rejected", "replan-failed", "covariance-repaired" or "holding"."""
    detail: str
    """What happened, with its numbers."""


def follow_on_steps_for(covered: int) -> int:
    """Follow-on steps a tracking plan gets so that it covers ``covered`` steps (at least one
    step, so a plan is never empty)."""
    return min(max(covered - 1, 1), MAX_FOLLOW_ON_STEPS)


def _plan_for(
    config: TrackerConfig,
    start: ArrayLike,
    covered: int,
    warm: WarmStart | None = None,
    *,
    online: bool = False,
) -> Plan:
    """Plan from ``start`` with enough follow-on steps to cover ``covered`` steps in all.

    With the tracking margins first; when those leave no feasible plan, with the full limits
    (the controller then has less authority, but a plan within the limits beats none). A
    replan passes the current plan's remaining controls as ``warm`` (docs/tracking.md) and is
    ``online``: it plans with quality "fast" whatever the request asks, since the machine waits
    for it (the exact-area refinement of "best" takes seconds).
    """
    follow_on = follow_on_steps_for(covered)

    def request_of(c: TrackerConfig) -> PlanRequest:
        r = c.planning_request(start, follow_on)
        return replace(r, quality="fast") if online else r

    try:
        return plan(request_of(config), PlannerOptions(), warm)
    except PlanInfeasible:
        if config.step_margin == 1.0 and config.turn_margin == 1.0:
            raise
        return plan(
            request_of(replace(config, step_margin=1.0, turn_margin=1.0)), PlannerOptions(), warm
        )


def warm_start(state: TrackerState) -> WarmStart | None:
    """The current plan's controls from the reference index on: a replan's warm start (None
    when the plan is used up). Read from the stored state only, so a session resumed after a
    restart replans exactly as it would have."""
    idx = min(state.index, len(state.plan_v))
    if idx >= len(state.plan_v):
        return None
    return WarmStart(state.plan_v[idx:], state.plan_omega[idx:])


def start(config: TrackerConfig, initial_plan: Plan | None = None) -> tuple[TrackerState, Plan]:
    """A tracker for ``initial_plan`` (planned from the request if not given)."""
    p = initial_plan or _plan_for(config, config.request.start.as_tuple(), config.horizon_steps)
    state = TrackerState(
        plan_start=p.request.start.as_tuple(),
        plan_v=(),
        plan_omega=(),
        plan_poses=(),
        transition_steps=0,
        index=0,
        belief_x=None,
        belief_cov=None,
        repairs=0,
        last_wheels=None,
        replans=0,
        status="executing",
        sequence=0,
    )
    return _with_plan(state, p, 0), p


def _with_plan(state: TrackerState, p: Plan, replans: int) -> TrackerState:
    """``state`` tracking ``p`` from its first step (rolled out once, here)."""
    return replace(
        state,
        plan_start=p.request.start.as_tuple(),
        plan_poses=tuple((float(a), float(b), float(c)) for a, b, c in p.poses),
        plan_v=tuple(float(x) for x in p.v),
        plan_omega=tuple(float(x) for x in p.omega),
        transition_steps=p.metrics.transition_steps,
        index=0,
        replans=replans,
    )


def _with_belief(state: TrackerState, belief: UKFState | None) -> TrackerState:
    if belief is None:
        return state
    return replace(
        state,
        belief_x=tuple(float(x) for x in belief.x),
        belief_cov=tuple(tuple(float(x) for x in r) for r in belief.P),
        repairs=belief.repairs,
        symmetrisations=belief.symmetrisations,
    )


def reference_error(pose: ArrayLike, reference: ArrayLike) -> FloatArray:
    """``pose`` against ``reference`` in the reference's frame: (along [m], lateral [m], heading
    [rad]); along > 0 is ahead of the schedule, lateral > 0 left of it."""
    p = np.asarray(pose, dtype=float)
    r = np.asarray(reference, dtype=float)
    dx, dy = p[0] - r[0], p[1] - r[1]
    c, s = math.cos(r[2]), math.sin(r[2])
    return np.array([c * dx + s * dy, -s * dx + c * dy, float(wrap_angle(p[2] - r[2]))])


@dataclass(frozen=True)
class _Prediction:
    """The tracker's expectation of this step's pose, before the measurement is used."""

    pose: FloatArray
    """Predicted pose (3,)."""
    cov: FloatArray
    """Covariance (3, 3) of the measurement minus ``pose`` (prediction plus UWB noise)."""
    prior: UKFState | None = None
    """The filter's prior (SVD-UKF)."""
    innovation: Innovation | None = None
    """The filter's innovation of the measurement (SVD-UKF)."""
    floor: FloatArray | None = None
    """Per-state repair floor of this step (SVD-UKF)."""
    pose_cov: FloatArray | None = None
    """Covariance (3, 3) of the predicted pose alone (no filter)."""


def _noise(
    config: TrackerConfig, x: FloatArray, wheels: tuple[float, float]
) -> tuple[FloatArray, FloatArray]:
    fc = config.filter
    mid = (fc.slip_low + fc.slip_high) / 2.0
    lo, hi = (fc.slip_low, fc.slip_high) if fc.slip_per_step_random else (mid, mid)
    return em.default_noise(
        x,
        wheels[0],
        wheels[1],
        config.request.vehicle,
        slip_low=lo,
        slip_high=hi,
        slip_walk_std=0.0 if config.known_slip else fc.slip_walk_std,
        position_sigma_m=fc.position_sigma_m,
        heading_sigma_rad=fc.heading_sigma_rad,
    )


def _fresh_belief(config: TrackerConfig, z: FloatArray, state: TrackerState) -> UKFState:
    """The filter's first belief, at ``z`` (the counters of ``state`` carry on)."""
    fc = config.filter
    known = config.known_slip
    prior_var = (
        (fc.slip_high - fc.slip_low) ** 2 / 12.0
        if fc.slip_prior_sigma is None
        else fc.slip_prior_sigma**2
    )
    b = em.initial_belief(
        z,
        known or config.request.slip,
        position_sigma_m=fc.position_sigma_m,
        heading_sigma_rad=fc.heading_sigma_rad,
        slip_variance=1e-12 if known else prior_var,
    )
    return UKFState(b.x, b.P, state.repairs, state.symmetrisations)


def _predict(config: TrackerConfig, state: TrackerState, z: FloatArray) -> _Prediction | None:
    """Where the machine should be now, from the last step's command; None before the first
    accepted measurement."""
    fc = config.filter
    if state.last_wheels is None:
        return None
    R = em.measurement_noise(fc.position_sigma_m, fc.heading_sigma_rad)
    if fc.kind == "none":
        if state.raw_pose is None or state.raw_pose_cov is None:
            return None
        slip = config.known_slip or config.request.slip
        x = np.array([*state.raw_pose, slip.left, slip.right])
        pose = em.fx(x, *state.last_wheels, config.request.vehicle)[:3]
        Q, _ = _noise(config, x, state.last_wheels)
        pose_cov = np.array(state.raw_pose_cov) + Q[:3, :3]
        return _Prediction(pose, pose_cov + R, pose_cov=pose_cov)
    if state.belief_x is None or state.belief_cov is None:
        return None
    belief = UKFState(
        np.array(state.belief_x), np.array(state.belief_cov), state.repairs, state.symmetrisations
    )
    Q, R = _noise(config, belief.x, state.last_wheels)
    prior = predict(belief, em.fx, Q, em.ROADHEADER_UKF, *state.last_wheels, config.request.vehicle)
    inn = innovation(prior, z, em.hx, R, em.ROADHEADER_UKF)
    floor = repair_floor(Q, em.ROADHEADER_UKF)
    return _Prediction(prior.x[:3].copy(), inn.S, prior, inn, floor)


def _gate(
    config: TrackerConfig, state: TrackerState, z: FloatArray, pred: _Prediction | None
) -> MeasurementCheck:
    road, lim = config.request.roadway, config.request.limits
    if pred is None:
        return check_first(z, state.plan_start, road, config.gate)
    return check_step(
        z,
        pred.pose,
        pred.cov,
        lim.max_step_m,
        lim.max_turn_rad_per_step,
        road,
        config.gate,
        pred.innovation,
    )


def _fuse(
    config: TrackerConfig,
    state: TrackerState,
    z: FloatArray,
    pred: _Prediction | None,
    accepted: bool,
) -> tuple[FloatArray, Slip, UKFState | None, TrackerState]:
    """(pose estimate, slip for control, new belief, state with the estimate stored).

    An accepted pose is fused (or, without a filter, taken); a rejected one leaves the
    prediction. ``pred`` is None only for an accepted first pose.
    """
    fc = config.filter
    if fc.kind == "none":
        slip = config.known_slip or config.request.slip
        R = em.measurement_noise(fc.position_sigma_m, fc.heading_sigma_rad)
        if accepted or pred is None or pred.pose_cov is None:
            est, cov = z.copy(), R
        else:
            est, cov = pred.pose.copy(), pred.pose_cov
        stored = replace(
            state,
            raw_pose=(float(est[0]), float(est[1]), float(est[2])),
            raw_pose_cov=tuple(tuple(float(v) for v in row) for row in cov),
        )
        return est, slip, None, stored
    if pred is None or pred.prior is None or pred.innovation is None:
        belief = _fresh_belief(config, z, state)
    elif accepted:
        belief = condition(pred.prior, pred.innovation, em.ROADHEADER_UKF, pred.floor)
    else:
        belief = pred.prior
    if not np.all(np.isfinite(belief.x)):
        raise FilterDiverged("the filter produced a non-finite estimate")
    x = belief.x
    slip = config.known_slip or Slip(float(np.clip(x[3], 0.0, 0.9)), float(np.clip(x[4], 0.0, 0.9)))
    return x[:3].copy(), slip, belief, _with_belief(state, belief)


def _repair_faults(before: TrackerState, after: TrackerState) -> list[Fault]:
    clips = after.repairs - before.repairs
    sym = after.symmetrisations - before.symmetrisations
    if clips <= 0 and sym <= 0:
        return []
    return [
        Fault(
            "covariance-repaired",
            f"the filter covariance was repaired: {clips} eigenvalue clip(s) to the "
            f"process-noise floor, {sym} symmetrisation(s) beyond round-off",
        )
    ]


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


def _checked_pose(measurement: ArrayLike) -> FloatArray:
    z = np.asarray(measurement, dtype=float)
    if z.shape != (3,) or not np.all(np.isfinite(z)):
        raise InvalidParameter("pose", "must be three finite numbers (x_m, y_m, heading)")
    return z


def _require_open_session(state: TrackerState) -> None:
    if state.status not in OPEN_STATUSES:
        raise InvalidParameter("sequence", f"the session is {state.status}")


def _standing(
    config: TrackerConfig,
    state: TrackerState,
    status: Status,
    check: MeasurementCheck,
    faults: list[Fault],
    rejections: int,
    hold_reason: str | None,
    estimate: FloatArray | None = None,
) -> tuple[TrackerState, TrackerOutput]:
    """An answer that does not drive: zero wheel speeds, nothing fused."""
    if hold_reason is not None:
        faults = [*faults, Fault("holding", hold_reason + "; relocalise to continue")]
    if estimate is not None:
        est = estimate
    elif config.filter.kind != "none" and state.belief_x is not None:
        est = np.array(state.belief_x[:3])
    elif state.raw_pose is not None:
        est = np.array(state.raw_pose)
    else:
        est = np.array(state.plan_start)
    x = state.belief_x
    slip = config.known_slip or (
        Slip(float(np.clip(x[3], 0.0, 0.9)), float(np.clip(x[4], 0.0, 0.9)))
        if config.filter.kind != "none" and x is not None
        else config.request.slip
    )
    refs = state.reference_poses
    idx = min(state.index, len(refs) - 1)
    new_state = replace(
        state,
        status=status,
        sequence=state.sequence + 1,
        steps_held=state.steps_held + 1,
        consecutive_rejections=rejections,
        last_wheels=(0.0, 0.0),
        hold_reason=hold_reason,
    )
    out = TrackerOutput(
        new_state.sequence,
        est,
        slip,
        reference_error(est, refs[idx]),
        STOP,
        idx,
        refs[idx],
        False,
        status,
        None,
        check,
        tuple(faults),
    )
    return new_state, out


def step(
    config: TrackerConfig, state: TrackerState, measurement: ArrayLike
) -> tuple[TrackerState, TrackerOutput]:
    """Take one UWB measurement (x, y, theta); return the new state and the next command.

    The pose is gated first (``planner/estimation/gating.py``); a rejected pose is not fused and the
    command follows the prediction; ``gate.max_consecutive_rejections`` rejections in a row, or
    a pose outside the corridor plus its margin, hold the session (zero wheel speeds until
    ``relocalise``).
    """
    z = _checked_pose(measurement)
    _require_open_session(state)
    if state.status == "holding":
        check = MeasurementCheck(False, "holding", "the session is holding; nothing is fused")
        return _standing(
            config,
            state,
            "holding",
            check,
            [],
            state.consecutive_rejections,
            state.hold_reason or "holding",
        )
    pred = _predict(config, state, z)
    check = _gate(config, state, z, pred)
    faults: list[Fault] = []
    rejections = 0
    if not check.accepted:
        rejections = state.consecutive_rejections + 1
        faults.append(Fault("measurement-rejected", check.detail or str(check.reason)))
    limit = config.gate.max_consecutive_rejections
    if check.hold or rejections >= limit:
        why = check.detail if check.hold else f"{rejections} rejected poses in a row"
        if pred is not None:  # hold on the prediction: where the machine stops
            _, _, _, state = _fuse(config, state, z, pred, False)
        return _standing(config, state, "holding", check, faults, rejections, why)
    if pred is None and not check.accepted:
        # no estimate yet to drive on: stand still until a plausible first pose
        return _standing(config, state, "executing", check, faults, rejections, None)
    est, slip, belief, fused = _fuse(config, state, z, pred, check.accepted)
    faults += _repair_faults(state, fused)
    state = fused
    return _drive(config, state, est, slip, belief, check, faults, rejections, force_replan=False)


def relocalise(
    config: TrackerConfig, state: TrackerState, pose: ArrayLike
) -> tuple[TrackerState, TrackerOutput]:
    """Re-initialise the filter at ``pose`` (x, y, theta), plan again from it, and answer the
    first command of the new plan; the session is "executing" again.

    The pose is taken as it is (an operator's fix, not gated), except that it must lie inside
    the corridor plus ``gate.corridor_margin_m`` (InvalidParameter "pose" otherwise: the
    machine cannot be there, and nothing is planned from it). If no plan can be made from it,
    the session holds with a "replan-failed" fault.
    """
    z = _checked_pose(pose)
    _require_open_session(state)
    excess = corridor_excess_m(z, config.request.roadway)
    if excess > config.gate.corridor_margin_m:
        raise InvalidParameter(
            "pose",
            f"{excess:.2f} m beyond the corridor's edge (margin "
            f"{config.gate.corridor_margin_m:.2f} m): the machine cannot be there",
        )
    state = replace(state, consecutive_rejections=0, hold_reason=None, last_wheels=None)
    est, slip, belief, state = _fuse(config, state, z, None, True)
    return _drive(config, state, est, slip, belief, ACCEPTED, [], 0, force_replan=True)


def _drive(
    config: TrackerConfig,
    state: TrackerState,
    est: FloatArray,
    slip: Slip,
    belief: UKFState | None,
    check: MeasurementCheck,
    faults: list[Fault],
    rejections: int,
    *,
    force_replan: bool,
) -> tuple[TrackerState, TrackerOutput]:
    """Replan if needed, and the command that tracks the plan from ``est``."""
    refs = state.reference_poses
    idx = state.index
    replanned = False
    new_plan: Plan | None = None
    err = reference_error(est, refs[min(idx, len(refs) - 1)])
    if force_replan or idx >= len(state.plan_v) or _needs_replan(config, state, err):
        try:
            remaining = max(config.horizon_steps - state.steps_driven, 1)
            new_plan = _plan_for(config, est, remaining, warm_start(state), online=True)
        except PlannerError as exc:
            faults.append(Fault("replan-failed", f"{type(exc).__name__}: {exc}"))
        if new_plan is not None:
            replanned = True
            state = _with_plan(state, new_plan, state.replans + 1)
            refs, idx = state.reference_poses, 0
            err = reference_error(est, refs[0])
        elif force_replan or idx >= len(state.plan_v):
            why = "no plan from the relocalised pose" if force_replan else "the plan is used up"
            return _standing(
                config,
                state,
                "holding",
                check,
                faults,
                rejections,
                why + " and replanning failed",
                est,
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
    if idx + 1 >= len(state.plan_v) and state.steps_driven + 1 >= config.horizon_steps:
        status = "succeeded"
    new_state = replace(
        state,
        # path following re-finds its place each step; the schedule moves on by one step
        index=idx if config.step_policy.adaptive else idx + 1,
        last_wheels=(command.wheel_left_rad_per_step, command.wheel_right_rad_per_step),
        status=status,
        sequence=state.sequence + 1,
        consecutive_rejections=rejections,
        hold_reason=None,
    )
    out = TrackerOutput(
        new_state.sequence,
        est,
        slip,
        err,
        command,
        idx,
        reference,
        replanned,
        status,
        new_plan,
        check,
        tuple(faults),
    )
    return new_state, out


__all__ = [
    "OPEN_STATUSES",
    "STOP",
    "Fault",
    "FaultKind",
    "FilterConfig",
    "GateConfig",
    "ReplanPolicy",
    "StepPolicy",
    "TrackerConfig",
    "TrackerOutput",
    "TrackerState",
    "clamp",
    "pose_error",
    "reference_error",
    "relocalise",
    "start",
    "step",
    "warm_start",
]
