"""Tracking benchmark: the paper's scenarios over many seeds, against the oracle floor.

Run from the repository root::

    .venv/bin/python bench/tracking_bench.py            # 100 seeds, a few minutes on 2 cores
    .venv/bin/python bench/tracking_bench.py --seeds 20  # quicker look

Prints, in one run: every scenario's mean/worst metrics; the SVD-UKF run against the oracle
(a controller that knows the true pose and mean slip, under the same limits and noise: the floor
any estimator can reach); the raw-measurement run against the filtered one; the slip-bias pair;
the front of residual lateral error against mean step length (fixed steps 0.4..0.8 m and the
adaptive policy) for line following; and the in-process time of one controller+filter step.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planner.control.config import StepPolicy
from planner.control.tracking import start, step
from planner.model.problem import Limits, Pose
from planner.sim.plant import NoiseModel
from planner.sim.scenarios import PAPER_FILTER, SCENARIOS, scenario
from planner.sim.simulation import (
    NOISY_BAND,
    SimulationConfig,
    SimulationResult,
    run_seeds,
    summarise,
    tracker_config,
)


def _row(name: str, results: list[SimulationResult]) -> dict[str, float]:
    s = summarise([r.metrics for r in results])
    fails = sum(r.metrics.filter_repairs > 0 for r in results)
    return {
        "lat": s["residual_lateral_m"].mean,
        "lat_worst": s["residual_lateral_m"].worst,
        "along": s["residual_along_m"].mean,
        "head": s["residual_heading_deg"].mean,
        "conv": s["converged_share"].mean,
        "conv_step": s["converged_step"].mean,
        "step": s["mean_step_m"].mean,
        "rms": s["rms_lateral_m"].mean,
        "dw": s["wheel_speed_max_change_rpm"].mean,
        "replans": s["replans"].mean,
        "slip_err": s["slip_error"].mean,
        "slip_err_worst": s["slip_error"].worst,
        "repairs": float(fails),
    }


def _print_table(rows: dict[str, dict[str, float]]) -> None:
    cols = [
        ("lat", "resid lat [m]", "{:.3f}"),
        ("lat_worst", "worst [m]", "{:.3f}"),
        ("along", "resid along [m]", "{:.3f}"),
        ("head", "resid head [deg]", "{:.2f}"),
        ("conv", "converged", "{:.2f}"),
        ("conv_step", "conv step", "{:.1f}"),
        ("step", "mean step [m]", "{:.3f}"),
        ("rms", "rms lat [m]", "{:.3f}"),
        ("dw", "max dw [rpm]", "{:.4f}"),
        ("replans", "replans", "{:.2f}"),
        ("slip_err", "slip err", "{:.3f}"),
        ("repairs", "runs w/ repairs", "{:.0f}"),
    ]
    head = f"{'scenario':<22}" + "".join(f"{c[1]:>17}" for c in cols)
    print(head)
    print("-" * len(head))
    for name, row in rows.items():
        print(f"{name:<22}" + "".join(f"{c[2].format(row[c[0]]):>17}" for c in cols))


def _line_following(max_step_m: float, adaptive: bool, oracle: bool) -> SimulationConfig:
    """Straight-line following from the line at the given step limit (no transition)."""
    base = SCENARIOS["traj1-noisy-oracle" if oracle else "traj1-noisy-svdukf"]
    request = replace(
        base.request,
        start=Pose(2.0, 0.0, math.pi / 2),
        limits=Limits(max_step_m=max_step_m, min_step_m=min(0.2, max_step_m)),
    )
    return replace(
        base, request=request, step_policy=StepPolicy(adaptive=adaptive), band=NOISY_BAND
    )


def _step_timing(samples: int) -> tuple[float, float]:
    """p50, p95 [ms] of one tracker step (filter predict+update, control) without replanning."""
    cfg = tracker_config(replace(scenario("traj1-noisy-svdukf"), steps=10_000))
    state, plan = start(cfg)
    rng = np.random.default_rng(0)
    poses = plan.poses
    times = []
    for k in range(min(samples, len(poses) - 1)):
        z = poses[k] + rng.normal(0.0, [0.03, 0.03, math.radians(1.5)])
        t0 = time.perf_counter()
        state, out = step(cfg, state, z)
        dt = (time.perf_counter() - t0) * 1e3
        if not out.replanned:
            times.append(dt)
    times.sort()
    return statistics.median(times), times[int(0.95 * (len(times) - 1))]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=100)
    args = parser.parse_args()
    seeds = range(args.seeds)
    t_start = time.perf_counter()

    rows: dict[str, dict[str, float]] = {}
    for name in SCENARIOS:
        n = 1 if name.endswith("clean") else args.seeds  # noise-free runs do not vary by seed
        rows[name] = _row(name, run_seeds(scenario(name), range(n)))
        print(f"  ran {name} x {n}", file=sys.stderr)
    print(f"\n== Scenarios ({args.seeds} seeds; clean scenarios are deterministic: 1 run) ==")
    _print_table(rows)

    ukf, orc, raw = rows["traj1-noisy-svdukf"], rows["traj1-noisy-oracle"], rows["traj1-noisy-raw"]
    bias, known = rows["slip-bias"], rows["slip-bias-known"]
    checks = [
        ("traj1-clean converged step", rows["traj1-clean"]["conv_step"], "<= 13"),
        ("svd-ukf / oracle residual lateral", ukf["lat"] / orc["lat"], "<= 1.3"),
        ("svd-ukf / oracle residual along", ukf["along"] / orc["along"], "<= 1.3"),
        ("svd-ukf / oracle converged share", ukf["conv"] / max(orc["conv"], 1e-9), ">= 0.9"),
        ("svd-ukf runs with covariance repairs", ukf["repairs"], "report"),
        ("raw / svd-ukf residual lateral", raw["lat"] / ukf["lat"], "> 1 (worse)"),
        ("raw / svd-ukf rms lateral", raw["rms"] / ukf["rms"], "> 1 (worse)"),
        ("raw / svd-ukf replans", raw["replans"] / max(ukf["replans"], 1e-9), "> 1 (worse)"),
        ("slip-bias / known residual lateral", bias["lat"] / known["lat"], "<= 1.2"),
        ("slip-bias slip error mean (worst)", bias["slip_err"], "<= 0.02"),
    ]
    print("\n== Against the targets ==")
    for label, value, target in checks:
        print(f"{label:<40} {value:>8.3f}   target {target}")
    print(f"{'slip-bias slip error worst':<40} {bias['slip_err_worst']:>8.3f}   (info)")

    print("\n== Front: residual lateral vs mean step, line following, slip + UWB noise ==")
    print(f"{'policy':<28}{'max step [m]':>14}{'mean step [m]':>15}{'resid lat [m]':>15}")
    for oracle in (True, False):
        who = "oracle" if oracle else "svd-ukf"
        for max_step in (0.4, 0.5, 0.6, 0.7, 0.8):
            r = _row("", run_seeds(_line_following(max_step, False, oracle), seeds))
            print(f"{who + ' fixed':<28}{max_step:>14.2f}{r['step']:>15.3f}{r['lat']:>15.3f}")
        if not oracle:
            for target in (0.03, 0.05):
                cfg = _line_following(0.8, True, oracle)
                cfg = replace(cfg, step_policy=StepPolicy(adaptive=True, target_lateral_m=target))
                r = _row("", run_seeds(cfg, seeds))
                label = f"{who} adaptive {target:.2f} m"
                print(f"{label:<28}{0.8:>14.2f}{r['step']:>15.3f}{r['lat']:>15.3f}")

    p50, p95 = _step_timing(400)
    print("\n== One controller + filter step, in-process ==")
    print(f"p50 {p50:.3f} ms, p95 {p95:.3f} ms   target <= 0.5 ms")
    print(f"\n(total {time.perf_counter() - t_start:.0f} s)")
    print(f"filter {PAPER_FILTER}\nnoise {NoiseModel()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
