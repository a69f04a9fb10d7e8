"""The step-count search of the infeasibility diagnosis, as pure functions of the answers.

When a request is infeasible at its step limit N, the diagnosis looks for the smallest step count
that would do: elastic solves at 2N, 4N, ... up to ``MAX_STEPS_CAP``, then a few bisection steps
(planner/planning/diagnosis.py runs it with the elastic NLP as the feasibility test). Which
counts it asks about depends only on the answers, so ``diagnosis_step_counts`` can list every
count it may ask, whatever they are: the solvers ``planning.warm_up`` builds in advance.
"""

from __future__ import annotations

from collections.abc import Callable

from planner.model.problem import MAX_STEPS_CAP


def step_count_search(
    n_max: int, bisections: int, feasible: Callable[[int], bool]
) -> tuple[int | None, bool]:
    """The step-count search of the infeasibility diagnosis, over a feasibility test.

    ``n_max`` is known infeasible. Probes at 2N, 4N, ... (capped at MAX_STEPS_CAP) until one is
    feasible, then at most ``bisections`` bisection steps between it and the last infeasible
    probe. Which counts it probes depends only on the answers of ``feasible``, so the answer is
    deterministic for a request. Returns ``(n, exact)``; when the bisection stopped early
    ``exact`` is False and ``n`` is the smallest count proven feasible (an upper bound);
    ``(None, True)`` when even the cap is infeasible or ``n_max`` is the cap.

    >>> step_count_search(15, 1, lambda n: n >= 33)  # 30 no, 40 yes, 35 yes: at most 35
    (35, False)
    >>> step_count_search(15, 6, lambda n: n >= 33)
    (33, True)
    >>> step_count_search(15, 1, lambda n: False)
    (None, True)
    """
    lo, hi = step_count_bracket(n_max, bisections, feasible)
    if hi is None:
        return None, True
    return hi, hi - lo <= 1


def step_count_bracket(
    n_max: int, bisections: int, feasible: Callable[[int], bool]
) -> tuple[int, int | None]:
    """What the search proved: ``(lo, hi)``, ``lo`` the largest count found infeasible
    (``n_max`` at least), ``hi`` the smallest found feasible (None: none up to the cap).

    The probes are those of ``step_count_search``; ``hi - lo == 1`` pins the count exactly.

    >>> step_count_bracket(15, 1, lambda n: n >= 33)  # 30 no, 40 yes, 35 yes
    (30, 35)
    >>> step_count_bracket(15, 1, lambda n: False)
    (40, None)
    """
    lo = n_max
    for hi in doubling_probes(n_max):
        if feasible(hi):
            break
        lo = hi
    else:
        return lo, None
    for _ in range(bisections):
        if hi - lo <= 1:
            break
        mid = (lo + hi) // 2
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    return lo, hi


def doubling_probes(n_max: int) -> tuple[int, ...]:
    """The step counts the diagnosis probes first: 2N, 4N, ... up to MAX_STEPS_CAP.

    >>> doubling_probes(15)
    (30, 40)
    >>> doubling_probes(40)
    ()
    """
    probes: list[int] = []
    n = n_max
    while n < MAX_STEPS_CAP:
        n = min(MAX_STEPS_CAP, 2 * n)
        probes.append(n)
    return tuple(probes)


def diagnosis_step_counts(n_max: int, bisections: int) -> tuple[int, ...]:
    """Every step count ``step_count_search`` can probe for ``n_max``, whatever the answers.

    The doubling probes, and between each probe and the one before it (``n_max`` first) every
    midpoint a bisection of depth ``bisections`` can reach. Sorted.

    >>> diagnosis_step_counts(15, 1)
    (22, 30, 35, 40)
    """
    counts: set[int] = set()
    lo = n_max
    for hi in doubling_probes(n_max):
        counts.add(hi)
        counts |= _midpoints(lo, hi, bisections)
        lo = hi
    return tuple(sorted(counts))


def _midpoints(lo: int, hi: int, depth: int) -> set[int]:
    """The midpoints a bisection of ``(lo, hi)`` reaches within ``depth`` steps, either way."""
    if depth <= 0 or hi - lo <= 1:
        return set()
    mid = (lo + hi) // 2
    return {mid} | _midpoints(lo, mid, depth - 1) | _midpoints(mid, hi, depth - 1)
