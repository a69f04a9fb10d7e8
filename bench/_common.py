"""Helpers shared by the benchmark scripts (run from the repository root)."""

from __future__ import annotations

import math
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def pct(values: list[float], q: float) -> float:
    """The q-th percentile (linear interpolation), nan for no values."""
    return float(np.percentile(values, q)) if values else math.nan


def code_state(*paths: str) -> str:
    """git HEAD and the files under ``paths`` that differ from it (the code that was measured)."""
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", *paths],
            cwd=ROOT,
            capture_output=True,
            text=True,
        ).stdout.split("\n")
    except OSError:
        return "unknown (no git)"
    changed = [ln[3:] for ln in dirty if ln.strip()]
    return f"git {head or '?'}" + (f" + uncommitted {', '.join(changed)}" if changed else "")


def slsqp(
    objective: Callable[[np.ndarray], float],
    x0: np.ndarray,
    bounds: list[tuple[float, float]],
    constraints: list[dict[str, Any]],
    violation: Callable[[np.ndarray], float],
    jac: Callable[[np.ndarray], np.ndarray] | None = None,
) -> dict[str, Any]:
    """scipy's SLSQP as the benchmark's peers run it (at most 300 iterations, ftol 1e-8), timed:
    the point, whether it converged, iterations, wall and CPU time [s], and the objective and
    the largest bound or constraint violation at the point."""
    from scipy.optimize import minimize

    t0, c0 = time.perf_counter(), time.process_time()
    res = minimize(
        objective,
        x0,
        jac=jac,
        method="SLSQP",
        bounds=bounds,
        constraints=constraints,
        options={"maxiter": 300, "ftol": 1e-8},
    )
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {
        "x": res.x,
        "success": bool(res.success),
        "message": str(res.message),
        "nit": int(res.nit),
        "time_s": elapsed,
        "cpu_s": cpu,
        "objective": objective(res.x),
        "violation": violation(res.x),
    }
