"""Section 8 of bench/plan_bench.py: plan latency on a roadway with bends against a straight one.

The same road-frame starts (chainage, lateral offset, heading against the tangent) are planned
on the default straight roadway and on a line + 30 m-radius right bend + line roadway (the
chainages put starts before, on and after the first tangent point), interleaved in this
process so that load drifts hit both alike. Target (issue 11): plan p95 on the bend within
1.5x of the straight case. Each plan's CPU time (``time.process_time``) is recorded next to
its wall time: on a machine shared with other work the CPU ratio is the steadier reading.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from bench._common import pct

BEND_P95_RATIO_TARGET = 1.5


@dataclass
class BendResult:
    straight_ms: list[float]
    bend_ms: list[float]
    straight_infeasible: int
    bend_infeasible: int
    bend_solve_ms: list[float]
    """Time of each NLP solve on the bend (its candidates)."""
    straight_solve_ms: list[float]
    straight_cpu_ms: list[float]
    """CPU time of each plan (``time.process_time``), as ``straight_ms``."""
    bend_cpu_ms: list[float]


def bend_roadway():  # type: ignore[no-untyped-def]
    """The bench's bend: 10 m straight, a 40 m right arc of radius 30 m, 40 m straight."""
    from planner.model.centre_line import ArcElement, CentreLine, LineElement
    from planner.model.roadway import Roadway

    elements = (LineElement(10.0), ArcElement(40.0, 30.0, "right"), LineElement(40.0))
    return Roadway.from_centre_line(CentreLine(2.0, 0.0, math.pi / 2, elements))


def run(n_starts: int, seed: int) -> BendResult:
    from planner.model.errors import PlanInfeasible
    from planner.model.problem import PlanRequest, Pose
    from planner.model.roadway import Roadway
    from planner.planning.nlp import get_nlp
    from planner.planning.search import plan, warm_up

    warm_up(15)
    for variant in ("main-bend", "elastic-bend"):
        get_nlp(15, variant)  # type: ignore[arg-type]
    get_nlp(10, "main-bend")
    rng = np.random.default_rng(seed)
    starts = [
        (rng.uniform(0.0, 20.0), rng.uniform(-1.2, 1.2), rng.uniform(-6.0, 6.0))
        for _ in range(n_starts)
    ]
    out = BendResult([], [], 0, 0, [], [], [], [])
    roads = {"straight": Roadway(), "bend": bend_roadway()}
    for s, d, h in starts:
        for name, road in roads.items():
            x, y, th = road.pose_to_mine(np.array([s, d, math.radians(h)]))
            req = PlanRequest(start=Pose(float(x), float(y), float(th)), roadway=road)
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                p = plan(req)
            except PlanInfeasible:
                p = None
            dt = (time.perf_counter() - t0) * 1e3
            cpu = (time.process_time() - c0) * 1e3
            if name == "bend":
                out.bend_ms.append(dt)
                out.bend_cpu_ms.append(cpu)
                out.bend_infeasible += p is None
            else:
                out.straight_ms.append(dt)
                out.straight_cpu_ms.append(cpu)
                out.straight_infeasible += p is None
            if p is not None:
                solves = [c.solve_time_ms for c in p.solver.candidates]
                (out.bend_solve_ms if name == "bend" else out.straight_solve_ms).extend(solves)
    return out


def rows(res: BendResult) -> list[list[object]]:
    s_cpu, b_cpu = res.straight_cpu_ms, res.bend_cpu_ms
    return [
        ["straight roadway", pct(res.straight_ms, 50), pct(res.straight_ms, 95),
         pct(s_cpu, 50), pct(s_cpu, 95), pct(res.straight_solve_ms, 50),
         res.straight_infeasible, len(res.straight_ms)],
        ["line + 30 m right bend + line", pct(res.bend_ms, 50), pct(res.bend_ms, 95),
         pct(b_cpu, 50), pct(b_cpu, 95), pct(res.bend_solve_ms, 50),
         res.bend_infeasible, len(res.bend_ms)],
        ["ratio bend / straight", pct(res.bend_ms, 50) / pct(res.straight_ms, 50),
         pct(res.bend_ms, 95) / pct(res.straight_ms, 95),
         pct(b_cpu, 50) / pct(s_cpu, 50), cpu_p95_ratio(res),
         pct(res.bend_solve_ms, 50) / pct(res.straight_solve_ms, 50), "-", "-"],
    ]  # fmt: skip


HEADERS = [
    "roadway", "p50 [ms]", "p95 [ms]", "CPU p50 [ms]", "CPU p95 [ms]", "NLP solve p50 [ms]",
    "infeasible", "n",
]  # fmt: skip


def p95_ratio(res: BendResult) -> float:
    return pct(res.bend_ms, 95) / pct(res.straight_ms, 95)


def cpu_p95_ratio(res: BendResult) -> float:
    """The p95 ratio of the plans' CPU times (steadier than wall time under load)."""
    return pct(res.bend_cpu_ms, 95) / pct(res.straight_cpu_ms, 95)
