"""Validation helpers shared by the parameter dataclasses (``__post_init__``)."""

from __future__ import annotations

import math

from planner.model.errors import InvalidParameter


def finite(field: str, value: float) -> None:
    """Raise InvalidParameter unless ``value`` is a finite real number."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InvalidParameter(field, f"must be a finite number, got {value!r}")


def positive(field: str, value: float) -> None:
    """Raise InvalidParameter unless ``value`` is finite and > 0."""
    finite(field, value)
    if value <= 0:
        raise InvalidParameter(field, f"must be > 0, got {value!r}")


def in_range(field: str, value: float, lo: float, hi: float, *, hi_open: bool = False) -> None:
    """Raise InvalidParameter unless ``lo <= value <= hi`` (or ``< hi`` if ``hi_open``)."""
    finite(field, value)
    if value < lo or value > hi or (hi_open and value >= hi):
        bracket = ")" if hi_open else "]"
        raise InvalidParameter(field, f"must be in [{lo}, {hi}{bracket}, got {value!r}")
