"""Assemble a plan from transition controls and score it exactly: shared by every planner."""

from __future__ import annotations

import math
from functools import partial

import numpy as np
import shapely

from planner.model.plan import Plan, PlanMetrics, PlanStep, SolverInfo, SweptRegion
from planner.model.problem import PlanRequest, Pose
from planner.model.units import FloatArray
from planner.model.vehicle import (
    CORNERS,
    body_points,
    longest_step_m,
    max_wheel_speed_rad_per_step,
    rollout,
    subposes,
    wheel_speeds,
)
from planner.planning.geometry import (
    DEFAULT_SAMPLES_PER_STEP,
    Region,
    area_metrics,
    swept_region,
)


def transition_errors(request: PlanRequest, poses: FloatArray) -> tuple[float, float]:
    """|d| [m] and |heading error| [rad] of the last pose, against the roadway."""
    _, d, th = request.roadway.pose_to_road(poses[-1])
    return abs(float(d)), abs(float(th))


def head_clearance_m(request: PlanRequest, v: FloatArray, omega: FloatArray) -> float:
    """Least lateral clearance of the head H on the side it starts, along every arc [m].

    Negative means the head crossed the centre line by that much. Sampled at
    ``geometry.DEFAULT_SAMPLES_PER_STEP`` sub-poses per step.
    """
    sub = subposes(request.start.as_tuple(), v, omega, DEFAULT_SAMPLES_PER_STEP)
    head_d = request.roadway.to_road(body_points(sub, request.vehicle)["head"])[:, 1]
    side = 1.0 if head_d[0] > 0 or (head_d[0] == 0 and _start_offset(request) >= 0) else -1.0
    return float(np.min(side * head_d))


def _start_offset(request: PlanRequest) -> float:
    return float(request.roadway.to_road(request.start.as_tuple()[:2])[1])


def follow_on_controls(request: PlanRequest, end_pose: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Controls of the follow-on steps: the longest steps the step and wheel-speed limits allow,
    along the line, with the residual heading removed in the first step (it is within the
    terminal tolerance, far inside the turn limit). On a bend every step also turns with the
    centre line: by the tangent's change over the chainage it drives (the curvature times its
    length on an arc; part of that where it crosses a tangent point), and no step is longer than
    ``bend_follow_on_step_m`` allows, so the turn never changes by more than the limit between
    two steps (a step that ends on a tangent point and one that starts on the arc)."""
    k, lim = request.follow_on_steps, request.limits
    omega = np.zeros(k)
    s_end = 0.0
    if k:
        s_end, _, th = (float(c) for c in request.roadway.pose_to_road(end_pose))
        omega[0] = float(np.clip(-th, -lim.max_turn_rad_per_step, lim.max_turn_rad_per_step))
    w_max = max_wheel_speed_rad_per_step(request.vehicle, lim.step_duration_s)
    cap = longest_step_m(omega, request.vehicle, request.slip, w_max)
    v = np.clip(cap, lim.min_step_m, lim.max_step_m)
    if k and request.roadway.centre_line is not None:
        road, turn = request.roadway, lim.max_turn_rad_per_step
        longest = bend_follow_on_step_m(request)
        v = np.minimum(v, longest)
        residual = omega.copy()
        for _ in range(3):  # the turn depends on the step length, the step on the wheel cap
            ends = s_end + np.cumsum(v)
            tangent = road.tangent_heading_at(np.concatenate([[s_end], ends]))
            omega = np.clip(residual + np.diff(tangent), -turn, turn)
            cap = longest_step_m(omega, request.vehicle, request.slip, w_max)
            v = np.minimum(np.clip(cap, lim.min_step_m, lim.max_step_m), longest)
        ends = s_end + np.cumsum(v)
        tangent = road.tangent_heading_at(np.concatenate([[s_end], ends]))
        omega = np.clip(residual + np.diff(tangent), -turn, turn)
    return v, omega


def bend_follow_on_step_m(request: PlanRequest) -> float:
    """The longest follow-on step on a roadway with bends [m]: the centre line's turn over it
    (curvature times length) plus the residual heading (at most the terminal tolerance) stays
    within the turn-change limit, at the smallest radius; never below the minimum step. ``inf``
    on a straight roadway.

    >>> from planner.model.centre_line import ArcElement, CentreLine, LineElement
    >>> from planner.model.problem import Pose
    >>> from planner.model.roadway import Roadway
    >>> line = CentreLine(0.0, 0.0, 0.0, (LineElement(10.0), ArcElement(20.0, 30.0, "right")))
    >>> req = PlanRequest(start=Pose(0.0, 0.5, 0.0), roadway=Roadway.from_centre_line(line))
    >>> round(bend_follow_on_step_m(req), 4)  # (1.5 - 0.2) deg x 30 m
    0.6807
    """
    line = request.roadway.centre_line
    if line is None or not math.isfinite(line.min_radius_m):
        return math.inf
    lim, req = request.limits, request.requirements
    spare = lim.max_turn_change_rad_per_step - req.terminal_heading_tol_rad
    return max(lim.min_step_m, spare * line.min_radius_m)


def plan_controls(
    request: PlanRequest, v: FloatArray, omega: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Every step's controls of a plan whose transition is ``(v, omega)``: the transition,
    then the follow-on steps (``follow_on_controls``)."""
    transition = rollout(request.start.as_tuple(), v, omega)
    fv, fw = follow_on_controls(request, transition[-1])
    return np.concatenate([v, fv]), np.concatenate([omega, fw])


OUTSIDE_M = 1e-9
"""A corner this far [m] outside the corridor and the start footprint proves a cut."""


def corners_cut(request: PlanRequest, v: FloatArray, omega: FloatArray) -> bool | None:
    """Whether the plan with transition controls ``(v, omega)`` (follow-on steps included)
    cuts rock outside the roadway, from its body corners at every sub-pose alone; None when
    the corners cannot tell (and on a roadway with bends).

    False when every corner lies within the straight corridor: then so does the swept region
    (each of its pieces is the convex hull of corners and the reference point, the corridor a
    convex strip), and the plan cuts nothing, exactly. True when a corner lies outside both
    the corridor and the start footprint (by ``OUTSIDE_M``): the body around it cuts.
    """
    if request.roadway.has_bends:
        return None
    all_v, all_w = plan_controls(request, v, omega)
    sub = subposes(request.start.as_tuple(), all_v, all_w, DEFAULT_SAMPLES_PER_STEP)
    points = body_points(sub, request.vehicle)
    corners = np.concatenate([points[name] for name in CORNERS])
    out = np.abs(request.roadway.to_road(corners)[:, 1]) - request.roadway.half_width_m
    if np.all(out <= 0.0):
        return False
    veh = request.vehicle
    x0, y0, th0 = request.start.as_tuple()
    rel = corners - np.array([x0, y0])
    along = rel[:, 0] * math.cos(th0) + rel[:, 1] * math.sin(th0)
    lateral = rel[:, 1] * math.cos(th0) - rel[:, 0] * math.sin(th0)
    beyond_start = np.maximum.reduce(
        [
            along - veh.reference_from_front_m,
            -veh.rear_from_reference_m - along,
            np.abs(lateral) - veh.width_m / 2.0,
        ]
    )
    return True if np.any((out > OUTSIDE_M) & (beyond_start > OUTSIDE_M)) else None


def plan_region(request: PlanRequest, v: FloatArray, omega: FloatArray) -> Region:
    """The exact swept region (mine frame) of the plan whose transition is ``(v, omega)``,
    follow-on steps included: the region ``make_plan`` scores."""
    all_v, all_w = plan_controls(request, np.asarray(v, float), np.asarray(omega, float))
    return swept_region(request.start.as_tuple(), all_v, all_w, request.vehicle)


def keep_out_clearance_m(request: PlanRequest, region: Region) -> float | None:
    """Least distance [m] of ``region`` to any of the request's keep-out zones (0 if it touches
    or enters one); None without zones."""
    if not request.keep_out:
        return None
    return min(float(shapely.distance(region, zone.polygon)) for zone in request.keep_out)


def make_plan(
    request: PlanRequest,
    v: FloatArray,
    omega: FloatArray,
    planner: str,
    solver: SolverInfo,
    region: Region | None = None,
    *,
    within_corridor: bool | None = None,
) -> Plan:
    """Assemble and score a plan from its transition controls (shared by every planner).

    The follow-on steps are appended, poses re-simulated with the exact arc step, wheel speeds
    computed with the request's nominal slip, and every area scored exactly with shapely.
    ``region``, when the caller has it, is ``plan_region`` of the same controls (it is not
    computed twice). When the swept region lies within the corridor (``corners_cut`` is False;
    ``within_corridor``, when the caller has checked it), its derived and overcut areas are
    zero exactly and their overlays are skipped: most plans cut nothing.
    """
    v = np.asarray(v, dtype=float)
    omega = np.asarray(omega, dtype=float)
    transition = rollout(request.start.as_tuple(), v, omega)
    all_v, all_w = plan_controls(request, v, omega)
    poses = rollout(request.start.as_tuple(), all_v, all_w)
    points = body_points(poses, request.vehicle)
    if within_corridor is None:
        within_corridor = corners_cut(request, v, omega) is False
    if region is not None:
        swept = SweptRegion(region)
    elif within_corridor and not request.keep_out:  # nothing to overlay: the region can wait
        swept = SweptRegion(
            compute=partial(swept_region, request.start.as_tuple(), all_v, all_w, request.vehicle)
        )
    else:
        swept = SweptRegion(swept_region(request.start.as_tuple(), all_v, all_w, request.vehicle))
    if within_corridor:
        derived = left = right = 0.0
    else:
        areas = area_metrics(
            swept.region, request.start.as_tuple(), request.roadway, request.vehicle
        )
        derived, left, right = areas.derived_area_m2, areas.overcut_left_m2, areas.overcut_right_m2
    lat, head_err = transition_errors(request, transition)
    dt = request.limits.step_duration_s
    steps = tuple(
        PlanStep(
            index=k + 1,
            section="transition" if k < v.size else "follow_on",
            v_m_per_step=float(all_v[k]),
            turn_rad_per_step=float(all_w[k]),
            pose=Pose(*(float(c) for c in poses[k + 1])),
            head=(float(points["head"][k + 1, 0]), float(points["head"][k + 1, 1])),
            rear=(float(points["rear"][k + 1, 0]), float(points["rear"][k + 1, 1])),
            wheel_speeds=wheel_speeds(all_v[k], all_w[k], request.vehicle, request.slip, dt),
        )
        for k in range(all_v.size)
    )
    metrics = PlanMetrics(
        transition_steps=int(v.size),
        swept=swept,
        derived_area_m2=derived,
        overcut_left_m2=left,
        overcut_right_m2=right,
        max_step_m=float(np.max(all_v)) if all_v.size else 0.0,
        final_lateral_error_m=lat,
        final_heading_error_rad=head_err,
        head_crossed_centre_line=bool(v.size) and head_clearance_m(request, v, omega) < 0.0,
        keep_out_clearance_m=(
            keep_out_clearance_m(request, swept.region) if request.keep_out else None
        ),
    )
    return Plan(request, planner, steps, metrics, solver)
