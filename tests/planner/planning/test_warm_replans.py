"""Warm replans: a replan from part-way along a plan, warm-started from its remaining controls.

The oracle is the cold plan of the same request (rockit's check that two solution methods
agree): a warm replan is verified, deterministic, never worse than the cold plan, and equal to
it to 1e-6 m^2 where it returns without the cold search (docs/model.md, "Warm replans").
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np
import pytest

from planner.control.config import ReplanPolicy, TrackerConfig
from planner.control.replanning import warm_start
from planner.control.tracking import relocalise, start
from planner.model.errors import InvalidParameter
from planner.model.plan import Plan
from planner.model.problem import Limits, PlanRequest, Pose
from planner.planning import candidates
from planner.planning.candidates import violations
from planner.planning.geometry import score
from planner.planning.nlp import CorrectionNLP, Variant, cached_solvers
from planner.planning.search import WARM_GUESS, WarmStart, plan, solvers_for, warm_up
from tests.common import request

AREA_EQUAL_M2 = 1e-6
"""Warm and cold exact areas this close [m^2] are the same plan's."""

STARTS = ((0.8, 0.0, 95.0), (3.3, 0.0, 86.0), (1.0, 0.0, 92.0))
"""The worked example, a start right of the line, and a start closer to it."""
OFFSETS = ((0.01, 0.1), (-0.01, -0.1), (0.02, 0.2))
"""(lateral [m], heading [deg]) of the replan's start off the previous plan's path."""


@functools.cache
def previous(start_pose: tuple[float, float, float]) -> Plan:
    return plan(request(*start_pose))


def off_path(p: Plan, k: int, lateral_m: float, heading_deg: float) -> PlanRequest:
    """``p``'s request starting at its k-th pose, moved ``lateral_m`` to its left and turned."""
    x, y, th = p.poses[k]
    start_pose = Pose(
        float(x - lateral_m * math.sin(th)),
        float(y + lateral_m * math.cos(th)),
        float(th + math.radians(heading_deg)),
    )
    return replace(p.request, start=start_pose)


def warm_and_cold(
    start_pose: tuple[float, float, float], k: int, offset: tuple[float, float]
) -> tuple[Plan, Plan]:
    p = previous(start_pose)
    req = off_path(p, k, *offset)
    return plan(req, warm=WarmStart.from_plan(p, k)), plan(req)


def only_warm(p: Plan) -> bool:
    """Whether the replan returned from its warm solves alone (no cold candidate ran)."""
    return all(c.guess == WARM_GUESS for c in p.solver.candidates)


@pytest.mark.parametrize("start_pose", STARTS)
@pytest.mark.parametrize("k", [1, 3, 5, 8])
@pytest.mark.parametrize("offset", OFFSETS)
def test_a_warm_replan_is_never_worse_than_the_cold_plan(
    start_pose: tuple[float, float, float], k: int, offset: tuple[float, float]
) -> None:
    warm, cold = warm_and_cold(start_pose, k, offset)
    assert warm.solver.candidates[0].guess == WARM_GUESS
    assert warm.metrics.derived_area_m2 <= cold.metrics.derived_area_m2 + AREA_EQUAL_M2
    if only_warm(warm):  # the fast path: the same plan as the cold solve
        assert warm.metrics.transition_steps == cold.metrics.transition_steps
        assert abs(warm.metrics.derived_area_m2 - cold.metrics.derived_area_m2) <= AREA_EQUAL_M2


def test_the_fast_path_is_taken_near_the_line() -> None:
    """Five steps into the worked example a replan cuts nothing: it needs no cold solve."""
    warm, _ = warm_and_cold(STARTS[0], 5, OFFSETS[0])
    assert only_warm(warm)
    assert len(warm.solver.candidates) == 1


@pytest.mark.parametrize("k", [1, 5])
def test_a_warm_replan_is_verified_and_scored_exactly(k: int) -> None:
    p = previous(STARTS[0])
    req = off_path(p, k, *OFFSETS[0])
    warm = plan(req, warm=WarmStart.from_plan(p, k))
    n = warm.metrics.transition_steps
    assert violations(req, warm.v[:n], warm.omega[:n]) == []
    _, areas = score(req.start.as_tuple(), warm.v, warm.omega, req.vehicle, req.roadway)
    assert warm.metrics.derived_area_m2 == pytest.approx(areas.derived_area_m2, abs=1e-12)


def test_a_warm_replan_is_deterministic() -> None:
    p = previous(STARTS[1])
    req = off_path(p, 3, *OFFSETS[0])
    a = plan(req, warm=WarmStart.from_plan(p, 3))
    b = plan(req, warm=WarmStart.from_plan(p, 3))
    assert np.array_equal(a.v, b.v) and np.array_equal(a.omega, b.omega)
    assert a.metrics.derived_area_m2 == b.metrics.derived_area_m2
    assert [(c.steps, c.guess, c.iterations) for c in a.solver.candidates] == [
        (c.steps, c.guess, c.iterations) for c in b.solver.candidates
    ]


def test_a_useless_warm_start_still_gives_the_cold_plan() -> None:
    """Controls that lead nowhere near the line: the warm solve does not cut nothing, so the
    cold search runs as well and its plan (or a better one) is returned."""
    req = request(*STARTS[0])
    junk = WarmStart((0.2,) * 15, (math.radians(-3.0),) * 15)
    warm, cold = plan(req, warm=junk), plan(req)
    assert warm.metrics.derived_area_m2 <= cold.metrics.derived_area_m2 + AREA_EQUAL_M2
    assert {c.guess for c in warm.solver.candidates} > {WARM_GUESS}


def test_a_warm_replan_builds_no_solver_after_warm_up(monkeypatch: pytest.MonkeyPatch) -> None:
    """The warm solves are main solves at the cold step counts: within ``solvers_for``."""
    warm_up(15)
    before = cached_solvers()
    used: set[tuple[int, str]] = set()
    get = candidates.get_nlp

    def recording(steps: int, variant: Variant = "main") -> CorrectionNLP:
        used.add((steps, variant))
        return get(steps, variant)

    monkeypatch.setattr(candidates, "get_nlp", recording)
    for start_pose in STARTS:
        warm_and_cold(start_pose, 2, OFFSETS[0])
    assert cached_solvers() == before
    assert used <= set(solvers_for(15))


def test_warm_start_checks_its_controls() -> None:
    with pytest.raises(InvalidParameter, match="same length"):
        WarmStart((0.5, 0.5), (0.0,))
    with pytest.raises(InvalidParameter, match="finite"):
        WarmStart((0.5,), (math.nan,))


def test_warm_start_from_a_plan_is_its_remaining_controls() -> None:
    p = previous(STARTS[0])
    w = WarmStart.from_plan(p, 4)
    assert w.v == tuple(p.v[4:]) and w.omega == tuple(p.omega[4:])


# --- the tracker replans warm ---------------------------------------------------------------


TRACKER = TrackerConfig(
    request=request(0.8, 0.0, 95.0, limits=Limits(max_steps=20)),
    replan=ReplanPolicy(max_replans=5),
    horizon_steps=30,
)


def test_the_tracker_replans_from_its_plans_remaining_controls() -> None:
    state, p = start(TRACKER)
    state = replace(state, index=3)
    w = warm_start(state)
    assert w is not None
    assert w.v == tuple(float(x) for x in p.v[3:])
    assert w.omega == tuple(float(x) for x in p.omega[3:])
    assert warm_start(replace(state, index=len(state.plan_v))) is None


def test_a_relocalised_tracker_plans_warm() -> None:
    state, p = start(TRACKER)
    state = replace(state, index=4)
    pose = p.poses[4] + np.array([0.01, 0.0, math.radians(0.1)])
    _, out = relocalise(TRACKER, state, pose)
    assert out.replanned and out.plan is not None
    assert out.plan.solver.candidates[0].guess == WARM_GUESS
