"""Warm replans: a previous plan's controls, corrected onto the new start without a solve.

A replan starts part-way along a previous plan, a little off its path (the tracker replans when
the estimate drifts). The steps still to drive (``WarmStart``: the rest of its transition, then
its follow-on steps, truncated or padded to the step count the cold search solves first) miss
the terminal tolerances by about the start's offset, and they are an optimum of a neighbouring
problem. ``corrected`` moves them, by the least change in scaled controls, until the end pose
lies on the line (a Gauss-Newton step on the end offset, whose gradient is the arc rollout's,
``refine.ControlProblem.end_offset``; the end heading is linear in the turns), while every linear
limit the previous plan touches is held where it is (an active set, as refine.py keeps one).
The search (planner/planning/search.py) takes the result only when it verifies and cuts
nothing. When its corners show a cut, ``cleared`` moves it again, by a least-change sequential
QP that keeps every body corner inside the corridor (or, where the start footprint sticks out
of it, inside that footprint), and the search takes that when it verifies and cuts nothing;
otherwise a warm NLP solve follows, then the cold search (docs/model.md, "Warm replans").

Straight roadways only (the end offset's gradient is the straight line's); on a roadway with
bends or with keep-out zones near the plan the warm NLP solve runs directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from planner.model.errors import InvalidParameter
from planner.model.plan import Plan
from planner.model.problem import PlanRequest
from planner.model.units import FloatArray
from planner.planning.geometry import DEFAULT_SAMPLES_PER_STEP
from planner.planning.nlp import get_nlp
from planner.planning.refine import ControlProblem
from planner.planning.swept_pieces import INSIDE_TOL_M

CORRECTION_STEPS = 4
"""Gauss-Newton steps of ``corrected`` (each one linear solve of 2n unknowns)."""
ACTIVE_SETS = 4
"""Times a step may add the linear limits it would break to the held set and start again."""
TARGET_SHARE = 0.5
"""The corrected end pose lies within this share of the terminal tolerances (a margin for the
re-simulated check, which allows 1e-6 beyond them)."""
ACTIVE_TOL = 1e-7
"""A linear limit within this [m/step or rad/step, as its row] of its bound is held."""
CUTS_NOTHING_M2 = 1e-7
"""A corrected plan is the answer only when its exact derived area is below this [m^2]: it
cuts nothing, so no cold plan of the same step count has less area by more than this (a
corrected plan that cuts a sliver may be beaten by the NLP, which then runs)."""
CLEAR_STEPS = 4
"""Sequential QP steps of ``cleared`` (each one dense QP of 2n unknowns, DAQP)."""
NEAR_EDGE_M = 0.02
"""A body corner within this of the corridor's edge [m] gets a row in ``cleared``'s QP."""
CLEAR_MARGIN_M = 1e-3
"""``cleared``'s QP keeps its corner rows this far inside the corridor or the start footprint
[m] (the linearisation's error over a step is far smaller)."""
LINEAR_MARGIN = 2e-6
"""... and its linear limits this far inside their bounds [m/step or rad/step] (DAQP meets a
row to ~1e-6; the check allows 1e-7 beyond it)."""
ROW_REACH = 0.25
"""A linear limit enters ``cleared``'s QP when a step of this size (scaled controls) can reach
it; one the step breaks anyway enters on the next active-set round."""


@dataclass(frozen=True)
class WarmStart:
    """A previous plan's controls from where the machine is now: the warm start of a replan.

    The replan starts part-way along the previous plan; the steps still to drive (the rest of
    its transition, then its follow-on steps) are the initial guess of the new solve, truncated
    or padded to its step count (docs/model.md, "Warm replans"). Mine frame, like ``Plan.v``.
    """

    v: tuple[float, ...]
    """Step lengths still to drive [m/step]."""
    omega: tuple[float, ...]
    """Turns still to drive [rad/step]."""

    def __post_init__(self) -> None:
        if len(self.v) != len(self.omega):
            raise InvalidParameter("warm_start", "v and omega must have the same length")
        if not all(math.isfinite(x) for x in (*self.v, *self.omega)):
            raise InvalidParameter("warm_start", "the controls must be finite")

    @classmethod
    def from_plan(cls, previous: Plan, steps_done: int = 0) -> WarmStart:
        """The warm start of a replan after ``steps_done`` steps of ``previous``."""
        return cls(
            tuple(float(x) for x in previous.v[steps_done:]),
            tuple(float(x) for x in previous.omega[steps_done:]),
        )


def corrected(
    request: PlanRequest, v: FloatArray, omega: FloatArray
) -> tuple[FloatArray, FloatArray] | None:
    """Transition controls near ``(v, omega)`` (mine frame, shape (n,)) whose end pose meets
    the terminal tolerances, every linear limit they touch held; None when none was found
    within ``CORRECTION_STEPS`` (or the roadway bends). Not verified: the caller re-simulates
    and checks them (``planning.violations``)."""
    if request.roadway.has_bends or v.size == 0:
        return None
    n = v.size
    prob = ControlProblem(request, n)
    req = request.requirements
    lat_tol = TARGET_SHARE * req.terminal_lateral_tol_m
    head_tol = TARGET_SHARE * req.terminal_heading_tol_rad
    x = np.concatenate([v, omega]).astype(float)
    scale = prob.scale
    heading = np.concatenate([np.zeros(n), np.ones(n)])  # the end heading is th0 + sum(omega)
    targeted = np.all(np.abs(prob.a_lin) == heading, axis=1)  # its tolerance rows: the goal's
    # the limits the previous plan touches
    held = (prob.a_lin @ x - prob.b_lin >= -ACTIVE_TOL) & ~targeted
    for _ in range(CORRECTION_STEPS):
        d, grad = prob.end_offset(x)
        th = prob.th0 + float(np.sum(x[n:]))
        goal = np.array([np.clip(d, -lat_tol, lat_tol) - d, np.clip(th, -head_tol, head_tol) - th])
        if not goal.any():
            return x[:n], x[n:]
        for _ in range(ACTIVE_SETS):
            # least change in scaled controls z = x / scale: [J; A_held] dz = [goal; 0]
            rows = np.vstack([grad, heading, prob.a_lin[held]]) * scale[None, :]
            rhs = np.concatenate([goal, np.zeros(int(held.sum()))])
            dz, *_ = np.linalg.lstsq(rows, rhs, rcond=None)
            if not np.allclose(rows[:2] @ dz, goal, rtol=0.0, atol=1e-12):
                return None  # the held limits leave no room to reach the line
            trial = x + dz * scale
            # a held row keeps its value (IPOPT may leave one ~1e-8 past its bound, which the
            # check allows); any other row must stay within its bound
            broken = (prob.a_lin @ trial - prob.b_lin > 0.0) & ~held
            if not broken.any():
                break
            held |= broken
        else:
            return None
        x = trial
    d, _ = prob.end_offset(x)
    th = prob.th0 + float(np.sum(x[n:]))
    if abs(d) > req.terminal_lateral_tol_m or abs(th) > req.terminal_heading_tol_rad:
        return None
    return x[:n], x[n:]


def cleared(
    request: PlanRequest, v: FloatArray, omega: FloatArray
) -> tuple[FloatArray, FloatArray] | None:
    """Transition controls near ``(v, omega)`` (mine frame, shape (n,)) that keep every body
    corner inside the corridor, or inside the start footprint (already excavated) where that
    sticks out of the corridor, and meet the terminal tolerances and every linear limit; None
    when ``CLEAR_STEPS`` least-change QP steps find none (or the roadway bends).

    Each step linearises the corners' positions at every sub-pose (CasADi's Jacobian of the
    arc rollout, ``DEFAULT_SAMPLES_PER_STEP`` sub-poses a step, in the start's body frame) and
    the end offset, and solves the least change in scaled controls that keeps, with
    ``CLEAR_MARGIN_M``:

    - a corner near the corridor's edge and outside the start footprint inside the corridor;
    - a corner inside the start footprint and near the edge, and the corner that follows one
      outside the corridor inside the start footprint (so that its track from there stays in
      ground already cut until it is back in the corridor);

    with the end offset within 45 % of its tolerance and the linear limits within their
    bounds. A sufficient condition for cutting nothing, not a proof: the caller scores the
    result exactly and verifies it (``planning.violations``; the follow-on steps and the
    head's crossing are checked there, not here).
    """
    if request.roadway.has_bends or v.size == 0:
        return None
    n = v.size
    prob = ControlProblem(request, n)
    veh, hw = request.vehicle, request.roadway.half_width_m
    front, rear, half = veh.reference_from_front_m, veh.rear_from_reference_m, veh.width_m / 2.0
    lat_tol = TARGET_SHARE * request.requirements.terminal_lateral_tol_m
    c0, s0 = math.cos(prob.th0), math.sin(prob.th0)
    # the start footprint's corners, in the order of vehicle.CORNERS: out of the corridor?
    start_x = np.array([front, -rear, -rear, front])
    start_y = np.array([half, half, -half, -half])
    start_out = np.abs(prob.d0 + start_x * s0 + start_y * c0) - hw > 0.0
    x = np.concatenate([v, omega]).astype(float)
    scale = prob.scale
    for _ in range(CLEAR_STEPS + 1):
        xs, ys, jx, jy = corner_tracks(n, x, front, rear, half)
        d_road = prob.d0 + xs * s0 + ys * c0  # lateral offset in the road frame
        j_road = jx * s0 + jy * c0
        out = np.abs(d_road) - hw
        tol = INSIDE_TOL_M
        in_start = (xs >= -rear - tol) & (xs <= front + tol) & (np.abs(ys) <= half + tol)
        near = out > -NEAR_EDGE_M
        # a corner whose predecessor (the same corner one sub-pose back) is out of the
        # corridor inside the start footprint
        follows_out = np.concatenate([start_out, (out[:-4] > 0.0) & in_start[:-4]])
        road_rows = near & ~in_start
        start_rows = (xs <= front) & ((in_start & near) | follows_out)
        d_end, g_end = prob.end_offset(x)
        slack = prob.b_lin - prob.a_lin @ x
        if (
            not np.any(out[~in_start] > 0.0)
            and not np.any((np.abs(ys) > half + tol)[start_rows] | (xs < -rear - tol)[start_rows])
            and abs(d_end) <= lat_tol
            and np.all(slack >= -1e-8)
        ):
            return x[:n], x[n:]
        dz = _least_change(
            prob, scale, slack, d_end, g_end, lat_tol,
            corner_rows=(j_road[road_rows], d_road[road_rows], hw),
            start_rows=(jy[start_rows], ys[start_rows], jx[start_rows], xs[start_rows], half, rear),
        )  # fmt: skip
        if dz is None:
            return None
        x = x + dz * scale
    return None


def _least_change(
    prob: ControlProblem,
    scale: FloatArray,
    slack: FloatArray,
    d_end: float,
    g_end: FloatArray,
    lat_tol: float,
    corner_rows: tuple[FloatArray, FloatArray, float],
    start_rows: tuple[FloatArray, FloatArray, FloatArray, FloatArray, float, float],
) -> FloatArray | None:
    """One QP step of ``cleared``: the least scaled change ``dz`` (None: no such step) that
    meets the linearised rows. Linear limits a step of ``ROW_REACH`` can reach enter first;
    any the step breaks anyway enter on the next round (at most ``ACTIVE_SETS`` rounds)."""
    j_road, d_road, hw = corner_rows
    jy, ys, jx, xs, half, rear = start_rows
    m = CLEAR_MARGIN_M
    a_scaled = prob.a_lin * scale[None, :]
    reach = slack / np.maximum(np.linalg.norm(a_scaled, axis=1), 1e-12)
    rows = reach < ROW_REACH
    inf = np.full(ys.size, np.inf)
    fixed_a = np.vstack([g_end[None, :], j_road, jy, jx]) * scale[None, :]
    fixed_lo = np.concatenate(
        [[-0.9 * lat_tol - d_end], -hw + m - d_road, -half + m - ys, -rear + m - xs]
    )
    fixed_hi = np.concatenate([[0.9 * lat_tol - d_end], hw - m - d_road, half - m - ys, inf])
    for _ in range(ACTIVE_SETS):
        a = np.vstack([fixed_a, a_scaled[rows]])
        lo = np.concatenate([fixed_lo, np.full(int(rows.sum()), -np.inf)])
        hi = np.concatenate([fixed_hi, slack[rows] - LINEAR_MARGIN])
        dz = _min_norm_qp(a, lo, hi)
        if dz is None:
            return None
        broken = (a_scaled @ dz > slack) & ~rows
        if not broken.any():
            return dz
        rows |= broken
    return None


def _min_norm_qp(a: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray | None:
    """``argmin |z|^2 s.t. lo <= a z <= hi`` by DAQP (through CasADi), None if it fails."""
    k = a.shape[1]
    qp = ca.conic(
        "cleared_step",
        "daqp",
        {"h": ca.DM.eye(k).sparsity(), "a": ca.DM.ones(*a.shape).sparsity()},
        {"error_on_fail": False},
    )
    sol = qp(h=np.eye(k), g=np.zeros(k), a=a, lba=lo, uba=hi)
    if not qp.stats()["success"]:
        return None
    return np.asarray(sol["x"]).ravel()


def corner_tracks(
    n: int, x: FloatArray, front: float, rear: float, half: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``(xs, ys, d xs/dx, d ys/dx)``: the body corners at sub-poses 1 .. per_step * n of the
    transition controls ``x = (v, omega)``, in the start's body frame (``x`` forward, ``y``
    left), four a sub-pose in the order of ``vehicle.CORNERS``, and their Jacobians (rows); by
    the compiled function the main NLP of n steps carries (``CorrectionNLP.corner_tracks``)."""
    fn = get_nlp(n).corner_tracks
    assert fn is not None  # the "main" variant always has them
    k = 4 * DEFAULT_SAMPLES_PER_STEP * n
    values = np.zeros(2 * k)
    jac = np.zeros((2 * n, 2 * k))  # column-major (2k, 2n) is row-major (2n, 2k)
    args = (np.ascontiguousarray(x, dtype=float), np.array([front, rear, half]))
    buf, run = fn.buffer()  # one work buffer per call: threads may share the function
    # (casadi's stubs ask for a size argument its binding does not take: it reads the buffer's)
    for i, arr in enumerate(args):
        buf.set_arg(i, arr.data)  # type: ignore[call-arg]
    for i, arr in enumerate((values, jac)):
        buf.set_res(i, arr.data)  # type: ignore[call-arg]
    run()
    return values[:k], values[k:], jac.T[:k], jac.T[k:]
