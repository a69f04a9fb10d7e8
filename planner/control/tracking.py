"""Online tracking of a plan: filter, sliding-mode control, replanning (the paper's section 4-5).

One tracker serves both the offline simulation and an HTTP tracking session. Its whole state is
a plain ``TrackerState`` (planner/control/state.py: the plan's controls, the filter belief, the
reference index), so a session can be stored after every measurement and resumed exactly, filter
included; what it is told is a ``TrackerConfig`` (planner/control/config.py).

Every step: the UWB pose arrives; the filter predicts with the wheel speeds commanded last step,
the pose is gated (corridor, step length, turn, innovation) and, if it passes, fused
(planner/control/belief.py); a rejected pose leaves the prediction as the estimate. The pose
error against the plan's reference for this step decides whether to replan
(planner/control/replanning.py); the sliding-mode law gives the command, whose wheel speeds use
the estimated slip. What went wrong on the way is listed in ``TrackerOutput.faults``.

Session states (docs/tracking.md, "The session state machine")::

    executing --(plan run through, horizon reached)--> succeeded
    executing --(max_consecutive_rejections rejected poses in a row, a pose outside the
                 corridor plus the margin, or the plan used up and no new plan)--> holding
    holding   --(relocalise: filter re-initialised at a given pose, new plan)--> executing

While holding, every measurement is answered with zero wheel speeds and not fused.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike

from planner.control.belief import (
    control_slip,
    fuse,
    gate,
    lateral_sigma,
    predict_pose,
    repair_faults,
)
from planner.control.config import TrackerConfig
from planner.control.law import Command, CommandLimits, pose_in_frame, track
from planner.control.replanning import needs_replan, plan_for, warm_start, with_plan
from planner.control.state import (
    OPEN_STATUSES,
    Fault,
    Status,
    TrackerOutput,
    TrackerState,
)
from planner.estimation.gating import ACCEPTED, MeasurementCheck, corridor_excess_m
from planner.estimation.ukf import UKFState
from planner.model.errors import InvalidParameter, PlannerError
from planner.model.plan import Plan
from planner.model.units import FloatArray, wrap_angle
from planner.model.vehicle import Slip, max_wheel_speed_rad_per_step

STOP = Command(0.0, 0.0, 0.0, 0.0, False)
"""Zero wheel speeds: the command while holding."""


def start(config: TrackerConfig, initial_plan: Plan | None = None) -> tuple[TrackerState, Plan]:
    """A tracker for ``initial_plan`` (planned from the request if not given)."""
    p = initial_plan or plan_for(config, config.request.start.as_tuple(), config.horizon_steps)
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
    return with_plan(state, p, 0), p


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
    while idx < last and pose_in_frame(est, refs[idx + 1])[0] >= 0.0:
        idx += 1
    if idx >= last:
        return idx, refs[-1]
    a, b = refs[idx], refs[idx + 1]
    length = float(np.hypot(*(b[:2] - a[:2])))
    frac = float(np.clip(pose_in_frame(est, a)[0] / length, 0.0, 1.0)) if length > 0 else 0.0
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
    slip = control_slip(config, state.belief_x)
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
        pose_in_frame(est, refs[idx]),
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
    pred = predict_pose(config, state, z)
    check = gate(config, state, z, pred)
    faults: list[Fault] = []
    rejections = 0
    if not check.accepted:
        rejections = state.consecutive_rejections + 1
        faults.append(Fault("measurement-rejected", check.detail or str(check.reason)))
    limit = config.gate.max_consecutive_rejections
    if check.hold or rejections >= limit:
        why = check.detail if check.hold else f"{rejections} rejected poses in a row"
        if pred is not None:  # hold on the prediction: where the machine stops
            _, _, _, state = fuse(config, state, z, pred, False)
        return _standing(config, state, "holding", check, faults, rejections, why)
    if pred is None and not check.accepted:
        # no estimate yet to drive on: stand still until a plausible first pose
        return _standing(config, state, "executing", check, faults, rejections, None)
    est, slip, belief, fused = fuse(config, state, z, pred, check.accepted)
    faults += repair_faults(state, fused)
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
    est, slip, belief, state = fuse(config, state, z, None, True)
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
    err = pose_in_frame(est, refs[min(idx, len(refs) - 1)])
    if force_replan or idx >= len(state.plan_v) or needs_replan(config, state, err):
        try:
            remaining = max(config.horizon_steps - state.steps_driven, 1)
            new_plan = plan_for(config, est, remaining, warm_start(state), online=True)
        except PlannerError as exc:
            faults.append(Fault("replan-failed", f"{type(exc).__name__}: {exc}"))
        if new_plan is not None:
            replanned = True
            state = with_plan(state, new_plan, state.replans + 1)
            refs, idx = state.reference_poses, 0
            err = pose_in_frame(est, refs[0])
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
    err = pose_in_frame(est, reference)
    # the lateral offset a full step would reach if the heading error stayed, plus 1 sigma
    ahead = abs(float(err[1] + lim.max_step_m * math.sin(err[2])))
    cap = _step_cap(config, ahead + lateral_sigma(config, belief))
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
