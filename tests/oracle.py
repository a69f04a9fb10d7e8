"""The independent test oracle: every plan re-simulated without ``planner/``'s own code.

It shares no code with ``planner/``: it integrates the unicycle ODE ``x' = v cos th,
y' = v sin th, th' = omega`` over each step in closed form (checked against
``scipy.integrate.solve_ivp`` in tests/planner/planning/test_planning.py), recomputes the wheel
speeds from the inverse kinematics of docs/model.md, and works out the roadway coordinates from
the roadway's point and heading. The planning, baseline and diagnosis tests use it.

On a roadway with bends it reads only the centre line's data (start, heading, and each element's
length, radius and hand) and never calls ``planner``'s centre-line code: ``OracleLine`` lays the
elements end to end with its own closed forms (a straight ``p0 + u t0``; an arc about its centre
``c = p0 + n0 / kappa``, ``p(u) = c - n(h0 + kappa u) / kappa``), samples the extended line
every ``SAMPLE_SPACING_M``, takes the nearest sample of each point and refines it by bisection of
the foot condition ``(p - c(s)) . t(s) = 0`` between the two neighbouring samples; ``d`` is then
``(p - c(s)) . n(s)``. Within ``ROAD_TOL_M`` of the exact (s, d) for points whose ``|d|`` is
below half the smallest radius (the nearest sample then lies within half a spacing of the foot,
so the bracket holds it, and the foot condition is monotone there).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from planner.model.errors import Relaxation
from planner.model.plan import Plan
from planner.model.problem import PlanRequest
from planner.model.roadway import Roadway

BOUND_TOL = 1e-7
"""[m/step, rad/step] IPOPT relaxes simple bounds by ``bound_relax_factor`` = 1e-8 and
converges to ``tol`` = 1e-8; a plan may touch a limit within a few times that, never more."""
WHEEL_REL_TOL = 1e-6
"""Relative tolerance of the wheel-speed limit (a general constraint, converged to 1e-8)."""
TERMINAL_TOL = 1e-6
"""[m, rad] margin on the terminal tolerances (the NLP meets them to ~1e-8)."""
POSE_TOL_M = 1e-6
"""[m] the plan's poses against the re-simulated ones."""
HEAD_SAMPLES_PER_STEP = 50
"""Dense sub-poses per step at which the head's side of the centre line is checked."""
SAMPLE_SPACING_M = 0.05
"""[m] chainage spacing of the oracle's samples of a centre line with bends."""
EXTENSION_M = 100.0
"""[m] how far the straight extensions behind the start and past the end are sampled."""
ROAD_TOL_M = 1e-9
"""[m] the oracle's (s, d) on a roadway with bends against the exact ones: the bisection runs to
a bracket of 1e-13 m, the joints of the closed-form elements carry rounding of 1e-14 m per
element, and the foot condition is met to a few 1e-14 m at |d| of a few metres."""
_BISECTIONS = 64


# --- the independent oracle ------------------------------------------------------------------


def exact_arc(
    x: np.ndarray, y: np.ndarray, th: np.ndarray, v: np.ndarray, w: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed-form solution of the unicycle ODE over one step of constant (v, w).

    With radius R = v/w: x' = x + R(sin(th + w) - sin th), y' = y - R(cos(th + w) - cos th).
    For |w| < 1e-6 the second-order expansion x' = x + v(cos th - (w/2) sin th) is used (its
    error v w^2 / 6 < 1e-12 m); above it the cancellation error is R * 1e-16 < 1e-9 m.
    """
    x, y, th, v, w = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (x, y, th, v, w)))
    small = np.abs(w) < 1e-6
    w_safe = np.where(small, 1.0, w)
    radius = v / w_safe
    dx = np.where(
        small,
        v * (np.cos(th) - 0.5 * w * np.sin(th)),
        radius * (np.sin(th + w) - np.sin(th)),
    )
    dy = np.where(
        small,
        v * (np.sin(th) + 0.5 * w * np.cos(th)),
        -radius * (np.cos(th + w) - np.cos(th)),
    )
    return x + dx, y + dy, th + w


@dataclass(frozen=True)
class Resim:
    """A plan re-simulated by the oracle."""

    poses: np.ndarray
    """(n+1, 3) poses of P, start included, transition and follow-on (mine frame)."""
    n_transition: int
    road_end: tuple[float, float, float]
    """(s [m], d [m], heading error [rad]) of P at the end of the transition."""
    head_clearance_m: float
    """Least clearance of the head on its starting side along the transition (negative:
    crossed), from HEAD_SAMPLES_PER_STEP sub-poses per step; +inf without transition."""


def resimulate(start: tuple[float, float, float], v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Poses (n+1, 3) after each step of controls (v[k], w[k]), start included."""
    poses = np.empty((v.size + 1, 3))
    poses[0] = start
    for k in range(v.size):
        poses[k + 1] = np.array(exact_arc(*poses[k], v[k], w[k]))
    return poses


class OracleLine:
    """A roadway's centre line with bends, rebuilt from its data with the oracle's own formulas.

    Pieces ``(s0, x0, y0, h0, kappa)``: the backward extension (a straight ending at the start,
    for ``s < 0``), each element in order, and the forward extension (a straight from the end).
    """

    def __init__(self, roadway: Roadway) -> None:
        line = roadway.centre_line
        assert line is not None, "a straight roadway has the closed form of road_coords"
        s, x, y, h = 0.0, line.start_x_m, line.start_y_m, line.heading_rad
        pieces = [(0.0, x, y, h, 0.0)]  # the backward extension, evaluated at s < 0
        radii = []
        for e in line.elements:
            radius = getattr(e, "radius_m", None)
            if radius is None:
                kappa = 0.0
            else:
                kappa = (1.0 if e.direction == "left" else -1.0) / radius
                radii.append(radius)
            pieces.append((s, x, y, h, kappa))
            x, y, h = self._point(x, y, h, kappa, e.length_m)
            s += e.length_m
        pieces.append((s, x, y, h, 0.0))
        self.pieces = np.array(pieces)  # (n + 2, 5)
        self.length_m = s
        self.min_radius_m = min(radii, default=math.inf)
        samples = np.arange(-EXTENSION_M, s + EXTENSION_M, SAMPLE_SPACING_M)
        self.sample_s = samples
        self._tree = cKDTree(np.stack(self.at(samples)[:2], axis=-1))

    @staticmethod
    def _point(x0: float, y0: float, h0: float, kappa: float, u: float) -> tuple[float, ...]:
        if kappa == 0.0:
            return x0 + u * math.cos(h0), y0 + u * math.sin(h0), h0
        h = h0 + kappa * u  # about the centre c = p0 + n(h0) / kappa, n(h) = (-sin h, cos h)
        cx, cy = x0 - math.sin(h0) / kappa, y0 + math.cos(h0) / kappa
        return cx + math.sin(h) / kappa, cy - math.cos(h) / kappa, h

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, tangent heading) of the centre line at chainages ``s`` (extensions included)."""
        s = np.asarray(s, dtype=float)
        n = self.pieces.shape[0]
        idx = np.clip(np.searchsorted(self.pieces[1:-1, 0], s, side="right"), 1, n - 2)
        idx = np.where(s < 0.0, 0, np.where(s >= self.length_m, n - 1, idx))
        s0, x0, y0, h0, k = (self.pieces[idx, j] for j in range(5))
        u = s - s0
        arc = k != 0.0
        k_safe = np.where(arc, k, 1.0)
        h = h0 + k * u
        cx, cy = x0 - np.sin(h0) / k_safe, y0 + np.cos(h0) / k_safe
        x = np.where(arc, cx + np.sin(h) / k_safe, x0 + u * np.cos(h0))
        y = np.where(arc, cy - np.cos(h) / k_safe, y0 + u * np.sin(h0))
        return x, y, h

    def _foot(self, s: np.ndarray, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """``(p - c(s)) . t(s)``: zero at the foot, decreasing through it where |d| < R."""
        x, y, h = self.at(s)
        return (px - x) * np.cos(h) + (py - y) * np.sin(h)

    def road(self, px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(s, d) of mine-frame points: nearest sample, then bisection of the foot condition."""
        px, py = np.broadcast_arrays(np.asarray(px, dtype=float), np.asarray(py, dtype=float))
        flat_x, flat_y = px.ravel(), py.ravel()
        _, i = self._tree.query(np.stack([flat_x, flat_y], axis=-1))
        assert np.all((i > 0) & (i < self.sample_s.size - 1)), "a point beyond the samples"
        lo, hi = self.sample_s[i - 1], self.sample_s[i + 1]
        assert np.all(self._foot(lo, flat_x, flat_y) >= 0.0), "foot not bracketed"
        assert np.all(self._foot(hi, flat_x, flat_y) <= 0.0), "foot not bracketed"
        for _ in range(_BISECTIONS):
            mid = 0.5 * (lo + hi)
            ahead = self._foot(mid, flat_x, flat_y) >= 0.0
            lo, hi = np.where(ahead, mid, lo), np.where(ahead, hi, mid)
        s = 0.5 * (lo + hi)
        x, y, h = self.at(s)
        d = -(flat_x - x) * np.sin(h) + (flat_y - y) * np.cos(h)
        return s.reshape(px.shape), d.reshape(px.shape)

    def tangent(self, s: float) -> float:
        """Tangent heading at chainage ``s`` [rad] (not wrapped)."""
        return float(self.at(np.array(s))[2])


@functools.lru_cache(maxsize=64)
def oracle_line(roadway: Roadway) -> OracleLine:
    """The ``OracleLine`` of a roadway with bends (built once per roadway)."""
    return OracleLine(roadway)


def road_coords(roadway: Roadway, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(s, d) of mine-frame points: from the roadway's point and heading on a straight roadway,
    from ``OracleLine`` on one with bends (within ``ROAD_TOL_M``)."""
    if roadway.centre_line is not None:
        return oracle_line(roadway).road(x, y)
    ex, ey = x - roadway.point_x_m, y - roadway.point_y_m
    c, s = math.cos(roadway.heading_rad), math.sin(roadway.heading_rad)
    return ex * c + ey * s, -ex * s + ey * c


def heading_error(roadway: Roadway, th: float, s: float = 0.0) -> float:
    """Heading relative to the line's tangent at chainage ``s`` (no matter on a straight
    roadway), wrapped to [-pi, pi] [rad]."""
    tangent = roadway.heading_rad
    if roadway.centre_line is not None:
        tangent = oracle_line(roadway).tangent(s)
    return math.remainder(th - tangent, 2.0 * math.pi)


def head_road_d(req: PlanRequest, poses: np.ndarray) -> np.ndarray:
    """Lateral offset d of the head H = P + a (cos th, sin th) at the given poses."""
    a = req.vehicle.reference_from_front_m
    hx = poses[..., 0] + a * np.cos(poses[..., 2])
    hy = poses[..., 1] + a * np.sin(poses[..., 2])
    return road_coords(req.roadway, hx, hy)[1]


def head_clearance(req: PlanRequest, v: np.ndarray, w: np.ndarray) -> float:
    """Least d of the head on the side it starts, over dense sub-poses of every arc [m]."""
    if v.size == 0:
        return math.inf
    step_starts = resimulate(req.start.as_tuple(), v, w)[:-1]
    frac = np.linspace(0.0, 1.0, HEAD_SAMPLES_PER_STEP + 1)
    sx, sy, sth = exact_arc(
        step_starts[:, 0:1],
        step_starts[:, 1:2],
        step_starts[:, 2:3],
        v[:, None] * frac,
        w[:, None] * frac,
    )
    head_d = head_road_d(req, np.stack([sx, sy, sth], axis=-1))
    side = 1.0 if head_d[0, 0] > 0.0 else -1.0
    return float(np.min(side * head_d))


def wheel_rpm(req: PlanRequest, v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wheel speeds [rpm] of per-step controls: docs/model.md's inverse kinematics in SI units.

    wL = (2v - omega B) / (2r(1 - iL)), wR = (2v + omega B) / (2r(1 - iR)), v [m/s], omega
    [rad/s], w [rad/s]; 1 rad/s = 60 / (2 pi) rpm.
    """
    dt = req.limits.step_duration_s
    B, r = req.vehicle.track_gauge_m, req.vehicle.wheel_radius_m
    v_si, w_si = v / dt, w / dt
    left = (2.0 * v_si - w_si * B) / (2.0 * r * (1.0 - req.slip.left))
    right = (2.0 * v_si + w_si * B) / (2.0 * r * (1.0 - req.slip.right))
    to_rpm = 60.0 / (2.0 * math.pi)
    return left * to_rpm, right * to_rpm


def follow_on_bounds(req: PlanRequest) -> tuple[float, float]:
    """(|d| [m], |heading error| [rad]) every follow-on pose stays within.

    The transition ends within the terminal tolerances; the first follow-on step removes the
    residual heading, moving d by at most ``v sin(tol / 2)``; on a bend every later step turns
    with the line, and a step that meets a change of curvature (a tangent point) part-way may
    end off the line by at most one step's deviation ``kappa v^2 / 2`` and its heading by
    ``kappa v`` (``kappa`` the largest curvature, ``v`` the longest step). Nothing accumulates:
    a plan that keeps driving along a heading error drifts out of these bounds.
    """
    rq, lim, road = req.requirements, req.limits, req.roadway
    kappa = 0.0 if road.centre_line is None else 1.0 / oracle_line(road).min_radius_m
    v = lim.max_step_m
    lat = rq.terminal_lateral_tol_m + v * math.sin(rq.terminal_heading_tol_rad / 2.0)
    lat += kappa * v**2 / 2.0 + TERMINAL_TOL
    head = rq.terminal_heading_tol_rad + kappa * v + TERMINAL_TOL
    return lat, head


def check_plan(p: Plan, *, step_cap: int | None = None, requirements: bool = True) -> Resim:
    """Assert that a plan meets every limit, and (``requirements``) every requirement of its
    request, by re-simulating it with the oracle; return the re-simulation.

    ``step_cap`` replaces ``limits.max_steps`` as the bound on the transition steps (the
    baselines may take more); ``requirements=False`` skips the head-crossing, along-line and
    constant-control requirements, which the baselines ignore by design.
    """
    req, lim, veh, road = p.request, p.request.limits, p.request.vehicle, p.request.roadway
    sections = [s.section for s in p.steps]
    n_tr = sections.count("transition")
    assert sections == ["transition"] * n_tr + ["follow_on"] * req.follow_on_steps
    assert [s.index for s in p.steps] == list(range(1, len(p.steps) + 1))
    assert n_tr <= (lim.max_steps if step_cap is None else step_cap)
    assert p.metrics.transition_steps == n_tr

    v, w = p.v, p.omega
    # limits, on every step the machine drives (transition and follow-on)
    assert np.all(v >= lim.min_step_m - BOUND_TOL), v.min()
    assert np.all(v <= lim.max_step_m + BOUND_TOL), v.max()
    assert np.all(np.abs(w) <= lim.max_turn_rad_per_step + BOUND_TOL), np.abs(w).max()
    if v.size > 1:
        change = np.abs(np.diff(w))
        assert np.all(change <= lim.max_turn_change_rad_per_step + BOUND_TOL), change.max()
    left, right = wheel_rpm(req, v, w)
    limit = veh.max_wheel_speed_rpm * (1.0 + WHEEL_REL_TOL)
    assert np.all(np.abs(left) <= limit) and np.all(np.abs(right) <= limit), (left, right)
    reported = np.array([(s.wheel_speeds.left_rpm, s.wheel_speeds.right_rpm) for s in p.steps])
    if v.size:
        np.testing.assert_allclose(reported, np.stack([left, right], axis=1), rtol=1e-9)

    # poses, head and rear points against the re-simulation
    poses = resimulate(req.start.as_tuple(), v, w)
    plan_poses = np.array([s.pose.as_tuple() for s in p.steps]).reshape(-1, 3)
    np.testing.assert_allclose(plan_poses[:, :2], poses[1:, :2], rtol=0.0, atol=POSE_TOL_M)
    dth = np.mod(plan_poses[:, 2] - poses[1:, 2] + math.pi, 2.0 * math.pi) - math.pi
    np.testing.assert_allclose(dth, 0.0, atol=1e-9)
    a, rear = veh.reference_from_front_m, veh.length_m - veh.reference_from_front_m
    u = np.stack([np.cos(poses[1:, 2]), np.sin(poses[1:, 2])], axis=1)
    heads = np.array([s.head for s in p.steps]).reshape(-1, 2)
    rears = np.array([s.rear for s in p.steps]).reshape(-1, 2)
    np.testing.assert_allclose(heads, poses[1:, :2] + a * u, rtol=0.0, atol=POSE_TOL_M)
    np.testing.assert_allclose(rears, poses[1:, :2] - rear * u, rtol=0.0, atol=POSE_TOL_M)

    # terminal conditions at the end of the transition
    end = poses[n_tr]
    s_end, d_end = (float(c) for c in road_coords(road, end[0], end[1]))
    th_end = heading_error(road, float(end[2]), s_end)
    rq = req.requirements
    assert abs(d_end) <= rq.terminal_lateral_tol_m + TERMINAL_TOL, d_end
    assert abs(th_end) <= rq.terminal_heading_tol_rad + TERMINAL_TOL, math.degrees(th_end)

    # the follow-on steps drive along the line (round a bend: turning with it)
    if req.follow_on_steps:
        lat_bound, head_bound = follow_on_bounds(req)
        follow = poses[n_tr + 1 :]
        s_f, d_f = road_coords(road, follow[:, 0], follow[:, 1])
        th_f = np.array(
            [heading_error(road, float(q[2]), float(s)) for q, s in zip(follow, s_f, strict=True)]
        )
        assert np.all(np.abs(d_f) <= lat_bound), (np.abs(d_f).max(), lat_bound)
        assert np.all(np.abs(th_f) <= head_bound), (np.degrees(np.abs(th_f).max()), head_bound)

    v_tr, w_tr = v[:n_tr], w[:n_tr]
    clearance = head_clearance(req, v_tr, w_tr)
    if requirements:
        if not rq.head_may_cross_centre_line:
            # The NLP keeps 1 mm clearance at 5 sub-poses per step; between them the head's d
            # dips by at most (|v w| + a w^2) / (8 * 5^2) < 2e-4 m, so it never reaches 0.
            assert clearance >= 0.0, clearance
        if rq.final_along_min_m is not None:
            assert s_end >= rq.final_along_min_m - TERMINAL_TOL, s_end
        if rq.final_along_max_m is not None:
            assert s_end <= rq.final_along_max_m + TERMINAL_TOL, s_end
        if rq.constant_controls and n_tr > 1:
            assert np.ptp(v_tr) <= 1e-6 and np.ptp(w_tr) <= 1e-7, (v_tr, w_tr)

    # the metrics agree with the re-simulation
    m = p.metrics
    assert m.final_lateral_error_m == pytest.approx(abs(d_end), abs=1e-9)
    assert m.final_heading_error_rad == pytest.approx(abs(th_end), abs=1e-9)
    assert m.max_step_m == pytest.approx(float(v.max()) if v.size else 0.0, abs=1e-12)
    if abs(clearance) > 1e-3:  # the planner samples the head more coarsely; skip grazing cases
        assert m.head_crossed_centre_line == (clearance < 0.0)
    assert m.derived_area_m2 >= 0.0
    assert m.overcut_left_m2 + m.overcut_right_m2 == pytest.approx(m.derived_area_m2, abs=1e-6)
    assert m.swept_area_m2 >= veh.length_m * veh.width_m * (1.0 - 1e-9)
    return Resim(poses, n_tr, (s_end, d_end, th_end), clearance)


def relaxed(req: PlanRequest, relaxation: Relaxation) -> PlanRequest:
    """``req`` with one named relaxation applied (tolerances with a 1 % margin, since the
    reported value is rounded; along-line bounds with 1 cm)."""
    field, value = relaxation.requirement, relaxation.feasible_from
    assert value is not None
    rq, lim = req.requirements, req.limits
    if field == "limits.max_steps":
        return replace(req, limits=replace(lim, max_steps=int(value)))
    changes: dict[str, object] = {
        "requirements.terminal_lateral_tol_m": {"terminal_lateral_tol_m": 1.01 * float(value)},
        "requirements.terminal_heading_tol_deg": {
            "terminal_heading_tol_rad": math.radians(1.01 * float(value))
        },
        "requirements.final_along_max_m": {"final_along_max_m": float(value) + 0.01},
        "requirements.final_along_min_m": {"final_along_min_m": float(value) - 0.01},
        "requirements.constant_controls": {"constant_controls": bool(value)},
        "requirements.head_may_cross_centre_line": {"head_may_cross_centre_line": bool(value)},
    }[field]
    assert isinstance(changes, dict)
    return replace(req, requirements=replace(rq, **changes))
