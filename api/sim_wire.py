"""The wire shapes of a multi-seed simulation, shared by ``roadheader simulate --json`` and (later)
``POST /v1/simulations``: plain JSON-ready dicts, SI units, the unit in every numeric key's name.

    {"scenario": NAME,
     "runs": [{"seed", "converged_step", "residual_lateral_m", ..., "replans"}, ...],
     "summary": {metric: {"mean", "std", "worst", "count"}, ...}}

``converged_step`` is null for a run that never converged; a summary statistic over no values
(for example ``converged_step`` when no run converged) is null, never NaN, so the output is strict
JSON.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from planner.sim.simulation import RUN_METRICS, SimulationResult, Summary, summarise

RUN_KEYS = ("seed", *RUN_METRICS)
"""Keys of one run object, in order."""

SUMMARY_KEYS = ("mean", "std", "worst", "count")
"""Keys of one summary statistic."""


def _finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None


def run_json(result: SimulationResult) -> dict[str, Any]:
    """One run's metrics: ``seed`` then the metrics of ``RUN_METRICS`` (ints stay ints)."""
    m = result.metrics
    out: dict[str, Any] = {"seed": result.config.seed}
    for name in RUN_METRICS:
        value = getattr(m, name)
        out[name] = value if value is None or isinstance(value, int) else float(value)
    return out


def summary_json(summary: dict[str, Summary]) -> dict[str, dict[str, Any]]:
    """``summarise``'s statistics as ``{metric: {"mean", "std", "worst", "count"}}``."""
    return {
        name: {
            "mean": _finite_or_none(s.mean),
            "std": _finite_or_none(s.std),
            "worst": _finite_or_none(s.worst),
            "count": s.count,
        }
        for name, s in summary.items()
    }


def simulation_json(name: str, results: Sequence[SimulationResult]) -> dict[str, Any]:
    """The whole answer for scenario ``name`` run once per result (one result per seed)."""
    return {
        "scenario": name,
        "runs": [run_json(r) for r in results],
        "summary": summary_json(summarise([r.metrics for r in results])),
    }
