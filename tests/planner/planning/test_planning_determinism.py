"""The planner's path is a function of the request alone: the step-count search of the
infeasibility diagnosis, the solvers a request can touch (``solvers_for``, built by
``warm_up``), the same answer twice, and a ``SolverFailed`` that tells the true status.

(tests/test_load.py checks the same answers on a loaded machine.)
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from planner.model.errors import PlanInfeasible, SolverFailed
from planner.model.problem import MAX_STEPS_CAP, Requirements
from planner.planning import candidates
from planner.planning.nlp import CorrectionNLP, cached_solvers, get_nlp
from planner.planning.nlp_layout import NLPResult
from planner.planning.search import PlannerOptions, fewer_steps, plan, solvers_for, warm_up
from planner.planning.step_search import diagnosis_step_counts, step_count_search
from tests.common import request

# --- the step-count search, over any feasibility answers -------------------------------------


class _Undecided(Exception):
    """The search asked past the answers given."""


def reachable_counts(n_max: int, bisections: int) -> set[int]:
    """Every count ``step_count_search`` asks about, over every sequence of answers.

    A depth-first walk over the answer sequences: each run answers with a prefix and stops at
    the first question past it, which then branches into a yes and a no.
    """
    asked: set[int] = set()
    prefixes: list[tuple[bool, ...]] = [()]
    while prefixes:
        prefix = prefixes.pop()
        questions: list[int] = []

        def feasible(n: int, prefix: tuple[bool, ...] = prefix, qs: list[int] = questions) -> bool:
            qs.append(n)
            if len(qs) > len(prefix):
                raise _Undecided
            return prefix[len(qs) - 1]

        try:
            step_count_search(n_max, bisections, feasible)
        except _Undecided:
            prefixes += [(*prefix, True), (*prefix, False)]
        asked.update(questions)
    return asked


@pytest.mark.parametrize("bisections", [0, 1, 2, 3])
@pytest.mark.parametrize("n_max", [1, 2, 5, 6, 13, 15, 20, 21, 39, 40])
def test_diagnosis_step_counts_are_exactly_the_counts_the_search_can_ask(
    n_max: int, bisections: int
) -> None:
    assert set(diagnosis_step_counts(n_max, bisections)) == reachable_counts(n_max, bisections)


def test_diagnosis_step_counts_by_hand() -> None:
    # N = 15: probes 30 and 40; one bisection of (15, 30) asks 22, of (30, 40) asks 35
    assert diagnosis_step_counts(15, 1) == (22, 30, 35, 40)
    # N = 10, two bisections: probes 20, 40; (10, 20) -> 15, then 12 or 17;
    # (20, 40) -> 30, then 25 or 35
    assert diagnosis_step_counts(10, 2) == (12, 15, 17, 20, 25, 30, 35, 40)
    assert diagnosis_step_counts(40, 3) == ()  # at the cap there is nothing to search
    assert diagnosis_step_counts(15, 0) == (30, 40)


@pytest.mark.parametrize("bisections", [0, 1, 2, 6])
@pytest.mark.parametrize("n_max", [1, 7, 15, 20, 39])
def test_the_search_brackets_the_smallest_feasible_count(n_max: int, bisections: int) -> None:
    """Against a monotone test with a known threshold t: ``exact`` gives t itself, otherwise a
    count >= t that is feasible; beyond the cap, none. Six bisections always pin t (40 < 2^6)."""
    for t in range(n_max + 1, MAX_STEPS_CAP + 2):
        n, exact = step_count_search(n_max, bisections, lambda k, t=t: k >= t)
        if t > MAX_STEPS_CAP:
            assert (n, exact) == (None, True)
            continue
        assert n is not None and n >= t, (t, n)
        assert not exact or n == t, (t, n)
        if bisections >= 6:
            assert exact


# --- the solvers a request can touch ----------------------------------------------------------


def test_solvers_for_the_default_step_limit_by_hand() -> None:
    # main 15 and the 10-step tie-breaker (ceil(2/3 * 15)); elastic 15 for the feasibility
    # check, 30 and 40 (doubling), 22 and 35 (one bisection of (15, 30) and of (30, 40))
    assert set(solvers_for(15)) == {
        (10, "main"),
        (15, "main"),
        (15, "elastic"),
        (22, "elastic"),
        (30, "elastic"),
        (35, "elastic"),
        (40, "elastic"),
    }


@pytest.mark.parametrize("n_max", range(1, MAX_STEPS_CAP + 1))
def test_solvers_for_covers_every_path_of_the_search(n_max: int) -> None:
    options = PlannerOptions()
    keys = set(solvers_for(n_max, options))
    assert {(n_max, "main"), (n_max, "elastic"), (fewer_steps(n_max, options), "main")} <= keys
    for n in reachable_counts(n_max, options.diagnosis_bisections):
        assert (n, "elastic") in keys


class _Recorder:
    """``candidates.get_nlp`` that records which solvers a plan asks for."""

    def __init__(self) -> None:
        self.used: set[tuple[int, str]] = set()
        self._get = candidates.get_nlp

    def __call__(self, steps: int, variant: Any = "main") -> CorrectionNLP:
        self.used.add((steps, variant))
        return self._get(steps, variant)


INFEASIBLE = (
    # the slowest diagnosis: the step-count search probes 30, 40 and bisects to 35
    Requirements(head_may_cross_centre_line=False),
    Requirements(constant_controls=True),
    Requirements(final_along_max_m=1.0),
)


@pytest.mark.slow
def test_after_warm_up_no_plan_or_diagnosis_builds_a_solver(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    warm_up(15)
    before = cached_solvers()
    recorder = _Recorder()
    monkeypatch.setattr(candidates, "get_nlp", recorder)
    plan(request())  # feasible: the arc heuristic's path
    plan(request(3.3, 0.0, 86.0))  # feasible, mirrored
    for requirements in INFEASIBLE:
        with pytest.raises(PlanInfeasible):
            plan(request(requirements=requirements))
    assert cached_solvers() == before
    assert recorder.used <= set(solvers_for(15))
    assert (35, "elastic") in recorder.used  # the diagnosis did go deep


# --- the same answer twice, and the truth when the solver fails ------------------------------


def test_the_same_request_gives_the_same_plan_to_the_bit() -> None:
    first, second = plan(request()), plan(request())
    assert first.v.tobytes() == second.v.tobytes()
    assert first.omega.tobytes() == second.omega.tobytes()
    strip = [replace(c, solve_time_ms=0.0) for c in first.solver.candidates]
    assert strip == [replace(c, solve_time_ms=0.0) for c in second.solver.candidates]


def test_the_same_infeasible_request_gives_the_same_diagnosis() -> None:
    req = request(requirements=Requirements(constant_controls=True))
    messages = set()
    for _ in range(2):
        with pytest.raises(PlanInfeasible) as info:
            plan(req)
        messages.add((info.value.message, info.value.blocking))
    assert len(messages) == 1


def _failing(variant: str, status: str) -> Any:
    """``CorrectionNLP.solve`` whose ``variant`` solves end unconverged with ``status``."""
    solve = CorrectionNLP.solve

    def fake(self: CorrectionNLP, *args: Any, **kwargs: Any) -> NLPResult:
        res = solve(self, *args, **kwargs)
        if self.variant != variant:
            return res
        return replace(res, status=status, success=False, iterations=300)

    return fake


@pytest.mark.parametrize(
    ("start", "tried"),
    [
        # the arc heuristic does not make it: the feasibility check, then one main solve
        ((0.8, 0.0, 95.0), ["15 steps from the elastic guess"]),
        # it does, within the tie-breaking 10 steps: main 10 and 15 from it, then as above
        (
            (1.7, 0.0, 91.0),
            [
                "10 steps from the arc guess",
                "15 steps from the arc guess",
                "15 steps from the elastic guess",
            ],
        ),
    ],
)
def test_main_solves_at_their_iteration_cap_are_solver_failed_naming_each(
    start: tuple[float, float, float], tried: list[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(CorrectionNLP, "solve", _failing("main", "Maximum_Iterations_Exceeded"))
    with pytest.raises(SolverFailed) as info:
        plan(request(*start))
    exc = info.value
    assert exc.status == "Maximum_Iterations_Exceeded"
    assert "not_started" not in exc.message and "budget" not in exc.message
    assert not hasattr(exc, "budget_exhausted")  # there is no budget to exhaust
    # the feasibility check did run and proved a plan exists: the message says so
    assert "feasibility check needs no relaxation" in exc.message
    named = exc.message.split("verified one: ")[1].split("; ")
    assert named == [f"{t}: Maximum_Iterations_Exceeded after 300 iterations" for t in tried]


def test_an_unconverged_feasibility_check_is_solver_failed_naming_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(
        CorrectionNLP, "solve", _failing("elastic", "Restoration_Failed")
    )  # constant controls from the worked example: the arc guess proves nothing
    with pytest.raises(SolverFailed) as info:
        plan(request(requirements=Requirements(constant_controls=True)))
    assert info.value.status == "Restoration_Failed"
    assert "feasibility check" in info.value.message
    assert "Restoration_Failed after 300 iterations" in info.value.message


def test_the_planner_options_hold_no_time() -> None:
    fields = set(PlannerOptions.__dataclass_fields__)
    assert fields == {"diagnosis_bisections", "fewer_steps_fraction"}


def test_ipopt_is_bounded_by_iterations_only(monkeypatch: pytest.MonkeyPatch) -> None:
    """The options every solver is compiled with: an iteration cap, no clock."""
    import casadi as ca

    from planner.planning import nlp

    seen: list[dict[str, Any]] = []
    nlpsol = ca.nlpsol

    def spy(*args: Any) -> Any:
        seen.append(dict(args[-1]))
        return nlpsol(*args)

    monkeypatch.setattr(ca, "nlpsol", spy)
    for variant in ("main", "elastic", "main-bend"):
        CorrectionNLP(2, variant)  # type: ignore[arg-type]
    # the bend main solver has a twin with the probe's cap (the search's first solve on a bend)
    caps = [opts["ipopt.max_iter"] for opts in seen]
    assert caps == [nlp.MAX_ITERATIONS] * 3 + [nlp.PROBE_ITERATIONS]
    for opts in seen:
        assert not [k for k in opts if "time" in k and k != "print_time"], opts


def test_only_a_bend_main_solver_has_a_probe() -> None:
    """``solve(probe=True)`` on a solver without the twin is refused, not run uncapped."""
    frame = candidates.nlp_frame(request(0.8, 0.0, 95.0))
    guess = np.full(2, 0.8), np.zeros(2)
    with pytest.raises(ValueError, match="probe"):
        get_nlp(2, "main").solve(frame.params, frame.bounds, *guess, probe=True)
