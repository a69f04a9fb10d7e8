"""Controller-gain search by closed-loop simulation over seeds (``roadheader tune``).

The paper picked its gains by trial and error; this is the same search, done by machine: the
default gains, then seeded uniform draws from ``GAIN_BOUNDS`` (draws that violate the
discrete-time stability condition ``k + eps/delta < 1`` are redrawn), each scored over the same
seeds. Reproducible: the same seed gives the same candidates and scores.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from planner.control.law import ControllerGains
from planner.model.errors import InvalidParameter, PlannerError
from planner.sim.simulation import (
    SeedRun,
    SimulationConfig,
    SimulationMetrics,
    initial_plan_for,
    run_seed,
)
from planner.sim.sweeps import RunMap, serial_map

GAIN_BOUNDS: dict[str, tuple[float, float]] = {
    "k1": (0.3, 0.98),  # [1/step]
    "k2": (0.3, 0.98),  # [1/step]
    "k_lateral": (0.25, 3.0),  # [1/m]
    "eps1": (0.0, 0.05),  # [m/step]
    "eps2": (0.0, 0.01),  # [rad/step]
}
"""The box the random search draws ControllerGains from (the boundary layers keep defaults)."""

NOT_CONVERGED_PENALTY_M = 0.5
"""Score added per unit share of runs that never converged [m] (0.5 m if none converged)."""

SCORE_HELP = (
    "score [m] = mean residual_lateral_m + mean residual_along_m "
    f"+ {NOT_CONVERGED_PENALTY_M:g} m x the share of runs that never converged "
    "(a candidate whose filter diverges or whose plan fails scores inf); lower is better"
)


@dataclass(frozen=True)
class Trial:
    """One candidate of the gain search and its score over the seeds."""

    index: int
    """0 is the default gains; 1.. are random draws."""
    gains: ControllerGains
    lateral_m: float
    """Mean residual_lateral_m over the seeds [m]."""
    along_m: float
    """Mean residual_along_m over the seeds [m]."""
    converged_share: float
    score: float
    """See ``SCORE_HELP`` [m]."""


def gain_candidates(trials: int, seed: int) -> list[ControllerGains]:
    """The default gains, then ``trials - 1`` valid uniform draws from ``GAIN_BOUNDS``."""
    rng = np.random.default_rng(seed)
    out = [ControllerGains()]
    while len(out) < trials:
        draw = {name: float(rng.uniform(lo, hi)) for name, (lo, hi) in GAIN_BOUNDS.items()}
        try:
            out.append(replace(ControllerGains(), **draw))
        except InvalidParameter:  # k + eps/delta >= 1 would overshoot: draw again
            continue
    return out


def score_runs(metrics: Sequence[SimulationMetrics]) -> tuple[float, float, float, float]:
    """(mean residual lateral [m], mean residual along [m], converged share, score [m])."""
    lat = float(np.mean([m.residual_lateral_m for m in metrics]))
    along = float(np.mean([m.residual_along_m for m in metrics]))
    share = float(np.mean([m.converged_step is not None for m in metrics]))
    return lat, along, share, lat + along + NOT_CONVERGED_PENALTY_M * (1.0 - share)


def run_metrics(run: SeedRun) -> SimulationMetrics | None:
    """The metrics of one run of the search; None when a planner error ended it (the function
    ``tune`` maps)."""
    try:
        return run_seed(run).metrics
    except PlannerError:
        return None


def tune(
    config: SimulationConfig,
    seeds: Sequence[int],
    trials: int,
    seed: int,
    on_run: Callable[[], None] | None = None,
    map_runs: RunMap = serial_map,
) -> list[Trial]:
    """Score every candidate of ``gain_candidates``; the list is in candidate order.

    The initial plan does not depend on the gains, so it is planned once and shared by every
    run of every trial; replans still happen inside the runs. The candidates x seeds runs go
    through ``map_runs`` as one batch (in this process, in order, by default); ``on_run`` is
    called after each run (progress).
    """
    first = initial_plan_for(config)
    candidates = gain_candidates(trials, seed)
    runs = [SeedRun(replace(config, gains=g, seed=s), first) for g in candidates for s in seeds]
    done = None if on_run is None else lambda _: on_run()
    results = map_runs(run_metrics, runs, done)
    out = []
    for i, gains in enumerate(candidates):
        mine = results[i * len(seeds) : (i + 1) * len(seeds)]
        metrics = [m for m in mine if m is not None]
        if len(metrics) < len(mine) or not metrics:
            out.append(Trial(i, gains, math.inf, math.inf, 0.0, math.inf))
            continue
        out.append(Trial(i, gains, *score_runs(metrics)))
    return out
