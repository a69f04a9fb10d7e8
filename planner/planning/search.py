"""Optimal path-correction planning: solve NLP candidates, verify, score exactly, pick the best.

The request is mapped into the NLP frame (roadway frame, start at s = 0, mirrored so the start head
is on the d >= 0 side); candidates are solved with cached solvers (planner/planning/nlp.py); every
solution is re-simulated with the exact arc step and checked against every limit and requirement
before it may be returned; the survivors are scored by the exact shapely metric and the least
derived area wins (ties: fewer steps). When nothing is feasible, the elastic NLP measures the
smallest relaxation of each blocking requirement and a ``PlanInfeasible`` names them.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from planner.model.errors import InvalidParameter, PlanInfeasible, Relaxation, SolverFailed
from planner.model.plan import Candidate, Plan, SolverInfo
from planner.model.problem import MAX_STEPS_CAP, PlanRequest
from planner.model.units import FloatArray
from planner.model.vehicle import inverse_kinematics, max_wheel_speed_rad_per_step, rollout
from planner.planning.assemble import (
    follow_on_controls,
    head_clearance_m,
    make_plan,
    transition_errors,
)
from planner.planning.baselines import BASELINES, arc_policy, controls
from planner.planning.nlp import (
    SLACK_NAMES,
    NLPBounds,
    NLPParams,
    NLPResult,
    Variant,
    get_nlp,
)
from planner.planning.refine import refined_plan
from planner.planning.step_search import diagnosis_step_counts, step_count_bracket

WARM_GUESS = "warm"
"""The guess name of a candidate solved from a warm start (``plan.solver.candidates``)."""

AREA_TIE_M2 = 0.01
"""Derived areas closer than this [m^2] are a tie, which the plan with fewer steps wins."""
SLACK_FEASIBLE = 1e-6
"""An elastic slack below this (in its unit, m or rad) counts as zero: feasible."""


@dataclass(frozen=True)
class PlannerOptions:
    """How hard the planner tries: counts of solves, never wall time (docs/model.md,
    "Deterministic by construction"); a deadline is the caller's, at the edge."""

    diagnosis_bisections: int = 1
    """Bisection steps of the step-count search that explains an infeasible request (each one
    elastic solve of about 30 ms); fewer give a coarser, still valid, upper bound."""
    fewer_steps_fraction: float = 2.0 / 3.0
    """When the best plan cuts (almost) nothing outside the roadway, also try this fraction of
    the step limit: on a tie the plan with fewer steps wins."""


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


@dataclass(frozen=True)
class NLPFrame:
    """A request mapped into the NLP's frame."""

    params: NLPParams
    bounds: NLPBounds
    mirror: bool
    """True when d and the turns are negated (the start head was right of the line)."""


def nlp_frame(request: PlanRequest) -> NLPFrame:
    """Map a request to the NLP parameters and bounds (see planner/planning/nlp.py)."""
    veh, lim, req, road = request.vehicle, request.limits, request.requirements, request.roadway
    s0, d0, th0 = (float(c) for c in road.pose_to_road(request.start.as_tuple()))
    head_d = d0 + veh.reference_from_front_m * math.sin(th0)
    mirror = head_d < 0.0 or (head_d == 0.0 and d0 < 0.0)
    sign = -1.0 if mirror else 1.0
    slip_l, slip_r = (
        (request.slip.right, request.slip.left)
        if mirror
        else (
            request.slip.left,
            request.slip.right,
        )
    )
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
    return NLPFrame(params, bounds, mirror)


def violations(request: PlanRequest, v: FloatArray, omega: FloatArray) -> list[str]:
    """Every limit or requirement the transition controls break, re-simulated exactly.

    An empty list means the controls are a valid plan. Tolerances are those of the NLP solve
    (1e-8 constraint violation) with margin.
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
    return out


def _fit(values: FloatArray, n: int, fill: float) -> FloatArray:
    """Truncate or pad a control sequence to length n."""
    out = np.full(n, fill)
    k = min(n, values.size)
    out[:k] = values[:k]
    return out


class _Search:
    """One request's candidate solves. Which solves run depends only on the request and the
    options (never on the clock), so the same request always takes the same path."""

    def __init__(self, request: PlanRequest, options: PlannerOptions) -> None:
        self.request = request
        self.options = options
        self.frame = nlp_frame(request)
        self.t0 = time.perf_counter()  # for the reported solve time only
        self.candidates: list[Candidate] = []
        self.results: list[tuple[Plan, NLPResult]] = []
        self.rejected: list[str] = []
        """Why each main solve that gave no plan did not: its status, or what it violated."""
        sign = -1.0 if self.frame.mirror else 1.0
        self.sign = sign
        self.guess_v, guess_w = controls(request, arc_policy(request))
        self.guess_w = sign * guess_w

    def solve(self, n: int, guess: str, gv: FloatArray, gw: FloatArray) -> NLPResult:
        """Solve the main NLP for n steps; keep the plan if it verifies."""
        res = get_nlp(n).solve(self.frame.params, self.frame.bounds, gv, gw)
        # IPOPT may overshoot a bound by ~1e-8 (bound_relax_factor); clip before verifying
        b = self.frame.bounds
        v = np.clip(res.v, b.v_min, b.v_max)
        w = self.sign * np.clip(res.omega, -b.turn_max, b.turn_max)
        broken = violations(self.request, v, w) if res.success else []
        ok = res.success and not broken
        area: float | None = None
        if ok:
            plan = make_plan(self.request, v, w, "optimal", _EMPTY_INFO)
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
        return res

    def elastic(
        self, n: int, bounds: NLPBounds | None = None, weights: dict[str, float] | None = None
    ) -> NLPResult:
        """Solve the elastic NLP; ``weights`` replace slack weights (default 1 each)."""
        b = bounds or self.frame.bounds
        named = {f"weight_{name}": w for name, w in (weights or {}).items()}
        params = replace(self.frame.params, **named)
        res = get_nlp(n, "elastic").solve(
            params, b, _fit(self.guess_v, n, b.v_max), _fit(self.guess_w, n, 0.0)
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


_EMPTY_INFO = SolverInfo("pending", 0, 0.0, ())


def _feasible(res: NLPResult) -> bool:
    return res.success and all(v < SLACK_FEASIBLE for v in res.slacks.values())


def plan(
    request: PlanRequest, options: PlannerOptions | None = None, warm: WarmStart | None = None
) -> Plan:
    """The plan with the least exact derived area that meets every limit and requirement.

    Deterministic: every solve is bounded by its iteration count (``nlp.MAX_ITERATIONS``), not
    by time, so the same request gives the same plan, or the same error, at any load; with a
    warm start, the same (request, warm start) does.

    ``warm``, a previous plan's remaining controls, is the initial guess of a solve at the step
    count a cold plan solves first; when it gives a verified plan that cuts nothing, that is
    the answer (no cold candidate can beat it) and the cold solves are skipped. Otherwise the
    cold search runs as well and the best of all candidates wins: a warm replan is never
    worse than the cold plan of the same request (docs/model.md, "Warm replans").

    Raises
    ------
    PlanInfeasible
        No plan meets the requirements; ``blocking`` names them with the relaxation found.
    SolverFailed
        No candidate converged to a verified plan (numerics, e.g. the iteration cap); the
        message names each candidate's outcome.
    """
    options = options or PlannerOptions()
    req = request.requirements
    _, d0, th0 = request.roadway.pose_to_road(request.start.as_tuple())
    if abs(d0) <= req.terminal_lateral_tol_m and abs(th0) <= req.terminal_heading_tol_rad:
        info = SolverInfo("already_on_line", 0, 0.0, ())
        return make_plan(request, np.zeros(0), np.zeros(0), "optimal", info)

    veh, lim = request.vehicle, request.limits
    slowest = max(request.slip.left, request.slip.right)
    if lim.min_step_m / (veh.wheel_radius_m * (1.0 - slowest)) > max_wheel_speed_rad_per_step(
        veh, lim.step_duration_s
    ):
        raise limits_conflict(request)  # not even a straight minimum step is within the drive
    search = _Search(request, options)
    n_max = request.limits.max_steps
    fill_v = request.limits.max_step_m
    m = search.guess_v.size  # steps the arc heuristic needed
    # The heuristic's own controls, when they meet every requirement, prove feasibility; then
    # the main NLP starts from them. Otherwise the elastic NLP answers first (fast either way;
    # IPOPT's own infeasibility detection on the main NLP takes 100+ ms and explains nothing).
    arc_valid = 0 < m <= n_max and not violations(
        request, search.guess_v, search.sign * search.guess_w
    )
    # Fewer steps win a tie (nothing cut). When the heuristic made it within the tie-breaking
    # step count, that candidate goes first; if it cuts nothing (the best possible tie bucket)
    # no N-step plan can beat it and the N-step solve is skipped.
    few = fewer_steps(n_max, options)
    if warm is not None and warm.v:
        done = _warm_solve(search, warm, few if arc_valid and m <= few < n_max else n_max)
        if done is not None:
            return done
    warm_plans = len(search.results)  # verified warm candidates (the cold search runs on)
    if arc_valid and m <= few < n_max:
        search.solve(few, "arc", _fit(search.guess_v, few, fill_v), _fit(search.guess_w, few, 0.0))
        early = search.best()
        if early is not None and early[0].metrics.derived_area_m2 < AREA_TIE_M2 / 2:
            return _finish(search, early)
    if arc_valid:
        search.solve(
            n_max, "arc", _fit(search.guess_v, n_max, fill_v), _fit(search.guess_w, n_max, 0.0)
        )
    if len(search.results) == warm_plans:  # no cold plan yet: the feasibility check decides
        elastic = search.elastic(n_max)
        if warm_plans and not (elastic.success and _feasible(elastic)):
            pass  # a verified warm plan proves feasibility; the elastic optimum is only local
        elif not elastic.success:
            if elastic.status == "Infeasible_Problem_Detected":
                raise limits_conflict(request)
            raise SolverFailed(
                f"the feasibility check ({n_max}-step elastic NLP) did not converge: "
                f"{elastic.status} after {elastic.iterations} iterations",
                elastic.status,
            )
        elif not _feasible(elastic):
            raise explain_infeasible(search, elastic)
        else:
            search.solve(n_max, "elastic", elastic.v, elastic.omega)
    best = search.best()
    if best is None:  # feasible (the elastic NLP needs no slack), yet nothing verified: numerics
        raise SolverFailed(
            "a plan exists (the feasibility check needs no relaxation) but no solve gave a "
            "verified one: " + "; ".join(search.rejected),
            search.candidates[-1].status,
        )
    return _finish(search, best)


def _warm_solve(search: _Search, warm: WarmStart, n: int) -> Plan | None:
    """Solve the cold search's first step count ``n`` from the warm guess; the plan when it
    is final.

    A warm plan is final when it verifies and cuts nothing: the best area bucket, at the count
    the cold search solves first and would stop at too (a tie goes to fewer steps), so no cold
    candidate can win. Otherwise None, and the cold search runs as well, so that a warm replan
    is never worse than a cold one (a warm guess may lead IPOPT to another local optimum;
    docs/model.md, "Warm replans").
    """
    gv = np.asarray(warm.v, dtype=float)
    gw = search.sign * np.asarray(warm.omega, dtype=float)
    search.solve(n, WARM_GUESS, _fit(gv, n, search.request.limits.max_step_m), _fit(gw, n, 0.0))
    best = search.best()
    if best is not None and best[0].metrics.derived_area_m2 < AREA_TIE_M2 / 2:
        return _finish(search, best)
    return None


def _finish(search: _Search, best: tuple[Plan, NLPResult]) -> Plan:
    """The chosen plan, refined on the exact area when asked, with the search's solver record."""
    chosen, chosen_res = best
    # exact-area refinement (planner/planning/refine.py): kept only if verified and strictly better
    chosen, ref = refined_plan(
        search.request, chosen, lambda v, w: not violations(search.request, v, w)
    )
    info = SolverInfo(
        status=chosen_res.status,
        iterations=sum(c.iterations for c in search.candidates),
        solve_time_ms=(time.perf_counter() - search.t0) * 1e3,
        candidates=tuple(search.candidates),
        refine_scores=ref.scores,
        refine_time_ms=ref.time_ms,
        refined=ref.improved,
    )
    return replace(chosen, solver=info)


def explain_infeasible(search: _Search, joint: NLPResult) -> PlanInfeasible:
    """Name every requirement whose relaxation alone makes the request feasible.

    Each tolerance or bound the request sets (the terminal tolerances always, the head-crossing
    rule when the head may not cross, the along-line bounds when given) is tried alone in the
    elastic NLP, the other slacks weighted 10^4 times higher, whether or not the joint elastic
    solve gave it slack: when that suffices its own smallest relaxation is reported with
    ``alone=True``. Constant controls are tried off, and the step count is searched. When no
    single requirement suffices, the joint relaxation's values are reported with ``alone=False``.
    Every solve is an elastic one of ``solvers_for`` (built by ``warm_up``).
    """
    request, frame = search.request, search.frame
    req, n_max = request.requirements, request.limits.max_steps
    alone_ok: list[Relaxation] = []
    for name in _set_slacks(request):
        others_zero = all(joint.slacks[k] < SLACK_FEASIBLE for k in SLACK_NAMES if k != name)
        if others_zero:  # the joint solve already is that requirement's relaxation alone
            if joint.slacks[name] >= SLACK_FEASIBLE:
                alone_ok.append(_relaxation(request, name, joint, True))
            continue
        weights = {k: 1.0 if k == name else 1e4 for k in SLACK_NAMES}
        alone = search.elastic(n_max, weights=weights)
        works = alone.success and all(
            alone.slacks[k] < SLACK_FEASIBLE for k in SLACK_NAMES if k != name
        )
        if works:
            alone_ok.append(_relaxation(request, name, alone, True))
    # requirements that are switches or counts: does dropping them alone make it feasible?
    if req.constant_controls:
        free = replace(frame.bounds, constant_controls=False)
        if _feasible(search.elastic(n_max, free)):
            alone_ok.append(
                Relaxation(
                    "requirements.constant_controls",
                    True,
                    False,
                    "",
                    "constant_controls true: feasible with per-step controls",
                    True,
                )
            )
    infeasible_at, feasible_at = _step_count_bracket(search)
    if feasible_at is not None:
        if feasible_at - infeasible_at <= 1:
            need = f"needs {feasible_at} steps (feasible with {feasible_at}, infeasible with "
        else:
            need = (
                f"needs more than {infeasible_at} and at most {feasible_at} steps (feasible "
                f"with {feasible_at}, infeasible with "
            )
        alone_ok.append(
            Relaxation(
                "limits.max_steps",
                n_max,
                feasible_at,
                "steps",
                f"step-count limit {n_max}: {need}{infeasible_at})",
                True,
            )
        )
    # a slack that works only jointly is not needed once one that works alone is relaxed
    blocking = alone_ok or [
        _relaxation(request, name, joint, False)
        for name in SLACK_NAMES
        if joint.slacks[name] >= SLACK_FEASIBLE
    ]
    if feasible_at is None and n_max < MAX_STEPS_CAP:
        blocking.append(
            Relaxation(
                "limits.max_steps",
                n_max,
                None,
                "steps",
                f"step-count limit {n_max}: infeasible even with {MAX_STEPS_CAP} steps",
                True,
            )
        )
    message = "no plan meets the requirements: " + "; ".join(b.message for b in blocking)
    return PlanInfeasible(message, tuple(blocking))


def _set_slacks(request: PlanRequest) -> tuple[str, ...]:
    """The elastic slacks whose requirement the request sets (``nlp.SLACK_NAMES`` order)."""
    req = request.requirements
    along = req.final_along_min_m is not None or req.final_along_max_m is not None
    present = {
        "lateral": True,
        "heading": True,
        "head": not req.head_may_cross_centre_line,
        "along": along,
    }
    return tuple(name for name in SLACK_NAMES if present[name])


def limits_conflict(request: PlanRequest) -> PlanInfeasible:
    """The control limits themselves admit no step (the elastic NLP is infeasible)."""
    veh, lim, slip = request.vehicle, request.limits, request.slip
    w_max = max_wheel_speed_rad_per_step(veh, lim.step_duration_s)
    # a straight minimum step needs v_min / (r (1 - i)) on each track
    need = lim.min_step_m / (veh.wheel_radius_m * (1.0 - max(slip.left, slip.right)))
    if need > w_max:
        rpm = need / lim.step_duration_s * 60.0 / (2.0 * math.pi)
        relax = Relaxation(
            "vehicle.max_wheel_speed_rpm",
            veh.max_wheel_speed_rpm,
            round(rpm * 1.001, 4),
            "rpm",
            f"a {lim.min_step_m} m step needs {rpm:.4f} rpm, above the "
            f"{veh.max_wheel_speed_rpm} rpm wheel-speed limit",
            True,
        )
    else:
        relax = Relaxation(
            "limits",
            None,
            None,
            "",
            "the step, turn, turn-change and wheel-speed limits admit no plan together",
            True,
        )
    return PlanInfeasible("no plan meets the requirements: " + relax.message, (relax,))


def _relaxation(request: PlanRequest, name: str, res: NLPResult, alone: bool) -> Relaxation:
    """The Relaxation of one slackened requirement, from the elastic solve ``res``."""
    req = request.requirements
    slack = res.slacks[name]
    how = "" if alone else " (together with the others listed)"
    if name == "head":
        return Relaxation(
            "requirements.head_may_cross_centre_line",
            False,
            True,
            "",
            "head_may_cross_centre_line false: feasible when the head may cross the centre "
            f"line (it crosses by {slack:.3f} m){how}",
            alone,
        )
    if name == "lateral":
        tol = req.terminal_lateral_tol_m
        need = round(tol + slack + 5e-5, 4)  # rounded up: the reported value is feasible
        return Relaxation(
            "requirements.terminal_lateral_tol_m",
            tol,
            need,
            "m",
            f"terminal lateral tolerance {tol} m: feasible from {need:.4f} m{how}",
            alone,
        )
    if name == "heading":
        tol = math.degrees(req.terminal_heading_tol_rad)
        need = round(tol + math.degrees(slack) + 5e-4, 3)  # rounded up, as above
        return Relaxation(
            "requirements.terminal_heading_tol_deg",
            tol,
            need,
            "deg",
            f"terminal heading tolerance {tol} deg: feasible from {need:.3f} deg{how}",
            alone,
        )
    s_end = float(res.poses[-1, 0]) + float(
        request.roadway.to_road(request.start.as_tuple()[:2])[0]
    )
    field, bound = (
        ("final_along_min_m", req.final_along_min_m)
        if req.final_along_min_m is not None and s_end < req.final_along_min_m
        else ("final_along_max_m", req.final_along_max_m)
    )
    return Relaxation(
        f"requirements.{field}",
        bound,
        round(s_end, 3),
        "m",
        f"{field} {bound} m: feasible from {s_end:.3f} m{how}",
        alone,
    )


def _step_count_bracket(search: _Search) -> tuple[int, int | None]:
    """(largest step count proven infeasible, smallest proven feasible or None), up to
    MAX_STEPS_CAP, with the elastic NLP as the feasibility test."""
    return step_count_bracket(
        search.request.limits.max_steps,
        search.options.diagnosis_bisections,
        lambda n: _feasible(search.elastic(n)),
    )


def fewer_steps(n_max: int, options: PlannerOptions) -> int:
    """The step count of the tie-breaking candidate (fewer steps win a tie)."""
    return max(1, math.ceil(options.fewer_steps_fraction * n_max))


def solvers_for(
    max_steps: int, options: PlannerOptions | None = None
) -> tuple[tuple[int, Variant], ...]:
    """Every solver ``(steps, variant)`` a plan request with this step limit can use.

    The main NLP at N and at the tie-breaking count, the elastic NLP at N (the feasibility
    check and the single-requirement relaxations), and the elastic NLP at every count the
    step-count diagnosis can probe. Sorted, as ``nlp.cached_solvers`` lists them.

    >>> solvers_for(15)  # doctest: +NORMALIZE_WHITESPACE
    ((10, 'main'), (15, 'elastic'), (15, 'main'), (22, 'elastic'), (30, 'elastic'),
     (35, 'elastic'), (40, 'elastic'))
    """
    options = options or PlannerOptions()
    keys: set[tuple[int, Variant]] = {
        (max_steps, "main"),
        (max_steps, "elastic"),
        (fewer_steps(max_steps, options), "main"),
    }
    keys |= {(n, "elastic") for n in diagnosis_step_counts(max_steps, options.diagnosis_bisections)}
    return tuple(sorted(keys))


def warm_up(max_steps: int = 15, options: PlannerOptions | None = None) -> float:
    """Build every solver a request with this step limit can use (``solvers_for``), so that no
    request, its infeasibility diagnosis included, waits for a build; returns the time [s]."""
    t0 = time.perf_counter()
    for steps, variant in solvers_for(max_steps, options):
        get_nlp(steps, variant)
    return time.perf_counter() - t0


PLANNER_NAMES = ("optimal", *BASELINES)
"""Every planner a request may name: the optimiser and the baselines."""


def plan_with(
    request: PlanRequest,
    planner: str = "optimal",
    options: PlannerOptions | None = None,
    warm: WarmStart | None = None,
) -> Plan:
    """Plan with the named planner ("optimal" or a key of ``baselines.BASELINES``); ``warm``
    is used by the optimiser only (the baselines have no initial guess)."""
    if planner == "optimal":
        return plan(request, options, warm)
    if planner not in BASELINES:
        raise InvalidParameter("planner", f"unknown planner {planner!r}; one of {PLANNER_NAMES}")
    return BASELINES[planner](request)
