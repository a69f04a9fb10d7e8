"""The tracker's estimate of the pose: predict from the last command, gate, fuse.

Every step the filter predicts with the wheel speeds commanded last step (``predict_pose``); the
measurement is gated against that prediction (``gate``: planner/estimation/gating.py) and, if it
passes, fused (``fuse``: the SVD-UKF update, or, with ``filter="none"``, the raw measurement is
the estimate); a rejected pose leaves the prediction. The slip the controller converts its
command with is the estimated one (``control_slip``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from planner.control.config import TrackerConfig
from planner.control.state import Fault, TrackerState
from planner.estimation import model as em
from planner.estimation.gating import MeasurementCheck, check_first, check_step
from planner.estimation.ukf import (
    Innovation,
    UKFState,
    condition,
    innovation,
    predict,
    repair_floor,
)
from planner.model.errors import FilterDiverged
from planner.model.units import FloatArray
from planner.model.vehicle import Slip

MAX_CONTROL_SLIP = 0.9
"""[1] The estimated slip a command is converted with is clipped to [0, this]."""


def control_slip(config: TrackerConfig, belief_x: Sequence[float] | FloatArray | None) -> Slip:
    """The slip a command is converted to wheel speeds with: the known slip when given, else
    the filter's estimated mean slip of each track (clipped to [0, ``MAX_CONTROL_SLIP``]), else
    (no filter, or no estimate yet) the request's nominal slip."""
    if config.known_slip is not None:
        return config.known_slip
    if config.filter.kind == "none" or belief_x is None:
        return config.request.slip
    left, right = belief_x[em.SLIP_LEFT], belief_x[em.SLIP_RIGHT]
    return Slip(
        float(np.clip(left, 0.0, MAX_CONTROL_SLIP)), float(np.clip(right, 0.0, MAX_CONTROL_SLIP))
    )


def with_belief(state: TrackerState, belief: UKFState | None) -> TrackerState:
    if belief is None:
        return state
    return replace(
        state,
        belief_x=tuple(float(x) for x in belief.x),
        belief_cov=tuple(tuple(float(x) for x in r) for r in belief.P),
        repairs=belief.repairs,
        symmetrisations=belief.symmetrisations,
    )


@dataclass(frozen=True)
class Prediction:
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
        em.uniform_variance(fc.slip_low, fc.slip_high)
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


def predict_pose(config: TrackerConfig, state: TrackerState, z: FloatArray) -> Prediction | None:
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
        return Prediction(pose, pose_cov + R, pose_cov=pose_cov)
    if state.belief_x is None or state.belief_cov is None:
        return None
    belief = UKFState(
        np.array(state.belief_x), np.array(state.belief_cov), state.repairs, state.symmetrisations
    )
    Q, R = _noise(config, belief.x, state.last_wheels)
    prior = predict(belief, em.fx, Q, em.ROADHEADER_UKF, *state.last_wheels, config.request.vehicle)
    inn = innovation(prior, z, em.hx, R, em.ROADHEADER_UKF)
    floor = repair_floor(Q, em.ROADHEADER_UKF)
    return Prediction(prior.x[:3].copy(), inn.S, prior, inn, floor)


def gate(
    config: TrackerConfig, state: TrackerState, z: FloatArray, pred: Prediction | None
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


def fuse(
    config: TrackerConfig,
    state: TrackerState,
    z: FloatArray,
    pred: Prediction | None,
    accepted: bool,
) -> tuple[FloatArray, Slip, UKFState | None, TrackerState]:
    """(pose estimate, slip for control, new belief, state with the estimate stored).

    An accepted pose is fused (or, without a filter, taken); a rejected one leaves the
    prediction. ``pred`` is None only for an accepted first pose.
    """
    fc = config.filter
    if fc.kind == "none":
        slip = control_slip(config, None)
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
    return x[:3].copy(), control_slip(config, x), belief, with_belief(state, belief)


def repair_faults(before: TrackerState, after: TrackerState) -> list[Fault]:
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


def lateral_sigma(config: TrackerConfig, belief: UKFState | None) -> float:
    """1-sigma uncertainty of the estimate across the roadway [m] (0 without a filter).

    Across means along the centre line's left normal at the estimate's chainage: on a bend the
    normal turns with the tangent (on a straight roadway it is ``Roadway.normal``, the same
    numbers bit for bit).
    """
    if belief is None:
        return 0.0
    road = config.request.roadway
    if road.centre_line is None:
        n = road.normal
    else:
        s = float(road.to_road(belief.x[:2])[0])
        h = float(road.tangent_heading_at(s))
        n = np.array([-math.sin(h), math.cos(h)])
    return math.sqrt(max(float(n @ belief.P[:2, :2] @ n), 0.0))
