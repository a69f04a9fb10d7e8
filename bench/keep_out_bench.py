"""Keep-out zone benchmark: plan latency with and without zones, and what the NLP's model of a
zone costs (docs/model.md, "Keep-out zones").

Run from the repository root::

    .venv/bin/python bench/keep_out_bench.py [--starts 40] [--seed 0]

For ``--starts`` seeded random starts 0.6-1.6 m off the default line (either side, up to 6 deg
off its heading), each request is planned four ways after ``warm_up(15)`` and
``warm_up(15, zones=True)``: without zones; with a zone out of reach (40 m ahead); with a zone
near the plan that the zone-free plan clears (beside the corridor on the far side); and with a
zone where the zone-free plan cuts (a box 2 m deep around a point of the derived region drawn
at random, its inner edge up to 15 cm inside that point and clear of the start footprint). The
last is also planned with an optimistic model of the zone (no widening of its chainage
interval, no margin: not conservative), which measures what the conservative model costs in
area where both verify.
Prints p50/p95 latencies per case, outcomes, and area ratios.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import shapely

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import code_state, pct
from planner.model.errors import PlanInfeasible, SolverFailed
from planner.model.keep_out import KeepOutZone
from planner.model.problem import PlanRequest, Pose
from planner.planning import candidates
from planner.planning.geometry import derived_region, footprints
from planner.planning.search import plan, warm_up
from planner.planning.zones import ZoneModel, zone_model


def box(req: PlanRequest, s_lo: float, s_hi: float, d_lo: float, d_hi: float) -> KeepOutZone:
    ring = np.array([[s_lo, d_lo], [s_hi, d_lo], [s_hi, d_hi], [s_lo, d_hi]])
    return KeepOutZone("zone", tuple(map(tuple, req.roadway.to_mine(ring).tolist())))


def timed(req: PlanRequest) -> tuple[float, object]:
    t0 = time.perf_counter()
    try:
        out: object = plan(req)
    except (PlanInfeasible, SolverFailed) as exc:
        out = exc
    return (time.perf_counter() - t0) * 1e3, out


def optimistic(model: ZoneModel | None) -> ZoneModel | None:
    return None if model is None else replace(model, expand_m=0.0, margin_m=0.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(f"code: {code_state('planner')}")
    print(f"warm-up: {warm_up(15):.1f} s, zone solvers {warm_up(15, zones=True):.1f} s")
    rng = np.random.default_rng(args.seed)
    times: dict[str, list[float]] = {k: [] for k in ("none", "far", "clear", "cut")}
    outcomes: Counter[str] = Counter()
    ratio, cost = [], []
    for _ in range(args.starts):
        d0 = rng.uniform(0.6, 1.6) * rng.choice([-1.0, 1.0])
        heading = 90.0 + rng.uniform(-6.0, 6.0)
        base = PlanRequest(Pose(2.0 - d0, 0.0, np.radians(heading)))
        ms, free = timed(base)
        times["none"].append(ms)
        if not hasattr(free, "swept_region"):
            outcomes["no zone-free plan"] += 1
            continue
        side = 1.0 if d0 > 0 else -1.0
        ms, _ = timed(replace(base, keep_out=(box(base, 40.0, 45.0, 3.0, 6.0),)))
        times["far"].append(ms)
        clear = box(base, 0.0, 6.0, *sorted((-side * 2.6, -side * 4.0)))
        ms, _ = timed(replace(base, keep_out=(clear,)))
        times["clear"].append(ms)
        region = free.swept_region  # type: ignore[attr-defined]
        derived = derived_region(region, base.start.as_tuple(), base.roadway, base.vehicle)
        if derived.area < 0.05:
            outcomes["cuts nothing"] += 1
            continue
        sd = base.roadway.to_road(shapely.get_coordinates(derived))
        s, d = sd[rng.integers(len(sd))]
        half = rng.uniform(0.5, 4.0)
        # clear of the start footprint (a zone there blocks at once), inside the cut
        start = footprints(np.array([base.start.as_tuple()]), base.vehicle)[0]
        beside = start.intersection(base.roadway.band(s - half, s + half, -9.0, 9.0))
        reach = np.abs(base.roadway.to_road(shapely.get_coordinates(beside))[:, 1]).max(initial=0)
        inner = max(abs(d) - rng.uniform(0.0, 0.15), reach + 0.02, 2.5)
        d_lo, d_hi = sorted((np.sign(d) * inner, np.sign(d) * (inner + 2.0)))
        zone = box(base, s - half, s + half, d_lo, d_hi)
        req = replace(base, keep_out=(zone,))
        ms, out = timed(req)
        if isinstance(out, PlanInfeasible):
            named = any(b.requirement.startswith("keep_out[") for b in out.blocking)
            outcomes["cut: infeasible, zone named" if named else "cut: infeasible, not named"] += 1
            continue
        if isinstance(out, SolverFailed):
            outcomes["cut: solver failed"] += 1
            continue
        times["cut"].append(ms)
        outcomes["cut: planned"] += 1
        area = out.metrics.derived_area_m2  # type: ignore[attr-defined]
        ratio.append(area / free.metrics.derived_area_m2)  # type: ignore[attr-defined]
        candidates.zone_model = lambda *a: optimistic(zone_model(*a))  # type: ignore[assignment]
        try:
            _, loose = timed(req)
        finally:
            candidates.zone_model = zone_model
        if hasattr(loose, "metrics"):
            cost.append(area - loose.metrics.derived_area_m2)  # type: ignore[attr-defined]
        else:
            outcomes["optimistic model: no plan"] += 1
    print(f"{'case':<38}{'n':>4}{'p50 [ms]':>10}{'p95 [ms]':>10}")
    labels = {
        "none": "no zones",
        "far": "a zone out of reach",
        "clear": "a zone near, clear of the plan",
        "cut": "a zone where the plan cuts (planned)",
    }
    for key, label in labels.items():
        t = times[key]
        print(f"{label:<38}{len(t):>4}{pct(t, 50):>10.0f}{pct(t, 95):>10.0f}")
    print("outcomes:", dict(outcomes))
    if ratio:
        print(
            f"derived area with the zone / without: median {np.median(ratio):.3f}, "
            f"min {min(ratio):.3f}, max {max(ratio):.3f}"
        )
    if cost:
        print(
            f"conservative - optimistic model [m^2], both verified ({len(cost)}): median "
            f"{np.median(cost):+.4f}, max {max(cost):+.4f}, min {min(cost):+.4f}"
        )


if __name__ == "__main__":
    main()
