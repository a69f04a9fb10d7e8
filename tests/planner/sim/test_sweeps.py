"""The executor seam of the sweeps (planner/sim/sweeps.py) and the gain search run through it.

The search's scores against the candidates simulated one by one by hand; one batch of
candidates x seeds handed to the map, candidate-major; a map that runs the items in another
order (as a cluster does) gives the same trials.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import pytest

from planner.sim import tuning
from planner.sim.scenarios import scenario
from planner.sim.simulation import SeedRun, initial_plan_for, simulate
from planner.sim.sweeps import serial_map

SEEDS = [0, 1]
TRIALS = 2
SEED = 5


@pytest.fixture(scope="module")
def config() -> Any:
    return scenario("traj1-clean")


def test_serial_map_keeps_the_order_and_reports_every_result() -> None:
    seen: list[int] = []
    assert serial_map(lambda x: x * x, [3, 1, 2], seen.append) == [9, 1, 4]
    assert seen == [9, 1, 4]
    assert serial_map(abs, []) == []


def test_the_search_scores_each_candidate_over_the_seeds(config: Any) -> None:
    batches: list[list[SeedRun]] = []

    def recording(fn: Callable[[Any], Any], items: Sequence[Any], on_result: Any = None) -> Any:
        batches.append(list(items))
        return serial_map(fn, items, on_result)

    trials = tuning.tune(config, SEEDS, TRIALS, SEED, map_runs=recording)
    first = initial_plan_for(config)
    candidates = tuning.gain_candidates(TRIALS, SEED)
    # one batch, candidate-major: (candidate 0, seed 0), (candidate 0, seed 1), (candidate 1, ...)
    [batch] = batches
    assert [(r.config.gains, r.config.seed) for r in batch] == [
        (g, s) for g in candidates for s in SEEDS
    ]
    for trial, gains in zip(trials, candidates, strict=True):
        by_hand = [simulate(replace(config, gains=gains, seed=s), first).metrics for s in SEEDS]
        assert trial.gains == gains
        assert (trial.lateral_m, trial.along_m, trial.converged_share, trial.score) == (
            tuning.score_runs(by_hand)
        )


def test_a_map_that_runs_the_items_in_another_order_gives_the_same_trials(config: Any) -> None:
    def backwards(fn: Callable[[Any], Any], items: Sequence[Any], on_result: Any = None) -> Any:
        results = {i: fn(items[i]) for i in reversed(range(len(items)))}
        return [results[i] for i in range(len(items))]

    assert tuning.tune(config, SEEDS, TRIALS, SEED, map_runs=backwards) == tuning.tune(
        config, SEEDS, TRIALS, SEED
    )
