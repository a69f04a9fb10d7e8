"""Sweep benchmark: the wall time of ``roadheader tune`` and ``roadheader compare``'s runs in this
process against a 2-worker ``distributed.LocalCluster`` (api/sweeps.py).

Run from the repository root::

    .venv/bin/python bench/sweep_bench.py [--workers 2] [--seeds 8] [--trials 4]
        [--compare-seeds 4] [--rounds 2]

Each sweep runs in this process (``serial_map``, what the commands do by default) and on the
cluster (``DaskMap``, what ``--workers N`` does), ``--rounds`` times each, interleaved; the best
round of each counts. The cluster is started once, before the first round, and its start-up is
reported on its own line (``--workers`` pays it on every command); its first round includes each
worker's first solver builds, which the in-process runs pay before their first round (a warm-up
run). Every cluster round's results must equal the in-process ones (the script stops if not).
The ratio is in-process / cluster wall time: above 1 the cluster is faster. On a machine whose
cores are busy with other work it cannot reach the worker count; the load average is printed.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench._common import code_state  # noqa: E402

TUNE_SCENARIO = "traj1-noisy-svdukf"
PAPER = ROOT / "examples" / "paper-trajectories.toml"


def _tune(seeds: int, trials: int) -> Callable[[Any], Any]:
    from api.cli.simulate import scenario_config
    from planner.sim import tuning

    config = scenario_config(TUNE_SCENARIO)
    return lambda map_runs: tuning.tune(config, range(seeds), trials, 0, map_runs=map_runs)


def _compare(seeds: int) -> Callable[[Any], Any]:
    from api import compare
    from api.compare_scenario import load_scenario

    variants = compare.with_default_quality(load_scenario(PAPER).variants, "fast")

    def run(map_runs: Any) -> Any:
        planned = compare.plan_variants(variants, map_runs=map_runs)
        outcomes = compare.simulate_outcomes(planned, range(seeds), map_runs=map_runs)
        return [o.table.as_json() for o in outcomes]

    return run


def _timed(fn: Callable[[Any], Any], map_runs: Any) -> tuple[float, Any]:
    t0 = time.perf_counter()
    result = fn(map_runs)
    return time.perf_counter() - t0, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=2, help="LocalCluster workers (2)")
    parser.add_argument("--seeds", type=int, default=8, help="tune: seeds per candidate (8)")
    parser.add_argument("--trials", type=int, default=4, help="tune: candidates (4)")
    parser.add_argument("--compare-seeds", type=int, default=4, help="compare: seeds (4)")
    parser.add_argument("--rounds", type=int, default=2, help="rounds of each (2)")
    args = parser.parse_args()

    from api.sweeps import sweep_map
    from planner.sim.sweeps import serial_map

    sweeps = {
        f"tune {TUNE_SCENARIO}, {args.trials} trials x {args.seeds} seeds": _tune(
            args.seeds, args.trials
        ),
        f"compare {PAPER.name} (fast), 5 variants x {args.compare_seeds} seeds": _compare(
            args.compare_seeds
        ),
    }
    runs = {
        name: args.trials * args.seeds if name.startswith("tune") else 4 * args.compare_seeds
        for name in sweeps
    }
    print(f"sweep benchmark, {code_state('api', 'planner', 'bench')}")
    print(f"cores: {os.cpu_count()}, load average at start: {os.getloadavg()[0]:.2f}")
    reference = {}
    for name, fn in sweeps.items():  # warm-up: this process builds its solvers
        reference[name] = fn(serial_map)
    t0 = time.perf_counter()
    with sweep_map(workers=args.workers) as dask_map:
        start_s = time.perf_counter() - t0
        best: dict[str, dict[str, float]] = {n: {"serial": 1e9, "dask": 1e9} for n in sweeps}
        first_dask: dict[str, float] = {}
        for _ in range(args.rounds):
            for name, fn in sweeps.items():
                wall, result = _timed(fn, serial_map)
                assert result == reference[name], f"{name}: in-process results changed"
                best[name]["serial"] = min(best[name]["serial"], wall)
                wall, result = _timed(fn, dask_map)
                assert result == reference[name], f"{name}: the cluster's results differ"
                first_dask.setdefault(name, wall)
                best[name]["dask"] = min(best[name]["dask"], wall)
    print(f"LocalCluster of {args.workers} workers started in {start_s:.2f} s\n")
    head = (
        f"{'sweep':<60} {'runs':>5} {'in-process [s]':>14} "
        f"{f'{args.workers} workers [s]':>13} {'first [s]':>9} {'ratio':>6}"
    )
    print(head)
    print("-" * len(head))
    for name in sweeps:
        s, d = best[name]["serial"], best[name]["dask"]
        print(
            f"{name:<60} {runs[name]:>5} {s:>14.2f} {d:>13.2f} {first_dask[name]:>9.2f} "
            f"{s / d:>6.2f}"
        )
    print(
        "\nin-process and workers: the best of the rounds; first: the cluster's first round "
        "(its workers' solver builds included); ratio: in-process / workers (> 1: faster on "
        f"the cluster). Results equal in every round. Load average at the end: "
        f"{os.getloadavg()[0]:.2f}."
    )


if __name__ == "__main__":
    main()
