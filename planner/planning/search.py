"""Optimal path-correction planning: which candidates to solve, and which plan wins.

The candidates (planner/planning/candidates.py: the request in the NLP frame, each solution
re-simulated and verified, scored by the exact shapely metric) are solved in an order fixed by
the request alone: the arc heuristic's step count first when it proves feasibility, the
elastic feasibility check otherwise, a warm start's guess first on a replan. The least derived
area wins (ties: fewer steps), refined on the exact area when the request asks for quality
"best". When nothing is feasible, planner/planning/diagnosis.py names what would be.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import cast

import numpy as np

from planner.model.errors import InvalidParameter, PlanInfeasible, SolverFailed
from planner.model.plan import Plan, SolverInfo
from planner.model.problem import PlanRequest
from planner.model.vehicle import max_wheel_speed_rad_per_step
from planner.planning.assemble import corners_cut, make_plan
from planner.planning.baselines import BASELINES
from planner.planning.candidates import (
    AREA_TIE_M2,
    CandidateSearch,
    feasible,
    fit,
    violations,
    zone_violations,
    zones_entered,
)
from planner.planning.diagnosis import (
    explain_infeasible,
    follow_on_blocked,
    limits_conflict,
    min_step_wheel_speed,
    start_in_zone,
)
from planner.planning.nlp import Variant, build
from planner.planning.nlp_layout import NLPResult
from planner.planning.refine import refined_plan
from planner.planning.step_search import diagnosis_step_counts
from planner.planning.warm import CUTS_NOTHING_M2, cleared, corrected
from planner.planning.warm import WarmStart as WarmStart  # callers import it from here

WARM_GUESS = "warm"
"""The guess name of a candidate solved from a warm start (``plan.solver.candidates``)."""
CORRECTED_STATUS = "warm_corrected"
"""The status of a warm candidate that is the previous plan's controls corrected onto the new
start without a solve (planner/planning/warm.py: ``corrected``, then ``cleared`` when a corner
leaves the corridor)."""
ZONE_FREE_GUESS = "zone-free"
"""The guess name of a zone solver's candidate solved from the zone-free plan."""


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

    Keep-out zones are constraints added when needed (docs/model.md, "Keep-out zones"): the
    request is planned without them first, and that plan is the answer when its swept region
    clears every zone; otherwise the zone solvers plan it again, and the best verified
    candidate of both searches wins.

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
    blocked = start_in_zone(request) if request.keep_out else None
    if blocked is not None:
        raise blocked  # every swept region holds the start footprint
    _, d0, th0 = request.roadway.pose_to_road(request.start.as_tuple())
    if abs(d0) <= req.terminal_lateral_tol_m and abs(th0) <= req.terminal_heading_tol_rad:
        info = SolverInfo("already_on_line", 0, 0.0, ())
        on_line = make_plan(request, np.zeros(0), np.zeros(0), "optimal", info)
        blocked = follow_on_blocked(request, on_line.swept_region) if request.keep_out else None
        if blocked is not None:
            raise blocked
        return on_line

    lim = request.limits
    if min_step_wheel_speed(request) > max_wheel_speed_rad_per_step(
        request.vehicle, lim.step_duration_s
    ):
        raise limits_conflict(request)  # not even a straight minimum step is within the drive
    search = CandidateSearch(request)
    if search.frame.zones is None:  # no zone near enough to touch: today's solvers
        return _finish(search, _search(search, options, warm))
    return _plan_with_zones(request, search, options, warm)


def _plan_with_zones(
    request: PlanRequest, search: CandidateSearch, options: PlannerOptions, warm: WarmStart | None
) -> Plan:
    """Plan a request with keep-out zones near the plan (``search``: the zone solvers' search,
    not yet run), adding the zones only when needed (docs/model.md, "Keep-out zones").

    1. The request without its zones: that plan, when it clears every zone, is the answer.
    2. Otherwise the zone solvers, from that plan's controls at its step count: a verified
       candidate is the answer (the best with the zone-free candidates that clear the zones).
    3. Otherwise the whole search again, with the zone solvers (its diagnosis names the zones).
    """
    free = CandidateSearch(replace(request, keep_out=()))
    try:
        free_best: tuple[Plan, NLPResult] | None = _search(free, options, warm)
    except (PlanInfeasible, SolverFailed):
        free_best = None  # the zone search runs, and explains, on its own
    # the zone-free candidates that clear every zone are plans of this request as well
    clear = [
        (_with_zones(request, p), res)
        for p, res in free.results
        if not zone_violations(request, p.swept_region)
    ]
    search.candidates[:0] = free.candidates
    search.t0 = free.t0
    if free_best is not None:
        free_plan = free_best[0]
        hits = zones_entered(request, free_plan.swept_region)
        if not hits:
            chosen = next(pr for pr in clear if pr[1] is free_best[1])
            return _finish(search, chosen)  # the zone-free plan, to the bit
        search.free_hits = tuple(hits)
        n = free_plan.metrics.transition_steps
        search.solve(n, ZONE_FREE_GUESS, free_plan.v[:n], search.sign * free_plan.omega[:n])
    if not search.results:
        try:
            _search(search, options, warm)
        except (PlanInfeasible, SolverFailed):
            if not clear:
                raise
            # the zone model is conservative: a zone-free candidate cleared every zone
    search.results += clear
    best = search.best()
    assert best is not None  # a zone candidate verified, or ``clear`` holds one
    return _finish(search, best)


def _with_zones(request: PlanRequest, free_plan: Plan) -> Plan:
    """A plan of the zone-free request as a plan of ``request``: the same controls and region,
    its keep-out clearance measured."""
    k = free_plan.metrics.transition_steps
    v, w = free_plan.v[:k], free_plan.omega[:k]
    return make_plan(request, v, w, free_plan.planner, free_plan.solver, free_plan.swept_region)


def _search(
    search: CandidateSearch, options: PlannerOptions, warm: WarmStart | None
) -> tuple[Plan, NLPResult]:
    """The candidate search of ``plan``: the best verified candidate, not yet refined."""
    request = search.request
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
        search.solve(few, "arc", fit(search.guess_v, few, fill_v), fit(search.guess_w, few, 0.0))
        early = search.best()
        if early is not None and early[0].metrics.derived_area_m2 < AREA_TIE_M2 / 2:
            return early
    if arc_valid or search.frame.bend:
        # On a bend the heuristic proves feasibility less often, yet the main NLP from its
        # controls nearly always converges to a verified plan, which proves it as well: a probe
        # with a short iteration cap, so an infeasible request pays little before the elastic
        # check explains it (docs/model.md, "Candidates").
        gv, gw = fit(search.guess_v, n_max, fill_v), fit(search.guess_w, n_max, 0.0)
        search.solve(n_max, "arc", gv, gw, probe=not arc_valid)
    if len(search.results) == warm_plans:  # no cold plan yet: the feasibility check decides
        elastic = search.elastic(n_max)
        if warm_plans and not (elastic.success and feasible(elastic)):
            pass  # a verified warm plan proves feasibility; the elastic optimum is only local
        elif not elastic.success:
            if elastic.status == "Infeasible_Problem_Detected":
                raise limits_conflict(request)
            raise SolverFailed(
                f"the feasibility check ({n_max}-step elastic NLP) did not converge: "
                f"{elastic.status} after {elastic.iterations} iterations",
                elastic.status,
            )
        elif not feasible(elastic):
            raise explain_infeasible(search, elastic, options.diagnosis_bisections)
        else:
            search.solve(n_max, "elastic", elastic.v, elastic.omega)
    best = search.best()
    if best is None:  # feasible (the elastic NLP needs no slack), yet nothing verified: numerics
        raise SolverFailed(
            "a plan exists (the feasibility check needs no relaxation) but no solve gave a "
            "verified one: " + "; ".join(search.rejected),
            search.candidates[-1].status,
        )
    return best


def _warm_solve(search: CandidateSearch, warm: WarmStart, n: int) -> tuple[Plan, NLPResult] | None:
    """Solve the cold search's first step count ``n`` from the warm guess; the plan when it
    is final.

    A warm plan is final when it verifies and cuts nothing: the best area bucket, at the count
    the cold search solves first and would stop at too (a tie goes to fewer steps), so no cold
    candidate can win. Otherwise None, and the cold search runs as well, so that a warm replan
    is never worse than a cold one (a warm guess may lead IPOPT to another local optimum;
    docs/model.md, "Warm replans").
    """
    gv = fit(np.asarray(warm.v, dtype=float), n, search.request.limits.max_step_m)
    gw = fit(np.asarray(warm.omega, dtype=float), n, 0.0)  # mine frame
    t0 = time.perf_counter()  # for the report only
    no_zones = search.frame.zones is None
    fixed = corrected(search.request, gv, gw) if no_zones else None
    # the previous controls corrected onto this start, unless their corners show a cut (None:
    # they cannot tell, and the exact score decides): no solve
    cut = corners_cut(search.request, *fixed) if fixed is not None else True
    if cut is not False and no_zones:
        # a corner leaves (or may leave) the corridor: move them all back in, or into the
        # start footprint where it sticks out (still no solve)
        moved = cleared(search.request, *(fixed if fixed is not None else (gv, gw)))
        if moved is not None:
            fixed = moved
            cut = corners_cut(search.request, *fixed)
    if fixed is not None and cut is not True:
        elapsed_ms = (time.perf_counter() - t0) * 1e3
        res = search.unsolved(n, *fixed, CORRECTED_STATUS, elapsed_ms)
        search.consider(n, WARM_GUESS, res, within_corridor=cut is False)
        best = search.best()
        if best is not None and best[0].metrics.derived_area_m2 < CUTS_NOTHING_M2:
            return best
    search.solve(n, WARM_GUESS, gv, search.sign * gw)
    best = search.best()
    if best is not None and best[0].metrics.derived_area_m2 < AREA_TIE_M2 / 2:
        return best
    return None


def _finish(search: CandidateSearch, best: tuple[Plan, NLPResult]) -> Plan:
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


def fewer_steps(n_max: int, options: PlannerOptions) -> int:
    """The step count of the tie-breaking candidate (fewer steps win a tie)."""
    return max(1, math.ceil(options.fewer_steps_fraction * n_max))


def solvers_for(
    max_steps: int,
    options: PlannerOptions | None = None,
    *,
    bend: bool = False,
    zones: bool = False,
    probes: bool = True,
) -> tuple[tuple[int, Variant], ...]:
    """Every solver ``(steps, variant)`` a plan request with this step limit can use.

    The main NLP at N and at the tie-breaking count, the elastic NLP at N (the feasibility
    check and the single-requirement relaxations), and (``probes``) the elastic NLP at every
    count the step-count diagnosis of an infeasible request can probe. Sorted, as
    ``nlp.cached_solvers`` lists them. ``bend`` and ``zones`` name the variants of a roadway
    with bends and of keep-out zones near the plan (``"main-bend-zones"``...).

    >>> solvers_for(15)  # doctest: +NORMALIZE_WHITESPACE
    ((10, 'main'), (15, 'elastic'), (15, 'main'), (22, 'elastic'), (30, 'elastic'),
     (35, 'elastic'), (40, 'elastic'))
    """
    options = options or PlannerOptions()
    suffix = ("-bend" if bend else "") + ("-zones" if zones else "")
    main, elastic = cast(Variant, "main" + suffix), cast(Variant, "elastic" + suffix)
    keys: set[tuple[int, Variant]] = {
        (max_steps, main),
        (max_steps, elastic),
        (fewer_steps(max_steps, options), main),
    }
    if probes:
        counts = diagnosis_step_counts(max_steps, options.diagnosis_bisections)
        keys |= {(n, elastic) for n in counts}
    return tuple(sorted(keys))


def warm_up(
    max_steps: int = 15,
    options: PlannerOptions | None = None,
    *,
    bend: bool = False,
    zones: bool = False,
) -> float:
    """Build every solver a request with this step limit can use (``solvers_for``), so that no
    request, its infeasibility diagnosis included, waits for a build; returns the time [s].
    ``bend`` and ``zones``: the solvers of such requests instead (``solvers_for``)."""
    return build(solvers_for(max_steps, options, bend=bend, zones=zones))


SolverSet = tuple[int, bool, bool]
"""Which solvers a request needs: ``(limits.max_steps, has bends, has keep-out zones)``."""


def solver_set(request: PlanRequest) -> SolverSet:
    """The solver set of a request (``set_solvers`` lists its solvers).

    >>> from planner.model.problem import Pose
    >>> solver_set(PlanRequest(start=Pose(0.8, 0.0, 1.66)))
    (15, False, False)
    """
    bend = request.roadway.has_bends
    return request.limits.max_steps, bend, bool(request.keep_out)


def set_solvers(solvers: SolverSet, *, probes: bool) -> tuple[tuple[int, Variant], ...]:
    """The solvers of a solver set: its step limit's for its roadway kind, and with zones the
    zone variants as well (a request with zones searches without them first); with ``probes``
    the step-count diagnosis's too (only an infeasible request needs them).

    >>> set_solvers((15, False, True), probes=False)  # doctest: +NORMALIZE_WHITESPACE
    ((10, 'main'), (10, 'main-zones'), (15, 'elastic'), (15, 'elastic-zones'), (15, 'main'),
     (15, 'main-zones'))
    """
    steps, bend, zones = solvers
    keys = set(solvers_for(steps, bend=bend, probes=probes))
    if zones:
        keys |= set(solvers_for(steps, bend=bend, zones=True, probes=probes))
    return tuple(sorted(keys))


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
