"""One request's candidate solves: the request in the NLP frame, each solution verified.

The request is mapped into the NLP frame (roadway frame, start at s = 0, mirrored so the start
head is on the d >= 0 side; ``nlp_frame``); candidates are solved with cached solvers
(planner/planning/nlp.py); every solution is re-simulated with the exact arc step and checked
against every limit and requirement (``violations``, keep-out zones included, against the exact
swept region) before it may become a plan, which is then scored by the exact shapely metric.
Which candidates are solved, and which wins, is the search's (planner/planning/search.py); what
an infeasible request needs is the diagnosis's (planner/planning/diagnosis.py).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import cast

import numpy as np
import shapely

from planner.model.plan import Candidate, Plan, SolverInfo
from planner.model.problem import PlanRequest
from planner.model.units import FloatArray
from planner.model.vehicle import (
    inverse_kinematics,
    longest_step_m,
    max_wheel_speed_rad_per_step,
    rollout,
)
from planner.planning.assemble import (
    bend_follow_on_step_m,
    follow_on_controls,
    head_clearance_m,
    make_plan,
    plan_region,
    transition_errors,
)
from planner.planning.baselines import arc_policy, controls
from planner.planning.bend_frame import pieces_in_window
from planner.planning.geometry import Region
from planner.planning.nlp import NLP_SUBSTEPS, SLACK_NAMES, Variant, get_nlp
from planner.planning.nlp_layout import NLPBounds, NLPParams, NLPResult
from planner.planning.nlp_terms import shooting_poses
from planner.planning.zones import ZoneModel, zone_model

AREA_TIE_M2 = 0.01
"""Derived areas closer than this [m^2] are a tie, which the plan with fewer steps wins."""
KEEP_OUT_TOL_M = 1e-3
"""A plan's swept region must keep at least this far [m] from every keep-out zone. The region
(``geometry.swept_region``) joins each corner's positions at consecutive sub-poses by chords,
which lie inside the arc the corner drives by up to its sagitta: under 0.7 mm at the default
limits (3 sub-poses per step, 3 deg per step); so a region this far from a zone keeps the
machine itself out of it."""
SLACK_FEASIBLE = 1e-6
"""An elastic slack below this (in its unit, m or rad) counts as zero: feasible."""
_REACH_MARGIN_M = 1.0
"""How far past the body's reach the centre line's pieces must extend [m]."""


@dataclass(frozen=True)
class NLPFrame:
    """A request mapped into the NLP's frame."""

    params: NLPParams
    bounds: NLPBounds
    mirror: bool
    """True when d and the turns are negated (the start head was right of the line)."""
    s0: float
    """The start's chainage [m]: the NLP frame's origin on the centre line."""
    follow_on_step_m: float
    """Length of the first follow-on step when it does not turn [m] (on a bend the solvers'
    turn change to it includes the tangent's change over that length)."""
    bend: bool
    """Whether the roadway has bends: the ``-bend`` solvers, with the centre line's pieces."""
    zones: ZoneModel | None = None
    """The keep-out zones near the plan as the NLP sees them (the ``-zones`` solvers); None
    when no zone is near enough to touch: then the solvers of a request without zones."""

    def variant(self, kind: Variant) -> Variant:
        """The solver variant of ``kind`` ("main" or "elastic") for this roadway and zones."""
        bend = "-bend" if self.bend else ""
        zones = "-zones" if self.zones is not None else ""
        return cast(Variant, f"{kind}{bend}{zones}")

    @property
    def slack_names(self) -> tuple[str, ...]:
        """The elastic slacks of this frame's requests: ``nlp.SLACK_NAMES``, then those of
        the zone slots in use."""
        return SLACK_NAMES + (self.zones.slack_names if self.zones is not None else ())

    def params_for(
        self,
        request: PlanRequest,
        n: int,
        params: NLPParams | None = None,
        zone_weights: dict[str, float] | None = None,
    ) -> NLPParams:
        """``params`` (default the frame's) with the pieces of the centre line an n-step plan
        can reach, on a roadway with bends, and the zone slots (their slacks weighted by
        ``zone_weights``, default 1), with zones; unchanged otherwise."""
        params = params or self.params
        if self.zones is not None:
            params = replace(params, zones=tuple(self.zones.vector(zone_weights).tolist()))
        if not self.bend:
            return params
        veh, lim = request.vehicle, request.limits
        reach = veh.reference_from_front_m + veh.width_m / 2.0 + _REACH_MARGIN_M
        back = veh.rear_from_reference_m + veh.width_m / 2.0 + _REACH_MARGIN_M
        pieces = pieces_in_window(
            request.roadway, self.s0, back, n * lim.max_step_m + reach, self.mirror
        )
        return replace(params, bend=(*pieces.ravel().tolist(), self.follow_on_step_m))


def nlp_frame(request: PlanRequest) -> NLPFrame:
    """Map a request to the NLP parameters and bounds (see planner/planning/nlp.py)."""
    veh, lim, req, road = request.vehicle, request.limits, request.requirements, request.roadway
    s0, d0, th0 = (float(c) for c in road.pose_to_road(request.start.as_tuple()))
    head_d = d0 + veh.reference_from_front_m * math.sin(th0)
    mirror = head_d < 0.0 or (head_d == 0.0 and d0 < 0.0)
    sign = -1.0 if mirror else 1.0
    slip = request.slip
    slip_l, slip_r = (slip.right, slip.left) if mirror else (slip.left, slip.right)
    params = NLPParams(
        d0=sign * d0,
        th0=sign * th0,
        front=veh.reference_from_front_m,
        rear=veh.rear_from_reference_m,
        half_width=veh.width_m / 2.0,
        gauge=veh.track_gauge_m,
        radius=veh.wheel_radius_m,
        slip_left=slip_l,
        slip_right=slip_r,
        corridor_half_width=road.half_width_m,
    )
    bounds = NLPBounds(
        v_min=lim.min_step_m,
        v_max=lim.max_step_m,
        turn_max=lim.max_turn_rad_per_step,
        turn_change_max=lim.max_turn_change_rad_per_step,
        wheel_max=max_wheel_speed_rad_per_step(veh, lim.step_duration_s),
        lateral_tol=req.terminal_lateral_tol_m,
        heading_tol=req.terminal_heading_tol_rad,
        head_may_cross=req.head_may_cross_centre_line,
        follow_on=request.follow_on_steps > 0,
        along_min=-math.inf if req.final_along_min_m is None else req.final_along_min_m - s0,
        along_max=math.inf if req.final_along_max_m is None else req.final_along_max_m - s0,
        constant_controls=req.constant_controls,
    )
    w_max = max_wheel_speed_rad_per_step(veh, lim.step_duration_s)
    straight_step = longest_step_m(np.zeros(1), veh, slip, w_max)[0]
    follow_on_step = min(
        float(np.clip(straight_step, lim.min_step_m, lim.max_step_m)),
        bend_follow_on_step_m(request),
    )
    zones = zone_model(request, s0, sign, follow_on_step, NLP_SUBSTEPS)
    bend = road.has_bends
    return NLPFrame(params, bounds, mirror, s0, follow_on_step, bend, zones)


def zones_entered(request: PlanRequest, region: Region) -> list[int]:
    """The indices of the keep-out zones ``region`` (a swept region or a footprint, mine frame)
    comes within ``KEEP_OUT_TOL_M`` of: the zones it enters, for the verification."""
    return [
        i
        for i, zone in enumerate(request.keep_out)
        if shapely.dwithin(region, zone.polygon, KEEP_OUT_TOL_M)
    ]


def zone_violations(request: PlanRequest, region: Region) -> list[str]:
    """The keep-out zones ``region`` (a plan's exact swept region) enters, one message each."""
    out = []
    for i in zones_entered(request, region):
        zone = request.keep_out[i]
        area = float(shapely.area(shapely.intersection(region, zone.polygon)))
        if area > 0.0:
            out.append(f'keep_out[{i}] "{zone.name}": the swept region enters it by {area:.4f} m^2')
        else:
            gap = float(shapely.distance(region, zone.polygon))
            out.append(
                f'keep_out[{i}] "{zone.name}": the swept region comes within {gap:.4f} m of it '
                f"(less than the {KEEP_OUT_TOL_M} m the sampled region may miss)"
            )
    return out


def violations(
    request: PlanRequest, v: FloatArray, omega: FloatArray, region: Region | None = None
) -> list[str]:
    """Every limit or requirement the transition controls break, re-simulated exactly.

    An empty list means the controls are a valid plan. Tolerances are those of the NLP solve
    (1e-8 constraint violation) with margin. The keep-out zones are checked against the plan's
    exact swept region, follow-on steps included (``region`` when the caller has it, else
    ``assemble.plan_region``; not computed without zones).
    """
    lim, req, veh = request.limits, request.requirements, request.vehicle
    out: list[str] = []
    if v.size > lim.max_steps:
        out.append(f"limits.max_steps: {v.size} steps > {lim.max_steps}")
    if v.size and (v.min() < lim.min_step_m - 1e-7 or v.max() > lim.max_step_m + 1e-7):
        out.append("limits.max_step_m: a step length is outside [min_step_m, max_step_m]")
    if v.size and np.abs(omega).max() > lim.max_turn_rad_per_step + 1e-7:
        out.append("limits.max_turn_deg_per_step: a turn exceeds the limit")
    poses = rollout(request.start.as_tuple(), v, omega)
    _, follow_w = follow_on_controls(request, poses[-1])
    turns = np.concatenate([omega, follow_w])
    if turns.size > 1 and np.abs(np.diff(turns)).max() > lim.max_turn_change_rad_per_step + 1e-7:
        out.append("limits.max_turn_change_deg_per_step: a turn change exceeds the limit")
    wl, wr = inverse_kinematics(v, omega, veh, request.slip)
    w_max = max_wheel_speed_rad_per_step(veh, lim.step_duration_s)
    if v.size and max(np.abs(wl).max(), np.abs(wr).max()) > w_max * (1 + 1e-6):
        out.append("vehicle.max_wheel_speed_rpm: a wheel speed exceeds the limit")
    lat, head_err = transition_errors(request, poses)
    if lat > req.terminal_lateral_tol_m + 1e-6:
        out.append(f"requirements.terminal_lateral_tol_m: ends {lat:.4f} m off the line")
    if head_err > req.terminal_heading_tol_rad + 1e-6:
        out.append(
            f"requirements.terminal_heading_tol_deg: ends {math.degrees(head_err):.3f} deg off"
        )
    if not req.head_may_cross_centre_line and v.size and head_clearance_m(request, v, omega) < 0:
        out.append("requirements.head_may_cross_centre_line: the head crosses the line")
    s_end = float(request.roadway.to_road(poses[-1, :2])[0])
    if req.final_along_min_m is not None and s_end < req.final_along_min_m - 1e-6:
        out.append(f"requirements.final_along_min_m: ends at s = {s_end:.3f} m")
    if req.final_along_max_m is not None and s_end > req.final_along_max_m + 1e-6:
        out.append(f"requirements.final_along_max_m: ends at s = {s_end:.3f} m")
    if req.constant_controls and v.size > 1 and (np.ptp(v) > 1e-6 or np.ptp(omega) > 1e-7):
        out.append("requirements.constant_controls: the controls vary between steps")
    if request.keep_out:
        region = plan_region(request, v, omega) if region is None else region
        out += zone_violations(request, region)
    return out


def fit(values: FloatArray, n: int, fill: float) -> FloatArray:
    """Truncate or pad a control sequence to length n."""
    out = np.full(n, fill)
    k = min(n, values.size)
    out[:k] = values[:k]
    return out


_PENDING = SolverInfo("pending", 0, 0.0, ())
"""The solver record of a candidate plan until the search has chosen (``search._finish``)."""


class CandidateSearch:
    """One request's candidate solves and their record. Which solves run is the caller's choice
    (``search.plan``, ``diagnosis.explain_infeasible``), by counts, never by the clock."""

    def __init__(self, request: PlanRequest) -> None:
        self.request = request
        self.frame = nlp_frame(request)
        self.t0 = time.perf_counter()  # for the reported solve time only
        self.candidates: list[Candidate] = []
        self.results: list[tuple[Plan, NLPResult]] = []
        self.rejected: list[str] = []
        """Why each main solve that gave no plan did not: its status, or what it violated."""
        self.free_hits: tuple[int, ...] | None = None
        """The keep-out zones a verified plan of this request without its zones enters (that
        plan proves the request feasible without them); None when no such plan is known."""
        sign = -1.0 if self.frame.mirror else 1.0
        self.sign = sign
        self.guess_v, guess_w = controls(request, arc_policy(request))
        self.guess_w = sign * guess_w

    def solve(
        self, n: int, guess: str, gv: FloatArray, gw: FloatArray, *, probe: bool = False
    ) -> NLPResult:
        """Solve the main NLP for n steps; keep the plan if it verifies. ``probe``: with the
        short iteration cap (``nlp.PROBE_ITERATIONS``; bend solvers only)."""
        params = self.frame.params_for(self.request, n)
        nlp = get_nlp(n, self.frame.variant("main"))
        res = nlp.solve(params, self.frame.bounds, gv, gw, probe=probe)
        self.consider(n, guess, res)
        return res

    def unsolved(
        self, n: int, v: FloatArray, w: FloatArray, status: str, time_ms: float
    ) -> NLPResult:
        """Transition controls found without a solve (mine frame, shape (n,)) as the
        ``NLPResult`` of one, for ``consider``; ``time_ms`` is what finding them took."""
        params = self.frame.params_for(self.request, n)
        nlp_w = self.sign * w
        poses = np.stack(shooting_poses(params, v, nlp_w), axis=1)
        return NLPResult(status, True, v, nlp_w, poses, math.nan, {}, 0, time_ms)

    def consider(
        self, n: int, guess: str, res: NLPResult, *, within_corridor: bool | None = None
    ) -> None:
        """Verify a solution of n steps (NLP frame) and keep its plan if it verifies; record
        it as a candidate from ``guess``. ``within_corridor``: as ``make_plan`` takes it."""
        # IPOPT may overshoot a bound by ~1e-8 (bound_relax_factor); clip before verifying
        b = self.frame.bounds
        v = np.clip(res.v, b.v_min, b.v_max)
        w = self.sign * np.clip(res.omega, -b.turn_max, b.turn_max)
        # the exact swept region, once for the zones' check and the plan's score
        region = plan_region(self.request, v, w) if res.success and self.request.keep_out else None
        broken = violations(self.request, v, w, region) if res.success else []
        ok = res.success and not broken
        area: float | None = None
        if ok:
            plan = make_plan(
                self.request, v, w, "optimal", _PENDING, region, within_corridor=within_corridor
            )
            area = plan.metrics.derived_area_m2
            self.results.append((plan, res))
        elif res.success:
            self.rejected.append(
                f"{n} steps from the {guess} guess: {res.status} but not verified ({broken[0]})"
            )
        else:
            self.rejected.append(
                f"{n} steps from the {guess} guess: {res.status} after {res.iterations} iterations"
            )
        self.candidates.append(
            Candidate(n, guess, res.status, ok, area, res.iterations, res.solve_time_ms)
        )

    def elastic(
        self, n: int, bounds: NLPBounds | None = None, weights: dict[str, float] | None = None
    ) -> NLPResult:
        """Solve the elastic NLP; ``weights`` replace slack weights (default 1 each)."""
        b = bounds or self.frame.bounds
        weights = weights or {}
        named = {f"weight_{k}": w for k, w in weights.items() if k in SLACK_NAMES}
        zone_weights = {k: w for k, w in weights.items() if k not in SLACK_NAMES}
        weighted = replace(self.frame.params, **named)  # type: ignore[arg-type]
        params = self.frame.params_for(self.request, n, weighted, zone_weights)
        res = get_nlp(n, self.frame.variant("elastic")).solve(
            params, b, fit(self.guess_v, n, b.v_max), fit(self.guess_w, n, 0.0)
        )
        self.candidates.append(
            Candidate(n, "elastic", res.status, False, None, res.iterations, res.solve_time_ms)
        )
        return res

    def best(self) -> tuple[Plan, NLPResult] | None:
        """The least area bucket, then the fewest steps, then the least area (the last decides
        only between a warm and a cold candidate of one step count)."""
        if not self.results:
            return None
        return min(
            self.results,
            key=lambda pr: (
                round(pr[0].metrics.derived_area_m2 / AREA_TIE_M2),
                pr[1].v.size,
                pr[0].metrics.derived_area_m2,
            ),
        )


def feasible(res: NLPResult) -> bool:
    """Whether an elastic solve proves feasibility: converged with (numerically) zero slack."""
    return res.success and all(v < SLACK_FEASIBLE for v in res.slacks.values())
