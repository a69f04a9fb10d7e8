"""The infeasibility diagnosis: every single requirement whose relaxation alone makes the request
feasible is named, switches included, and the step count says exactly what was proven."""

from __future__ import annotations

import functools
from dataclasses import replace

import pytest

from planner.model.errors import PlanInfeasible, Relaxation
from planner.model.problem import Limits, PlanRequest, Requirements
from planner.planning.search import PlannerOptions, plan
from tests.common import request
from tests.oracle import check_plan, relaxed

NO_CROSSING = request(1.25, 0.0, 95.8, requirements=Requirements(head_may_cross_centre_line=False))
"""0.75 m left of the line, 5.8 deg away, and the head may not cross: infeasible in 15 steps."""


@functools.cache
def diagnosis(req: PlanRequest, bisections: int = 1) -> PlanInfeasible:
    with pytest.raises(PlanInfeasible) as info:
        plan(req, PlannerOptions(diagnosis_bisections=bisections))
    return info.value


def by_name(exc: PlanInfeasible) -> dict[str, Relaxation]:
    return {b.requirement: b for b in exc.blocking}


def test_the_crossing_rule_is_named_next_to_the_tolerance_and_the_step_count() -> None:
    exc = diagnosis(NO_CROSSING)
    names = by_name(exc)
    assert set(names) == {
        "requirements.terminal_lateral_tol_m",
        "requirements.head_may_cross_centre_line",
        "limits.max_steps",
    }
    assert all(b.alone for b in exc.blocking)
    crossing = names["requirements.head_may_cross_centre_line"]
    assert (crossing.current, crossing.feasible_from) == (False, True)
    assert crossing.message.startswith(
        "head_may_cross_centre_line false: feasible when the head may cross the centre line"
    )
    assert exc.message.startswith("no plan meets the requirements: ")


def test_the_step_count_says_what_the_coarse_search_proved() -> None:
    """One bisection: 30 (2N) infeasible, 40 feasible, then 35 feasible: the count is in
    (30, 35], and the message says so rather than "at most 35"."""
    steps = by_name(diagnosis(NO_CROSSING))["limits.max_steps"]
    assert (steps.current, steps.feasible_from) == (15, 35)
    assert steps.message == (
        "step-count limit 15: needs more than 30 and at most 35 steps "
        "(feasible with 35, infeasible with 30)"
    )


@pytest.mark.slow
def test_the_proven_step_counts_hold_when_planned() -> None:
    """The bracket checked by the planner itself: 35 steps give a plan, 30 do not."""
    check_plan(plan(relaxed(NO_CROSSING, by_name(diagnosis(NO_CROSSING))["limits.max_steps"])))
    with pytest.raises(PlanInfeasible):
        plan(replace(NO_CROSSING, limits=Limits(max_steps=30)))


@pytest.mark.slow
def test_an_exact_step_count_is_worded_as_exact() -> None:
    """Enough bisections pin the count: feasible with n, infeasible with n - 1."""
    steps = by_name(diagnosis(NO_CROSSING, 6))["limits.max_steps"]
    n = steps.feasible_from
    assert isinstance(n, int) and 30 < n <= 35
    assert steps.message == (
        f"step-count limit 15: needs {n} steps (feasible with {n}, infeasible with {n - 1})"
    )


@pytest.mark.slow
def test_each_named_relaxation_alone_makes_the_request_feasible() -> None:
    failures = []
    for b in diagnosis(NO_CROSSING).blocking:
        try:
            check_plan(plan(relaxed(NO_CROSSING, b)))
        except PlanInfeasible as exc:
            failures.append(f"{b.requirement} = {b.feasible_from}: {exc}")
    assert not failures, failures


def test_a_requirement_that_does_not_suffice_alone_is_not_named() -> None:
    """The heading tolerance is not the trouble from this start: it is tried and left out."""
    assert "requirements.terminal_heading_tol_deg" not in by_name(diagnosis(NO_CROSSING))


def test_constant_controls_are_worded_as_the_switch_they_are() -> None:
    exc = diagnosis(request(requirements=Requirements(constant_controls=True)))
    switch = by_name(exc)["requirements.constant_controls"]
    assert (switch.current, switch.feasible_from) == (True, False)
    assert switch.message == "constant_controls true: feasible with per-step controls"
