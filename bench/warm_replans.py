"""The warm-replan section of bench/plan_bench.py: a replan from 1 cm / 0.1 deg off a plan's path.

For each start, the cold plan is made; then from the pose after every transition step k (moved
1 cm sideways and turned 0.1 deg, the sign alternating with k) the same request is planned cold
and warm (``WarmStart.from_plan(previous, k)``), interleaved, ``rounds`` times each, in this
process. Reported: latency percentiles of both, their ratio, how often the warm path returned
without the cold search (the plan cuts nothing), and the exact areas of warm against cold.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from bench._common import pct

LATERAL_M = 0.01  # [m] the replan's start off the previous plan's path
HEADING_DEG = 0.1  # [deg]
AREA_EQUAL_M2 = 1e-6


@dataclass
class WarmReplanResult:
    cold_ms: list[float]
    warm_ms: list[float]
    fast_ms: list[float]
    """Warm replans that returned from the warm solves alone."""
    fallback_ms: list[float]
    """Warm replans after which the cold search ran too (the warm plan cuts something)."""
    warm_nlp_ms: list[float]
    """Time inside the NLP solves of the fast-path warm replans."""
    equal: int
    better: int
    worse: int
    worst_m2: float
    """Largest warm minus cold exact area [m^2] (<= 1e-6: never worse)."""
    cases: int
    cold_cpu_ms: list[float]
    """CPU time (``time.process_time``) of each cold plan, as ``cold_ms``."""
    warm_cpu_ms: list[float]
    corrected_ms: list[float]
    """Fast-path warm replans that took no NLP solve (the corrected previous controls)."""
    with_region_ms: list[float] = field(default_factory=list)
    """Each warm replan plus reading its swept region (what a plot or an HTTP answer needs;
    a plan that cuts nothing computes it on first read)."""
    deferred: int = 0
    """Warm replans whose region was left for its first read."""
    clean_ms: list[float] = field(default_factory=list)
    """Warm replans along previous plans that cut nothing (derived area 0)."""
    cutting_ms: list[float] = field(default_factory=list)
    """Warm replans along previous plans that cut rock: each one is a real optimisation."""


def run(starts: list[tuple[float, float, float]], rounds: int) -> WarmReplanResult:
    """Cold and warm replans from every transition step of the plans from ``starts``
    ((s, d, heading_deg) in the road frame)."""
    from planner.model.problem import Pose
    from planner.planning.search import CORRECTED_STATUS, WARM_GUESS, WarmStart, plan
    from tests.common import request_in_road_frame

    cases = []
    for s, d, h in starts:
        p = plan(request_in_road_frame(s, d, h))
        for k in range(1, p.metrics.transition_steps):
            sign = 1.0 if k % 2 else -1.0
            x, y, th = p.poses[k]
            lat = sign * LATERAL_M
            start = Pose(
                float(x - lat * math.sin(th)),
                float(y + lat * math.cos(th)),
                float(th + sign * math.radians(HEADING_DEG)),
            )
            cases.append(
                (
                    replace(p.request, start=start),
                    WarmStart.from_plan(p, k),
                    p.metrics.derived_area_m2,
                )
            )
    out = WarmReplanResult([], [], [], [], [], 0, 0, 0, -math.inf, len(cases), [], [], [])
    for r in range(rounds):
        for req, warm, previous_m2 in cases:
            t0, c0 = time.perf_counter(), time.process_time()
            cold = plan(req)
            out.cold_ms.append((time.perf_counter() - t0) * 1e3)
            out.cold_cpu_ms.append((time.process_time() - c0) * 1e3)
            t0, c0 = time.perf_counter(), time.process_time()
            hot = plan(req, warm=warm)
            dt = (time.perf_counter() - t0) * 1e3
            out.warm_cpu_ms.append((time.process_time() - c0) * 1e3)
            out.warm_ms.append(dt)
            (out.cutting_ms if previous_m2 > 0.0 else out.clean_ms).append(dt)
            out.deferred += not hot.metrics.swept.computed
            t0 = time.perf_counter()
            hot.swept_region  # noqa: B018 (the read computes it)
            out.with_region_ms.append(dt + (time.perf_counter() - t0) * 1e3)
            if all(c.guess == WARM_GUESS for c in hot.solver.candidates):
                out.fast_ms.append(dt)
                out.warm_nlp_ms.append(sum(c.solve_time_ms for c in hot.solver.candidates))
                if all(c.status == CORRECTED_STATUS for c in hot.solver.candidates):
                    out.corrected_ms.append(dt)
            else:
                out.fallback_ms.append(dt)
            if r == 0:
                diff = hot.metrics.derived_area_m2 - cold.metrics.derived_area_m2
                out.worst_m2 = max(out.worst_m2, diff)
                if diff > AREA_EQUAL_M2:
                    out.worse += 1
                elif diff < -AREA_EQUAL_M2:
                    out.better += 1
                else:
                    out.equal += 1
    return out


def rows(res: WarmReplanResult) -> list[list[object]]:
    """The section's table rows: what, p50, p95, count."""

    def row(name: str, xs: list[float]) -> list[object]:
        return [name, pct(xs, 50), pct(xs, 95), len(xs)]

    return [
        row("cold plan (same requests)", res.cold_ms),
        row("warm replan, all", res.warm_ms),
        row("  warm, fast path (cuts nothing: warm solves only)", res.fast_ms),
        row("  warm, then cold search (warm solve cut something)", res.fallback_ms),
        row("    of which corrected, no NLP solve", res.corrected_ms),
        row("  NLP solves (or the correction) inside the fast path", res.warm_nlp_ms),
        row("  along previous plans that cut nothing", res.clean_ms),
        row("  along previous plans that cut rock", res.cutting_ms),
        row("warm replan, then its swept region read", res.with_region_ms),
        row("cold plan, CPU time", res.cold_cpu_ms),
        row("warm replan, CPU time", res.warm_cpu_ms),
        [
            "ratio warm / cold, all",
            pct(res.warm_ms, 50) / pct(res.cold_ms, 50),
            pct(res.warm_ms, 95) / pct(res.cold_ms, 95),
            "-",
        ],
    ]


def areas_note(res: WarmReplanResult) -> str:
    return (
        f"exact area, warm vs cold over {res.cases} replans: equal (1e-6 m^2) {res.equal}, "
        f"warm smaller {res.better}, warm larger {res.worse} (largest warm - cold "
        f"{res.worst_m2:+.1e} m^2)"
    )


def median_ratio(res: WarmReplanResult) -> float:
    return float(np.median(res.warm_ms) / np.median(res.cold_ms))
