"""Helpers shared by the benchmark scripts (run from the repository root)."""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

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
