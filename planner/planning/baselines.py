"""Baseline planners a mine engineer might use instead of optimisation.

Both drive full steps forward under the same limits as the optimiser (step length, turn, turn
change, wheel speed) and stop as soon as the terminal tolerances are met; they return the same
``Plan`` type, scored by the same exact metric. They ignore the head-crossing, along-line and
constant-control requirements (the plan's metrics say whether they were met).

- ``arc``: turn toward the line at the full turn rate up to an approach angle, hold it, and
  counter-turn so that a constant-rate arc lands tangentially on the line (a two-arc S-curve).
- ``pure_pursuit``: steer at a look-ahead point on the centre line, the classic path tracker.

Both steer in the roadway frame (offset and heading against the centre line's tangent); on a
bend each step also turns with the line by its curvature times the step (a feed-forward).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from planner.model.plan import Plan, SolverInfo
from planner.model.problem import PlanRequest
from planner.model.units import FloatArray
from planner.model.vehicle import (
    arc_step,
    inverse_kinematics,
    max_wheel_speed_rad_per_step,
    within_wheel_limit,
)
from planner.planning.assemble import make_plan

# (d [m], heading [rad], previous turn [rad/step]) -> wanted turn [rad/step]
Policy = Callable[[float, float, float], float]

FINAL_APPROACH_M = 3.0
"""Near the line the arc heuristic's wanted heading is -d / FINAL_APPROACH_M [rad]."""
STEP_CAP_FACTOR = 4
"""A baseline may take up to this many times the request's step limit before it gives up."""


def _limited_step(request: PlanRequest, turn: float, prev_turn: float) -> tuple[float, float]:
    """Clamp a wanted turn to the turn and turn-change limits; shorten the step if the wheel
    speed limit needs it. Returns (v [m/step], omega [rad/step])."""
    lim = request.limits
    turn = float(
        np.clip(
            turn,
            prev_turn - lim.max_turn_change_rad_per_step,
            prev_turn + lim.max_turn_change_rad_per_step,
        )
    )
    turn = float(np.clip(turn, -lim.max_turn_rad_per_step, lim.max_turn_rad_per_step))
    v = lim.max_step_m
    w_max = max_wheel_speed_rad_per_step(request.vehicle, lim.step_duration_s)
    wl, wr = inverse_kinematics(v, turn, request.vehicle, request.slip)
    v, turn, _, _ = within_wheel_limit(v, turn, float(wl), float(wr), w_max)
    return max(v, lim.min_step_m), turn


def controls(request: PlanRequest, policy: Policy) -> tuple[FloatArray, FloatArray]:
    """Drive a step policy from the start until the terminal tolerances are met (or the cap).

    Returns the transition controls (v [m/step], omega [rad/step]), each of shape (n,).
    """
    req = request.requirements
    pose = np.array(request.start.as_tuple())
    vs: list[float] = []
    ws: list[float] = []
    prev = 0.0
    road = request.roadway
    for _ in range(STEP_CAP_FACTOR * request.limits.max_steps):
        s, d, th = road.pose_to_road(pose)
        if abs(d) <= req.terminal_lateral_tol_m and abs(th) <= req.terminal_heading_tol_rad:
            break
        wanted = policy(float(d), float(th), prev)
        if road.centre_line is not None:  # on a bend, also turn with the line over the step
            wanted += float(road.curvature_at(s)) * request.limits.max_step_m
        v, w = _limited_step(request, wanted, prev)
        pose = arc_step(pose, v, w)
        vs.append(v)
        ws.append(w)
        prev = w
    return np.array(vs), np.array(ws)


def _run(request: PlanRequest, name: str, policy: Policy) -> Plan:
    t0 = time.perf_counter()
    v, omega = controls(request, policy)
    elapsed = (time.perf_counter() - t0) * 1e3
    info = SolverInfo(status="heuristic", iterations=v.size, solve_time_ms=elapsed, candidates=())
    return make_plan(request, v, omega, name, info)


def arc_policy(request: PlanRequest, approach_deg: float = 10.0) -> Policy:
    """Two-arc S-curve policy: turn toward the line, hold ``approach_deg``, counter-turn onto it.

    The heading wanted at offset d is the one from which an arc at half the turn limit lands
    tangentially on the line, ``arccos(1 - |d|/R)`` with ``R = max_step / (turn_max/2)``,
    capped at the approach angle; within the last metres it is proportional to the offset,
    ``|d| / FINAL_APPROACH_M``, so that the discrete steps settle instead of chattering.
    """
    lim = request.limits
    radius = lim.max_step_m / (lim.max_turn_rad_per_step / 2.0)  # [m]
    approach = math.radians(approach_deg)

    def policy(d: float, th: float, prev: float) -> float:
        arc = math.acos(max(0.0, 1.0 - abs(d) / radius))
        wanted = -math.copysign(min(approach, arc, abs(d) / FINAL_APPROACH_M), d)
        # aim for the heading the next step should end with
        return wanted - th

    return policy


def arc_heuristic(request: PlanRequest, approach_deg: float = 10.0) -> Plan:
    """Two-arc S-curve baseline plan (see ``arc_policy``)."""
    return _run(request, "arc", arc_policy(request, approach_deg))


def pure_pursuit(request: PlanRequest, lookahead_m: float = 6.0) -> Plan:
    """Pure pursuit of the point ``lookahead_m`` ahead on the centre line.

    The default 6 m trades convergence (shorter converges faster) against overshoot-driven
    overcut; measured on six off-line starts, 4 m cuts up to 0.35 m^2 more, 10 m needs 60 steps.
    """
    look = lookahead_m
    step = request.limits.max_step_m

    def policy(d: float, th: float, prev: float) -> float:
        alpha = math.atan2(-d, look) - th  # bearing of the target point from the heading
        curvature = 2.0 * math.sin(alpha) / math.hypot(look, d)  # [1/m]
        return curvature * step

    return _run(request, "pure_pursuit", policy)


BASELINES: dict[str, Callable[[PlanRequest], Plan]] = {
    "arc": arc_heuristic,
    "pure_pursuit": pure_pursuit,
}
"""Baseline planners by name, as the HTTP API and the CLI select them."""
