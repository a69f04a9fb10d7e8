"""The exact-area gap (bench/plan_bench.py section 7): the planner against a slow, thorough
exact-area yardstick.

The yardstick is multistart SLSQP (scipy) directly on the exact derived area
(``geometry.score`` of the transition and its follow-on steps), with every limit of the
default request as a constraint: step and turn bounds, turn change (the first follow-on step
included), wheel speeds, terminal offset and heading. Its constraints are written here from
the rollout (not taken from planner/planning/refine.py); its objective is differentiated by scipy's
finite differences. It starts from today's NLP plan (``quality="fast"``), from the refined plan
(``quality="best"``) and from ``RANDOM_GUESSES`` random perturbations of the NLP plan, and
keeps the least exact area among its results that ``planning.violations`` accepts (the NLP plan
itself included, so the yardstick is never worse than the project's plan).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

RANDOM_GUESSES = 2
"""Random starts of the yardstick per request, besides the NLP and the refined plan."""
YARD_MAXITER = 50
"""SLSQP iterations per yardstick start."""


def _yard_problem(req: object) -> tuple[object, object, list[tuple[float, float]]]:
    from planner.model.vehicle import max_wheel_speed_rad_per_step, rollout
    from planner.planning.assemble import follow_on_controls
    from planner.planning.geometry import score

    lim, veh, rq = req.limits, req.vehicle, req.requirements
    start = req.start.as_tuple()
    n = lim.max_steps
    sc = np.r_[np.full(n, lim.max_step_m), np.full(n, lim.max_turn_rad_per_step)]
    w_max = max_wheel_speed_rad_per_step(veh, lim.step_duration_s)
    tol_d, tol_h = rq.terminal_lateral_tol_m - 2e-6, rq.terminal_heading_tol_rad - 2e-6

    def split(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = z * sc
        return x[:n], x[n:]

    def area(z: np.ndarray) -> float:
        v, w = split(z)
        end = rollout(start, v, w)[-1]
        fv, fw = follow_on_controls(req, end)
        _, m = score(start, np.r_[v, fv], np.r_[w, fw], veh, req.roadway)
        return m.derived_area_m2

    def ineq(z: np.ndarray) -> np.ndarray:
        v, w = split(z)
        _, d, th = req.roadway.pose_to_road(rollout(start, v, w)[-1])
        rows = []
        for slip, sign in ((req.slip.left, -1.0), (req.slip.right, 1.0)):
            wheel = (2 * v + sign * w * veh.track_gauge_m) / (2 * veh.wheel_radius_m * (1 - slip))
            rows += [w_max - wheel, w_max + wheel]
        tc = lim.max_turn_change_rad_per_step
        turns = np.r_[w, -th] if req.follow_on_steps else w
        dw = np.diff(turns)
        rows += [tc - dw, tc + dw, [tol_d - d, tol_d + d, tol_h - th, tol_h + th]]
        return np.concatenate([np.asarray(r, dtype=float).ravel() for r in rows]) / sc[0]

    bounds = [(lim.min_step_m / lim.max_step_m, 1.0)] * n + [(-1.0, 1.0)] * n
    return area, ineq, bounds


def yardstick(
    req: object, starts: list[np.ndarray], maxiter: int = YARD_MAXITER
) -> tuple[float, int]:
    """Least verified exact derived area SLSQP reaches from ``starts`` (controls (2N,), mine
    frame, padded to N steps) and the number of exact scores it took."""
    from scipy.optimize import minimize

    from planner.planning.candidates import violations

    area, ineq, bounds = _yard_problem(req)
    n = req.limits.max_steps
    sc = np.r_[np.full(n, req.limits.max_step_m), np.full(n, req.limits.max_turn_rad_per_step)]
    best = math.inf
    counted = {"k": 0}

    def f(z: np.ndarray) -> float:
        counted["k"] += 1
        return area(z)

    for x0 in starts:
        z0 = np.clip(x0 / sc, [b[0] for b in bounds], [b[1] for b in bounds])

        res = minimize(
            f,
            z0,
            method="SLSQP",
            bounds=bounds,
            constraints=[{"type": "ineq", "fun": ineq}],
            options={"maxiter": maxiter, "ftol": 1e-9, "eps": 1e-5},
        )
        for z in (res.x, z0):
            x = z * sc
            if not violations(req, x[:n], x[n:]):
                best = min(best, area(z))
    return best, counted["k"]


def _pad(v: np.ndarray, w: np.ndarray, n: int, fill: float) -> np.ndarray:
    vv, ww = np.full(n, fill), np.zeros(n)
    vv[: v.size], ww[: w.size] = v, w
    return np.r_[vv, ww]


def gap_section(n_starts: int, seed: int, table: object) -> list[list[object]]:
    """Print the gap table; return the summary rows (metric, measured, target, verdict)."""
    from planner.model.errors import PlannerError
    from planner.planning import search as planning
    from tests.common import request_in_road_frame

    rng = np.random.default_rng(seed + 9)
    starts = [
        (float(rng.uniform(-1.5, 1.5)), float(rng.uniform(-8.0, 8.0))) for _ in range(n_starts)
    ]
    planning.warm_up(15)
    rows, sums = [], {"yard": 0.0, "fast": 0.0, "best": 0.0}
    worst_excess, worse_than_fast, n_used = -math.inf, 0, 0
    t_fast, t_best, t_ref = [], [], []
    for i, (d, h) in enumerate(starts):
        req = request_in_road_frame(0.0, d, h)
        try:
            t0 = time.perf_counter()
            fast = planning.plan(replace(req, quality="fast"))
            t1 = time.perf_counter()
            best = planning.plan(replace(req, quality="best"))
            t2 = time.perf_counter()
        except PlannerError as e:
            rows.append([i, f"{d:+.2f}", f"{h:+.1f}", type(e).__name__, "", "", "", "", "", ""])
            continue
        t_fast.append((t1 - t0) * 1e3)
        t_best.append((t2 - t1) * 1e3)
        t_ref.append(best.solver.refine_time_ms)
        a_f, a_b = fast.metrics.derived_area_m2, best.metrics.derived_area_m2
        n = req.limits.max_steps
        k = fast.metrics.transition_steps
        x_fast = _pad(fast.v[:k], fast.omega[:k], n, req.limits.max_step_m)
        kb = best.metrics.transition_steps
        x_best = _pad(best.v[:kb], best.omega[:kb], n, req.limits.max_step_m)
        guesses = [x_fast, x_best]
        sc = np.r_[
            np.full(n, 0.3 * req.limits.max_step_m),
            np.full(n, 0.3 * req.limits.max_turn_rad_per_step),
        ]
        guesses += [x_fast + sc * rng.uniform(-1, 1, 2 * n) for _ in range(RANDOM_GUESSES)]
        if a_f < 1e-6 or k < n:  # nothing to gain (or the tie-breaking count won): no search
            a_y, evals = min(a_f, a_b), 0
        else:
            a_y, evals = yardstick(req, guesses)
            a_y = min(a_y, a_f, a_b)
        n_used += a_f >= 1e-6
        sums["yard"] += a_y
        sums["fast"] += a_f
        sums["best"] += a_b
        worst_excess = max(worst_excess, a_b - (1.10 * a_y + 0.02))
        worse_than_fast += a_b > a_f + 1e-12
        rows.append(
            [
                i,
                f"{d:+.2f}",
                f"{h:+.1f}",
                f"{a_y:.4f}",
                f"{a_f:.4f}",
                f"{a_b:.4f}",
                f"{a_f / a_y:.3f}" if a_y > 1e-6 else "-",
                f"{a_b / a_y:.3f}" if a_y > 1e-6 else "-",
                evals,
                f"{t_best[-1]:.0f}",
            ]
        )
        print("  ", *rows[-1], flush=True)  # progress: the table follows
    print(
        table(
            [
                "#",
                "d [m]",
                "heading [deg]",
                "yardstick [m^2]",
                "fast (NLP) [m^2]",
                "best (refined) [m^2]",
                "fast/yard",
                "best/yard",
                "yard scores",
                "best [ms]",
            ],
            rows,
            title=(
                f"7. Exact-area gap: {n_starts} random starts, |d| <= 1.5 m, |heading| <= 8 deg "
                f"(seed {seed}), default request; yardstick = multistart SLSQP on geometry.score"
            ),
        )
    )
    ratio_f = sums["fast"] / sums["yard"] if sums["yard"] > 0 else math.nan
    ratio_b = sums["best"] / sums["yard"] if sums["yard"] > 0 else math.nan
    print(
        f"sums: yardstick {sums['yard']:.4f} m^2, fast {sums['fast']:.4f} m^2 ({ratio_f:.4f}x), "
        f"best {sums['best']:.4f} m^2 ({ratio_b:.4f}x); {n_used} starts with a non-zero area"
    )
    from bench._common import pct

    return [
        [
            "summed best / yardstick",
            f"{ratio_b:.4f}",
            "<= 1.03",
            "PASS" if ratio_b <= 1.03 else "MISS",
        ],
        ["summed fast / yardstick (info)", f"{ratio_f:.4f}", "-", "-"],
        [
            "worst best - (1.10 yard + 0.02) [m^2]",
            f"{worst_excess:+.4f}",
            "<= 0",
            "PASS" if worst_excess <= 0 else "MISS",
        ],
        [
            "starts where best > fast",
            f"{worse_than_fast}",
            "0",
            "PASS" if worse_than_fast == 0 else "MISS",
        ],
        [
            "fast plan p50 / p95 [ms] (these starts)",
            f"{pct(t_fast, 50):.0f} / {pct(t_fast, 95):.0f}",
            "-",
            "-",
        ],
        [
            "best plan p50 / p95 [ms] (these starts)",
            f"{pct(t_best, 50):.0f} / {pct(t_best, 95):.0f}",
            "-",
            "-",
        ],
        [
            "  of which the refinement p50 / p95 [ms]",
            f"{pct(t_ref, 50):.0f} / {pct(t_ref, 95):.0f}",
            "-",
            "-",
        ],
    ]
