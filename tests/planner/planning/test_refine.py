"""The exact-area refinement (``quality="best"``): never worse than the NLP's plan, always
verified, deterministic, strictly better where the surrogate leaves a gap; ``"fast"`` is the
NLP's plan untouched."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planner.model.errors import InvalidParameter
from planner.model.plan import Plan
from planner.model.problem import PlanRequest
from planner.model.vehicle import rollout
from planner.planning.candidates import violations
from planner.planning.geometry import score
from planner.planning.refine import ControlProblem
from planner.planning.search import plan
from tests.common import OFF_LINE_STARTS, ON_LINE_STARTS, request


def best(req: PlanRequest) -> Plan:
    return plan(replace(req, quality="best"))


def exact_area(p: Plan) -> float:
    """The plan's derived area re-scored here from its controls (transition and follow-on)."""
    _, m = score(p.request.start.as_tuple(), p.v, p.omega, p.request.vehicle, p.request.roadway)
    return m.derived_area_m2


# Starts 1.2-1.4 m off the line heading away from it: an independent SLSQP search on the exact
# area (issue 9) found plans more than 0.05 m^2 better than the NLP's on such starts (worked
# example: 2.344 -> 2.125 m^2); the refinement must find at least that much.
GAP_STARTS = OFF_LINE_STARTS[:3]
GAP_MARGIN_M2 = 0.05


@pytest.fixture(scope="module")
def pairs() -> dict[tuple[float, float, float], tuple[Plan, Plan]]:
    starts = GAP_STARTS + ON_LINE_STARTS[:1]
    return {s: (plan(request(*s)), best(request(*s))) for s in starts}


def test_best_is_never_worse_and_always_verified(
    pairs: dict[tuple[float, float, float], tuple[Plan, Plan]],
) -> None:
    for start, (fast, refined) in pairs.items():
        k = refined.metrics.transition_steps
        assert violations(refined.request, refined.v[:k], refined.omega[:k]) == [], start
        assert exact_area(refined) == pytest.approx(refined.metrics.derived_area_m2, abs=1e-9)
        assert refined.metrics.derived_area_m2 <= fast.metrics.derived_area_m2, start
        # the refined plan also meets the limits the verification checks, independently here
        lim = refined.request.limits
        assert np.all(refined.v[:k] >= lim.min_step_m - 1e-7)
        assert np.all(refined.v[:k] <= lim.max_step_m + 1e-7)
        assert np.all(np.abs(refined.omega) <= lim.max_turn_rad_per_step + 1e-7)
        assert np.all(np.abs(np.diff(refined.omega)) <= lim.max_turn_change_rad_per_step + 1e-7)
        _, d, th = refined.request.roadway.pose_to_road(
            rollout(refined.request.start.as_tuple(), refined.v[:k], refined.omega[:k])[-1]
        )
        assert abs(d) <= 0.01 + 1e-6 and abs(th) <= math.radians(0.2) + 1e-6


@pytest.mark.parametrize("start", GAP_STARTS)
def test_best_closes_part_of_the_surrogate_gap(
    pairs: dict[tuple[float, float, float], tuple[Plan, Plan]], start: tuple[float, float, float]
) -> None:
    fast, refined = pairs[start]
    assert refined.solver.refined
    assert refined.metrics.derived_area_m2 <= fast.metrics.derived_area_m2 - GAP_MARGIN_M2
    assert refined.metrics.transition_steps == fast.metrics.transition_steps


def test_best_is_deterministic_to_the_bit() -> None:
    a, b = best(request(*GAP_STARTS[0])), best(request(*GAP_STARTS[0]))
    assert a.v.tobytes() == b.v.tobytes()
    assert a.omega.tobytes() == b.omega.tobytes()
    assert a.metrics == b.metrics


def test_nothing_to_refine_on_a_plan_that_cuts_nothing(
    pairs: dict[tuple[float, float, float], tuple[Plan, Plan]],
) -> None:
    fast, refined = pairs[ON_LINE_STARTS[0]]
    assert fast.metrics.derived_area_m2 < 1e-6
    assert refined.solver.refine_scores == 0
    assert refined.v.tobytes() == fast.v.tobytes()


def test_fast_is_the_nlp_plan_untouched() -> None:
    req = request(*GAP_STARTS[0])
    default, fast = plan(req), plan(replace(req, quality="fast"))
    assert req.quality == "fast"  # the planner's default: today's behaviour
    assert fast.v.tobytes() == default.v.tobytes()
    assert fast.omega.tobytes() == default.omega.tobytes()
    assert fast.solver.refine_scores == 0 and not fast.solver.refined
    # the plan is the least-area verified NLP candidate, as before the refinement existed
    areas = [c.derived_area_m2 for c in fast.solver.candidates if c.derived_area_m2 is not None]
    assert fast.metrics.derived_area_m2 == min(areas)


def test_quality_must_be_fast_or_best() -> None:
    with pytest.raises(InvalidParameter, match="quality"):
        replace(request(), quality="slow")  # type: ignore[arg-type]


def test_end_offset_gradient_matches_finite_differences() -> None:
    req = request(*GAP_STARTS[0])
    rng = np.random.default_rng(3)
    n = 15
    x = np.r_[rng.uniform(0.2, 0.8, n), rng.uniform(-0.05, 0.05, n)]
    x[n + 3] = 0.0  # a straight step: the sinc series branch
    prob = ControlProblem(req, n)
    d, grad = prob.end_offset(x)
    road_end = req.roadway.pose_to_road(rollout(req.start.as_tuple(), x[:n], x[n:])[-1])
    assert d == pytest.approx(float(road_end[1]), abs=1e-12)
    h = 1e-6
    for i in range(2 * n):
        e = np.zeros(2 * n)
        e[i] = h
        central = (prob.end_offset(x + e)[0] - prob.end_offset(x - e)[0]) / (2 * h)
        assert grad[i] == pytest.approx(central, abs=1e-7)
